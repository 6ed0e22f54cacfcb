"""
ROS adapter of :mod:`hyst_node_common.health`: statuses on ``/diagnostics``, once a period.

The node passes a function that returns its statuses; a steady-clock timer (wall time, also
under sim time, as diagnostic_updater's period is) calls it every ``diagnostics_period_s`` and
publishes one ``diagnostic_msgs/DiagnosticArray`` stamped with the node's clock. The topic is
the absolute ``/diagnostics`` (diagnostic_updater's), so that a monitor finds every arm's; the
status names carry the node's fully qualified name.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from collections.abc import Callable, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile

from hyst_node_common.health import Status
from hyst_node_common.timeconv import NS_PER_S
from hyst_node_common.topics import DIAGNOSTICS_TOPIC

DIAGNOSTICS_DEPTH = 10


def to_message(statuses: Sequence[Status], stamp_ns: int) -> DiagnosticArray:
    """Return ``statuses`` as a DiagnosticArray stamped ``stamp_ns``."""
    msg = DiagnosticArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(max(0, stamp_ns), NS_PER_S)
    for s in statuses:
        msg.status.append(
            DiagnosticStatus(
                level=bytes([s.level]),
                name=s.name,
                message=s.message,
                hardware_id=s.hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in s.values.items()],
            )
        )
    return msg


class DiagnosticsPublisher:
    """Publish a node's statuses on /diagnostics every ``period_s`` of wall time (0: never)."""

    def __init__(self, node: Node, period_s: float, report: Callable[[], list[Status]]) -> None:
        """Create the publisher and the steady timer (none when ``period_s`` is 0)."""
        self._node = node
        self._report = report
        self.published = 0
        self.publisher = None
        self.timer = None
        if period_s > 0.0:
            self.publisher = node.create_publisher(
                DiagnosticArray, DIAGNOSTICS_TOPIC, QoSProfile(depth=DIAGNOSTICS_DEPTH)
            )
            self.timer = node.create_timer(
                period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME)
            )

    def publish(self) -> None:
        """Publish the statuses now."""
        if self.publisher is None:
            return
        stamp = self._node.get_clock().now().nanoseconds
        self.publisher.publish(to_message(self._report(), stamp))
        self.published += 1

    def publish_final(self, timeout_s: float) -> None:
        """
        Publish the statuses once more at stop and wait up to ``timeout_s`` for the readers.

        The last periodic report can be up to a period old; this one carries the final
        counts (a recorder running on keeps them: ``hyst analyze`` judges a real-time bag
        from them when no verdict is stored).
        """
        if self.publisher is None:
            return
        self.publish()
        self.publisher.wait_for_all_acked(Duration(seconds=timeout_s))
