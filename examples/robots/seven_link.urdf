<?xml version="1.0"?>
<!-- A seven-link planar biped with feet, written as a URDF for gaitopt: a torso (head, arms
     and trunk) on two legs of thigh, shank and foot, with hips, knees and ankles actuated.
     ROS frames: x forward, y left, z up; every joint turns about y.

     Numbers: a 70 kg, 1.75 m adult from the anthropometric table of D. A. Winter,
     "Biomechanics and Motor Control of Human Movement", 4th ed., Wiley, 2009, Table 4.1
     (segment mass / total mass, centre of mass from the proximal end / segment length,
     radius of gyration about the centre of mass / segment length; segment length /
     height from its Figure 4.1):
       HAT (head, arms, trunk): mass 0.678, hip to shoulder 0.288 H, CoM 0.626, gyration 0.496
       thigh: mass 0.100, 0.245 H, CoM 0.433, gyration 0.323
       shank: mass 0.0465, 0.246 H, CoM 0.433, gyration 0.302
       foot: mass 0.0145, ankle height 0.039 H, foot length 0.152 H, CoM midway between the
             ankle and the second metatarsal head, gyration 0.475 of that distance.
     Rounded values used below (kg, m, kg m^2):
       torso 47.46, length 0.504, CoM 0.3155 above the hip, I 2.966
       thigh 7.0, 0.42875, CoM 0.1856 below the hip, I 0.1343
       shank 3.255, 0.4305, CoM 0.1864 below the knee, I 0.0550
       foot 1.015, ankle height 0.06825, CoM 0.075 ahead of and 0.034 below the ankle, I 0.00625;
       heel 0.05 behind and toe 0.216 ahead of the ankle, on the sole.
     The model's contact is the point of the sole under the ankle (the <gaitopt> element
     below); the heel and toe frames are for drawing and for multi-contact feet. -->
<robot name="seven_link">
  <gaitopt contacts="left_sole right_sole"/>
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.3155" rpy="0 0 0"/>
      <mass value="47.46"/>
      <inertia ixx="2.966" ixy="0" ixz="0" iyy="2.966" iyz="0" izz="0.5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.252"/>
      <geometry><cylinder radius="0.12" length="0.504"/></geometry>
    </visual>
  </link>
  <link name="neck"/>
  <joint name="neck_frame" type="fixed">
    <parent link="torso"/>
    <child link="neck"/>
    <origin xyz="0 0 0.504" rpy="0 0 0"/>
  </joint>
  <link name="left_thigh">
    <inertial>
      <origin xyz="0 0 -0.1856" rpy="0 0 0"/>
      <mass value="7.0"/>
      <inertia ixx="0.1343" ixy="0" ixz="0" iyy="0.1343" iyz="0" izz="0.03"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.214375"/>
      <geometry><cylinder radius="0.06" length="0.42875"/></geometry>
    </visual>
  </link>
  <link name="left_shank">
    <inertial>
      <origin xyz="0 0 -0.1864" rpy="0 0 0"/>
      <mass value="3.255"/>
      <inertia ixx="0.055" ixy="0" ixz="0" iyy="0.055" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.21525"/>
      <geometry><cylinder radius="0.045" length="0.4305"/></geometry>
    </visual>
  </link>
  <link name="left_foot">
    <inertial>
      <origin xyz="0.075 0 -0.034" rpy="0 0 0"/>
      <mass value="1.015"/>
      <inertia ixx="0.00625" ixy="0" ixz="0" iyy="0.00625" iyz="0" izz="0.00625"/>
    </inertial>
    <visual>
      <origin xyz="0.083 0 -0.034"/>
      <geometry><box size="0.266 0.09 0.06825"/></geometry>
    </visual>
  </link>
  <link name="left_sole"/>
  <link name="left_heel"/>
  <link name="left_toe"/>
  <joint name="left_hip" type="revolute">
    <parent link="torso"/>
    <child link="left_thigh"/>
    <origin xyz="0 0.09 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="250" velocity="10"/>
  </joint>
  <joint name="left_knee" type="revolute">
    <parent link="left_thigh"/>
    <child link="left_shank"/>
    <origin xyz="0 0 -0.42875" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="250" velocity="10"/>
  </joint>
  <joint name="left_ankle" type="revolute">
    <parent link="left_shank"/>
    <child link="left_foot"/>
    <origin xyz="0 0 -0.4305" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="150" velocity="10"/>
  </joint>
  <joint name="left_sole_frame" type="fixed">
    <parent link="left_foot"/>
    <child link="left_sole"/>
    <origin xyz="0 0 -0.06825" rpy="0 0 0"/>
  </joint>
  <joint name="left_heel_frame" type="fixed">
    <parent link="left_foot"/>
    <child link="left_heel"/>
    <origin xyz="-0.05 0 -0.06825" rpy="0 0 0"/>
  </joint>
  <joint name="left_toe_frame" type="fixed">
    <parent link="left_foot"/>
    <child link="left_toe"/>
    <origin xyz="0.216 0 -0.06825" rpy="0 0 0"/>
  </joint>
  <link name="right_thigh">
    <inertial>
      <origin xyz="0 0 -0.1856" rpy="0 0 0"/>
      <mass value="7.0"/>
      <inertia ixx="0.1343" ixy="0" ixz="0" iyy="0.1343" iyz="0" izz="0.03"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.214375"/>
      <geometry><cylinder radius="0.06" length="0.42875"/></geometry>
    </visual>
  </link>
  <link name="right_shank">
    <inertial>
      <origin xyz="0 0 -0.1864" rpy="0 0 0"/>
      <mass value="3.255"/>
      <inertia ixx="0.055" ixy="0" ixz="0" iyy="0.055" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.21525"/>
      <geometry><cylinder radius="0.045" length="0.4305"/></geometry>
    </visual>
  </link>
  <link name="right_foot">
    <inertial>
      <origin xyz="0.075 0 -0.034" rpy="0 0 0"/>
      <mass value="1.015"/>
      <inertia ixx="0.00625" ixy="0" ixz="0" iyy="0.00625" iyz="0" izz="0.00625"/>
    </inertial>
    <visual>
      <origin xyz="0.083 0 -0.034"/>
      <geometry><box size="0.266 0.09 0.06825"/></geometry>
    </visual>
  </link>
  <link name="right_sole"/>
  <link name="right_heel"/>
  <link name="right_toe"/>
  <joint name="right_hip" type="revolute">
    <parent link="torso"/>
    <child link="right_thigh"/>
    <origin xyz="0 -0.09 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="250" velocity="10"/>
  </joint>
  <joint name="right_knee" type="revolute">
    <parent link="right_thigh"/>
    <child link="right_shank"/>
    <origin xyz="0 0 -0.42875" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="250" velocity="10"/>
  </joint>
  <joint name="right_ankle" type="revolute">
    <parent link="right_shank"/>
    <child link="right_foot"/>
    <origin xyz="0 0 -0.4305" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="150" velocity="10"/>
  </joint>
  <joint name="right_sole_frame" type="fixed">
    <parent link="right_foot"/>
    <child link="right_sole"/>
    <origin xyz="0 0 -0.06825" rpy="0 0 0"/>
  </joint>
  <joint name="right_heel_frame" type="fixed">
    <parent link="right_foot"/>
    <child link="right_heel"/>
    <origin xyz="-0.05 0 -0.06825" rpy="0 0 0"/>
  </joint>
  <joint name="right_toe_frame" type="fixed">
    <parent link="right_foot"/>
    <child link="right_toe"/>
    <origin xyz="0.216 0 -0.06825" rpy="0 0 0"/>
  </joint>
</robot>
