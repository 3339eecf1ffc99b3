<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="segment" params="name parent z axis">
    <link name="${name}">
      <visual><geometry><mesh filename="package://pkg_arm/meshes/${name}.stl"/></geometry></visual>
    </link>
    <joint name="${name}_joint" type="revolute">
      <parent link="${parent}"/><child link="${name}"/>
      <origin xyz="0 0 ${z}"/><axis xyz="${axis}"/>
      <limit lower="-2" upper="2" velocity="1.5" effort="10"/>
    </joint>
  </xacro:macro>
</robot>
