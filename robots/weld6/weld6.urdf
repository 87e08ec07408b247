<?xml version="1.0"?>
<!--
  weld6: a 6-axis arc-welding robot in the class of the Yaskawa Motoman MA2010 (10 kg, 2010 mm reach, ~280 kg).

  Geometry: OPW parameters a1 = 0.150, a2 = -0.200, b = 0, c1 = 0.505, c2 = 0.760, c3 = 1.082, c4 = 0.100 m
  (Brandstoetter, Angerer, Hofbaur 2014). The zero posture is the manufacturer's: lower arm vertical, forearm
  horizontal pointing along +x, the wrist centre 0.200 m above the U axis. Joint axes and signs follow the
  Yaskawa/ROS-Industrial convention (S +z, L +y, U -y, R -x, B -y, T -x); weld6.yaml maps them to OPW angles.
  All joint frames are aligned with the base frame at zero, so each origin below is a plain offset.

  Limits: position ranges and maximum speeds are the MA2010 data-sheet figures as ROS-Industrial's
  motoman_ma2010_support description carries them (S +-180, L -105/+155, U -86/+160, R +-150, B -135/+90,
  T +-210 deg; 197, 190, 210, 410, 410, 610 deg/s). effort = peak link torque of the drive train in weld6.yaml
  (estimated).

  Masses, centres of mass and inertias are ESTIMATED (no published figures): boxes and cylinders sized like the
  real castings, 279 kg in total with the base. Inertias are about each link's centre of mass, link axes.
-->
<robot name="weld6">
  <link name="base_link">
    <!-- base plate and S-axis housing: does not move, kept for the total mass -->
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="68.0"/>
      <inertia ixx="1.93" ixy="0" ixz="0" iyy="1.93" iyz="0" izz="2.83"/>
    </inertial>
  </link>
  <link name="link_1_s">
    <!-- S turret with the S and L motors: cylinder r 0.26 m, h 0.50 m -->
    <inertial>
      <origin xyz="0.02 0 -0.10" rpy="0 0 0"/>
      <mass value="85.0"/>
      <inertia ixx="3.21" ixy="0" ixz="0" iyy="3.21" iyz="0" izz="2.87"/>
    </inertial>
  </link>
  <link name="link_2_l">
    <!-- lower arm: box 0.18 x 0.24 x 0.95 m -->
    <inertial>
      <origin xyz="0 0 0.33" rpy="0 0 0"/>
      <mass value="55.0"/>
      <inertia ixx="4.40" ixy="0" ixz="0" iyy="4.29" iyz="0" izz="0.41"/>
    </inertial>
  </link>
  <link name="link_3_u">
    <!-- U casing with the U and R motors, slightly behind the U axis: box 0.40 x 0.30 x 0.30 m -->
    <inertial>
      <origin xyz="-0.03 0 0.17" rpy="0 0 0"/>
      <mass value="40.0"/>
      <inertia ixx="0.60" ixy="0" ixz="0" iyy="0.83" iyz="0" izz="0.83"/>
    </inertial>
  </link>
  <link name="link_4_r">
    <!-- hollow forearm (torch cable inside) with the B and T motors at its rear: tube r 0.075 m, 1.0 m -->
    <inertial>
      <origin xyz="0.36 0 0" rpy="0 0 0"/>
      <mass value="24.0"/>
      <inertia ixx="0.10" ixy="0" ixz="0" iyy="2.03" iyz="0" izz="2.03"/>
    </inertial>
  </link>
  <link name="link_5_b">
    <!-- wrist housing around the B axis: box 0.14 m -->
    <inertial>
      <origin xyz="0.03 0 0" rpy="0 0 0"/>
      <mass value="6.5"/>
      <inertia ixx="0.0212" ixy="0" ixz="0" iyy="0.0212" iyz="0" izz="0.0212"/>
    </inertial>
  </link>
  <link name="link_6_t">
    <!-- T flange rotor: disc r 0.045 m, 0.03 m thick, 0.085 m beyond the wrist centre -->
    <inertial>
      <origin xyz="0.085 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.00081" ixy="0" ixz="0" iyy="0.000465" iyz="0" izz="0.000465"/>
    </inertial>
  </link>
  <!-- tool flange (ISO 9409): z out of the flange, x towards the ground at zero; c4 = 0.100 m from the wrist centre -->
  <link name="flange"/>

  <joint name="joint_1_s" type="revolute">
    <parent link="base_link"/>
    <child link="link_1_s"/>
    <origin xyz="0 0 0.505" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265358979" upper="3.14159265358979" effort="1779" velocity="3.43830845"/>
  </joint>
  <joint name="joint_2_l" type="revolute">
    <parent link="link_1_s"/>
    <child link="link_2_l"/>
    <origin xyz="0.150 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.83259571459405" upper="2.70526034059121" effort="2922" velocity="3.31612558"/>
  </joint>
  <joint name="joint_3_u" type="revolute">
    <parent link="link_2_l"/>
    <child link="link_3_u"/>
    <origin xyz="0 0 0.760" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.50098315671512" upper="2.79252680319093" effort="1150" velocity="3.66519143"/>
  </joint>
  <joint name="joint_4_r" type="revolute">
    <parent link="link_3_u"/>
    <child link="link_4_r"/>
    <origin xyz="0 0 0.200" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-2.61799387799149" upper="2.61799387799149" effort="178.4" velocity="7.15584993"/>
  </joint>
  <joint name="joint_5_b" type="revolute">
    <parent link="link_4_r"/>
    <child link="link_5_b"/>
    <origin xyz="1.082 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.35619449019234" upper="1.57079632679490" effort="178.4" velocity="7.15584993"/>
  </joint>
  <joint name="joint_6_t" type="revolute">
    <parent link="link_5_b"/>
    <child link="link_6_t"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-3.66519142918809" upper="3.66519142918809" effort="55.5" velocity="10.64650843"/>
  </joint>
  <joint name="flange_joint" type="fixed">
    <parent link="link_6_t"/>
    <child link="flange"/>
    <origin xyz="0.100 0 0" rpy="0 1.57079632679490 0"/>
  </joint>
</robot>
