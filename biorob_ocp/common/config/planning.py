"""Settings of the planning methods: speed rule, path sampling, limits, smoothing, the OCP."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, field_validator

from biorob_ocp.common.config.base import NonNegative, Positive, Real, Strict, Whole
from biorob_ocp.common.names import Method, ModelSelection, ObjectiveKind, RobustFormulation, SolverName


class SpeedRule(Strict):
    """Default time stamps: each segment takes the longest of its distance / speed, and min_time."""

    line_speed: Positive = Field(0.12, description="average tip speed on straight segments [m/s]")
    joint_speed: Positive = Field(0.9, description="average speed of the fastest joint on joint moves [rad/s]")
    min_time: Positive = Field(0.4, description="shortest segment [s]")


class FilteredCubicSettings(Strict):
    """Paper §6: piecewise cubic through the joint waypoints, then two first-order low-pass filters."""

    time_constants: tuple[Positive, Positive] = (0.05, 0.05)  # [s] the two low-pass filters' time constants


class JointLimitSettings(Strict):
    """Limits for ruckig and toppra, per joint; a missing entry is derived from the motors:
    velocity from the motor speed limit, acceleration from the torque left after gravity,
    jerk as ``jerk_per_acceleration`` times the acceleration."""

    velocity: list[NonNegative] | None = None  # [rad/s]
    acceleration: list[NonNegative] | None = None  # [rad/s^2]
    jerk: list[NonNegative] | None = None  # [rad/s^3]
    speed_margin: Annotated[Real, Field(gt=0, le=1)] = Field(
        0.7, description="[-] share of the motor speed limit a derived velocity limit uses"
    )
    torque_margin: Annotated[Real, Field(gt=0, le=1)] = Field(
        0.8, description="[-] share of the torque left after gravity a derived acceleration uses"
    )
    max_acceleration: Positive = 10.0  # [rad/s^2] cap on the derived acceleration
    jerk_per_acceleration: Positive = 10.0  # [1/s]


class RetimingSettings(Strict):
    """Smoothing of the ruckig/toppra result so that eq 14 (fourth derivative) exists: two
    first-order filters, which keep velocity, acceleration and jerk within their bounds."""

    time_constants: tuple[Positive, Positive] = (0.02, 0.02)  # [s] the two low-pass filters' time constants
    grid_points: Annotated[Whole, Field(ge=10)] = 120  # toppra grid per segment
    speed_scale: Annotated[Real, Field(gt=0, le=10)] = Field(
        1.0,
        description="ruckig and toppra: joint velocity, acceleration and jerk limits times this, its square "
        "and its cube (a time scale of the motion; the motor torque limit stays)",
    )


class RobustSettings(Strict):
    """``--method robust``: one plan that passes ``pass_rate`` of the uncertainty set's plants."""

    formulation: RobustFormulation = Field(
        RobustFormulation.BACK_OFF,
        description="back-off: the nominal OCP with its motor rate, torque and joint range kept inside by "
        "drive_back_off standard deviations of the plants' first-order spread, the fewest that pass pass_rate "
        "of the training plants (seconds); multi-model: one NLP over models plants under the controller "
        "(minutes; it also holds their settling)",
    )
    pass_rate: Annotated[Real, Field(gt=0, le=1)] = Field(
        0.95,
        description="the share of the training plants (samples, seed) on which every limit must hold: "
        "back-off returns the fastest plan found that reaches it, a multi-model plan below it is refused",
    )
    samples: Annotated[Whole, Field(ge=8, le=4096)] = Field(
        128, description="training plants drawn from the uncertainty set (with seed) to measure the pass rate"
    )
    models: Annotated[Whole, Field(ge=1, le=9)] = Field(
        3,
        description="multi-model: plants in the OCP, the nominal one included "
        "(3: it and the set's two corners; on the default task with "
        "the damping, 5 did not converge)",
    )
    selection: ModelSelection = Field(
        ModelSelection.SENSITIVE,
        description="multi-model: the plants beyond the set's two "
        "corners: sensitive (pairs along the directions in which plants of the set move "
        "the nominal plan's tip most at its final rest) or random (draws of seed)",
    )
    seed: Whole = Field(
        1,
        description="seed of the training plants (and of the multi-model's drawn plants); judge the plan on "
        "plants of another seed (robustness --seed)",
    )
    drive_back_off: NonNegative = Field(
        3.0,
        description="keep the nominal plan's motor rate and torque this many standard deviations of their "
        "spread over the uncertainty set (the closed loop linearized along a plan) inside "
        "the drive margin, and its joint angles inside their range: back-off: the first number tried by "
        "the search for pass_rate; multi-model: the number (0: off)",
    )
    settle_share: Annotated[Real, Field(gt=0, le=1)] = Field(
        1.0,
        description="multi-model: each model plant's tip stays within this share of the check's tolerance "
        "(per axis: half the residual oscillation's peak-to-peak, or the waypoint tolerance over sqrt 3 if tighter) "
        "over the window the check judges after each arrival, the closed loop linearised at the rest",
    )
    rest_tolerance: Positive = Field(
        1e-2,
        description="multi-model: each model plant is back this close to its rest [rad], and "
        "ten times this [rad/s] in its rates, when the move after a "
        "dwell starts",
    )
    scheduler: str | None = Field(
        None,
        description="where the training plants are simulated (back-off) or the moves of a gain round are "
        "solved side by side (multi-model): a Dask scheduler address, 'serial' (one after the other, here), "
        "or unset: a local Dask cluster, one worker per core",
    )


class OptimalSettings(Strict):
    """The optimal control problem of a task (``problems/``, built on ``biorob_ocp.ocp``)."""

    objective: ObjectiveKind = ObjectiveKind.MIN_TIME  # min-time, min-effort or mix
    intervals_per_phase: Annotated[Whole, Field(ge=4, le=400)] = 30  # shooting intervals per phase (segment)
    substeps: Annotated[Whole, Field(ge=1, le=8)] = 1  # RK4 steps per shooting interval
    torque_rate_weight: NonNegative = Field(1e-3, description="on sum |u_k+1 - u_k|^2 [1/Nm^2]")
    effort_weight: NonNegative = Field(1e-2, description="mix: on int |tau_m - tau_static|^2 dt")
    effort_duration_factor: Positive = Field(1.0, description="min-effort: phase durations = this x initial guess")
    corridor_tolerance: Positive = Field(0.002, description="straight approach: tip within [m] of the line")
    pitch_tolerance: Positive = Field(0.05, description="gripper pitch within [rad] of the target on approach")
    table_clearance: NonNegative = Field(0.02, description="tip height above the table off the approach [m]")
    drive_margin: Annotated[Real, Field(gt=0, le=1)] = Field(
        0.9,
        description="plan within this share of the torque, current, voltage, speed and spring-deflection "
        "limits (and of the contact energy, optimal.safety): room for the feedback, and for the motor "
        "speed between the shooting nodes",
    )
    reintegration_tolerance: Positive = Field(
        0.01, description="largest joint-angle gap [rad] of a shooting node to its fine re-integration"
    )
    solver: SolverName = Field(
        SolverName.IPOPT,
        description="ipopt: compiled derivatives (fast); fatrop: stage-wise; "
        "sqp: SQP with OSQP as its QP solver, min-effort objective only",
    )
    max_iterations: Annotated[Whole, Field(ge=1)] = 1000  # the solver's iteration limit
    tolerance: Positive = 1e-6  # the solver's convergence tolerance
    robust: RobustSettings = RobustSettings()  # the multi-model OCP (--method robust)
    clearance_mm: Real = Field(10.0, ge=0, description="[mm] every link's distance to every obstacle at every node")
    joint_margin_rad: list[NonNegative] | NonNegative = Field(
        0.0,
        description="[rad] the plan keeps this far inside each joint's range (one number or one per joint); "
        "the closed-loop check's re-plan backs off a joint that overshoots",
    )
    safety: bool = Field(
        False, description="keep the task's safety regions' contact limits at every node (the fastest safe plan)"
    )
    initial_guess: Method = Field(Method.RUCKIG, description="ruckig or toppra")

    @field_validator("initial_guess")
    @classmethod
    def _a_time_parameterization(cls, method: Method) -> Method:
        if method not in (Method.RUCKIG, Method.TOPPRA):
            raise ValueError(f"'{method.value}' cannot seed the OCP; use ruckig or toppra")
        return method


class PathSettings(Strict):
    line_spacing: Annotated[Real, Field(ge=1e-4, le=0.1)] = Field(
        0.005, description="sample spacing on straight segments [m]"
    )
    joint_spacing: Annotated[Real, Field(ge=1e-4, le=0.5)] = Field(
        0.03, description="sample spacing on joint moves [rad]"
    )
