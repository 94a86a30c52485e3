"""Config files: pydantic schemas, validated at the boundary, one clear error per bad field.

``load_config(path, Schema)`` reads YAML and returns a validated schema instance or raises
:class:`~biorob_ocp.errors.ConfigError` naming the file, the field and the fix.
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Annotated, Literal, TypeVar

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import ConfigError

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


class FieldProblem(ValueError):
    """Raised by a validator to blame a specific field path, e.g. ``couplings[0].over_joint``."""

    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field = field


class Strict(BaseModel):
    """Base schema: unknown keys are errors, instances are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


# ----------------------------------------------------------------------------- robot schema
class DH(Strict):
    """Standard Denavit-Hartenberg parameters of one link [m, rad]."""

    a: float
    alpha: float
    d: float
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

    mass: Positive
    com: tuple[float, float, float]
    inertia: tuple[float, float, float] | tuple[float, float, float, float, float, float]

    @model_validator(mode="after")
    def _physical(self):
        if np.linalg.eigvalsh(self.inertia_matrix()).min() < 0:
            raise ValueError("inertia is not positive semi-definite; check the products of inertia")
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
    name: str
    dh: DH
    limits: JointRange
    link: Link
    friction: NonNegative = 0.0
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


class RobotConfig(Strict):
    name: str
    source: str = ""
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    motor: Motor
    drive: Drive
    joints: list[Joint] = Field(min_length=1)
    couplings: list[Coupling] = []
    default_payload: NonNegative = 0.0

    @model_validator(mode="after")
    def _couplings_exist(self):
        n = len(self.joints)
        for k, c in enumerate(self.couplings):
            if c.joint > n or c.over_joint > n or c.over_joint >= c.joint:
                raise FieldProblem(f"couplings[{k}]", f"joint {c.joint} over joint {c.over_joint} is not "
                                   f"a pair of joints 1..{n} with over_joint < joint")
        return self


# ----------------------------------------------------------------------------- loading
S = TypeVar("S", bound=BaseModel)

_FIXES = {
    "missing": "add it",
    "greater_than": "use a positive value",
    "greater_than_equal": "use a value that is not negative",
    "float_parsing": "use a number",
    "float_type": "use a number",
    "int_parsing": "use a whole number",
    "too_short": "give more entries",
}


def _field_path(loc: tuple) -> str:
    path = ""
    for part in loc:
        if isinstance(part, int):
            path += f"[{part}]"
        elif "[" in str(part):  # pydantic's name of a validator or union member
            continue
        else:
            path += f".{part}" if path else str(part)
    return path


def _known_fields(schema: type[BaseModel], loc: tuple) -> list[str]:
    """The field names valid at ``loc`` (its parent), for spelling suggestions."""
    model = schema
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        if field is None:
            return []
        ann = field.annotation
        candidates = [a for a in getattr(ann, "__args__", (ann,)) if isinstance(a, type)]
        nested = [a for a in candidates if issubclass(a, BaseModel)]
        if not nested:
            return []
        model = nested[0]
    return list(model.model_fields)


def _config_error(path: Path, schema: type[BaseModel], err: ValidationError) -> ConfigError:
    errors = err.errors()
    # Union members report the same problem twice; prefer errors about extra or missing keys.
    first = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    loc = tuple(first["loc"])
    field = _field_path(loc) or "<top level>"
    if first["type"] == "extra_forbidden":
        known = _known_fields(schema, loc)
        close = difflib.get_close_matches(str(loc[-1]), known, n=1)
        fix = f"did you mean '{close[0]}'?" if close else f"known fields: {', '.join(known)}"
        return ConfigError(str(path), field, "unknown field", fix)
    cause = first.get("ctx", {}).get("error")
    if isinstance(cause, FieldProblem):
        field = f"{field}.{cause.field}" if loc else cause.field
    message = first["msg"].removeprefix("Value error, ")
    return ConfigError(str(path), field, message, _FIXES.get(first["type"], ""))


def load_config(path: str | Path, schema: type[S]) -> S:
    """Read the YAML file at ``path`` and validate it against ``schema``.

    Raises
    ------
    ConfigError
        The file is missing, is not YAML, or a field is missing, misspelt or unphysical.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(str(path), "<file>", "no such file", "check the path") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else "<file>"
        raise ConfigError(str(path), where, "not valid YAML", "fix the syntax") from None
    if not isinstance(data, dict):
        raise ConfigError(str(path), "<top level>", "expected a mapping of fields", "see configs/")
    try:
        return schema.model_validate(data)
    except ValidationError as err:
        raise _config_error(path, schema, err) from None


# ----------------------------------------------------------------------------- task schema
class Pose(Strict):
    """Gripper tip position [m] (base frame) and pitch [rad] (x-axis above the horizontal)."""

    position: tuple[float, float, float]
    pitch: float = Field(default=-1.5707963267948966, description="-pi/2: pointing straight down")


class Dwell(Strict):
    """Rest at pick and place [s]; the payload weight is taken up or released during it."""

    pick: Positive = 0.6
    place: Positive = 0.6


class SpeedRule(Strict):
    """Default time stamps: each segment takes the longest of its distance / speed, and min_time."""

    line_speed: Positive = Field(0.12, description="average tip speed on straight segments [m/s]")
    joint_speed: Positive = Field(0.9, description="average speed of the fastest joint on joint moves [rad/s]")
    min_time: Positive = Field(0.4, description="shortest segment [s]")


class FilteredCubicSettings(Strict):
    """Paper §6: piecewise cubic through the joint waypoints, then two first-order low-pass filters."""

    time_constants: tuple[Positive, Positive] = (0.05, 0.05)


class JointLimitSettings(Strict):
    """Limits for ruckig and toppra, per joint; a missing entry is derived from the motors:
    velocity from the motor speed limit, acceleration from the torque left after gravity,
    jerk as ``jerk_per_acceleration`` times the acceleration."""

    velocity: list[NonNegative] | None = None          # [rad/s]
    acceleration: list[NonNegative] | None = None      # [rad/s^2]
    jerk: list[NonNegative] | None = None              # [rad/s^3]
    speed_margin: Annotated[float, Field(gt=0, le=1)] = 0.7
    torque_margin: Annotated[float, Field(gt=0, le=1)] = 0.8
    max_acceleration: Positive = 10.0                    # [rad/s^2] cap on the derived acceleration
    jerk_per_acceleration: Positive = 10.0               # [1/s]


class RetimingSettings(Strict):
    """Smoothing of the ruckig/toppra result so that eq 14 (fourth derivative) exists: two
    first-order filters, which keep velocity, acceleration and jerk within their bounds."""

    time_constants: tuple[Positive, Positive] = (0.02, 0.02)
    grid_points: Annotated[int, Field(ge=10)] = 120      # toppra grid per segment


class OptimalSettings(Strict):
    """The pick-and-place optimal control problem (problems/pick_place.py)."""

    objective: Literal["min-time", "min-effort", "mix"] = "min-time"
    intervals_per_phase: Annotated[int, Field(ge=4, le=400)] = 30
    substeps: Annotated[int, Field(ge=1, le=8)] = 1
    torque_rate_weight: NonNegative = Field(1e-3, description="on sum |u_k+1 - u_k|^2 [1/Nm^2]")
    effort_weight: NonNegative = Field(1e-2, description="mix: on int |tau_m - tau_static|^2 dt")
    effort_duration_factor: Positive = Field(1.0, description="min-effort: phase durations = this x initial guess")
    corridor_tolerance: Positive = Field(0.002, description="straight approach: tip within [m] of the line")
    pitch_tolerance: Positive = Field(0.05, description="gripper pitch within [rad] of the target on approach")
    table_clearance: NonNegative = Field(0.02, description="tip height above the table off the approach [m]")
    drive_margin: Annotated[float, Field(gt=0, le=1)] = Field(
        0.9, description="plan within this share of the torque, current, voltage and speed limits: room for "
                         "the feedback, and for the motor speed between the shooting nodes")
    reintegration_tolerance: Positive = Field(
        0.01, description="largest joint-angle gap [rad] of a shooting node to its fine re-integration")
    solver: Literal["ipopt", "fatrop", "sqp"] = Field(
        "ipopt", description="ipopt: compiled derivatives (fast); fatrop: stage-wise, min-time objective only; "
                 "sqp: SQP with OSQP as its QP solver, min-effort objective only")
    max_iterations: Annotated[int, Field(ge=1)] = 1000
    tolerance: Positive = 1e-6
    initial_guess: Literal["ruckig", "toppra"] = "ruckig"


class PathSettings(Strict):
    line_spacing: Positive = Field(0.005, description="sample spacing on straight segments [m]")
    joint_spacing: Positive = Field(0.03, description="sample spacing on joint moves [rad]")


class TorquePulse(Strict):
    """An external torque [Nm] on one joint (1-based) from ``start`` to ``end`` [s after the start]."""

    joint: Annotated[int, Field(ge=1)]
    torque: float
    start: NonNegative
    end: NonNegative

    @model_validator(mode="after")
    def _ordered(self):
        if not self.start < self.end:
            raise ValueError(f"start ({self.start}) must be before end ({self.end})")
        return self


class ScenarioConfig(Strict):
    """A simulation scenario: disturbances on the plant and model errors the controller ignores."""

    pulses: list[TorquePulse] = []
    link_mass_factor: dict[int, Positive] = Field(default_factory=dict, description="joint -> factor")
    friction_factor: Positive = 1.0
    payload_factor: NonNegative = 1.0


class LqrWeights(Strict):
    """LQR weights per joint on the errors of (integral of q, q, dq, theta, dtheta) and on the
    torque; ``integral: 0`` drops the integral action (the paper's controller)."""

    integral: NonNegative = 0.0
    q: Positive = 30000.0
    dq: Positive = 300.0
    theta: Positive = 100.0
    dtheta: Positive = 1.0
    torque: Positive = 1.0


class SimulationSettings(Strict):
    scenario: str = "nominal"
    rate_hz: Positive = 1000.0
    substeps: Annotated[int, Field(ge=1, le=50)] = 2
    setpoint: Literal["steady-state", "full"] = "full"
    feedforward: bool = True
    controller: Literal["full-state", "motor-only"] = "full-state"
    lqr: LqrWeights = LqrWeights()
    gain_update: Positive = Field(0.05, description="gain schedule step [s]")
    encoder_resolution: NonNegative = Field(0.0, description="[rad]; 0: ideal encoders")
    noise_std: NonNegative = Field(0.0, description="position noise [rad]")
    seed: int = 0
    hold_time: Positive = Field(1.5, description="simulated rest after the plan ends [s]")
    settle_tolerance_mm: Positive = 1.0


class VerificationSettings(Strict):
    """What ``biorob-ocp check`` accepts beyond the robot's own limits."""

    waypoint_tolerance_mm: Positive = Field(2.0, description="tip at pick/place, late in the dwell")
    residual_oscillation_mm: Positive = Field(1.0, description="tip peak-to-peak at rest after arriving")


class TaskConfig(Strict):
    robot: str = Field(description="robot config, relative to the task file")
    payload_kg: NonNegative = 0.5
    table_height: float = Field(0.0, description="z of the table surface [m]")
    home: list[float]
    pick: Pose
    place: Pose
    approach_height: Positive = 0.10
    dwell: Dwell = Dwell()
    speed_rule: SpeedRule = SpeedRule()
    path: PathSettings = PathSettings()
    sample_time: Positive = Field(0.001, description="trajectory sample time [s]")
    filtered_cubic: FilteredCubicSettings = FilteredCubicSettings()
    limits: JointLimitSettings = JointLimitSettings()
    retiming: RetimingSettings = RetimingSettings()
    optimal: OptimalSettings = OptimalSettings()
    simulation: SimulationSettings = SimulationSettings()
    verification: VerificationSettings = VerificationSettings()
    scenarios: dict[str, ScenarioConfig] = Field(default_factory=dict, description="extra named scenarios")
