# ros2_control example (ROS 2 Jazzy): the controller manager's configuration for the one-link
# arm of single_link_arm.urdf, with the topics the project's nodes use, so that ros2_control
# can stand in for the plant node (hardware) or host a controller next to it:
#   joint_state_broadcaster  publishes sensor_msgs/JointState on joint_states
#                            (hyst_node_common.topics.STATE_TOPIC_NAME)
#   effort_controller        takes std_msgs/Float64MultiArray on effort_controller/commands
#                            (~/commands of the controller named effort_controller:
#                            hyst_node_common.topics.COMMAND_TOPIC_NAME), one value per joint
# Both names are relative: in a namespace (`-r __ns:=/arm1`) they move with it, as the
# project's nodes do. The keys /**/name apply to the node of that name in any namespace.
# Use it with the controller manager (package controller_manager, ros2_control_node) and the
# robot description of single_link_arm.urdf (tests/unit/test_ros2_control_files.py checks both
# against config/paper.yaml and the project's topic names).
/**/controller_manager:
  ros__parameters:
    update_rate: 1000  # Hz: the project's control period, 0.001 s (control_period_s)

    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster

    effort_controller:
      type: effort_controllers/JointGroupEffortController

# every state interface of every joint of the robot description (position, velocity)
/**/joint_state_broadcaster:
  ros__parameters:
    use_local_topics: false  # joint_states, not joint_state_broadcaster/joint_states

/**/effort_controller:
  ros__parameters:
    joints:
      - joint1  # config/paper.yaml /plant and /controller joint_name
