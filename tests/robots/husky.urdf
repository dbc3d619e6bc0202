<?xml version="1.0"?>
<!-- Test model with the layout of Clearpath's Husky (husky_description, xacro expanded): the
     footprint, the base (COLLADA mesh over two collision boxes), the top plate, bumpers and user
     rail (COLLADA meshes only), four wheels on continuous joints (skid steer), IMU and top-chassis
     frames. Written for geomech's tests; the mesh package is deliberately not installed. -->
<robot name="husky">
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://husky_description/meshes/base_link.dae"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.061875" rpy="0 0 0"/>
      <geometry><box size="0.9874 0.5709 0.12375"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.175625" rpy="0 0 0"/>
      <geometry><box size="0.78992 0.5709 0.10375"/></geometry>
    </collision>
  </link>
  <link name="base_footprint"/>
  <joint name="base_footprint_joint" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="base_link"/><child link="base_footprint"/>
  </joint>
  <link name="inertial_link">
    <inertial>
      <mass value="46.034"/>
      <origin xyz="-0.00065 -0.085 0.062"/>
      <inertia ixx="0.6022" ixy="-0.02364" ixz="-0.1197" iyy="1.7386" iyz="-0.001544" izz="2.0296"/>
    </inertial>
  </link>
  <joint name="inertial_joint" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="base_link"/><child link="inertial_link"/>
  </joint>

  <link name="front_left_wheel_link">
    <inertial>
      <mass value="2.637"/>
      <inertia ixx="0.02467" ixy="0" ixz="0" iyy="0.04411" iyz="0" izz="0.02467"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://husky_description/meshes/wheel.dae"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder length="0.1143" radius="0.1651"/></geometry>
    </collision>
  </link>
  <joint name="front_left_wheel" type="continuous">
    <parent link="base_link"/><child link="front_left_wheel_link"/>
    <origin xyz="0.256 0.2854 0.03282" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="front_right_wheel_link">
    <inertial>
      <mass value="2.637"/>
      <inertia ixx="0.02467" ixy="0" ixz="0" iyy="0.04411" iyz="0" izz="0.02467"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://husky_description/meshes/wheel.dae"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder length="0.1143" radius="0.1651"/></geometry>
    </collision>
  </link>
  <joint name="front_right_wheel" type="continuous">
    <parent link="base_link"/><child link="front_right_wheel_link"/>
    <origin xyz="0.256 -0.2854 0.03282" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="rear_left_wheel_link">
    <inertial>
      <mass value="2.637"/>
      <inertia ixx="0.02467" ixy="0" ixz="0" iyy="0.04411" iyz="0" izz="0.02467"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://husky_description/meshes/wheel.dae"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder length="0.1143" radius="0.1651"/></geometry>
    </collision>
  </link>
  <joint name="rear_left_wheel" type="continuous">
    <parent link="base_link"/><child link="rear_left_wheel_link"/>
    <origin xyz="-0.256 0.2854 0.03282" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="rear_right_wheel_link">
    <inertial>
      <mass value="2.637"/>
      <inertia ixx="0.02467" ixy="0" ixz="0" iyy="0.04411" iyz="0" izz="0.02467"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://husky_description/meshes/wheel.dae"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder length="0.1143" radius="0.1651"/></geometry>
    </collision>
  </link>
  <joint name="rear_right_wheel" type="continuous">
    <parent link="base_link"/><child link="rear_right_wheel_link"/>
    <origin xyz="-0.256 -0.2854 0.03282" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="top_plate_link">
    <visual>
      <geometry><mesh filename="package://husky_description/meshes/top_plate.dae"/></geometry>
    </visual>
  </link>
  <joint name="top_plate_link_joint" type="fixed">
    <parent link="base_link"/><child link="top_plate_link"/>
    <origin xyz="0.0812 0 0.245" rpy="0 0 0"/>
  </joint>

  <link name="front_bumper_link">
    <visual>
      <geometry><mesh filename="package://husky_description/meshes/bumper.dae"/></geometry>
    </visual>
  </link>
  <joint name="front_bumper_link_joint" type="fixed">
    <parent link="base_link"/><child link="front_bumper_link"/>
    <origin xyz="0.48 0 0.091" rpy="0 0 0"/>
  </joint>

  <link name="rear_bumper_link">
    <visual>
      <geometry><mesh filename="package://husky_description/meshes/bumper.dae"/></geometry>
    </visual>
  </link>
  <joint name="rear_bumper_link_joint" type="fixed">
    <parent link="base_link"/><child link="rear_bumper_link"/>
    <origin xyz="-0.48 0 0.091" rpy="0 0 3.14159"/>
  </joint>

  <link name="user_rail_link">
    <visual>
      <geometry><mesh filename="package://husky_description/meshes/user_rail.dae"/></geometry>
    </visual>
  </link>
  <joint name="user_rail_link_joint" type="fixed">
    <parent link="base_link"/><child link="user_rail_link"/>
    <origin xyz="0.272 0 0.245" rpy="0 0 0"/>
  </joint>
  <link name="top_chassis_link"/>
  <joint name="top_chassis_joint" type="fixed">
    <parent link="base_link"/><child link="top_chassis_link"/>
  </joint>
  <link name="imu_link"/>
  <joint name="imu_joint" type="fixed">
    <parent link="base_link"/><child link="imu_link"/>
  </joint>
</robot>
