<?xml version="1.0"?>
<!-- An energy harvester: a static cylinder, radius 0.05 m, 0.1 m high, its frame on the floor at
     its centre. Mass 0: PyBullet keeps it fixed. -->
<robot name="harvester">
  <material name="harvester"><color rgba="0.1 0.7 0.2 1"/></material>
  <link name="base_link">
    <inertial>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.05"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
      <material name="harvester"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.05"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
    </collision>
  </link>
</robot>
