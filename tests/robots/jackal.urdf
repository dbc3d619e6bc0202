<?xml version="1.0"?>
<!-- Test model with the layout of Clearpath's Jackal (jackal_description, xacro expanded): an
     empty base_link, the chassis mesh over its collision box, two fenders (meshes only), four
     wheels on continuous joints (skid steer) and the empty mount and sensor frames. Written for
     geomech's tests; the mesh package is deliberately not installed. -->
<robot name="jackal">
  <material name="dark_grey"><color rgba="0.2 0.2 0.2 1.0"/></material>
  <material name="yellow"><color rgba="0.8 0.8 0.0 1.0"/></material>
  <material name="black"><color rgba="0.15 0.15 0.15 1.0"/></material>

  <link name="base_link"/>
  <joint name="base_link_joint" type="fixed">
    <parent link="base_link"/><child link="chassis_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="chassis_link">
    <visual>
      <origin xyz="0 0 0" rpy="1.570795 0 1.570795"/>
      <geometry><mesh filename="package://jackal_description/meshes/jackal-base.stl"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.092" rpy="0 0 0"/>
      <geometry><box size="0.42 0.31 0.184"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.012 0.002 0.067" rpy="0 0 0"/>
      <mass value="16.523"/>
      <inertia ixx="0.3136" ixy="-0.0008" ixz="0.0164" iyy="0.3922" iyz="-0.0009" izz="0.4485"/>
    </inertial>
  </link>

  <link name="front_fender_link">
    <visual>
      <geometry><mesh filename="package://jackal_description/meshes/jackal-fender.stl"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>
  <joint name="front_fender_link_joint" type="fixed">
    <parent link="chassis_link"/><child link="front_fender_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="rear_fender_link">
    <visual>
      <geometry><mesh filename="package://jackal_description/meshes/jackal-fender.stl"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>
  <joint name="rear_fender_link_joint" type="fixed">
    <parent link="chassis_link"/><child link="rear_fender_link"/>
    <origin xyz="0 0 0" rpy="0 0 3.14159"/>
  </joint>

  <link name="front_left_wheel_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://jackal_description/meshes/jackal-wheel.stl"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder length="0.04" radius="0.098"/></geometry>
    </collision>
    <inertial><mass value="0.477"/><inertia ixx="0.0013" ixy="0" ixz="0" iyy="0.0024" iyz="0" izz="0.0013"/></inertial>
  </link>
  <joint name="front_left_wheel_joint" type="continuous">
    <parent link="chassis_link"/><child link="front_left_wheel_link"/>
    <origin xyz="0.131 0.187795 0.0345" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="front_right_wheel_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://jackal_description/meshes/jackal-wheel.stl"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder length="0.04" radius="0.098"/></geometry>
    </collision>
    <inertial><mass value="0.477"/><inertia ixx="0.0013" ixy="0" ixz="0" iyy="0.0024" iyz="0" izz="0.0013"/></inertial>
  </link>
  <joint name="front_right_wheel_joint" type="continuous">
    <parent link="chassis_link"/><child link="front_right_wheel_link"/>
    <origin xyz="0.131 -0.187795 0.0345" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="rear_left_wheel_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://jackal_description/meshes/jackal-wheel.stl"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder length="0.04" radius="0.098"/></geometry>
    </collision>
    <inertial><mass value="0.477"/><inertia ixx="0.0013" ixy="0" ixz="0" iyy="0.0024" iyz="0" izz="0.0013"/></inertial>
  </link>
  <joint name="rear_left_wheel_joint" type="continuous">
    <parent link="chassis_link"/><child link="rear_left_wheel_link"/>
    <origin xyz="-0.131 0.187795 0.0345" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="rear_right_wheel_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://jackal_description/meshes/jackal-wheel.stl"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.570795 0 0"/>
      <geometry><cylinder length="0.04" radius="0.098"/></geometry>
    </collision>
    <inertial><mass value="0.477"/><inertia ixx="0.0013" ixy="0" ixz="0" iyy="0.0024" iyz="0" izz="0.0013"/></inertial>
  </link>
  <joint name="rear_right_wheel_joint" type="continuous">
    <parent link="chassis_link"/><child link="rear_right_wheel_link"/>
    <origin xyz="-0.131 -0.187795 0.0345" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="imu_link"/>
  <joint name="imu_link_joint" type="fixed">
    <parent link="base_link"/><child link="imu_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="navsat_link"/>
  <joint name="navsat_link_joint" type="fixed">
    <parent link="base_link"/><child link="navsat_link"/>
    <origin xyz="-0.180 0.126 0.1815" rpy="0 0 0"/>
  </joint>

  <link name="mid_mount"/>
  <joint name="mid_mount_joint" type="fixed">
    <parent link="chassis_link"/><child link="mid_mount"/>
    <origin xyz="0 0 0.184" rpy="0 0 0"/>
  </joint>

  <link name="front_mount"/>
  <joint name="front_mount_joint" type="fixed">
    <parent link="mid_mount"/><child link="front_mount"/>
    <origin xyz="0.12 0 0" rpy="0 0 0"/>
  </joint>

  <link name="rear_mount"/>
  <joint name="rear_mount_joint" type="fixed">
    <parent link="mid_mount"/><child link="rear_mount"/>
    <origin xyz="-0.12 0 0" rpy="0 0 0"/>
  </joint>
</robot>
