<?xml version="1.0"?>
<!-- A noncooperative robot: the same Kobuki-like base as wet_robot.urdf (same frames, wheels,
     casters, masses), blue, with a white heading marker on top instead of an antenna. -->
<robot name="noncooperative">
  <material name="body"><color rgba="0.15 0.35 0.8 1"/></material>
  <material name="tyre"><color rgba="0.05 0.05 0.05 1"/></material>
  <material name="caster"><color rgba="0.7 0.7 0.7 1"/></material>
  <material name="marker"><color rgba="0.95 0.95 0.95 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.027"/>
      <mass value="2.4"/>
      <!-- solid cylinder r = 0.18, h = 0.1: m (3 r^2 + h^2) / 12 and m r^2 / 2 -->
      <inertia ixx="0.02144" ixy="0" ixz="0" iyy="0.02144" iyz="0" izz="0.03888"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.027"/>
      <geometry><cylinder radius="0.18" length="0.1"/></geometry>
      <material name="body"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.027"/>
      <geometry><cylinder radius="0.18" length="0.1"/></geometry>
    </collision>
  </link>

  <link name="left_wheel">
    <inertial>
      <mass value="0.1"/>
      <!-- cylinder r = 0.035, w = 0.02 about its axle (y) -->
      <inertia ixx="3.4e-5" ixy="0" ixz="0" iyy="6.125e-5" iyz="0" izz="3.4e-5"/>
    </inertial>
    <visual>
      <origin rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.035" length="0.02"/></geometry>
      <material name="tyre"/>
    </visual>
    <collision>
      <geometry><sphere radius="0.035"/></geometry>
    </collision>
  </link>
  <joint name="left_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="left_wheel"/>
    <origin xyz="0 0.115 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="right_wheel">
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="3.4e-5" ixy="0" ixz="0" iyy="6.125e-5" iyz="0" izz="3.4e-5"/>
    </inertial>
    <visual>
      <origin rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.035" length="0.02"/></geometry>
      <material name="tyre"/>
    </visual>
    <collision>
      <geometry><sphere radius="0.035"/></geometry>
    </collision>
  </link>
  <joint name="right_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="right_wheel"/>
    <origin xyz="0 -0.115 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <!-- Casters: frictionless spheres (the world sets their friction to zero) touching the floor. -->
  <link name="front_caster">
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="5.8e-7" ixy="0" ixz="0" iyy="5.8e-7" iyz="0" izz="5.8e-7"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.012"/></geometry>
      <material name="caster"/>
    </visual>
    <collision>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
  </link>
  <joint name="front_caster_joint" type="fixed">
    <parent link="base_link"/>
    <child link="front_caster"/>
    <origin xyz="0.13 0 -0.023"/>
  </joint>

  <link name="back_caster">
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="5.8e-7" ixy="0" ixz="0" iyy="5.8e-7" iyz="0" izz="5.8e-7"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.012"/></geometry>
      <material name="caster"/>
    </visual>
    <collision>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
  </link>
  <joint name="back_caster_joint" type="fixed">
    <parent link="base_link"/>
    <child link="back_caster"/>
    <origin xyz="-0.13 0 -0.023"/>
  </joint>

  <!-- A marker on top, pointing along +x (the heading); no antenna. Visual only. -->
  <link name="marker">
    <inertial>
      <mass value="0.05"/>
      <inertia ixx="2.0e-5" ixy="0" ixz="0" iyy="2.0e-5" iyz="0" izz="2.0e-5"/>
    </inertial>
    <visual>
      <geometry><cylinder radius="0.06" length="0.03"/></geometry>
      <material name="marker"/>
    </visual>
    <visual>
      <origin xyz="0.08 0 0"/>
      <geometry><box size="0.1 0.02 0.03"/></geometry>
      <material name="marker"/>
    </visual>
  </link>
  <joint name="marker_joint" type="fixed">
    <parent link="base_link"/>
    <child link="marker"/>
    <origin xyz="0 0 0.092"/>
  </joint>
</robot>
