"""Plan a task with one method and write it out (``biorob-ocp plan``)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np

from .inverse import MotorReference, motor_reference
from .retiming import check_static_feasibility, retimed
from .results import PlannedMotion, atomic_directory, trajectory_columns, write_csv, write_json
from .task import Task
from .timing import JointTrajectory, filtered_cubic


class Method(Enum):
    FILTERED_CUBIC = "filtered-cubic"
    RUCKIG = "ruckig"
    TOPPRA = "toppra"
    OPTIMAL = "optimal"


class Status(Enum):
    """The status of a plan that was made; failures are raised as errors, never returned."""

    SUCCESS = "success"
    OPTIMAL = "optimal"


@dataclass(frozen=True)
class Plan:
    """A planned motion: the joint trajectory, the motor set-points, and how it was made."""

    method: Method
    status: Status
    trajectory: JointTrajectory
    motor: MotorReference
    plan_time_s: float
    details: dict = field(default_factory=dict)


def _time_parameterization(task: Task, method: Method) -> JointTrajectory:
    if method is Method.FILTERED_CUBIC:
        check_static_feasibility(task)
        return filtered_cubic(task)
    if method in (Method.RUCKIG, Method.TOPPRA):
        return retimed(task, method.value)
    raise ValueError(f"{method.value} is not a time parameterization")


def plan(task: Task, method: Method, warm_start=None) -> Plan:
    """Plan ``task`` with ``method``: a joint trajectory, then motor set-points by eqs 13-14; or,
    for ``optimal``, the OCP on the elastic model started from the configured initial guess
    (``warm_start``: a previous optimal Plan of the same task structure)."""
    start = time.perf_counter()
    if method is Method.OPTIMAL:
        from .problems.pick_place import solve_pick_place

        guess = plan(task, Method(task.config.optimal.initial_guess))
        solved = solve_pick_place(task, guess, warm_start.details["solution"] if warm_start else None)
        details = {"iterations": solved.iterations, "solve_time_s": solved.solve_time_s,
                   "build_time_s": solved.build_time_s, "objective": solved.objective,
                   "reintegration_error_rad": solved.reintegration_error_rad,
                   "intervals": sum(len(s.U[0]) for s in solved.solutions),
                   "solver": task.config.optimal.solver, "objective_kind": task.config.optimal.objective,
                   "solution": solved}
        return Plan(method, Status.OPTIMAL, solved.trajectory, solved.motor, time.perf_counter() - start, details)
    traj = _time_parameterization(task, method)
    motor = motor_reference(task.robot, traj)
    return Plan(method, Status.SUCCESS, traj, motor, time.perf_counter() - start)


def reference_peaks(task: Task, p: Plan) -> dict:
    """Peak values of the planned motor set-points against the robot's limits."""
    robot, traj, motor = task.robot, p.trajectory, p.motor
    deflection = robot.deflection(traj.q, motor.theta)
    return {
        "motor_torque_nm": np.abs(motor.tau_m).max(axis=0),
        "current_a": np.abs(robot.motor_current(motor.tau_m)).max(axis=0),
        "voltage_v": np.abs(robot.motor_voltage(motor.tau_m, motor.dtheta)).max(axis=0),
        "motor_speed_rad_s": np.abs(robot.motor_speed(motor.dtheta)).max(axis=0),
        "spring_deflection_rad": np.abs(deflection).max(axis=0),
        "limits": {
            "motor_torque_nm": robot.max_torque,
            "current_a": robot.max_current,
            "voltage_v": robot.supply_voltage,
            "motor_speed_rad_s": robot.max_motor_speed,
            "spring_deflection_rad": robot.max_deflection,
        },
    }


def plan_summary(task: Task, p: Plan) -> dict:
    """The ``summary.json`` of a plan."""
    return {
        "method": p.method.value,
        "status": p.status.value,
        "duration_s": p.trajectory.duration,
        "plan_time_s": p.plan_time_s,
        "task": str(task.path),
        "config_hash": task.config_hash,
        "robot": task.robot.name,
        "payload_kg": task.payload,
        "waypoints": [{"name": v.name, "time_s": v.time, "position": v.position} for v in p.trajectory.visits],
        "reference_peaks": reference_peaks(task, p),
        **{k: v for k, v in p.details.items() if k != "solution"},
    }


def planned_motion(p: Plan) -> PlannedMotion:
    """The plan as the trajectory CSV holds it."""
    traj, motor = p.trajectory, p.motor
    return PlannedMotion(traj.t, traj.q, traj.dq, motor.theta, motor.dtheta, motor.tau_m, traj.payload[0])


def write_plan(task: Task, p: Plan, out: Path) -> Path:
    """Write ``out/<method>/trajectory.csv`` and ``summary.json``, all or nothing."""
    target = Path(out) / p.method.value
    with atomic_directory(target) as tmp:
        write_csv(tmp / "trajectory.csv", trajectory_columns(task.robot.n), planned_motion(p).table())
        write_json(tmp / "summary.json", plan_summary(task, p))
    return target
