"""URDF out and in: Pinocchio's own parse agrees with the toolkit; a second arm given as URDF
plans, simulates and verifies; bad URDFs get one line and exit 2."""

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
import yaml
from conftest import ROBOT_CONFIG, ROOT, one_error_line, random_state, run_cli

from biorob_ocp import load_robot
from biorob_ocp.robot.urdf import NAMESPACE, robot_urdf

PLANAR = ROOT / "configs" / "robots" / "planar_sea3.yaml"
PLANAR_URDF = PLANAR.with_suffix(".urdf")
RAW = yaml.safe_load(ROBOT_CONFIG.read_text())


def _rigid_errors(robot, model: pin.Model, payload: float, rng, count=100):
    """Max |g - g_pin| [Nm], |M - M_pin| [kg m^2] and tip position error [m] at random poses."""
    data = model.createData()
    tip = model.getFrameId("tip" if model.existFrame("tip") else "gripper")
    errors = np.zeros(3)
    for _ in range(count):
        q = rng.uniform(robot.q_lower, robot.q_upper)
        mass = pin.crba(model, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        pin.framesForwardKinematics(model, data, q)
        errors = np.maximum(
            errors,
            [
                np.abs(pin.computeGeneralizedGravity(model, data, q) - robot.gravity(q, payload)).max(),
                np.abs(mass - robot.mass_matrix(q, payload)).max(),
                np.abs(data.oMf[tip].translation - robot.tip_position(q)).max(),
            ],
        )
    return errors


def test_exported_urdf_has_the_toolkits_rigid_dynamics(robot, rng, tmp_path):
    path = tmp_path / "biorob.urdf"
    result = run_cli("urdf", ROBOT_CONFIG, "--out", path, "--payload", 0.5)
    assert result.returncode == 0, result.stderr
    gravity, mass, tip = _rigid_errors(robot, pin.buildModelFromUrdf(str(path)), 0.5, rng)
    assert gravity < 1e-9 and mass < 1e-9 and tip < 1e-12
    # with the payload in the URDF's tip link and none in the toolkit, gravity must differ
    assert _rigid_errors(robot, pin.buildModelFromUrdf(str(path)), 0.0, rng, 5)[0] > 0.1


def test_exported_urdf_keeps_the_elastic_model(robot):
    """Every spring, gear, motor, drive and coupling figure of the YAML is in the extension."""
    root = ET.fromstring(robot_urdf(robot))
    ns = {"b": NAMESPACE}
    joints = root.findall("b:elastic_model/b:joint", ns)
    assert [j.get("name") for j in joints] == [j["name"] for j in RAW["joints"]]
    for element, raw in zip(joints, RAW["joints"]):
        assert float(element.find("b:spring", ns).get("k1")) == raw["spring"]["k1"]
        assert float(element.find("b:spring", ns).get("k3")) == raw["spring"]["k3"]
        assert float(element.get("max_deflection")) == raw["max_deflection"]
        for key, value in raw["gear"].items():
            assert float(element.find("b:gear", ns).get(key)) == value
        for key, value in RAW["motor"].items():
            assert float(element.find("b:motor", ns).get(key)) == value
    drive = root.find("b:elastic_model/b:drive", ns)
    assert {k: float(v) for k, v in drive.attrib.items()} == RAW["drive"]
    (coupling,) = root.findall("b:elastic_model/b:coupling", ns)
    c = RAW["couplings"][0]
    assert coupling.get("joint") == RAW["joints"][c["joint"] - 1]["name"]
    assert float(coupling.get("ratio")) == c["deflection_pulley_radius"] / c["joint_pulley_radius"]
    ratios = [float(t.find("actuator/mechanicalReduction").text) for t in root.findall("transmission")]
    assert ratios == [j["gear"]["ratio"] for j in RAW["joints"]]


def _urdf_robot_yaml(tmp_path, urdf_name, joints=None, **extra):
    """A robot YAML naming a URDF, with the BioRob's elastic parts."""
    cfg = {k: v for k, v in RAW.items() if k != "joints"}
    cfg["urdf"] = urdf_name
    cfg["joints"] = joints or [{k: v for k, v in j.items() if k not in ("dh", "limits", "link")} for j in RAW["joints"]]
    cfg.update(extra)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_urdf_round_trip_gives_the_same_elastic_robot(robot, rng, tmp_path):
    (tmp_path / "arm.urdf").write_text(robot_urdf(robot))
    back = load_robot(_urdf_robot_yaml(tmp_path, "arm.urdf", tip_link="tip"))
    np.testing.assert_allclose(back.q_lower, robot.q_lower)
    np.testing.assert_allclose(back.joint_friction, robot.joint_friction)
    for _ in range(20):
        x, u = random_state(robot, rng), rng.uniform(-5, 5, robot.n)
        np.testing.assert_allclose(back.xdot(x, u, payload=0.5), robot.xdot(x, u, payload=0.5), atol=1e-9)
        np.testing.assert_allclose(back.tip_position(x[:4]), robot.tip_position(x[:4]), atol=1e-12)
        assert back.tip_pitch(x[:4]) == pytest.approx(robot.tip_pitch(x[:4]), abs=1e-12)


def test_second_arm_from_urdf_matches_pinocchios_parse(rng):
    """The planar arm's joints turn about -y in its URDF; turned onto z, the dynamics must not change."""
    planar = load_robot(PLANAR)
    assert planar.n == 3 and planar.joint_names == ("shoulder", "elbow", "wrist")
    errors = _rigid_errors(planar, pin.buildModelFromUrdf(str(PLANAR_URDF)), 0.0, rng)
    assert errors[0] < 1e-9 and errors[1] < 1e-9 and errors[2] < 1e-12
    # textbook statics of a 3-link planar arm in a vertical plane, stretched out horizontally
    g = 9.81
    assert planar.gravity(np.zeros(3))[2] == pytest.approx(g * 0.2 * 0.05)
    assert planar.gravity(np.zeros(3))[0] == pytest.approx(g * (0.8 * 0.12 + 0.45 * 0.41 + 0.2 * 0.6))
    assert planar.tip_pitch(np.array([0.3, -0.2, 0.4])) == pytest.approx(0.5)


def test_second_arm_plans_simulates_and_verifies(tmp_path):
    result = run_cli(
        "check",
        ROOT / "configs" / "planar_pick_place.yaml",
        "--out",
        tmp_path,
        "--method",
        "optimal",
        "--method",
        "ruckig",
        "--quiet",
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.count("all limits hold") == 2


def test_a_links_collision_capsule_covers_its_urdf_shapes(tmp_path):
    # the forearm (0.25 m along x) gets a box, a sphere and a capsule; the wrist's gripper sphere
    # is on the fixed gripper link. Each farthest point from the link's axis, by hand:
    shapes = (
        '<collision><origin xyz="0.1 0 0"/><geometry><box size="0.1 0.06 0.08"/></geometry></collision>'  # 0.05
        '<collision><origin xyz="0.25 0 0.04"/><geometry><sphere radius="0.02"/></geometry></collision>'  # 0.06
        '<collision><origin xyz="0.1 0 0" rpy="1.5707963267948966 0 0"/>'  # axis along y: ends 0.07 off
        '<geometry><capsule radius="0.01" length="0.14"/></geometry></collision>'  # 0.08
    )
    path = _planar_variant(
        tmp_path,
        edit_urdf=lambda t: t.replace(
            '<geometry><cylinder radius="0.03" length="0.25"/></geometry></collision>',
            '<geometry><cylinder radius="0.03" length="0.25"/></geometry></collision>' + shapes,
        ).replace('<sphere radius="0.02"/></geometry></collision>', '<sphere radius="0.035"/></geometry></collision>'),
    )
    np.testing.assert_allclose(load_robot(path).collision_radius, [0.03, 0.08, 0.035], atol=1e-12)
    raw = yaml.safe_load(path.read_text())
    raw["joints"][1]["collision"] = 0.045  # the robot config's radius wins
    path.write_text(yaml.safe_dump(raw))
    assert load_robot(path).collision_radius[1] == 0.045


def test_a_written_urdf_keeps_the_collision_radii(robot, tmp_path):
    (tmp_path / "arm.urdf").write_text(robot_urdf(robot))
    joints = [{k: v for k, v in j.items() if k not in ("dh", "limits", "link", "collision")} for j in RAW["joints"]]
    back = load_robot(_urdf_robot_yaml(tmp_path, "arm.urdf", joints, tip_link="tip"))
    np.testing.assert_allclose(back.collision_radius, robot.collision_radius, atol=1e-12)


def _planar_variant(tmp_path, edit_urdf=lambda text: text, edit_joints=lambda joints: joints):
    raw = yaml.safe_load(PLANAR.read_text())
    raw["joints"] = edit_joints(raw["joints"])
    (tmp_path / raw["urdf"]).write_text(edit_urdf(PLANAR_URDF.read_text()))
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize(
    "case, expected",
    [
        ("broken XML", "planar_sea3.urdf: line"),
        ("not URDF", "planar_sea3.urdf: <file>: not a URDF that parses"),
        ("prismatic", "planar_sea3.urdf: joint elbow: is prismatic, not revolute; "),
        ("continuous", "planar_sea3.urdf: joint wrist: is continuous (unbounded), not revolute"),
        ("YAML joint not in URDF", "robot.yaml: joints[1].name: 'ellbow' is not a joint of"),
        ("URDF joint not in YAML", "planar_sea3.urdf: joint wrist: has no entry in the robot config's joints"),
        ("order", "robot.yaml: joints: not in the URDF's chain order; list them base to tip: shoulder, elbow, wrist"),
        ("DH beside URDF", "robot.yaml: joints[0].dh: comes from the URDF"),
        ("mesh", "planar_sea3.urdf: link forearm: has a mesh collision element; "),
    ],
)
def test_bad_urdf_gets_one_line(tmp_path, case, expected):
    edits = {
        "broken XML": dict(edit_urdf=lambda t: t.replace("</robot>", "")),
        "not URDF": dict(edit_urdf=lambda t: t.replace('<parent link="upper_arm"/>', '<parent link="nowhere"/>')),
        "prismatic": dict(
            edit_urdf=lambda t: t.replace('name="elbow" type="revolute"', 'name="elbow" type="prismatic"')
        ),
        "continuous": dict(
            edit_urdf=lambda t: t.replace('name="wrist" type="revolute"', 'name="wrist" type="continuous"')
        ),
        "YAML joint not in URDF": dict(edit_joints=lambda j: [j[0], {**j[1], "name": "ellbow"}, j[2]]),
        "URDF joint not in YAML": dict(edit_joints=lambda j: j[:2]),
        "order": dict(edit_joints=lambda j: [j[1], j[0], j[2]]),
        "DH beside URDF": dict(edit_joints=lambda j: [{**j[0], "dh": {"a": 0.1, "alpha": 0, "d": 0}}, *j[1:]]),
        "mesh": dict(
            edit_urdf=lambda t: t.replace(
                '<geometry><cylinder radius="0.03" length="0.25"/></geometry></collision>',
                '<geometry><mesh filename="forearm.stl"/></geometry></collision>',
            )
        ),
    }
    path = _planar_variant(tmp_path, **edits[case])
    line = one_error_line(run_cli("model", path))
    assert expected in line and "; " in line  # says what is wrong and how to fix it
