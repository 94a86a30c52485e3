"""The pick-and-place OCP: derivatives, constraints, re-integration, min-time vs TOPPRA,
verification in the simulator, warm start, infeasibility."""

import json
import os
import platform
import resource
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import yaml
from conftest import ROOT, TASK, plan_optimal_variant, run_cli
from scipy.integrate import solve_ivp

from biorob_ocp import ocp, plan
from biorob_ocp.ocp.solvers.full_space import derivative_functions, nominal_dynamics
from biorob_ocp.planning.planner import Method, reference_peaks
from biorob_ocp.problems import problem_for
from biorob_ocp.sim import get_scenario, simulate, simulation_metrics
from biorob_ocp.task.definition import SegmentKind, load_task


@pytest.fixture(scope="module")
def optimal(task):
    return plan(task, Method.OPTIMAL)


def test_compiled_stage_derivatives_match_casadi_ad(task):
    """Oracle: the compiled, scattered values, Jacobian and Hessian (of the dynamics and of every
    path constraint) equal CasADi's own AD of the NLP written in MX (the lifted stage and the path
    constraints mapped over the transcription)."""
    small = task.variant(optimal={"intervals_per_phase": 4})
    problem = problem_for(small)
    move = [m for m in problem.schedule() if isinstance(m, ocp.Move)][1]
    built = ocp.build_ocp(problem, move, [0.4, 0.8, 0.4])
    tr = built.transcription
    w, objective = tr.variables(), built.objective.total(tr)
    blocks = []  # the path constraints in MX, node by node
    for block in built.constraints:
        nodes = list(block.nodes)
        torque = (
            ca.DM.zeros(tr.robot.n, len(nodes))
            if block.torque is ocp.TorqueAt.NONE
            else tr.U[:, [k - (block.torque is ocp.TorqueAt.END) for k in nodes]]
        )
        blocks.append(ca.vec(block.g.map(len(nodes))(tr.X[:, nodes], torque)))
    g, jac_g, hess_lag = derivative_functions(
        w, objective, ca.MX(0, 1), [nominal_dynamics(tr), *ocp.constraints.path_groups(tr, built.constraints)]
    )
    g_ad = ca.vertcat(tr.dynamics(), *blocks)
    rng = np.random.default_rng(3)
    x = rng.normal(size=w.shape[0]) * 0.3
    x[:3] = [0.4, 0.8, 0.4]
    lam_g = rng.normal(size=g.shape[0])
    value, jac = jac_g(x, [])
    np.testing.assert_allclose(np.array(value), np.array(ca.Function("g", [w], [g_ad])(x)), atol=1e-9)
    np.testing.assert_allclose(np.array(jac), np.array(ca.Function("j", [w], [ca.jacobian(g_ad, w)])(x)), atol=1e-9)
    auto = ca.Function("h", [w], [ca.triu(ca.hessian(0.7 * objective + ca.dot(lam_g, g_ad), w)[0])])(x)
    np.testing.assert_allclose(np.array(hess_lag(x, [], 0.7, lam_g)), np.array(auto), rtol=1e-9, atol=1e-8)


def test_plan_is_optimal_and_within_limits(task, optimal):
    robot = task.robot
    assert optimal.status.value == "optimal"
    margin = task.config.optimal.drive_margin
    peaks = reference_peaks(task, optimal)
    # the integrated plan, between the nodes too, stays within the drive limits (planned with a margin)
    assert peaks["motor_torque_nm"].max() <= margin * robot.max_torque + 1e-6
    assert peaks["current_a"].max() <= robot.max_current
    assert peaks["voltage_v"].max() <= robot.supply_voltage
    assert np.all(peaks["motor_speed_rad_s"] <= robot.max_motor_speed)
    assert np.all(peaks["spring_deflection_rad"] <= robot.max_deflection + 1e-9)
    traj = optimal.trajectory
    assert np.all(traj.q >= robot.q_lower - 1e-9) and np.all(traj.q <= robot.q_upper + 1e-9)
    tips = np.array([robot.tip_position(q) for q in traj.q[::5]])
    assert tips[:, 2].min() >= task.config.table_height - 1e-6
    # it ends at full rest at home, with the springs settled
    end = np.concatenate([traj.q[-1], traj.dq[-1], optimal.motor.theta[-1], optimal.motor.dtheta[-1]])
    np.testing.assert_allclose(end, robot.rest_state(task.waypoints["home"].q), atol=1e-6)


def test_corridors_and_waypoints(task, optimal):
    robot, traj = task.robot, optimal.trajectory
    tolerance = task.config.optimal.corridor_tolerance
    for visit in traj.visits:
        k = int(np.argmin(np.abs(traj.t - visit.time)))
        assert np.linalg.norm(robot.tip_position(traj.q[k]) - visit.position) < 1e-4, visit.name
    moving = [s for s in task.segments if s.kind is not SegmentKind.DWELL]
    times = [v.time for v in traj.visits]
    dwell_after = {"descend_pick": task.config.dwell.pick, "descend_place": task.config.dwell.place}
    start = 0.0
    for seg, end in zip(moving, times[1:]):
        window = (traj.t >= start) & (traj.t <= end)
        if seg.kind is SegmentKind.LINE:
            target = task.waypoints[seg.end].position
            tips = np.array([robot.tip_position(q) for q in traj.q[window]])
            # between the nodes too: the corridor holds to within a millimetre
            assert np.abs(tips[:, :2] - target[:2]).max() < tolerance + 1e-3, seg.name
        start = end + dwell_after.get(seg.name, 0.0)


def test_fine_reintegration_stays_near_the_nodes(task, optimal):
    """Each interval integrated apart from the OCP's code (scipy's adaptive RK45 on Pinocchio's ABA,
    ``RobotModel.xdot``, tight tolerances) ends near the next node; the plan's own re-integration
    error (20 RK4 steps on the CasADi ODE) agrees with that independent one."""
    robot, worst = task.robot, 0.0
    for sol in optimal.solution.solutions:
        owner = np.concatenate([np.full(p.intervals, i) for i, p in enumerate(sol.phases)])
        for k in range(len(owner)):
            phase = sol.phases[owner[k]]
            h, u = sol.T[owner[k]] / phase.intervals, sol.U[:, k]
            end = solve_ivp(
                lambda _, x: robot.xdot(x, u, payload=phase.payload), (0.0, h), sol.X[:, k], rtol=1e-10, atol=1e-12
            ).y[:, -1]
            worst = max(worst, np.abs(end[:4] - sol.X[:4, k + 1]).max())
    assert worst < 2e-4  # joint angles [rad]: one RK4 step per interval, measured 3e-5
    assert optimal.report.reintegration_error_rad == pytest.approx(worst, rel=0.05)


def test_min_time_is_no_slower_than_toppra(task, optimal):
    toppra = plan(task, Method.TOPPRA)
    assert optimal.trajectory.duration <= toppra.trajectory.duration


def test_simulator_verifies_the_plan(task, optimal):
    """Plan torque as feed-forward with the paper's feedback: limits hold, the arm settles at place."""
    settings = task.config.simulation.model_copy(update={"setpoint": "full", "feedforward": True})
    sim = simulate(task.robot, optimal.motion, settings, get_scenario("nominal"))
    metrics = simulation_metrics(task.robot, sim, settings.settle_tolerance_mm)
    lower, upper = task.robot.drive_limits(1.0).torque_range(sim.x[:, 12:])
    assert np.all(sim.tau_m <= upper + 1e-9) and np.all(sim.tau_m >= lower - 1e-9)
    assert metrics["saturation_share"] == 0.0
    assert metrics["residual_oscillation_place_mm"] < 1.0
    assert metrics["residual_oscillation_mm"] < 1.0
    assert metrics["max_tip_error_mm"] < 5.0


@pytest.fixture(scope="module")
def moved_task(tmp_path_factory):
    """The default task with its place point moved 3 cm."""
    raw = yaml.safe_load(TASK.read_text())
    raw["place"]["position"] = [0.45, 0.28, 0.05]
    moved = ROOT / "configs" / f".moved_{tmp_path_factory.mktemp('moved').name}.yaml"
    moved.write_text(yaml.safe_dump(raw))
    try:
        return load_task(moved)
    finally:
        moved.unlink()


def test_a_warm_start_is_moved_onto_the_new_waypoints(task, optimal, moved_task):
    """Each move's previous solution, moved onto the new task: it starts and ends at the new rests,
    passes the new waypoints at its phase boundaries, and a move whose waypoints stayed keeps its
    path."""
    from biorob_ocp.ocp.moves import Move, _moved_to, move_transcription

    problem, n = problem_for(moved_task), task.robot.n
    moves = [item for item in problem.schedule() if isinstance(item, Move)]
    for index, move in enumerate(moves):
        previous = optimal.solution.solutions[index].values
        tr = move_transcription(problem, move, list(optimal.solution.guess_durations[index]))
        moved = _moved_to(task.robot, previous, tr, move)
        np.testing.assert_allclose(moved.X[:, 0], move.x_start, atol=1e-12)
        np.testing.assert_allclose(moved.X[:, -1], move.x_end, atol=1e-12)
        for phase, segment in enumerate(move.segments[:-1]):
            np.testing.assert_allclose(moved.X[:n, tr.phase_nodes(phase)[-1]], segment.samples[-1], atol=1e-12)
        if index == 0:  # home to pick: nothing moved
            assert np.abs(moved.X - previous.X).max() < 1e-6
        else:
            assert np.abs(moved.X[:n] - previous.X[:n]).max() > 1e-2


def test_warm_start_from_a_moved_place_point(task, optimal, moved_task):
    warm = plan(moved_task, Method.OPTIMAL, warm_start=optimal)  # built on the warm start's durations: no guess
    cold = plan(moved_task, Method.OPTIMAL)
    assert warm.status.value == "optimal"
    assert warm.report.iterations < 0.5 * cold.report.iterations
    assert abs(warm.trajectory.duration - cold.trajectory.duration) < 1e-4  # the same optimum [s]
    place = next(v for v in warm.trajectory.visits if v.name == "place")
    np.testing.assert_allclose(place.position, [0.45, 0.28, 0.05])


def test_a_re_plan_reuses_the_nlp_and_lands_on_the_moved_waypoints(task, optimal, moved_task):
    """The place point moved: the carrying move's NLP functions (and IPOPT on them) are the ones
    built before, since the waypoints are bounds; the re-plan ends on the new place point, and
    equals a solve on freshly built functions."""
    from biorob_ocp.ocp.moves import _moved_to
    from biorob_ocp.ocp.solvers import full_space

    cfg, robot = task.config.optimal, task.robot
    problems = [problem_for(t) for t in (task, moved_task)]
    moves = [[m for m in p.schedule() if isinstance(m, ocp.Move)][1] for p in problems]
    solved = optimal.solution  # the OptimalPlan
    durations = list(solved.guess_durations[1])
    built, moved = (ocp.build_ocp(p, m, durations) for p, m in zip(problems, moves))
    assert full_space.FullSpaceNLP.of(built).functions is full_space.FullSpaceNLP.of(moved).functions
    previous = solved.solutions[1]
    start = moved.transcription.pack(_moved_to(robot, previous.values, moved.transcription, moves[1]))
    options = ocp.SolverOptions(cfg.max_iterations, cfg.tolerance)
    reused = ocp.solve(moved, start, options=options, multipliers=previous.multipliers)
    above = moves[1].segments[1].end  # where the transfer ends: above the place point
    node = moved.transcription.phase_nodes(1)[-1]
    tip = np.array(robot.symbolic.tip(reused.X[: robot.n, node])).ravel()
    np.testing.assert_allclose(tip, moved_task.waypoints[above].position, atol=1e-7)
    assert np.linalg.norm(tip - task.waypoints[above].position) > 0.02
    full_space._KEPT.clear()
    fresh = ocp.solve(moved, start, options=options, multipliers=previous.multipliers)
    assert fresh.iterations == reused.iterations
    np.testing.assert_allclose(fresh.X, reused.X, atol=1e-9)
    # another payload is another NLP
    heavy = problem_for(task.variant(payload_kg=0.4))
    heavier = ocp.build_ocp(heavy, [m for m in heavy.schedule() if isinstance(m, ocp.Move)][1], durations)
    assert full_space.FullSpaceNLP.of(heavier).functions is not full_space.FullSpaceNLP.of(built).functions


def test_moves_solved_side_by_side_on_a_dask_cluster_equal_the_serial_solve(task, optimal):
    """The moves are independent NLPs: on a local cluster's workers (2 processes) they give the
    serial solve's plan exactly, and the solves did run there."""
    from dask.distributed import get_task_stream

    from biorob_ocp.common.cluster import Cluster
    from biorob_ocp.ocp.moves import solve_problem

    problem = problem_for(task)
    serial = solve_problem(problem, None, None, optimal.solution)
    with Cluster(None) as cluster, get_task_stream(cluster.client) as stream:
        parallel = solve_problem(problem, None, None, optimal.solution, cluster=cluster)
    assert sum("_solve_move" in record["key"] for record in stream.data) == 3  # one per move
    assert parallel.iterations == serial.iterations
    np.testing.assert_array_equal(parallel.trajectory.q, serial.trajectory.q)
    np.testing.assert_array_equal(parallel.motor.tau_m, serial.motor.tau_m)


def test_a_stretched_plan_keeps_its_path_holds_and_rests(task, optimal):
    """The robust solve's first guess: the moves 1.5x slower along the same path, the grasp and
    release holds as long as before, and the motor reference of eqs 13-14 at the static equilibrium
    of eq 15 (an independent computation) wherever the arm is still."""
    schedule = problem_for(task).schedule()
    traj, motor = ocp.moves.stretched(optimal.solution, schedule, 1.5, task.robot)
    original, dt = optimal.trajectory, optimal.trajectory.dt
    moving = sum(float(sum(s.T)) for s in optimal.solution.solutions)
    held = sum(round(i.segment.duration / dt) * dt for i in schedule if isinstance(i, ocp.Hold))
    assert traj.duration == pytest.approx(held + 1.5 * moving, abs=dt)

    def at(trajectory, time):
        return np.array([np.interp(time, trajectory.t, q) for q in trajectory.q.T])

    for new, old in zip(traj.visits, original.visits):  # the same waypoints, in order
        np.testing.assert_allclose(at(traj, new.time), at(original, old.time), atol=1e-4)
    assert np.abs(traj.dq).max() == pytest.approx(np.abs(original.dq).max() / 1.5, rel=1e-2)
    still = np.all(np.abs(traj.dq) < 1e-9, axis=1) & np.all(np.abs(traj.ddq) < 1e-9, axis=1)
    assert still.sum() > 0.8 * held / dt  # the holds, and the rests around them
    for k in np.flatnonzero(still)[::25]:
        np.testing.assert_allclose(
            motor.theta[k], task.robot.equilibrium_motor_angles(traj.q[k], traj.payload[0, k]), atol=1e-9
        )


def test_plan_optimal_cli_summary(tmp_path):
    result = run_cli("plan", TASK, "--method", "optimal", "--out", tmp_path)
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "optimal" / "summary.json").read_text())
    assert summary["status"] == "optimal"
    for key in ("iterations", "solve_time_s", "objective", "duration_s", "waypoints"):
        assert key in summary
    assert summary["iterations"] > 0 and summary["duration_s"] > 1.0


def test_payload_beyond_the_motors_is_infeasible_exit_3(tmp_path):
    result = plan_optimal_variant(TASK.read_text().replace("payload_kg: 0.5", "payload_kg: 2.5", 1), tmp_path / "out")
    assert result.returncode == 3
    line = result.stderr.strip()
    assert line.startswith("error: infeasible: motor torque joint 2") and "\n" not in line
    assert not (tmp_path / "out").exists()


def test_fatrop_and_ipopt_find_the_same_minimum_time(task):
    """Oracle: the same problem through two solvers and two layouts (IPOPT with compiled
    derivatives, FATROP stage-wise through Opti) reaches the same optimum."""
    durations = {}
    for solver in ("ipopt", "fatrop"):
        small = task.variant(optimal={"intervals_per_phase": 10, "solver": solver})
        result = plan(small, Method.OPTIMAL, verified=False)  # the coarse plan's closed loop is not the point
        assert result.status.value == "optimal"
        durations[solver] = result.trajectory.duration
    assert durations["fatrop"] == pytest.approx(durations["ipopt"], rel=2e-3)


def test_casadis_own_ad_of_the_nlp_reaches_the_compiled_optimum(task):
    """The benchmarks' baseline, CasADi differentiating the NLP itself (``compiled_derivatives=False``:
    g through the SX values, since the compiled ones carry only their reverse sweep), solves a move
    to the optimum of the compiled derivatives."""
    small = task.variant(optimal={"intervals_per_phase": 6})
    guess = plan(small, Method.RUCKIG)
    built, start = ocp.moves.first_move(problem_for(small), guess.trajectory, guess.motor)
    cfg = small.config.optimal
    compiled, own = (
        ocp.solve(built, start, options=ocp.SolverOptions(cfg.max_iterations, cfg.tolerance, compiled_derivatives=flag))
        for flag in (True, False)
    )
    assert compiled.status is own.status is ocp.SolveStatus.OPTIMAL
    np.testing.assert_allclose(own.T, compiled.T, rtol=1e-6)
    np.testing.assert_allclose(own.X, compiled.X, atol=1e-5)


def faults_of_freed_blocks() -> int:
    """Page faults of three 200 MB blocks allocated (as MUMPS allocates its work arrays), written and
    freed one after another, after a first such block: about 146 000 when each is a fresh mapping."""
    import ctypes

    libc = ctypes.CDLL(None)
    libc.malloc.restype, libc.free.argtypes = ctypes.c_void_p, [ctypes.c_void_p]

    def cycle():
        block = libc.malloc(200_000_000)
        ctypes.memset(block, 1, 200_000_000)
        libc.free(block)

    cycle()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(3):
        cycle()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


FREED_MEMORY_PROBE = """
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from test_ocp import faults_of_freed_blocks
from biorob_ocp.common.native import keep_freed_memory

print(faults_of_freed_blocks(), keep_freed_memory(), faults_of_freed_blocks())
"""


def _fault_granule() -> int:
    """The bytes one page fault maps in a fresh anonymous mapping: a huge page where the kernel
    gives every mapping transparent huge pages (``[always]``), else a page."""
    thp = Path("/sys/kernel/mm/transparent_hugepage")
    if (thp / "enabled").exists() and "[always]" in (thp / "enabled").read_text():
        return int((thp / "hpage_pmd_size").read_text())
    return resource.getpagesize()


FRESH_MAPPINGS = 3 * 200_000_000 // _fault_granule()  # the fewest faults of three fresh 200 MB blocks


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's malloc only")
def test_large_blocks_freed_by_a_solver_stay_with_the_process():
    """After ``keep_freed_memory`` (every solve calls it) a large freed block stays mapped for the
    next factorization, where before each block was a fresh mapping (a fresh process: the setting
    is global; without the settings a local cluster's start leaves in this process's environment)."""
    environment = {key: value for key, value in os.environ.items() if not key.startswith("MALLOC_")}
    run = subprocess.run(
        [sys.executable, "-c", FREED_MEMORY_PROBE, str(ROOT / "tests")],
        capture_output=True,
        text=True,
        check=True,
        env=environment,
    )
    before, applied, after = run.stdout.split()
    assert applied == "True"
    assert int(before) > 0.9 * FRESH_MAPPINGS and int(after) < 0.05 * FRESH_MAPPINGS


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's malloc only")
def test_a_local_clusters_workers_keep_freed_memory_from_their_start():
    """A local cluster's worker runs its tasks in a thread that predates any solve; it keeps freed
    blocks because it started with the settings (``KEEP_FREED_MEMORY_ENVIRONMENT``)."""
    import cloudpickle

    from biorob_ocp.common.cluster import Cluster

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this file
    try:
        with Cluster() as cluster:
            faults = cluster.client.submit(faults_of_freed_blocks, pure=False).result()
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert faults < 0.05 * FRESH_MAPPINGS
