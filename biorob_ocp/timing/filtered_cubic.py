"""The paper's baseline (§6, Fig. 8): piecewise cubic interpolation of the IK joint waypoints at
the speed rule's time stamps, low-pass filtered with two first-order filters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from biorob_ocp.robot.trajectory import JointTrajectory, Visit, payload_schedule, sample_count
from biorob_ocp.task.definition import SegmentKind, Task
from biorob_ocp.timing.filters import filter_derivatives


def _inverse_smoothstep(s):
    """Inverse of ``3x^2 - 2x^3`` on [0, 1], exact at both ends."""
    s = np.asarray(s, dtype=float)
    x = 0.5 - np.sin(np.arcsin(1.0 - 2.0 * s) / 3.0)
    return np.where(s <= 0, 0.0, np.where(s >= 1, 1.0, x))


@dataclass(frozen=True)
class Knots:
    """Time-stamped joint waypoints between two stationary points (at rest at both ends)."""

    t: np.ndarray  # (K,) [s]
    q: np.ndarray  # (K, n) [rad]


def knots_from_speed_rule(task: Task) -> tuple[list[Knots], list[Visit], list[tuple]]:
    """Time stamps for the path's samples: every segment is a rest-to-rest move lasting its
    speed-rule duration, its samples timed by the smooth ``3s^2 - 2s^3`` law (uniform in path
    progress), so the tip stops at the corners above pick and place and the straight segments stay
    straight. Durations are rounded up to whole samples, so that where one move's acceleration
    ends and the next begins falls on a sample instant.

    Returns the moves, the visits, and the dwells ``(start, length, payload before, after)``.
    """
    pieces, dwells = [], []
    visits = [task.first_visit()]
    clock, dt = 0, task.config.sample_time
    for seg in task.segments:
        steps = sample_count(seg.duration, dt)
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


def filtered_cubic(task: Task) -> JointTrajectory:
    """The paper's baseline: piecewise cubic interpolation of the IK joint waypoints at the speed
    rule's time stamps, low-pass filtered with two time constants (paper §6, Fig. 8).

    Stationary points (the dwells at pick and place) are held long enough to be preserved; the
    critical points, where one move ends and the next begins with a jump in acceleration, are
    smoothed. The trajectory ends when the filter output has
    settled at the last waypoint (within 1e-6 rad).
    """
    settings = task.config.filtered_cubic
    dt = task.config.sample_time
    pieces, visits, dwells = knots_from_speed_rule(task)
    lag = sum(settings.time_constants)
    end = pieces[-1].t[-1] + 20 * max(settings.time_constants)
    t = np.arange(sample_count(end, dt) + 1) * dt
    derivatives = filter_derivatives(piecewise_cubic(pieces, t), settings.time_constants, dt)
    settled = np.all(np.abs(derivatives[0] - pieces[-1].q[-1]) < 1e-6, axis=1) & (t > pieces[-1].t[-1])
    stop = int(np.argmax(settled)) + 1 if settled.any() else t.size
    t, derivatives = t[:stop], derivatives[:, :stop]
    # the filter delays the motion by the sum of its time constants
    shifted = tuple(Visit(v.name, min(v.time + lag if v.time > 0 else 0.0, t[-1]), v.position) for v in visits)
    return JointTrajectory(t, derivatives, payload_schedule(t, dwells), shifted)
