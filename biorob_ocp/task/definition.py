"""A task: the validated config, its robot, and the geometric joint path.

Pick and place: home -> above pick -> straight down -> dwell (grasp) -> straight up -> transfer ->
straight down to place -> dwell (release) -> straight up -> home. Straight segments are sampled
finely and solved by IK in sequence; joint moves are straight lines in joint space.
Point to point: one joint move from ``start`` to ``goal``, rest to rest.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from enum import Enum
from importlib.metadata import version
from pathlib import Path

import numpy as np

from biorob_ocp.common.config import TaskConfig, load_config
from biorob_ocp.common.errors import ConfigError, InfeasibleError
from biorob_ocp.robot.loading import load_robot
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.robot.trajectory import MAX_SAMPLES, RAMP_START, Visit
from biorob_ocp.safety.contact import point_names
from biorob_ocp.task.kinematics import DifferentialIK, UnreachableError, ik_along_line, solve_ik
from biorob_ocp.world.arm import ArmShapes
from biorob_ocp.world.clearance import clearances, nearest
from biorob_ocp.world.paths import PathRequest, free_path
from biorob_ocp.world.scene import Scene, scene_from_config


class TaskKind(Enum):
    PICK_PLACE = "pick-place"
    POINT_TO_POINT = "point-to-point"


class SegmentKind(Enum):
    JOINT = "joint"  # straight in joint space
    LINE = "line"  # straight in Cartesian space (tip), constant pitch
    DWELL = "dwell"  # at rest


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
    duration: float  # nominal duration from the speed rule [s]


@dataclass(frozen=True)
class Task:
    """A loaded task: config, robot, named waypoints and the sampled joint path."""

    path: Path
    config: TaskConfig
    robot: RobotModel
    waypoints: dict[str, Waypoint]
    segments: tuple[Segment, ...]
    scene: Scene  # the cell's obstacles, the table first
    arm: ArmShapes  # the arm's collision shapes, the carried object's too

    @property
    def payload(self) -> float:
        return self.config.payload_kg

    @property
    def kind(self) -> TaskKind:
        return TaskKind.POINT_TO_POINT if self.config.is_point_to_point else TaskKind.PICK_PLACE

    @property
    def targets(self) -> tuple[str, ...]:
        """The waypoints a plan is judged at: pick and place, or the goal of a joint move."""
        return ("goal",) if self.kind is TaskKind.POINT_TO_POINT else ("pick", "place")

    def rest_after(self, name: str) -> float | None:
        """How long the plan rests at target ``name`` [s]: its dwell, or None (the end of the run)."""
        return (
            {"pick": self.config.dwell.pick, "place": self.config.dwell.place}.get(name)
            if self.kind is TaskKind.PICK_PLACE
            else None
        )

    def judged_after_arrival(self, name: str) -> tuple[float, float]:
        """Where the check judges the arm at rest at ``name`` [s from the arrival]: at pick and place
        the ``verification.grasp_window_s`` before the payload starts to change (``RAMP_START`` into
        the dwell); at the end of the run (home, a goal) the whole simulated hold."""
        rest = self.rest_after(name)
        if rest is None:
            return 0.0, self.config.simulation.hold_time
        return self.grasp_window(RAMP_START * rest)

    def grasp_window(self, change: float, since: float = 0.0) -> tuple[float, float]:
        """Where a grasp or release is judged [s]: the ``verification.grasp_window_s`` before the
        payload starts to change at ``change`` [s], not before ``since``."""
        return max(since, change - self.config.verification.grasp_window_s), change

    def first_visit(self) -> Visit:
        start = self.segments[0].start
        return Visit(start, 0.0, self.waypoints[start].position)

    @property
    def config_hash(self) -> str:
        """Fingerprint of the task's settings, the robot file and the toolkit's version: a plan
        made from them can be reused."""

        robot = (self.path.parent / self.config.robot).resolve()
        content = self.config.model_dump_json().encode() + robot.read_bytes() + version("biorob-ocp").encode()
        return hashlib.sha256(content).hexdigest()[:16]

    def variant(self, **sections) -> Task:
        """The same task with settings changed and validated, its path rebuilt on the same robot,
        e.g. ``variant(optimal={"solver": "fatrop"})`` (mappings update, at any depth)."""
        return task_from_config(
            self.path, TaskConfig.model_validate(_merged(self.config.model_dump(), sections)), self.robot
        )

    def line_segments(self) -> list[Segment]:
        return [s for s in self.segments if s.kind is SegmentKind.LINE]


def _merged(data: dict, changes: dict) -> dict:
    """``data`` with ``changes`` applied, mappings merged key by key at every depth."""
    out = dict(data)
    for key, value in changes.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_task(path: str | Path) -> Task:
    """Load a task config, its robot and build the joint path.

    Raises
    ------
    ~biorob_ocp.ConfigError
        bad fields, unreachable or out-of-limits waypoints, a pick below the table.
    """
    path = Path(path)
    cfg = load_config(path, TaskConfig)
    robot_path = (path.parent / cfg.robot).resolve()
    if not robot_path.is_file():
        raise ConfigError(
            str(path), "robot", f"no robot config at {robot_path}", "give a path relative to the task file"
        )
    return task_from_config(path, cfg, load_robot(robot_path))


def check_run_size(path: Path, cfg: TaskConfig, motion_time: float = 0.0) -> None:
    """Refuse, before starting, a run too long for memory and patience: its plan samples and its
    simulation steps over ``MAX_SAMPLES``, blaming the setting that makes it so."""
    parts = {
        "simulation.hold_time": cfg.simulation.hold_time,
        "filtered_cubic.time_constants": 12 * sum(cfg.filtered_cubic.time_constants),
        "speed_rule": motion_time,
    }
    if not cfg.is_point_to_point:
        parts["dwell"] = cfg.dwell.pick + cfg.dwell.place
    duration = sum(parts.values())
    step_fields = {
        "sample_time": cfg.sample_time,
        "simulation.rate_hz": 1.0 / (cfg.simulation.rate_hz * cfg.simulation.substeps),
    }
    for field, step in step_fields.items():
        samples = duration / step
        if samples > MAX_SAMPLES:
            longest = max(parts, key=parts.get)
            blame, fix = (
                (longest, f"shorten it (the run lasts {duration:.4g} s)")
                if duration > 600
                else (field, f"a coarser step (now {step:.3g} s)")
            )
            raise ConfigError(
                str(path),
                blame,
                f"the run would need {samples:.3g} samples, over the {MAX_SAMPLES:.0e} that fit in memory and minutes",
                fix,
            )


def check_simulator_step(path: Path, cfg: TaskConfig, robot: RobotModel, q: np.ndarray) -> None:
    """The simulator's RK4 step must resolve each spring's fastest oscillation (the rotor and the
    link on the spring, ``omega = sqrt(k (1/I_m + 1/M_jj))``): ``omega h <= 1``."""
    step = 1.0 / (cfg.simulation.rate_hz * cfg.simulation.substeps)
    omega = np.sqrt(robot.stiffness_at_rest * (1 / robot.motor_inertia + 1 / np.diag(robot.mass_matrix(q))))
    j = int(np.argmax(omega))
    if omega[j] * step > 1.0:
        raise ConfigError(
            str(path),
            "simulation.substeps",
            f"joint {j + 1}'s spring rings at "
            f"{omega[j] / (2 * np.pi):.4g} Hz, too fast for the simulator's {step:.3g} s step",
            f"take at least {int(np.ceil(omega[j] / cfg.simulation.rate_hz))} substeps, or check the robot's stiffness",
        )


def task_of(folder: Path, task_file: str | Path | None) -> Task:
    """The task a run folder (what ``plan``, ``check`` or ``compare`` wrote) was made from:
    ``task_file``, else the one its plans name.

    Raises
    ------
    ~biorob_ocp.ConfigError
        the folder names no task, or the one it names is not found from here.
    """
    if task_file is None:
        summaries = sorted(folder.glob("*/summary.json"))
        if not summaries:
            raise ConfigError(
                str(folder), "--task", "the folder names no task (no <method>/summary.json)", "pass --task CONFIG"
            )
        task_file = json.loads(summaries[0].read_text())["task"]
        if not Path(task_file).is_file():
            raise ConfigError(
                str(summaries[0]),
                "task",
                f"{task_file} not found from here",
                "run from the folder the plan was made in, or pass --task CONFIG",
            )
    return load_task(task_file)


def task_from_config(path: Path, cfg: TaskConfig, robot: RobotModel) -> Task:
    """The task of a validated config on its robot: waypoints (IK) and the sampled joint path.

    Raises
    ------
    ~biorob_ocp.ConfigError
        see :func:`load_task`; also a run too long (:func:`check_run_size`) or a spring
        too stiff for the simulator's step (:func:`check_simulator_step`).
    """
    check_run_size(path, cfg)
    _check_safety(path, cfg, robot)
    if cfg.is_point_to_point:
        start = _joint_angles(path, robot, cfg.move.start, "move.start")
        goal = _joint_angles(path, robot, cfg.move.goal, "move.goal")
        if np.abs(goal - start).max() < 1e-6:
            raise ConfigError(
                str(path),
                "move.goal",
                "equals move.start: there is nothing to move",
                "give a goal that differs from the start",
            )
        waypoints, segments = _point_to_point_path(cfg, robot, start, goal)
    else:
        _check_pick_place(path, cfg, robot)
        try:
            waypoints, segments = _build_path(cfg, robot)
        except UnreachableError as exc:
            problem, _, fix = exc.detail.rpartition("; ") if "; " in exc.detail else (exc.detail, "", "")
            raise ConfigError(
                str(path), exc.constraint, problem, fix or "move it inside the workspace and the joint limits"
            ) from None
    scene, arm = scene_from_config(path, cfg), ArmShapes(robot, cfg.payload_shape)
    segments = _in_the_cell(path, cfg, arm, scene, waypoints, segments)
    check_run_size(path, cfg, sum(segment.duration for segment in segments))
    check_simulator_step(path, cfg, robot, segments[0].samples[0])
    return Task(path, cfg, robot, waypoints, tuple(segments), scene, arm)


def _check_safety(path: Path, cfg: TaskConfig, robot: RobotModel) -> None:
    """The safety settings' points are points of the arm; a safe plan has regions to be safe for."""
    names = point_names(robot)
    named = [(f"safety.points[{i}]", name) for i, name in enumerate(cfg.safety.points)]
    named += [
        (f"scenarios.{label}.collision.point", s.collision.point)
        for label, s in cfg.scenarios.items()
        if s.collision is not None
    ]
    for field, name in named:
        if name not in names:
            raise ConfigError(str(path), field, f"'{name}' is no point of the arm", f"use one of: {', '.join(names)}")
    if cfg.optimal.safety and not cfg.safety.regions:
        raise ConfigError(
            str(path), "optimal.safety", "a safe plan needs body regions to be safe for", "list them in safety.regions"
        )


def _joint_angles(path: Path, robot: RobotModel, values, field: str) -> np.ndarray:
    q = np.asarray(values, dtype=float)
    if q.shape != (robot.n,):
        raise ConfigError(
            str(path), field, f"expected {robot.n} joint angles, got {q.size}", "give one angle per joint [rad]"
        )
    outside = (q < robot.q_lower) | (q > robot.q_upper)
    if outside.any():
        k = int(np.argmax(outside))
        raise ConfigError(
            str(path),
            f"{field}[{k}]",
            f"{q[k]:.3f} rad is outside the joint limits of joint "
            f"{k + 1} [{robot.q_lower[k]:.2f}, {robot.q_upper[k]:.2f}]",
            "move it inside",
        )
    return q


def _check_pick_place(path: Path, cfg: TaskConfig, robot: RobotModel) -> None:
    _joint_angles(path, robot, cfg.home, "home")
    for name in ("pick", "place"):
        z = getattr(cfg, name).position[2]
        if z < cfg.table:
            raise ConfigError(
                str(path),
                f"{name}.position",
                f"z = {z:.3f} m is below the table (table_height {cfg.table:.3f} m)",
                "raise it above the table",
            )


def joint_move(name: str, start: Waypoint, end: Waypoint, payload: float, cfg: TaskConfig) -> Segment:
    """A straight line in joint space, sampled every ``path.joint_spacing``, timed by the speed rule."""
    q0, q1 = start.q, end.q
    count = max(2, int(np.ceil(np.abs(q1 - q0).max() / cfg.path.joint_spacing)) + 1)
    samples = q0 + np.linspace(0, 1, count)[:, None] * (q1 - q0)
    duration = max(np.abs(q1 - q0).max() / cfg.speed_rule.joint_speed, cfg.speed_rule.min_time)
    return Segment(name, SegmentKind.JOINT, start.name, end.name, samples, (payload, payload), duration)


def _waypoint(robot: RobotModel, name: str, q: np.ndarray) -> Waypoint:
    return Waypoint(name, robot.tip_position(q), robot.tip_pitch(q), q)


def _point_to_point_path(cfg: TaskConfig, robot: RobotModel, start: np.ndarray, goal: np.ndarray):
    waypoints = {"start": _waypoint(robot, "start", start), "goal": _waypoint(robot, "goal", goal)}
    return waypoints, [joint_move("move", waypoints["start"], waypoints["goal"], cfg.payload_kg, cfg)]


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
    waypoints = {"home": _waypoint(robot, "home", home)}
    segments: list[Segment] = []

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
        segments.append(joint_move(f"to_{above_name}", waypoints[previous], waypoints[above_name], carried, cfg))
        line(f"descend_{name}", above_name, name, pose.position, pose.pitch, carried)
        after = payload if name == "pick" else 0.0
        dwell({"pick": "grasp", "place": "release"}[name], name, dwell_time, carried, after)
        carried = after
        line(f"lift_{name}", name, above_name, above, pose.pitch, carried)
        previous = above_name
    segments.append(joint_move("return_home", waypoints[previous], waypoints["home"], carried, cfg))
    return waypoints, segments


def _in_the_cell(
    path: Path, cfg: TaskConfig, arm: ArmShapes, scene: Scene, waypoints: dict[str, Waypoint], segments: list[Segment]
) -> list[Segment]:
    """The path held to the cell: every waypoint and every straight segment keeps the planning
    clearance, and each joint move becomes a collision-free path (:func:`~biorob_ocp.world.paths.free_path`).

    Raises
    ------
    ~biorob_ocp.ConfigError
        a waypoint or a straight segment closer to an obstacle than the clearance (named with the
        link and the obstacle).
    ~biorob_ocp.InfeasibleError
        no collision-free path for a joint move.
    """
    clearance = 1e-3 * cfg.planning.clearance_mm
    fix = "move it, or the obstacle, or lower planning.clearance_mm"
    for name, waypoint in waypoints.items():
        if name.startswith("above_"):
            continue  # the ends of the straight segments, checked with them
        close = nearest(arm, scene, waypoint.q, carried=arm.payload is not None and name in ("pick", "place"))
        if close is not None and close.distance < clearance:
            field = {"start": "move.start", "goal": "move.goal"}.get(name, name)
            raise ConfigError(
                str(path),
                field,
                f"the waypoint puts {close.a} {1e3 * close.distance:.1f} mm from "
                f"'{close.b}', closer than planning.clearance_mm ({cfg.planning.clearance_mm:g} mm)",
                fix,
            )
    out = []
    for seg in segments:
        if seg.kind is SegmentKind.LINE:
            close = min(
                clearances(arm, scene, seg.samples, np.full(len(seg.samples), arm.carries(max(seg.payload)))),
                key=lambda c: c.distance,
                default=None,
            )
            if close is not None and close.distance < clearance:
                raise ConfigError(
                    str(path),
                    "approach_height",
                    f"the straight segment '{seg.name}' brings {close.a} "
                    f"{1e3 * close.distance:.1f} mm from '{close.b}' (planning.clearance_mm "
                    f"{cfg.planning.clearance_mm:g} mm)",
                    "change approach_height, the waypoint or the obstacle",
                )
        if seg.kind is SegmentKind.JOINT:
            request = PathRequest(
                seg.name,
                tuple(seg.samples[0]),
                tuple(seg.samples[-1]),
                clearance,
                cfg.planning.path_timeout_s,
                cfg.planning.seed,
                arm.carries(max(seg.payload)),
            )
            samples = free_path(arm, scene, request, cfg.path.joint_spacing)
            if not (len(samples) == len(seg.samples) and np.allclose(samples, seg.samples)):
                # around obstacles: the path's length over the speed rule's joint speed (every joint's
                # motion counted: they no longer move in proportion); a straight line keeps its own
                travel = np.linalg.norm(np.diff(samples, axis=0), axis=1).sum()
                seg = dataclasses.replace(
                    seg, samples=samples, duration=max(travel / cfg.speed_rule.joint_speed, cfg.speed_rule.min_time)
                )
        out.append(seg)
    return out


def check_static_feasibility(task: Task, share: float = 1.0) -> None:
    """Every sample of the path must be holdable at rest within ``share`` of the motor torque limit.

    Raises
    ------
    ~biorob_ocp.InfeasibleError
        naming the waypoint (the end of the segment), the joint and the torque.
    """
    robot = task.robot
    for seg in task.segments:
        payload = max(seg.payload)
        for q in seg.samples:
            torque = np.abs(robot.static_torque(q, payload))
            if torque.max() > share * robot.max_torque:
                j = int(np.argmax(torque))
                limit = (
                    f"{robot.max_torque:g} Nm limit"
                    if share == 1.0
                    else f"planning margin {share:g} x {robot.max_torque:g} Nm"
                )
                where = (
                    f"at '{seg.end}' during '{seg.name}'"
                    if seg.kind is SegmentKind.DWELL
                    else f"on '{seg.name}' towards '{seg.end}'"
                )
                raise InfeasibleError(
                    f"motor torque joint {j + 1} ({robot.joint_names[j]})",
                    f"holding the arm {where} with {payload:.2f} kg needs "
                    f"{torque[j]:.2f} Nm, above the {limit}; lighten the payload or move the waypoint "
                    "closer to the base",
                )
