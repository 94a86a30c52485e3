# Pick from inside an open bin whose walls rise 0.16 m above the pick point, place on the table:
# the gripper goes down into the bin on a straight line from above its walls.
robot: robots/biorob_x4.yaml
payload_kg: 0.3
table_height: 0.0
home: [0.0, 1.2, -1.6, -1.0]
pick:  {position: [0.47, -0.25, 0.05], pitch: -1.5707963267948966}
place: {position: [0.45, 0.25, 0.05], pitch: -1.5707963267948966}
approach_height: 0.25            # above the bin's walls
dwell: {pick: 0.6, place: 0.6}
scene: bin.yaml
