"""Plans and runs as ROS 2 bags (MCAP, or a rosbag2 folder), written with ``rosbags``; joint states
and trajectories read back from them (``rosbags`` for bag folders, the MCAP format's own
``mcap-ros2-support`` for a lone ``.mcap`` file).

Topics of an export, stamped on one clock from the plan's start (t = 0 at 0 ns):

- ``/<method>/joint_trajectory``: ``trajectory_msgs/msg/JointTrajectory``, the planned joint
  positions, velocities, accelerations and the motor torque as effort, one message;
- ``/<method>/motor_reference``: ``trajectory_msgs/msg/JointTrajectory``, the motor set-points
  theta_d (positions, velocities) and tau_m,d (effort);
- ``/<method>/payload_kg``: ``std_msgs/msg/Float64``, the payload the plan is for, at the samples
  that keep it as a piecewise-linear signal (:func:`changes`);
- ``/<method>/<scenario>/joint_states``: ``sensor_msgs/msg/JointState`` at the control rate, link
  side: the encoders' q (``log.csv``), the simulated dq, the springs' torque on the links from the
  readings as effort;
- ``/<method>/<scenario>/motor_states``: the same, motor side (theta read, dtheta, tau_m);
- ``/<method>/<scenario>/payload_kg``: ``std_msgs/msg/Float64``, the payload the run carries (as
  the plan's);
- ``/<method>/verification``: ``std_msgs/msg/String``, the method's rows of ``verification.json``.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from biorob_ocp.common.errors import ConfigError
from biorob_ocp.common.files import PlannedMotion, read_columns, read_trajectory_csv
from biorob_ocp.robot.model import RobotModel

TYPES = get_typestore(Stores.ROS2_HUMBLE)
JOINT_STATE = "sensor_msgs/msg/JointState"
JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
FLOAT = "std_msgs/msg/Float64"
STRING = "std_msgs/msg/String"


class ExportFormat(Enum):
    """A single MCAP file, a rosbag2 folder (MCAP storage) as ``ros2 bag record`` writes it, or a
    trajectory-controller goal (:mod:`biorob_ocp.ros.controller`)."""

    MCAP = "mcap"
    ROSBAG2 = "rosbag2"
    ROS2_CONTROL = "ros2-control"


def sec_nanosec(seconds: float) -> dict[str, int]:
    """ROS time fields of ``seconds``: whole seconds and nanoseconds (rounded to 1 ns, below 1e9)."""
    sec, nanosec = divmod(int(round(seconds * 1e9)), 1_000_000_000)
    return {"sec": sec, "nanosec": nanosec}


def _seconds(stamp) -> float:
    """A ROS ``Time`` or ``Duration`` in seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def _header(seconds: float, frame: str = ""):
    stamp = TYPES.types["builtin_interfaces/msg/Time"](**sec_nanosec(seconds))
    return TYPES.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def _trajectory(names, t, positions, velocities, accelerations, effort):
    point = TYPES.types["trajectory_msgs/msg/JointTrajectoryPoint"]
    points = [
        point(
            positions=positions[k],
            velocities=velocities[k],
            accelerations=accelerations[k] if accelerations is not None else np.zeros(0),
            effort=effort[k],
            time_from_start=TYPES.types["builtin_interfaces/msg/Duration"](**sec_nanosec(float(t[k] - t[0]))),
        )
        for k in range(len(t))
    ]
    return TYPES.types[JOINT_TRAJECTORY](header=_header(0.0), joint_names=list(names), points=points)


def _joint_state(names: list[str], seconds, position, velocity, effort):
    return TYPES.types[JOINT_STATE](
        header=_header(seconds), name=names, position=position, velocity=velocity, effort=effort
    )


@dataclass(frozen=True)
class Exported:
    """What an export wrote: the file (or folder), its topics, its size [bytes]."""

    path: Path
    topics: tuple[str, ...]
    size: int


def plans_in(folder: Path) -> list[Path]:
    """The method folders of what ``plan``, ``check`` or ``compare`` wrote (a plan in each)."""
    return sorted(p for p in Path(folder).iterdir() if (p / "trajectory.csv").is_file())


def _runs(method_folder: Path) -> list[Path]:
    return sorted(p for p in method_folder.iterdir() if (p / "simulation.csv").is_file() and (p / "log.csv").is_file())


def methods_in(folder: Path) -> list[Path]:
    """The method folders of what ``plan``, ``simulate``, ``check`` or ``compare`` wrote: a plan,
    or simulated runs, in each."""
    return sorted(p for p in Path(folder).iterdir() if p.is_dir() and ((p / "trajectory.csv").is_file() or _runs(p)))


def export_bag(robot: RobotModel, folder: Path, out: Path, fmt: ExportFormat) -> Exported:
    """Every plan in ``folder`` (and its simulations and verification) as a bag at ``out``
    (``fmt``: MCAP or ROSBAG2), written whole or not at all.

    Raises
    ------
    ~biorob_ocp.ConfigError
        neither a plan nor a run in ``folder``.
    """
    folder, out = Path(folder), Path(out)
    methods = methods_in(folder) if folder.is_dir() else []
    if not methods:
        raise ConfigError(
            str(folder), "<folder>", "holds no plan and no run", "give what plan, simulate, check or compare wrote"
        )
    verification = folder / "verification.json"
    rows = json.loads(verification.read_text())["constraints"] if verification.is_file() else []
    names, n = robot.joint_names, robot.n
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent if out.parent.exists() else None))
    bag = staging / "bag"
    topics = []
    try:
        with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as writer:

            def write(topic: str, msgtype: str, seconds: float, message) -> None:
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=TYPES)
                    topics.append(topic)
                stamp = int(round(seconds * 1e9))
                writer.write(connections[topic], stamp, TYPES.serialize_cdr(message, msgtype))

            connections: dict = {}
            for method_folder in methods:
                method = method_folder.name
                if (method_folder / "trajectory.csv").is_file():
                    _write_plan(write, names, f"/{method}", read_trajectory_csv(method_folder / "trajectory.csv", n))
                for run in _runs(method_folder):
                    _write_run(write, robot, f"/{method}/{run.name}", run)
                mine = [r for r in rows if r.get("method") == method]
                if mine:
                    write(f"/{method}/verification", STRING, 0.0, TYPES.types[STRING](data=json.dumps(mine)))
        if fmt is ExportFormat.MCAP:
            (inner,) = bag.glob("*.mcap")
            inner.replace(staging / "out")
            if out.exists():
                out.unlink()
            (staging / "out").replace(out)
        else:
            if out.exists():
                shutil.rmtree(out)
            bag.replace(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    size = out.stat().st_size if out.is_file() else sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    return Exported(out, tuple(topics), size)


def changes(values: np.ndarray) -> np.ndarray:
    """The samples of a piecewise-linear signal that keep it: the ends, every sample that differs
    from the one before, and the one before each such (interpolating them gives every sample back)."""
    moved = np.flatnonzero(np.diff(values) != 0) + 1
    return np.unique(np.concatenate([[0, len(values) - 1], moved, moved - 1]))


def _write_payload(write, topic: str, t: np.ndarray, payload: np.ndarray) -> None:
    for k in changes(payload):
        write(topic, FLOAT, float(t[k]), TYPES.types[FLOAT](data=float(payload[k])))


def _write_plan(write, names: list[str], prefix: str, motion: PlannedMotion) -> None:
    link = _trajectory(names, motion.t, motion.q, motion.dq, motion.ddq, motion.tau_m)
    write(f"{prefix}/joint_trajectory", JOINT_TRAJECTORY, 0.0, link)
    motor = _trajectory(names, motion.t, motion.theta, motion.dtheta, None, motion.tau_m)
    write(f"{prefix}/motor_reference", JOINT_TRAJECTORY, 0.0, motor)
    _write_payload(write, f"{prefix}/payload_kg", motion.t - motion.t[0], motion.payload)


def _write_run(write, robot: RobotModel, prefix: str, run: Path) -> None:
    """A simulated run as the arm's sensors give it: the log's encoder readings, drive torques and
    payload (``log.csv``), the simulated rates (``simulation.csv``), the springs' torque on the
    links from the readings."""
    n = robot.n
    log = read_columns(run / "log.csv", ["t", *(f"{p}{i + 1}" for p in ("q", "theta", "tau_m") for i in range(n))])
    rates = read_columns(run / "simulation.csv", ["t", *(f"{p}{i + 1}" for p in ("dq", "dtheta") for i in range(n))])
    group = {p: np.column_stack([log[f"{p}{i + 1}"] for i in range(n)]) for p in ("q", "theta", "tau_m")}
    group.update({p: np.column_stack([rates[f"{p}{i + 1}"] for i in range(n)]) for p in ("dq", "dtheta")})
    link_torque = robot.spring_torque_on_links(robot.spring_torque(robot.deflection(group["q"], group["theta"])))
    t = log["t"] - log["t"][0]
    names = list(robot.joint_names)
    for k in range(len(t)):
        seconds = float(t[k])
        write(
            f"{prefix}/joint_states",
            JOINT_STATE,
            seconds,
            _joint_state(names, seconds, group["q"][k], group["dq"][k], link_torque[k]),
        )
        write(
            f"{prefix}/motor_states",
            JOINT_STATE,
            seconds,
            _joint_state(names, seconds, group["theta"][k], group["dtheta"][k], group["tau_m"][k]),
        )
    _write_payload(write, f"{prefix}/payload_kg", t, log.get("payload_kg", np.zeros(t.size)))


# ----------------------------------------------------------------------------- reading back
def is_bag(path: str | Path) -> bool:
    """A ``.mcap`` file or a rosbag2 folder (one with ``metadata.yaml``)."""
    path = Path(path)
    return path.suffix == ".mcap" or (path.is_dir() and (path / "metadata.yaml").is_file())


def _messages(path: Path, topic: str):
    """``(stamp [s], message)`` of ``topic`` in ``path``, in bag time order."""
    if path.is_file():
        for m in read_ros2_messages(str(path), topics=[topic]):
            yield m.log_time_ns * 1e-9, m.ros_msg
        return
    with AnyReader([path], default_typestore=TYPES) as reader:
        wanted = [c for c in reader.connections if c.topic == topic]
        for connection, stamp, raw in reader.messages(connections=wanted):
            yield stamp * 1e-9, reader.deserialize(raw, connection.msgtype)


def _signal_at(path: Path, topic: str, times: np.ndarray) -> np.ndarray:
    """A ``Float64`` topic's values interpolated at ``times`` [s] (its samples keep it piecewise-linear)."""
    stamps, values = zip(*((stamp, msg.data) for stamp, msg in _messages(path, topic)), strict=True)
    return np.interp(times, np.array(stamps), np.array(values))


def _topics(path: Path) -> dict[str, str]:
    """Every topic of the bag and its message type."""
    if not path.exists():
        raise ConfigError(str(path), "<file>", "no such bag", "check the path")
    if path.is_file():
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
        schemas = summary.schemas if summary else {}
        return {c.topic: schemas[c.schema_id].name for c in (summary.channels.values() if summary else [])}
    with AnyReader([path], default_typestore=TYPES) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


def _topic(path: Path, found: dict[str, str], asked: str | None, msgtype: str, suffix: str, option: str) -> str:
    """The topic ``asked`` (or the only one of ``msgtype`` ending in ``suffix``), checked."""
    if asked is None:
        candidates = [t for t, kind in found.items() if kind == msgtype and t.endswith(suffix)]
        if len(candidates) != 1:
            listing = ", ".join(f"{t} ({kind})" for t, kind in found.items()) or "none"
            raise ConfigError(
                str(path),
                option,
                f"{'no' if not candidates else 'more than one'} {msgtype} topic ending in "
                f"'{suffix}'; the topics: {listing}",
                f"name one with {option}",
            )
        return candidates[0]
    if asked not in found:
        raise ConfigError(
            str(path), option, f"no topic {asked}; the topics: {', '.join(found) or 'none'}", "name one of them"
        )
    if found[asked] != msgtype:
        raise ConfigError(str(path), option, f"{asked} is a {found[asked]}, not a {msgtype}", f"name a {msgtype} topic")
    return asked


def _states(path: Path, topic: str, names: tuple[str, ...], option: str):
    """A JointState topic in the robot's joint order: times [s] (N,), position, velocity, effort (N, n)."""
    t, rows = [], []
    for _, msg in _messages(path, topic):
        if list(msg.name) != list(names):
            missing = [j for j in names if j not in list(msg.name)]
            if missing:
                raise ConfigError(
                    str(path),
                    option,
                    f"{topic} names the joints {', '.join(msg.name)}, not the robot's {', '.join(names)}",
                    "record the robot's joints, or load the robot the bag was recorded with",
                )
        order = [list(msg.name).index(j) for j in names]
        t.append(_seconds(msg.header.stamp))
        rows.append(
            [
                np.asarray(getattr(msg, f), float)[order] if len(getattr(msg, f)) else np.full(len(names), np.nan)
                for f in ("position", "velocity", "effort")
            ]
        )
    t = np.array(t)
    if t.size < 2:
        raise ConfigError(str(path), option, f"{topic} has {t.size} messages", "record the motion")
    backwards = np.flatnonzero(np.diff(t) <= 0)
    if backwards.size:
        raise ConfigError(
            str(path),
            option,
            f"time goes back in {topic} at message {backwards[0] + 2} ({t[backwards[0] + 1]:.6f} s)",
            "record with one clock",
        )
    values = np.array(rows)
    return t, values[:, 0], values[:, 1], values[:, 2]


@dataclass(frozen=True)
class StatesLog:
    """A recorded run on one uniform grid: t (N,) [s] from 0, q, theta, tau_m (N, n), payload (N,) [kg]."""

    t: np.ndarray
    q: np.ndarray
    theta: np.ndarray
    tau_m: np.ndarray
    payload: np.ndarray


def read_states(
    path: str | Path,
    names: tuple[str, ...],
    joint_topic: str | None = None,
    motor_topic: str | None = None,
    payload_topic: str | None = None,
) -> StatesLog:
    """The link- and motor-side ``JointState`` topics of a bag (default: the one topic ending in
    ``joint_states``, the one ending in ``motor_states``), with the payload (a ``Float64`` topic
    ending in ``payload_kg``, else 0), resampled onto the link side's grid.

    Raises
    ------
    ~biorob_ocp.ConfigError
        no such topic (the ones there listed), one of another message type, joint names that are
        not the robot's, time going back, a gap longer than a control period (the median step).
    """
    path = Path(path)
    found = _topics(path)
    joint = _topic(path, found, joint_topic, JOINT_STATE, "joint_states", "--joint-topic")
    motor = _topic(path, found, motor_topic, JOINT_STATE, "motor_states", "--motor-topic")
    t, q, _, _ = _states(path, joint, names, "--joint-topic")
    tm, theta, _, tau_m = _states(path, motor, names, "--motor-topic")
    step = float(np.median(np.diff(t)))
    for label, times in ((joint, t), (motor, tm)):
        gaps = np.flatnonzero(np.diff(times) > 1.5 * step)
        if gaps.size:
            k = gaps[0]
            raise ConfigError(
                str(path),
                label,
                f"a gap of {times[k + 1] - times[k]:.4f} s at {times[k]:.4f} s, longer than "
                f"a control period ({step:.4f} s)",
                "record without drops, or cut the log there",
            )
    grid = np.arange(max(t[0], tm[0]), min(t[-1], tm[-1]) + 0.5 * step, step)

    def on_grid(times, values):
        return np.column_stack([np.interp(grid, times, values[:, j]) for j in range(values.shape[1])])

    payload = np.zeros(grid.size)
    carried = [topic for topic, kind in found.items() if kind == FLOAT and topic.endswith("payload_kg")]
    topic = payload_topic or (carried[0] if len(carried) == 1 else None)
    if topic is not None:
        payload = _signal_at(path, topic, grid)
    return StatesLog(grid - grid[0], on_grid(t, q), on_grid(tm, theta), on_grid(tm, tau_m), payload)


def read_trajectory_topic(path: str | Path, names: tuple[str, ...], topic: str | None = None) -> PlannedMotion:
    """A ``JointTrajectory`` topic as a motion (its first message; default: the one topic ending
    in ``joint_trajectory``), with the motor set-points from the ``motor_reference`` topic beside it
    and the payload from the ``payload_kg`` one (else 0).

    Raises
    ------
    ~biorob_ocp.ConfigError
        as :func:`read_states`; no ``motor_reference`` topic beside the trajectory.
    """
    path = Path(path)
    found = _topics(path)
    topic = _topic(path, found, topic, JOINT_TRAJECTORY, "joint_trajectory", "--topic")
    motor = topic.rsplit("/", 1)[0] + "/motor_reference"
    if found.get(motor) != JOINT_TRAJECTORY:
        raise ConfigError(str(path), "--topic", f"no {motor} beside {topic}", "export the plan with biorob-ocp export")

    def first(name):
        msg = next(m for _, m in _messages(path, name))
        if list(msg.joint_names) != list(names):
            raise ConfigError(
                str(path),
                "--topic",
                f"{name} names the joints {', '.join(msg.joint_names)}, not the robot's {', '.join(names)}",
                "load the robot the plan was made for",
            )
        t = np.array([_seconds(p.time_from_start) for p in msg.points])
        if np.any(np.diff(t) <= 0):
            raise ConfigError(str(path), "--topic", f"time goes back in {name}", "give a trajectory in time order")
        get = {
            f: np.array([np.asarray(getattr(p, f), float) for p in msg.points])
            for f in ("positions", "velocities", "effort")
        }
        return t, get

    t, link = first(topic)
    _, motor_side = first(motor)
    carried = topic.rsplit("/", 1)[0] + "/payload_kg"
    payload = _signal_at(path, carried, t) if found.get(carried) == FLOAT else np.zeros(t.size)
    return PlannedMotion(
        t,
        link["positions"],
        link["velocities"],
        motor_side["positions"],
        motor_side["velocities"],
        motor_side["effort"],
        payload,
    )
