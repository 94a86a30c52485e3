"""Simulation scenarios (paper Fig. 11): disturbances on the plant, model errors the controller
does not know about, and plants drawn from a task's uncertainty set (for the robust plan and the
robustness check alike)."""

from __future__ import annotations

import dataclasses

import numpy as np

from biorob_ocp.common.config import ScenarioConfig, TorquePulse, UncertaintySet, load_config
from biorob_ocp.common.errors import ConfigError
from biorob_ocp.robot.model import RobotModel

PRESETS: dict[str, ScenarioConfig] = {
    "nominal": ScenarioConfig(),
    # Fig. 11(b): 5 Nm on joint 2 from 0.9 to 1.1 s, on joint 1 from 2.5 to 2.6 s
    "disturbance": ScenarioConfig(
        pulses=[
            TorquePulse(joint=2, torque=5.0, start=0.9, end=1.1),
            TorquePulse(joint=1, torque=5.0, start=2.5, end=2.6),
        ]
    ),
    # Fig. 11(a): fourth link's mass doubled, joint and motor friction doubled
    "model-error": ScenarioConfig(link_mass_factor={4: 2.0}, friction_factor=2.0),
    "payload-error": ScenarioConfig(payload_factor=2.0),
}


def scenario_names(extra: dict[str, ScenarioConfig] | None = None) -> list[str]:
    return [*PRESETS, *(extra or {})]


def get_scenario(name: str, extra: dict[str, ScenarioConfig] | None = None, source: str = "--scenario"):
    """The named scenario: a preset, one defined in the task's ``scenarios``, or a scenario file
    (YAML, e.g. the worst sample that ``biorob-ocp robustness`` wrote)."""
    table = {**PRESETS, **(extra or {})}
    if name in table:
        return table[name]
    if name.endswith((".yaml", ".yml")):
        return load_config(name, ScenarioConfig)
    raise ConfigError(
        source, "scenario", f"unknown scenario '{name}'", f"use one of: {', '.join(table)}, or a scenario file (.yaml)"
    )


def _per_joint(scenario: ScenarioConfig, field: str, n: int) -> np.ndarray:
    factors = np.ones(n)
    for joint, factor in getattr(scenario, field).items():
        if not 1 <= joint <= n:
            raise ConfigError("scenario", f"{field}.{joint}", f"no joint {joint}", f"use joints 1..{n}")
        factors[joint - 1] = factor
    return factors


def plant_factors(robot: RobotModel, scenario: ScenarioConfig) -> np.ndarray:
    """The plant's parameters as factors on the model's: (link mass (n), spring stiffness (n),
    friction, motor constant), shape (2n + 2,). The first 2n + 1 are the symbolic model's
    ``plant_ode`` factors."""
    n = robot.n
    return np.concatenate(
        [
            _per_joint(scenario, "link_mass_factor", n),
            _per_joint(scenario, "stiffness_factor", n),
            [scenario.friction_factor, scenario.motor_constant_factor],
        ]
    )


def perturbed_robot(robot: RobotModel, scenario: ScenarioConfig) -> RobotModel:
    """The robot with the scenario's model errors built in (link masses and inertias, springs,
    friction, motor constants): a plant of its own, e.g. the true arm beside an identified model.
    Simulated with the nominal scenario, it moves as ``robot`` does in ``scenario``."""
    n = robot.n
    factors = plant_factors(robot, scenario)
    mass, stiffness, friction, motor = factors[:n], factors[n : 2 * n], factors[2 * n], factors[2 * n + 1]
    return dataclasses.replace(
        robot,
        link_mass=robot.link_mass * mass,
        link_inertia=robot.link_inertia * mass[:, None, None],
        springs=tuple(s.scaled(f) for s, f in zip(robot.springs, stiffness)),
        joint_friction=robot.joint_friction * friction,
        gear_friction=robot.gear_friction * friction,
        rotor_friction=robot.rotor_friction * friction,
        torque_constant=robot.torque_constant * motor,
        speed_constant=robot.speed_constant * motor,
    )


def external_torque(scenario: ScenarioConfig, t: np.ndarray, n: int) -> np.ndarray:
    """External joint torques [Nm] at times t [s], shape (N, n)."""
    out = np.zeros((t.size, n))
    for pulse in scenario.pulses:
        if pulse.joint > n:
            raise ConfigError("scenario", "pulses.joint", f"no joint {pulse.joint}", f"use joints 1..{n}")
        out[(t >= pulse.start) & (t < pulse.end), pulse.joint - 1] += pulse.torque
    return out


def sample_plants(uncertainty: UncertaintySet, n: int, samples: int, seed: int) -> list[ScenarioConfig]:
    """``samples`` plants drawn uniformly from the set (link masses and springs per joint), each
    with its own encoder-noise seed; the same seed gives the same plants."""
    rng = np.random.default_rng(seed)
    plants = []
    for _ in range(samples):

        def draw(name, size=None):
            lo, hi = uncertainty.range(name)
            return rng.uniform(lo, hi, size)

        plants.append(
            ScenarioConfig(
                payload_factor=float(draw("payload_factor")),
                link_mass_factor={j + 1: float(f) for j, f in enumerate(draw("link_mass_factor", n))},
                friction_factor=float(draw("friction_factor")),
                stiffness_factor={j + 1: float(f) for j, f in enumerate(draw("stiffness_factor", n))},
                motor_constant_factor=float(draw("motor_constant_factor")),
                encoder_noise_rad=uncertainty.encoder_noise_rad,
                seed=int(rng.integers(2**31)),
            )
        )
    return plants
