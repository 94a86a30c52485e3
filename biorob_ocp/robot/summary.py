"""A readable per-joint summary of a robot model (``biorob-ocp model``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biorob_ocp.robot.model import RobotModel


@dataclass(frozen=True)
class JointSummary:
    name: str
    motor_inertia: float  # reflected I_m [kg m^2]
    motor_damping: float  # reflected D_m [Nms/rad]
    stiffness: float  # local spring stiffness at the static deflection [Nm/rad]
    gravity_load: float  # g_i(q) [Nm]
    static_deflection: float  # [rad]
    natural_frequency: float  # locked-motor link oscillation sqrt(k / M_ii) [Hz]


def summarize(robot: RobotModel, q, payload: float) -> list[JointSummary]:
    """Per-joint figures at pose q [rad] with a payload [kg] at the tip."""
    q = np.asarray(q, dtype=float)
    gravity = robot.gravity(q, payload)
    tau_e = robot.spring_torque_from_link_torque(gravity)
    deflection = robot.spring_deflection(tau_e)
    inertia = np.diag(robot.mass_matrix(q, payload))
    stiffness = np.array([s.stiffness(d) for s, d in zip(robot.springs, deflection)])
    return [
        JointSummary(
            robot.joint_names[i],
            robot.motor_inertia[i],
            robot.motor_damping[i],
            stiffness[i],
            gravity[i],
            deflection[i],
            np.sqrt(stiffness[i] / inertia[i]) / (2 * np.pi),
        )
        for i in range(robot.n)
    ]


def format_summary(robot: RobotModel, q, payload: float) -> str:
    """The text table printed by ``biorob-ocp model``."""
    rows = summarize(robot, q, payload)
    lines = [
        f"{robot.name}: {robot.n} joints, links {robot.link_mass.sum():.2f} kg, payload {payload:.2f} kg",
        f"pose q = [{', '.join(f'{v:.3f}' for v in q)}] rad, tip at "
        f"[{', '.join(f'{v:.3f}' for v in robot.tip_position(q))}] m",
        f"limits: motor torque {robot.max_torque:g} Nm, supply {robot.supply_voltage:g} V, "
        f"current {robot.max_current:g} A",
        "",
        f"{'joint':<16}{'I_m':>9}{'D_m':>9}{'k_e':>9}{'g(q)':>9}{'deflect':>9}{'f_lock':>8}{'z':>6}{'dq_max':>8}",
        f"{'':<16}{'kg m2':>9}{'Nms/rad':>9}{'Nm/rad':>9}{'Nm':>9}{'rad':>9}{'Hz':>8}{'':>6}{'rad/s':>8}",
    ]
    for i, r in enumerate(rows):
        lines.append(
            f"{r.name:<16}{r.motor_inertia:>9.4f}{r.motor_damping:>9.4f}{r.stiffness:>9.2f}"
            f"{r.gravity_load:>9.3f}{r.static_deflection:>9.4f}{r.natural_frequency:>8.2f}"
            f"{robot.gear_ratio[i]:>6.0f}{robot.max_joint_speed[i]:>8.2f}"
        )
    return "\n".join(lines)
