"""The ``biorob-ocp`` command line: a thin wrapper of the library API (``biorob_ocp.plan``,
``simulate``, ``check``, ``compare``). Errors print one line and set the exit code."""

from __future__ import annotations

from biorob_ocp.common import interrupts

interrupts.exit_on_ctrl_c()  # while the command loads; main() takes over

import argparse  # noqa: E402
import errno  # noqa: E402
import sys  # noqa: E402
from enum import Enum  # noqa: E402
from importlib.metadata import version  # noqa: E402
from pathlib import Path  # noqa: E402

from biorob_ocp.common.errors import BiorobError, ConfigError, ExitCode  # noqa: E402
from biorob_ocp.common.names import DEFAULT_METHODS, Method, options  # noqa: E402


def _pose(text: str):
    import numpy as np

    try:
        return np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError("expected comma-separated joint angles, e.g. 0,0.5,-1,0") from None


def parse_name(enum: type[Enum], value: str, option: str):
    """``value`` as a member of ``enum``, or a one-line error that lists the options."""
    try:
        return enum(value)
    except ValueError:
        raise ConfigError(
            option, option.lstrip("-"), f"unknown name '{value}'", f"use one of: {options(enum)}"
        ) from None


def _cmd_model(args) -> int:
    import numpy as np

    from biorob_ocp.robot.loading import load_robot
    from biorob_ocp.robot.summary import format_summary

    robot = load_robot(args.config)
    q = np.zeros(robot.n) if args.pose is None else args.pose
    if q.shape != (robot.n,):
        raise ConfigError(
            "--pose", "pose", f"expected {robot.n} joint angles, got {q.size}", "give one angle per joint"
        )
    payload = robot.default_payload if args.payload is None else args.payload
    print(format_summary(robot, q, payload))
    return ExitCode.OK


def _cmd_urdf(args) -> int:
    from biorob_ocp.common.files import write_text_atomic
    from biorob_ocp.robot.loading import load_robot
    from biorob_ocp.robot.urdf import robot_urdf

    robot = load_robot(args.config)
    if args.payload < 0:
        raise ConfigError("--payload", "payload", f"{args.payload} kg is negative", "give a mass >= 0")
    write_text_atomic(Path(args.out), robot_urdf(robot, args.payload))
    print(f"{robot.name}: {robot.n} joints, payload {args.payload:g} kg -> {args.out}")
    return ExitCode.OK


def _cmd_animate(args) -> int:
    from biorob_ocp.common.files import write_text_atomic
    from biorob_ocp.viewing.animation import animate, figure_html

    html = figure_html(animate(args.folder, args.task))
    write_text_atomic(Path(args.out), html)
    print(f"animation ({len(html) / 1e6:.1f} MB, opens offline) -> {args.out}")
    return ExitCode.OK


def _cmd_export(args) -> int:
    import yaml

    from biorob_ocp.common.files import read_trajectory_csv, write_text_atomic
    from biorob_ocp.ros.bags import ExportFormat, export_bag, plans_in
    from biorob_ocp.ros.controller import controller_goal
    from biorob_ocp.task.definition import task_of

    folder, out = Path(args.folder), Path(args.out)
    fmt = parse_name(ExportFormat, args.format, "--format")
    robot = task_of(folder, args.task).robot
    if fmt is not ExportFormat.ROS2_CONTROL:
        exported = export_bag(robot, folder, out, fmt)
        print(f"{len(exported.topics)} topics, {exported.size / 1e6:.2f} MB -> {exported.path}")
        return ExitCode.OK
    plans = {p.name: p for p in plans_in(folder)}
    if args.method is None and len(plans) != 1:
        raise ConfigError(
            str(folder), "--method", f"holds plans of {', '.join(plans) or 'no method'}", "choose one with --method"
        )
    method = args.method or next(iter(plans))
    if method not in plans:
        raise ConfigError(str(folder), "--method", f"holds no {method} plan", f"use one of: {', '.join(plans)}")
    goal = controller_goal(robot, read_trajectory_csv(plans[method] / "trajectory.csv", robot.n), args.rate)
    write_text_atomic(out, yaml.safe_dump(goal, sort_keys=False))
    print(f"{method}: {len(goal['trajectory']['points'])} points at {args.rate:g} Hz -> {out}")
    return ExitCode.OK


def _cmd_experiment(args) -> int:
    from biorob_ocp.identification.experiment import design_experiment, write_experiment
    from biorob_ocp.robot.loading import load_robot

    robot = load_robot(args.config)
    experiment = design_experiment(robot, args.payload, args.seed)
    target = write_experiment(experiment, Path(args.config), Path(args.out))
    print(
        f"experiment: {len(experiment.poses)} poses (condition number {experiment.condition_number:.1f}), "
        f"test payload {experiment.test_payload:g} kg, {experiment.duration:.1f} s -> {target}"
    )
    return ExitCode.OK


def _cmd_identify(args) -> int:
    import yaml

    from biorob_ocp.common.files import atomic_directory, write_json, write_text_atomic
    from biorob_ocp.identification.fit import fitted_config, identify, read_log, report, report_markdown
    from biorob_ocp.robot.loading import load_robot

    prior = load_robot(args.config)
    logs = [read_log(path, prior, args.joint_topic, args.motor_topic) for path in args.logs]
    ident = identify(prior, logs)
    out = Path(args.out)
    write_text_atomic(
        out, "# identified by biorob-ocp identify\n" + yaml.safe_dump(fitted_config(Path(args.config), ident, out))
    )
    data = report(ident)
    if args.report:
        with atomic_directory(Path(args.report), "--report") as tmp:
            write_json(tmp / "identification.json", data)
            (tmp / "identification.md").write_text(report_markdown(data))
    print(report_markdown(data))
    print(f"fitted robot -> {out}")
    return ExitCode.OK


def _cmd_plan(args) -> int:
    from biorob_ocp.pipeline.handover import plan
    from biorob_ocp.planning.planner import write_plan
    from biorob_ocp.task.definition import load_task

    method = parse_name(Method, args.method, "--method")
    task = load_task(args.config)
    result = plan(task, method)
    target = write_plan(task, result, args.out)
    print(
        f"{result.method.value}: {result.status.value}, duration {result.trajectory.duration:.3f} s, "
        f"planned in {result.plan_time_s:.2f} s -> {target}"
    )
    return ExitCode.OK


def _cmd_simulate(args) -> int:
    from biorob_ocp.common.files import read_trajectory_csv
    from biorob_ocp.pipeline.check import simulate
    from biorob_ocp.pipeline.handover import plan
    from biorob_ocp.ros.bags import is_bag, read_trajectory_topic
    from biorob_ocp.sim import write_simulation
    from biorob_ocp.task.definition import load_task
    from biorob_ocp.verification.checks import check_scenarios, scenario_label

    method = parse_name(Method, args.method, "--method")
    task = load_task(args.config)
    scenario = check_scenarios(task, [args.scenario] if args.scenario else None)[0]
    if args.trajectory is None:
        planned = plan(task, method)
    elif is_bag(args.trajectory):
        planned = read_trajectory_topic(args.trajectory, task.robot.joint_names, args.topic)
    else:
        planned = read_trajectory_csv(args.trajectory, task.robot.n)
    run = simulate(task, planned, scenario)
    target = write_simulation(run.sim, run.metrics, Path(args.out) / run.method / scenario_label(scenario))
    if run.sim.diverged:
        print(
            f"error: simulation diverged at t = {run.sim.t[-1]:.3f} s: {run.sim.diverged}; partial result in {target}",
            file=sys.stderr,
        )
        return ExitCode.LIMIT_VIOLATED
    m = run.metrics
    print(
        f"{run.method} / {scenario}: max joint error {m['max_joint_error_rad']:.4f} rad, max tip error "
        f"{m['max_tip_error_mm']:.1f} mm, residual oscillation {m['residual_oscillation_mm']:.2f} mm -> {target}"
    )
    return ExitCode.OK


def _cmd_check(args) -> int:
    from biorob_ocp.pipeline.check import check
    from biorob_ocp.task.definition import load_task

    methods = _methods(args, [Method.OPTIMAL])
    task = load_task(args.config)
    result = check(
        task, Path(args.out), methods, args.scenario, args.junit and Path(args.junit), progress=not args.quiet
    )
    for run in result.runs:
        failed = [c for c in run.checks if not c.passed]
        verdict = (
            "all limits hold"
            if not failed
            else "violated: "
            + ", ".join(f"{c.name}{'' if c.joint is None else f' joint {c.joint}'} ({c.broken})" for c in failed[:4])
        )
        print(f"{run.method} / {run.scenario}: {len(run.checks)} constraints, {verdict}")
    print(f"verification: {'passed' if result.passed else 'FAILED'} -> {Path(args.out) / 'verification.json'}")
    return ExitCode.OK if result.passed else ExitCode.LIMIT_VIOLATED


def _methods(args, default) -> list[Method]:
    """The repeatable ``--method`` (names checked), or ``default``."""
    return [parse_name(Method, m, "--method") for m in args.method] if args.method else list(default)


def _cmd_compare(args) -> int:
    from biorob_ocp.pipeline.compare import FastestSearch, compare
    from biorob_ocp.task.definition import load_task

    methods = _methods(args, DEFAULT_METHODS)
    task = load_task(args.config)
    search = FastestSearch(args.samples, args.seed, args.scheduler) if args.fastest else None
    result = compare(
        task, Path(args.out), args.scenario, methods, progress=not args.quiet, fastest=search, safety=args.safety
    )
    print(result.markdown)
    out = Path(args.out)
    print(f"comparison -> {out / 'comparison.md'}, {out / 'comparison.json'} and PNG plots")
    print(f"report -> {out / 'report.html'}")
    return ExitCode.OK


def _cmd_robustness(args) -> int:
    from biorob_ocp.pipeline.robustness import robustness
    from biorob_ocp.task.definition import load_task

    methods = _methods(args, DEFAULT_METHODS)
    task = load_task(args.config)
    result = robustness(task, Path(args.out), methods, args.samples, args.seed, args.scheduler, progress=not args.quiet)
    print(result.markdown)
    print(f"robustness: {'passed' if result.passed else 'FAILED'} -> {Path(args.out) / 'robustness.json'}")
    print(f"report -> {Path(args.out) / 'report.html'}")
    return ExitCode.OK if result.passed else ExitCode.LIMIT_VIOLATED


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="biorob-ocp", description=__doc__)
    parser.add_argument("--version", action="version", version=f"%(prog)s {version('biorob-ocp')}")
    sub = parser.add_subparsers(dest="command", required=True)
    methods = f"one of: {options(Method)}"

    model = sub.add_parser("model", help="print a per-joint summary of a robot config")
    model.add_argument("config", help="robot config (YAML), e.g. configs/robots/biorob_x4.yaml")
    model.add_argument("--pose", type=_pose, help="joint angles [rad]; default: all zero (arm stretched)")
    model.add_argument("--payload", type=float, help="payload [kg]; default: the config's default_payload")
    model.set_defaults(run=_cmd_model)

    urdf = sub.add_parser("urdf", help="write a robot config as URDF (elastic model in a biorob: extension)")
    urdf.add_argument("config", help="robot config (YAML)")
    urdf.add_argument("--out", required=True, help="the URDF file to write")
    urdf.add_argument("--payload", type=float, default=0.0, help="point mass in the tip link [kg] (default 0)")
    urdf.set_defaults(run=_cmd_urdf)

    plan = sub.add_parser("plan", help="plan a task: DIR/<method>/trajectory.csv and summary.json")
    plan.add_argument("config", help="task config (YAML), e.g. configs/pick_place.yaml")
    plan.add_argument("--method", default=Method.OPTIMAL.value, help=f"{methods} (default: optimal)")
    plan.add_argument("--out", default="out", help="output folder (default: out)")
    plan.set_defaults(run=_cmd_plan)

    simulate = sub.add_parser("simulate", help="plan (or read a trajectory CSV) and simulate it in closed loop")
    simulate.add_argument("config", help="task config (YAML)")
    simulate.add_argument("--method", default=Method.FILTERED_CUBIC.value, help=f"{methods} (default: filtered-cubic)")
    simulate.add_argument(
        "--trajectory", help="a trajectory CSV or a ROS 2 bag (.mcap, rosbag2 folder) to simulate instead of planning"
    )
    simulate.add_argument(
        "--topic", help="--trajectory bag: its JointTrajectory topic; default: the one ending in joint_trajectory"
    )
    simulate.add_argument("--scenario", help="nominal, disturbance, model-error, payload-error or one of the task's")
    simulate.add_argument("--out", default="out", help="output folder (default: out)")
    simulate.set_defaults(run=_cmd_simulate)

    animating = sub.add_parser(
        "animate", help="a 3-D animation of the plans (and simulations) in a folder, one self-contained HTML file"
    )
    animating.add_argument("folder", help="what plan, simulate, check or compare wrote (--out)")
    animating.add_argument("--out", required=True, help="the HTML file to write")
    animating.add_argument("--task", help="the task config; default: the one the plans name")
    animating.set_defaults(run=_cmd_animate)

    exporting = sub.add_parser(
        "export", help="plans and runs in a folder as a ROS 2 bag (MCAP, rosbag2) or a trajectory-controller goal"
    )
    exporting.add_argument("folder", help="what plan, simulate, check or compare wrote (--out)")
    exporting.add_argument("--format", default="mcap", help="mcap (one file), rosbag2 (a bag folder) or ros2-control")
    exporting.add_argument("--out", required=True, help="the .mcap file, bag folder or goal YAML to write")
    exporting.add_argument("--task", help="the task config; default: the one the plans name")
    exporting.add_argument("--method", help="ros2-control: the plan to write (needed if the folder holds several)")
    exporting.add_argument("--rate", type=float, default=100.0, help="ros2-control: the controller's rate [Hz]")
    exporting.set_defaults(run=_cmd_export)

    experiment = sub.add_parser(
        "experiment",
        help="design an identification experiment: DIR/experiment/"
        "trajectory.csv (rests at spread poses, a dynamic excitation), task.yaml",
    )
    experiment.add_argument("config", help="robot config (YAML)")
    experiment.add_argument("--out", required=True, help="output folder")
    experiment.add_argument(
        "--payload", type=float, help="test payload [kg] held in the second half; default: the robot's default_payload"
    )
    experiment.add_argument("--seed", type=int, default=0, help="seed of the candidate poses (default 0)")
    experiment.set_defaults(run=_cmd_experiment)

    identifying = sub.add_parser(
        "identify", help="fit springs, gravity, payload and friction to logs; write a complete robot config"
    )
    identifying.add_argument("config", help="the prior robot config (YAML)")
    identifying.add_argument(
        "logs",
        nargs="+",
        help="logs: CSVs with the columns t, q1.., theta1.., tau_m1.., payload_kg, or ROS 2 bags (.mcap, "
        "rosbag2 folders)",
    )
    identifying.add_argument(
        "--joint-topic",
        help="bags: the link side's sensor_msgs/JointState topic; default: the one ending in joint_states",
    )
    identifying.add_argument(
        "--motor-topic", help="bags: the motor side's JointState topic; default: the one ending in motor_states"
    )
    identifying.add_argument("--out", required=True, help="the fitted robot config to write (YAML)")
    identifying.add_argument("--report", help="also write identification.json and .md into this folder")
    identifying.set_defaults(run=_cmd_identify)

    def batch(name, help_text, run):
        command = sub.add_parser(name, help=help_text)
        command.add_argument("config", help="task config (YAML)")
        command.add_argument("--out", required=True, help="output folder; plans already in it are reused")
        command.add_argument("--quiet", action="store_true", help="no progress display")
        command.set_defaults(run=run)
        return command

    check = batch("check", "plan, simulate and verify every limit; exit 1 if one is violated", _cmd_check)
    check.add_argument("--method", action="append", help=f"repeatable, {methods}; default: optimal")
    check.add_argument("--scenario", action="append", help="repeatable; default: the task's scenario")
    check.add_argument("--junit", help="also write JUnit XML here (one test case per constraint)")
    comparing = batch("compare", "all methods on one task: comparison.json/.md and plots", _cmd_compare)
    comparing.add_argument("--scenario", help="default: the task's scenario")
    comparing.add_argument("--method", action="append", help=f"repeatable, {methods}; default: all but robust")
    comparing.add_argument(
        "--safety",
        action="store_true",
        help="also hit each method's run where its first safety point is fastest with the task's first "
        "safety region (default: the hand): peak force with and without the reaction",
    )
    comparing.add_argument(
        "--fastest",
        action="store_true",
        help="also find each method's fastest plan that "
        "verifies (nominal) and that meets the required pass rate (bisection on its speed knob)",
    )
    comparing.add_argument(
        "--samples", type=int, default=64, help="--fastest: plants per robustness trial (default 64)"
    )
    comparing.add_argument("--seed", type=int, default=0, help="--fastest: seed of the plants (default 0)")
    comparing.add_argument(
        "--scheduler", help="--fastest: a Dask scheduler address, or 'serial' (default: local cluster)"
    )
    robust = batch(
        "robustness",
        "every method on N plants from the task's uncertainty set (Monte-Carlo on Dask); "
        "exit 1 if one misses verification.required_pass_rate",
        _cmd_robustness,
    )
    robust.add_argument("--method", action="append", help=f"repeatable, {methods}; default: all but robust")
    robust.add_argument("--samples", type=int, default=256, help="plants drawn from the set (default: 256)")
    robust.add_argument("--seed", type=int, default=0, help="seed of the plants (default: 0)")
    robust.add_argument(
        "--scheduler",
        help="a Dask scheduler address, e.g. tcp://10.0.0.5:8786; default: a local "
        "cluster, one worker per core; 'serial': in this process",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    with interrupts.watched():
        try:
            args = build_parser().parse_args(argv)
            return int(args.run(args))
        except KeyboardInterrupt:
            pass
        except BiorobError as exc:
            if not interrupts.interrupted():
                print(f"error: {exc}", file=sys.stderr)
                return int(exc.exit_code)
        except OSError as exc:  # a full disk met outside an output folder (the cache's, a temporary file)
            if exc.errno != errno.ENOSPC:
                raise
            print(
                f"error: {exc.filename or 'a file'}: no space left on the device; free space and run again",
                file=sys.stderr,
            )
            return int(ExitCode.NO_SPACE)
        except Exception:  # after a Ctrl-C: whatever CasADi made of it (e.g. a RuntimeError)
            if not interrupts.interrupted():
                raise
    print("interrupted", file=sys.stderr)
    return int(ExitCode.INTERRUPTED)


if __name__ == "__main__":
    sys.exit(main())
