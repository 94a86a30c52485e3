"""What every solver is asked for."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SolverOptions:
    """Iteration cap, tolerance, (for benchmarks) whether IPOPT takes the compiled derivatives
    or lets CasADi differentiate the whole NLP, and the barrier parameter IPOPT restarts from when
    warm-started (small for a re-plan near the previous optimum; a robust round, whose models'
    gains and back-off have moved, restarts higher: ``planner.ROUND_BARRIER``)."""

    max_iterations: int = 1000
    tolerance: float = 1e-6
    compiled_derivatives: bool = True
    warm_barrier: float = 1e-8
