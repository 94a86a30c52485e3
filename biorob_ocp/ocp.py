"""Building blocks of multiple-shooting optimal control problems on the elastic-joint model.

Small pieces that follow the transcription, composed by ``problems/``:

- :func:`lifted_rk4_stage`: one shooting interval, RK4 with substeps, the link accelerations at the
  RK stages lifted to decision variables with the inverse-dynamics residual
  ``RNEA(q, dq, A) + D dq - (I + P)^T tau_e = 0`` (no mass-matrix inverse anywhere);
- :class:`Phase` and :class:`Transcription`: decision variables of a sequence of phases with their
  own (free or fixed) durations, continuity and residual constraints;
- constraint builders: drive limits (torque, current, voltage, motor speed), spring deflection
  (task constraints such as corridors are the problem's: ``Transcription.add``);
- :func:`solve`: IPOPT, or SQP with OSQP (:mod:`biorob_ocp.sqp`), on the compiled derivatives,
  with a status Enum.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import Enum
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy import sparse

from . import sqp
from .model import RobotModel
from .symbolic import rk4


class SolveStatus(Enum):
    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    MAX_ITERATIONS = "max_iterations"
    INACCURATE = "inaccurate"   # solved, but the fine re-integration leaves the nodes
    FAILED = "failed"


# ----------------------------------------------------------------------------- dynamics
@lru_cache(maxsize=8)
def lifted_rk4_stage(robot: RobotModel, substeps: int) -> ca.Function:
    """``(x, u, a, h, payload) -> (x_next, residual)`` for one interval of length h [s].

    ``a`` holds the link accelerations at the 4 RK stages of each substep, shape (4 n substeps,);
    ``residual`` (same shape) is zero when they satisfy the link dynamics. The motor side is
    explicit: ``ddtheta = (u - D_m dtheta - tau_e) / I_m``.
    """
    n, sym = robot.n, robot.symbolic
    x, u = ca.SX.sym("x", 4 * n), ca.SX.sym("u", n)
    a = ca.SX.sym("a", 4 * n * substeps)
    h, payload = ca.SX.sym("h"), ca.SX.sym("payload")
    coupling = ca.DM(robot.coupling)
    friction, motor_inertia, motor_damping = (ca.DM(v) for v in (robot.joint_friction, robot.motor_inertia,
                                                                robot.motor_damping))
    residuals = []

    def derivative(state, accel):
        q, dq, th, dth = state[:n], state[n:2 * n], state[2 * n:3 * n], state[3 * n:]
        tau_e = sym.spring_torque(th - q - coupling @ q)
        residuals.append(sym.rnea(q, dq, accel, payload) + friction * dq - tau_e - coupling.T @ tau_e)
        return ca.vertcat(dq, accel, dth, (u - motor_damping * dth - tau_e) / motor_inertia)

    step = h / substeps
    state = x
    for s in range(substeps):
        stage = [a[(4 * s + i) * n:(4 * s + i + 1) * n] for i in range(4)]
        k1 = derivative(state, stage[0])
        k2 = derivative(state + 0.5 * step * k1, stage[1])
        k3 = derivative(state + 0.5 * step * k2, stage[2])
        k4 = derivative(state + step * k3, stage[3])
        state = state + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("lifted_rk4_stage", [x, u, a, h, payload], [state, ca.vertcat(*residuals)],
                       ["x", "u", "a", "h", "payload"], ["x_next", "residual"])


@dataclass(frozen=True)
class StageDerivatives:
    """Compiled first and second derivatives of one lifted RK4 interval.

    ``z = (x, u, a, h)``; ``c(z) = (x_next, residual)``. ``jacobian(z, payload) -> dc/dz`` and
    ``hessian(z, payload, lam) -> triu(d^2 (lam . c) / dz^2)``, C code compiled once and cached
    on disk (:mod:`biorob_ocp.compile`); the sparsity patterns are those of the outputs.
    """

    jacobian: ca.Function
    hessian: ca.Function
    jacobian_sparsity: ca.Sparsity
    hessian_sparsity: ca.Sparsity
    size_c: int


@lru_cache(maxsize=8)
def stage_derivatives(robot: RobotModel, substeps: int) -> StageDerivatives:
    from .compile import compiled

    stage = lifted_rk4_stage(robot, substeps)
    n = robot.n
    sizes = [4 * n, n, 4 * n * substeps, 1]
    z, payload = ca.SX.sym("z", sum(sizes)), ca.SX.sym("payload")
    parts = ca.vertsplit(z, np.cumsum([0, *sizes]).tolist())
    c = ca.vertcat(*stage(*parts, payload))
    lam = ca.SX.sym("lam", c.shape[0])
    jac = ca.jacobian(c, z)
    hess = ca.triu(ca.hessian(ca.dot(lam, c), z)[0])
    return StageDerivatives(compiled(ca.Function("stage_jacobian", [z, payload], [jac])),
                            compiled(ca.Function("stage_hessian", [z, payload, lam], [hess])),
                            jac.sparsity(), hess.sparsity(), c.shape[0])


@lru_cache(maxsize=8)
def rk4_integrator(robot: RobotModel, substeps: int) -> ca.Function:
    """``(x, u, h, payload) -> x_next``: plain RK4 on the explicit ODE (verification, output)."""
    n = robot.n
    x, u, h, payload = ca.SX.sym("x", 4 * n), ca.SX.sym("u", n), ca.SX.sym("h"), ca.SX.sym("payload")
    ode, zero = robot.symbolic.ode, ca.DM.zeros(n)
    state = rk4(lambda s: ode(s, u, zero, payload), x, h, substeps)
    return ca.Function("rk4", [x, u, h, payload], [state], ["x", "u", "h", "payload"], ["x_next"])


# ----------------------------------------------------------------------------- transcription
@dataclass(frozen=True)
class Phase:
    """A phase of a move: its intervals, payload [kg] and duration bounds [s] (equal: fixed)."""

    name: str
    intervals: int
    payload: float
    duration_bounds: tuple[float, float]


@dataclass
class Constraint:
    """A named block of constraints ``lower <= g <= upper`` (MX), with per-row labels."""

    name: str
    g: ca.MX
    lower: np.ndarray
    upper: np.ndarray


@dataclass
class Transcription:
    """Decision variables of a multiple-shooting transcription over consecutive phases.

    ``X`` (4n, N+1) node states, ``U`` (n, N) inputs held over each interval, ``A`` link
    accelerations at the RK stages (4 n substeps, N), ``T`` the phase durations.
    """

    robot: RobotModel
    phases: tuple[Phase, ...]
    substeps: int
    X: ca.MX = field(init=False)
    U: ca.MX = field(init=False)
    A: ca.MX = field(init=False)
    T: ca.MX = field(init=False)
    constraints: list[Constraint] = field(default_factory=list, init=False)

    def __post_init__(self):
        n, N = self.robot.n, self.intervals
        self.X = ca.MX.sym("X", 4 * n, N + 1)
        self.U = ca.MX.sym("U", n, N)
        self.A = ca.MX.sym("A", 4 * n * self.substeps, N)
        self.T = ca.MX.sym("T", len(self.phases))

    @property
    def intervals(self) -> int:
        return sum(p.intervals for p in self.phases)

    def phase_of_interval(self) -> np.ndarray:
        return np.concatenate([np.full(p.intervals, i) for i, p in enumerate(self.phases)])

    def phase_nodes(self, index: int) -> slice:
        """Node indices of phase ``index``, both ends included."""
        start = sum(p.intervals for p in self.phases[:index])
        return slice(start, start + self.phases[index].intervals + 1)

    def interval_lengths(self) -> ca.MX:
        owner = self.phase_of_interval()
        counts = np.array([p.intervals for p in self.phases], dtype=float)
        return ca.horzcat(*[self.T[i] / counts[i] for i in owner])

    def payloads(self) -> np.ndarray:
        return np.array([self.phases[i].payload for i in self.phase_of_interval()])

    def variables(self) -> ca.MX:
        return ca.vertcat(self.T, ca.vec(self.X), ca.vec(self.U), ca.vec(self.A))

    def stage_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """Where each interval's ``z = (x_k, u_k, a_k, h_k)`` sits in :meth:`variables`, and the
        scale ``dz/dw`` (1, or ``1/N_p`` for ``h_k = T_p / N_p``); both shape (N, size of z)."""
        n, N, P = self.robot.n, self.intervals, len(self.phases)
        nx, nu, na = 4 * n, n, 4 * n * self.substeps
        k = np.arange(N)[:, None]
        x_at = P + k * nx + np.arange(nx)
        u_at = P + nx * (N + 1) + k * nu + np.arange(nu)
        a_at = P + nx * (N + 1) + nu * N + k * na + np.arange(na)
        owner = self.phase_of_interval()[:, None]
        index = np.hstack([x_at, u_at, a_at, owner])
        counts = np.array([p.intervals for p in self.phases], dtype=float)
        scale = np.hstack([np.ones((N, nx + nu + na)), 1.0 / counts[owner]])
        return index, scale

    def add(self, name: str, g, lower, upper) -> None:
        g = ca.vec(g)
        size = g.shape[0]
        self.constraints.append(Constraint(name, g, np.broadcast_to(lower, (size,)).astype(float).copy(),
                                           np.broadcast_to(upper, (size,)).astype(float).copy()))

    def dynamics(self) -> ca.MX:
        """Per interval ``(x_next - x_k+1, residual)``, stacked interval by interval: the rows of
        ``c(z_k) - (x_k+1, 0)`` whose derivatives :class:`StageDerivatives` provides."""
        stage = lifted_rk4_stage(self.robot, self.substeps).map(self.intervals)
        x_next, residual = stage(self.X[:, :-1], self.U, self.A, self.interval_lengths(), self.payloads()[None, :])
        return ca.vec(ca.vertcat(x_next - self.X[:, 1:], residual))


# ----------------------------------------------------------------------------- constraints
@dataclass(frozen=True)
class DriveLimits:
    """The drive limits a plan keeps, ``margin`` times the robot's, joint side, shape (n,):
    torque (the torque and current limits) [Nm], motor rate [rad/s], and the voltage model
    ``u = ohm tau + emf dtheta`` [V]."""

    torque: np.ndarray
    rate: np.ndarray
    voltage: float
    ohm: np.ndarray
    emf: np.ndarray

    @staticmethod
    def of(robot: RobotModel, margin: float) -> DriveLimits:
        scale = robot.gear_ratio * robot.torque_constant
        return DriveLimits(margin * np.minimum(robot.max_torque, scale * robot.max_current),
                           margin * robot.max_joint_speed, margin * robot.supply_voltage,
                           robot.resistance / scale, robot.speed_constant * robot.gear_ratio)


def add_drive_limits(tr: Transcription, margin: float = 1.0) -> None:
    """Voltage ``|R i + k_v z dtheta| <= margin V`` at both ends of each interval (the torque is
    held), and spring deflection at the nodes. Torque, current and motor speed are box bounds
    (:func:`variable_bounds`)."""
    robot, n = tr.robot, tr.robot.n
    drive = DriveLimits.of(robot, margin)
    dtheta = tr.X[3 * n:, :]
    for end, columns in (("start", slice(0, -1)), ("end", slice(1, None))):
        volts = ca.DM(drive.ohm) * tr.U + ca.DM(drive.emf) * dtheta[:, columns]
        tr.add(f"voltage (interval {end})", volts, -drive.voltage, drive.voltage)
    coupling = ca.DM(np.eye(n) + robot.coupling)
    deflection = tr.X[2 * n:3 * n, :] - coupling @ tr.X[:n, :]
    tr.add("spring deflection", deflection, -np.tile(robot.max_deflection, tr.intervals + 1),
           np.tile(robot.max_deflection, tr.intervals + 1))


def variable_bounds(tr: Transcription, x_start: np.ndarray, x_end: np.ndarray, margin: float = 1.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds: durations, joint limits, motor speed, torque and current (the drive limits
    times ``margin``); fixed end states."""
    robot, n, N = tr.robot, tr.robot.n, tr.intervals
    t_lo = np.array([p.duration_bounds[0] for p in tr.phases])
    t_hi = np.array([p.duration_bounds[1] for p in tr.phases])
    drive = DriveLimits.of(robot, margin)
    speed = drive.rate
    x_lo = np.concatenate([robot.q_lower, np.full(n, -np.inf), np.full(n, -np.inf), -speed])
    x_hi = np.concatenate([robot.q_upper, np.full(n, np.inf), np.full(n, np.inf), speed])
    x_lo, x_hi = np.tile(x_lo[:, None], (1, N + 1)), np.tile(x_hi[:, None], (1, N + 1))
    x_lo[:, 0] = x_hi[:, 0] = x_start
    x_lo[:, -1] = x_hi[:, -1] = x_end
    u_max = drive.torque
    u_lo, u_hi = np.tile(-u_max[:, None], (1, N)), np.tile(u_max[:, None], (1, N))
    a_size = 4 * n * tr.substeps * N
    lower = np.concatenate([t_lo, x_lo.ravel(order="F"), u_lo.ravel(order="F"), np.full(a_size, -np.inf)])
    upper = np.concatenate([t_hi, x_hi.ravel(order="F"), u_hi.ravel(order="F"), np.full(a_size, np.inf)])
    return lower, upper


def reintegration_error(tr: Transcription, sol: "Solution", substeps: int = 20) -> np.ndarray:
    """Per interval, the largest joint-angle gap [rad] between the next node and the interval
    re-integrated with ``substeps`` RK4 steps on the explicit ODE, shape (N,)."""
    fine = rk4_integrator(tr.robot, substeps).map(tr.intervals)
    lengths = np.array([sol.T[i] / tr.phases[i].intervals for i in tr.phase_of_interval()])
    ends = np.array(fine(sol.X[:, :-1], sol.U, lengths[None, :], tr.payloads()[None, :]))
    return np.abs(ends[: tr.robot.n] - sol.X[: tr.robot.n, 1:]).max(axis=0)


# ----------------------------------------------------------------------------- objectives
def min_time(tr: Transcription) -> ca.MX:
    return ca.sum1(tr.T)


def torque_rate(tr: Transcription) -> ca.MX:
    """``sum_k |u_k+1 - u_k|^2`` [Nm^2]."""
    return ca.sumsqr(ca.diff(tr.U, 1, 1))


def effort(tr: Transcription, static_torque: np.ndarray) -> ca.MX:
    """``sum_k h_k |u_k - u_static|^2`` [Nm^2 s]: torque spent beyond holding the arm."""
    deviation = tr.U - ca.DM(static_torque)
    return ca.sum2(tr.interval_lengths() * ca.sum1(deviation**2))


# ----------------------------------------------------------------------------- solving
@dataclass(frozen=True)
class Solution:
    """A solved transcription: status, values, iterations, times and the binding constraint."""

    status: SolveStatus
    T: np.ndarray
    X: np.ndarray
    U: np.ndarray
    A: np.ndarray
    objective: float
    iterations: int
    solve_time_s: float
    build_time_s: float
    worst_constraint: str
    worst_violation: float
    multipliers: tuple[np.ndarray, np.ndarray]
    phases: tuple[Phase, ...]

    def flat(self) -> np.ndarray:
        return np.concatenate([self.T, self.X.ravel(order="F"), self.U.ravel(order="F"), self.A.ravel(order="F")])


def _status(stats: dict) -> SolveStatus:
    text = stats.get("return_status", "")
    if stats.get("success"):
        return SolveStatus.OPTIMAL
    if "nfeasib" in text:
        return SolveStatus.INFEASIBLE
    if "Maximum" in text or "max_iter" in text.lower():
        return SolveStatus.MAX_ITERATIONS
    return SolveStatus.FAILED


def solver_options(solver: str, max_iterations: int, tolerance: float) -> tuple[str, dict]:
    if solver == "ipopt":
        return "ipopt", {"ipopt.max_iter": max_iterations, "ipopt.tol": tolerance, "ipopt.print_level": 0,
                         "ipopt.sb": "yes", "print_time": False,
                         # MUMPS scaling costs more than it helps on these KKT systems (measured 3x)
                         "ipopt.mumps_permuting_scaling": 0, "ipopt.mumps_scaling": 0,
                         }
    raise ValueError(f"unknown solver {solver}")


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
    :class:`StageDerivatives`, scattered into the NLP by constant sparse maps (chain rule through
    ``z_k = (x_k, u_k, a_k, T_p / N_p)``); the remaining constraints and the objective are
    differentiated by CasADi.
    """
    d = stage_derivatives(tr.robot, tr.substeps)
    N, nw, nx = tr.intervals, w.shape[0], 4 * tr.robot.n
    index, scale = tr.stage_indices()
    Z = ca.vertcat(tr.X[:, :-1], tr.U, tr.A, tr.interval_lengths())
    payload = ca.DM(tr.payloads()).T
    g_dyn = tr.dynamics()
    rows_dyn = N * d.size_c

    # Jacobian: stage entries, then -1 for x_k+1 in the continuity rows
    jr, jc = (np.array(v) for v in d.jacobian_sparsity.get_triplet())
    k = np.repeat(np.arange(N), len(jr))
    rows = np.concatenate([k * d.size_c + np.tile(jr, N), (np.arange(N)[:, None] * d.size_c + np.arange(nx)).ravel()])
    cols = np.concatenate([index[k, np.tile(jc, N)],
                           (len(tr.phases) + (np.arange(N)[:, None] + 1) * nx + np.arange(nx)).ravel()])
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


def scipy_csc(m: ca.DM) -> sparse.csc_matrix:
    colind, row = m.sparsity().get_ccs()
    return sparse.csc_matrix((np.array(m.nonzeros()), row, colind), shape=m.shape)


def sqp_nlp(tr: Transcription, w: ca.MX, f: ca.MX, jac_g: ca.Function, hess_lag: ca.Function,
            bounds: tuple[np.ndarray, ...]) -> sqp.NLP:
    """The transcription as an :class:`~biorob_ocp.sqp.NLP` on the compiled derivatives; the
    proximal term goes on the durations and the torques."""
    p = ca.MX.sym("p", 0)
    g, J = jac_g(w, p)
    first = ca.Function("sqp_first_order", [w], [f, ca.gradient(f, w), g, J])
    values = ca.Function("sqp_values", [w], [f, g])
    lam_g = ca.MX.sym("lam_g", g.shape[0])
    upper = hess_lag(w, p, 1.0, lam_g)
    hessian = ca.Function("sqp_hessian", [w, lam_g], [upper + upper.T - ca.diag(ca.diag(upper))])
    n, index = tr.robot.n, tr.stage_indices()[0]
    durations = np.zeros(w.shape[0], dtype=bool)
    durations[index[:, -1]] = True
    free = durations.copy()
    free[index[:, 4 * n:5 * n].ravel()] = True  # the torques u_k

    def evaluate(x):
        f_x, grad, g_x, J_x = first(x)
        return float(f_x), np.array(grad).ravel(), np.array(g_x).ravel(), scipy_csc(J_x)

    def evaluate_values(x):
        f_x, g_x = values(x)
        return float(f_x), np.array(g_x).ravel()

    return sqp.NLP(evaluate, evaluate_values, lambda x, lam: scipy_csc(hessian(x, lam)), *bounds, free, durations)


def solve(tr: Transcription, objective: ca.MX, x_start: np.ndarray, x_end: np.ndarray, guess: np.ndarray,
          solver: str = "ipopt", max_iterations: int = 500, tolerance: float = 1e-6,
          multipliers: tuple[np.ndarray, np.ndarray] | None = None, margin: float = 1.0,
          compiled_derivatives: bool = True) -> Solution:
    """Solve the transcription from ``guess`` (a flat vector in :meth:`Transcription.variables`
    order) with ``solver`` ``ipopt`` or ``sqp``; optionally warm-started with the multipliers of a
    previous solution.
    ``compiled_derivatives=False`` lets CasADi differentiate the NLP itself (for benchmarks)."""
    start = time.perf_counter()
    w = tr.variables()
    g_rest = ca.vertcat(*[c.g for c in tr.constraints])
    g, jac_g, hess_lag = derivative_functions(tr, w, objective, g_rest)
    rows_dyn = g.shape[0] - g_rest.shape[0]
    blocks = [Constraint("dynamics (continuity and link residual)", g[:rows_dyn], np.zeros(rows_dyn),
                         np.zeros(rows_dyn)), *tr.constraints]
    lbg = np.concatenate([c.lower for c in blocks])
    ubg = np.concatenate([c.upper for c in blocks])
    lbx, ubx = variable_bounds(tr, x_start, x_end, margin)
    lam_x0, lam_g0 = (None, None) if multipliers is None else multipliers
    if solver == "sqp":
        nlp = sqp_nlp(tr, w, objective, jac_g, hess_lag, (lbx, ubx, lbg, ubg))
        build = time.perf_counter() - start
        answer = sqp.solve(nlp, guess, lam_g0, sqp.Settings(max_iterations, tolerance))
        status = {"solved": SolveStatus.OPTIMAL, "max_iterations": SolveStatus.MAX_ITERATIONS,
                  "infeasible": SolveStatus.INFEASIBLE}.get(answer.status, SolveStatus.FAILED)
        values, g_value, f_value, solve_time = answer.x, answer.g, answer.f, answer.solve_time_s
        iterations, lam_x, lam_g = answer.iterations, answer.lam_x, answer.lam_g
    else:
        plugin, options = solver_options(solver, max_iterations, tolerance)
        if compiled_derivatives:
            options.update({"jac_g": jac_g, "hess_lag": hess_lag})
        if multipliers is not None:
            options.update({"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
                            "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.mu_init": 1e-8})
        nlp = ca.nlpsol("pick_place", plugin, {"x": w, "f": objective, "g": g}, options)
        build = time.perf_counter() - start
        arguments = {"x0": np.clip(guess, lbx, ubx), "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if multipliers is not None:
            arguments.update({"lam_x0": lam_x0, "lam_g0": lam_g0})
        start = time.perf_counter()
        result = nlp(**arguments)
        solve_time = time.perf_counter() - start
        stats = nlp.stats()
        status, iterations = _status(stats), int(stats.get("iter_count", -1))
        values, g_value, f_value = (np.array(result[k]).ravel() for k in ("x", "g", "f"))
        lam_x, lam_g = (np.array(result[k]).ravel() for k in ("lam_x", "lam_g"))
    violation = np.maximum(lbg - g_value, g_value - ubg)
    worst, offset = ("none", 0.0), 0
    for c in blocks:
        size = c.g.shape[0]
        block = violation[offset:offset + size].max(initial=-np.inf)
        if block > worst[1]:
            worst = (c.name, float(block))
        offset += size
    n, N, P = tr.robot.n, tr.intervals, len(tr.phases)
    cut = np.cumsum([P, 4 * n * (N + 1), n * N])
    return Solution(status, values[:P], values[cut[0]:cut[1]].reshape(4 * n, N + 1, order="F"),
                    values[cut[1]:cut[2]].reshape(n, N, order="F"),
                    values[cut[2]:].reshape(4 * n * tr.substeps, N, order="F"), float(np.squeeze(f_value)),
                    iterations, solve_time, build, worst[0], worst[1], (lam_x, lam_g), tr.phases)
