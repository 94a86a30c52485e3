"""The arm's collision shapes: a capsule around each link (joint i's origin to joint i + 1's, the
last link to the tip: the gripper), and the carried object at the tip between grasp and release;
their poses over a run, and which pairs are checked."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import coal
import numpy as np

from biorob_ocp.common.compile import over_rows
from biorob_ocp.common.config.scene import PayloadShape
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.world.scene import TABLE, Shape

PAYLOAD = "payload"
FEW = 200  # configurations whose poses Pinocchio computes one by one (a run: compiled, all at once)


@dataclass(frozen=True)
class Poses:
    """Where the arm's shapes are over N configurations: the chain's points (N, n + 1, 3) [m] and
    the tip's rotation (N, 3, 3)."""

    points: np.ndarray
    tip_rotation: np.ndarray

    def segment(self, link: int) -> tuple[np.ndarray, np.ndarray]:
        """Link ``link``'s capsule axis: its two ends, (N, 3) each."""
        return self.points[:, link], self.points[:, link + 1]


@dataclass(frozen=True)
class ArmShapes:
    """The collision model of ``robot`` carrying ``payload`` (a shape at the tip, or none)."""

    robot: RobotModel
    payload: PayloadShape | None = None

    @property
    def links(self) -> tuple[str, ...]:
        """The links' names (their joints')."""
        return self.robot.joint_names

    def radius(self, link: int) -> float:
        return float(self.robot.collision_radius[link])

    @cached_property
    def _chain(self) -> ca.Function:
        q = ca.SX.sym("q", self.robot.n)
        points, rotation = self.robot.symbolic.chain(q)
        return ca.Function("chain_rows", [q], [ca.vec(points), ca.vec(rotation)])

    def poses(self, q: np.ndarray) -> Poses:
        """The shapes' poses at joint angles q (N, n) [rad]: a few by Pinocchio, a run by the
        chain's compiled forward kinematics (the same values)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if len(q) <= FEW:
            points = np.array([self.robot.chain_points(row) for row in q])
            rotation = np.array([self.robot.tip_pose(row).rotation for row in q])
            return Poses(points, rotation)
        points, rotation = over_rows(self._chain, q)
        return Poses(points.reshape(len(q), self.robot.n + 1, 3), rotation.reshape(len(q), 3, 3).transpose(0, 2, 1))

    def checked_links(self, obstacle: Shape) -> tuple[int, ...]:
        """The links checked against an obstacle: all, but the base link against the table it
        stands on."""
        return tuple(range(1, self.robot.n)) if obstacle.name == TABLE else tuple(range(self.robot.n))

    def self_pairs(self) -> tuple[tuple[int, int], ...]:
        """Link pairs checked against each other: all but neighbours (they share a joint)."""
        n = self.robot.n
        return tuple((a, b) for a in range(n) for b in range(a + 2, n))

    def carries(self, payload: float) -> bool:
        """Whether the carried object is checked while the arm carries ``payload`` [kg]."""
        return self.payload is not None and payload > 0

    def payload_geometry(self) -> tuple[coal.CollisionGeometry, float] | None:
        """The carried object as coal's geometry and the radius of a sphere about the tip that
        holds it [m]."""
        if self.payload is None:
            return None
        if self.payload.box is not None:
            size = self.payload.box.size
            return coal.Box(*size), 0.5 * float(np.linalg.norm(size))
        c = self.payload.cylinder
        return coal.Cylinder(c.radius, c.length), float(np.hypot(c.radius, 0.5 * c.length))
