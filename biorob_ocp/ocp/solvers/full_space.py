"""The OCP as one NLP over the whole decision vector (IPOPT's and SQP's layout), with the
dynamics and the path constraints evaluated and differentiated by compiled stage functions.

``min f(w)  s.t.  lbg <= g(w) <= ubg,  lbx <= w <= ubx`` with ``g = (dynamics, path constraints)``.

The functions (``f``, ``g`` and their derivatives, :class:`NLPFunctions`) depend on the problem's
structure only, not on its bounds: a problem of a structure met before (a re-plan after a
waypoint moved, another drive margin) reuses them, and the solver built on them, instead of
differentiating again (:func:`nlp_functions`).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from biorob_ocp.ocp.constraints import StageGroup, path_groups
from biorob_ocp.ocp.dynamics import stage_derivatives
from biorob_ocp.ocp.problem import OCP, Solution, SolveStatus
from biorob_ocp.ocp.transcription import Transcription

DYNAMICS = "dynamics (continuity and link residual)"
KEPT_STRUCTURES = 8  # NLPs kept for re-use in a process (the default task has 3 moves)


@dataclass(frozen=True, eq=False)
class NLPFunctions:
    """``w``, ``f``, ``g`` (MX), the Functions ``jac_g(x, p) -> (g, J)`` and ``hess_lag(x, p, lam_f,
    lam_g) -> triu(H)``, and the named row blocks of g: what problems of one structure share; and
    the solvers built on them, by their settings (they live as long as the functions); the stage
    ``groups`` and remaining rows ``g_rest`` they were built from (the groups' bounds are those of
    the first problem of the structure)."""

    w: ca.MX
    f: ca.MX
    g: ca.MX
    jac_g: ca.Function
    hess_lag: ca.Function
    blocks: tuple[tuple[str, int], ...]  # (name, rows), in the order of g
    groups: tuple[StageGroup, ...] = field(repr=False)
    g_rest: ca.MX = field(repr=False)
    solvers: dict = field(default_factory=dict, repr=False)

    @cached_property
    def g_symbolic(self) -> ca.MX:
        """g through the stage groups' SX values, for CasADi to differentiate itself
        (:class:`~.options.SolverOptions` ``compiled_derivatives=False``, a benchmark's baseline);
        built on first use (12 ms of the default task's 110 ms NLP build, measured)."""
        return ca.vertcat(*[_group_rows(self.w, grp, grp.derivatives.symbolic)[2] for grp in self.groups], self.g_rest)


@dataclass(frozen=True)
class FullSpaceNLP:
    """A problem's :class:`NLPFunctions` and its bounds."""

    functions: NLPFunctions
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray

    @staticmethod
    def of(problem: OCP) -> FullSpaceNLP:
        tr = problem.transcription
        rest = list(problem.coupled)
        groups = [nominal_dynamics(tr), *path_groups(tr, problem.constraints), *problem.groups]
        lbg = np.concatenate([*[grp.lower for grp in groups], *[lo for _, _, lo, _ in rest]])
        ubg = np.concatenate([*[grp.upper for grp in groups], *[hi for _, _, _, hi in rest]])
        lbx, ubx = problem.bounds.flat(tr)
        return FullSpaceNLP(nlp_functions(problem, groups, rest), lbx, ubx, lbg, ubg)

    def worst(self, g: np.ndarray) -> tuple[str, float]:
        """The block with the largest violation at constraint values g, and that violation."""
        violation = np.maximum(self.lbg - g, g - self.ubg)
        worst, offset = ("none", 0.0), 0
        for name, rows in self.functions.blocks:
            block = violation[offset : offset + rows].max(initial=-np.inf)
            if block > worst[1]:
                worst = (name, float(block))
            offset += rows
        return worst

    def solution(
        self,
        tr: Transcription,
        status: SolveStatus,
        w: np.ndarray,
        g: np.ndarray,
        f: float,
        iterations: int,
        solve_time: float,
        build_time: float,
        multipliers,
    ) -> Solution:
        name, violation = self.worst(g)
        return Solution(
            status,
            tr.unpack(w),
            float(np.squeeze(f)),
            iterations,
            solve_time,
            build_time,
            name,
            violation,
            tr.phases,
            multipliers,
        )


def structure(problem: OCP) -> tuple | None:
    """What a problem's NLP functions depend on besides its bounds: the dynamics (the compiled
    stage), each phase's intervals and payload, each path constraint's function, nodes and torque,
    and the objective. None for a problem with stage groups or coupled constraints (a multi-model
    problem: its expressions carry its models' gains), which is built afresh."""
    if problem.groups or problem.coupled:
        return None
    tr = problem.transcription
    return (
        stage_derivatives(tr.robot, tr.substeps).key,
        tuple((p.intervals, p.payload) for p in tr.phases),
        tuple((c.name, c.g.serialize(), c.nodes, c.torque) for c in problem.constraints),
        problem.objective.structure(),
    )


_KEPT: OrderedDict[tuple, NLPFunctions] = OrderedDict()


def nlp_functions(problem: OCP, groups: list[StageGroup], rest) -> NLPFunctions:
    """The NLP functions of ``problem`` (its stage ``groups`` and remaining constraint rows
    ``rest``): those of an earlier problem of the same :func:`structure` if one of the last
    ``KEPT_STRUCTURES`` had it, else built (and kept)."""
    key = structure(problem)
    if key is not None and key in _KEPT:
        _KEPT.move_to_end(key)
        return _KEPT[key]
    tr = problem.transcription
    w, f = tr.variables(), problem.objective.total(tr)
    g_rest = ca.vertcat(*[g for _, g, _, _ in rest])
    g, jac_g, hess_lag = derivative_functions(w, f, g_rest, groups)
    blocks = (*[(grp.name, grp.lower.size) for grp in groups], *[(name, g_.shape[0]) for name, g_, _, _ in rest])
    functions = NLPFunctions(w, f, g, jac_g, hess_lag, blocks, tuple(groups), g_rest)
    if key is not None:
        _KEPT[key] = functions
        if len(_KEPT) > KEPT_STRUCTURES:
            _KEPT.popitem(last=False)
    return functions


def _scatter(shape, rows, cols, weights, sources: np.ndarray, count: int):
    """A constant map from ``count`` source values to the nonzeros of a sparse matrix: entry e at
    (rows[e], cols[e]) gets ``weights[e] * source[sources[e]]``; entries that meet add up.
    Returns the matrix's sparsity and the (nnz x count) map."""
    sparsity = ca.Sparsity.triplet(shape[0], shape[1], rows.tolist(), cols.tolist())
    nz_rows, nz_cols = (np.array(v) for v in sparsity.get_triplet())  # column-major order
    targets = np.searchsorted(nz_cols * shape[0] + nz_rows, cols * shape[0] + rows).tolist()
    gather = ca.DM(ca.Sparsity.triplet(sparsity.nnz(), count, targets, sources.tolist()), weights)
    return sparsity, gather


def nominal_dynamics(tr: Transcription) -> StageGroup:
    """The nominal dynamics rows: per interval ``(x_next - x_k+1, residual) = 0`` of the lifted stage."""
    d = stage_derivatives(tr.robot, tr.substeps)
    index, scale = tr.stage_indices()
    next_state = tr.unpack(np.arange(tr.variables().shape[0])).X[:, 1:].T.astype(int)
    rows = tr.intervals * d.size_c
    return StageGroup(DYNAMICS, d, index, scale, next_state, tr.payloads()[:, None], np.zeros(rows), np.zeros(rows))


def _group_rows(w: ca.MX, group: StageGroup, value: ca.Function):
    """Each interval's z and p, and the group's rows ``c(z, p) - w[next]`` (MX) with c = ``value``."""
    d, N = group.derivatives, group.index.shape[0]
    Z = _gather(w, group.index, group.scale)
    P = ca.DM(group.params.T)
    values = value.map(N)(Z, P)
    if group.next is not None:
        m = group.next.shape[1]
        shift = ca.vertcat(_gather(w, group.next, np.ones(group.next.shape)), ca.DM.zeros(d.size_c - m, N))
        values = values - shift
    return Z, P, ca.vec(values)


def _gather(w: ca.MX, index: np.ndarray, scale: np.ndarray) -> ca.MX:
    """The matrix (size of z, N) of ``scale * w[index]``, as one constant sparse map of w."""
    N, nz = index.shape
    selection = ca.DM.triplet(
        np.arange(N * nz).tolist(), index.ravel().astype(int).tolist(), scale.ravel().tolist(), N * nz, w.shape[0]
    )
    return ca.reshape(ca.mtimes(selection, w), nz, N)


def derivative_functions(
    w: ca.MX, f: ca.MX, g_rest: ca.MX, groups: list[StageGroup]
) -> tuple[ca.MX, ca.Function, ca.Function]:
    """``g`` and the Functions ``jac_g(x, p) -> (g, J)`` and ``hess_lag(x, p, lam_f, lam_g) -> triu(H)``
    for the NLP whose constraints are ``(groups' rows, g_rest)``.

    The groups' rows (the dynamics and the path constraints: all but a multi-model problem's
    coupled rows) take their values and derivatives from compiled
    :class:`~..dynamics.StageDerivatives`, scattered into the NLP by constant sparse maps (chain
    rule through each interval's ``z``); the remaining constraints and the objective are
    differentiated by CasADi.
    """
    nw = w.shape[0]
    rows_all = sum(grp.index.shape[0] * grp.derivatives.size_c for grp in groups)
    p, lam_f, lam_g = ca.MX.sym("p", 0), ca.MX.sym("lam_f"), ca.MX.sym("lam_g", rows_all + g_rest.shape[0])
    g_parts, J_parts, H, offset = [], [], 0, 0
    for group in groups:
        d, index, scale = group.derivatives, group.index, group.scale
        N = index.shape[0]
        Z, P, values = _group_rows(w, group, d.value)
        rows_group = N * d.size_c
        # Jacobian: stage entries, then -1 for the continuity targets
        jr, jc = (np.array(v) for v in d.jacobian_sparsity.get_triplet())
        k = np.repeat(np.arange(N), len(jr))
        rows, cols = k * d.size_c + np.tile(jr, N), index[k, np.tile(jc, N)]
        weights = scale[k, np.tile(jc, N)]
        stage_count = N * len(jr)
        sources = np.arange(stage_count)
        if group.next is not None:
            m = group.next.shape[1]
            rows = np.concatenate([rows, (np.arange(N)[:, None] * d.size_c + np.arange(m)).ravel()])
            cols = np.concatenate([cols, group.next.ravel()])
            weights = np.concatenate([weights, -np.ones(N * m)])
            sources = np.concatenate([sources, np.full(N * m, stage_count)])
        sparsity, gather = _scatter((rows_group, nw), rows, cols, weights, sources, stage_count + 1)
        J_parts.append(ca.MX(sparsity, ca.mtimes(gather, ca.vertcat(ca.vec(d.jacobian.map(N)(Z, P).nz[:]), 1))))
        g_parts.append(values)
        # Hessian of the Lagrangian: stage blocks (upper triangle in w); none for linear rows
        hr, hc = (np.array(v, dtype=int) for v in d.hessian_sparsity.get_triplet())
        if hr.size:
            k = np.repeat(np.arange(N), len(hr))
            a, b = index[k, np.tile(hr, N)], index[k, np.tile(hc, N)]
            h_weights = scale[k, np.tile(hr, N)] * scale[k, np.tile(hc, N)]
            h_sparsity, h_gather = _scatter(
                (nw, nw), np.minimum(a, b), np.maximum(a, b), h_weights, np.arange(N * len(hr)), N * len(hr)
            )
            stage_hess = d.hessian.map(N)(Z, P, ca.reshape(lam_g[offset : offset + rows_group], d.size_c, N))
            H = H + ca.MX(h_sparsity, ca.mtimes(h_gather, ca.vec(stage_hess.nz[:])))
        offset += rows_group
    g = ca.vertcat(*g_parts, g_rest)
    J = ca.vertcat(*J_parts, ca.jacobian(g_rest, w))
    jac_g = ca.Function("nlp_jac_g", [w, p], [g, J], ["x", "p"], ["g", "jac_g_x"])
    rest = lam_f * f + ca.dot(lam_g[rows_all:], g_rest)
    H = H + ca.triu(ca.hessian(rest, w)[0])
    hess_lag = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    return g, jac_g, hess_lag
