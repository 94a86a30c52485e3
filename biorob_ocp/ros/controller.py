"""A plan as a ``joint_trajectory_controller`` goal (``control_msgs/action/FollowJointTrajectory``)
in YAML, the form ``ros2 action send_goal`` and launch files take: the link-side positions,
velocities and accelerations at the controller's rate."""

from __future__ import annotations

import numpy as np

from biorob_ocp.common.files import PlannedMotion
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.ros.bags import sec_nanosec


def controller_goal(robot: RobotModel, motion: PlannedMotion, rate_hz: float) -> dict:
    """The goal of ``motion`` sampled at ``rate_hz`` (and at its end)."""
    duration = float(motion.t[-1] - motion.t[0])
    t = np.unique(np.append(np.arange(0.0, duration, 1.0 / rate_hz), duration))
    at = motion.resampled(t + motion.t[0])
    ddq = motion.ddq
    accelerations = np.column_stack([np.interp(t + motion.t[0], motion.t, ddq[:, j]) for j in range(robot.n)])

    points = [
        {
            "positions": at.q[k].tolist(),
            "velocities": at.dq[k].tolist(),
            "accelerations": accelerations[k].tolist(),
            "time_from_start": sec_nanosec(float(t[k])),
        }
        for k in range(t.size)
    ]
    return {"trajectory": {"joint_names": list(robot.joint_names), "points": points}}
