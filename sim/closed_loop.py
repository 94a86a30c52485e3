"""The arm under the simulator's controller in continuous time, as CasADi expressions: the plant's
rates with the control law and the disturbance observer (:func:`closed_loop_rates`), and its rest
under the controller (:func:`closed_loop_rest`). The simulator holds its start with the rest; the
robust OCP's model plants (``problems/model_plants.py``) integrate the rates.

Each controlled plant's state per joint (``CLOSED_LOOP_STATE``): q, dq, theta, dtheta, the
integral of the q error, the disturbance observer's estimate [Nm].
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from biorob_ocp.robot.model import RobotModel

from .controller import feedback_torque, observer_compensation

CLOSED_LOOP_STATE = 6  # a controlled plant's states per joint: q, dq, theta, dtheta, the integral of the q error, the
# disturbance observer's estimate [Nm]


def closed_loop_parameter_count(n: int) -> int:
    """Size of a model plant step's parameters: payload, plant payload, factors (2n + 2), gains
    (n x 10), the observer's gain [1/s], the damping's bound [Nm], where the step starts in its
    interval and its length (fractions of the interval)."""
    return 2 + 2 * n + 2 + 10 * n + 2 + 2


def closed_loop_parameters(
    payload, plant_payload, factors: np.ndarray, gains: np.ndarray, observer_gain: float, bound: float, s0=0.0, ds=1.0
) -> np.ndarray:
    """The parameters of :func:`closed_loop_parameter_count`'s layout, one row per step (m, p): payloads
    [kg] (m,), plant factors (2n + 2,), gains (m, n, 10), observer gain [1/s], the damping's bound
    [Nm], the step's place."""
    payload = np.atleast_1d(np.asarray(payload, dtype=float))
    m = payload.size
    return np.column_stack(
        [
            payload,
            np.broadcast_to(plant_payload, (m,)),
            np.tile(factors, (m, 1)),
            np.asarray(gains).transpose(0, 2, 1).reshape(m, -1),
            np.full(m, observer_gain),
            np.full(m, bound),
            np.broadcast_to(s0, (m,)),
            np.broadcast_to(ds, (m,)),
        ]
    )


def closed_loop_symbols(n: int) -> tuple[ca.SX, ...]:
    """The inputs of :func:`closed_loop_rates` as symbols: ``x_ref`` (4n), ``x`` (``CLOSED_LOOP_STATE``
    n), ``a`` (n), ``u`` (n), ``p`` (:func:`closed_loop_parameter_count`)."""
    sizes = {"x_ref": 4 * n, "x": CLOSED_LOOP_STATE * n, "a": n, "u": n, "p": closed_loop_parameter_count(n)}
    return tuple(ca.SX.sym(name, size) for name, size in sizes.items())


@lru_cache(maxsize=8)
def closed_loop_rates(robot: RobotModel, plant: RobotModel | None = None) -> ca.Function:
    """A model plant under the simulator's controller in continuous time: ``(x_ref, x, a, u, p) ->
    (xdot, residual, applied)``. The controller uses ``robot``, the plant is ``plant`` (default:
    ``robot``) times its factors.

    ``x`` (6n): q, dq, theta, dtheta, the integral of the q error, and the disturbance observer's
    estimate r; ``x_ref`` (4n) the nominal reference, ``u`` its feed-forward [Nm], ``a`` the
    plant's link accelerations, tied to its own inverse dynamics by ``residual = 0``. ``p`` as
    :func:`closed_loop_parameter_count` (payload, plant payload, factors as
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
    n, sym, plant = robot.n, robot.symbolic, plant or robot
    x_ref, x, a, u, p = closed_loop_symbols(n)
    payload, plant_payload, factors, gains = p[0], p[1], p[2 : 2 * n + 4], ca.reshape(p[2 * n + 4 : 12 * n + 4], n, 10)
    observer_gain, bound = p[12 * n + 4], p[12 * n + 5]
    mass, stiffness, friction, motor_constant = factors[:n], factors[n : 2 * n], factors[2 * n], factors[2 * n + 1]
    q, dq, th, dth, integral, estimate = (x[i * n : (i + 1) * n] for i in range(CLOSED_LOOP_STATE))
    q_d, dq_d, th_d, dth_d = (x_ref[i * n : (i + 1) * n] for i in range(4))
    coupling = ca.DM(robot.coupling)
    coupled_t = ca.DM.eye(n) + coupling.T
    joint_friction, motor_inertia, motor_damping = (
        ca.DM(v) for v in (plant.joint_friction, plant.motor_inertia, plant.motor_damping)
    )
    th_d, extra = observer_compensation(robot, q_d, th_d, estimate)
    error = ca.horzcat(integral, q_d - q, dq_d - dq, th_d - th, dth_d - dth)
    applied = motor_constant * feedback_torque(u + extra, gains, error, bound)
    nominal_spring = sym.spring_torque(th - q - coupling @ q)
    tau_e = stiffness * plant.symbolic.spring_torque(th - q - coupling @ q)
    residual = (
        plant.symbolic.plant_rnea(q, dq, a, plant_payload, mass) + friction * joint_friction * dq - coupled_t @ tau_e
    )
    disturbance = sym.rnea(q, dq, a, payload) + ca.DM(robot.joint_friction) * dq - coupled_t @ nominal_spring
    xdot = ca.vertcat(
        dq,
        a,
        dth,
        (applied - friction * motor_damping * dth - tau_e) / motor_inertia,
        q_d - q,
        observer_gain * (disturbance - estimate),
    )
    return ca.Function(
        "closed_loop_rates",
        [x_ref, x, a, u, p],
        [xdot, residual, applied],
        ["x_ref", "x", "a", "u", "p"],
        ["xdot", "residual", "applied"],
    )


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
    z = ca.SX.sym("z", 4 * n)  # q, theta, integral, estimate
    x_ref, u, p = ca.SX.sym("x_ref", 4 * n), ca.SX.sym("u", n), ca.SX.sym("p", closed_loop_parameter_count(n))
    zero = ca.DM.zeros(n)
    x = ca.vertcat(z[:n], zero, z[n : 2 * n], zero, z[2 * n :])
    xdot, residual, _ = rates(x_ref, x, zero, u, p)
    integral_gain = ca.reshape(p[2 * n + 4 : 12 * n + 4], n, 10)[:, 0]
    balance = ca.vertcat(
        residual,
        xdot[3 * n : 4 * n],
        ca.if_else(integral_gain != 0, xdot[4 * n : 5 * n], z[2 * n : 3 * n]),
        ca.if_else(p[12 * n + 4] != 0, xdot[5 * n :], z[3 * n :]),
    )
    solve = ca.rootfinder(
        "closed_loop_rest",
        "newton",
        ca.Function("b", [z, ca.vertcat(x_ref, u, p)], [balance]),
        {"abstol": 1e-11, "max_iter": 50},
    )
    guess = ca.SX.sym("guess", CLOSED_LOOP_STATE * n)
    held = solve(ca.vertcat(guess[:n], guess[2 * n : 3 * n], guess[4 * n :]), ca.vertcat(x_ref, u, p))
    return ca.Function(
        "closed_loop_rest",
        [x_ref, u, p, guess],
        [ca.vertcat(held[:n], zero, held[n : 2 * n], zero, held[2 * n :])],
        ["x_ref", "u", "p", "guess"],
        ["x"],
    )
