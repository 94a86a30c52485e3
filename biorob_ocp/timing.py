"""Time parameterization of the task's joint path: every method yields a :class:`JointTrajectory`.

- :func:`filtered_cubic`: the paper's baseline (§6, Fig. 8).
- ``ruckig`` and ``toppra`` in :mod:`biorob_ocp.timing_limits`.

The payload follows the task: it is taken up (released) smoothly over the middle half of the
grasp (release) dwell, the weight passing from the table to the gripper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import lfilter

from .task import SegmentKind, Task



@dataclass(frozen=True)
class Visit:
    """When the plan is at a named waypoint [s]."""

    name: str
    time: float
    position: np.ndarray


@dataclass(frozen=True)
class JointTrajectory:
    """Joint trajectory sampled at a fixed step.

    Attributes
    ----------
    t : ndarray, shape (N,)  time [s], uniform step
    derivatives : ndarray, shape (5, N, n)  q [rad], dq [rad/s], ddq, d3q, d4q
    payload : ndarray, shape (3, N)  payload [kg] and its first two time derivatives
    visits : tuple of Visit  the named waypoints in the order they are passed
    """

    t: np.ndarray
    derivatives: np.ndarray
    payload: np.ndarray
    visits: tuple[Visit, ...]

    @property
    def q(self) -> np.ndarray:
        return self.derivatives[0]

    @property
    def dq(self) -> np.ndarray:
        return self.derivatives[1]

    @property
    def ddq(self) -> np.ndarray:
        return self.derivatives[2]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])


# ----------------------------------------------------------------------------- payload schedule
def _smootherstep(s):
    """``6s^5 - 15s^4 + 10s^3`` on [0, 1] and its first two derivatives w.r.t. s."""
    s = np.clip(s, 0.0, 1.0)
    return (s**3 * (10 - 15 * s + 6 * s**2), 30 * s**2 * (1 - s) ** 2, 60 * s * (1 - s) * (1 - 2 * s))


def payload_schedule(t: np.ndarray, dwells: list[tuple[float, float, float, float]]) -> np.ndarray:
    """Payload and its rates, shape (3, N), from dwells ``(start [s], length [s], before, after)``.

    The change happens over the middle half of each dwell, C2-smooth.
    """
    out = np.zeros((3, t.size))
    out[0] = dwells[0][2] if dwells else 0.0
    for start, length, before, after in dwells:
        ramp = 0.5 * length
        s = (t - start - 0.25 * length) / ramp
        inside = (s > 0) & (s < 1)
        value, rate, accel = _smootherstep(s)
        out[0] = np.where(s >= 1, after, np.where(inside, before + (after - before) * value, out[0]))
        out[1] = np.where(inside, (after - before) * rate / ramp, out[1])
        out[2] = np.where(inside, (after - before) * accel / ramp**2, out[2])
    return out


# ----------------------------------------------------------------------------- filtered cubic
def _inverse_smoothstep(s):
    """Inverse of ``3x^2 - 2x^3`` on [0, 1], exact at both ends."""
    s = np.asarray(s, dtype=float)
    x = 0.5 - np.sin(np.arcsin(1.0 - 2.0 * s) / 3.0)
    return np.where(s <= 0, 0.0, np.where(s >= 1, 1.0, x))


@dataclass(frozen=True)
class Knots:
    """Time-stamped joint waypoints between two stationary points (at rest at both ends)."""

    t: np.ndarray   # (K,) [s]
    q: np.ndarray   # (K, n) [rad]


def knots_from_speed_rule(task: Task) -> tuple[list[Knots], list[Visit], list[tuple]]:
    """Time stamps for the path's samples: every segment is a rest-to-rest move lasting its
    speed-rule duration, its samples timed by the smooth ``3s^2 - 2s^3`` law (uniform in path
    progress), so the tip stops at the corners above pick and place and the straight segments stay
    straight. Durations are rounded up to whole samples, so that where one move's acceleration
    ends and the next begins falls on a sample instant.

    Returns the moves, the visits, and the dwells ``(start, length, payload before, after)``.
    """
    pieces, dwells = [], []
    visits = [Visit("home", 0.0, task.waypoints["home"].position)]
    clock, dt = 0, task.config.sample_time
    for seg in task.segments:
        steps = int(np.ceil(seg.duration / dt - 1e-9))
        duration = steps * dt
        if seg.kind is SegmentKind.DWELL:
            dwells.append((clock * dt, duration, *seg.payload))
        else:
            times = clock * dt + duration * _inverse_smoothstep(np.linspace(0.0, 1.0, len(seg.samples)))
            times[-1] = (clock + steps) * dt  # the same float as the sample grid's
            pieces.append(Knots(times, seg.samples))
            visits.append(Visit(seg.end, (clock + steps) * dt, task.waypoints[seg.end].position))
        clock += steps
    return pieces, visits, dwells


def piecewise_cubic(pieces: list[Knots], t: np.ndarray) -> np.ndarray:
    """Cubic splines through each move's knots, at rest (zero velocity) at both ends, holding the
    end points in between; derivatives 0..3 at times t, shape (4, N, n)."""
    n = pieces[0].q.shape[1]
    out = np.zeros((4, t.size, n))
    out[0] = pieces[0].q[0]
    for piece in pieces:
        spline = CubicSpline(piece.t, piece.q, bc_type="clamped", axis=0)
        inside = (t >= piece.t[0]) & (t <= piece.t[-1])
        for k in range(4):
            out[k, inside] = spline(t[inside], k)
        out[0, t > piece.t[-1]] = piece.q[-1]
        out[1:, t > piece.t[-1]] = 0.0
    return out


def first_order_filter(jets: np.ndarray, time_constant: float, dt: float) -> np.ndarray:
    """Low-pass ``T y' + y = u`` starting at rest at ``u[0]``; returns derivatives 0..m of y.

    Parameters
    ----------
    jets : ndarray, shape (m, N, n)  the input u and its first m-1 time derivatives at each sample

    The step is exact for an input that is a polynomial of degree m-1 over the step (a cubic
    spline between its knots): ``y[k+1] = e^(-h/T) y[k] + sum_j I_j u^(j)[k]`` with
    ``I_j = int_0^h e^(-(h-s)/T) s^j / (j! T) ds``. The derivatives of y then follow exactly from
    the filter equation, ``y^(j+1) = (u^(j) - y^(j)) / T``, so no finite differences are taken.
    """
    decay = np.exp(-dt / time_constant)
    weights, previous, factorial = [], 0.0, 1.0
    for j in range(jets.shape[0]):
        factorial *= max(j, 1)
        previous = -np.expm1(-dt / time_constant) if j == 0 else dt**j / factorial - time_constant * previous
        weights.append(previous)
    drive = np.tensordot(np.array(weights), jets, axes=1)
    y = np.empty_like(jets[0])
    y[0] = jets[0][0]
    y[1:] = lfilter([1.0], [1.0, -decay], drive[:-1], axis=0,
                    zi=(decay * jets[0][0])[None, :])[0]
    out = [y]
    for j in range(jets.shape[0]):
        out.append((jets[j] - out[j]) / time_constant)
    return np.array(out)


def filter_derivatives(raw: np.ndarray, time_constants: tuple[float, float], dt: float) -> np.ndarray:
    """Two cascaded first-order filters applied to q given as derivatives 0..3, shape (4, N, n);
    returns derivatives 0..4 of the output, shape (5, N, n)."""
    first = first_order_filter(raw, time_constants[0], dt)
    return first_order_filter(first[:4], time_constants[1], dt)


def filtered_cubic(task: Task) -> JointTrajectory:
    """The paper's baseline: piecewise cubic interpolation of the IK joint waypoints at the speed
    rule's time stamps, low-pass filtered with two time constants (paper §6, Fig. 8).

    Stationary points (the dwells at pick and place) are held long enough to be preserved; the
    critical points, where one move ends and the next begins with a jump in acceleration, are
    smoothed. The trajectory ends when the filter output has
    settled at home (within 1e-6 rad).
    """
    settings = task.config.filtered_cubic
    dt = task.config.sample_time
    pieces, visits, dwells = knots_from_speed_rule(task)
    lag = sum(settings.time_constants)
    end = pieces[-1].t[-1] + 20 * max(settings.time_constants)
    t = np.arange(int(np.ceil(end / dt)) + 1) * dt
    derivatives = filter_derivatives(piecewise_cubic(pieces, t), settings.time_constants, dt)
    settled = np.all(np.abs(derivatives[0] - pieces[-1].q[-1]) < 1e-6, axis=1) & (t > pieces[-1].t[-1])
    stop = int(np.argmax(settled)) + 1 if settled.any() else t.size
    t, derivatives = t[:stop], derivatives[:, :stop]
    # the filter delays the motion by the sum of its time constants
    shifted = tuple(Visit(v.name, min(v.time + lag if v.time > 0 else 0.0, t[-1]), v.position) for v in visits)
    return JointTrajectory(t, derivatives, payload_schedule(t, dwells), shifted)
