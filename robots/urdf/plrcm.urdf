<?xml version="1.0"?>
<!--
  The 8-axis PLRCM of Funda, Taylor et al. (IEEE T-RA 1996), Section V-A, eq. (23)-(25), as a URDF:
  the same kinematics as robots/plrcm.yaml, written for ccmc's URDF import (metres and radians).
  robots/plrcm-urdf.yaml is this file converted by ccmc import-urdf (the command is in the
  README, section Interfaces; XML comments cannot hold its double-dash options).
  Joint limits are ccmc's choice (the paper gives none); theta7 and theta8 are continuous.
-->
<robot name="plrcm">
  <link name="base_link">
    <inertial>
      <mass value="20.0"/>
      <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>
    </inertial>
  </link>
  <link name="stage_x"/>
  <link name="stage_y"/>
  <link name="stage_z"/>
  <link name="linkage_x"/>
  <link name="linkage_y"/>
  <link name="carrier"/>
  <link name="instrument">
    <visual>
      <origin xyz="0 0 -0.08" rpy="0 0 0"/>
      <geometry><cylinder radius="0.005" length="0.16"/></geometry>
    </visual>
  </link>
  <link name="camera_stage"/>
  <link name="camera"/>
  <link name="gaze"/>

  <!-- 3-axis XYZ stage: d1 d2 d3 -->
  <joint name="d1" type="prismatic">
    <parent link="base_link"/>
    <child link="stage_x"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.1" upper="0.1" effort="100" velocity="0.05"/>
  </joint>
  <joint name="d2" type="prismatic">
    <parent link="stage_x"/>
    <child link="stage_y"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.1" upper="0.1" effort="100" velocity="0.05"/>
  </joint>
  <joint name="d3" type="prismatic">
    <parent link="stage_y"/>
    <child link="stage_z"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.1" upper="0.1" effort="100" velocity="0.05"/>
  </joint>

  <!-- parallel four-bar RCM linkage: theta4 about x, theta5 about y, through the RCM point -->
  <joint name="theta4" type="revolute">
    <parent link="stage_z"/>
    <child link="linkage_x"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.2" upper="1.2" effort="50" velocity="0.5"/>
  </joint>
  <joint name="theta5" type="revolute">
    <parent link="linkage_x"/>
    <child link="linkage_y"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1.2" effort="50" velocity="0.5"/>
  </joint>

  <!-- instrument carrier: R(x, -31 deg) of eq. (23), then d6 along and theta7 about the instrument -->
  <joint name="d6" type="prismatic">
    <parent link="linkage_y"/>
    <child link="carrier"/>
    <origin xyz="0 0 0" rpy="-0.5410520681182421 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.1" upper="0.1" effort="50" velocity="0.05"/>
  </joint>
  <joint name="theta7" type="continuous">
    <parent link="carrier"/>
    <child link="instrument"/>
    <axis xyz="0 0 1"/>
  </joint>

  <!-- eTc = T(z, -165.464 mm) R(x, 150 deg), eq. (24): the 30-degree laparoscope's camera -->
  <joint name="camera_mount" type="fixed">
    <parent link="instrument"/>
    <child link="camera_stage"/>
    <origin xyz="0 0 -0.165464" rpy="2.6179938779914944 0 0"/>
  </joint>
  <joint name="theta8" type="continuous">
    <parent link="camera_stage"/>
    <child link="camera"/>
    <axis xyz="0 0 1"/>
  </joint>

  <!-- cTg = T(z, 30 mm) R(y, 180 deg), eq. (25) -->
  <joint name="gaze_point" type="fixed">
    <parent link="camera"/>
    <child link="gaze"/>
    <origin xyz="0 0 0.030" rpy="0 3.141592653589793 0"/>
  </joint>

  <transmission name="theta8_drive">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="theta8"><hardwareInterface>PositionJointInterface</hardwareInterface></joint>
    <actuator name="theta8_motor"><mechanicalReduction>50</mechanicalReduction></actuator>
  </transmission>
</robot>
