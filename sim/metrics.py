"""Figures of merit of a closed-loop run (``metrics.json``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biorob_ocp.robot.model import RobotModel
from biorob_ocp.sim.simulator import Simulation

REST_MIN = 0.1  # [s] shortest stretch of still reference that counts as a rest
STILL = 1e-4  # [rad/s] reference joint speed below which the reference stands still


@dataclass(frozen=True)
class Rest:
    """A stretch where the reference stands still: sample indices [start, end)."""

    start: int
    end: int


def rests(sim: Simulation, dt: float) -> list[Rest]:
    """The rest phases of the reference (dwells and the final hold), in time order."""
    still = np.all(np.abs(sim.reference.dq[: len(sim.t)]) < STILL, axis=1)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]])))
    out = []
    for start, end in zip(edges[::2], edges[1::2]):
        if (end - start) * dt >= REST_MIN and start > 0:
            out.append(Rest(int(start), int(end)))
    return out


def place_rest(sim: Simulation, phases: list[Rest]) -> Rest | None:
    """The rest at the place: the last one that begins before the payload is fully released."""
    released = np.flatnonzero(np.diff(sim.payload) < 0)
    if released.size == 0:
        return None
    return next((r for r in reversed(phases) if r.start <= released[-1] + 1), None)


def _peak_to_peak_mm(points: np.ndarray) -> float:
    return float(1e3 * np.ptp(points, axis=0).max()) if len(points) else 0.0


def simulation_metrics(
    robot: RobotModel,
    sim: Simulation,
    settle_tolerance_mm: float,
    windows: dict[str, tuple[float, float]] | None = None,
) -> dict:
    """RMS/max joint error, tip error, overshoot, residual oscillation, settle time, drive peaks,
    saturation share and electrical energy of a run.

    ``windows`` ``{"place": (t0, t1), "final": (t0, t1)}`` [s]: where the plan says the arm is at
    rest at place (if it has one) and, finally; without them the rests are found in the reference.
    """
    n, count = robot.n, len(sim.t)
    dt = float(sim.t[1] - sim.t[0])
    q_d = sim.reference.q[:count]
    error = sim.q - q_d
    tip, tip_d = sim.tip, sim.reference_tip
    tip_error = 1e3 * np.linalg.norm(tip - tip_d, axis=1)
    dtheta = sim.x[:, 3 * n :]
    current = robot.motor_current(sim.tau_m)
    voltage = robot.motor_voltage(sim.tau_m, dtheta)
    deflection = robot.deflection(sim.q, sim.x[:, 2 * n : 3 * n])
    saturated = np.any(np.abs(sim.tau_cmd - sim.tau_m) > 1e-9, axis=1)

    phases = rests(sim, dt)
    overshoot = 0.0
    for rest in phases:
        before = max(rest.start - int(0.2 / dt), 0)
        direction = np.sign(q_d[rest.start] - q_d[before])
        beyond = direction * (sim.q[rest.start : rest.end] - q_d[rest.start])
        overshoot = max(overshoot, float(np.max(beyond, initial=0.0)))
    if windows is not None:

        def window(name):
            if name not in windows:
                return None
            t0, t1 = windows[name]
            inside = np.flatnonzero((sim.t >= t0) & (sim.t <= t1))
            return Rest(int(inside[0]), int(inside[-1]) + 1) if inside.size else None

        final, place = window("final"), window("place")
    else:
        final = phases[-1] if phases and phases[-1].end == count else None
        place = place_rest(sim, phases)
    settle = float("nan")
    if final is not None:
        outside = np.flatnonzero(tip_error[final.start :] > settle_tolerance_mm)
        settle = 0.0 if outside.size == 0 else float((outside[-1] + 1) * dt)
        if outside.size and outside[-1] == count - final.start - 1:
            settle = float("inf")  # never settled within the simulated hold
    return {
        "duration_s": float(sim.t[-1] - sim.t[0]),
        "diverged": sim.diverged,
        "rms_joint_error_rad": float(np.sqrt(np.mean(error**2))),
        "max_joint_error_rad": float(np.abs(error).max()),
        "max_joint_error_per_joint_rad": np.abs(error).max(axis=0),
        "max_tip_error_mm": float(tip_error.max()),
        "overshoot_rad": overshoot,
        "residual_oscillation_mm": _peak_to_peak_mm(tip[final.start :]) if final else float("nan"),
        "residual_oscillation_place_mm": _peak_to_peak_mm(tip[place.start : place.end]) if place else float("nan"),
        "settle_time_s": settle,
        "peak_motor_torque_nm": float(np.abs(sim.tau_m).max()),
        "peak_voltage_v": float(np.abs(voltage).max()),
        "peak_current_a": float(np.abs(current).max()),
        "peak_motor_speed_rad_s": float(np.abs(robot.motor_speed(dtheta)).max()),
        "max_spring_deflection_rad": np.abs(deflection).max(axis=0),
        "saturation_share": float(saturated.mean()),
        "electrical_energy_j": float(np.sum(np.maximum(voltage * current, 0.0)) * dt),
        "min_tip_height_m": float(tip[:, 2].min()),
    }
