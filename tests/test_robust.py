"""The multi-model OCP (``--method robust``): its model plants under the controller, its rests,
its refusals, and a robust plan judged on plants it never saw."""

import dataclasses
import socket

import casadi as ca
import numpy as np
import pytest
import yaml
from conftest import ROOT, TASK, one_error_line, run_cli_on_variant

from biorob_ocp import load_task, ocp, plan
from biorob_ocp.common import cluster
from biorob_ocp.common.config import ScenarioConfig
from biorob_ocp.common.progress import announcing
from biorob_ocp.planning.planner import GAIN_ROUNDS, Method, plan_summary
from biorob_ocp.problems import MultiModel, problem_for
from biorob_ocp.problems.backed_off import DriveBackOff, plant_at, spread
from biorob_ocp.problems.model_plants import closed_loop_jacobian, closed_loop_model_step
from biorob_ocp.problems.multi_model import REACH, sensitive_directions
from biorob_ocp.sim.scenarios import sample_plants
from biorob_ocp.sim.simulator import simulate, tracking
from biorob_ocp.verification.checks import judged_window, rest_windows, verify_on_plant

P2P = ROOT / "configs" / "point_to_point.yaml"
HEAVY_SOFT = ScenarioConfig(
    payload_factor=1.2,
    link_mass_factor={1: 1.1, 2: 0.9, 3: 1.1, 4: 1.0},
    stiffness_factor={1: 0.9, 2: 0.9, 3: 1.1, 4: 0.9},
    friction_factor=2.0,
    motor_constant_factor=0.95,
)


@pytest.fixture(scope="module")
def small_p2p():
    """The point-to-point move on 40 intervals (a robust solve of seconds, not minutes), its robust
    plan the multi-model one holding its models' tips within half the check's tolerance."""
    return load_task(P2P).variant(
        optimal={"intervals_per_phase": 40, "robust": {"formulation": "multi-model", "settle_share": 0.5}}
    )


def p2p_variant(extra: dict) -> str:
    """The point-to-point task's YAML with ``extra`` merged in at the top level."""
    raw = yaml.safe_load(P2P.read_text())
    for key, value in extra.items():
        raw[key] = {**raw.get(key, {}), **value} if isinstance(value, dict) else value
    return yaml.safe_dump(raw)


def first_move(problem):
    return next(item for item in problem.schedule() if isinstance(item, ocp.Move))


def test_a_model_plant_equal_to_the_nominal_one_follows_the_nominal_plan(small_p2p):
    """Oracle: with no model error the plant under the controller has nothing to correct: it moves
    as the nominal OCP solution does (same dynamics, its own finer RK4 steps, the Hermite
    reference), apart from the nominal nodes' own discretisation error (their gap to a fine
    re-integration, measured by the planner)."""
    nominal = plan(small_p2p, Method.OPTIMAL, verified=False)
    values = nominal.solution.solutions[0].values
    problem = MultiModel(small_p2p, problem_for(small_p2p), plants=(ScenarioConfig(),))
    move = first_move(problem)
    tr = ocp.build_ocp(problem, move, list(values.T)).transcription
    ((states, _),) = problem.model_guess(tr, move, values)
    n = small_p2p.robot.n
    nodes = states[: 4 * n, :: tr.model_substeps]
    assert tr.model_substeps >= 1 and nodes.shape == values.X.shape
    assert np.abs(states[5 * n :]).max() < 1e-6  # the observer sees no disturbance [Nm]
    bound = 2.0 * nominal.report.reintegration_error_rad
    assert 0 < bound < 1e-3
    assert np.abs(nodes[:n] - values.X[:n]).max() < bound  # joint angles [rad]
    # the motor side's faster mode carries more of the intervals' discretisation error, and the
    # damping's stiff gains answer the link's share of it there (measured 6.7x the bound; 3.4x without)
    assert np.abs(nodes[2 * n : 3 * n] - values.X[2 * n : 3 * n]).max() < 8 * bound


@pytest.mark.parametrize("base_gains", [False, True])
def test_a_model_plant_predicts_the_simulator(small_p2p, base_gains):
    """Agreement with an independent computation: a plant's error (20 % payload) moves the closed
    loop away from the nominal one; the model plant (its gains scheduled along the plan's path)
    predicts that deviation as the simulator, run at 10 kHz so that its controller's sampling
    vanishes, finds it: within 5 % on the joint angles (measured 2.4 %, on the base gains too).
    Both start held at rest by the controller. The nominal runs agree too. On the base gains (the
    robust solve's first step, ``on_base_gains``) the model must match the simulator without the
    damping (``damping.bound: 0``)."""
    task = small_p2p.variant(
        optimal={"drive_margin": 0.7}, simulation={"lqr": {"integral": 3e5}, "rate_hz": 10000.0, "hold_time": 0.05}
    )
    nominal = plan(task, Method.OPTIMAL, verified=False)
    values, n = nominal.solution.solutions[0].values, task.robot.n
    settings = (task.variant(simulation={"damping": {"bound": 0}}) if base_gains else task).config.simulation

    def runs(plant):
        problem = MultiModel(task, problem_for(task), plants=(plant,), paths=(values.X[:n],))
        problem = problem.on_base_gains() if base_gains else problem
        move = first_move(problem)
        tr = ocp.build_ocp(problem, move, list(values.T)).transcription
        ((states, _),) = problem.model_guess(tr, move, values)
        steps = np.repeat(tr.interval_lengths(values.T), tr.model_substeps) / tr.model_substeps
        t_model = np.concatenate([[0.0], np.cumsum(steps)])
        sim = simulate(task.robot, nominal.motion, settings, plant)
        assert np.abs(sim.tau_cmd - sim.drive_torque).max() == 0  # no saturation: the model has none
        t = sim.t - sim.t[0]
        inside = t <= t_model[-1]
        return np.array([np.interp(t[inside], t_model, states[i]) for i in range(n)]).T, sim.x[inside, :n]

    model_0, sim_0 = runs(ScenarioConfig())
    model, sim = runs(ScenarioConfig(payload_factor=1.2))
    # [rad]: the model's own Radau steps (here one per 11 ms interval) smooth out the closed loop's
    # fast ringing modes (200-300 rad/s): measured 4.0e-3 (1.2e-3 at two steps per interval)
    assert np.abs(model_0 - sim_0).max() < 5e-3
    effect = np.abs(sim - sim_0).max()
    assert effect > 3e-3  # [rad]: the error shows
    assert np.abs((model - model_0) - (sim - sim_0)).max() < 0.05 * effect


def test_the_base_gains_step_drops_only_the_damping(small_p2p):
    """The robust solve's first step (``on_base_gains``) keeps the controller's base gains (the
    damped problem's, exactly) and drops the damping's extra gains and bound; a task without
    damping has no such step (one solve less)."""
    from biorob_ocp.sim.controller import KINDS

    problem = MultiModel(small_p2p, problem_for(small_p2p), plants=(HEAVY_SOFT,))
    move = first_move(problem)
    path = move.x_start[None, : small_p2p.robot.n]
    damped, base = problem._gains(path, move.payload), problem.on_base_gains()._gains(path, move.payload)
    assert np.abs(damped[..., KINDS:]).max() > 0 and problem._bound > 0
    assert np.all(base[..., KINDS:] == 0) and problem.on_base_gains()._bound == 0
    np.testing.assert_array_equal(base[..., :KINDS], damped[..., :KINDS])
    undamped = small_p2p.variant(simulation={"damping": {"bound": 0}})
    assert MultiModel(undamped, problem_for(undamped), plants=(HEAVY_SOFT,)).on_base_gains() is None


def held_model(task, at_end: bool = False):
    """``HEAVY_SOFT`` as the model plant of the task's first move (0.5 s long), held at its start
    (or its end): the transcription, the reference and the holding torque there, the plant's rest
    (6n) and its steps' parameters with the gains there."""
    problem = MultiModel(task, problem_for(task), plants=(HEAVY_SOFT,))
    move = first_move(problem)
    tr = ocp.build_ocp(problem, move, [0.5]).transcription
    n = task.robot.n
    reference = move.x_end if at_end else move.x_start
    u = task.robot.static_torque(reference[:n], move.payload)
    rest = problem._rest(reference[:n], move.payload, HEAVY_SOFT)
    gains = np.repeat(problem._gains(reference[None, :n], move.payload), tr.intervals, axis=0)
    return tr, reference, u, rest, problem._params(tr, HEAVY_SOFT, gains)


@pytest.mark.parametrize("integral", [3e5, 0.0])
def test_a_model_plant_at_its_own_rest_stays_there(small_p2p, integral):
    """Static equilibrium: a heavier, softer plant held at its own rest under the controller (springs
    deflected by its own gravity, the observer's estimate its gravity error, the integral its motors'
    error) under the nominal holding torque does not move; with the integral action it holds the
    link exactly on the reference, without it (the observer alone) a little off."""
    task = small_p2p.variant(simulation={"lqr": {"integral": integral}})
    tr, reference, u, rest, params = held_model(task)
    n = task.robot.n
    assert np.abs(rest[2 * n : 3 * n] - reference[2 * n : 3 * n]).max() > 1e-3  # the plant's springs sag further
    static_error = np.abs(rest[:n] - reference[:n]).max()
    assert static_error < 1e-9 if integral else 1e-4 < static_error < 1e-2, static_error
    assert np.abs(rest[5 * n :]).max() > 1e-2  # the observer carries it [Nm]
    step, x = closed_loop_model_step(task.robot), rest
    for r in range(3 * tr.model_substeps):
        x = step(reference, reference, x, u, 0.5 / tr.intervals, params[r])[0].full().ravel()
    still = np.r_[0 : 4 * n, 4 * n : 5 * n if integral else 4 * n, 5 * n : 6 * n]  # with no gain the integral drifts
    np.testing.assert_allclose(x[still], rest[still], atol=1e-9)


def radau_growth(z):
    """Radau IIA's (two stages) stability function: one step's growth of ``x' = lambda x``, z = lambda h."""
    return (1 + z / 3) / (1 - 2 * z / 3 + z**2 / 6)


@pytest.mark.parametrize("h", [2e-4, 0.02])
def test_the_model_step_grows_as_radau_iia_on_the_closed_loop_poles(small_p2p, h):
    """Agreement with an independent computation: one model plant step of ``h`` [s] (its implicit
    equations solved by Newton's method) near its held rest, differenced, has the eigenvalues
    ``R(lambda h)`` of Radau IIA's stability function at the poles of the closed loop's rates
    linearised there (the link accelerations tied to the state by their residual). At 20 ms the
    damping's fast poles lie where RK4 would diverge, and the step damps them (L-stability)."""
    tr, reference, u, rest, params = held_model(small_p2p)
    robot, params, n = small_p2p.robot, params[0], small_p2p.robot.n
    params[-2:] = (0.0, 1.0)  # one step over the whole interval
    poles = np.linalg.eigvals(closed_loop_jacobian(robot)(reference, rest, np.zeros(n), u, params).full())
    eps, step = 1e-6, closed_loop_model_step(robot)
    columns = [
        (
            step(reference, reference, rest + eps * e, u, h, params)[0]
            - step(reference, reference, rest - eps * e, u, h, params)[0]
        )
        .full()
        .ravel()
        / (2 * eps)
        for e in np.eye(rest.size)
    ]
    growth = np.linalg.eigvals(np.column_stack(columns))
    np.testing.assert_allclose(np.sort(np.abs(growth)), np.sort(np.abs(radau_growth(poles * h))), atol=1e-4)
    if h > 0.01:
        z = poles * h
        assert np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24).max() > 10  # RK4 would diverge
        assert np.sum(np.abs(growth) < 0.3) >= np.sum(np.abs(z) > 5) > 0  # the fast ones die out


def test_the_settling_rows_predict_where_an_arriving_model_plant_moves_its_tip(small_p2p):
    """What the settling rows approximate, they predict: the rows that bound a model plant's tip
    after the move's arrival (its closed loop linearised at its held rest, carried on by the matrix
    exponential) against the same closed loop integrated without linearising (its Radau steps at
    0.5 ms) from a state a little off that rest, over the window the check judges at the goal (the
    whole hold). Each tip offset is within 1 % of the largest. This checks the linearisation, the
    exponential and the window, not the closed loop's rates: those are held to the simulator, an
    independent implementation, by ``test_a_model_plant_predicts_the_simulator``."""
    task, n = small_p2p, small_p2p.robot.n
    problem = MultiModel(task, problem_for(task), plants=(HEAVY_SOFT,))
    move, end = first_move(problem), ca.MX.sym("end", 6 * n)
    ((name, rows, lower, upper),) = problem._settling(end, move, HEAVY_SOFT, "")
    tr, reference, u, rest, params = held_model(task, at_end=True)
    np.testing.assert_allclose(rest, problem._rest(move.x_end[:n], move.payload, HEAVY_SOFT))
    assert name == "tip settled at 'goal'" and np.allclose(lower, -upper)
    np.testing.assert_allclose(upper, 0.25e-3)  # the task's share, 0.5, of half the 1 mm peak-to-peak
    band = problem._rest_band(move.x_end[:n], move.payload)  # (this task has no integral gain: that
    offset = 0.1 * np.where(np.isfinite(band), band, 0.0) * np.random.default_rng(3).standard_normal(6 * n)  # is free)
    predicted = ca.Function("rows", [end], [rows])(rest + offset).full().reshape(-1, 3)
    times = np.linspace(*task.judged_after_arrival("goal"), len(predicted))
    h, params = 5e-4, params[0]
    params[-2:] = (0.0, 1.0)  # each step over its whole length h
    step, x, q = closed_loop_model_step(task.robot), rest + offset, [(rest + offset)[:n]]
    for _ in range(int(round(times[-1] / h))):
        x = step(reference, reference, x, u, h, params)[0].full().ravel()
        q.append(x[:n])
    q = np.array(q)[np.rint(times / h).astype(int)]
    moved = task.robot.tip_positions(q) - task.robot.tip_positions(rest[None, :n])
    assert np.abs(predicted).max() > 1e-5  # the offset moves the tip by tens of microns
    np.testing.assert_allclose(moved, predicted, atol=0.01 * np.abs(predicted).max())


def test_the_planned_grasp_is_where_the_check_judges_it():
    """One rule for where pick and place are judged: the window after the arrival that the
    robust models are held to (``Task.judged_after_arrival``) is the one the check finds in a
    closed-loop run of the optimal plan, where the payload starts to change (to the simulator's
    step)."""
    task = load_task(TASK)
    planned = plan(task, Method.OPTIMAL)
    summary = plan_summary(task, planned)
    run = verify_on_plant(task, planned.motion, summary, ScenarioConfig())
    windows = rest_windows(task, summary, float(run.sim.t[-1]))
    for name in ("pick", "place"):
        judged = np.array(judged_window(task, name, windows[name], run.sim))
        np.testing.assert_allclose(judged, windows[name][0] + np.array(task.judged_after_arrival(name)), atol=1.5e-3)


@pytest.fixture(scope="module")
def p2p_plans(small_p2p):
    """The point-to-point move's optimal plan and its robust plans (3 models: the nominal one and
    the set's two corners) with and without a 2-sigma drive back-off, 16 plants of another seed
    than the planner's, and what the robust plans announced to a progress display."""
    task = small_p2p.variant(
        optimal={
            "robust": {"formulation": "multi-model", "models": 3, "seed": 1, "pass_rate": 0.5, "samples": 16},
            "drive_margin": 0.9,
        }
    )
    plans, heard = {"optimal": plan(task, Method.OPTIMAL)}, []
    for sigmas in (0.0, 2.0):
        with announcing(heard.append):
            plans[f"robust {sigmas:g}"] = plan(
                task.variant(optimal={"robust": {"drive_back_off": sigmas}}), Method.ROBUST
            )
    return task, plans, sample_plants(task.config.uncertainty, task.robot.n, 16, 7), heard


def test_a_robust_plan_names_its_solve_rounds(p2p_plans):
    """The progress display is told each step of the robust plans: the nominal seed, the solve on
    the base gains (the default controller damps), then each round."""
    heard = p2p_plans[3]
    rounds = [step for step in heard if step.startswith("robust solve ")]
    assert heard[0] == "the nominal seed" and heard.count("the nominal seed") == 2
    assert heard[1] == "robust solve on the base gains (it seeds the damped ones), 3 models"
    assert heard[2] == f"robust solve 1 (of at most {GAIN_ROUNDS}), 3 models"
    assert len(rounds) >= 2 * 2  # both plans: the base gains and at least one damped round each


def unseen_runs(task, planned, plants):
    return [verify_on_plant(task, planned.motion, plan_summary(task, planned), plant) for plant in plants]


def test_robust_plan_lands_on_plants_it_never_saw(p2p_plans):
    """The robust plan against the optimal one, both judged in closed loop on plants the planner
    never saw: the robust plan passes more of them, for a longer move (the price of robustness)."""
    task, plans, plants, _ = p2p_plans
    optimal, robust = plans["optimal"], plans["robust 0"]
    passed = {
        name: sum(run.passed for run in unseen_runs(task, plans[name], plants)) for name in ("optimal", "robust 0")
    }
    assert robust.method is Method.ROBUST and robust.report.objective > optimal.report.objective
    assert passed["robust 0"] >= passed["optimal"] + 4, passed


def test_the_drive_back_off_keeps_unseen_plants_motors_within_their_limit(p2p_plans):
    """With the back-off every unseen plant's motors stay within their speed limit, for a plan at
    most 5 % longer. Measured: 662.8 and 670.5 rad/s at most without and with it, 0.5358 and 0.5410
    s; before each round's back-off covered the earlier plans' (:meth:`DriveBackOff.covering`), one
    plant reached 737.7 rad/s with it (the four rounds before that: 747 and 653 rad/s)."""
    task, plans, plants, _ = p2p_plans
    speeds = [
        max(c.max for c in run.checks if c.name == "motor speed")
        for run in unseen_runs(task, plans["robust 2"], plants)
    ]
    assert max(speeds) <= task.robot.max_motor_speed.min()
    assert plans["robust 2"].trajectory.duration <= 1.05 * plans["robust 0"].trajectory.duration


def test_plant_offsets_span_the_set_from_the_nominal_plant(small_p2p):
    """-1 and 1 are each factor's bounds, 0 the nominal plant, beyond is clipped to the set."""
    band, n = small_p2p.config.uncertainty, small_p2p.robot.n
    for offset, pick in ((-1.0, 0), (1.0, 1), (-7.0, 0), (7.0, 1)):
        plant = plant_at(band, n, np.full(3 + 2 * n, offset))
        assert plant.payload_factor == band.range("payload_factor")[pick]
        assert plant.friction_factor == band.range("friction_factor")[pick]
        assert set(plant.stiffness_factor.values()) == {band.range("stiffness_factor")[pick]}
    nominal = plant_at(band, n, np.zeros(3 + 2 * n))
    assert nominal.payload_factor == nominal.friction_factor == nominal.motor_constant_factor == 1.0


def test_the_most_sensitive_direction_rings_most_at_the_final_rest(small_p2p):
    """The direction found by central differences is the simulator's worst: a plant along it (on
    the worse side: the response is not symmetric) leaves the tip moving more at the final rest than
    plants as far along any factor alone or along random directions, either way (the nominal
    optimum of the point-to-point move)."""
    task = small_p2p
    nominal = plan(task, Method.OPTIMAL, verified=False)
    direction = sensitive_directions(task, nominal.motion, 1)[0]
    band, n = task.config.uncertainty, task.robot.n

    def ringing(offset):
        run = verify_on_plant(task, nominal.motion, plan_summary(task, nominal), plant_at(band, n, offset))
        return run.metrics["residual_oscillation_mm"]

    worst = max(ringing(side * REACH * direction) for side in (1, -1))
    others = [REACH * e for e in np.eye(3 + 2 * n)]
    others += [REACH * d / np.linalg.norm(d) for d in np.random.default_rng(0).normal(size=(6, 3 + 2 * n))]
    assert worst > max(max(ringing(o), ringing(-o)) for o in others)


def test_the_linearized_spread_of_the_motor_rate_matches_monte_carlo(small_p2p):
    """The first-order spread of the motor rate over the set (22 runs at the factors' bounds)
    against its standard deviation over 64 random plants of the set, along the nominal optimum: at
    the peak of each joint's spread they agree within 25 %, and the 2-sigma envelope holds the
    peak motor rate of at least 85 % of the plants on every joint (measured 89-100 % with the
    damping, 93-100 % without)."""
    task = small_p2p
    nominal = plan(task, Method.OPTIMAL, verified=False)
    n, settings = task.robot.n, task.config.simulation

    def rate(sim):
        return sim.x[:, 3 * n : 4 * n]

    t, sigma = spread(task, nominal.motion, rate)
    prepared = tracking(task.robot, nominal.motion, settings)
    nominal_rate = rate(simulate(task.robot, prepared, settings, plant_at(task.config.uncertainty, n, np.zeros(11))))
    runs = np.array(
        [
            rate(simulate(task.robot, prepared, settings, plant))
            for plant in sample_plants(task.config.uncertainty, n, 64, 3)
        ]
    )
    peak = sigma.argmax(axis=0)
    sampled = runs.std(axis=0)[peak, np.arange(n)]
    np.testing.assert_allclose(sigma[peak, np.arange(n)], sampled, rtol=0.25)
    envelope = (np.abs(nominal_rate) + 2 * sigma).max(axis=0)
    assert (np.abs(runs).max(axis=1) <= envelope).mean(axis=0).min() >= 0.85
    assert t.size == runs.shape[1]


def test_the_drive_back_off_covers_each_interval_of_a_move(small_p2p):
    """Read at a transcription's nodes and intervals, the back-off is at least its value at every
    sample inside each interval, and no more than the largest around it."""
    task = small_p2p.variant(optimal={"robust": {"drive_back_off": 2.0}})
    nominal = plan(task, Method.OPTIMAL, verified=False)
    problem = problem_for(task)
    back_off = DriveBackOff.along(task, problem.schedule(), nominal.trajectory, nominal.motor, 2.0)
    move = first_move(problem)
    built = ocp.build_ocp(problem, move, [b - a for a, b in back_off.windows])
    rate, angle, torque = back_off.on(built.transcription, 0)
    N = built.transcription.intervals
    assert rate.shape == angle.shape == (task.robot.n, N + 1) and torque.shape == (task.robot.n, N)
    start, end = back_off.windows[0]
    edges = np.linspace(start, end, N + 1)
    for k in range(N):
        inside = (back_off.t >= edges[k]) & (back_off.t <= edges[k + 1])
        assert np.all(torque[:, k] >= back_off.torque[inside].max(axis=0, initial=0.0))
        assert np.all(rate[:, k] >= back_off.rate[inside].max(axis=0, initial=0.0))
        assert np.all(rate[:, k + 1] >= back_off.rate[inside].max(axis=0, initial=0.0))
        assert np.all(angle[:, k] >= back_off.angle[inside].max(axis=0, initial=0.0))
    assert rate.max() <= back_off.rate.max() and torque.max() <= back_off.torque.max()
    assert np.all(back_off.rate >= 0) and back_off.rate.max() > 0 and back_off.angle.max() > 0


def test_a_later_rounds_back_off_covers_the_earlier_plans_at_the_same_shares_of_each_segment():
    """Two plans of one schedule timed differently (a move of two segments, a dwell, a move): where
    the earlier back-off is larger at the same share of a segment, the covering one takes it; where
    its own is larger, it keeps that."""
    t_new, t_old = np.linspace(0.0, 4.0, 401), np.linspace(0.0, 6.0, 601)
    new_windows, old_windows = ((0.0, 1.0), (1.0, 2.0), (3.0, 4.0)), ((0.0, 2.0), (2.0, 3.0), (4.0, 6.0))

    def ramp(t, windows):  # the share of the segment t is in, plus its number
        return np.select(
            [(t >= a) & (t <= b) for a, b in windows],
            [i + (t - a) / (b - a) for i, (a, b) in enumerate(windows)],
            np.nan,
        )[:, None]

    new_rate = np.where(np.isnan(ramp(t_new, new_windows)), 0.0, 0.5)  # own: a flat 0.5 while moving
    old_rate = np.nan_to_num(ramp(t_old, old_windows))  # earlier: 0 to 3 over its segments
    new = DriveBackOff(t_new, new_rate, new_rate, new_rate, new_windows)
    old = DriveBackOff(t_old, old_rate, old_rate, old_rate, old_windows)
    covered = new.covering(old)
    moving = ~np.isnan(ramp(t_new, new_windows)[:, 0])
    share = ramp(t_new, new_windows)[moving, 0]
    for kind in ("rate", "torque", "angle"):
        np.testing.assert_allclose(getattr(covered, kind)[moving, 0], np.maximum(share, 0.5), atol=2e-2)
    assert covered.windows == new.windows and np.array_equal(covered.t, t_new)


@pytest.mark.parametrize(
    "extra, field",
    [
        ({"optimal": {"robust": {"models": 0}}}, "optimal.robust.models"),
        ({"optimal": {"robust": {"models": 12}}}, "optimal.robust.models"),
        ({"optimal": {"robust": {"settle_share": 1.5}}}, "optimal.robust.settle_share"),
        (
            {
                "uncertainty": {
                    "payload_factor": 1.0,
                    "link_mass_factor": 1.0,
                    "friction_factor": 1.0,
                    "stiffness_factor": 1.0,
                    "motor_constant_factor": 1.0,
                }
            },
            "uncertainty",
        ),
        (
            {
                "uncertainty": dict.fromkeys(
                    ("payload_factor", "link_mass_factor", "friction_factor", "stiffness_factor"), 1.0
                )
                | {"motor_constant_factor": 1.0},
                "optimal": {"robust": {"formulation": "multi-model"}},
            },
            "uncertainty",
        ),
    ],
)
def test_bad_robust_settings_are_refused_in_one_line(tmp_path, extra, field):
    """Either formulation: a set that holds the nominal plant only is refused before any solve."""
    result, path = run_cli_on_variant(
        p2p_variant(extra), tmp_path.name, "plan", "--method", "robust", "--out", tmp_path / "out"
    )
    assert one_error_line(result).startswith(f"error: {path}: {field}: ")
    assert not (tmp_path / "out").exists()


def test_the_moves_of_a_multi_model_problem_build_and_solve_alike_on_dask_workers():
    """The default task's three moves with model plants, their gains and drive back-off along the
    nominal optimum, three IPOPT iterations each: built again and solved on a local cluster's
    workers, they stop where the serial solve stops."""
    from biorob_ocp.common.cluster import Cluster
    from biorob_ocp.ocp.moves import OptimalControlFailure, solve_problem

    task = load_task(TASK).variant(optimal={"robust": {"models": 3, "selection": "random"}})
    guess = plan(task, Method.RUCKIG)
    nominal = solve_problem(problem_for(task), guess.trajectory, guess.motor)
    problem = dataclasses.replace(
        MultiModel.of(problem_for(task)).along(nominal), task=task.variant(optimal={"max_iterations": 3})
    )
    failures = []
    for scheduler in ("serial", None):
        with Cluster(scheduler) as cluster, pytest.raises(OptimalControlFailure) as failure:
            solve_problem(problem, guess.trajectory, guess.motor, cluster=cluster)
        failures.append(str(failure.value))
    assert failures[0] == failures[1] and "max_iterations in move 1 of 3" in failures[0], failures


def test_an_unreachable_scheduler_is_exit_2_before_any_solve(tmp_path, monkeypatch):
    """The default task's training plants run on ``optimal.robust.scheduler``: nothing answers there."""
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", "1s")  # nothing answers there: no need to wait 10 s
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    raw = yaml.safe_load(TASK.read_text())
    raw.setdefault("optimal", {})["robust"] = {"scheduler": address}
    text = yaml.safe_dump(raw)
    result, path = run_cli_on_variant(text, tmp_path.name, "plan", "--method", "robust", "--out", tmp_path / "out")
    line = one_error_line(result)
    assert line.startswith(f"error: {path}: optimal.robust.scheduler: ") and address in line
    assert not (tmp_path / "out").exists()


def test_a_model_that_cannot_hold_still_is_infeasible_by_name(tmp_path):
    """A multi-model plan: exit 3 before any solve, naming the model, the limit and the rest."""
    result, _ = run_cli_on_variant(
        p2p_variant(
            {"uncertainty": {"stiffness_factor": [0.2, 1.0]}, "optimal": {"robust": {"formulation": "multi-model"}}}
        ),
        tmp_path.name,
        "plan",
        "--method",
        "robust",
        "--out",
        tmp_path / "out",
    )
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 3 and len(lines) == 1, result.stderr
    assert lines[0].startswith("error: infeasible: model 1: spring deflection joint")
    assert "holding still at 'start'" in lines[0]
    assert not (tmp_path / "out").exists()


def test_the_default_controller_removes_a_gravity_model_error_within_the_dwell():
    """A 20 % heavier payload and 10 % heavier links: the default controller (integral action and
    disturbance observer) lands the filtered-cubic plan within the waypoint tolerance at the grasp
    and the release (judged at the end of the first quarter of each dwell); the paper's controller
    (proportional only) leaves a static error far outside it."""
    from biorob_ocp.common.config import ScenarioConfig as Plant

    heavy = Plant(payload_factor=1.2, link_mass_factor={j: 1.1 for j in range(1, 5)})
    task = load_task(ROOT / "configs" / "pick_place.yaml")
    paper = task.variant(simulation={"observer_hz": 0.0, "lqr": {"integral": 0.0}, "damping": {"bound": 0.0}})
    planned = plan(task, Method.FILTERED_CUBIC)
    errors = {}
    for label, variant in (("default", task), ("paper", paper)):
        run = verify_on_plant(variant, planned.motion, plan_summary(variant, planned), heavy)
        errors[label] = {c.name: c.max for c in run.checks if c.name.startswith("waypoint accuracy")}
    tolerance = task.config.verification.waypoint_tolerance_mm
    assert max(errors["default"].values()) < tolerance, errors
    assert min(errors["paper"].values()) > 3 * tolerance, errors
