<?xml version="1.0"?>
<!-- Generic UR5-like 6R arm for assistio core tests and demos.
     Link lengths follow the published UR5 DH parameters (d1 0.089159, a2 0.425,
     a3 0.39225, d4 0.10915, d5 0.09465, d6 0.0823); every joint frame is axis-aligned
     at q = 0 (arm stretched along +x, z up) so poses can be checked by hand.
     Inertials are solid cylinders matching the collision primitives. -->
<robot name="generic-6dof">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.0445" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.00826533" ixy="0" ixz="0" iyy="0.00826533" iyz="0" izz="0.01125"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0445" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.089"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.0445" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.089"/></geometry>
    </collision>
  </link>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0.06 0" rpy="1.5707963267948966 0 0"/>
      <mass value="3.7"/>
      <inertia ixx="0.0102675" ixy="0" ixz="0" iyy="0.0102675" iyz="0" izz="0.00666"/>
    </inertial>
    <visual>
      <origin xyz="0 0.06 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.15"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.06 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.15"/></geometry>
    </collision>
  </link>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0.2125 0 0" rpy="0 1.5707963267948966 0"/>
      <mass value="8.393"/>
      <inertia ixx="0.132451" ixy="0" ixz="0" iyy="0.132451" iyz="0" izz="0.012237"/>
    </inertial>
    <visual>
      <origin xyz="0.2125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.054" length="0.425"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.2125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.054" length="0.425"/></geometry>
    </collision>
  </link>
  <link name="forearm_link">
    <inertial>
      <origin xyz="0.196125 0 0" rpy="0 1.5707963267948966 0"/>
      <mass value="2.275"/>
      <inertia ixx="0.0300793" ixy="0" ixz="0" iyy="0.0300793" iyz="0" izz="0.00182"/>
    </inertial>
    <visual>
      <origin xyz="0.196125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.39225"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.196125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.39225"/></geometry>
    </collision>
  </link>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0.0465 0" rpy="1.5707963267948966 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.00171676" ixy="0" ixz="0" iyy="0.00171676" iyz="0" izz="0.0009752"/>
    </inertial>
    <visual>
      <origin xyz="0 0.0465 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.11"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.0465 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.11"/></geometry>
    </collision>
  </link>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 -0.0475" rpy="0 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.00171676" ixy="0" ixz="0" iyy="0.00171676" iyz="0" izz="0.0009752"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.0475" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.11"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0475" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.11"/></geometry>
    </collision>
  </link>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0.0473 0" rpy="1.5707963267948966 0 0"/>
      <mass value="0.1879"/>
      <inertia ixx="0.000142784" ixy="0" ixz="0" iyy="0.000142784" iyz="0" izz="0.000132117"/>
    </inertial>
    <visual>
      <origin xyz="0 0.0473 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.07"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.0473 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.07"/></geometry>
    </collision>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.15" effort="150.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0.13585 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.15" effort="150.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0.425 -0.1197 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="3.15" effort="150.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="0.39225 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.2" effort="28.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.2" effort="28.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 -0.09465" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.2" effort="28.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <!-- Tool flange: z out of the flange (along +y of wrist_3_link at q = 0). -->
  <link name="tool0"/>
  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0.0823 0" rpy="-1.5707963267948966 0 0"/>
  </joint>
</robot>
