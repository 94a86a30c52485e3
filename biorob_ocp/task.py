"""A pick-and-place task: the validated config, its robot, and the geometric joint path.

The path: home -> above pick -> straight down -> dwell (grasp) -> straight up -> transfer ->
straight down to place -> dwell (release) -> straight up -> home. Straight segments are sampled
finely and solved by IK in sequence; joint moves are straight lines in joint space.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from .config import TaskConfig, load_config
from .errors import ConfigError
from .kinematics import DifferentialIK, UnreachableError, ik_along_line, solve_ik
from .model import RobotModel, load_robot


class SegmentKind(Enum):
    JOINT = "joint"     # straight in joint space
    LINE = "line"       # straight in Cartesian space (tip), constant pitch
    DWELL = "dwell"     # at rest


@dataclass(frozen=True)
class Waypoint:
    """A named point of the task: tip position [m], pitch [rad], joint angles [rad]."""

    name: str
    position: np.ndarray
    pitch: float
    q: np.ndarray


@dataclass(frozen=True)
class Segment:
    """A piece of the path from waypoint ``start`` to ``end``, sampled as joint angles (K, n)."""

    name: str
    kind: SegmentKind
    start: str
    end: str
    samples: np.ndarray
    payload: tuple[float, float]  # carried at the start and at the end [kg]; a dwell changes it
    duration: float         # nominal duration from the speed rule [s]


@dataclass(frozen=True)
class Task:
    """A loaded task: config, robot, named waypoints and the sampled joint path."""

    path: Path
    config: TaskConfig
    robot: RobotModel
    waypoints: dict[str, Waypoint]
    segments: tuple[Segment, ...]

    @property
    def payload(self) -> float:
        return self.config.payload_kg

    @property
    def config_hash(self) -> str:
        """Fingerprint of the task and robot files and the toolkit's version: a plan made from
        them can be reused."""
        import hashlib
        from importlib.metadata import version

        robot = (self.path.parent / self.config.robot).resolve()
        content = self.path.read_bytes() + robot.read_bytes() + version("biorob-ocp").encode()
        return hashlib.sha256(content).hexdigest()[:16]

    def line_segments(self) -> list[Segment]:
        return [s for s in self.segments if s.kind is SegmentKind.LINE]


def load_task(path: str | Path) -> Task:
    """Load a task config, its robot and build the joint path.

    Raises
    ------
    ConfigError  bad fields, unreachable or out-of-limits waypoints, a pick below the table.
    """
    path = Path(path)
    cfg = load_config(path, TaskConfig)
    robot_path = (path.parent / cfg.robot).resolve()
    if not robot_path.is_file():
        raise ConfigError(str(path), "robot", f"no robot config at {robot_path}",
                          "give a path relative to the task file")
    robot = load_robot(robot_path)
    _check_task(path, cfg, robot)
    try:
        waypoints, segments = _build_path(cfg, robot)
    except UnreachableError as exc:
        raise ConfigError(str(path), exc.constraint, exc.detail) from None
    _check_clearance(path, cfg, robot, segments)
    return Task(path, cfg, robot, waypoints, tuple(segments))


def _check_task(path: Path, cfg: TaskConfig, robot: RobotModel) -> None:
    home = np.asarray(cfg.home)
    if home.shape != (robot.n,):
        raise ConfigError(str(path), "home", f"expected {robot.n} joint angles, got {home.size}",
                          "give one angle per joint [rad]")
    outside = (home < robot.q_lower) | (home > robot.q_upper)
    if outside.any():
        k = int(np.argmax(outside))
        raise ConfigError(str(path), f"home[{k}]", f"{home[k]:.3f} rad is outside the joint limits "
                          f"[{robot.q_lower[k]:.2f}, {robot.q_upper[k]:.2f}]", "move it inside")
    for name in ("pick", "place"):
        z = getattr(cfg, name).position[2]
        if z < cfg.table_height:
            raise ConfigError(str(path), f"{name}.position", f"z = {z:.3f} m is below the table "
                              f"(table_height {cfg.table_height:.3f} m)", "raise it above the table")


def _build_path(cfg: TaskConfig, robot: RobotModel):
    ik = DifferentialIK(robot)
    rule, spacing = cfg.speed_rule, cfg.path
    home = np.asarray(cfg.home, dtype=float)
    up = np.array([0.0, 0.0, cfg.approach_height])
    poses = {}
    q_ref = home
    for name, pose in (("pick", cfg.pick), ("place", cfg.place)):
        solve_ik(robot, pose.position, pose.pitch, q_ref, f"{name}.position", ik)
        above = np.asarray(pose.position) + up
        q_above = solve_ik(robot, above, pose.pitch, q_ref, "approach_height", ik)
        poses[name] = (above, q_above, pose)
        q_ref = q_above
    waypoints = {"home": Waypoint("home", robot.tip_position(home), robot.tip_pitch(home), home)}
    segments: list[Segment] = []

    def joint_move(name, start, q_end, end, payload):
        q0 = waypoints[start].q
        count = max(2, int(np.ceil(np.abs(q_end - q0).max() / spacing.joint_spacing)) + 1)
        samples = q0 + np.linspace(0, 1, count)[:, None] * (q_end - q0)
        duration = max(np.abs(q_end - q0).max() / rule.joint_speed, rule.min_time)
        segments.append(Segment(name, SegmentKind.JOINT, start, end, samples, (payload, payload), duration))

    def line(name, start, end, position, pitch, payload):
        p0 = waypoints[start].position
        samples = ik_along_line(robot, p0, position, pitch, waypoints[start].q, spacing.line_spacing, name, ik)
        duration = max(np.linalg.norm(np.asarray(position) - p0) / rule.line_speed, rule.min_time)
        segments.append(Segment(name, SegmentKind.LINE, start, end, samples, (payload, payload), duration))
        waypoints[end] = Waypoint(end, np.asarray(position, dtype=float), pitch, samples[-1])

    def dwell(name, at, seconds, before, after):
        q = waypoints[at].q
        segments.append(Segment(name, SegmentKind.DWELL, at, at, np.array([q, q]), (before, after), seconds))

    payload = cfg.payload_kg
    carried = 0.0
    previous = "home"
    for name, dwell_time in (("pick", cfg.dwell.pick), ("place", cfg.dwell.place)):
        above, q_above, pose = poses[name]
        above_name = f"above_{name}"
        waypoints[above_name] = Waypoint(above_name, above, pose.pitch, q_above)
        joint_move(f"to_{above_name}", previous, q_above, above_name, carried)
        line(f"descend_{name}", above_name, name, pose.position, pose.pitch, carried)
        after = payload if name == "pick" else 0.0
        dwell({"pick": "grasp", "place": "release"}[name], name, dwell_time, carried, after)
        carried = after
        line(f"lift_{name}", name, above_name, above, pose.pitch, carried)
        previous = above_name
    joint_move("return_home", previous, home, "home", carried)
    return waypoints, segments


def _check_clearance(path: Path, cfg: TaskConfig, robot: RobotModel, segments) -> None:
    """Joint moves must keep the tip above the table (straight segments end on it by design)."""
    for seg in segments:
        if seg.kind is not SegmentKind.JOINT:
            continue
        for q in seg.samples:
            z = robot.tip_position(q)[2]
            if z < cfg.table_height:
                raise ConfigError(str(path), "approach_height",
                                  f"the joint move '{seg.name}' brings the tip to z = {z:.3f} m, below "
                                  f"the table at {cfg.table_height:.3f} m", "raise approach_height or home")
