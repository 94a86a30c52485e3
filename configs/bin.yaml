# An open bin on the table around the pick point of configs/bin_picking.yaml: 0.02 m walls,
# 0.21 m tall (0.16 m above the pick point), inner size 0.30 m (x) by 0.22 m (y).
- name: bin near wall
  box: {size: [0.02, 0.26, 0.21]}
  position: [0.31, -0.25, 0.105]
- name: bin far wall
  box: {size: [0.02, 0.26, 0.21]}
  position: [0.63, -0.25, 0.105]
- name: bin left wall
  box: {size: [0.34, 0.02, 0.21]}
  position: [0.47, -0.37, 0.105]
- name: bin right wall
  box: {size: [0.34, 0.02, 0.21]}
  position: [0.47, -0.13, 0.105]
