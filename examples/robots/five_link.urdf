<?xml version="1.0"?>
<!-- The five-link planar walker of gaitopt's five_link preset (the paper's Table 1),
     written as a URDF for gaitopt: a torso on two legs of thigh and shin, hips and
     knees actuated, point feet. ROS frames: x forward, y left, z up; every joint turns
     about y. Centres of mass at mid-link; the inertias about the y axis through the
     centres of mass are the preset's (the torso a uniform rod). -->
<robot name="five_link">
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.102"/>
      <mass value="5.9"/>
      <inertia ixx="0.0204612" ixy="0" ixz="0" iyy="0.0204612" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.102"/>
      <geometry><cylinder radius="0.03" length="0.204"/></geometry>
    </visual>
  </link>
  <link name="torso_top"/>
  <joint name="torso_top_frame" type="fixed">
    <parent link="torso"/>
    <child link="torso_top"/>
    <origin xyz="0 0 0.204" rpy="0 0 0"/>
  </joint>
  <link name="left_thigh">
    <inertial>
      <origin xyz="0 0 -0.206"/>
      <mass value="13.2"/>
      <inertia ixx="0.56" ixy="0" ixz="0" iyy="0.56" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.206"/>
      <geometry><cylinder radius="0.03" length="0.412"/></geometry>
    </visual>
  </link>
  <link name="left_shin">
    <inertial>
      <origin xyz="0 0 -0.1925"/>
      <mass value="7.7"/>
      <inertia ixx="0.28" ixy="0" ixz="0" iyy="0.28" iyz="0" izz="0.003"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1925"/>
      <geometry><cylinder radius="0.03" length="0.385"/></geometry>
    </visual>
  </link>
  <link name="left_foot"/>
  <joint name="left_hip" type="revolute">
    <parent link="torso"/>
    <child link="left_thigh"/>
    <origin xyz="0 0.1 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="150" velocity="10"/>
  </joint>
  <joint name="left_knee" type="revolute">
    <parent link="left_thigh"/>
    <child link="left_shin"/>
    <origin xyz="0 0 -0.412" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="150" velocity="10"/>
  </joint>
  <joint name="left_ankle_frame" type="fixed">
    <parent link="left_shin"/>
    <child link="left_foot"/>
    <origin xyz="0 0 -0.385" rpy="0 0 0"/>
  </joint>
  <link name="right_thigh">
    <inertial>
      <origin xyz="0 0 -0.206"/>
      <mass value="13.2"/>
      <inertia ixx="0.56" ixy="0" ixz="0" iyy="0.56" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.206"/>
      <geometry><cylinder radius="0.03" length="0.412"/></geometry>
    </visual>
  </link>
  <link name="right_shin">
    <inertial>
      <origin xyz="0 0 -0.1925"/>
      <mass value="7.7"/>
      <inertia ixx="0.28" ixy="0" ixz="0" iyy="0.28" iyz="0" izz="0.003"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1925"/>
      <geometry><cylinder radius="0.03" length="0.385"/></geometry>
    </visual>
  </link>
  <link name="right_foot"/>
  <joint name="right_hip" type="revolute">
    <parent link="torso"/>
    <child link="right_thigh"/>
    <origin xyz="0 -0.1 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="150" velocity="10"/>
  </joint>
  <joint name="right_knee" type="revolute">
    <parent link="right_thigh"/>
    <child link="right_shin"/>
    <origin xyz="0 0 -0.412" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="150" velocity="10"/>
  </joint>
  <joint name="right_ankle_frame" type="fixed">
    <parent link="right_shin"/>
    <child link="right_foot"/>
    <origin xyz="0 0 -0.385" rpy="0 0 0"/>
  </joint>
</robot>
