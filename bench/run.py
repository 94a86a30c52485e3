"""Benchmarks, measured side by side in one run; medians of repeats and their ratios.

    python bench/run.py [--only sim,timing,ocp] [--repeats 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from biorob_ocp.planner import Method, plan, planned_motion
from biorob_ocp.sim import drive_torque_limits, get_scenario, simulate
from biorob_ocp.sim.simulator import closed_loop_step, extend_with_hold, rollout
from biorob_ocp.task import load_task

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "configs" / "pick_place.yaml"


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def scipy_reference_rollout(robot, sim, steps: int, dt: float) -> np.ndarray:
    """The same closed loop in Python: the controller per period, solve_ivp (RK45) on Pinocchio's ABA."""
    ref = sim.reference
    n = robot.n
    x = sim.x[0].copy()
    previous = np.concatenate([x[:n], x[2 * n:3 * n]])
    out = [x]
    for k in range(steps):
        measured = np.concatenate([x[:n], x[2 * n:3 * n]])
        rates = (measured - previous) / dt
        error = np.stack([np.zeros(n), ref.q[k] - measured[:n], ref.dq[k] - rates[:n], ref.theta[k] - measured[n:],
                          ref.dtheta[k] - rates[n:]], axis=1)
        command = ref.feedforward[k] + np.sum(ref.gains[k] * error, axis=1)
        lower, upper = drive_torque_limits(robot, x[3 * n:])
        tau = np.clip(command, lower, upper)
        ext, payload = sim.tau_ext[k], sim.payload[k]
        x = solve_ivp(lambda _, y: robot.xdot(y, tau, ext, payload), (0.0, dt), x, rtol=1e-8, atol=1e-10).y[:, -1]
        previous = measured
        out.append(x)
    return np.array(out)


def bench_sim(repeats: int) -> None:
    task = load_task(TASK)
    robot, settings = task.robot, task.config.simulation
    motion = planned_motion(plan(task, Method.FILTERED_CUBIC))
    scenario = get_scenario("disturbance")
    sim = simulate(robot, motion, settings, scenario)  # compiles (or loads) the closed-loop step once
    dt = 1.0 / settings.rate_hz
    grid = extend_with_hold(motion, settings.hold_time, dt)
    simulated = grid.t[-1] - grid.t[0]
    step = closed_loop_step(robot, dt, settings.substeps, settings.encoder_resolution)
    n = robot.n
    s0 = np.concatenate([sim.x[0], sim.x[0, :n], sim.x[0, 2 * n:3 * n], np.zeros(n)])
    ref = sim.reference
    params = np.column_stack([ref.q, ref.dq, ref.theta, ref.dtheta, ref.feedforward,
                              ref.gains.transpose(0, 2, 1).reshape(len(ref.q), -1), sim.tau_ext, sim.payload,
                              np.zeros((len(ref.q), 2 * n))])
    t_roll = median_time(lambda: rollout(step, s0, params), repeats)
    t_full = median_time(lambda: simulate(robot, motion, settings, scenario), repeats)
    horizon = 1000  # steps of the slow reference
    t_ref = median_time(lambda: scipy_reference_rollout(robot, sim, horizon, dt), 1)
    x_ref = scipy_reference_rollout(robot, sim, horizon, dt)
    agreement = np.abs(x_ref[-1] - sim.x[horizon]).max()
    per_step_roll, per_step_ref = t_roll / len(grid.t), t_ref / horizon
    print(f"sim: {simulated:.2f} s of motion at {settings.rate_hz:.0f} Hz, {settings.substeps} RK4 substeps")
    print(f"  compiled rollout         {t_roll * 1e3:8.1f} ms   real-time factor {simulated / t_roll:7.0f}x")
    print(f"  simulate() incl. set-up  {t_full * 1e3:8.1f} ms   real-time factor {simulated / t_full:7.0f}x")
    print(f"  scipy solve_ivp loop     {per_step_ref * 1e6:8.1f} us/step (1 s horizon), compiled "
          f"{per_step_roll * 1e6:.2f} us/step: ratio {per_step_ref / per_step_roll:.0f}x; "
          f"states agree to {agreement:.1e}")


def bench_timing(repeats: int) -> None:
    task = load_task(TASK)
    print("timing: plan compute time on the default task (median of repeats), motion duration")
    base = None
    for method in (Method.FILTERED_CUBIC, Method.RUCKIG, Method.TOPPRA):
        result = plan(task, method)
        elapsed = median_time(lambda: plan(task, method), repeats)
        base = base or elapsed
        print(f"  {method.value:<15} {elapsed * 1e3:8.1f} ms  ({elapsed / base:4.2f}x filtered-cubic)  "
              f"duration {result.trajectory.duration:6.3f} s")


def bench_ocp(repeats: int) -> None:
    import yaml

    from biorob_ocp import ocp
    from biorob_ocp.problems import pick_place as pp

    task = load_task(TASK)
    guess = plan(task, Method.RUCKIG)
    windows = pp.segment_windows(task, guess.trajectory, sum(task.config.retiming.time_constants))
    cfg = task.config.optimal
    intervals = len([s for s in task.segments if s.kind.value != "dwell"]) * cfg.intervals_per_phase
    print(f"ocp: default pick-and-place, {intervals} intervals in 3 moves, IPOPT (MUMPS), one core")
    results = [plan(task, Method.OPTIMAL) for _ in range(repeats)]
    solve = float(np.median([r.details["solve_time_s"] for r in results]))
    total = float(np.median([r.plan_time_s for r in results]))
    print(f"  cold: solve {solve:.2f} s, {results[0].details['iterations']} iterations, plan incl. guess and set-up "
          f"{total:.2f} s, motion {results[0].trajectory.duration:.3f} s")
    raw = yaml.safe_load(TASK.read_text())
    raw["place"]["position"] = [0.45, 0.28, 0.05]
    moved_path = TASK.with_name(".bench_moved.yaml")
    moved_path.write_text(yaml.safe_dump(raw))
    try:
        moved = load_task(moved_path)
    finally:
        moved_path.unlink()
    warm = [plan(moved, Method.OPTIMAL, warm_start=results[0]) for _ in range(repeats)]
    print(f"  warm start (place moved by 3 cm): solve {np.median([w.details['solve_time_s'] for w in warm]):.2f} s, "
          f"{warm[0].details['iterations']} iterations")
    fatrop_task = dataclasses.replace(task, config=task.config.model_copy(
        update={"optimal": cfg.model_copy(update={"solver": "fatrop"})}))
    fatrop = plan(fatrop_task, Method.OPTIMAL)  # one run: it takes ~20 s
    print(f"  FATROP on the same problem: solve {fatrop.details['solve_time_s']:.2f} s, "
          f"{fatrop.details['iterations']} iterations, motion {fatrop.trajectory.duration:.3f} s; "
          f"IPOPT/FATROP solve time ratio {solve / fatrop.details['solve_time_s']:.2f}")
    effort = {}
    for solver in ("ipopt", "sqp"):
        effort_task = dataclasses.replace(task, config=task.config.model_copy(
            update={"optimal": cfg.model_copy(update={"solver": solver, "objective": "min-effort"})}))
        runs = [plan(effort_task, Method.OPTIMAL) for _ in range(max(1, repeats // 2))]
        effort[solver] = (float(np.median([r.details["solve_time_s"] for r in runs])), runs[0].details)
    (t_ipopt, d_ipopt), (t_sqp, d_sqp) = effort["ipopt"], effort["sqp"]
    print(f"  min-effort (fixed durations): IPOPT {t_ipopt:.2f} s ({d_ipopt['iterations']} it, objective "
          f"{d_ipopt['objective']:.6f}) vs SQP-OSQP {t_sqp:.2f} s ({d_sqp['iterations']} it, objective "
          f"{d_sqp['objective']:.6f}); IPOPT/SQP solve time ratio {t_ipopt / t_sqp:.2f}")
    move = pp.moves_of(task)[0]
    tr, objective = pp.build_move(task, move, [b - a for a, b in windows[:2]])
    start_guess = pp.guess_from_plan(tr, guess.trajectory, guess.motor, windows[:2])
    timings = {}
    for compiled in (True, False):
        sols = [ocp.solve(tr, objective, move.x_start, move.x_end, start_guess, margin=cfg.drive_margin,
                          compiled_derivatives=compiled) for _ in range(repeats)]
        timings[compiled] = (float(np.median([s.solve_time_s for s in sols])), sols[0].iterations)
    (fast, it_fast), (slow, it_slow) = timings[True], timings[False]
    print(f"  move 1, compiled stage derivatives {fast:.2f} s ({it_fast} it) vs CasADi AD {slow:.2f} s "
          f"({it_slow} it): {slow / fast:.1f}x")


BENCHES = {"timing": bench_timing, "sim": bench_sim, "ocp": bench_ocp}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--only", default=",".join(BENCHES), help="comma-separated: " + ", ".join(BENCHES))
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    for name in args.only.split(","):
        BENCHES[name](args.repeats)


if __name__ == "__main__":
    main()
