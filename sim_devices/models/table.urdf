<?xml version="1.0"?>
<robot name="table">
  <link name="table">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="-0.6 -0.025 -0.12" rpy="0.0 0.0 0.0"/><geometry><box size="0.8 0.95 0.04"/></geometry><material name="table_0"><color rgba="0.62 0.66 0.62 1.0"/></material></visual>
    <collision><origin xyz="-0.6 -0.025 -0.12" rpy="0.0 0.0 0.0"/><geometry><box size="0.8 0.95 0.04"/></geometry></collision>
    <visual><origin xyz="-0.96 -0.46 -0.37" rpy="0.0 0.0 0.0"/><geometry><box size="0.04 0.04 0.46"/></geometry><material name="table_1"><color rgba="0.62 0.66 0.62 1.0"/></material></visual>
    <collision><origin xyz="-0.96 -0.46 -0.37" rpy="0.0 0.0 0.0"/><geometry><box size="0.04 0.04 0.46"/></geometry></collision>
    <visual><origin xyz="-0.96 0.41 -0.37" rpy="0.0 0.0 0.0"/><geometry><box size="0.04 0.04 0.46"/></geometry><material name="table_2"><color rgba="0.62 0.66 0.62 1.0"/></material></visual>
    <collision><origin xyz="-0.96 0.41 -0.37" rpy="0.0 0.0 0.0"/><geometry><box size="0.04 0.04 0.46"/></geometry></collision>
    <visual><origin xyz="-0.24 -0.46 -0.37" rpy="0.0 0.0 0.0"/><geometry><box size="0.04 0.04 0.46"/></geometry><material name="table_3"><color rgba="0.62 0.66 0.62 1.0"/></material></visual>
    <collision><origin xyz="-0.24 -0.46 -0.37" rpy="0.0 0.0 0.0"/><geometry><box size="0.04 0.04 0.46"/></geometry></collision>
    <visual><origin xyz="-0.24 0.41 -0.37" rpy="0.0 0.0 0.0"/><geometry><box size="0.04 0.04 0.46"/></geometry><material name="table_4"><color rgba="0.62 0.66 0.62 1.0"/></material></visual>
    <collision><origin xyz="-0.24 0.41 -0.37" rpy="0.0 0.0 0.0"/><geometry><box size="0.04 0.04 0.46"/></geometry></collision>
  </link>
</robot>
