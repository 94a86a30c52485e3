"""biorob-ocp: optimal-control trajectory planning for series-elastic robot arms.

The library API that the ``biorob-ocp`` command wraps::

    task = biorob_ocp.load_task("configs/pick_place.yaml")
    plan = biorob_ocp.plan(task, biorob_ocp.Method.OPTIMAL)        # a typed Plan
    run = biorob_ocp.simulate(task, plan, "payload-error")         # closed loop, metrics, checks
    verdict = biorob_ocp.check(task, "out/check")                  # writes verification.json
    table = biorob_ocp.compare(task, "out/compare")                # writes comparison.json/.md, plots
"""

import os
from importlib import import_module
from importlib.metadata import version

# One BLAS thread (measured on 2 cores: the robust OCP's IPOPT run took 42 s with OpenBLAS's default
# threads, most of it spinning in the kernel, and 33 s with one; the nominal ones the same within
# noise): set before CasADi loads its solver plugins; the same arithmetic on every run.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from biorob_ocp.common.errors import BiorobError, ConfigError, ExitCode, InfeasibleError
from biorob_ocp.common.names import Method, ObjectiveKind, SolverName

__version__ = version("biorob-ocp")

_LAZY = {
    "load_task": ".task",
    "plan": ".pipeline.handover",
    "simulate": ".pipeline.check",
    "check": ".pipeline.check",
    "compare": ".pipeline.compare",
    "robustness": ".pipeline.robustness",
    "RobotModel": ".robot",
    "load_robot": ".robot",
    "robot_from_config": ".robot",
    "CubicSpring": ".robot.springs",
    "TableSpring": ".robot.springs",
}


def __getattr__(name: str):
    """The model, planning and verification API, imported on first use (the CLI starts fast, and
    a Ctrl-C while the heavy libraries load reaches the CLI's handler)."""
    if name in _LAZY:
        return getattr(import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module 'biorob_ocp' has no attribute '{name}'")


__all__ = [
    "BiorobError",
    "ConfigError",
    "CubicSpring",
    "ExitCode",
    "InfeasibleError",
    "Method",
    "ObjectiveKind",
    "RobotModel",
    "SolverName",
    "TableSpring",
    "check",
    "compare",
    "load_robot",
    "load_task",
    "plan",
    "robot_from_config",
    "robustness",
    "simulate",
]
