<?xml version="1.0"?>
<!--
  The opto project's Sawyer: a Rethink Robotics Sawyer arm on its pedestal, drawn with primitive
  shapes, with a fixed-finger parallel gripper.

  Kinematics and dynamics are the real robot's: every joint origin, axis and limit (effort,
  velocity, position) and every link mass and inertia of the arm are Rethink's published values
  for a Sawyer on its pedestal. The collision-only helper links of Rethink's description
  (right_l1_2, right_l2_2, right_l4_2) are folded into their parent links as extra collision
  shapes; head_pan is fixed at 0 (the head never moves in a handover); the hand and wrist cameras
  are left out. The geometry (visual and collision) is this project's own.

  The gripper is not Rethink's: a 0.3 kg parallel-jaw body with two fixed fingers, 72 mm apart,
  around a 60 mm object. right_gripper_tip marks the grasp point between the fingers.
  Units: metres, radians, kilograms. Load with pybullet's URDF_USE_INERTIA_FROM_FILE.
-->
<robot name="sawyer">
  <material name="sawyer_red">
    <color rgba=".5 .1 .1 1"/>
  </material>
  <material name="sawyer_gray">
    <color rgba="0.753 0.753 0.753 1"/>
  </material>
  <material name="darkgray">
    <color rgba=".2 .2 .2 1"/>
  </material>
  <material name="black">
    <color rgba=".05 .05 .05 1"/>
  </material>

  <!-- The base frame: the top of the pedestal, where the arm is mounted. The floor is 0.913 m
       below (the bottom of the pedestal's feet). -->
  <link name="base">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 -0.5"/>
      <mass value="60.86397744"/>
      <inertia ixx="5.0635929" ixy="0.00103417" ixz="0.80199628" iyy="6.08689388" iyz="0.00105311" izz="4.96191932"/>
    </inertial>
    <!-- pedestal column -->
    <visual>
      <origin rpy="0 0 0" xyz="-0.02 0 -0.29"/>
      <geometry><cylinder length="0.58" radius="0.16"/></geometry>
      <material name="darkgray"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="-0.02 0 -0.29"/>
      <geometry><cylinder length="0.58" radius="0.16"/></geometry>
    </collision>
    <!-- controller box on the back of the column -->
    <visual>
      <origin rpy="0 0 0" xyz="-0.30 0 -0.38"/>
      <geometry><box size="0.20 0.38 0.50"/></geometry>
      <material name="darkgray"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="-0.30 0 -0.38"/>
      <geometry><box size="0.20 0.38 0.50"/></geometry>
    </collision>
    <!-- feet, resting on the floor -->
    <visual>
      <origin rpy="0 0 0" xyz="-0.1225 0 -0.758"/>
      <geometry><box size="0.77 0.70 0.31"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="-0.1225 0 -0.758"/>
      <geometry><box size="0.77 0.70 0.31"/></geometry>
    </collision>
  </link>

  <joint name="right_arm_mount" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0"/>
    <parent link="base"/>
    <child link="right_arm_base_link"/>
  </joint>
  <link name="right_arm_base_link">
    <inertial>
      <origin rpy="0 0 0" xyz="-0.0006241 -2.8025E-05 0.065404"/>
      <mass value="2.0687"/>
      <inertia ixx="0.0067599" ixy="-4.2024E-05" ixz="-6.1904E-07" iyy="0.0067877" iyz="1.5888E-05" izz="0.0074031"/>
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0.04"/>
      <geometry><cylinder length="0.08" radius="0.09"/></geometry>
      <material name="sawyer_gray"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0.04"/>
      <geometry><cylinder length="0.08" radius="0.09"/></geometry>
    </collision>
  </link>

  <!-- j0: the base turns about the vertical -->
  <joint name="right_j0" type="revolute">
    <origin rpy="0 0 0" xyz="0 0 0.08"/>
    <parent link="right_arm_base_link"/>
    <child link="right_l0"/>
    <axis xyz="0 0 1"/>
    <limit effort="80.0" lower="-3.0503" upper="3.0503" velocity="1.74"/>
  </joint>
  <link name="right_l0">
    <inertial>
      <origin rpy="0 0 0" xyz="0.024366 0.010969 0.14363"/>
      <mass value="5.3213"/>
      <inertia ixx="0.053314" ixy="0.0047093" ixz="0.011734" iyy="0.057902" iyz="0.0080179" izz="0.023659"/>
    </inertial>
    <!-- column up to the shoulder -->
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0.1"/>
      <geometry><cylinder length="0.2" radius="0.08"/></geometry>
      <material name="sawyer_red"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0.1"/>
      <geometry><cylinder length="0.2" radius="0.08"/></geometry>
    </collision>
    <!-- shoulder block carrying j1 -->
    <visual>
      <origin rpy="0 0 0" xyz="0.045 0.01 0.225"/>
      <geometry><box size="0.17 0.14 0.09"/></geometry>
      <material name="sawyer_red"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0.05 0 0.23"/>
      <geometry><sphere radius="0.07"/></geometry>
    </collision>
  </link>

  <!-- The head stays at head_pan = 0: its screen faces forward (+x). -->
  <joint name="head_mount" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.2965"/>
    <parent link="right_l0"/>
    <child link="head"/>
  </joint>
  <link name="head">
    <inertial>
      <origin rpy="0 0 0" xyz="0.0053207 -2.6549E-05 0.1021"/>
      <mass value="1.5795"/>
      <inertia ixx="0.011833" ixy="-4.4669E-06" ixz="4.9425E-05" iyy="0.0082709" iyz="4.2124E-07" izz="0.0049661"/>
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0.03"/>
      <geometry><cylinder length="0.06" radius="0.04"/></geometry>
      <material name="sawyer_gray"/>
    </visual>
    <visual>
      <origin rpy="0 0 0" xyz="0.01 0 0.11"/>
      <geometry><box size="0.04 0.27 0.17"/></geometry>
      <material name="darkgray"/>
    </visual>
    <visual>
      <origin rpy="0 0 0" xyz="0.031 0 0.11"/>
      <geometry><box size="0.002 0.24 0.14"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0.01 0 0.11"/>
      <geometry><box size="0.04 0.27 0.17"/></geometry>
    </collision>
  </link>

  <!-- j1: shoulder pitch (axis along the shoulder's y) -->
  <joint name="right_j1" type="revolute">
    <origin rpy="-1.57079632679 1.57079632679 0" xyz="0.081 0.05 0.237"/>
    <parent link="right_l0"/>
    <child link="right_l1"/>
    <axis xyz="0 0 1"/>
    <limit effort="80.0" lower="-3.8095" upper="2.2736" velocity="1.328"/>
  </joint>
  <link name="right_l1">
    <inertial>
      <origin rpy="0 0 0" xyz="-0.0030849 -0.026811 0.092521"/>
      <mass value="4.505"/>
      <inertia ixx="0.022398" ixy="-0.00023986" ixz="-0.00029362" iyy="0.014613" iyz="-0.0060875" izz="0.017295"/>
    </inertial>
    <!-- shoulder housing around j1 -->
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0.065"/>
      <geometry><cylinder length="0.19" radius="0.07"/></geometry>
      <material name="sawyer_red"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0.065"/>
      <geometry><cylinder length="0.19" radius="0.07"/></geometry>
    </collision>
    <!-- out to j2 -->
    <visual>
      <origin rpy="1.57079632679 0 0" xyz="0 -0.07 0.1425"/>
      <geometry><cylinder length="0.14" radius="0.062"/></geometry>
      <material name="sawyer_red"/>
    </visual>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0.162"/>
      <geometry><cylinder length="0.004" radius="0.055"/></geometry>
      <material name="sawyer_gray"/>
    </visual>
  </link>

  <!-- j2: upper-arm roll -->
  <joint name="right_j2" type="revolute">
    <origin rpy="1.57079632679 0 0" xyz="0 -0.14 0.1425"/>
    <parent link="right_l1"/>
    <child link="right_l2"/>
    <axis xyz="0 0 1"/>
    <limit effort="40.0" lower="-3.0426" upper="3.0426" velocity="1.957"/>
  </joint>
  <link name="right_l2">
    <inertial>
      <origin rpy="0 0 0" xyz="-0.00016044 -0.014967 0.13582"/>
      <mass value="1.745"/>
      <inertia ixx="0.025506" ixy="4.4101E-06" ixz="1.4955E-05" iyy="0.0253" iyz="-0.0033204" izz="0.0034179"/>
    </inertial>
    <!-- upper arm -->
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0.11"/>
      <geometry><cylinder length="0.26" radius="0.055"/></geometry>
      <material name="sawyer_red"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0.11"/>
      <geometry><cylinder length="0.26" radius="0.055"/></geometry>
    </collision>
    <!-- elbow housing around j3 -->
    <visual>
      <origin rpy="1.57079632679 0 0" xyz="0 -0.02 0.26"/>
      <geometry><cylinder length="0.11" radius="0.06"/></geometry>
      <material name="sawyer_gray"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 -0.01 0.26"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
  </link>

  <!-- j3: elbow pitch -->
  <joint name="right_j3" type="revolute">
    <origin rpy="-1.57079632679 0 0" xyz="0 -0.042 0.26"/>
    <parent link="right_l2"/>
    <child link="right_l3"/>
    <axis xyz="0 0 1"/>
    <limit effort="40.0" lower="-3.0439" upper="3.0439" velocity="1.957"/>
  </joint>
  <link name="right_l3">
    <inertial>
      <origin rpy="0 0 0" xyz="-0.0048135 -0.0281 -0.084154"/>
      <mass value="2.5097"/>
      <inertia ixx="0.01016" ixy="-9.7452E-06" ixz="0.00026624" iyy="0.0065685" iyz="0.0030316" izz="0.0069078"/>
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 -0.055"/>
      <geometry><cylinder length="0.15" radius="0.058"/></geometry>
      <material name="sawyer_red"/>
    </visual>
    <visual>
      <origin rpy="1.57079632679 0 0" xyz="0 -0.06 -0.1265"/>
      <geometry><cylinder length="0.12" radius="0.05"/></geometry>
      <material name="sawyer_red"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 -0.01 -0.12"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
  </link>

  <!-- j4: forearm roll -->
  <joint name="right_j4" type="revolute">
    <origin rpy="1.57079632679 0 0" xyz="0 -0.125 -0.1265"/>
    <parent link="right_l3"/>
    <child link="right_l4"/>
    <axis xyz="0 0 1"/>
    <limit effort="9.0" lower="-2.9761" upper="2.9761" velocity="3.485"/>
  </joint>
  <link name="right_l4">
    <inertial>
      <origin rpy="0 0 0" xyz="-0.0018844 0.0069001 0.1341"/>
      <mass value="1.1136"/>
      <inertia ixx="0.013557" ixy="1.8109E-05" ixz="0.00013523" iyy="0.013555" iyz="0.0010561" izz="0.0013658"/>
    </inertial>
    <!-- forearm -->
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0.12"/>
      <geometry><cylinder length="0.25" radius="0.045"/></geometry>
      <material name="sawyer_red"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0.12"/>
      <geometry><cylinder length="0.25" radius="0.045"/></geometry>
    </collision>
    <!-- wrist housing around j5 -->
    <visual>
      <origin rpy="1.57079632679 0 0" xyz="0 0.015 0.275"/>
      <geometry><cylinder length="0.1" radius="0.05"/></geometry>
      <material name="sawyer_gray"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0.01 0.27"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
  </link>

  <!-- j5: wrist pitch -->
  <joint name="right_j5" type="revolute">
    <origin rpy="-1.57079632679 0 0" xyz="0 0.031 0.275"/>
    <parent link="right_l4"/>
    <child link="right_l5"/>
    <axis xyz="0 0 1"/>
    <limit effort="9.0" lower="-2.9761" upper="2.9761" velocity="3.485"/>
  </joint>
  <link name="right_l5">
    <inertial>
      <origin rpy="0 0 0" xyz="0.0061133 -0.023697 0.076416"/>
      <mass value="1.5625"/>
      <inertia ixx="0.0047328" ixy="0.00011526" ixz="4.6269E-05" iyy="0.0029676" iyz="-0.0011557" izz="0.0031762"/>
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0.06"/>
      <geometry><cylinder length="0.1" radius="0.045"/></geometry>
      <material name="sawyer_red"/>
    </visual>
    <visual>
      <origin rpy="1.57079632679 0 0" xyz="0 -0.045 0.1053"/>
      <geometry><cylinder length="0.09" radius="0.045"/></geometry>
      <material name="sawyer_red"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 -0.02 0.1"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
  </link>

  <!-- j6: the wrist's last roll, carrying the flange -->
  <joint name="right_j6" type="revolute">
    <origin rpy="-1.57079632679 -0.17453 3.1416" xyz="0 -0.11 0.1053"/>
    <parent link="right_l5"/>
    <child link="right_l6"/>
    <axis xyz="0 0 1"/>
    <limit effort="9.0" lower="-4.7124" upper="4.7124" velocity="4.545"/>
  </joint>
  <link name="right_l6">
    <inertial>
      <origin rpy="0 0 0" xyz="-8.0726E-06 0.0085838 -0.0049566"/>
      <mass value="0.3292"/>
      <inertia ixx="0.00031105" ixy="1.4771E-06" ixz="-3.7074E-07" iyy="0.00021549" iyz="-8.4533E-06" izz="0.00035976"/>
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 -0.005"/>
      <geometry><cylinder length="0.055" radius="0.05"/></geometry>
      <material name="sawyer_gray"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 -0.005"/>
      <geometry><cylinder length="0.055" radius="0.05"/></geometry>
    </collision>
  </link>

  <!-- The hand frame (the tool flange): the end effector the controller positions. -->
  <joint name="right_hand" type="fixed">
    <origin rpy="0 0 1.570796" xyz="0 0 0.0245"/>
    <parent link="right_l6"/>
    <child link="right_hand"/>
  </joint>
  <link name="right_hand">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <mass value="1.0E-08"/>
      <inertia ixx="1.0E-08" ixy="0" ixz="0" iyy="1.0E-08" iyz="0" izz="1.0E-08"/>
    </inertial>
  </link>

  <!-- Gripper: a body on the flange and two fixed fingers along the hand's y axis. -->
  <joint name="right_gripper_mount" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0"/>
    <parent link="right_hand"/>
    <child link="right_gripper"/>
  </joint>
  <link name="right_gripper">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0.035"/>
      <mass value="0.3"/>
      <inertia ixx="0.00045" ixy="0" ixz="0" iyy="0.00020" iyz="0" izz="0.00040"/>
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0.022"/>
      <geometry><box size="0.05 0.11 0.044"/></geometry>
      <material name="darkgray"/>
    </visual>
    <visual>
      <origin rpy="0 0 0" xyz="0 0.042 0.0825"/>
      <geometry><box size="0.02 0.012 0.077"/></geometry>
      <material name="sawyer_gray"/>
    </visual>
    <visual>
      <origin rpy="0 0 0" xyz="0 -0.042 0.0825"/>
      <geometry><box size="0.02 0.012 0.077"/></geometry>
      <material name="sawyer_gray"/>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0.022"/>
      <geometry><box size="0.05 0.11 0.044"/></geometry>
    </collision>
    <collision>
      <origin rpy="0 0 0" xyz="0 0.042 0.0825"/>
      <geometry><box size="0.02 0.012 0.077"/></geometry>
    </collision>
    <collision>
      <origin rpy="0 0 0" xyz="0 -0.042 0.0825"/>
      <geometry><box size="0.02 0.012 0.077"/></geometry>
    </collision>
  </link>

  <!-- The grasp point between the fingers: where a held object's centre sits. -->
  <joint name="right_gripper_tip" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.105"/>
    <parent link="right_gripper"/>
    <child link="right_gripper_tip"/>
  </joint>
  <link name="right_gripper_tip">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <mass value="1.0E-08"/>
      <inertia ixx="1.0E-08" ixy="0" ixz="0" iyy="1.0E-08" iyz="0" izz="1.0E-08"/>
    </inertial>
  </link>
</robot>
