"""Sequential quadratic programming with OSQP as the QP solver.

Solves ``min f(x)  s.t.  lbg <= g(x) <= ubg,  lbx <= x <= ubx``. Each iteration solves one QP on
the linearised constraints (the box bounds as rows of their own) with the exact Hessian of the
Lagrangian ``H``, made convex for OSQP by two terms that leave the step of a well-posed QP alone:

- ``rho J_E^T J_E``, ``J_E`` the Jacobian of the equality rows (shooting continuity, lifted link
  dynamics), with its linear part: the QP keeps ``J_E d = -c_E``, so the term is constant on the
  QP's feasible set, and it lends curvature to the directions those rows pin down;
- a proximal term on the free variables (controls, durations), adapted Levenberg-Marquardt
  fashion: smaller after a full step, larger after a short one or a QP OSQP cannot solve.

Durations (``NLP.scaled``) move by at most a factor of two per iteration. The step is globalised
by a filter line search (Waechter & Biegler 2006, without restoration phase) with one
second-order correction (the same QP against the constraints at the trial point). OSQP is set up
once on fixed sparsity patterns, warm-started with the multipliers, polished, and asked for an
accuracy that tightens with the KKT residual.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import osqp
from scipy import sparse

from biorob_ocp.common.native import captured_stderr

log = logging.getLogger(__name__)
_SOLVED = ("solved", "solved inaccurate")


@dataclass(frozen=True)
class NLP:
    """``evaluate(x) -> (f, grad_f, g, J)``, ``values(x) -> (f, g)``, ``hessian(x, lam_g) -> H``,
    the full symmetric Hessian of ``f + lam_g . g``; ``J`` and ``H`` scipy sparse on fixed
    patterns. ``free``: the variables under the proximal term; ``scaled``: positive variables
    whose step is bounded relative to their value."""

    evaluate: Callable
    values: Callable
    hessian: Callable
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    free: np.ndarray
    scaled: np.ndarray

    def violation(self, g: np.ndarray) -> np.ndarray:
        return np.maximum(0.0, np.maximum(self.lbg - g, g - self.ubg))


@dataclass(frozen=True)
class Settings:
    """``tolerance``: the largest violation and the largest of scaled stationarity or step
    accepted at the end; ``qp_tolerance``: OSQP's loosest; ``penalty``: ``rho``."""

    max_iterations: int = 200
    tolerance: float = 1e-6
    qp_tolerance: float = 1e-4
    penalty: float = 10.0
    proximal: float = 1e-2


@dataclass(frozen=True)
class Result:
    """``status``: ``solved``, ``max_iterations``, ``infeasible`` (a QP of the linearisation has
    no solution) or ``failed`` (QP or line search); multipliers in CasADi's sign convention."""

    status: str
    x: np.ndarray
    f: float
    g: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    iterations: int
    solve_time_s: float


def _usable(answer) -> bool:
    """OSQP solved the QP, or ran out of iterations: then its iterate is an inexact step, which
    the line search judges."""
    return answer.info.status in _SOLVED or answer.info.status == "maximum iterations reached"


class _Pattern:
    """The nonzeros of matrices on one fixed pattern (CSC order)."""

    def __init__(self, pattern: sparse.spmatrix):
        self.matrix = sparse.csc_matrix(pattern, dtype=float)
        self.matrix.sort_indices()
        coo = self.matrix.tocoo()
        self.keys = coo.col.astype(np.int64) * self.matrix.shape[0] + coo.row

    def values(self, m: sparse.spmatrix) -> np.ndarray:
        coo = sparse.coo_matrix(m)
        at = np.searchsorted(self.keys, coo.col.astype(np.int64) * self.matrix.shape[0] + coo.row)
        return np.bincount(at, coo.data, self.keys.size)

    def with_values(self, data: np.ndarray) -> sparse.csc_matrix:
        return sparse.csc_matrix((data, self.matrix.indices, self.matrix.indptr), shape=self.matrix.shape)


def _ones(m: sparse.spmatrix) -> sparse.csc_matrix:
    m = sparse.csc_matrix(m)
    return sparse.csc_matrix((np.ones(m.nnz), m.indices, m.indptr), shape=m.shape)


def solve(nlp: NLP, x0: np.ndarray, lam_g0: np.ndarray | None = None, settings: Settings = Settings()) -> Result:
    """SQP from ``x0`` (clipped to the bounds), optionally with the multipliers of a previous
    solution."""
    start, s = time.perf_counter(), settings
    x = np.clip(x0, nlp.lbx, nlp.ubx)
    n, m = x.size, nlp.lbg.size
    lam_g = np.zeros(m) if lam_g0 is None else np.array(lam_g0, float)
    lam_x = np.zeros(n)
    equality = nlp.lbg == nlp.ubg
    fixed = (nlp.lbx == nlp.ubx).astype(float)
    eye = sparse.identity(n, format="csc")
    f, grad, g, J = nlp.evaluate(x)
    H = nlp.hessian(x, lam_g)
    pinned = _ones(J)[equality]
    p_pattern = _Pattern(sparse.triu(_ones(H) + pinned.T @ pinned + eye))
    a_pattern = _Pattern(sparse.vstack([_ones(J), eye]))
    proximal, penalty, accuracy = s.proximal, s.penalty, s.qp_tolerance

    def qp_data():
        JE = J[equality]
        P = H + penalty * (JE.T @ JE) + sparse.diags(1e-8 + penalty * fixed + proximal * nlp.free)
        q = grad - penalty * (JE.T @ (nlp.lbg - g)[equality])
        return dict(Px=p_pattern.values(sparse.triu(P)), q=q, Ax=a_pattern.values(sparse.vstack([J, eye])))

    def bounds(shift):
        below, above = nlp.lbx - x, nlp.ubx - x
        below[nlp.scaled] = np.maximum(below[nlp.scaled], -0.5 * x[nlp.scaled])
        above[nlp.scaled] = np.minimum(above[nlp.scaled], x[nlp.scaled])
        return dict(l=np.concatenate([nlp.lbg - shift, below]), u=np.concatenate([nlp.ubg - shift, above]))

    data = qp_data()
    qp = osqp.OSQP()
    qp.setup(
        P=p_pattern.with_values(data["Px"]),
        q=data["q"],
        A=a_pattern.with_values(data["Ax"]),
        **bounds(g),
        verbose=False,
        eps_abs=accuracy,
        eps_rel=accuracy,
        polishing=True,
        max_iter=4000,
        warm_starting=True,
        eps_prim_inf=1e-9,
        eps_dual_inf=1e-9,
    )
    status, iteration, filter_ = "max_iterations", 0, []
    for iteration in range(1, s.max_iterations + 1):
        for _ in range(8):  # raise the penalty until the QP is convex for OSQP
            with captured_stderr():  # OSQP prints when a KKT matrix is not quasi-definite (handled)
                qp.update(**qp_data(), **bounds(g))
            qp.update_settings(eps_abs=accuracy, eps_rel=accuracy)
            qp.warm_start(x=np.zeros(n), y=np.concatenate([lam_g, lam_x]))
            with captured_stderr():  # OSQP prints when a KKT matrix is not quasi-definite (handled)
                answer = qp.solve(raise_error=False)
            if answer.info.status != "problem non convex":
                break
            penalty *= 10.0
        if not _usable(answer):
            status = "infeasible" if "infeasible" in answer.info.status else "failed"
            break
        d, y = answer.x, answer.y
        theta, slope = nlp.violation(g), grad @ d
        stationarity = np.abs(grad + J.T @ y[:m] + y[m:]).max() / max(1.0, np.abs(y).mean() / 100.0)
        step = np.abs(d).max() / (1.0 + np.abs(x).max())
        log.debug(
            "%4d f=%.8f violation=%.1e stationarity=%.1e step=%.1e qp=%d proximal=%.0e penalty=%.0e",
            iteration,
            f,
            theta.max(),
            stationarity,
            step,
            answer.info.iter,
            proximal,
            penalty,
        )
        if theta.max() <= s.tolerance and min(stationarity, step) <= s.tolerance:
            lam_g, lam_x, status = y[:m], y[m:], "solved"
            break
        accuracy = float(np.clip(1e-2 * max(theta.max(), stationarity), 1e-6, s.qp_tolerance))
        theta = theta.sum()
        if not filter_:  # IPOPT's: theta_max = 1e4 max(1, theta_0), theta_min = 1e-4 max(1, theta_0)
            filter_.append((1e4 * max(1.0, theta), -np.inf))
            theta_min = 1e-4 * max(1.0, theta)

        def acceptable(trial: np.ndarray, alpha: float) -> tuple[bool, bool, np.ndarray]:
            """(accepted, an f-type step that leaves the filter alone, g at the trial)."""
            f_try, g_try = nlp.values(x + trial)
            theta_try = nlp.violation(g_try).sum()
            if any(theta_try >= (1 - 1e-5) * t and f_try >= fj - 1e-5 * t for t, fj in filter_):
                return False, False, g_try
            if slope < 0 and alpha * (-slope) ** 2.3 > theta**1.1 and theta <= theta_min:
                return f_try <= f + 1e-4 * alpha * slope, True, g_try
            return theta_try <= (1 - 1e-5) * theta or f_try <= f - 1e-5 * theta, False, g_try

        alpha = 1.0
        ok, f_type, g_trial = acceptable(d, alpha)
        if not ok:  # second-order correction
            qp.update(**bounds(g_trial - J @ d))
            with captured_stderr():  # OSQP prints when a KKT matrix is not quasi-definite (handled)
                correction = qp.solve(raise_error=False)
            if _usable(correction):
                ok, f_type, _ = acceptable(correction.x, alpha)
                if ok:
                    d, y = correction.x, correction.y
        while not ok and alpha > 1e-4:
            alpha *= 0.5
            ok, f_type, _ = acceptable(alpha * d, alpha)
        if not ok:  # no acceptable point along this step: a shorter, more regularised one
            if proximal >= 1e4:
                status = "failed"
                break
            proximal = min(1e4, 10.0 * proximal)
            continue
        if not f_type:
            filter_.append((theta, f))
        x = np.clip(x + alpha * d, nlp.lbx, nlp.ubx)
        lam_g += alpha * (y[:m] - lam_g)
        lam_x += alpha * (y[m:] - lam_x)
        proximal = max(1e-10, proximal / 4.0) if alpha == 1.0 else min(1e4, proximal * 4.0)
        f, grad, g, J = nlp.evaluate(x)
        H = nlp.hessian(x, lam_g)
    return Result(status, x, f, g, lam_x, lam_g, iteration, time.perf_counter() - start)
