"""Config files: pydantic schemas by topic, validated at the boundary, one clear error per bad field.

``load_config(path, Schema)`` reads YAML and returns a validated, immutable schema instance.
"""

from biorob_ocp.common.config.base import FieldProblem, NonNegative, Positive, Strict
from biorob_ocp.common.config.loading import load_config
from biorob_ocp.common.config.planning import (
    FilteredCubicSettings,
    JointLimitSettings,
    OptimalSettings,
    PathSettings,
    RetimingSettings,
    SpeedRule,
)
from biorob_ocp.common.config.robot import (
    DH,
    Coupling,
    Drive,
    Gear,
    Joint,
    JointRange,
    Link,
    Motor,
    RobotConfig,
    SpringConfig,
)
from biorob_ocp.common.config.safety import Collision, Reaction, SafetySettings
from biorob_ocp.common.config.simulation import (
    Damping,
    LqrWeights,
    ScenarioConfig,
    SimulationSettings,
    TorquePulse,
    UncertaintySet,
    VerificationSettings,
)
from biorob_ocp.common.config.task import Dwell, JointMove, Pose, TaskConfig

__all__ = [
    "DH",
    "Collision",
    "Reaction",
    "SafetySettings",
    "Coupling",
    "Drive",
    "Dwell",
    "FieldProblem",
    "FilteredCubicSettings",
    "Gear",
    "Joint",
    "JointLimitSettings",
    "Damping",
    "JointMove",
    "JointRange",
    "Link",
    "LqrWeights",
    "Motor",
    "NonNegative",
    "OptimalSettings",
    "PathSettings",
    "Pose",
    "Positive",
    "RetimingSettings",
    "RobotConfig",
    "ScenarioConfig",
    "SimulationSettings",
    "SpeedRule",
    "SpringConfig",
    "Strict",
    "TaskConfig",
    "TorquePulse",
    "UncertaintySet",
    "VerificationSettings",
    "load_config",
]
