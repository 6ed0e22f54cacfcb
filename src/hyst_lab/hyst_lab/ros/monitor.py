"""
A node of ``hyst run``'s own in the run's ROS domain: picks the domain, follows the run.

Before a run it looks at the domain's graph: a domain that already has a ``plant``, ``controller``
or ``recorder`` belongs to another run, and a run there would step its plant twice per state. How
long to look is not a guess: :meth:`RunMonitor.domain_nodes` waits until discovery has shown the
endpoints of as many participants as the host has bound on the domain
(:mod:`hyst_lab.ros.domain_ports`), each with its node known. During the run it follows the
simulated time from the messages the plant publishes (``/clock`` in lockstep, the ``/joint_states``
stamps in real time), taken raw and reliable with a queue of one: the progress bar shows what the
run reached, not a log line.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
import struct
import threading
import time
from typing import TYPE_CHECKING

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hyst_node_common.timeconv import NS_PER_S, ns_to_s
from hyst_node_common.topics import (
    arm_clock_topic,
    CONTROLLER_NODE_NAME,
    PLANT_NODE_NAME,
    RECORDER_NODE_NAME,
    run_topics,
)

if TYPE_CHECKING:
    from hyst_lab.ros.domain_lock import DomainLock

RUN_NODE_NAMES = (PLANT_NODE_NAME, CONTROLLER_NODE_NAME, RECORDER_NODE_NAME)
MONITOR_NODE_NAME = 'hyst_run_monitor'
DISCOVERY_S = 3.0  # where the host's participants cannot be counted: watched this long
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'  # an endpoint whose participant's node list is not in yet
GID_PREFIX_BYTES = 12  # an endpoint's GID starts with its participant's GUID prefix


class RunMonitor:
    """A private context and node on one domain, spun in a background thread."""

    def __init__(self, domain_id: int, lock: DomainLock | None = None) -> None:
        """
        Join ``domain_id`` (DDS settings from the environment: keep it on loopback).

        :param lock: the domain's lock (:mod:`hyst_lab.ros.domain_lock`), released by
            :meth:`close`.
        """
        self.domain_id = domain_id
        self.lock = lock
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(MONITOR_NODE_NAME, context=self.context, start_parameter_services=False)
        self.sim_time_s = 0.0
        self._first_ns: int | None = None
        self._relative = False
        self._stop = threading.Event()
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name='hyst-run-monitor', daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            self._executor.spin_once(timeout_sec=0.05)

    def other_nodes(
        self, wait_s: float = DISCOVERY_S, stop_at: Iterable[str] | None = ()
    ) -> list[str]:
        """
        Return the other nodes discovered within ``wait_s`` as '/namespace/name'.

        Returns early once a node named in ``stop_at`` (None: any node) is seen.
        """
        wanted = None if stop_at is None else set(stop_at)
        deadline = time.monotonic() + wait_s
        while True:
            found = [
                (ns, name)
                for name, ns in self.node.get_node_names_and_namespaces()
                if name != MONITOR_NODE_NAME
            ]
            early = bool(found) if wanted is None else any(name in wanted for _, name in found)
            if early or time.monotonic() >= deadline:
                return sorted(f'{ns.rstrip("/")}/{name}' for ns, name in found)
            time.sleep(0.05)

    def domain_nodes(self, participants: Callable[[], int], timeout_s: float) -> list[str] | None:
        """
        Return every node of the domain, once discovery has shown all of them (None: timeout).

        Discovery is complete when the endpoints of at least ``participants()`` participants
        (counted anew each time, this monitor's own included) are discovered and every one of
        them belongs to a known node: each ROS node has endpoints (``/rosout``,
        ``/parameter_events``), and an endpoint's node is known once its participant's node
        list has arrived.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            seen: set[bytes] = set()
            complete = True
            for topic, _ in self.node.get_topic_names_and_types():
                infos = self.node.get_publishers_info_by_topic(topic)
                infos += self.node.get_subscriptions_info_by_topic(topic)
                for info in infos:
                    seen.add(bytes(info.endpoint_gid[:GID_PREFIX_BYTES]))
                    complete = complete and info.node_name != UNKNOWN_NODE
            if complete and len(seen) >= participants():
                return self.other_nodes(wait_s=0.0)
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.02)

    def follow(self, realtime: bool, namespace: str = '/') -> None:
        """Follow the run's time: its clock (lockstep) or the joint-state stamps (real time)."""
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE
        )
        self._relative = realtime
        topics = run_topics(namespace)
        clock = arm_clock_topic(namespace)
        msg_type, topic = (JointState, topics.state) if realtime else (Clock, clock)
        self.node.create_subscription(msg_type, topic, self._on_stamp, qos, raw=True)

    def _on_stamp(self, data: bytes) -> None:
        # Both types start with a builtin_interfaces/Time (after the 4-byte CDR header).
        sec, nsec = struct.unpack_from('<iI' if data[1:2] == b'\x01' else '>iI', data, 4)
        stamp = sec * NS_PER_S + nsec
        if self._first_ns is None:
            self._first_ns = stamp
        self.sim_time_s = ns_to_s(stamp - (self._first_ns if self._relative else 0))

    def close(self) -> None:
        """Stop the thread, destroy the node, shut the context down, release the domain lock."""
        try:
            self._stop.set()
            self._thread.join(timeout=5.0)
            self._executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)
        finally:
            if self.lock is not None:
                self.lock.release()
