"""The dynamics of one shooting interval: the lifted RK4 stage, compiled derivatives of any
stage function (:func:`derivatives_of`), and the plain RK4 integrator used to sample and
re-integrate a solution.

The link accelerations at the RK stages are decision variables, tied to the link dynamics by the
inverse-dynamics residual ``RNEA(q, dq, A) + D dq - (I + P)^T tau_e = 0`` (no mass-matrix inverse
anywhere); the motor side is explicit, ``ddtheta = (u - D_m dtheta - tau_e) / I_m``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cached_property, lru_cache

import casadi as ca
import numpy as np

from biorob_ocp.common.compile import (
    Derivatives,
    Library,
    compiled_in_background,
    compiled_libraries,
    compiled_together,
)
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.robot.symbolic import rk4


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
    friction, motor_inertia, motor_damping = (
        ca.DM(v) for v in (robot.joint_friction, robot.motor_inertia, robot.motor_damping)
    )
    residuals = []

    def derivative(state, accel):
        q, dq, th, dth = state[:n], state[n : 2 * n], state[2 * n : 3 * n], state[3 * n :]
        tau_e = sym.spring_torque(th - q - coupling @ q)
        residuals.append(sym.rnea(q, dq, accel, payload) + friction * dq - tau_e - coupling.T @ tau_e)
        return ca.vertcat(dq, accel, dth, (u - motor_damping * dth - tau_e) / motor_inertia)

    step = h / substeps
    state = x
    for s in range(substeps):
        stage = [a[(4 * s + i) * n : (4 * s + i + 1) * n] for i in range(4)]
        k1 = derivative(state, stage[0])
        k2 = derivative(state + 0.5 * step * k1, stage[1])
        k3 = derivative(state + 0.5 * step * k2, stage[2])
        k4 = derivative(state + step * k3, stage[3])
        state = state + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(
        "lifted_rk4_stage",
        [x, u, a, h, payload],
        [state, ca.vertcat(*residuals)],
        ["x", "u", "a", "h", "payload"],
        ["x_next", "residual"],
    )


@dataclass(frozen=True)
class StageDerivatives:
    """Compiled value, first and second derivatives of a function ``c(z, p)`` of one interval's
    variables z and parameters p.

    ``value(z, p) -> c``, ``jacobian(z, p) -> dc/dz`` and ``hessian(z, p, lam) -> triu(d^2 (lam . c)
    / dz^2)``: C code compiled once and cached on disk (:mod:`biorob_ocp.common.compile`); the sparsity
    patterns are those of the outputs; ``symbolic`` the value as CasADi's own SX Function, which
    its AD differentiates (the compiled value carries its reverse sweep only).
    """

    value: ca.Function
    jacobian: ca.Function
    hessian: ca.Function
    jacobian_sparsity: ca.Sparsity
    hessian_sparsity: ca.Sparsity
    size_c: int
    symbolic: ca.Function

    @cached_property
    def key(self) -> str:
        """A digest of the derivatives (of their libraries, where compiled): equal for the same
        function built the same way, whichever robot object it was built for."""
        return hashlib.sha256((self.jacobian.serialize() + self.hessian.serialize()).encode()).hexdigest()


QUICK_BUILD = ("-O0",)  # a first build's flags: the stage Hessian in 2.2 s instead of 14.9 s at -O1, evaluated
# in 161 instead of 67 us (measured); -O1 follows in the background


def derivatives_of(name: str, z: ca.SX, p: ca.SX, c: ca.SX) -> StageDerivatives:
    """:class:`StageDerivatives` of ``c(z, p)`` (SX expressions), compiled."""
    return derivatives_of_all([(name, z, p, c)])[0]


def derivatives_of_all(
    functions: list[tuple[str, ca.SX, ca.SX, ca.SX]], interpreted_first: bool = False
) -> list[StageDerivatives]:
    """:func:`derivatives_of` for several ``(name, z, p, c)`` (distinct names), built together: the
    values (each with its reverse sweep, which CasADi asks of an NLP's constraints), the
    Jacobians and the Hessians in three libraries compiled side by side; ``interpreted_first``:
    a first build evaluates them in CasADi's virtual machine and compiles them in the background
    (:class:`~biorob_ocp.common.compile.Library`)."""
    if not functions:
        return []
    values, jacobians, hessians, sizes = [], [], [], []
    for name, z, p, c in functions:
        lam = ca.SX.sym("lam", c.shape[0])
        jac = ca.jacobian(c, z)
        hess = ca.triu(ca.hessian(ca.dot(lam, c), z)[0])
        values.append(ca.Function(f"{name}_value", [z, p], [c]))
        jacobians.append(ca.Function(f"{name}_jacobian", [z, p], [jac]))
        hessians.append(ca.Function(f"{name}_hessian", [z, p, lam], [hess]))
        sizes.append((jac.sparsity(), hess.sparsity(), c.shape[0]))
    # the Hessians first: the slowest compile starts first
    built_hessians, built_values, built_jacobians = compiled_libraries(
        [
            Library(tuple(hessians), interpreted_first=interpreted_first),
            Library(tuple(values), Derivatives.REVERSE, interpreted_first),
            Library(tuple(jacobians), interpreted_first=interpreted_first),
        ],
        quick=QUICK_BUILD,
    )
    return [
        StageDerivatives(value, jacobian, hessian, *size, symbolic)
        for value, jacobian, hessian, size, symbolic in zip(
            built_values, built_jacobians, built_hessians, sizes, values
        )
    ]


@lru_cache(maxsize=8)
def compiled_stage(robot: RobotModel, substeps: int) -> ca.Function:
    """:func:`lifted_rk4_stage` compiled with its first and second derivatives (one library):
    CasADi's AD of an expression that calls it, per stage, runs compiled code."""
    return compiled_together(
        [lifted_rk4_stage(robot, substeps)], quick=QUICK_BUILD, derivatives=Derivatives.SECOND_ORDER
    )[0]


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
    """``(x, u, h, payload) -> x_next``: plain RK4 on the explicit ODE (verification, output),
    compiled (:func:`~biorob_ocp.common.compile.compiled_in_background`)."""
    n = robot.n
    x, u, h, payload = ca.SX.sym("x", 4 * n), ca.SX.sym("u", n), ca.SX.sym("h"), ca.SX.sym("payload")
    ode, zero = robot.symbolic.ode, ca.DM.zeros(n)
    state = rk4(lambda s: ode(s, u, zero, payload), x, h, substeps)
    return compiled_in_background(
        ca.Function(f"rk4_{substeps}", [x, u, h, payload], [state], ["x", "u", "h", "payload"], ["x_next"])
    )
