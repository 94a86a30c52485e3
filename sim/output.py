"""``simulation.csv`` and ``metrics.json`` of a closed-loop run."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biorob_ocp.files import atomic_directory, write_csv, write_json

from .simulator import Simulation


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
    return np.column_stack([sim.t, sim.x, sim.tau_m, sim.tau_ext, sim.payload,
                            sim.reference.q[:count], sim.reference.theta[:count]])


def write_simulation(sim: Simulation, metrics: dict, target: Path) -> Path:
    """Write ``target/simulation.csv`` and ``target/metrics.json``, all or nothing."""
    with atomic_directory(Path(target)) as tmp:
        write_csv(tmp / "simulation.csv", simulation_columns(sim.tau_m.shape[1]), simulation_table(sim))
        write_json(tmp / "metrics.json", metrics)
    return Path(target)
