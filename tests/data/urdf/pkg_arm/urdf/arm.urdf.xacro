<?xml version="1.0"?>
<!-- A test xacro: a three-joint arm from a macro, with an include found through $(find pkg_arm). -->
<robot name="xacro_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:include filename="$(find pkg_arm)/urdf/link.xacro"/>
  <xacro:property name="seg_len" value="0.3"/>
  <link name="base"/>
  <xacro:segment name="s1" parent="base" z="0.1" axis="0 0 1"/>
  <xacro:segment name="s2" parent="s1" z="${seg_len}" axis="0 1 0"/>
  <xacro:segment name="s3" parent="s2" z="${seg_len}" axis="0 1 0"/>
  <link name="tip"/>
  <joint name="tip_fixed" type="fixed"><parent link="s3"/><child link="tip"/><origin xyz="0 0 0.2"/></joint>
</robot>
