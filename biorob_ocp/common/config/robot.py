"""The robot config schema: DH joints (or a URDF), link inertias, springs, gears, motors, drive,
couplings."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field, model_validator

from biorob_ocp.common.config.base import FieldProblem, NonNegative, Positive, Real, Strict, Whole

Gravity = Annotated[Real, Field(ge=-100, le=100, description="[m/s^2]: within 10 g")]
Length = Annotated[Real, Field(ge=-10, le=10, description="[m]: an arm within 10 m of its base")]


class DH(Strict):
    """Standard Denavit-Hartenberg parameters of one link [m, rad]."""

    a: Length
    alpha: Real  # [rad] link twist about the common normal
    d: Length
    theta_offset: Real = 0.0  # [rad] joint angle at which q = 0


class JointRange(Strict):
    lower: Real  # [rad] lowest joint angle
    upper: Real  # [rad] highest joint angle

    @model_validator(mode="after")
    def _ordered(self):
        if not self.lower < self.upper:
            raise ValueError(f"lower ({self.lower}) must be below upper ({self.upper}); swap them")
        return self


class Link(Strict):
    """Rigid link inertia, motor masses of the motors it carries included.

    ``com`` [m] and ``inertia`` [kg m^2, about the COM] are expressed in the joint frame of the
    joint that moves the link (z along the joint axis, x along the DH common normal).
    ``inertia`` is ``[Ixx, Iyy, Izz]`` or ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]``.
    """

    mass: Annotated[Real, Field(gt=0, le=1000)]  # [kg] link mass, its motors included
    com: tuple[Length, Length, Length]  # [m] centre of mass in the joint frame
    inertia: tuple[Real, Real, Real] | tuple[Real, Real, Real, Real, Real, Real] = Field(
        description="[kg m^2] inertia about the COM in the joint frame"
    )

    @model_validator(mode="after")
    def _physical(self):
        principal = np.linalg.eigvalsh(self.inertia_matrix())
        if principal.min() < 0:
            raise ValueError("inertia is not positive semi-definite; check the products of inertia")
        if 2 * principal.max() > principal.sum() * (1 + 1e-9):
            raise ValueError(
                f"no body has these principal moments {np.round(principal, 6).tolist()} (each must be "
                "at most the sum of the other two); check the inertia"
            )
        return self

    def inertia_matrix(self) -> np.ndarray:
        ixx, iyy, izz, ixy, ixz, iyz = (*self.inertia, 0.0, 0.0, 0.0)[:6]
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


class SpringConfig(Strict):
    """A joint spring: ``tau = k1*d + k3*d**3`` [Nm/rad, Nm/rad^3], or a measured table of
    strictly increasing ``deflection`` [rad] and ``torque`` [Nm] samples through (0, 0)."""

    k1: NonNegative | None = None  # [Nm/rad] linear stiffness
    k3: NonNegative | None = None  # [Nm/rad^3] cubic stiffness
    deflection: list[Real] | None = None  # [rad] measured deflections, strictly increasing, 0 among them
    torque: list[Real] | None = None  # [Nm] measured torques at those deflections

    @property
    def is_table(self) -> bool:
        return self.deflection is not None or self.torque is not None

    @model_validator(mode="after")
    def _one_physical_form(self):
        cubic = self.k1 is not None or self.k3 is not None
        if cubic == self.is_table:
            raise ValueError("give either k1 (and k3) or a deflection/torque table")
        if cubic:
            if not (self.k1 or self.k3):
                raise ValueError("the spring has no stiffness; give k1 > 0 (or k3 > 0)")
            return self
        if self.deflection is None or self.torque is None or len(self.deflection) != len(self.torque):
            raise ValueError("a spring table needs deflection and torque lists of the same length")
        if len(self.deflection) < 3:
            raise ValueError("a spring table needs at least 3 samples")
        for name, values in (("deflection", self.deflection), ("torque", self.torque)):
            if np.any(np.diff(values) <= 0):
                raise ValueError(f"{name} samples must be strictly increasing (a spring is monotone)")
        if 0.0 not in self.deflection or self.torque[self.deflection.index(0.0)] != 0.0:
            raise ValueError("the table must hold the sample deflection 0, torque 0 (an unloaded spring)")
        return self


class Gear(Strict):
    """Gearbox and cable transmission, joint side for inertia [kg m^2] and friction [Nms/rad]."""

    ratio: Annotated[Real, Field(gt=1)]  # [-] motor turns per joint turn (reduction, > 1)
    inertia: NonNegative = 0.0  # [kg m^2] gear inertia, joint side
    friction: NonNegative = 0.0  # [Nms/rad] gear viscous friction, joint side


class Motor(Strict):
    """DC motor, motor side (eq 3-4): R_a [Ohm], k_t [Nm/A], k_v [V s/rad], rotor [kg m^2, Nms/rad]."""

    resistance: Positive  # [Ohm] armature resistance R_a
    torque_constant: Positive  # [Nm/A] torque constant k_t
    speed_constant: Positive  # [V s/rad] back-EMF constant k_v
    rotor_inertia: Positive  # [kg m^2] rotor inertia, motor side
    rotor_friction: NonNegative = 0.0  # [Nms/rad] rotor viscous friction, motor side
    max_speed: Positive = Field(description="motor-side speed limit [rad/s]")


class Drive(Strict):
    """Limits of the motor drive: supply [V], current [A], joint-side torque [Nm]."""

    supply_voltage: Positive  # [V] the drive's supply voltage
    max_current: Positive  # [A] the drive's current limit
    max_torque: Positive  # [Nm] joint-side motor torque limit


class Joint(Strict):
    """One series-elastic joint. With ``urdf:`` the rigid data (``dh``, ``limits``, ``link``) come
    from the URDF joint of the same ``name``; ``friction`` [Nms/rad] defaults to its damping."""

    name: str  # the joint's name (the URDF joint's, with urdf:)
    dh: DH | None = None  # its DH parameters (DH robots)
    limits: JointRange | None = None  # [rad] its range (DH robots)
    link: Link | None = None  # the link it moves (DH robots)
    friction: NonNegative | None = None  # [Nms/rad] link-side viscous friction
    spring: SpringConfig  # the series-elastic spring
    max_deflection: Positive  # [rad] largest spring deflection allowed
    gear: Gear  # the gearbox and cable transmission
    motor: Motor | None = None  # its motor; default: the robot's motor
    collision: Positive | None = Field(
        None,
        description="[m] radius of the capsule around the link it moves; default: the capsule covering "
        "the URDF's collision elements of the link (and of the links fixed to it), else 0.04",
    )


class Coupling(Strict):
    """Cable of ``joint`` routed over a deflection pulley at ``over_joint`` (eq 1-2)."""

    joint: Annotated[Whole, Field(ge=1)]  # the coupled joint (1-based)
    over_joint: Annotated[Whole, Field(ge=1)]  # the joint whose deflection pulley the cable passes (1-based)
    deflection_pulley_radius: Positive  # [m] r_d of the deflection pulley
    joint_pulley_radius: Positive  # [m] r of the coupled joint's pulley


RIGID_FIELDS = ("dh", "limits", "link")


class RobotConfig(Strict):
    """A robot: DH joints listed here, or ``urdf`` (a path relative to this file) for the rigid
    chain with ``tip_link`` its payload point (default: the chain's last link)."""

    name: str  # the robot's name
    source: str = ""  # where the parameters come from (free text)
    urdf: str | None = None  # a URDF for the rigid chain, relative to this file
    tip_link: str | None = None  # the URDF link that carries the payload
    gravity: tuple[Gravity, Gravity, Gravity] = (0.0, 0.0, -9.81)  # [m/s^2] gravity in the base frame
    motor: Motor  # the motor of every joint that names none
    drive: Drive  # the drive's limits
    joints: list[Joint] = Field(min_length=1)  # the joints, base to tip
    couplings: list[Coupling] = []  # cable couplings (eqs 1-2)
    default_payload: NonNegative = 0.0  # [kg] payload the robot commands use by default

    @model_validator(mode="after")
    def _rigid_data_once(self):
        for k, joint in enumerate(self.joints):
            for name in RIGID_FIELDS:
                given = getattr(joint, name) is not None
                if self.urdf and given:
                    raise FieldProblem(f"joints[{k}].{name}", f"comes from the URDF {self.urdf}; remove it here")
                if not self.urdf and not given:
                    raise FieldProblem(f"joints[{k}].{name}", "missing; add it (or name a urdf: file)")
        if self.tip_link and not self.urdf:
            raise FieldProblem("tip_link", "names a URDF link but no urdf: is given; add urdf: or remove it")
        return self

    @model_validator(mode="after")
    def _couplings_exist(self):
        n = len(self.joints)
        for k, c in enumerate(self.couplings):
            if c.joint > n or c.over_joint > n or c.over_joint >= c.joint:
                raise FieldProblem(
                    f"couplings[{k}]",
                    f"joint {c.joint} over joint {c.over_joint} is not "
                    f"a pair of joints 1..{n} with over_joint < joint; name two joints of the arm, "
                    "the deflection pulley's first",
                )
        return self
