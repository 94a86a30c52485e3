# A heavy payload (1.5 kg, three times the default) close to the base, where the motors can hold it:
# at 0.35 m reach the shoulder's gravity load is ~8 Nm of its 10 Nm.
robot: robots/biorob_x4.yaml
payload_kg: 1.5
table_height: 0.0
home: [0.0, 1.3, -1.9, -0.9]
pick:  {position: [0.35, -0.20, 0.06], pitch: -1.5707963267948966}
place: {position: [0.35, 0.20, 0.06], pitch: -1.5707963267948966}
approach_height: 0.10
dwell: {pick: 0.8, place: 0.8}
speed_rule: {line_speed: 0.08, joint_speed: 0.6, min_time: 0.5}
# its loaded moves are slow (~1 s): more shooting intervals keep each RK4 step short
optimal: {intervals_per_phase: 45}
