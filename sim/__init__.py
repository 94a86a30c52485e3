"""Closed-loop elastic-joint simulation with the paper's controller (installed as ``biorob_ocp.sim``)."""

from biorob_ocp.sim.controller import ControlReference, control_reference, gain_schedule, joint_models, lqr_gains
from biorob_ocp.sim.metrics import simulation_metrics
from biorob_ocp.sim.output import simulation_columns, write_simulation
from biorob_ocp.sim.scenarios import PRESETS, external_torque, get_scenario, plant_factors, scenario_names
from biorob_ocp.sim.simulator import Simulation, closed_loop_step, simulate

__all__ = [
    "PRESETS",
    "ControlReference",
    "Simulation",
    "closed_loop_step",
    "control_reference",
    "external_torque",
    "gain_schedule",
    "get_scenario",
    "joint_models",
    "lqr_gains",
    "plant_factors",
    "scenario_names",
    "simulate",
    "simulation_columns",
    "simulation_metrics",
    "write_simulation",
]
