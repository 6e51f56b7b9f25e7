<?xml version="1.0"?>
<!-- The planar 3-DOF arm of the KDGC paper, Table 1. See README.md. -->
<robot name="planar3">
  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
  <link name="base_link">
    <visual><geometry><cylinder radius="0.04" length="0.05"/></geometry><material name="grey"/></visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0.0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="1000" velocity="20"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/><mass value="20.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.15" iyz="0" izz="0.15"/>
    </inertial>
    <visual><origin xyz="0.15 0 0" rpy="0 0 0"/><geometry><box size="0.3 0.03 0.03"/></geometry>
      <material name="c1"><color rgba="0.20 0.45 0.75 1"/></material></visual>
    <visual><geometry><cylinder radius="0.025" length="0.04"/></geometry><material name="grey"/></visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="1000" velocity="20"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.125 0 0" rpy="0 0 0"/><mass value="10.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0521" iyz="0" izz="0.0521"/>
    </inertial>
    <visual><origin xyz="0.125 0 0" rpy="0 0 0"/><geometry><box size="0.25 0.03 0.03"/></geometry>
      <material name="c2"><color rgba="0.85 0.50 0.15 1"/></material></visual>
    <visual><geometry><cylinder radius="0.025" length="0.04"/></geometry><material name="grey"/></visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="1000" velocity="20"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="10.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0333" iyz="0" izz="0.0333"/>
    </inertial>
    <visual><origin xyz="0.1 0 0" rpy="0 0 0"/><geometry><box size="0.2 0.03 0.03"/></geometry>
      <material name="c3"><color rgba="0.30 0.65 0.30 1"/></material></visual>
    <visual><geometry><cylinder radius="0.025" length="0.04"/></geometry><material name="grey"/></visual>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="link3"/><child link="tip"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip">
    <visual><geometry><sphere radius="0.015"/></geometry><material name="grey"/></visual>
  </link>
</robot>
