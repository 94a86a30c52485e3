"""The dynamics of one shooting interval: the lifted RK4 stage, its compiled derivatives, the
plain RK4 integrator used to sample and re-integrate a solution, and a model plant under the
controller (robust plans) on implicit Radau IIA steps.

The link accelerations at the RK stages are decision variables, tied to the link dynamics by the
inverse-dynamics residual ``RNEA(q, dq, A) + D dq - (I + P)^T tau_e = 0`` (no mass-matrix inverse
anywhere); the motor side is explicit, ``ddtheta = (u - D_m dtheta - tau_e) / I_m``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cached_property, lru_cache

import casadi as ca
import numpy as np

from ..compile import Derivatives, Library, compiled_in_background, compiled_libraries, compiled_together
from ..model import RobotModel
from ..symbolic import rk4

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
    """Compiled value, first and second derivatives of a function ``c(z, p)`` of one interval's
    variables z and parameters p.

    ``value(z, p) -> c``, ``jacobian(z, p) -> dc/dz`` and ``hessian(z, p, lam) -> triu(d^2 (lam . c)
    / dz^2)``: C code compiled once and cached on disk (:mod:`biorob_ocp.compile`); the sparsity
    patterns are those of the outputs; ``symbolic`` the value as CasADi's own SX Function, which
    its AD differentiates (the compiled value carries its reverse sweep only).
    """

    value: ca.Function
    jacobian: ca.Function
    hessian: ca.Function
    jacobian_sparsity: ca.Sparsity
    hessian_sparsity: ca.Sparsity
    size_c: int
    symbolic: ca.Function

    @cached_property
    def key(self) -> str:
        """A digest of the derivatives (of their libraries, where compiled): equal for the same
        function built the same way, whichever robot object it was built for."""
        return hashlib.sha256((self.jacobian.serialize() + self.hessian.serialize()).encode()).hexdigest()


QUICK_BUILD = ("-O0",)   # a first build's flags: the stage Hessian in 2.2 s instead of 14.9 s at -O1, evaluated
                         # in 161 instead of 67 us (measured); -O1 follows in the background


def derivatives_of(name: str, z: ca.SX, p: ca.SX, c: ca.SX) -> StageDerivatives:
    """:class:`StageDerivatives` of ``c(z, p)`` (SX expressions), compiled."""
    return derivatives_of_all([(name, z, p, c)])[0]


def derivatives_of_all(functions: list[tuple[str, ca.SX, ca.SX, ca.SX]], interpreted_first: bool = False
                       ) -> list[StageDerivatives]:
    """:func:`derivatives_of` for several ``(name, z, p, c)`` (distinct names), built together: the
    values (each with its reverse sweep, which CasADi asks of an NLP's constraints), the
    Jacobians and the Hessians in three libraries compiled side by side; ``interpreted_first``:
    a first build evaluates them in CasADi's virtual machine and compiles them in the background
    (:class:`~biorob_ocp.compile.Library`)."""
    if not functions:
        return []
    values, jacobians, hessians, sizes = [], [], [], []
    for name, z, p, c in functions:
        lam = ca.SX.sym("lam", c.shape[0])
        jac = ca.jacobian(c, z)
        hess = ca.triu(ca.hessian(ca.dot(lam, c), z)[0])
        values.append(ca.Function(f"{name}_value", [z, p], [c]))
        jacobians.append(ca.Function(f"{name}_jacobian", [z, p], [jac]))
        hessians.append(ca.Function(f"{name}_hessian", [z, p, lam], [hess]))
        sizes.append((jac.sparsity(), hess.sparsity(), c.shape[0]))
    # the Hessians first: the slowest compile starts first
    built_hessians, built_values, built_jacobians = compiled_libraries(
        [Library(tuple(hessians), interpreted_first=interpreted_first),
         Library(tuple(values), Derivatives.REVERSE, interpreted_first),
         Library(tuple(jacobians), interpreted_first=interpreted_first)], quick=QUICK_BUILD)
    return [StageDerivatives(value, jacobian, hessian, *size, symbolic)
            for value, jacobian, hessian, size, symbolic in zip(built_values, built_jacobians, built_hessians, sizes,
                                                                values)]


@lru_cache(maxsize=8)
def compiled_stage(robot: RobotModel, substeps: int) -> ca.Function:
    """:func:`lifted_rk4_stage` compiled with its first and second derivatives (one library):
    CasADi's AD of an expression that calls it, per stage, runs compiled code."""
    return compiled_together([lifted_rk4_stage(robot, substeps)], quick=QUICK_BUILD,
                             derivatives=Derivatives.SECOND_ORDER)[0]


@lru_cache(maxsize=8)
def stage_derivatives(robot: RobotModel, substeps: int) -> StageDerivatives:
    """The lifted RK4 interval: ``z = (x, u, a, h)``, ``p = payload``, ``c = (x_next, residual)``."""
    stage = lifted_rk4_stage(robot, substeps)
    n = robot.n
    sizes = [4 * n, n, 4 * n * substeps, 1]
    z, payload = ca.SX.sym("z", sum(sizes)), ca.SX.sym("payload")
    parts = ca.vertsplit(z, np.cumsum([0, *sizes]).tolist())
    return derivatives_of("stage", z, payload, ca.vertcat(*stage(*parts, payload)))


@lru_cache(maxsize=8)
def rk4_integrator(robot: RobotModel, substeps: int) -> ca.Function:
    """``(x, u, h, payload) -> x_next``: plain RK4 on the explicit ODE (verification, output),
    compiled (:func:`~biorob_ocp.compile.compiled_in_background`)."""
    n = robot.n
    x, u, h, payload = ca.SX.sym("x", 4 * n), ca.SX.sym("u", n), ca.SX.sym("h"), ca.SX.sym("payload")
    ode, zero = robot.symbolic.ode, ca.DM.zeros(n)
    state = rk4(lambda s: ode(s, u, zero, payload), x, h, substeps)
    return compiled_in_background(ca.Function(f"rk4_{substeps}", [x, u, h, payload], [state],
                                              ["x", "u", "h", "payload"], ["x_next"]))


MODEL_STEP_S = 0.02     # a model plant's longest step [s] at the guess's durations (model_substeps)


def hermite_reference(x0, x1, h, tau, n: int):
    """The nominal reference at ``tau`` [s] into an interval of length h between its nodes x0, x1
    (q, dq, theta, dtheta): positions by the cubic Hermite on the nodes' positions and rates, rates
    by its derivative."""
    s = tau / h
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    d00, d10, d01, d11 = (6 * s**2 - 6 * s) / h, 3 * s**2 - 4 * s + 1, (-6 * s**2 + 6 * s) / h, 3 * s**2 - 2 * s
    parts = []
    for pos, rate in ((slice(0, n), slice(n, 2 * n)), (slice(2 * n, 3 * n), slice(3 * n, 4 * n))):
        parts.append((h00 * x0[pos] + h10 * h * x0[rate] + h01 * x1[pos] + h11 * h * x1[rate],
                      d00 * x0[pos] + d10 * x0[rate] + d01 * x1[pos] + d11 * x1[rate]))
    (q, dq), (theta, dtheta) = parts
    return ca.vertcat(q, dq, theta, dtheta)


MODEL_STATE = 6   # a model plant's states per joint: q, dq, theta, dtheta, the integral of the q error, the
                  # disturbance observer's estimate [Nm]


def model_parameter_count(n: int) -> int:
    """Size of a model plant step's parameters: payload, plant payload, factors (2n + 2), gains
    (n x 10), the observer's gain [1/s], the damping's bound [Nm], where the step starts in its
    interval and its length (fractions of the interval)."""
    return 2 + 2 * n + 2 + 10 * n + 2 + 2


def model_parameters(payload, plant_payload, factors: np.ndarray, gains: np.ndarray, observer_gain: float,
                     bound: float, s0=0.0, ds=1.0) -> np.ndarray:
    """The parameters of :func:`model_parameter_count`'s layout, one row per step (m, p): payloads
    [kg] (m,), plant factors (2n + 2,), gains (m, n, 10), observer gain [1/s], the damping's bound
    [Nm], the step's place."""
    payload = np.atleast_1d(np.asarray(payload, dtype=float))
    m = payload.size
    return np.column_stack([payload, np.broadcast_to(plant_payload, (m,)), np.tile(factors, (m, 1)),
                            np.asarray(gains).transpose(0, 2, 1).reshape(m, -1), np.full(m, observer_gain),
                            np.full(m, bound), np.broadcast_to(s0, (m,)), np.broadcast_to(ds, (m,))])


@lru_cache(maxsize=8)
def closed_loop_rates(robot: RobotModel, plant: RobotModel | None = None) -> ca.Function:
    """A model plant under the simulator's controller in continuous time: ``(x_ref, x, a, u, p) ->
    (xdot, residual, applied)``. The controller uses ``robot``, the plant is ``plant`` (default:
    ``robot``) times its factors.

    ``x`` (6n): q, dq, theta, dtheta, the integral of the q error, and the disturbance observer's
    estimate r; ``x_ref`` (4n) the nominal reference, ``u`` its feed-forward [Nm], ``a`` the
    plant's link accelerations, tied to its own inverse dynamics by ``residual = 0``. ``p`` as
    :func:`model_parameter_count` (payload, plant payload, factors as
    :func:`biorob_ocp.sim.scenarios.plant_factors`, vec gains (n x 10), observer gain K_o, the damping's
    bound, ...).

    The control law is :func:`biorob_ocp.sim.controller.feedback_torque`, the observer the
    simulator's (:func:`biorob_ocp.sim.simulator.closed_loop_step`) without its sampling:
    ``r' = K_o (tau_d - r)``, ``tau_d = RNEA(q, dq, a) + D dq - (I + P)^T tau_e`` on the nominal
    model and the nominal springs at the plant's deflection, and the springs asked for ``-r``
    more (motor set-point by the inverse spring, feed-forward by the torque). ``applied`` is the
    plant's motor torque [Nm]. Not modelled: the drive's saturation and the integral's anti-windup
    (the plan keeps a margin to them), the encoders' sampling.
    """
    from ..sim.controller import feedback_torque, observer_compensation

    n, sym, plant = robot.n, robot.symbolic, plant or robot
    x_ref, x, a, u = ca.SX.sym("x_ref", 4 * n), ca.SX.sym("x", MODEL_STATE * n), ca.SX.sym("a", n), ca.SX.sym("u", n)
    p = ca.SX.sym("p", model_parameter_count(n))
    payload, plant_payload, factors, gains = p[0], p[1], p[2:2 * n + 4], ca.reshape(p[2 * n + 4:12 * n + 4], n, 10)
    observer_gain, bound = p[12 * n + 4], p[12 * n + 5]
    mass, stiffness, friction, motor_constant = factors[:n], factors[n:2 * n], factors[2 * n], factors[2 * n + 1]
    q, dq, th, dth, integral, estimate = (x[i * n:(i + 1) * n] for i in range(MODEL_STATE))
    q_d, dq_d, th_d, dth_d = (x_ref[i * n:(i + 1) * n] for i in range(4))
    coupling = ca.DM(robot.coupling)
    coupled_t = ca.DM.eye(n) + coupling.T
    joint_friction, motor_inertia, motor_damping = (ca.DM(v) for v in (plant.joint_friction, plant.motor_inertia,
                                                                       plant.motor_damping))
    th_d, extra = observer_compensation(robot, q_d, th_d, estimate)
    error = ca.horzcat(integral, q_d - q, dq_d - dq, th_d - th, dth_d - dth)
    applied = motor_constant * feedback_torque(u + extra, gains, error, bound)
    nominal_spring = sym.spring_torque(th - q - coupling @ q)
    tau_e = stiffness * plant.symbolic.spring_torque(th - q - coupling @ q)
    residual = (plant.symbolic.plant_rnea(q, dq, a, plant_payload, mass) + friction * joint_friction * dq
                - coupled_t @ tau_e)
    disturbance = sym.rnea(q, dq, a, payload) + ca.DM(robot.joint_friction) * dq - coupled_t @ nominal_spring
    xdot = ca.vertcat(dq, a, dth, (applied - friction * motor_damping * dth - tau_e) / motor_inertia, q_d - q,
                      observer_gain * (disturbance - estimate))
    return ca.Function("closed_loop_rates", [x_ref, x, a, u, p], [xdot, residual, applied],
                       ["x_ref", "x", "a", "u", "p"], ["xdot", "residual", "applied"])


@lru_cache(maxsize=8)
def closed_loop_jacobian(robot: RobotModel) -> ca.Function:
    """:func:`closed_loop_rates` linearised in the model plant's state: ``(x_ref, x, a, u, p) -> A``
    (6n, 6n), d xdot / d x with the link accelerations ``a`` tied to the state by the residual."""
    n, rates = robot.n, closed_loop_rates(robot)
    x_ref, x, a, u = ca.SX.sym("x_ref", 4 * n), ca.SX.sym("x", MODEL_STATE * n), ca.SX.sym("a", n), ca.SX.sym("u", n)
    p = ca.SX.sym("p", model_parameter_count(n))
    xdot, residual, _ = rates(x_ref, x, a, u, p)
    slope = ca.jacobian(xdot, x) - ca.jacobian(xdot, a) @ ca.solve(ca.jacobian(residual, a), ca.jacobian(residual, x))
    return ca.Function("closed_loop_jacobian", [x_ref, x, a, u, p], [slope], ["x_ref", "x", "a", "u", "p"], ["A"])


RADAU_NODES = (1 / 3, 1.0)                         # Radau IIA, two stages: order 3 and L-stable, so that the
RADAU_WEIGHTS = ((5 / 12, -1 / 12), (3 / 4, 1 / 4))  # closed loop's fast, well-damped poles (the damping's and the
                                                     # observer's, up to ~450 rad/s) decay in one step of any length
MODEL_STAGE = MODEL_STATE + len(RADAU_NODES)   # a model step's stage variables per joint: the state at its
                                                # first stage, the link accelerations at both stages


@lru_cache(maxsize=8)
def closed_loop_model(robot: RobotModel) -> tuple[ca.Function, ca.Function]:
    """A model plant under the controller, following the nominal reference: one Radau IIA step of
    :func:`closed_loop_rates` (``RADAU_NODES``, ``RADAU_WEIGHTS``), ``(x_ref0, x_ref1, x, stage,
    x_next, u, h, p) -> (x_next implied, stage residual)``, zero residual and implied ``x_next``
    equal to the given one when ``stage`` (the first stage's state, then the link accelerations at
    both stages, ``MODEL_STAGE`` n) and ``x_next`` (the second stage's state) solve the step; and
    ``(x_ref, x, u, p) -> applied`` the plant's motor torque [Nm].

    The step covers ``[s0, s0 + ds] h`` of an interval of length h (``p`` ends with s0, ds), whose
    nominal nodes are x_ref0, x_ref1; the reference inside is :func:`hermite_reference`, the
    feed-forward ``u`` the nominal's.
    """
    n, m, rates = robot.n, MODEL_STATE * robot.n, closed_loop_rates(robot)
    x_ref0, x_ref1 = (ca.SX.sym(name, 4 * n) for name in ("x_ref0", "x_ref1"))
    x, stage, x_next = ca.SX.sym("x", m), ca.SX.sym("stage", MODEL_STAGE * n), ca.SX.sym("x_next", m)
    u, h, p = ca.SX.sym("u", n), ca.SX.sym("h"), ca.SX.sym("p", model_parameter_count(n))
    s0, ds = p[-2], p[-1]
    states, accelerations = (stage[:m], x_next), (stage[m:m + n], stage[m + n:])
    slopes, residuals = [], []
    for node, state, accel in zip(RADAU_NODES, states, accelerations):
        xdot, residual, _ = rates(hermite_reference(x_ref0, x_ref1, h, (s0 + node * ds) * h, n), state, accel, u, p)
        slopes.append(xdot)
        residuals.append(residual)
    step = ds * h
    implied = [x + step * sum(w * k for w, k in zip(row, slopes)) for row in RADAU_WEIGHTS]
    interval = ca.Function("closed_loop_model", [x_ref0, x_ref1, x, stage, x_next, u, h, p],
                           [implied[1], ca.vertcat(states[0] - implied[0], *residuals)],
                           ["x_ref0", "x_ref1", "x", "stage", "x_next", "u", "h", "p"], ["implied", "residual"])
    torque = ca.Function("closed_loop_torque", [x_ref0, x, u, p], [rates(x_ref0, x, ca.DM.zeros(n), u, p)[2]],
                         ["x_ref", "x", "u", "p"], ["applied"])
    return interval, torque


MODEL_STEP_Z = ("x_ref0", "x_ref1", "x", "stage", "x_next", "u", "h")   # a model step's z, in order
MODEL_DRIVE_Z = ("x_ref", "x", "u")                                       # its drive rows' z


def model_input_sizes(n: int) -> dict[str, int]:
    """The size of each part of :func:`closed_loop_derivatives`' inputs (``MODEL_STEP_Z``,
    ``MODEL_DRIVE_Z``)."""
    m = MODEL_STATE * n
    return {"x_ref0": 4 * n, "x_ref1": 4 * n, "x_ref": 4 * n, "x": m, "stage": MODEL_STAGE * n, "x_next": m, "u": n,
            "h": 1}


@lru_cache(maxsize=8)
def closed_loop_derivatives(robot: RobotModel) -> tuple[StageDerivatives, StageDerivatives]:
    """The model plant's step and its drive rows, compiled: ``z`` (its parts in ``MODEL_STEP_Z``'s
    order) -> ``(x_next implied, stage residual)``, and ``z`` (``MODEL_DRIVE_Z``) -> ``(applied
    torque, voltage)``; both with the parameters ``p`` of :func:`closed_loop_model`."""
    n, (interval, torque) = robot.n, closed_loop_model(robot)
    sizes, p = model_input_sizes(n), ca.SX.sym("p", model_parameter_count(n))
    z, drive_z = (ca.SX.sym("z", sum(sizes[name] for name in order)) for order in (MODEL_STEP_Z, MODEL_DRIVE_Z))
    parts = ca.vertsplit(z, np.cumsum([0] + [sizes[name] for name in MODEL_STEP_Z]).tolist())
    xr, xd, ud = ca.vertsplit(drive_z, np.cumsum([0] + [sizes[name] for name in MODEL_DRIVE_Z]).tolist())
    applied = torque(xr, xd, ud, p)
    c = p[2 * n + 3]
    volts = robot.drive_limits(1.0).voltage_of(applied / c, c * xd[3 * n:4 * n])
    return (derivatives_of("model_step", z, p, ca.vertcat(*interval(*parts, p))),
            derivatives_of("model_drive", drive_z, p, ca.vertcat(applied, volts)))


@lru_cache(maxsize=8)
def closed_loop_model_step(robot: RobotModel) -> ca.Function:
    """:func:`closed_loop_model`'s step simulated forward: ``(x_ref0, x_ref1, x, u, h, p) ->
    (x_next, stage)``, the step's implicit equations solved by Newton's method from the state held."""
    interval, _ = closed_loop_model(robot)
    n, m = robot.n, MODEL_STATE * robot.n
    unknown = ca.SX.sym("unknown", MODEL_STAGE * n + m)      # stage, x_next
    x_ref0, x_ref1, x = ca.SX.sym("x_ref0", 4 * n), ca.SX.sym("x_ref1", 4 * n), ca.SX.sym("x", m)
    u, h, p = ca.SX.sym("u", n), ca.SX.sym("h"), ca.SX.sym("p", model_parameter_count(n))
    rest = ca.vertcat(x_ref0, x_ref1, x, u, h, p)
    stage, x_next = unknown[:MODEL_STAGE * n], unknown[MODEL_STAGE * n:]
    implied, residual = interval(x_ref0, x_ref1, x, stage, x_next, u, h, p)
    equations = ca.Function("r", [unknown, rest], [ca.vertcat(implied - x_next, residual)])
    solve = ca.rootfinder("closed_loop_step", "newton", equations, {"abstol": 1e-9, "max_iter": 30})
    solved = solve(ca.vertcat(x, ca.DM.zeros(len(RADAU_NODES) * n), x), rest)
    return ca.Function("closed_loop_model_step", [x_ref0, x_ref1, x, u, h, p],
                       [solved[MODEL_STAGE * n:], solved[:MODEL_STAGE * n]],
                       ["x_ref0", "x_ref1", "x", "u", "h", "p"], ["x_next", "stage"])


@lru_cache(maxsize=8)
def closed_loop_rest(robot: RobotModel, plant: RobotModel | None = None) -> ca.Function:
    """A model plant held still under the controller: ``(x_ref, u, p, guess) -> x`` (6n), the
    equilibrium of :func:`closed_loop_rates` with the reference at rest, found by Newton's method
    from ``guess`` (6n, its rates ignored).

    Its springs carry its gravity, its motors deliver their spring torque, the observer's estimate
    is the disturbance it sees, and the integral has stopped (the link on its reference), or, with
    no integral gain, is zero. ``plant`` as :func:`closed_loop_rates`.
    """
    n, rates = robot.n, closed_loop_rates(robot, plant)
    z = ca.SX.sym("z", 4 * n)   # q, theta, integral, estimate
    x_ref, u, p = ca.SX.sym("x_ref", 4 * n), ca.SX.sym("u", n), ca.SX.sym("p", model_parameter_count(n))
    zero = ca.DM.zeros(n)
    x = ca.vertcat(z[:n], zero, z[n:2 * n], zero, z[2 * n:])
    xdot, residual, _ = rates(x_ref, x, zero, u, p)
    integral_gain = ca.reshape(p[2 * n + 4:12 * n + 4], n, 10)[:, 0]
    balance = ca.vertcat(residual, xdot[3 * n:4 * n], ca.if_else(integral_gain != 0, xdot[4 * n:5 * n], z[2 * n:3 * n]),
                         ca.if_else(p[12 * n + 4] != 0, xdot[5 * n:], z[3 * n:]))
    solve = ca.rootfinder("closed_loop_rest", "newton", ca.Function("b", [z, ca.vertcat(x_ref, u, p)], [balance]),
                          {"abstol": 1e-11, "max_iter": 50})
    guess = ca.SX.sym("guess", MODEL_STATE * n)
    held = solve(ca.vertcat(guess[:n], guess[2 * n:3 * n], guess[4 * n:]), ca.vertcat(x_ref, u, p))
    return ca.Function("closed_loop_rest", [x_ref, u, p, guess],
                       [ca.vertcat(held[:n], zero, held[n:2 * n], zero, held[2 * n:])], ["x_ref", "u", "p", "guess"],
                       ["x"])
