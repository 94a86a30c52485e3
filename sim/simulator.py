"""Closed-loop elastic-joint simulation: the paper's controller at the control rate, the plant
integrated by RK4 with substeps, torque held over each control period (zero-order hold).

One control period is a compiled CasADi Function (measurement, velocity by backward difference,
feedback, drive saturation, plant integration); ``mapaccum`` rolls it out over the whole motion
without a Python loop per step.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from biorob_ocp.common.compile import compiled
from biorob_ocp.common.config import Reaction, SafetySettings
from biorob_ocp.common.files import PlannedMotion
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.robot.symbolic import rk4
from biorob_ocp.sim.closed_loop import CLOSED_LOOP_STATE, closed_loop_parameters, closed_loop_rest
from biorob_ocp.sim.collision import (
    CollisionOutcome,
    detection_step,
    outcome,
    place_contact,
    reaction_setpoints,
    thresholds,
)
from biorob_ocp.sim.controller import KINDS, ControlReference, control_reference, feedback_torque, observer_compensation
from biorob_ocp.sim.scenarios import external_torque, plant_factors

SETPOINTS = 15  # the controller's tracked values per joint: q, dq, theta, dtheta, feed-forward, 10 gains
CONTACT_PARAMS = 10  # per step: stiffness (0: no contact), 1 / mass, clamped, anchor, direction, compensating


@lru_cache(maxsize=16)
def closed_loop_step(
    robot: RobotModel,
    dt: float,
    substeps: int,
    resolution: float,
    observer: bool = False,
    plant: RobotModel | None = None,
    contact: int | None = None,
) -> ca.Function:
    """``(s, r, p) -> (s_next, y)`` for one control period of the controller on ``robot`` and the
    plant ``plant`` (default: ``robot``) times its factors.

    s = (x (4n), measured q and theta of the previous period (2n), integral of the q error (n),
    the momentum observer's integral (n));
    r = what the controller tracks, the same for every plant (:attr:`Tracking.setpoints`): (q_d,
    dq_d, theta_d, dtheta_d, feed-forward, gains (10n), planned payload);
    p = the run's: (tau_ext, plant payload, noise (2n), observer gain [1/s], plant factors (2n + 2,
    :func:`~.scenarios.plant_factors`), the damping's bound [Nm]);
    y = (applied torque, commanded torque, estimated link disturbance, the drive's torque (after
    saturation, nominal motor constant), the encoder readings of q and theta (2n)).

    The drive converts the command with the nominal motor constant and saturates it (torque,
    current, voltage after the plant's back-EMF); the plant's motors deliver that times their
    constant's factor. The integral stops while the drive saturates (anti-windup). One compiled
    step serves every plant of a Monte-Carlo run.

    ``observer``: a generalised-momentum disturbance observer on the link side (nominal model,
    planned payload) estimates the torque ``tau_d`` the model misses (payload, masses, friction,
    the springs' error), ``r' = K_o (tau_d - r)``; the springs are then asked for ``-tau_d`` more:
    the motor set-point moves by the exact inverse spring (eq 13) and the feed-forward by the
    spring torque, so a gravity error leaves no static error.

    ``contact``: a body region in the way of the chain point ``contact`` (its column of
    :meth:`~biorob_ocp.robot.symbolic.SymbolicModel.chain`): s gains the region's displacement
    along the contact's direction u and its rate (2); p gains the contact (``CONTACT_PARAMS``: the
    region's stiffness k [N/m], 0 while it is not there, 1/m_H [1/kg], clamped (1: its mass does
    not move), the anchor p0 [m] (3), u (3), and 1 while the observer's estimate is compensated, 0
    once a collision is detected: the contact is not a model error to push through); y gains the
    contact force [N]. The region is a
    plane through p0 normal to u that only pushes: ``F = k max(u . (p(q) - p0) - y, 0)`` on the arm
    along -u through the point's Jacobian, ``m_H y'' = F`` on the region.
    """
    n = robot.n
    sym = robot.symbolic
    extra_s, extra_p = (0, 0) if contact is None else (2, CONTACT_PARAMS)
    s = ca.SX.sym("s", 8 * n + extra_s)
    r, p = ca.SX.sym("r", SETPOINTS * n + 1), ca.SX.sym("p", 5 * n + 5 + extra_p)
    x, previous, integral, momentum_integral = s[: 4 * n], s[4 * n : 6 * n], s[6 * n : 7 * n], s[7 * n : 8 * n]
    q_d, dq_d, th_d, dth_d, ff = (r[i * n : (i + 1) * n] for i in range(5))
    gains = ca.reshape(r[5 * n : 15 * n], n, 2 * KINDS)  # row j: joint j's gains (column-major)
    planned_payload = r[15 * n]
    tau_ext, payload, noise, observer_gain = p[:n], p[n], p[n + 1 : 3 * n + 1], p[3 * n + 1]
    factors, motor_constant, bound = p[3 * n + 2 : 5 * n + 3], p[5 * n + 3], p[5 * n + 4]

    measured = ca.vertcat(x[:n], x[2 * n : 3 * n]) + noise
    if resolution > 0:
        measured = ca.floor(measured / resolution + 0.5) * resolution
    rates = (measured - previous) / dt
    q_m, dq_m = measured[:n], rates[:n]
    coupling = ca.DM(robot.coupling)
    disturbance = ca.DM.zeros(n)
    if observer:
        momentum, coriolis_t = sym.momentum(q_m, dq_m, planned_payload)
        disturbance = observer_gain * (momentum - momentum_integral)
        tau_spring = sym.spring_torque(measured[n:] - q_m - coupling @ q_m)
        momentum_rate = (
            tau_spring
            + coupling.T @ tau_spring
            - sym.gravity(q_m, planned_payload)
            - ca.DM(robot.joint_friction) * dq_m
            + coriolis_t
            + disturbance
        )
        momentum_integral = momentum_integral + dt * momentum_rate
        compensated = disturbance if contact is None else p[5 * n + 5 + CONTACT_PARAMS - 1] * disturbance
        th_d, extra = observer_compensation(robot, q_d, th_d, compensated)
        ff = ff + extra
    error = ca.horzcat(integral, q_d - q_m, dq_d - dq_m, th_d - measured[n:], dth_d - rates[n:])
    command = feedback_torque(ff, gains, error, bound)
    lower, upper = robot.drive_limits(1.0).torque_range(motor_constant * x[3 * n :])
    delivered = ca.fmin(ca.fmax(command, lower), upper)
    saturated = ca.fabs(delivered - command) > 0
    integral = integral + ca.if_else(saturated, 0, dt * (q_d - q_m))
    applied = motor_constant * delivered

    plant_sym = (plant or robot).symbolic
    if contact is None:
        x = rk4(lambda state: plant_sym.plant_ode(state, applied, tau_ext, payload, factors), x, dt, substeps)
        region, force = ca.SX(0, 1), ca.SX(0, 1)
    else:
        k, inverse_mass, clamped = p[5 * n + 5], p[5 * n + 6], p[5 * n + 7]
        anchor, direction = p[5 * n + 8 : 5 * n + 11], p[5 * n + 11 : 5 * n + 14]
        q_sym = ca.SX.sym("q", n)
        at = plant_sym.chain(q_sym)[0][:, contact]
        point = ca.Function("contact_point", [q_sym], [at, ca.jacobian(at, q_sym)])

        def contact_force(state):
            """The region's push [N] and the point's Jacobian, state = (x (4n), y, dy)."""
            position, jacobian = point(state[:n])
            return k * ca.fmax(ca.dot(direction, position - anchor) - state[4 * n], 0), jacobian

        def rates(state):
            push, jacobian = contact_force(state)
            on_arm = -jacobian.T @ direction * push
            arm = plant_sym.plant_ode(state[: 4 * n], applied, tau_ext + on_arm, payload, factors)
            return ca.vertcat(arm, state[4 * n + 1], (1 - clamped) * inverse_mass * push)

        start = ca.vertcat(x, s[8 * n :])
        force = contact_force(start)[0]
        after = rk4(rates, start, dt, substeps)
        x, region = after[: 4 * n], after[4 * n :]
    return ca.Function(
        "closed_loop_step",
        [s, r, p],
        [
            ca.vertcat(x, measured, integral, momentum_integral, region),
            ca.vertcat(applied, command, disturbance, delivered, measured, force),
        ],
        ["s", "r", "p"],
        ["s_next", "y"],
    )


@dataclass(frozen=True)
class Simulation:
    """A closed-loop run. Arrays over the control steps, shape (N, n) unless said.

    ``x`` holds the plant state at each step's start, ``tau_m`` the torque applied over the step.
    ``diverged`` names why the run stopped early (NaN, a joint far past its limit), else "".
    """

    t: np.ndarray  # (N,) [s]
    x: np.ndarray  # (N, 4n)
    tau_m: np.ndarray  # applied [Nm]
    tau_cmd: np.ndarray  # commanded, before saturation [Nm]
    tau_ext: np.ndarray
    payload: np.ndarray  # (N,) plant payload [kg]
    reference: ControlReference
    diverged: str = ""
    disturbance: np.ndarray | None = None  # the observer's estimate of the link disturbance [Nm]
    measured: np.ndarray | None = None  # (N, 2n) encoder readings of q and theta [rad]
    drive_torque: np.ndarray | None = None  # the drive's torque, as its current reads [Nm]
    planned_payload: np.ndarray | None = None  # (N,) the payload the plan (and a log) assumes [kg]
    tip: np.ndarray | None = None  # (N, 3) the tip [m] (the controller's kinematics)
    reference_tip: np.ndarray | None = None  # (N, 3) where the reference puts the tip [m]
    contact_force: np.ndarray | None = None  # (N,) a collision scenario's contact force [N]
    collision: CollisionOutcome | None = None  # what a collision scenario's contact did

    @property
    def q(self):
        return self.x[:, : self.tau_m.shape[1]]


def rest_state(robot: RobotModel, q: np.ndarray, payload: float, factors: np.ndarray) -> np.ndarray:
    """The plant at rest at q: its springs (stiffness times their factors) carry its gravity
    (link masses times theirs)."""
    n = robot.n
    gravity = np.array(robot.symbolic.plant_gravity(q, payload, factors[:n])).ravel()
    tau_e = robot.spring_torque_from_link_torque(gravity) / factors[n : 2 * n]
    return np.concatenate([q, np.zeros(n), robot.motor_angles_from_spring_torque(q, tau_e), np.zeros(n)])


def held_rest(
    robot: RobotModel,
    plant: RobotModel,
    q: np.ndarray,
    theta: np.ndarray,
    planned_payload: float,
    payload: float,
    factors: np.ndarray,
    gains: np.ndarray,
    observer_gain: float,
    bound: float,
) -> np.ndarray:
    """The plant held at rest at q by the controller (reference at rest at (q, theta), the nominal
    holding torque as feed-forward, ``gains`` (n, 10), the damping's ``bound`` [Nm]): its state,
    integral and observer estimate (6n, :func:`~biorob_ocp.sim.closed_loop.closed_loop_rest`), from
    its static rest."""
    zero = np.zeros(robot.n)
    params = closed_loop_parameters(planned_payload, payload, factors, gains[None], observer_gain, bound)[0]
    guess = np.concatenate([rest_state(plant, q, payload, factors), np.zeros((CLOSED_LOOP_STATE - 4) * robot.n)])
    held = closed_loop_rest(robot, None if plant is robot else plant)(
        np.concatenate([q, zero, theta, zero]), robot.static_torque(q, planned_payload), params, guess
    )
    return held.full().ravel()


def held_start(
    robot: RobotModel,
    plant: RobotModel,
    reference: ControlReference,
    planned_payload: float,
    payload: float,
    factors: np.ndarray,
    observer_gain: float,
    bound: float,
) -> np.ndarray:
    """The simulator's state (:func:`closed_loop_step`) at the reference's first point, held there
    by the controller as before a move (:func:`held_rest`)."""
    n = robot.n
    held = held_rest(
        robot,
        plant,
        reference.q[0],
        reference.theta[0],
        planned_payload,
        payload,
        factors,
        reference.gains[0],
        observer_gain,
        bound,
    )
    x, integral, estimate = held[: 4 * n], held[4 * n : 5 * n], held[5 * n :]
    momentum_integral = -estimate / observer_gain if observer_gain > 0 else np.zeros(n)  # r = -K_o I at rest
    return np.concatenate([x, x[:n], x[2 * n : 3 * n], integral, momentum_integral])


def extend_with_hold(motion: PlannedMotion, hold: float, dt: float) -> PlannedMotion:
    """The motion on the control grid, followed by ``hold`` seconds at rest at its last point."""
    t = np.arange(int(np.ceil((motion.t[-1] - motion.t[0] + hold) / dt)) + 1) * dt + motion.t[0]
    on_grid = motion.resampled(t)
    after = t > motion.t[-1]
    for rates in (on_grid.dq, on_grid.dtheta):
        rates[after] = 0.0
    return on_grid


@dataclass(frozen=True)
class Tracking:
    """What the controller tracks, whatever the plant: the motion on the control grid with the
    hold after it, and its set-points, feed-forward and gain schedule."""

    motion: PlannedMotion
    reference: ControlReference
    setpoints: np.ndarray  # (N, 10n + 1): the closed loop's ``r`` at each step (:func:`closed_loop_step`)
    tip: np.ndarray  # (N, 3) where the reference puts the tip [m]


def tracking(robot: RobotModel, motion: PlannedMotion, settings) -> Tracking:
    """The controller's set-up for ``motion`` (eq 15 map, gain schedule): done once per plan, then
    shared by every plant it is simulated on."""
    on_grid = extend_with_hold(motion, settings.hold_time, 1.0 / settings.rate_hz)
    ref = control_reference(robot, on_grid, settings)
    setpoints = np.column_stack(
        [
            ref.q,
            ref.dq,
            ref.theta,
            ref.dtheta,
            ref.feedforward,
            ref.gains.transpose(0, 2, 1).reshape(len(ref.q), -1),
            on_grid.payload,
        ]
    )
    return Tracking(on_grid, ref, setpoints, robot.tip_positions(ref.q))


def simulate(
    robot: RobotModel,
    motion: PlannedMotion | Tracking,
    settings,
    scenario,
    divergence_margin: float = 0.5,
    plant: RobotModel | None = None,
    safety: SafetySettings | None = None,
) -> Simulation:
    """Run the closed loop along ``motion`` (or its :func:`tracking`, set up once for many runs)
    in ``scenario`` (see :mod:`sim.scenarios`).

    The controller uses ``robot``; the plant is ``plant`` (default: ``robot``, e.g. the true arm
    beside an identified model) with the scenario's model errors. The run starts at rest at the
    motion's first point, held there by the controller (:func:`held_start`). A scenario's
    ``collision`` puts a body region in the way (:mod:`sim.collision`); ``safety`` says how the
    controller detects it and reacts (default thresholds from the same run without it).
    """
    plant = plant or robot
    dt = 1.0 / settings.rate_hz
    prepared = motion if isinstance(motion, Tracking) else tracking(robot, motion, settings)
    motion, reference = prepared.motion, prepared.reference
    n, steps = robot.n, motion.t.size
    factors = plant_factors(robot, scenario)
    payload = motion.payload * scenario.payload_factor
    tau_ext = external_torque(scenario, motion.t - motion.t[0], n)
    rng = np.random.default_rng(settings.seed if scenario.seed is None else scenario.seed)
    noise_std = np.hypot(settings.noise_std, scenario.encoder_noise_rad)
    noise = rng.normal(0.0, noise_std, (steps, 2 * n)) if noise_std > 0 else np.zeros((steps, 2 * n))
    observer_gain = 2 * np.pi * settings.observer_hz
    bound = settings.damping.bound
    run = np.column_stack(
        [tau_ext, payload, noise, np.full(steps, observer_gain), np.tile(factors, (steps, 1)), np.full(steps, bound)]
    )
    s0 = held_start(robot, plant, reference, motion.payload[0], payload[0], factors, observer_gain, bound)
    collision = scenario.collision
    contact = None
    if collision is not None:
        t = motion.t - motion.t[0]
        contact = place_contact(robot, t, reference.q, reference.dq, collision)
        run, s0 = np.hstack([run, contact.rows(t)]), np.concatenate([s0, np.zeros(2)])
    step = closed_loop_step(
        robot,
        dt,
        settings.substeps,
        settings.encoder_resolution,
        observer_gain > 0,
        None if plant is robot else plant,
        None if contact is None else contact.point,
    )
    states, outputs = rollout(step, s0, prepared.setpoints, run)
    outcome_ = None
    if contact is not None:
        safety = safety or SafetySettings()
        force, residual = outputs[:, -1], outputs[:, 2 * n : 3 * n]
        touching = np.flatnonzero(force > 0)

        def quiet() -> np.ndarray:  # the residual of the same run without the contact
            without = scenario.model_copy(update={"collision": None})
            return simulate(robot, prepared, settings, without, plant=plant).disturbance

        detected = detection_step(residual, thresholds(safety, quiet), int(touching[0])) if touching.size else None
        if detected is not None and detected + 1 < steps and safety.reaction is not Reaction.NONE:
            after = slice(detected + 1, steps)
            reacting = reaction_setpoints(robot, prepared.setpoints, prepared.tip, detected, safety, dt)
            run[after, -1] = 0.0  # the observer's estimate no longer compensated
            run[after, n] = payload[after] = payload[detected]  # the task is abandoned: no grasp, no release
            states[after], outputs[after] = rollout(step, states[detected + 1], reacting, run[after])
        outcome_ = outcome(contact, motion.t - motion.t[0], outputs[:, -1], detected)
    x = states[:, : 4 * n]
    stop, why = _divergence(robot, x, divergence_margin)
    keep = slice(0, stop)
    return Simulation(
        motion.t[keep],
        x[keep],
        outputs[keep, :n],
        outputs[keep, n : 2 * n],
        tau_ext[keep],
        payload[keep],
        reference,
        why,
        outputs[keep, 2 * n : 3 * n],
        outputs[keep, 4 * n : 6 * n],
        outputs[keep, 3 * n : 4 * n],
        motion.payload[keep],
        robot.tip_positions(x[keep, :n]),
        prepared.tip[keep],
        None if contact is None else outputs[keep, -1],
        outcome_,
    )


CHUNK = 1000  # control steps per compiled rollout call


@lru_cache(maxsize=16)
def _chunk_rollout(step: ca.Function) -> ca.Function:
    """``CHUNK`` steps in one compiled C loop (the loop, not only the step, is compiled).
    ``-fno-semantic-interposition`` lets the compiler inline the generated code's own helpers
    (``sq``, ``fmin``, ``fmax``, ``fabs``, ``copy``: 150 calls a step through the PLT before): 12 %
    faster (measured); the states move by round-off only (1e-10 rad over a 9 s run: the multiply-adds
    the inlined helpers let it fuse)."""
    return compiled(step.mapaccum("rollout", CHUNK), ("-O3", "-march=native", "-fno-semantic-interposition"))


def rollout(step: ca.Function, s0: np.ndarray, *inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Apply ``step`` along the rows of its ``inputs`` (after the state, each (N, size)); returns
    the state at each step's start (N, ns) and the outputs (N, ny). Rolled out in chunks of a
    cached ``mapaccum``, the inputs read in place (the last chunk from a padded copy)."""
    steps = inputs[0].shape[0]
    inputs = [np.ascontiguousarray(a, dtype=float) for a in inputs]
    chunk_rollout = _chunk_rollout(step)
    states = np.empty((steps + 1, s0.size))
    outputs = np.empty((steps, chunk_rollout.size1_out(1)))
    states[0] = s0
    # zero-copy evaluation: a column-major (rows x CHUNK) CasADi matrix is a C-order (CHUNK, rows) array
    buffer, evaluate = chunk_rollout.buffer()
    for first in range(0, steps, CHUNK):
        rows, count = slice(first, first + CHUNK), min(CHUNK, steps - first)
        start = np.array(states[first])
        buffer.set_arg(0, memoryview(start))
        if count == CHUNK:  # read and written in place
            chunk_inputs, chunk_states, chunk_outputs = (
                [a[rows] for a in inputs],
                states[first + 1 :][:CHUNK],
                outputs[rows],
            )
        else:  # the last rows, padded by repeating the last one, through scratch arrays
            chunk_inputs = [np.vstack([a[rows], np.repeat(a[-1:], CHUNK - count, axis=0)]) for a in inputs]
            chunk_states, chunk_outputs = np.empty((CHUNK, s0.size)), np.empty((CHUNK, outputs.shape[1]))
        for i, a in enumerate(chunk_inputs, start=1):
            buffer.set_arg(i, memoryview(a))
        buffer.set_res(0, memoryview(chunk_states))
        buffer.set_res(1, memoryview(chunk_outputs))
        evaluate()
        if count < CHUNK:
            states[first + 1 :] = chunk_states[:count]
            outputs[first:] = chunk_outputs[:count]
    return states[:steps], outputs


def _divergence(robot: RobotModel, x: np.ndarray, margin: float) -> tuple[int, str]:
    """First step where the state is not finite or a joint is ``margin`` rad past its limit."""
    n = robot.n
    q = x[:, :n]
    centre, half_range = (robot.q_upper + robot.q_lower) / 2, (robot.q_upper - robot.q_lower) / 2 + margin
    with np.errstate(invalid="ignore"):
        distance = np.abs(q - centre) / half_range  # > 1: past a limit by more than the margin
        if np.isfinite(x).all() and np.max(distance) <= 1.0:
            return len(x), ""  # the common case, by whole-array reductions (0.34 ms instead of 0.75)
        past = distance > 1.0
    bad_value = ~np.all(np.isfinite(x), axis=1)
    bad = bad_value | past.any(axis=1)
    if not bad.any():
        return len(x), ""
    i = int(np.argmax(bad))
    if bad_value[i]:
        return i, f"the state is not finite at step {i}"
    j = int(np.argmax(past[i]))
    return i, (
        f"joint {j + 1} reached {q[i, j]:.2f} rad at step {i}, more than {margin} rad past its "
        f"limits [{robot.q_lower[j]:.2f}, {robot.q_upper[j]:.2f}]"
    )
