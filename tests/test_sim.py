"""The closed-loop simulator: physics, controller behaviour, saturation, scenarios, CLI."""

import dataclasses
import json

import numpy as np
import pytest
from conftest import TASK, random_state, run_cli

from biorob_ocp import Method, plan
from biorob_ocp.common.compile import ROWS_PER_CALL
from biorob_ocp.common.config import SimulationSettings
from biorob_ocp.common.files import PlannedMotion, trajectory_columns, write_csv
from biorob_ocp.sim import closed_loop_step, get_scenario, simulate, simulation_metrics
from biorob_ocp.sim.controller import lqr_gains
from biorob_ocp.sim.simulator import rollout

POSE = np.array([0.3, 0.8, -1.3, -0.9])
SETPOINT_COLUMNS, RUN_COLUMNS = 61, 25  # the step's inputs r and p; p ends with the 10 plant factors and
# the damping's bound
# the paper's controller: eq 15, gravity compensation, no integral, no disturbance observer
PAPER = {
    "setpoint": "steady-state",
    "feedforward": False,
    "observer_hz": 0.0,
    "lqr": {"integral": 0.0},
    "damping": {"bound": 0.0},
}


def hold(robot, q, seconds, payload=0.0, dt=1e-3):
    """A motion that holds q (the controller computes its eq 15 set-point)."""
    t = np.arange(int(seconds / dt) + 1) * dt
    count = t.size
    theta = robot.equilibrium_motor_angles(q, payload)
    return PlannedMotion(
        t,
        np.tile(q, (count, 1)),
        np.zeros((count, 4)),
        np.tile(theta, (count, 1)),
        np.zeros((count, 4)),
        np.zeros((count, 4)),
        np.full(count, payload),
    )


def pulse_scenario(joint, torque=3.0, start=0.2, end=0.3):
    return get_scenario("nominal").model_copy(
        update={
            "pulses": [
                get_scenario("disturbance")
                .pulses[0]
                .model_copy(update={"joint": joint, "torque": torque, "start": start, "end": end})
            ]
        }
    )


def test_energy_conserved_with_controller_and_friction_off(robot, rng):
    zero = np.zeros(4)
    # an ideal drive (no voltage limit to brake a fast rotor through its back-EMF)
    free = dataclasses.replace(
        robot, joint_friction=zero, gear_friction=zero, rotor_friction=zero, supply_voltage=1e9, max_current=1e9
    )
    step = closed_loop_step(free, 1e-3, 4, 0.0)
    x0 = random_state(free, rng)
    s0 = np.concatenate([x0, x0[:4], x0[8:12], np.zeros(8)])
    setpoints = np.zeros((2000, SETPOINT_COLUMNS))  # no gains, no feed-forward
    run = np.zeros((2000, RUN_COLUMNS))  # no external torque, no noise
    run[:, -11:-1] = 1.0  # the plant factors: the model itself
    states, outputs = rollout(step, s0, setpoints, run)
    assert np.all(outputs[:, :16] == 0.0)  # torques (applied, commanded, the drive's) and disturbance
    np.testing.assert_array_equal(outputs[:, 16:], np.hstack([states[:, :4], states[:, 8:12]]))  # ideal encoders
    energy = np.array([free.energy(x) for x in states[::20, :16]])
    assert np.abs(energy - energy[0]).max() / abs(energy[0]) < 1e-6
    assert np.ptp(states[:, :4], axis=0).max() > 0.1  # it really moved


def test_simulator_agrees_with_pinocchio_aba_integration(task):
    """The compiled closed loop, replayed: the applied torques through an RK4 on Pinocchio's ABA."""
    robot = task.robot
    settings = task.config.simulation
    sim = simulate(robot, plan(task, Method.FILTERED_CUBIC).motion, settings, get_scenario("disturbance"))
    dt, sub = 1.0 / settings.rate_hz, settings.substeps
    h = dt / sub
    x = sim.x[0].copy()
    for k in range(2500):
        tau, ext, payload = sim.tau_m[k], sim.tau_ext[k], sim.payload[k]
        for _ in range(sub):
            k1 = robot.xdot(x, tau, ext, payload)
            k2 = robot.xdot(x + 0.5 * h * k1, tau, ext, payload)
            k3 = robot.xdot(x + 0.5 * h * k2, tau, ext, payload)
            k4 = robot.xdot(x + h * k3, tau, ext, payload)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        np.testing.assert_allclose(x, sim.x[k + 1], atol=1e-8)


def test_eq15_setpoint_holds_a_pose_with_zero_steady_state_error(robot):
    settings = SimulationSettings(hold_time=0.1, **PAPER)
    for payload in (0.0, 1.0):
        sim = simulate(robot, hold(robot, POSE, 10.0, payload), settings, pulse_scenario(2))
        error = np.abs(sim.q - POSE)
        assert error[300:400].max() > 1e-2  # the pulse pushed the arm away
        assert error[-200:].max() < 1e-5  # and the controller brings it back (slowest mode ~1/s)


def _decay_rate(t, error, early=(0.3, 0.8), late=(1.3, 1.8)):
    """Decay rate [1/s] of the error envelope: the log-ratio of its peaks in two windows."""

    def peak(window):
        return np.abs(error[(t >= window[0]) & (t < window[1])]).max()

    return np.log(peak(early) / peak(late)) / (late[0] - early[0])


def test_full_state_feedback_damps_what_motor_only_leaves_ringing(robot):
    """Fig. 9: after a torque pulse on the shoulder, joint feedback damps the link oscillation."""
    rates = {}
    for controller in ("full-state", "motor-only"):
        settings = SimulationSettings(controller=controller, hold_time=0.1, **PAPER)
        sim = simulate(robot, hold(robot, POSE, 3.0), settings, pulse_scenario(2, torque=2.0, end=0.25))
        rates[controller] = _decay_rate(sim.t, sim.q[:, 1] - POSE[1])
    assert rates["full-state"] > 3 * rates["motor-only"]
    assert rates["motor-only"] < 1.0  # motor-only: the link rings for seconds


def test_the_bounded_damping_survives_a_push_the_damped_gains_alone_do_not(robot):
    """A 3 Nm push on the shoulder (0.1 s) of the arm held with 0.5 kg: the default controller is
    back out of saturation and within 5 mrad; the damped gains without their bound stay saturated."""
    for bound, recovers in ((5.0, True), (1e9, False)):
        settings = SimulationSettings(hold_time=0.1, damping={"bound": bound})
        sim = simulate(robot, hold(robot, POSE, 2.0, 0.5), settings, pulse_scenario(2, torque=3.0, end=0.3))
        saturated = np.any(np.abs(sim.tau_cmd - sim.tau_m) > 1e-9, axis=1)[-500:].mean()
        error = np.abs(sim.q - POSE)[-200:].max()
        if recovers:
            assert saturated == 0.0 and error < 5e-3
        else:
            assert saturated > 0.9 and error > 0.1


def test_the_damping_lands_the_minimum_time_plan_on_a_heavier_payload(task):
    """The nominal min-time plan with the payload 20 % heavier than planned: the damped controller
    releases within the waypoint tolerance, the base gains alone miss it."""
    from biorob_ocp.common.config import ScenarioConfig
    from biorob_ocp.planning.planner import plan_summary
    from biorob_ocp.sim.simulator import tracking
    from biorob_ocp.verification.monte_carlo import evaluate

    optimal = plan(task, Method.OPTIMAL, verified=False)
    tolerance = task.config.verification.waypoint_tolerance_mm
    errors = {}
    for bound in (5.0, 0.0):
        variant = task.variant(simulation={"damping": {"bound": bound}})
        prepared = tracking(variant.robot, optimal.motion, variant.config.simulation)
        [result] = evaluate(
            variant, optimal.motion, prepared, plan_summary(variant, optimal), [(0, ScenarioConfig(payload_factor=1.2))]
        )
        errors[bound] = result.figures["place_error_mm"]
    assert errors[5.0] < tolerance < errors[0.0]


def test_saturation_respects_torque_voltage_and_current(robot):
    settings = SimulationSettings(hold_time=0.1, **PAPER)
    far = POSE + np.array([1.5, 0.6, 0.8, 0.8])
    motion = hold(robot, far, 2.0)
    motion = dataclasses.replace(motion, q=np.vstack([POSE, motion.q[1:]]))  # a step: far beyond the drive
    sim = simulate(robot, motion, settings, get_scenario("nominal"))
    metrics = simulation_metrics(robot, sim, 1.0)
    assert metrics["saturation_share"] > 0.05
    dtheta = sim.x[:, 12:]
    lower, upper = robot.drive_limits(1.0).torque_range(dtheta)
    assert np.all(sim.tau_m <= upper + 1e-9) and np.all(sim.tau_m >= lower - 1e-9)
    assert np.abs(sim.tau_m).max() <= robot.max_torque + 1e-9
    assert np.abs(robot.motor_current(sim.tau_m)).max() <= robot.max_current + 1e-9
    # the voltage limit binds where the drive must push against the back-EMF
    assert np.abs(robot.motor_voltage(sim.tau_m, dtheta)).max() <= robot.supply_voltage + 1e-9


def test_disturbance_scenario_returns_to_the_trajectory(task):
    settings = task.config.simulation
    motion = plan(task, Method.FILTERED_CUBIC).motion
    nominal = simulate(task.robot, motion, settings, get_scenario("nominal"))
    pushed = simulate(task.robot, motion, settings, get_scenario("disturbance"))
    during = (pushed.t > 0.9) & (pushed.t < 1.3)
    gap = np.abs(pushed.q - nominal.q).max(axis=1)
    assert gap[during].max() > 0.05
    assert gap[-100:].max() < 1e-4


def test_batched_lqr_matches_scipy(rng):
    from scipy.linalg import solve_continuous_are

    a = rng.normal(size=(3, 4, 4))
    b = rng.normal(size=(3, 4, 1))
    q = np.diag([10.0, 1.0, 5.0, 0.5])
    gains = lqr_gains(a, b, q, 2.0)
    for i in range(3):
        p = solve_continuous_are(a[i], b[i], q, np.array([[2.0]]))
        np.testing.assert_allclose(gains[i], (b[i].T @ p).ravel() / 2.0, rtol=1e-8)


def test_simulate_cli_writes_csv_and_metrics(tmp_path):
    result = run_cli("simulate", TASK, "--method", "filtered-cubic", "--scenario", "disturbance", "--out", tmp_path)
    assert result.returncode == 0, result.stderr
    folder = tmp_path / "filtered-cubic" / "disturbance"
    header = (folder / "simulation.csv").read_text().splitlines()[0].split(",")
    for name in ("t", "q1", "dtheta4", "tau_m2", "tau_ext2", "payload_kg", "q_d3", "theta_d4"):
        assert name in header
    data = np.loadtxt(folder / "simulation.csv", delimiter=",", skiprows=1)
    col = {name: data[:, i] for i, name in enumerate(header)}
    pulse = (col["t"] >= 0.9) & (col["t"] < 1.1)
    assert np.all(col["tau_ext2"][pulse] == 5.0) and np.all(col["tau_ext2"][~pulse] == 0.0)
    metrics = json.loads((folder / "metrics.json").read_text())
    # one figure recomputed from the CSV: the RMS joint error
    error = np.column_stack([col[f"q{i}"] - col[f"q_d{i}"] for i in range(1, 5)])
    assert metrics["rms_joint_error_rad"] == pytest.approx(np.sqrt(np.mean(error**2)), rel=1e-6)
    for key in (
        "max_tip_error_mm",
        "overshoot_rad",
        "residual_oscillation_mm",
        "settle_time_s",
        "peak_voltage_v",
        "peak_current_a",
        "saturation_share",
        "electrical_energy_j",
    ):
        assert key in metrics


def test_simulating_a_trajectory_csv_equals_simulating_the_plan(tmp_path):
    assert run_cli("plan", TASK, "--method", "filtered-cubic", "--out", tmp_path).returncode == 0
    csv = tmp_path / "filtered-cubic" / "trajectory.csv"
    from_csv = run_cli("simulate", TASK, "--trajectory", csv, "--out", tmp_path / "a")
    from_plan = run_cli("simulate", TASK, "--method", "filtered-cubic", "--out", tmp_path / "b")
    assert from_csv.returncode == 0 and from_plan.returncode == 0
    a = json.loads((tmp_path / "a" / "trajectory" / "nominal" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "filtered-cubic" / "nominal" / "metrics.json").read_text())
    assert a["max_tip_error_mm"] == pytest.approx(b["max_tip_error_mm"], rel=1e-6)


def _write_trajectory(path, columns, rows):
    write_csv(path, columns, np.asarray(rows, dtype=float))


@pytest.mark.parametrize(
    "damage, words",
    [
        ("drop_column", "column missing"),
        ("time_backwards", "not strictly increasing"),
        ("nan", "not a number"),
    ],
)
def test_bad_trajectory_csv_is_exit_2(tmp_path, robot, damage, words):
    columns = trajectory_columns(4)
    motion = hold(robot, POSE, 0.05)
    rows = motion.table()
    if damage == "drop_column":
        columns, rows = columns[:3] + columns[4:], np.delete(rows, 3, axis=1)
    elif damage == "time_backwards":
        rows[5, 0] = rows[3, 0]
    else:
        rows[7, 6] = np.nan
    path = tmp_path / "bad.csv"
    _write_trajectory(path, columns, rows)
    result = run_cli("simulate", TASK, "--trajectory", path, "--out", tmp_path / "out")
    assert result.returncode == 2
    line = result.stderr.strip()
    assert "\n" not in line and line.startswith(f"error: {path}: ") and words in line
    assert not (tmp_path / "out").exists()


def test_unknown_scenario_is_exit_2(tmp_path):
    result = run_cli("simulate", TASK, "--scenario", "earthquake", "--out", tmp_path)
    assert result.returncode == 2 and "unknown scenario 'earthquake'" in result.stderr
    assert "nominal, disturbance, model-error, payload-error" in result.stderr


def test_diverging_simulation_is_flagged_with_a_partial_result(tmp_path, robot):
    """A trajectory that drives joint 1 far past its limit: stopped, flagged, exit 1, no traceback."""
    motion = hold(robot, POSE, 3.0)
    target = motion.q.copy()
    target[:, 0] = np.linspace(POSE[0], 6.0, len(target))
    theta = motion.theta.copy()
    theta[:, 0] = target[:, 0]  # joint 1 carries no gravity: its motor follows it one to one
    motion = dataclasses.replace(motion, q=target, theta=theta)
    path = tmp_path / "wild.csv"
    _write_trajectory(path, trajectory_columns(4), motion.table())
    result = run_cli("simulate", TASK, "--trajectory", path, "--out", tmp_path / "out")
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "diverged" in result.stderr and "joint 1" in result.stderr
    folder = tmp_path / "out" / "trajectory" / "nominal"
    metrics = json.loads((folder / "metrics.json").read_text())
    assert "joint 1" in metrics["diverged"]
    rows = len((folder / "simulation.csv").read_text().splitlines()) - 1
    assert 0 < rows < len(motion.t)


def test_the_divergence_check_finds_the_first_bad_step(robot):
    """The run stops at the first step whose state is not finite or whose joint is past its limit
    by more than the margin, and a run that stays inside passes whole."""
    from biorob_ocp.sim.simulator import _divergence

    x = np.tile(np.concatenate([POSE, np.zeros(12)]), (50, 1))
    assert _divergence(robot, x, 0.5) == (50, "")
    x[30, 2], x[40:, 5] = robot.q_upper[2] + 0.6, np.nan
    assert _divergence(robot, x, 0.5)[0] == 30 and "joint 3" in _divergence(robot, x, 0.5)[1]
    assert _divergence(robot, x, 0.7) == (40, "the state is not finite at step 40")


def test_plant_ode_equals_the_aba_of_a_perturbed_robot(robot, rng):
    """Oracle: the simulator's parametrised plant (one compiled step for every sampled plant)
    against Pinocchio's ABA on a robot whose masses, springs and frictions were changed."""
    from biorob_ocp.robot.springs import CubicSpring

    mass, stiffness, friction = rng.uniform(0.7, 1.3, 4), rng.uniform(0.8, 1.2, 4), rng.uniform(0.5, 2.0)
    springs = tuple(CubicSpring(s.k1 * f, s.k3 * f) for s, f in zip(robot.springs, stiffness))
    perturbed = dataclasses.replace(
        robot,
        link_mass=robot.link_mass * mass,
        link_inertia=robot.link_inertia * mass[:, None, None],
        springs=springs,
        joint_friction=robot.joint_friction * friction,
        gear_friction=robot.gear_friction * friction,
        rotor_friction=robot.rotor_friction * friction,
    )
    factors = np.concatenate([mass, stiffness, [friction]])
    for _ in range(5):
        x, tau = random_state(robot, rng), rng.normal(size=4)
        expected = perturbed.xdot(x, tau, None, 0.4)
        np.testing.assert_allclose(
            np.array(robot.symbolic.plant_ode(x, tau, 0, 0.4, factors)).ravel(), expected, rtol=1e-9, atol=1e-9
        )


@pytest.mark.parametrize("count", [1, ROWS_PER_CALL, ROWS_PER_CALL + 1])
def test_the_compiled_tip_map_equals_pinocchio_forward_kinematics(robot, rng, count):
    """Across the chunk boundary (the last chunk is padded), each row is the tip of its own angles."""
    q = rng.uniform(robot.q_lower, robot.q_upper, (count, robot.n))
    tips = robot.tip_positions(q)
    rows = rng.choice(count, size=min(count, 50), replace=False)
    expected = np.array([robot.tip_position(q[k]) for k in rows])
    assert tips.shape == (count, 3)
    np.testing.assert_allclose(tips[rows], expected, atol=1e-12)


def test_a_run_carries_its_tip_and_its_reference_tip_step_by_step(robot):
    """A run cut short by divergence keeps its tip and its reference's tip aligned with its states."""
    motion = hold(robot, POSE, 3.0)
    target = motion.q.copy()
    target[:, 0] = np.linspace(POSE[0], 6.0, len(target))
    motion = dataclasses.replace(motion, q=target)
    sim = simulate(robot, motion, SimulationSettings(hold_time=0.1), get_scenario("nominal"))
    assert sim.diverged and 0 < len(sim.t) < len(motion.t)
    assert sim.tip.shape == sim.reference_tip.shape == (len(sim.t), 3)
    for k in (0, len(sim.t) // 2, len(sim.t) - 1):
        np.testing.assert_allclose(sim.tip[k], robot.tip_position(sim.q[k]), atol=1e-12)
        np.testing.assert_allclose(sim.reference_tip[k], robot.tip_position(sim.reference.q[k]), atol=1e-12)
