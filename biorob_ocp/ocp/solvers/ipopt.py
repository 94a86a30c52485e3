"""IPOPT (MUMPS) on the full-space NLP with the compiled derivatives."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from biorob_ocp.ocp.problem import OCP, Solution, SolveStatus
from biorob_ocp.ocp.solvers.full_space import FullSpaceNLP, NLPFunctions
from biorob_ocp.ocp.solvers.options import SolverOptions


def status_of(stats: dict) -> SolveStatus:
    text = stats.get("return_status", "")
    if stats.get("success"):
        return SolveStatus.OPTIMAL
    if "User_Requested_Stop" in text or "interrupt" in text.lower():
        return SolveStatus.INTERRUPTED
    if "nfeasib" in text:
        return SolveStatus.INFEASIBLE
    if "Maximum" in text or "max_iter" in text.lower():
        return SolveStatus.MAX_ITERATIONS
    return SolveStatus.FAILED


def solve_ipopt(
    problem: OCP, guess: np.ndarray, options: SolverOptions, multipliers: tuple[np.ndarray, np.ndarray] | None = None
) -> Solution:
    """Solve from ``guess`` (the transcription's layout), optionally warm-started with the
    multipliers of a previous solution of the same structure."""
    start = time.perf_counter()
    nlp = FullSpaceNLP.of(problem)
    settings = {
        "ipopt.max_iter": options.max_iterations,
        "ipopt.tol": options.tolerance,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        # MUMPS scaling costs more than it helps on these KKT systems (measured 3x)
        "ipopt.mumps_permuting_scaling": 0,
        "ipopt.mumps_scaling": 0,
        # MUMPS's work space 3x its estimate, not IPOPT's 10x: the kernel no longer spends 10 % of
        # the solve mapping fresh pages for every factorization (200-interval move 1.39 -> 1.23 s,
        # default task 1.34 -> 1.21 s, medians of 5; the robust K = 3 move as fast; the same
        # iterates: IPOPT enlarges the space and factorizes again if MUMPS ever asks)
        "ipopt.mumps_mem_percent": 300,
        # the fill-reducing ordering, measured: AMD (0) and QAMD (6) solve the 200-interval
        # move 2.5x faster than MUMPS's own choice (7); on the default task's moves AMD is
        # 1.15x (cold) and 1.3x (warm re-plan) faster than QAMD; with model plants (robust)
        # AMD and QAMD are 2x slower per iteration and MUMPS's choice the fastest (PORD as fast)
        "ipopt.mumps_pivot_order": 7 if problem.groups else 0,
    }
    if multipliers is not None:
        push = 1e-6 if options.barrier is None else options.barrier
        settings.update(
            {
                "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": push,
                "ipopt.warm_start_mult_bound_push": push,
                "ipopt.mu_init": 1e-8 if options.barrier is None else options.barrier,
            }
        )
        if options.barrier is None:  # a re-plan (measured: the place point moved, 19 iterations against
            settings["ipopt.mu_strategy"] = "adaptive"  # 24; the point-to-point margin retry 9 against 17)
    elif options.barrier is not None:
        settings["ipopt.mu_init"] = options.barrier
    key = ("ipopt", tuple(sorted(settings.items())), options.compiled_derivatives)
    if key not in nlp.functions.solvers:
        nlp.functions.solvers[key] = ipopt_solver(nlp.functions, settings, options.compiled_derivatives)
    solver = nlp.functions.solvers[key]
    build = time.perf_counter() - start
    arguments = {"x0": np.clip(guess, nlp.lbx, nlp.ubx), "lbx": nlp.lbx, "ubx": nlp.ubx, "lbg": nlp.lbg, "ubg": nlp.ubg}
    if multipliers is not None:
        arguments.update({"lam_x0": multipliers[0], "lam_g0": multipliers[1]})
    start = time.perf_counter()
    result = solver(**arguments)
    solve_time = time.perf_counter() - start
    stats = solver.stats()
    w, g, f, lam_x, lam_g = (np.array(result[k]).ravel() for k in ("x", "g", "f", "lam_x", "lam_g"))
    return nlp.solution(
        problem.transcription,
        status_of(stats),
        w,
        g,
        float(f[0]),
        int(stats.get("iter_count", -1)),
        solve_time,
        build,
        (lam_x, lam_g),
    )


def ipopt_solver(functions: NLPFunctions, settings: dict, compiled: bool) -> ca.Function:
    """IPOPT on ``functions`` with ``settings`` (and the compiled derivatives, if ``compiled``). Kept
    with the functions, so that a re-plan that shares them with an earlier problem solves with the
    same solver (each solve starts afresh from its arguments: nothing of the one before carries over)."""
    extra = {"jac_g": functions.jac_g, "hess_lag": functions.hess_lag} if compiled else {}
    g = functions.g if compiled else functions.g_symbolic
    return ca.nlpsol("ocp", "ipopt", {"x": functions.w, "f": functions.f, "g": g}, settings | extra)
