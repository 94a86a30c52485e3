# A point-to-point joint move of the BioRob X4, rest to rest (`biorob-ocp plan configs/point_to_point.yaml`).
robot: robots/biorob_x4.yaml
payload_kg: 0.5                                           # carried all along [kg]
move: {start: [-0.6, 0.9, -1.4, -1.0], goal: [0.6, 0.7, -1.2, -1.0]}   # joint angles [rad]
table_height: 0.0        # the tip stays optimal.table_clearance above it
optimal: {intervals_per_phase: 200, substeps: 1, objective: min-time, drive_margin: 1.0,
          robust: {pass_rate: 0.8}}
# Settling binds the robust plans of this short move (measured 2026-12-22, 128 training plants of
# seed 1, 256 unseen of seed 0): the back-off (the default formulation) reaches 0.844 of its
# training plants at best (motor torque at the drive's limit, waypoint accuracy and ringing at the
# goal), so its target here is 0.8: 0.431 s, 0.8125 on the training plants, 205/256 unseen (0.80),
# planned in 9.4 s. `formulation: multi-model` (its models' tips held within `settle_share` of the
# check's tolerance at the goal) reaches 0.883, but plans for 11 minutes at 200 intervals (666 s);
# at 40 intervals and drive margin 0.9, 0.914 in about 40 s.
# The disturbance observer alone removes the static error here: with the default integral action
# (lqr.integral 3e5) the optimal plan's final rest creeps past 1 mm while the integral settles
# (measured: 1.17 mm long_transfer, 1.23 mm point_to_point), and the planner refuses the plan.
simulation: {lqr: {integral: 0.0}}
