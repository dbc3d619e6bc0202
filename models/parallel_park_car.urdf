<?xml version="1.0"?>
<!-- The car of opty's parallel-parking example (its gallery's plot_parallel_park.py), as a URDF:
     a body of 1200 kg with yaw inertia 1300 kg m^2 about its centre (a 3 m x 2 m box), a
     knife-edge rear axle 1.5 m behind the centre, and a steered knife-edge front wheel of
     200 kg (yaw inertia 1300/32 kg m^2) 1.5 m ahead of it. Steering within +-45 deg, steering
     torque within 50 N m (the joint's effort). The base frame "body" sits at the centre; give it
     a planar root joint (root_joint="planar"). The propulsion force (at most 300 N) acts at the
     frame "rear_axle" along the body: gm.FrameForce("rear_axle", "x", limit=300). -->
<robot name="parallel_park_car">
  <link name="body">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1200.0"/>
      <inertia ixx="625.0" ixy="0" ixz="0" iyy="1125.0" iyz="0" izz="1300.0"/>
    </inertial>
    <visual name="chassis">
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <geometry><box size="3.0 2.0 0.6"/></geometry>
      <material name="body_blue"><color rgba="0.20 0.45 0.80 1.0"/></material>
    </visual>
  </link>
  <link name="rear_axle">
    <visual name="rear_tyres">
      <origin xyz="0 0 0.3" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.3" length="1.8"/></geometry>
      <material name="tyre_dark"><color rgba="0.15 0.15 0.15 1.0"/></material>
    </visual>
  </link>
  <link name="front_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="200.0"/>
      <inertia ixx="20.3125" ixy="0" ixz="0" iyy="20.3125" iyz="0" izz="40.625"/>
    </inertial>
    <visual name="front_tyre">
      <origin xyz="0 0 0.3" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.3" length="0.3"/></geometry>
      <material name="tyre_dark"><color rgba="0.15 0.15 0.15 1.0"/></material>
    </visual>
  </link>
  <joint name="rear_axle_joint" type="fixed">
    <parent link="body"/><child link="rear_axle"/>
    <origin xyz="-1.5 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="steer" type="revolute">
    <parent link="body"/><child link="front_wheel"/>
    <origin xyz="1.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7853981633974483" upper="0.7853981633974483" effort="50.0" velocity="1.0"/>
  </joint>
</robot>
