"""A cell's obstacles as shapes in the base frame: from a task's ``scene:`` list, a YAML file of
the same list, or a URDF of the cell (its collision elements); the table is a half-space."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import yaml
from pydantic import ValidationError

from biorob_ocp.common.config import TaskConfig
from biorob_ocp.common.config.loading import config_error
from biorob_ocp.common.config.scene import Obstacle, SceneFile
from biorob_ocp.common.errors import ConfigError
from biorob_ocp.common.native import captured_stderr

TABLE = "table"


class ShapeKind(Enum):
    BOX = "box"
    CYLINDER = "cylinder"
    SPHERE = "sphere"
    HALFSPACE = "halfspace"  # everything below z = 0 of its frame


@dataclass(frozen=True, eq=False)
class Shape:
    """A named obstacle: its kind, its dimensions [m] (box: full edges; cylinder: radius, length;
    sphere: radius; half-space: none) and its pose in the base frame (rotation, centre)."""

    name: str
    kind: ShapeKind
    dims: tuple[float, ...]
    rotation: np.ndarray
    position: np.ndarray

    def geometry(self) -> coal.CollisionGeometry:
        """The shape as coal's geometry (centred on its frame)."""
        if self.kind is ShapeKind.BOX:
            return coal.Box(*self.dims)
        if self.kind is ShapeKind.CYLINDER:
            return coal.Cylinder(*self.dims)
        if self.kind is ShapeKind.SPHERE:
            return coal.Sphere(*self.dims)
        return coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)

    def transform(self) -> coal.Transform3s:
        return coal.Transform3s(self.rotation, self.position)


@dataclass(frozen=True, eq=False)
class Scene:
    """The obstacles of a task's cell; the table (if the task has one) first."""

    shapes: tuple[Shape, ...]

    def key(self) -> tuple:
        """The scene as plain values (equal for equal scenes, hashable)."""
        return tuple((s.name, s.kind.value, s.dims, s.rotation.tobytes(), s.position.tobytes()) for s in self.shapes)

    @property
    def obstacles(self) -> tuple[Shape, ...]:
        """The obstacles but the table."""
        return tuple(s for s in self.shapes if s.name != TABLE)

    def named(self, name: str) -> Shape:
        return next(s for s in self.shapes if s.name == name)


def _rotation(rpy) -> np.ndarray:
    return pin.rpy.rpyToMatrix(*map(float, rpy))


def shape_of(obstacle: Obstacle) -> Shape:
    kind = ShapeKind(obstacle.kind)
    spec = getattr(obstacle, obstacle.kind)
    dims = {
        ShapeKind.BOX: lambda: tuple(spec.size),
        ShapeKind.CYLINDER: lambda: (spec.radius, spec.length),
        ShapeKind.SPHERE: lambda: (spec.radius,),
    }[kind]()
    return Shape(obstacle.name, kind, dims, _rotation(obstacle.rpy), np.array(obstacle.position, dtype=float))


def table_shape(height: float) -> Shape:
    return Shape(TABLE, ShapeKind.HALFSPACE, (), np.eye(3), np.array([0.0, 0.0, height]))


def _yaml_obstacles(path: Path) -> list[Obstacle]:
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError:
        raise ConfigError(str(path), "<file>", "not valid YAML", "fix the syntax") from None
    try:
        return SceneFile.model_validate(data if isinstance(data, dict) else {"scene": data}).scene
    except ValidationError as exc:
        raise config_error(path, SceneFile, exc) from None


def _urdf_shapes(path: Path) -> list[Shape]:
    """The collision elements of a cell's URDF, placed by its (fixed) joints."""
    try:
        ET.parse(path)
        with captured_stderr():
            model = pin.buildModelFromUrdf(str(path))
            geometry = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.COLLISION)
    except (ET.ParseError, ValueError, RuntimeError) as exc:
        raise ConfigError(
            str(path), "<file>", f"not a URDF pinocchio reads ({str(exc).splitlines()[0]})", "check the file"
        ) from None
    data, geometry_data = model.createData(), geometry.createData()
    pin.updateGeometryPlacements(model, data, geometry, geometry_data, pin.neutral(model))
    shapes = []
    for obj, placement in zip(geometry.geometryObjects, geometry_data.oMg):
        g, link = obj.geometry, obj.name.rsplit("_", 1)[0]
        if isinstance(g, coal.Box):
            kind, dims = ShapeKind.BOX, tuple(2 * g.halfSide)
        elif isinstance(g, coal.Cylinder):
            kind, dims = ShapeKind.CYLINDER, (g.radius, 2 * g.halfLength)
        elif isinstance(g, coal.Sphere):
            kind, dims = ShapeKind.SPHERE, (g.radius,)
        else:
            raise ConfigError(
                str(path),
                f"link {link}",
                f"a collision {type(g).__name__} (only boxes, cylinders and spheres are obstacles)",
                "describe the obstacle by primitive shapes",
            )
        shapes.append(Shape(link, kind, dims, placement.rotation.copy(), placement.translation.copy()))
    return shapes


def scene_from_config(task_file: Path, cfg: TaskConfig) -> Scene:
    """The task's scene (``scene:`` relative to the task file), the table first where the task has
    one; a name given twice is bad input."""
    if isinstance(cfg.scene, str):
        path = (task_file.parent / cfg.scene).resolve()
        if not path.is_file():
            raise ConfigError(
                str(task_file), "scene", f"no such file {cfg.scene}", "name a YAML or URDF file beside the task"
            )
        shapes = _urdf_shapes(path) if path.suffix == ".urdf" else [shape_of(o) for o in _yaml_obstacles(path)]
    else:
        shapes = [shape_of(o) for o in cfg.scene]
    names = [s.name for s in shapes]
    for name in names:
        if names.count(name) > 1 or name == TABLE:
            raise ConfigError(
                str(task_file),
                "scene",
                f"the name '{name}' is {'the table' if name == TABLE else 'given twice'}",
                "give each obstacle a name of its own",
            )
    table = [] if cfg.table is None else [table_shape(cfg.table)]
    return Scene(tuple(table + shapes))
