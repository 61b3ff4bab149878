<?xml version="1.0"?>
<!--
  The planar 2R arm of Liang et al. (2022), section 4, Table 1:
    m1 = m2 = 2 kg, L1 = 0.5 m, L2 = 0.6 m, Lc1 = 0.3 m, Lc2 = 0.4 m,
    I1 = m1 Lc1^2 = 0.18 kg m^2, I2 = m2 Lc2^2 = 0.32 kg m^2 (about the centre of mass,
    normal to the plane of motion).
  Both joints turn about z; the links lie along x at q = 0. With the default gravity
  (0, 0, -9.81) the arm is horizontal (the paper's case, N = 0); with gravity
  (0, -9.81, 0) it moves in a vertical plane, angles measured from the horizontal.
  Ixx and Iyy do not enter the planar dynamics; they are set so that each link's inertia
  satisfies the triangle inequalities (a thin bar along x).
  The joint limits (+-pi) are for sampling only; tvic does not enforce them.
-->
<robot name="planar2r">
  <link name="base_link"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="100" velocity="10"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.3 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.18" iyz="0" izz="0.18"/>
    </inertial>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="100" velocity="10"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.32" iyz="0" izz="0.32"/>
    </inertial>
  </link>

  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="0.6 0 0" rpy="0 0 0"/>
  </joint>

  <link name="tip"/>
</robot>
