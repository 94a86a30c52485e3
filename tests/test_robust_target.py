"""A robust plan to a target (``optimal.robust.formulation: back-off``): the nominal OCP backed off
by the plants' first-order spread, the fewest standard deviations that pass
``optimal.robust.pass_rate`` of its training plants; judged on plants it never saw."""

import json

import numpy as np
import pytest
from conftest import TASK, one_error_line, run_cli_on_variant
from hypothesis import given
from hypothesis import strategies as st

from biorob_ocp.common.names import Method
from biorob_ocp.pipeline.handover import plan
from biorob_ocp.pipeline.robust import failures_allowed
from biorob_ocp.planning.planner import plan_summary, write_plan
from biorob_ocp.sim.scenarios import sample_plants
from biorob_ocp.task.definition import load_task
from biorob_ocp.verification.checks import verify_on_plant

TARGET, TRAINING = 0.9, 16


@pytest.fixture(scope="module")
def robust_plans():
    """The default task's robust plan to a pass rate of 0.9 on 16 training plants (seed 1, run in
    this process), its nominal optimal plan, and 24 plants of another seed."""
    task = load_task(TASK).variant(
        optimal={"robust": {"pass_rate": TARGET, "samples": TRAINING, "scheduler": "serial"}}
    )
    plants = sample_plants(task.config.uncertainty, task.robot.n, 24, 0)
    return task, plan(task, Method.ROBUST), plan(task, Method.OPTIMAL), plants


def test_the_robust_plan_is_the_fastest_tried_that_meets_its_target(robust_plans):
    """The plan returned is the least backed-off one that met the target on the training plants;
    every trial backed off less missed it; a wider back-off never gave a shorter plan."""
    _, robust, _, _ = robust_plans
    report = robust.report.robust
    assert report.formulation == "back-off" and report.pass_rate_target == TARGET
    assert report.pass_rate >= TARGET and report.training_plants == TRAINING and report.training_seed == 1
    planned = [t for t in report.trials if t.duration_s is not None]
    assert any(t.sigmas == report.sigmas and t.duration_s == robust.trajectory.duration for t in planned)
    assert all(t.pass_rate < TARGET for t in planned if t.sigmas < report.sigmas)
    durations = [t.duration_s for t in sorted(planned, key=lambda t: t.sigmas)]
    assert np.all(np.diff(durations) >= -1e-3), durations
    # a trial that met the target ran every training plant; one that missed stopped at the failure
    # beyond what the target allows (its rate a bound from above)
    beyond = (TRAINING - failures_allowed(TRAINING, TARGET) - 1) / TRAINING
    assert all(t.plants_run == TRAINING for t in planned if t.pass_rate >= TARGET)
    assert all(t.pass_rate <= beyond for t in planned if t.pass_rate < TARGET)


@given(st.integers(1, 4096), st.floats(1e-3, 1.0))
def test_the_failures_allowed_are_the_most_that_still_meet_the_target(plants, target):
    failed = failures_allowed(plants, target)
    assert (plants - failed) / plants >= target
    assert failed == plants or (plants - failed - 1) / plants < target


def test_the_robust_plan_holds_unseen_plants_the_nominal_plan_breaks(robust_plans):
    """On plants of a seed the planner never used, the robust plan passes more than the nominal
    optimum at the default drive margin (whose motors overspeed), for a longer move."""
    task, robust, optimal, plants = robust_plans
    passed = {
        name: sum(verify_on_plant(task, p.motion, plan_summary(task, p), plant).passed for plant in plants)
        for name, p in (("robust", robust), ("optimal", optimal))
    }
    assert passed["robust"] >= passed["optimal"] + 4, passed
    assert passed["robust"] >= 0.85 * len(plants), passed
    assert optimal.trajectory.duration < robust.trajectory.duration < 1.2 * optimal.trajectory.duration


def test_the_plan_summary_says_what_rate_the_plan_reached_on_which_plants(robust_plans, tmp_path):
    task, robust, _, _ = robust_plans
    summary = json.loads((write_plan(task, robust, tmp_path) / "summary.json").read_text())["robust"]
    assert summary["pass_rate"] == robust.report.robust.pass_rate >= summary["pass_rate_target"] == TARGET
    assert summary["training_plants"] == TRAINING and summary["training_seed"] == 1
    assert {"sigmas", "most_failed", "trials"} <= set(summary)
    assert all({"sigmas", "duration_s", "pass_rate", "plants_run"} == set(t) for t in summary["trials"])


@pytest.mark.parametrize("rate", ["0", "1.5"])
def test_a_target_outside_zero_to_one_is_refused(rate):
    text = TASK.read_text() + f"optimal: {{robust: {{pass_rate: {rate}}}}}\n"
    result, variant = run_cli_on_variant(
        text, f"rate{rate.replace('.', '')}", "plan", "--method", "robust", "--out", "x"
    )
    line = one_error_line(result)
    assert "optimal.robust.pass_rate" in line and str(variant) in line


def test_a_target_no_plan_reaches_exits_3_with_the_rate_and_the_limit(tmp_path):
    """A residual-oscillation tolerance no plant meets: every back-off misses the target (each trial
    stops at the nominal plant); exit 3 names the limit broken and that the nominal plant fails it,
    and nothing is written."""
    text = (
        TASK.read_text()
        + "verification: {residual_oscillation_mm: 0.001}\n"
        + "optimal: {robust: {samples: 8, scheduler: serial, drive_back_off: 5}}\n"
    )
    out = tmp_path / "out"
    result, _ = run_cli_on_variant(text, "unreachable", "plan", "--method", "robust", "--out", out)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 3 and len(lines) == 1, result.stderr
    assert "residual oscillation" in lines[0] and "pass rate of 0.95" in lines[0]
    assert "the nominal plant itself fails at best" in lines[0]
    assert not out.exists()


def test_compare_fastest_prints_what_robustness_costs(tmp_path):
    """``compare --fastest`` with robust: the front holds the nominal OCP at each drive margin, each
    slower than the one before as the margin shrinks, and the robust plan beside them, each with its
    pass rate on the comparison's plants and its planning time."""
    from biorob_ocp.pipeline.compare import FRONT_MARGINS, FastestSearch, compare

    task = load_task(TASK).variant(
        optimal={"robust": {"pass_rate": TARGET, "samples": TRAINING, "scheduler": "serial"}},
        verification={"required_pass_rate": TARGET},
    )
    result = compare(
        task, tmp_path / "out", methods=[Method.ROBUST], fastest=FastestSearch(samples=8, seed=0, scheduler="serial")
    )
    data = json.loads((tmp_path / "out" / "comparison.json").read_text())
    rows = data["front"]["rows"]
    margins = [r for r in rows if r["method"] == "optimal"]
    assert [r["setting"] for r in margins] == [f"drive margin {m:g}" for m in FRONT_MARGINS]
    assert np.all(np.diff([r["duration_s"] for r in margins]) > 0)
    robust = next(r for r in rows if r["method"] == "robust")
    assert all(0 <= r["pass_rate"] <= 1 and r["plan_time_s"] > 0 and r["arrival_s"] > 0 for r in rows)
    met = robust["pass_rate"] >= task.config.verification.required_pass_rate
    assert data["methods"]["robust"]["fastest_robust_s"] == (robust["arrival_s"] if met else None)
    assert "What robustness costs" in result.markdown and "drive margin 0.75" in result.markdown
