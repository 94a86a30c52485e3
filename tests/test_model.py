"""The robot model: config loading, reflected parameters, coupling, springs, statics, energy."""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
import yaml
from conftest import ROBOT_CONFIG, random_state, rk4

from biorob_ocp import CubicSpring, TableSpring, load_robot

RAW = yaml.safe_load(ROBOT_CONFIG.read_text())


def _urdf_from_design_table(payload):
    """An independent URDF build of DESIGN.md §3's reference values (shape formulas, not the YAML)."""
    dh = [(0.0, np.pi / 2, 0.30), (0.31, 0, 0), (0.31, 0, 0), (0.16, 0, 0)]
    mass = [1.10, 0.90, 0.35, 0.30]
    com = [(0, 0, 0.15), (0.10, 0, 0), (0.15, 0, 0), (0.08, 0, 0)]
    r, h = 0.05, 0.30
    inertia = [(mass[0] * (3 * r**2 + h**2) / 12,) * 2 + (mass[0] * r**2 / 2,)]
    inertia += [tuple(np.array([0.1, 1, 1]) * m * a**2 / 12) for m, (a, _, _) in zip(mass[1:], dh[1:])]
    links, joints = ['<link name="base"/>'], []
    parent, origin = "base", (0, 0, 0, 0)
    for i in range(4):
        links.append(
            f'<link name="l{i}"><inertial><origin xyz="{com[i][0]} {com[i][1]} {com[i][2]}"/>'
            f'<mass value="{mass[i]}"/><inertia ixx="{inertia[i][0]}" iyy="{inertia[i][1]}" '
            f'izz="{inertia[i][2]}" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        )
        joints.append(
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="{origin[0]} 0 {origin[2]}" rpy="{origin[3]} 0 0"/><axis xyz="0 0 1"/>'
            f'<limit lower="-3" upper="3" effort="10" velocity="10"/></joint>'
        )
        parent, origin = f"l{i}", (dh[i][0], 0, dh[i][2], dh[i][1])
    links.append(
        f'<link name="tip"><inertial><mass value="{max(payload, 1e-12)}"/>'
        '<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    )
    joints.append(
        f'<joint name="tip_joint" type="fixed"><parent link="l3"/><child link="tip"/>'
        f'<origin xyz="{origin[0]} 0 0"/></joint>'
    )
    return f'<robot name="ref">{"".join(links)}{"".join(joints)}</robot>'


@pytest.mark.parametrize("payload", [0.0, 0.5])
def test_model_agrees_with_independent_pinocchio_build(robot, rng, payload):
    ref = pin.buildModelFromXML(_urdf_from_design_table(payload))
    data = ref.createData()
    tip = ref.getFrameId("tip", pin.FrameType.BODY)
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, 4)
        pin.framesForwardKinematics(ref, data, q)
        np.testing.assert_allclose(robot.tip_position(q), data.oMf[tip].translation, atol=1e-12)
        np.testing.assert_allclose(robot.gravity(q, payload), pin.computeGeneralizedGravity(ref, data, q), atol=1e-9)
        upper = np.triu(pin.crba(ref, data, q))
        np.testing.assert_allclose(robot.mass_matrix(q, payload), upper + np.triu(upper, 1).T, atol=1e-9)


def test_design_sanity_figures(robot):
    """DESIGN.md §3: ~4.5 Nm at joint 2 stretched horizontally, oscillations of 1-5 Hz."""
    assert robot.gravity(np.zeros(4))[1] == pytest.approx(4.5, abs=0.1)
    q = np.array([0.0, 0.8, -1.6, -0.8])
    freq = np.sqrt(robot.stiffness_at_rest / np.diag(robot.mass_matrix(q, 0.5))) / (2 * np.pi)
    assert np.all((freq > 1.0) & (freq < 5.0))


def test_reflected_parameters_from_motor_side_values(robot):
    """Eqs 5-8: I_m = z^2 I_rotor + I_g, D_m = z^2 d_m + d_g; joint speed limit = motor limit / z."""
    motor = RAW["motor"]
    for i, joint in enumerate(RAW["joints"]):
        z, gear = joint["gear"]["ratio"], joint["gear"]
        assert robot.motor_inertia[i] == pytest.approx(z**2 * motor["rotor_inertia"] + gear["inertia"], rel=1e-12)
        assert robot.motor_damping[i] == pytest.approx(z**2 * motor["rotor_friction"] + gear["friction"], rel=1e-12)
        assert robot.max_joint_speed[i] == pytest.approx(motor["max_speed"] / z)
    # eq 3 on the motor side: u = R i + k_v omega, i = tau_m / (z k_t)
    tau_m, dtheta = np.array([10.0, 5.0, -2.0, 1.0]), np.array([1.0, -2.0, 0.5, 3.0])
    current = tau_m / (robot.gear_ratio * motor["torque_constant"])
    np.testing.assert_allclose(robot.motor_current(tau_m), current)
    np.testing.assert_allclose(
        robot.motor_voltage(tau_m, dtheta),
        motor["resistance"] * current + motor["speed_constant"] * robot.gear_ratio * dtheta,
    )


def test_coupling_shifts_joint4_equilibrium(robot):
    """Eq 1-2: with theta fixed, rotating q3 moves joint 4's equilibrium by -(r_d3/r_4) q3."""
    rho = 0.012 / 0.018
    theta = np.array([0.1, 0.4, -0.3, 0.2])
    for q3 in np.linspace(-1.0, 1.0, 5):
        q = np.array([0.1, 0.4, q3, theta[3] - rho * q3])
        delta = robot.deflection(q, theta)
        assert delta[3] == pytest.approx(0.0, abs=1e-15)
        assert delta[2] == pytest.approx(theta[2] - q3)


@pytest.mark.parametrize(
    "spring",
    [
        CubicSpring(20.0, 40.0),
        CubicSpring(4.0, 0.0),
        CubicSpring(0.0, 8.0),
        CubicSpring(4.0, 1e-6),
        TableSpring((-0.6, -0.3, 0.0, 0.2, 0.6), (-9.0, -3.5, 0.0, 1.5, 8.0)),
    ],
)
def test_spring_inverse_round_trip(spring):
    d = np.linspace(-0.9, 0.9, 1001)  # the whole deflection range and beyond
    np.testing.assert_allclose(spring.deflection(spring.torque(d)), d, atol=1e-10)
    assert np.all(np.diff(spring.torque(d)) > 0), "the spring must be strictly increasing"
    if isinstance(spring, CubicSpring):
        np.testing.assert_allclose(spring.torque(-d), -spring.torque(d), atol=1e-12)  # odd


def test_table_spring_symbolic_equals_numeric():
    import casadi as ca

    spring = TableSpring((-0.6, -0.3, 0.0, 0.2, 0.6), (-9.0, -3.5, 0.0, 1.5, 8.0))
    x = ca.SX.sym("x")
    fwd = ca.Function("f", [x], [spring.torque(x)])
    inv = ca.Function("g", [x], [spring.deflection(x)])
    for d in np.linspace(-0.8, 0.8, 33):
        assert float(fwd(d)) == pytest.approx(float(spring.torque(d)), abs=1e-12)
        assert float(inv(float(spring.torque(d)))) == pytest.approx(d, abs=1e-10)


def test_static_equilibrium_from_eq15(robot, rng):
    """Theta from eq 15 holds q at rest: xdot == 0, numerically and symbolically."""
    for payload in (0.0, 0.5, 1.5):
        q = rng.uniform(robot.q_lower, robot.q_upper) * 0.7
        x = robot.rest_state(q, payload)
        tau_m = robot.spring_torque(robot.deflection(q, x[8:12]))  # motors hold the springs
        np.testing.assert_allclose(robot.xdot(x, tau_m, payload=payload), 0.0, atol=1e-10)
        sym = np.array(robot.symbolic.ode(x, tau_m, np.zeros(4), payload)).ravel()
        np.testing.assert_allclose(sym, 0.0, atol=1e-10)


def _conservative(robot):
    zero = np.zeros(robot.n)
    return dataclasses.replace(robot, joint_friction=zero, gear_friction=zero, rotor_friction=zero)


def _relative_energy_drift(robot, f, x0, payload):
    traj = rk4(f, x0, 5e-4, 4000)  # 2 s
    energy = np.array([robot.energy(x, payload) for x in traj[::50]])
    return np.abs(energy - energy[0]).max() / abs(energy[0])


def test_energy_conserved_with_friction_and_input_off(robot, rng):
    free = _conservative(robot)
    x0, payload = random_state(free, rng), 0.5
    drift = _relative_energy_drift(free, lambda x: free.xdot(x, np.zeros(4), payload=payload), x0, payload)
    assert drift < 1e-6


def test_energy_not_conserved_without_cable_reaction(robot, rng):
    """The coupling reaction tau_c is what makes the model conservative: drop it and energy drifts."""
    free = _conservative(robot)
    model, data = free.pin_model(0.5)

    def xdot_without_reaction(x):
        q, dq, theta, dtheta = free.split_state(x)
        tau_e = free.spring_torque(free.deflection(q, theta))
        ddq = pin.aba(model, data, q, dq, tau_e)
        return np.concatenate([dq, ddq, dtheta, -tau_e / free.motor_inertia])

    x0 = random_state(free, rng)
    assert _relative_energy_drift(free, xdot_without_reaction, x0, 0.5) > 1e-3


def test_tip_pitch_and_jacobian(robot, rng):
    for _ in range(5):
        q = rng.uniform(robot.q_lower, robot.q_upper) * 0.9
        assert robot.tip_pitch(q) == pytest.approx(np.angle(np.exp(1j * (q[1] + q[2] + q[3]))), abs=1e-12)
        jac, eps = robot.tip_jacobian(q), 1e-7
        for j in range(4):
            dq = np.eye(4)[j] * eps
            fd = np.append(
                robot.tip_position(q + dq) - robot.tip_position(q - dq),
                robot.tip_pitch(q + dq) - robot.tip_pitch(q - dq),
            ) / (2 * eps)
            np.testing.assert_allclose(jac[:, j], fd, atol=1e-6)


def test_any_dh_arm_loads(tmp_path):
    """A 2-joint planar arm with a linear spring loads; its gravity matches the textbook formula."""
    cfg = dict(RAW)
    cfg["couplings"] = []
    cfg["joints"] = [dict(RAW["joints"][2], name="a"), dict(RAW["joints"][3], name="b")]
    cfg["joints"][1]["spring"] = {"k1": 5.0}
    path = tmp_path / "planar.yaml"
    path.write_text(yaml.safe_dump(cfg))
    arm = load_robot(path)
    q = np.array([0.3, -0.5])
    m1, m2, c1, c2, l1 = 0.35, 0.30, 0.15, 0.08, 0.31
    # joint axes are vertical (z up): a planar arm in the horizontal plane feels no gravity torque
    np.testing.assert_allclose(arm.gravity(q), 0.0, atol=1e-12)
    cfg["gravity"] = [0.0, -9.81, 0.0]  # gravity in the arm's plane
    path.write_text(yaml.safe_dump(cfg))
    arm = load_robot(path)
    g = 9.81
    expected = [
        g * (m1 * c1 * np.cos(q[0]) + m2 * (l1 * np.cos(q[0]) + c2 * np.cos(q[0] + q[1]))),
        g * m2 * c2 * np.cos(q[0] + q[1]),
    ]
    np.testing.assert_allclose(arm.gravity(q), expected, rtol=1e-12)
