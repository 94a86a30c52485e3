# Default pick-and-place task for the BioRob X4 (`make plan` runs it).
# Positions in the base frame [m] (z up, base on the table), angles [rad].
robot: robots/biorob_x4.yaml
payload_kg: 0.5                 # picked up at pick, released at place
table_height: 0.0               # the arm stands on the table
home: [0.0, 1.2, -1.6, -1.0]    # folded, tip at [0.43, 0, 0.31] m
pick:  {position: [0.45, -0.25, 0.05], pitch: -1.5707963267948966}    # gripper pointing down
place: {position: [0.45, 0.25, 0.05], pitch: -1.5707963267948966}
approach_height: 0.10           # straight vertical segments above pick and place
dwell: {pick: 0.6, place: 0.6}  # rest to grasp / release [s]
speed_rule: {line_speed: 0.12, joint_speed: 0.9, min_time: 0.4}
filtered_cubic: {time_constants: [0.05, 0.05]}
safety: {regions: [hand]}
