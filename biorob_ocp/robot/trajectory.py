"""Joint trajectories: the sampled trajectory, its named visits, the payload schedule of the
dwells, and the one rule that turns a duration into samples.

The payload follows the task: it is taken up (released) smoothly over the middle half of the
grasp (release) dwell, the weight passing from the table to the gripper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biorob_ocp.common.errors import InfeasibleError

MAX_SAMPLES = 5_000_000  # samples of a plan, steps of its simulation: beyond, gigabytes and minutes


def sample_count(duration: float, dt: float) -> int:
    """Samples of step ``dt`` [s] that cover ``duration`` [s] (rounded up, float noise aside).

    Raises
    ------
    ~biorob_ocp.InfeasibleError
        more than ``MAX_SAMPLES``: a motion this long does not fit in memory (a drive
        too weak for its load, say), refused before anything is allocated.
    """
    count = duration / dt
    if not count <= MAX_SAMPLES:
        raise InfeasibleError(
            "duration",
            f"{duration:.4g} s at {dt:.3g} s steps would be {count:.3g} samples, over "
            f"the {MAX_SAMPLES:.0e} that fit in memory; check the robot's inertias and drive limits",
        )
    return int(np.ceil(count - 1e-9))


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


RAMP_START = 0.25  # the payload starts to change a quarter into its dwell (grasp or release)


def payload_schedule(t: np.ndarray, dwells: list[tuple[float, float, float, float]]) -> np.ndarray:
    """Payload and its rates, shape (3, N), from dwells ``(start [s], length [s], before, after)``.

    The change happens over the middle half of each dwell, C2-smooth.
    """
    out = np.zeros((3, t.size))
    out[0] = dwells[0][2] if dwells else 0.0
    for start, length, before, after in dwells:
        ramp = 0.5 * length
        s = (t - start - RAMP_START * length) / ramp
        inside = (s > 0) & (s < 1)
        value, rate, accel = _smootherstep(s)
        out[0] = np.where(s >= 1, after, np.where(inside, before + (after - before) * value, out[0]))
        out[1] = np.where(inside, (after - before) * rate / ramp, out[1])
        out[2] = np.where(inside, (after - before) * accel / ramp**2, out[2])
    return out
