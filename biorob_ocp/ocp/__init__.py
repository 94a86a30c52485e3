"""The OCP core: multiple-shooting optimal control on the elastic-joint model, built from blocks.

- ``transcription``: phases and the one decision-vector layout;
- ``dynamics``: the lifted RK4 stage and its compiled derivatives;
- ``constraints``: named path-constraint blocks (drive limits, deflection, the task's) and
  editable box bounds;
- ``objectives``: stage costs (time, effort, torque rate);
- ``problem``: the ``OCP`` that composes them, and the typed ``Solution``;
- ``solvers``: IPOPT, FATROP and SQP-OSQP behind one registry;
- ``moves``: rest-to-rest moves and holds, the guess from any trajectory, sampling, the
  re-integration guard, and ``solve_problem`` for a problem of ``problems/``.
"""

from biorob_ocp.ocp.constraints import Bounds, PathConstraint, TorqueAt, drive_constraints, path_constraint
from biorob_ocp.ocp.dynamics import lifted_rk4_stage, rk4_integrator, stage_derivatives
from biorob_ocp.ocp.moves import (
    Hold,
    Move,
    OptimalControlFailure,
    OptimalPlan,
    Problem,
    build_ocp,
    guess_from_trajectory,
    reintegration_error,
    solve_problem,
)
from biorob_ocp.ocp.objectives import Objective
from biorob_ocp.ocp.problem import OCP, Solution, SolveStatus
from biorob_ocp.ocp.solvers import SOLVERS, SolverOptions, solve
from biorob_ocp.ocp.transcription import Phase, Transcription, Values

__all__ = [
    "OCP",
    "SOLVERS",
    "Bounds",
    "Hold",
    "Move",
    "Objective",
    "OptimalControlFailure",
    "OptimalPlan",
    "PathConstraint",
    "Phase",
    "Problem",
    "Solution",
    "SolveStatus",
    "SolverOptions",
    "TorqueAt",
    "Transcription",
    "Values",
    "build_ocp",
    "drive_constraints",
    "guess_from_trajectory",
    "lifted_rk4_stage",
    "path_constraint",
    "reintegration_error",
    "rk4_integrator",
    "solve",
    "solve_problem",
    "stage_derivatives",
]
