# Planar SEA-3: a 3-DoF planar series-elastic arm, the toolkit's second robot. Its rigid chain
# (joint frames, link inertias, joint limits, damping) is the URDF; the elastic parts are here,
# matched to the URDF joints by name (listed base to tip); the links' collision capsules cover the
# URDF's collision elements. Units: SI, radians, joint side.
# Illustrative parameters of a small desktop SEA arm, not a measured robot.
name: Planar SEA-3
source: biorob-ocp example (URDF + elastic YAML)
urdf: planar_sea3.urdf
tip_link: gripper
gravity: [0.0, 0.0, -9.81]
default_payload: 0.2

motor:                          # one DC motor type on all joints, motor side (eq 3-4)
  resistance: 2.0
  torque_constant: 0.0276
  speed_constant: 0.0276
  rotor_inertia: 1.2e-6
  rotor_friction: 1.0e-6
  max_speed: 733.0

drive: {supply_voltage: 24.0, max_current: 4.0, max_torque: 10.0}

joints:
  - name: shoulder
    spring: {k1: 15.0, k3: 30.0}
    max_deflection: 0.6
    gear: {ratio: 120, inertia: 0.002, friction: 0.05}
  - name: elbow
    spring: {k1: 8.0, k3: 16.0}
    max_deflection: 0.6
    gear: {ratio: 100, inertia: 0.002, friction: 0.05}
  - name: wrist
    spring: {k1: 4.0, k3: 8.0}
    max_deflection: 0.6
    gear: {ratio: 80, inertia: 0.002, friction: 0.05}
