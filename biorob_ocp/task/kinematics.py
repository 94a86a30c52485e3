"""Inverse kinematics for tip position + gripper pitch.

A damped differential IK solved as a small QP with OSQP (joint limits as constraints), refined to
1e-6 m. Seeds: the analytic solution for yaw + planar-pitch arms such as the BioRob (joint 1 about
the vertical, joints 2..4 parallel, recognised from the joint frames), otherwise the reference
configuration. Along a sampled
Cartesian segment each sample is seeded by the previous one, so the solution stays on one branch.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass

import numpy as np
import osqp
from scipy import sparse

from biorob_ocp.common.errors import InfeasibleError
from biorob_ocp.robot.model import RobotModel

TOLERANCE = 1e-6  # [m] position, [rad] pitch
DAMPING = 1e-6
MAX_ITERATIONS = 60


class UnreachableError(InfeasibleError):
    """A waypoint outside the workspace or the joint limits (bad input: exit code 2)."""

    exit_code = 2


@dataclass(frozen=True)
class YawPitchArm:
    """A yaw joint about the vertical, then three parallel pitch joints in one plane (the BioRob):
    shoulder height and the three link lengths [m]."""

    shoulder_height: float
    a2: float
    a3: float
    a4: float


def _pure_shift(frame: np.ndarray, axis: int) -> float | None:
    """The offset of a frame that is a pure translation along ``axis``, else None."""
    offset = frame[:3, 3]
    others = np.delete(offset, axis)
    return float(offset[axis]) if np.allclose(frame[:3, :3], np.eye(3)) and np.allclose(others, 0) else None


def yaw_pitch_arm(robot: RobotModel) -> YawPitchArm | None:
    """The arm's :class:`YawPitchArm` geometry, or None if it has another structure."""
    if robot.n != 4 or not np.allclose(robot.gravity_vector[:2], 0):
        return None
    first, shoulder = robot.joint_placements[0], robot.joint_placements[1]
    if not np.allclose(first, np.eye(4)):
        return None
    tilt = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # Rx(pi/2): the pitch axes horizontal
    if not (np.allclose(shoulder[:3, :3], tilt) and np.allclose(shoulder[:2, 3], 0)):
        return None
    lengths = [_pure_shift(frame, 0) for frame in (*robot.joint_placements[2:], robot.tip_frame)]
    if any(length is None for length in lengths):
        return None
    return YawPitchArm(float(shoulder[2, 3]), *lengths)


def analytic_solutions(arm: YawPitchArm, position, pitch: float) -> list[np.ndarray]:
    """All exact solutions of a yaw + planar 3-link arm (both elbows, reaching forward or over
    the top), joint limits not applied; empty if the point is out of reach."""
    x, y, z = position
    a2, a3, a4 = arm.a2, arm.a3, arm.a4
    solutions = []
    for q1, r in ((np.arctan2(y, x), np.hypot(x, y)), (np.arctan2(-y, -x), -np.hypot(x, y))):
        wx, wz = r - a4 * np.cos(pitch), z - arm.shoulder_height - a4 * np.sin(pitch)
        c3 = (wx**2 + wz**2 - a2**2 - a3**2) / (2 * a2 * a3)
        if abs(c3) > 1:
            continue
        for q3 in (np.arccos(c3), -np.arccos(c3)):
            q2 = np.arctan2(wz, wx) - np.arctan2(a3 * np.sin(q3), a2 + a3 * np.cos(q3))
            q4 = pitch - q2 - q3
            solutions.append(np.array([q1, q2, q3, np.angle(np.exp(1j * q4))]))
    return solutions


class DifferentialIK:
    """Damped least-squares steps ``min |J dq - e|^2 + damping |dq|^2`` within the joint limits."""

    def __init__(self, robot: RobotModel):
        self.robot = robot
        n = robot.n
        # upper triangle in the column-major order of OSQP's CSC data
        self._upper = tuple(np.array([(i, j) for j in range(n) for i in range(j + 1)]).T)
        self.solver = osqp.OSQP()
        self.solver.setup(
            P=sparse.csc_matrix(np.triu(np.ones((n, n)))),
            q=np.zeros(n),
            A=sparse.identity(n, format="csc"),
            l=-np.ones(n),
            u=np.ones(n),
            verbose=False,
            polishing=False,
            eps_abs=1e-10,
            eps_rel=1e-10,
            max_iter=4000,
        )

    def task_error(self, q, position, pitch) -> np.ndarray:
        err_p = np.asarray(position) - self.robot.tip_position(q)
        err_pitch = np.angle(np.exp(1j * (pitch - self.robot.tip_pitch(q))))
        return np.append(err_p, err_pitch)

    def solve(self, position, pitch: float, q_seed) -> tuple[np.ndarray, float]:
        """Iterate from ``q_seed``; returns the solution and its final task-error norm."""
        robot, q = self.robot, np.clip(np.asarray(q_seed, dtype=float), self.robot.q_lower, self.robot.q_upper)
        err = self.task_error(q, position, pitch)
        for _ in range(MAX_ITERATIONS):
            if np.linalg.norm(err) < TOLERANCE * 0.1:
                break
            jac = robot.tip_jacobian(q)
            hessian = jac.T @ jac + DAMPING * np.eye(robot.n)
            self.solver.update(Px=hessian[self._upper], q=-jac.T @ err, l=robot.q_lower - q, u=robot.q_upper - q)
            with contextlib.redirect_stdout(io.StringIO()):
                step = self.solver.solve(raise_error=False).x
            if step is None or not np.all(np.isfinite(step)):
                break
            q = np.clip(q + step, robot.q_lower, robot.q_upper)
            err = self.task_error(q, position, pitch)
        return q, float(np.linalg.norm(err))


def _within_limits(robot: RobotModel, q) -> bool:
    return bool(np.all(q >= robot.q_lower - 1e-9) and np.all(q <= robot.q_upper + 1e-9))


def _limit_message(robot: RobotModel, q) -> str:
    k = int(np.argmax(np.maximum(robot.q_lower - q, q - robot.q_upper)))
    return (
        f"joint {k + 1} ({robot.joint_names[k]}) would need {q[k]:.3f} rad, "
        f"outside its limits [{robot.q_lower[k]:.2f}, {robot.q_upper[k]:.2f}]"
    )


def solve_ik(
    robot: RobotModel, position, pitch: float, q_ref, name: str = "waypoint", ik: DifferentialIK | None = None
) -> np.ndarray:
    """Joint angles [rad] that put the tip at ``position`` [m] with ``pitch`` [rad].

    Of the analytic solutions inside the joint limits, the one closest to ``q_ref`` seeds the
    differential IK; other arms are seeded with ``q_ref``.

    Raises
    ------
    ~biorob_ocp.task.kinematics.UnreachableError
        the point is out of reach, or only reachable outside the joint limits.
    """
    ik = ik or DifferentialIK(robot)
    q_ref = np.asarray(q_ref, dtype=float)
    seeds = [q_ref]
    arm = yaw_pitch_arm(robot)
    if arm is not None:
        exact = analytic_solutions(arm, position, pitch)
        if not exact:
            raise UnreachableError(name, _reach_message(arm, position, pitch))
        inside = [q for q in exact if _within_limits(robot, q)]
        if not inside:
            closest = min(exact, key=lambda q: np.linalg.norm(q - q_ref))
            raise UnreachableError(
                name, f"position {_fmt(position)} m, pitch {pitch:.3f} rad: " + _limit_message(robot, closest)
            )
        seeds = sorted(inside, key=lambda q: np.linalg.norm(q - q_ref))
    for seed in seeds:
        q, residual = ik.solve(position, pitch, seed)
        if residual < TOLERANCE:
            return q
    raise UnreachableError(
        name,
        f"position {_fmt(position)} m, pitch {pitch:.3f} rad: IK did not "
        f"converge within the joint limits (residual {residual:.2e})",
    )


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.3f}" for x in v) + "]"


def _reach_message(arm: YawPitchArm, position, pitch: float) -> str:
    a2, a3, a4 = arm.a2, arm.a3, arm.a4
    x, y, z = position
    wx = np.hypot(x, y) - a4 * np.cos(pitch)
    wz = z - arm.shoulder_height - a4 * np.sin(pitch)
    dist = np.hypot(wx, wz)
    outside = dist - (a2 + a3) if dist > a2 + a3 else abs(a2 - a3) - dist
    return (
        f"position {_fmt(position)} m with pitch {pitch:.3f} rad lies {outside:.3f} m outside the "
        f"workspace (wrist reach {abs(a2 - a3):.2f}..{a2 + a3:.2f} m from the shoulder); move it "
        "closer or change the pitch"
    )


def ik_along_line(
    robot: RobotModel, start, end, pitch: float, q_start, spacing: float, name: str, ik: DifferentialIK | None = None
) -> np.ndarray:
    """IK at samples of the straight segment start -> end [m], each seeded by the previous one.

    Returns joint angles, shape (K, n), K >= 2, the first row ``q_start``.
    """
    ik = ik or DifferentialIK(robot)
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    count = max(2, int(np.ceil(np.linalg.norm(end - start) / spacing)) + 1)
    out = [np.asarray(q_start, dtype=float)]
    for s in np.linspace(0, 1, count)[1:]:
        point = start + s * (end - start)
        q, residual = ik.solve(point, pitch, out[-1])
        if residual >= TOLERANCE:
            raise UnreachableError(
                name,
                f"the straight segment leaves the workspace or the joint limits "
                f"near {_fmt(point)} m (residual {residual:.2e})",
            )
        out.append(q)
    return np.array(out)
