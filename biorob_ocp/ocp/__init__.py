"""The OCP core: multiple-shooting optimal control on the elastic-joint model, built from blocks.

- :mod:`.transcription`: phases and the one decision-vector layout;
- :mod:`.dynamics`: the lifted RK4 stage and its compiled derivatives;
- :mod:`.constraints`: named path-constraint blocks (drive limits, deflection, the task's) and
  editable box bounds;
- :mod:`.objectives`: stage costs (time, effort, torque rate);
- :mod:`.problem`: the :class:`OCP` that composes them, and the typed :class:`Solution`;
- :mod:`.solvers`: IPOPT, FATROP and SQP-OSQP behind one registry;
- :mod:`.moves`: rest-to-rest moves and holds, the guess from any trajectory, sampling, the
  re-integration guard, and :func:`solve_problem` for a problem of ``problems/``.
"""

from .constraints import Bounds, PathConstraint, TorqueAt, drive_constraints, path_constraint
from .dynamics import lifted_rk4_stage, rk4_integrator, stage_derivatives
from .moves import (Hold, Move, OptimalControlFailure, OptimalPlan, Problem, build_ocp, guess_from_trajectory,
                    reintegration_error, solve_problem)
from .objectives import Objective
from .problem import OCP, Solution, SolveStatus
from .solvers import SOLVERS, SolverOptions, solve
from .transcription import Phase, Transcription, Values

__all__ = [
    "OCP", "SOLVERS", "Bounds", "Hold", "Move", "Objective", "OptimalControlFailure", "OptimalPlan", "PathConstraint",
    "Phase", "Problem", "Solution", "SolveStatus", "SolverOptions", "TorqueAt", "Transcription", "Values",
    "build_ocp", "drive_constraints", "guess_from_trajectory", "lifted_rk4_stage", "path_constraint",
    "reintegration_error", "rk4_integrator", "solve", "solve_problem", "stage_derivatives",
]
