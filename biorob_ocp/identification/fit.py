"""Identification from the arm's own logs: springs, motor inertia and friction, gravity
parameters, payload and joint friction, each with a standard error.

A log has the ``simulation.csv`` columns ``t, q1..qn, theta1..thetan, tau_m1..tau_mn,
payload_kg`` (velocities, if present, are ignored: rates come from a Savitzky-Golay filter).
Three least-squares fits, each linear in its parameters:

1. **statics** (the rests found in the logs, averaged): at rest the motor torque is the spring
   torque, and ``(I + P)^T tau_m = Y_g(q) phi`` with ``phi`` each link's mass and first moment
   ``m c`` (joint frame) and a factor on the logged payload. Gravity sees only combinations of
   them (a yaw link's none); the fit moves the prior by the least change (scaled by the prior's
   magnitudes) that explains the data, in the combinations the arm's structure can show
   (:func:`identifiable_basis`);
2. **motor side** (every sample, and the rests): ``tau_m = k1 d + k3 d^3 + I_m ddtheta + D_m
   dtheta`` per joint, ``d`` the spring deflection (a table spring: a factor on its torque), a
   maximum a posteriori fit with the prior's values known to 20 % (a yaw spring sees small
   deflections only: its k3 stays near the prior, with the prior's spread);
3. **link side** (samples in motion): what the springs put on the links beyond the fitted rigid
   dynamics, ``(I + P)^T tau_e - (M ddq + C dq + g) = D dq``, estimates the joint friction D;
   it is reported but not adopted (the link inertias' error swamps a friction this small).

Standard errors: ``sigma^2 (A^T A)^-1`` with the residual variance ``sigma^2``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml
from scipy.optimize import root
from scipy.signal import savgol_filter

from biorob_ocp.common.errors import ConfigError
from biorob_ocp.common.files import read_columns, write_text_atomic
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.robot.springs import CubicSpring
from biorob_ocp.robot.urdf import robot_urdf
from biorob_ocp.ros.bags import is_bag, read_states

FILTER_S = 0.05  # [s] Savitzky-Golay window for rates and accelerations
REST_RATE = 0.01  # [rad/s] below this every joint and motor is at rest
REST_FILTER_S = 0.3  # [s] the window that judges rest (long: encoder noise averages out)
REST_MIN_S = 0.6  # [s] the shortest rest used; its first half is left to settle
MOTION_RATE = 0.05  # [rad/s] link-side samples faster than this give the joint friction
DYNAMIC_STEP_S = 0.005  # [s] sample spacing of the dynamic fits
STRUCTURE_POSES = 200  # random poses that reveal which gravity combinations are identifiable
LENGTH_SCALE = 0.1  # [m] of the first moments, for scaling


@dataclass(frozen=True)
class Log:
    """One log on a uniform time grid: t (N,) [s], q, theta, tau_m (N, n), payload (N,) [kg]."""

    source: str
    t: np.ndarray
    q: np.ndarray
    theta: np.ndarray
    tau_m: np.ndarray
    payload: np.ndarray

    def rates(self, values: np.ndarray, order: int, window_s: float = FILTER_S, degree: int = 3) -> np.ndarray:
        """Filtered time derivative of ``values`` (N, n): a Savitzky-Golay polynomial of ``degree``
        over ``window_s``."""
        dt = float(self.t[1] - self.t[0])
        window = max(degree + 2, int(round(window_s / dt)) | 1)
        return savgol_filter(values, window, degree, deriv=order, delta=dt, axis=0)


def read_log(
    path: str | Path, robot: RobotModel, joint_topic: str | None = None, motor_topic: str | None = None
) -> Log:
    """Read a log: a CSV (resampled onto a uniform grid if its steps vary), or a ROS 2 bag (a
    ``.mcap`` file or a rosbag2 folder) with ``sensor_msgs/JointState`` topics of the link and the
    motor side (:func:`~biorob_ocp.ros.bags.read_states`; the topics named, or the ones ending in
    ``joint_states`` and ``motor_states``).

    Raises
    ------
    ~biorob_ocp.ConfigError
        missing column or topic, NaN, time not strictly increasing, a gap in a bag, too short.
    """
    n = robot.n
    if is_bag(path):
        states = read_states(path, robot.joint_names, joint_topic, motor_topic)
        if states.t.size < 100:
            raise ConfigError(str(path), "t", f"only {states.t.size} samples", "log at least a few seconds")
        return Log(str(path), states.t, states.q, states.theta, states.tau_m, states.payload)
    required = ["t", *(f"{p}{i + 1}" for p in ("q", "theta", "tau_m") for i in range(n)), "payload_kg"]
    col = read_columns(path, required)
    t = col["t"]
    if t.size < 100:
        raise ConfigError(str(path), "t", f"only {t.size} samples", "log at least a few seconds")
    group = {p: np.column_stack([col[f"{p}{i + 1}"] for i in range(n)]) for p in ("q", "theta", "tau_m")}
    payload = col["payload_kg"]
    steps = np.diff(t)
    if np.ptp(steps) > 1e-6 * steps.mean():
        grid = np.arange(t[0], t[-1], np.median(steps))
        group = {p: np.column_stack([np.interp(grid, t, v[:, j]) for j in range(n)]) for p, v in group.items()}
        payload, t = np.interp(grid, t, payload), grid
    return Log(str(path), t, group["q"], group["theta"], group["tau_m"], payload)


# ----------------------------------------------------------------------------- regressors
def gravity_parameters(robot: RobotModel) -> np.ndarray:
    """Prior gravity parameters: per link (m, m c_x, m c_y, m c_z), then the payload factor 1."""
    per_link = np.column_stack([robot.link_mass, robot.link_mass[:, None] * robot.link_com]).ravel()
    return np.append(per_link, 1.0)


def parameter_scales(robot: RobotModel) -> np.ndarray:
    """Magnitudes of the gravity parameters: mass, mass times a link length, and 1 for the payload."""
    per_link = np.column_stack([robot.link_mass, *(robot.link_mass * LENGTH_SCALE,) * 3]).ravel()
    return np.append(per_link, 1.0)


def gravity_regressor(robot: RobotModel, q, payload: float) -> np.ndarray:
    """``Y`` with ``g(q) = Y phi`` [Nm], shape (n, 4n + 1): the link masses and first moments
    (``phi`` of :func:`gravity_parameters`) and the payload factor times ``payload`` [kg]."""
    model, data = robot.pin_model(0.0)
    q = np.asarray(q, dtype=float)
    zero = np.zeros(robot.n)
    full = pin.computeJointTorqueRegressor(model, data, q, zero, zero)
    links = np.hstack([full[:, 10 * i : 10 * i + 4] for i in range(robot.n)])
    tip = robot.tip_placement.translation
    last = full[:, 10 * (robot.n - 1) : 10 * (robot.n - 1) + 4] @ np.append(1.0, tip)
    return np.column_stack([links, payload * last])


def identifiable_basis(robot: RobotModel, with_payload: bool, seed: int = 0) -> np.ndarray:
    """Orthonormal columns spanning the scaled gravity-parameter combinations that some set of
    poses can identify (the arm's structure, not the data, decides), shape (4n + 1, r)."""
    rng = np.random.default_rng(seed)
    rows = [
        gravity_regressor(robot, rng.uniform(robot.q_lower, robot.q_upper), float(p))
        for p in rng.uniform(0.0, 1.0, STRUCTURE_POSES)
    ]
    scaled = np.vstack(rows) * parameter_scales(robot)
    if not with_payload:
        scaled[:, -1] = 0.0
    _, s, vt = np.linalg.svd(scaled, full_matrices=False)
    return vt[: int(np.sum(s > 1e-9 * s[0]))].T


def parameter_names(robot: RobotModel) -> list[str]:
    names = [f"{what} {j}" for j in robot.joint_names for what in ("m", "mc_x", "mc_y", "mc_z")]
    return names + ["payload factor"]


# ----------------------------------------------------------------------------- rests
@dataclass(frozen=True)
class Rest:
    """A rest in a log, averaged over its settled second half."""

    q: np.ndarray
    theta: np.ndarray
    tau_m: np.ndarray
    payload: float


def find_rests(log: Log) -> list[Rest]:
    """Spans where every joint and motor is still for at least ``REST_MIN_S`` and the payload is
    constant; each averaged over its second half."""
    rates = np.hstack([log.rates(v, 1, REST_FILTER_S, degree=1) for v in (log.q, log.theta)])
    still = np.all(np.abs(rates) < REST_RATE, axis=1)
    still &= np.abs(np.gradient(log.payload, log.t)) < 1e-9
    dt = float(log.t[1] - log.t[0])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]])))
    rests = []
    for start, end in zip(edges[::2], edges[1::2]):
        if (end - start) * dt >= REST_MIN_S:
            span = slice((start + end) // 2, end)
            rests.append(
                Rest(
                    log.q[span].mean(0),
                    log.theta[span].mean(0),
                    log.tau_m[span].mean(0),
                    float(log.payload[span].mean()),
                )
            )
    return rests


# ----------------------------------------------------------------------------- the fits
@dataclass(frozen=True)
class Estimate:
    """A fitted parameter with its prior and standard error (NaN: kept from the prior)."""

    name: str
    prior: float
    value: float
    standard_error: float
    unit: str
    adopted: bool = True  # in the fitted robot (else the prior's value is kept there)


@dataclass(frozen=True)
class GravityFit:
    values: np.ndarray  # fitted phi (4n + 1)
    basis: np.ndarray  # identifiable combinations (scaled), (4n + 1, r)
    combinations: np.ndarray  # basis^T (phi - prior) / scale: the identified combinations (r,)
    covariance: np.ndarray  # of the combinations (r, r)
    residual_rms: float  # [Nm]
    rests: int


def _least_squares(
    a: np.ndarray,
    b: np.ndarray,
    prior: np.ndarray | None = None,
    prior_std: np.ndarray | None = None,
    correlated: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Solution, covariance and residual RMS of ``A x = b``: ``sigma^2 (A^T A)^-1`` with the
    residual variance ``sigma^2`` (times ``correlated``, the rows that count as one independent
    sample); with a ``prior`` (mean and standard deviation per parameter) the maximum a posteriori
    estimate and its posterior covariance, so that what the data cannot tell stays near the prior
    with the prior's spread."""
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    residual = b - a @ x
    sigma2 = correlated * max(float(residual @ residual) / max(1, a.shape[0] - a.shape[1]), 1e-300)
    if prior is not None:
        weighted = np.vstack([a / np.sqrt(sigma2), np.diag(1.0 / prior_std)])
        x, *_ = np.linalg.lstsq(weighted, np.concatenate([b / np.sqrt(sigma2), prior / prior_std]), rcond=None)
        return x, np.linalg.inv(weighted.T @ weighted), float(np.sqrt(np.mean((b - a @ x) ** 2)))
    return x, sigma2 * np.linalg.pinv(a.T @ a), float(np.sqrt(np.mean(residual**2)))


def fit_gravity(robot: RobotModel, rests: list[Rest], source: str) -> GravityFit:
    """Statics: the least (scaled) change of the prior's gravity parameters that explains the rests.

    Raises
    ------
    ~biorob_ocp.ConfigError
        the rests do not show every combination the arm's structure allows (too few or
        too similar poses, or no rest with a payload when one is logged).
    """
    if not rests:
        raise ConfigError(
            source,
            "rests",
            f"no rest in the logs (every joint and motor still for {REST_MIN_S} s)",
            "log rests at well-spread poses (biorob-ocp experiment designs them)",
        )
    with_payload = any(r.payload > 0 for r in rests)
    basis = identifiable_basis(robot, with_payload)
    prior, scale = gravity_parameters(robot), parameter_scales(robot)
    identity_p = np.eye(robot.n) + robot.coupling.T
    a = np.vstack([gravity_regressor(robot, r.q, r.payload) * scale for r in rests]) @ basis
    b = np.concatenate([identity_p @ r.tau_m - gravity_regressor(robot, r.q, r.payload) @ prior for r in rests])
    _, s, vt = np.linalg.svd(a, full_matrices=False)
    if len(rests) < 2 or s[-1] < 1e-6 * s[0]:
        weak = basis @ vt[-1]
        names = [parameter_names(robot)[i] for i in np.argsort(-np.abs(weak))[:3]]
        raise ConfigError(
            source,
            "rests",
            f"{len(rests)} rests do not identify the gravity parameters ({', '.join(names)} cannot be told apart)",
            "log more rests at well-spread poses (biorob-ocp experiment designs them)",
        )
    combination, covariance, rms = _least_squares(a, b)
    return GravityFit(prior + scale * (basis @ combination), basis, combination, covariance, rms, len(rests))


def _dynamic_samples(log: Log) -> slice:
    dt = float(log.t[1] - log.t[0])
    return slice(0, None, max(1, int(round(DYNAMIC_STEP_S / dt))))


def _motor_prior(robot: RobotModel, j: int, spread: float) -> tuple[np.ndarray, np.ndarray]:
    """Prior mean and standard deviation of joint j's (k1, k3 | table factor, I_m, D_m): the
    model's values, ``spread`` times them (k3's at least ``spread`` k1 per rad^2)."""
    spring = robot.springs[j]
    stiffness = [spring.k1, spring.k3] if isinstance(spring, CubicSpring) else [1.0]
    mean = np.array([*stiffness, robot.motor_inertia[j], robot.motor_damping[j]])
    std = spread * np.abs(mean)
    if isinstance(spring, CubicSpring):
        std[1] = max(std[1], spread * spring.k1)
    return mean, np.maximum(std, 1e-12)


def fit_motor_side(
    robot: RobotModel, logs: list[Log], rests: list[Rest], prior_spread: float
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Per joint: (k1, k3, I_m, D_m) [or (table factor, I_m, D_m)], their covariance and the
    residual RMS [Nm], the prior known to ``prior_spread`` (relative); the covariance counts the
    samples of one filter window as one. Every column and the torque
    pass the filter that gives the rates (the equation is linear in them, so it still holds, and
    the torque's chatter from the encoders' noise is filtered as the accelerations are). The rests
    (averages, free of the filter's lag) weigh as much as all samples together."""
    columns = [[] for _ in range(robot.n)]
    targets = [[] for _ in range(robot.n)]

    def stiffness_columns(j, d):
        spring = robot.springs[j]
        return [d, d**3] if isinstance(spring, CubicSpring) else [spring.torque(d)]

    for log in logs:
        pick = _dynamic_samples(log)
        d = robot.deflection(log.q, log.theta)
        dth, ddth = log.rates(log.theta, 1)[pick], log.rates(log.theta, 2)[pick]
        torque = log.rates(log.tau_m, 0)[pick]
        for j in range(robot.n):
            smooth = [log.rates(column[:, None], 0)[pick, 0] for column in stiffness_columns(j, d[:, j])]
            columns[j].append(np.column_stack([*smooth, ddth[:, j], dth[:, j]]))
            targets[j].append(torque[:, j])
    weight = np.sqrt(sum(c.shape[0] for c in columns[0]) / len(rests))
    d = robot.deflection(np.array([r.q for r in rests]), np.array([r.theta for r in rests]))
    tau, zero = np.array([r.tau_m for r in rests]), np.zeros(len(rests))
    for j in range(robot.n):
        columns[j].append(weight * np.column_stack([*stiffness_columns(j, d[:, j]), zero, zero]))
        targets[j].append(weight * tau[:, j])
    correlated = max(1.0, FILTER_S / DYNAMIC_STEP_S)  # samples per filter window: not independent
    return [
        _least_squares(np.vstack(c), np.concatenate(t), *_motor_prior(robot, j, prior_spread), correlated)
        for j, (c, t) in enumerate(zip(columns, targets))
    ]


def fit_joint_friction(robot: RobotModel, logs: list[Log], prior_spread: float) -> list[tuple[float, float]]:
    """Per joint: viscous friction D [Nms/rad] and its standard error, from samples in motion,
    the prior's D known to ``prior_spread`` (relative)."""
    rates, targets = [], []
    for log in logs:
        pick = _dynamic_samples(log)
        q, dq, ddq = log.q[pick], log.rates(log.q, 1)[pick], log.rates(log.q, 2)[pick]
        tau_e = robot.spring_torque(robot.deflection(q, log.theta[pick]))
        payload = log.payload[pick]
        for k in range(q.shape[0]):
            rigid = robot.link_torque(q[k], dq[k], ddq[k], float(payload[k])) - robot.joint_friction * dq[k]
            rates.append(dq[k])
            targets.append(robot.spring_torque_on_links(tau_e[k]) - rigid)
    dq, residual = np.array(rates), np.array(targets)
    out = []
    for j in range(robot.n):
        moving = np.abs(dq[:, j]) > MOTION_RATE
        if moving.sum() < 10:
            out.append((float(robot.joint_friction[j]), float("nan")))
            continue
        prior = robot.joint_friction[j : j + 1]
        value, covariance, _ = _least_squares(
            dq[moving, j : j + 1], residual[moving, j], prior, np.maximum(prior_spread * prior, 1e-6)
        )
        out.append((max(0.0, float(value[0])), float(np.sqrt(covariance[0, 0]))))
    return out


# ----------------------------------------------------------------------------- the fitted robot
@dataclass(frozen=True)
class Identification:
    """The outcome of :func:`identify`: the fitted robot and every estimate."""

    prior: RobotModel
    robot: RobotModel
    estimates: tuple[Estimate, ...]
    gravity: GravityFit
    payload_identified: bool
    motor_residual_rms: tuple[float, ...]  # [Nm] per joint, of the motor-side fit
    rests: tuple[Rest, ...]  # found in the logs


def _with_gravity(robot: RobotModel, phi: np.ndarray) -> RobotModel:
    """The robot with link masses and first moments ``phi`` (inertias scale with the mass)."""
    per_link = phi[:-1].reshape(robot.n, 4)
    mass = np.maximum(per_link[:, 0], 1e-6)
    ratio = mass / robot.link_mass
    return dataclasses.replace(
        robot,
        link_mass=mass,
        link_com=per_link[:, 1:] / mass[:, None],
        link_inertia=robot.link_inertia * ratio[:, None, None],
    )


PRIOR_SPREAD = 0.2  # the prior's relative standard deviation (springs, motor inertia and damping)


def identify(prior: RobotModel, logs: list[Log], prior_spread: float = PRIOR_SPREAD) -> Identification:
    """Fit the robot to the logs (see the module docstring); the motor-side parameters are
    maximum a posteriori estimates with the prior's values known to ``prior_spread`` (relative)."""
    rests = [r for log in logs for r in find_rests(log)]
    gravity = fit_gravity(prior, rests, logs[0].source if len(logs) == 1 else "logs")
    payload_identified = any(r.payload > 0 for r in rests)
    robot = _with_gravity(prior, gravity.values)
    estimates = []
    springs, gear_inertia, gear_friction = [], [], []
    motor_side = fit_motor_side(prior, logs, rests, prior_spread)
    for j, (values, covariance, _) in enumerate(motor_side):
        name, spring, se = prior.joint_names[j], prior.springs[j], np.sqrt(np.diag(covariance))
        if isinstance(spring, CubicSpring):
            springs.append(CubicSpring(max(0.0, float(values[0])), max(0.0, float(values[1]))))
            estimates += [
                Estimate(f"k1 {name}", spring.k1, springs[-1].k1, se[0], "Nm/rad"),
                Estimate(f"k3 {name}", spring.k3, springs[-1].k3, se[1], "Nm/rad^3"),
            ]
        else:
            springs.append(spring.scaled(float(values[0])))
            estimates.append(Estimate(f"spring factor {name}", 1.0, float(values[0]), se[0], ""))
        inertia, damping = float(values[-2]), float(values[-1])
        estimates += [
            Estimate(f"I_m {name}", prior.motor_inertia[j], inertia, se[-2], "kg m^2"),
            Estimate(f"D_m {name}", prior.motor_damping[j], damping, se[-1], "Nms/rad"),
        ]
        reflected = prior.gear_ratio[j] ** 2
        gear_inertia.append(max(0.0, inertia - reflected * prior.rotor_inertia[j]))
        gear_friction.append(max(0.0, damping - reflected * prior.rotor_friction[j]))
    robot = dataclasses.replace(
        robot, springs=tuple(springs), gear_inertia=np.array(gear_inertia), gear_friction=np.array(gear_friction)
    )
    # the joint friction is reported, not adopted: at 0.02 Nms/rad it is far below what the
    # error of the link inertias (which gravity does not show) leaves in the link-side residual
    friction = fit_joint_friction(robot, logs, prior_spread)
    estimates += [
        Estimate(f"D {name}", prior.joint_friction[j], f, se, "Nms/rad", adopted=False)
        for j, (name, (f, se)) in enumerate(zip(prior.joint_names, friction))
    ]
    # gravity: the parameters one at a time where the structure isolates them, else kept combined
    scale, first_moments = parameter_scales(prior), gravity_parameters(prior)
    covariance = (gravity.basis * scale[:, None]) @ gravity.covariance @ (gravity.basis * scale[:, None]).T
    alone = np.linalg.norm(gravity.basis, axis=1) > 1 - 1e-9  # the parameter's own axis lies in the basis
    for i, label in enumerate(parameter_names(prior)):
        if label == "payload factor" and not payload_identified:
            continue
        se = float(np.sqrt(covariance[i, i])) if alone[i] else float("nan")
        estimates.append(
            Estimate(
                label,
                first_moments[i],
                float(gravity.values[i]),
                se,
                "" if label == "payload factor" else ("kg" if label.startswith("m ") else "kg m"),
            )
        )
    return Identification(
        prior,
        dataclasses.replace(
            robot, default_payload=prior.default_payload * (gravity.values[-1] if payload_identified else 1.0)
        ),
        tuple(estimates),
        gravity,
        payload_identified,
        tuple(rms for *_, rms in motor_side),
        tuple(rests),
    )


# ----------------------------------------------------------------------------- what it predicts
def static_pose(robot: RobotModel, theta: np.ndarray, q_guess: np.ndarray, payload: float) -> np.ndarray:
    """Where the arm rests for motor angles ``theta``: ``(I + P)^T k_e(theta - q - P q) = g(q)``."""

    def balance(q):
        return robot.spring_torque_on_links(robot.spring_torque(robot.deflection(q, theta))) - robot.gravity(q, payload)

    return root(balance, q_guess, tol=1e-12).x


def static_tip_errors(robot: RobotModel, rests: list[Rest], payload_factor: float = 1.0) -> np.ndarray:
    """Per rest: how far [m] the model (its payload ``payload_factor`` times the logged one) puts
    the tip from the measured one, given the measured motor angles."""
    return np.array(
        [
            np.linalg.norm(
                robot.tip_position(static_pose(robot, r.theta, r.q, r.payload * payload_factor))
                - robot.tip_position(r.q)
            )
            for r in rests
        ]
    )


# ----------------------------------------------------------------------------- files
def fitted_config(prior_file: Path, ident: Identification, out: Path) -> dict:
    """The robot config of the fitted robot, from the prior's YAML with the fitted values in it;
    a URDF robot gets its fitted URDF written beside ``out``."""
    raw = yaml.safe_load(Path(prior_file).read_text())
    robot = ident.robot
    raw["name"] = f"{ident.prior.name} (identified)"
    raw["source"] = f"biorob-ocp identify, prior {prior_file}"
    raw["default_payload"] = float(robot.default_payload)
    if raw.get("urdf"):
        urdf = out.with_suffix(".urdf")
        write_text_atomic(urdf, robot_urdf(robot))
        raw["urdf"], raw["tip_link"] = urdf.name, "tip"
    for j, joint in enumerate(raw["joints"]):
        spring = robot.springs[j]
        joint["spring"] = (
            {"k1": float(spring.k1), "k3": float(spring.k3)}
            if isinstance(spring, CubicSpring)
            else {"deflection": list(spring.deflection_samples), "torque": list(spring.torque_samples)}
        )
        joint["friction"] = float(robot.joint_friction[j])
        joint["gear"] = {
            **joint["gear"],
            "inertia": float(robot.gear_inertia[j]),
            "friction": float(robot.gear_friction[j]),
        }
        if "link" in joint:
            inertia = robot.link_inertia[j]
            joint["link"] = {
                "mass": float(robot.link_mass[j]),
                "com": robot.link_com[j].tolist(),
                "inertia": [
                    float(inertia[0, 0]),
                    float(inertia[1, 1]),
                    float(inertia[2, 2]),
                    float(inertia[0, 1]),
                    float(inertia[0, 2]),
                    float(inertia[1, 2]),
                ],
            }
    return raw


def report(ident: Identification) -> dict:
    """``identification.json``: every estimate, the gravity fit, and the static tip errors of the
    prior and the fitted model at the logged rests."""
    prior_tip = static_tip_errors(ident.prior, ident.rests) * 1e3
    fitted_tip = static_tip_errors(ident.robot, ident.rests, float(ident.gravity.values[-1])) * 1e3
    return {
        "rests": len(ident.rests),
        "payload_identified": ident.payload_identified,
        "residual_rms_nm": {
            "statics": ident.gravity.residual_rms,
            "motor_side": dict(zip(ident.prior.joint_names, ident.motor_residual_rms)),
        },
        "gravity_combinations": {
            "value": ident.gravity.combinations,
            "standard_error": np.sqrt(np.diag(ident.gravity.covariance)),
        },
        "static_tip_error_mm": {
            "prior": {"max": prior_tip.max(), "median": float(np.median(prior_tip))},
            "fitted": {"max": fitted_tip.max(), "median": float(np.median(fitted_tip))},
        },
        "parameters": {
            e.name: {
                "prior": e.prior,
                "value": e.value,
                "standard_error": e.standard_error,
                "unit": e.unit,
                "adopted": e.adopted,
            }
            for e in ident.estimates
        },
    }


def report_markdown(data: dict) -> str:
    tip = data["static_tip_error_mm"]
    residual = data["residual_rms_nm"]
    lines = [
        f"Identified from {data['rests']} rests. Static tip error at the logged rests (max / median): "
        f"prior {tip['prior']['max']:.2f} / {tip['prior']['median']:.2f} mm, fitted "
        f"{tip['fitted']['max']:.2f} / {tip['fitted']['median']:.2f} mm.",
        f"Residual RMS: statics {residual['statics']:.4f} Nm; motor side "
        + ", ".join(f"{name} {value:.4f}" for name, value in residual["motor_side"].items())
        + " Nm.",
        "",
        "| parameter | prior | fitted | std. error | change | in the fitted robot |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for name, p in data["parameters"].items():
        change = (p["value"] - p["prior"]) / p["prior"] if p["prior"] else float("nan")
        se = "combined" if np.isnan(p["standard_error"]) else f"{p['standard_error']:.3g}"
        lines.append(
            f"| {name} [{p['unit']}] | {p['prior']:.4g} | {p['value']:.4g} | {se} | {change:+.1%} | "
            f"{'yes' if p['adopted'] else 'no (prior kept)'} |"
        )
    return "\n".join(lines) + "\n"
