"""Simulation scenarios (paper Fig. 11): disturbances on the plant, model errors the controller
does not know about."""

from __future__ import annotations

import dataclasses

import numpy as np

from biorob_ocp.config import ScenarioConfig, TorquePulse
from biorob_ocp.errors import ConfigError
from biorob_ocp.model import RobotModel

PRESETS: dict[str, ScenarioConfig] = {
    "nominal": ScenarioConfig(),
    # Fig. 11(b): 5 Nm on joint 2 from 0.9 to 1.1 s, on joint 1 from 2.5 to 2.6 s
    "disturbance": ScenarioConfig(pulses=[TorquePulse(joint=2, torque=5.0, start=0.9, end=1.1),
                                          TorquePulse(joint=1, torque=5.0, start=2.5, end=2.6)]),
    # Fig. 11(a): fourth link's mass doubled, joint and motor friction doubled
    "model-error": ScenarioConfig(link_mass_factor={4: 2.0}, friction_factor=2.0),
    "payload-error": ScenarioConfig(payload_factor=2.0),
}


def scenario_names(extra: dict[str, ScenarioConfig] | None = None) -> list[str]:
    return [*PRESETS, *(extra or {})]


def get_scenario(name: str, extra: dict[str, ScenarioConfig] | None = None, source: str = "--scenario"):
    """The named scenario: a preset or one defined in the task's ``scenarios``."""
    table = {**PRESETS, **(extra or {})}
    if name not in table:
        raise ConfigError(source, "scenario", f"unknown scenario '{name}'",
                          f"use one of: {', '.join(table)}")
    return table[name]


def plant_robot(robot: RobotModel, scenario: ScenarioConfig) -> RobotModel:
    """The robot the simulator integrates: the controller's model with the scenario's errors."""
    if not scenario.link_mass_factor and scenario.friction_factor == 1.0:
        return robot
    mass = robot.link_mass.copy()
    inertia = robot.link_inertia.copy()
    for joint, factor in scenario.link_mass_factor.items():
        if not 1 <= joint <= robot.n:
            raise ConfigError("scenario", f"link_mass_factor.{joint}", f"no joint {joint}",
                              f"use joints 1..{robot.n}")
        mass[joint - 1] *= factor
        inertia[joint - 1] *= factor
    f = scenario.friction_factor
    return dataclasses.replace(robot, link_mass=mass, link_inertia=inertia,
                               joint_friction=robot.joint_friction * f,
                               gear_friction=robot.gear_friction * f, rotor_friction=robot.rotor_friction * f)


def external_torque(scenario: ScenarioConfig, t: np.ndarray, n: int) -> np.ndarray:
    """External joint torques [Nm] at times t [s], shape (N, n)."""
    out = np.zeros((t.size, n))
    for pulse in scenario.pulses:
        if pulse.joint > n:
            raise ConfigError("scenario", "pulses.joint", f"no joint {pulse.joint}", f"use joints 1..{n}")
        out[(t >= pulse.start) & (t < pulse.end), pulse.joint - 1] += pulse.torque
    return out
