<?xml version="1.0"?>
<!-- A test arm: a linear rail (prismatic, along a tilted axis), then four revolute joints with axes along x, -y,
     a tilted axis and z, a continuous wrist, fixed joints between them, and a gripper finger (prismatic, mimic)
     that no point uses. Origins carry general rpy. -->
<robot name="rail_arm">
  <link name="world"/>
  <link name="carriage"/>
  <link name="shoulder"/>
  <link name="upper"/>
  <link name="upper_end"/>
  <link name="fore"/>
  <link name="wrist"/>
  <link name="hand"/>
  <link name="tool"/>
  <link name="finger_a"/>
  <link name="finger_b"/>
  <gazebo reference="hand"><material>Gazebo/Grey</material></gazebo>
  <joint name="rail" type="prismatic">
    <parent link="world"/><child link="carriage"/>
    <origin xyz="0.1 -0.2 0.05" rpy="0 0 0.3"/>
    <axis xyz="1 0.2 0"/>
    <limit lower="-0.4" upper="0.6" velocity="0.5" effort="200"/>
  </joint>
  <joint name="shoulder_yaw" type="revolute">
    <parent link="carriage"/><child link="shoulder"/>
    <origin xyz="0 0 0.2" rpy="0.1 -0.05 0.2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" velocity="2.0" effort="80"/>
  </joint>
  <joint name="shoulder_pitch" type="revolute">
    <parent link="shoulder"/><child link="upper"/>
    <origin xyz="0.03 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.8" upper="1.8" velocity="2.0" effort="80"/>
  </joint>
  <joint name="upper_fixed" type="fixed">
    <parent link="upper"/><child link="upper_end"/>
    <origin xyz="0 0.02 0.35" rpy="0.2 0.1 -0.1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_end"/><child link="fore"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0.3 0.4 0.866"/>
    <limit lower="-2.6" upper="2.6" velocity="2.5" effort="40"/>
  </joint>
  <joint name="wrist_pitch" type="revolute">
    <parent link="fore"/><child link="wrist"/>
    <origin xyz="0.3 0 0.01" rpy="1.5707963267948966 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.0" upper="2.0" velocity="3.0" effort="10"/>
  </joint>
  <joint name="wrist_roll" type="continuous">
    <parent link="wrist"/><child link="hand"/>
    <origin xyz="0.05 0 0" rpy="0 0.3 0"/>
    <axis xyz="0 0 -1"/>
    <limit velocity="4.0" effort="5"/>
  </joint>
  <joint name="tool_fixed" type="fixed">
    <parent link="hand"/><child link="tool"/>
    <origin xyz="0 0.01 0.12" rpy="0 0 0"/>
  </joint>
  <joint name="finger_a_joint" type="prismatic">
    <parent link="hand"/><child link="finger_a"/>
    <origin xyz="0 0.02 0.08"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" velocity="0.1" effort="20"/>
  </joint>
  <joint name="finger_b_joint" type="prismatic">
    <parent link="hand"/><child link="finger_b"/>
    <origin xyz="0 -0.02 0.08"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" velocity="0.1" effort="20"/>
    <mimic joint="finger_a_joint" multiplier="1" offset="0"/>
  </joint>
</robot>
