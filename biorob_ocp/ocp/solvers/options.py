"""What every solver is asked for."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SolverOptions:
    """Iteration cap, tolerance, IPOPT's first barrier parameter (None: its own 0.1 on a cold start,
    1e-8 on a warm one, whose start is then pushed 1e-6 inside its bounds and whose barrier is
    updated adaptively; given, a warm start is pushed that far, its barrier decreasing monotonically),
    and (for benchmarks) whether IPOPT takes the compiled derivatives or lets CasADi differentiate
    the whole NLP."""

    max_iterations: int = 1000
    tolerance: float = 1e-6
    barrier: float | None = None
    compiled_derivatives: bool = True
