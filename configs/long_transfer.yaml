# A long transfer across the workspace: base yaw turns by ~2.2 rad, the arm reaches out to 0.55 m.
robot: robots/biorob_x4.yaml
payload_kg: 0.5
table_height: 0.0
home: [0.0, 1.2, -1.6, -1.0]
pick:  {position: [0.40, -0.38, 0.05], pitch: -1.5707963267948966}
place: {position: [-0.12, 0.50, 0.08], pitch: -1.5707963267948966}
approach_height: 0.12
dwell: {pick: 0.6, place: 0.6}
speed_rule: {line_speed: 0.15, joint_speed: 1.2, min_time: 0.4}
# The disturbance observer alone removes the static error here: with the default integral action
# (lqr.integral 3e5) the optimal plan's final rest creeps past 1 mm while the integral settles
# (measured: 1.17 mm long_transfer, 1.23 mm point_to_point), and the planner refuses the plan.
simulation: {lqr: {integral: 0.0}}
