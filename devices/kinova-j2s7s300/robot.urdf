<?xml version="1.0"?>
<!-- Kinova Jaco Gen2 7-DoF spherical wrist with the three-finger hand (j2s7s300), written for
     assistio from Kinova's published kinematic parameters; primitives instead of meshes.

     Geometry (metres): D1 0.2755 base to shoulder, D2 = D3 0.2050 the upper arm in two halves
     around joint 3, D4 0.2073 forearm, D5 = D6 0.10375 wrist, D7 0.1600 wrist to end effector,
     e2 0.0098 elbow offset. Kinova's classic DH table for the j2s7s300, with frame 0 on the
     mounting plane and z pointing down (base_link -> frame 0 = Rx(pi)):

        i        1     2     3         4     5         6     7
        alpha    pi/2  pi/2  pi/2      pi/2  pi/2      pi/2  pi
        a        0     0     0         0     0         0     0
        d        -D1   0     -(D2+D3)  -e2   -(D4+D5)  0     -(D6+D7)
        theta    q1    -q2   q3 + pi   q4    q5        q6    q7 - pi/2

     T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i); frame 7 is j2s7s300_end_effector.

     q are the angles the Kinova SDK reports (GetAngularPosition, in radians here), so the
     driver converts units only. The theta offsets are the ones that put Kinova's own
     j2s7s300 description (kinova-ros, kinova_description) at the same joint zeros: they
     reproduce its base-to-end-effector pose exactly once its 1.6 mm shoulder offset is
     folded into e2, as Kinova's DH table does. Kinova's DH document itself was not at hand to
     confirm them. In this convention 180 deg on joints 2, 4 and 6 straightens the arm, and
     q = (0, pi, pi, pi, pi, pi, pi) is the vertical "candle" pose, tool at (0, e2, 1.2603).
     The URDF's link frames follow the DH frames; the -pi/2 of theta 7 sits in the fixed
     end-effector joint, so that link 7's frame is F6 turned by q7.

     Limits: joints 2, 4, 6 are limited to 47..313, 30..330 and 65..295 deg (Kinova's j2s7s300
     limits). Joints 1, 3, 5, 7 turn without a stop on the robot; they are revolute here with
     +-2 pi (as in Kinova's description) because the kinematic model needs finite limits.
     Speeds: 36 deg/s on joints 1-4 (K-75+ actuators), 48 deg/s on joints 5-7 (K-58), Kinova's
     default maximum angular speeds (the values of example-robot-data's Kinova j2s6s200).
     Efforts: K-75+ 30.5 N m, K-58 6.8 N m peak (Kinova actuator data, not verified here).
     Masses: Kinova's kinova_description values (its arm-half and wrist entries are its own
     placeholders, 0.441 kg); inertias are solid primitives matching the collision shapes.

     Fingers: three revolute joints, 0 (open) to 1.51 rad (closed), the range of Kinova's
     finger joints; the SDK commands them in its own units (device.toml [protocol]). They are
     not controlled joints of the arm: device.toml's [kinematics] joints lists the 7 arm joints
     and the kinematic model locks the fingers open. Finger placement on the hand is
     schematic (one finger opposite two, 0.115 m from actuator 7). -->
<robot name="kinova-j2s7s300">
  <link name="base_link">  <!-- base housing, actuator 1; origin on the mounting plane, z up -->
    <inertial>
      <origin xyz="0 0 0.078375" rpy="0 0 0"/>
      <mass value="0.46784"/>
      <inertia ixx="0.001195" ixy="0" ixz="0" iyy="0.001195" iyz="0" izz="0.0004737"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.078375" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.15675"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.078375" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.15675"/></geometry>
    </collision>
  </link>
  <link name="j2s7s300_link_1">  <!-- shoulder: z down along joint 1, joint 2 housing at the shoulder point -->
    <inertial>
      <origin xyz="0 0 -0.216125" rpy="0 0 0"/>
      <mass value="0.7477"/>
      <inertia ixx="0.001208" ixy="0" ixz="0" iyy="0.001208" iyz="0" izz="0.0006595"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.216125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.042" length="0.11875"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.216125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.042" length="0.11875"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.2755" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.2755" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
    </collision>
  </link>
  <link name="j2s7s300_link_2">  <!-- upper arm, first half (D2) -->
    <inertial>
      <origin xyz="0 0.1025 0" rpy="-1.5707963267948966 0 0"/>
      <mass value="0.441232"/>
      <inertia ixx="0.00174" ixy="0" ixz="0" iyy="0.00174" iyz="0" izz="0.0003892"/>
    </inertial>
    <visual>
      <origin xyz="0 0.1025 0" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.042" length="0.205"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.1025 0" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.042" length="0.205"/></geometry>
    </collision>
  </link>
  <link name="j2s7s300_link_3">  <!-- upper arm, second half (D3) and the elbow housing -->
    <inertial>
      <origin xyz="0 0 -0.3075" rpy="0 0 0"/>
      <mass value="0.441232"/>
      <inertia ixx="0.00174" ixy="0" ixz="0" iyy="0.00174" iyz="0" izz="0.0003892"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.3075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.042" length="0.205"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.3075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.042" length="0.205"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.41" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.042" length="0.08"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.41" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.042" length="0.08"/></geometry>
    </collision>
  </link>
  <link name="j2s7s300_link_4">  <!-- forearm (D4), offset e2 along the elbow axis -->
    <inertial>
      <origin xyz="0 0.10365 -0.0098" rpy="-1.5707963267948966 0 0"/>
      <mass value="0.6763"/>
      <inertia ixx="0.002629" ixy="0" ixz="0" iyy="0.002629" iyz="0" izz="0.0004142"/>
    </inertial>
    <visual>
      <origin xyz="0 0.10365 -0.0098" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.035" length="0.2073"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.10365 -0.0098" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.035" length="0.2073"/></geometry>
    </collision>
  </link>
  <link name="j2s7s300_link_5">  <!-- first wrist segment (D5) and the spherical wrist -->
    <inertial>
      <origin xyz="0 0 -0.259175" rpy="0 0 0"/>
      <mass value="0.441232"/>
      <inertia ixx="0.0005087" ixy="0" ixz="0" iyy="0.0005087" iyz="0" izz="0.0002259"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.259175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.10375"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.259175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.10375"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.31105" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.31105" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
  </link>
  <link name="j2s7s300_link_6">  <!-- second wrist segment (D6), actuator 7 -->
    <inertial>
      <origin xyz="0 0.051875 0" rpy="-1.5707963267948966 0 0"/>
      <mass value="0.441232"/>
      <inertia ixx="0.0005087" ixy="0" ixz="0" iyy="0.0005087" iyz="0" izz="0.0002259"/>
    </inertial>
    <visual>
      <origin xyz="0 0.051875 0" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.032" length="0.10375"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.051875 0" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.032" length="0.10375"/></geometry>
    </collision>
  </link>
  <link name="j2s7s300_link_7">  <!-- hand housing (three-finger hand), 0.115 m long -->
    <inertial>
      <origin xyz="0 0 -0.16125" rpy="0 0 0"/>
      <mass value="0.727"/>
      <inertia ixx="0.001122" ixy="0" ixz="0" iyy="0.001122" iyz="0" izz="0.0006412"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.16125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.042" length="0.115"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.16125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.042" length="0.115"/></geometry>
    </collision>
  </link>
  <joint name="j2s7s300_joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="j2s7s300_link_1"/>
    <origin xyz="0 0 0" rpy="3.141592653589793 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307" upper="6.283185307" velocity="0.6283185307" effort="30.5"/>
  </joint>
  <joint name="j2s7s300_joint_2" type="revolute">
    <parent link="j2s7s300_link_1"/>
    <child link="j2s7s300_link_2"/>
    <origin xyz="0 0 -0.2755" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0.8203047484" upper="5.462880559" velocity="0.6283185307" effort="30.5"/>
  </joint>
  <joint name="j2s7s300_joint_3" type="revolute">
    <parent link="j2s7s300_link_2"/>
    <child link="j2s7s300_link_3"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307" upper="6.283185307" velocity="0.6283185307" effort="30.5"/>
  </joint>
  <joint name="j2s7s300_joint_4" type="revolute">
    <parent link="j2s7s300_link_3"/>
    <child link="j2s7s300_link_4"/>
    <origin xyz="0 0 -0.41" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.5235987756" upper="5.759586532" velocity="0.6283185307" effort="30.5"/>
  </joint>
  <joint name="j2s7s300_joint_5" type="revolute">
    <parent link="j2s7s300_link_4"/>
    <child link="j2s7s300_link_5"/>
    <origin xyz="0 0 -0.0098" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307" upper="6.283185307" velocity="0.837758041" effort="6.8"/>
  </joint>
  <joint name="j2s7s300_joint_6" type="revolute">
    <parent link="j2s7s300_link_5"/>
    <child link="j2s7s300_link_6"/>
    <origin xyz="0 0 -0.31105" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="1.134464014" upper="5.148721293" velocity="0.837758041" effort="6.8"/>
  </joint>
  <joint name="j2s7s300_joint_7" type="revolute">
    <parent link="j2s7s300_link_6"/>
    <child link="j2s7s300_link_7"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307" upper="6.283185307" velocity="0.837758041" effort="6.8"/>
  </joint>
  <link name="j2s7s300_end_effector"/>
  <joint name="j2s7s300_joint_end_effector" type="fixed">
    <parent link="j2s7s300_link_7"/>
    <child link="j2s7s300_end_effector"/>
    <origin xyz="0 0 -0.26375" rpy="3.141592653589793 0 -1.5707963267948966"/>
  </joint>
  <link name="j2s7s300_link_finger_1">
    <inertial>
      <origin xyz="0.022 0 0" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="9.067e-07" ixy="0" ixz="0" iyy="3.893e-06" iyz="0" izz="3.467e-06"/>
    </inertial>
    <visual>
      <origin xyz="0.022 0 0" rpy="0 0 0"/>
      <geometry><box size="0.044 0.012 0.02"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.022 0 0" rpy="0 0 0"/>
      <geometry><box size="0.044 0.012 0.02"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.06278745426 0.006857956149 0" rpy="0 0 0.35"/>
      <geometry><box size="0.04 0.01 0.018"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.06278745426 0.006857956149 0" rpy="0 0 0.35"/>
      <geometry><box size="0.04 0.01 0.018"/></geometry>
    </collision>
  </link>
  <joint name="j2s7s300_joint_finger_1" type="revolute">
    <parent link="j2s7s300_link_7"/>
    <child link="j2s7s300_link_finger_1"/>
    <origin xyz="0 0.03 -0.21875" rpy="-3.141592653589793 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.51" velocity="1" effort="2"/>
  </joint>
  <link name="j2s7s300_link_finger_2">
    <inertial>
      <origin xyz="0.022 0 0" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="9.067e-07" ixy="0" ixz="0" iyy="3.893e-06" iyz="0" izz="3.467e-06"/>
    </inertial>
    <visual>
      <origin xyz="0.022 0 0" rpy="0 0 0"/>
      <geometry><box size="0.044 0.012 0.02"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.022 0 0" rpy="0 0 0"/>
      <geometry><box size="0.044 0.012 0.02"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.06278745426 0.006857956149 0" rpy="0 0 0.35"/>
      <geometry><box size="0.04 0.01 0.018"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.06278745426 0.006857956149 0" rpy="0 0 0.35"/>
      <geometry><box size="0.04 0.01 0.018"/></geometry>
    </collision>
  </link>
  <joint name="j2s7s300_joint_finger_2" type="revolute">
    <parent link="j2s7s300_link_7"/>
    <child link="j2s7s300_link_finger_2"/>
    <origin xyz="0.022 -0.03 -0.21875" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.51" velocity="1" effort="2"/>
  </joint>
  <link name="j2s7s300_link_finger_3">
    <inertial>
      <origin xyz="0.022 0 0" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="9.067e-07" ixy="0" ixz="0" iyy="3.893e-06" iyz="0" izz="3.467e-06"/>
    </inertial>
    <visual>
      <origin xyz="0.022 0 0" rpy="0 0 0"/>
      <geometry><box size="0.044 0.012 0.02"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.022 0 0" rpy="0 0 0"/>
      <geometry><box size="0.044 0.012 0.02"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.06278745426 0.006857956149 0" rpy="0 0 0.35"/>
      <geometry><box size="0.04 0.01 0.018"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.06278745426 0.006857956149 0" rpy="0 0 0.35"/>
      <geometry><box size="0.04 0.01 0.018"/></geometry>
    </collision>
  </link>
  <joint name="j2s7s300_joint_finger_3" type="revolute">
    <parent link="j2s7s300_link_7"/>
    <child link="j2s7s300_link_finger_3"/>
    <origin xyz="-0.022 -0.03 -0.21875" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.51" velocity="1" effort="2"/>
  </joint>
</robot>
