"""An identification experiment: rests at well-spread poses (empty, then with the test payload)
and a dynamic excitation, as one motor trajectory in the ``trajectory.csv`` contract.

The poses are chosen greedily from random holdable candidates to maximise the information
(``log det``) of the static regressor in the gravity combinations the arm can show; its
condition number is reported. Moves are C3 (a septic blend, rest to rest), so the inverse model
(eqs 13-15) gives smooth motor set-points; the excitation's moves are as fast as every drive
limit allows with ``MARGIN``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml

from biorob_ocp.common.config import ScenarioConfig, SimulationSettings
from biorob_ocp.common.errors import ConfigError
from biorob_ocp.common.files import PlannedMotion, atomic_directory, trajectory_columns, write_csv, write_json
from biorob_ocp.identification.fit import gravity_regressor, identifiable_basis, parameter_scales
from biorob_ocp.robot.inverse import motor_reference
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.robot.trajectory import JointTrajectory, payload_schedule
from biorob_ocp.sim import simulate

POSES = 10
CANDIDATES = 150
HOLD_S = 2.0  # [s] each rest
ATTACH_S = 4.0  # [s] the rest in which the test payload is attached
EXCITATION_MOVES = 8
MARGIN = 0.8  # of every drive limit, the joint range's inner part and the deflection
CLEARANCE = 0.08  # [m] every joint origin past the second and the tip above the base plane
DT = 0.002  # [s] sample step
SETTLED = 5e-3  # [rad] a pose's hold error 3 s after a nudge
ENCODER_RESOLUTION = 2 * np.pi / 2**16  # [rad] 16-bit encoders, joint and motor
ENCODER_NOISE = 2e-5  # [rad] std
# The closed loop the experiment is checked in and its task simulates: the LQR with integral
# action on quantised, noisy encoders. The disturbance observer and the extra damping are off: both
# differentiate the encoders; at this resolution the observer's estimate saturated the motors
# (10 Nm), and the damping made the held arm's torque chatter by 2.5-3.5 Nm RMS against 0.8-1.2
# without it, the drive saturated 9 % of the time (measured).
SETTINGS = SimulationSettings(
    observer_hz=0.0,
    damping={"bound": 0.0},
    encoder_resolution=ENCODER_RESOLUTION,
    noise_std=ENCODER_NOISE,
    hold_time=0.5,
)


@dataclass(frozen=True)
class Experiment:
    """The motion, its poses and what makes it identifying."""

    motion: PlannedMotion
    poses: np.ndarray  # (K, n) [rad]
    test_payload: float  # [kg]
    condition_number: float  # of the scaled static regressor at the poses
    excitation: tuple[float, float]  # [s]

    @property
    def duration(self) -> float:
        return float(self.motion.t[-1] - self.motion.t[0])


def _holdable(robot: RobotModel, q: np.ndarray, payload: float) -> bool:
    model, data = robot.pin_model()
    pin.forwardKinematics(model, data, q)
    up = -robot.gravity_vector / np.linalg.norm(robot.gravity_vector)
    heights = [data.oMi[j].translation @ up for j in range(3, model.njoints)] + [robot.tip_position(q) @ up]
    torque = robot.static_torque(q, payload)
    limits = robot.drive_limits(MARGIN)
    return (
        min(heights) > CLEARANCE
        and np.all(np.abs(torque) < limits.torque)
        and np.all(np.abs(robot.spring_deflection(torque)) < limits.deflection)
    )


def _candidates(robot: RobotModel, payload: float, rng) -> np.ndarray:
    centre, half = (robot.q_upper + robot.q_lower) / 2, MARGIN * (robot.q_upper - robot.q_lower) / 2
    draws = rng.uniform(centre - half, centre + half, (CANDIDATES, robot.n))
    return np.array([q for q in draws if _holdable(robot, q, 0.0) and _holdable(robot, q, payload)])


def _motion(robot: RobotModel, path: np.ndarray, schedule: np.ndarray) -> PlannedMotion:
    """The motor trajectory of a joint path (derivatives 0..4) by the inverse model."""
    reference = motor_reference(robot, _trajectory(path, schedule))
    t = np.arange(path.shape[1]) * DT
    return PlannedMotion(t, path[0], path[1], reference.theta, reference.dtheta, reference.tau_m, schedule[0])


def settles_in_closed_loop(robot: RobotModel, q: np.ndarray, payload: float) -> bool:
    """The controller (:data:`SETTINGS`) brings the arm back to q after a 0.05 rad nudge, to within
    ``SETTLED`` after 3 s, on the nominal arm and on a worse one (springs 15 % softer, payload
    30 % heavier): not every statically holdable pose is, with this controller."""

    nudge = np.concatenate([_blend(q + 0.05, q, 0.5), _rest(q, 3.0)], axis=1)
    schedule = np.vstack([np.full(nudge.shape[1], payload), np.zeros((2, nudge.shape[1]))])
    motion = _motion(robot, nudge, schedule)
    softer = {j: 0.85 for j in range(1, robot.n + 1)}
    for plant in (ScenarioConfig(stiffness_factor=softer, payload_factor=1.3), ScenarioConfig()):
        run = simulate(robot, motion, SETTINGS, plant)
        if run.diverged or np.abs(run.q[-500:] - q).max() >= SETTLED:
            return False
    return True


def spread_poses(robot: RobotModel, payload: float, count: int = POSES, seed: int = 0) -> tuple[np.ndarray, float]:
    """``count`` holdable poses that identify the gravity parameters best, and the condition
    number of their scaled regressor (rests empty and with ``payload``). Each is checked to settle
    in closed loop, empty and loaded."""
    rng = np.random.default_rng(seed)
    candidates = _candidates(robot, payload, rng)
    basis = identifiable_basis(robot, payload > 0)
    scale = parameter_scales(robot)

    def rows(q):
        return np.vstack([gravity_regressor(robot, q, p) for p in (0.0, payload)]) * scale @ basis

    blocks = [rows(q) for q in candidates]
    chosen, refused, info = [], set(), 1e-9 * np.eye(basis.shape[1])
    while len(chosen) < count and len(chosen) + len(refused) < len(candidates):
        gains = [
            np.linalg.slogdet(info + b.T @ b)[1] if k not in chosen and k not in refused else -np.inf
            for k, b in enumerate(blocks)
        ]
        k = int(np.argmax(gains))
        if not all(settles_in_closed_loop(robot, candidates[k], p) for p in (payload, 0.0)):
            refused.add(k)
            continue
        chosen.append(k)
        info = info + blocks[k].T @ blocks[k]
    singular = np.linalg.svd(np.vstack([blocks[k] for k in chosen]), compute_uv=False)
    return candidates[chosen], float(singular[0] / singular[-1])


def _blend(a: np.ndarray, b: np.ndarray, duration: float) -> np.ndarray:
    """A septic rest-to-rest move from a to b: derivatives 0..4, shape (5, N, n) on the DT grid."""
    s = np.arange(int(np.ceil(duration / DT))) * DT / duration
    shape = [
        35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7,
        140 * s**3 - 420 * s**4 + 420 * s**5 - 140 * s**6,
        420 * s**2 - 1680 * s**3 + 2100 * s**4 - 840 * s**5,
        840 * s - 5040 * s**2 + 8400 * s**3 - 4200 * s**4,
        840 - 10080 * s + 25200 * s**2 - 16800 * s**3,
    ]
    out = np.array([np.outer(shape[k] / duration**k, b - a) for k in range(5)])
    out[0] += a
    return out


def _rest(q: np.ndarray, duration: float) -> np.ndarray:
    count = int(np.ceil(duration / DT))
    out = np.zeros((5, count, q.size))
    out[0] = q
    return out


def _move_time(robot: RobotModel, a: np.ndarray, b: np.ndarray, slack: float) -> float:
    """The septic's peak rate is 35/16 of the mean: keep it at ``slack`` times the joint speed limit."""
    return max(0.4, float(np.max(35 / 16 * np.abs(b - a) / (slack * robot.max_joint_speed))))


def _within_drive(robot: RobotModel, path: np.ndarray, payload: float) -> bool:
    reference = motor_reference(robot, _trajectory(path, payload))
    limits = robot.drive_limits(MARGIN)
    low, high = limits.torque_range(reference.dtheta)
    return bool(
        np.all((reference.tau_m >= low) & (reference.tau_m <= high))
        and np.all(np.abs(reference.dtheta) <= limits.rate)
        and np.all(np.abs(robot.spring_deflection(reference.tau_e)) <= limits.deflection)
    )


def _trajectory(path: np.ndarray, payload) -> JointTrajectory:
    t = np.arange(path.shape[1]) * DT
    schedule = payload if np.ndim(payload) == 2 else np.vstack([np.full(t.size, payload), np.zeros((2, t.size))])
    return JointTrajectory(t, path, schedule, ())


def _fast_move(robot: RobotModel, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The fastest septic a -> b (speed slack bisected) within every drive limit (empty gripper)."""
    lo, hi = 0.2, 1.0
    if not _within_drive(robot, _blend(a, b, _move_time(robot, a, b, lo)), 0.0):
        return _blend(a, b, _move_time(robot, a, b, lo) * 2)
    for _ in range(6):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _within_drive(robot, _blend(a, b, _move_time(robot, a, b, mid)), 0.0) else (lo, mid)
    return _blend(a, b, _move_time(robot, a, b, lo))


def _safe_move(robot: RobotModel, a: np.ndarray, b: np.ndarray, payload: float) -> np.ndarray:
    """A calm septic a -> b (30 % of the joint speed limits), slowed until within every drive limit."""
    duration = _move_time(robot, a, b, 0.3)
    while not _within_drive(robot, _blend(a, b, duration), payload):
        duration *= 1.25
    return _blend(a, b, duration)


def design_experiment(robot: RobotModel, test_payload: float | None = None, seed: int = 0) -> Experiment:
    """Rests at the poses (empty), the excitation, the test payload attached at the first pose,
    rests at the poses again (loaded). ``test_payload`` [kg] defaults to the robot's payload.

    Raises
    ------
    ~biorob_ocp.ConfigError
        the payload is not positive (it is what tells the payload from the last link).
    """
    payload = robot.default_payload if test_payload is None else float(test_payload)
    if payload <= 0:
        raise ConfigError(
            "--payload",
            "payload",
            "the test payload must be positive",
            "give the mass [kg] the gripper holds in the second half (e.g. --payload 0.5)",
        )
    poses, condition = spread_poses(robot, payload, seed=seed)
    rng = np.random.default_rng(seed + 1)
    pieces = [_rest(poses[0], HOLD_S)]
    for a, b in zip(poses[:-1], poses[1:]):
        pieces += [_safe_move(robot, a, b, 0.0), _rest(b, HOLD_S)]
    excitation_start = sum(p.shape[1] for p in pieces) * DT
    tour = [poses[-1], *_candidates(robot, payload, rng)[:EXCITATION_MOVES], poses[0]]
    for a, b in zip(tour[:-1], tour[1:]):
        pieces += [_fast_move(robot, a, b), _rest(b, 0.3)]
    excitation_end = sum(p.shape[1] for p in pieces) * DT
    pieces.append(_rest(poses[0], ATTACH_S))
    for a, b in zip(poses[:-1], poses[1:]):
        pieces += [_safe_move(robot, a, b, payload), _rest(b, HOLD_S)]
    path = np.concatenate(pieces, axis=1)
    schedule = payload_schedule(np.arange(path.shape[1]) * DT, [(excitation_end, ATTACH_S, 0.0, payload)])
    return Experiment(_motion(robot, path, schedule), poses, payload, condition, (excitation_start, excitation_end))


def write_experiment(experiment: Experiment, robot_file: Path, out: Path) -> Path:
    """Write ``out/experiment/``: ``trajectory.csv``, ``task.yaml`` (a task that ``simulate
    --trajectory`` runs it in, with :data:`SETTINGS`) and ``experiment.json``; all or nothing."""
    motion = experiment.motion
    target = Path(out) / "experiment"
    robot_path = os.path.relpath(Path(robot_file).resolve(), target.resolve())
    task = {
        "robot": robot_path,
        "payload_kg": 0.0,
        "move": {"start": experiment.poses[0].tolist(), "goal": experiment.poses[-1].tolist()},
        "simulation": {
            "observer_hz": SETTINGS.observer_hz,
            "damping": {"bound": SETTINGS.damping.bound},
            "encoder_resolution": SETTINGS.encoder_resolution,
            "noise_std": SETTINGS.noise_std,
        },
    }
    with atomic_directory(target) as tmp:
        write_csv(tmp / "trajectory.csv", trajectory_columns(motion.q.shape[1]), motion.table())
        (tmp / "task.yaml").write_text(
            "# simulate the experiment: biorob-ocp simulate task.yaml --trajectory "
            "trajectory.csv --scenario PLANT.yaml\n" + yaml.safe_dump(task)
        )
        write_json(
            tmp / "experiment.json",
            {
                "duration_s": experiment.duration,
                "poses": experiment.poses,
                "hold_s": HOLD_S,
                "test_payload_kg": experiment.test_payload,
                "condition_number": experiment.condition_number,
                "excitation_s": list(experiment.excitation),
            },
        )
    return target
