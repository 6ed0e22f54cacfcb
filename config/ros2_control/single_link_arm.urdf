<?xml version="1.0"?>
<!--
  ros2_control example (ROS 2 Jazzy): the paper's one-link arm (config/paper.yaml, /plant),

      M q'' + 1/2 m_1 g l sin q = u,   M = 0.5 kg m^2, m_1 = 1 kg, l = 1 m, g = 9.8 m/s^2,

  as a URDF with its ros2_control system. q = 0 is the link hanging straight down (the
  gravity term 1/2 m_1 g l sin q is a pendulum's with the centre of mass at l/2): the link
  points along -z of base_link, gravity is -z, and joint1 turns about y, so the centre of
  mass at (0, 0, -l/2) moves to (-l/2 sin q, 0, -l/2 cos q), potential -1/2 m_1 g l cos q.
  The inertia about the joint is the paper's M: iyy about the centre of mass is
  M - m_1 (l/2)^2 = 0.25 kg m^2 (parallel axes). tests/unit/test_ros2_control_files.py checks the
  numbers against config/paper.yaml and the controllers of controllers.yaml.
-->
<robot name="single_link_arm">
  <!-- the joint 1.5 m above the ground, clear of it with the link hanging down -->
  <link name="world"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 1.5" rpy="0 0 0"/>
  </joint>

  <!-- the arm's mount, fixed: no inertia of its own -->
  <link name="base_link">
    <visual>
      <geometry>
        <box size="0.1 0.1 0.1"/>
      </geometry>
    </visual>
  </link>

  <!-- effort: torque_limit_n_m (|u|); velocity, lower/upper: the controller's
       state_velocity_limit_rad_s and state_position_limit_rad (plausibility bounds) -->
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="200.0" velocity="1000.0" lower="-100.0" upper="100.0"/>
  </joint>

  <!-- m_1 = 1 kg, l = 1 m, centre of mass at l/2; inertia about the joint M = 0.5 kg m^2 -->
  <link name="link1">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.25" ixy="0" ixz="0" iyy="0.25" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <geometry>
        <cylinder length="1.0" radius="0.02"/>
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <geometry>
        <cylinder length="1.0" radius="0.02"/>
      </geometry>
    </collision>
  </link>

  <!-- the link's tip, l from the joint -->
  <joint name="link1_to_tip" type="fixed">
    <parent link="link1"/>
    <child link="tip"/>
    <origin xyz="0 0 -1.0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>

  <ros2_control name="SingleLinkArm" type="system">
    <hardware>
      <!-- mock_components/GenericSystem checks the plumbing (controller manager, the
           broadcaster's joint_states, the effort controller's commands) without hardware: it
           mirrors a command only to a state interface of the same name, so here the state
           stays at its initial value. Replace it by the real arm's hardware interface
           plugin (<plugin>my_arm_hardware/MyArmSystem</plugin>, with its own <param>s). -->
      <plugin>mock_components/GenericSystem</plugin>
    </hardware>
    <joint name="joint1">
      <!-- the effort command is the paper's v, the input of the actuator with hysteresis:
           |v| <= command_limit (config/paper.yaml /plant and /controller: 100) -->
      <command_interface name="effort">
        <param name="min">-100.0</param>
        <param name="max">100.0</param>
      </command_interface>
      <!-- initial_state [zeta_1(0), zeta_2(0)] = [0.5 rad, 0 rad/s] -->
      <state_interface name="position">
        <param name="initial_value">0.5</param>
      </state_interface>
      <state_interface name="velocity">
        <param name="initial_value">0.0</param>
      </state_interface>
    </joint>
  </ros2_control>
</robot>
