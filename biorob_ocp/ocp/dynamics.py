"""The dynamics of one shooting interval: the lifted RK4 stage, its compiled derivatives, and the
plain RK4 integrator used to sample and re-integrate a solution.

The link accelerations at the RK stages are decision variables, tied to the link dynamics by the
inverse-dynamics residual ``RNEA(q, dq, A) + D dq - (I + P)^T tau_e = 0`` (no mass-matrix inverse
anywhere); the motor side is explicit, ``ddtheta = (u - D_m dtheta - tau_e) / I_m``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..compile import compiled
from ..model import RobotModel
from ..symbolic import rk4

@lru_cache(maxsize=8)
def lifted_rk4_stage(robot: RobotModel, substeps: int) -> ca.Function:
    """``(x, u, a, h, payload) -> (x_next, residual)`` for one interval of length h [s].

    ``a`` holds the link accelerations at the 4 RK stages of each substep, shape (4 n substeps,);
    ``residual`` (same shape) is zero when they satisfy the link dynamics. The motor side is
    explicit: ``ddtheta = (u - D_m dtheta - tau_e) / I_m``.
    """
    n, sym = robot.n, robot.symbolic
    x, u = ca.SX.sym("x", 4 * n), ca.SX.sym("u", n)
    a = ca.SX.sym("a", 4 * n * substeps)
    h, payload = ca.SX.sym("h"), ca.SX.sym("payload")
    coupling = ca.DM(robot.coupling)
    friction, motor_inertia, motor_damping = (ca.DM(v) for v in (robot.joint_friction, robot.motor_inertia,
                                                                robot.motor_damping))
    residuals = []

    def derivative(state, accel):
        q, dq, th, dth = state[:n], state[n:2 * n], state[2 * n:3 * n], state[3 * n:]
        tau_e = sym.spring_torque(th - q - coupling @ q)
        residuals.append(sym.rnea(q, dq, accel, payload) + friction * dq - tau_e - coupling.T @ tau_e)
        return ca.vertcat(dq, accel, dth, (u - motor_damping * dth - tau_e) / motor_inertia)

    step = h / substeps
    state = x
    for s in range(substeps):
        stage = [a[(4 * s + i) * n:(4 * s + i + 1) * n] for i in range(4)]
        k1 = derivative(state, stage[0])
        k2 = derivative(state + 0.5 * step * k1, stage[1])
        k3 = derivative(state + 0.5 * step * k2, stage[2])
        k4 = derivative(state + step * k3, stage[3])
        state = state + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("lifted_rk4_stage", [x, u, a, h, payload], [state, ca.vertcat(*residuals)],
                       ["x", "u", "a", "h", "payload"], ["x_next", "residual"])


@dataclass(frozen=True)
class StageDerivatives:
    """Compiled value, first and second derivatives of a function ``c(z, p)`` of one interval's
    variables z and parameters p.

    ``value(z, p) -> c``, ``jacobian(z, p) -> dc/dz`` and ``hessian(z, p, lam) -> triu(d^2 (lam . c)
    / dz^2)``: the derivatives C code compiled once and cached on disk (:mod:`biorob_ocp.compile`);
    the sparsity patterns are those of the outputs.
    """

    value: ca.Function
    jacobian: ca.Function
    hessian: ca.Function
    jacobian_sparsity: ca.Sparsity
    hessian_sparsity: ca.Sparsity
    size_c: int


def derivatives_of(name: str, z: ca.SX, p: ca.SX, c: ca.SX) -> StageDerivatives:
    """:class:`StageDerivatives` of ``c(z, p)`` (SX expressions), compiled."""
    lam = ca.SX.sym("lam", c.shape[0])
    jac = ca.jacobian(c, z)
    hess = ca.triu(ca.hessian(ca.dot(lam, c), z)[0])
    # the value stays a CasADi Function: the NLP's constraint Function must be differentiable
    return StageDerivatives(ca.Function(f"{name}_value", [z, p], [c]),
                            compiled(ca.Function(f"{name}_jacobian", [z, p], [jac])),
                            compiled(ca.Function(f"{name}_hessian", [z, p, lam], [hess])),
                            jac.sparsity(), hess.sparsity(), c.shape[0])


@lru_cache(maxsize=8)
def stage_derivatives(robot: RobotModel, substeps: int) -> StageDerivatives:
    """The lifted RK4 interval: ``z = (x, u, a, h)``, ``p = payload``, ``c = (x_next, residual)``."""
    stage = lifted_rk4_stage(robot, substeps)
    n = robot.n
    sizes = [4 * n, n, 4 * n * substeps, 1]
    z, payload = ca.SX.sym("z", sum(sizes)), ca.SX.sym("payload")
    parts = ca.vertsplit(z, np.cumsum([0, *sizes]).tolist())
    return derivatives_of("stage", z, payload, ca.vertcat(*stage(*parts, payload)))


@lru_cache(maxsize=8)
def rk4_integrator(robot: RobotModel, substeps: int) -> ca.Function:
    """``(x, u, h, payload) -> x_next``: plain RK4 on the explicit ODE (verification, output)."""
    n = robot.n
    x, u, h, payload = ca.SX.sym("x", 4 * n), ca.SX.sym("u", n), ca.SX.sym("h"), ca.SX.sym("payload")
    ode, zero = robot.symbolic.ode, ca.DM.zeros(n)
    state = rk4(lambda s: ode(s, u, zero, payload), x, h, substeps)
    return ca.Function("rk4", [x, u, h, payload], [state], ["x", "u", "h", "payload"], ["x_next"])


@lru_cache(maxsize=8)
def closed_loop_model(robot: RobotModel, substeps: int) -> tuple[ca.Function, ca.Function]:
    """A perturbed plant under the controller beside the nominal reference, lifted like
    :func:`lifted_rk4_stage`: ``(x_ref, a_ref, x, a, u, h, p) -> (x_next, residual)`` for one
    interval, and ``(x_ref, x, u, p) -> applied`` the plant's motor torque [Nm].

    The reference ``x_ref`` is the nominal model driven by the feed-forward ``u`` with its link
    accelerations ``a_ref`` at the RK stages (their residual is the nominal stage's); the plant
    ``x`` (``p = (payload, plant payload, factors (2n + 2), vec gains (n x 4))``, factors as
    :func:`biorob_ocp.sim.scenarios.plant_factors`) gets ``u`` plus the control law on its error
    to the reference (:func:`biorob_ocp.sim.controller.feedback_torque`), its link accelerations
    ``a`` tied to its own inverse dynamics by ``residual = 0``. The controller's integral action
    and disturbance observer remove static error in closed loop; their steady state stands in for
    them here: the plant's static spring torque and motor angle at the reference pose.
    """
    from ..sim.controller import feedback_torque

    n, sym = robot.n, robot.symbolic
    na = 4 * n * substeps
    x_ref, a_ref, x, a = ca.SX.sym("x_ref", 4 * n), ca.SX.sym("a_ref", na), ca.SX.sym("x", 4 * n), ca.SX.sym("a", na)
    u, h, p = ca.SX.sym("u", n), ca.SX.sym("h"), ca.SX.sym("p", 2 + 2 * n + 2 + 4 * n)
    payload, plant_payload, factors, gains = p[0], p[1], p[2:2 * n + 4], ca.reshape(p[2 * n + 4:], n, 4)
    mass, stiffness, friction, motor_constant = factors[:n], factors[n:2 * n], factors[2 * n], factors[2 * n + 1]
    coupling = ca.DM(robot.coupling)
    coupled_t = ca.DM.eye(n) + coupling.T
    joint_friction, motor_inertia, motor_damping = (ca.DM(v) for v in (robot.joint_friction, robot.motor_inertia,
                                                                       robot.motor_damping))

    def plant_torque(reference, state):
        q_ref = reference[:n]
        static_nominal = ca.solve(coupled_t, sym.plant_gravity(q_ref, payload, ca.DM.ones(n)))
        static_plant = ca.solve(coupled_t, sym.plant_gravity(q_ref, plant_payload, mass))
        shift = sym.spring_deflection(static_plant / stiffness) - sym.spring_deflection(static_nominal)
        target = reference + ca.vertcat(ca.DM.zeros(2 * n), shift, ca.DM.zeros(n))
        error = ca.horzcat(*[target[i * n:(i + 1) * n] - state[i * n:(i + 1) * n] for i in range(4)])
        return motor_constant * feedback_torque(u, gains, error) + static_plant - motor_constant * static_nominal

    residuals = []

    def reference_rate(state, accel):
        tau_e = sym.spring_torque(state[2 * n:3 * n] - state[:n] - coupling @ state[:n])
        return ca.vertcat(state[n:2 * n], accel, state[3 * n:], (u - motor_damping * state[3 * n:] - tau_e) / motor_inertia)

    def plant_rate(reference, state, accel):
        q, dq, th, dth = state[:n], state[n:2 * n], state[2 * n:3 * n], state[3 * n:]
        tau_e = stiffness * sym.spring_torque(th - q - coupling @ q)
        residuals.append(sym.plant_rnea(q, dq, accel, plant_payload, mass) + friction * joint_friction * dq
                         - tau_e - coupling.T @ tau_e)
        applied = plant_torque(reference, state)
        return ca.vertcat(dq, accel, dth, (applied - friction * motor_damping * dth - tau_e) / motor_inertia)

    step = h / substeps
    ref, plant = x_ref, x
    for s in range(substeps):
        stages = [slice((4 * s + i) * n, (4 * s + i + 1) * n) for i in range(4)]
        r1, p1 = reference_rate(ref, a_ref[stages[0]]), plant_rate(ref, plant, a[stages[0]])
        r_mid, p_mid = ref + 0.5 * step * r1, plant + 0.5 * step * p1
        r2, p2 = reference_rate(r_mid, a_ref[stages[1]]), plant_rate(r_mid, p_mid, a[stages[1]])
        r_mid, p_mid = ref + 0.5 * step * r2, plant + 0.5 * step * p2
        r3, p3 = reference_rate(r_mid, a_ref[stages[2]]), plant_rate(r_mid, p_mid, a[stages[2]])
        r_end, p_end = ref + step * r3, plant + step * p3
        r4, p4 = reference_rate(r_end, a_ref[stages[3]]), plant_rate(r_end, p_end, a[stages[3]])
        ref = ref + step / 6 * (r1 + 2 * r2 + 2 * r3 + r4)
        plant = plant + step / 6 * (p1 + 2 * p2 + 2 * p3 + p4)
    interval = ca.Function("closed_loop_model", [x_ref, a_ref, x, a, u, h, p], [plant, ca.vertcat(*residuals)],
                           ["x_ref", "a_ref", "x", "a", "u", "h", "p"], ["x_next", "residual"])
    torque = ca.Function("closed_loop_torque", [x_ref, x, u, p], [plant_torque(x_ref, x)],
                         ["x_ref", "x", "u", "p"], ["applied"])
    return interval, torque


@lru_cache(maxsize=8)
def closed_loop_derivatives(robot: RobotModel, substeps: int) -> tuple[StageDerivatives, StageDerivatives]:
    """The model plant's interval and its drive rows, compiled: ``z = (x_ref, a_ref, x, a, u, h)``
    -> ``(x_next, residual)``, and ``z = (x_ref, x, u)`` -> ``(applied torque, voltage)``; both with
    the parameters ``p`` of :func:`closed_loop_model`."""
    n, na = robot.n, 4 * robot.n * substeps
    interval, torque = closed_loop_model(robot, substeps)
    sizes = [4 * n, na, 4 * n, na, n, 1]
    z, p = ca.SX.sym("z", sum(sizes)), ca.SX.sym("p", interval.size1_in(6))
    parts = ca.vertsplit(z, np.cumsum([0, *sizes]).tolist())
    x_ref, _, x, _, u, _ = parts
    applied = torque(x_ref, x, u, p)
    c = p[2 * n + 3]
    volts = robot.drive_limits(1.0).voltage_of(applied / c, c * x[3 * n:])
    zd = ca.vertcat(x_ref, x, u)
    drive_z = ca.SX.sym("z", zd.shape[0])
    drive_c = ca.substitute(ca.vertcat(applied, volts), zd, drive_z)
    return (derivatives_of("model_stage", z, p, ca.vertcat(*interval(*parts, p))),
            derivatives_of("model_drive", drive_z, p, drive_c))
