"""CasADi RNEA and ODE against Pinocchio's numeric RNEA, CRBA, gravity and ABA."""

import numpy as np
import pytest
from conftest import random_state


@pytest.mark.parametrize("payload", [0.0, 0.7])
def test_symbolic_dynamics_match_pinocchio(robot, rng, payload):
    sym = robot.symbolic
    for _ in range(10):
        x = random_state(robot, rng, spread=2.0)
        q, dq = x[:4], x[4:8]
        ddq = rng.uniform(-3, 3, 4)
        np.testing.assert_allclose(
            np.array(sym.mass_matrix(q, payload)), robot.mass_matrix(q, payload), rtol=1e-9, atol=1e-12
        )
        np.testing.assert_allclose(
            np.array(sym.gravity(q, payload)).ravel(), robot.gravity(q, payload), rtol=1e-9, atol=1e-12
        )
        np.testing.assert_allclose(
            np.array(sym.coriolis(q, dq, payload)).ravel(), robot.coriolis(q, dq, payload), rtol=1e-9, atol=1e-12
        )
        np.testing.assert_allclose(
            np.array(sym.rnea(q, dq, ddq, payload)).ravel(),
            robot.link_torque(q, dq, ddq, payload) - robot.joint_friction * dq,
            rtol=1e-9,
            atol=1e-12,
        )
        np.testing.assert_allclose(np.array(sym.tip(q)).ravel(), robot.tip_position(q), atol=1e-12)
        tau_m, tau_ext = rng.uniform(-10, 10, 4), rng.uniform(-2, 2, 4)
        np.testing.assert_allclose(
            np.array(sym.ode(x, tau_m, tau_ext, payload)).ravel(),
            robot.xdot(x, tau_m, tau_ext, payload),
            rtol=1e-9,
            atol=1e-9,
        )


@pytest.mark.parametrize("payload", [0.0, 0.7])
def test_the_momentum_observer_terms_match_pinocchio(robot, rng, payload):
    """The kinetic energy's gradients (the simulator's momentum observer) against Pinocchio's
    CRBA and Christoffel Coriolis matrix: M dq and C^T dq, and 2 T = dq . M dq."""
    import pinocchio as pin

    model, data = robot.pin_model(payload)
    for _ in range(10):
        x = random_state(robot, rng, spread=2.0)
        q, dq = x[:4], x[4:8]
        momentum, coriolis_t = (np.array(v).ravel() for v in robot.symbolic.momentum(q, dq, payload))
        coriolis = pin.computeCoriolisMatrix(model, data, q, dq)
        np.testing.assert_allclose(momentum, robot.mass_matrix(q, payload) @ dq, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(coriolis_t, coriolis.T @ dq, rtol=1e-9, atol=1e-12)
        assert 0.5 * dq @ momentum == pytest.approx(pin.computeKineticEnergy(model, data, q, dq), rel=1e-12)


def test_symbolic_springs_match_numeric(robot, rng):
    d = rng.uniform(-0.6, 0.6, 4)
    np.testing.assert_allclose(np.array(robot.symbolic.spring_torque(d)).ravel(), robot.spring_torque(d), rtol=1e-12)
    tau = robot.spring_torque(d)
    np.testing.assert_allclose(np.array(robot.symbolic.spring_deflection(tau)).ravel(), d, atol=1e-12)
