"""Input shaping (the ``shaped`` baseline): a robust ZVD shaper on the Ruckig path timing, tuned to
the arm's first mode at the rest each segment ends in.

A ZVD shaper (zero vibration and derivative; Singer & Seering 1990) convolves a motion with three
impulses ``A = (1, 2K, K^2) / (1 + K)^2`` at ``t = (0, T/2, T)``, ``K = exp(-zeta pi / sqrt(1 -
zeta^2))``, ``T = 2 pi / omega_d``: a rest-to-rest motion then leaves no residual vibration of the
tuned mode, and little of a mode off by some percent (:func:`residual_vibration`; the band is
:data:`BAND`). The shaper is applied to the path parameter, so a straight segment stays straight,
and it lengthens each segment by ``T``. The mode comes from the closed loop linearised at the rest
(elastic model, payload included, the controller's gains there).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from biorob_ocp.common.config import SimulationSettings
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.sim.controller import gain_schedule, small_signal_gains

BAND = 0.15  # the frequency error [share] the shaper is stated for
BOUND = 0.055  # residual vibration at +-BAND for damping 0..0.3, a share of the unshaped motion's (5.45 %)


@dataclass(frozen=True)
class Mode:
    """A vibration mode: natural frequency [Hz] and damping ratio [-]."""

    frequency_hz: float
    damping: float


@dataclass(frozen=True)
class Shaper:
    """Impulses at ``times`` [s] with ``amplitudes`` summing to one."""

    times: np.ndarray
    amplitudes: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def apply(self, jets: np.ndarray, dt: float) -> np.ndarray:
        """The shaped jets of a rest-to-rest motion sampled at ``dt``, shape (m, N) -> (m, N + delay):
        the motion held at its ends, its derivatives zero there; impulse times on the sample grid."""
        shifts = np.rint(self.times / dt).astype(int)
        out = np.zeros((jets.shape[0], jets.shape[1] + shifts[-1]))
        for shift, amplitude in zip(shifts, self.amplitudes):
            delayed = np.zeros_like(out)
            delayed[:, shift : shift + jets.shape[1]] = jets
            delayed[0, :shift] = jets[0, 0]
            delayed[0, shift + jets.shape[1] :] = jets[0, -1]
            out += amplitude * delayed
        return out


def zvd(mode: Mode) -> Shaper:
    """The ZVD shaper of a mode."""
    zeta = mode.damping
    k = np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
    period = 1.0 / (mode.frequency_hz * np.sqrt(1 - zeta**2))
    return Shaper(np.array([0.0, 0.5 * period, period]), np.array([1.0, 2 * k, k**2]) / (1 + k) ** 2)


def residual_vibration(shaper: Shaper, mode: Mode) -> float:
    """The vibration a shaped step leaves in ``mode``, as a share of the unshaped step's."""
    omega = 2 * np.pi * mode.frequency_hz
    decay = np.exp(-mode.damping * omega * (shaper.times[-1] - shaper.times))
    phase = omega * np.sqrt(1 - mode.damping**2) * shaper.times
    return float(
        np.hypot(np.sum(shaper.amplitudes * decay * np.cos(phase)), np.sum(shaper.amplitudes * decay * np.sin(phase)))
    )


RINGING = 1 / np.sqrt(2)  # the damping below which a mode's response peaks: the modes a shaper cancels


def first_mode(robot: RobotModel, q: np.ndarray, payload: float, settings: SimulationSettings) -> Mode:
    """The lowest ringing mode (damping below :data:`RINGING`) of the closed loop linearised at
    rest at q [rad] with the payload [kg]: the elastic-joint ODE with the controller's full-state
    gains at that pose (the damping's small-signal gains included)."""

    n = robot.n
    x, u = ca.SX.sym("x", 4 * n), ca.SX.sym("u", n)
    xdot = robot.symbolic.ode(x, u, ca.DM.zeros(n), payload)
    jacobians = ca.Function("linearised", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)])
    a, b = (np.array(m) for m in jacobians(robot.rest_state(q, payload), robot.static_torque(q, payload)))
    gains = gain_schedule(
        robot, q[None, :], np.array([payload]), settings.lqr, settings.damping, settings.controller == "motor-only", 1
    )[0]
    small_signal = small_signal_gains(gains)[:, 1:]  # on (q, dq, theta, dtheta): the ODE has no integral
    feedback = np.zeros((n, 4 * n))
    for j in range(n):
        feedback[j, [j, n + j, 2 * n + j, 3 * n + j]] = small_signal[j]
    poles = np.linalg.eigvals(a - b @ feedback)
    ringing = poles[(poles.imag > 1e-6) & (-poles.real < RINGING * np.abs(poles))]
    slowest = ringing[np.argmin(np.abs(ringing))]
    return Mode(float(np.abs(slowest) / (2 * np.pi)), float(-slowest.real / np.abs(slowest)))
