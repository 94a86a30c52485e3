"""Identification: an experiment designed for the prior, run on a perturbed plant (stiffness and
masses off by up to 15 %, payload 30 % heavier) with quantised, noisy encoders; the fit must find
the truth within its standard errors, and bad logs get one line and exit 2."""

import json

import numpy as np
import pytest
import yaml
from conftest import ROBOT_CONFIG, one_error_line, run_cli

from biorob_ocp import load_robot
from biorob_ocp.common.config import ScenarioConfig
from biorob_ocp.identification.fit import gravity_parameters, identifiable_basis, parameter_scales
from biorob_ocp.sim.scenarios import perturbed_robot

PLANT = {
    "link_mass_factor": {1: 1.1, 2: 0.87, 3: 1.15, 4: 0.88},
    "stiffness_factor": {1: 0.9, 2: 1.12, 3: 0.86, 4: 1.15},
    "payload_factor": 1.3,
}


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """experiment -> simulate on the perturbed plant (log.csv) -> identify, through the CLI."""
    root = tmp_path_factory.mktemp("identification")
    (root / "plant.yaml").write_text(yaml.safe_dump(PLANT))
    steps = [
        ("experiment", ROBOT_CONFIG, "--out", root),
        (
            "simulate",
            root / "experiment" / "task.yaml",
            "--trajectory",
            root / "experiment" / "trajectory.csv",
            "--scenario",
            root / "plant.yaml",
            "--out",
            root / "run",
        ),
        (
            "identify",
            ROBOT_CONFIG,
            root / "run" / "trajectory" / "plant" / "log.csv",
            "--out",
            root / "fitted.yaml",
            "--report",
            root / "report",
        ),
    ]
    for step in steps:
        result = run_cli(*step)
        assert result.returncode == 0, result.stderr
    return root, json.loads((root / "report" / "identification.json").read_text())


def _numbers(value):
    """Every number in a JSON value, in order."""
    if isinstance(value, dict):
        return [x for v in value.values() for x in _numbers(v)]
    if isinstance(value, list):
        return [x for v in value for x in _numbers(v)]
    return [value] if isinstance(value, (int, float)) and not isinstance(value, bool) else []


def test_identify_reads_the_run_from_a_bag_as_from_its_log(identified, tmp_path):
    """The experiment's run exported to MCAP (joint_states, motor_states, payload_kg) and read
    back onto one grid: the same fit as from log.csv."""
    root, from_csv = identified
    bag = tmp_path / "run.mcap"
    result = run_cli("export", root / "run", "--task", root / "experiment" / "task.yaml", "--out", bag)
    assert result.returncode == 0, result.stderr
    result = run_cli("identify", ROBOT_CONFIG, bag, "--out", tmp_path / "fitted.yaml", "--report", tmp_path / "report")
    assert result.returncode == 0, result.stderr
    from_bag = json.loads((tmp_path / "report" / "identification.json").read_text())
    numbers = _numbers(from_csv)
    assert len(numbers) > 20
    np.testing.assert_allclose(_numbers(from_bag), numbers, rtol=1e-6, atol=1e-9)


def test_experiment_is_identifying_and_within_the_motor_limits(identified, robot):
    root, _ = identified
    design = json.loads((root / "experiment" / "experiment.json").read_text())
    assert len(design["poses"]) == 10 and design["condition_number"] < 20
    table = np.loadtxt(root / "experiment" / "trajectory.csv", delimiter=",", skiprows=1)
    n = robot.n
    tau, dtheta = table[:, 1 + 4 * n : 1 + 5 * n], table[:, 1 + 3 * n : 1 + 4 * n]
    assert np.abs(tau).max() <= robot.max_torque
    assert np.all(np.abs(robot.motor_speed(dtheta)) <= robot.max_motor_speed)
    assert np.all(np.abs(robot.motor_voltage(tau, dtheta)) <= robot.supply_voltage)
    assert design["duration_s"] == pytest.approx(table[-1, 0])


def _truth(robot):
    return perturbed_robot(robot, ScenarioConfig(**PLANT))


def test_springs_and_payload_recovered_within_their_standard_errors(identified, robot):
    _, data = identified
    truth = _truth(robot)
    for name, spring in zip(robot.joint_names, truth.springs):
        for key, value in (("k1", spring.k1), ("k3", spring.k3)):
            fit = data["parameters"][f"{key} {name}"]
            assert abs(fit["value"] - value) <= 3 * fit["standard_error"], (key, name, fit, value)
    payload = data["parameters"]["payload factor"]
    assert abs(payload["value"] - PLANT["payload_factor"]) <= 3 * payload["standard_error"] + 1e-3
    for name in robot.joint_names[1:]:  # the pitch springs carry gravity: within 1 % (measured: 0.2 % at most)
        fit = data["parameters"][f"k1 {name}"]
        truth_k1 = truth.springs[robot.joint_names.index(name)].k1
        assert abs(fit["value"] / truth_k1 - 1) < 0.01


def test_gravity_combinations_recovered_within_their_standard_errors(identified, robot):
    """The reported combinations (in the fit's own basis of what the arm's structure lets gravity
    show) against the perturbed plant's parameters projected on that basis: this checks the fit and
    its standard errors, not the basis; the next test checks what the basis is for, apart from it."""
    _, data = identified
    basis = identifiable_basis(robot, with_payload=True)
    truth = gravity_parameters(_truth(robot))
    truth[-1] = PLANT["payload_factor"]
    expected = basis.T @ ((truth - gravity_parameters(robot)) / parameter_scales(robot))
    fit = data["gravity_combinations"]
    np.testing.assert_array_less(np.abs(np.array(fit["value"]) - expected), 3 * np.array(fit["standard_error"]) + 1e-6)


def test_the_fitted_gravity_is_the_plants_at_poses_it_never_rested_at(identified, robot):
    """Independent of the fit's parameterization: the fitted robot's gravity torques at random poses
    across the joint ranges, empty and with the payload, against the perturbed plant's own
    (Pinocchio's RNEA on its links), within 2 % of the largest holding torque."""
    root, _ = identified
    fitted, truth = load_robot(root / "fitted.yaml"), _truth(robot)
    rng = np.random.default_rng(11)
    poses = rng.uniform(robot.q_lower, robot.q_upper, (100, robot.n))
    for payload in (0.0, robot.default_payload):
        fit = np.array([fitted.gravity(q, payload * PLANT["payload_factor"]) for q in poses])
        true = np.array([truth.gravity(q, payload * PLANT["payload_factor"]) for q in poses])
        assert np.abs(fit - true).max() <= 0.02 * np.abs(true).max(), np.abs(fit - true).max()


def test_fitted_model_predicts_the_rests_and_loads(identified, robot):
    root, data = identified
    tip = data["static_tip_error_mm"]
    assert tip["prior"]["max"] > 10 and tip["fitted"]["max"] < 0.3  # measured: 27 mm and 0.06 mm
    fitted = load_robot(root / "fitted.yaml")
    truth = _truth(robot)
    q = np.array([0.2, 1.0, -1.2, -0.6])
    # the payload-free gravity of the pitch joints, the part of statics a plan needs
    np.testing.assert_allclose(fitted.gravity(q)[1:], truth.gravity(q)[1:], rtol=0.02)
    assert fitted.default_payload == pytest.approx(robot.default_payload * PLANT["payload_factor"], rel=1e-3)


def _log_variant(root, tmp_path, edit):
    lines = (root / "run" / "trajectory" / "plant" / "log.csv").read_text().splitlines()
    path = tmp_path / "log.csv"
    path.write_text("\n".join(edit(lines)) + "\n")
    return path


@pytest.mark.parametrize(
    "case, expected",
    [
        ("missing column", "log.csv: tau_m2: column missing; the CSV needs the columns t, q1"),
        ("time backwards", "log.csv: t: time is not strictly increasing (row 12)"),
        ("NaN", "log.csv: q3: not a number in row 39"),
        ("one rest", "log.csv: rests: 1 rests do not identify the gravity parameters"),
    ],
)
def test_bad_log_gets_one_line(identified, tmp_path, case, expected):
    root, _ = identified
    header_drop = lambda lines: [",".join(c for i, c in enumerate(l.split(",")) if i != 10) for l in lines]  # noqa: E731

    def backwards(lines):
        lines[11], lines[10] = lines[10], lines[11]
        return lines

    def nan(lines):
        cells = lines[38].split(",")
        cells[3] = "nan"
        lines[38] = ",".join(cells)
        return lines

    edits = {
        "missing column": header_drop,
        "time backwards": backwards,
        "NaN": nan,
        "one rest": lambda lines: lines[:3500],
    }  # the first rest (2 s) and a move
    result = run_cli("identify", ROBOT_CONFIG, _log_variant(root, tmp_path, edits[case]), "--out", tmp_path / "f.yaml")
    assert expected in one_error_line(result) and not (tmp_path / "f.yaml").exists()


def test_a_plan_with_the_fitted_robot_verifies_where_the_priors_fails(identified, task):
    """The optimal plan is the one tuned to its model: planned with the prior it misses the place
    point on the perturbed arm; planned (and controlled) with the fitted robot and its payload, it
    verifies there. The plant is the truth in both runs, apart from either model."""
    from biorob_ocp import Method, plan
    from biorob_ocp.planning.planner import plan_summary
    from biorob_ocp.task.definition import task_from_config
    from biorob_ocp.verification.checks import verify_on_plant

    root, data = identified
    plant = {k: v for k, v in PLANT.items() if k != "payload_factor"}
    truth = perturbed_robot(task.robot, ScenarioConfig(**plant))
    payload = data["parameters"]["payload factor"]["value"]
    fitted = task_from_config(task.path, task.config, load_robot(root / "fitted.yaml")).variant(
        payload_kg=task.payload * payload
    )
    runs = {}
    for name, planning, factor in (
        ("prior", task, PLANT["payload_factor"]),
        ("fitted", fitted, PLANT["payload_factor"] / payload),
    ):
        planned = plan(planning, Method.OPTIMAL)
        runs[name] = verify_on_plant(
            planning,
            planned.motion,
            plan_summary(planning, planned),
            ScenarioConfig(payload_factor=factor),
            plant_robot=truth,
        )
    place = {name: next(c for c in run.checks if c.name == "waypoint accuracy (place)") for name, run in runs.items()}
    assert not place["prior"].passed and place["prior"].max > 4  # measured: 5.5 mm
    assert runs["fitted"].passed, [c for c in runs["fitted"].checks if not c.passed]
    assert place["fitted"].max < 1.0  # measured: 0.37 mm


def test_the_payload_held_by_exact_static_spring_torques_is_recovered(robot):
    """Spring torques that hold 0.37 kg still at 2 500 poses (Pinocchio's gravity; more poses than
    one compiled call takes): the estimate is 0.37 kg to round-off."""
    q = np.random.default_rng(3).uniform(robot.q_lower, robot.q_upper, (2500, robot.n))
    tau_e = robot.spring_torque_from_link_torque(np.array([robot.gravity(qk, 0.37) for qk in q]))
    assert robot.payload_held(q, tau_e) == pytest.approx(0.37, abs=1e-12)


@pytest.mark.parametrize("scenario, carried", [("nominal", 0.5), ("payload-error", 1.0)])
def test_payload_estimated_at_the_grasp(task, scenario, carried):
    """From the encoders at the pick dwell the arm tells the payload it took (the plan says 0.5 kg;
    in payload-error it is 1.0 kg): measured 0.503 and 1.049 kg."""
    from biorob_ocp import Method, plan, simulate

    estimate = simulate(task, plan(task, Method.RUCKIG), scenario).metrics["payload_estimate_kg"]
    assert set(estimate) == {"pick", "place"}
    assert estimate["pick"] == pytest.approx(carried, rel=0.02 if scenario == "nominal" else 0.08)


def test_a_urdf_robot_is_identified_into_a_fitted_urdf(tmp_path):
    """The planar arm (rigid chain in a URDF): the fitted config names a fitted URDF beside it."""
    from conftest import ROOT

    robot_file = ROOT / "configs" / "robots" / "planar_sea3.yaml"
    plant = {
        "link_mass_factor": {1: 1.1, 2: 0.87, 3: 1.15},
        "stiffness_factor": {1: 0.9, 2: 1.12, 3: 0.86},
        "payload_factor": 1.3,
    }
    (tmp_path / "plant.yaml").write_text(yaml.safe_dump(plant))
    for step in (
        ("experiment", robot_file, "--out", tmp_path),
        (
            "simulate",
            tmp_path / "experiment" / "task.yaml",
            "--trajectory",
            tmp_path / "experiment" / "trajectory.csv",
            "--scenario",
            tmp_path / "plant.yaml",
            "--out",
            tmp_path,
        ),
        ("identify", robot_file, tmp_path / "trajectory" / "plant" / "log.csv", "--out", tmp_path / "fitted.yaml"),
    ):
        result = run_cli(*step)
        assert result.returncode == 0, result.stderr
    assert yaml.safe_load((tmp_path / "fitted.yaml").read_text())["urdf"] == "fitted.urdf"
    fitted, truth = (
        load_robot(tmp_path / "fitted.yaml"),
        perturbed_robot(load_robot(robot_file), ScenarioConfig(**plant)),
    )
    for spring, true in zip(fitted.springs, truth.springs):
        assert spring.k1 == pytest.approx(true.k1, rel=0.01)  # measured: 0.1 % at most
    assert fitted.default_payload == pytest.approx(0.2 * 1.3, rel=0.01)
