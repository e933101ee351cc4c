<?xml version="1.0"?>
<robot name="icub_like_upper_body">
  <link name="root">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.02" rpy="0.0 -0.0 0.0"/><geometry><box size="0.09 0.15 0.07"/></geometry><material name="root_0"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0 -0.02" rpy="0.0 -0.0 0.0"/><geometry><box size="0.09 0.15 0.07"/></geometry></collision>
    <visual><origin xyz="0.03 0.0 -0.32" rpy="3.141592653589793 -0.0 1.5707963267948966"/><geometry><capsule radius="0.03" length="0.48000000000000004"/></geometry><material name="root_1"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="0.03 0.0 -0.32" rpy="3.141592653589793 -0.0 1.5707963267948966"/><geometry><capsule radius="0.03" length="0.48000000000000004"/></geometry></collision>
  </link>
  <link name="torso_pitch_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.02 0.0 0.0" rpy="0.0 -1.5707963267948966 -3.141592653589793"/><geometry><capsule radius="0.045" length="0.04"/></geometry><material name="torso_pitch_link_0"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="0.02 0.0 0.0" rpy="0.0 -1.5707963267948966 -3.141592653589793"/><geometry><capsule radius="0.045" length="0.04"/></geometry></collision>
  </link>
  <link name="torso_roll_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="chest">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="-0.005500000000000006 6.049755187787927e-18 -0.09330000000000002" rpy="3.141592653589793 -6.123233995736766e-17 3.141592653589793"/><geometry><box size="0.1 0.14 0.16"/></geometry><material name="chest_0"><color rgba="0.88 0.88 0.85 1.0"/></material></visual>
    <collision><origin xyz="-0.005500000000000006 6.049755187787927e-18 -0.09330000000000002" rpy="3.141592653589793 -6.123233995736766e-17 3.141592653589793"/><geometry><box size="0.1 0.14 0.16"/></geometry></collision>
    <visual><origin xyz="8.673617379884035e-19 -9.18485099360521e-19 -0.20829999999999996" rpy="3.141592653589793 6.123233995736766e-17 -1.5707963267948968"/><geometry><capsule radius="0.02" length="0.03"/></geometry><material name="chest_1"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="8.673617379884035e-19 -9.18485099360521e-19 -0.20829999999999996" rpy="3.141592653589793 6.123233995736766e-17 -1.5707963267948968"/><geometry><capsule radius="0.02" length="0.03"/></geometry></collision>
  </link>
  <link name="neck_pitch_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="neck_roll_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="3.3677786976552447e-19 0.005500000000000005 -1.734723475976807e-18" rpy="-1.5707963267948968 1.8369701987210297e-16 -6.123233995736767e-17"/><geometry><capsule radius="0.02" length="0.030000000000000027"/></geometry><material name="neck_roll_link_0"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="3.3677786976552447e-19 0.005500000000000005 -1.734723475976807e-18" rpy="-1.5707963267948968 1.8369701987210297e-16 -6.123233995736767e-17"/><geometry><capsule radius="0.02" length="0.030000000000000027"/></geometry></collision>
  </link>
  <link name="head">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0201 1.616533774874506e-17 0.10205000000000003" rpy="6.123233995736769e-17 1.8369701987210297e-16 2.4492935982947064e-16"/><geometry><box size="0.11 0.13 0.13"/></geometry><material name="head_0"><color rgba="0.88 0.88 0.85 1.0"/></material></visual>
    <collision><origin xyz="0.0201 1.616533774874506e-17 0.10205000000000003" rpy="6.123233995736769e-17 1.8369701987210297e-16 2.4492935982947064e-16"/><geometry><box size="0.11 0.13 0.13"/></geometry></collision>
  </link>
  <link name="left_eye_tilt_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="left_eye">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 0.0" rpy="3.141592653589793 -1.8369701987210302e-16 1.5707963267948963"/><geometry><sphere radius="0.012"/></geometry><material name="left_eye_0"><color rgba="0.95 0.95 0.95 1.0"/></material></visual>
  </link>
  <link name="left_camera">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="right_eye_tilt_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="right_eye">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0 0.0" rpy="3.141592653589793 -1.8369701987210302e-16 1.5707963267948963"/><geometry><sphere radius="0.012"/></geometry><material name="right_eye_0"><color rgba="0.95 0.95 0.95 1.0"/></material></visual>
  </link>
  <link name="right_camera">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="l_shoulder_pitch_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 3.469446951953614e-18 0.10774000000000002" rpy="-1.5707963267948968 0.2617993877991496 -1.5707963267948966"/><geometry><sphere radius="0.032"/></geometry><material name="l_shoulder_pitch_link_0"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="0.0 3.469446951953614e-18 0.10774000000000002" rpy="-1.5707963267948968 0.2617993877991496 -1.5707963267948966"/><geometry><sphere radius="0.032"/></geometry></collision>
  </link>
  <link name="l_shoulder_roll_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="l_upper_arm">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.007500000000000003 1.3877787807814457e-17 0.07613999999999999" rpy="0.09818601604340582 -1.7951731330035668e-18 1.5707963267948966"/><geometry><capsule radius="0.028" length="0.15301698729226113"/></geometry><material name="l_upper_arm_0"><color rgba="0.88 0.88 0.85 1.0"/></material></visual>
    <collision><origin xyz="0.007500000000000003 1.3877787807814457e-17 0.07613999999999999" rpy="0.09818601604340582 -1.7951731330035668e-18 1.5707963267948966"/><geometry><capsule radius="0.028" length="0.15301698729226113"/></geometry></collision>
  </link>
  <link name="l_forearm_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="3.469446951953614e-18 0.0 0.0" rpy="1.5707963267948966 -1.2652487529519544e-16 3.141592653589793"/><geometry><sphere radius="0.027"/></geometry><material name="l_forearm_link_0"><color rgba="0.22 0.22 0.25 1.0"/></material></visual>
    <collision><origin xyz="3.469446951953614e-18 0.0 0.0" rpy="1.5707963267948966 -1.2652487529519544e-16 3.141592653589793"/><geometry><sphere radius="0.027"/></geometry></collision>
  </link>
  <link name="l_forearm">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.0 0.0075 0.07065" rpy="-0.10576101408836869 5.286527323887609e-18 3.141592653589793"/><geometry><capsule radius="0.024" length="0.14209394779511195"/></geometry><material name="l_forearm_0"><color rgba="0.88 0.88 0.85 1.0"/></material></visual>
    <collision><origin xyz="0.0 0.0075 0.07065" rpy="-0.10576101408836869 5.286527323887609e-18 3.141592653589793"/><geometry><capsule radius="0.024" length="0.14209394779511195"/></geometry></collision>
  </link>
  <link name="l_wrist_pitch_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="l_hand">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0.03125 -3.469446951953614e-18 -0.012990000000000002" rpy="3.710761233163206e-33 0.3939501152384187 1.311008164382044e-17"/><geometry><box size="0.075 0.03 0.06"/></geometry><material name="l_hand_0"><color rgba="0.88 0.88 0.85 1.0"/></material></visual>
    <collision><origin xyz="0.03125 -3.469446951953614e-18 -0.012990000000000002" rpy="3.710761233163206e-33 0.3939501152384187 1.311008164382044e-17"/><geometry><box size="0.075 0.03 0.06"/></geometry></collision>
    <visual><origin xyz="0.01509049895258427 -0.035 -0.006272818604610236" rpy="-7.615944134496482e-18 0.3939501152384187 2.9232958999181407e-18"/><geometry><box size="0.04 0.04 0.04"/></geometry><material name="l_hand_1"><color rgba="0.08 0.65 0.12 1.0"/></material></visual>
    <collision><origin xyz="0.01509049895258427 -0.035 -0.006272818604610236" rpy="-7.615944134496482e-18 0.3939501152384187 2.9232958999181407e-18"/><geometry><box size="0.04 0.04 0.04"/></geometry></collision>
  </link>
  <link name="l_palm">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <joint name="torso_pitch" type="revolute">
    <parent link="root"/><child link="torso_pitch_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 -1.5707963267948966 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.3490658503988659" upper="1.2217304763960306" effort="10" velocity="10"/>
  </joint>
  <joint name="torso_roll" type="revolute">
    <parent link="torso_pitch_link"/><child link="torso_roll_link"/>
    <origin xyz="0.032 0.0 0.0" rpy="0.0 1.5707963267948966 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.5235987755982988" upper="0.5235987755982988" effort="10" velocity="10"/>
  </joint>
  <joint name="torso_yaw" type="revolute">
    <parent link="torso_roll_link"/><child link="chest"/>
    <origin xyz="0.0 0.0 -0.0055" rpy="0.0 1.5707963267948966 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.8726646259971648" upper="0.8726646259971648" effort="10" velocity="10"/>
  </joint>
  <joint name="neck_pitch" type="revolute">
    <parent link="chest"/><child link="neck_pitch_link"/>
    <origin xyz="0.0 0.0 -0.2233" rpy="0.0 1.5707963267948966 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.5235987755982988" upper="0.3839724354387525" effort="10" velocity="10"/>
  </joint>
  <joint name="neck_roll" type="revolute">
    <parent link="neck_pitch_link"/><child link="neck_roll_link"/>
    <origin xyz="0.0095 0.0 0.0" rpy="0.0 1.5707963267948966 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.3490658503988659" upper="0.3490658503988659" effort="10" velocity="10"/>
  </joint>
  <joint name="neck_yaw" type="revolute">
    <parent link="neck_roll_link"/><child link="head"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 1.5707963267948966 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7853981633974483" upper="0.7853981633974483" effort="10" velocity="10"/>
  </joint>
  <joint name="left_eye_tilt" type="revolute">
    <parent link="head"/><child link="left_eye_tilt_link"/>
    <origin xyz="-0.0509 0.0 0.08205" rpy="-1.5707963267948966 -0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.5235987755982988" upper="0.5235987755982988" effort="10" velocity="10"/>
  </joint>
  <joint name="left_eye_pan" type="revolute">
    <parent link="left_eye_tilt_link"/><child link="left_eye"/>
    <origin xyz="0.0 0.0 -0.034" rpy="0.0 -1.5707963267948966 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.2" upper="1.2" effort="10" velocity="10"/>
  </joint>
  <joint name="left_camera_joint" type="fixed">
    <parent link="left_eye"/><child link="left_camera"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 -0.0 0.0"/>
  </joint>
  <joint name="right_eye_tilt" type="revolute">
    <parent link="head"/><child link="right_eye_tilt_link"/>
    <origin xyz="-0.0509 0.0 0.08205" rpy="-1.5707963267948966 -0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.5235987755982988" upper="0.5235987755982988" effort="10" velocity="10"/>
  </joint>
  <joint name="right_eye_pan" type="revolute">
    <parent link="right_eye_tilt_link"/><child link="right_eye"/>
    <origin xyz="0.0 0.0 0.034" rpy="0.0 -1.5707963267948966 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.2" upper="1.2" effort="10" velocity="10"/>
  </joint>
  <joint name="right_camera_joint" type="fixed">
    <parent link="right_eye"/><child link="right_camera"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 -0.0 0.0"/>
  </joint>
  <joint name="l_shoulder_pitch" type="revolute">
    <parent link="chest"/><child link="l_shoulder_pitch_link"/>
    <origin xyz="-0.022568567153496193 -0.006047229343106867 -0.1433" rpy="0.0 1.5707963267948966 -1.3089969389957472"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.6667894356545847" upper="0.13962634015954636" effort="10" velocity="10"/>
  </joint>
  <joint name="l_shoulder_roll" type="revolute">
    <parent link="l_shoulder_pitch_link"/><child link="l_shoulder_roll_link"/>
    <origin xyz="0.0 0.0 0.10774" rpy="0.0 -1.5707963267948966 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.15707963267948966" upper="2.792526803190927" effort="10" velocity="10"/>
  </joint>
  <joint name="l_shoulder_yaw" type="revolute">
    <parent link="l_shoulder_roll_link"/><child link="l_upper_arm"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948963 -1.3089969389957472 2.2852220378722606e-16"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.5585053606381855" upper="1.3962634015954636" effort="10" velocity="10"/>
  </joint>
  <joint name="l_elbow" type="revolute">
    <parent link="l_upper_arm"/><child link="l_forearm_link"/>
    <origin xyz="0.015 0.0 0.15228" rpy="-1.5707963267948966 -0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.2617993877991494" upper="1.8500490071139892" effort="10" velocity="10"/>
  </joint>
  <joint name="l_wrist_prosup" type="revolute">
    <parent link="l_forearm_link"/><child link="l_forearm"/>
    <origin xyz="-0.015 0.0 0.0" rpy="0.0 1.5707963267948966 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.0471975511965976" upper="1.0471975511965976" effort="10" velocity="10"/>
  </joint>
  <joint name="l_wrist_pitch" type="revolute">
    <parent link="l_forearm"/><child link="l_wrist_pitch_link"/>
    <origin xyz="0.0 0.0 0.1413" rpy="0.0 -1.5707963267948966 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.3962634015954636" upper="0.4363323129985824" effort="10" velocity="10"/>
  </joint>
  <joint name="l_wrist_yaw" type="revolute">
    <parent link="l_wrist_pitch_link"/><child link="l_hand"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 -0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.3490658503988659" upper="0.4363323129985824" effort="10" velocity="10"/>
  </joint>
  <joint name="l_palm_joint" type="fixed">
    <parent link="l_hand"/><child link="l_palm"/>
    <origin xyz="0.0625 0.0 -0.02598" rpy="0.0 -0.0 0.0"/>
  </joint>
</robot>
