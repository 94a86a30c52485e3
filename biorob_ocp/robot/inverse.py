"""Inverse model: desired joint trajectory -> motor set-points (paper §5.1).

Full model (eq 13): ``theta_d = k_e^-1(tau_e,d) + q_d + alpha_c(q_d)`` with the spring torques that
balance the link torque, ``(I + P)^T tau_e,d = M ddq_d + C dq_d + D dq_d + g`` (cable reaction
included). Steady state (eq 15): the same with only ``g(q_d)``. Motor torque (eq 14, typo fixed):
``tau_m,d = I_m ddtheta_d + D_m dtheta_d + tau_e,d``. Time derivatives of theta_d are exact:
forward-mode AD of eq 13 along the trajectory's jets (q_d up to its fourth derivative, payload up
to its second), never finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from biorob_ocp.common.compile import compiled_in_background
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.robot.trajectory import JointTrajectory


@dataclass(frozen=True)
class MotorReference:
    """Motor set-points along a trajectory, each shape (N, n), joint side."""

    theta: np.ndarray  # [rad]
    dtheta: np.ndarray  # [rad/s]
    ddtheta: np.ndarray  # [rad/s^2]
    tau_e: np.ndarray  # spring torques [Nm]
    tau_m: np.ndarray  # motor torques (eq 14) [Nm]


@lru_cache(maxsize=8)
def motor_reference_function(robot: RobotModel, steady_state: bool = False) -> ca.Function:
    """``(q, dq, ddq, d3q, d4q, payload, dpayload, ddpayload) -> (theta, dtheta, ddtheta, tau_e, tau_m)``,
    compiled (:func:`~biorob_ocp.common.compile.compiled_in_background`)."""
    n, sym = robot.n, robot.symbolic
    jet = [ca.SX.sym(name, n) for name in ("q", "dq", "ddq", "d3q", "d4q")]
    pjet = [ca.SX.sym(name) for name in ("payload", "dpayload", "ddpayload")]
    q, dq, ddq = jet[:3]
    payload = pjet[0]
    if steady_state:
        tau_link = sym.gravity(q, payload)
    else:
        tau_link = sym.rnea(q, dq, ddq, payload) + ca.DM(robot.joint_friction) * dq
    coupling = ca.DM(robot.coupling)
    tau_e = ca.solve(ca.DM.eye(n) + coupling.T, tau_link)
    theta = sym.spring_deflection(tau_e) + q + coupling @ q

    def rate(expr, order):
        """d/dt of expr, a function of jet[:order] and pjet[:2]."""
        variables = ca.vertcat(*jet[:order], pjet[0], pjet[1])
        directions = ca.vertcat(*jet[1 : order + 1], pjet[1], pjet[2])
        return ca.jtimes(expr, variables, directions)

    dtheta = rate(theta, 3)
    ddtheta = rate(dtheta, 4)
    tau_m = ca.DM(robot.motor_inertia) * ddtheta + ca.DM(robot.motor_damping) * dtheta + tau_e
    return compiled_in_background(
        ca.Function(
            "motor_reference_steady" if steady_state else "motor_reference",
            [*jet, *pjet],
            [theta, dtheta, ddtheta, tau_e, tau_m],
            ["q", "dq", "ddq", "d3q", "d4q", "payload", "dpayload", "ddpayload"],
            ["theta", "dtheta", "ddtheta", "tau_e", "tau_m"],
        )
    )


def motor_reference(robot: RobotModel, traj: JointTrajectory, steady_state: bool = False) -> MotorReference:
    """Motor set-points for a joint trajectory by eq 13 (or eq 15) and eq 14."""
    f = motor_reference_function(robot, steady_state).map(traj.t.size)
    jets = [traj.derivatives[k].T for k in range(5)]
    outputs = f(*jets, *(traj.payload[k][None, :] for k in range(3)))
    return MotorReference(*(np.array(v).T for v in outputs))
