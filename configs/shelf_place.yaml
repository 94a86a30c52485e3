# Place under a shelf board: the board spans the place point's side of the cell above it, the
# forearm reaches in under it; a post holds the board up.
robot: robots/biorob_x4.yaml
payload_kg: 0.5
table_height: 0.0
home: [0.0, 1.2, -1.6, -1.0]
pick:  {position: [0.45, -0.25, 0.05], pitch: -1.5707963267948966}
place: {position: [0.45, 0.25, 0.05], pitch: -1.5707963267948966}
approach_height: 0.08
dwell: {pick: 0.6, place: 0.6}
scene:
  - name: shelf board
    box: {size: [0.30, 0.30, 0.02]}
    position: [0.56, 0.28, 0.42]
  - name: shelf post
    cylinder: {radius: 0.02, length: 0.41}
    position: [0.72, 0.40, 0.205]
# two RK4 steps per shooting interval, seeded by TOPPRA's plan at 0.9 of its speed: at one step
# (or from Ruckig's slower plan, or from TOPPRA's at full speed on the rope-shortcut path) IPOPT
# can end in a slow local optimum under the board whose long intervals the re-integration guard
# refuses (0.2-0.73 rad off, measured 2026-12-22)
optimal: {substeps: 2, initial_guess: toppra}
retiming: {speed_scale: 0.9}
