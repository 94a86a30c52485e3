"""Shared fixtures: the reference BioRob model and a seeded random generator."""

from pathlib import Path

import numpy as np
import pytest

from biorob_ocp import load_robot

ROOT = Path(__file__).resolve().parents[1]
ROBOT_CONFIG = ROOT / "configs" / "robots" / "biorob_x4.yaml"


@pytest.fixture(scope="session")
def robot():
    return load_robot(ROBOT_CONFIG)


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def random_state(robot, rng, spread=1.0):
    """A random state inside the joint limits with moderate rates and spring deflections."""
    q = rng.uniform(robot.q_lower, robot.q_upper) * 0.8
    dq = rng.uniform(-spread, spread, robot.n)
    theta = q + q @ robot.coupling.T + rng.uniform(-0.3, 0.3, robot.n)
    dtheta = rng.uniform(-spread, spread, robot.n)
    return np.concatenate([q, dq, theta, dtheta])


def rk4(f, x, dt, steps):
    """Fixed-step RK4 of ``xdot = f(x)``; returns the trajectory, shape (steps + 1, len(x))."""
    out = [x]
    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x)
    return np.array(out)
