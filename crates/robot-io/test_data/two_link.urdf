<?xml version="1.0"?>
<!-- Planar two-link arm for hand-computed checks: link lengths 0.5 m and 0.3 m, base height 0.1 m.
     tip = (0.5 cos q1 + 0.3 cos(q1 + q2), 0.5 sin q1 + 0.3 sin(q1 + q2), 0.1). -->
<robot name="two_link">
  <link name="base"/>
  <link name="upper">
    <collision>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <geometry><box size="0.5 0.05 0.05"/></geometry>
    </collision>
  </link>
  <link name="fore">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://two_link/meshes/fore.stl" scale="1 1 1"/></geometry>
    </collision>
  </link>
  <link name="tip"/>
  <joint name="shoulder" type="revolute">
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="upper"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="10" velocity="2"/>
  </joint>
  <joint name="elbow" type="continuous">
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <parent link="upper"/>
    <child link="fore"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <parent link="fore"/>
    <child link="tip"/>
  </joint>
</robot>
