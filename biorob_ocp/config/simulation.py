"""Settings of the closed-loop simulation, its scenarios and the verification."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from .base import NonNegative, Positive, Strict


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
