"""SQP with OSQP as its QP solver (:mod:`.sqp_algorithm`) on the full-space NLP's compiled
derivatives; the proximal term goes on the durations and the torques."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
from scipy import sparse

from biorob_ocp.ocp.problem import OCP, Solution, SolveStatus
from biorob_ocp.ocp.solvers import sqp_algorithm
from biorob_ocp.ocp.solvers.full_space import FullSpaceNLP
from biorob_ocp.ocp.solvers.options import SolverOptions

STATUS = {
    "solved": SolveStatus.OPTIMAL,
    "max_iterations": SolveStatus.MAX_ITERATIONS,
    "infeasible": SolveStatus.INFEASIBLE,
}


def scipy_csc(m: ca.DM) -> sparse.csc_matrix:
    colind, row = m.sparsity().get_ccs()
    return sparse.csc_matrix((np.array(m.nonzeros()), row, colind), shape=m.shape)


def sqp_nlp(problem: OCP, nlp: FullSpaceNLP) -> sqp_algorithm.NLP:
    """The OCP as an :class:`~.sqp_algorithm.NLP`."""
    tr, functions = problem.transcription, nlp.functions
    w, f = functions.w, functions.f
    p = ca.MX.sym("p", 0)
    g, J = functions.jac_g(w, p)
    first = ca.Function("sqp_first_order", [w], [f, ca.gradient(f, w), g, J])
    values = ca.Function("sqp_values", [w], [f, g])
    lam_g = ca.MX.sym("lam_g", g.shape[0])
    upper = functions.hess_lag(w, p, 1.0, lam_g)
    hessian = ca.Function("sqp_hessian", [w, lam_g], [upper + upper.T - ca.diag(ca.diag(upper))])
    at = tr.unpack(np.arange(w.shape[0]))
    durations = np.zeros(w.shape[0], dtype=bool)
    durations[at.T.astype(int)] = True
    free = durations.copy()
    free[at.U.astype(int).ravel()] = True

    def evaluate(x):
        f_x, grad, g_x, J_x = first(x)
        return float(f_x), np.array(grad).ravel(), np.array(g_x).ravel(), scipy_csc(J_x)

    def evaluate_values(x):
        f_x, g_x = values(x)
        return float(f_x), np.array(g_x).ravel()

    return sqp_algorithm.NLP(
        evaluate,
        evaluate_values,
        lambda x, lam: scipy_csc(hessian(x, lam)),
        nlp.lbx,
        nlp.ubx,
        nlp.lbg,
        nlp.ubg,
        free,
        durations,
    )


def solve_sqp(
    problem: OCP, guess: np.ndarray, options: SolverOptions, multipliers: tuple[np.ndarray, np.ndarray] | None = None
) -> Solution:
    start = time.perf_counter()
    nlp = FullSpaceNLP.of(problem)
    sqp = sqp_nlp(problem, nlp)
    build = time.perf_counter() - start
    answer = sqp_algorithm.solve(
        sqp,
        guess,
        None if multipliers is None else multipliers[1],
        sqp_algorithm.Settings(options.max_iterations, options.tolerance),
    )
    return nlp.solution(
        problem.transcription,
        STATUS.get(answer.status, SolveStatus.FAILED),
        answer.x,
        answer.g,
        answer.f,
        answer.iterations,
        answer.solve_time_s,
        build,
        (answer.lam_x, answer.lam_g),
    )
