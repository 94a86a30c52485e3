"""A person in the arm's way: a body region (ISO/TS 15066: its spring constant k and effective mass
m_H) placed where a point of the arm will be, facing its motion; the controller detects the
collision from its generalised-momentum residual (the disturbance observer's estimate of the
external torque, De Luca et al. 2006) crossing a threshold per joint, and reacts.

Reactions (:class:`~biorob_ocp.common.config.Reaction`), from the control period after detection:
``stop`` holds the reference where it was at the detection, at rest against gravity (power kept,
as a category 2 stop; slowing along the path instead pressed a clamped region harder: the path
runs on into it); ``float`` holds the motors where they compensate gravity there and drops the
link feedback, so the links yield to the contact with the springs' stiffness; ``retract`` moves
the reference back along a straight joint line to the path's point ``safety.retract_mm`` behind
the detection (a quintic in ``RETRACT_TIME``), at rest against gravity. The observer's estimate
is no longer compensated once a collision is detected.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from biorob_ocp.common.config import Collision, Reaction, SafetySettings
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.safety.contact import contact_terms, point_index
from biorob_ocp.safety.regions import REGIONS, BodyRegion, ContactKind

DETECTION_FACTOR = 1.5  # default threshold: this times a no-contact run's peak residual per joint
DETECTION_FLOOR = 0.5  # [Nm] and at least this
RETRACT_TIME = 0.5  # [s] the retract move's duration


@dataclass(frozen=True)
class Contact:
    """A body region in the way of chain point ``point``: a plane through ``anchor`` [m] normal to
    ``direction`` (the point's motion there), there from ``start_s`` [s]."""

    region: BodyRegion
    point: int
    anchor: np.ndarray
    direction: np.ndarray
    start_s: float
    clamped: bool

    @property
    def kind(self) -> ContactKind:
        """A clamped region (or one that may take no transient contact) is held to quasi-static limits."""
        transient = self.region.transient and not self.clamped
        return ContactKind.TRANSIENT if transient else ContactKind.QUASI_STATIC

    def rows(self, t: np.ndarray) -> np.ndarray:
        """The simulator's contact parameters at times ``t`` [s] (N, 10): the region's stiffness
        from ``start_s`` on (0 before), 1/m_H, clamped, the anchor, the direction, and 1: the
        observer's estimate compensated (until a detection)."""
        present = np.where(t >= self.start_s - 1e-12, self.region.stiffness, 0.0)
        fixed = [1.0 / self.region.mass, float(self.clamped), *self.anchor, *self.direction, 1.0]
        return np.column_stack([present, np.tile(fixed, (len(t), 1))])


def place_contact(robot: RobotModel, t: np.ndarray, q: np.ndarray, dq: np.ndarray, collision: Collision) -> Contact:
    """The region of ``collision`` on the reference (times t (N,) [s] from 0, joint angles and
    rates (N, n)): at the point's position at ``at_s`` (or the reference's nearest pass by ``at``),
    facing the point's motion there (towards ``at`` if it rests)."""
    point = point_index(robot, collision.point)
    if collision.at_s is not None:
        k = int(np.clip(np.searchsorted(t, collision.at_s), 0, len(t) - 1))
        anchor = robot.chain_points(q[k])[point]
    else:
        anchor = np.asarray(collision.at, dtype=float)
        positions = np.array([robot.chain_points(row)[point] for row in q])
        k = int(np.argmin(np.linalg.norm(positions - anchor, axis=1)))
    state = np.concatenate([q[k], dq[k], np.zeros(2 * robot.n)])
    velocity = np.asarray(contact_terms(robot, (point,))(state, 0.0)[0]).ravel()  # J(q) dq
    if np.linalg.norm(velocity) < 1e-9:
        velocity = anchor - robot.chain_points(q[k])[point]
    norm = np.linalg.norm(velocity)
    direction = velocity / norm if norm > 0 else np.array([1.0, 0.0, 0.0])
    return Contact(REGIONS[collision.region], point, anchor, direction, float(t[k]), collision.clamped)


def thresholds(safety: SafetySettings, quiet_residual: Callable[[], np.ndarray]) -> np.ndarray:
    """Per joint [Nm]: ``safety.detection_nm``, else ``DETECTION_FACTOR`` times the peak residual
    of the same run without the contact (``quiet_residual()`` (N, n), run only then), at least
    ``DETECTION_FLOOR``."""
    if safety.detection_nm is not None:
        return np.asarray(safety.detection_nm, dtype=float)
    return np.maximum(DETECTION_FACTOR * np.abs(quiet_residual()).max(axis=0), DETECTION_FLOOR)


def detection_step(residual: np.ndarray, threshold: np.ndarray, first: int = 0) -> int | None:
    """The first control step from ``first`` on whose residual (N, n) [Nm] crosses a joint's threshold."""
    over = np.flatnonzero((np.abs(residual[first:]) > threshold).any(axis=1))
    return first + int(over[0]) if over.size else None


def reaction_setpoints(
    robot: RobotModel, setpoints: np.ndarray, tip: np.ndarray, k: int, safety: SafetySettings, dt: float
) -> np.ndarray:
    """The controller's set-points (rows of :attr:`~.simulator.Tracking.setpoints`) after detection
    at step ``k``, for the rest of the run: see the module docstring. ``tip`` (N, 3) [m] is where
    the reference puts the tip."""
    n, count = robot.n, len(setpoints) - k - 1
    payload = float(setpoints[k][-1])
    rows = np.tile(setpoints[k], (count, 1))
    rows[:, n : 2 * n] = 0.0
    if safety.reaction is Reaction.FLOAT:
        for kind in (0, 1, 2, 5, 6, 7):  # no feedback on the integral, q and dq errors (both gain sets)
            rows[:, (5 + kind) * n : (6 + kind) * n] = 0.0
    if safety.reaction is Reaction.RETRACT:
        held = setpoints[k][:n]
        back = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(tip[k::-1], axis=0), axis=1))])
        behind = setpoints[k - int(min(np.searchsorted(back, 1e-3 * safety.retract_mm), k))][:n]
        tau = np.clip(np.arange(1, count + 1) * dt / RETRACT_TIME, 0.0, 1.0)
        blend = (10 * tau**3 - 15 * tau**4 + 6 * tau**5)[:, None]
        rows[:, :n] = held + blend * (behind - held)
        rows[:, n : 2 * n] = ((30 * tau**2 - 60 * tau**3 + 30 * tau**4) / RETRACT_TIME)[:, None] * (behind - held)
    # the motors hold the links where the reference is, against gravity
    q = rows[:, :n]
    rows[:, 2 * n : 3 * n] = np.array([robot.equilibrium_motor_angles(row, payload) for row in q])
    rows[:, 3 * n : 4 * n] = np.gradient(rows[:, 2 * n : 3 * n], dt, axis=0) if count > 1 else 0.0
    rows[:, 4 * n : 5 * n] = np.array([robot.static_torque(row, payload) for row in q])
    return rows


@dataclass(frozen=True)
class CollisionOutcome:
    """What a collision did: when the region was first touched and when it was detected [s], the
    peak force and the force left at the end of the run [N], the most energy the region's spring
    held [J], and the region's permissible force [N]."""

    region: str
    kind: ContactKind
    contact_s: float | None
    detected_s: float | None
    peak_force: float
    limit: float
    clamping_force: float
    energy: float

    def as_dict(self) -> dict:
        """``metrics.json``'s ``collision``."""
        detected = self.detected_s is not None
        return {
            "region": self.region,
            "contact": self.kind.value,
            "detected": detected,
            "detection_delay_ms": 1e3 * (self.detected_s - self.contact_s) if detected else None,
            "peak_force_n": self.peak_force,
            "limit_n": self.limit,
            "clamping_force_n": self.clamping_force,
            "energy_j": self.energy,
        }


def outcome(contact: Contact, t: np.ndarray, force: np.ndarray, detected: int | None) -> CollisionOutcome:
    """The :class:`CollisionOutcome` of a run with ``contact``: times (N,) [s], forces (N,) [N]."""
    touching = np.flatnonzero(force > 0)
    return CollisionOutcome(
        contact.region.name,
        contact.kind,
        float(t[touching[0]]) if touching.size else None,
        None if detected is None else float(t[detected]),
        float(force.max()),
        contact.region.force_limit(contact.kind),
        float(force[-1]),
        float((force**2).max() / (2 * contact.region.stiffness)),
    )
