"""A robot config (YAML, DH joints or a URDF) into a :class:`~biorob_ocp.robot.model.RobotModel`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biorob_ocp.common.config import RobotConfig, load_config
from biorob_ocp.robot.chain import RigidChain, dh_chain
from biorob_ocp.robot.model import RobotModel, frozen_array
from biorob_ocp.robot.springs import spring_from_config
from biorob_ocp.robot.urdf import urdf_chain

DEFAULT_LINK_RADIUS = 0.04  # [m] a link's capsule where the config gives none: the BioRob's links and motors


def robot_from_config(cfg: RobotConfig, config_file: str | Path = "robot.yaml") -> RobotModel:
    """Turn a validated robot config into a :class:`RobotModel`; ``cfg.urdf`` is read relative
    to the folder of ``config_file``, which error messages name."""
    config_file = Path(config_file)
    chain: RigidChain = urdf_chain(config_file.parent / cfg.urdf, cfg, str(config_file)) if cfg.urdf else dh_chain(cfg)
    joints = cfg.joints
    n = len(joints)
    motors = [j.motor or cfg.motor for j in joints]
    coupling = np.zeros((n, n))
    for c in cfg.couplings:
        coupling[c.joint - 1, c.over_joint - 1] = c.deflection_pulley_radius / c.joint_pulley_radius
    return RobotModel(
        name=cfg.name,
        joint_placements=frozen_array(chain.placements),
        tip_frame=frozen_array(chain.tip_frame),
        collision_radius=frozen_array(
            [
                j.collision if j.collision is not None else DEFAULT_LINK_RADIUS if np.isnan(r) else r
                for j, r in zip(joints, chain.collision, strict=True)
            ]
        ),
        joint_names=tuple(j.name for j in joints),
        q_lower=frozen_array(chain.lower),
        q_upper=frozen_array(chain.upper),
        link_mass=frozen_array(chain.mass),
        link_com=frozen_array(chain.com),
        link_inertia=frozen_array(chain.inertia),
        joint_friction=frozen_array(
            [chain.friction[i] if j.friction is None else j.friction for i, j in enumerate(joints)]
        ),
        springs=tuple(spring_from_config(j.spring) for j in joints),
        max_deflection=frozen_array([j.max_deflection for j in joints]),
        gear_ratio=frozen_array([j.gear.ratio for j in joints]),
        gear_inertia=frozen_array([j.gear.inertia for j in joints]),
        gear_friction=frozen_array([j.gear.friction for j in joints]),
        rotor_inertia=frozen_array([m.rotor_inertia for m in motors]),
        rotor_friction=frozen_array([m.rotor_friction for m in motors]),
        resistance=frozen_array([m.resistance for m in motors]),
        torque_constant=frozen_array([m.torque_constant for m in motors]),
        speed_constant=frozen_array([m.speed_constant for m in motors]),
        max_motor_speed=frozen_array([m.max_speed for m in motors]),
        supply_voltage=cfg.drive.supply_voltage,
        max_current=cfg.drive.max_current,
        max_torque=cfg.drive.max_torque,
        coupling=frozen_array(coupling),
        gravity_vector=frozen_array(cfg.gravity),
        default_payload=cfg.default_payload,
    )


def load_robot(path: str | Path) -> RobotModel:
    """Load and validate a robot config (YAML, DH joints or a URDF) into a :class:`RobotModel`."""
    return robot_from_config(load_config(path, RobotConfig), path)
