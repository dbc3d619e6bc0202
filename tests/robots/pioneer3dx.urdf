<?xml version="1.0"?>
<!-- Test model with the layout of the Pioneer 3-DX description (p2os_urdf): chassis, top plate
     and sonar rings as meshes, wheels under fixed hubcaps, and the rear castor: a swivel turning
     about z carrying a castor wheel. Written for geomech's tests; the mesh package is
     deliberately not installed. -->
<robot name="pioneer3dx">
  <material name="ChassisRed"><color rgba="0.85 0.08 0.05 1.0"/></material>
  <material name="HubcapYellow"><color rgba="1.0 0.81 0.15 1.0"/></material>
  <material name="WheelBlack"><color rgba="0.12 0.12 0.12 1.0"/></material>
  <material name="SonarYellow"><color rgba="0.72 0.6 0.25 1.0"/></material>

  <link name="base_link">
    <visual>
      <origin xyz="-0.045 0 0.148" rpy="0 0 0"/>
      <geometry><mesh filename="package://p2os_urdf/meshes/p3dx_meshes/chassis.stl"/></geometry>
      <material name="ChassisRed"/>
    </visual>
    <collision>
      <origin xyz="-0.045 0 0.145" rpy="0 0 0"/>
      <geometry><box size="0.35 0.25 0.14"/></geometry>
    </collision>
    <inertial>
      <mass value="3.5"/>
      <origin xyz="0 0 0.1"/>
      <inertia ixx="0.047" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.07"/>
    </inertial>
  </link>

  <joint name="base_top_joint" type="fixed">
    <parent link="base_link"/><child link="top_plate"/>
    <origin xyz="-0.045 0 0.234" rpy="0 0 0"/>
  </joint>
  <link name="top_plate">
    <visual>
      <geometry><mesh filename="package://p2os_urdf/meshes/p3dx_meshes/top.stl"/></geometry>
      <material name="black"><color rgba="0.04 0.04 0.04 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.45 0.38 0.01"/></geometry>
    </collision>
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/>
    </inertial>
  </link>

  <joint name="base_front_joint" type="fixed">
    <parent link="base_link"/><child link="front_sonar"/>
    <origin xyz="0.109 0 0.209" rpy="0 0 0"/>
  </joint>
  <link name="front_sonar">
    <visual>
      <geometry><mesh filename="package://p2os_urdf/meshes/p3dx_meshes/front_sonar.stl"/></geometry>
      <material name="SonarYellow"/>
    </visual>
    <inertial>
      <mass value="0.0001"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
  </link>

  <joint name="base_back_joint" type="fixed">
    <parent link="base_link"/><child link="back_sonar"/>
    <origin xyz="-0.148 0 0.209" rpy="0 0 0"/>
  </joint>
  <link name="back_sonar">
    <visual>
      <geometry><mesh filename="package://p2os_urdf/meshes/p3dx_meshes/back_sonar.stl"/></geometry>
      <material name="SonarYellow"/>
    </visual>
    <inertial>
      <mass value="0.0001"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
  </link>

  <!-- rear castor: swivel (about z), then the castor wheel (about y) -->
  <joint name="base_swivel_joint" type="continuous">
    <parent link="base_link"/><child link="swivel"/>
    <origin xyz="-0.185 0 0.055" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="swivel">
    <visual>
      <geometry><mesh filename="package://p2os_urdf/meshes/p3dx_meshes/swivel.stl"/></geometry>
      <material name="swivel_grey"><color rgba="0.5 0.5 0.5 1"/></material>
    </visual>
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="swivel_wheel_joint" type="continuous">
    <parent link="swivel"/><child link="center_wheel"/>
    <origin xyz="-0.026 0 -0.016" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="center_wheel">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://p2os_urdf/meshes/p3dx_meshes/center_wheel.stl"/></geometry>
      <material name="WheelBlack"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder length="0.01" radius="0.0375"/></geometry>
    </collision>
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/>
    </inertial>
  </link>

  <!-- left and right drive wheels, each behind a fixed hubcap -->
  <joint name="base_left_hub_joint" type="fixed">
    <parent link="base_link"/><child link="p3dx_left_hub"/>
    <origin xyz="0 0.15 0.08" rpy="0 0 0"/>
  </joint>
  <link name="p3dx_left_hub">
    <visual>
      <geometry><mesh filename="package://p2os_urdf/meshes/p3dx_meshes/left_hubcap.stl"/></geometry>
      <material name="HubcapYellow"/>
    </visual>
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/>
    </inertial>
  </link>
  <joint name="left_hub_joint" type="continuous">
    <parent link="p3dx_left_hub"/><child link="p3dx_left_wheel"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="p3dx_left_wheel">
    <visual>
      <geometry><mesh filename="package://p2os_urdf/meshes/p3dx_meshes/left_wheel.stl"/></geometry>
      <material name="WheelBlack"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder length="0.05" radius="0.09"/></geometry>
    </collision>
    <inertial>
      <mass value="0.5"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/>
    </inertial>
  </link>

  <joint name="base_right_hub_joint" type="fixed">
    <parent link="base_link"/><child link="p3dx_right_hub"/>
    <origin xyz="0 -0.15 0.08" rpy="0 0 0"/>
  </joint>
  <link name="p3dx_right_hub">
    <visual>
      <geometry><mesh filename="package://p2os_urdf/meshes/p3dx_meshes/right_hubcap.stl"/></geometry>
      <material name="HubcapYellow"/>
    </visual>
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/>
    </inertial>
  </link>
  <joint name="right_hub_joint" type="continuous">
    <parent link="p3dx_right_hub"/><child link="p3dx_right_wheel"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="p3dx_right_wheel">
    <visual>
      <geometry><mesh filename="package://p2os_urdf/meshes/p3dx_meshes/right_wheel.stl"/></geometry>
      <material name="WheelBlack"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder length="0.05" radius="0.09"/></geometry>
    </collision>
    <inertial>
      <mass value="0.5"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/>
    </inertial>
  </link>
</robot>
