"""The ``biorob-ocp`` command line. Errors print one line and set the exit code (DESIGN.md §7)."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from .errors import BiorobError, ConfigError, ExitCode


def _pose(text: str) -> np.ndarray:
    try:
        return np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError("expected comma-separated joint angles, e.g. 0,0.5,-1,0") from None


def _cmd_model(args) -> int:
    from .model import load_robot
    from .summary import format_summary

    robot = load_robot(args.config)
    q = np.zeros(robot.n) if args.pose is None else args.pose
    if q.shape != (robot.n,):
        raise ConfigError("--pose", "pose", f"expected {robot.n} joint angles, got {q.size}",
                          "give one angle per joint")
    payload = robot.default_payload if args.payload is None else args.payload
    print(format_summary(robot, q, payload))
    return ExitCode.OK


def _cmd_plan(args) -> int:
    from .planning import Method, plan, write_plan
    from .task import load_task

    task = load_task(args.config)
    result = plan(task, Method(args.method))
    target = write_plan(task, result, args.out)
    print(f"{result.method.value}: {result.status.value}, duration {result.trajectory.duration:.3f} s, "
          f"planned in {result.plan_time_s:.2f} s -> {target}")
    return ExitCode.OK


METHODS = ["filtered-cubic", "ruckig", "toppra", "optimal"]


def _cmd_simulate(args) -> int:
    from pathlib import Path

    from .planning import Method, plan, plan_summary, planned_motion
    from .report import rest_windows
    from .results import read_trajectory_csv
    from .sim import get_scenario, simulate, simulation_metrics, write_simulation
    from .task import load_task

    task = load_task(args.config)
    settings = task.config.simulation
    scenario_name = args.scenario or settings.scenario
    scenario = get_scenario(scenario_name, task.config.scenarios)
    if args.trajectory:
        motion, label = read_trajectory_csv(args.trajectory, task.robot.n), "trajectory"
    else:
        planned = plan(task, Method(args.method))
        motion, label = planned_motion(planned), args.method
    sim = simulate(task.robot, motion, settings, scenario)
    windows = None if args.trajectory else rest_windows(task, plan_summary(task, planned)["waypoints"], sim.t[-1])
    metrics = {"method": label, "scenario": scenario_name,
               **simulation_metrics(task.robot, sim, settings.settle_tolerance_mm, windows)}
    target = write_simulation(sim, metrics, Path(args.out) / label / scenario_name)
    if sim.diverged:
        print(f"error: simulation diverged at t = {sim.t[-1]:.3f} s: {sim.diverged}; partial result in {target}",
              file=sys.stderr)
        return ExitCode.LIMIT_VIOLATED
    print(f"{label} / {scenario_name}: max joint error {metrics['max_joint_error_rad']:.4f} rad, "
          f"max tip error {metrics['max_tip_error_mm']:.1f} mm, residual oscillation "
          f"{metrics['residual_oscillation_mm']:.2f} mm -> {target}")
    return ExitCode.OK


def _scenarios(task, names):
    from .sim import get_scenario

    names = names or [task.config.simulation.scenario]
    for name in names:
        get_scenario(name, task.config.scenarios)  # unknown names are bad input: exit 2 before any work
    return names


def _cmd_check(args) -> int:
    from pathlib import Path

    from .planning import Method
    from .report import run_methods
    from .results import atomic_directory, write_json
    from .task import load_task
    from .verify import checks_as_dicts, write_junit

    task = load_task(args.config)
    methods = [Method(m) for m in (args.method or ["optimal"])]
    scenarios = _scenarios(task, args.scenario)
    out = Path(args.out)
    with atomic_directory(out) as tmp:
        runs = run_methods(task, methods, scenarios, tmp, previous=out if out.is_dir() else None,
                           progress=not args.quiet)
        constraints = [c for run in runs for c in checks_as_dicts(run.checks, method=run.method.value,
                                                                  scenario=run.scenario)]
        passed = all(run.passed for run in runs)
        write_json(tmp / "verification.json", {
            "passed": passed, "task": str(task.path), "robot": task.robot.name,
            "runs": [{"method": r.method.value, "scenario": r.scenario, "passed": r.passed} for r in runs],
            "constraints": constraints})
    if args.junit:
        junit = Path(args.junit)
        junit.parent.mkdir(parents=True, exist_ok=True)
        partial = junit.with_name(f".{junit.name}.tmp")
        write_junit(partial, {(r.method.value, r.scenario): r.checks for r in runs})
        partial.replace(junit)
    for run in runs:
        failed = [c for c in run.checks if not c.passed]
        verdict = "all limits hold" if not failed else "violated: " + ", ".join(
            f"{c.name}{'' if c.joint is None else f' joint {c.joint}'} ({c.max:.4g} > {c.limit:.4g} {c.unit})"
            for c in failed[:4])
        print(f"{run.method.value} / {run.scenario}: {len(run.checks)} constraints, {verdict}")
    print(f"verification: {'passed' if passed else 'FAILED'} -> {out / 'verification.json'}")
    return ExitCode.OK if passed else ExitCode.LIMIT_VIOLATED


def _cmd_compare(args) -> int:
    from pathlib import Path

    from .planning import Method
    from .report import comparison_markdown, run_methods, write_comparison
    from .results import atomic_directory
    from .task import load_task

    task = load_task(args.config)
    scenarios = _scenarios(task, args.scenario and [args.scenario])
    out = Path(args.out)
    with atomic_directory(out) as tmp:
        runs = run_methods(task, [Method(m) for m in METHODS], scenarios, tmp,
                           previous=out if out.is_dir() else None, progress=not args.quiet)
        data = write_comparison(task, runs, tmp)
    print(comparison_markdown(data))
    print(f"comparison -> {out / 'comparison.md'}, {out / 'comparison.json'} and PNG plots")
    return ExitCode.OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="biorob-ocp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    model = sub.add_parser("model", help="print a per-joint summary of a robot config")
    model.add_argument("config", help="robot config (YAML), e.g. configs/robots/biorob_x4.yaml")
    model.add_argument("--pose", type=_pose, help="joint angles [rad]; default: all zero (arm stretched)")
    model.add_argument("--payload", type=float, help="payload [kg]; default: the config's default_payload")
    model.set_defaults(run=_cmd_model)

    plan = sub.add_parser("plan", help="plan a task: DIR/<method>/trajectory.csv and summary.json")
    plan.add_argument("config", help="task config (YAML), e.g. configs/pick_place.yaml")
    plan.add_argument("--method", choices=METHODS, default="optimal")
    plan.add_argument("--out", default="out", help="output folder (default: out)")
    plan.set_defaults(run=_cmd_plan)

    simulate = sub.add_parser("simulate", help="plan (or read a trajectory CSV) and simulate it in closed loop")
    simulate.add_argument("config", help="task config (YAML)")
    simulate.add_argument("--method", choices=METHODS, default="filtered-cubic")
    simulate.add_argument("--trajectory", help="a trajectory CSV to simulate instead of planning")
    simulate.add_argument("--scenario", help="nominal, disturbance, model-error, payload-error or one of the task's")
    simulate.add_argument("--out", default="out", help="output folder (default: out)")
    simulate.set_defaults(run=_cmd_simulate)

    def batch(name, help_text, run):
        command = sub.add_parser(name, help=help_text)
        command.add_argument("config", help="task config (YAML)")
        command.add_argument("--out", required=True, help="output folder; plans already in it are reused")
        command.add_argument("--quiet", action="store_true", help="no progress display")
        command.set_defaults(run=run)
        return command

    check = batch("check", "plan, simulate and verify every limit; exit 1 if one is violated", _cmd_check)
    check.add_argument("--method", action="append", choices=METHODS, help="repeatable; default: optimal")
    check.add_argument("--scenario", action="append", help="repeatable; default: the task's scenario")
    check.add_argument("--junit", help="also write JUnit XML here (one test case per constraint)")
    batch("compare", "all four methods on one task: comparison.json/.md and plots", _cmd_compare).add_argument(
        "--scenario", help="default: the task's scenario")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args))
    except BiorobError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return int(exc.exit_code)


if __name__ == "__main__":
    sys.exit(main())
