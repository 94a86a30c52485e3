"""Benchmarks, measured side by side in one run; medians of repeats and their ratios.

python bench/run.py [--only goals,sim,timing,ocp,p2p,robustness,robust,robust-target,scene,safety] [--repeats 5]
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np
import yaml
from scipy.integrate import solve_ivp

from biorob_ocp import load_task, ocp, plan
from biorob_ocp.common.config.scene import Obstacle
from biorob_ocp.common.files import read_trajectory_csv
from biorob_ocp.ocp.solvers import full_space
from biorob_ocp.planning.planner import Method, plan_summary
from biorob_ocp.problems import problem_for
from biorob_ocp.sim import get_scenario, simulate
from biorob_ocp.sim.controller import KINDS
from biorob_ocp.sim.scenarios import sample_plants
from biorob_ocp.sim.simulator import closed_loop_step, extend_with_hold, rollout, tracking
from biorob_ocp.verification.checks import contact_checks, simulated, verify_simulation
from biorob_ocp.verification.monte_carlo import SamplePool, evaluate
from biorob_ocp.world import paths
from biorob_ocp.world.clearance import clearances
from biorob_ocp.world.paths import PathRequest, free_path
from biorob_ocp.world.scene import Scene, shape_of

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "configs" / "pick_place.yaml"
RESULTS = ROOT / "bench" / "results.md"


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def scipy_reference_rollout(robot, sim, steps: int, dt: float, bound: float) -> np.ndarray:
    """The same closed loop in Python: the controller per period, solve_ivp (RK45) on Pinocchio's ABA."""
    ref = sim.reference
    n = robot.n
    x = sim.x[0].copy()
    previous = np.concatenate([x[:n], x[2 * n : 3 * n]])
    out = [x]
    for k in range(steps):
        measured = np.concatenate([x[:n], x[2 * n : 3 * n]])
        rates = (measured - previous) / dt
        error = np.stack(
            [
                np.zeros(n),
                ref.q[k] - measured[:n],
                ref.dq[k] - rates[:n],
                ref.theta[k] - measured[n:],
                ref.dtheta[k] - rates[n:],
            ],
            axis=1,
        )
        command = (
            ref.feedforward[k]
            + np.sum(ref.gains[k, :, :KINDS] * error, axis=1)
            + bound * np.tanh(np.sum(ref.gains[k, :, KINDS:] * error, axis=1) / max(bound, 1e-12))
        )
        lower, upper = robot.drive_limits(1.0).torque_range(x[3 * n :])
        tau = np.clip(command, lower, upper)
        ext, payload = sim.tau_ext[k], sim.payload[k]
        x = solve_ivp(lambda _, y: robot.xdot(y, tau, ext, payload), (0.0, dt), x, rtol=1e-8, atol=1e-10).y[:, -1]
        previous = measured
        out.append(x)
    return np.array(out)


def bench_sim(repeats: int) -> None:
    """The closed loop against scipy on the same control law: the paper's (the Python reference
    loop has no integral action or observer); the default controller's cost beside it."""
    default = load_task(TASK)
    task = default.variant(simulation={"observer_hz": 0.0, "lqr": {"integral": 0.0}, "damping": {"bound": 0.0}})
    robot, settings = task.robot, task.config.simulation
    motion = plan(task, Method.FILTERED_CUBIC).motion
    scenario = get_scenario("disturbance")
    sim = simulate(robot, motion, settings, scenario)  # compiles (or loads) the closed-loop step once
    dt = 1.0 / settings.rate_hz
    grid = extend_with_hold(motion, settings.hold_time, dt)
    simulated = grid.t[-1] - grid.t[0]
    step = closed_loop_step(robot, dt, settings.substeps, settings.encoder_resolution)
    n = robot.n
    s0 = np.concatenate([sim.x[0], sim.x[0, :n], sim.x[0, 2 * n : 3 * n], np.zeros(2 * n)])
    setpoints = tracking(robot, motion, settings).setpoints
    steps = len(setpoints)
    run = np.column_stack(
        [
            sim.tau_ext,
            sim.payload,
            np.zeros((steps, 2 * n + 1)),
            np.ones((steps, 2 * n + 2)),
            np.full(steps, settings.damping.bound),
        ]
    )
    t_roll = median_time(lambda: rollout(step, s0, setpoints, run), repeats)
    t_full = median_time(lambda: simulate(robot, motion, settings, scenario), repeats)
    robust_settings = default.config.simulation
    simulate(robot, motion, robust_settings, scenario)
    t_robust = median_time(lambda: simulate(robot, motion, robust_settings, scenario), repeats)
    prepared = tracking(robot, motion, robust_settings)
    t_shared = median_time(lambda: simulate(robot, prepared, robust_settings, scenario), repeats)
    horizon = 1000  # steps of the slow reference
    bound = settings.damping.bound
    t_ref = median_time(lambda: scipy_reference_rollout(robot, sim, horizon, dt, bound), 1)
    x_ref = scipy_reference_rollout(robot, sim, horizon, dt, bound)
    agreement = np.abs(x_ref[-1] - sim.x[horizon]).max()
    per_step_roll, per_step_ref = t_roll / len(grid.t), t_ref / horizon
    print(f"sim: {simulated:.2f} s of motion at {settings.rate_hz:.0f} Hz, {settings.substeps} RK4 substeps")
    print(f"  compiled rollout         {t_roll * 1e3:8.1f} ms   real-time factor {simulated / t_roll:7.0f}x")
    print(f"  simulate() incl. set-up  {t_full * 1e3:8.1f} ms   real-time factor {simulated / t_full:7.0f}x")
    print(
        f"  default controller (integral, observer): simulate() {t_robust * 1e3:.1f} ms, real-time factor "
        f"{simulated / t_robust:.0f}x ({t_robust / t_full:.2f}x the paper's); with the set-up shared by the "
        f"runs of one plan (as robustness does) {t_shared * 1e3:.1f} ms, {simulated / t_shared:.0f}x"
    )
    print(
        f"  scipy solve_ivp loop     {per_step_ref * 1e6:8.1f} us/step (1 s horizon), compiled "
        f"{per_step_roll * 1e6:.2f} us/step: ratio {per_step_ref / per_step_roll:.0f}x; "
        f"states agree to {agreement:.1e}"
    )


def bench_timing(repeats: int) -> None:
    task = load_task(TASK)
    print("timing: plan compute time on the default task (median of repeats), motion duration")
    base = None
    for method in (Method.FILTERED_CUBIC, Method.RUCKIG, Method.TOPPRA):
        result = plan(task, method)
        elapsed = median_time(lambda: plan(task, method), repeats)
        base = base or elapsed
        print(
            f"  {method.value:<15} {elapsed * 1e3:8.1f} ms  ({elapsed / base:4.2f}x filtered-cubic)  "
            f"duration {result.trajectory.duration:6.3f} s"
        )


def _moved_place(task):

    raw = yaml.safe_load(TASK.read_text())
    raw["place"]["position"] = [0.45, 0.28, 0.05]
    moved_path = TASK.with_name(".bench_moved.yaml")
    moved_path.write_text(yaml.safe_dump(raw))
    try:
        return load_task(moved_path)
    finally:
        moved_path.unlink()


def _median_report(runs, key):
    return float(np.median([getattr(r.report, key) for r in runs]))


def bench_ocp(repeats: int) -> None:

    task = load_task(TASK)
    cfg = task.config.optimal
    print(
        "ocp: default pick-and-place, IPOPT (MUMPS), one core; solve = the solver's run, build = derivatives "
        "and solver set-up"
    )
    results = [plan(task, Method.OPTIMAL) for _ in range(repeats)]
    first = results[0]
    print(
        f"  cold: solve {_median_report(results, 'solve_time_s'):.2f} s, build {first.report.build_time_s:.2f} s "
        f"(then {_median_report(results[1:] or results, 'build_time_s'):.2f} s: the NLP is reused), "
        f"{first.report.iterations} iterations, {first.report.intervals} intervals, plan incl. guess "
        f"{float(np.median([r.plan_time_s for r in results])):.2f} s, motion {first.trajectory.duration:.3f} s"
    )
    moved = _moved_place(task)
    warm = [plan(moved, Method.OPTIMAL, warm_start=first) for _ in range(repeats)]
    print(
        f"  warm start (place moved by 3 cm): solve {_median_report(warm, 'solve_time_s'):.2f} s, "
        f"{warm[0].report.iterations} iterations"
    )
    replans = {"reused": [], "built again": []}
    for _ in range(repeats):  # alternating: the NLP kept from the plans before, or built again
        for how, runs in replans.items():
            if how == "built again":
                full_space._KEPT.clear()
            runs.append(plan(moved, Method.OPTIMAL, warm_start=first, verified=False))
    (reused, rebuilt) = (float(np.median([r.plan_time_s for r in runs])) for runs in replans.values())
    print(
        f"  warm re-plan, plan time: NLP reused {reused:.3f} s (build "
        f"{_median_report(replans['reused'], 'build_time_s'):.3f} s), built again {rebuilt:.3f} s (build "
        f"{_median_report(replans['built again'], 'build_time_s'):.3f} s): ratio {rebuilt / reused:.2f}"
    )
    fatrop = plan(task.variant(optimal={"solver": "fatrop"}), Method.OPTIMAL)  # one run: it takes ~7 s
    print(
        f"  FATROP on the same problem: solve {fatrop.report.solve_time_s:.2f} s, build "
        f"{fatrop.report.build_time_s:.2f} s, {fatrop.report.iterations} iterations, motion "
        f"{fatrop.trajectory.duration:.3f} s; IPOPT/FATROP solve time ratio "
        f"{_median_report(results, 'solve_time_s') / fatrop.report.solve_time_s:.2f}"
    )
    effort = {}
    for solver in ("ipopt", "sqp"):
        runs = [
            plan(task.variant(optimal={"solver": solver, "objective": "min-effort"}), Method.OPTIMAL)
            for _ in range(max(1, repeats // 2))
        ]
        effort[solver] = (_median_report(runs, "solve_time_s"), runs[0].report)
    (t_ipopt, r_ipopt), (t_sqp, r_sqp) = effort["ipopt"], effort["sqp"]
    print(
        f"  min-effort (fixed durations): IPOPT {t_ipopt:.2f} s ({r_ipopt.iterations} it, objective "
        f"{r_ipopt.objective:.6f}) vs SQP-OSQP {t_sqp:.2f} s ({r_sqp.iterations} it, objective "
        f"{r_sqp.objective:.6f}); IPOPT/SQP solve time ratio {t_ipopt / t_sqp:.2f}"
    )
    guess = plan(task, Method.RUCKIG)
    built, start = ocp.moves.first_move(problem_for(task), guess.trajectory, guess.motor)
    timings = {}
    for compiled in (True, False):
        options = ocp.SolverOptions(cfg.max_iterations, cfg.tolerance, compiled_derivatives=compiled)
        sols = [ocp.solve(built, start, options=options) for _ in range(repeats)]
        timings[compiled] = (float(np.median([s.solve_time_s for s in sols])), sols[0].iterations)
    (fast, it_fast), (slow, it_slow) = timings[True], timings[False]
    print(
        f"  move 1, compiled stage derivatives {fast:.2f} s ({it_fast} it) vs CasADi AD {slow:.2f} s "
        f"({it_slow} it): {slow / fast:.1f}x"
    )


def bench_point_to_point(repeats: int) -> None:
    """The point-to-point move of configs/point_to_point.yaml (200 intervals) through every solver."""
    task = load_task(ROOT / "configs" / "point_to_point.yaml")
    print("point-to-point: configs/point_to_point.yaml, 200 intervals, one phase; medians")
    rows = {}
    for solver, objective, count in (
        ("ipopt", "min-time", repeats),
        ("fatrop", "min-time", 1),
        ("ipopt", "min-effort", repeats),
        ("sqp", "min-effort", max(1, repeats // 2)),
    ):
        variant = task.variant(optimal={"solver": solver, "objective": objective})
        runs = [plan(variant, Method.OPTIMAL) for _ in range(count)]
        rows[solver, objective] = runs
        print(
            f"  {solver:<6} {objective:<10} solve {_median_report(runs, 'solve_time_s'):6.2f} s, build "
            f"{_median_report(runs, 'build_time_s'):5.2f} s, {runs[0].report.iterations:4d} it, duration "
            f"{runs[0].trajectory.duration:.4f} s, objective {runs[0].report.objective:.6f}"
        )
    ipopt, fatrop = rows["ipopt", "min-time"], rows["fatrop", "min-time"]
    sqp_ratio = _median_report(rows["ipopt", "min-effort"], "solve_time_s") / _median_report(
        rows["sqp", "min-effort"], "solve_time_s"
    )
    fatrop_ratio = _median_report(ipopt, "solve_time_s") / _median_report(fatrop, "solve_time_s")
    print(f"  IPOPT/FATROP solve time ratio {fatrop_ratio:.2f}, IPOPT/SQP (min-effort) {sqp_ratio:.2f}")


def bench_robustness(repeats: int) -> None:
    """Monte-Carlo wall time: serial against the local Dask cluster (one worker per core), same plants."""

    task = load_task(TASK)
    planned = plan(task, Method.RUCKIG)
    plans = {Method.RUCKIG: (planned.motion, plan_summary(task, planned))}
    plants = sample_plants(task.config.uncertainty, task.robot.n, 256, seed=0)

    def run(scheduler):
        with SamplePool(scheduler) as pool:
            pool.run(task, plans, plants)

    with SamplePool("serial") as pool:
        pool.run(task, plans, plants[:8])  # compile (or load) the closed loop once
    prepared = tracking(task.robot, planned.motion, task.config.simulation)
    sample = (
        median_time(
            lambda: evaluate(task, planned.motion, prepared, plans[Method.RUCKIG][1], list(enumerate(plants[:16]))),
            repeats,
        )
        / 16
    )
    loop = (
        median_time(lambda: [simulate(task.robot, prepared, task.config.simulation, p) for p in plants[:16]], repeats)
        / 16
    )
    serial = median_time(lambda: run("serial"), max(1, repeats // 2))
    local = median_time(lambda: run(None), max(1, repeats // 2))
    print(
        f"robustness: a sample (simulate and verify one plant) {sample * 1e3:.1f} ms, of which the closed loop "
        f"{loop * 1e3:.1f} ms"
    )
    print(
        f"  256 plants x ruckig, {os.cpu_count()} cores: serial {serial:.1f} s, local Dask cluster "
        f"{local:.1f} s (incl. its start); serial/Dask wall-time ratio {serial / local:.2f}"
    )


def bench_robust(repeats: int) -> None:
    """The multi-model OCP against the nominal one on the point-to-point move at 40 intervals
    (the robust plans issue's K = 3 and K = 5), the OCP alone (no closed-loop verification)."""
    task = load_task(ROOT / "configs" / "point_to_point.yaml").variant(
        optimal={"intervals_per_phase": 40, "drive_margin": 0.9}
    )
    print("robust OCP: configs/point_to_point.yaml at 40 intervals, drive margin 0.9; medians")
    nominal = [plan(task, Method.OPTIMAL, verified=False) for _ in range(repeats)]
    base = _median_report(nominal, "solve_time_s")
    print(
        f"  nominal     solve {base:6.2f} s, {nominal[0].report.iterations:4d} it, duration "
        f"{nominal[0].trajectory.duration:.4f} s"
    )
    for models in (3, 5):
        runs = [
            plan(task.variant(optimal={"robust": {"models": models}}), Method.ROBUST, verified=False)
            for _ in range(max(1, repeats // 5))
        ]
        solve = _median_report(runs, "solve_time_s")
        print(
            f"  K = {models}       solve {solve:6.2f} s, {runs[0].report.iterations:4d} it, duration "
            f"{runs[0].trajectory.duration:.4f} s; solve-time ratio to nominal {solve / base:.0f}, duration "
            f"{runs[0].trajectory.duration / nominal[0].trajectory.duration:.2f}x"
        )


WIDE_BAND = {  # the robust plans issue's wider band
    "payload_factor": [0.75, 1.25],
    "link_mass_factor": [0.88, 1.12],
    "friction_factor": [0.5, 2.0],
    "stiffness_factor": [0.87, 1.13],
    "motor_constant_factor": [0.95, 1.05],
}


IN_A_FRESH_PROCESS = """
import json
import sys
from biorob_ocp import BiorobError, Method, load_task, plan
from biorob_ocp.planning.planner import write_plan
path, changes, method, out = sys.argv[1:]
task = load_task(path).variant(**json.loads(changes))
try:
    write_plan(task, plan(task, Method(method)), out)
except BiorobError as exc:
    print(exc)
"""


def planned_in_a_fresh_process(task, changes: dict, method: Method, out: Path) -> tuple[dict, object] | str:
    """``plan`` of ``task`` with ``changes`` in a process of its own, as ``biorob-ocp plan`` makes
    it (no cluster beside it; the planner's Dask workers start as the CLI's do): the plan's
    ``summary.json`` and motion, or the one line of a plan that could not be made."""
    done = subprocess.run(
        [sys.executable, "-c", IN_A_FRESH_PROCESS, str(task.path), json.dumps(changes), method.value, str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    folder = out / method.value
    if not folder.exists():
        return done.stdout.strip()
    summary = json.loads((folder / "summary.json").read_text())
    return summary, read_trajectory_csv(folder / "trajectory.csv", task.robot.n)


def bench_robust_target(repeats: int) -> None:
    """The robust plans issue's table: each plan's duration, its pass rate on 256 plants of a seed
    no plan saw (0; the robust plan trains on seed 1) and its plan time (medians of ``repeats`` for
    the default band's targets 0.95 and 0.97), side by side in one run: the robust plan to a target
    beside the nominal OCP at smaller drive margins, on the default band and the wider one; the
    point-to-point move's robust plan (multi-model and back-off). Each plan is made in a fresh
    process, with no cluster beside it, and judged afterwards."""
    default = load_task(TASK)
    p2p = load_task(ROOT / "configs" / "point_to_point.yaml")
    rows = []  # (label, task, changes, method, times)
    for name, band in (("default band", {}), ("wider band", {"uncertainty": WIDE_BAND})):
        for target in (0.95, 0.97, 0.99):
            times = repeats if name == "default band" and target < 0.99 else 1
            changes = band | {"optimal": {"robust": {"pass_rate": target}}}
            rows.append((f"{name}: robust, target {target:g}", default, changes, Method.ROBUST, times))
        for margin in (0.9, 0.8, 0.75):
            changes = band | {"optimal": {"drive_margin": margin}}
            rows.append((f"{name}: optimal, drive margin {margin:g}", default, changes, Method.OPTIMAL, 1))
    coarse = {"intervals_per_phase": 40, "drive_margin": 0.9}  # as the issue measured it (40-45 s at K = 3)
    rows.append(("point-to-point (40 intervals): multi-model", p2p, {"optimal": coarse}, Method.ROBUST, 1))
    for target in (0.95, 0.9):
        changes = {"optimal": coarse | {"robust": {"formulation": "back-off", "pass_rate": target}}}
        rows.append((f"point-to-point (40 intervals): back-off {target:g}", p2p, changes, Method.ROBUST, 1))
    made = []
    with tempfile.TemporaryDirectory() as scratch:
        for k, (label, task, changes, method, times) in enumerate(rows):
            runs = [planned_in_a_fresh_process(task, changes, method, Path(scratch) / f"{k}-{i}") for i in range(times)]
            made.append((label, task.variant(**changes), method, runs))
    print("robust plans: duration, pass rate on 256 unseen plants (seed 0), plan time (default band: median)")
    with SamplePool() as pool:
        for label, task, method, runs in made:
            if isinstance(runs[0], str):  # a target no plan reaches: its one line
                print(f"  {label:<44} {runs[0]}")
                continue
            (summary, motion), took = runs[0], float(np.median([r[0]["plan_time_s"] for r in runs]))
            plants = sample_plants(task.config.uncertainty, task.robot.n, 256, 0)
            passed = sum(r.passed for r in pool.run(task, {method: (motion, summary)}, plants)[method])
            trained = summary.get("robust")
            extra = "" if trained is None else f", trained {trained['pass_rate']:.3f} at {trained['sigmas']:g} sigma"
            print(
                f"  {label:<44} {summary['duration_s']:.3f} s  {passed}/256 ({passed / 256:.3f})  {took:6.1f} s{extra}"
            )


FIRST_BUILD = """
import atexit
import sys
from biorob_ocp import Method, load_task, plan
from biorob_ocp.common.compile import build_pending
atexit.unregister(build_pending)   # its optimized libraries would compile beside the next figures, for nothing
planned = plan(load_task(sys.argv[1]), Method.OPTIMAL, verified=False)
print(planned.report.build_time_s, planned.plan_time_s)
"""


def _first_run_s() -> tuple[float, float]:
    """``plan --method optimal`` on the default task in a fresh process with an empty cache: its
    build time (the C compile of the derivatives, and the solver's set-up) and its plan time
    (build, solve and the rest) [s]."""
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run(
            [sys.executable, "-c", FIRST_BUILD, str(TASK)],
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, "BIOROB_OCP_CACHE": cache},
        )
    build, planned = out.stdout.split()[-2:]
    return float(build), float(planned)


def bench_goals(repeats: int) -> None:
    """The solver-speed issue's table: each figure measured here, beside the issue's "today" (its
    baseline on the reference machine) and its goal; medians of ``repeats``."""
    default = load_task(TASK)
    p2p = load_task(ROOT / "configs" / "point_to_point.yaml")
    first = plan(default, Method.OPTIMAL, verified=False)
    moved = _moved_place(default)
    motion = plan(default, Method.FILTERED_CUBIC).motion
    settings = default.config.simulation
    simulated = motion.t[-1] - motion.t[0] + settings.hold_time
    prepared = tracking(default.robot, motion, settings)  # the controller's set-up, once per plan
    simulate(default.robot, prepared, settings, get_scenario("nominal"))  # compile (or load) the closed loop
    robust = p2p.variant(optimal={"intervals_per_phase": 40, "drive_margin": 0.9, "robust": {"models": 3}})
    first_runs = [_first_run_s() for _ in range(3)]
    figures = [
        (
            "point-to-point, 200 intervals, cold solve [s]",
            2.5,
            0.3,
            lambda: plan(p2p, Method.OPTIMAL, verified=False).report.solve_time_s,
            repeats,
        ),
        (
            "default pick-and-place, cold solve [s]",
            1.1,
            0.4,
            lambda: plan(default, Method.OPTIMAL, verified=False).report.solve_time_s,
            repeats,
        ),
        (
            "warm re-plan, place moved 3 cm (plan time) [s]",
            0.38,
            0.1,
            lambda: plan(moved, Method.OPTIMAL, warm_start=first, verified=False).plan_time_s,
            repeats,
        ),
        (
            "first build with an empty cache [s]",
            16.0,
            3.0,
            lambda: float(np.median([build for build, _ in first_runs])),
            1,
        ),
        (
            "closed loop, default controller, set-up shared [x real time]",
            600.0,
            1500.0,
            lambda: (
                simulated / median_time(lambda: simulate(default.robot, prepared, settings, get_scenario("nominal")), 1)
            ),
            repeats,
        ),
        (
            "robust OCP, 3 models (point-to-point, 40 intervals) [s]",
            float("nan"),
            3.0,
            lambda: plan(robust, Method.ROBUST, verified=False).report.solve_time_s,
            1,
        ),
    ]
    print("goals (the solver-speed issue): measured on this machine, medians")
    print(f"  {'figure':<58} {'issue today':>11} {'measured':>10} {'goal':>8}  met")
    for name, today, goal, measure, count in figures:
        value = float(np.median([measure() for _ in range(count)]))
        met = value >= goal if "real time" in name else value <= goal
        print(f"  {name:<58} {today:>11.3g} {value:>10.3g} {goal:>8.3g}  {'yes' if met else 'no'}")
    print(
        f"  (the same first runs' plan time, build and solve and the rest: "
        f"{np.median([planned for _, planned in first_runs]):.2f} s)"
    )


def bench_scene(repeats: int) -> None:
    """The cell around the arm: OMPL per free segment, the OCP over the wall against the same task
    without it, the exact clearance check of a long run among five obstacles."""
    over = ROOT / "configs" / "over_the_wall.yaml"
    task = load_task(over)
    print("scene: configs/over_the_wall.yaml (a wall between pick and place); medians")
    times = []
    for seg in (s for s in task.segments if s.kind.value == "joint"):
        request = PathRequest(
            seg.name,
            tuple(seg.samples[0]),
            tuple(seg.samples[-1]),
            1e-3 * task.config.planning.clearance_mm,
            task.config.planning.path_timeout_s,
            0,
            False,
        )

        def fresh():
            paths._PLANNED.clear()
            free_path(task.arm, task.scene, request, task.config.path.joint_spacing)

        times.append(median_time(fresh, repeats))
    print(f"  OMPL path per free segment: {', '.join(f'{t:.3f}' for t in times)} s (median {np.median(times):.3f} s)")
    runs = {}
    for name, variant in (("with the wall", task), ("without it", task.variant(scene=[]))):
        planned = [plan(variant, Method.OPTIMAL, verified=False) for _ in range(repeats)]
        runs[name] = planned
        print(
            f"  optimal {name:<14} solve {_median_report(planned, 'solve_time_s'):.2f} s, "
            f"{planned[0].report.iterations} it, duration {planned[0].trajectory.duration:.4f} s"
        )
    ratio = _median_report(runs["with the wall"], "solve_time_s") / _median_report(runs["without it"], "solve_time_s")
    print(f"  cold solve with / without the wall: {ratio:.2f}")
    boxes = [
        shape_of(Obstacle(name=f"box {k}", box={"size": [0.1, 0.1, 0.3]}, position=[0.7, -0.4 + 0.2 * k, 0.15]))
        for k in range(5)
    ]
    cell = Scene((task.scene.shapes[0], *boxes))
    run = simulate(task.robot, plan(task, Method.RUCKIG).motion, task.config.simulation, get_scenario("nominal"))
    q = np.vstack([run.q] * int(np.ceil(10.0 / run.t[-1])))[: int(10.0 * task.config.simulation.rate_hz)]
    check = median_time(lambda: clearances(task.arm, cell, q), repeats)
    print(
        f"  clearance check of a {len(q) / task.config.simulation.rate_hz:.0f} s run, 5 obstacles and the table: "
        f"{check:.3f} s ({len(cell.shapes) * 3 + 3} pairs)"
    )


def bench_safety(repeats: int) -> None:
    """Contact safety on the default task: what the contact rows add to a check of a run, and the
    time a safe plan (``optimal.safety``, the hand) costs the motion against the min-time plan."""
    task = load_task(ROOT / "configs" / "pick_place.yaml")
    guarded = task.variant(safety={"regions": ["hand", "lower_arm"], "points": ["tip", "elbow_pitch"]})
    planned = plan(task, Method.OPTIMAL)
    summary = plan_summary(task, planned)
    run = simulate(task.robot, planned.motion, task.config.simulation, get_scenario("nominal"))
    plain = median_time(lambda: verify_simulation(task, run, summary), repeats)
    rows = median_time(lambda: contact_checks(guarded, run), repeats)
    checked = median_time(lambda: simulated(guarded, "optimal", planned.motion, summary, "nominal"), repeats)
    print("safety: default pick-and-place, optimal plan; medians")
    print(
        f"  contact rows (2 regions x 2 points) {1e3 * rows:.1f} ms; the run's checks without them "
        f"{1e3 * plain:.1f} ms; a check (simulation and checks) {1e3 * checked:.0f} ms: the rows add "
        f"{100 * rows / (checked - rows):.1f} %"
    )
    safe = plan(task.variant(safety={"regions": ["hand"]}, optimal={"safety": True}), Method.OPTIMAL)
    print(
        f"  min-time {planned.trajectory.duration:.3f} s, safe for the hand {safe.trajectory.duration:.3f} s "
        f"(+{100 * (safe.trajectory.duration / planned.trajectory.duration - 1):.1f} %), "
        f"safe plan {safe.report.iterations} it, solve {safe.report.solve_time_s:.2f} s"
    )


BENCHES = {
    "goals": bench_goals,
    "timing": bench_timing,
    "sim": bench_sim,
    "ocp": bench_ocp,
    "p2p": bench_point_to_point,
    "robustness": bench_robustness,
    "robust": bench_robust,
    "robust-target": bench_robust_target,
    "scene": bench_scene,
    "safety": bench_safety,
}


class Tee(io.TextIOBase):
    """What the benches print, to the terminal and kept for ``bench/results.md``."""

    def __init__(self, terminal):
        self.terminal, self.kept = terminal, io.StringIO()

    def write(self, text: str) -> int:
        self.terminal.write(text)
        return self.kept.write(text)

    def flush(self) -> None:
        self.terminal.flush()


def machine() -> str:
    """The machine the figures are of: CPU, cores, Python and the solver stack's versions."""
    cpu = (
        next(
            (
                line.split(":", 1)[1].strip()
                for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")
            ),
            platform.processor(),
        )
        if Path("/proc/cpuinfo").exists()
        else ""
    )
    packages = ", ".join(f"{name} {version(name)}" for name in ("biorob-ocp", "casadi", "pin", "numpy", "dask"))
    return f"{cpu}, {os.cpu_count()} cores; Python {platform.python_version()}; {packages}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--only", default=",".join(BENCHES), help="comma-separated: " + ", ".join(BENCHES))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--results", type=Path, default=RESULTS, help=f"where the figures go (default {RESULTS})")
    args = parser.parse_args()
    names = args.only.split(",")
    tee = Tee(sys.stdout)
    started = datetime.datetime.now(datetime.UTC)
    with contextlib.redirect_stdout(tee):
        for name in names:
            BENCHES[name](args.repeats)
    header = (
        f"Measured {started:%Y-%m-%d %H:%M} UTC by `python bench/run.py --only {args.only} --repeats "
        f"{args.repeats}` on: {machine()}."
    )
    args.results.write_text(f"{header}\n\n```text\n{tee.kept.getvalue().rstrip()}\n```\n")
    print(f"results -> {args.results}")


if __name__ == "__main__":
    main()
