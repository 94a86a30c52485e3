"""Exact distances between the arm's shapes and the cell's, by coal: the worst of each checked
pair over a run (``check``), and the nearest pair at one configuration (waypoints, paths).

Over a run, each pair's worst distance is found by bounds first. Coal runs on a coarse grid of
steps; between two steps a distance changes by at most how far the shapes moved (each point of a
link's capsule moves at most as far as the farther of its axis's ends), so each step's distance is
bounded from below by its grid step's minus that motion, for all steps at once. Coal then runs at
the steps in the order of that bound until the bound exceeds the worst distance found. The result
is coal's minimum over all steps (to ``RESOLUTION``); most steps never reach coal.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from biorob_ocp.world.arm import PAYLOAD, ArmShapes, Poses
from biorob_ocp.world.scene import Scene, Shape, ShapeKind


@dataclass(frozen=True)
class Clearance:
    """The worst distance [m] (negative: penetration) between shape ``a`` of the arm and ``b``
    (an obstacle, or another link) and the step where it happens."""

    a: str
    b: str
    distance: float
    index: int

    @property
    def name(self) -> str:
        return f"clearance ({self.a} vs {self.b})"


GRID = 25  # every this many steps, coal first
RESOLUTION = 1e-6  # [m] the worst distance found is within this of the least over all steps


def _worst(
    count: int,
    exact: Callable[[int], float],
    moved: Callable[[np.ndarray, np.ndarray], np.ndarray],
    steps: np.ndarray | None = None,
) -> tuple[float, int]:
    """The least of ``exact(k)`` over the steps (all ``count``, or ``steps``): on a grid first,
    then where ``exact(grid step) - moved(step, grid step)``, a lower bound, is below the least."""
    steps = np.arange(count) if steps is None else steps
    if steps.size == 0:
        return np.inf, -1
    grid = np.unique(np.append(steps[::GRID], steps[-1]))
    at_grid = np.array([exact(int(g)) for g in grid])
    nearest_grid = grid[np.clip(np.searchsorted(grid, steps), 0, grid.size - 1)]
    lower = at_grid[np.searchsorted(grid, nearest_grid)] - moved(steps, nearest_grid)
    best_index = int(np.argmin(at_grid))
    best, at = float(at_grid[best_index]), int(grid[best_index])
    order = np.argsort(lower, kind="stable")
    for k, bound in zip(steps[order], lower[order]):
        if bound >= best - RESOLUTION:
            break
        d = exact(int(k))
        if d < best:
            best, at = d, int(k)
    return best, at


def _distance(g1, t1, g2, t2) -> float:
    return coal.distance(g1, t1, g2, t2, coal.DistanceRequest(), coal.DistanceResult())


class _Link:
    """One link's capsule over a run: its coal geometry (a rigid link keeps its length) and poses."""

    def __init__(self, arm: ArmShapes, poses: Poses, link: int):
        self.a, self.b = poses.segment(link)
        self.radius = arm.radius(link)
        self.geometry = coal.Capsule(self.radius, float(np.linalg.norm(self.b[0] - self.a[0])))

    @functools.cached_property
    def rotations(self) -> np.ndarray:
        """The capsule's orientation at each step (its z along the link), for coal; a plane needs none."""
        return _z_onto_rows(self.b - self.a)

    def pose(self, k: int) -> coal.Transform3s:
        return coal.Transform3s(self.rotations[k], 0.5 * (self.a[k] + self.b[k]))

    def moved(self, k: np.ndarray, g: np.ndarray) -> np.ndarray:
        return np.maximum(np.linalg.norm(self.a[k] - self.a[g], axis=1), np.linalg.norm(self.b[k] - self.b[g], axis=1))


def _z_onto_rows(axes: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) that take z onto each row of ``axes`` (N, 3)."""
    z = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    helper = np.where(np.abs(z[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.stack([x, np.cross(z, x), z], axis=2)


def _link_vs_shape(link: _Link, shape: Shape) -> tuple[float, int]:
    if shape.kind is ShapeKind.HALFSPACE:  # a plane: the lower end of the axis decides, exactly
        d = np.minimum(link.a[:, 2], link.b[:, 2]) - shape.position[2] - link.radius
        k = int(np.argmin(d))
        return float(d[k]), k
    geometry, placed = shape.geometry(), shape.transform()
    return _worst(len(link.a), lambda k: _distance(link.geometry, link.pose(k), geometry, placed), link.moved)


def segment_distances(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """The distance between segments p1-q1 and p2-q2, row by row ((N, 3) each) [m]: their closest
    points by the clamped parameters of the two lines (Ericson, Real-Time Collision Detection,
    5.1.9), for every row at once."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = np.einsum("ij,ij->i", d1, d1), np.einsum("ij,ij->i", d2, d2)
    b, c, f = np.einsum("ij,ij->i", d1, d2), np.einsum("ij,ij->i", d1, r), np.einsum("ij,ij->i", d2, r)
    a_safe, e_safe = np.where(a > 1e-15, a, 1.0), np.where(e > 1e-15, e, 1.0)
    denominator = a * e - b * b
    s = np.where(
        denominator > 1e-15, np.clip((b * f - c * e) / np.where(denominator > 1e-15, denominator, 1.0), 0, 1), 0.0
    )
    t = (b * s + f) / e_safe
    s = np.where(t < 0, np.clip(-c / a_safe, 0, 1), np.where(t > 1, np.clip((b - c) / a_safe, 0, 1), s))
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p1 + d1 * s[:, None] - p2 - d2 * t[:, None], axis=1)


def _link_vs_link(first: _Link, second: _Link) -> tuple[float, int]:
    """Two capsules: their axes' distance minus both radii, exactly, at every step at once."""
    d = segment_distances(first.a, first.b, second.a, second.b) - first.radius - second.radius
    k = int(np.argmin(d))
    return float(d[k]), k


def _payload_vs_shape(arm: ArmShapes, poses: Poses, shape: Shape, carried: np.ndarray) -> tuple[float, int]:
    geometry, reach = arm.payload_geometry()
    tip, rotation = poses.points[:, -1], poses.tip_rotation
    obstacle, placed = shape.geometry(), shape.transform()

    def moved(k, g):  # a point within ``reach`` of the tip: the tip's motion and the turn's
        return np.linalg.norm(tip[k] - tip[g], axis=1) + reach * np.linalg.norm(rotation[k] - rotation[g], axis=(1, 2))

    return _worst(
        len(tip),
        lambda k: _distance(geometry, coal.Transform3s(rotation[k], tip[k]), obstacle, placed),
        moved,
        np.flatnonzero(carried),
    )


def clearances(arm: ArmShapes, scene: Scene, q: np.ndarray, carried: np.ndarray | None = None) -> list[Clearance]:
    """Every checked pair's worst distance over the configurations q (N, n) [rad]: each link
    against each obstacle (the table too, but for the base link), the links against each other but
    neighbours, and the carried object (where ``carried``, (N,) bool) against each obstacle."""
    poses = arm.poses(q)
    links = [_Link(arm, poses, i) for i in range(arm.robot.n)]
    out = []
    for shape in scene.shapes:
        for i in arm.checked_links(shape):
            out.append(Clearance(arm.links[i], shape.name, *_link_vs_shape(links[i], shape)))
    for i, j in arm.self_pairs():
        out.append(Clearance(arm.links[i], arm.links[j], *_link_vs_link(links[i], links[j])))
    if arm.payload is not None and carried is not None and carried.any():
        for shape in scene.shapes:
            out.append(Clearance(PAYLOAD, shape.name, *_payload_vs_shape(arm, poses, shape, carried)))
    return out


def nearest(arm: ArmShapes, scene: Scene, q: np.ndarray, carried: bool = False) -> Clearance | None:
    """The closest checked pair at one configuration q [rad] (None: no pair is checked, e.g. a
    one-link arm in an empty cell)."""
    found = clearances(arm, scene, np.asarray(q, dtype=float)[None, :], np.array([carried]))
    return min(found, key=lambda c: c.distance, default=None)


class Checker:
    """Whether one configuration keeps every checked pair ``clearance`` [m] apart (coal), fast: the
    shapes built once, each capsule placed by its joint's frame (a rigid link's axis is fixed in
    it), and the first pair closer than that ends the check (a path planner's question)."""

    def __init__(self, arm: ArmShapes, scene: Scene, clearance: float, carried: bool = False):
        self.arm, self.clearance, robot = arm, clearance, arm.robot
        self.model, self.data = robot.pin_model()
        pin.forwardKinematics(self.model, self.data, np.zeros(robot.n))
        ends = robot.chain_points(np.zeros(robot.n))
        self.offsets, self.capsules = [], []
        for i in range(robot.n):  # link i's capsule in joint i's frame: centred on its axis, z along it
            frame = self.data.oMi[i + 1]
            local = frame.rotation.T @ (ends[i + 1] - ends[i])
            self.offsets.append(pin.SE3(_z_onto_rows(local[None])[0], 0.5 * local))
            self.capsules.append(coal.Capsule(arm.radius(i), float(np.linalg.norm(local))))
        self.tip = robot.tip_placement
        solid = [shape for shape in scene.shapes if shape.kind is not ShapeKind.HALFSPACE]
        self.pairs = [(i, shape.geometry(), shape.transform()) for shape in solid for i in arm.checked_links(shape)]
        self.planes = [
            (shape.position[2], arm.checked_links(shape)) for shape in scene.shapes if shape.kind is ShapeKind.HALFSPACE
        ]
        self.payload = arm.payload_geometry() if carried else None
        self.obstacles = [(shape.geometry(), shape.transform()) for shape in scene.shapes]

    def __call__(self, q: np.ndarray) -> bool:
        pin.forwardKinematics(self.model, self.data, q)
        n, frames = self.arm.robot.n, self.data.oMi
        tip = frames[n] * self.tip
        heights = [frames[i + 1].translation[2] for i in range(n)] + [tip.translation[2]]
        for height, links in self.planes:
            for i in links:
                if min(heights[i], heights[i + 1]) - height - self.arm.radius(i) < self.clearance:
                    return False
        placed = [frames[i + 1] * self.offsets[i] for i in range(n)]
        poses = [coal.Transform3s(m.rotation, m.translation) for m in placed]
        for i, geometry, where in self.pairs:
            if _distance(self.capsules[i], poses[i], geometry, where) < self.clearance:
                return False
        for i, j in self.arm.self_pairs():
            if _distance(self.capsules[i], poses[i], self.capsules[j], poses[j]) < self.clearance:
                return False
        if self.payload is not None:
            at = coal.Transform3s(tip.rotation, tip.translation)
            for geometry, where in self.obstacles:
                if _distance(self.payload[0], at, geometry, where) < self.clearance:
                    return False
        return True
