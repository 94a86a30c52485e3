"""The pick-and-place optimal control problem on the full elastic-joint model.

The task is split at its full rests (home, the dwells at pick and place) into three moves, each a
multiple-shooting OCP over the phases of the path:

    home -> above pick (free) -> pick (straight vertical corridor)
    pick -> above pick (corridor) -> above place (free) -> place (corridor)       payload carried
    place -> above place (corridor) -> home (free)

Each move starts and ends at full rest: ``dq = dtheta = 0`` with the springs at the static
equilibrium for the payload carried (eq 15). Path constraints: motor torque, current, voltage,
motor speed, joint limits, spring deflection, tip above the table off the corridors, the
corridors themselves (tip within ``corridor_tolerance`` of the vertical line, gripper pitch within
``pitch_tolerance``), the tip on the waypoint at each phase boundary. During a dwell the arm
holds still while the motors take up (or give back) the payload's weight: eq 15 along the
payload ramp, torque by eq 14.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from biorob_ocp import ocp
from biorob_ocp.errors import ConfigError, InfeasibleError
from biorob_ocp.inverse import MotorReference, motor_reference
from biorob_ocp.ocp_fatrop import solve_fatrop
from biorob_ocp.retiming import check_static_feasibility, static_torque
from biorob_ocp.task import Segment, SegmentKind, Task
from biorob_ocp.timing import JointTrajectory, Visit, payload_schedule

STAGE_FRACTIONS = np.array([0.0, 0.5, 0.5, 1.0])  # RK4 stage times within a substep


@dataclass(frozen=True)
class Move:
    """Segments between two full rests, the payload they carry, and their start/end rest states."""

    segments: tuple[Segment, ...]
    payload: float
    x_start: np.ndarray
    x_end: np.ndarray


@dataclass(frozen=True)
class OptimalPlan:
    """The solved moves, the sampled trajectory and the solver figures."""

    status: ocp.SolveStatus
    solutions: tuple[ocp.Solution, ...]
    trajectory: JointTrajectory
    motor: MotorReference
    iterations: int
    solve_time_s: float
    build_time_s: float
    objective: float
    reintegration_error_rad: float  # largest joint-angle gap of a node to its fine re-integration


def moves_of(task: Task) -> list[Move]:
    robot = task.robot
    moves, current = [], []
    for seg in task.segments:
        if seg.kind is SegmentKind.DWELL:
            moves.append(current)
            current = []
        else:
            current.append(seg)
    moves.append(current)
    out = []
    for segs in moves:
        payload = segs[0].payload[0]
        q0, q1 = task.waypoints[segs[0].start].q, task.waypoints[segs[-1].end].q
        out.append(Move(tuple(segs), payload, robot.rest_state(q0, payload), robot.rest_state(q1, payload)))
    return out


def build_move(task: Task, move: Move, durations: list[float]) -> tuple[ocp.Transcription, ca.MX]:
    """The transcription and objective of one move (durations: initial guesses per phase [s])."""
    cfg, robot = task.config.optimal, task.robot
    fixed = cfg.objective == "min-effort"
    phases = []
    for seg, guess in zip(move.segments, durations):
        guess_t = guess * (cfg.effort_duration_factor if fixed else 1.0)
        bounds = (guess_t, guess_t) if fixed else (0.05, 10.0 * guess + 1.0)
        phases.append(ocp.Phase(seg.name, cfg.intervals_per_phase, move.payload, bounds))
    tr = ocp.Transcription(robot, tuple(phases), cfg.substeps)
    ocp.add_drive_limits(tr, cfg.drive_margin)
    nodes = NodeConstraints(task, move, tr)
    for k in range(tr.intervals + 1):
        for name, g, lower, upper in nodes.node_constraints(k, tr.X[:robot.n, k]):
            tr.add(name, g, lower, upper)
    hold = static_torque(robot, task.waypoints[move.segments[-1].end].q, move.payload)[:, None]
    regularisation = cfg.torque_rate_weight * ocp.torque_rate(tr)
    if cfg.objective == "min-time":
        objective = ocp.min_time(tr) + regularisation
    elif cfg.objective == "min-effort":
        objective = ocp.effort(tr, hold) + regularisation
    else:
        objective = ocp.min_time(tr) + cfg.effort_weight * ocp.effort(tr, hold) + regularisation
    return tr, objective


class NodeConstraints:
    """The task's path constraints at node k, for both layouts (IPOPT's and FATROP's stage-wise):
    ``node_constraints(k, q) -> [(name, g, lower, upper)]`` with g a CasADi expression of q.

    On a straight segment the tip stays within ``corridor_tolerance`` of the vertical line through
    its end, between the segment's heights, with the gripper pitch within ``pitch_tolerance``;
    elsewhere it stays ``table_clearance`` above the table; each phase ends on its waypoint."""

    def __init__(self, task: Task, move: Move, tr: ocp.Transcription):
        self.task, self.move, self.tr = task, move, tr
        self.rate_weight = task.config.optimal.torque_rate_weight

    def node_constraints(self, k: int, q) -> list:
        cfg, robot, out = self.task.config.optimal, self.task.robot, []
        tip, pitch = robot.symbolic.tip(q), robot.symbolic.tip_pitch(q)
        for i, seg in enumerate(self.move.segments):
            nodes = self.tr.phase_nodes(i)
            if not nodes.start <= k < nodes.stop:
                continue
            end = self.task.waypoints[seg.end]
            if seg.kind is SegmentKind.LINE:
                low, high = sorted([self.task.waypoints[seg.start].position[2], end.position[2]])
                tol = cfg.corridor_tolerance
                out += [(f"straight corridor ({seg.name})", tip[:2] - end.position[:2], -tol, tol),
                        (f"corridor height ({seg.name})", tip[2], low - tol, high + tol),
                        (f"gripper pitch ({seg.name})", pitch - end.pitch, -cfg.pitch_tolerance, cfg.pitch_tolerance)]
            else:
                out.append((f"tip above the table ({seg.name})", tip[2],
                            self.task.config.table_height + cfg.table_clearance, np.inf))
            if i < len(self.move.segments) - 1 and k == nodes.stop - 1:
                out.append((f"tip at {seg.end}", ca.vertcat(tip - end.position, pitch - end.pitch), 0.0, 0.0))
        return out


def _interp(t_new, t, values):
    return np.column_stack([np.interp(t_new, t, values[:, i]) for i in range(values.shape[1])])


def guess_from_plan(tr: ocp.Transcription, plan_traj: JointTrajectory, motor: MotorReference,
                    windows: list[tuple[float, float]]) -> np.ndarray:
    """A flat initial guess: the plan (ruckig/toppra through the inverse model) on the node grid."""
    S = tr.substeps
    t, x = plan_traj.t, np.column_stack([plan_traj.q, plan_traj.dq, motor.theta, motor.dtheta])
    node_t, stage_t = [], []
    for (t0, t1), phase in zip(windows, tr.phases):
        grid = np.linspace(t0, t1, phase.intervals + 1)
        node_t.append(grid if not node_t else grid[1:])
        h = (t1 - t0) / phase.intervals
        sub = (np.arange(S)[:, None] + STAGE_FRACTIONS[None, :]).ravel() * h / S
        stage_t.append(grid[:-1, None] + sub[None, :])
    node_t, stage_t = np.concatenate(node_t), np.vstack(stage_t)
    X = _interp(node_t, t, x).T
    U = _interp(node_t[:-1], t, motor.tau_m).T
    A = np.stack([_interp(stage_t[:, j], t, plan_traj.ddq) for j in range(stage_t.shape[1])], axis=1)
    durations = np.array([t1 - t0 for t0, t1 in windows])
    return np.concatenate([durations, X.ravel(order="F"), U.ravel(order="F"),
                           A.reshape(A.shape[0], -1).T.ravel(order="F")])


def segment_windows(task: Task, plan_traj: JointTrajectory, lag: float) -> list[tuple[float, float]]:
    """Raw (unsmoothed) start and end times of each moving segment of a retimed plan: a segment
    ends at its visit, and starts where the previous one ended or, after a dwell, the dwell ended."""
    ends = [max(v.time - lag, 0.0) for v in plan_traj.visits[1:]]
    windows, start, moving = [], 0.0, 0
    dt = task.config.sample_time
    for seg in task.segments:
        if seg.kind is SegmentKind.DWELL:
            start += int(np.ceil(seg.duration / dt - 1e-9)) * dt
            continue
        windows.append((start, ends[moving]))
        start = ends[moving]
        moving += 1
    return windows


@lru_cache(maxsize=64)
def _substeps(robot, steps: int) -> ca.Function:
    """``steps`` RK4 steps of one interval, every state returned (mapaccum)."""
    return ocp.rk4_integrator(robot, 1).mapaccum(steps)


def sample_solution(robot, tr: ocp.Transcription, sol: ocp.Solution, t0: float, dt: float):
    """States integrated (RK4, step <= dt) from each node with the interval's torque held.

    Returns times (M,), states (M, 4n), torques (M, n) and payloads (M,), the last node included.
    """
    times, states, torques, payloads = [], [], [], []
    owner, clock = tr.phase_of_interval(), t0
    for k in range(tr.intervals):
        phase = tr.phases[owner[k]]
        h = sol.T[owner[k]] / phase.intervals
        steps = max(1, int(np.ceil(h / dt - 1e-9)))
        step = _substeps(robot, steps)
        path = np.array(step(sol.X[:, k], sol.U[:, k], h / steps, phase.payload))
        times.append(clock + np.arange(steps) * h / steps)
        states.append(np.column_stack([sol.X[:, k], path[:, :-1]]).T)
        torques.append(np.tile(sol.U[:, k], (steps, 1)))
        payloads.append(np.full(steps, phase.payload))
        clock += h
    times.append([clock])
    states.append(sol.X[:, -1][None, :])
    torques.append(sol.U[:, -1][None, :])
    payloads.append([tr.phases[-1].payload])
    return np.concatenate(times), np.vstack(states), np.vstack(torques), np.concatenate(payloads)


def _dwell(task: Task, seg: Segment, t0: float, dt: float):
    """Hold still at the dwell's waypoint while the payload ramps: eq 15 and eq 14."""
    robot = task.robot
    steps = int(np.ceil(seg.duration / dt - 1e-9))
    t = t0 + np.arange(1, steps) * dt
    payload = payload_schedule(t, [(t0, seg.duration, *seg.payload)])
    jets = np.zeros((5, t.size, robot.n))
    jets[0] = seg.samples[0]
    ref = motor_reference(robot, JointTrajectory(t, jets, payload, ()))
    x = np.column_stack([jets[0], jets[1], ref.theta, ref.dtheta])
    return t, x, ref.tau_m, payload[0]


def solve_pick_place(task: Task, guess_plan, warm_start: OptimalPlan | None = None) -> OptimalPlan:
    """Solve the three moves of ``task`` and sample the result on a <= sample_time grid.

    ``guess_plan`` is a :class:`~biorob_ocp.planning.Plan` (ruckig or toppra) used as the initial
    guess; ``warm_start``, a previous solution of the same task structure (e.g. a moved place point).
    """
    cfg, robot, dt = task.config.optimal, task.robot, task.config.sample_time
    check_static_feasibility(task, cfg.drive_margin)
    if cfg.solver == "fatrop" and cfg.objective != "min-time":
        raise ConfigError(str(task.path), "optimal.solver", "fatrop here solves the min-time objective only",
                          "use solver: ipopt for min-effort or mix")
    if cfg.solver == "sqp" and cfg.objective != "min-effort":
        raise ConfigError(str(task.path), "optimal.solver", "sqp (OSQP) here solves the min-effort objective "
                          "(fixed durations) only", "use solver: ipopt for min-time or mix")
    windows = segment_windows(task, guess_plan.trajectory, sum(task.config.retiming.time_constants))
    moves = moves_of(task)
    dwells = [s for s in task.segments if s.kind is SegmentKind.DWELL]
    solutions, pieces, visits = [], [], [Visit("home", 0.0, task.waypoints["home"].position)]
    clock, used, accuracy = 0.0, 0, 0.0
    for m, move in enumerate(moves):
        move_windows = windows[used:used + len(move.segments)]
        used += len(move.segments)
        tr, objective = build_move(task, move, [t1 - t0 for t0, t1 in move_windows])
        if warm_start is not None:
            previous = warm_start.solutions[m]
            guess, multipliers = previous.flat(), previous.multipliers
        else:
            guess, multipliers = guess_from_plan(tr, guess_plan.trajectory, guess_plan.motor, move_windows), None
        if cfg.solver == "fatrop":
            sol = solve_fatrop(tr, NodeConstraints(task, move, tr), move.x_start, move.x_end, guess,
                               cfg.max_iterations, cfg.tolerance, cfg.drive_margin)
        else:
            sol = ocp.solve(tr, objective, move.x_start, move.x_end, guess, cfg.solver, cfg.max_iterations,
                            cfg.tolerance, multipliers, cfg.drive_margin)
        if sol.status is ocp.SolveStatus.OPTIMAL:
            error = float(ocp.reintegration_error(tr, sol).max())
            accuracy = max(accuracy, error)
            if error > cfg.reintegration_tolerance:
                sol = dataclasses.replace(sol, status=ocp.SolveStatus.INACCURATE, worst_constraint=(
                    f"re-integration error {error:.3g} rad > {cfg.reintegration_tolerance:g}: the shooting "
                    "intervals are too long; raise optimal.intervals_per_phase"), worst_violation=error)
        solutions.append(sol)
        if sol.status is not ocp.SolveStatus.OPTIMAL:
            break
        t, x, u, payload = sample_solution(robot, tr, sol, clock, dt)
        pieces.append((t[:-1], x[:-1], u[:-1], payload[:-1]))
        for i, seg in enumerate(move.segments):
            clock += sol.T[i]
            visits.append(Visit(seg.end, clock, task.waypoints[seg.end].position))
        if m < len(dwells):
            td, xd, ud, pd = _dwell(task, dwells[m], clock, dt)
            pieces.append((np.concatenate([[clock], td]), np.vstack([x[-1], xd]),
                           np.vstack([static_torque(robot, x[-1, :robot.n], move.payload), ud]),
                           np.concatenate([[move.payload], pd])))
            clock += int(np.ceil(dwells[m].duration / dt - 1e-9)) * dt
    status = solutions[-1].status
    total = dict(iterations=sum(s.iterations for s in solutions), solve=sum(s.solve_time_s for s in solutions),
                 build=sum(s.build_time_s for s in solutions), objective=sum(s.objective for s in solutions))
    if status is not ocp.SolveStatus.OPTIMAL:
        failed = solutions[-1]
        raise OptimalControlFailure(status, failed.worst_constraint, failed.worst_violation, len(solutions), total)
    t = np.concatenate([p[0] for p in pieces] + [[clock]])
    x = np.vstack([p[1] for p in pieces] + [moves[-1].x_end[None, :]])
    u = np.vstack([p[2] for p in pieces] + [static_torque(robot, moves[-1].x_end[:robot.n], 0.0)[None, :]])
    payload = np.concatenate([p[3] for p in pieces] + [[moves[-1].payload]])
    trajectory, motor = _trajectory(robot, t, x, u, payload, tuple(visits))
    return OptimalPlan(status, tuple(solutions), trajectory, motor, total["iterations"], total["solve"],
                       total["build"], total["objective"], accuracy)


def _trajectory(robot, t, x, u, payload, visits):
    """JointTrajectory and MotorReference from integrated states (accelerations from the ODE)."""
    n = robot.n
    ode = robot.symbolic.ode.map(len(t))
    xdot = np.array(ode(x.T, u.T, np.zeros((n, len(t))), payload[None, :])).T
    q, dq, theta, dtheta = x[:, :n], x[:, n:2 * n], x[:, 2 * n:3 * n], x[:, 3 * n:]
    derivatives = np.full((5, len(t), n), np.nan)  # third and fourth derivatives: not part of an OCP plan
    derivatives[0], derivatives[1], derivatives[2] = q, dq, xdot[:, n:2 * n]
    jets = np.zeros((3, len(t)))
    jets[0] = payload
    tau_e = robot.spring_torque(robot.deflection(q, theta))
    return (JointTrajectory(t, derivatives, jets, visits),
            MotorReference(theta, dtheta, xdot[:, 3 * n:], tau_e, u))


class OptimalControlFailure(InfeasibleError):
    """The solver did not find an optimal solution; names the constraint that binds most."""

    def __init__(self, status, constraint, violation, move, totals):
        super().__init__(constraint, f"{status.value} in move {move} of 3 (largest violation {violation:.3g})")
        self.status = status
        self.totals = totals
