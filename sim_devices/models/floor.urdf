<?xml version="1.0"?>
<robot name="floor">
  <link name="floor">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.61" rpy="0.0 -0.0 0.0"/><geometry><box size="6.0 6.0 0.02"/></geometry><material name="floor_0"><color rgba="0.42 0.44 0.5 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0 -0.61" rpy="0.0 -0.0 0.0"/><geometry><box size="6.0 6.0 0.02"/></geometry></collision>
  </link>
</robot>
