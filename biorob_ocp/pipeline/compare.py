"""The comparison of every method on one task (``biorob-ocp compare``): table, JSON and plots."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biorob_ocp.common.config import Collision, Reaction, ScenarioConfig
from biorob_ocp.common.errors import InfeasibleError
from biorob_ocp.common.files import atomic_directory, write_json
from biorob_ocp.common.names import DEFAULT_METHODS, Method
from biorob_ocp.pipeline.check import run_methods, simulate
from biorob_ocp.pipeline.handover import plan
from biorob_ocp.pipeline.speed import fastest
from biorob_ocp.planning.planner import plan_summary
from biorob_ocp.safety.contact import contact_along, point_index
from biorob_ocp.sim.scenarios import sample_plants
from biorob_ocp.task.definition import Task
from biorob_ocp.verification.checks import CONTACT, Run, check_scenarios, rest_windows, verify_on_plant
from biorob_ocp.verification.monte_carlo import SamplePool
from biorob_ocp.viewing.report import write_report

COMPARED = (
    "duration_s",
    "rms_joint_error_rad",
    "max_joint_error_rad",
    "max_tip_error_mm",
    "residual_oscillation_mm",
    "settle_time_s",
    "peak_motor_torque_nm",
    "peak_voltage_v",
    "peak_current_a",
    "electrical_energy_j",
    "constraints_passed",
    "plan_time_s",
)


def comparison(runs: list[Run]) -> dict:
    """``comparison.json``: per method, the figures of its run (the first scenario)."""
    methods = {}
    for run in runs:
        if run.method in methods:
            continue
        m = run.metrics
        closest = min((c for c in run.checks if c.name.startswith("clearance (")), key=lambda c: c.max, default=None)
        methods[run.method] = {
            **{k: m[k] for k in COMPARED if k in m},
            "duration_s": run.summary["duration_s"],
            "arrival_s": run.metrics["arrival_s"],
            "plan_time_s": run.summary["plan_time_s"],
            "constraints_passed": run.passed,
            "min_clearance_mm": None if closest is None else closest.max,  # the closest pair over the run [mm]
            "min_clearance": None if closest is None else closest.name,
            **_contact_ratio(run),
            "scenario": run.scenario,
            "status": run.summary["status"],
        }
    return {"methods": methods}


def _contact_ratio(run: Run) -> dict:
    """The run's worst contact row (speed or energy) as a ratio to its limit, if the task has any."""
    rows = [c for c in run.checks if c.name.startswith(CONTACT)]
    worst = max(rows, key=lambda c: c.max / c.limit, default=None)
    return {} if worst is None else {"contact_ratio": worst.max / worst.limit, "contact_worst": worst.name}


def comparison_markdown(data: dict) -> str:
    """The table a person reads, one row per method."""
    columns = [
        ("duration [s]", "duration_s", "{:.3f}"),
        ("RMS err [rad]", "rms_joint_error_rad", "{:.4f}"),
        ("max tip err [mm]", "max_tip_error_mm", "{:.2f}"),
        ("residual osc. [mm]", "residual_oscillation_mm", "{:.3f}"),
        ("settle [s]", "settle_time_s", "{:.3f}"),
        ("peak torque [Nm]", "peak_motor_torque_nm", "{:.2f}"),
        ("peak voltage [V]", "peak_voltage_v", "{:.1f}"),
        ("peak current [A]", "peak_current_a", "{:.2f}"),
        ("energy [J]", "electrical_energy_j", "{:.1f}"),
        ("min clearance [mm]", "min_clearance_mm", "{:.1f}"),
        ("limits hold", "constraints_passed", "{}"),
        ("plan time [s]", "plan_time_s", "{:.2f}"),
        ("arrived [s]", "arrival_s", "{:.3f}"),
    ]
    if any("contact_ratio" in row for row in data["methods"].values()):
        columns.append(("contact / limit", "contact_ratio", "{:.2f}"))
    if any("fastest_verified_s" in row for row in data["methods"].values()):
        columns += [
            ("fastest verified [s]", "fastest_verified_s", "{:.3f}"),
            ("fastest robust [s]", "fastest_robust_s", "{:.3f}"),
        ]
    lines = ["| method | " + " | ".join(c[0] for c in columns) + " |", "|---|" + "---:|" * len(columns)]
    for name, row in data["methods"].items():
        cells = []
        for _, key, fmt in columns:
            value = row.get(key)
            cells.append(
                "n/a"
                if value is None or (isinstance(value, float) and not np.isfinite(value))
                else ("yes" if value is True else "no" if value is False else fmt.format(value))
            )
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    scenario = next(iter(data["methods"].values()))["scenario"] if data["methods"] else ""
    text = f"Scenario: {scenario}\n\n" + "\n".join(lines) + "\n"
    hits = {name: row["collision"] for name, row in data["methods"].items() if "collision" in row}
    if hits:
        first = next(iter(hits.values()))
        text += (
            f"\nA {first['contact']} contact with the {first['region']} at each method's fastest point "
            f"({first['point']}), limit {first['limit_n']:.0f} N:\n\n"
            "| method | at [s] | speed [m/s] | peak force [N] | without reaction [N] | detected after [ms] "
            "| left after the reaction [N] |\n|---|---:|---:|---:|---:|---:|---:|\n"
        )
        for name, hit in hits.items():
            delay = "n/a" if hit["detection_delay_ms"] is None else f"{hit['detection_delay_ms']:.0f}"
            text += (
                f"| {name} | {hit['at_s']:.3f} | {hit['speed_m_s']:.2f} | {hit['peak_force_n']:.0f} | "
                f"{hit['peak_force_without_reaction_n']:.0f} | {delay} | {hit['clamping_force_n']:.0f} |\n"
            )
    if data.get("front"):
        front = data["front"]
        text += (
            f"\nWhat robustness costs: each plan's pass rate on {front['samples']} plants (seed {front['seed']}), "
            "beside its duration and planning time:\n\n| method | setting | duration [s] | arrived [s] | pass rate "
            "| plan time [s] |\n|---|---|---:|---:|---:|---:|\n"
        )
        for r in front["rows"]:
            if "infeasible" in r:
                text += f"| {r['method']} | {r['setting']} | n/a | n/a | n/a | n/a |\n"
                continue
            text += (
                f"| {r['method']} | {r['setting']} | {r['duration_s']:.3f} | {r['arrival_s']:.3f} | "
                f"{r['pass_rate']:.3f} | {r['plan_time_s']:.1f} |\n"
            )
    return text


def write_plots(task: Task, runs: list[Run], folder: Path) -> list[Path]:
    """PNG plots: joint and motor trajectories, tip path (3-D and top view), torque against its
    limit, tracking error, residual oscillation at place."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot = task.robot
    first = {}
    for run in runs:
        first.setdefault(run.method, run)
    paths = []

    def save(fig, name):
        path = folder / name
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)

    fig, axes = plt.subplots(robot.n, 2, figsize=(12, 2.2 * robot.n), sharex=True)
    for name, run in first.items():
        for j in range(robot.n):
            axes[j, 0].plot(run.sim.t, run.sim.q[:, j], label=name)
            axes[j, 1].plot(run.sim.t, run.sim.x[:, 2 * robot.n + j], label=name)
            axes[j, 0].set_ylabel(f"q{j + 1} [rad]")
            axes[j, 1].set_ylabel(f"theta{j + 1} [rad]")
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    fig.suptitle("Joint (left) and motor (right) angles in closed loop")
    save(fig, "trajectories.png")

    fig = plt.figure(figsize=(12, 5))
    ax3d = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    for name, run in first.items():
        tips = run.sim.tip
        ax3d.plot(tips[:, 0], tips[:, 1], tips[:, 2], label=name)
        top.plot(tips[:, 0], tips[:, 1], label=name)
    for w in task.targets:
        p = task.waypoints[w].position
        ax3d.scatter(*p, marker="x", color="k")
        top.scatter(p[0], p[1], marker="x", color="k")
        top.annotate(w, p[:2])
    ax3d.set_xlabel("x [m]")
    ax3d.set_ylabel("y [m]")
    ax3d.set_zlabel("z [m]")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_aspect("equal")
    top.legend(fontsize=7)
    fig.suptitle("Tip path (3-D and top view)")
    save(fig, "tip_path.png")

    fig, axes = plt.subplots(robot.n, 1, figsize=(10, 2 * robot.n), sharex=True)
    for name, run in first.items():
        for j in range(robot.n):
            axes[j].plot(run.sim.t, run.sim.tau_m[:, j], label=name)
    for j in range(robot.n):
        for sign in (1, -1):
            axes[j].axhline(sign * robot.max_torque, color="r", ls="--", lw=0.8)
        axes[j].set_ylabel(f"tau_m{j + 1} [Nm]")
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Applied motor torque against its limit")
    save(fig, "torque.png")

    fig, (ax_err, ax_osc) = plt.subplots(1, 2, figsize=(12, 4))
    target = task.targets[-1]
    for name, run in first.items():
        ax_err.semilogy(run.sim.t, 1e3 * np.linalg.norm(run.sim.tip - run.sim.reference_tip, axis=1) + 1e-6, label=name)
        t0, t1 = rest_windows(task, run.summary, run.sim.t[-1])[target]
        window = (run.sim.t >= t0) & (run.sim.t <= t1)
        offset = 1e3 * (run.sim.tip[window] - task.waypoints[target].position)
        ax_osc.plot(run.sim.t[window] - t0, np.linalg.norm(offset, axis=1), label=name)
    ax_err.set_xlabel("time [s]")
    ax_err.set_ylabel("tip tracking error [mm]")
    ax_osc.set_xlabel(f"time since arrival at {target} [s]")
    ax_osc.set_ylabel(f"tip distance from {target} [mm]")
    for ax in (ax_err, ax_osc):
        ax.grid(True)
        ax.legend(fontsize=7)
    fig.suptitle(f"Tracking error and residual oscillation at {target}")
    save(fig, "tracking_and_residual.png")
    return paths


def write_comparison(
    task: Task, runs: list[Run], folder: Path, extra: dict | None = None, front: dict | None = None
) -> dict:
    """``comparison.json``, ``comparison.md`` and the plots; ``extra``: figures per method,
    ``front``: ``compare --fastest``'s front (``samples``, ``seed``, ``rows``)."""
    data = comparison(runs)
    for method, figures in (extra or {}).items():
        data["methods"][method].update(figures)
    if front:
        data["front"] = front
    write_json(folder / "comparison.json", data)
    (folder / "comparison.md").write_text(comparison_markdown(data))
    write_plots(task, runs, folder)
    return data


@dataclass(frozen=True)
class Comparison:
    """The outcome of :func:`compare`: every run, and ``comparison.json``'s content."""

    runs: tuple[Run, ...]
    data: dict

    @property
    def markdown(self) -> str:
        return comparison_markdown(self.data)


@dataclass(frozen=True)
class FastestSearch:
    """``compare --fastest``: the plants that judge robustness and where they run."""

    samples: int = 64
    seed: int = 0
    scheduler: str | None = None


def fastest_point_hits(task: Task, runs: list[Run]) -> dict[str, dict]:
    """``compare --safety``: per method, a contact of the task's first safety region (default:
    the hand) with its first point where that point is fastest in the method's run, with the
    task's reaction and without one: the peak forces [N], the detection delay [ms] and the force
    left once the reaction has acted [N]."""
    safety = task.config.safety
    region, point = (safety.regions or ["hand"])[0], safety.points[0]
    out = {}
    for run in runs:
        if run.method in out:
            continue
        (along,) = contact_along(task.robot, (point_index(task.robot, point),), run.sim.x, run.sim.payload)
        speed = along.speed
        k = int(np.argmax(speed))
        at_s = float(run.sim.t[k] - run.sim.t[0])
        hit = ScenarioConfig(collision=Collision(region=region, point=point, at_s=at_s))
        runs_ = {
            reaction: verify_on_plant(
                task.variant(safety={"reaction": reaction.value}), run.motion, None, hit, run.method, "hit"
            ).metrics["collision"]
            for reaction in (safety.reaction, Reaction.NONE)
        }
        reacted = runs_[safety.reaction]
        out[run.method] = {
            "collision": {
                **reacted,
                "point": point,
                "at_s": at_s,
                "speed_m_s": float(speed[k]),
                "peak_force_without_reaction_n": runs_[Reaction.NONE]["peak_force_n"],
                "reaction": safety.reaction.value,
            }
        }
    return out


def compare(
    task: Task,
    out: Path,
    scenario: str | None = None,
    methods: list[Method] = DEFAULT_METHODS,
    progress: bool = False,
    fastest: FastestSearch | None = None,
    safety: bool = False,
) -> Comparison:
    """Plan, simulate and verify every method in one scenario (default: the task's); writes
    ``out/`` (plans, runs, ``comparison.json``, ``comparison.md``, plots, ``report.html``) all or
    nothing. With ``fastest``, each method's row gains ``fastest_verified_s`` and
    ``fastest_robust_s``; with ``safety``, ``collision`` (``fastest_point_hits``)."""
    scenarios = check_scenarios(task, [scenario] if scenario else None)
    out = Path(out)
    with atomic_directory(out) as tmp:
        runs = run_methods(
            task, list(methods), scenarios, tmp, previous=out if out.is_dir() else None, progress=progress
        )
        extra, front = (
            ({}, [])
            if fastest is None
            else fastest_figures(task, list(methods), fastest.samples, fastest.seed, fastest.scheduler, progress)
        )
        if safety:
            for method, figures in fastest_point_hits(task, runs).items():
                extra.setdefault(method, {}).update(figures)
        data = write_comparison(
            task, runs, tmp, extra, front and {"samples": fastest.samples, "seed": fastest.seed, "rows": front}
        )
        write_report(tmp, task, f"Comparison of the methods: {task.path.name}", comparison_markdown(data))
    return Comparison(tuple(runs), data)


# ----------------------------------------------------------------------------- the fair comparison
FRONT_MARGINS = (0.9, 0.85, 0.8, 0.75, 0.7)  # the nominal OCP's drive margins on the front beside the robust plan


def fastest_figures(
    task: Task, methods: list[Method], samples: int, seed: int, scheduler: str | None, progress: bool = False
) -> tuple[dict[str, dict[str, float | None]], list[dict]]:
    """Per method, ``fastest_verified_s`` (the fastest plan that verifies on the nominal plant) and
    ``fastest_robust_s`` (the fastest that meets ``required_pass_rate`` on ``samples`` plants drawn
    with ``seed``), as honest task times: bisection on the method's speed knob; the robust plan is
    made to that rate on its own training plants (``optimal.robust.pass_rate``) and judged on these.
    And the front (with optimal or robust among the methods): the nominal OCP at each of
    ``FRONT_MARGINS`` and the robust plan, each row its duration [s], pass rate on these plants and
    plan time [s]."""

    plants = sample_plants(task.config.uncertainty, task.robot.n, samples, seed)
    required = task.config.verification.required_pass_rate
    out, front = {}, []
    with SamplePool(scheduler, progress) as pool:

        def rate(variant: Task, planned) -> float:
            results = pool.run(variant, {planned.method: (planned.motion, plan_summary(variant, planned))}, plants)
            return sum(r.passed for r in results[planned.method]) / len(plants)

        def verified(variant: Task):
            run = simulate(variant, plan(variant, method))
            return run.passed, run.metrics["arrival_s"]

        def robust(variant: Task):
            planned = plan(variant, method)
            return rate(variant, planned) >= required, simulate(variant, planned).metrics["arrival_s"]

        def row(method: Method, setting: str, variant: Task) -> dict:
            try:
                planned = plan(variant, method)
            except InfeasibleError as exc:
                return {"method": method.value, "setting": setting, "infeasible": str(exc)}
            return {
                "method": method.value,
                "setting": setting,
                "duration_s": planned.trajectory.duration,
                "arrival_s": simulate(variant, planned).metrics["arrival_s"],
                "pass_rate": rate(variant, planned),
                "plan_time_s": planned.plan_time_s,
            }

        for method in methods:
            if method is Method.ROBUST:
                target = task.variant(optimal={"robust": {"pass_rate": required}})
                front.append(row(method, f"pass rate {required:g} on its training plants", target))
                arrival = front[-1].get("arrival_s")  # it passes the nominal plant by construction
                met = front[-1].get("pass_rate", 0.0) >= required
                out[method.value] = {"fastest_verified_s": arrival, "fastest_robust_s": arrival if met else None}
                continue
            out[method.value] = {
                "fastest_verified_s": fastest(task, method, verified),
                "fastest_robust_s": fastest(task, method, robust),
            }
        if Method.OPTIMAL in methods or Method.ROBUST in methods:
            front[:0] = [
                row(Method.OPTIMAL, f"drive margin {m:g}", task.variant(optimal={"drive_margin": m}))
                for m in FRONT_MARGINS
            ]
    return out, front
