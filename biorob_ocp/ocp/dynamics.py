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
    """Compiled first and second derivatives of one lifted RK4 interval.

    ``z = (x, u, a, h)``; ``c(z) = (x_next, residual)``. ``jacobian(z, payload) -> dc/dz`` and
    ``hessian(z, payload, lam) -> triu(d^2 (lam . c) / dz^2)``, C code compiled once and cached
    on disk (:mod:`biorob_ocp.compile`); the sparsity patterns are those of the outputs.
    """

    jacobian: ca.Function
    hessian: ca.Function
    jacobian_sparsity: ca.Sparsity
    hessian_sparsity: ca.Sparsity
    size_c: int


@lru_cache(maxsize=8)
def stage_derivatives(robot: RobotModel, substeps: int) -> StageDerivatives:
    stage = lifted_rk4_stage(robot, substeps)
    n = robot.n
    sizes = [4 * n, n, 4 * n * substeps, 1]
    z, payload = ca.SX.sym("z", sum(sizes)), ca.SX.sym("payload")
    parts = ca.vertsplit(z, np.cumsum([0, *sizes]).tolist())
    c = ca.vertcat(*stage(*parts, payload))
    lam = ca.SX.sym("lam", c.shape[0])
    jac = ca.jacobian(c, z)
    hess = ca.triu(ca.hessian(ca.dot(lam, c), z)[0])
    return StageDerivatives(compiled(ca.Function("stage_jacobian", [z, payload], [jac])),
                            compiled(ca.Function("stage_hessian", [z, payload, lam], [hess])),
                            jac.sparsity(), hess.sparsity(), c.shape[0])


@lru_cache(maxsize=8)
def rk4_integrator(robot: RobotModel, substeps: int) -> ca.Function:
    """``(x, u, h, payload) -> x_next``: plain RK4 on the explicit ODE (verification, output)."""
    n = robot.n
    x, u, h, payload = ca.SX.sym("x", 4 * n), ca.SX.sym("u", n), ca.SX.sym("h"), ca.SX.sym("payload")
    ode, zero = robot.symbolic.ode, ca.DM.zeros(n)
    state = rk4(lambda s: ode(s, u, zero, payload), x, h, substeps)
    return ca.Function("rk4", [x, u, h, payload], [state], ["x", "u", "h", "payload"], ["x_next"])
