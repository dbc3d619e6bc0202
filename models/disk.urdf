<?xml version="1.0"?>
<!-- A thin uniform disk, the only link: load it with a free-flyer root joint (SE(3)) and a
     gm.RollingWheel("disk", axle="y", ground_contact=True), so that it rolls and tilts on the
     ground plane z = 0. Its axle is the link's y axis; mass m = 1, radius r = 0.5: inertia
     m r^2 / 2 about the axle and m r^2 / 4 about a diameter (the collision cylinder gives the
     wheel radius). -->
<robot name="disk">
  <link name="disk">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0625" ixy="0" ixz="0" iyy="0.125" iyz="0" izz="0.0625"/>
    </inertial>
    <visual name="rim">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.5" length="0.02"/></geometry>
      <material name="disk_gold"><color rgba="0.85 0.65 0.15 1.0"/></material>
    </visual>
    <visual name="mark">
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <geometry><box size="0.44 0.03 0.06"/></geometry>
      <material name="mark_blue"><color rgba="0.15 0.35 0.85 1.0"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.5" length="0.02"/></geometry>
    </collision>
  </link>
</robot>
