"""FATROP on the OCP in a stage-wise layout (CasADi Opti), from the same constraint blocks,
bounds and stage costs as the full-space solvers.

FATROP exploits the optimal-control structure only when every constraint involves one stage (and
the next state, for the gap). So the per-stage state is ``s_k = (x_k, h_prev, u_prev)`` and the
control ``v_k = (u_k, a_k, h_k)``: the interval length and the previous torque travel in the
state, which keeps "equal steps within a phase", the torque-rate cost and the end-of-interval
constraints stage-local. FATROP takes no user Hessian: CasADi differentiates the problem, whose
every stage calls the compiled stage (:func:`~..dynamics.compiled_stage`, its derivatives in the
same library), so only the small per-stage bounds and costs run in CasADi's virtual machine.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from biorob_ocp.ocp.constraints import TorqueAt
from biorob_ocp.ocp.dynamics import compiled_stage
from biorob_ocp.ocp.problem import OCP, Solution, SolveStatus
from biorob_ocp.ocp.solvers.options import SolverOptions
from biorob_ocp.ocp.transcription import Values


def _bounded(opti: ca.Opti, expression, lower: np.ndarray, upper: np.ndarray) -> None:
    """Rows with equal bounds as equalities, finite ranges as inequalities, free rows dropped."""
    lower, upper = np.broadcast_to(lower, (expression.shape[0],)), np.broadcast_to(upper, (expression.shape[0],))
    equal = np.flatnonzero(lower == upper)
    ranged = np.flatnonzero((lower != upper) & (np.isfinite(lower) | np.isfinite(upper)))
    if equal.size:
        opti.subject_to(expression[equal.tolist()] == lower[equal])
    if ranged.size:
        opti.subject_to(opti.bounded(lower[ranged], expression[ranged.tolist()], upper[ranged]))


def solve_fatrop(
    problem: OCP, guess: np.ndarray, options: SolverOptions, multipliers: tuple[np.ndarray, np.ndarray] | None = None
) -> Solution:
    """Solve from ``guess`` (the transcription's layout; multipliers are not used)."""
    start = time.perf_counter()
    tr, bounds, objective = problem.transcription, problem.bounds, problem.objective
    n, N = tr.robot.n, tr.intervals
    stage = compiled_stage(tr.robot, tr.substeps)
    owner, counts = tr.phase_of_interval(), np.array([p.intervals for p in tr.phases])
    first = set(tr.first_intervals().tolist())
    at_node = {k: [] for k in range(N + 1)}
    for block in problem.constraints:
        for k in block.nodes:
            at_node[k].append(block)
    lo, hi = bounds.lower, bounds.upper
    opti = ca.Opti()
    xs, us, as_, hs = [], [], [], []
    cost = 0
    x = opti.variable(4 * n)
    h_prev, u_prev = opti.variable(), opti.variable(n)
    for k in range(N + 1):
        if k < N:
            u, a, h = opti.variable(n), opti.variable(tr.accelerations_per_interval), opti.variable()
            x_next, h_next, u_next = opti.variable(4 * n), opti.variable(), opti.variable(n)
            x_end, residual = stage(x, u, a, h, tr.phases[owner[k]].payload)
            opti.subject_to(x_next == x_end)  # gap-closing first
            opti.subject_to(h_next == h)
            opti.subject_to(u_next == u)
            opti.subject_to(residual == 0)
            if k not in first:
                opti.subject_to(h == h_prev)
            p = owner[k]
            _bounded(opti, h, np.array([lo.T[p] / counts[p]]), np.array([hi.T[p] / counts[p]]))
            _bounded(opti, u, lo.U[:, k], hi.U[:, k])
            cost = cost + objective.stage_cost(h, u, u_prev if k > 0 else None)
        _bounded(opti, x, lo.X[:, k], hi.X[:, k])
        for block in at_node[k]:
            torque = {TorqueAt.START: u if k < N else None, TorqueAt.END: u_prev, TorqueAt.NONE: ca.DM.zeros(n)}[
                block.torque
            ]
            _bounded(opti, block.g(x, torque), block.lower, block.upper)
        xs.append(x)
        if k < N:
            us.append(u), as_.append(a), hs.append(h)
            x, h_prev, u_prev = x_next, h_next, u_next
    opti.minimize(cost)
    start_values = tr.unpack(guess)
    for k in range(N + 1):  # the states as guessed (clipping them into their bounds slows FATROP down, measured)
        opti.set_initial(xs[k], start_values.X[:, k])
        if k < N:
            opti.set_initial(us[k], np.clip(start_values.U[:, k], lo.U[:, k], hi.U[:, k]))
            opti.set_initial(as_[k], start_values.A[:, k])
            opti.set_initial(hs[k], start_values.T[owner[k]] / counts[owner[k]])
    # not expanded: the compiled stage stays one call per stage (expanded, every derivative of the
    # whole problem ran in the virtual machine: 3.6x slower on the 200-interval move, measured)
    opti.solver(
        "fatrop",
        {
            "structure_detection": "auto",
            "expand": False,
            "print_time": False,
            "fatrop.print_level": 0,
            "fatrop.max_iter": options.max_iterations,
            "fatrop.tol": options.tolerance,
        },
    )
    setup = time.perf_counter() - start
    start = time.perf_counter()
    try:
        answer = opti.solve()
        status, value, stats = SolveStatus.OPTIMAL, answer.value, answer.stats()
    except RuntimeError:
        status, value, stats = SolveStatus.FAILED, opti.debug.value, opti.stats()
    elapsed = time.perf_counter() - start
    # Opti builds the solver inside solve(): CasADi's own timer separates the solver's run
    solve_time = float(stats.get("t_wall_total", elapsed))
    X = np.column_stack([np.asarray(value(v)).ravel() for v in xs])
    U = np.column_stack([np.asarray(value(v)).ravel() for v in us])
    A = np.column_stack([np.asarray(value(v)).ravel() for v in as_])
    h = np.array([float(value(v)) for v in hs])
    values = Values(h[tr.first_intervals()] * counts, X, U, A)
    worst = "" if status is SolveStatus.OPTIMAL else f"FATROP stopped (return status {stats.get('return_status', '?')})"
    return Solution(
        status,
        values,
        float(value(cost)),
        int(stats.get("iter_count", -1)),
        solve_time,
        setup + elapsed - solve_time,
        worst,
        0.0,
        tr.phases,
    )
