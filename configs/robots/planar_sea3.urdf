<?xml version="1.0"?>
<!-- A 3-DoF planar series-elastic arm: the second robot of biorob-ocp, written by hand as URDF.
     The arm moves in the x-z plane (joint axes along -y, positive angles lift the arm).
     Links are aluminium tubes with the motors of the joints they carry; the springs, gears
     and motors are in planar_sea3.yaml, matched to these joints by name. -->
<robot name="planar_sea3">
  <material name="tube"><color rgba="0.55 0.6 0.7 1"/></material>
  <material name="gripper"><color rgba="0.9 0.45 0.1 1"/></material>

  <link name="world"/>
  <link name="pedestal">
    <visual><origin xyz="0 0 0.125"/><geometry><cylinder radius="0.04" length="0.25"/></geometry>
      <material name="tube"/></visual>
  </link>
  <joint name="mount" type="fixed">
    <parent link="world"/><child link="pedestal"/><origin xyz="0 0 0"/>
  </joint>

  <link name="upper_arm">
    <!-- 0.8 kg: tube 0.30 m with the elbow and wrist motors, com 0.12 m out -->
    <inertial><origin xyz="0.12 0 0"/><mass value="0.8"/>
      <inertia ixx="0.0006" iyy="0.0072" izz="0.0072" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.02" length="0.30"/></geometry><material name="tube"/></visual>
    <!-- the tube with the motors on it: a cylinder of 0.03 m about the link -->
    <collision><origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.30"/></geometry></collision>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="pedestal"/><child link="upper_arm"/>
    <origin xyz="0 0 0.25"/><axis xyz="0 -1 0"/>
    <limit lower="-0.3" upper="2.8" effort="10" velocity="5"/>
    <dynamics damping="0.02"/>
  </joint>

  <link name="forearm">
    <inertial><origin xyz="0.11 0 0"/><mass value="0.45"/>
      <inertia ixx="0.0003" iyy="0.0026" izz="0.0026" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.018" length="0.25"/></geometry><material name="tube"/></visual>
    <collision><origin xyz="0.125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.25"/></geometry></collision>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0.30 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-2.6" upper="2.6" effort="10" velocity="5"/>
    <dynamics damping="0.02"/>
  </joint>

  <link name="hand">
    <inertial><origin xyz="0.05 0 0"/><mass value="0.2"/>
      <inertia ixx="0.00005" iyy="0.0002" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.05 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.015" length="0.10"/></geometry><material name="tube"/></visual>
    <collision><origin xyz="0.05 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.015" length="0.10"/></geometry></collision>
  </link>
  <joint name="wrist" type="revolute">
    <parent link="forearm"/><child link="hand"/>
    <origin xyz="0.25 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-2.6" upper="2.6" effort="10" velocity="5"/>
    <dynamics damping="0.02"/>
  </joint>

  <link name="gripper">
    <visual><geometry><sphere radius="0.02"/></geometry><material name="gripper"/></visual>
    <collision><geometry><sphere radius="0.02"/></geometry></collision>
  </link>
  <joint name="gripper_mount" type="fixed">
    <parent link="hand"/><child link="gripper"/><origin xyz="0.10 0 0"/>
  </joint>
</robot>
