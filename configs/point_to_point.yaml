# A point-to-point joint move of the BioRob X4, rest to rest (`biorob-ocp plan configs/point_to_point.yaml`).
robot: robots/biorob_x4.yaml
payload_kg: 0.5                                           # carried all along [kg]
move: {start: [-0.6, 0.9, -1.4, -1.0], goal: [0.6, 0.7, -1.2, -1.0]}   # joint angles [rad]
table_height: 0.0        # the tip stays optimal.table_clearance above it
optimal: {intervals_per_phase: 200, substeps: 1, objective: min-time, drive_margin: 1.0,
          robust: {formulation: multi-model, settle_share: 0.5}}
# Settling binds here, so the robust plan is the multi-model one (the back-off reached 0.89 of
# 128 training plants at best, missing waypoint accuracy at the goal; measured 2026-12-22).
# The robust plan's models keep their tip within half the check's tolerance at the goal, where the
# check judges accuracy and ringing from the arrival on (measured at 40 intervals, drive margin 0.9,
# 64 unseen plants: 0.5665 s and 62/64 pass; with the default share of 1, and the four gain rounds
# the planner ran before, 0.4804 s and 56/64).
# The disturbance observer alone removes the static error here: with the default integral action
# (lqr.integral 3e5) the optimal plan's final rest creeps past 1 mm while the integral settles
# (measured: 1.17 mm long_transfer, 1.23 mm point_to_point), and the planner refuses the plan.
simulation: {lqr: {integral: 0.0}}
