<?xml version="1.0"?>
<robot name="katana_like_arm">
  <link name="katana_base">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="katana_pan_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.035" rpy="0.0 0.0 -1.570796326794897"/><geometry><capsule radius="0.048" length="0.07"/></geometry><material name="katana_pan_link_0"><color rgba="0.36 0.41 0.5 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0 -0.035" rpy="0.0 0.0 -1.570796326794897"/><geometry><capsule radius="0.048" length="0.07"/></geometry></collision>
  </link>
  <link name="katana_upper_arm">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.095 0.0 0.0" rpy="-1.570796326794897 0.0 -1.570796326794897"/><geometry><capsule radius="0.033" length="0.19"/></geometry><material name="katana_upper_arm_0"><color rgba="0.36 0.41 0.5 1.0"/></material></visual>
    <collision><origin xyz="0.095 0.0 0.0" rpy="-1.570796326794897 0.0 -1.570796326794897"/><geometry><capsule radius="0.033" length="0.19"/></geometry></collision>
  </link>
  <link name="katana_forearm">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0695 0.0 0.0" rpy="-1.570796326794897 0.0 -1.570796326794897"/><geometry><capsule radius="0.03" length="0.139"/></geometry><material name="katana_forearm_0"><color rgba="0.36 0.41 0.5 1.0"/></material></visual>
    <collision><origin xyz="0.0695 0.0 0.0" rpy="-1.570796326794897 0.0 -1.570796326794897"/><geometry><capsule radius="0.03" length="0.139"/></geometry></collision>
  </link>
  <link name="katana_wrist_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.07365 0.0 0.0" rpy="1.570796326794897 0.0 1.570796326794897"/><geometry><capsule radius="0.027" length="0.1473"/></geometry><material name="katana_wrist_link_0"><color rgba="0.36 0.41 0.5 1.0"/></material></visual>
    <collision><origin xyz="0.07365 0.0 0.0" rpy="1.570796326794897 0.0 1.570796326794897"/><geometry><capsule radius="0.027" length="0.1473"/></geometry></collision>
  </link>
  <link name="katana_gripper">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.06925 0.0 0.0" rpy="-1.570796326794897 0.0 -1.570796326794897"/><geometry><capsule radius="0.024" length="0.0785"/></geometry><material name="katana_gripper_0"><color rgba="0.18 0.2 0.24 1.0"/></material></visual>
    <collision><origin xyz="0.06925 0.0 0.0" rpy="-1.570796326794897 0.0 -1.570796326794897"/><geometry><capsule radius="0.024" length="0.0785"/></geometry></collision>
    <visual><origin xyz="0.1085 0.0 0.0" rpy="0.0 1.570796326794897 0.0"/><geometry><box size="0.03 0.056 0.012"/></geometry><material name="katana_gripper_1"><color rgba="0.18 0.2 0.24 1.0"/></material></visual>
    <collision><origin xyz="0.1085 0.0 0.0" rpy="0.0 1.570796326794897 0.0"/><geometry><box size="0.03 0.056 0.012"/></geometry></collision>
    <visual><origin xyz="0.1185 -0.023 0.0" rpy="0.0 1.570796326794897 0.0"/><geometry><box size="0.014 0.006 0.03"/></geometry><material name="katana_gripper_2"><color rgba="0.18 0.2 0.24 1.0"/></material></visual>
    <collision><origin xyz="0.1185 -0.023 0.0" rpy="0.0 1.570796326794897 0.0"/><geometry><box size="0.014 0.006 0.03"/></geometry></collision>
    <visual><origin xyz="0.1185 0.023 0.0" rpy="0.0 1.570796326794897 0.0"/><geometry><box size="0.014 0.006 0.03"/></geometry><material name="katana_gripper_3"><color rgba="0.18 0.2 0.24 1.0"/></material></visual>
    <collision><origin xyz="0.1185 0.023 0.0" rpy="0.0 1.570796326794897 0.0"/><geometry><box size="0.014 0.006 0.03"/></geometry></collision>
  </link>
  <link name="katana_tool">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="red_block">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/><geometry><box size="0.04 0.04 0.04"/></geometry><material name="red_block_0"><color rgba="0.85 0.05 0.05 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/><geometry><box size="0.04 0.04 0.04"/></geometry></collision>
  </link>
  <joint name="katana_m1" type="revolute">
    <parent link="katana_base"/><child link="katana_pan_link"/>
    <origin xyz="0.0 0.0 0.2015" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.025528" upper="2.891097" effort="10" velocity="10"/>
  </joint>
  <joint name="katana_m2" type="revolute">
    <parent link="katana_pan_link"/><child link="katana_upper_arm"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.570796326794897 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.135228" upper="2.168572" effort="10" velocity="10"/>
  </joint>
  <joint name="katana_m3" type="revolute">
    <parent link="katana_upper_arm"/><child link="katana_forearm"/>
    <origin xyz="0.19 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.221804" upper="2.054223" effort="10" velocity="10"/>
  </joint>
  <joint name="katana_m4" type="revolute">
    <parent link="katana_forearm"/><child link="katana_wrist_link"/>
    <origin xyz="0.139 0.0 0.0" rpy="3.141592653589793 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.033309" upper="1.876133" effort="10" velocity="10"/>
  </joint>
  <joint name="katana_m5" type="revolute">
    <parent link="katana_wrist_link"/><child link="katana_gripper"/>
    <origin xyz="0.1473 0.0 0.0" rpy="1.570796326794897 0.0 -1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.99324" upper="2.870985" effort="10" velocity="10"/>
  </joint>
  <joint name="katana_tool_joint" type="fixed">
    <parent link="katana_gripper"/><child link="katana_tool"/>
    <origin xyz="0.1505 0.0 0.0" rpy="0.0 1.570796326794897 0.0"/>
  </joint>
  <joint name="red_block_joint" type="fixed">
    <parent link="katana_tool"/><child link="red_block"/>
    <origin xyz="0.0 0.0 -0.01" rpy="0.0 0.0 0.0"/>
  </joint>
</robot>
