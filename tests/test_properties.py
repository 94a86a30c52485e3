"""Property-based tests (hypothesis) of the config boundary and of random tasks: every input gets
a task, or one clean error; never anything else. ``make campaign`` runs the long version."""

import math
import sys

import numpy as np
import yaml
from conftest import ROBOT_CONFIG, ROOT, TASK
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from biorob_ocp import Method, load_task, plan
from biorob_ocp.common.errors import ConfigError, InfeasibleError

sys.path.insert(0, str(ROOT / "bench"))
from campaign import BAD_VALUES, _leaves  # noqa: E402  (the campaign's own mutations)

TASK_RAW, ROBOT_RAW = yaml.safe_load(TASK.read_text()), yaml.safe_load(ROBOT_CONFIG.read_text())
LEAVES = [("task", p) for p in _leaves(TASK_RAW) if p != ("robot",)] + [("robot", p) for p in _leaves(ROBOT_RAW)]
FAST = settings(
    max_examples=25,
    deadline=None,
    derandomize=True,  # the same examples in every run
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


def _write(tmp_path, task: dict, robot: dict):
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(robot))
    (tmp_path / "task.yaml").write_text(yaml.safe_dump({**task, "robot": "robot.yaml"}))
    return tmp_path / "task.yaml"


@FAST
@given(leaf=st.sampled_from(LEAVES), value=st.sampled_from(BAD_VALUES))
def test_a_bad_value_anywhere_is_one_clean_error(tmp_path_factory, leaf, value):
    task, robot = yaml.safe_load(TASK.read_text()), yaml.safe_load(ROBOT_CONFIG.read_text())
    which, path = leaf
    node = task if which == "task" else robot
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    try:
        loaded = load_task(_write(tmp_path_factory.mktemp("bad"), task, robot))
    except ConfigError as err:
        assert err.file and err.field and err.problem and err.fix, str(err)
        assert "\n" not in str(err)
        return
    except InfeasibleError as err:
        assert err.constraint and "\n" not in str(err)
        return
    # accepted: only a value that is a number this field may hold (0 friction, a negative angle, a
    # large but finite gain) or None for an optional field, and the task built from it is finite
    assert value is None or (isinstance(value, float) and math.isfinite(value)), (leaf, value)
    assert all(np.isfinite(seg.samples).all() for seg in loaded.segments)
    assert np.isfinite(loaded.robot.gravity(loaded.waypoints["home"].q, loaded.payload)).all()


@settings(max_examples=8, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    pick=st.tuples(st.floats(0.25, 0.55), st.floats(-0.35, 0.35), st.floats(0.02, 0.15)),
    place=st.tuples(st.floats(0.25, 0.55), st.floats(-0.35, 0.35), st.floats(0.02, 0.15)),
    payload=st.floats(0.0, 1.0),
)
def test_a_random_task_plans_within_the_limits_or_says_why(tmp_path_factory, pick, place, payload):
    task = {
        **TASK_RAW,
        "payload_kg": payload,
        "pick": {"position": list(pick), "pitch": -math.pi / 2},
        "place": {"position": list(place), "pitch": -math.pi / 2},
    }
    try:
        loaded = load_task(_write(tmp_path_factory.mktemp("task"), task, ROBOT_RAW))
        planned = plan(loaded, Method.RUCKIG)
    except ConfigError as err:  # refused: what was drawn (a waypoint out of reach, say), in one line
        assert err.field.split(".")[0] in ("pick", "place", "payload_kg") and "\n" not in str(err), str(err)
        return
    except InfeasibleError as err:  # the motors cannot carry it: the joint and the torque named
        assert err.constraint.startswith(("motor torque", "holding")) and "\n" not in str(err), str(err)
        return
    robot = loaded.robot
    assert abs(planned.motor.tau_m).max() <= robot.max_torque * (1 + 1e-6)
    assert (abs(robot.motor_speed(planned.motor.dtheta)) <= robot.max_motor_speed * (1 + 1e-6)).all()
