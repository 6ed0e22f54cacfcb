"""
Topic names and QoS of the hyst nodes: the one place each is defined.

The names follow ros2_control where it has one: the joint state on ``/joint_states``
(sensor_msgs/JointState), effort commands on ``/effort_controller/commands``
(std_msgs/Float64MultiArray), sim time on ``/clock`` (rosgraph_msgs/Clock). This module does
not import ROS, so the tools that read bags can use the names without rclpy.
"""

from __future__ import annotations

from typing import Final

from hyst_node_common.paramspec import ParamSpec

COMMAND_TOPIC: Final = '/effort_controller/commands'
STATE_TOPIC: Final = '/joint_states'
CLOCK_TOPIC: Final = '/clock'
CONTROLLER_NODE_NAME: Final = 'controller'
PLANT_NODE_NAME: Final = 'plant'
RECORDER_NODE_NAME: Final = 'recorder'
# The controller publishes its labelled diagnostics on its private topic ``~/controller_state``;
# resolved with the default node name this is CONTROLLER_STATE_TOPIC.
CONTROLLER_STATE_RELATIVE: Final = '~/controller_state'
CONTROLLER_STATE_TOPIC: Final = f'/{CONTROLLER_NODE_NAME}/controller_state'
# Every topic a run records, in the order the tools list them.
RUN_TOPICS: Final = (STATE_TOPIC, COMMAND_TOPIC, CONTROLLER_STATE_TOPIC, CLOCK_TOPIC)
# The history depth of the reliable state and command topics: one parameter of plant and
# controller alike (its default is in config/paper.yaml).
QOS_DEPTH_PARAM: Final = ParamSpec(
    'qos_depth',
    'int',
    'history depth of the reliable state and command topics',
    minimum=1,
    maximum=100000,
)
# Real time: the history depth of the plant's command and the controller's state subscription.
# Shallow, and drained to the newest sample on every tick of the loop (as ros2_control's
# real-time buffers hand the newest command over): a consumer that fell behind acts on the
# newest sample, never on a backlog; the recorder keeps its own deep, lossless subscription.
REALTIME_INPUT_DEPTH_PARAM: Final = ParamSpec(
    'realtime_input_depth',
    'int',
    'realtime: history depth of the input subscription (commands for the plant, joint states '
    'for the controller), drained to the newest on every tick',
    minimum=1,
    maximum=1000,
)
