"""Tasks, IK, the filtered-cubic baseline and the inverse model (eqs 13-15)."""

import json

import numpy as np
import pytest
from conftest import TASK, run_cli, run_cli_on_variant
from scipy.optimize import least_squares

from biorob_ocp.robot.inverse import motor_reference
from biorob_ocp.task.definition import SegmentKind
from biorob_ocp.task.kinematics import DifferentialIK, UnreachableError, solve_ik
from biorob_ocp.timing.filtered_cubic import filtered_cubic, knots_from_speed_rule, piecewise_cubic
from biorob_ocp.timing.filters import filter_derivatives


@pytest.fixture(scope="module")
def baseline(task):
    return filtered_cubic(task)


def _best_pose_error(robot, target, pitch, rng, starts=8) -> float:
    """An independent search for a pose: bounded least squares on the tip position and pitch from
    random starts inside the joint limits; the smallest residual found [m, rad]."""

    def residual(q):
        return np.append(robot.tip_position(q) - target, robot.tip_pitch(q) - pitch)

    best = np.inf
    for _ in range(starts):
        q0 = rng.uniform(robot.q_lower, robot.q_upper)
        fit = least_squares(residual, q0, bounds=(robot.q_lower, robot.q_upper), xtol=1e-12, ftol=1e-12)
        best = min(best, float(np.linalg.norm(fit.fun)))
    return best


def test_fk_of_ik_over_the_workspace(robot):
    """Every grid point IK solves is exact and within the limits; every point it refuses is
    unreachable by an independent search too."""
    ik = DifferentialIK(robot)
    q_ref = np.array([0.0, 1.2, -1.6, -1.0])
    rng = np.random.default_rng(5)
    solved, refused = 0, 0
    for x in np.linspace(0.2, 0.6, 5):
        for y in np.linspace(-0.4, 0.4, 5):
            for z in np.linspace(0.02, 0.35, 4):
                for pitch in (-np.pi / 2, -1.0):
                    try:
                        q = solve_ik(robot, [x, y, z], pitch, q_ref, ik=ik)
                    except UnreachableError:
                        refused += 1
                        assert _best_pose_error(robot, np.array([x, y, z]), pitch, rng) > 1e-4, (x, y, z, pitch)
                        continue
                    solved += 1
                    assert np.linalg.norm(robot.tip_position(q) - [x, y, z]) < 1e-6
                    assert abs(robot.tip_pitch(q) - pitch) < 1e-6
                    assert np.all(q >= robot.q_lower) and np.all(q <= robot.q_upper)
    assert solved + refused == 200 and solved >= 150  # most of this grid is reachable


def _line_deviation(robot, joint_samples, a, b):
    tips = np.array([robot.tip_position(q) for q in joint_samples])
    d = (b - a) / np.linalg.norm(b - a)
    v = tips - a
    return np.linalg.norm(v - np.outer(v @ d, d), axis=1).max()


def test_straight_segments_stay_on_their_line(task):
    robot = task.robot
    pieces, _, _ = knots_from_speed_rule(task)
    moves = [seg for seg in task.segments if seg.kind is not SegmentKind.DWELL]
    assert len(task.line_segments()) == 4
    for seg, piece in zip(moves, pieces):
        if seg.kind is not SegmentKind.LINE:
            continue
        a, b = task.waypoints[seg.start].position, task.waypoints[seg.end].position
        assert np.allclose(b - a, [0, 0, b[2] - a[2]]), "approach segments are vertical"
        assert _line_deviation(robot, seg.samples, a, b) < 0.5e-3
        t = np.linspace(piece.t[0], piece.t[-1], 400)
        assert _line_deviation(robot, piecewise_cubic([piece], t)[0], a, b) < 0.5e-3


def test_cubic_passes_through_its_waypoints(task):
    pieces, _, _ = knots_from_speed_rule(task)
    for piece in pieces:
        values = piecewise_cubic([piece], piece.t)
        np.testing.assert_allclose(values[0], piece.q, atol=1e-12)
        np.testing.assert_allclose(values[1][[0, -1]], 0.0, atol=1e-12)  # at rest at both ends


def test_filter_keeps_held_waypoint_and_smooths_corner(task, baseline):
    dt = task.config.sample_time
    pieces, visits, dwells = knots_from_speed_rule(task)
    raw = piecewise_cubic(pieces, baseline.t)
    # the pick is held during the grasp dwell: the filtered trajectory reaches it
    start, length = dwells[0][:2]
    held = (baseline.t > start + 0.8 * length) & (baseline.t < start + length)
    pick_q = task.waypoints["pick"].q
    assert np.abs(baseline.q[held] - pick_q).max() < 1e-5
    # the corner above the pick (end of one move, start of the next) has a smaller peak acceleration
    corner = next(v.time for v in visits if v.name == "above_pick")
    near = np.abs(baseline.t - corner) < 0.2
    assert np.abs(baseline.ddq[near]).max() < 0.9 * np.abs(raw[2][near]).max()
    # each derivative channel is the derivative of the one before (finite differences agree; the
    # fourth derivative jumps where a move ends, so it is compared away from those few samples)
    for k in range(4):
        fd = np.gradient(baseline.derivatives[k], dt, axis=0)[5:-5]
        error = np.abs(fd - baseline.derivatives[k + 1][5:-5]).max(axis=1)
        scale = np.abs(baseline.derivatives[k + 1]).max()
        assert np.quantile(error, 0.99) < 1e-2 * scale, k


def test_filter_removes_a_step_slowly():
    """Two cascaded first-order filters: the unit-step response is 1 - (1 + t/T) e^(-t/T)."""
    dt, tc = 1e-4, 0.05
    t = np.arange(0, 0.5, dt)
    step = np.zeros((4, t.size, 1))
    step[0, 1:] = 1.0
    out = filter_derivatives(step, (tc, tc), dt)[0, :, 0]
    np.testing.assert_allclose(out, 1 - (1 + t / tc) * np.exp(-t / tc), atol=2e-3)


def test_inverse_model_reproduces_the_joint_trajectory(task):
    """Eq 13's theta_d and eq 14's torque, fed to the plant ODE from the right initial state,
    reproduce q_d. The open-loop arm is unstable (the motors only push torque), so this runs over
    the first move (home to above the pick), with RK4 taking the torque at its stage times."""
    robot = task.robot
    fine = task.variant(sample_time=5e-4)
    traj = filtered_cubic(fine)
    ref = motor_reference(robot, traj)
    first_move_end = knots_from_speed_rule(fine)[0][0].t[-1]
    steps = int(round(first_move_end / (2 * traj.dt))) - 1  # stop short of the next move
    dt = 2 * traj.dt
    x = np.concatenate([traj.q[0], traj.dq[0], ref.theta[0], ref.dtheta[0]])
    worst = np.zeros(2)
    for i in range(0, 2 * steps, 2):
        tau0, tau_mid, tau1 = ref.tau_m[i], ref.tau_m[i + 1], ref.tau_m[i + 2]
        k1 = robot.xdot(x, tau0)
        k2 = robot.xdot(x + 0.5 * dt * k1, tau_mid)
        k3 = robot.xdot(x + 0.5 * dt * k2, tau_mid)
        k4 = robot.xdot(x + dt * k3, tau1)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        worst = np.maximum(worst, [np.abs(x[:4] - traj.q[i + 2]).max(), np.abs(x[8:12] - ref.theta[i + 2]).max()])
    assert np.abs(traj.q[2 * steps] - traj.q[0]).max() > 0.4  # the arm really moved
    assert worst[0] < 1e-8 and worst[1] < 1e-8


def test_steady_state_reference_is_eq15(task, baseline):
    robot = task.robot
    ref = motor_reference(robot, baseline, steady_state=True)
    for i in (0, 1000, 3000):
        q, payload = baseline.q[i], baseline.payload[0, i]
        np.testing.assert_allclose(ref.theta[i], robot.equilibrium_motor_angles(q, payload), atol=1e-12)


def test_plan_filtered_cubic_writes_the_contract(tmp_path):
    result = run_cli("plan", TASK, "--method", "filtered-cubic", "--out", tmp_path)
    assert result.returncode == 0, result.stderr
    folder = tmp_path / "filtered-cubic"
    header = (folder / "trajectory.csv").read_text().splitlines()[0].split(",")
    expected = ["t"] + [f"{p}{i}" for p in ("q", "dq", "theta", "dtheta", "tau_m") for i in range(1, 5)]
    assert header == expected + ["payload_kg"]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["method"] == "filtered-cubic" and summary["status"] == "success"
    names = [w["name"] for w in summary["waypoints"]]
    assert names == ["home", "above_pick", "pick", "above_pick", "above_place", "place", "above_place", "home"]
    times = [w["time_s"] for w in summary["waypoints"]]
    assert times == sorted(times) and times[-1] <= summary["duration_s"]
    data = np.loadtxt(folder / "trajectory.csv", delimiter=",", skiprows=1)
    assert data[-1, 0] == pytest.approx(summary["duration_s"])
    assert data[:, -1].max() == pytest.approx(0.5)  # the payload is carried between pick and place
    # reproducible: the same config gives the same trajectory, byte for byte
    again = run_cli("plan", TASK, "--method", "filtered-cubic", "--out", tmp_path / "again")
    assert again.returncode == 0
    assert (tmp_path / "again" / "filtered-cubic" / "trajectory.csv").read_bytes() == (
        folder / "trajectory.csv"
    ).read_bytes()


@pytest.mark.parametrize(
    "edit, field, words",
    [
        (("payload_kg: 0.5", "paylod_kg: 0.5"), "paylod_kg", "did you mean 'payload_kg'"),
        (("position: [0.45, -0.25, 0.05]", "position: [0.95, -0.25, 0.05]"), "pick.position", "outside the workspace"),
        (("position: [0.45, 0.25, 0.05]", "position: [0.45, 0.25, -0.05]"), "place.position", "below the table"),
        (("home: [0.0, 1.2, -1.6, -1.0]", "home: [0.0, 3.5, -1.6, -1.0]"), "home[1]", "outside the joint limits"),
        (("home: [0.0, 1.2, -1.6, -1.0]", "home: [0.0, 1.2, -1.6]"), "home", "expected 4 joint angles"),
        (("robot: robots/biorob_x4.yaml", "robot: robots/nope.yaml"), "robot", "no robot config"),
        (("payload_kg: 0.5", "payload_kg: .inf"), "payload_kg", "; use a finite number"),
        (("home: [0.0, 1.2, -1.6, -1.0]", "home: [.nan, 1.2, -1.6, -1.0]"), "home[0]", "; use a finite number"),
        (
            ("place: {position: [0.45, 0.25, 0.05]", "place: {position: [0.45, -0.25, 0.05]"),
            "place.position",
            "nothing to carry; move it away",
        ),
        (("dwell: {pick: 0.6, place: 0.6}", "dwell: [0.6, 0.6]"), "dwell", "; write it as a mapping"),
    ],
)
def test_bad_task_is_one_line_exit_2_and_writes_nothing(tmp_path, edit, field, words):
    text = TASK.read_text()
    assert edit[0] in text
    result, bad = run_cli_on_variant(
        text.replace(edit[0], edit[1], 1),
        tmp_path.name,
        "plan",
        "--method",
        "filtered-cubic",
        "--out",
        tmp_path / "out",
    )
    assert result.returncode == 2, result.stderr
    line = result.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert line.startswith(f"error: {bad}: {field}: ") and words in line
    assert not (tmp_path / "out").exists()


def test_a_binary_task_file_is_refused_in_one_line(tmp_path):
    binary = tmp_path / "task.yaml"
    binary.write_bytes(bytes(range(256)))
    result = run_cli("plan", binary, "--out", tmp_path / "out")
    assert result.returncode == 2
    assert result.stderr.strip() == f"error: {binary}: <file>: not a text file; give the YAML config file"
