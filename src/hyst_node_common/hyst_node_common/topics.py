"""
Topic names of the hyst nodes: the one place each is defined.

The names follow ros2_control where it has one: the joint state on ``joint_states``
(sensor_msgs/JointState), effort commands on ``effort_controller/commands``
(std_msgs/Float64MultiArray), sim time on ``/clock`` (rosgraph_msgs/Clock). The nodes create
their topics with the relative names (``*_NAME``), so that a namespace (``-r __ns:=/arm1``, a
launch file's ``namespace``) moves them: ``/arm1/joint_states``. ``/clock`` stays absolute, as
ROS 2 defines it. The tools that record and read bags use the resolved names of a namespace
(:func:`run_topics`; ``*_TOPIC`` are those of the root namespace). The plant publishes the
true state on its private ``~/true_state`` (``/plant/true_state``) only when its sensor has
effects, ``joint_states`` then carrying the measurement. This module does not import
ROS, so the tools that read bags can use the names without rclpy. The parameters that plant and
controller share (``qos_depth`` ...) are in :mod:`hyst_node_common.node_params`.
"""

from __future__ import annotations

from typing import Final, NamedTuple

STATE_TOPIC_NAME: Final = 'joint_states'
COMMAND_TOPIC_NAME: Final = 'effort_controller/commands'
CLOCK_TOPIC: Final = '/clock'
# diagnostic_updater's topic: absolute, one for every arm (status names carry the node).
DIAGNOSTICS_TOPIC: Final = '/diagnostics'
CONTROLLER_NODE_NAME: Final = 'controller'
PLANT_NODE_NAME: Final = 'plant'
RECORDER_NODE_NAME: Final = 'recorder'
# The controller publishes its labelled diagnostics on its private topic ``~/controller_state``.
CONTROLLER_STATE_RELATIVE: Final = '~/controller_state'
# The plant publishes the true state (sensor_msgs/JointState: position, velocity, effort = u)
# on its private topic ``~/true_state`` when its sensor has effects (joint_states: the
# measurement); with the sensor off it does not (joint_states: the true state).
TRUE_STATE_RELATIVE: Final = '~/true_state'
# The same topic as the other nodes name it, relative to the arm's namespace.
TRUE_STATE_NAME: Final = f'{PLANT_NODE_NAME}/{TRUE_STATE_RELATIVE[2:]}'


def normalize_namespace(namespace: str) -> str:
    """
    Return ``namespace`` as ROS 2 writes it: ``/`` or ``/a/b`` (leading slash, none trailing).

    :raises ValueError: for a name ROS 2 refuses (empty tokens, characters other than
        letters, digits and ``_``, a token starting with a digit).
    """
    text = namespace.strip()
    tokens = text.strip('/').split('/') if text.strip('/') else []
    for token in tokens:
        if (
            not token
            or not (token[0].isalpha() or token[0] == '_')
            or not all(c.isalnum() or c == '_' for c in token)
        ):
            raise ValueError(
                f'namespace {namespace!r} is not a ROS 2 namespace (tokens of letters, digits '
                'and _, not starting with a digit, separated by /)'
            )
    return '/' + '/'.join(tokens)


def in_namespace(name: str, namespace: str = '/') -> str:
    """Return the absolute name of a relative topic ``name`` in ``namespace``."""
    ns = normalize_namespace(namespace).rstrip('/')
    return name if name.startswith('/') else f'{ns}/{name}'


class RunTopics(NamedTuple):
    """The absolute names of one arm's topics (one namespace)."""

    state: str
    command: str
    controller_state: str
    clock: str
    true_state: str  # the plant's ~/true_state: messages only when its sensor has effects


def run_topics(namespace: str = '/') -> RunTopics:
    """Return the topics a run records, resolved in ``namespace`` (``/clock`` is global)."""
    return RunTopics(
        in_namespace(STATE_TOPIC_NAME, namespace),
        in_namespace(COMMAND_TOPIC_NAME, namespace),
        in_namespace(f'{CONTROLLER_NODE_NAME}/controller_state', namespace),
        CLOCK_TOPIC,
        in_namespace(TRUE_STATE_NAME, namespace),
    )


def arm_clock_topic(namespace: str = '/') -> str:
    """
    Return the clock topic of a lockstep arm in ``namespace``: ``/clock``, or ``<ns>/clock``.

    Two lockstep arms on one domain must not share ``/clock``: each arm's nodes remap it
    (``-r /clock:=<ns>/clock``; rclpy's time source follows the remap).
    """
    ns = normalize_namespace(namespace)
    return CLOCK_TOPIC if ns == '/' else f'{ns}{CLOCK_TOPIC}'


def arm_ros_args(namespace: str = '/') -> list[str]:
    """Return the ``--ros-args`` that put a node into an arm's namespace, with its clock."""
    ns = normalize_namespace(namespace)
    if ns == '/':
        return []
    return ['-r', f'__ns:={ns}', '-r', f'{CLOCK_TOPIC}:={arm_clock_topic(ns)}']


# The topics of the root namespace (nodes started without one).
STATE_TOPIC: Final = run_topics().state
COMMAND_TOPIC: Final = run_topics().command
CONTROLLER_STATE_TOPIC: Final = run_topics().controller_state
TRUE_STATE_TOPIC: Final = run_topics().true_state
# Every topic a run records, in the order the tools list them (true_state only when the plant's
# sensor has effects).
RUN_TOPICS: Final = tuple(run_topics())
