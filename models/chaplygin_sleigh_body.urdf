<?xml version="1.0"?>
<!-- The Chaplygin sleigh as a single rigid body, to be loaded with a planar root joint
     (geomech.models.chaplygin_sleigh(root="planar"); Pinocchio: buildModelFromUrdf(path,
     JointModelPlanar())): q = (x, y, cos th, sin th) of the blade point, v = (vx, vy, w) in the
     body frame. The blade (knife edge) sits at the body origin; the centre of mass at distance a
     ahead of it along x (set by the builder, here a = 0). Same bodies and visuals as
     chaplygin_sleigh.urdf. -->
<robot name="chaplygin_sleigh">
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
  <joint name="blade_joint" type="fixed">
    <parent link="body"/><child link="blade"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
