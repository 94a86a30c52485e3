"""The point-to-point problem: one joint move through the same OCP core and every solver,
the CLI on a ``move:`` task, and its bad input."""

import json

import numpy as np
import pytest
import yaml
from conftest import ROOT, run_cli, run_cli_on_variant

from biorob_ocp import Method, load_task, plan
from biorob_ocp.ocp import Move, build_ocp
from biorob_ocp.problems import PointToPoint, problem_for

P2P = ROOT / "configs" / "point_to_point.yaml"


@pytest.fixture(scope="module")
def p2p():
    return load_task(P2P)


def edited(edit) -> str:
    raw = yaml.safe_load(P2P.read_text())
    edit(raw)
    return yaml.safe_dump(raw)


def test_the_schedule_is_one_move_between_rests_at_the_payloads_equilibrium(p2p):
    problem = problem_for(p2p)
    assert isinstance(problem, PointToPoint)
    (move,) = problem.schedule()
    assert isinstance(move, Move) and [s.name for s in move.segments] == ["move"]
    robot = p2p.robot
    for x, name in ((move.x_start, "start"), (move.x_end, "goal")):
        q, dq, theta, dtheta = np.split(x, 4)
        np.testing.assert_allclose(q, p2p.waypoints[name].q)
        assert not dq.any() and not dtheta.any()
        # static equilibrium: the springs carry gravity with the payload (eq 15)
        tau_e = robot.spring_torque(robot.deflection(q, theta))
        np.testing.assert_allclose(robot.spring_torque_on_links(tau_e), robot.gravity(q, 0.5), atol=1e-9)
    built = build_ocp(problem, move, [1.0])
    assert [c.name for c in built.constraints][-1] == "tip above the table (move)"


def test_ipopt_fatrop_and_sqp_agree_on_the_same_problem(p2p):
    """Oracle: one problem, three solvers and two layouts; min time (IPOPT, FATROP) and min
    effort over the same fixed duration (IPOPT, SQP-OSQP)."""
    durations, effort = {}, {}
    for solver in ("ipopt", "fatrop"):
        result = plan(p2p.variant(optimal={"intervals_per_phase": 40, "solver": solver}), Method.OPTIMAL)
        durations[solver] = result.trajectory.duration
    assert durations["fatrop"] == pytest.approx(durations["ipopt"], abs=1e-4)
    for solver in ("ipopt", "sqp"):
        result = plan(
            p2p.variant(optimal={"intervals_per_phase": 40, "solver": solver, "objective": "min-effort"}),
            Method.OPTIMAL,
        )
        effort[solver] = result.report.objective
    assert effort["sqp"] == pytest.approx(effort["ipopt"], rel=1e-5)


def test_min_time_move_is_faster_than_toppra_and_ends_at_rest(p2p):
    optimal = plan(p2p, Method.OPTIMAL)
    assert optimal.trajectory.duration < plan(p2p, Method.TOPPRA).trajectory.duration
    end = np.concatenate(
        [optimal.trajectory.q[-1], optimal.trajectory.dq[-1], optimal.motor.theta[-1], optimal.motor.dtheta[-1]]
    )
    np.testing.assert_allclose(end, p2p.robot.rest_state(p2p.waypoints["goal"].q, 0.5), atol=1e-6)
    assert optimal.report.reintegration_error_rad < 1e-4
    drive = p2p.robot.drive_limits(1.0)
    assert np.abs(optimal.motor.tau_m).max() <= drive.torque.max() + 1e-6


def test_check_judges_the_goal(tmp_path):
    result = run_cli("check", P2P, "--out", tmp_path / "out", "--method", "ruckig", "--quiet")
    assert result.returncode == 0, result.stdout + result.stderr  # the Ruckig move verifies
    verification = json.loads((tmp_path / "out" / "verification.json").read_text())
    names = {c["name"] for c in verification["constraints"]}
    goal = [c for c in verification["constraints"] if c["name"].endswith("(goal)")]
    assert goal and all(0 <= c["max"] <= c["limit"] and c["passed"] for c in goal)
    assert {"waypoint accuracy (goal)", "residual oscillation (goal)", "clearance (wrist_pitch vs table)"} <= names
    assert not any("pick" in n or "place" in n for n in names)
    summary = json.loads((tmp_path / "out" / "ruckig" / "summary.json").read_text())
    assert [w["name"] for w in summary["waypoints"]] == ["start", "goal"]


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda raw: raw.update(home=[0.0, 1.2, -1.6, -1.0]), "move"),
        (lambda raw: raw.pop("move"), "move"),
        (lambda raw: raw["move"].update(goal=[0.6, 3.5, -1.2, -1.0]), "move.goal[1]"),
        (lambda raw: raw["move"].update(goal=raw["move"]["start"]), "move.goal"),
    ],
)
def test_bad_moves_are_exit_2_naming_the_field(tmp_path, edit, field):
    result, path = run_cli_on_variant(
        edited(edit), tmp_path.name, "plan", "--method", "ruckig", "--out", tmp_path / "out"
    )
    assert result.returncode == 2, result.stderr
    line = result.stderr.strip()
    assert line.startswith(f"error: {path}: {field}: ") and "\n" not in line and "; " in line
    assert not (tmp_path / "out").exists()


def test_a_move_the_motors_cannot_hold_is_infeasible_exit_3(tmp_path):
    result, _ = run_cli_on_variant(
        edited(lambda raw: raw.update(payload_kg=3.0)),
        tmp_path.name,
        "plan",
        "--method",
        "optimal",
        "--out",
        tmp_path / "out",
    )
    assert result.returncode == 3
    line = result.stderr.strip()
    assert line.startswith("error: infeasible: motor torque joint ") and "Nm" in line and "\n" not in line


def test_an_unknown_method_lists_the_options():
    result = run_cli("plan", P2P, "--method", "fastest")
    assert result.returncode == 2
    line = result.stderr.strip()
    assert (
        "\n" not in line
        and "unknown name 'fastest'" in line
        and "filtered-cubic, ruckig, toppra, shaped, optimal" in line
    )
