"""
LiveView without a client, and its parts.

Bad input, the producer's side (offer never blocks nor raises, what it drops is counted), the
signal decoder, the run's parameters and the bag feed's pacing.
"""

from __future__ import annotations

from collections.abc import Iterator
import math
from pathlib import Path
import socket
import struct
import threading
import time

from live_support import labelled, REFERENCE_BAGS
import pytest

from hyst_lab.bag import open_bag
from hyst_lab.live import (
    ensure_port_free,
    feed_bag,
    live_view_for_bag,
    LiveView,
    LiveViewError,
)
from hyst_lab.live.parameters import run_parameters, RunParametersError
from hyst_lab.live.signals import (
    LabelledArrayError,
    SignalDecoder,
    signals_json,
    signals_topic,
)
from hyst_node_common.cdr import encode_float64_multi_array

STATE = '/controller/controller_state'
TOPICS = {
    '/joint_states': 'sensor_msgs/msg/JointState',
    STATE: 'std_msgs/msg/Float64MultiArray',
}


@pytest.fixture
def listener() -> Iterator[int]:
    """Return a port that a socket listens on (as another server would)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(('127.0.0.1', 0))
    sock.listen()
    try:
        yield int(sock.getsockname()[1])
    finally:
        sock.close()


def test_a_port_in_use_is_a_clear_error_naming_it(listener: int) -> None:
    with pytest.raises(LiveViewError, match=f'127.0.0.1:{listener}: address already in use'):
        LiveView(TOPICS, port=listener)
    with pytest.raises(LiveViewError, match=f'127.0.0.1:{listener}: .*in use'):
        ensure_port_free(listener)


def test_a_free_port_passes_the_check() -> None:
    with LiveView(TOPICS, port=0) as live:
        port = live.port
        assert port > 0
        with pytest.raises(LiveViewError, match=str(port)):
            ensure_port_free(port)
    ensure_port_free(port)  # closed: free again


@pytest.mark.parametrize(
    ('kwargs', 'message'),
    [
        ({'port': -1}, 'port must be an integer 0..65535, got -1'),
        ({'port': 70000}, 'port must be an integer 0..65535, got 70000'),
        ({'port': True}, 'port must be an integer'),
        ({'port': 0, 'queue_size': 0}, 'queue_size must be an integer >= 1, got 0'),
        ({'port': 0, 'stats_period_s': 0.0}, r'stats_period_s must be in \(0, 3600\) s'),
        ({'port': 0, 'idle_sleep_s': math.nan}, r'idle_sleep_s must be in \(0, 3600\) s'),
    ],
)
def test_bad_arguments_are_named(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(LiveViewError, match=message):
        LiveView(TOPICS, **kwargs)


def test_a_type_without_definition_or_a_relative_topic_is_refused() -> None:
    with pytest.raises(LiveViewError, match='my_msgs/msg/Thing is not a ROS 2 Jazzy type'):
        LiveView({'/thing': 'my_msgs/msg/Thing'}, port=0)
    with pytest.raises(LiveViewError, match="topic 'joint_states' is not an absolute"):
        LiveView({'joint_states': 'sensor_msgs/msg/JointState'}, port=0)
    definition = 'float64 x\n'
    with LiveView(
        {'/thing': 'my_msgs/msg/Thing'}, port=0, definitions={'my_msgs/msg/Thing': definition}
    ) as live:
        assert live.topics['/thing'] == 'my_msgs/msg/Thing'
        live.add_topic('/other', 'my_msgs/msg/Other', 'int32 n\n')  # while it runs
        assert live.topics['/other'] == 'my_msgs/msg/Other'
        with pytest.raises(LiveViewError, match='topic /other added twice'):
            live.add_topic('/other', 'my_msgs/msg/Other', 'int32 n\n')


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(LiveViewError, match='hyst.params_yaml is not YAML'):
        LiveView(TOPICS, port=0, parameters={'hyst.params_yaml': '{: ['})
    with pytest.raises(RunParametersError, match="'/plant' has no ros__parameters"):
        run_parameters({'hyst.params_yaml': '/plant: 3\n'})
    with pytest.raises(RunParametersError, match=r'/plant.x is \{'):
        run_parameters({'hyst.params_yaml': '/plant:\n  ros__parameters:\n    x: {a: 1}\n'})


def test_offer_never_raises_and_counts_what_it_cannot_serve() -> None:
    with LiveView(TOPICS, port=0, stats_period_s=0.05) as live:
        live.offer('/not_advertised', 1, b'\x00\x01\x00\x00')
        live.offer('/joint_states', -1, b'\x00\x01\x00\x00')  # a log time the SDK refuses
        live.offer('/joint_states', 2**64, b'\x00\x01\x00\x00')
        live.offer('/joint_states', 3, None)
        live.offer('/joint_states', 4, b'\x00\x01\x00\x00')
        for _ in range(250):
            if live.stats.published + live.stats.errors + live.stats.unknown == 5:
                break
            time.sleep(0.02)
        stats = live.stats
    assert stats.offered == 5 and stats.unknown == 1 and stats.dropped == 0
    assert stats.errors == 3 and stats.published == 1
    live.offer('/joint_states', 5, b'')  # closed: dropped, not raised
    assert live.stats.dropped == 1


def test_a_full_queue_drops_and_counts_and_offer_stays_cheap() -> None:
    with LiveView(TOPICS, port=0, queue_size=10) as live:
        # A tight loop offers thousands of messages per switch of the GIL (5 ms) to the view's
        # thread: the queue of 10 fills and the rest is dropped, counted, not waited for.
        for i in range(100_000):
            live.offer('/joint_states', i, b'\x00\x01\x00\x00')
        stats = live.stats
    assert stats.offered == 100_000
    assert stats.dropped > 0
    assert stats.dropped + stats.published + stats.queued == stats.offered


def test_close_is_idempotent() -> None:
    live = LiveView(TOPICS, port=0)
    live.close()
    live.close()


@pytest.mark.parametrize('method', ['command_filter', 'dsc'])
def test_the_decoder_names_the_fields_of_the_reference_bags(method: str) -> None:
    decoder = SignalDecoder()
    n = 0
    for message in open_bag(REFERENCE_BAGS / method).messages([STATE]):
        assert decoder.decode(message.cdr) == labelled(message.msg)
        n += 1
    assert n > 10_000
    assert 'e_1' in decoder.field_names and 'v' in decoder.field_names


def test_the_decoder_follows_a_new_layout_and_refuses_unnamed_data() -> None:
    decoder = SignalDecoder()
    assert decoder.decode(encode_float64_multi_array([1.0, 2.0], 'a,b', 2, 2)) == {
        'a': 1.0,
        'b': 2.0,
    }
    assert decoder.decode(encode_float64_multi_array([3.0], 'c', 1, 1)) == {'c': 3.0}
    for cdr, why in [
        (encode_float64_multi_array([1.0, 2.0]), 'names 0 fields for 2 values'),
        (encode_float64_multi_array([1.0, 2.0], 'a', 2, 2), 'names 1 fields for 2 values'),
        (encode_float64_multi_array([1.0, 2.0], 'a,a', 2, 2), 'empty or repeated names'),
        (encode_float64_multi_array([1.0, 2.0], 'a,b', 2, 2)[:-3], 'do not fill'),
        (b'\x00\x00\x00\x00' + bytes(20), 'not little-endian CDR'),
        (b'\x00\x01\x00\x00' + bytes(8), '12 bytes are too short'),
        (b'\x00\x01\x00\x00' + struct.pack('<2I', 1, 10**6) + bytes(8), 'runs past'),
    ]:
        with pytest.raises(LabelledArrayError, match=why):
            decoder.decode(cdr)


def test_signals_json_has_no_nan() -> None:
    assert (
        signals_json({'a': 1.5, 'b': math.nan, 'c': math.inf})
        == b'{"a": 1.5, "b": null, "c": null}'
    )
    assert (
        signals_topic('/arm1/controller/controller_state') == '/arm1/controller/controller_signals'
    )
    with pytest.raises(ValueError, match='not a controller state topic'):
        signals_topic('/joint_states')


def test_the_run_parameters_of_a_reference_bag() -> None:
    bag = open_bag(REFERENCE_BAGS / 'dsc')
    params = run_parameters(bag.custom_data)
    assert params['hyst.method'] == 'dsc' and params['/controller.method'] == 'dsc'
    assert params['/plant.link_mass_kg'] == 1.0
    assert params['/controller.gains_k'] == [10.0, 10.0]
    assert 'hyst.params_yaml' not in params
    # The recorder's counts at close are not a parameter of the run.
    counted = run_parameters({**bag.custom_data, 'hyst.recording': '{"lost": {}}'})
    assert counted == params


class FakeClock:
    """A clock that sleeping advances."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds


class Recorder:
    """Stands in for a LiveView: records what it is offered, with the fake clock's time."""

    def __init__(self, clock: FakeClock, topics: dict[str, str]) -> None:
        self.clock = clock
        self.topics = topics
        self.offers: list[tuple[float, str, int]] = []

    def offer(self, topic: str, log_time_ns: int, cdr: bytes) -> None:
        self.offers.append((self.clock.now, topic, log_time_ns))


@pytest.mark.parametrize('speed', [1.0, 4.0])
def test_feed_bag_paces_by_log_time(speed: float) -> None:
    bag = open_bag(REFERENCE_BAGS / 'command_filter')
    clock = FakeClock()
    view = Recorder(clock, {STATE: bag.topics[STATE]})
    n = feed_bag(view, bag, speed=speed, end_s=0.5, clock=clock, sleep=clock.sleep)
    times = [m.log_time_ns for m in bag.messages([STATE])]
    assert n == len(view.offers) == sum(t - times[0] <= 500_000_000 for t in times) > 400
    start = view.offers[0][0]
    for wall, topic, log_time in view.offers:
        assert topic == STATE
        assert wall - start == pytest.approx(log_time / 1e9 / speed, abs=1e-9)
    assert max(clock.slept) <= 0.1


def test_feed_bag_as_fast_as_possible_and_stopped() -> None:
    bag = open_bag(REFERENCE_BAGS / 'command_filter')
    clock = FakeClock()
    view = Recorder(clock, {STATE: bag.topics[STATE]})
    n = feed_bag(view, bag, speed=math.inf, end_s=0.01, clock=clock, sleep=clock.sleep)
    assert n == len(view.offers) > 5
    assert clock.slept == []
    stop = threading.Event()
    stop.set()
    assert feed_bag(view, bag, speed=1.0, stop=stop, clock=clock, sleep=clock.sleep) == 0
    for speed in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match='replay speed must be > 0'):
            feed_bag(view, bag, speed=speed)
    with pytest.raises(ValueError, match='end_s must be >= 0'):
        feed_bag(view, bag, end_s=-1.0)


def test_live_view_for_bag_refuses_a_topic_it_lacks(tmp_path: Path) -> None:
    with pytest.raises(LiveViewError, match='no such topic'):
        live_view_for_bag(REFERENCE_BAGS / 'dsc', port=0, topics=['/nope'])
    live, bag = live_view_for_bag(REFERENCE_BAGS / 'dsc', port=0, topics=[STATE])
    with live:
        assert set(live.topics) == {STATE, '/controller/controller_signals', '/hyst/live_view'}


def test_a_rate_limit_thins_a_topic_by_log_time() -> None:
    limits = {'/joint_states': 100.0}  # one message per 10 ms of log time at most
    with LiveView(TOPICS, port=0, rate_limits_hz=limits) as live:
        for t_ms in [*range(50), 0, 5, 10]:  # then the log time goes back: it starts over
            live.offer('/joint_states', t_ms * 1_000_000, b'\x00\x01\x00\x00')
        for t_ms in range(3):  # a topic without a limit passes everything
            live.offer(STATE, t_ms * 1_000_000, encode_float64_multi_array([1.0], 'a', 1, 1))
        for _ in range(250):
            if live.stats.published == 5 + 2 + 3:
                break
            time.sleep(0.02)
        stats = live.stats
    # passed: 0, 10, 20, 30, 40 ms; after going back: 0 and 10 ms
    assert (stats.published, stats.decimated, stats.offered) == (10, 46, 56)
    for rate in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(LiveViewError, match='rate limit of /joint_states must be > 0 Hz'):
            LiveView(TOPICS, port=0, rate_limits_hz={'/joint_states': rate})


def test_waiting_for_a_subscriber_without_one_ends_at_the_timeout() -> None:
    with LiveView(TOPICS, port=0) as live:
        start = time.monotonic()
        assert live.wait_for_subscriber(0.2) is False
        assert time.monotonic() - start >= 0.2
        assert live.subscribed_topics == set()
        for bad in (-1.0, math.inf, math.nan):
            with pytest.raises(LiveViewError, match='timeout_s must be >= 0 s'):
                live.wait_for_subscriber(bad)
        with pytest.raises(LiveViewError, match='settle_s must be >= 0 s'):
            live.wait_for_subscriber(1.0, settle_s=-1.0)
