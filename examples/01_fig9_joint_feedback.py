"""Paper Fig. 9: full state feedback versus the reduced controller with motor sensors only.

Plans the default task with the filtered-cubic baseline, simulates it with both controllers and
plots the shoulder's tracking and the tip error. Writes out/examples/fig9_joint_feedback.png.
"""

import matplotlib.pyplot as plt
import numpy as np
from _common import DEFAULT_TASK, PAPER_CONTROLLER, output_dir

from biorob_ocp import Method, load_task, plan
from biorob_ocp.sim import get_scenario, simulate, simulation_metrics


def main():
    task = load_task(DEFAULT_TASK)
    motion = plan(task, Method.FILTERED_CUBIC).motion
    fig, (ax_q, ax_tip) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for controller in ("full-state", "motor-only"):
        settings = task.variant(simulation={"controller": controller, **PAPER_CONTROLLER}).config.simulation
        sim = simulate(task.robot, motion, settings, get_scenario("nominal"))
        metrics = simulation_metrics(task.robot, sim, settings.settle_tolerance_mm)
        tip_error = 1e3 * np.linalg.norm(sim.tip - sim.reference_tip, axis=1)
        ax_q.plot(sim.t, sim.q[:, 1], label=f"q2, {controller}")
        ax_tip.plot(sim.t, tip_error, label=controller)
        print(
            f"{controller:>10}: max tip error {metrics['max_tip_error_mm']:.1f} mm, residual oscillation "
            f"{metrics['residual_oscillation_mm']:.2f} mm, settle {metrics['settle_time_s']:.2f} s"
        )
    ax_q.plot(sim.t, sim.reference.q[: len(sim.t), 1], "k--", label="q2 desired")
    ax_q.set_ylabel("shoulder angle [rad]")
    ax_tip.set_ylabel("tip error [mm]")
    ax_tip.set_xlabel("time [s]")
    for ax in (ax_q, ax_tip):
        ax.grid(True)
        ax.legend()
    fig.suptitle("Fig. 9: joint feedback damps the elastic oscillation")
    path = output_dir() / "fig9_joint_feedback.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
