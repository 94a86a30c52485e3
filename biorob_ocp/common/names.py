"""The names a user picks in a config file or on the command line, as Enums."""

from __future__ import annotations

from enum import Enum


class Method(Enum):
    """How a task is planned."""

    FILTERED_CUBIC = "filtered-cubic"  # the paper's baseline: piecewise cubic, two low-pass filters
    RUCKIG = "ruckig"  # jerk-limited, time-optimal along the path
    TOPPRA = "toppra"  # time-optimal along the path, motor-torque limit
    SHAPED = "shaped"  # ruckig with a robust (ZVD) input shaper on the first mode
    OPTIMAL = "optimal"  # the optimal control problem on the full elastic model
    ROBUST = "robust"  # the same, made to pass optimal.robust.pass_rate of the uncertainty set's plants


# what compare and robustness run unless told: robust is opt-in (its multi-model OCP takes minutes)
DEFAULT_METHODS = (Method.FILTERED_CUBIC, Method.RUCKIG, Method.TOPPRA, Method.SHAPED, Method.OPTIMAL)


class ObjectiveKind(Enum):
    """What the optimal control problem minimises."""

    MIN_TIME = "min-time"
    MIN_EFFORT = "min-effort"  # fixed durations
    MIX = "mix"


class RobustFormulation(Enum):
    """How ``--method robust`` makes one plan hold on the plants of the uncertainty set."""

    BACK_OFF = "back-off"  # the nominal OCP inside its limits by the plants' first-order spread, to a pass rate
    MULTI_MODEL = "multi-model"  # one plan for K model plants under the controller, in one NLP


class ModelSelection(Enum):
    """How a robust plan's model plants beyond the set's two corners are chosen."""

    SENSITIVE = "sensitive"  # pairs along the directions the nominal plan's final rest is most sensitive to
    RANDOM = "random"  # draws from the set


class SolverName(Enum):
    """The NLP solvers of the OCP core (``biorob_ocp.ocp.solvers``)."""

    IPOPT = "ipopt"
    FATROP = "fatrop"
    SQP = "sqp"


def options(enum: type[Enum]) -> str:
    return ", ".join(str(m.value) for m in enum)
