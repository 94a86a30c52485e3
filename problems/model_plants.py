"""The multi-model OCP's model plants: a plant under the controller (:mod:`biorob_ocp.sim.closed_loop`)
following the nominal reference inside each shooting interval, on implicit L-stable Radau IIA
steps; their compiled derivatives, a forward simulation of a step, and the linearisation.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from biorob_ocp.ocp.dynamics import StageDerivatives, derivatives_of
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.sim.closed_loop import (
    CLOSED_LOOP_STATE,
    closed_loop_parameter_count,
    closed_loop_rates,
    closed_loop_symbols,
)

MODEL_STEP_S = 0.02  # a model plant's longest step [s] at the guess's durations (model_substeps)


def hermite_reference(x0, x1, h, tau, n: int):
    """The nominal reference at ``tau`` [s] into an interval of length h between its nodes x0, x1
    (q, dq, theta, dtheta): positions by the cubic Hermite on the nodes' positions and rates, rates
    by its derivative."""
    s = tau / h
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    d00, d10, d01, d11 = (6 * s**2 - 6 * s) / h, 3 * s**2 - 4 * s + 1, (-6 * s**2 + 6 * s) / h, 3 * s**2 - 2 * s
    parts = []
    for pos, rate in ((slice(0, n), slice(n, 2 * n)), (slice(2 * n, 3 * n), slice(3 * n, 4 * n))):
        parts.append(
            (
                h00 * x0[pos] + h10 * h * x0[rate] + h01 * x1[pos] + h11 * h * x1[rate],
                d00 * x0[pos] + d10 * x0[rate] + d01 * x1[pos] + d11 * x1[rate],
            )
        )
    (q, dq), (theta, dtheta) = parts
    return ca.vertcat(q, dq, theta, dtheta)


@lru_cache(maxsize=8)
def closed_loop_jacobian(robot: RobotModel) -> ca.Function:
    """:func:`closed_loop_rates` linearised in the model plant's state: ``(x_ref, x, a, u, p) -> A``
    (6n, 6n), d xdot / d x with the link accelerations ``a`` tied to the state by the residual."""
    n, rates = robot.n, closed_loop_rates(robot)
    x_ref, x, a, u, p = closed_loop_symbols(n)
    xdot, residual, _ = rates(x_ref, x, a, u, p)
    slope = ca.jacobian(xdot, x) - ca.jacobian(xdot, a) @ ca.solve(ca.jacobian(residual, a), ca.jacobian(residual, x))
    return ca.Function("closed_loop_jacobian", [x_ref, x, a, u, p], [slope], ["x_ref", "x", "a", "u", "p"], ["A"])


RADAU_NODES = (1 / 3, 1.0)  # Radau IIA, two stages: order 3 and L-stable, so that the
RADAU_WEIGHTS = ((5 / 12, -1 / 12), (3 / 4, 1 / 4))  # closed loop's fast, well-damped poles (the damping's and the
# observer's, up to ~450 rad/s) decay in one step of any length
MODEL_STAGE = CLOSED_LOOP_STATE + len(RADAU_NODES)  # a model step's stage variables per joint: the state at its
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
    n, m, rates = robot.n, CLOSED_LOOP_STATE * robot.n, closed_loop_rates(robot)
    x_ref0, x_ref1 = (ca.SX.sym(name, 4 * n) for name in ("x_ref0", "x_ref1"))
    x, stage, x_next = ca.SX.sym("x", m), ca.SX.sym("stage", MODEL_STAGE * n), ca.SX.sym("x_next", m)
    u, h, p = ca.SX.sym("u", n), ca.SX.sym("h"), ca.SX.sym("p", closed_loop_parameter_count(n))
    s0, ds = p[-2], p[-1]
    states, accelerations = (stage[:m], x_next), (stage[m : m + n], stage[m + n :])
    slopes, residuals = [], []
    for node, state, accel in zip(RADAU_NODES, states, accelerations):
        xdot, residual, _ = rates(hermite_reference(x_ref0, x_ref1, h, (s0 + node * ds) * h, n), state, accel, u, p)
        slopes.append(xdot)
        residuals.append(residual)
    step = ds * h
    implied = [x + step * sum(w * k for w, k in zip(row, slopes)) for row in RADAU_WEIGHTS]
    interval = ca.Function(
        "closed_loop_model",
        [x_ref0, x_ref1, x, stage, x_next, u, h, p],
        [implied[1], ca.vertcat(states[0] - implied[0], *residuals)],
        ["x_ref0", "x_ref1", "x", "stage", "x_next", "u", "h", "p"],
        ["implied", "residual"],
    )
    torque = ca.Function(
        "closed_loop_torque",
        [x_ref0, x, u, p],
        [rates(x_ref0, x, ca.DM.zeros(n), u, p)[2]],
        ["x_ref", "x", "u", "p"],
        ["applied"],
    )
    return interval, torque


MODEL_STEP_Z = ("x_ref0", "x_ref1", "x", "stage", "x_next", "u", "h")  # a model step's z, in order
MODEL_DRIVE_Z = ("x_ref", "x", "u")  # its drive rows' z


def model_input_sizes(n: int) -> dict[str, int]:
    """The size of each part of :func:`closed_loop_derivatives`' inputs (``MODEL_STEP_Z``,
    ``MODEL_DRIVE_Z``)."""
    m = CLOSED_LOOP_STATE * n
    return {
        "x_ref0": 4 * n,
        "x_ref1": 4 * n,
        "x_ref": 4 * n,
        "x": m,
        "stage": MODEL_STAGE * n,
        "x_next": m,
        "u": n,
        "h": 1,
    }


@lru_cache(maxsize=8)
def closed_loop_derivatives(robot: RobotModel) -> tuple[StageDerivatives, StageDerivatives]:
    """The model plant's step and its drive rows, compiled: ``z`` (its parts in ``MODEL_STEP_Z``'s
    order) -> ``(x_next implied, stage residual)``, and ``z`` (``MODEL_DRIVE_Z``) -> ``(applied
    torque, voltage)``; both with the parameters ``p`` of :func:`closed_loop_model`."""
    n, (interval, torque) = robot.n, closed_loop_model(robot)
    sizes, p = model_input_sizes(n), ca.SX.sym("p", closed_loop_parameter_count(n))
    z, drive_z = (ca.SX.sym("z", sum(sizes[name] for name in order)) for order in (MODEL_STEP_Z, MODEL_DRIVE_Z))
    parts = ca.vertsplit(z, np.cumsum([0] + [sizes[name] for name in MODEL_STEP_Z]).tolist())
    xr, xd, ud = ca.vertsplit(drive_z, np.cumsum([0] + [sizes[name] for name in MODEL_DRIVE_Z]).tolist())
    applied = torque(xr, xd, ud, p)
    c = p[2 * n + 3]
    volts = robot.drive_limits(1.0).voltage_of(applied / c, c * xd[3 * n : 4 * n])
    return (
        derivatives_of("model_step", z, p, ca.vertcat(*interval(*parts, p))),
        derivatives_of("model_drive", drive_z, p, ca.vertcat(applied, volts)),
    )


@lru_cache(maxsize=8)
def closed_loop_model_step(robot: RobotModel) -> ca.Function:
    """:func:`closed_loop_model`'s step simulated forward: ``(x_ref0, x_ref1, x, u, h, p) ->
    (x_next, stage)``, the step's implicit equations solved by Newton's method from the state held."""
    interval, _ = closed_loop_model(robot)
    n, m = robot.n, CLOSED_LOOP_STATE * robot.n
    unknown = ca.SX.sym("unknown", MODEL_STAGE * n + m)  # stage, x_next
    x_ref0, x_ref1, x = ca.SX.sym("x_ref0", 4 * n), ca.SX.sym("x_ref1", 4 * n), ca.SX.sym("x", m)
    u, h, p = ca.SX.sym("u", n), ca.SX.sym("h"), ca.SX.sym("p", closed_loop_parameter_count(n))
    rest = ca.vertcat(x_ref0, x_ref1, x, u, h, p)
    stage, x_next = unknown[: MODEL_STAGE * n], unknown[MODEL_STAGE * n :]
    implied, residual = interval(x_ref0, x_ref1, x, stage, x_next, u, h, p)
    equations = ca.Function("r", [unknown, rest], [ca.vertcat(implied - x_next, residual)])
    solve = ca.rootfinder("closed_loop_step", "newton", equations, {"abstol": 1e-9, "max_iter": 30})
    solved = solve(ca.vertcat(x, ca.DM.zeros(len(RADAU_NODES) * n), x), rest)
    return ca.Function(
        "closed_loop_model_step",
        [x_ref0, x_ref1, x, u, h, p],
        [solved[MODEL_STAGE * n :], solved[: MODEL_STAGE * n]],
        ["x_ref0", "x_ref1", "x", "u", "h", "p"],
        ["x_next", "stage"],
    )
