"""
What the recorder converts between rclpy and the bag: message classes, QoS profiles.

:func:`message_class` imports the Python class of a ROS message type; :func:`qos_to_rosbag2`
turns an rclpy QoS profile (as the graph reports a publisher's) into rosbag2's, for the bag's
offered QoS.
"""

from __future__ import annotations

import importlib
from typing import Any

from rclpy.qos import QoSProfile
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from hyst_node_common.timeconv import NS_PER_S


def message_class(type_name: str) -> Any:
    """Import the Python class of a ROS message type such as 'sensor_msgs/msg/JointState'."""
    package, _, name = type_name.split('/')
    try:
        module = importlib.import_module(f'{package}.msg')
        return getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'message type {type_name} is not importable: {exc}') from None


def _qos_time(nanoseconds: int) -> QosTime:
    """Return rosbag2's {sec, nsec} of a duration (2**63 - 1 and above: infinite)."""
    sec, nsec = divmod(min(int(nanoseconds), 9223372036854775807), NS_PER_S)
    return QosTime(sec, nsec)


def qos_to_rosbag2(qos: QoSProfile) -> Qos:
    """Convert an rclpy QoSProfile (e.g. from get_publishers_info_by_topic) for the bag."""

    def member(enum: Any, policy: Any) -> Any:
        name = str(getattr(policy, 'name', '')).upper()
        return enum[name] if name in enum.__members__ else enum.UNKNOWN

    return Qos(
        member(QosHistory, qos.history),
        int(qos.depth),
        member(QosReliability, qos.reliability),
        member(QosDurability, qos.durability),
        _qos_time(qos.deadline.nanoseconds),
        _qos_time(qos.lifespan.nanoseconds),
        member(QosLiveliness, qos.liveliness),
        _qos_time(qos.liveliness_lease_duration.nanoseconds),
        bool(qos.avoid_ros_namespace_conventions),
    )
