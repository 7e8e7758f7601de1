<?xml version="1.0"?>
<!-- A simple 6-DOF arm (UR-like layout, made-up dimensions): the worked example of
     docs/robots.md, "Bring your own arm". Not a model of a real robot. -->
<robot name="six_dof_arm">
  <link name="base_link">
    <inertial><origin xyz="0 0 0.03"/><mass value="4.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.015"/></inertial>
    <collision><geometry><mesh filename="package://six_dof_arm/meshes/pedestal.stl"/></geometry></collision>
  </link>
  <link name="shoulder_link">
    <inertial><origin xyz="0 0 0"/><mass value="3.7"/>
      <inertia ixx="0.010" ixy="0" ixz="0" iyy="0.010" iyz="0" izz="0.007"/></inertial>
    <collision><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.06" length="0.12"/></geometry></collision>
  </link>
  <link name="upper_arm_link">
    <inertial><origin xyz="0 0 0.225"/><mass value="8.0"/>
      <inertia ixx="0.14" ixy="0" ixz="0" iyy="0.14" iyz="0" izz="0.015"/></inertial>
    <collision><origin xyz="0 0 0.225"/><geometry><cylinder radius="0.055" length="0.45"/></geometry></collision>
  </link>
  <link name="forearm_link">
    <inertial><origin xyz="0 -0.05 0.2"/><mass value="2.4"/>
      <inertia ixx="0.035" ixy="0" ixz="0" iyy="0.035" iyz="0" izz="0.004"/></inertial>
    <collision><origin xyz="0 -0.11 0.2"/><geometry><cylinder radius="0.045" length="0.40"/></geometry></collision>
  </link>
  <link name="wrist_1_link">
    <inertial><origin xyz="0 0 0"/><mass value="1.2"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial>
    <collision><origin xyz="0 0.05 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.04" length="0.10"/></geometry></collision>
  </link>
  <link name="wrist_2_link">
    <inertial><origin xyz="0 0 0"/><mass value="1.2"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial>
    <collision><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.04" length="0.10"/></geometry></collision>
  </link>
  <link name="wrist_3_link">
    <inertial><origin xyz="0 0.05 0"/><mass value="0.25"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/></inertial>
    <collision><origin xyz="0 0.04 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.035" length="0.08"/></geometry></collision>
  </link>
  <link name="tool0"/>

  <joint name="shoulder_pan" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin xyz="0 0 0.18"/><axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" velocity="2.0" effort="150"/>
  </joint>
  <joint name="shoulder_lift" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0.12 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" velocity="2.0" effort="150"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="0 0 0.45"/><axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="2.5" effort="150"/>
  </joint>
  <joint name="wrist_1" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="0 -0.11 0.40"/><axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" velocity="3.0" effort="28"/>
  </joint>
  <joint name="wrist_2" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0.10 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" velocity="3.0" effort="28"/>
  </joint>
  <joint name="wrist_3" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.10"/><axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" velocity="3.0" effort="28"/>
  </joint>
  <joint name="tool0_fixed" type="fixed">
    <parent link="wrist_3_link"/><child link="tool0"/>
    <origin xyz="0 0.09 0" rpy="-1.5708 0 0"/>
  </joint>
</robot>
