"""
Publishing a bag's topics with their recorded timing, so other ROS tools can consume a run.

Messages are published as recorded (serialized CDR, no re-encoding) on publishers of the
recorded types, in log-time order, paced by the recorded log times divided by ``rate`` (or as
fast as possible). With ``clock`` the replay publishes ``/clock`` from the bag's log times
(a recorded ``/clock`` topic is then not republished).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
import importlib
import math
from pathlib import Path
import time
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

from hyst_lab.bag import open_bag
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.timeconv import ns_to_s
from hyst_node_common.topics import CLOCK_TOPIC

FINAL_ACK_TIMEOUT_S = 2.0


class ReplayError(RuntimeError):
    """The replay could not deliver: its subscribers were not discovered in time."""


@dataclass
class ReplayStats:
    """What a replay published."""

    published: dict[str, int]
    wall_s: float


def message_type(type_name: str) -> Any:
    """Import the message class of 'pkg/msg/Type'."""
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def replay_bag(
    path: Path,
    *,
    rate: float = 1.0,
    fast: bool = False,
    clock: bool = False,
    topics: Iterable[str] | None = None,
    context: Context | None = None,
    wait_for_subscribers: int = 0,
    qos_depth: int = 1000,
    discovery_timeout_s: float = 10.0,
) -> ReplayStats:
    """
    Publish the bag at ``path``; return counts per topic.

    :param rate: time factor (2.0 plays twice as fast); ignored with ``fast``.
    :param wait_for_subscribers: before publishing, wait until every publisher has this many
        matched subscribers.
    :raises ConfigError: for a rate that is not > 0 or a topic the bag lacks.
    :raises ReplayError: if the subscribers are not matched within ``discovery_timeout_s``.
    """
    if not (math.isfinite(rate) and rate > 0.0):
        raise ConfigError(f'rate must be a finite number > 0, got {rate!r}')
    bag = open_bag(Path(path))
    wanted = set(bag.topics) if topics is None else set(topics)
    missing = wanted - set(bag.topics)
    if missing:
        raise ConfigError(f'{path}: no topic {sorted(missing)[0]} (has {sorted(bag.topics)})')
    if clock:
        wanted.discard(CLOCK_TOPIC)
    own_context = context is None
    if own_context:
        context = Context()
        rclpy.init(context=context)
    node = Node('hyst_replay', context=context)
    qos = QoSProfile(depth=qos_depth, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {t: node.create_publisher(message_type(bag.topics[t]), t, qos) for t in wanted}
    clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, qos) if clock else None
    counts = dict.fromkeys(pubs, 0)
    if clock_pub is not None:
        counts[CLOCK_TOPIC] = 0
    try:
        deadline = time.monotonic() + discovery_timeout_s
        everyone = list(pubs.values()) + ([clock_pub] if clock_pub is not None else [])
        while short := [
            p.topic_name for p in everyone if p.get_subscription_count() < wait_for_subscribers
        ]:
            if time.monotonic() > deadline:
                raise ReplayError(
                    f'after {discovery_timeout_s} s, fewer than {wait_for_subscribers} '
                    f'subscriber(s) on {", ".join(sorted(short))}; nothing was published'
                )
            time.sleep(0.01)
        start_wall = time.monotonic()
        first_ns: int | None = None
        for m in bag.messages(sorted(wanted)):
            if first_ns is None:
                first_ns = m.log_time_ns
            if not fast:
                due = start_wall + ns_to_s(m.log_time_ns - first_ns) / rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            if clock_pub is not None:
                clock_pub.publish(Clock(clock=Time(nanoseconds=m.log_time_ns).to_msg()))
                counts[CLOCK_TOPIC] += 1
            pubs[m.topic].publish(m.cdr)
            counts[m.topic] += 1
        for p in everyone:
            p.wait_for_all_acked(Duration(seconds=FINAL_ACK_TIMEOUT_S))
        return ReplayStats(counts, time.monotonic() - start_wall)
    finally:
        node.destroy_node()
        if own_context:
            rclpy.try_shutdown(context=context)
