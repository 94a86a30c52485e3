"""Distances the OCP keeps, as CasADi expressions of the joint angles: points sampled along each
link's capsule axis against each obstacle (signed point distances to a box, cylinder or sphere),
and the links' ends against the table.

How far from coal's: a capsule's distance to a convex obstacle is the least over its axis of the
point distance, minus the radius. The samples are at most ``2 c`` apart for a clearance ``c``, so
the least over the samples exceeds the least over the axis by at most ``c`` (a distance is
1-Lipschitz in the point): rows that keep every sample ``c`` clear keep the capsule clear (its
true distance >= 0), and a sample's distance outside an obstacle is exact up to ``EPS``. For the
table, the lower end of each axis decides, exactly.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from biorob_ocp.world.arm import ArmShapes
from biorob_ocp.world.scene import Shape, ShapeKind

EPS = 1e-6  # [m] smoothing of the norms at zero (their derivative exists everywhere)


def point_distance(shape: Shape, p) -> ca.SX:
    """Signed distance [m] of point p (3,) to the shape: positive outside, exact outside to EPS."""
    local = ca.DM(shape.rotation).T @ (p - ca.DM(shape.position))
    if shape.kind is ShapeKind.HALFSPACE:
        return local[2]
    if shape.kind is ShapeKind.SPHERE:
        return ca.sqrt(ca.sumsqr(local) + EPS**2) - shape.dims[0]
    if shape.kind is ShapeKind.BOX:
        q = ca.fabs(local) - 0.5 * ca.DM(shape.dims)
    else:  # a cylinder along its z
        q = ca.vertcat(
            ca.sqrt(local[0] ** 2 + local[1] ** 2 + EPS**2) - shape.dims[0], ca.fabs(local[2]) - 0.5 * shape.dims[1]
        )
    outside = ca.sqrt(ca.sumsqr(ca.fmax(q, 0)) + EPS**2) - EPS
    return outside + ca.fmin(ca.mmax(q), 0)


def sample_count(length: float, clearance: float) -> int:
    """Samples along an axis of ``length`` [m], at most ``2 clearance`` apart (at least both ends)."""
    return max(2, int(np.ceil(length / (2 * clearance))) + 1)


def link_lengths(arm: ArmShapes) -> np.ndarray:
    """Each link's axis length [m] (rigid: at any configuration)."""
    points = arm.robot.chain_points(np.zeros(arm.robot.n))
    return np.linalg.norm(np.diff(points, axis=0), axis=1)


def _samples(arm: ArmShapes, links: tuple[int, ...], clearance: float) -> list[tuple[int, float, float]]:
    """The points the rows hold, as ``(link, fraction along it, radius)``: on each link at most
    ``2 clearance`` apart, a joint that two links share once (by the thicker link's radius)."""
    lengths = link_lengths(arm)
    out: dict[tuple[int, float], float] = {}
    for link in links:
        for s in np.linspace(0.0, 1.0, sample_count(lengths[link], clearance)):
            key = (link + 1, 0.0) if s == 1.0 else (link, float(s))  # a link's end is the next link's start
            out[key] = max(out.get(key, 0.0), arm.radius(link))
    return [(link, s, radius) for (link, s), radius in sorted(out.items())]


def clearance_rows(arm: ArmShapes, shape: Shape, q, clearance: float, links: tuple[int, ...] | None = None) -> ca.SX:
    """Distances [m] minus radii the OCP holds ``>= clearance`` for one obstacle: points along
    the checked links (``links``: those of them only), each once, those that move only (a row of
    a point that never moves is a constant); the table: the moving joints and the tip."""
    points, _ = arm.robot.symbolic.chain(q)
    links = arm.checked_links(shape) if links is None else links
    n = arm.robot.n
    rows = []
    for link, s, radius in _samples(arm, links, clearance):
        if shape.kind is ShapeKind.HALFSPACE and 0.0 < s:
            continue  # a plane: the ends decide
        point = points[:, link] if link == n else (1 - s) * points[:, link] + s * points[:, min(link + 1, n)]
        if ca.depends_on(point, q):
            rows.append(point_distance(shape, point) - radius)
    return ca.vertcat(*rows)


def approximate_clearance(
    arm: ArmShapes, shape: Shape, q: np.ndarray, clearance: float, links: tuple[int, ...] | None = None
) -> float:
    """The least row at joint angles q [rad] (``links``: of those links only): the OCP's view of
    the arm's distance to the shape, radii off (numbers, for tests and bounds)."""
    sym = ca.SX.sym("q", arm.robot.n)
    rows = clearance_rows(arm, shape, sym, clearance, links)
    return float(np.min(ca.Function("rows", [sym], [rows])(q)))
