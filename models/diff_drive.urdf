<?xml version="1.0"?>
<!-- A two-wheel differential-drive cart, written as published robot descriptions are: the
     wheels are `continuous` joints (Pinocchio: RUBY, q = (cos, sin)), the base is a free link,
     to be given a planar root joint (geomech.models.diff_drive(); Pinocchio:
     buildModelFromUrdf(path, JointModelPlanar())). The base frame sits on the ground midway
     between the wheels; wheel radius 0.1 (the collision cylinders), half track 0.2, base mass
     10, wheel mass 1. The builder may change these numbers. -->
<robot name="diff_drive">
  <link name="base_link">
    <inertial>
      <origin xyz="-0.05 0 0.15" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.0833" ixy="0" ixz="0" iyy="0.2167" iyz="0" izz="0.2833"/>
    </inertial>
    <visual name="chassis">
      <origin xyz="-0.05 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.5 0.3 0.1"/></geometry>
      <material name="chassis_orange"><color rgba="0.95 0.55 0.10 1.0"/></material>
    </visual>
    <visual name="front_marker">
      <origin xyz="0.18 0 0.22" rpy="0 0 0"/>
      <geometry><box size="0.06 0.06 0.06"/></geometry>
      <material name="marker_blue"><color rgba="0.20 0.45 0.80 1.0"/></material>
    </visual>
  </link>
  <link name="left_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0026" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.0026"/>
    </inertial>
    <visual name="left_tyre">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.1" length="0.04"/></geometry>
      <material name="tyre_dark"><color rgba="0.15 0.15 0.15 1.0"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.1" length="0.04"/></geometry>
    </collision>
  </link>
  <link name="right_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0026" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.0026"/>
    </inertial>
    <visual name="right_tyre">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.1" length="0.04"/></geometry>
      <material name="tyre_dark"><color rgba="0.15 0.15 0.15 1.0"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.1" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="left_wheel_joint" type="continuous">
    <parent link="base_link"/><child link="left_wheel"/>
    <origin xyz="0 0.2 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <joint name="right_wheel_joint" type="continuous">
    <parent link="base_link"/><child link="right_wheel"/>
    <origin xyz="0 -0.2 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
</robot>
