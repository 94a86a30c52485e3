"""``biorob-ocp check`` and ``compare``: exit codes, verification.json, JUnit, comparison, plots."""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from conftest import ROOT, TASK
from conftest import run_cli as _run_cli


def run_quiet(*args):
    return _run_cli(*args, "--quiet")


def test_compare_writes_the_contract(compared):
    out, result = compared
    data = json.loads((out / "comparison.json").read_text())
    assert list(data["methods"]) == ["filtered-cubic", "ruckig", "toppra", "shaped", "optimal"]
    keys = {
        "duration_s",
        "rms_joint_error_rad",
        "max_joint_error_rad",
        "max_tip_error_mm",
        "residual_oscillation_mm",
        "settle_time_s",
        "peak_motor_torque_nm",
        "peak_voltage_v",
        "peak_current_a",
        "electrical_energy_j",
        "constraints_passed",
        "plan_time_s",
    }
    for row in data["methods"].values():
        assert keys <= set(row)
    for png in ("trajectories.png", "tip_path.png", "torque.png", "tracking_and_residual.png"):
        assert (out / png).stat().st_size > 10_000
    table = (out / "comparison.md").read_text()
    assert table.count("\n| ") == 6 and "| optimal |" in table and "| shaped |" in table
    assert "| optimal |" in result.stdout  # the table is printed too


def test_compare_runs_the_methods_asked(tmp_path):
    """``--method`` picks the methods (in the order given); the table and JSON hold those only."""
    result = run_quiet("compare", TASK, "--out", tmp_path / "out", "--method", "shaped", "--method", "ruckig")
    assert result.returncode == 0, result.stderr
    data = json.loads((tmp_path / "out" / "comparison.json").read_text())
    assert list(data["methods"]) == ["shaped", "ruckig"]
    assert "| ruckig |" in result.stdout and "| optimal |" not in result.stdout


def test_optimal_is_verified_and_arrives_first(compared):
    out, _ = compared
    methods = json.loads((out / "comparison.json").read_text())["methods"]
    assert methods["optimal"]["constraints_passed"] is True
    assert methods["optimal"]["residual_oscillation_mm"] < 1.0
    # the honest task time: until the arm has truly arrived (a filter's tail and ringing count)
    arrival = {name: row["arrival_s"] for name, row in methods.items()}
    assert arrival["optimal"] < arrival["toppra"] < arrival["filtered-cubic"]
    assert arrival["filtered-cubic"] > methods["filtered-cubic"]["duration_s"] - 0.5
    assert methods["optimal"]["duration_s"] < methods["toppra"]["duration_s"] < methods["filtered-cubic"]["duration_s"]


def test_a_comparison_value_recomputed_from_the_simulation_csv(compared):
    out, _ = compared
    methods = json.loads((out / "comparison.json").read_text())["methods"]
    for method in ("ruckig", "optimal"):
        csv = out / method / "nominal" / "simulation.csv"
        header = csv.read_text().splitlines()[0].split(",")
        data = np.loadtxt(csv, delimiter=",", skiprows=1)
        torque = np.column_stack([data[:, header.index(f"tau_m{i}")] for i in range(1, 5)])
        assert methods[method]["peak_motor_torque_nm"] == pytest.approx(np.abs(torque).max(), rel=1e-8)
        q = np.column_stack([data[:, header.index(f"q{i}")] for i in range(1, 5)])
        q_d = np.column_stack([data[:, header.index(f"q_d{i}")] for i in range(1, 5)])
        assert methods[method]["rms_joint_error_rad"] == pytest.approx(np.sqrt(np.mean((q - q_d) ** 2)), rel=1e-6)


def test_check_passes_the_optimal_plan_and_writes_junit(tmp_path):
    junit = tmp_path / "junit.xml"
    result = run_quiet("check", TASK, "--out", tmp_path / "out", "--junit", junit)
    assert result.returncode == 0, result.stdout + result.stderr
    verification = json.loads((tmp_path / "out" / "verification.json").read_text())
    assert verification["passed"] is True
    entry = verification["constraints"][1]
    assert set(entry) >= {"name", "joint", "max", "limit", "margin", "passed"}
    assert entry["margin"] == pytest.approx(entry["limit"] - entry["max"])
    suites = ET.parse(junit).getroot()
    cases = suites.findall(".//testcase")
    assert len(cases) == len(verification["constraints"])
    assert sum(int(s.get("failures")) for s in suites.findall("testsuite")) == 0
    # a second check reuses the plan already in the folder (same config): its summary keeps the
    # first plan's measured plan time (a plan made again measures its own), and the figures are the
    # same up to the CSV's 10 significant digits
    summary = tmp_path / "out" / "optimal" / "summary.json"
    first_plan_time = json.loads(summary.read_text())["plan_time_s"]
    again = run_quiet("check", TASK, "--out", tmp_path / "out")
    assert again.returncode == 0
    assert json.loads(summary.read_text())["plan_time_s"] == first_plan_time
    rerun = json.loads((tmp_path / "out" / "verification.json").read_text())["constraints"]
    for a, b in zip(rerun, verification["constraints"]):
        assert (a["name"], a["joint"], a["passed"]) == (b["name"], b["joint"], b["passed"])
        assert a["max"] == pytest.approx(b["max"], rel=1e-6, abs=1e-9)


def test_check_exits_1_on_a_baseline_timed_too_fast(tmp_path):
    text = TASK.read_text().replace(
        "speed_rule: {line_speed: 0.12, joint_speed: 0.9, min_time: 0.4}",
        "speed_rule: {line_speed: 1.5, joint_speed: 6.0, min_time: 0.05}",
    )
    fast = ROOT / "configs" / f".fast_{tmp_path.name}.yaml"
    fast.write_text(text)
    try:
        result = run_quiet(
            "check", fast, "--out", tmp_path / "out", "--method", "filtered-cubic", "--junit", tmp_path / "junit.xml"
        )
    finally:
        fast.unlink()
    assert result.returncode == 1, result.stdout + result.stderr
    assert "violated" in result.stdout
    verification = json.loads((tmp_path / "out" / "verification.json").read_text())
    failed = [c for c in verification["constraints"] if not c["passed"]]
    assert failed and all(c["margin"] < 0 for c in failed)
    suites = ET.parse(tmp_path / "junit.xml").getroot()
    assert len(suites.findall(".//failure")) == len(failed)


@pytest.mark.parametrize("command", ["check", "compare"])
@pytest.mark.parametrize(
    "edit, field",
    [
        (("table_height: 0.0", "table_hieght: 0.0"), "table_hieght"),
        (("position: [0.45, 0.25, 0.05]", "position: [1.45, 0.25, 0.05]"), "place.position"),
    ],
)
def test_bad_input_is_exit_2_and_leaves_the_folder_alone(tmp_path, command, edit, field):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("earlier results")
    bad = ROOT / "configs" / f".bad_{command}_{tmp_path.name}.yaml"
    bad.write_text(TASK.read_text().replace(edit[0], edit[1], 1))
    try:
        result = run_quiet(command, bad, "--out", out)
    finally:
        bad.unlink()
    assert result.returncode == 2
    line = result.stderr.strip()
    assert line.startswith(f"error: {bad}: {field}: ") and "\n" not in line and "Traceback" not in line
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
