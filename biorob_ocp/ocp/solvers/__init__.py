"""The solvers of the OCP core behind one registry: each takes an :class:`~..problem.OCP` and a
guess in the transcription's layout and returns a :class:`~..problem.Solution`.

| solver | layout | objectives |
|---|---|---|
| ipopt | full space, compiled stage derivatives, MUMPS | min-time, min-effort, mix |
| fatrop | stage-wise (Opti), CasADi's AD through the compiled stage | min-time, min-effort, mix |
| sqp | full space, SQP with OSQP for the QPs | min-effort |
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from biorob_ocp.common import interrupts
from biorob_ocp.common.names import ObjectiveKind, SolverName
from biorob_ocp.common.native import captured_stderr, keep_freed_memory
from biorob_ocp.ocp.problem import OCP, Solution, SolveStatus
from biorob_ocp.ocp.solvers.fatrop import solve_fatrop
from biorob_ocp.ocp.solvers.ipopt import solve_ipopt
from biorob_ocp.ocp.solvers.options import SolverOptions
from biorob_ocp.ocp.solvers.sqp import solve_sqp


@dataclass(frozen=True)
class SolverEntry:
    name: SolverName
    run: Callable[..., Solution]
    objectives: frozenset[ObjectiveKind]
    why_not: str = ""  # why the other objectives are not offered
    full_space: bool = True  # takes coupled constraints (multi-model problems)

    def supports(self, kind: ObjectiveKind) -> bool:
        return kind in self.objectives


ALL = frozenset(ObjectiveKind)
SOLVERS: dict[SolverName, SolverEntry] = {
    SolverName.IPOPT: SolverEntry(SolverName.IPOPT, solve_ipopt, ALL),
    SolverName.FATROP: SolverEntry(SolverName.FATROP, solve_fatrop, ALL, full_space=False),
    SolverName.SQP: SolverEntry(
        SolverName.SQP,
        solve_sqp,
        frozenset({ObjectiveKind.MIN_EFFORT}),
        "with free durations the QPs of the indefinite Lagrangian are hard for OSQP",
    ),
}


def solve(
    problem: OCP,
    guess: np.ndarray,
    solver: SolverName = SolverName.IPOPT,
    options: SolverOptions = SolverOptions(),
    multipliers: tuple[np.ndarray, np.ndarray] | None = None,
) -> Solution:
    """Solve ``problem`` with ``solver`` from ``guess``; ``multipliers`` warm-start IPOPT and SQP.

    Raises
    ------
    KeyboardInterrupt
        the solver was stopped by a signal (Ctrl-C): never reported as a result.
    """
    entry = SOLVERS[solver]
    if not entry.supports(problem.objective.kind):
        raise ValueError(f"{solver.value} does not solve {problem.objective.kind.value}: {entry.why_not}")
    if problem.coupled and not entry.full_space:
        raise ValueError(f"{solver.value} takes stage-wise constraints only; use ipopt")
    keep_freed_memory()
    # CasADi turns a Ctrl-C inside the solver into a solver error (IPOPT: NonIpopt_Exception_Thrown)
    # that must not read as a failed solve
    with interrupts.watched(), captured_stderr() as printed:
        solution = entry.run(problem, guess, options, multipliers)
        if interrupts.interrupted() or solution.status is SolveStatus.INTERRUPTED:
            raise KeyboardInterrupt  # what the solver printed about it is dropped: one line, "interrupted"
    sys.stderr.write("".join(printed))
    return solution


__all__ = ["SOLVERS", "SolverEntry", "SolverOptions", "solve"]
