"""The comparison of every method on one task (``biorob-ocp compare``): table, JSON and plots."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .files import atomic_directory, write_json
from .names import Method
from .task import Task
from .verification import Run, check_scenarios, rest_windows, run_methods

COMPARED = ("duration_s", "rms_joint_error_rad", "max_joint_error_rad", "max_tip_error_mm",
            "residual_oscillation_mm", "settle_time_s", "peak_motor_torque_nm", "peak_voltage_v",
            "peak_current_a", "electrical_energy_j", "constraints_passed", "plan_time_s")


def comparison(runs: list[Run]) -> dict:
    """``comparison.json``: per method, the figures of its run (the first scenario)."""
    methods = {}
    for run in runs:
        if run.method in methods:
            continue
        m = run.metrics
        methods[run.method] = {
            **{k: m[k] for k in COMPARED if k in m},
            "duration_s": run.summary["duration_s"],
            "plan_time_s": run.summary["plan_time_s"],
            "constraints_passed": run.passed,
            "scenario": run.scenario,
            "status": run.summary["status"],
        }
    return {"methods": methods}


def comparison_markdown(data: dict) -> str:
    """The table a person reads, one row per method."""
    columns = [("duration [s]", "duration_s", "{:.3f}"), ("RMS err [rad]", "rms_joint_error_rad", "{:.4f}"),
               ("max tip err [mm]", "max_tip_error_mm", "{:.2f}"),
               ("residual osc. [mm]", "residual_oscillation_mm", "{:.3f}"), ("settle [s]", "settle_time_s", "{:.3f}"),
               ("peak torque [Nm]", "peak_motor_torque_nm", "{:.2f}"), ("peak voltage [V]", "peak_voltage_v", "{:.1f}"),
               ("peak current [A]", "peak_current_a", "{:.2f}"), ("energy [J]", "electrical_energy_j", "{:.1f}"),
               ("limits hold", "constraints_passed", "{}"), ("plan time [s]", "plan_time_s", "{:.2f}")]
    lines = ["| method | " + " | ".join(c[0] for c in columns) + " |",
             "|---|" + "---:|" * len(columns)]
    for name, row in data["methods"].items():
        cells = []
        for _, key, fmt in columns:
            value = row.get(key)
            cells.append("n/a" if value is None or (isinstance(value, float) and not np.isfinite(value))
                         else ("yes" if value is True else "no" if value is False else fmt.format(value)))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    scenario = next(iter(data["methods"].values()))["scenario"] if data["methods"] else ""
    return f"Scenario: {scenario}\n\n" + "\n".join(lines) + "\n"


def write_plots(task: Task, runs: list[Run], folder: Path) -> list[Path]:
    """PNG plots: joint and motor trajectories, tip path (3-D and top view), torque against its
    limit, tracking error, residual oscillation at place."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .sim.metrics import tip_positions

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
        tips = tip_positions(robot, run.sim.q)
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
        ref = tip_positions(robot, run.sim.reference.q[: len(run.sim.t)])
        tips = tip_positions(robot, run.sim.q)
        ax_err.semilogy(run.sim.t, 1e3 * np.linalg.norm(tips - ref, axis=1) + 1e-6, label=name)
        t0, t1 = rest_windows(task, run.summary["waypoints"], run.sim.t[-1])[target]
        window = (run.sim.t >= t0) & (run.sim.t <= t1)
        offset = 1e3 * (tips[window] - task.waypoints[target].position)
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


def write_comparison(task: Task, runs: list[Run], folder: Path) -> dict:
    data = comparison(runs)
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


def compare(task: Task, out: Path, scenario: str | None = None, methods: list[Method] = tuple(Method),
            progress: bool = False) -> Comparison:
    """Plan, simulate and verify every method in one scenario (default: the task's); writes
    ``out/`` (plans, runs, ``comparison.json``, ``comparison.md``, plots) all or nothing."""
    scenarios = check_scenarios(task, [scenario] if scenario else None)
    out = Path(out)
    with atomic_directory(out) as tmp:
        runs = run_methods(task, list(methods), scenarios, tmp, previous=out if out.is_dir() else None,
                           progress=progress)
        data = write_comparison(task, runs, tmp)
    return Comparison(tuple(runs), data)
