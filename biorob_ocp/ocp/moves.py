"""Rest-to-rest moves: what a task's OCP is made of, and everything between a solution and a plan.

A task's schedule is a sequence of :class:`Move` (an OCP from rest to rest over its phases) and
:class:`Hold` (the arm still while the payload changes, e.g. a grasp). This module builds each
move's OCP from the problem's blocks, seeds it from any planned :class:`JointTrajectory`, solves
it, guards the solution by a fine re-integration, and samples the result into one trajectory and
motor reference.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol

import casadi as ca
import numpy as np

from biorob_ocp.common.cluster import Cluster, held
from biorob_ocp.common.compile import compiled_in_background
from biorob_ocp.common.errors import ConfigError, InfeasibleError
from biorob_ocp.common.names import ObjectiveKind, options
from biorob_ocp.ocp.constraints import Bounds, PathConstraint, drive_constraints
from biorob_ocp.ocp.dynamics import rk4_integrator
from biorob_ocp.ocp.objectives import Objective
from biorob_ocp.ocp.problem import OCP, Solution, SolveStatus
from biorob_ocp.ocp.solvers import SOLVERS, SolverOptions, solve
from biorob_ocp.ocp.transcription import Phase, Transcription, Values
from biorob_ocp.robot.inverse import MotorReference, motor_reference
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.robot.trajectory import JointTrajectory, Visit, payload_schedule, sample_count
from biorob_ocp.task.definition import Segment, Task

STAGE_FRACTIONS = np.array([0.0, 0.5, 0.5, 1.0])  # RK4 stage times within a substep


@dataclass(frozen=True)
class Move:
    """Segments of the path between two full rests (one phase each), the payload they carry [kg]
    and the rest states at both ends (springs at their static equilibrium)."""

    segments: tuple[Segment, ...]
    payload: float
    x_start: np.ndarray
    x_end: np.ndarray


@dataclass(frozen=True)
class Hold:
    """The arm held still at a rest while the payload changes (``segment`` is the task's dwell)."""

    segment: Segment


class Problem(Protocol):
    """What a problem provides (``problems/``): its task, the schedule of moves and holds, the
    task's own path constraints on a move's transcription, and each move's objective; a
    multi-model problem also its number of model plants, their steps per interval, the rows of a
    plant's state and of a step's stage variables (``model_sizes``), their constraints
    (``complete``) and their initial guess."""

    task: Task
    models: int

    def schedule(self) -> tuple[Move | Hold, ...]: ...

    def path_constraints(self, move: Move, tr: Transcription) -> list[PathConstraint]: ...

    def objective(self, move: Move) -> Objective: ...

    def model_substeps(self, guess_durations: list[float]) -> int: ...

    def model_sizes(self) -> tuple[int, int]: ...

    def complete(self, ocp: OCP, move: Move) -> None: ...

    def model_guess(
        self, tr: Transcription, move: Move, nominal: Values
    ) -> tuple[tuple[np.ndarray, np.ndarray], ...]: ...


@dataclass(frozen=True)
class OptimalPlan:
    """The solved moves, the sampled trajectory, the motor reference and the solver figures."""

    solutions: tuple[Solution, ...]
    trajectory: JointTrajectory
    motor: MotorReference
    iterations: int
    solve_time_s: float
    build_time_s: float
    objective: float
    intervals: int
    reintegration_error_rad: float  # largest joint-angle gap of a node to its fine re-integration
    guess_durations: tuple[
        tuple[float, ...], ...
    ] = ()  # per move, the phase durations its transcription was built on [s]


class OptimalControlFailure(InfeasibleError):
    """The solver did not find an optimal solution; names the constraint that binds most."""

    def __init__(self, status: SolveStatus, constraint: str, violation: float, move: int, moves: int):
        super().__init__(constraint, f"{status.value} in move {move} of {moves} (largest violation {violation:.3g})")
        self.status = status


# ----------------------------------------------------------------------------- building
def transcription(
    task: Task,
    move: Move,
    guess_durations: list[float],
    models: int = 0,
    model_substeps: int = 1,
    model_sizes: tuple[int, int] = (0, 0),
) -> Transcription:
    """The move's transcription; phase durations free around the guess [s] (fixed for min-effort)."""
    cfg = task.config.optimal
    fixed = cfg.objective is ObjectiveKind.MIN_EFFORT
    phases = []
    for seg, guess in zip(move.segments, guess_durations):
        length = guess * cfg.effort_duration_factor
        bounds = (length, length) if fixed else (0.05, 10.0 * guess + 1.0)
        phases.append(Phase(seg.name, cfg.intervals_per_phase, move.payload, bounds))
    return Transcription(task.robot, tuple(phases), cfg.substeps, models, model_substeps, *model_sizes)


def move_transcription(problem: Problem, move: Move, guess_durations: list[float]) -> Transcription:
    """The transcription of one move of ``problem`` (its model plants included)."""
    return transcription(
        problem.task,
        move,
        guess_durations,
        problem.models,
        problem.model_substeps(guess_durations),
        problem.model_sizes(),
    )


def build_ocp(problem: Problem, move: Move, guess_durations: list[float]) -> OCP:
    """One move's OCP: drive limits (with the planning margin), the problem's path constraints,
    the default box bounds between the move's rests (the joint range backed off by
    ``optimal.joint_margin_rad``), the problem's objective."""
    task = problem.task
    tr = move_transcription(problem, move, guess_durations)
    drive = task.robot.drive_limits(task.config.optimal.drive_margin)
    ocp = OCP(
        tr,
        drive_constraints(tr, drive) + problem.path_constraints(move, tr),
        Bounds.default(tr, drive, move.x_start, move.x_end, task.config.optimal.joint_margin_rad),
        problem.objective(move),
    )
    problem.complete(ocp, move)
    return ocp


# ----------------------------------------------------------------------------- initial guess
def _interp(t_new, t, values):
    return np.column_stack([np.interp(t_new, t, values[:, i]) for i in range(values.shape[1])])


def guess_from_trajectory(
    tr: Transcription, trajectory: JointTrajectory, motor: MotorReference, windows: list[tuple[float, float]]
) -> Values:
    """A guess of the nominal variables: a planned motion (joint trajectory and its motor
    reference) sampled on the node grid, each phase over its time window [s]."""
    S = tr.substeps
    t, x = trajectory.t, np.column_stack([trajectory.q, trajectory.dq, motor.theta, motor.dtheta])
    node_t, stage_t = [], []
    for (t0, t1), phase in zip(windows, tr.phases):
        grid = np.linspace(t0, t1, phase.intervals + 1)
        node_t.append(grid if not node_t else grid[1:])
        h = (t1 - t0) / phase.intervals
        sub = (np.arange(S)[:, None] + STAGE_FRACTIONS[None, :]).ravel() * h / S
        stage_t.append(grid[:-1, None] + sub[None, :])
    node_t, stage_t = np.concatenate(node_t), np.vstack(stage_t)
    A = np.stack([_interp(stage_t[:, j], t, trajectory.ddq) for j in range(stage_t.shape[1])], axis=1)
    values = Values(
        np.array([t1 - t0 for t0, t1 in windows]),
        _interp(node_t, t, x).T,
        _interp(node_t[:-1], t, motor.tau_m).T,
        A.reshape(A.shape[0], -1).T,
    )
    return values


def phase_windows(
    schedule: tuple[Move | Hold, ...], trajectory: JointTrajectory, lag: float, dt: float
) -> list[tuple[float, float]]:
    """Raw (unsmoothed) start and end times [s] of each moving segment of a planned trajectory: a
    segment ends at its visit (less the smoothing ``lag``), and starts where the previous one
    ended or, after a hold, where the hold ended."""
    ends = iter(max(v.time - lag, 0.0) for v in trajectory.visits[1:])
    windows, start = [], 0.0
    for item in schedule:
        if isinstance(item, Hold):
            start += sample_count(item.segment.duration, dt) * dt
            continue
        for _ in item.segments:
            end = next(ends)
            windows.append((start, end))
            start = end
    return windows


def first_move(problem: Problem, trajectory: JointTrajectory, motor: MotorReference) -> tuple[OCP, np.ndarray]:
    """The OCP of the first move of ``problem``'s schedule on a planned motion's phase windows (the
    retiming filters' lag taken off, as :func:`solve_problem` does), and its start: the motion in
    the transcription's layout. A move alone, for benchmarks and tests."""
    task, schedule = problem.task, problem.schedule()
    move = schedule[0]
    windows = phase_windows(schedule, trajectory, sum(task.config.retiming.time_constants), task.config.sample_time)[
        : len(move.segments)
    ]
    built = build_ocp(problem, move, [b - a for a, b in windows])
    return built, built.transcription.pack(guess_from_trajectory(built.transcription, trajectory, motor, windows))


def stretched(
    plan: OptimalPlan, schedule: tuple[Move | Hold, ...], factor: float, robot: RobotModel
) -> tuple[JointTrajectory, MotorReference]:
    """``plan`` with every move slowed down ``factor`` times along the same path (holds kept), and
    its motor reference by eqs 13-14: a guess for a problem whose optimum is slower (robust)."""
    t, dt = plan.trajectory.t, plan.trajectory.dt
    source, target = [0.0], [0.0]  # knots of the piecewise-linear time map [s]
    solutions = iter(plan.solutions)
    for item in schedule:
        length = (
            sample_count(item.segment.duration, dt) * dt if isinstance(item, Hold) else float(sum(next(solutions).T))
        )
        source.append(source[-1] + length)
        target.append(target[-1] + (length if isinstance(item, Hold) else factor * length))
    t_new = np.arange(sample_count(target[-1], dt) + 1) * dt
    at = np.interp(t_new, target, source)
    resampled = np.stack([_interp(at, t, plan.trajectory.derivatives[k]) / factor**k for k in range(3)])
    d3q = np.gradient(resampled[2], dt, axis=0)  # rates scale by 1 / factor in a move; a hold is still
    jets = np.concatenate([resampled, [d3q, np.gradient(d3q, dt, axis=0)]])
    payload = np.array([np.interp(at, t, row) for row in plan.trajectory.payload])
    visits = tuple(
        dataclasses.replace(v, time=float(np.interp(v.time, source, target))) for v in plan.trajectory.visits
    )
    trajectory = JointTrajectory(t_new, jets, payload, visits)
    return trajectory, motor_reference(robot, trajectory)


# ----------------------------------------------------------------------------- accuracy
def reintegration_error(tr: Transcription, sol: Solution, substeps: int = 20) -> np.ndarray:
    """Per interval, the largest joint-angle gap [rad] between the next node and the interval
    re-integrated with ``substeps`` RK4 steps on the explicit ODE, shape (N,)."""
    fine = rk4_integrator(tr.robot, substeps).map(tr.intervals)
    ends = np.array(fine(sol.X[:, :-1], sol.U, tr.interval_lengths(sol.T)[None, :], tr.payloads()[None, :]))
    return np.abs(ends[: tr.robot.n] - sol.X[: tr.robot.n, 1:]).max(axis=0)


def guarded(tr: Transcription, sol: Solution, tolerance: float) -> tuple[Solution, float]:
    """The solution, marked ``inaccurate`` where a node lies more than ``tolerance`` [rad] from its
    fine re-integration; and that largest gap."""
    if sol.status is not SolveStatus.OPTIMAL:
        return sol, 0.0
    error = float(reintegration_error(tr, sol).max())
    if error > tolerance:
        sol = dataclasses.replace(
            sol,
            status=SolveStatus.INACCURATE,
            worst_constraint=(
                f"re-integration error {error:.3g} rad > {tolerance:g}: the shooting intervals are too long; raise "
                "optimal.intervals_per_phase"
            ),
            worst_violation=error,
        )
    return sol, error


# ----------------------------------------------------------------------------- sampling
@lru_cache(maxsize=64)
def _substeps(robot: RobotModel, steps: int):
    """``steps`` RK4 steps of one interval, every state returned (mapaccum)."""
    return rk4_integrator(robot, 1).mapaccum(steps)


def sample_solution(tr: Transcription, sol: Solution, t0: float, dt: float):
    """States integrated (RK4, step <= dt) from each node with the interval's torque held.

    Returns times (M,), states (M, 4n), torques (M, n) and payloads (M,), the last node excluded.
    The intervals of a phase (one length) are integrated in one mapped call.
    """
    times, states, torques, payloads = [], [], [], []
    clock = t0
    for index, (phase, h) in enumerate(zip(tr.phases, np.asarray(sol.T) / [p.intervals for p in tr.phases])):
        nodes = list(tr.phase_nodes(index))[:-1]
        x0, u = sol.X[:, nodes], sol.U[:, nodes]
        steps, count = max(1, sample_count(h, dt)), len(nodes)
        held = np.repeat(u, steps, axis=1)  # the torque of each step
        path = np.array(_substeps(tr.robot, steps).map(count)(x0, held, h / steps, phase.payload))
        # per interval: its node, then the states after its first steps - 1 steps
        path = np.concatenate([x0[:, :, None], path.reshape(-1, count, steps)[:, :, :-1]], axis=2)
        states.append(path.reshape(path.shape[0], -1).T)
        times.append(clock + (np.arange(count)[:, None] * h + np.arange(steps)[None, :] * (h / steps)).ravel())
        torques.append(held.T)
        payloads.append(np.full(count * steps, phase.payload))
        clock += count * h
    return np.concatenate(times), np.vstack(states), np.vstack(torques), np.concatenate(payloads)


def sample_hold(robot: RobotModel, hold: Hold, t0: float, dt: float):
    """The arm still at the hold's waypoint while the payload ramps: eq 15 and eq 14, from t0 on."""
    seg = hold.segment
    t = t0 + np.arange(sample_count(seg.duration, dt)) * dt
    payload = payload_schedule(t, [(t0, seg.duration, *seg.payload)])
    jets = np.zeros((5, t.size, robot.n))
    jets[0] = seg.samples[0]
    ref = motor_reference(robot, JointTrajectory(t, jets, payload, ()))
    return t, np.column_stack([jets[0], jets[1], ref.theta, ref.dtheta]), ref.tau_m, payload[0]


@lru_cache(maxsize=8)
def _ode(robot: RobotModel) -> ca.Function:
    """The explicit ODE, compiled (:func:`~biorob_ocp.common.compile.compiled_in_background`)."""
    return compiled_in_background(robot.symbolic.ode)


def _trajectory(robot: RobotModel, t, x, u, payload, visits) -> tuple[JointTrajectory, MotorReference]:
    """JointTrajectory and MotorReference from integrated states (accelerations from the ODE)."""
    n = robot.n
    ode = _ode(robot).map(len(t))
    xdot = np.array(ode(x.T, u.T, np.zeros((n, len(t))), payload[None, :])).T
    q, dq, theta, dtheta = x[:, :n], x[:, n : 2 * n], x[:, 2 * n : 3 * n], x[:, 3 * n :]
    derivatives = np.full((5, len(t), n), np.nan)  # third and fourth derivatives: not part of an OCP plan
    derivatives[0], derivatives[1], derivatives[2] = q, dq, xdot[:, n : 2 * n]
    jets = np.zeros((3, len(t)))
    jets[0] = payload
    tau_e = robot.spring_torque(robot.deflection(q, theta))
    return (JointTrajectory(t, derivatives, jets, visits), MotorReference(theta, dtheta, xdot[:, 3 * n :], tau_e, u))


# ----------------------------------------------------------------------------- solving
@dataclass(frozen=True)
class _MoveStart:
    """A move ready to solve: its phase durations [s] (what its OCP is built on), transcription,
    start in that layout and multipliers (a warm start's, else None)."""

    durations: tuple[float, ...]
    transcription: Transcription
    start: np.ndarray
    multipliers: tuple[np.ndarray, np.ndarray] | None


def _solve_move(
    problem: Problem, index: int, durations: tuple[float, ...], start: np.ndarray, multipliers, barrier: float | None
) -> tuple[Solution, float]:
    """The OCP of the ``index``-th move of ``problem``'s schedule (as :func:`build_ocp` builds it)
    solved from ``start`` with the task's solver (from IPOPT's ``barrier``, see
    ``SolverOptions``): the solution and its re-integration error [rad]
    (:func:`guarded`). Runs where a ``Cluster`` sends it, the OCP built
    there again (on that process's own schedule: a problem finds its moves by identity)."""
    cfg = problem.task.config.optimal
    move = [item for item in problem.schedule() if isinstance(item, Move)][index]
    ocp = build_ocp(problem, move, list(durations))
    options = SolverOptions(cfg.max_iterations, cfg.tolerance, barrier)
    return guarded(ocp.transcription, solve(ocp, start, cfg.solver, options, multipliers), cfg.reintegration_tolerance)


def _moved_to(robot: RobotModel, values: Values, tr: Transcription, move: Move) -> Values:
    """A previous solution of a move moved onto ``move``'s waypoints: at each phase boundary the
    joint angles shift by where the waypoint moved (the motor angles with them, through the
    coupling; the rests exactly), linearly in between, so a re-plan starts on its new path."""
    n = robot.n
    boundaries = [0] + [tr.phase_nodes(i)[-1] for i in range(len(tr.phases))]
    shifts = []
    for j, node in enumerate(boundaries):
        if j in (0, len(boundaries) - 1):
            shifts.append((move.x_start if j == 0 else move.x_end) - values.X[:, node])
        else:
            dq = move.segments[j - 1].samples[-1] - values.X[:n, node]
            shifts.append(np.concatenate([dq, np.zeros(n), dq + robot.coupling @ dq, np.zeros(n)]))
    shift = np.stack([np.interp(np.arange(tr.intervals + 1), boundaries, np.array(shifts)[:, i]) for i in range(4 * n)])
    return dataclasses.replace(values, X=values.X + shift)


def solve_problem(
    problem: Problem,
    guess: JointTrajectory | None,
    guess_motor: MotorReference | None,
    warm_start: OptimalPlan | None = None,
    guess_lag: float | None = None,
    cluster: Cluster | None = None,
    barrier: float | None = None,
) -> OptimalPlan:
    """Solve every move of ``problem`` with the task's solver and sample the result on a
    <= sample_time grid.

    ``guess`` (with its motor reference) seeds each move, its segments ending ``guess_lag`` [s]
    before its visits (default: the retiming filters' lag); ``warm_start``, a previous plan of the
    same schedule (e.g. a moved place point), seeds it with its primal-dual point instead, and
    without a ``guess`` its transcriptions are built on the warm start's durations. The moves are
    independent NLPs: with a ``cluster`` (``Cluster`` with a client) they
    are solved side by side on its workers, the largest first; the result is the same. IPOPT
    starts at its ``barrier`` parameter (None: its own, see
    ``SolverOptions``).

    Raises
    ------
    ~biorob_ocp.ocp.OptimalControlFailure
        a move is not solved to optimality (or inaccurately): the first such
        move of the schedule.
    """
    task = problem.task
    robot, dt = task.robot, task.config.sample_time
    schedule = problem.schedule()
    moves = [item for item in schedule if isinstance(item, Move)]
    if guess is None:
        durations = iter(warm_start.guess_durations)
    else:
        lag = sum(task.config.retiming.time_constants) if guess_lag is None else guess_lag
        windows = iter(phase_windows(schedule, guess, lag, dt))
    jobs: list[_MoveStart] = []
    for index, item in enumerate(moves):
        if guess is None:
            move_durations = list(next(durations))
        else:
            move_windows = [next(windows) for _ in item.segments]
            move_durations = [t1 - t0 for t0, t1 in move_windows]
        tr = move_transcription(problem, item, move_durations)
        if warm_start is not None:
            previous = warm_start.solutions[index]
            start, multipliers = tr.pack(_moved_to(robot, previous.values, tr, item)), previous.multipliers
        else:
            nominal = guess_from_trajectory(tr, guess, guess_motor, move_windows)
            start = tr.pack(dataclasses.replace(nominal, models=problem.model_guess(tr, item, nominal)))
            multipliers = None
        jobs.append(_MoveStart(tuple(move_durations), tr, start, multipliers))

    def checked(number: int, result: tuple[Solution, float]) -> tuple[Solution, float]:
        sol = result[0]
        if sol.status is not SolveStatus.OPTIMAL:
            raise OptimalControlFailure(sol.status, sol.worst_constraint, sol.worst_violation, number, len(moves))
        return result

    if cluster is not None and cluster.client is not None and len(jobs) > 1:
        with cluster.kept():
            shared = cluster.client.submit(held, problem, pure=False)  # a worker lost with it: computed again
        order = sorted(range(len(jobs)), key=lambda i: -jobs[i].start.size)
        futures = {
            i: cluster.client.submit(
                _solve_move, shared, i, jobs[i].durations, jobs[i].start, jobs[i].multipliers, barrier, pure=False
            )
            for i in order
        }
        with cluster.kept():  # a scheduler lost mid-run: one line
            results = [checked(i + 1, futures[i].result()) for i in range(len(jobs))]
    else:
        results = [
            checked(i + 1, _solve_move(problem, i, job.durations, job.start, job.multipliers, barrier))
            for i, job in enumerate(jobs)
        ]
    solutions = [sol for sol, _ in results]
    pieces, visits, solved = [], [task.first_visit()], iter(zip(jobs, solutions))
    clock, carried = 0.0, moves[0].payload
    for item in schedule:
        if isinstance(item, Hold):
            t, x, u, payload = sample_hold(robot, item, clock, dt)
            pieces.append((t, x, u, payload))
            clock += t.size * dt
            continue
        job, sol = next(solved)
        pieces.append(sample_solution(job.transcription, sol, clock, dt))
        for i, seg in enumerate(item.segments):
            clock += sol.T[i]
            visits.append(Visit(seg.end, clock, task.waypoints[seg.end].position))
        carried = item.payload
    last = moves[-1]
    t = np.concatenate([p[0] for p in pieces] + [[clock]])
    x = np.vstack([p[1] for p in pieces] + [last.x_end[None, :]])
    u = np.vstack([p[2] for p in pieces] + [robot.static_torque(last.x_end[: robot.n], carried)[None, :]])
    payload = np.concatenate([p[3] for p in pieces] + [[carried]])
    trajectory, motor = _trajectory(robot, t, x, u, payload, tuple(visits))
    return OptimalPlan(
        tuple(solutions),
        trajectory,
        motor,
        sum(s.iterations for s in solutions),
        sum(s.solve_time_s for s in solutions),
        sum(s.build_time_s for s in solutions),
        sum(s.objective for s in solutions),
        sum(s.values.U.shape[1] for s in solutions),
        max(error for _, error in results),
        tuple(job.durations for job in jobs),
    )


def check_solver(task: Task, robust: bool = False) -> None:
    """The task's solver must solve the task's objective (and, for a multi-model problem, take
    its coupled constraints): a config error otherwise."""

    cfg = task.config.optimal
    entry = SOLVERS[cfg.solver]
    if robust and not entry.full_space:
        raise ConfigError(
            str(task.path),
            "optimal.solver",
            f"{cfg.solver.value} takes stage-wise constraints only, not the model plants of a robust plan",
            "use solver: ipopt",
        )
    if not entry.supports(cfg.objective):
        supported = ", ".join(k.value for k in entry.objectives)
        raise ConfigError(
            str(task.path),
            "optimal.solver",
            f"{cfg.solver.value} solves the {supported} objective only ({entry.why_not})",
            f"use solver: ipopt for {cfg.objective.value}; solvers: {options(type(cfg.solver))}",
        )
