"""The same multiple-shooting problem in FATROP's stage-wise layout (CasADi Opti).

FATROP exploits the optimal-control structure, but only when every constraint involves one
stage (and the next state, for the gap). So the per-stage state is ``s_k = (x_k, h_prev, u_prev)``
and the control ``v_k = (u_k, a_k, h_k)``: the interval length and the previous torque travel in
the state, which keeps "equal steps within a phase", the torque-rate cost and the end-of-interval
voltage stage-local.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from . import ocp


def solve_fatrop(tr: ocp.Transcription, spec, x_start, x_end, guess: np.ndarray, max_iterations: int,
                 tolerance: float, margin: float) -> ocp.Solution:
    """Solve a move given as a :class:`~biorob_ocp.ocp.Transcription` (its phases and sizes) and
    ``spec``: the per-node path constraints (``spec.node_constraints(k, q) -> [(name, g, lo, hi)]``) and
    the torque-rate weight (``spec.rate_weight``). The min-time objective; ``guess`` in the IPOPT
    layout of :meth:`~biorob_ocp.ocp.Transcription.variables`. The derivatives are CasADi's (FATROP
    takes no user Hessian), evaluated in CasADi's virtual machine."""
    start = time.perf_counter()
    robot, n, N = tr.robot, tr.robot.n, tr.intervals
    stage = ocp.lifted_rk4_stage(robot, tr.substeps)
    na = 4 * n * tr.substeps
    owner = tr.phase_of_interval()
    counts = np.array([p.intervals for p in tr.phases])
    first = set(np.concatenate([[0], np.cumsum(counts)[:-1]]).tolist())
    drive = ocp.DriveLimits.of(robot, margin)
    u_max, speed, ohm, emf, volts = drive.torque, drive.rate, drive.ohm, drive.emf, drive.voltage
    coupled = np.eye(n) + robot.coupling
    opti = ca.Opti()
    xs, us, as_, hs = [], [], [], []
    objective = 0
    x = opti.variable(4 * n)
    h_prev, u_prev = opti.variable(), opti.variable(n)
    for k in range(N + 1):
        if k < N:
            u, a, h = opti.variable(n), opti.variable(na), opti.variable()
            x_next, h_next, up_next = opti.variable(4 * n), opti.variable(), opti.variable(n)
            x_end_k, residual = stage(x, u, a, h, tr.phases[owner[k]].payload)
            opti.subject_to(x_next == x_end_k)          # gap-closing first
            opti.subject_to(h_next == h)
            opti.subject_to(up_next == u)
            if k == 0:
                opti.subject_to(x == x_start)
            opti.subject_to(residual == 0)
            if k not in first:
                opti.subject_to(h == h_prev)
            p = tr.phases[owner[k]]
            opti.subject_to(opti.bounded(p.duration_bounds[0] / p.intervals, h, p.duration_bounds[1] / p.intervals))
            opti.subject_to(opti.bounded(-u_max, u, u_max))
            opti.subject_to(opti.bounded(-volts, ohm * u + emf * x[3 * n:], volts))
            objective += h
            if k > 0:
                objective += spec.rate_weight * ca.sumsqr(u - u_prev)
        if k > 0:
            opti.subject_to(opti.bounded(-volts, ohm * u_prev + emf * x[3 * n:], volts))
        q = x[:n]
        opti.subject_to(opti.bounded(robot.q_lower, q, robot.q_upper))
        opti.subject_to(opti.bounded(-speed, x[3 * n:], speed))
        opti.subject_to(opti.bounded(-robot.max_deflection, x[2 * n:3 * n] - coupled @ q, robot.max_deflection))
        for _, g, lo, hi in spec.node_constraints(k, q):
            opti.subject_to(opti.bounded(lo, g, hi) if np.any(np.asarray(lo) != np.asarray(hi)) else g == lo)
        if k == N:
            opti.subject_to(x == x_end)
        xs.append(x)
        if k < N:
            us.append(u), as_.append(a), hs.append(h)
            x, h_prev, u_prev = x_next, h_next, up_next
    opti.minimize(objective)
    # initial guess from the IPOPT-layout vector
    P = len(tr.phases)
    T0 = guess[:P]
    X0 = guess[P:P + 4 * n * (N + 1)].reshape(4 * n, N + 1, order="F")
    U0 = guess[P + 4 * n * (N + 1):P + 4 * n * (N + 1) + n * N].reshape(n, N, order="F")
    A0 = guess[P + 4 * n * (N + 1) + n * N:].reshape(na, N, order="F")
    for k in range(N + 1):
        opti.set_initial(xs[k], X0[:, k])
        if k < N:
            opti.set_initial(us[k], np.clip(U0[:, k], -u_max, u_max))
            opti.set_initial(as_[k], A0[:, k])
            opti.set_initial(hs[k], T0[owner[k]] / counts[owner[k]])
    opti.solver("fatrop", {"structure_detection": "auto", "expand": True, "print_time": False,
                           "fatrop.print_level": 0, "fatrop.max_iter": max_iterations, "fatrop.tol": tolerance})
    build = time.perf_counter() - start
    start = time.perf_counter()
    try:
        sol = opti.solve()
        status = ocp.SolveStatus.OPTIMAL
        value = sol.value
        stats = sol.stats()
    except RuntimeError:
        status = ocp.SolveStatus.FAILED
        value = opti.debug.value
        stats = opti.stats()
    solve_time = time.perf_counter() - start
    X = np.column_stack([np.asarray(value(v)).ravel() for v in xs])
    U = np.column_stack([np.asarray(value(v)).ravel() for v in us])
    A = np.column_stack([np.asarray(value(v)).ravel() for v in as_])
    h = np.array([float(value(v)) for v in hs])
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    T = h[starts] * counts
    empty = (np.zeros(0), np.zeros(0))
    return ocp.Solution(status, T, X, U, A, float(value(objective)), int(stats.get("iter_count", -1)), solve_time,
                        build, "" if status is ocp.SolveStatus.OPTIMAL else stats.get("return_status", "failed"),
                        0.0, empty, tr.phases)
