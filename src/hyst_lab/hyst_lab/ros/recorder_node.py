"""
ROS 2 adapter: record topics to a rosbag2 (Jazzy, MCAP) bag with hyst_lab.bag.

Run it as ``recorder --ros-args -p output_dir:=bags/run1 -p topics:=[/joint_states,/clock]``
or ``python -m hyst_lab.ros.recorder_node ...``.  Entries with an explicit type contain ':' and
must be quoted for the YAML parser: ``-p 'topics:=["/theta:std_msgs/msg/Float64MultiArray"]'``.

Messages are taken by a thread of the node's own that waits on the raw subscriptions in one
reused wait set and drains each ready one (the subscriptions are not in the executor: see
``RecorderNode._take_messages``); the executor runs only the graph poll, the progress timer
and the parameter services. Every ``flush_interval_s`` (default 1 s) the open chunk goes to the
file and is fsync'd, so a killed recorder loses at most that much (``hyst bag repair`` rebuilds
the summary and metadata.yaml). With ``run_params_file`` the run record (``hyst_node_common.
run_record``) goes into the bag's custom_data and, at start, into the MCAP record ``hyst_run``.

SIGINT and SIGTERM both stop the spin loop; the messages DDS already delivered are then taken and
written (at most 0.5 s), and the bag is closed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import importlib
from pathlib import Path
import re
import sys
import threading
import time
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.executors import Executor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.type_support import check_is_valid_msg_type
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from hyst_lab import __version__
from hyst_lab.bag import BagError, BagWriter, has_builtin_definition
from hyst_lab.bag.msgdefs import msgdef_for
from hyst_lab.bag.run_record import MODES, RECORD_NAME, RunRecord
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
    subscription: Any = None  # an rclpy C subscription handle, outside any executor
    msg_class: Any = None
    offered_qos: list[Qos] | None = None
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


def _qos_time(nanoseconds: int) -> QosTime:
    """Return rosbag2's {sec, nsec} of a duration (2**63 - 1 and above: infinite)."""
    sec, nsec = divmod(min(int(nanoseconds), 9223372036854775807), 1_000_000_000)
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
        self.finished = False  # run_node stops spinning when True
        self._lock = threading.Lock()  # the bag, the counters and the subscription list
        self._stopping = False
        self._subs_changed = True
        self._wake = _rclpy.GuardCondition(self.context.handle)
        self._thread = threading.Thread(target=self._take_loop, name='recorder-take', daemon=True)
        self._read_parameters()
        self._clock_handle = self.get_clock().handle
        for state in self._topics.values():
            if state.type_name is not None:
                message_class(state.type_name)  # fail before creating the bag
        has_builtin_definition('std_msgs/msg/Header')  # load the typestore now, not on 1st msg
        self._open_bag()
        self._start_timers()
        self._thread.start()
        self.get_logger().info(f'recording {", ".join(self._topics)} to {self._output_dir}')

    def _open_bag(self) -> None:
        """Create the bag and subscribe to the topics whose type is given."""
        self._bag = BagWriter(
            Path(self._output_dir),
            custom_data=self._custom_data,
            flush_interval_s=self._flush_interval,
        )
        try:
            self._bag.add_mcap_metadata(RECORD_NAME, self._custom_data)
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
        custom = self._declare(
            'custom_data',
            string_array,
            "'key=value' entries of rosbag2 custom_data and of the MCAP record 'hyst_run'",
        )
        run_file = str(
            self._declare(
                'run_params_file',
                '',
                "the run's ROS 2 parameter file: its run record goes into the bag's custom_data",
            )
        )
        run_mode = str(
            self._declare('run_mode', 'lockstep', 'mode of the run: ' + ' or '.join(MODES))
        )
        self._custom_data = self._parse_custom_data(list(custom or []))
        if run_file:
            record = RunRecord.from_param_file(Path(run_file), run_mode, __version__)
            self._custom_data.update(record.to_custom_data())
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
        self._flush_interval = float(
            self._declare(
                'flush_interval_s',
                1.0,
                'write the open chunk to the bag file and fsync it at least this often [s]: '
                'what a killed recorder loses at most',
                floating_point_range=[FloatingPointRange(from_value=0.01, to_value=3600.0)],
            )
        )
        self._topics = self._parse_topics(list(specs), list(best_effort or []))

    def _parse_custom_data(self, entries: list[str]) -> dict[str, str]:
        """Parse 'key=value' entries into a dict."""
        data: dict[str, str] = {}
        for entry in entries:
            key, sep, value = entry.partition('=')
            if not sep or not key:
                raise ValueError(f'parameter custom_data: entry {entry!r} is not key=value')
            data[key] = value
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
        msg_class = message_class(state.type_name)
        check_is_valid_msg_type(msg_class)  # also loads the type support
        with self.handle:
            handle = _rclpy.Subscription(
                self.handle, msg_class, state.name, qos.get_c_qos_profile()
            )
        state.msg_class = msg_class
        with self._lock:
            state.subscription = handle
            self._subs_changed = True
        self._wake.trigger_guard_condition()

    def _subscribe_discovered(self, state: _TopicState, type_name: str) -> None:
        """Subscribe to a topic whose type was found in the graph (log unusable types once)."""
        if state.type_name == type_name:
            return  # already failed for this type
        state.type_name = type_name
        try:
            self._subscribe(state)
        except ValueError as exc:
            self.get_logger().error(f'cannot subscribe to {state.name}: {exc}')

    # -- the take loop -----------------------------------------------------------------------

    def _take_loop(self) -> None:
        """Run :meth:`_take_messages`; an error ends the node (``finished``), logged."""
        try:
            self._take_messages()
        except Exception as exc:  # noqa: BLE001 - reported, then the node stops
            self.get_logger().error(f'the take loop failed: {type(exc).__name__}: {exc}')
            self.finished = True

    def _take_messages(self) -> None:
        """
        Wait on the subscriptions and take every queued message with its info, in a thread.

        The subscriptions are not in the node's executor: an executor takes one message per
        ready subscription and wake-up (rclpy's rebuilds its wait set each time, and rclpy
        7.1's EventsExecutor fails on callbacks that take message info). Here one wait set is
        reused and each ready subscription is drained.
        """
        states: list[_TopicState] = []
        wait_set: Any = None
        while not self._stopping:
            with self._lock:
                if self._subs_changed or wait_set is None:
                    states = [s for s in self._topics.values() if s.subscription is not None]
                    wait_set = _rclpy.WaitSet(len(states), 1, 0, 0, 0, 0, self.context.handle)
                    self._subs_changed = False
            wait_set.clear_entities()
            for state in states:
                wait_set.add_subscription(state.subscription)
            wait_set.add_guard_condition(self._wake)
            wait_set.wait(int(_POLL_PERIOD_S * 1e9))
            ready = set(wait_set.get_ready_entities('subscription'))
            with self._lock:
                for state in states:
                    if state.subscription.pointer in ready:
                        self._drain(state)
                self._flush_if_due()

    def _drain(self, state: _TopicState) -> int:
        """Take and record every queued message of one topic; return how many (lock held)."""
        handle, n = state.subscription, 0
        while not self._closed:
            with handle:
                taken = handle.take_message(state.msg_class, True)
            if taken is None:
                break
            self._record(state, taken[0], taken[1])
            n += 1
        return n

    def _flush_if_due(self) -> None:
        if self._bag is not None:
            try:
                self._bag.flush_if_due()
            except (BagError, OSError) as exc:
                self.get_logger().error(f'cannot flush the bag: {exc}')

    def drain(self, limit_s: float = _DRAIN_LIMIT_S, idle_s: float = _DRAIN_IDLE_S) -> None:
        """Stop the take loop, then take what arrives until ``idle_s`` passes with nothing."""
        self._stop_take_loop()
        deadline = time.monotonic() + limit_s
        idle_since = time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - idle_since < idle_s:
            with self._lock:
                taken = sum(
                    self._drain(s) for s in self._topics.values() if s.subscription is not None
                )
            if taken:
                idle_since = time.monotonic()
            else:
                time.sleep(0.005)

    def _stop_take_loop(self) -> None:
        self._stopping = True
        self._wake.trigger_guard_condition()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    def _record(self, state: _TopicState, data: bytes, info: dict[str, Any]) -> None:
        """Write one raw message: log time = node clock now, publish time = source stamp."""
        clock = self._clock_handle  # the node clock's C handle: Clock.now() costs 4x more
        with clock:
            log_time = clock.get_now().nanoseconds
        self.receive_count += 1
        self.received[state.name] += 1
        seq = info['publication_sequence_number']
        last, state.last_sequence = state.last_sequence, seq
        if last is not None and seq > last + 1:  # messages DDS or a queue dropped
            self.lost[state.name] = self.lost.get(state.name, 0) + seq - last - 1
        if self._closed or self._bag is None:
            return
        source = info['source_timestamp']
        publish_time = source if source > 0 else log_time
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

    def _register(self, bag: BagWriter, state: _TopicState, *, refresh: bool) -> None:
        """Add the topic to the bag, with the publishers' offered QoS as far as known."""
        assert state.type_name is not None
        if refresh:
            self._refresh_offered_qos(state)
        msgdef = msgdef_for(state.type_name)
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
        if self._closed:  # the subscriptions are destroyed
            return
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
        if self._closed:
            return False
        for state in self._topics.values():
            if state.subscription is None:
                return False
            with state.subscription:
                publishers = state.subscription.get_publisher_count()
            if publishers < self._expected_publishers:
                return False
        if not self._announced:
            self._announced = True
            self.get_logger().info('recorder ready')
        return True

    # -- shutdown ------------------------------------------------------------------------------

    @property
    def bag_path(self) -> Path:
        """Return the bag directory."""
        return Path(self._output_dir)

    def close(self) -> None:
        """Register topics without messages, close the bag and log the counts (idempotent)."""
        self._stop_take_loop()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            bag, self._bag = self._bag, None
        for state in self._topics.values():
            if state.subscription is not None:
                state.subscription.destroy_when_not_in_use()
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
    """After a stop signal: write the messages already delivered (<= 0.5 s), close the bag."""
    if isinstance(node, RecorderNode):
        node.drain()
        node.close()


def main(argv: Sequence[str] | None = None) -> int:
    """
    Run the recorder until SIGINT or SIGTERM, then close the bag; return the exit status.

    Both signals stop the spin loop (rclpy's own handlers are not installed, see
    ``hyst_node_common.ros_runtime``); pending messages are written, then the bag is closed.
    """
    return run_node(
        RecorderNode,
        argv,
        on_stop=drain_and_close,
        config_errors=(ConfigError, ValueError, BagError),
    )


if __name__ == '__main__':
    sys.exit(main())
