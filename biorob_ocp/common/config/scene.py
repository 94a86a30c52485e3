"""The cell around the arm: named obstacles (boxes, cylinders, spheres) placed in the base frame,
the carried object's shape, and the collision-free planning settings."""

from __future__ import annotations

from pydantic import Field, model_validator

from biorob_ocp.common.config.base import FieldProblem, Positive, Real, Strict, Whole
from biorob_ocp.common.config.robot import Length

SHAPES = ("box", "cylinder", "sphere")


class BoxShape(Strict):
    """A box centred on its frame."""

    size: tuple[Positive, Positive, Positive] = Field(description="[m] full edge lengths along x, y, z")


class CylinderShape(Strict):
    """A cylinder centred on its frame, its axis along z."""

    radius: Positive  # [m] radius
    length: Positive  # [m] full length along the axis


class SphereShape(Strict):
    """A sphere centred on its frame."""

    radius: Positive  # [m] radius


def _one_shape(model, allowed: tuple[str, ...]) -> str:
    given = [name for name in allowed if getattr(model, name, None) is not None]
    if len(given) != 1:
        raise FieldProblem(
            given[1] if len(given) > 1 else allowed[0],
            f"give exactly one shape ({', '.join(allowed)}), not {len(given) or 'none'}; e.g. box: {{size: [x, y, z]}}",
        )
    return given[0]


class Obstacle(Strict):
    """One obstacle: a name, exactly one shape, and where it stands."""

    name: str  # unique in the scene; checks and errors name it
    box: BoxShape | None = None  # a box
    cylinder: CylinderShape | None = None  # a cylinder, axis along the shape's z
    sphere: SphereShape | None = None  # a sphere
    position: tuple[Length, Length, Length]  # [m] the shape's centre, base frame
    rpy: tuple[Real, Real, Real] = (0.0, 0.0, 0.0)  # [rad] roll, pitch, yaw of the shape's frame

    @model_validator(mode="after")
    def _exactly_one_shape(self):
        _one_shape(self, SHAPES)
        return self

    @property
    def kind(self) -> str:
        """``box``, ``cylinder`` or ``sphere``."""
        return _one_shape(self, SHAPES)


class PayloadShape(Strict):
    """The carried object, centred on the tip frame (its axes), between grasp and release."""

    box: BoxShape | None = None  # a box
    cylinder: CylinderShape | None = None  # a cylinder, axis along the tip frame's z

    @model_validator(mode="after")
    def _exactly_one_shape(self):
        _one_shape(self, ("box", "cylinder"))
        return self


class PlanningSettings(Strict):
    """Collision-free joint paths for the free segments (OMPL)."""

    clearance_mm: Positive = 20.0  # [mm] every checked shape this far from every obstacle along the path
    path_timeout_s: Positive = 2.0  # [s] time the sampling planner gets per segment
    seed: Whole = Field(0, ge=0, lt=2**32 - 1)  # seed of the sampling planner (the same seed, the same path)


class SceneFile(Strict):
    """A scene file: the obstacles (a YAML list, or a mapping with ``scene:``)."""

    scene: list[Obstacle]  # the obstacles
