<?xml version="1.0"?>
<!--
  tiago_like.urdf: a TIAGo-like differential-drive robot for the PyBullet plant of slip_ukf_ros.

  Written for this project (no PAL file is copied). The numbers are taken from PAL Robotics'
  public descriptions:
    - pal-robotics/pmb2_robot, pmb2_description/urdf/base/base.urdf.xacro and
      urdf/wheels/wheel.urdf.xacro: wheel radius 0.0985 m, width 0.040 m, separation 0.4044 m,
      wheel torque 6.0 N m, wheel mass 1.82362 kg (Izz 0.00839 about the spin axis, 0.00500 about the
      others), caster radius 0.025 m, base_link at wheel-axle height (base_footprint is its ground
      projection, z = -wheel_radius);
    - pal-robotics/tiago_robot, tiago_description/urdf/torso/torso.urdf.xacro: torso_fixed_link
      14.01 kg on a fixed joint at (-0.062, 0, 0.193) from base_link, torso_lift_joint prismatic
      along z at 0.597 m above it, 0 - 0.35 m, 2000 N, 0.07 m/s, torso_lift_link 6.93 kg (their
      centres of mass and inertias are simplified here). The arm's first joint is placed about
      0.155 m ahead of the lift column and 0.151 m below its frame, roughly where TIAGo's is, but on
      the centre line (y = 0) so that the robot is left-right symmetric: equal wheel torques then
      drive straight.
  Base link mass 28.27 kg with Izz 0.551 kg m^2 as given for the TIAGo base; Ixx, Iyy chosen for a
  0.25 m high body of that Izz; its centre of mass is put 0.0318 m behind the axle (batteries) so
  that the whole robot's centre of mass is over the axle with the arm forward. Arm (7.5 kg) and
  head (2.0 kg) are lumped masses. Total 62.758 kg; yaw inertia about the base centre 1.643 kg m^2
  (arm forward) to 1.241 kg m^2 (arm at +-2.75 rad), independent of the torso height.

  Frames (REP-103): x forward, y left, z up. base_link is the midpoint between the two drive-wheel
  centres, at wheel-axle height (z = 0.0985 m above the ground); its x, y is the robot position.

  Modelling choices (see slip_ukf_ros/plants/bullet.py for the measurements behind them):
    - drive-wheel collision is a sphere of the wheel radius: in PyBullet a cylinder-plane contact
      jumps between the rim's edge points and makes the robot turn (bullet3 issue #2851); a sphere
      touches the plane in exactly one point below the axle, which gives clean rolling and an exact
      contact point for the slip measurement;
    - the four casters are fixed spheres whose lowest points are on the ground; the plant makes them
      frictionless and their contacts compliant (a stand-in for PMB2's sprung suspension: the drive
      wheels keep the load, the casters take the pitch). Swivel casters would add two joints each and
      nothing to longitudinal slip;
    - torso_lift_joint is vertical, like TIAGo's: a vertical lift moves no mass horizontally, so it
      changes the roll/pitch inertia but never the yaw inertia about a vertical axis;
      arm_swing_joint (a yaw joint at the shoulder, off the base's vertical axis) carries the
      lumped arm at 0.15 m and is what changes the yaw inertia.
-->
<robot name="tiago_like">

  <material name="dark_grey"><color rgba="0.25 0.25 0.25 1"/></material>
  <material name="white"><color rgba="0.9 0.9 0.9 1"/></material>
  <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>

  <!-- Base: 28.27 kg, centre of mass 0.06 m above the axle -->
  <link name="base_link">
    <inertial>
      <origin xyz="-0.0318 0 0.06" rpy="0 0 0"/>
      <mass value="28.27"/>
      <inertia ixx="0.43" ixy="0" ixz="0" iyy="0.42" iyz="0" izz="0.551"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.27" length="0.20"/></geometry>
      <material name="white"/>
    </visual>
  </link>

  <!-- Drive wheels: axis +y, so a positive joint velocity rolls the robot forward (+x) -->
  <link name="wheel_left_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.824"/>
      <inertia ixx="0.00500" ixy="0" ixz="0" iyy="0.00839" iyz="0" izz="0.00500"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0985" length="0.04"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0985"/></geometry>
    </collision>
  </link>
  <joint name="wheel_left_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_left_link"/>
    <origin xyz="0 0.2022 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="6.0" velocity="10.15"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <link name="wheel_right_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.824"/>
      <inertia ixx="0.00500" ixy="0" ixz="0" iyy="0.00839" iyz="0" izz="0.00500"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0985" length="0.04"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0985"/></geometry>
    </collision>
  </link>
  <joint name="wheel_right_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_right_link"/>
    <origin xyz="0 -0.2022 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="6.0" velocity="10.15"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <!-- Passive casters: spheres of radius 0.025 m whose lowest point is on the ground plane -->
  <link name="caster_front_left_link">
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="2.5e-5" ixy="0" ixz="0" iyy="2.5e-5" iyz="0" izz="2.5e-5"/>
    </inertial>
    <visual><geometry><sphere radius="0.025"/></geometry><material name="dark_grey"/></visual>
    <collision><geometry><sphere radius="0.025"/></geometry></collision>
  </link>
  <joint name="caster_front_left_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_front_left_link"/>
    <origin xyz="0.17 0.102 -0.0735" rpy="0 0 0"/>
  </joint>

  <link name="caster_front_right_link">
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="2.5e-5" ixy="0" ixz="0" iyy="2.5e-5" iyz="0" izz="2.5e-5"/>
    </inertial>
    <visual><geometry><sphere radius="0.025"/></geometry><material name="dark_grey"/></visual>
    <collision><geometry><sphere radius="0.025"/></geometry></collision>
  </link>
  <joint name="caster_front_right_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_front_right_link"/>
    <origin xyz="0.17 -0.102 -0.0735" rpy="0 0 0"/>
  </joint>

  <link name="caster_back_left_link">
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="2.5e-5" ixy="0" ixz="0" iyy="2.5e-5" iyz="0" izz="2.5e-5"/>
    </inertial>
    <visual><geometry><sphere radius="0.025"/></geometry><material name="dark_grey"/></visual>
    <collision><geometry><sphere radius="0.025"/></geometry></collision>
  </link>
  <joint name="caster_back_left_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_back_left_link"/>
    <origin xyz="-0.17 0.102 -0.0735" rpy="0 0 0"/>
  </joint>

  <link name="caster_back_right_link">
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="2.5e-5" ixy="0" ixz="0" iyy="2.5e-5" iyz="0" izz="2.5e-5"/>
    </inertial>
    <visual><geometry><sphere radius="0.025"/></geometry><material name="dark_grey"/></visual>
    <collision><geometry><sphere radius="0.025"/></geometry></collision>
  </link>
  <joint name="caster_back_right_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_back_right_link"/>
    <origin xyz="-0.17 -0.102 -0.0735" rpy="0 0 0"/>
  </joint>

  <!-- Fixed torso column, 14.01 kg, behind the base centre as on TIAGo -->
  <link name="torso_fixed_link">
    <inertial>
      <origin xyz="0 0 0.30" rpy="0 0 0"/>
      <mass value="14.01"/>
      <inertia ixx="0.47" ixy="0" ixz="0" iyy="0.47" iyz="0" izz="0.10"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.30" rpy="0 0 0"/>
      <geometry><box size="0.22 0.26 0.60"/></geometry>
      <material name="white"/>
    </visual>
  </link>
  <joint name="torso_fixed_joint" type="fixed">
    <parent link="base_link"/>
    <child link="torso_fixed_link"/>
    <origin xyz="-0.062 0 0.193" rpy="0 0 0"/>
  </joint>

  <!-- Torso lift: vertical prismatic joint, 0 - 0.35 m; moving link 6.93 kg -->
  <link name="torso_lift_link">
    <inertial>
      <origin xyz="0.02 0 -0.05" rpy="0 0 0"/>
      <mass value="6.93"/>
      <inertia ixx="0.12" ixy="0" ixz="0" iyy="0.10" iyz="0" izz="0.08"/>
    </inertial>
    <visual>
      <origin xyz="0.02 0 -0.05" rpy="0 0 0"/>
      <geometry><box size="0.24 0.28 0.30"/></geometry>
      <material name="dark_grey"/>
    </visual>
  </link>
  <joint name="torso_lift_joint" type="prismatic">
    <parent link="torso_fixed_link"/>
    <child link="torso_lift_link"/>
    <origin xyz="0 0 0.597" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0" upper="0.35" effort="2000.0" velocity="0.07"/>
  </joint>

  <!-- Head: lumped 2.0 kg in front of the lift column -->
  <link name="head_link">
    <inertial>
      <mass value="2.0"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/>
    </inertial>
    <visual><geometry><sphere radius="0.12"/></geometry><material name="white"/></visual>
  </link>
  <joint name="head_joint" type="fixed">
    <parent link="torso_lift_link"/>
    <child link="head_link"/>
    <origin xyz="0.18 0 0.20" rpy="0 0 0"/>
  </joint>

  <!-- Arm: lumped 7.5 kg at 0.15 m from a yaw joint at the shoulder; q = 0 points it forward -->
  <link name="arm_link">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="7.5"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.16" iyz="0" izz="0.16"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.05" length="0.40"/></geometry>
      <material name="orange"/>
    </visual>
  </link>
  <joint name="arm_swing_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="arm_link"/>
    <origin xyz="0.155 0 -0.151" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.75" upper="2.75" effort="200.0" velocity="2.0"/>
  </joint>

</robot>
