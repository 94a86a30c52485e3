"""Ruckig and TOPPRA along the task's path: limits on a fine grid, durations, waypoints, errors."""

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT, run_cli

from biorob_ocp import Method, plan
from biorob_ocp.task.definition import SegmentKind, load_task
from biorob_ocp.timing.path_timing import joint_limits

TASKS = ["pick_place.yaml", "long_transfer.yaml", "heavy_payload.yaml"]


@pytest.fixture(scope="module", params=TASKS)
def planned(request):
    task = load_task(ROOT / "configs" / request.param)
    return task, {m: plan(task, m) for m in (Method.FILTERED_CUBIC, Method.RUCKIG, Method.TOPPRA)}


def _segment_windows(task, traj):
    """(segment, sample mask) for each moving segment, from the plan's visit times (the unsmoothed
    ends of the moves: the visit times less the smoothing lag)."""
    moving = [s for s in task.segments if s.kind is not SegmentKind.DWELL]
    lag = sum(task.config.retiming.time_constants)
    times = [max(v.time - lag, 0.0) for v in traj.visits]
    return [(seg, (traj.t >= t0) & (traj.t <= t1)) for seg, t0, t1 in zip(moving, times[:-1], times[1:])]


def _independent_motor_torque(robot, q, dq, ddq, payload):
    """Rigid-equivalent motor torque from Pinocchio's RNEA, written out here on its own."""
    model, data = robot.pin_model(payload)
    link = pin.rnea(model, data, q, dq, ddq) + robot.joint_friction * dq
    coupled = np.eye(robot.n) + robot.coupling
    return (
        np.linalg.solve(coupled.T, link) + robot.motor_inertia * (coupled @ ddq) + robot.motor_damping * (coupled @ dq)
    )


@pytest.mark.parametrize("method", [Method.RUCKIG, Method.TOPPRA])
def test_limits_hold_on_the_sample_grid(planned, method):
    task, plans = planned
    traj = plans[method].trajectory
    robot = task.robot
    memory = 10 * max(task.config.retiming.time_constants)  # the smoothing filter's memory [s]
    for seg, window in _segment_windows(task, traj):
        # away from the segment's start, where the filter still remembers the previous segment
        window = window & (traj.t > traj.t[window][0] + memory)
        limits = joint_limits(task, seg)
        assert np.all(np.abs(traj.dq[window]) <= limits.velocity * (1 + 1e-6))
        assert np.all(np.abs(traj.ddq[window]) <= limits.acceleration * (1 + 1e-6))
        if method is Method.RUCKIG:
            assert np.all(np.abs(traj.derivatives[3][window]) <= limits.jerk * (1 + 1e-6))
    if method is Method.TOPPRA:
        torque = np.array(
            [
                _independent_motor_torque(robot, traj.q[k], traj.dq[k], traj.ddq[k], traj.payload[0, k])
                for k in range(0, len(traj.t), 2)
            ]
        )
        assert np.abs(torque).max() <= robot.max_torque * 1.01  # the smoothing filter may add a hair


def test_toppra_is_fastest_on_the_same_path(planned):
    _, plans = planned
    duration = {m: p.trajectory.duration for m, p in plans.items()}
    assert duration[Method.TOPPRA] <= duration[Method.RUCKIG] <= duration[Method.FILTERED_CUBIC]


def test_ruckig_reaches_its_waypoints(planned):
    task, plans = planned
    traj = plans[Method.RUCKIG].trajectory
    for visit in traj.visits:
        near = np.abs(traj.t - visit.time) < 0.1
        tips = np.array([task.robot.tip_position(q) for q in traj.q[near]])
        assert np.linalg.norm(tips - visit.position, axis=1).min() < 1e-3, visit.name


@pytest.mark.parametrize("method", [Method.RUCKIG, Method.TOPPRA])
def test_lines_stay_straight(planned, method):
    task, plans = planned
    traj = plans[method].trajectory
    robot = task.robot
    memory = 10 * max(task.config.retiming.time_constants)
    for seg, window in _segment_windows(task, traj):
        if seg.kind is SegmentKind.LINE:
            # after the corner, where the smoothing filter still remembers the previous move
            window = window & (traj.t > traj.t[window][0] + memory)
            a, b = task.waypoints[seg.start].position, task.waypoints[seg.end].position
            tips = np.array([robot.tip_position(q) for q in traj.q[window][::10]])
            d = (b - a) / np.linalg.norm(b - a)
            offset = tips - a
            assert np.linalg.norm(offset - np.outer(offset @ d, d), axis=1).max() < 0.5e-3


@pytest.mark.parametrize("method", ["ruckig", "toppra"])
def test_plan_cli_ruckig_toppra(tmp_path, method):
    result = run_cli("plan", ROOT / "configs" / "pick_place.yaml", "--method", method, "--out", tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / method / "trajectory.csv").exists() and (tmp_path / method / "summary.json").exists()


@pytest.mark.parametrize("method", ["filtered-cubic", "ruckig", "toppra"])
@pytest.mark.parametrize(
    "edit, words",
    [
        (("payload_kg: 0.5", "payload_kg: 2.5"), "motor torque joint 2"),
        (("speed_rule:", "limits: {velocity: [0.0, 1.0, 1.0, 1.0]}\nspeed_rule:"), "velocity limit joint 1"),
    ],
)
def test_infeasible_limits_exit_3(tmp_path, method, edit, words):
    text = (ROOT / "configs" / "pick_place.yaml").read_text()
    assert edit[0] in text
    bad = ROOT / "configs" / f".infeasible_{tmp_path.name}.yaml"
    bad.write_text(text.replace(edit[0], edit[1], 1))
    try:
        result = run_cli("plan", bad, "--method", method, "--out", tmp_path / "out")
    finally:
        bad.unlink()
    if method == "filtered-cubic" and "velocity" in words:
        assert result.returncode == 0  # the baseline follows its speed rule, not the limits
        return
    assert result.returncode == 3, result.stderr
    line = result.stderr.strip()
    assert "\n" not in line and line.startswith("error: infeasible: ") and words in line
    assert not (tmp_path / "out").exists()
