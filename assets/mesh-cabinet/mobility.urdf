<?xml version="1.0"?>
<robot name="mesh_cabinet">
  <link name="base">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="20"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="textured_objs/base.obj" scale="0.01 0.01 0.01"/></geometry></collision>
  </link>
  <link name="link_door">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://cabinet_meshes/meshes/door.obj"/></geometry></collision>
  </link>
  <joint name="joint_door" type="revolute">
    <origin xyz="0.225 -0.298 0.6" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="link_door"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="1.57" effort="10" velocity="2"/>
    <dynamics damping="0" friction="0.5"/>
  </joint>
  <link name="link_drawer">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1.5"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="textured_objs/drawer.stl"/></geometry></collision>
  </link>
  <joint name="joint_drawer" type="prismatic">
    <origin xyz="0.225 0 0.2" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="link_drawer"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.3" effort="10" velocity="1"/>
    <dynamics damping="0" friction="2"/>
  </joint>
</robot>
