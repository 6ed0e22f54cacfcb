"""
LiveView: a Foxglove WebSocket server (foxglove-sdk) fed with a run's messages, off the run.

Whoever taps the run (the recorder's take thread, or :func:`hyst_lab.live.replay.feed_bag`)
calls :meth:`LiveView.offer` with ``(topic, log_time_ns, CDR bytes)``: the bytes the bag gets.
``offer`` appends to a bounded queue and returns; it never blocks and never raises. A thread of
the view's own takes the messages from the queue and logs them to the SDK's channels, and the
SDK's own threads serve the WebSocket clients (each client has a bounded backlog there, whose
oldest data messages the SDK drops for a client that does not read).

Channels, on ``127.0.0.1:<port>`` (subprotocol ``foxglove.sdk.v1``):

- every topic given, as in the bag: message encoding ``cdr``, schema ``ros2msg`` with the full
  definition text (for a Jazzy type the one the bag writer generates, rosbags'), so one layout
  works on the bag, on this view and on foxglove_bridge;
- for each controller state (``.../controller/controller_state``, a Float64MultiArray labelled
  in ``layout.dim[0].label``) its twin ``.../controller/controller_signals``: JSON, one field per
  label (``e_1``, ``v``, ``theta_hat``, ...);
- ``/hyst/live_view`` (JSON): the view's counters, every ``stats_period_s``.

The run's parameters (its run record, :mod:`hyst_lab.live.parameters`) are served as Foxglove
parameters. The view notes the clients' subscriptions: :meth:`LiveView.wait_for_subscriber` lets a
producer hold its start until a client watches (``hyst run --live-wait-client``). A full queue
drops the newest message: the drops are counted (:attr:`LiveView.stats`), published on
``/hyst/live_view`` and said to the clients as a warning status; the recording itself never sees
the view. Per-topic rate limits (by log time) thin the high-rate topics for the clients, counted as
``decimated``: measured on this 2-core machine (load 4-5) with the reference bag offered at 12 000
messages/s (a lockstep run's rate), the view cost 6 % of a core without a client and 23 % with one
subscribed to everything, 2.5 % and 6 % with 100 Hz limits on the four 1 kHz topics. No ROS.

The channels and their schemas are made by :mod:`hyst_lab.live.channels`, the clients'
subscriptions and parameter requests answered by :mod:`hyst_lab.live.clients`, the port
checked by :mod:`hyst_lab.live.ports`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import asdict, dataclass
import errno
import json
import math
import threading
import time
from types import TracebackType
from typing import Final

import foxglove
from foxglove import Channel, Context
from foxglove.websocket import Capability, StatusLevel, WebSocketServer

from hyst_lab.live.channels import open_route, ros2msg_definition, Route
from hyst_lab.live.clients import ClientListener, Subscriptions
from hyst_lab.live.errors import LiveViewError
from hyst_lab.live.parameters import ParamValue, run_parameters
from hyst_lab.live.ports import check_port_number, DEFAULT_HOST, port_is_free, port_message
from hyst_lab.live.signals import LabelledArrayError, signals_json

STATS_TOPIC: Final = '/hyst/live_view'
SERVER_NAME: Final = 'hyst live view'
# What the view holds back at most, in messages (about 1 s of a lockstep run at full speed)
# and, per client, in the SDK's backlog; how often it publishes its counters; how long its
# thread sleeps when the queue is empty (the latency it adds at most).
DEFAULT_QUEUE_SIZE: Final = 10_000
DEFAULT_CLIENT_BACKLOG: Final = 4096
DEFAULT_STATS_PERIOD_S: Final = 1.0
DEFAULT_IDLE_SLEEP_S: Final = 0.005
# wait_for_subscriber: a client that subscribed to some channels only (the Foxglove app
# subscribes to what its panels show) is taken as done when no new subscription came for this
# long; the app sends its subscriptions within a fraction of a second of connecting.
DEFAULT_SUBSCRIBE_SETTLE_S: Final = 1.0
_DROP_STATUS_ID: Final = 'hyst.live_view.dropped'
_ERROR_STATUS_ID: Final = 'hyst.live_view.errors'
_PORT_POLL_S: Final = 0.01
# close(): the SDK drops what a client's backlog still holds when its server stops, so while a
# client is subscribed the view waits this long after its last message before stopping it.
# The backlog (DEFAULT_CLIENT_BACKLOG messages of a few hundred bytes) goes out in a few ms
# on loopback; the margin is for a loaded machine whose SDK threads wait for a core.
DEFAULT_CLOSE_GRACE_S: Final = 1.0
_CHECK_EVERY: Final = 256  # messages between two looks at the clock while the queue is full


@dataclass(frozen=True)
class LiveStats:
    """
    The counters of a live view.

    ``offered``: calls of offer; ``decimated``: of those, left out by a topic's rate limit (by
    design); ``dropped``: not queued (the queue was full or the view closed); ``published``:
    messages logged to the server; ``unknown``: offered on a topic the view has no channel
    for; ``errors``: messages that could not be published (e.g. a controller state without
    labels); ``queued``: waiting now. Settled: offered = decimated + dropped + published +
    unknown + errors + queued.
    """

    offered: int
    decimated: int
    dropped: int
    published: int
    unknown: int
    errors: int
    queued: int


class LiveView:
    """
    A Foxglove WebSocket server on ``host:port`` that streams what :meth:`offer` is given.

    ``topics``: topic -> ROS 2 type name (``sensor_msgs/msg/JointState``); ``definitions``:
    type -> full ros2msg text for types that rosbags' Jazzy store lacks (what the bag has for
    them). ``parameters``: the run record (``custom_data`` of the bag). ``signal_fields``: the
    controller's field names, if known before the first message (they go into the schema of
    the named channel). ``rate_limits_hz``: topic -> the most messages per second of log time
    the view passes on (the first of a topic always; then one at least 1/rate later; a log
    time that goes back starts over): the clients get a thinned stream, the producer pays a
    dictionary look-up per message. Port 0 picks a free port (:attr:`port`). Raises
    LiveViewError.
    """

    def __init__(
        self,
        topics: Mapping[str, str],
        *,
        port: int,
        host: str = DEFAULT_HOST,
        definitions: Mapping[str, str] | None = None,
        parameters: Mapping[str, str] | None = None,
        signal_fields: tuple[str, ...] = (),
        rate_limits_hz: Mapping[str, float] | None = None,
        queue_size: int = DEFAULT_QUEUE_SIZE,
        client_backlog: int = DEFAULT_CLIENT_BACKLOG,
        stats_period_s: float = DEFAULT_STATS_PERIOD_S,
        idle_sleep_s: float = DEFAULT_IDLE_SLEEP_S,
    ) -> None:
        """Create the channels, start the server and the view's thread."""
        check_port_number(port)
        for name, value, low in (
            ('queue_size', queue_size, 1),
            ('client_backlog', client_backlog, 1),
        ):
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise LiveViewError(
                    f'live view: {name} must be an integer >= {low}, got {value!r}'
                )
        for name, seconds in (('stats_period_s', stats_period_s), ('idle_sleep_s', idle_sleep_s)):
            if not isinstance(seconds, int | float) or not 0.0 < seconds < 3600.0:
                raise LiveViewError(f'live view: {name} must be in (0, 3600) s, got {seconds!r}')
        self._min_gap_ns: dict[str, int] = {}
        for topic, rate in (rate_limits_hz or {}).items():
            if not isinstance(rate, int | float) or not 0.0 < rate < math.inf:
                raise LiveViewError(
                    f'live view: rate limit of {topic} must be > 0 Hz, got {rate!r}'
                )
            self._min_gap_ns[topic] = round(1e9 / rate)
        self._last_passed_ns: dict[str, int] = {}
        try:
            params = run_parameters(parameters or {})
        except ValueError as exc:
            raise LiveViewError(f'live view: {exc}') from None
        self._definitions = dict(definitions or {})
        self._signal_fields = tuple(signal_fields)
        self._queue: deque[tuple[str, int, bytes]] = deque()
        self._queue_size = queue_size
        self._stats_period_s = float(stats_period_s)
        self._idle_sleep_s = float(idle_sleep_s)
        self._offered = self._decimated = self._dropped = 0
        self._published = self._unknown = self._errors = 0
        self._last_error = ''
        self._last_log_time_ns = 0
        self._closed = False
        self._stopping = False
        self._context = Context()
        self._subscriptions = Subscriptions()
        self._routes: dict[str, Route] = {}
        self._stats_channel = Channel(
            STATS_TOPIC, schema=self._stats_schema(), context=self._context
        )
        for topic, type_name in topics.items():
            self.add_topic(topic, type_name)
        self._server = self._start_server(host, port, client_backlog, params)
        self.host = host
        self._thread = threading.Thread(target=self._run, name='hyst-live-view', daemon=True)
        self._thread.start()

    @staticmethod
    def _stats_schema() -> dict[str, object]:
        fields = LiveStats.__dataclass_fields__
        return {
            'title': 'hyst_lab/LiveViewStats',
            'type': 'object',
            'properties': {name: {'type': 'integer'} for name in fields},
        }

    def _start_server(
        self, host: str, port: int, backlog: int, params: Mapping[str, ParamValue]
    ) -> WebSocketServer:
        try:
            return foxglove.start_server(
                name=SERVER_NAME,
                host=host,
                port=port,
                capabilities=[Capability.Parameters],
                server_listener=ClientListener(params, self._subscriptions),
                context=self._context,
                message_backlog_size=backlog,
            )
        except RuntimeError as exc:
            text = str(exc)
            if 'in use' in text or f'os error {errno.EADDRINUSE}' in text:
                raise LiveViewError(port_message(host, port, 'address already in use')) from None
            raise LiveViewError(f'live view: cannot start on {host}:{port}: {text}') from None

    # -- channels ------------------------------------------------------------------------------

    def add_topic(self, topic: str, type_name: str, definition: str | None = None) -> None:
        """
        Advertise ``topic`` of ``type_name`` (CDR, ros2msg schema); raise LiveViewError.

        ``definition``: the full ros2msg text (what the bag stores for the topic), needed for a
        type rosbags' Jazzy store lacks (else the constructor's ``definitions`` or Jazzy's).
        Topics may be added while the view runs (a recorder learns some types from the graph;
        call it from any one thread). A controller state gets its named twin too.
        """
        if not isinstance(topic, str) or not topic.startswith('/'):
            raise LiveViewError(f'live view: topic {topic!r} is not an absolute topic name')
        if topic in self._routes:
            raise LiveViewError(f'live view: topic {topic} added twice')
        text = definition or self._definitions.get(type_name) or ros2msg_definition(type_name)
        self._routes[topic] = open_route(
            self._context, topic, type_name, text, self._signal_fields
        )

    @property
    def topics(self) -> dict[str, str]:
        """Return every advertised topic -> its schema name (ROS type, or the JSON schema's)."""
        out: dict[str, str] = {}
        for route in list(self._routes.values()):  # add_topic may run meanwhile
            for channel in (route.channel, route.signals):
                if channel is not None:
                    out[channel.topic()] = channel.schema_name() or ''
        out[STATS_TOPIC] = self._stats_channel.schema_name() or ''
        return out

    @property
    def port(self) -> int:
        """Return the port the server listens on."""
        return int(self._server.port)

    @property
    def subscribed_topics(self) -> set[str]:
        """Return the channels (topics) that a client subscribes to now."""
        return self._subscriptions.topics()

    def wait_for_subscriber(
        self, timeout_s: float, settle_s: float = DEFAULT_SUBSCRIBE_SETTLE_S
    ) -> bool:
        """
        Wait until a client has subscribed; return False if none did within ``timeout_s``.

        Done when every channel has a subscriber, or, for a client that takes some channels
        only (the Foxglove app takes those its panels show), when ``settle_s`` passed without a
        new subscription; at most ``timeout_s`` in all. Meant for before the run starts, so
        that a client sees it from its first message.
        """
        for name, seconds in (('timeout_s', timeout_s), ('settle_s', settle_s)):
            if not isinstance(seconds, int | float) or not 0.0 <= seconds < math.inf:
                raise LiveViewError(f'live view: {name} must be >= 0 s, got {seconds!r}')
        deadline = time.monotonic() + timeout_s
        subs = self._subscriptions
        while True:
            now = time.monotonic()
            if subs.count:
                if set(self.topics) <= subs.topics() or now - subs.last_s >= settle_s:
                    return True
                wake = min(deadline, subs.last_s + settle_s)
            else:
                wake = deadline
            if now >= deadline:
                return subs.count > 0
            subs.wait(max(0.0, wake - now))

    # -- the producer's side -------------------------------------------------------------------

    def offer(self, topic: str, log_time_ns: int, cdr: bytes) -> None:
        """
        Queue one message for the clients; never blocks, never raises.

        Meant for one producer thread; from several, the bound may be passed by as many
        messages as there are producers. A topic's rate limit leaves messages out (counted in
        ``decimated``); a full queue (or a closed view) drops them (``dropped``).
        """
        try:
            self._offered += 1
            gap = self._min_gap_ns.get(topic)
            if gap is not None:
                last = self._last_passed_ns.get(topic)
                if last is not None and 0 <= log_time_ns - last < gap:
                    self._decimated += 1
                    return
            if self._closed or len(self._queue) >= self._queue_size:
                self._dropped += 1
                return
            self._queue.append((topic, log_time_ns, cdr))
            if gap is not None:
                self._last_passed_ns[topic] = log_time_ns
        except Exception:  # noqa: BLE001 - the run must never see the view fail
            self._dropped += 1

    @property
    def stats(self) -> LiveStats:
        """Return the counters now."""
        return LiveStats(
            offered=self._offered,
            decimated=self._decimated,
            dropped=self._dropped,
            published=self._published,
            unknown=self._unknown,
            errors=self._errors,
            queued=len(self._queue),
        )

    # -- the view's thread ---------------------------------------------------------------------

    def _run(self) -> None:
        """Publish queued messages; counters and statuses every ``stats_period_s``."""
        pop = self._queue.popleft
        next_stats = time.monotonic() + self._stats_period_s
        said = (0, 0)
        n = 0
        while True:
            try:
                item = pop()
            except IndexError:
                if self._stopping:
                    break
                item = None
            if item is not None:
                self._publish(*item)
                n += 1
                if n % _CHECK_EVERY:
                    continue
            now = time.monotonic()
            if now >= next_stats:
                next_stats = now + self._stats_period_s
                said = self._say(said)
            if item is None:
                time.sleep(self._idle_sleep_s)
        self._say(said)

    def _publish(self, topic: str, log_time_ns: int, cdr: bytes) -> None:
        """Log one message to its channel (and its named twin); count what fails."""
        route = self._routes.get(topic)
        if route is None:
            self._unknown += 1
            return
        try:
            route.channel.log(cdr, log_time=log_time_ns)
            self._published += 1
            self._last_log_time_ns = log_time_ns
            if route.signals is not None and route.decoder is not None:
                if route.signals.has_sinks():
                    fields = route.decoder.decode(cdr)
                    route.signals.log(signals_json(fields), log_time=log_time_ns)
        except (LabelledArrayError, TypeError, ValueError, OverflowError, RuntimeError) as exc:
            self._errors += 1
            self._last_error = f'{topic}: {type(exc).__name__}: {exc}'

    def _say(self, said: tuple[int, int]) -> tuple[int, int]:
        """Publish the counters; tell the clients of new drops and errors (warning status)."""
        stats = self.stats
        try:
            self._stats_channel.log(
                json.dumps(asdict(stats)).encode(), log_time=self._last_log_time_ns
            )
            if stats.dropped != said[0]:
                self._server.publish_status(
                    f'live view dropped {stats.dropped} of {stats.offered} messages (its queue '
                    f'of {self._queue_size} was full); the recording is not affected',
                    StatusLevel.Warning,
                    _DROP_STATUS_ID,
                )
            if stats.errors != said[1]:
                self._server.publish_status(
                    f'live view could not publish {stats.errors} messages; last: '
                    f'{self._last_error}',
                    StatusLevel.Warning,
                    _ERROR_STATUS_ID,
                )
        except (TypeError, ValueError, OverflowError, RuntimeError) as exc:
            self._errors += 1
            self._last_error = f'{STATS_TOPIC}: {type(exc).__name__}: {exc}'
        return stats.dropped, stats.errors

    # -- closing -------------------------------------------------------------------------------

    def close(self, timeout_s: float = 5.0, grace_s: float = DEFAULT_CLOSE_GRACE_S) -> None:
        """
        Publish what is queued, stop the server and wait until its port is free (idempotent).

        The queue and the port get ``timeout_s`` each at most (the SDK stops its server
        asynchronously: the port is released a moment after ``stop``). While a client is
        subscribed, the server is stopped ``grace_s`` after the last message only: the SDK
        drops a client's unsent backlog at ``stop``, and has no call that says it was sent.
        """
        if self._closed:
            return
        self._closed = True
        self._stopping = True
        self._thread.join(timeout=timeout_s)
        if grace_s > 0.0 and self._subscriptions.topics():
            time.sleep(grace_s)
        port = self.port
        self._server.stop()
        for route in list(self._routes.values()):
            route.close()
        self._stats_channel.close()
        deadline = time.monotonic() + timeout_s
        while not port_is_free(self.host, port) and time.monotonic() < deadline:
            time.sleep(_PORT_POLL_S)

    def __enter__(self) -> LiveView:
        """Return the view (closed on leaving the block)."""
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close the view."""
        self.close()
