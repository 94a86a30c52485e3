"""biorob-ocp: optimal-control trajectory planning for series-elastic robot arms."""

from .errors import BiorobError, ConfigError, ExitCode, InfeasibleError
from .model import RobotModel, load_robot, robot_from_config
from .springs import CubicSpring, TableSpring

__all__ = [
    "BiorobError",
    "ConfigError",
    "CubicSpring",
    "ExitCode",
    "InfeasibleError",
    "RobotModel",
    "TableSpring",
    "load_robot",
    "robot_from_config",
]
