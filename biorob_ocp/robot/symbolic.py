"""Symbolic elastic-joint dynamics in CasADi: a compact recursive Newton-Euler algorithm.

The PyPI ``pin`` wheel has no ``pinocchio.casadi``; this RNEA reads the same
``pinocchio.Model`` (``jointPlacements``, ``inertias``; revolute-z joints) and follows
Pinocchio's conventions: spatial quantities in the local joint frame, linear part first.
The payload is a symbolic parameter: a point mass at the tip, added linearly to the last
body's spatial inertia.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

_EZ = ca.DM([0.0, 0.0, 1.0])


def _rot_z(angle) -> ca.SX:
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


@dataclass(frozen=True)
class BodyInertia:
    """Spatial inertia at the joint-frame origin: mass [kg], first moment h = m*c [kg m],
    rotational inertia about the origin [kg m^2]."""

    mass: object
    first_moment: object
    rotational: object

    @staticmethod
    def from_pinocchio(inertia: pin.Inertia) -> BodyInertia:
        c = inertia.lever
        m = inertia.mass
        skew_c = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
        return BodyInertia(m, m * c, inertia.inertia - m * skew_c @ skew_c)

    @staticmethod
    def point_mass(mass, position: np.ndarray) -> BodyInertia:
        p = np.asarray(position, dtype=float)
        return BodyInertia(mass, mass * ca.DM(p), mass * ca.DM(p @ p * np.eye(3) - np.outer(p, p)))

    def scaled(self, factor) -> BodyInertia:
        """The body with its mass (and so its first moment and inertia) times ``factor``."""
        return BodyInertia(self.mass * factor, self.first_moment * factor, self.rotational * factor)

    def __add__(self, other: BodyInertia) -> BodyInertia:
        return BodyInertia(
            self.mass + other.mass, self.first_moment + other.first_moment, self.rotational + other.rotational
        )

    def momentum(self, v, w):
        """Spatial momentum (linear, angular at the origin) of the twist (v, w)."""
        h = self.first_moment
        return self.mass * v - ca.cross(h, w), self.rotational @ w + ca.cross(h, v)


def _bodies(model: pin.Model, payload, payload_position, mass_factors=None) -> list[BodyInertia]:
    """The links' spatial inertias, scaled by ``mass_factors`` if given, the payload point mass
    added to the last one (arguments as :func:`rnea`)."""
    bodies = [BodyInertia.from_pinocchio(model.inertias[i]) for i in range(1, model.nq + 1)]
    if mass_factors is not None:
        bodies = [body.scaled(mass_factors[i]) for i, body in enumerate(bodies)]
    if payload_position is not None:
        bodies[-1] = bodies[-1] + BodyInertia.point_mass(payload, payload_position)
    return bodies


def rnea(model: pin.Model, q, dq, ddq, payload=0.0, payload_position=None, with_gravity=True, mass_factors=None):
    """Joint torques ``M(q) ddq + C(q, dq) dq + g(q)`` [Nm] for a revolute-z serial chain.

    Parameters
    ----------
    model : pinocchio.Model  the chain (jointPlacements, inertias, gravity)
    q, dq, ddq : casadi SX, shape (n,)  joint angles [rad], rates [rad/s], accelerations [rad/s^2]
    payload : SX or float  point mass [kg] at ``payload_position`` in the last joint frame [m]
    mass_factors : SX, shape (n,), optional  each link's mass and inertia scaled (a plant's error)
    """
    n = model.nq
    bodies = _bodies(model, payload, payload_position, mass_factors)
    g0 = ca.DM(model.gravity.linear) if with_gravity else ca.DM.zeros(3)
    v, w = ca.DM.zeros(3), ca.DM.zeros(3)
    a, alpha = -g0, ca.DM.zeros(3)
    rotations, offsets, forces = [], [], []
    for i in range(n):
        placement = model.jointPlacements[i + 1]
        rot = ca.DM(placement.rotation) @ _rot_z(q[i])
        p = ca.DM(placement.translation)
        # parent motion expressed in this joint's frame, then the joint's own motion added;
        # the velocity-product term is the spatial cross product (v_in, w_in) x (0, e_z dq)
        v_in, w_in = rot.T @ (v + ca.cross(w, p)), rot.T @ w
        a_in, alpha_in = rot.T @ (a + ca.cross(alpha, p)), rot.T @ alpha
        joint_rate = _EZ * dq[i]
        v, w = v_in, w_in + joint_rate
        a = a_in + ca.cross(v_in, joint_rate)
        alpha = alpha_in + _EZ * ddq[i] + ca.cross(w_in, joint_rate)
        hv, hw = bodies[i].momentum(v, w)
        ha, halpha = bodies[i].momentum(a, alpha)
        f = ha + ca.cross(w, hv)
        tau = halpha + ca.cross(w, hw) + ca.cross(v, hv)
        rotations.append(rot)
        offsets.append(p)
        forces.append([f, tau])
    torques = [None] * n
    for i in range(n - 1, -1, -1):
        f, tau = forces[i]
        torques[i] = tau[2]
        if i > 0:
            rot, p = rotations[i], offsets[i]
            forces[i - 1][0] = forces[i - 1][0] + rot @ f
            forces[i - 1][1] = forces[i - 1][1] + rot @ tau + ca.cross(p, rot @ f)
    return ca.vertcat(*torques)


def kinetic_energy(model: pin.Model, q, dq, payload=0.0, payload_position=None):
    """The chain's kinetic energy ``dq^T M(q) dq / 2`` [J] from its links' twists (the RNEA's
    forward pass, without the mass matrix); arguments as :func:`rnea`."""
    v, w, energy = ca.DM.zeros(3), ca.DM.zeros(3), 0
    for i, body in enumerate(_bodies(model, payload, payload_position)):
        placement = model.jointPlacements[i + 1]
        rot = ca.DM(placement.rotation) @ _rot_z(q[i])
        v, w = rot.T @ (v + ca.cross(w, ca.DM(placement.translation))), rot.T @ w + _EZ * dq[i]
        linear, angular = body.momentum(v, w)
        energy = energy + 0.5 * (ca.dot(v, linear) + ca.dot(w, angular))
    return energy


def rk4(xdot, x, h, substeps: int = 1):
    """``substeps`` classic RK4 steps of total length h for ``x' = xdot(x)`` (CasADi or numpy)."""
    step = h / substeps
    for _ in range(substeps):
        k1 = xdot(x)
        k2 = xdot(x + 0.5 * step * k1)
        k3 = xdot(x + 0.5 * step * k2)
        k4 = xdot(x + step * k3)
        x = x + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def spd_solve(a: ca.SX, b: ca.SX) -> ca.SX:
    """``a^-1 b`` for a symmetric positive definite ``a`` (a mass matrix) by its LDL^T factors,
    written out: 82 operations for n = 4 against 206 for ``ca.solve``'s QR (the simulator's
    forward dynamics); only the lower triangle of ``a`` is read."""
    n = a.shape[0]
    lower, d = [[None] * n for _ in range(n)], [None] * n
    for j in range(n):
        d[j] = a[j, j] - sum((lower[j][k] ** 2 * d[k] for k in range(j)), ca.SX(0))
        for i in range(j + 1, n):
            lower[i][j] = (a[i, j] - sum((lower[i][k] * lower[j][k] * d[k] for k in range(j)), ca.SX(0))) / d[j]
    y = []
    for i in range(n):
        y.append(b[i] - sum((lower[i][k] * y[k] for k in range(i)), ca.SX(0)))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = y[i] / d[i] - sum((lower[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))
    return ca.vertcat(*x)


def _spring_vector(springs, values, method: str):
    return ca.vertcat(*[getattr(s, method)(values[i]) for i, s in enumerate(springs)])


@dataclass(frozen=True)
class SymbolicModel:
    """Named CasADi Functions of a :class:`~biorob_ocp.robot.model.RobotModel` (SX, payload symbolic).

    Functions (inputs -> outputs):

    - ``rnea(q, dq, ddq, payload) -> tau``  rigid-link inverse dynamics without friction [Nm]
    - ``mass_matrix(q, payload) -> M``, ``coriolis(q, dq, payload) -> Cdq``, ``gravity(q, payload) -> g``
    - ``momentum(q, dq, payload) -> (M dq, C^T dq)``  the generalised momentum [Nm s] and the
      momentum observer's ``dM/dt dq - C dq`` [Nm], the kinetic energy's gradients in dq and q
      (Lagrange: ``d/dt(M dq) - dT/dq + g = tau``); 342 operations against 947 through M and C
    - ``tip(q) -> p``  tip position [m]; ``tip_pitch(q) -> pitch``  gripper pitch [rad]
    - ``chain(q) -> (points, tip_rotation)``  the joint origins and the tip [m], columns of (3, n + 1)
    - ``spring_torque(delta) -> tau_e``, ``spring_deflection(tau_e) -> delta``
    - ``link_acceleration(q, dq, tau, payload) -> ddq``  ``M^-1 (tau - C dq - g)``
    - ``ode(x, tau_m, tau_ext, payload) -> xdot``  the elastic-joint ODE
    - ``plant_ode(x, tau_m, tau_ext, payload, factors) -> xdot``  the same ODE of a plant whose link
      masses, spring stiffnesses and frictions are the model's times ``factors`` =
      (link mass (n), stiffness (n), friction (1)), as ``sim.scenarios.plant_factors`` orders them;
      ``plant_gravity(q, payload, mass_factors) -> g`` its gravity torque,
      ``plant_rnea(q, dq, ddq, payload, mass_factors) -> tau`` its inverse dynamics (no friction)
    """

    rnea: ca.Function
    mass_matrix: ca.Function
    coriolis: ca.Function
    gravity: ca.Function
    momentum: ca.Function
    tip: ca.Function
    chain: ca.Function
    tip_pitch: ca.Function
    spring_torque: ca.Function
    spring_deflection: ca.Function
    link_acceleration: ca.Function
    ode: ca.Function
    plant_ode: ca.Function
    plant_gravity: ca.Function
    plant_rnea: ca.Function

    @staticmethod
    def build(robot) -> SymbolicModel:
        n = robot.n
        model, _ = robot.pin_model()
        tip_offset = robot.tip_placement.translation  # the payload point
        q, dq, ddq, tau = (ca.SX.sym(name, n) for name in ("q", "dq", "ddq", "tau"))
        payload = ca.SX.sym("payload")

        def inverse_dynamics(q_, dq_, ddq_, with_gravity=True):
            return rnea(model, q_, dq_, ddq_, payload, tip_offset, with_gravity)

        zero = ca.DM.zeros(n)
        full = inverse_dynamics(q, dq, ddq)
        grav = inverse_dynamics(q, zero, zero)
        mass = ca.jacobian(inverse_dynamics(q, zero, ddq, with_gravity=False), ddq)
        cdq = inverse_dynamics(q, dq, zero, with_gravity=False)
        accel = spd_solve(mass, tau - cdq - grav)
        energy = kinetic_energy(model, q, dq, payload, tip_offset)

        delta, tau_e_in = ca.SX.sym("delta", n), ca.SX.sym("tau_e", n)
        spring_torque = ca.Function(
            "spring_torque", [delta], [_spring_vector(robot.springs, delta, "torque")], ["delta"], ["tau_e"]
        )
        spring_deflection = ca.Function(
            "spring_deflection",
            [tau_e_in],
            [_spring_vector(robot.springs, tau_e_in, "deflection")],
            ["tau_e"],
            ["delta"],
        )
        link_acceleration = ca.Function(
            "link_acceleration", [q, dq, tau, payload], [accel], ["q", "dq", "tau", "payload"], ["ddq"]
        )

        x, tau_m, tau_ext = ca.SX.sym("x", 4 * n), ca.SX.sym("tau_m", n), ca.SX.sym("tau_ext", n)
        factors = ca.SX.sym("factors", 2 * n + 1)

        def elastic_ode(mass_factors=None, stiffness=1.0, friction=1.0):
            """Eqs 9-11 with the cable reaction; the link side through ``M^-1`` of the (scaled) RNEA."""
            xq, xdq, xth, xdth = x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]
            coupling = ca.DM(robot.coupling)
            tau_e = stiffness * spring_torque(xth - xq - coupling @ xq)
            link_tau = tau_e + coupling.T @ tau_e + tau_ext - friction * ca.DM(robot.joint_friction) * xdq
            if mass_factors is None:
                xddq = link_acceleration(xq, xdq, link_tau, payload)
            else:

                def scaled(q_, dq_, ddq_, with_gravity=True):
                    return rnea(model, q_, dq_, ddq_, payload, tip_offset, with_gravity, mass_factors)

                m_scaled = ca.jacobian(scaled(xq, zero, ddq, with_gravity=False), ddq)
                bias = scaled(xq, xdq, zero)
                xddq = spd_solve(ca.substitute(m_scaled, ddq, zero), link_tau - bias)
            xddth = (tau_m - friction * ca.DM(robot.motor_damping) * xdth - tau_e) / ca.DM(robot.motor_inertia)
            return ca.vertcat(xdq, xddq, xdth, xddth)

        ode = ca.Function(
            "ode", [x, tau_m, tau_ext, payload], [elastic_ode()], ["x", "tau_m", "tau_ext", "payload"], ["xdot"]
        )
        mass_factors = ca.SX.sym("mass_factors", n)
        plant_rnea = ca.Function(
            "plant_rnea",
            [q, dq, ddq, payload, mass_factors],
            [rnea(model, q, dq, ddq, payload, tip_offset, True, mass_factors)],
            ["q", "dq", "ddq", "payload", "mass_factors"],
            ["tau"],
        )
        plant_gravity = ca.Function(
            "plant_gravity",
            [q, payload, mass_factors],
            [rnea(model, q, zero, zero, payload, tip_offset, True, mass_factors)],
            ["q", "payload", "mass_factors"],
            ["g"],
        )
        plant_ode = ca.Function(
            "plant_ode",
            [x, tau_m, tau_ext, payload, factors],
            [elastic_ode(factors[:n], factors[n : 2 * n], factors[2 * n])],
            ["x", "tau_m", "tau_ext", "payload", "factors"],
            ["xdot"],
        )

        chain_points, tip_rotation = _chain_frames(model, q, robot.tip_placement)
        tip = chain_points[:, -1]
        up = -ca.DM(robot.gravity_vector) / float(np.linalg.norm(robot.gravity_vector))
        x_axis, z_axis = tip_rotation[:, 0], tip_rotation[:, 2]
        outward = ca.cross(up, z_axis)
        pitch = ca.atan2(ca.dot(x_axis, up), ca.dot(x_axis, outward) / ca.norm_2(outward))
        return SymbolicModel(
            rnea=ca.Function("rnea", [q, dq, ddq, payload], [full], ["q", "dq", "ddq", "payload"], ["tau"]),
            mass_matrix=ca.Function("mass_matrix", [q, payload], [mass], ["q", "payload"], ["M"]),
            coriolis=ca.Function("coriolis", [q, dq, payload], [cdq], ["q", "dq", "payload"], ["Cdq"]),
            gravity=ca.Function("gravity", [q, payload], [grav], ["q", "payload"], ["g"]),
            momentum=ca.Function(
                "momentum",
                [q, dq, payload],
                [ca.gradient(energy, dq), ca.gradient(energy, q)],
                ["q", "dq", "payload"],
                ["p", "coriolis_transpose"],
            ),
            tip=ca.Function("tip", [q], [tip], ["q"], ["p"]),
            chain=ca.Function("chain", [q], [chain_points, tip_rotation], ["q"], ["points", "tip_rotation"]),
            tip_pitch=ca.Function("tip_pitch", [q], [pitch], ["q"], ["pitch"]),
            spring_torque=spring_torque,
            spring_deflection=spring_deflection,
            link_acceleration=link_acceleration,
            ode=ode,
            plant_ode=plant_ode,
            plant_gravity=plant_gravity,
            plant_rnea=plant_rnea,
        )


def _chain_frames(model: pin.Model, q, tip_placement: pin.SE3):
    """Forward kinematics of the revolute-z chain: the joint origins and the tip [m] as the columns
    of a (3, n + 1) matrix, and the tip's rotation."""
    rot, pos, points = ca.DM.eye(3), ca.DM.zeros(3), []
    for i in range(model.nq):
        placement = model.jointPlacements[i + 1]
        pos = pos + rot @ ca.DM(placement.translation)
        points.append(pos)
        rot = rot @ ca.DM(placement.rotation) @ _rot_z(q[i])
    points.append(pos + rot @ ca.DM(tip_placement.translation))
    return ca.horzcat(*points), rot @ ca.DM(tip_placement.rotation)
