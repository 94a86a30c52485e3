"""The robot config schema: DH joints (or a URDF), link inertias, springs, gears, motors, drive,
couplings."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field, model_validator

from biorob_ocp.common.config.base import FieldProblem, NonNegative, Positive, Strict

Length = Annotated[float, Field(ge=-10, le=10, description="[m]: an arm within 10 m of its base")]


class DH(Strict):
    """Standard Denavit-Hartenberg parameters of one link [m, rad]."""

    a: Length
    alpha: float
    d: Length
    theta_offset: float = 0.0


class JointRange(Strict):
    lower: float
    upper: float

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

    mass: Annotated[float, Field(gt=0, le=1000)]
    com: tuple[Length, Length, Length]
    inertia: tuple[float, float, float] | tuple[float, float, float, float, float, float]

    @model_validator(mode="after")
    def _physical(self):
        principal = np.linalg.eigvalsh(self.inertia_matrix())
        if principal.min() < 0:
            raise ValueError("inertia is not positive semi-definite; check the products of inertia")
        if 2 * principal.max() > principal.sum() * (1 + 1e-9):
            raise ValueError(f"no body has these principal moments {np.round(principal, 6).tolist()} (each must be "
                             "at most the sum of the other two); check the inertia")
        return self

    def inertia_matrix(self) -> np.ndarray:
        ixx, iyy, izz, ixy, ixz, iyz = (*self.inertia, 0.0, 0.0, 0.0)[:6]
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


class SpringConfig(Strict):
    """A joint spring: ``tau = k1*d + k3*d**3`` [Nm/rad, Nm/rad^3], or a measured table of
    strictly increasing ``deflection`` [rad] and ``torque`` [Nm] samples through (0, 0)."""

    k1: NonNegative | None = None
    k3: NonNegative | None = None
    deflection: list[float] | None = None
    torque: list[float] | None = None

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

    ratio: Annotated[float, Field(gt=1)]
    inertia: NonNegative = 0.0
    friction: NonNegative = 0.0


class Motor(Strict):
    """DC motor, motor side (eq 3-4): R_a [Ohm], k_t [Nm/A], k_v [V s/rad], rotor [kg m^2, Nms/rad]."""

    resistance: Positive
    torque_constant: Positive
    speed_constant: Positive
    rotor_inertia: Positive
    rotor_friction: NonNegative = 0.0
    max_speed: Positive = Field(description="motor-side speed limit [rad/s]")


class Drive(Strict):
    """Limits of the motor drive: supply [V], current [A], joint-side torque [Nm]."""

    supply_voltage: Positive
    max_current: Positive
    max_torque: Positive


class Joint(Strict):
    """One series-elastic joint. With ``urdf:`` the rigid data (``dh``, ``limits``, ``link``) come
    from the URDF joint of the same ``name``; ``friction`` [Nms/rad] defaults to its damping."""

    name: str
    dh: DH | None = None
    limits: JointRange | None = None
    link: Link | None = None
    friction: NonNegative | None = None
    spring: SpringConfig
    max_deflection: Positive
    gear: Gear
    motor: Motor | None = None


class Coupling(Strict):
    """Cable of ``joint`` routed over a deflection pulley at ``over_joint`` (eq 1-2)."""

    joint: Annotated[int, Field(ge=1)]
    over_joint: Annotated[int, Field(ge=1)]
    deflection_pulley_radius: Positive
    joint_pulley_radius: Positive


RIGID_FIELDS = ("dh", "limits", "link")


class RobotConfig(Strict):
    """A robot: DH joints listed here, or ``urdf`` (a path relative to this file) for the rigid
    chain with ``tip_link`` its payload point (default: the chain's last link)."""

    name: str
    source: str = ""
    urdf: str | None = None
    tip_link: str | None = None
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    motor: Motor
    drive: Drive
    joints: list[Joint] = Field(min_length=1)
    couplings: list[Coupling] = []
    default_payload: NonNegative = 0.0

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
                raise FieldProblem(f"couplings[{k}]", f"joint {c.joint} over joint {c.over_joint} is not "
                                   f"a pair of joints 1..{n} with over_joint < joint; name two joints of the arm, "
                                   "the deflection pulley's first")
        return self


