"""Safety of contact with people: the body regions a task may meet and the points checked
(ISO/TS 15066), and what the controller does when it detects a collision."""

from __future__ import annotations

from enum import Enum

from pydantic import Field, model_validator

from biorob_ocp.common.config.base import FieldProblem, NonNegative, Positive, Real, Strict
from biorob_ocp.safety.regions import REGIONS, ContactKind


class Reaction(Enum):
    """What the controller does once it detects a collision: ``stop`` holds the reference where it
    is (a category 2 stop), ``float`` leaves gravity compensation alone, ``retract`` moves back
    along the path by ``safety.retract_mm``; ``none`` goes on (to measure what a reaction saves)."""

    STOP = "stop"
    FLOAT = "float"
    RETRACT = "retract"
    NONE = "none"


def _known_region(name: str, field: str) -> None:
    if name not in REGIONS:
        raise FieldProblem(field, f"unknown body region '{name}'; use one of: {', '.join(REGIONS)}")


class SafetySettings(Strict):
    """The body regions a person may bring into the arm's way and the points checked against them:
    ``check`` adds ``contact speed (REGION, POINT)`` and ``contact energy (REGION, POINT)`` rows."""

    regions: list[str] = Field(default_factory=list, description="body regions (ISO/TS 15066 Table A.2), e.g. hand")
    contact: ContactKind = Field(
        ContactKind.TRANSIENT, description="transient (twice the quasi-static limits) or quasi-static"
    )
    points: list[str] = Field(default_factory=lambda: ["tip"], description="points checked: tip or a joint's name")
    detection_nm: list[NonNegative] | None = Field(
        None,
        description="[Nm] collision thresholds on the momentum residual per joint; default: 1.5 times a "
        "no-contact run's peak residual, at least 0.5 Nm",
    )
    reaction: Reaction = Field(Reaction.STOP, description="stop, float, retract or none, once a collision is detected")
    retract_mm: Positive = Field(50.0, description="[mm] how far back along the path retract moves the tip")

    @model_validator(mode="after")
    def _permissible(self):
        for i, name in enumerate(self.regions):
            _known_region(name, f"regions[{i}]")
            if self.contact is ContactKind.TRANSIENT and not REGIONS[name].transient:
                raise FieldProblem(
                    f"regions[{i}]",
                    f"a transient contact with the {REGIONS[name].description} is not permissible (ISO/TS "
                    "15066); keep the region out of the arm's way, or set contact: quasi-static",
                )
        return self


class Collision(Strict):
    """A body region put in the way of a point of the arm: at the point's position at ``at_s`` (or
    at ``at``), facing its motion; the region's spring and effective mass push back on the arm."""

    region: str = Field(description="the body region (ISO/TS 15066 Table A.2)")
    point: str = Field("tip", description="the point of the arm that meets it: tip or a joint's name")
    at_s: NonNegative | None = Field(None, description="[s] when the point reaches the region")
    at: tuple[Real, Real, Real] | None = Field(None, description="[m] where the region is (base frame)")
    clamped: bool = Field(False, description="the region is backed by a rigid surface (quasi-static contact)")

    @model_validator(mode="after")
    def _placed_once(self):
        _known_region(self.region, "region")
        if (self.at_s is None) == (self.at is None):
            raise FieldProblem("at_s", "give exactly one of at_s (a time) and at (a position)")
        return self
