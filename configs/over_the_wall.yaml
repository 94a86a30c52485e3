# The default pick and place with a wall between pick and place, taller than the straight path's
# lowest point: every method plans over (or around) it, the whole arm kept clear.
robot: robots/biorob_x4.yaml
payload_kg: 0.5
table_height: 0.0
home: [0.0, 1.2, -1.6, -1.0]
pick:  {position: [0.45, -0.25, 0.05], pitch: -1.5707963267948966}
place: {position: [0.45, 0.25, 0.05], pitch: -1.5707963267948966}
approach_height: 0.10
dwell: {pick: 0.6, place: 0.6}
# the filtered cubic's speed rule slower than the default's 0.9 rad/s: over the wall its path curves,
# and at 0.9 its motors overspeed in closed loop
speed_rule: {line_speed: 0.12, joint_speed: 0.6, min_time: 0.4}
scene:
  - name: wall
    box: {size: [0.20, 0.04, 0.25]}        # full edge lengths [m]
    position: [0.60, 0.0, 0.125]           # the shape's centre, base frame [m]
# the OCP seeded by TOPPRA's plan along the path over the wall: from Ruckig's (3 s for the last
# move, against TOPPRA's 1 s) IPOPT ends in a slow local optimum that its shooting grid cannot hold
optimal: {initial_guess: toppra}
# TOPPRA's and Ruckig's limits at 0.9 of their speed (and its square and cube): TOPPRA's bang-bang
# accelerations along the curved path drive the elastic joints' motors to their limit in closed
# loop (at 1.0 joint 2's motor reaches 718 rad/s of 733; at 0.9 the peak is 620, measured 2026-12-22)
retiming: {speed_scale: 0.9}
