"""Ruckig (jerk-limited) and TOPPRA (time-optimal) time parameterization of the task's path.

Every segment of the path (a joint move or a straight Cartesian line, sampled by IK) is a
geometric path ``q = p(s)``: a not-a-knot cubic spline through its samples over their chord length
in joint space. Both methods time the path parameter ``s(t)`` from rest to rest, so the tip stops
at the corners above pick and place and **straight segments stay straight** (the joints follow
the IK samples of the line; neither method leaves the path):

- ruckig: a jerk-limited, time-optimal profile of ``s`` (the free Ruckig, one degree of freedom),
  with the path limits ``ds <= v_j / max|p_j'|`` etc.; the curvature terms of a line are taken from
  the path and the limits shrunk until every joint limit holds on the sample grid.
- toppra: time-optimal along the path under joint velocity, joint acceleration and motor torque
  limits (rigid-equivalent inverse dynamics, see :func:`rigid_motor_torque`), with the payload
  carried on the segment; the margin is shrunk until the limits hold on the sample grid, not only
  at TOPPRA's grid points.

The result is smoothed by two short first-order filters (``retiming.time_constants``), which keep
velocity, acceleration and jerk within their bounds (the filters average with positive weights)
and give the fourth derivative eq 14 needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import ruckig
import toppra
import toppra.algorithm
import toppra.constraint
from scipy.interpolate import CubicSpline

from biorob_ocp.common.errors import InfeasibleError
from biorob_ocp.common.names import Method
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.robot.trajectory import JointTrajectory, Visit, payload_schedule, sample_count
from biorob_ocp.task.definition import Segment, SegmentKind, Task
from biorob_ocp.timing.filters import filter_derivatives
from biorob_ocp.timing.shaping import Shaper, first_mode, zvd

toppra.setup_logging("CRITICAL")
SHRINK = 0.93  # limit scaling per retry when a limit is exceeded between grid points
RETRIES = 25


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits, shape (n,): velocity [rad/s], acceleration [rad/s^2], jerk [rad/s^3];
    motor torque [Nm] (joint side)."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    torque: float


def joint_limits(task: Task, seg: Segment) -> JointLimits:
    """Joint limits on one segment; entries missing from the config are derived from the motors:
    velocity ``speed_margin`` times the motor speed limit, acceleration ``torque_margin`` times
    the torque left after the segment's worst gravity load (with the payload it carries) over
    the largest link + rotor inertia, jerk ``jerk_per_acceleration`` times the acceleration.

    Raises
    ------
    ~biorob_ocp.InfeasibleError
        a limit that is zero (the arm could not move).
    """
    robot, cfg = task.robot, task.config.limits
    n = robot.n
    velocity = np.asarray(
        cfg.velocity if cfg.velocity is not None else cfg.speed_margin * robot.max_joint_speed, dtype=float
    )
    if cfg.acceleration is not None:
        acceleration = np.asarray(cfg.acceleration, dtype=float)
    else:
        payload = max(seg.payload)
        gravity = np.max([np.abs(robot.static_torque(q, payload)) for q in seg.samples], axis=0)
        inertia = np.max([np.diag(robot.mass_matrix(q, payload)) for q in seg.samples], axis=0)
        headroom = np.maximum(robot.max_torque - gravity, 0.0)
        acceleration = np.minimum(cfg.torque_margin * headroom / (inertia + robot.motor_inertia), cfg.max_acceleration)
    jerk = np.asarray(cfg.jerk if cfg.jerk is not None else cfg.jerk_per_acceleration * acceleration, dtype=float)
    for name, values in (("velocity", velocity), ("acceleration", acceleration), ("jerk", jerk)):
        if values.shape != (n,):
            raise InfeasibleError(f"limits.{name}", f"expected {n} values, got {values.size}")
        if np.any(values <= 0):
            j = int(np.argmin(values))
            raise InfeasibleError(
                f"{name} limit joint {j + 1}",
                f"it is {values[j]:g} on '{seg.name}' towards '{seg.end}': the arm cannot move",
            )
    scale = task.config.retiming.speed_scale
    return JointLimits(velocity * scale, acceleration * scale**2, jerk * scale**3, robot.max_torque)


# ----------------------------------------------------------------------------- geometric paths
def segment_path(seg: Segment) -> CubicSpline:
    """``q = p(s)`` through the segment's samples, s the chord length in joint space [rad]."""
    steps = np.linalg.norm(np.diff(seg.samples, axis=0), axis=1)
    return CubicSpline(np.concatenate([[0.0], np.cumsum(steps)]), seg.samples, bc_type="not-a-knot", axis=0)


def path_jets(path: CubicSpline, s_jets: np.ndarray) -> np.ndarray:
    """Joint jets (q, dq, ddq, d3q), shape (4, N, n), from path-parameter jets (s, ds, dds, d3s)."""
    s, ds, dds, d3s = s_jets
    p = [path(s, k) for k in range(4)]
    return np.array(
        [
            p[0],
            p[1] * ds[:, None],
            p[1] * dds[:, None] + p[2] * (ds**2)[:, None],
            p[1] * d3s[:, None] + 3 * p[2] * (ds * dds)[:, None] + p[3] * (ds**3)[:, None],
        ]
    )


def _exceeds(jets: np.ndarray, limits: JointLimits, tolerance: float = 1e-9) -> bool:
    return bool(
        np.any(np.abs(jets[1]) > limits.velocity * (1 + tolerance))
        or np.any(np.abs(jets[2]) > limits.acceleration * (1 + tolerance))
    )


# ----------------------------------------------------------------------------- ruckig
def _ruckig_s_jets(length: float, v: float, a: float, j: float, dt: float) -> np.ndarray:
    otg = ruckig.Ruckig(1)
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [length]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    traj = ruckig.Trajectory(1)
    if otg.calculate(inp, traj) != ruckig.Result.Working:
        raise InfeasibleError("ruckig", f"no jerk-limited profile over {length:.3f} rad")
    t = np.arange(sample_count(traj.duration, dt) + 1) * dt
    out = np.zeros((4, t.size))
    eps = 1e-7
    for i, ti in enumerate(np.minimum(t, traj.duration)):
        pos, vel, acc = traj.at_time(ti)
        ahead = traj.at_time(min(ti + eps, traj.duration))[2][0]
        out[:3, i] = pos[0], vel[0], acc[0]
        out[3, i] = (ahead - acc[0]) / eps if ti < traj.duration else 0.0
    out[1:, t >= traj.duration] = 0.0
    return out


def ruckig_segment(path: CubicSpline, limits: JointLimits, dt: float, shaper: Shaper | None = None) -> np.ndarray:
    """Jerk-limited time-optimal rest-to-rest motion along one segment: joint jets (4, N, n);
    with a ``shaper``, its path timing shaped (positive weights: the limits still hold)."""
    s = np.linspace(0, path.x[-1], 400)
    slope, bend = np.abs(path(s, 1)).max(axis=0) + 1e-12, np.abs(path(s, 2)).max(axis=0)
    # leave at least half of each joint's acceleration to the path's curvature at full speed
    with np.errstate(divide="ignore"):
        curvature_speed = np.sqrt(0.5 * limits.acceleration / bend)
    v = min(np.min(limits.velocity / slope), np.min(curvature_speed))
    a = np.min((limits.acceleration - bend * v**2) / slope)
    j = np.min(limits.jerk / slope)
    for _ in range(RETRIES):
        s_jets = _ruckig_s_jets(path.x[-1], v, a, j, dt)
        jets = path_jets(path, s_jets if shaper is None else shaper.apply(s_jets, dt))
        if not _exceeds(jets, limits) and np.all(np.abs(jets[3]) <= limits.jerk * (1 + 1e-6)):
            return jets
        v, a, j = v * SHRINK, a * SHRINK, j * SHRINK
    raise InfeasibleError("ruckig", "the joint limits could not be met along a straight segment")


# ----------------------------------------------------------------------------- toppra
def rigid_motor_torque(robot: RobotModel, q, dq, ddq, payload: float, friction: bool = True) -> np.ndarray:
    """Motor torques of the rigid-equivalent arm (springs infinitely stiff) [Nm]:
    ``(I+P)^-T (M ddq + C dq + D dq + g) + I_m (I+P) ddq + D_m (I+P) dq``.

    ``friction=False`` drops the viscous terms (TOPPRA's torque constraint is quadratic in ds).
    """
    model, data = robot.pin_model(payload)
    link = pin.rnea(model, data, q, dq, ddq) + friction * robot.joint_friction * dq
    motor_acc, motor_rate = ddq + robot.coupling @ ddq, dq + robot.coupling @ dq
    return (
        robot.spring_torque_from_link_torque(link)
        + robot.motor_inertia * motor_acc
        + friction * robot.motor_damping * motor_rate
    )


def _toppra_s_jets(
    path: CubicSpline, limits: JointLimits, robot: RobotModel, payload: float, margin: float, grid: int, dt: float
) -> np.ndarray:
    n = robot.n
    geometric = toppra.SplineInterpolator(path.x, path(path.x), bc_type="not-a-knot")
    interpolation = toppra.constraint.DiscretizationType.Interpolation
    bounds = np.column_stack([-np.ones(n), np.ones(n)])
    torque = toppra.constraint.JointTorqueConstraint(
        lambda q, dq, ddq: rigid_motor_torque(robot, q, dq, ddq, payload, friction=False),
        bounds * limits.torque,
        np.zeros(n),
        discretization_scheme=interpolation,
    )
    constraints = [
        toppra.constraint.JointVelocityConstraint(bounds * (margin * limits.velocity)[:, None]),
        toppra.constraint.JointAccelerationConstraint(
            bounds * (margin * limits.acceleration)[:, None], discretization_scheme=interpolation
        ),
        torque,
    ]
    gridpoints = np.linspace(0, path.x[-1], grid + 1)
    instance = toppra.algorithm.TOPPRA(
        constraints, geometric, gridpoints=gridpoints, parametrizer="ParametrizeConstAccel"
    )
    _, sd, _ = instance.compute_parameterization(0, 0)
    if sd is None:
        raise InfeasibleError("toppra", f"no feasible parameterization ({instance.problem_data.return_code.value})")
    sd = np.maximum(np.asarray(sd), 0.0)
    ds = np.diff(gridpoints)
    sdd = (sd[1:] ** 2 - sd[:-1] ** 2) / (2 * ds)
    times = np.concatenate([[0.0], np.cumsum(2 * ds / (sd[:-1] + sd[1:]))])
    t = np.arange(sample_count(times[-1], dt) + 1) * dt
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(ds) - 1)
    tau = np.minimum(t, times[-1]) - times[i]
    out = np.array(
        [gridpoints[i] + sd[i] * tau + 0.5 * sdd[i] * tau**2, sd[i] + sdd[i] * tau, sdd[i], np.zeros(t.size)]
    )
    out[1:, t >= times[-1]] = 0.0
    out[0] = np.minimum(out[0], gridpoints[-1])
    return out


def toppra_segment(
    path: CubicSpline, limits: JointLimits, robot: RobotModel, payload: float, grid: int, dt: float
) -> np.ndarray:
    """Time-optimal rest-to-rest motion along one segment: joint jets (4, N, n)."""
    margin = 1.0
    for _ in range(RETRIES):
        jets = path_jets(path, _toppra_s_jets(path, limits, robot, payload, margin, grid, dt))
        torque = np.array([rigid_motor_torque(robot, *jets[:3, k], payload) for k in range(0, jets.shape[1], 5)])
        if not _exceeds(jets, limits) and np.abs(torque).max() <= limits.torque * (1 + 1e-9):
            return jets
        margin *= SHRINK
    raise InfeasibleError("toppra", "the limits could not be met between TOPPRA's grid points")


# ----------------------------------------------------------------------------- whole task
def retimed(task: Task, method: Method) -> JointTrajectory:
    """The task timed by ``ruckig``, ``toppra`` or ``shaped`` (Ruckig and a ZVD shaper tuned to the
    first mode at the rest the segment ends in), segment by segment, then smoothed."""
    robot, dt = task.robot, task.config.sample_time
    pieces, visits, dwells = [], [task.first_visit()], []
    clock = 0
    for seg in task.segments:
        if seg.kind is SegmentKind.DWELL:
            steps = sample_count(seg.duration, dt)
            dwells.append((clock * dt, steps * dt, *seg.payload))
            hold = np.zeros((4, steps, robot.n))
            hold[0] = seg.samples[-1]
            pieces.append(hold)
        else:
            path, limits = segment_path(seg), joint_limits(task, seg)
            if method is Method.RUCKIG:
                jets = ruckig_segment(path, limits, dt)
            elif method is Method.SHAPED:
                mode = first_mode(robot, task.waypoints[seg.end].q, seg.payload[1], task.config.simulation)
                jets = ruckig_segment(path, limits, dt, zvd(mode))
            else:
                jets = toppra_segment(path, limits, robot, max(seg.payload), task.config.retiming.grid_points, dt)
            jets[0, -1] = seg.samples[-1]
            pieces.append(jets[:, :-1])
            steps = jets.shape[1] - 1
            visits.append(Visit(seg.end, (clock + steps) * dt, task.waypoints[seg.end].position))
        clock += steps
    smoothing = task.config.retiming.time_constants
    tail = sample_count(10 * max(smoothing), dt)
    final = np.zeros((4, tail + 1, robot.n))
    final[0] = task.segments[-1].samples[-1]
    raw = np.concatenate(pieces + [final], axis=1)
    t = np.arange(raw.shape[1]) * dt
    derivatives = filter_derivatives(raw, smoothing, dt)
    lag = sum(smoothing)
    shifted = tuple(Visit(v.name, v.time + lag if v.time > 0 else 0.0, v.position) for v in visits)
    return JointTrajectory(t, derivatives, payload_schedule(t, dwells), shifted)
