"""The rigid part of an arm: a serial chain of revolute-z joints with link inertias.

Two sources build it: a DH table in the robot YAML (:func:`dh_chain`) and a URDF file
(:func:`biorob_ocp.robot.urdf.urdf_chain`). Everything downstream (Pinocchio model, symbolic RNEA,
kinematics) reads only this chain, so both sources behave the same.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from biorob_ocp.common.config import RobotConfig


def dh_transform(a: float, alpha: float, d: float, theta: float = 0.0) -> pin.SE3:
    """Standard DH link transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``."""
    rz = pin.SE3(pin.utils.rotate("z", theta), np.zeros(3))
    tz = pin.SE3(np.eye(3), np.array([0.0, 0.0, d]))
    tx = pin.SE3(pin.utils.rotate("x", alpha), np.array([a, 0.0, 0.0]))
    return rz * tz * tx


@dataclass(frozen=True)
class RigidChain:
    """Joint frames, link inertias and joint ranges of an n-joint serial arm.

    Joint i turns about the z-axis of its frame; the link it moves is expressed in that frame
    (com [m], inertia about the com [kg m^2]).
    """

    placements: np.ndarray  # (n, 4, 4): joint i's frame at q = 0 in joint i-1's (base for i = 1)
    tip_frame: np.ndarray  # (4, 4): the tip (payload point, gripper) in the last joint frame
    mass: np.ndarray  # (n,) [kg]
    com: np.ndarray  # (n, 3) [m]
    inertia: np.ndarray  # (n, 3, 3) [kg m^2]
    lower: np.ndarray  # (n,) joint limits [rad]
    upper: np.ndarray
    friction: np.ndarray  # (n,) viscous joint friction D [Nms/rad]
    collision: np.ndarray  # (n,) radius of the capsule about each link from the chain's geometry [m], NaN: none


def dh_chain(cfg: RobotConfig) -> RigidChain:
    """The chain of a robot config that lists DH joints."""
    joints = cfg.joints
    placements = []
    for i, joint in enumerate(joints):
        before = joints[i - 1].dh if i > 0 else None
        fixed = dh_transform(before.a, before.alpha, before.d) if before else pin.SE3.Identity()
        placements.append((fixed * dh_transform(0, 0, 0, joint.dh.theta_offset)).homogeneous)
    last = joints[-1].dh
    return RigidChain(
        placements=np.array(placements),
        tip_frame=dh_transform(last.a, last.alpha, last.d).homogeneous,
        mass=np.array([j.link.mass for j in joints]),
        com=np.array([j.link.com for j in joints]),
        inertia=np.array([j.link.inertia_matrix() for j in joints]),
        lower=np.array([j.limits.lower for j in joints]),
        upper=np.array([j.limits.upper for j in joints]),
        friction=np.array([j.friction or 0.0 for j in joints]),
        collision=np.full(len(joints), np.nan),  # DH joints carry no geometry
    )
