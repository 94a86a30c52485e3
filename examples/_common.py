"""Helpers shared by the examples: paths and a non-interactive matplotlib."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_TASK = ROOT / "configs" / "pick_place.yaml"


def output_dir() -> Path:
    out = ROOT / "out" / "examples"
    out.mkdir(parents=True, exist_ok=True)
    return out


# The paper's controller (Fig. 7): eq 15 set-point, gravity compensation, no torque feed-forward,
# no integral action, no disturbance observer, no extra damping
PAPER_CONTROLLER = {
    "setpoint": "steady-state",
    "feedforward": False,
    "observer_hz": 0.0,
    "lqr": {"integral": 0.0},
    "damping": {"bound": 0.0},
}
