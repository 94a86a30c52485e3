"""The elastic-joint robot model: immutable parameters, numeric dynamics on Pinocchio.

State ``x = (q, dq, theta, dtheta)``, shape (4n,): joint angles [rad] and rates, motor angles
and rates, all joint side (reflected through the gear, eqs 5-8). Input ``tau_m`` [Nm], joint side.

Spring deflection ``delta = theta - q - alpha_c(q)`` with ``alpha_c(q) = P q`` (eq 2); the spring
torque ``tau_e = k_e(delta)`` (eq 9) acts on the links as ``(I + P)^T tau_e = tau_e + tau_c``:
the cable routed over a deflection pulley also loads the joint it passes (DESIGN.md §3).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pinocchio as pin

from biorob_ocp.common.compile import over_rows
from biorob_ocp.robot.drive import DriveLimits
from biorob_ocp.robot.springs import Spring
from biorob_ocp.robot.symbolic import SymbolicModel


def frozen_array(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class RobotModel:
    """An n-joint serial revolute arm with one series-elastic actuator per joint.

    Arrays have shape (n,) unless said; SI units, joint side. Build with :func:`load_robot`.
    """

    name: str
    joint_placements: np.ndarray  # (n, 4, 4): joint frame at q = 0 in the previous one's; z = axis
    tip_frame: np.ndarray  # (4, 4): the tip (payload point) in the last joint frame
    collision_radius: np.ndarray  # (n,): each link's capsule radius [m] (joint i to i + 1, the last to the tip)
    joint_names: tuple[str, ...]
    q_lower: np.ndarray  # joint limits [rad]
    q_upper: np.ndarray
    link_mass: np.ndarray  # [kg], motors carried included
    link_com: np.ndarray  # (n, 3) [m] in the joint frame
    link_inertia: np.ndarray  # (n, 3, 3) [kg m^2] about the COM, joint-frame axes
    joint_friction: np.ndarray  # D [Nms/rad]
    springs: tuple[Spring, ...]
    max_deflection: np.ndarray  # [rad]
    gear_ratio: np.ndarray  # z [-]
    gear_inertia: np.ndarray  # I_g [kg m^2], joint side
    gear_friction: np.ndarray  # d_g [Nms/rad], joint side
    rotor_inertia: np.ndarray  # [kg m^2], motor side
    rotor_friction: np.ndarray  # [Nms/rad], motor side
    resistance: np.ndarray  # R_a [Ohm]
    torque_constant: np.ndarray  # k_t [Nm/A]
    speed_constant: np.ndarray  # k_v [V s/rad]
    max_motor_speed: np.ndarray  # motor side [rad/s]
    supply_voltage: float  # [V]
    max_current: float  # [A]
    max_torque: float  # joint side [Nm]
    coupling: np.ndarray  # P (n, n): alpha_c(q) = P q
    gravity_vector: np.ndarray  # (3,) [m/s^2]
    default_payload: float  # [kg]
    _pin_cache: dict = field(default_factory=dict, init=False, repr=False)

    def __getstate__(self) -> dict:
        """Pickled without its caches (Pinocchio models, CasADi functions): rebuilt on use (Dask workers)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "_pin_cache"}

    def __setstate__(self, state: dict) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_pin_cache", {})

    # ------------------------------------------------------------------ derived parameters
    @property
    def n(self) -> int:
        return len(self.joint_names)

    @cached_property
    def motor_inertia(self) -> np.ndarray:
        """Reflected rotor + gear inertia ``I_m = z^2 I_rotor + I_g`` (eq 7) [kg m^2]."""
        return frozen_array(self.gear_ratio**2 * self.rotor_inertia + self.gear_inertia)

    @cached_property
    def motor_damping(self) -> np.ndarray:
        """Reflected rotor + gear friction ``D_m = z^2 d_m + d_g`` (eq 8) [Nms/rad]."""
        return frozen_array(self.gear_ratio**2 * self.rotor_friction + self.gear_friction)

    @cached_property
    def max_joint_speed(self) -> np.ndarray:
        """Motor speed limit seen at the joint, ``omega_max / z`` (eq 5) [rad/s]."""
        return frozen_array(self.max_motor_speed / self.gear_ratio)

    @cached_property
    def stiffness_at_rest(self) -> np.ndarray:
        """Spring stiffness at zero deflection [Nm/rad]."""
        return frozen_array([s.stiffness(0.0) for s in self.springs])

    @property
    def tip_placement(self) -> pin.SE3:
        """The tip frame (payload point) in the last joint frame."""
        return pin.SE3(self.tip_frame)

    # ------------------------------------------------------------------ Pinocchio models
    def pin_model(self, payload: float = 0.0) -> tuple[pin.Model, pin.Data]:
        """The rigid-link Pinocchio model (and a workspace) with a point payload [kg] at the tip."""
        key = float(payload)
        if key not in self._pin_cache:
            model = pin.Model()
            model.gravity = pin.Motion(self.gravity_vector, np.zeros(3))
            parent = 0
            for i in range(self.n):
                jid = model.addJoint(
                    parent,
                    pin.JointModelRZ(),
                    pin.SE3(self.joint_placements[i]),
                    self.joint_names[i],
                    max_effort=np.full(1, self.max_torque),
                    max_velocity=np.full(1, self.max_joint_speed[i]),
                    min_config=self.q_lower[i : i + 1],
                    max_config=self.q_upper[i : i + 1],
                )
                model.appendBodyToJoint(
                    jid, pin.Inertia(self.link_mass[i], self.link_com[i], self.link_inertia[i]), pin.SE3.Identity()
                )
                parent = jid
            if key > 0:
                model.appendBodyToJoint(
                    parent, pin.Inertia(key, self.tip_placement.translation, np.zeros((3, 3))), pin.SE3.Identity()
                )
            model.addFrame(pin.Frame("tip", parent, self.tip_placement, pin.FrameType.OP_FRAME))
            self._pin_cache[key] = (model, model.createData())
        return self._pin_cache[key]

    # ------------------------------------------------------------------ kinematics
    def tip_pose(self, q) -> pin.SE3:
        """World pose of the tip frame."""
        model, data = self.pin_model()
        pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float))
        return data.oMf[model.getFrameId("tip")]

    def chain_points(self, q) -> np.ndarray:
        """The joint origins and the tip [m] in the world frame, shape (n + 1, 3): link i runs from
        point i to point i + 1."""
        model, data = self.pin_model()
        pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float))
        origins = [data.oMi[j].translation for j in range(1, model.njoints)]
        return np.array([*origins, data.oMf[model.getFrameId("tip")].translation])

    def tip_position(self, q) -> np.ndarray:
        """Tip position [m] in the world (base) frame, shape (3,)."""
        return self.tip_pose(q).translation.copy()

    def tip_positions(self, q: np.ndarray) -> np.ndarray:
        """Tip positions [m] for joint angles (N, n) (a run, a reference), shape (N, 3). Compiled
        over the rows (:func:`~biorob_ocp.common.compile.over_rows`): 0.7 ms for a 6 000-step run against
        11 ms in CasADi's virtual machine, the same values to the bit."""
        return over_rows(self.symbolic.tip, np.asarray(q, dtype=float))[0]

    def tip_pitch(self, q) -> float:
        """Gripper pitch [rad]: angle of the tip x-axis above the horizontal, about the tip z-axis."""
        rot = self.tip_pose(q).rotation
        return pitch_from_rotation(rot, self.gravity_vector)

    def tip_jacobian(self, q) -> np.ndarray:
        """Jacobian of ``(tip position, pitch)`` w.r.t. q, shape (4, n); world-aligned.

        The pitch row is the angular velocity about the tip z-axis (exact while that pitch axis
        is horizontal, as on arms whose pitch joints are parallel and horizontal).
        """
        model, data = self.pin_model()
        q = np.asarray(q, dtype=float)
        fid = model.getFrameId("tip")
        jac = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        z_tip = data.oMf[fid].rotation[:, 2]
        return np.vstack([jac[:3], z_tip @ jac[3:]])

    # ------------------------------------------------------------------ rigid-link dynamics
    def mass_matrix(self, q, payload: float = 0.0) -> np.ndarray:
        """Link mass matrix ``M(q)`` [kg m^2], shape (n, n)."""
        model, data = self.pin_model(payload)
        m = pin.crba(model, data, np.asarray(q, dtype=float))
        return np.triu(m) + np.triu(m, 1).T

    def gravity(self, q, payload: float = 0.0) -> np.ndarray:
        """Gravity torque ``g(q)`` [Nm]."""
        model, data = self.pin_model(payload)
        return pin.computeGeneralizedGravity(model, data, np.asarray(q, dtype=float)).copy()

    def coriolis(self, q, dq, payload: float = 0.0) -> np.ndarray:
        """Coriolis and centrifugal torque ``C(q, dq) dq`` [Nm]."""
        model, data = self.pin_model(payload)
        q, dq = np.asarray(q, dtype=float), np.asarray(dq, dtype=float)
        return pin.nonLinearEffects(model, data, q, dq) - self.gravity(q, payload)

    def link_torque(self, q, dq, ddq, payload: float = 0.0) -> np.ndarray:
        """Rigid-link inverse dynamics ``M ddq + C dq + D dq + g`` (eq 10, left side) [Nm]."""
        model, data = self.pin_model(payload)
        tau = pin.rnea(model, data, *(np.asarray(v, dtype=float) for v in (q, dq, ddq)))
        return tau + self.joint_friction * dq

    # ------------------------------------------------------------------ springs and coupling
    def spring_torque(self, deflection) -> np.ndarray:
        """Spring torques ``k_e(delta)`` [Nm] for deflections [rad], shape (..., n)."""
        d = np.asarray(deflection, dtype=float)
        return np.stack([s.torque(d[..., i]) for i, s in enumerate(self.springs)], axis=-1)

    def spring_deflection(self, torque) -> np.ndarray:
        """Inverse spring characteristic ``k_e^-1(tau)`` [rad], shape (..., n)."""
        t = np.asarray(torque, dtype=float)
        return np.stack([s.deflection(t[..., i]) for i, s in enumerate(self.springs)], axis=-1)

    def spring_energy(self, deflection) -> np.ndarray:
        """Potential energy [J] stored in the springs, summed over joints, shape (...)."""
        d = np.asarray(deflection, dtype=float)
        return sum(s.energy(d[..., i]) for i, s in enumerate(self.springs))

    def deflection(self, q, theta) -> np.ndarray:
        """Spring deflection ``theta - q - alpha_c(q)`` (eqs 2, 9) [rad], shape (..., n)."""
        q = np.asarray(q, dtype=float)
        return np.asarray(theta, dtype=float) - q - q @ self.coupling.T

    def spring_torque_on_links(self, tau_e) -> np.ndarray:
        """Torque the springs put on the links, ``tau_e + tau_c = (I + P)^T tau_e`` [Nm]."""
        tau_e = np.asarray(tau_e, dtype=float)
        return tau_e + tau_e @ self.coupling

    def spring_torque_from_link_torque(self, tau_link) -> np.ndarray:
        """Spring torques that balance a link torque: solves ``(I + P)^T tau_e = tau_link``."""
        tau_link = np.asarray(tau_link, dtype=float)
        return np.linalg.solve(np.eye(self.n) + self.coupling.T, tau_link.T).T

    def motor_angles_from_spring_torque(self, q, tau_e) -> np.ndarray:
        """Motor angles that produce spring torques ``tau_e`` at joint angles q (eqs 2, 12) [rad]."""
        q = np.asarray(q, dtype=float)
        return self.spring_deflection(tau_e) + q + q @ self.coupling.T

    def static_torque(self, q, payload: float = 0.0) -> np.ndarray:
        """Spring (and motor) torques that hold q at rest against gravity [Nm]."""
        return self.spring_torque_from_link_torque(self.gravity(q, payload))

    def payload_held(self, q: np.ndarray, tau_e: np.ndarray) -> float:
        """The payload [kg] that the spring torques ``tau_e`` (N, n) [Nm] hold at rest at the joint
        angles ``q`` (N, n) beyond the arm itself: least squares on ``(I + P)^T tau_e - g(q, 0) =
        m (g(q, 1) - g(q, 0))``."""
        gravity = self.symbolic.gravity  # compiled, over the rows (a rest's samples)
        empty, loaded = (over_rows(gravity, q, np.full((len(q), 1), payload))[0] for payload in (0.0, 1.0))
        per_kg, excess = (loaded - empty).ravel(), (self.spring_torque_on_links(tau_e) - empty).ravel()
        return float(per_kg @ excess / (per_kg @ per_kg))

    def equilibrium_motor_angles(self, q, payload: float = 0.0) -> np.ndarray:
        """Motor angles that hold q at rest against gravity (eq 15) [rad]."""
        return self.motor_angles_from_spring_torque(q, self.static_torque(q, payload))

    def drive_limits(self, margin: float) -> DriveLimits:
        """The drive limits, ``margin`` times the robot's (the planner keeps a margin, the
        simulator's drive has none)."""
        return DriveLimits.of(self, margin)

    # ------------------------------------------------------------------ motor electrics (eq 3)
    def motor_current(self, tau_m) -> np.ndarray:
        """Armature current [A] for joint-side motor torque [Nm]: ``i = tau_m / (z k_t)``."""
        return np.asarray(tau_m, dtype=float) / (self.gear_ratio * self.torque_constant)

    def motor_speed(self, dtheta) -> np.ndarray:
        """Motor-side speed [rad/s] for joint-side motor rate [rad/s]: ``z dtheta``."""
        return np.asarray(dtheta, dtype=float) * self.gear_ratio

    def motor_voltage(self, tau_m, dtheta) -> np.ndarray:
        """Terminal voltage [V]: ``u = R_a i + k_v z dtheta`` (eq 3)."""
        return self.resistance * self.motor_current(tau_m) + self.speed_constant * self.motor_speed(dtheta)

    # ------------------------------------------------------------------ elastic-joint ODE
    def split_state(self, x):
        """``(q, dq, theta, dtheta)`` views of a state array, shape (..., 4n)."""
        x = np.asarray(x, dtype=float)
        n = self.n
        return x[..., :n], x[..., n : 2 * n], x[..., 2 * n : 3 * n], x[..., 3 * n :]

    def xdot(self, x, tau_m, tau_ext=None, payload: float = 0.0) -> np.ndarray:
        """Elastic-joint dynamics (eqs 9-11 with the cable reaction), numeric, via Pinocchio ABA.

        ``M ddq + C dq + D dq + g = (I + P)^T k_e(delta) + tau_ext``,
        ``I_m ddtheta + D_m dtheta + k_e(delta) = tau_m``.
        """
        q, dq, theta, dtheta = self.split_state(x)
        tau_e = self.spring_torque(self.deflection(q, theta))
        tau_ext = np.zeros(self.n) if tau_ext is None else np.asarray(tau_ext, dtype=float)
        model, data = self.pin_model(payload)
        ddq = pin.aba(model, data, q, dq, self.spring_torque_on_links(tau_e) + tau_ext - self.joint_friction * dq)
        ddtheta = (np.asarray(tau_m, dtype=float) - self.motor_damping * dtheta - tau_e) / self.motor_inertia
        return np.concatenate([dq, ddq, dtheta, ddtheta])

    def energy(self, x, payload: float = 0.0) -> float:
        """Total mechanical energy [J]: link kinetic + gravity + springs + rotor kinetic."""
        q, dq, theta, dtheta = self.split_state(x)
        model, data = self.pin_model(payload)
        kinetic = pin.computeKineticEnergy(model, data, q, dq)
        potential = pin.computePotentialEnergy(model, data, q)
        rotor = 0.5 * np.sum(self.motor_inertia * dtheta**2)
        return float(kinetic + potential + rotor + self.spring_energy(self.deflection(q, theta)))

    def rest_state(self, q, payload: float = 0.0) -> np.ndarray:
        """State at rest at q with the springs at their static equilibrium, shape (4n,)."""
        q = np.asarray(q, dtype=float)
        zero = np.zeros(self.n)
        return np.concatenate([q, zero, self.equilibrium_motor_angles(q, payload), zero])

    @cached_property
    def symbolic(self):
        """CasADi Functions of this model (:class:`~biorob_ocp.robot.symbolic.SymbolicModel`)."""
        return SymbolicModel.build(self)


def pitch_from_rotation(rot: np.ndarray, gravity: np.ndarray) -> float:
    """Angle [rad] of the frame's x-axis above the horizontal, measured about its z-axis."""
    up = -np.asarray(gravity) / np.linalg.norm(gravity)
    x_axis, z_axis = rot[:, 0], rot[:, 2]
    outward = np.cross(up, z_axis)
    return float(np.arctan2(x_axis @ up, x_axis @ outward / np.linalg.norm(outward)))
