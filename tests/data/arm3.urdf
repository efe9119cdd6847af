<?xml version="1.0"?>
<!-- A hand-written test model for robots.from_urdf: a 3-joint arm (yaw, then two pitch joints)
     with a tool frame and a one-finger gripper (a prismatic joint, to lock). Links are uniform
     rods of 1 kg (inertia m l^2 / 12 about their centre, lengths 0.3, 0.4, 0.3 m); geometry is
     primitives only, so the model needs no mesh files. Effort limits 20, 15 and 5 N m. -->
<robot name="arm3">
  <link name="base_link">
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.15"/>
      <mass value="1.0"/>
      <inertia ixx="0.0075" iyy="0.0075" izz="0.0005" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><origin xyz="0 0 0.15"/><geometry><box size="0.04 0.04 0.3"/></geometry></visual>
    <collision><origin xyz="0 0 0.15"/><geometry><box size="0.04 0.04 0.3"/></geometry></collision>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 0.2"/>
      <mass value="1.0"/>
      <inertia ixx="0.01333" iyy="0.01333" izz="0.0005" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><origin xyz="0 0 0.2"/><geometry><box size="0.04 0.04 0.4"/></geometry></visual>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0 0 0.15"/>
      <mass value="1.0"/>
      <inertia ixx="0.0075" iyy="0.0075" izz="0.0005" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><origin xyz="0 0 0.15"/><geometry><box size="0.04 0.04 0.3"/></geometry></visual>
  </link>
  <link name="tool0"/>
  <link name="finger">
    <inertial>
      <mass value="0.05"/>
      <inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><geometry><sphere radius="0.01"/></geometry></visual>
  </link>

  <joint name="yaw" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.05"/><axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="20" velocity="3"/>
  </joint>
  <joint name="shoulder" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="15" velocity="3"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="5" velocity="3"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="link3"/><child link="tool0"/>
    <origin xyz="0 0 0.3"/>
  </joint>
  <joint name="finger_joint" type="prismatic">
    <parent link="link3"/><child link="finger"/>
    <origin xyz="0.02 0 0.3"/><axis xyz="1 0 0"/>
    <limit lower="0.01" upper="0.04" effort="2" velocity="0.1"/>
  </joint>
</robot>
