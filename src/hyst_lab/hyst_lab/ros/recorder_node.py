"""
ROS 2 adapter: record topics to a rosbag2 (Jazzy, MCAP) bag with hyst_lab.bag.

Run it as ``recorder --ros-args -p output_dir:=bags/run1 -p topics:=[/joint_states,/clock]``
or ``python -m hyst_lab.ros.recorder_node ...``.  Entries with an explicit type contain ':' and
must be quoted for the YAML parser: ``-p 'topics:=["/theta:std_msgs/msg/Float64MultiArray"]'``.

Messages are taken by a thread of the node's own that waits on the raw subscriptions in one
reused wait set and drains each ready one (the subscriptions are not in the executor: see
:mod:`hyst_lab.ros.take_thread`); the executor runs only the graph poll, the progress timer
and the parameter services. Every ``flush_interval_s`` (default 1 s) the open chunk goes to the
file and is fsync'd, so a killed recorder loses at most that much (``hyst bag repair`` rebuilds
the summary and metadata.yaml). With ``run_params_file`` the run record (``hyst_lab.bag.
run_record``) goes into the bag's custom_data and, at start, into the MCAP record ``hyst_run``.

The parameters are those of ``hyst_node_common.recorder_config`` (declared with their
descriptors, defaults from ``config/paper.yaml``); what to record and the counts are the plain
classes of :mod:`hyst_lab.ros.recording`, which this node binds to its subscriptions.

With ``live_port`` > 0 the recorder also serves what it records live, as a Foxglove WebSocket
server on 127.0.0.1 (:mod:`hyst_lab.ros.recorder_live`, imported only then): the take thread
offers each message, right after the bag has it, with the same bytes and log time; the view
queues it (bounded, never blocking) and a thread of its own serves the clients, thinned by
``live_rate_limits``. A port in use is a configuration error (exit 2) before any bag is made;
``live_wait_client_s`` waits for a client before subscribing. What the view drops is counted
on the live side (its ``/hyst/live_view`` channel and this node's log), never in the bag.

SIGINT and SIGTERM both stop the spin loop; the messages DDS already delivered are then taken and
written (at most 0.5 s), and the bag is closed.
"""

from __future__ import annotations

from collections.abc import Sequence
import json
from pathlib import Path
import sys
import threading
import time
from typing import Any, TYPE_CHECKING

from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import Executor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.type_support import check_is_valid_msg_type

from hyst_lab import __version__
from hyst_lab.bag import BagError, BagWriter, has_builtin_definition
from hyst_lab.bag.msgdefs import msgdef_for
from hyst_lab.bag.run_record import RECORD_NAME, RunRecord
from hyst_lab.ros.message_types import message_class, qos_to_rosbag2
from hyst_lab.ros.recorder_live import (
    add_live_topic,
    close_live_view,
    open_live_view,
    wait_for_live_client,
)
from hyst_lab.ros.recording import plan_topics, publish_time_ns, Tally
from hyst_lab.ros.take_thread import DRAIN_IDLE_S, DRAIN_LIMIT_S, TakeThread, TopicState
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.recorder_config import (
    RECORDER_PARAMS,
    RecorderConfig,
    RECORDING_STATS_KEY,
    SECTION,
)
from hyst_node_common.ros_params import (
    declare_and_read,
    descriptor,
    packaged_defaults,
    plain_value,
)
from hyst_node_common.ros_runtime import run_node
from hyst_node_common.topics import RECORDER_NODE_NAME

if TYPE_CHECKING:
    from hyst_lab.live import LiveView

_POLL_PERIOD_S = 0.1


class RecorderNode(Node):
    """
    Subscribe raw to the requested topics and write every message to a rosbag2 MCAP bag.

    Messages are written in receive order; log time is the node clock (sim time with
    use_sim_time), publish time the DDS source timestamp.  The counters are the ``tally``'s
    (:class:`Tally`): ``received``/``written`` per topic, ``receive_count`` the global
    receive-order sequence, ``lost`` the gaps in the publishers' sequence numbers (exact for one
    publisher per topic).
    """

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters, open the bag and subscribe (kwargs go to ``Node``)."""
        super().__init__(RECORDER_NODE_NAME, **kwargs)
        self._closed = False
        self._announced = False
        self._bag: BagWriter | None = None
        self.live: LiveView | None = None
        self.tally = Tally()
        self._write_error_logged = False
        self.finished = False  # run_node stops spinning when True
        self._lock = threading.Lock()  # the bag, the counters and the subscription list
        self.config = self._read_config()
        self._custom_data = self._run_custom_data()
        self._topics = {
            name: TopicState(name, request.type_name, request.best_effort)
            for name, request in plan_topics(
                self.config.topic_specs(), self.config.best_effort_topics, self.resolve_topic_name
            ).items()
        }
        self._take = TakeThread(
            self.context,
            self._topics,
            self._lock,
            self._record,
            self._flush_if_due,
            lambda: self._closed,
            self._take_failed,
        )
        self._clock_handle = self.get_clock().handle
        for state in self._topics.values():
            if state.type_name is not None:
                message_class(state.type_name)  # fail before creating the bag
        has_builtin_definition('std_msgs/msg/Header')  # load the typestore now, not on 1st msg
        # A busy port fails here, before the bag is made.
        self.live = open_live_view(
            self.config,
            {name: state.type_name for name, state in self._topics.items()},
            self.resolve_topic_name,
            self._custom_data,
            self.get_logger(),
        )
        try:
            wait_for_live_client(self.live, self.config.live_wait_client_s, self.get_logger())
            self._open_bag()
        except BaseException:
            self._close_live_view()
            raise
        self._start_timers()
        self._take.start()
        self.get_logger().info(f'recording {", ".join(self._topics)} to {self.config.output_dir}')

    def _close_live_view(self) -> None:
        """Close the live view (after the bag) and log its counters (idempotent)."""
        live, self.live = self.live, None
        close_live_view(live, self.get_logger())

    def _open_bag(self) -> None:
        """Create the bag and subscribe to the topics whose type is given."""
        self._bag = BagWriter(
            self.bag_path,
            custom_data=self._custom_data,
            flush_interval_s=self.config.flush_interval_s,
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
        if self.config.progress_period > 0.0:
            self._progress_timer = self.create_timer(
                self.config.progress_period, self._log_progress, clock=steady
            )

    # -- parameters ----------------------------------------------------------------------------

    def _read_config(self) -> RecorderConfig:
        """
        Declare the parameters of the schema with their descriptors and return them validated.

        rclpy types an empty list as a byte array: the string arrays whose default is empty, or
        that are given as an empty list, are declared by type, unset (empty) unless given; the
        others with their default; their overrides then count as consumed.
        ``declare_and_read`` declares the other parameters with their defaults from the
        packaged ``paper.yaml`` (section ``/recorder``) and refuses names the node lacks.
        """
        overrides = getattr(self, '_parameter_overrides', {})
        defaults = packaged_defaults(SECTION)
        values: dict[str, Any] = {}
        for spec in (s for s in RECORDER_PARAMS if s.kind == 'string_array'):
            given = overrides.get(spec.name)
            default = [str(v) for v in defaults.get(spec.name) or []]
            if given is not None and given.type_ == Parameter.Type.BYTE_ARRAY and not given.value:
                # An empty list ([] in a parameter file, -p x:=[]) comes typed as bytes, and
                # rclpy types it so again from an override: declared unset, it reads as empty.
                del overrides[spec.name]
                default = []
            try:
                param = self.declare_parameter(
                    spec.name, default or Parameter.Type.STRING_ARRAY, descriptor(spec)
                )
            except InvalidParameterTypeException as exc:
                raise ConfigError(
                    f'parameter {SECTION}.{spec.name} = {overrides[spec.name].value!r} is '
                    f'invalid: {exc}; allowed: {spec.allowed()}'
                ) from None
            values[spec.name] = [] if param.value is None else plain_value(param.value)
            overrides.pop(spec.name, None)
        others = [s for s in RECORDER_PARAMS if s.kind != 'string_array']
        values.update(declare_and_read(self, others, SECTION))
        return RecorderConfig.from_params(values)

    def _run_custom_data(self) -> dict[str, str]:
        """Return the bag's custom data: ``custom_data``, and the run record if a file is given."""
        data = self.config.custom_data_mapping()
        if self.config.run_params_file:
            record = RunRecord.from_param_file(
                Path(self.config.run_params_file), self.config.run_mode, __version__
            )
            data.update(record.to_custom_data())
        return data

    # -- subscriptions -------------------------------------------------------------------------

    def _subscribe(self, state: TopicState) -> None:
        """Create the raw subscription of a topic whose type is known."""
        assert state.type_name is not None
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.config.qos_depth,
            reliability=(
                ReliabilityPolicy.BEST_EFFORT if state.best_effort else ReliabilityPolicy.RELIABLE
            ),
            durability=DurabilityPolicy.VOLATILE,
        )
        self.tally.track(state.name)
        msg_class = message_class(state.type_name)
        check_is_valid_msg_type(msg_class)  # also loads the type support
        with self.handle:
            handle = _rclpy.Subscription(
                self.handle, msg_class, state.name, qos.get_c_qos_profile()
            )
        state.msg_class = msg_class
        self._take.add(state, handle)

    def _subscribe_discovered(self, state: TopicState, type_name: str) -> None:
        """Subscribe to a topic whose type was found in the graph (log unusable types once)."""
        if state.type_name == type_name:
            return  # already failed for this type
        state.type_name = type_name
        try:
            message_class(type_name)
        except ValueError as exc:
            self.get_logger().error(f'cannot subscribe to {state.name}: {exc}')
            return
        # Its channel before its first message.
        add_live_topic(self.live, state.name, type_name, self.get_logger())
        try:
            self._subscribe(state)
        except ValueError as exc:
            self.get_logger().error(f'cannot subscribe to {state.name}: {exc}')

    # -- the take thread (hyst_lab.ros.take_thread) --------------------------------------------

    def _take_failed(self, exc: Exception) -> None:
        """Log that the take thread failed and end the node (``finished``)."""
        self.get_logger().error(f'the take loop failed: {type(exc).__name__}: {exc}')
        self.finished = True

    def _flush_if_due(self) -> None:
        if self._bag is not None:
            try:
                self._bag.flush_if_due()
            except (BagError, OSError) as exc:
                self.get_logger().error(f'cannot flush the bag: {exc}')

    def drain(self, limit_s: float = DRAIN_LIMIT_S, idle_s: float = DRAIN_IDLE_S) -> None:
        """Stop the take thread, then take what arrives until ``idle_s`` passes with nothing."""
        self._take.drain(limit_s, idle_s)

    def _record(self, state: TopicState, data: bytes, info: dict[str, Any]) -> None:
        """Write one raw message: log time = node clock now, publish time = source stamp."""
        clock = self._clock_handle  # the node clock's C handle: Clock.now() costs 4x more
        with clock:
            log_time = clock.get_now().nanoseconds
        self.tally.receive(state.name, info['publication_sequence_number'])
        if self._closed or self._bag is None:
            return
        publish_time = publish_time_ns(info['source_timestamp'], log_time)
        try:
            if not state.registered:
                self._register(self._bag, state, refresh=True)
            self._bag.write(state.name, data, log_time, publish_time)
        except BagError as exc:
            if not self._write_error_logged:
                self.get_logger().error(f'cannot record {state.name}: {exc}')
                self._write_error_logged = True
            return
        self.tally.wrote(state.name)
        if self.live is not None:
            self.live.offer(state.name, log_time, data)  # what the bag got; never blocks

    def _register(self, bag: BagWriter, state: TopicState, *, refresh: bool) -> None:
        """Add the topic to the bag, with the publishers' offered QoS as far as known."""
        assert state.type_name is not None
        if refresh:
            self._refresh_offered_qos(state)
        msgdef = msgdef_for(state.type_name)
        bag.add_topic(state.name, state.type_name, state.offered_qos or [], msgdef=msgdef)
        state.registered = True

    def _refresh_offered_qos(self, state: TopicState) -> None:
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
            if publishers < self.config.expected_publishers:
                return False
        if not self._announced:
            self._announced = True
            self.get_logger().info('recorder ready')
        return True

    # -- shutdown ------------------------------------------------------------------------------

    @property
    def bag_path(self) -> Path:
        """Return the bag directory."""
        return Path(self.config.output_dir)

    def close(self) -> None:
        """Register topics without messages, close the bag and log the counts (idempotent)."""
        self._take.stop()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            bag, self._bag = self._bag, None
        for state in self._topics.values():
            if state.subscription is not None:
                state.subscription.destroy_when_not_in_use()
        if bag is None:
            self._close_live_view()
            return
        try:
            for state in self._topics.values():
                if state.subscription is not None and not state.registered:
                    try:
                        self._register(bag, state, refresh=False)
                    except BagError as exc:
                        self.get_logger().error(f'cannot add {state.name} to the bag: {exc}')
        finally:
            bag.custom_data[RECORDING_STATS_KEY] = json.dumps(self.tally.stats(), sort_keys=True)
            bag.close()
            self._close_live_view()
        self.get_logger().info(f'recorded {self.tally.counts_text(self._topics)}')
        self.get_logger().info(
            f'recorder process CPU time {time.process_time():.3f} s (every thread, the live '
            "view's included)"
        )
        gaps = self.tally.gaps_text()
        if gaps is not None:
            self.get_logger().warning(
                f'publisher sequence gaps (messages lost before recording): {gaps}'
            )

    def _log_progress(self) -> None:
        """Log the counters if they changed since the last progress line."""
        if self.tally.progressed():
            self.get_logger().info(f'recorder progress: {self.tally.counts_text(self._topics)}')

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
