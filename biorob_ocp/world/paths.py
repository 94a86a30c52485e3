"""Collision-free joint paths for a task's free segments: OMPL's bidirectional RRT (RRTConnect)
in joint space, every state and every motion between states keeping the planning clearance,
shortened by OMPL's rope shortcutting (the farthest valid shortcut from each state), its corners
rounded off (OMPL's B-spline smoothing, which keeps every state valid), and resampled uniformly
in arc length.

A straight joint line that keeps the clearance is kept as it is. The planner's random numbers
start again from ``planning.seed`` for every segment, and a segment planned before in the process
is reused: the same config gives the same path, whatever else the process planned. OMPL logs
nothing to the terminal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from biorob_ocp.common.errors import InfeasibleError
from biorob_ocp.world.arm import ArmShapes
from biorob_ocp.world.clearance import Checker, nearest
from biorob_ocp.world.scene import Scene

CHECK_STEP = 0.01  # [rad] the largest joint step between the states a motion is checked at
ROPE_STEP = 0.5  # [rad] the path's states this far apart before it is shortcut, farthest state first
ROPE_TOLERANCE = 0.1  # a shortcut must save this share of ROPE_STEP
SMOOTH_STATES = 6  # states of a planned path before its corners are rounded off
SMOOTH_STEPS = 5  # B-spline smoothing steps (each keeps the path valid; each adds states)


@dataclass(frozen=True)
class PathRequest:
    """A free segment to plan: its name, its ends [rad], and the planner's settings."""

    name: str
    start: tuple[float, ...]
    goal: tuple[float, ...]
    clearance: float  # [m]
    timeout: float  # [s]
    seed: int
    carried: bool


def _line_is_free(checker: Checker, start: np.ndarray, goal: np.ndarray) -> bool:
    steps = max(2, int(np.ceil(np.abs(goal - start).max() / CHECK_STEP)) + 1)
    return all(checker(start + s * (goal - start)) for s in np.linspace(0.0, 1.0, steps))


def _seeded(seed: int) -> None:
    """OMPL's random numbers start again from ``seed`` (>= 0): every generator made after this call (the
    planner's, its sampler's, the simplifier's) draws the same numbers, whatever was planned before
    in the process. (OMPL logs that it had started already; its log is off.)"""
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(seed + 1)  # OMPL ignores a seed of 0 once it has started


def _ompl_path(arm: ArmShapes, checker: Checker, request: PathRequest) -> np.ndarray | None:
    robot, n = arm.robot, arm.robot.n
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for j in range(n):
        bounds.setLow(j, float(robot.q_lower[j]))
        bounds.setHigh(j, float(robot.q_upper[j]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(lambda state: checker(np.array([state[j] for j in range(n)])))
    information = setup.getSpaceInformation()
    information.setStateValidityCheckingResolution(CHECK_STEP / space.getMaximumExtent())
    start, goal = space.allocState(), space.allocState()
    for j in range(n):
        start[j], goal[j] = request.start[j], request.goal[j]
    setup.setStartAndGoalStates(start, goal)
    setup.setPlanner(og.RRTConnect(information))
    if not setup.solve(request.timeout) or not setup.haveExactSolutionPath():
        return None
    path = setup.getSolutionPath()
    simplifier = og.PathSimplifier(information)
    simplifier.ropeShortcutPath(path, ROPE_STEP, ROPE_TOLERANCE)  # deterministic, unlike the random shortcuts
    path.interpolate(SMOOTH_STATES)  # then rounded off by B-spline steps that keep every state valid
    simplifier.smoothBSpline(path, SMOOTH_STEPS)
    return np.array([[path.getState(i)[j] for j in range(n)] for i in range(path.getStateCount())])


_PLANNED: dict[tuple, tuple[tuple[float, ...], ...] | None] = {}  # what this process planned, by request


def _planned(arm: ArmShapes, scene: Scene, request: PathRequest) -> tuple[tuple[float, ...], ...] | None:
    key = (arm, scene.key(), request)
    if key not in _PLANNED:
        _PLANNED[key] = _plan(arm, scene, request)
    return _PLANNED[key]


def _plan(arm: ArmShapes, scene: Scene, request: PathRequest) -> tuple[tuple[float, ...], ...] | None:
    checker = Checker(arm, scene, request.clearance, request.carried)
    start, goal = np.array(request.start), np.array(request.goal)
    if _line_is_free(checker, start, goal):
        return (request.start, request.goal)
    _seeded(request.seed)
    found = _ompl_path(arm, checker, request)
    return None if found is None else tuple(map(tuple, found))


def free_path(arm: ArmShapes, scene: Scene, request: PathRequest, spacing: float) -> np.ndarray:
    """A collision-free joint path (K, n) [rad] from ``request.start`` to ``request.goal``, its
    samples at most ``spacing`` [rad] apart.

    Raises
    ------
    ~biorob_ocp.InfeasibleError
        no path within ``request.timeout``: the segment named, and the obstacles nearest the
        straight line between its ends.
    """
    vertices = _planned(arm, scene, request)
    if vertices is None:
        start, goal = np.array(request.start), np.array(request.goal)
        along = (nearest(arm, scene, start + s * (goal - start), request.carried) for s in np.linspace(0, 1, 21))
        blocked = [c for c in along if c is not None]  # a blocked line has checked pairs
        names = sorted({c.b for c in blocked if c.distance < request.clearance}) or [
            min(blocked, key=lambda c: c.distance).b
        ]
        raise InfeasibleError(
            f"collision-free path ({request.name})",
            f"no path keeps {1e3 * request.clearance:g} mm from {', '.join(names)} within {request.timeout:g} s "
            "(the obstacles nearest the straight line); move the waypoints or the obstacles, lower "
            "planning.clearance_mm or raise planning.path_timeout_s",
        )
    points = np.array(vertices)
    if len(points) == 2:  # the straight line
        count = max(2, int(np.ceil(np.abs(points[1] - points[0]).max() / spacing)) + 1)
        return points[0] + np.linspace(0.0, 1.0, count)[:, None] * (points[1] - points[0])
    # uniform in arc length (the timing methods take equal steps as equal progress), no step above spacing
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    count = max(2, int(np.ceil(arc[-1] / spacing)) + 1)
    at = np.linspace(0.0, arc[-1], count)
    return np.column_stack([np.interp(at, arc, points[:, j]) for j in range(points.shape[1])])
