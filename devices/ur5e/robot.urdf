<?xml version="1.0"?>
<!-- Universal Robots UR5e (e-Series), written from UR's published DH parameters
     (m, rad): d1 0.1625, a2 -0.425, a3 -0.3922, d4 0.1333, d5 0.0997, d6 0.0996;
     alpha1 pi/2, alpha4 pi/2, alpha5 -pi/2, every other a, d, alpha zero.

     Frames. Each link frame is the DH frame i-1 turned by its joint (z = joint axis), so
     joint i+1's <origin> is DH row i, Tz(d) Tx(a) Rx(alpha), and the chain base_link ->
     tool0 is exactly the DH product. base_link is the controller's base frame (the frame
     of RTDE actual_TCP_pose; not ROS' base_link, which is turned by pi about z) and tool0
     is the tool flange, z out of the flange: with a zero TCP offset, actual_TCP_pose is the
     pose of tool0 in base_link.

     Limits. Every joint turns +-2 pi (+-360 deg, UR5e datasheet) except the elbow, limited
     to +-pi: beyond that the forearm folds through the upper arm (self-collision), the same
     restriction UR's own ROS description makes. Joint speed pi rad/s (180 deg/s) on every
     joint; torques 150 N m (size-3 joints) and 28 N m (size-1 wrists).

     Collision geometry: one cylinder per link around its DH segment (envelopes, not the
     housings' exact offsets). Inertials: UR's published masses and centres of mass
     (re-expressed in these link frames), with solid-cylinder inertia of the primitive. -->
<robot name="ur5e">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.008476" ixy="0" ixz="0" iyy="0.008476" iyz="0" izz="0.011552"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><cylinder radius="0.076" length="0.09"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><cylinder radius="0.076" length="0.09"/></geometry>
    </collision>
  </link>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 -0.00193 0.13689" rpy="1.5707963267948966 0 0"/>
      <mass value="3.761"/>
      <inertia ixx="0.0115739" ixy="0" ixz="0" iyy="0.0115739" iyz="0" izz="0.0108618"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1625" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.076" length="0.14"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.1625" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.076" length="0.14"/></geometry>
    </collision>
  </link>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="-0.2125 0 0.11336" rpy="0 1.5707963267948966 0"/>
      <mass value="8.058"/>
      <inertia ixx="0.128542" ixy="0" ixz="0" iyy="0.128542" iyz="0" izz="0.0145044"/>
    </inertial>
    <visual>
      <origin xyz="-0.2125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.425"/></geometry>
    </visual>
    <collision>
      <origin xyz="-0.2125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.425"/></geometry>
    </collision>
  </link>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.2422 0 0.0265" rpy="0 1.5707963267948966 0"/>
      <mass value="2.846"/>
      <inertia ixx="0.037922" ixy="0" ixz="0" iyy="0.037922" iyz="0" izz="0.00288157"/>
    </inertial>
    <visual>
      <origin xyz="-0.1961 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.3922"/></geometry>
    </visual>
    <collision>
      <origin xyz="-0.1961 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.3922"/></geometry>
    </collision>
  </link>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 -0.01634 0.1315" rpy="0 0 0"/>
      <mass value="1.37"/>
      <inertia ixx="0.00272218" ixy="0" ixz="0" iyy="0.00272218" iyz="0" izz="0.00138713"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0667" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1333"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.0667" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1333"/></geometry>
    </collision>
  </link>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0.01634 0.0979" rpy="0 0 0"/>
      <mass value="1.3"/>
      <inertia ixx="0.00173497" ixy="0" ixz="0" iyy="0.00173497" iyz="0" izz="0.00131625"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0499" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.0997"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.0499" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.0997"/></geometry>
    </collision>
  </link>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 0.098441" rpy="0 0 0"/>
      <mass value="0.365"/>
      <inertia ixx="0.000430059" ixy="0" ixz="0" iyy="0.000430059" iyz="0" izz="0.000256641"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0498" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.0996"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.0498" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.0996"/></geometry>
    </collision>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="150.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.1625" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="150.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="3.141592653589793" effort="150.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="28.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.1333" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="28.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.0997" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="28.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <!-- Tool flange: DH row 6, Tz(d6). -->
  <link name="tool0"/>
  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.0996" rpy="0 0 0"/>
  </joint>
</robot>
