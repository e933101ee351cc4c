<?xml version="1.0"?>
<robot name="icub_like_upper_body">
  <link name="root">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.02" rpy="0.0 0.0 0.0"/><geometry><box size="0.09 0.15 0.07"/></geometry><material name="root_0"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0 -0.02" rpy="0.0 0.0 0.0"/><geometry><box size="0.09 0.15 0.07"/></geometry></collision>
    <visual><origin xyz="0.03 0.0 -0.32" rpy="3.141592653589793 0.0 1.570796326794897"/><geometry><capsule radius="0.03" length="0.48"/></geometry><material name="root_1"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="0.03 0.0 -0.32" rpy="3.141592653589793 0.0 1.570796326794897"/><geometry><capsule radius="0.03" length="0.48"/></geometry></collision>
  </link>
  <link name="torso_pitch_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.02 0.0 0.0" rpy="0.0 -1.570796326794897 -3.141592653589793"/><geometry><capsule radius="0.045" length="0.04"/></geometry><material name="torso_pitch_link_0"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="0.02 0.0 0.0" rpy="0.0 -1.570796326794897 -3.141592653589793"/><geometry><capsule radius="0.045" length="0.04"/></geometry></collision>
  </link>
  <link name="torso_roll_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="chest">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="-0.0055 0.0 -0.0933" rpy="3.141592653589793 0.0 3.141592653589793"/><geometry><box size="0.1 0.14 0.16"/></geometry><material name="chest_0"><color rgba="0.88 0.88 0.85 1.0"/></material></visual>
    <collision><origin xyz="-0.0055 0.0 -0.0933" rpy="3.141592653589793 0.0 3.141592653589793"/><geometry><box size="0.1 0.14 0.16"/></geometry></collision>
    <visual><origin xyz="0.0 0.0 -0.2083" rpy="3.141592653589793 0.0 -1.570796326794897"/><geometry><capsule radius="0.02" length="0.03"/></geometry><material name="chest_1"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0 -0.2083" rpy="3.141592653589793 0.0 -1.570796326794897"/><geometry><capsule radius="0.02" length="0.03"/></geometry></collision>
  </link>
  <link name="neck_pitch_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="neck_roll_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0055 0.0" rpy="-1.570796326794897 0.0 0.0"/><geometry><capsule radius="0.02" length="0.03"/></geometry><material name="neck_roll_link_0"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0055 0.0" rpy="-1.570796326794897 0.0 0.0"/><geometry><capsule radius="0.02" length="0.03"/></geometry></collision>
  </link>
  <link name="head">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0201 0.0 0.10205" rpy="0.0 0.0 0.0"/><geometry><box size="0.11 0.13 0.13"/></geometry><material name="head_0"><color rgba="0.88 0.88 0.85 1.0"/></material></visual>
    <collision><origin xyz="0.0201 0.0 0.10205" rpy="0.0 0.0 0.0"/><geometry><box size="0.11 0.13 0.13"/></geometry></collision>
  </link>
  <link name="head_center">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="left_eye_tilt_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="left_eye">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 0.0" rpy="3.141592653589793 0.0 1.570796326794896"/><geometry><sphere radius="0.012"/></geometry><material name="left_eye_0"><color rgba="0.95 0.95 0.95 1.0"/></material></visual>
  </link>
  <link name="left_camera">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="right_eye_tilt_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="right_eye">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 0.0" rpy="3.141592653589793 0.0 1.570796326794896"/><geometry><sphere radius="0.012"/></geometry><material name="right_eye_0"><color rgba="0.95 0.95 0.95 1.0"/></material></visual>
  </link>
  <link name="right_camera">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="l_shoulder_pitch_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 0.10774" rpy="-1.570796326794897 0.26179938779915 -1.570796326794897"/><geometry><sphere radius="0.032"/></geometry><material name="l_shoulder_pitch_link_0"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.10774" rpy="-1.570796326794897 0.26179938779915 -1.570796326794897"/><geometry><sphere radius="0.032"/></geometry></collision>
  </link>
  <link name="l_shoulder_roll_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="l_upper_arm">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0075 0.0 0.07614" rpy="0.098186016043406 0.0 1.570796326794897"/><geometry><capsule radius="0.028" length="0.153016987292261"/></geometry><material name="l_upper_arm_0"><color rgba="0.88 0.88 0.85 1.0"/></material></visual>
    <collision><origin xyz="0.0075 0.0 0.07614" rpy="0.098186016043406 0.0 1.570796326794897"/><geometry><capsule radius="0.028" length="0.153016987292261"/></geometry></collision>
  </link>
  <link name="l_forearm_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 0.0" rpy="1.570796326794897 0.0 3.141592653589793"/><geometry><sphere radius="0.027"/></geometry><material name="l_forearm_link_0"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.0" rpy="1.570796326794897 0.0 3.141592653589793"/><geometry><sphere radius="0.027"/></geometry></collision>
  </link>
  <link name="l_forearm">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0075 0.07065" rpy="-0.105761014088369 0.0 3.141592653589793"/><geometry><capsule radius="0.024" length="0.142093947795112"/></geometry><material name="l_forearm_0"><color rgba="0.88 0.88 0.85 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0075 0.07065" rpy="-0.105761014088369 0.0 3.141592653589793"/><geometry><capsule radius="0.024" length="0.142093947795112"/></geometry></collision>
  </link>
  <link name="l_wrist_pitch_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="l_hand">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.03125 0.0 -0.01299" rpy="0.0 0.393950115238419 0.0"/><geometry><box size="0.075 0.03 0.06"/></geometry><material name="l_hand_0"><color rgba="0.88 0.88 0.85 1.0"/></material></visual>
    <collision><origin xyz="0.03125 0.0 -0.01299" rpy="0.0 0.393950115238419 0.0"/><geometry><box size="0.075 0.03 0.06"/></geometry></collision>
    <visual><origin xyz="0.015090498952584 -0.035 -0.00627281860461" rpy="0.0 0.393950115238419 0.0"/><geometry><box size="0.04 0.04 0.04"/></geometry><material name="l_hand_1"><color rgba="0.08 0.65 0.12 1.0"/></material></visual>
    <collision><origin xyz="0.015090498952584 -0.035 -0.00627281860461" rpy="0.0 0.393950115238419 0.0"/><geometry><box size="0.04 0.04 0.04"/></geometry></collision>
  </link>
  <link name="l_palm">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <joint name="torso_pitch" type="revolute">
    <parent link="root"/><child link="torso_pitch_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 -1.570796326794897 1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.349065850398866" upper="1.221730476396031" effort="10" velocity="10"/>
  </joint>
  <joint name="torso_roll" type="revolute">
    <parent link="torso_pitch_link"/><child link="torso_roll_link"/>
    <origin xyz="0.032 0.0 0.0" rpy="0.0 1.570796326794897 -1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.523598775598299" upper="0.523598775598299" effort="10" velocity="10"/>
  </joint>
  <joint name="torso_yaw" type="revolute">
    <parent link="torso_roll_link"/><child link="chest"/>
    <origin xyz="0.0 0.0 -0.0055" rpy="0.0 1.570796326794897 -1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.872664625997165" upper="0.872664625997165" effort="10" velocity="10"/>
  </joint>
  <joint name="neck_pitch" type="revolute">
    <parent link="chest"/><child link="neck_pitch_link"/>
    <origin xyz="0.0 0.0 -0.2233" rpy="0.0 1.570796326794897 1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.523598775598299" upper="0.383972435438752" effort="10" velocity="10"/>
  </joint>
  <joint name="neck_roll" type="revolute">
    <parent link="neck_pitch_link"/><child link="neck_roll_link"/>
    <origin xyz="0.0095 0.0 0.0" rpy="0.0 1.570796326794897 -1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.349065850398866" upper="0.349065850398866" effort="10" velocity="10"/>
  </joint>
  <joint name="neck_yaw" type="revolute">
    <parent link="neck_roll_link"/><child link="head"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 1.570796326794897 1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.785398163397448" upper="0.785398163397448" effort="10" velocity="10"/>
  </joint>
  <joint name="head_center_joint" type="fixed">
    <parent link="head"/><child link="head_center"/>
    <origin xyz="-0.0509 0.0 0.08205" rpy="-1.570796326794897 0.0 0.0"/>
  </joint>
  <joint name="left_eye_tilt" type="revolute">
    <parent link="head"/><child link="left_eye_tilt_link"/>
    <origin xyz="-0.0509 0.0 0.08205" rpy="-1.570796326794897 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.523598775598299" upper="0.523598775598299" effort="10" velocity="10"/>
  </joint>
  <joint name="left_eye_pan" type="revolute">
    <parent link="left_eye_tilt_link"/><child link="left_eye"/>
    <origin xyz="0.0 0.0 -0.034" rpy="0.0 -1.570796326794897 -1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.2" upper="1.2" effort="10" velocity="10"/>
  </joint>
  <joint name="left_camera_joint" type="fixed">
    <parent link="left_eye"/><child link="left_camera"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.570796326794897 0.0 0.0"/>
  </joint>
  <joint name="right_eye_tilt" type="revolute">
    <parent link="head"/><child link="right_eye_tilt_link"/>
    <origin xyz="-0.0509 0.0 0.08205" rpy="-1.570796326794897 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.523598775598299" upper="0.523598775598299" effort="10" velocity="10"/>
  </joint>
  <joint name="right_eye_pan" type="revolute">
    <parent link="right_eye_tilt_link"/><child link="right_eye"/>
    <origin xyz="0.0 0.0 0.034" rpy="0.0 -1.570796326794897 -1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.2" upper="1.2" effort="10" velocity="10"/>
  </joint>
  <joint name="right_camera_joint" type="fixed">
    <parent link="right_eye"/><child link="right_camera"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.570796326794897 0.0 0.0"/>
  </joint>
  <joint name="l_shoulder_pitch" type="revolute">
    <parent link="chest"/><child link="l_shoulder_pitch_link"/>
    <origin xyz="-0.022568567153496 -0.006047229343107 -0.1433" rpy="0.0 1.570796326794897 -1.308996938995747"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.666789435654585" upper="0.139626340159546" effort="10" velocity="10"/>
  </joint>
  <joint name="l_shoulder_roll" type="revolute">
    <parent link="l_shoulder_pitch_link"/><child link="l_shoulder_roll_link"/>
    <origin xyz="0.0 0.0 0.10774" rpy="0.0 -1.570796326794897 -1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.15707963267949" upper="2.792526803190927" effort="10" velocity="10"/>
  </joint>
  <joint name="l_shoulder_yaw" type="revolute">
    <parent link="l_shoulder_roll_link"/><child link="l_upper_arm"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.570796326794896 -1.308996938995747 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.558505360638185" upper="1.396263401595464" effort="10" velocity="10"/>
  </joint>
  <joint name="l_elbow" type="revolute">
    <parent link="l_upper_arm"/><child link="l_forearm_link"/>
    <origin xyz="0.015 0.0 0.15228" rpy="-1.570796326794897 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.261799387799149" upper="1.850049007113989" effort="10" velocity="10"/>
  </joint>
  <joint name="l_wrist_prosup" type="revolute">
    <parent link="l_forearm_link"/><child link="l_forearm"/>
    <origin xyz="-0.015 0.0 0.0" rpy="0.0 1.570796326794897 -1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.047197551196598" upper="1.047197551196598" effort="10" velocity="10"/>
  </joint>
  <joint name="l_wrist_pitch" type="revolute">
    <parent link="l_forearm"/><child link="l_wrist_pitch_link"/>
    <origin xyz="0.0 0.0 0.1413" rpy="0.0 -1.570796326794897 1.570796326794897"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.396263401595464" upper="0.436332312998582" effort="10" velocity="10"/>
  </joint>
  <joint name="l_wrist_yaw" type="revolute">
    <parent link="l_wrist_pitch_link"/><child link="l_hand"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.570796326794897 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.349065850398866" upper="0.436332312998582" effort="10" velocity="10"/>
  </joint>
  <joint name="l_palm_joint" type="fixed">
    <parent link="l_hand"/><child link="l_palm"/>
    <origin xyz="0.0625 0.0 -0.02598" rpy="0.0 0.0 0.0"/>
  </joint>
</robot>
