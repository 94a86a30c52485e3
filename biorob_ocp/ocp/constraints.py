"""Constraint blocks of an OCP: named path constraints at the nodes, and box bounds as data.

A :class:`PathConstraint` is ``lower <= g(x_k, u) <= upper`` at a set of nodes k, where ``u`` is
the torque of the interval that starts at k (``TorqueAt.START``), ends at k (``TorqueAt.END``), or
none (``TorqueAt.NONE``). Every solver consumes the same blocks: the full-space layouts (IPOPT,
SQP) take them as :class:`StageGroup` s with compiled derivatives (:func:`path_groups`), FATROP's
stage-wise layout puts each node's rows in its stage.

:class:`Bounds` holds the box bounds of every variable as arrays that a user may edit before the
solve (a per-joint limit, a free end motor angle, a tighter motor speed).
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

import casadi as ca
import numpy as np

from biorob_ocp.ocp.dynamics import StageDerivatives, derivatives_of_all
from biorob_ocp.ocp.transcription import Transcription, Values
from biorob_ocp.robot.drive import DriveLimits


class TorqueAt(Enum):
    """Which torque a path constraint reads at node k."""

    NONE = "none"  # g(x_k) only
    START = "start"  # u_k, held over the interval that starts at k (k < N)
    END = "end"  # u_k-1, held over the interval that ends at k (k > 0)


@dataclass(frozen=True)
class PathConstraint:
    """``lower <= g(x_k, u) <= upper`` at ``nodes``; ``g`` an SX Function ``(x, u) -> (m,)``."""

    name: str
    g: ca.Function
    lower: np.ndarray
    upper: np.ndarray
    nodes: tuple[int, ...]
    torque: TorqueAt = TorqueAt.NONE

    @property
    def size(self) -> int:
        return self.g.size1_out(0)

    @property
    def is_equality(self) -> bool:
        return bool(np.all(self.lower == self.upper))


def path_constraint(
    name: str, robot_n: int, expression: Callable, lower, upper, nodes, torque: TorqueAt = TorqueAt.NONE
) -> PathConstraint:
    """A block from ``expression(x, u) -> g`` (CasADi expressions of the state [4n] and torque [n])."""
    x, u = ca.SX.sym("x", 4 * robot_n), ca.SX.sym("u", robot_n)
    g = ca.vec(ca.SX(expression(x, u)))
    m = g.shape[0]
    identifier = "_".join(re.findall(r"[A-Za-z0-9]+", name))
    return PathConstraint(
        name,
        ca.Function(f"g_{identifier}", [x, u], [g]),
        np.broadcast_to(np.asarray(lower, dtype=float), (m,)).copy(),
        np.broadcast_to(np.asarray(upper, dtype=float), (m,)).copy(),
        tuple(int(k) for k in nodes),
        torque,
    )


def drive_constraints(tr: Transcription, drive: DriveLimits) -> list[PathConstraint]:
    """Voltage ``|R i + k_v z dtheta| <= V`` at both ends of each interval (the torque is held),
    and the spring deflection at every node. Torque, current and motor speed are box bounds."""
    robot, n, N = tr.robot, tr.robot.n, tr.intervals
    coupled = ca.DM(np.eye(n) + robot.coupling)

    def voltage(x, u):
        return drive.voltage_of(u, x[3 * n :])

    return [
        path_constraint(
            "voltage (interval start)", n, voltage, -drive.voltage, drive.voltage, range(N), TorqueAt.START
        ),
        path_constraint(
            "voltage (interval end)", n, voltage, -drive.voltage, drive.voltage, range(1, N + 1), TorqueAt.END
        ),
        path_constraint(
            "spring deflection",
            n,
            lambda x, u: x[2 * n : 3 * n] - coupled @ x[:n],
            -drive.deflection,
            drive.deflection,
            range(N + 1),
        ),
    ]


@dataclass(frozen=True)
class StageGroup:
    """``lower <= c(z_k, p_k) - w[next_k] <= upper`` for every interval k, with ``c`` compiled
    (:class:`~.dynamics.StageDerivatives`): ``index`` (N, size of z) says where z sits in the decision
    vector and ``scale`` (N, size of z) its factor (``1 / N_p`` for ``h = T_p / N_p``); ``next``
    (N, m) the variables subtracted from the first m rows of c (continuity), or None; ``params``
    (N, size of p); ``lower``/``upper`` (N * size of c,)."""

    name: str
    derivatives: StageDerivatives
    index: np.ndarray
    scale: np.ndarray
    next: np.ndarray | None
    params: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


_NODE_DERIVATIVES: dict[str, StageDerivatives] = {}  # a path constraint's, by its function's content


def node_derivatives(blocks: list[PathConstraint]) -> list[StageDerivatives]:
    """The compiled derivatives of each block's ``g`` in ``z = (x_k, u)`` (``x_k`` alone for
    ``TorqueAt.NONE``): blocks of equal functions share them, and those not built before in this
    process are built together (:func:`~.dynamics.derivatives_of_all`; small functions, so a first
    build evaluates them in the virtual machine while they compile in the background)."""
    n = blocks[0].g.size1_in(1) if blocks else 0
    x, u, p = ca.SX.sym("x", 4 * n), ca.SX.sym("u", n), ca.SX.sym("p", 0)
    keys, fresh = [], {}
    for block in blocks:
        z = x if block.torque is TorqueAt.NONE else ca.vertcat(x, u)
        c = block.g(x, ca.DM.zeros(n) if block.torque is TorqueAt.NONE else u)
        key = hashlib.sha256(ca.Function("node", [z], [c]).serialize().encode()).hexdigest()[:16]
        keys.append(key)
        if key not in _NODE_DERIVATIVES:
            fresh[key] = (f"node_{key}", z, p, c)
    _NODE_DERIVATIVES.update(zip(fresh, derivatives_of_all(list(fresh.values()), interpreted_first=True)))
    return [_NODE_DERIVATIVES[key] for key in keys]


def path_groups(
    tr: Transcription, blocks: list[PathConstraint], states: np.ndarray | None = None, label: str = ""
) -> list[StageGroup]:
    """The path-constraint blocks as stage groups: each block's rows node by node, its function's
    derivatives compiled (:func:`node_derivatives`); on ``states`` (where a model plant's q, dq,
    theta, dtheta sit in the decision vector, (4n, N+1)) instead of the nominal ``X`` if given,
    named with ``label`` before the block's name."""
    at = tr.unpack(np.arange(tr.variables().shape[0]))
    states = at.X if states is None else states
    groups = []
    for block, d in zip(blocks, node_derivatives(blocks)):
        nodes = np.array(block.nodes, dtype=int)
        index = states[:, nodes].T
        if block.torque is not TorqueAt.NONE:
            index = np.hstack([index, at.U[:, nodes - (block.torque is TorqueAt.END)].T])
        index = index.astype(int)
        groups.append(
            StageGroup(
                label + block.name,
                d,
                index,
                np.ones(index.shape),
                None,
                np.zeros((nodes.size, 0)),
                np.tile(block.lower, nodes.size),
                np.tile(block.upper, nodes.size),
            )
        )
    return groups


@dataclass
class Bounds:
    """Box bounds of the decision variables (editable arrays): ``lower`` and ``upper`` as
    ``Values`` (durations [s], node states, torques [Nm], accelerations)."""

    lower: Values
    upper: Values

    @staticmethod
    def default(
        tr: Transcription, drive: DriveLimits, x_start: np.ndarray, x_end: np.ndarray, joint_margin=0.0
    ) -> Bounds:
        """Phase durations, joint limits (``joint_margin`` [rad], scalar or per joint, inside them;
        never past the end states), motor rate and torque (the drive limits), fixed end states."""
        robot, n, N = tr.robot, tr.robot.n, tr.intervals
        inf = np.full(n, np.inf)
        margin = np.broadcast_to(np.asarray(joint_margin, dtype=float), (n,))
        q_lo = np.minimum(robot.q_lower + margin, np.minimum(x_start[:n], x_end[:n]))
        q_hi = np.maximum(robot.q_upper - margin, np.maximum(x_start[:n], x_end[:n]))
        x_lo = np.tile(np.concatenate([q_lo, -inf, -inf, -drive.rate])[:, None], (1, N + 1))
        x_hi = np.tile(np.concatenate([q_hi, inf, inf, drive.rate])[:, None], (1, N + 1))
        x_lo[:, 0] = x_hi[:, 0] = x_start
        x_lo[:, -1] = x_hi[:, -1] = x_end
        u = np.tile(drive.torque[:, None], (1, N))
        a = np.full((tr.accelerations_per_interval, N), np.inf)
        # model plants: joint range and motor rate; their rests are the problem's to fix
        steps = N * tr.model_substeps
        controller = np.full(max(tr.model_state_size - 4 * n, 0), np.inf)  # its controller's states: free
        m_lo, m_hi = (
            np.tile(np.concatenate([b[:, 1], sign * controller])[:, None], (1, steps + 1))
            for b, sign in ((x_lo, -1), (x_hi, 1))
        )
        m_a = np.full((tr.model_stage_size, steps), np.inf)
        return Bounds(
            Values(
                np.array([p.duration_bounds[0] for p in tr.phases]),
                x_lo,
                -u,
                -a,
                tuple((m_lo.copy(), -m_a) for _ in range(tr.models)),
            ),
            Values(
                np.array([p.duration_bounds[1] for p in tr.phases]),
                x_hi,
                u,
                a,
                tuple((m_hi.copy(), m_a) for _ in range(tr.models)),
            ),
        )

    def flat(self, tr: Transcription) -> tuple[np.ndarray, np.ndarray]:
        return tr.pack(self.lower), tr.pack(self.upper)
