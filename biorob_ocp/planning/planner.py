"""Plan a task with one method (timing, or the OCP of its problem), and write the plan out."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from biorob_ocp.common.cluster import SERIAL, Cluster
from biorob_ocp.common.files import PlannedMotion, atomic_directory, trajectory_columns, write_csv, write_json
from biorob_ocp.common.names import Method, ObjectiveKind, RobustFormulation
from biorob_ocp.common.progress import announce
from biorob_ocp.ocp.moves import Move, check_solver, solve_problem, stretched
from biorob_ocp.problems import BackedOff, DriveBackOff, MultiModel, check_spread, problem_for
from biorob_ocp.robot.inverse import MotorReference, motor_reference
from biorob_ocp.robot.trajectory import JointTrajectory
from biorob_ocp.task.definition import Task, check_static_feasibility
from biorob_ocp.timing.filtered_cubic import filtered_cubic
from biorob_ocp.timing.path_timing import retimed


class Status(Enum):
    """The status of a plan that was made; failures are raised as errors, never returned."""

    SUCCESS = "success"
    OPTIMAL = "optimal"


@dataclass(frozen=True)
class SolverReport:
    """How an optimal plan was solved: summed over its moves."""

    solver: str
    objective_kind: str
    iterations: int
    solve_time_s: float
    build_time_s: float
    objective: float
    intervals: int
    reintegration_error_rad: float
    drive_margin: float  # the share of the limits the plan was made within (tightened until it verified)
    robust: RobustReport | None = None  # a robust plan: the pass rate it reached and the plants it used

    def summary(self) -> dict:
        """The figures in ``summary.json`` (``robust`` only for a robust plan)."""
        out = dataclasses.asdict(self)
        if self.robust is None:
            del out["robust"]
        return out

    @staticmethod
    def of(task: Task, solved) -> SolverReport:
        """The figures of an :class:`~biorob_ocp.ocp.OptimalPlan` of ``task``."""
        cfg = task.config.optimal
        return SolverReport(
            cfg.solver.value,
            cfg.objective.value,
            solved.iterations,
            solved.solve_time_s,
            solved.build_time_s,
            solved.objective,
            solved.intervals,
            solved.reintegration_error_rad,
            cfg.drive_margin,
        )


@dataclass(frozen=True)
class Trial:
    """One back-off tried by the robust plan's search: the standard deviations, the plan's duration
    [s], its pass rate on the training plants (None: not planned, the OCP had no solution) and how
    many of them ran: a trial stops at the first plant that fails beyond what the target allows,
    its rate then counting the plants not run as passed (a bound from above, below the target)."""

    sigmas: float
    duration_s: float | None
    pass_rate: float | None
    plants_run: int


@dataclass(frozen=True)
class RobustReport:
    """How a robust plan meets its target: the training plants (``training_plants`` drawn with
    ``training_seed``, the nominal one beside them), the rate it reached on them, the back-off it
    took [standard deviations] and the trials of the search."""

    formulation: str
    pass_rate_target: float
    pass_rate: float
    training_plants: int
    training_seed: int
    sigmas: float
    most_failed: str | None  # the limit broken on most training plants
    trials: tuple[Trial, ...] = ()


@dataclass(frozen=True)
class Plan:
    """A planned motion: the joint trajectory, the motor set-points, how it was made and, for an
    optimal plan, the solver's figures and the solution (a warm start for a re-plan)."""

    method: Method
    status: Status
    trajectory: JointTrajectory
    motor: MotorReference
    plan_time_s: float
    report: SolverReport | None = None
    solution: object | None = None  # biorob_ocp.ocp.OptimalPlan

    @property
    def motion(self) -> PlannedMotion:
        """The plan as the trajectory CSV holds it."""
        return PlannedMotion.of(self.trajectory, self.motor)


def _time_parameterization(task: Task, method: Method) -> JointTrajectory:
    check_static_feasibility(task)
    if method is Method.FILTERED_CUBIC:
        return filtered_cubic(task)
    return retimed(task, method)


def make_plan(task: Task, method: Method = Method.OPTIMAL, warm_start: Plan | None = None) -> Plan:
    """Plan ``task`` with ``method``, as the method makes it (not yet checked in closed loop: see
    :func:`biorob_ocp.plan`): a joint trajectory, then motor set-points by eqs
    13-14; or, for ``optimal``, the task's OCP (``problems/``) on the elastic model, seeded by the
    configured time parameterization or by ``warm_start`` (a previous optimal plan of the same task
    structure); for ``robust``, the nominal OCP backed off by ``optimal.robust.drive_back_off``
    standard deviations of the plants' spread (``formulation: back-off``,
    :func:`~biorob_ocp.planning.planner.backed_off_plan`; the search for ``pass_rate`` is
    :func:`biorob_ocp.pipeline.robust.robust_plan`'s), or the multi-model OCP on
    ``optimal.robust.models`` plants (``multi-model``).

    Raises
    ------
    ~biorob_ocp.ConfigError
        a solver that does not solve the configured objective; a robust plan of an uncertainty set
        that holds the nominal plant only.
    ~biorob_ocp.InfeasibleError
        the path cannot be held or timed within the limits, or the OCP has no solution.
    """
    start = time.perf_counter()
    if method not in (Method.OPTIMAL, Method.ROBUST):
        traj = _time_parameterization(task, method)
        return Plan(method, Status.SUCCESS, traj, motor_reference(task.robot, traj), time.perf_counter() - start)
    robust = task.config.optimal.robust
    if method is Method.ROBUST and robust.formulation is RobustFormulation.BACK_OFF:
        check_spread(task)
        return backed_off_plan(task, robust_seed(task, warm_start), robust.drive_back_off)
    return _optimal(task, method, warm_start, start)


def _optimal(task: Task, method: Method, warm_start: Plan | None, start: float) -> Plan:
    cfg = task.config.optimal
    check_solver(task, robust=method is Method.ROBUST)
    check_static_feasibility(task, cfg.drive_margin)
    previous = warm_start.solution if warm_start is not None else None
    # a warm start of a min-time plan needs no guess (the min-effort durations come from one)
    guess = (
        None if previous is not None and cfg.objective is ObjectiveKind.MIN_TIME else make_plan(task, cfg.initial_guess)
    )
    guess_trajectory, guess_motor = (None, None) if guess is None else (guess.trajectory, guess.motor)
    if method is Method.OPTIMAL:
        solved = solve_problem(problem_for(task), guess_trajectory, guess_motor, previous)
    else:
        solved = _robust(MultiModel.of(problem_for(task)), guess_trajectory, guess_motor, previous)
    report = SolverReport.of(task, solved)
    return Plan(method, Status.OPTIMAL, solved.trajectory, solved.motor, time.perf_counter() - start, report, solved)


@dataclass(frozen=True)
class RobustSeed:
    """Where a back-off plan starts: the nominal optimum (not yet checked) and one standard
    deviation of the plants' spread along it (:class:`~biorob_ocp.problems.DriveBackOff`)."""

    plan: Plan
    spread: DriveBackOff


def robust_seed(task: Task, warm_start: Plan | None = None) -> RobustSeed:
    """The nominal optimum of ``task`` (from ``warm_start``, a plan of the same schedule) and the
    first-order spread of the task's plants along it under the controller."""
    nominal = make_plan(task, Method.OPTIMAL, warm_start)
    spread = DriveBackOff.along(task, problem_for(task).schedule(), nominal.trajectory, nominal.motor, 1.0)
    return RobustSeed(nominal, spread)


def backed_off_plan(task: Task, seed: RobustSeed, sigmas: float) -> Plan:
    """The nominal OCP with its motor rate, torque and joint range kept ``sigmas`` standard
    deviations of ``seed``'s spread inside its limits (matched at the same shares of each segment),
    warm started from ``seed``'s optimum; its figures count the seed's solve.

    Raises
    ------
    ~biorob_ocp.InfeasibleError
        the OCP has no solution.
    """
    start = time.perf_counter()
    problem = BackedOff(task, problem_for(task), seed.spread.scaled(sigmas) if sigmas > 0 else None)
    solved = solve_problem(problem, None, None, seed.plan.solution)
    first = seed.plan.solution
    solved = dataclasses.replace(
        solved,
        iterations=solved.iterations + first.iterations,
        solve_time_s=solved.solve_time_s + first.solve_time_s,
        build_time_s=solved.build_time_s + first.build_time_s,
    )
    elapsed = time.perf_counter() - start + seed.plan.plan_time_s
    return Plan(
        Method.ROBUST, Status.OPTIMAL, solved.trajectory, solved.motor, elapsed, SolverReport.of(task, solved), solved
    )


GAIN_TOLERANCE = 0.03  # the models' gain schedule has converged when no gain is off by more (relative)
GAIN_ROUNDS = 2  # at most this many damped robust solves (see _robust)
ROBUST_STRETCH = 1.5  # the robust plan's first guess: the nominal optimum this many times slower
# (robust plans measured 1.37x and 1.60x the nominal)
RESOLVE_BARRIER = 1e-4  # IPOPT's first barrier parameter for a robust solve warm started from the one before
# (its start pushed as far inside its bounds): the point-to-point move's second
# damped round took 40 iterations against 111 at a warm start's usual 1e-8; the
# default task's first, from the base gains' optimum, 181-185 against 458 cold at 1e-3


def _robust(problem, guess: JointTrajectory | None, guess_motor: MotorReference | None, previous):
    """The multi-model OCP with the models' gains scheduled along the plan's own path, as the
    simulator schedules them. Without a warm start the nominal OCP is solved first, from ``guess``:
    its optimum slowed down ``ROBUST_STRETCH`` times seeds the robust solve (on the point-to-point
    move the first robust round took 86-131 iterations over stretch factors 1.3-1.7, against 134
    from the Ruckig guess); the seed plan (the nominal optimum, or the warm start) places the
    models beyond the set's corners (``selection: sensitive``) and schedules their first gains.
    Where the simulator damps (``simulation.damping``), the models under the base gains alone are
    solved first (:meth:`~biorob_ocp.problems.MultiModel.on_base_gains`), and that optimum, with its
    multipliers, warm starts the damped solves (on the default task the damped solve stalls from the
    stretched nominal). The OCP is then solved again along its last solution's path (warm started,
    each warm solve from IPOPT's barrier ``RESOLVE_BARRIER``) while a gain is off by more than
    ``GAIN_TOLERANCE``, at most ``GAIN_ROUNDS`` damped solves: the rounds do not settle (the largest
    gain change stays 34-111 %, README "Robust plans"), and the second round's plan passes as many
    unseen plants as the fourth's, in fewer iterations (507 of 512 on the default task, 62 of 64 on
    the point-to-point move). The nominal solve counts in the iterations and times. The moves of a
    round are solved side by side on ``optimal.robust.scheduler``'s Dask cluster (a local one by
    default) when there are several."""
    moves = sum(isinstance(item, Move) for item in problem.schedule())
    scheduler = problem.task.config.optimal.robust.scheduler if moves > 1 else SERIAL
    with Cluster(scheduler, (str(problem.task.path), "optimal.robust.scheduler")) as cluster:
        rounds, lag, first_guess = [], None, None
        if previous is not None:
            seed = previous
        else:
            announce("the nominal seed")
            seed = solve_problem(problem.base, guess, guess_motor)
            rounds.append(seed)
            guess, guess_motor = stretched(seed, problem.schedule(), ROBUST_STRETCH, problem.task.robot)
            lag, first_guess = 0.0, (guess, guess_motor)
        if problem.needs_seed_plan:
            problem = type(problem).of(problem.base, PlannedMotion.of(seed.trajectory, seed.motor))
        problem = problem.along(seed, first_guess)
        base_gains = problem.on_base_gains() if previous is None else None
        if base_gains is not None:
            announce(f"robust solve on the base gains (it seeds the damped ones), {problem.models + 1} models")
            solved = solve_problem(base_gains, guess, guess_motor, None, lag, cluster)
            rounds.append(solved)
            guess, guess_motor, lag, previous = solved.trajectory, solved.motor, 0.0, solved
            problem = problem.along(solved, (guess, guess_motor))
        for count in range(1, GAIN_ROUNDS + 1):
            announce(f"robust solve {count} (of at most {GAIN_ROUNDS}), {problem.models + 1} models")
            solved = solve_problem(
                problem, guess, guess_motor, previous, lag, cluster, None if previous is None else RESOLVE_BARRIER
            )
            rounds.append(solved)
            rescheduled = problem.along(solved)
            converged = max(problem.gain_change(solved), problem.back_off_change(rescheduled)) < GAIN_TOLERANCE
            problem, previous = rescheduled, solved
            if converged:
                break
    return dataclasses.replace(
        solved,
        iterations=sum(r.iterations for r in rounds),
        solve_time_s=sum(r.solve_time_s for r in rounds),
        build_time_s=sum(r.build_time_s for r in rounds),
    )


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
        "task_kind": task.kind.value,
        "config_hash": task.config_hash,
        "robot": task.robot.name,
        "payload_kg": task.payload,
        "waypoints": [{"name": v.name, "time_s": v.time, "position": v.position} for v in p.trajectory.visits],
        "reference_peaks": reference_peaks(task, p),
        **(p.report.summary() if p.report is not None else {}),
    }


def write_plan(task: Task, p: Plan, out: Path) -> Path:
    """Write ``out/<method>/trajectory.csv`` and ``summary.json``, all or nothing."""
    target = Path(out) / p.method.value
    with atomic_directory(target) as tmp:
        write_csv(tmp / "trajectory.csv", trajectory_columns(task.robot.n), p.motion.table())
        write_json(tmp / "summary.json", plan_summary(task, p))
    return target
