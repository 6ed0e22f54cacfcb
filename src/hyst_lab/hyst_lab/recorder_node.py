"""
ROS 2 adapter: record topics to a rosbag2 (Jazzy, MCAP) bag with hyst_lab.bag.

Run it as ``recorder --ros-args -p output_dir:=bags/run1 -p topics:=[/joint_states,/clock]``
or ``python -m hyst_lab.recorder_node ...``.  Entries with an explicit type contain ':' and must
be quoted for the YAML parser: ``-p 'topics:=["/theta:std_msgs/msg/Float64MultiArray"]'``.

SIGINT and SIGTERM both stop the spin loop; the messages DDS already delivered are then taken and
written (at most 0.5 s), and the bag is closed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import functools
import importlib
import json
import os
from pathlib import Path
import re
import sys
import time
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from hyst_lab.bag import (
    BagError,
    BagWriter,
    build_msgdef,
    has_builtin_definition,
    make_qos_profile,
)
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.ros_runtime import run_node

_TYPE_RE = re.compile(r'^[A-Za-z0-9_]+/msg/[A-Za-z0-9_]+$')
_POLL_PERIOD_S = 0.1
_DRAIN_LIMIT_S = 0.5  # after a stop signal, at most this long taking pending messages
_DRAIN_IDLE_S = 0.05  # ... and stop as soon as none arrived for this long


@dataclass
class _TopicState:
    """What the recorder knows about one requested topic."""

    name: str
    type_name: str | None
    best_effort: bool
    subscription: Subscription | None = None
    offered_qos: list[dict[str, Any]] | None = None
    registered: bool = False
    last_sequence: int | None = None


def parse_topic_spec(spec: str) -> tuple[str, str | None]:
    """
    Split a ``topics`` entry 'name' or 'name:pkg/msg/Type' into (name, type or None).

    Raises ValueError on an empty name or a malformed type.
    """
    name, sep, type_name = spec.strip().partition(':')
    name = name.strip()
    if not name:
        raise ValueError(f'topics entry {spec!r}: empty topic name')
    if not sep:
        return name, None
    type_name = type_name.strip()
    if not _TYPE_RE.match(type_name):
        raise ValueError(f'topics entry {spec!r}: type must look like pkg/msg/Type')
    return name, type_name


def message_class(type_name: str) -> Any:
    """Import the Python class of a ROS message type such as 'sensor_msgs/msg/JointState'."""
    package, _, name = type_name.split('/')
    try:
        module = importlib.import_module(f'{package}.msg')
        return getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'message type {type_name} is not importable: {exc}') from None


def interface_share_dirs() -> list[Path]:
    """Return the share directories searched for .msg files: AMENT_PREFIX_PATH, then the venv."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    dirs = [Path(p) / 'share' for p in prefixes]
    dirs.append(Path(sys.prefix) / 'share')  # the ROS 2 wheels install their share/ here
    return dirs


def load_local_msg(type_name: str) -> str:
    """Return the text of ``share/<pkg>/msg/<Type>.msg`` of an installed interface package."""
    package, _, name = type_name.split('/')
    searched = [d / package / 'msg' / f'{name}.msg' for d in interface_share_dirs()]
    for path in searched:
        if path.is_file():
            return path.read_text(encoding='utf-8')
    where = ', '.join(str(p) for p in searched)
    raise BagError(f'no definition for {type_name}: none of {where} exists')


def _policy_name(policy: Any) -> str:
    """Return rosbag2's v9 string for an rclpy QoS policy enum (e.g. 'best_effort')."""
    name = getattr(policy, 'name', None)
    return str(name).lower() if name else 'unknown'


def qos_to_rosbag2(qos: QoSProfile) -> dict[str, Any]:
    """Convert an rclpy QoSProfile (e.g. from get_publishers_info_by_topic) to rosbag2's shape."""
    return make_qos_profile(
        history=_policy_name(qos.history),
        depth=int(qos.depth),
        reliability=_policy_name(qos.reliability),
        durability=_policy_name(qos.durability),
        deadline_ns=qos.deadline.nanoseconds,
        lifespan_ns=qos.lifespan.nanoseconds,
        liveliness=_policy_name(qos.liveliness),
        liveliness_lease_duration_ns=qos.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions),
    )


def _descriptor(description: str, **kwargs: Any) -> ParameterDescriptor:
    """Return a read-only ParameterDescriptor."""
    return ParameterDescriptor(description=description, read_only=True, **kwargs)


class RecorderNode(Node):
    """
    Subscribe raw to the requested topics and write every message to a rosbag2 MCAP bag.

    Messages are written in receive order; log time is the node clock (sim time with
    use_sim_time), publish time the DDS source timestamp.  ``received``/``written`` count per
    topic, ``receive_count`` is the global receive-order sequence, ``lost`` counts gaps in the
    publishers' sequence numbers (exact for one publisher per topic).
    """

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters, open the bag and subscribe (kwargs go to ``Node``)."""
        super().__init__('recorder', **kwargs)
        self._closed = False
        self._announced = False
        self._bag: BagWriter | None = None
        self.received: dict[str, int] = {}
        self.written: dict[str, int] = {}
        self.lost: dict[str, int] = {}
        self.receive_count = 0
        self._write_error_logged = False
        self._last_progress = 0
        self._read_parameters()
        for state in self._topics.values():
            if state.type_name is not None:
                message_class(state.type_name)  # fail before creating the bag
        has_builtin_definition('std_msgs/msg/Header')  # load the typestore now, not on 1st msg
        self._open_bag()
        self._start_timers()
        self.get_logger().info(f'recording {", ".join(self._topics)} to {self._output_dir}')

    def _open_bag(self) -> None:
        """Create the bag and subscribe to the topics whose type is given."""
        self._bag = BagWriter(Path(self._output_dir), custom_data=self._custom_data)
        try:
            self._bag.add_mcap_metadata('hyst_run', self._custom_data)
            for state in self._topics.values():
                if state.type_name is not None:
                    self._subscribe(state)
        except BaseException:
            self.close()
            raise

    def _start_timers(self) -> None:
        """Start the graph poll and progress timers (steady clock, also with use_sim_time)."""
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._poll_timer = self.create_timer(_POLL_PERIOD_S, self._poll, clock=steady)
        if self._progress_period > 0.0:
            self._progress_timer = self.create_timer(
                self._progress_period, self._log_progress, clock=steady
            )

    # -- parameters ----------------------------------------------------------------------------

    def _declare(self, name: str, default: Any, description: str, **descriptor: Any) -> Any:
        """Declare a read-only parameter and return its value (None if an unset array)."""
        return self.declare_parameter(name, default, _descriptor(description, **descriptor)).value

    def _read_parameters(self) -> None:
        """Declare and validate all parameters."""
        string_array = Parameter.Type.STRING_ARRAY
        self._output_dir = str(
            self._declare('output_dir', '', 'bag directory to create (absent or empty)')
        )
        if not self._output_dir:
            raise ValueError('parameter output_dir is required (a bag directory path)')
        specs = self._declare(
            'topics', string_array, "topics: 'name' (type from the graph) or 'name:pkg/msg/Type'"
        )
        if not specs:
            raise ValueError('parameter topics is required (a non-empty string array)')
        best_effort = self._declare(
            'best_effort_topics', string_array, 'topics subscribed best effort, not reliable'
        )
        custom_json = self._declare(
            'custom_data_json',
            '{}',
            "JSON object str->str: rosbag2 custom_data and MCAP metadata record 'hyst_run'",
        )
        self._custom_data = self._parse_custom_data(str(custom_json))
        self._qos_depth = int(
            self._declare(
                'qos_depth',
                1000,
                'KEEP_LAST depth of the subscriptions',
                integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)],
            )
        )
        self._expected_publishers = int(
            self._declare(
                'expected_publishers',
                0,
                'ready when every subscription has at least this many matched publishers',
                integer_range=[IntegerRange(from_value=0, to_value=1000, step=1)],
            )
        )
        self._progress_period = float(
            self._declare(
                'progress_period',
                0.0,
                "seconds between 'recorder progress' log lines with the counters (0: off)",
                floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0)],
            )
        )
        self._topics = self._parse_topics(list(specs), list(best_effort or []))

    def _parse_custom_data(self, text: str) -> dict[str, str]:
        """Parse custom_data_json into a str->str dict."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f'parameter custom_data_json is not valid JSON: {exc}') from None
        if not isinstance(data, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in data.items()
        ):
            raise ValueError('parameter custom_data_json must be a JSON object of str to str')
        return data

    def _parse_topics(self, specs: list[str], best_effort: list[str]) -> dict[str, _TopicState]:
        """Resolve topic names and pair them with types and reliability."""
        topics: dict[str, _TopicState] = {}
        for spec in specs:
            name, type_name = parse_topic_spec(spec)
            name = self.resolve_topic_name(name)
            if name in topics:
                raise ValueError(f'parameter topics lists {name} twice')
            topics[name] = _TopicState(name, type_name, best_effort=False)
        for entry in best_effort:
            name = self.resolve_topic_name(entry.strip())
            if name not in topics:
                raise ValueError(f'best_effort_topics entry {entry!r} is not in topics')
            topics[name].best_effort = True
        return topics

    # -- subscriptions -------------------------------------------------------------------------

    def _subscribe(self, state: _TopicState) -> None:
        """Create the raw subscription of a topic whose type is known."""
        assert state.type_name is not None
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self._qos_depth,
            reliability=(
                ReliabilityPolicy.BEST_EFFORT if state.best_effort else ReliabilityPolicy.RELIABLE
            ),
            durability=DurabilityPolicy.VOLATILE,
        )
        self.received.setdefault(state.name, 0)
        self.written.setdefault(state.name, 0)
        state.subscription = self.create_subscription(
            message_class(state.type_name),
            state.name,
            functools.partial(self._on_message, state),
            qos,
            raw=True,
        )

    def _subscribe_discovered(self, state: _TopicState, type_name: str) -> None:
        """Subscribe to a topic whose type was found in the graph (log unusable types once)."""
        if state.type_name == type_name:
            return  # already failed for this type
        state.type_name = type_name
        try:
            self._subscribe(state)
        except ValueError as exc:
            self.get_logger().error(f'cannot subscribe to {state.name}: {exc}')

    def _on_message(self, state: _TopicState, data: bytes, info: dict[str, Any]) -> None:
        """Record a message, then take and record what else is queued (up to qos_depth)."""
        self._record(state, data, info)
        sub = state.subscription
        if sub is None or self._closed:
            return
        # Taking the backlog here instead of one message per executor wake-up is several times
        # faster with rclpy's Python executor (it rebuilds its wait set for every callback).
        for _ in range(self._qos_depth):
            try:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
            except InvalidHandle:
                return
            if taken is None:
                return
            self._record(state, taken[0], taken[1])

    def _record(self, state: _TopicState, data: bytes, info: dict[str, Any]) -> None:
        """Write one raw message: log time = node clock now, publish time = source stamp."""
        log_time = self.get_clock().now().nanoseconds
        self.receive_count += 1
        self.received[state.name] += 1
        self._track_sequence(state, info)
        if self._closed or self._bag is None:
            return
        source = info.get('source_timestamp') if isinstance(info, dict) else None
        publish_time = source if isinstance(source, int) and source > 0 else log_time
        try:
            if not state.registered:
                self._register(self._bag, state, refresh=True)
            self._bag.write(state.name, data, log_time, publish_time)
        except BagError as exc:
            if not self._write_error_logged:
                self.get_logger().error(f'cannot record {state.name}: {exc}')
                self._write_error_logged = True
            return
        self.written[state.name] += 1

    def _track_sequence(self, state: _TopicState, info: dict[str, Any]) -> None:
        """Count gaps in the publisher's sequence numbers (messages DDS or a queue dropped)."""
        seq = info.get('publication_sequence_number') if isinstance(info, dict) else None
        if not isinstance(seq, int) or seq <= 0:
            return
        if state.last_sequence is not None and seq > state.last_sequence + 1:
            self.lost[state.name] = self.lost.get(state.name, 0) + seq - state.last_sequence - 1
        state.last_sequence = seq

    def _register(self, bag: BagWriter, state: _TopicState, *, refresh: bool) -> None:
        """Add the topic to the bag, with the publishers' offered QoS as far as known."""
        assert state.type_name is not None
        if refresh:
            self._refresh_offered_qos(state)
        msgdef = None
        if not has_builtin_definition(state.type_name):
            msgdef = build_msgdef(state.type_name, load_local_msg)
        bag.add_topic(state.name, state.type_name, state.offered_qos or [], msgdef=msgdef)
        state.registered = True

    def _refresh_offered_qos(self, state: _TopicState) -> None:
        """Cache the offered QoS of the topic's current publishers (skipped when none)."""
        try:
            infos = self.get_publishers_info_by_topic(state.name)
        except Exception:  # e.g. the context is already shut down: keep the cached value
            return
        if infos:
            state.offered_qos = [qos_to_rosbag2(info.qos_profile) for info in infos]

    # -- graph polling and readiness -----------------------------------------------------------

    def _poll(self) -> None:
        """Resolve missing types from the graph, cache offered QoS, announce readiness."""
        pending = [s for s in self._topics.values() if s.subscription is None]
        if pending:
            graph = dict(self.get_topic_names_and_types())
            for state in pending:
                types = graph.get(state.name)
                if types:
                    if len(types) > 1:
                        self.get_logger().warning(
                            f'{state.name} has several types {types}; recording {types[0]}'
                        )
                    self._subscribe_discovered(state, types[0])
        for state in self._topics.values():
            if state.subscription is not None and not state.registered:
                self._refresh_offered_qos(state)
        self.is_ready()

    def is_ready(self) -> bool:
        """Whether every topic is subscribed with at least ``expected_publishers`` publishers."""
        for state in self._topics.values():
            if state.subscription is None:
                return False
            if state.subscription.get_publisher_count() < self._expected_publishers:
                return False
        if not self._announced:
            self._announced = True
            self.get_logger().info('recorder ready')
        return True

    # -- shutdown ------------------------------------------------------------------------------

    @property
    def bag_path(self) -> Path:
        """The bag directory."""
        return Path(self._output_dir)

    def close(self) -> None:
        """Register topics without messages, close the bag and log the counts (idempotent)."""
        if self._closed:
            return
        self._closed = True
        bag, self._bag = self._bag, None
        if bag is None:
            return
        try:
            for state in self._topics.values():
                if state.subscription is not None and not state.registered:
                    try:
                        self._register(bag, state, refresh=False)
                    except BagError as exc:
                        self.get_logger().error(f'cannot add {state.name} to the bag: {exc}')
        finally:
            bag.close()
        self.get_logger().info(f'recorded {self._counts_text()}')
        if any(self.lost.values()):
            gaps = ', '.join(f'{name}={n}' for name, n in self.lost.items() if n)
            self.get_logger().warning(
                f'publisher sequence gaps (messages lost before recording): {gaps}'
            )

    def _counts_text(self) -> str:
        """Return 'N messages: /a=n, /b=m' from the written counters."""
        counts = ', '.join(f'{name}={self.written.get(name, 0)}' for name in self._topics)
        return f'{sum(self.written.values())} messages: {counts}'

    def _log_progress(self) -> None:
        """Log the counters if they changed since the last progress line."""
        total = sum(self.written.values())
        if total != self._last_progress:
            self._last_progress = total
            self.get_logger().info(f'recorder progress: {self._counts_text()}')

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        self.close()
        super().destroy_node()


def drain_and_close(node: Node, executor: Executor) -> None:
    """After a stop signal: write the messages already received (<= 0.5 s), close the bag."""
    if isinstance(node, RecorderNode):
        deadline = time.monotonic() + _DRAIN_LIMIT_S
        while executor.context.ok() and time.monotonic() < deadline:
            before = node.receive_count
            executor.spin_once(timeout_sec=_DRAIN_IDLE_S)
            if node.receive_count == before:
                break
        node.close()


def main(argv: Sequence[str] | None = None) -> int:
    """
    Run the recorder until SIGINT or SIGTERM, then close the bag; return the exit status.

    Both signals stop the spin loop (rclpy's own handlers are not installed, see
    ``hyst_node_common.ros_runtime``); pending messages are written, then the bag is closed.
    """
    return run_node(RecorderNode, argv, on_stop=drain_and_close,
                    config_errors=(ConfigError, ValueError, BagError))


if __name__ == '__main__':
    sys.exit(main())
