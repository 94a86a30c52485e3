"""Plan (or reuse), simulate and verify methods in scenarios, writing the output folder whole
(``biorob-ocp check``): ``verification.json`` and JUnit XML."""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from biorob_ocp.common.files import PlannedMotion, atomic_directory, read_trajectory_csv, write_json
from biorob_ocp.common.names import Method
from biorob_ocp.common.progress import announcing
from biorob_ocp.pipeline.handover import plan
from biorob_ocp.planning.planner import Plan, plan_summary, write_plan
from biorob_ocp.sim import write_simulation
from biorob_ocp.task.definition import Task
from biorob_ocp.verification.checks import Run, check_scenarios, checks_as_dicts, scenario_label, simulated, write_junit


def simulate(task: Task, planned: Plan | PlannedMotion, scenario: str = "nominal") -> Run:
    """Simulate a plan (or a motion read from a trajectory CSV, then judged without the plan's
    waypoint times: no accuracy checks) in closed loop in ``scenario``, and verify it."""
    if isinstance(planned, Plan):
        label, motion, summary = planned.method.value, planned.motion, plan_summary(task, planned)
    else:
        label, motion, summary = "trajectory", planned, None
    return simulated(task, label, motion, summary, scenario)


def _reusable(task: Task, folder: Path) -> tuple[PlannedMotion, dict] | None:
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if summary.get("config_hash") != task.config_hash or not (folder / "trajectory.csv").is_file():
        return None
    return read_trajectory_csv(folder / "trajectory.csv", task.robot.n), summary


def planned_or_reused(
    task: Task, method: Method, out: Path, previous: Path | None, bar: tqdm
) -> tuple[PlannedMotion, dict]:
    """``method``'s plan (motion and summary) written into ``out/<method>/``: the one in
    ``previous/<method>/`` if the same config made it (its ``config_hash``), else planned now,
    ``bar`` naming the step."""
    bar.set_postfix_str(f"plan {method.value}")
    reused = _reusable(task, previous / method.value) if previous is not None else None
    if reused is not None:
        target = out / method.value
        target.mkdir(parents=True, exist_ok=True)
        for name in ("trajectory.csv", "summary.json"):
            shutil.copyfile(previous / method.value / name, target / name)
        return reused
    with announcing(lambda step: bar.set_postfix_str(f"plan {method.value}: {step}")):
        result = plan(task, method)
    write_plan(task, result, out)
    return result.motion, plan_summary(task, result)


def run_methods(
    task: Task,
    methods: list[Method],
    scenarios: list[str],
    out: Path,
    previous: Path | None = None,
    progress: bool = True,
) -> list[Run]:
    """Plan (or reuse the plan in ``previous``), write and simulate every method in every scenario."""
    runs = []
    bar = tqdm(
        total=len(methods) * (1 + len(scenarios)), desc="biorob-ocp", unit="step", disable=not progress, leave=False
    )
    for method in methods:
        motion, summary = planned_or_reused(task, method, out, previous, bar)
        bar.update()
        for scenario in scenarios:
            bar.set_postfix_str(f"simulate {method.value} / {scenario}")
            run = simulated(task, method.value, motion, summary, scenario)
            write_simulation(run.sim, run.metrics, out / method.value / scenario_label(scenario))
            runs.append(run)
            bar.update()
    bar.close()
    return runs


@dataclass(frozen=True)
class Verification:
    """The outcome of :func:`~biorob_ocp.check`: every run and whether every limit held in all of them."""

    runs: tuple[Run, ...]

    @property
    def passed(self) -> bool:
        return all(run.passed for run in self.runs)

    def as_json(self, task: Task) -> dict:
        return {
            "passed": self.passed,
            "task": str(task.path),
            "robot": task.robot.name,
            "runs": [{"method": r.method, "scenario": r.scenario, "passed": r.passed} for r in self.runs],
            "constraints": [
                c for run in self.runs for c in checks_as_dicts(run.checks, method=run.method, scenario=run.scenario)
            ],
        }


def check(
    task: Task,
    out: Path,
    methods: list[Method] = (Method.OPTIMAL,),
    scenarios: list[str] | None = None,
    junit: Path | None = None,
    progress: bool = False,
) -> Verification:
    """Plan, simulate and verify ``methods`` in ``scenarios``; writes ``out/`` (plans, runs,
    ``verification.json``) all or nothing, and JUnit XML to ``junit`` if given. Plans already in
    ``out`` for the same config are reused."""
    scenarios = check_scenarios(task, scenarios)
    out = Path(out)
    with atomic_directory(out) as tmp:
        result = Verification(
            tuple(
                run_methods(
                    task, list(methods), scenarios, tmp, previous=out if out.is_dir() else None, progress=progress
                )
            )
        )
        write_json(tmp / "verification.json", result.as_json(task))
    if junit is not None:
        junit = Path(junit)
        junit.parent.mkdir(parents=True, exist_ok=True)
        partial = junit.with_name(f".{junit.name}.tmp")
        write_junit(partial, {(r.method, r.scenario): r.checks for r in result.runs})
        partial.replace(junit)
    return result
