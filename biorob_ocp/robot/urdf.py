"""URDF in and out.

In: :func:`urdf_chain` reads the rigid chain (joint frames, link inertias, limits, damping) of a
URDF with Pinocchio's parser, and each link's collision capsule: the one about the link's axis
(its joint to the next joint, the last to the tip) that covers the link's collision elements
(boxes, cylinders, spheres, capsules, and those of the links fixed to it, the gripper's). The
elastic parts (springs, gears, motors, couplings) stay in the robot YAML, matched to the URDF
joints by name. Joint axes are turned onto z, the convention of the toolkit's dynamics, by
rotating each joint frame (the link data follow). The tip is the ``tip_link``'s origin; its
x-axis is the gripper's pointing direction, whose pitch is measured about the last joint axis.

Out: :func:`robot_urdf` writes a robot as URDF: links with inertial data, cylinders along the
links to see and cylinders of the links' collision radii to collide, a gripper marker at the
tip, revolute joints with position limits and the drive's joint-side effort and speed, the gears
as ``<transmission>`` elements, and the elastic model in the ``biorob:`` extension element that
URDF parsers ignore::

    <biorob:elastic_model xmlns:biorob="https://biorob-ocp.org/urdf/elastic/1">
      <biorob:gravity xyz="0 0 -9.81"/>
      <biorob:drive supply_voltage="24" max_current="4" max_torque="10"/>
      <biorob:joint name="..." friction="..." max_deflection="...">      one per joint
        <biorob:spring k1="..." k3="..."/>          or deflection="..." torque="..." (a table)
        <biorob:gear ratio="..." inertia="..." friction="..."/>
        <biorob:motor resistance="..." torque_constant="..." speed_constant="..."
                      rotor_inertia="..." rotor_friction="..." max_speed="..."/>
      </biorob:joint>
      <biorob:coupling joint="..." over_joint="..." ratio="..."/>       alpha_c = ratio * q_over
    </biorob:elastic_model>
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from biorob_ocp.common.config import RobotConfig
from biorob_ocp.common.errors import ConfigError
from biorob_ocp.common.native import captured_stderr
from biorob_ocp.robot.chain import RigidChain
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.robot.springs import CubicSpring

NAMESPACE = "https://biorob-ocp.org/urdf/elastic/1"
_Z = np.array([0.0, 0.0, 1.0])
_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
LINK_RADIUS = 0.02  # [m] the links' visual cylinders
TIP_RADIUS = 0.025  # [m] gripper marker


# ---------------------------------------------------------------------------------------- in
def _parse(path: Path) -> tuple[pin.Model, ET.Element]:
    """Pinocchio's model of the URDF and its XML (read once: the collision elements come from it)."""
    if not path.is_file():
        raise ConfigError(
            str(path), "<file>", "no such URDF file", "check the urdf: path (relative to the robot config)"
        )
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError(str(path), f"line {exc.position[0]}", "not well-formed XML", "fix the syntax") from None
    try:
        with captured_stderr() as printed:
            return pin.buildModelFromUrdf(str(path)), root
    except (ValueError, RuntimeError):
        reason = next(
            (line.split("Error:", 1)[1].strip() for line in printed[0].splitlines() if "Error:" in line),
            "the parser refused it",
        )
        raise ConfigError(
            str(path), "<file>", f"not a URDF that parses ({reason})", "fix the URDF (check it with check_urdf)"
        ) from None


def _axis(model: pin.Model, index: int, path: Path) -> np.ndarray:
    joint, name = model.joints[index], model.names[index]
    kind = joint.shortname()
    if kind in _AXES:
        return np.array(_AXES[kind])
    if kind == "JointModelRevoluteUnaligned":
        return np.array(joint.extract().axis)
    what = (
        "continuous (unbounded)"
        if "Unbounded" in kind
        else "prismatic"
        if "Prismatic" in kind or kind.startswith("JointModelP")
        else kind.removeprefix("JointModel")
    )
    raise ConfigError(
        str(path),
        f"joint {name}",
        f"is {what}, not revolute",
        "the toolkit models revolute series-elastic joints: make it revolute with limits, or fixed",
    )


def _matched_names(model: pin.Model, cfg: RobotConfig, path: Path, config_file: str) -> None:
    in_urdf = list(model.names[1:])
    in_yaml = [j.name for j in cfg.joints]
    for k, name in enumerate(in_yaml):
        if name not in in_urdf:
            raise ConfigError(
                config_file,
                f"joints[{k}].name",
                f"'{name}' is not a joint of {path}",
                f"use one of: {', '.join(in_urdf)}",
            )
    for name in in_urdf:
        if name not in in_yaml:
            raise ConfigError(
                str(path),
                f"joint {name}",
                "has no entry in the robot config's joints",
                f"add a joint named '{name}' (spring, gear, max_deflection) to {config_file}",
            )
    if in_yaml != in_urdf:
        raise ConfigError(
            config_file, "joints", "not in the URDF's chain order", f"list them base to tip: {', '.join(in_urdf)}"
        )


def _tip(model: pin.Model, cfg: RobotConfig, path: Path, config_file: str) -> pin.SE3:
    last = model.njoints - 1
    if cfg.tip_link is None:
        frames = [f for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint == last]
        return frames[-1].placement
    if not model.existBodyName(cfg.tip_link):
        bodies = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
        raise ConfigError(
            config_file, "tip_link", f"'{cfg.tip_link}' is not a link of {path}", f"use one of: {', '.join(bodies)}"
        )
    frame = model.frames[model.getBodyId(cfg.tip_link)]
    if frame.parentJoint != last:
        raise ConfigError(
            config_file,
            "tip_link",
            f"'{cfg.tip_link}' is not moved by the last joint {model.names[last]}",
            "name a link after the last joint (the gripper)",
        )
    return frame.placement


RIM_POINTS = 720  # points on a cylinder's rim: the covering radius is short by at most 1e-5 of its radius


def _corners(kind: str, size: dict[str, float]) -> tuple[np.ndarray, float]:
    """A shape's extreme points in its own frame (K, 3) [m] and the radius about them: a convex
    distance is largest at one of them."""
    if kind == "box":
        half = 0.5 * np.array([float(v) for v in size["size"].split()])
        return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half, 0.0
    if kind == "sphere":
        return np.zeros((1, 3)), float(size["radius"])
    half = 0.5 * float(size["length"])
    if kind == "capsule":
        return np.array([[0.0, 0.0, -half], [0.0, 0.0, half]]), float(size["radius"])
    angle = np.linspace(0.0, 2 * np.pi, RIM_POINTS, endpoint=False)
    rim = float(size["radius"]) * np.column_stack([np.cos(angle), np.sin(angle)])
    return np.vstack([np.column_stack([rim, np.full(RIM_POINTS, z)]) for z in (-half, half)]), 0.0


def _from_segment(points: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Distances [m] of points (K, 3) from the segment from the origin to ``end``."""
    along = np.clip(points @ end / max(float(end @ end), 1e-18), 0.0, 1.0)
    return np.linalg.norm(points - along[:, None] * end, axis=1)


def _collision_radii(path: Path, root: ET.Element, model: pin.Model, tip: pin.SE3) -> np.ndarray:
    """Each link's covering capsule radius [m] (n,), NaN for a link without collision elements.

    Raises
    ------
    ~biorob_ocp.ConfigError
        a mesh (or another shape that is not a box, cylinder, sphere or capsule), named by its link.
    """
    n = model.njoints - 1
    ends = [model.jointPlacements[i + 1].translation for i in range(1, n)] + [tip.translation]
    radii = np.full(n, np.nan)
    for link in root.iter("link"):
        name = link.get("name")
        for element in link.findall("collision"):
            geometry = element.find("geometry")
            shape = None if geometry is None else next(iter(geometry), None)
            if shape is None:
                continue
            if shape.tag not in ("box", "cylinder", "sphere", "capsule"):
                raise ConfigError(
                    str(path),
                    f"link {name}",
                    f"has a {shape.tag} collision element",
                    "give it boxes, cylinders, spheres or capsules, or drop it and set the joint's "
                    "collision radius in the robot config",
                )
            frame = model.frames[model.getBodyId(name)]
            if frame.parentJoint == 0:
                continue  # on the base: it does not move with the arm
            origin = element.find("origin")
            xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
            rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
            placement = frame.placement * pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz))
            points, radius = _corners(shape.tag, shape.attrib)
            at = points @ placement.rotation.T + placement.translation
            i = frame.parentJoint - 1
            radii[i] = np.fmax(radii[i], _from_segment(at, ends[i]).max() + radius)
    return radii


def _pitch_frame(tip: pin.SE3) -> pin.SE3:
    """The tip frame the toolkit plans with, in the (turned) last joint frame: at the tip link's
    origin, x its pointing direction (the link's x-axis made normal to the joint axis), z the last
    joint axis, about which the gripper pitch is measured."""
    pointing = tip.rotation[:, 0] - tip.rotation[2, 0] * _Z
    if np.linalg.norm(pointing) < 1e-9:
        pointing = np.array([1.0, 0.0, 0.0])
    x = pointing / np.linalg.norm(pointing)
    return pin.SE3(np.column_stack([x, np.cross(_Z, x), _Z]), tip.translation)


def urdf_chain(path: Path, cfg: RobotConfig, config_file: str) -> RigidChain:
    """The rigid chain of the URDF at ``path``, its joints matched to ``cfg.joints`` by name.

    Raises
    ------
    ~biorob_ocp.ConfigError
        the file does not parse, the names do not match, a joint is not revolute, or the
        joints do not form one serial chain.
    """
    model, root = _parse(path)
    turn = [pin.SE3.Identity()]  # rotations taking each joint's z onto its axis
    for i in range(1, model.njoints):
        rotation = pin.Quaternion.FromTwoVectors(_Z, _axis(model, i, path)).matrix()
        turn.append(pin.SE3(rotation, np.zeros(3)))
        if model.parents[i] != i - 1:
            raise ConfigError(
                str(path),
                f"joint {model.names[i]}",
                f"branches off the chain at {model.names[model.parents[i]]}",
                "give one serial chain from the base to the tip",
            )
    _matched_names(model, cfg, path, config_file)
    tip = _tip(model, cfg, path, config_file)
    placements, com, inertia = [], [], []
    for i in range(1, model.njoints):
        placements.append((turn[i - 1].inverse() * model.jointPlacements[i] * turn[i]).homogeneous)
        rot = turn[i].rotation
        com.append(rot.T @ model.inertias[i].lever)
        inertia.append(rot.T @ model.inertias[i].inertia @ rot)
    return RigidChain(
        placements=np.array(placements),
        tip_frame=_pitch_frame(turn[-1].inverse() * tip).homogeneous,
        mass=np.array([model.inertias[i].mass for i in range(1, model.njoints)]),
        com=np.array(com),
        inertia=np.array(inertia),
        lower=np.array(model.lowerPositionLimit),
        upper=np.array(model.upperPositionLimit),
        friction=np.array(model.damping),
        collision=_collision_radii(path, root, model, tip),
    )


# --------------------------------------------------------------------------------------- out
def _num(value: float) -> str:
    return repr(float(value))


def _vec(values) -> str:
    return " ".join(_num(v) for v in values)


def _origin(parent: ET.Element, frame: pin.SE3) -> None:
    ET.SubElement(parent, "origin", xyz=_vec(frame.translation), rpy=_vec(pin.rpy.matrixToRpy(frame.rotation)))


def _shape(link: ET.Element, kind: str, geometry: tuple[str, dict], frame: pin.SE3, material: str = "") -> None:
    element = ET.SubElement(link, kind)
    _origin(element, frame)
    ET.SubElement(ET.SubElement(element, "geometry"), geometry[0], **geometry[1])
    if material:
        ET.SubElement(element, "material", name=material)


def _segment(link: ET.Element, end: np.ndarray, radius: float) -> None:
    """A cylinder from the link frame's origin to ``end`` [m] to see, and one of ``radius``
    [m] to collide (the collision capsule that covers it has that radius)."""
    length = float(np.linalg.norm(end))
    if length < 1e-9:
        return
    frame = pin.SE3(pin.Quaternion.FromTwoVectors(_Z, end / length).matrix(), end / 2)
    _shape(link, "visual", ("cylinder", {"radius": _num(LINK_RADIUS), "length": _num(length)}), frame, "link")
    _shape(link, "collision", ("cylinder", {"radius": _num(radius), "length": _num(length)}), frame)


def _inertial(link: ET.Element, mass: float, com, inertia: np.ndarray) -> None:
    element = ET.SubElement(link, "inertial")
    ET.SubElement(element, "origin", xyz=_vec(com), rpy="0 0 0")
    ET.SubElement(element, "mass", value=_num(mass))
    ET.SubElement(
        element,
        "inertia",
        ixx=_num(inertia[0, 0]),
        iyy=_num(inertia[1, 1]),
        izz=_num(inertia[2, 2]),
        ixy=_num(inertia[0, 1]),
        ixz=_num(inertia[0, 2]),
        iyz=_num(inertia[1, 2]),
    )


def _elastic_model(robot: RobotModel) -> ET.Element:
    ns = f"{{{NAMESPACE}}}"
    root = ET.Element(f"{ns}elastic_model")
    ET.SubElement(root, f"{ns}gravity", xyz=_vec(robot.gravity_vector))
    ET.SubElement(
        root,
        f"{ns}drive",
        supply_voltage=_num(robot.supply_voltage),
        max_current=_num(robot.max_current),
        max_torque=_num(robot.max_torque),
    )
    for i, name in enumerate(robot.joint_names):
        joint = ET.SubElement(
            root,
            f"{ns}joint",
            name=name,
            friction=_num(robot.joint_friction[i]),
            max_deflection=_num(robot.max_deflection[i]),
        )
        spring = robot.springs[i]
        if isinstance(spring, CubicSpring):
            ET.SubElement(joint, f"{ns}spring", k1=_num(spring.k1), k3=_num(spring.k3))
        else:
            ET.SubElement(
                joint, f"{ns}spring", deflection=_vec(spring.deflection_samples), torque=_vec(spring.torque_samples)
            )
        ET.SubElement(
            joint,
            f"{ns}gear",
            ratio=_num(robot.gear_ratio[i]),
            inertia=_num(robot.gear_inertia[i]),
            friction=_num(robot.gear_friction[i]),
        )
        ET.SubElement(
            joint,
            f"{ns}motor",
            resistance=_num(robot.resistance[i]),
            torque_constant=_num(robot.torque_constant[i]),
            speed_constant=_num(robot.speed_constant[i]),
            rotor_inertia=_num(robot.rotor_inertia[i]),
            rotor_friction=_num(robot.rotor_friction[i]),
            max_speed=_num(robot.max_motor_speed[i]),
        )
    for joint, over in zip(*np.nonzero(robot.coupling)):
        ET.SubElement(
            root,
            f"{ns}coupling",
            joint=robot.joint_names[joint],
            over_joint=robot.joint_names[over],
            ratio=_num(robot.coupling[joint, over]),
        )
    return root


def robot_urdf(robot: RobotModel, payload: float = 0.0) -> str:
    """The robot as a URDF document, a point ``payload`` [kg] in the tip link."""
    ET.register_namespace("biorob", NAMESPACE)
    root = ET.Element("robot", name=robot.name)
    for name, rgba in (("link", "0.55 0.6 0.7 1"), ("gripper", "0.9 0.45 0.1 1")):
        ET.SubElement(ET.SubElement(root, "material", name=name), "color", rgba=rgba)
    ET.SubElement(root, "link", name="base")
    parent = "base"
    for i, name in enumerate(robot.joint_names):
        link_name = f"{name}_link"
        link = ET.SubElement(root, "link", name=link_name)
        _inertial(link, robot.link_mass[i], robot.link_com[i], robot.link_inertia[i])
        end = robot.joint_placements[i + 1][:3, 3] if i + 1 < robot.n else robot.tip_frame[:3, 3]
        _segment(link, end, robot.collision_radius[i])
        joint = ET.SubElement(root, "joint", name=name, type="revolute")
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=link_name)
        _origin(joint, pin.SE3(robot.joint_placements[i]))
        ET.SubElement(joint, "axis", xyz="0 0 1")
        ET.SubElement(
            joint,
            "limit",
            lower=_num(robot.q_lower[i]),
            upper=_num(robot.q_upper[i]),
            effort=_num(robot.max_torque),
            velocity=_num(robot.max_joint_speed[i]),
        )
        ET.SubElement(joint, "dynamics", damping=_num(robot.joint_friction[i]))
        parent = link_name
    tip = ET.SubElement(root, "link", name="tip")
    _inertial(tip, payload, np.zeros(3), np.zeros((3, 3)))
    _shape(tip, "visual", ("sphere", {"radius": _num(TIP_RADIUS)}), pin.SE3.Identity(), "gripper")
    joint = ET.SubElement(root, "joint", name="tip_joint", type="fixed")
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link="tip")
    _origin(joint, robot.tip_placement)
    for i, name in enumerate(robot.joint_names):
        transmission = ET.SubElement(root, "transmission", name=f"{name}_transmission")
        ET.SubElement(transmission, "type").text = "transmission_interface/SimpleTransmission"
        interface = ET.SubElement(ET.SubElement(transmission, "joint", name=name), "hardwareInterface")
        interface.text = "hardware_interface/EffortJointInterface"
        actuator = ET.SubElement(transmission, "actuator", name=f"{name}_motor")
        ET.SubElement(actuator, "mechanicalReduction").text = _num(robot.gear_ratio[i])
    root.append(_elastic_model(robot))
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
