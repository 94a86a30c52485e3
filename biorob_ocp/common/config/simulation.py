"""Settings of the closed-loop simulation, its scenarios and the verification."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from biorob_ocp.common.config.base import FieldProblem, NonNegative, Positive, Real, Strict, Whole
from biorob_ocp.common.config.safety import Collision


class TorquePulse(Strict):
    """An external torque [Nm] on one joint (1-based) from ``start`` to ``end`` [s after the start]."""

    joint: Annotated[Whole, Field(ge=1)]  # the joint it acts on (1-based)
    torque: Real  # [Nm] external torque on the link
    start: NonNegative  # [s] when it starts
    end: NonNegative  # [s] when it ends

    @model_validator(mode="after")
    def _ordered(self):
        if not self.start < self.end:
            raise ValueError(f"start ({self.start}) must be before end ({self.end})")
        return self


class ScenarioConfig(Strict):
    """A simulation scenario: disturbances on the plant, model errors the controller ignores
    (the plant takes them; the plan and the controller keep the nominal model)."""

    pulses: list[TorquePulse] = []  # external torque pulses (paper Fig. 11b)
    link_mass_factor: dict[int, Positive] = Field(
        default_factory=dict, description="joint -> factor on the link's mass and inertia"
    )
    friction_factor: Positive = Field(1.0, description="on every joint and motor friction")
    payload_factor: NonNegative = 1.0  # [-] factor on the carried payload
    stiffness_factor: dict[int, Positive] = Field(default_factory=dict, description="joint -> factor on its spring")
    motor_constant_factor: Positive = Field(1.0, description="on the torque and speed constants of every motor")
    encoder_noise_rad: NonNegative = Field(0.0, description="std of the encoder noise [rad], added to the settings'")
    seed: Whole | None = Field(None, description="noise seed; default: simulation.seed")
    collision: Collision | None = None  # a body region in the way of a point of the arm


Range = tuple[NonNegative, NonNegative] | NonNegative


class UncertaintySet(Strict):
    """Where the real plant may lie: a uniform range of each factor, or a single number that fixes
    it. Link masses and stiffnesses are drawn independently per joint."""

    payload_factor: Range = (0.8, 1.2)  # [-] uniform range of a factor on the payload
    link_mass_factor: Range = (0.9, 1.1)  # [-] range of a factor on each link mass (and inertia), per link
    friction_factor: Range = (0.5, 2.0)  # [-] range of a factor on joint and motor friction
    stiffness_factor: Range = (0.9, 1.1)  # [-] range of a factor on each spring, per joint
    motor_constant_factor: Range = (0.95, 1.05)  # [-] range of a factor on the motors' torque and speed constants
    encoder_noise_rad: NonNegative = 0.0  # [rad] std of the encoder noise

    @model_validator(mode="after")
    def _ordered_and_positive(self):
        for name in (
            "payload_factor",
            "link_mass_factor",
            "friction_factor",
            "stiffness_factor",
            "motor_constant_factor",
        ):
            lo, hi = self.range(name)
            if lo > hi:
                raise FieldProblem(name, f"the range [{lo:g}, {hi:g}] has lo > hi; write it as [{hi:g}, {lo:g}]")
            if lo <= 0 and name != "payload_factor":
                raise FieldProblem(name, f"a factor of {lo:g} has no physical meaning; use factors above 0")
        return self

    def range(self, name: str) -> tuple[Real, Real]:
        value = getattr(self, name)
        return (float(value), float(value)) if isinstance(value, (int, float)) else (float(value[0]), float(value[1]))


class LqrWeights(Strict):
    """LQR weights per joint on the errors of (integral of q, q, dq, theta, dtheta) and on the
    torque; ``integral: 0`` drops the integral action (the paper's controller)."""

    integral: NonNegative = 3e5  # weight on the integral of the link-angle error
    q: Positive = 30000.0  # weight on the link-angle error
    dq: Positive = 300.0  # weight on the link-velocity error
    theta: Positive = 100.0  # weight on the motor-angle error
    dtheta: Positive = 1.0  # weight on the motor-velocity error
    torque: Positive = 1.0  # weight on the feedback torque


class Damping(Strict):
    """Extra link damping on top of the LQR: the gains of the LQR with the link-velocity weight
    ``dq`` (the ``lqr`` weights otherwise), whose torque beyond the ``lqr`` gains' is saturated
    smoothly at ``bound`` [Nm] per joint (``bound tanh(extra / bound)``). Small errors meet the
    well-damped gains; a large one (a push, a saturated drive) meets the ``lqr`` gains' loop, which
    the damped gains alone would lose (a 5 Nm push on the shoulder left them saturated to the end of
    the run; measured). ``bound: 0``: off (the paper's controller)."""

    dq: Positive = Field(10000.0, description="the link-velocity error's LQR weight of the damped gains")
    bound: NonNegative = Field(5.0, description="[Nm] the most their extra torque adds per joint; 0: off")


class SimulationSettings(Strict):
    scenario: str = "nominal"  # the default scenario of simulate, check and compare
    rate_hz: Positive = 1000.0  # [Hz] control rate
    substeps: Annotated[
        Whole,
        Field(
            ge=1,
            le=50,
            description="RK4 steps per control period; at the default 1 kHz "
            "one resolves the BioRob's fastest spring mode (43 rad/s): the tip within 1.5e-11 m of 16 "
            "steps (2.3e-9 m under torque pulses; measured)",
        ),
    ] = 1
    setpoint: Literal["steady-state", "full"] = "full"  # motor set-point by eq 13 (full) or eq 15 (steady-state)
    feedforward: bool = True  # add the planned motor torque (eq 14)
    controller: Literal["full-state", "motor-only"] = "full-state"  # full-state feedback (LQR) or motor-only PD
    lqr: LqrWeights = LqrWeights()  # the LQR weights of the full-state gains
    damping: Damping = Damping()  # bounded extra damping of the links
    observer_hz: NonNegative = Field(
        40.0,
        description="bandwidth of the link-side disturbance observer [Hz], whose "
        "estimate the springs are asked to cancel; 0: off (with "
        "lqr.integral 0: the paper's controller)",
    )
    gain_update: Positive = Field(0.05, description="gain schedule step [s]")
    encoder_resolution: NonNegative = Field(0.0, description="[rad]; 0: ideal encoders")
    noise_std: NonNegative = Field(0.0, description="position noise [rad]")
    seed: Whole = 0  # seed of the encoder noise
    hold_time: Positive = Field(1.5, description="simulated rest after the plan ends [s]")
    settle_tolerance_mm: Positive = 1.0  # [mm] the tip has settled within this


class VerificationSettings(Strict):
    """What ``biorob-ocp check`` and ``robustness`` accept beyond the robot's own limits."""

    waypoint_tolerance_mm: Positive = Field(2.0, description="tip at pick/place, before the grasp/release")
    residual_oscillation_mm: Positive = Field(1.0, description="tip peak-to-peak at rest after arriving")
    grasp_window_s: Positive = Field(
        0.1,
        description="pick and place are judged over this window before the "
        "payload take-up (grasp) or release begins [s]",
    )
    required_pass_rate: Annotated[Real, Field(gt=0, le=1)] = Field(
        0.95, description="robustness: the share of sampled plants on which every limit must hold"
    )
