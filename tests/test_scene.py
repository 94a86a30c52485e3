"""The cell around the arm: distances against analytic answers, the OCP's distances against coal's
within their stated bound, collision-free paths, checks that name the obstacle, and bad scenes
refused in one line."""

import dataclasses
import json

import coal
import numpy as np
import pytest
from conftest import ROOT, one_error_line, run_cli, run_cli_on_variant

import biorob_ocp as bo
from biorob_ocp.common.config.scene import Obstacle
from biorob_ocp.world import paths
from biorob_ocp.world.arm import ArmShapes
from biorob_ocp.world.clearance import Checker, clearances, segment_distances
from biorob_ocp.world.scene import Scene, shape_of, table_shape
from biorob_ocp.world.smooth import EPS, approximate_clearance

TASK = ROOT / "configs" / "pick_place.yaml"
WALL = "scene:\n  - name: wall\n    box: {size: [0.20, 0.04, 0.25]}\n    position: [0.55, 0.0, 0.125]\n"


def _capsule(radius, a, b):
    axis = np.asarray(b, float) - np.asarray(a, float)
    z = axis / np.linalg.norm(axis)
    x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    rotation = np.column_stack([x, np.cross(z, x), z])
    return coal.Capsule(radius, np.linalg.norm(axis)), coal.Transform3s(rotation, 0.5 * (np.asarray(a) + np.asarray(b)))


def test_capsule_to_box_distance_has_its_analytic_answer():
    """A capsule (r 0.03) lying parallel to a box's face, 0.5 m from the box's centre along x: the
    axis is 0.5 - 0.1 from the face, so the distance is 0.4 - 0.03; and beside its corner edge, the
    distance is the axis's distance to that edge minus r, sqrt(dx² + dy²) - r."""
    box, at = coal.Box(0.2, 0.2, 0.2), coal.Transform3s()
    parallel = _capsule(0.03, [0.5, 0.0, -0.05], [0.5, 0.0, 0.05])
    assert coal.distance(*parallel, box, at, coal.DistanceRequest(), coal.DistanceResult()) == pytest.approx(0.37)
    corner = _capsule(0.03, [0.4, 0.3, -0.05], [0.4, 0.3, 0.05])
    expected = np.hypot(0.4 - 0.1, 0.3 - 0.1) - 0.03
    assert coal.distance(*corner, box, at, coal.DistanceRequest(), coal.DistanceResult()) == pytest.approx(expected)


@pytest.mark.parametrize("case", ["crossing", "parallel", "end to end", "point and segment"])
def test_capsule_to_capsule_distance_has_its_analytic_answer(case):
    """Two skew segments, one above the other (crossing: their separation along z), parallel ones
    (the lines' distance), collinear ones end to end (the gap), a point against a segment: the
    closed form of the checks against the value written out, and against coal."""
    p1, q1, p2, q2, expected = {
        "crossing": ([-1, 0, 0], [1, 0, 0], [0, -1, 0.3], [0, 1, 0.3], 0.3),
        "parallel": ([0, 0, 0], [1, 0, 0], [0.2, 0.4, 0], [0.8, 0.4, 0], 0.4),
        "end to end": ([0, 0, 0], [1, 0, 0], [1.25, 0, 0], [2, 0, 0], 0.25),
        "point and segment": ([0.5, 0.3, 0.4], [0.5, 0.3, 0.4], [0, 0, 0], [1, 0, 0], 0.5),
    }[case]
    d = segment_distances(*(np.array([v], float) for v in (p1, q1, p2, q2)))[0]
    assert d == pytest.approx(expected, abs=1e-12)
    if case != "point and segment":
        radii = 0.01, 0.02
        by_coal = coal.distance(
            *_capsule(radii[0], p1, q1), *_capsule(radii[1], p2, q2), coal.DistanceRequest(), coal.DistanceResult()
        )
        assert by_coal == pytest.approx(expected - sum(radii), abs=1e-9)


@pytest.fixture(scope="module")
def cell():
    robot = bo.load_robot(ROOT / "configs" / "robots" / "biorob_x4.yaml")
    obstacles = [
        Obstacle(name="wall", box={"size": [0.3, 0.04, 0.25]}, position=[0.45, 0.0, 0.125], rpy=[0.1, 0.2, 0.3]),
        Obstacle(name="post", cylinder={"radius": 0.03, "length": 0.4}, position=[0.2, 0.3, 0.2], rpy=[0.5, 0, 0]),
        Obstacle(name="lamp", sphere={"radius": 0.05}, position=[0.3, -0.3, 0.5]),
    ]
    return ArmShapes(robot), Scene((table_shape(0.0), *map(shape_of, obstacles)))


def test_the_ocps_distances_are_coals_within_their_stated_bound(cell):
    """At random configurations, the least of the OCP's rows for each obstacle (samples at most 2c
    apart along each link, c = 10 mm) over the links whose both ends move (the rows leave out the
    points that never move) is coal's distance of the nearer of them, or up to c more (never less,
    but for the norms' smoothing): what the rows keep at c keeps the capsules clear."""
    arm, scene = cell
    rng, c, gaps, links = np.random.default_rng(1), 0.01, [], (2, 3)
    for _ in range(60):
        q = rng.uniform(arm.robot.q_lower, arm.robot.q_upper)
        exact = clearances(arm, scene, q[None])
        for shape in scene.shapes:
            moving = [x.distance for x in exact if x.b == shape.name and x.a in (arm.links[i] for i in links)]
            if min(moving) > 0:
                gaps.append(approximate_clearance(arm, shape, q, c, links) - min(moving))
    gaps = np.array(gaps)
    assert len(gaps) > 100
    assert gaps.min() >= -3 * EPS and gaps.max() <= c, (gaps.min(), gaps.max())


def test_the_fast_checker_agrees_with_the_exact_distances(cell):
    arm, scene = cell
    checker, rng = Checker(arm, scene, 0.02), np.random.default_rng(2)
    for _ in range(200):
        q = rng.uniform(arm.robot.q_lower, arm.robot.q_upper)
        least = min(c.distance for c in clearances(arm, scene, q[None]))
        if abs(least - 0.02) > 1e-9:
            assert checker(q) == (least >= 0.02)


def test_a_plan_through_the_wall_is_refused_by_check_naming_the_wall(tmp_path):
    """The default task's Ruckig plan, planned without the wall, checked in a cell with it: its
    transfer runs through the wall, and check names the pair (exit 1)."""
    planned = run_cli("plan", TASK, "--method", "ruckig", "--out", tmp_path / "plan")
    assert planned.returncode == 0, planned.stderr
    walled = TASK.read_text() + WALL.replace("[0.55", "[0.47")
    result, _ = run_cli_on_variant(
        walled,
        tmp_path.name,
        "simulate",
        "--trajectory",
        tmp_path / "plan" / "ruckig" / "trajectory.csv",
        "--out",
        tmp_path / "sim",
    )
    assert result.returncode == 0, result.stderr  # a trajectory alone: simulated, not judged
    task = bo.load_task(TASK)
    walled_file = ROOT / "configs" / f".walled_{tmp_path.name}.yaml"
    walled_file.write_text(walled)
    try:
        cell_task = bo.load_task(walled_file)
    finally:
        walled_file.unlink()
    run = bo.simulate(cell_task, bo.plan(task, bo.Method.RUCKIG))
    broken = [c for c in run.checks if not c.passed]
    assert broken and all(c.name.startswith("clearance (") and c.name.endswith(" vs wall)") for c in broken)
    assert min(c.max for c in broken) < 0  # inside the wall [mm]


@pytest.mark.parametrize("config", ["over_the_wall", "bin_picking", "shelf_place"])
def test_every_method_verifies_in_the_cells(config, tmp_path):
    result = run_cli(
        "check",
        ROOT / "configs" / f"{config}.yaml",
        "--out",
        tmp_path,
        "--quiet",
        *[arg for m in ("filtered-cubic", "ruckig", "toppra", "shaped", "optimal") for arg in ("--method", m)],
    )
    assert result.returncode == 0, result.stdout + result.stderr
    verification = json.loads((tmp_path / "verification.json").read_text())
    clearance = [c for c in verification["constraints"] if c["name"].startswith("clearance (")]
    assert len({c["method"] for c in clearance}) == 5 and all(c["max"] >= 0 for c in clearance)
    obstacles = {c["name"].split(" vs ")[1].rstrip(")") for c in clearance}
    assert obstacles - {"table", "base_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch"}  # the cell's own


def test_a_free_segment_around_the_wall_keeps_the_planning_clearance():
    task = bo.load_task(ROOT / "configs" / "over_the_wall.yaml")
    transfer = next(s for s in task.segments if s.name == "to_above_place")
    straight = np.abs(transfer.samples[-1] - transfer.samples[0]).max() / task.config.path.joint_spacing + 1
    assert len(transfer.samples) > straight  # not the straight line: it went over or around
    least = min(c.distance for c in clearances(task.arm, task.scene, transfer.samples))
    assert least >= 1e-3 * task.config.planning.clearance_mm - 1e-3  # 20 mm, to the check step's reach


def test_a_free_path_does_not_depend_on_what_the_process_planned_before():
    # OMPL's random numbers are process-wide: the path must start from planning.seed every time
    task = bo.load_task(ROOT / "configs" / "over_the_wall.yaml")
    transfer = next(s for s in task.segments if s.name == "to_above_place")
    request = paths.PathRequest(
        "transfer",
        tuple(transfer.samples[0]),
        tuple(transfer.samples[-1]),
        1e-3 * task.config.planning.clearance_mm,
        task.config.planning.path_timeout_s,
        task.config.planning.seed,
        carried=True,
    )
    first = paths._plan(task.arm, task.scene, request)
    paths._plan(task.arm, task.scene, dataclasses.replace(request, seed=7))  # another draw in between
    assert paths._plan(task.arm, task.scene, request) == first


@pytest.mark.parametrize(
    "scene, field, words",
    [
        (
            "  - {name: w, box: {size: [0.2, -0.1, 0.2]}, position: [0.5, 0, 0.1]}",
            "scene[0].box.size[1]",
            "greater than 0",
        ),
        ("  - {name: w, cone: {radius: 0.1}, position: [0.5, 0, 0.1]}", "scene[0].cone", "unknown field"),
        ("  - {name: w, position: [0.5, 0, 0.1]}", "scene[0].box", "exactly one shape"),
        (
            "  - {name: w, box: {size: [0.1, 0.1, 0.1]}, sphere: {radius: 0.1}, position: [0.5, 0, 0.1]}",
            "scene[0].sphere",
            "exactly one shape",
        ),
        ("  - {name: bin, box: {size: [0.2, 0.2, 0.2]}, position: [0.45, -0.25, 0.05]}", "pick", "'bin'"),
        (
            "  - {name: w, box: {size: [0.1, 0.1, 0.1]}, position: [0.5, 0, 0.1]}\n"
            "  - {name: w, sphere: {radius: 0.1}, position: [0.2, 0.2, 0.6]}",
            "scene",
            "given twice",
        ),
    ],
)
def test_a_bad_scene_is_one_line_exit_2_naming_the_field(tmp_path, scene, field, words):
    result, path = run_cli_on_variant(
        TASK.read_text() + "scene:\n" + scene + "\n",
        tmp_path.name,
        "plan",
        "--method",
        "ruckig",
        "--out",
        tmp_path / "out",
    )
    line = one_error_line(result)
    assert line.startswith(f"error: {path}: {field}: ") and words in line, line
    assert not (tmp_path / "out").exists()


def test_no_path_in_time_is_infeasible_naming_the_segment_and_the_obstacle(tmp_path):
    """The wall between pick and place with a microsecond for the planner (it needs a tenth of a
    second): no path (exit 3), the segment and the wall named, nothing written."""
    cell = ROOT / "configs" / "over_the_wall.yaml"
    text = cell.read_text() + "planning: {path_timeout_s: 1.0e-6}\n"
    result, _ = run_cli_on_variant(text, tmp_path.name, "plan", "--method", "ruckig", "--out", tmp_path / "out")
    assert result.returncode == 3, result.stderr
    line = result.stderr.strip()
    assert "\n" not in line and "collision-free path (" in line and "wall" in line, line
    assert not (tmp_path / "out").exists()
