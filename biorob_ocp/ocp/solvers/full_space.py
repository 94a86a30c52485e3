"""The OCP as one NLP over the whole decision vector (IPOPT's and SQP's layout), with the
dynamics rows differentiated by the compiled stage derivatives.

``min f(w)  s.t.  lbg <= g(w) <= ubg,  lbx <= w <= ubx`` with ``g = (dynamics, path constraints)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..constraints import stacked
from ..dynamics import stage_derivatives
from ..problem import OCP, Solution, SolveStatus
from ..transcription import Transcription

DYNAMICS = "dynamics (continuity and link residual)"


@dataclass(frozen=True)
class FullSpaceNLP:
    """``w``, ``f``, ``g`` (MX), the Functions ``jac_g(x, p) -> (g, J)`` and
    ``hess_lag(x, p, lam_f, lam_g) -> triu(H)``, bounds, and the named row blocks of g."""

    w: ca.MX
    f: ca.MX
    g: ca.MX
    jac_g: ca.Function
    hess_lag: ca.Function
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    blocks: tuple[tuple[str, int], ...]     # (name, rows), in the order of g

    @staticmethod
    def of(problem: OCP) -> FullSpaceNLP:
        tr = problem.transcription
        w, f = tr.variables(), problem.objective.total(tr)
        rest = stacked(tr, problem.constraints)
        g_rest = ca.vertcat(*[g for _, g, _, _ in rest])
        g, jac_g, hess_lag = derivative_functions(tr, w, f, g_rest)
        rows = g.shape[0] - g_rest.shape[0]
        lbg = np.concatenate([np.zeros(rows), *[lo for _, _, lo, _ in rest]])
        ubg = np.concatenate([np.zeros(rows), *[hi for _, _, _, hi in rest]])
        lbx, ubx = problem.bounds.flat(tr)
        blocks = ((DYNAMICS, rows), *[(name, g_.shape[0]) for name, g_, _, _ in rest])
        return FullSpaceNLP(w, f, g, jac_g, hess_lag, lbx, ubx, lbg, ubg, blocks)

    def worst(self, g: np.ndarray) -> tuple[str, float]:
        """The block with the largest violation at constraint values g, and that violation."""
        violation = np.maximum(self.lbg - g, g - self.ubg)
        worst, offset = ("none", 0.0), 0
        for name, rows in self.blocks:
            block = violation[offset:offset + rows].max(initial=-np.inf)
            if block > worst[1]:
                worst = (name, float(block))
            offset += rows
        return worst

    def solution(self, tr: Transcription, status: SolveStatus, w: np.ndarray, g: np.ndarray, f: float,
                 iterations: int, solve_time: float, build_time: float, multipliers) -> Solution:
        name, violation = self.worst(g)
        return Solution(status, tr.unpack(w), float(np.squeeze(f)), iterations, solve_time, build_time, name,
                        violation, tr.phases, multipliers)


def _scatter(shape, rows, cols, weights, sources: np.ndarray, count: int):
    """A constant map from ``count`` source values to the nonzeros of a sparse matrix: entry e at
    (rows[e], cols[e]) gets ``weights[e] * source[sources[e]]``; entries that meet add up.
    Returns the matrix's sparsity and the (nnz x count) map."""
    sparsity = ca.Sparsity.triplet(shape[0], shape[1], rows.tolist(), cols.tolist())
    nz_rows, nz_cols = (np.array(v) for v in sparsity.get_triplet())  # column-major order
    targets = np.searchsorted(nz_cols * shape[0] + nz_rows, cols * shape[0] + rows).tolist()
    gather = ca.DM(ca.Sparsity.triplet(sparsity.nnz(), count, targets, sources.tolist()), weights)
    return sparsity, gather


def derivative_functions(tr: Transcription, w: ca.MX, f: ca.MX, g_rest: ca.MX) -> tuple[ca.MX, ca.Function, ca.Function]:
    """``g`` and the Functions ``jac_g(x, p) -> (g, J)`` and ``hess_lag(x, p, lam_f, lam_g) -> triu(H)``
    for the NLP whose constraints are ``(dynamics, g_rest)``.

    The dynamics rows (the bulk of the problem) take their derivatives from the compiled
    :class:`~..dynamics.StageDerivatives`, scattered into the NLP by constant sparse maps (chain
    rule through ``z_k = (x_k, u_k, a_k, T_p / N_p)``); the remaining constraints and the
    objective are differentiated by CasADi.
    """
    d = stage_derivatives(tr.robot, tr.substeps)
    N, nw, nx = tr.intervals, w.shape[0], 4 * tr.robot.n
    index, scale = tr.stage_indices()
    next_state = tr.unpack(np.arange(nw)).X[:, 1:].T        # (N, nx): where x_k+1 sits in w
    Z = ca.vertcat(tr.X[:, :-1], tr.U, tr.A, tr.interval_lengths())
    payload = ca.DM(tr.payloads()).T
    g_dyn = tr.dynamics()
    rows_dyn = N * d.size_c

    # Jacobian: stage entries, then -1 for x_k+1 in the continuity rows
    jr, jc = (np.array(v) for v in d.jacobian_sparsity.get_triplet())
    k = np.repeat(np.arange(N), len(jr))
    rows = np.concatenate([k * d.size_c + np.tile(jr, N), (np.arange(N)[:, None] * d.size_c + np.arange(nx)).ravel()])
    cols = np.concatenate([index[k, np.tile(jc, N)], next_state.ravel().astype(int)])
    weights = np.concatenate([scale[k, np.tile(jc, N)], -np.ones(N * nx)])
    stage_count = N * len(jr)
    sources = np.concatenate([np.arange(stage_count), np.full(N * nx, stage_count)])
    sparsity, gather = _scatter((rows_dyn, nw), rows, cols, weights, sources, stage_count + 1)
    stage_jac = d.jacobian.map(N)(Z, payload)
    J_dyn = ca.MX(sparsity, ca.mtimes(gather, ca.vertcat(stage_jac.nz[:], 1)))
    p, lam_f, lam_g = ca.MX.sym("p", 0), ca.MX.sym("lam_f"), ca.MX.sym("lam_g", rows_dyn + g_rest.shape[0])
    g = ca.vertcat(g_dyn, g_rest)
    J = ca.vertcat(J_dyn, ca.jacobian(g_rest, w))
    jac_g = ca.Function("nlp_jac_g", [w, p], [g, J], ["x", "p"], ["g", "jac_g_x"])

    # Hessian of the Lagrangian: stage blocks (upper triangle in w), plus the rest by AD
    hr, hc = (np.array(v) for v in d.hessian_sparsity.get_triplet())
    k = np.repeat(np.arange(N), len(hr))
    a, b = index[k, np.tile(hr, N)], index[k, np.tile(hc, N)]
    weights = scale[k, np.tile(hr, N)] * scale[k, np.tile(hc, N)]
    h_sparsity, h_gather = _scatter((nw, nw), np.minimum(a, b), np.maximum(a, b), weights,
                                    np.arange(N * len(hr)), N * len(hr))
    stage_hess = d.hessian.map(N)(Z, payload, ca.reshape(lam_g[:rows_dyn], d.size_c, N))
    H_dyn = ca.MX(h_sparsity, ca.mtimes(h_gather, stage_hess.nz[:]))
    rest = lam_f * f + ca.dot(lam_g[rows_dyn:], g_rest)
    H = H_dyn + ca.triu(ca.hessian(rest, w)[0])
    hess_lag = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    return g, jac_g, hess_lag
