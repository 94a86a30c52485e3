"""The paper's joint controller (Fig. 7): motor set-point from the inverse model, gravity
compensation or the plan's torque as feed-forward, and linear feedback on each joint's
``(q, dq, theta, dtheta)`` errors with gains from LQR on the linearised joint.

One option beyond the paper: an integral of the joint error (LQR on the joint augmented with it,
weight ``lqr.integral``, default 0: the paper's controller). The paper's steady state is exact only
with an exact model; with the link-4 mass doubled (Fig. 11a) the proportional controller holds the
home pose 0.18 rad off at the wrist, the integral (``integral: 300000``) removes that error at the
price of slower damping (measured decay of a shoulder oscillation 2.9/s instead of 5.6/s).

The linearised joint i at an operating point: the link inertia it sees with the other joints
free, ``m = 1 / (M(q)^-1)_ii`` (smaller than ``M_ii``: with a payload the wrist is strongly coupled
to the elbow and shoulder, and gains designed for ``M_ii`` go unstable), spring stiffness
``k = k_e'(delta_i)`` at the static deflection, motor inertia ``I_m`` and the frictions:

    m ddq      = k (theta - q) - D dq
    I_m ddtheta = u - k (theta - q) - D_m dtheta

The reduced controller (Fig. 9a) feeds back the motor only: its gains come from LQR on the motor
with the link held at its set-point.

Beyond the paper, on by default: extra link damping (:class:`~biorob_ocp.common.config.Damping`), the
LQR gains with a heavier link-velocity weight, of which only a bounded torque beyond the base
gains' is applied (:func:`feedback_torque`): small errors meet the damped gains, large ones the
base loop. The damped gains alone damp what an off-model plant excites far better, but a 5 Nm
push on the shoulder drove them into a saturated oscillation that lasted to the end of the run.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from biorob_ocp.common.config import Damping, LqrWeights
from biorob_ocp.robot.inverse import motor_reference_function
from biorob_ocp.robot.model import RobotModel

KINDS = 5  # gains per joint and kind of error: (integral of q, q, dq, theta, dtheta)


def lqr_gains(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: float) -> np.ndarray:
    """Continuous-time LQR gains for a batch of systems, ``u = -K x``.

    a : (N, m, m), b : (N, m, 1), q : (m, m), r : torque weight. Returns K, shape (N, m).
    The stable invariant subspace of the Hamiltonian gives ``P = X2 X1^-1``, ``K = b^T P / r``.
    """
    m = a.shape[1]
    g = b @ b.transpose(0, 2, 1) / r
    hamiltonian = np.block([[a, -g], [np.broadcast_to(-q, a.shape), -a.transpose(0, 2, 1)]])
    values, vectors = np.linalg.eig(hamiltonian)
    stable = np.argsort(values.real, axis=1)[:, :m]
    basis = np.take_along_axis(vectors, stable[:, None, :], axis=2)
    p = np.real(np.linalg.solve(basis[:, :m].transpose(0, 2, 1), basis[:, m:].transpose(0, 2, 1)).transpose(0, 2, 1))
    return (b.transpose(0, 2, 1) @ p)[:, 0] / r


def joint_models(m, k, motor_inertia, d, d_m, motor_only: bool, integral: bool):
    """Linearised joint ``(A, B)`` batches; arguments are arrays of shape (N,).

    States: (theta, dtheta) for the motor alone, else (q, dq, theta, dtheta), preceded by the
    integral of q when ``integral``.
    """
    zero, one = np.zeros(m.size), np.ones(m.size)
    if motor_only:
        a = np.stack([np.stack([zero, one], -1), np.stack([-k / motor_inertia, -d_m / motor_inertia], -1)], 1)
        b = np.stack([zero, 1 / motor_inertia], -1)[:, :, None]
        return a, b
    rows = [
        [zero, one, zero, zero],
        [-k / m, -d / m, k / m, zero],
        [zero, zero, zero, one],
        [k / motor_inertia, zero, -k / motor_inertia, -d_m / motor_inertia],
    ]
    inputs = [zero, zero, zero, 1 / motor_inertia]
    if integral:
        rows = [[zero, one, zero, zero, zero]] + [[zero, *row] for row in rows]
        inputs = [zero, *inputs]
    a = np.stack([np.stack(row, -1) for row in rows], 1)
    return a, np.stack(inputs, -1)[:, :, None]


def feedback_torque(feedforward, gains, error, bound):
    """The control law (one definition for the simulator and the multi-model OCP): the
    feed-forward, each joint's gains times its errors, and the damping's extra gains times them,
    saturated smoothly at ``bound`` [Nm] (:class:`~biorob_ocp.common.config.Damping`):
    ``u_j = ff_j + sum_i K_ji e_ji + b tanh(sum_i D_ji e_ji / b)``; gains (n, 10) = (K, D), errors
    (n, 5), on (integral of q, q, dq, theta, dtheta); CasADi. Smooth, so that the OCP's model
    plants and the rests' Newton solve see derivatives everywhere (a clip left one rest of 64
    plants unsolved, measured)."""
    extra = ca.sum2(gains[:, KINDS:] * error)
    return feedforward + ca.sum2(gains[:, :KINDS] * error) + bound * ca.tanh(extra / ca.fmax(bound, 1e-12))


def observer_compensation(robot: RobotModel, q_d, theta_d, estimate):
    """The disturbance observer's correction (one definition for the simulator and the multi-model
    OCP): the springs are asked for ``-estimate`` [Nm, link side] more. Returns the motor set-point
    moved by the exact inverse spring (eq 13) and the torque added to the feed-forward (CasADi):
    ``extra = -(I + P^T)^-1 estimate``, ``theta_d + k^-1(k(delta_d) + extra) - delta_d``."""
    coupling = ca.DM(robot.coupling)
    extra = -ca.solve(ca.DM.eye(robot.n) + coupling.T, estimate)
    deflection = theta_d - q_d - coupling @ q_d
    spring = robot.symbolic.spring_torque(deflection)
    return theta_d + robot.symbolic.spring_deflection(spring + extra) - deflection, extra


def gain_schedule(
    robot: RobotModel,
    q_d: np.ndarray,
    payload: np.ndarray,
    weights: LqrWeights,
    damping: Damping,
    motor_only: bool,
    every: int,
) -> np.ndarray:
    """The gains along the reference, recomputed every ``every`` samples and interpolated in
    between, shape (N, n, 10): the LQR gains of ``weights`` on the errors of (integral of q, q,
    dq, theta, dtheta), then the extra of the LQR gains with ``damping.dq`` over them (zero
    without damping, and for the motor-only controller)."""
    index = np.unique(np.append(np.arange(0, len(q_d), every), len(q_d) - 1))
    inertia = np.array([1.0 / np.diag(np.linalg.inv(robot.mass_matrix(q_d[i], payload[i]))) for i in index])
    tau_e = np.array([robot.static_torque(q_d[i], payload[i]) for i in index])
    deflection = robot.spring_deflection(tau_e)
    gains = np.zeros((index.size, robot.n, 2 * KINDS))
    integral = weights.integral > 0 and not motor_only
    damped = damping.bound > 0 and not motor_only
    first = 3 if motor_only else 1 - integral
    for j, spring in enumerate(robot.springs):
        a, b = joint_models(
            inertia[:, j],
            spring.stiffness(deflection[:, j]),
            np.full(index.size, robot.motor_inertia[j]),
            np.full(index.size, robot.joint_friction[j]),
            np.full(index.size, robot.motor_damping[j]),
            motor_only,
            integral,
        )
        base = lqr_gains(a, b, _weight_matrix(weights, weights.dq, motor_only, integral), weights.torque)
        gains[:, j, first:KINDS] = base
        if damped:
            gains[:, j, KINDS + first :] = (
                lqr_gains(a, b, _weight_matrix(weights, damping.dq, motor_only, integral), weights.torque) - base
            )
    samples = np.arange(len(q_d))
    flat = gains.reshape(index.size, -1)
    return np.column_stack([np.interp(samples, index, flat[:, c]) for c in range(flat.shape[1])]).reshape(
        len(q_d), robot.n, 2 * KINDS
    )


def small_signal_gains(gains: np.ndarray) -> np.ndarray:
    """The gains an error too small to meet the damping's bound sees, (..., n, 5): the base gains
    plus the damping's extra (:func:`gain_schedule`'s (..., n, 10))."""
    return gains[..., :KINDS] + gains[..., KINDS:]


def _weight_matrix(weights: LqrWeights, dq: float, motor_only: bool, integral: bool) -> np.ndarray:
    """The LQR state weights of ``weights`` with the link-velocity weight ``dq``."""
    return np.diag(
        [weights.theta, weights.dtheta]
        if motor_only
        else [weights.integral] * integral + [weights.q, dq, weights.theta, weights.dtheta]
    )


@dataclass(frozen=True)
class ControlReference:
    """What the controller tracks at each control step, arrays of shape (N, n)."""

    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    feedforward: np.ndarray  # torque added to the feedback [Nm]
    gains: np.ndarray  # (N, n, 10): :func:`gain_schedule`'s


def control_reference(robot: RobotModel, motion, settings) -> ControlReference:
    """Set-points and feed-forward for a planned motion on the control grid.

    ``settings.setpoint``: ``steady-state`` (eq 15 from q_d) or ``full`` (the plan's motor
    trajectory: eq 13, or the OCP's motor states). Feed-forward: the plan's motor torque when
    ``settings.feedforward``, otherwise the steady-state spring torque (gravity compensation,
    exact at rest).
    """
    count, zero = motion.t.size, np.zeros((robot.n, motion.t.size))
    steady = motor_reference_function(robot, steady_state=True).map(count)
    theta_ss, dtheta_ss, _, tau_e, _ = (
        np.array(v).T
        for v in steady(
            motion.q.T,
            motion.dq.T,
            zero,
            zero,
            zero,
            motion.payload[None, :],
            np.zeros((1, count)),
            np.zeros((1, count)),
        )
    )
    full = settings.setpoint == "full"
    theta, dtheta = (motion.theta, motion.dtheta) if full else (theta_ss, dtheta_ss)
    feedforward = motion.tau_m if settings.feedforward else tau_e
    every = max(1, int(round(settings.gain_update * settings.rate_hz)))
    gains = gain_schedule(
        robot, motion.q, motion.payload, settings.lqr, settings.damping, settings.controller == "motor-only", every
    )
    return ControlReference(motion.q, motion.dq, theta, dtheta, feedforward, gains)
