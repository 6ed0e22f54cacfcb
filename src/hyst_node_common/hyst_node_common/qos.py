"""The QoS profile of state and commands: reliable, volatile, keep-last."""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy


def reliable_qos(depth: int) -> QoSProfile:
    """Return the reliable, volatile, keep-last QoS of ``depth`` used for state and commands."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )
