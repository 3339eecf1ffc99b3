<?xml version="1.0"?>
<!-- A test arm with a revolute mimic joint on its chain (a parallel linkage: "coupled" turns by -0.5 q_lift + 0.1
     whenever "lift" turns) and a second point on a prismatic mimic finger. -->
<robot name="mimic_arm">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/><link name="l5"/><link name="tip"/>
  <link name="finger_l"/><link name="finger_r"/>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.2"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" velocity="2" effort="50"/></joint>
  <joint name="lift" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.1" rpy="0.2 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" velocity="2" effort="50"/></joint>
  <joint name="coupled" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0.3 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" velocity="2" effort="50"/>
    <mimic joint="lift" multiplier="-0.5" offset="0.1"/></joint>
  <joint name="elbow" type="revolute"><parent link="l3"/><child link="l4"/><origin xyz="0.25 0 0.02"/>
    <axis xyz="0 0.6 0.8"/><limit lower="-2" upper="2" velocity="2" effort="50"/></joint>
  <joint name="wrist" type="revolute"><parent link="l4"/><child link="l5"/><origin xyz="0.1 0 0"/>
    <axis xyz="1 0 0.3"/><limit lower="-2" upper="2" velocity="2" effort="20"/></joint>
  <joint name="tip_fixed" type="fixed"><parent link="l5"/><child link="tip"/><origin xyz="0.12 0.05 0"/></joint>
  <joint name="finger_l_joint" type="prismatic"><parent link="tip"/><child link="finger_l"/>
    <origin xyz="0.02 0.01 0"/><axis xyz="0 1 0"/><limit lower="0" upper="0.04" velocity="0.1" effort="10"/></joint>
  <joint name="finger_r_joint" type="prismatic"><parent link="tip"/><child link="finger_r"/>
    <origin xyz="0.02 -0.01 0"/><axis xyz="0 -1 0"/><limit lower="0" upper="0.04" velocity="0.1" effort="10"/>
    <mimic joint="finger_l_joint" multiplier="1.0"/></joint>
</robot>
