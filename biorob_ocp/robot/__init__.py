"""The robot: the elastic-joint model (eqs 1-10) numerically on Pinocchio and symbolically in
CasADi, its springs and drive limits, URDF in and out, the inverse model (eqs 13-15) and the
joint trajectory that every stage passes on."""

from .loading import load_robot, robot_from_config
from .model import RobotModel

__all__ = ["RobotModel", "load_robot", "robot_from_config"]
