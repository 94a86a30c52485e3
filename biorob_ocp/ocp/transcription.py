"""The multiple-shooting transcription: phases, decision variables and the one layout of the
decision vector that every solver, guess and warm start uses.

``X`` (4n, N+1) node states, ``U`` (n, N) torques held over each interval, ``A`` link
accelerations at the RK stages (4 n substeps, N), ``T`` the phase durations (P,); a multi-model
problem adds each model plant's states ``XM[k]`` (``model_state_size``, N S_m + 1; the first 4n
rows are the arm's state, the rest its controller's) at ``model_substeps`` S_m steps per interval
and its steps' stage variables ``AM[k]`` (``model_stage_size``, N S_m); the problem says what
they mean (``problems/model_plants.py``). The decision
vector is ``w = (T, vec X, vec U, vec A, vec XM[0], vec AM[0], ...)`` (column-major):
:meth:`Transcription.pack` and
:meth:`Transcription.unpack` are the only places that know it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from biorob_ocp.ocp.dynamics import lifted_rk4_stage
from biorob_ocp.robot.model import RobotModel


@dataclass(frozen=True)
class Phase:
    """A phase of a move: its intervals, payload [kg] and duration bounds [s] (equal: fixed)."""

    name: str
    intervals: int
    payload: float
    duration_bounds: tuple[float, float]


@dataclass(frozen=True)
class Values:
    """Values of the decision variables: ``T`` (P,) [s], ``X`` (4n, N+1), ``U`` (n, N) [Nm], ``A``,
    and each model plant's ``(states, accelerations)`` in ``models``."""

    T: np.ndarray
    X: np.ndarray
    U: np.ndarray
    A: np.ndarray
    models: tuple[tuple[np.ndarray, np.ndarray], ...] = ()


@dataclass
class Transcription:
    """Decision variables of a multiple-shooting transcription over consecutive phases (CasADi MX)."""

    robot: RobotModel
    phases: tuple[Phase, ...]
    substeps: int
    models: int = 0
    model_substeps: int = 1
    model_state_size: int = 0  # rows of a model plant's state (the arm's 4n first)
    model_stage_size: int = 0  # rows of a model plant step's stage variables
    X: ca.MX = field(init=False)
    U: ca.MX = field(init=False)
    A: ca.MX = field(init=False)
    T: ca.MX = field(init=False)
    XM: tuple[ca.MX, ...] = field(init=False)
    AM: tuple[ca.MX, ...] = field(init=False)

    def __post_init__(self):
        n, N = self.robot.n, self.intervals
        self.X = ca.MX.sym("X", 4 * n, N + 1)
        self.U = ca.MX.sym("U", n, N)
        self.A = ca.MX.sym("A", self.accelerations_per_interval, N)
        self.T = ca.MX.sym("T", len(self.phases))
        M = N * self.model_substeps
        self.XM = tuple(ca.MX.sym(f"XM{k}", self.model_state_size, M + 1) for k in range(self.models))
        self.AM = tuple(ca.MX.sym(f"AM{k}", self.model_stage_size, M) for k in range(self.models))

    @property
    def intervals(self) -> int:
        return sum(p.intervals for p in self.phases)

    @property
    def accelerations_per_interval(self) -> int:
        return 4 * self.robot.n * self.substeps

    def phase_of_interval(self) -> np.ndarray:
        return np.concatenate([np.full(p.intervals, i) for i, p in enumerate(self.phases)])

    def phase_nodes(self, index: int) -> range:
        """Node indices of phase ``index``, both ends included."""
        start = sum(p.intervals for p in self.phases[:index])
        return range(start, start + self.phases[index].intervals + 1)

    def first_intervals(self) -> np.ndarray:
        """The first interval of each phase."""
        return np.concatenate([[0], np.cumsum([p.intervals for p in self.phases])[:-1]]).astype(int)

    def interval_lengths(self, T=None):
        """``h_k = T_p / N_p`` for each interval, shape (1, N): MX of the variables, or numbers for ``T``."""
        counts = np.array([p.intervals for p in self.phases], dtype=float)
        owner = self.phase_of_interval()
        if T is not None:
            return (np.asarray(T) / counts)[owner]
        return ca.horzcat(*[self.T[i] / counts[i] for i in owner])

    def payloads(self) -> np.ndarray:
        return np.array([self.phases[i].payload for i in self.phase_of_interval()])

    # ------------------------------------------------------------------ the layout
    def variables(self) -> ca.MX:
        models = [ca.vec(m) for pair in zip(self.XM, self.AM) for m in pair]
        return ca.vertcat(self.T, ca.vec(self.X), ca.vec(self.U), ca.vec(self.A), *models)

    def pack(self, values: Values) -> np.ndarray:
        blocks = (values.X, values.U, values.A, *[m for pair in values.models for m in pair])
        return np.concatenate(
            [np.asarray(values.T, dtype=float).ravel(), *(np.asarray(m, dtype=float).ravel(order="F") for m in blocks)]
        )

    def unpack(self, w: np.ndarray) -> Values:
        n, N, P, na = self.robot.n, self.intervals, len(self.phases), self.accelerations_per_interval
        M = N * self.model_substeps
        m, stage = self.model_state_size, self.model_stage_size
        cut = np.cumsum([P, 4 * n * (N + 1), n * N, na * N] + [m * (M + 1), stage * M] * self.models)
        models = tuple(
            (
                w[cut[3 + 2 * k] : cut[4 + 2 * k]].reshape(m, M + 1, order="F"),
                w[cut[4 + 2 * k] : cut[5 + 2 * k]].reshape(stage, M, order="F"),
            )
            for k in range(self.models)
        )
        return Values(
            w[:P],
            w[cut[0] : cut[1]].reshape(4 * n, N + 1, order="F"),
            w[cut[1] : cut[2]].reshape(n, N, order="F"),
            w[cut[2] : cut[3]].reshape(na, N, order="F"),
            models,
        )

    def stage_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """Where each interval's ``z = (x_k, u_k, a_k, h_k)`` sits in the decision vector, and the
        scale ``dz/dw`` (1, or ``1/N_p`` for ``h_k = T_p / N_p``); both shape (N, size of z)."""
        at = self.unpack(np.arange(self.variables().shape[0]))
        owner = self.phase_of_interval()
        index = np.hstack([at.X[:, :-1].T, at.U.T, at.A.T, at.T[owner][:, None]]).astype(int)
        counts = np.array([p.intervals for p in self.phases], dtype=float)
        scale = np.ones(index.shape)
        scale[:, -1] = 1.0 / counts[owner]
        return index, scale

    # ------------------------------------------------------------------ dynamics rows
    def dynamics(self) -> ca.MX:
        """Per interval ``(x_next - x_k+1, residual)``, stacked interval by interval: the rows of
        ``c(z_k) - (x_k+1, 0)`` whose derivatives :class:`~.dynamics.StageDerivatives` provides."""
        stage = lifted_rk4_stage(self.robot, self.substeps).map(self.intervals)
        x_next, residual = stage(self.X[:, :-1], self.U, self.A, self.interval_lengths(), self.payloads()[None, :])
        return ca.vec(ca.vertcat(x_next - self.X[:, 1:], residual))
