# BioRob X4: 4-DoF cable-driven series-elastic arm (Lens et al., "Dynamic Modeling of the 4 DoF
# BioRob Series Elastic Robot Arm for Simulation and Control").
#
# Sources, per group:
#   [paper]     a fact stated in the paper (total mass 4 kg, stiffness 4-20 Nm/rad, reductions
#               100-150, motor torque <= 10 Nm joint side, motor 4 on link 2 with a deflection
#               pulley at joint 3, motors near the shoulder).
#   [reference] reference values consistent with the paper: no public source gives the BioRob's
#               DH table, masses or motor data (the paper's Fig. 2 table is lost). Replace them
#               with identified values for a real arm.
# Units: SI, radians. Inertias about the link COM in the joint frame (z = joint axis,
# x along the link). Link masses include the motors the link carries.
name: BioRob X4 (reference parameters)
source: BioRob paper (../shared/paper) and DESIGN.md §3 reference values
gravity: [0.0, 0.0, -9.81]
default_payload: 0.5            # [reference] kg at the gripper tip; published payload up to 2 kg

motor:                          # [reference] same DC motor on all joints, motor side (eq 3-4)
  resistance: 2.0               # R_a [Ohm]
  torque_constant: 0.0276       # k_t [Nm/A]
  speed_constant: 0.0276        # k_v [V s/rad]
  rotor_inertia: 1.2e-6         # [kg m^2]
  rotor_friction: 1.0e-6        # d_m [Nms/rad]
  max_speed: 733.0              # [rad/s] (7000 rpm), below the 870 rad/s no-load speed at 24 V

drive:
  supply_voltage: 24.0          # [reference] V
  max_current: 4.0              # [reference] A
  max_torque: 10.0              # [paper] joint-side motor torque limit, Nm

couplings:                      # [paper] motor 4 sits on link 2; its cable runs over a
  - joint: 4                    # deflection pulley at joint 3 (eqs 1-2)
    over_joint: 3
    deflection_pulley_radius: 0.012   # r_d3 [m]  [reference]
    joint_pulley_radius: 0.018        # r_4  [m]  [reference]

joints:
  - name: base_yaw
    dh: {a: 0.0, alpha: 1.5707963267948966, d: 0.30}     # [reference]
    limits: {lower: -2.9, upper: 2.9}
    # cylinder r = 0.05 m, h = 0.30 m about the joint axis, COM at half height;
    # 1.10 kg includes motors 2 and 3 [paper: motors near the shoulder]
    link: {mass: 1.10, com: [0.0, 0.0, 0.15], inertia: [0.0089375, 0.0089375, 0.001375]}
    friction: 0.02              # D [Nms/rad]
    spring: {k1: 20.0, k3: 40.0}                         # [paper: 4-20 Nm/rad] Nm/rad, Nm/rad^3
    max_deflection: 0.6
    gear: {ratio: 150, inertia: 0.002, friction: 0.05}   # [paper: 100-150] joint-side I_g, d_g
    collision: 0.05          # [reference] m, capsule radius: the base column

  - name: shoulder_pitch
    dh: {a: 0.31, alpha: 0.0, d: 0.0}
    limits: {lower: -0.2, upper: 3.3}
    # rod m a^2/12 * diag(0.1, 1, 1), COM 0.10 m from the axis; 0.90 kg includes motor 4
    link: {mass: 0.90, com: [0.10, 0.0, 0.0], inertia: [0.00072075, 0.0072075, 0.0072075]}
    friction: 0.02
    spring: {k1: 20.0, k3: 40.0}
    max_deflection: 0.6
    gear: {ratio: 150, inertia: 0.002, friction: 0.05}
    collision: 0.04          # [reference] m, capsule radius: upper arm, motor 4 on it

  - name: elbow_pitch
    dh: {a: 0.31, alpha: 0.0, d: 0.0}
    limits: {lower: -2.6, upper: 2.6}
    link: {mass: 0.35, com: [0.15, 0.0, 0.0], inertia: [0.00028029167, 0.0028029167, 0.0028029167]}
    friction: 0.02
    spring: {k1: 10.0, k3: 20.0}
    max_deflection: 0.6
    gear: {ratio: 120, inertia: 0.002, friction: 0.05}
    collision: 0.035          # [reference] m, capsule radius: forearm

  - name: wrist_pitch
    dh: {a: 0.16, alpha: 0.0, d: 0.0}
    limits: {lower: -2.0, upper: 2.0}
    link: {mass: 0.30, com: [0.08, 0.0, 0.0], inertia: [0.000064, 0.00064, 0.00064]}   # incl. gripper
    friction: 0.02
    spring: {k1: 4.0, k3: 8.0}   # [paper: joint 4 spring, Fig. 6; 4 Nm/rad is the paper's low end]
    max_deflection: 0.6
    gear: {ratio: 100, inertia: 0.002, friction: 0.05}
    collision: 0.025          # [reference] m, capsule radius: wrist and gripper, to the tip
