<?xml version="1.0"?>
<!-- The Chaplygin sleigh: a rigid body on the plane with a knife edge (the "blade") at its
     contact point. Configuration q = (x, y, theta): x, y are the position of the contact point,
     theta the heading. The centre of mass sits at distance a ahead of the blade along the body
     x axis (here a = 0); J is the moment of inertia about the centre of mass (URDF inertia is
     about the centre of mass). geomech.models.chaplygin_sleigh(m, J, a) loads this file and
     sets m, J, a. theta is a `revolute` joint with wide limits, not `continuous` (which
     Pinocchio turns into an nq = 2 joint). -->
<robot name="chaplygin_sleigh">
  <link name="world"/>
  <link name="carriage_x"/>
  <link name="carriage_y"/>
  <link name="body">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.5" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="1.0"/>
    </inertial>
    <visual name="hull">
      <origin xyz="0.1 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.6 0.36 0.08"/></geometry>
      <material name="hull_blue"><color rgba="0.20 0.45 0.80 1.0"/></material>
    </visual>
    <visual name="nose">
      <origin xyz="0.4 0 0.1" rpy="0 0 0"/>
      <geometry><box size="0.1 0.1 0.1"/></geometry>
      <material name="nose_yellow"><color rgba="0.95 0.80 0.20 1.0"/></material>
    </visual>
  </link>
  <link name="blade">
    <visual name="blade">
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><box size="0.3 0.02 0.04"/></geometry>
      <material name="blade_red"><color rgba="0.85 0.15 0.15 1.0"/></material>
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
  <joint name="theta" type="revolute">
    <parent link="carriage_y"/><child link="body"/>
    <axis xyz="0 0 1"/>
    <limit lower="-10000" upper="10000" effort="100" velocity="100"/>
  </joint>
  <joint name="blade_joint" type="fixed">
    <parent link="body"/><child link="blade"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
