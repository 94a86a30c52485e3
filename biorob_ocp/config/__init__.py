"""Config files: pydantic schemas by topic, validated at the boundary, one clear error per bad field.

``load_config(path, Schema)`` reads YAML and returns a validated, immutable schema instance.
"""

from .base import FieldProblem, NonNegative, Positive, Strict
from .loading import load_config
from .planning import (FilteredCubicSettings, JointLimitSettings, OptimalSettings, PathSettings, RetimingSettings,
                       SpeedRule)
from .robot import DH, Coupling, Drive, Gear, Joint, JointRange, Link, Motor, RobotConfig, SpringConfig
from .simulation import (Damping, LqrWeights, ScenarioConfig, SimulationSettings, TorquePulse, UncertaintySet,
                         VerificationSettings)
from .task import Dwell, JointMove, Pose, TaskConfig

__all__ = [
    "DH", "Coupling", "Drive", "Dwell", "FieldProblem", "FilteredCubicSettings", "Gear", "Joint", "JointLimitSettings",
    "Damping", "JointMove", "JointRange", "Link", "LqrWeights", "Motor", "NonNegative", "OptimalSettings", "PathSettings",
    "Pose", "Positive", "RetimingSettings", "RobotConfig", "ScenarioConfig", "SimulationSettings", "SpeedRule",
    "SpringConfig", "Strict", "TaskConfig", "TorquePulse", "UncertaintySet", "VerificationSettings", "load_config",
]
