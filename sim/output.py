"""``simulation.csv``, ``log.csv`` and ``metrics.json`` of a closed-loop run."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biorob_ocp.common.files import atomic_directory, write_csv, write_json
from biorob_ocp.sim.simulator import Simulation


def simulation_columns(n: int) -> list[str]:
    """``t, q, dq, theta, dtheta, tau_m (applied), tau_ext, payload_kg, q_d, theta_d``."""
    names = ["t"]
    for prefix in ("q", "dq", "theta", "dtheta", "tau_m", "tau_ext"):
        names += [f"{prefix}{i + 1}" for i in range(n)]
    names.append("payload_kg")
    for prefix in ("q_d", "theta_d"):
        names += [f"{prefix}{i + 1}" for i in range(n)]
    return names


def simulation_table(sim: Simulation) -> np.ndarray:
    count = len(sim.t)
    return np.column_stack(
        [sim.t, sim.x, sim.tau_m, sim.tau_ext, sim.payload, sim.reference.q[:count], sim.reference.theta[:count]]
    )


def log_columns(n: int) -> list[str]:
    """``t, q1..qn, theta1..thetan, tau_m1..tau_mn, payload_kg``: what an arm's own log holds."""
    return ["t", *(f"{prefix}{i + 1}" for prefix in ("q", "theta", "tau_m") for i in range(n)), "payload_kg"]


def log_table(sim: Simulation) -> np.ndarray:
    """The run as the arm would log it: encoder readings (noise and resolution of the scenario),
    the drive's torque (current times the nominal constant) and the payload the plan assumes."""
    return np.column_stack([sim.t, sim.measured, sim.drive_torque, sim.planned_payload])


def write_simulation(sim: Simulation, metrics: dict, target: Path) -> Path:
    """Write ``target/simulation.csv``, ``log.csv`` and ``metrics.json``, all or nothing."""
    with atomic_directory(Path(target)) as tmp:
        write_csv(tmp / "simulation.csv", simulation_columns(sim.tau_m.shape[1]), simulation_table(sim))
        write_csv(tmp / "log.csv", log_columns(sim.tau_m.shape[1]), log_table(sim))
        write_json(tmp / "metrics.json", metrics)
    return Path(target)
