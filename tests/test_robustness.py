"""Robustness verification: the sampled plants, grasp and release semantics, Monte-Carlo on a real
Dask scheduler and worker (127.0.0.1), the worst sample reproduced by check, bad input."""

import json

import numpy as np
import pytest
import yaml
from conftest import TASK, dask_on_localhost, free_port, run_cli, run_cli_on_variant

from biorob_ocp import Method, plan, simulate
from biorob_ocp.common import cluster
from biorob_ocp.common.config import UncertaintySet
from biorob_ocp.sim.scenarios import sample_plants


def test_plants_are_drawn_inside_the_set_and_repeat_with_the_seed():
    band = UncertaintySet(payload_factor=(0.8, 1.2), stiffness_factor=1.05)
    plants = sample_plants(band, 4, 50, seed=3)
    assert plants == sample_plants(band, 4, 50, seed=3)
    assert plants != sample_plants(band, 4, 50, seed=4)
    payload = np.array([p.payload_factor for p in plants])
    assert payload.min() >= 0.8 and payload.max() <= 1.2 and np.ptp(payload) > 0.2
    friction = np.array([p.friction_factor for p in plants])
    assert friction.min() >= 0.5 and friction.max() <= 2.0
    assert all(set(p.stiffness_factor.values()) == {1.05} for p in plants)  # a single number fixes the factor
    masses = np.array([list(p.link_mass_factor.values()) for p in plants])
    assert masses.shape == (50, 4) and np.ptp(masses, axis=0).min() > 0.1  # independent per joint


def test_a_payload_error_changes_nothing_before_the_grasp(task):
    """The pick is judged before the payload is taken up: a 10 % heavier payload cannot move it.
    At place, the paper's controller sags under the error; the default one (integral action and
    the disturbance observer) removes the static error before the release."""
    ruckig = plan(task, Method.RUCKIG)
    heavier = {"scenarios": {"heavy": {"payload_factor": 1.1}}}
    paper = {"observer_hz": 0.0, "lqr": {"integral": 0.0}, "damping": {"bound": 0.0}}

    def accuracy(run, name):
        return next(c for c in run.checks if c.name == f"waypoint accuracy ({name})").max

    for controller in (paper, {}):
        nominal = simulate(task.variant(simulation=controller), ruckig)
        heavy = simulate(task.variant(simulation=controller, **heavier), ruckig, "heavy")
        assert accuracy(heavy, "pick") == pytest.approx(accuracy(nominal, "pick"), abs=1e-9)
        assert heavy.metrics["sag_mm"]["pick"] > nominal.metrics["sag_mm"]["pick"]
        if controller is paper:
            assert accuracy(heavy, "place") > accuracy(nominal, "place") + 1.0  # [mm]: sags at place
        else:
            assert accuracy(heavy, "place") < 0.5 * task.config.verification.waypoint_tolerance_mm


@pytest.fixture(scope="module")
def dask_scheduler():
    """A real ``dask scheduler`` and one ``dask worker`` on 127.0.0.1, stopped after the tests."""
    with dask_on_localhost() as (address, _):
        yield address


def test_monte_carlo_on_a_dask_cluster_equals_the_serial_run(tmp_path, dask_scheduler):
    common = ["--method", "ruckig", "--samples", "12", "--seed", "7", "--quiet"]
    remote = run_cli("robustness", TASK, "--out", tmp_path / "remote", "--scheduler", dask_scheduler, *common)
    serial = run_cli("robustness", TASK, "--out", tmp_path / "serial", "--scheduler", "serial", *common)
    assert remote.returncode == serial.returncode == 0, remote.stderr + serial.stderr
    a, b = (json.loads((tmp_path / d / "robustness.json").read_text()) for d in ("remote", "serial"))
    assert a == b
    method = a["methods"]["ruckig"]
    # the Ruckig plan holds on every plant of the default set (512 of 512 measured): 12 of 12, and
    # the Wilson score 95 % interval of 12 successes in 12, written out: (1 + z²/2n -+ z sqrt(z²/4n²)) / (1 + z²/n)
    assert a["samples"] == 12 and method["passed"] == 12 and method["pass_rate"] == 1.0
    z, n = 1.959963984540054, 12
    wilson = [(1 + z**2 / (2 * n) + sign * z * np.sqrt(z**2 / (4 * n**2))) / (1 + z**2 / n) for sign in (-1, 1)]
    assert method["ci95"] == pytest.approx(wilson, rel=1e-9)
    for png in (
        "place_error_mm.png",
        "residual_oscillation_mm.png",
        "peak_motor_speed_rad_s.png",
        "peak_motor_torque_nm.png",
    ):
        assert (tmp_path / "remote" / png).stat().st_size > 5000
    report = (tmp_path / "remote" / "report.html").read_text()
    assert "<td>ruckig</td>" in report and report.count("<img alt=") == 4

    # the worst plant, as a scenario file, reproduces its figures through check
    worst = method["worst_sample"]
    scenario = tmp_path / "remote" / "ruckig" / "worst_sample.yaml"
    check = run_cli("check", TASK, "--out", tmp_path / "check", "--method", "ruckig", "--scenario", scenario, "--quiet")
    verification = json.loads((tmp_path / "check" / "verification.json").read_text())
    assert check.returncode == (0 if worst["passed"] else 1)
    place = next(c for c in verification["constraints"] if c["name"] == "waypoint accuracy (place)")
    assert place["max"] == pytest.approx(worst["place_error_mm"], rel=1e-6)
    failed = {c["name"] for c in verification["constraints"] if not c["passed"]}
    assert failed == set(worst["violated"])


def test_one_cluster_runs_the_same_plan_again_with_the_serial_results(task, dask_scheduler):
    """Two runs of the same task on one cluster (as ``compare --fastest`` may ask): each equals the
    serial run (the second one used to fail: "lost dependencies")."""
    from biorob_ocp.planning.planner import plan_summary
    from biorob_ocp.verification.monte_carlo import SamplePool

    planned = plan(task, Method.RUCKIG)
    plans = {Method.RUCKIG: (planned.motion, plan_summary(task, planned))}
    plants = sample_plants(task.config.uncertainty, task.robot.n, 10, seed=5)
    with SamplePool("serial") as pool:
        serial = pool.run(task, plans, plants)
    with SamplePool(dask_scheduler) as pool:
        runs = [pool.run(task, plans, plants) for _ in range(2)]
    assert runs[0] == runs[1] == serial


def test_a_run_stopped_beyond_its_failures_returns_the_full_runs_leading_samples(task, dask_scheduler):
    """With ``failures_allowed`` a run stops at the first sample that fails beyond it, counted in
    the plants' order: serially and on the cluster (whatever order its workers finish in) it
    returns the full run's samples up to that one."""
    from biorob_ocp.planning.planner import plan_summary
    from biorob_ocp.verification.monte_carlo import SamplePool

    tight = task.variant(verification={"residual_oscillation_mm": 0.12})  # about half the plants miss it
    planned = plan(tight, Method.RUCKIG)
    plans = {Method.RUCKIG: (planned.motion, plan_summary(tight, planned))}
    plants = sample_plants(tight.config.uncertainty, tight.robot.n, 24, seed=5)
    with SamplePool("serial") as pool:
        full = pool.run(tight, plans, plants)[Method.RUCKIG]
        failed = [s.index for s in full if not s.passed]
        assert 4 <= len(failed) and failed[2] < len(plants) - 1, failed
        stopped = pool.run(tight, plans, plants, failures_allowed=2)[Method.RUCKIG]
    assert stopped == full[: failed[2] + 1]
    with SamplePool(dask_scheduler) as pool:
        assert pool.run(tight, plans, plants, failures_allowed=2)[Method.RUCKIG] == stopped


@pytest.mark.parametrize(
    "band, field",
    [
        ({"payload_factor": [1.2, 0.8]}, "uncertainty.payload_factor"),
        ({"friction_factor": [-0.5, 2.0]}, "uncertainty.friction_factor[0]"),
        ({"stiffnes_factor": [0.9, 1.1]}, "uncertainty.stiffnes_factor"),
    ],
)
def test_bad_uncertainty_sets_are_exit_2(tmp_path, band, field):
    raw = yaml.safe_load(TASK.read_text())
    raw["uncertainty"] = band
    result, path = run_cli_on_variant(
        yaml.safe_dump(raw),
        tmp_path.name,
        "robustness",
        "--out",
        tmp_path / "out",
        "--samples",
        "2",
        "--scheduler",
        "serial",
        "--quiet",
    )
    assert result.returncode == 2, result.stderr
    line = result.stderr.strip()
    assert line.startswith(f"error: {path}: {field}: ") and "\n" not in line
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_is_exit_2_naming_it(tmp_path, monkeypatch):
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", "1s")  # nothing answers there: no need to wait 10 s
    address = f"tcp://127.0.0.1:{free_port()}"
    result = run_cli(
        "robustness",
        TASK,
        "--out",
        tmp_path / "out",
        "--method",
        "ruckig",
        "--samples",
        "2",
        "--scheduler",
        address,
        "--quiet",
    )
    assert result.returncode == 2
    line = result.stderr.strip()
    assert "\n" not in line and address in line and line.startswith("error: --scheduler: scheduler: ")
    assert not (tmp_path / "out").exists()


def test_bisection_finds_the_fastest_accepted_speed(task):
    from biorob_ocp.pipeline.speed import KNOBS, fastest

    tried = []

    def accept(variant):
        speed = variant.config.retiming.speed_scale
        tried.append(speed)
        return speed <= 1.7, 10.0 / speed  # accepted up to 1.7x; its task time falls with speed

    assert set(KNOBS) == set(Method)  # every method has its speed knob
    found = fastest(task, Method.RUCKIG, accept, steps=10)
    knob = KNOBS[Method.RUCKIG]
    assert found == pytest.approx(10.0 / 1.7, rel=0.01) and found >= 10.0 / 1.7
    assert min(tried) == knob.lower and max(tried) == knob.upper
    assert fastest(task, Method.RUCKIG, lambda variant: (False, None)) is None


def test_compare_fastest_reports_honest_times(tmp_path, task):
    from biorob_ocp.pipeline.compare import FastestSearch, compare

    result = compare(
        task, tmp_path / "out", methods=[Method.RUCKIG], fastest=FastestSearch(samples=4, seed=1, scheduler="serial")
    )
    row = json.loads((tmp_path / "out" / "comparison.json").read_text())["methods"]["ruckig"]
    assert {"fastest_verified_s", "fastest_robust_s", "arrival_s"} <= set(row)
    home = json.loads((tmp_path / "out" / "ruckig" / "summary.json").read_text())["waypoints"][-1]["time_s"]
    # truly arrived: not before the plan's last waypoint, and within the simulated hold after it
    assert home - 0.05 <= row["arrival_s"] <= home + task.config.simulation.hold_time
    assert row["fastest_verified_s"] is not None and row["fastest_verified_s"] < row["arrival_s"]
    assert "fastest verified [s]" in result.markdown


def test_a_plan_already_in_the_folder_is_reused_and_one_of_another_config_is_not(task, tmp_path):
    """``--out``: a second run (other samples, another seed) takes the plan from the folder, as
    long as the same config made it (its ``config_hash``)."""
    from biorob_ocp.pipeline.robustness import robustness

    out = tmp_path / "out"
    robustness(task, out, [Method.RUCKIG], samples=2, scheduler="serial")
    path = out / "ruckig" / "summary.json"
    summary = json.loads(path.read_text())
    path.write_text(json.dumps({**summary, "plan_time_s": -1.0}))  # a mark only a reused plan carries
    robustness(task, out, [Method.RUCKIG], samples=3, seed=1, scheduler="serial")
    assert json.loads(path.read_text())["plan_time_s"] == -1.0
    assert json.loads((out / "robustness.json").read_text())["samples"] == 3
    path.write_text(json.dumps({**summary, "plan_time_s": -1.0, "config_hash": "another config"}))
    robustness(task, out, [Method.RUCKIG], samples=2, scheduler="serial")
    assert json.loads(path.read_text())["plan_time_s"] > 0
