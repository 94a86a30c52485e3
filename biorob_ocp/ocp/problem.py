"""An optimal control problem composed from blocks, and the typed result of solving it.

tr = Transcription(robot, phases, substeps)
problem = OCP(tr, drive_constraints(tr, drive) + task_constraints, Bounds.default(tr, drive, x0, x1),
              Objective.of(settings, hold_torque))
solution = solvers.solve(problem, guess, SolverName.IPOPT)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import casadi as ca
import numpy as np

from biorob_ocp.ocp.constraints import Bounds, PathConstraint, StageGroup
from biorob_ocp.ocp.objectives import Objective
from biorob_ocp.ocp.transcription import Phase, Transcription, Values


@dataclass
class OCP:
    """A multiple-shooting OCP: the transcription (with its dynamics), path constraints, box
    bounds and objective. Blocks may be added or bounds edited before the solve."""

    transcription: Transcription
    constraints: list[PathConstraint]
    bounds: Bounds
    objective: Objective
    coupled: list[tuple[str, ca.MX, np.ndarray, np.ndarray]] = field(default_factory=list)
    """Constraints ``(name, g, lower, upper)`` over several nodes or models: full-space solvers only."""
    groups: list[StageGroup] = field(default_factory=list)
    """Compiled interval functions beyond the nominal dynamics (a model plant's dynamics and drive
    rows): full-space solvers only."""


class SolveStatus(Enum):
    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    MAX_ITERATIONS = "max_iterations"
    INACCURATE = "inaccurate"  # solved, but the fine re-integration leaves the nodes
    INTERRUPTED = "interrupted"
    FAILED = "failed"


@dataclass(frozen=True)
class Solution:
    """A solved OCP: status, values, figures and the constraint that binds most.

    ``build_time_s`` is the set-up (derivatives, solver construction), ``solve_time_s`` the
    solver's own run; ``multipliers`` ``(lam_x, lam_g)`` in the full-space layout (empty where the
    solver's layout differs) for a warm start."""

    status: SolveStatus
    values: Values
    objective: float
    iterations: int
    solve_time_s: float
    build_time_s: float
    worst_constraint: str
    worst_violation: float
    phases: tuple[Phase, ...]
    multipliers: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def T(self) -> np.ndarray:
        return self.values.T

    @property
    def X(self) -> np.ndarray:
        return self.values.X

    @property
    def U(self) -> np.ndarray:
        return self.values.U
