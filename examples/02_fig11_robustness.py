"""Paper Fig. 11: the controller under model errors (link-4 mass and all friction doubled) and
external torque pulses (5 Nm on joint 2 at 0.9-1.1 s, on joint 1 at 2.5-2.6 s).

Writes out/examples/fig11_robustness.png.
"""

import matplotlib.pyplot as plt
from _common import DEFAULT_TASK, PAPER_CONTROLLER, output_dir

from biorob_ocp import Method, load_task, plan
from biorob_ocp.sim import get_scenario, simulate, simulation_metrics


def main():
    task = load_task(DEFAULT_TASK)
    motion = plan(task, Method.FILTERED_CUBIC).motion
    settings = task.variant(simulation=PAPER_CONTROLLER).config.simulation
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, scenario in zip(axes, ("model-error", "disturbance")):
        nominal = simulate(task.robot, motion, settings, get_scenario("nominal"))
        sim = simulate(task.robot, motion, settings, get_scenario(scenario))
        metrics = simulation_metrics(task.robot, sim, settings.settle_tolerance_mm)
        for j in range(task.robot.n):
            (line,) = ax.plot(sim.t, sim.q[:, j], label=f"q{j + 1} {scenario}")
            ax.plot(nominal.t, nominal.reference.q[: len(nominal.t), j], "--", color=line.get_color(), lw=0.8)
        for pulse in get_scenario(scenario).pulses:
            ax.axvspan(pulse.start, pulse.end, color="grey", alpha=0.3)
        ax.set_ylabel("joint angle [rad]")
        ax.set_title(
            f"{scenario}: max joint error {metrics['max_joint_error_rad']:.3f} rad, "
            f"overshoot {metrics['overshoot_rad']:.3f} rad"
        )
        ax.grid(True)
        ax.legend(ncol=4, fontsize=7)
        print(
            f"{scenario:>12}: max joint error {metrics['max_joint_error_rad']:.3f} rad, max tip error "
            f"{metrics['max_tip_error_mm']:.1f} mm, overshoot {metrics['overshoot_rad']:.3f} rad"
        )
    axes[-1].set_xlabel("time [s]")
    path = output_dir() / "fig11_robustness.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
