<?xml version="1.0"?>
<robot name="katana_mount">
  <link name="katana_mount">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 0.06325" rpy="0.0 0.0 -1.570796326794897"/><geometry><capsule radius="0.05" length="0.0265"/></geometry><material name="katana_mount_0"><color rgba="0.18 0.2 0.24 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.06325" rpy="0.0 0.0 -1.570796326794897"/><geometry><capsule radius="0.05" length="0.0265"/></geometry></collision>
    <visual><origin xyz="0.0 0.0 0.025" rpy="0.0 0.0 0.0"/><geometry><box size="0.16 0.16 0.05"/></geometry><material name="katana_mount_1"><color rgba="0.18 0.2 0.24 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.025" rpy="0.0 0.0 0.0"/><geometry><box size="0.16 0.16 0.05"/></geometry></collision>
  </link>
</robot>
