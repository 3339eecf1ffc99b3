<?xml version="1.0"?>
<!-- A test tree: a torso with two shared joints (a lift and a yaw) and two three-joint arms. Joint order in the
     file interleaves the arms, so the robot's joint order is the file's, not one arm after the other. -->
<robot name="two_arm_torso">
  <link name="base"/>
  <link name="lift"/><link name="torso"/><link name="chest"/>
  <link name="l_shoulder"/><link name="l_upper"/><link name="l_fore"/><link name="l_hand"/>
  <link name="r_shoulder"/><link name="r_upper"/><link name="r_fore"/><link name="r_hand"/>
  <link name="head"/>
  <joint name="torso_lift" type="prismatic">
    <parent link="base"/><child link="lift"/><origin xyz="0 0 0.4"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.3" velocity="0.2" effort="500"/>
  </joint>
  <joint name="torso_yaw" type="revolute">
    <parent link="lift"/><child link="torso"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" velocity="1.0" effort="100"/>
  </joint>
  <joint name="chest_fixed" type="fixed">
    <parent link="torso"/><child link="chest"/><origin xyz="0 0 0.3" rpy="0 0 0"/>
  </joint>
  <joint name="l_shoulder_pitch" type="revolute">
    <parent link="chest"/><child link="l_shoulder"/><origin xyz="0 0.2 0" rpy="-0.2 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" velocity="2" effort="40"/>
  </joint>
  <joint name="r_shoulder_pitch" type="revolute">
    <parent link="chest"/><child link="r_shoulder"/><origin xyz="0 -0.2 0" rpy="0.2 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" velocity="2" effort="40"/>
  </joint>
  <joint name="l_shoulder_roll" type="revolute">
    <parent link="l_shoulder"/><child link="l_upper"/><origin xyz="0 0.05 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="2" velocity="2" effort="40"/>
  </joint>
  <joint name="r_shoulder_roll" type="revolute">
    <parent link="r_shoulder"/><child link="r_upper"/><origin xyz="0 -0.05 0"/><axis xyz="-1 0 0"/>
    <limit lower="-0.5" upper="2" velocity="2" effort="40"/>
  </joint>
  <joint name="l_elbow" type="revolute">
    <parent link="l_upper"/><child link="l_fore"/><origin xyz="0.25 0 0" rpy="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="2.5" velocity="2" effort="20"/>
  </joint>
  <joint name="r_elbow" type="revolute">
    <parent link="r_upper"/><child link="r_fore"/><origin xyz="0.25 0 0" rpy="0 0 -0.1"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="0" velocity="2" effort="20"/>
  </joint>
  <joint name="l_hand_fixed" type="fixed">
    <parent link="l_fore"/><child link="l_hand"/><origin xyz="0.22 0 0"/>
  </joint>
  <joint name="r_hand_fixed" type="fixed">
    <parent link="r_fore"/><child link="r_hand"/><origin xyz="0.22 0 0"/>
  </joint>
  <joint name="head_float" type="floating">
    <parent link="chest"/><child link="head"/><origin xyz="0 0 0.2"/>
  </joint>
</robot>
