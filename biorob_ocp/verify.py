"""Verification of a simulated plan against every limit (``biorob-ocp check``), and JUnit XML."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .sim.metrics import tip_positions
from .sim.simulator import Simulation
from .task import Task


@dataclass(frozen=True)
class ConstraintCheck:
    """One verified constraint: the worst value seen, its limit, ``margin = limit - max``."""

    name: str
    joint: int | None   # 1-based, None for task-level constraints
    max: float
    limit: float
    margin: float
    passed: bool
    unit: str


def _check(name, joint, worst, limit, unit) -> ConstraintCheck:
    worst, limit = float(worst), float(limit)
    return ConstraintCheck(name, joint, worst, limit, limit - worst, bool(worst <= limit + 1e-9), unit)


def verify_simulation(task: Task, sim: Simulation, waypoints: list[dict]) -> list[ConstraintCheck]:
    """Every limit along a closed-loop run: drive (torque, current, voltage, motor speed), joint
    range, spring deflection, table clearance, waypoint accuracy, residual oscillation.

    ``waypoints`` are the plan's ``{name, time_s, position}``: the tip must be within tolerance of
    pick and place over the second half of their dwells, and still (peak-to-peak) during them and
    after the final arrival at home.
    """
    robot, cfg = task.robot, task.config.verification
    n = robot.n
    dtheta = sim.x[:, 3 * n:]
    current = np.abs(robot.motor_current(sim.tau_m)).max(axis=0)
    voltage = np.abs(robot.motor_voltage(sim.tau_m, dtheta)).max(axis=0)
    speed = np.abs(robot.motor_speed(dtheta)).max(axis=0)
    deflection = np.abs(robot.deflection(sim.q, sim.x[:, 2 * n:3 * n])).max(axis=0)
    out = [_check("simulation stable", None, float(bool(sim.diverged)), 0.0, "")]
    for j in range(n):
        out += [
            _check("motor torque", j + 1, np.abs(sim.tau_m[:, j]).max(), robot.max_torque, "Nm"),
            _check("motor current", j + 1, current[j], robot.max_current, "A"),
            _check("motor voltage", j + 1, voltage[j], robot.supply_voltage, "V"),
            _check("motor speed", j + 1, speed[j], robot.max_motor_speed[j], "rad/s"),
            _check("joint upper limit", j + 1, sim.q[:, j].max(), robot.q_upper[j], "rad"),
            _check("joint lower limit", j + 1, -sim.q[:, j].min(), -robot.q_lower[j], "rad"),
            _check("spring deflection", j + 1, deflection[j], robot.max_deflection[j], "rad"),
        ]
    tips = tip_positions(robot, sim.q)
    out.append(_check("table clearance", None, task.config.table_height - tips[:, 2].min(), 0.0, "m"))
    arrival = {w["name"]: w["time_s"] for w in waypoints}  # the last visit of each name
    dwell = {"pick": task.config.dwell.pick, "place": task.config.dwell.place}
    for name in ("pick", "place"):
        if name not in arrival:
            out.append(_check(f"waypoint accuracy ({name})", None, np.inf, cfg.waypoint_tolerance_mm, "mm"))
            continue
        t0 = arrival[name]
        held = (sim.t >= t0) & (sim.t <= t0 + dwell[name])
        late = (sim.t >= t0 + 0.5 * dwell[name]) & held
        error = 1e3 * np.linalg.norm(tips[late] - task.waypoints[name].position, axis=1).max() if late.any() \
            else np.inf
        out.append(_check(f"waypoint accuracy ({name})", None, error, cfg.waypoint_tolerance_mm, "mm"))
        ptp = 1e3 * np.ptp(tips[held], axis=0).max() if held.any() else np.inf
        out.append(_check(f"residual oscillation ({name})", None, ptp, cfg.residual_oscillation_mm, "mm"))
    final = sim.t >= max(w["time_s"] for w in waypoints)
    ptp = 1e3 * np.ptp(tips[final], axis=0).max() if final.sum() > 1 else np.inf
    out.append(_check("residual oscillation (final)", None, ptp, cfg.residual_oscillation_mm, "mm"))
    return out


def checks_as_dicts(checks: list[ConstraintCheck], **labels) -> list[dict]:
    return [{**asdict(c), **labels} for c in checks]


def write_junit(path: Path, runs: dict[tuple[str, str], list[ConstraintCheck]]) -> None:
    """JUnit XML: one test suite per (method, scenario), one test case per constraint."""
    suites = ET.Element("testsuites", name="biorob-ocp check")
    for (method, scenario), checks in runs.items():
        failures = sum(not c.passed for c in checks)
        suite = ET.SubElement(suites, "testsuite", name=f"{method}/{scenario}", tests=str(len(checks)),
                              failures=str(failures), errors="0")
        for c in checks:
            label = c.name if c.joint is None else f"{c.name} joint {c.joint}"
            case = ET.SubElement(suite, "testcase", classname=f"{method}.{scenario}", name=label)
            if not c.passed:
                failure = ET.SubElement(case, "failure", message=f"{c.max:.6g} {c.unit} exceeds {c.limit:.6g} {c.unit}")
                failure.text = f"margin {c.margin:.6g} {c.unit}"
    ET.ElementTree(suites).write(path, encoding="utf-8", xml_declaration=True)
