"""Simulate a motion in closed loop and verify it against every limit: typed runs and their
checks, the windows a check judges, JUnit XML."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from biorob_ocp.common.config import ScenarioConfig
from biorob_ocp.common.errors import ConfigError
from biorob_ocp.common.files import PlannedMotion
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.safety.contact import contact_along, point_index
from biorob_ocp.safety.regions import REGIONS
from biorob_ocp.sim import get_scenario, simulation_metrics
from biorob_ocp.sim.simulator import Simulation, Tracking
from biorob_ocp.sim.simulator import simulate as closed_loop
from biorob_ocp.task.definition import Task
from biorob_ocp.world.clearance import clearances


@dataclass(frozen=True)
class ConstraintCheck:
    """One verified constraint: the worst value seen, its limit, ``margin = limit - max``."""

    name: str
    joint: int | None  # 1-based, None for task-level constraints
    max: float  # the worst value seen (a lower bound's: the least)
    limit: float
    margin: float  # how far the worst value is inside the limit (negative: broken)
    passed: bool
    unit: str
    bound: str = "upper"  # "upper": the value stays at most the limit; "lower": at least
    at_s: float | None = None  # when the worst value was seen [s], where the check says

    @property
    def broken(self) -> str:
        """How the limit is broken, in words: ``1.2 > 1 mm``."""
        sign = ">" if self.bound == "upper" else "<"
        return f"{self.max:.4g} {sign} {self.limit:.4g} {self.unit}"


def _check(name, joint, worst, limit, unit) -> ConstraintCheck:
    worst, limit = float(worst), float(limit)
    return ConstraintCheck(name, joint, worst, limit, limit - worst, bool(worst <= limit + 1e-9), unit)


def clearance_checks(task: Task, sim: Simulation) -> list[ConstraintCheck]:
    """Every checked pair of shapes (each link and the carried object against each obstacle and
    the table, the links against each other) at every step of the run: the worst distance [mm] and
    when, at least 0 (:func:`~biorob_ocp.world.clearance.clearances`, coal's exact distances)."""
    carried = sim.planned_payload >= task.payload - 1e-12 if task.payload > 0 else None
    out = []
    for c in clearances(task.arm, task.scene, sim.q, carried):
        worst = 1e3 * c.distance
        out.append(
            ConstraintCheck(c.name, None, worst, 0.0, worst, bool(worst >= -1e-6), "mm", "lower", float(sim.t[c.index]))
        )
    return out


CONTACT = "contact "  # the names of the contact rows start with it


def contact_checks(task: Task, sim: Simulation) -> list[ConstraintCheck]:
    """For each of the task's body regions and points, along the run: the point's speed against
    ``F_max / sqrt(mu k)`` (reported where its ratio to that limit is worst) and the energy a
    contact could receive (its motion's and the springs') against ``F_max^2 / (2k)``
    (:mod:`biorob_ocp.safety.contact`)."""
    safety, robot = task.config.safety, task.robot
    if not safety.regions or not safety.points:
        return []
    out = []
    points = tuple(point_index(robot, point) for point in safety.points)
    for point, along in zip(safety.points, contact_along(robot, points, sim.x, sim.payload)):
        for name in safety.regions:
            region = REGIONS[name]
            limit = along.speed_limit(region, safety.contact)
            k = int(np.argmax(along.speed / limit))  # where the speed is nearest its limit
            speed = _check(f"contact speed ({name}, {point})", None, along.speed[k], limit[k], "m/s")
            energy = along.energy(region)
            e = int(np.argmax(energy))
            worst = _check(
                f"contact energy ({name}, {point})", None, energy[e], region.energy_limit(safety.contact), "J"
            )
            out += [dataclasses.replace(speed, at_s=float(sim.t[k])), dataclasses.replace(worst, at_s=float(sim.t[e]))]
    return out


def collision_checks(sim: Simulation) -> list[ConstraintCheck]:
    """A collision scenario's rows: the contact's peak force against the region's permissible force
    (twice the quasi-static for a transient contact), and the force left on it at the end of the
    run (after the reaction) against the quasi-static one."""
    c = sim.collision
    region = REGIONS[c.region]
    return [
        _check(f"collision force ({c.region})", None, c.peak_force, c.limit, "N"),
        _check(f"clamping force ({c.region})", None, c.clamping_force, region.force, "N"),
    ]


def _judges_the_task(check: ConstraintCheck) -> bool:
    """Rows a collision run is not held to: the reaction abandons the task's waypoints and rests;
    the drive's limits and the contact rows judge a plan, not the arm knocked about by an impact
    (the springs can spin a motor past its rated speed then; the drive protects itself). It keeps
    stability, the joint range, the springs' deflection and the cell's clearances."""
    return check.name.startswith(("waypoint accuracy", "residual oscillation", "motor ", CONTACT))


def rest_windows(task: Task, summary: dict, end: float) -> dict[str, tuple[float, float]]:
    """Where the plan rests [s], from its summary's waypoint times: at each target (its dwell, or
    until ``end``) and, finally, from the end of the planned motion (its reference at rest, a
    filter's tail included) to ``end``."""
    arrival = {w["name"]: w["time_s"] for w in summary["waypoints"]}  # the last visit of each name
    windows = {}
    for name in task.targets:
        if name in arrival:
            rest = task.rest_after(name)
            windows[name] = (arrival[name], end if rest is None else arrival[name] + rest)
    windows["final"] = (max(max(arrival.values()), summary["duration_s"]), end)
    return windows


def judged_window(task: Task, name: str, rest: tuple[float, float], sim: Simulation) -> tuple[float, float]:
    """Where target ``name`` is judged within its rest [s]: at pick and place the
    ``grasp_window_s`` before the payload starts to change (the grasp, the release: found in the
    run's payload, else where the plan starts it: :meth:`~biorob_ocp.task.definition.Task.judged_after_arrival`); at a
    goal, all of the rest."""
    t0, t1 = rest
    if task.rest_after(name) is None:
        return t0, t1
    inside = np.flatnonzero((sim.t >= t0) & (sim.t <= t1))
    changing = inside[np.abs(sim.payload[inside] - sim.payload[inside[0]]) > 1e-12] if inside.size else inside
    change = float(sim.t[changing[0] - 1]) if changing.size else t0 + task.judged_after_arrival(name)[1]
    return task.grasp_window(change, t0)


def sag_mm(task: Task, sim: Simulation, summary: dict) -> dict[str, float]:
    """How far the tip sinks from its place at the grasp (release) while the payload changes, per
    target with a dwell [mm]: the largest distance from the tip's position at the grasp over the rest
    of the dwell."""
    windows = rest_windows(task, summary, float(sim.t[-1]))
    tips = sim.tip
    out = {}
    for name in task.targets:
        if name not in windows or task.rest_after(name) is None:
            continue
        change = judged_window(task, name, windows[name], sim)[1]
        after = (sim.t >= change) & (sim.t <= windows[name][1])
        at = int(np.searchsorted(sim.t, change))
        if after.any() and at < len(tips):
            out[name] = float(1e3 * np.linalg.norm(tips[after] - tips[at], axis=1).max())
    return out


def payload_at_targets(task: Task, sim: Simulation, summary: dict) -> dict[str, float]:
    """The payload [kg] the arm holds at pick (after the grasp) and place (before the release),
    estimated as the arm itself could: from its encoders (the springs' torques through its model's
    springs) while it rests there (:meth:`~biorob_ocp.robot.model.RobotModel.payload_held`)."""
    n = task.robot.n
    windows = rest_windows(task, summary, float(sim.t[-1]))
    out = {}
    for name in task.targets:
        if name not in windows or task.rest_after(name) is None:
            continue
        t0, t1 = windows[name]
        inside = (sim.t >= t0) & (sim.t <= t1)
        carried = (
            inside & (sim.planned_payload >= sim.planned_payload[inside].max() - 1e-12) & (sim.planned_payload > 0)
        )
        if carried.sum() >= 10:
            q, theta = sim.measured[carried, :n], sim.measured[carried, n:]
            out[name] = task.robot.payload_held(q, task.robot.spring_torque(task.robot.deflection(q, theta)))
    return out


def arrival_time(task: Task, sim: Simulation, summary: dict) -> float:
    """When the arm has truly arrived at its last waypoint [s]: from then on the tip stays within
    ``waypoint_tolerance_mm`` of it and still to ``residual_oscillation_mm`` peak-to-peak (inf if
    never within the run). A method's honest task time: a lagging filter or a ringing arm counts."""
    cfg = task.config.verification
    tips = 1e3 * sim.tip
    target = 1e3 * task.waypoints[summary["waypoints"][-1]["name"]].position
    error = np.maximum.accumulate(np.linalg.norm(tips - target, axis=1)[::-1])[::-1]
    spread = (np.maximum.accumulate(tips[::-1], axis=0) - np.minimum.accumulate(tips[::-1], axis=0))[::-1].max(axis=1)
    settled = np.flatnonzero((error <= cfg.waypoint_tolerance_mm) & (spread <= cfg.residual_oscillation_mm))
    return float(sim.t[settled[0]] - sim.t[0]) if settled.size else float("inf")


def verify_simulation(task: Task, sim: Simulation, summary: dict) -> list[ConstraintCheck]:
    """Every limit along a closed-loop run: drive (torque, current, voltage, motor speed), joint
    range, spring deflection, clearance of every pair of shapes, waypoint accuracy, residual oscillation.

    ``summary`` is the plan's (its waypoints ``{name, time_s, position}``, its duration). At pick
    and place the tip must be within tolerance and still (peak-to-peak) over
    ``verification.grasp_window_s`` before the grasp (the payload take-up begins) or the release:
    where the gripper closes or opens; the arm must be still once the planned motion has ended.
    At the goal of a joint move, within tolerance and still from the arrival to the end of the run.
    """
    robot, cfg = task.robot, task.config.verification
    n = robot.n
    dtheta = sim.x[:, 3 * n :]
    current = np.abs(robot.motor_current(sim.tau_m)).max(axis=0)
    voltage = np.abs(robot.motor_voltage(sim.tau_m, dtheta)).max(axis=0)
    speed = np.abs(robot.motor_speed(dtheta)).max(axis=0)
    deflection = np.abs(robot.deflection(sim.q, sim.x[:, 2 * n : 3 * n])).max(axis=0)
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
    tips = sim.tip
    out += clearance_checks(task, sim)
    out += contact_checks(task, sim)
    windows = rest_windows(task, summary, float(sim.t[-1]))
    for name in task.targets:
        if name not in windows:
            out.append(_check(f"waypoint accuracy ({name})", None, np.inf, cfg.waypoint_tolerance_mm, "mm"))
            continue
        t0, t1 = judged_window(task, name, windows[name], sim)
        held = (sim.t >= t0) & (sim.t <= t1)
        error = 1e3 * np.linalg.norm(tips[held] - task.waypoints[name].position, axis=1).max() if held.any() else np.inf
        out.append(_check(f"waypoint accuracy ({name})", None, error, cfg.waypoint_tolerance_mm, "mm"))
        ptp = 1e3 * np.ptp(tips[held], axis=0).max() if held.sum() > 1 else np.inf
        out.append(_check(f"residual oscillation ({name})", None, ptp, cfg.residual_oscillation_mm, "mm"))
    if windows["final"] != windows.get(task.targets[-1]):  # a final rest not judged as a target
        final = sim.t >= windows["final"][0]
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
        suite = ET.SubElement(
            suites, "testsuite", name=f"{method}/{scenario}", tests=str(len(checks)), failures=str(failures), errors="0"
        )
        for c in checks:
            label = c.name if c.joint is None else f"{c.name} joint {c.joint}"
            case = ET.SubElement(suite, "testcase", classname=f"{method}.{scenario}", name=label)
            if not c.passed:
                failure = ET.SubElement(case, "failure", message=f"limit broken: {c.broken}")
                failure.text = f"margin {c.margin:.6g} {c.unit}"
    ET.ElementTree(suites).write(path, encoding="utf-8", xml_declaration=True)


# ----------------------------------------------------------------------------- runs
@dataclass(frozen=True)
class Run:
    """One plan in one scenario: its motion, the plan summary, the closed-loop run, metrics and checks."""

    method: str
    scenario: str
    motion: PlannedMotion
    summary: dict | None
    sim: Simulation
    metrics: dict
    checks: list[ConstraintCheck]

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)


def simulated(task: Task, label: str, motion: PlannedMotion, summary: dict | None, scenario: str) -> Run:
    """:func:`verify_on_plant` in the named ``scenario``.

    Raises
    ------
    ~biorob_ocp.ConfigError
        a collision timed outside the motion.
    """
    plant = get_scenario(scenario, task.config.scenarios)
    hit = plant.collision
    duration = float(motion.t[-1] - motion.t[0])
    if hit is not None and hit.at_s is not None and hit.at_s > duration:
        in_file = scenario.endswith((".yaml", ".yml"))
        raise ConfigError(
            scenario if in_file else str(task.path),
            "collision.at_s" if in_file else f"scenarios.{scenario}.collision.at_s",
            f"{hit.at_s:g} s is after the end of the {label} plan ({duration:.3f} s)",
            "give a time within the motion",
        )
    return verify_on_plant(task, motion, summary, plant, label, scenario)


def verify_on_plant(
    task: Task,
    motion: PlannedMotion,
    summary: dict | None,
    plant: ScenarioConfig,
    label: str = "",
    scenario: str = "",
    plant_robot: RobotModel | None = None,
    prepared: Tracking | None = None,
) -> Run:
    """Simulate a motion in closed loop on ``plant`` and verify it (without a plan ``summary``:
    metrics only). The controller uses ``task.robot``; the plant is ``plant_robot`` (default: the
    same) with ``plant``'s errors, e.g. the true arm beside an identified model. ``prepared``: the
    motion's :func:`~biorob_ocp.sim.simulator.tracking`, if already set up."""
    settings = task.config.simulation
    sim = closed_loop(task.robot, prepared or motion, settings, plant, plant=plant_robot, safety=task.config.safety)
    windows = rest_windows(task, summary, sim.t[-1]) if summary else None
    metrics = {
        "method": label,
        "scenario": scenario,
        **simulation_metrics(task.robot, sim, settings.settle_tolerance_mm, windows),
    }
    checks = verify_simulation(task, sim, summary) if summary else []
    if sim.collision is not None:
        metrics["collision"] = sim.collision.as_dict()
        checks = collision_checks(sim) + [c for c in checks if not _judges_the_task(c)]
    if summary:
        metrics["sag_mm"] = sag_mm(task, sim, summary)
        metrics["arrival_s"] = arrival_time(task, sim, summary)
        metrics["payload_estimate_kg"] = payload_at_targets(task, sim, summary)
    return Run(label, scenario, motion, summary, sim, metrics, checks)


def scenario_label(name: str) -> str:
    """The folder name of a scenario: its name, or a scenario file's stem."""
    return Path(name).stem if name.endswith((".yaml", ".yml")) else name


def check_scenarios(task: Task, names: list[str] | None) -> list[str]:
    """The scenarios to run (default: the task's); unknown names are bad input before any work."""
    names = names or [task.config.simulation.scenario]
    for name in names:
        get_scenario(name, task.config.scenarios)
    return names
