"""ROS 2 bags: an export read back by the MCAP format's own reader (not the writer's library) equals
the CSVs it stands for; a bag simulates as its CSV does; a trajectory-controller goal samples the
plan; bad bags are refused in one line."""

import json

import numpy as np
import pytest
import yaml
from conftest import ROOT, TASK, one_error_line, run_cli
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer

from biorob_ocp.ros.bags import JOINT_STATE, TYPES, changes


@pytest.fixture(scope="module")
def checked(tmp_path_factory):
    """``check`` of the default task (ruckig), and its export as one MCAP file and as a bag folder."""
    root = tmp_path_factory.mktemp("bags")
    assert run_cli("check", TASK, "--out", root / "run", "--method", "ruckig", "--quiet").returncode == 0
    for fmt, out in (("mcap", root / "run.mcap"), ("rosbag2", root / "bag")):
        result = run_cli("export", root / "run", "--format", fmt, "--out", out, "--task", TASK)
        assert result.returncode == 0, result.stderr
    return root


def _csv(path):
    header = path.read_text().splitlines()[0].split(",")
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    return {name: table[:, i] for i, name in enumerate(header)}


def _messages(bag, topic):
    return [m for m in read_ros2_messages(str(bag), topics=[topic])]


def test_the_plan_reads_back_from_the_mcap_file_as_its_csv(checked):
    plan = _csv(checked / "run" / "ruckig" / "trajectory.csv")
    (message,) = _messages(checked / "run.mcap", "/ruckig/joint_trajectory")
    trajectory = message.ros_msg
    assert list(trajectory.joint_names) == ["base_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch"]
    positions = np.array([p.positions for p in trajectory.points])
    velocities = np.array([p.velocities for p in trajectory.points])
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in trajectory.points])
    np.testing.assert_array_equal(positions, np.column_stack([plan[f"q{i}"] for i in range(1, 5)]))
    np.testing.assert_array_equal(velocities, np.column_stack([plan[f"dq{i}"] for i in range(1, 5)]))
    np.testing.assert_allclose(times, plan["t"] - plan["t"][0], rtol=0, atol=1e-9)  # the message's resolution: 1 ns
    (motor,) = _messages(checked / "run.mcap", "/ruckig/motor_reference")
    efforts = np.array([p.effort for p in motor.ros_msg.points])
    np.testing.assert_array_equal(efforts, np.column_stack([plan[f"tau_m{i}"] for i in range(1, 5)]))


def test_the_run_reads_back_as_its_log_on_one_clock(checked):
    log = _csv(checked / "run" / "ruckig" / "nominal" / "log.csv")
    states = _messages(checked / "run.mcap", "/ruckig/nominal/joint_states")
    motors = _messages(checked / "run.mcap", "/ruckig/nominal/motor_states")
    assert len(states) == len(motors) == log["t"].size
    np.testing.assert_array_equal(np.array([m.ros_msg.position for m in states])[:, 1], log["q2"])
    np.testing.assert_array_equal(np.array([m.ros_msg.effort for m in motors])[:, 2], log["tau_m3"])
    stamps = np.array([m.log_time_ns for m in states]) * 1e-9
    np.testing.assert_allclose(stamps, log["t"] - log["t"][0], rtol=0, atol=1e-9)
    (verification,) = _messages(checked / "run.mcap", "/ruckig/verification")
    rows = json.loads((checked / "run" / "verification.json").read_text())["constraints"]
    assert json.loads(verification.ros_msg.data) == [r for r in rows if r["method"] == "ruckig"]


def test_the_bag_folder_holds_the_same_messages(checked):
    """The rosbag2 folder (as `ros2 bag` writes it), read with rosbags' reader, against the file."""
    with AnyReader([checked / "bag"], default_typestore=TYPES) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        (states,) = [c for c in reader.connections if c.topic == "/ruckig/nominal/joint_states"]
        first = next(reader.messages(connections=[states]))
        position = reader.deserialize(first[2], states.msgtype).position
    for topic in ("/ruckig/joint_trajectory", "/ruckig/nominal/joint_states", "/ruckig/payload_kg"):
        assert counts[topic] == len(_messages(checked / "run.mcap", topic)), topic
    np.testing.assert_array_equal(
        position, _messages(checked / "run.mcap", "/ruckig/nominal/joint_states")[0].ros_msg.position
    )


def test_a_payload_is_kept_at_the_samples_that_keep_it():
    values = np.array([0, 0, 0, 0.1, 0.3, 0.5, 0.5, 0.5, 0.2, 0.2])
    kept = changes(values)
    np.testing.assert_array_equal(np.interp(np.arange(values.size), kept, values[kept]), values)
    assert kept.size < values.size


def test_a_bag_simulates_as_its_csv(checked, tmp_path):
    runs = {}
    for label, source in (("csv", checked / "run" / "ruckig" / "trajectory.csv"), ("bag", checked / "run.mcap")):
        result = (
            run_cli(
                "simulate",
                TASK,
                "--trajectory",
                source,
                "--topic",
                "/ruckig/joint_trajectory",
                "--out",
                tmp_path / label,
            )
            if label == "bag"
            else run_cli("simulate", TASK, "--trajectory", source, "--out", tmp_path / label)
        )
        assert result.returncode == 0, result.stderr
        runs[label] = json.loads((tmp_path / label / "trajectory" / "nominal" / "metrics.json").read_text())
    for key in ("max_joint_error_rad", "max_tip_error_mm", "peak_motor_torque_nm", "duration_s"):
        assert runs["bag"][key] == pytest.approx(runs["csv"][key], rel=1e-6, abs=1e-9), key


def test_a_controller_goal_samples_the_plan_at_its_rate(checked, tmp_path):
    goal_file = tmp_path / "goal.yaml"
    result = run_cli(
        "export", checked / "run", "--format", "ros2-control", "--rate", "50", "--out", goal_file, "--task", TASK
    )
    assert result.returncode == 0, result.stderr
    goal = yaml.safe_load(goal_file.read_text())["trajectory"]
    plan = _csv(checked / "run" / "ruckig" / "trajectory.csv")
    times = np.array([p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"] for p in goal["points"]])
    assert np.allclose(np.diff(times)[:-1], 0.02) and times[-1] == pytest.approx(plan["t"][-1] - plan["t"][0])
    q2 = np.interp(times + plan["t"][0], plan["t"], plan["q2"])
    np.testing.assert_allclose([p["positions"][1] for p in goal["points"]], q2, atol=1e-12)


def _bag_with_states(path, stamps, names=("base_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch")):
    state = TYPES.types[JOINT_STATE]
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic in ("/arm/joint_states", "/arm/motor_states"):
            connection = writer.add_connection(topic, JOINT_STATE, typestore=TYPES)
            for seconds in stamps:
                header = TYPES.types["std_msgs/msg/Header"](
                    stamp=TYPES.types["builtin_interfaces/msg/Time"](
                        sec=int(seconds), nanosec=int(1e9 * (seconds % 1))
                    ),
                    frame_id="",
                )
                message = state(
                    header=header, name=list(names), position=np.zeros(4), velocity=np.zeros(4), effort=np.zeros(4)
                )
                writer.write(connection, int(seconds * 1e9), TYPES.serialize_cdr(message, JOINT_STATE))
    return path


@pytest.mark.parametrize(
    "case, words",
    [
        ("no such topic", "--joint-topic: no topic /nope; the topics: /arm/joint_states, /arm/motor_states"),
        ("wrong type", "--topic: no trajectory_msgs/msg/JointTrajectory topic ending in 'joint_trajectory'"),
        ("other joints", "names the joints a, b, c, d, not the robot's base_yaw"),
        ("time back", "time goes back in /arm/joint_states at message 3"),
        ("a gap", "a gap of 0.0100 s at 0.0020 s, longer than a control period (0.0010 s)"),
    ],
)
def test_a_bad_bag_is_one_line(tmp_path, case, words):
    stamps = np.arange(200) * 1e-3
    if case == "time back":
        stamps[3] = stamps[1]
    if case == "a gap":
        stamps = np.concatenate([stamps[:3], stamps[12:]])
    bag = _bag_with_states(
        tmp_path / "bag",
        stamps,
        ("a", "b", "c", "d")
        if case == "other joints"
        else ("base_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch"),
    )
    robot = ROOT / "configs" / "robots" / "biorob_x4.yaml"
    if case == "wrong type":
        result = run_cli("simulate", TASK, "--trajectory", bag, "--out", tmp_path / "out")
    else:
        extra = ("--joint-topic", "/nope") if case == "no such topic" else ()
        result = run_cli("identify", robot, bag, *extra, "--out", tmp_path / "fitted.yaml")
    line = one_error_line(result)
    assert words in line, line
    assert not (tmp_path / "fitted.yaml").exists() and not (tmp_path / "out").exists()


def test_export_refuses_a_folder_without_plans_and_writes_nothing(tmp_path):
    (tmp_path / "empty").mkdir()
    line = one_error_line(run_cli("export", tmp_path / "empty", "--out", tmp_path / "x.mcap", "--task", TASK))
    assert "holds no plan and no run" in line and not (tmp_path / "x.mcap").exists()
