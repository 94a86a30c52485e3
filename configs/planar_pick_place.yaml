# Pick and place with the second robot, the 3-DoF planar SEA arm given as URDF: all in the
# arm's x-z plane (y = 0). Positions [m] in the base frame, angles [rad].
robot: robots/planar_sea3.yaml
payload_kg: 0.2
table_height: 0.0
home: [1.2, -1.6, -1.0]         # folded, tip at [0.36, 0, 0.33] m
pick:  {position: [0.42, 0.0, 0.05], pitch: -1.5707963267948966}    # gripper pointing down
place: {position: [0.22, 0.0, 0.05], pitch: -1.5707963267948966}
approach_height: 0.10
dwell: {pick: 0.6, place: 0.6}
speed_rule: {line_speed: 0.12, joint_speed: 0.9, min_time: 0.4}
filtered_cubic: {time_constants: [0.05, 0.05]}
# The disturbance observer alone removes the static error here: with the default integral action
# (lqr.integral 3e5) the optimal plan's final rest still creeps 1.06 mm (> 1 mm) while the
# integral settles (measured); the observer alone keeps it at 0.71 mm.
simulation: {lqr: {integral: 0.0}}
