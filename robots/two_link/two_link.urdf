<?xml version="1.0"?>
<!--
  The paper's 2-DOF arm (Mnif, Section V) realised exactly (docs/conventions.md §5).
  Planar arm in the vertical x-z plane; both joint axes along -y, so positive angles lift
  the arm and q = -pi/2 hangs it straight down; gravity -9.8 m/s^2 along z (set in the spec).
  Link 1: length l1 = 1 m, no mass. Link 2: length l2 = 1 m (its tip is the frame "tip"),
  a point mass of 0.8 kg at 0.5 m from the elbow. Then, with a = I1 + m1 lc1^2 + m2 l1^2,
  b = I2 + m2 lc2^2, c = m2 l1 lc2: a0 = 0.8, b0 = 0.2, c0 = 0.4, the paper's nominal model.
-->
<robot name="two_link">
  <link name="base">
    <visual>
      <geometry><box size="0.12 0.12 0.12"/></geometry>
      <material name="grey"><color rgba="0.4 0.4 0.45 1"/></material>
    </visual>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="200" velocity="20"/>
  </joint>
  <link name="link1">
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="1.0"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
    </visual>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="200" velocity="20"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.025" length="1.0"/></geometry>
      <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
      <material name="dark"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
