<?xml version="1.0"?>
<!-- Test model with the layout of the MIT racecar (racecar_description, xacro expanded): the
     chassis mesh, two rear wheels on continuous joints, two steering hinges (revolute, limited,
     drawn by their meshes only) each carrying a front wheel, and the lidar and camera frames as
     boxes. Written for geomech's tests; the mesh package is deliberately not installed. -->
<robot name="racecar">
  <material name="black"><color rgba="0.1 0.1 0.1 1"/></material>
  <material name="blue"><color rgba="0.1 0.2 0.8 1"/></material>
  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>

  <link name="base_link"/>
  <joint name="base_to_chassis" type="fixed">
    <parent link="base_link"/><child link="chassis"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
  </joint>
  <link name="chassis">
    <visual>
      <origin xyz="0 0 -0.05" rpy="0 0 -1.5708"/>
      <geometry><mesh filename="package://racecar_description/meshes/chassis.STL"/></geometry>
      <material name="blue"/>
    </visual>
    <inertial>
      <origin xyz="0.1477 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.04"/>
    </inertial>
  </link>

  <joint name="left_rear_wheel_joint" type="continuous">
    <origin xyz="0 0.1 0" rpy="1.5708 0 0"/>
    <parent link="chassis"/><child link="left_rear_wheel"/>
    <axis xyz="0 0 -1"/>
  </joint>
  <link name="left_rear_wheel">
    <visual>
      <geometry><mesh filename="package://racecar_description/meshes/left_rear_wheel.STL"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0225"/>
      <geometry><cylinder length="0.045" radius="0.05"/></geometry>
    </collision>
    <inertial>
      <mass value="0.34"/>
      <inertia ixx="0.00026" ixy="0" ixz="0" iyy="0.00026" iyz="0" izz="0.0004"/>
    </inertial>
  </link>

  <joint name="right_rear_wheel_joint" type="continuous">
    <origin xyz="0 -0.1 0" rpy="1.5708 0 0"/>
    <parent link="chassis"/><child link="right_rear_wheel"/>
    <axis xyz="0 0 -1"/>
  </joint>
  <link name="right_rear_wheel">
    <visual>
      <geometry><mesh filename="package://racecar_description/meshes/right_rear_wheel.STL"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0225"/>
      <geometry><cylinder length="0.045" radius="0.05"/></geometry>
    </collision>
    <inertial>
      <mass value="0.34"/>
      <inertia ixx="0.00026" ixy="0" ixz="0" iyy="0.00026" iyz="0" izz="0.0004"/>
    </inertial>
  </link>

  <joint name="left_steering_hinge_joint" type="revolute">
    <origin xyz="0.325 0.1 0" rpy="0 1.5708 0"/>
    <parent link="chassis"/><child link="left_steering_hinge"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1.0" upper="1.0" effort="10" velocity="100"/>
  </joint>
  <link name="left_steering_hinge">
    <visual>
      <geometry><mesh filename="package://racecar_description/meshes/left_steering_hinge.STL"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="4e-6" ixy="0" ixz="0" iyy="4e-6" iyz="0" izz="4e-6"/>
    </inertial>
  </link>

  <joint name="right_steering_hinge_joint" type="revolute">
    <origin xyz="0.325 -0.1 0" rpy="0 1.5708 0"/>
    <parent link="chassis"/><child link="right_steering_hinge"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1.0" upper="1.0" effort="10" velocity="100"/>
  </joint>
  <link name="right_steering_hinge">
    <visual>
      <geometry><mesh filename="package://racecar_description/meshes/right_steering_hinge.STL"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="4e-6" ixy="0" ixz="0" iyy="4e-6" iyz="0" izz="4e-6"/>
    </inertial>
  </link>

  <joint name="left_front_wheel_joint" type="continuous">
    <origin xyz="0 0 0" rpy="1.5708 0 0"/>
    <parent link="left_steering_hinge"/><child link="left_front_wheel"/>
    <axis xyz="0 0 -1"/>
  </joint>
  <link name="left_front_wheel">
    <visual>
      <geometry><mesh filename="package://racecar_description/meshes/left_front_wheel.STL"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0225"/>
      <geometry><cylinder length="0.045" radius="0.05"/></geometry>
    </collision>
    <inertial>
      <mass value="0.34"/>
      <inertia ixx="0.00026" ixy="0" ixz="0" iyy="0.00026" iyz="0" izz="0.0004"/>
    </inertial>
  </link>

  <joint name="right_front_wheel_joint" type="continuous">
    <origin xyz="0 0 0" rpy="1.5708 0 0"/>
    <parent link="right_steering_hinge"/><child link="right_front_wheel"/>
    <axis xyz="0 0 -1"/>
  </joint>
  <link name="right_front_wheel">
    <visual>
      <geometry><mesh filename="package://racecar_description/meshes/right_front_wheel.STL"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0225"/>
      <geometry><cylinder length="0.045" radius="0.05"/></geometry>
    </collision>
    <inertial>
      <mass value="0.34"/>
      <inertia ixx="0.00026" ixy="0" ixz="0" iyy="0.00026" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <joint name="hokuyo_joint" type="fixed">
    <origin xyz="0.265 0 0.075" rpy="0 0 0"/>
    <parent link="chassis"/><child link="laser"/>
  </joint>
  <link name="laser">
    <visual>
      <geometry><box size="0.05 0.05 0.07"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <geometry><box size="0.05 0.05 0.07"/></geometry>
    </collision>
  </link>
  <joint name="zed_camera_joint" type="fixed">
    <origin xyz="0.39 0 0.04" rpy="0 0 0"/>
    <parent link="chassis"/><child link="camera_link"/>
  </joint>
  <link name="camera_link">
    <collision>
      <geometry><box size="0.033 0.175 0.030"/></geometry>
    </collision>
  </link>
</robot>
