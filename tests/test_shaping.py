"""The shaped baseline: the ZVD shaper against an independent simulation of a damped oscillator,
its robustness band, the first mode of the closed loop, and the shaped plan itself."""

import numpy as np
import pytest
from scipy.signal import lsim

from biorob_ocp import Method, plan, simulate
from biorob_ocp.timing.shaping import BAND, BOUND, Mode, first_mode, residual_vibration, zvd


def oscillator_residual(shaper, mode, dt=1e-4):
    """The vibration amplitude of a damped oscillator after a shaped unit step, over the unshaped
    step's, each the same time after its last impulse (Singer and Seering's measure): simulated
    (lsim), not from the formula. The amplitude of ``y - 1 = A e^(-zeta w t) cos(w_d t + phi)`` is
    ``sqrt((y-1)^2 + ((y' + zeta w (y-1)) / w_d)^2)``."""
    omega, zeta = 2 * np.pi * mode.frequency_hz, mode.damping
    omega_d = omega * np.sqrt(1 - zeta**2)
    t = np.arange(0, shaper.duration + 0.1, dt)
    system = ([omega**2], [1, 2 * zeta * omega, omega**2])
    shaped = sum(a * (t >= ti - dt / 2) for ti, a in zip(shaper.times, shaper.amplitudes))
    amplitude = []
    for u, last in ((shaped, shaper.duration), (np.ones_like(t), 0.0)):
        at = int(np.searchsorted(t, last + 0.05))
        y = lsim(system, u, t)[1] - 1.0
        rate = np.gradient(y, dt)
        amplitude.append(np.hypot(y[at], (rate[at] + zeta * omega * y[at]) / omega_d))
    return amplitude[0] / amplitude[1]


@pytest.mark.parametrize("damping", [0.0, 0.05, 0.2])
@pytest.mark.parametrize("error", [-BAND, 0.0, BAND])
def test_zvd_residual_vibration_within_its_stated_band(damping, error):
    tuned = Mode(1.2, damping)
    actual = Mode(1.2 * (1 + error), damping)
    shaper = zvd(tuned)
    assert shaper.amplitudes.sum() == pytest.approx(1.0)
    simulated = oscillator_residual(shaper, actual)
    assert simulated <= BOUND
    if error == 0.0:
        assert simulated < 2e-3 and residual_vibration(shaper, actual) < 1e-9
    assert residual_vibration(shaper, actual) == pytest.approx(simulated, abs=2e-3)


def test_an_unshaped_step_rings_and_a_mistuned_zvd_still_helps():
    mode = Mode(1.2, 0.05)
    assert residual_vibration(zvd(Mode(1.2 * 1.4, 0.05)), mode) < 0.5  # 40 % off: still halved
    assert oscillator_residual(zvd(Mode(1.2 * 1.4, 0.05)), mode) < 0.5


def test_first_mode_grows_with_a_lighter_payload(task):
    q = task.waypoints["place"].q
    heavy, light = (first_mode(task.robot, q, m, task.config.simulation) for m in (1.0, 0.0))
    assert 0.3 < heavy.frequency_hz < light.frequency_hz < 10.0
    assert 0.0 < heavy.damping < 1.0


def test_shaped_plan_keeps_the_limits_and_straight_lines(task):
    ruckig, shaped = plan(task, Method.RUCKIG), plan(task, Method.SHAPED)
    assert shaped.trajectory.duration > ruckig.trajectory.duration  # each segment longer by its shaper
    run = simulate(task, shaped)
    assert run.passed, [c for c in run.checks if not c.passed]
    robot, traj = task.robot, shaped.trajectory
    moving = [seg for seg in task.segments if seg.kind.value != "dwell"]
    for seg, visit in zip(moving, traj.visits[1:]):
        if seg.kind.value != "line":
            continue
        end = task.waypoints[seg.end].position
        window = (traj.t > visit.time - 0.3) & (traj.t <= visit.time)
        tips = np.array([robot.tip_position(q) for q in traj.q[window][::10]])
        assert np.abs(tips[:, :2] - end[:2]).max() < 1e-3, seg.name
