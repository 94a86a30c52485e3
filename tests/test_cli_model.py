"""``biorob-ocp model``: the summary, and one-line errors with exit code 2 on bad robot configs."""

import pytest
from conftest import ROBOT_CONFIG, run_cli


def test_model_summary_prints_every_joint():
    result = run_cli("model", ROBOT_CONFIG, process=True)  # the entry point as a process
    assert result.returncode == 0, result.stderr
    for name in ("base_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch"):
        assert name in result.stdout
    shoulder = next(line for line in result.stdout.splitlines() if line.startswith("shoulder_pitch"))
    gravity_load = float(shoulder.split()[4])
    assert gravity_load == pytest.approx(8.348, abs=1e-3)  # 4.52 Nm arm + 0.5 kg at 0.78 m


@pytest.mark.parametrize(
    "edit, field, words",
    [
        (("k1: 10.0", "kk1: 10.0"), "joints[2].spring.kk1", "did you mean 'k1'"),
        (("mass: 0.35", "mass: -0.35"), "joints[2].link.mass", "greater than 0"),
        (("spring: {k1: 10.0, k3: 20.0}", "spring: {k1: 0.0, k3: 0.0}"), "joints[2].spring", "no stiffness"),
        (
            ("spring: {k1: 10.0, k3: 20.0}", "spring: {deflection: [-1, 0, 0.5, 0.4], torque: [-1, 0, 1, 2]}"),
            "joints[2].spring",
            "strictly increasing",
        ),
        (("lower: -2.6, upper: 2.6", "lower: 2.6, upper: -2.6"), "joints[2].limits", "must be below"),
        (("    max_deflection: 0.6\n", ""), "joints[0].max_deflection", "required"),
        (("over_joint: 3", "over_joint: 5"), "couplings[0]", "not a pair of joints"),
    ],
)
def test_bad_robot_config_is_one_line_exit_2(tmp_path, edit, field, words):
    text = ROBOT_CONFIG.read_text()
    assert edit[0] in text
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace(edit[0], edit[1], 1))
    result = run_cli("model", bad)
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert lines[0].startswith(f"error: {bad}: {field}: ")
    assert words in lines[0]


def test_missing_file_is_exit_2(tmp_path):
    result = run_cli("model", tmp_path / "nope.yaml")
    assert result.returncode == 2 and "no such file" in result.stderr
