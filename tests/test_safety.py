"""Contact with people: the body-region table, the reflected mass against an analytic pendulum and
the rigid arm, the simulator's impact against the two-body model's peak force, the momentum
residual against the contact's joint torque and its threshold's crossing time, the check's rows,
safe plans, and refusals of bad safety input."""

import json

import numpy as np
import pinocchio as pin
import pytest
import yaml
from conftest import TASK, one_error_line, run_cli_on_variant

import biorob_ocp as bo
from biorob_ocp.common.config import Reaction, ScenarioConfig, TorquePulse
from biorob_ocp.safety.contact import contact_along, point_index
from biorob_ocp.safety.regions import REGIONS, ContactKind
from biorob_ocp.sim import simulate
from biorob_ocp.sim.collision import detection_step, place_contact

# ISO/TS 15066 Annex A as ../shared/DESIGN.md §11 transcribes it: force [N], k [N/mm], m_H [kg]
TRANSCRIBED = {
    "skull": (130, 150, 4.4),
    "face": (65, 75, 4.4),
    "neck": (150, 50, 1.2),
    "back": (210, 35, 40),
    "chest": (140, 25, 40),
    "abdomen": (110, 10, 40),
    "pelvis": (180, 25, 40),
    "upper_arm": (150, 30, 3),
    "lower_arm": (160, 40, 2),
    "hand": (140, 75, 0.6),
    "thigh": (220, 50, 75),
    "lower_leg": (130, 60, 75),
}

ONE_JOINT = {  # a link turning about a vertical axis: 2 kg, com 0.3 m out, tip 0.5 m out
    "name": "one joint",
    "gravity": [0.0, 0.0, -9.81],
    "motor": {
        "resistance": 2.0,
        "torque_constant": 0.0276,
        "speed_constant": 0.0276,
        "rotor_inertia": 1.2e-6,
        "rotor_friction": 1.0e-6,
        "max_speed": 733.0,
    },
    "drive": {"supply_voltage": 24.0, "max_current": 4.0, "max_torque": 10.0},
    "joints": [
        {
            "name": "turn",
            "dh": {"a": 0.5, "alpha": 0.0, "d": 0.0},
            "limits": {"lower": -3.0, "upper": 3.0},
            "link": {"mass": 2.0, "com": [0.3, 0.0, 0.0], "inertia": [0.001, 0.01, 0.01]},
            "spring": {"k1": 20.0},
            "max_deflection": 0.6,
            "gear": {"ratio": 100, "inertia": 0.0, "friction": 0.0},
        }
    ],
}
I_AXIS = 0.01 + 2.0 * 0.3**2  # the link's inertia about the joint axis [kg m^2]


@pytest.fixture(scope="module")
def one_joint(tmp_path_factory):
    """The one-joint arm, and a task that turns it from -1 to 1 rad (a fast filtered cubic)."""
    folder = tmp_path_factory.mktemp("one_joint")
    (folder / "robot.yaml").write_text(yaml.safe_dump(ONE_JOINT))
    task = {
        "robot": "robot.yaml",
        "payload_kg": 0.0,
        "move": {"start": [-1.0], "goal": [1.0]},
        "speed_rule": {"joint_speed": 1.5},
        "simulation": {"rate_hz": 5000.0},
    }
    (folder / "task.yaml").write_text(yaml.safe_dump(task))
    loaded = bo.load_task(folder / "task.yaml")
    return loaded, bo.plan(loaded, bo.Method.FILTERED_CUBIC)


def test_the_body_region_table_is_the_standards():
    assert {name: (r.force, r.stiffness / 1e3, r.mass) for name, r in REGIONS.items()} == TRANSCRIBED
    assert [name for name, r in REGIONS.items() if not r.transient] == ["skull", "face"]
    hand = REGIONS["hand"]
    assert hand.force_limit(ContactKind.TRANSIENT) == 2 * hand.force_limit(ContactKind.QUASI_STATIC) == 280
    assert hand.energy_limit(ContactKind.TRANSIENT) == pytest.approx(280**2 / (2 * 75e3))
    # E = F^2/(2k) = mu v^2 / 2 at the speed limit
    mu, v = hand.reduced_mass(0.4), hand.speed_limit(ContactKind.TRANSIENT, 0.4)
    assert 0.5 * mu * v**2 == pytest.approx(hand.energy_limit(ContactKind.TRANSIENT))


def test_the_reflected_mass_of_a_turning_link_is_its_inertia_over_the_lever_squared(one_joint):
    task, _ = one_joint
    robot = task.robot
    for payload in (0.0, 0.5):
        x = np.array([[0.3, 1.2, 0.3, 1.2]])
        (tip,) = contact_along(robot, (point_index(robot, "tip"),), x, np.array([payload]))
        assert tip.speed[0] == pytest.approx(0.5 * 1.2)
        assert tip.reflected_mass[0] == pytest.approx((I_AXIS + payload * 0.5**2) / 0.5**2, rel=1e-9)


def test_the_springs_keep_the_rotors_out_of_the_reflected_mass(robot, rng):
    """Against pinocchio's mass matrix and Jacobian: the rigid arm, its rotors' reflected inertia
    on the links (theta = q + P q), is heavier at the tip in the direction it moves."""
    model, data = robot.pin_model(0.5)
    tip = model.getFrameId("tip")
    coupled = np.eye(robot.n) + robot.coupling
    for _ in range(20):
        q = rng.uniform(robot.q_lower, robot.q_upper) * 0.8
        dq = rng.normal(size=robot.n)
        theta = robot.equilibrium_motor_angles(q, 0.5)
        x = np.concatenate([q, dq, theta, coupled @ dq])[None]
        elastic = contact_along(robot, (point_index(robot, "tip"),), x, np.array([0.5]))[0].reflected_mass[0]
        mass = pin.crba(model, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        jacobian = pin.computeFrameJacobian(model, data, q, tip, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
        u = jacobian @ dq / np.linalg.norm(jacobian @ dq)
        assert elastic == pytest.approx(1 / (u @ jacobian @ np.linalg.solve(mass, jacobian.T) @ u), rel=1e-8)
        rigid = mass + coupled.T @ np.diag(robot.motor_inertia) @ coupled
        assert elastic < 1 / (u @ jacobian @ np.linalg.solve(rigid, jacobian.T) @ u)


def test_an_impact_peaks_at_v_sqrt_mu_k(one_joint):
    """A free mass m_R at speed v on a spring k against the region's free mass m_H: the force peaks
    at v sqrt(mu k). The simulator's contact, the arm under its controller, within 5 %."""
    task, planned = one_joint
    robot, settings = task.robot, task.config.simulation
    quiet = simulate(robot, planned.motion, settings, ScenarioConfig())
    fastest = int(np.argmax(np.abs(quiet.x[:, 1])))  # the joint rate
    hit = ScenarioConfig(collision={"region": "hand", "at_s": float(quiet.t[fastest] - quiet.t[0])})
    run = simulate(robot, planned.motion, settings, hit, safety=task.config.safety)
    start = int(np.flatnonzero(run.contact_force > 0)[0])
    (before,) = contact_along(robot, (point_index(robot, "tip"),), run.x[start - 1 : start], np.zeros(1))
    hand = REGIONS["hand"]
    expected = before.speed[0] * np.sqrt(hand.reduced_mass(before.reflected_mass[0]) * hand.stiffness)
    assert run.collision.peak_force == pytest.approx(expected, rel=0.05)
    assert run.collision.peak_force > 50  # a real impact: 0.6 m/s on the hand


def test_in_steady_contact_the_residual_is_the_contacts_joint_torque(task):
    """A region clamped in the way of the default task's slow plan, the controller not reacting:
    the arm is stopped on it and keeps pushing (bouncing on its stiff spring). The momentum residual
    (the controller's low-pass estimate of the external torque) equals the contact's torque on the
    joints, both averaged over the last second."""
    planned = bo.plan(task, bo.Method.FILTERED_CUBIC)
    hit = ScenarioConfig(collision={"region": "lower_arm", "at_s": 3.0, "clamped": True})
    safety = task.config.safety.model_copy(update={"reaction": Reaction.NONE})
    run = simulate(task.robot, planned.motion, task.config.simulation, hit, safety=safety)
    contact = place_contact(task.robot, run.t - run.t[0], run.reference.q, run.reference.dq, hit.collision)
    last = slice(-int(task.config.simulation.rate_hz), None)
    assert run.contact_force[last].mean() > 10.0  # still pressed [N]
    on_joints = [
        -(task.robot.tip_jacobian(q)[:3].T @ contact.direction) * f
        for q, f in zip(run.q[last], run.contact_force[last])
    ]
    np.testing.assert_allclose(run.disturbance[last].mean(axis=0), np.mean(on_joints, axis=0), rtol=0.03, atol=0.02)


def test_a_collision_is_detected_when_the_residual_crosses_its_threshold(one_joint):
    """The residual of a torque step tau0 rises as tau0 (1 - exp(-K t)) (K the observer's gain):
    it crosses a threshold th at t = -ln(1 - th / tau0) / K after the step."""
    task, planned = one_joint
    robot, settings = task.robot, task.config.simulation
    t0, tau0, threshold = 1.8, 3.0, 1.0  # in the hold after the move [s, Nm, Nm]
    pulse = ScenarioConfig(pulses=[TorquePulse(joint=1, torque=tau0, start=t0, end=t0 + 0.5)])
    run = simulate(robot, planned.motion, settings, pulse)
    found = detection_step(run.disturbance, np.array([threshold]))
    gain = 2 * np.pi * settings.observer_hz
    analytic = t0 - np.log(1 - threshold / tau0) / gain
    assert abs((run.t[found] - run.t[0]) - analytic) <= 2.0 / settings.rate_hz + 1e-9


def test_check_reports_contact_rows_and_a_collision_gates_on_the_region(tmp_path):
    text = TASK.read_text() + (
        "safety: {regions: [hand, lower_arm], points: [tip, elbow_pitch]}\n"
        "scenarios:\n  hand-hit: {collision: {region: hand, point: tip, at_s: 1.3}}\n"
    )
    out = tmp_path / "out"
    result, _ = run_cli_on_variant(
        text,
        "safety_rows",
        "check",
        "--out",
        out,
        "--method",
        "filtered-cubic",
        "--scenario",
        "nominal",
        "--scenario",
        "hand-hit",
        "--quiet",
    )
    assert result.returncode == 0, result.stdout + result.stderr
    rows = json.loads((out / "verification.json").read_text())["constraints"]
    nominal = {r["name"] for r in rows if r["scenario"] == "nominal"}
    assert {
        f"contact {kind} ({region}, {point})"
        for kind in ("speed", "energy")
        for region in ("hand", "lower_arm")
        for point in ("tip", "elbow_pitch")
    } <= nominal
    hit = [r for r in rows if r["scenario"] == "hand-hit"]
    assert {"collision force (hand)", "clamping force (hand)"} <= {r["name"] for r in hit}
    collision = json.loads((out / "filtered-cubic" / "hand-hit" / "metrics.json").read_text())["collision"]
    assert set(collision) >= {
        "detected",
        "detection_delay_ms",
        "peak_force_n",
        "limit_n",
        "clamping_force_n",
        "energy_j",
    }
    assert collision["detected"] and collision["limit_n"] == 280.0 and collision["peak_force_n"] <= 280.0


def test_a_safe_plan_keeps_the_hand_limits_and_costs_time(tmp_path):
    text = TASK.read_text() + "safety: {regions: [hand]}\noptimal: {safety: true}\n"
    out = tmp_path / "out"
    result, _ = run_cli_on_variant(text, "safe_plan", "check", "--out", out, "--method", "optimal", "--quiet")
    assert result.returncode == 0, result.stdout + result.stderr
    rows = json.loads((out / "verification.json").read_text())["constraints"]
    energy = next(r for r in rows if r["name"] == "contact energy (hand, tip)")
    assert energy["passed"] and energy["margin"] >= 0
    safe = json.loads((out / "optimal" / "summary.json").read_text())["duration_s"]
    assert safe > 2.7  # the min-time plan of the default task takes 2.663 s and breaks the hand's limit


def test_a_timing_method_of_a_safe_task_is_slowed_until_it_is_safe(task):
    safe_task = task.variant(safety={"regions": ["hand"]}, optimal={"safety": True})
    fast = bo.plan(task, bo.Method.TOPPRA)
    slowed = bo.plan(safe_task, bo.Method.TOPPRA)
    assert slowed.trajectory.duration > fast.trajectory.duration
    rows = [c for c in bo.simulate(safe_task, slowed).checks if c.name.startswith("contact ")]
    assert rows and all(c.passed for c in rows)
    assert not all(c.passed for c in bo.simulate(safe_task, fast).checks if c.name.startswith("contact "))


@pytest.mark.parametrize(
    "extra, field, words",
    [
        ("safety: {regions: [elbow]}", "safety.regions[0]", "unknown body region 'elbow'; use one of: skull, face"),
        ("safety: {regions: [face]}", "safety.regions[0]", "not permissible"),
        ("safety: {regions: [hand], points: [knee]}", "safety.points[0]", "'knee' is no point of the arm"),
        ("optimal: {safety: true}", "optimal.safety", "needs body regions"),
        ("scenarios: {hit: {collision: {region: hand}}}", "scenarios.hit.collision.at_s", "exactly one of at_s"),
    ],
)
def test_bad_safety_input_is_one_line_naming_the_field(extra, field, words):
    result, variant = run_cli_on_variant(TASK.read_text() + extra + "\n", "bad_safety", "plan", "--method", "ruckig")
    line = one_error_line(result)
    assert f"{variant}: {field}: " in line and words in line, line


def test_a_collision_after_the_plan_is_refused(tmp_path):
    text = TASK.read_text() + "scenarios: {hit: {collision: {region: hand, at_s: 30.0}}}\n"
    out = tmp_path / "out"
    result, variant = run_cli_on_variant(
        text, "late_hit", "check", "--out", out, "--method", "ruckig", "--scenario", "hit", "--quiet"
    )
    line = one_error_line(result)
    assert f"{variant}: scenarios.hit.collision.at_s: 30 s is after the end" in line
    assert not out.exists()
