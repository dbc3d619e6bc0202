<?xml version="1.0"?>
<!-- A vertical disk rolling without slipping on the plane z = 0. Configuration
     q = (x, y, phi, psi): (x, y) the point below the disk centre, phi the heading (rotation
     about the vertical), psi the roll angle about the axle (the wheel link's y axis). The
     wheel centre sits at height r = 0.5 (the `wheel` link origin); mass m = 1, inertia
     m r^2 / 2 about the axle and m r^2 / 4 about a diameter. geomech.models.rolling_disk(m, r)
     loads this file and sets m and r. -->
<robot name="rolling_disk">
  <link name="world"/>
  <link name="carriage_x"/>
  <link name="carriage_y"/>
  <link name="fork">
    <visual name="fork">
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><box size="0.5 0.04 0.04"/></geometry>
      <material name="fork_grey"><color rgba="0.4 0.4 0.4 1.0"/></material>
    </visual>
  </link>
  <link name="wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0625" ixy="0" ixz="0" iyy="0.125" iyz="0" izz="0.0625"/>
    </inertial>
    <visual name="tyre">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.5" length="0.08"/></geometry>
      <material name="tyre_green"><color rgba="0.20 0.70 0.35 1.0"/></material>
    </visual>
    <visual name="spoke">
      <origin xyz="0.22 0 0" rpy="0 0 0"/>
      <geometry><box size="0.44 0.1 0.06"/></geometry>
      <material name="spoke_orange"><color rgba="0.95 0.55 0.10 1.0"/></material>
    </visual>
  </link>
  <joint name="x" type="prismatic">
    <parent link="world"/><child link="carriage_x"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1000" upper="1000" effort="100" velocity="100"/>
  </joint>
  <joint name="y" type="prismatic">
    <parent link="carriage_x"/><child link="carriage_y"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1000" upper="1000" effort="100" velocity="100"/>
  </joint>
  <joint name="heading" type="revolute">
    <parent link="carriage_y"/><child link="fork"/>
    <axis xyz="0 0 1"/>
    <limit lower="-10000" upper="10000" effort="100" velocity="100"/>
  </joint>
  <joint name="roll" type="revolute">
    <parent link="fork"/><child link="wheel"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-10000" upper="10000" effort="100" velocity="100"/>
  </joint>
</robot>
