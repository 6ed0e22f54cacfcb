"""
The live view with a real client: the Foxglove WebSocket protocol's JavaScript client.

``tests/support/js/client.js`` (``@foxglove/ws-protocol`` over a ``ws`` WebSocket offering
``foxglove.sdk.v1``) connects to a LiveView fed from a bag of a short run, subscribes to every
advertised channel, decodes what arrives (ros2msg/CDR as the Foxglove app does, JSON) and runs
the shipped layout's user script on it; the test checks channels, field names, values and
parameters against the bag. A client that stalls or drops its connection changes nothing for
the producer; drops are counted and said to the clients. Skipped, saying so, without Node.
"""

from __future__ import annotations

import base64
from collections.abc import Iterator
import json
import math
from pathlib import Path
import time
from typing import Any

from live_support import (
    DIAGNOSTICS,
    JsClient,
    labelled,
    LAYOUT,
    messages_by_topic,
    plain,
    REFERENCE_BAGS,
    running,
    short_run_bag,
    SUBPROTOCOL,
)
from mcap.reader import make_reader
import pytest

from hyst_lab.bag import open_bag
from hyst_lab.live import feed_bag, live_view_for_bag, LiveView
from hyst_lab.live.parameters import run_parameters
from hyst_lab.live.view import STATS_TOPIC

SIGNALS = '/controller/controller_signals'
STATE = '/controller/controller_state'
SCRIPT_OUTPUT = '/studio_script/controller_signals'
RUN_S = 1.0  # log time of the short run
STATS_PERIOD_S = 0.1
CLIENT_TIMEOUT_MS = 60_000


@pytest.fixture(scope='module')
def run_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_run_bag(tmp_path_factory.mktemp('live') / 'run', 'command_filter', RUN_S)


@pytest.fixture
def view(run_bag: Path) -> Iterator[tuple[LiveView, Any]]:
    live, bag = live_view_for_bag(run_bag, port=0, stats_period_s=STATS_PERIOD_S)
    with live:
        yield live, bag


def collect_config(live: LiveView, expect: dict[str, int] | None, **extra: Any) -> dict[str, Any]:
    return {
        'url': f'ws://127.0.0.1:{live.port}',
        'readyTopic': STATS_TOPIC,
        'timeoutMs': CLIENT_TIMEOUT_MS,
        'expect': expect,
        **extra,
    }


def expected_counts(bag: Any) -> dict[str, int]:
    counts = dict(bag.message_counts)
    counts[SIGNALS] = counts[STATE]
    return counts


def test_the_client_sees_the_run_as_the_bag_has_it(
    js: JsClient, view: tuple[LiveView, Any], run_bag: Path
) -> None:
    live, bag = view
    recorded = messages_by_topic(run_bag)
    assert recorded[DIAGNOSTICS] and recorded[STATE]
    proc = js.start('collect', collect_config(live, expected_counts(bag), layout=str(LAYOUT)))
    with running(proc):
        ready = js.wait_event(proc, 'ready')
        assert ready['protocol'] == SUBPROTOCOL
        fed = feed_bag(live, bag, speed=2.0)
        result = js.wait_event(proc, 'result')
    assert fed == sum(bag.message_counts.values())
    assert result['complete'], f'counts {result["counts"]}, expected {expected_counts(bag)}'
    assert result['errors'] == [] and result['statuses'] == []
    assert live.stats.dropped == live.stats.errors == live.stats.unknown == 0

    # Every topic of the bag as a CDR channel with the ROS type and its ros2msg definition,
    # the named signals and the view's counters as JSON.
    channels = {c['topic']: c for c in result['channels']}
    assert set(channels) == set(bag.topics) | {SIGNALS, STATS_TOPIC}
    for topic, type_name in bag.topics.items():
        channel = channels[topic]
        assert (channel['encoding'], channel['schemaEncoding']) == ('cdr', 'ros2msg')
        assert channel['schemaName'] == type_name
        assert channel['schema'] == _schema_text(run_bag, topic)  # the bag's definition
    assert channels[SIGNALS]['encoding'] == 'json'

    # The same messages, decoded by the client, in the bag's order with its log times.
    for topic, messages in recorded.items():
        got = result['messages'][topic]
        assert [plain(m) for m in messages] == [g['message'] for g in got], topic
    log_times = [m.log_time_ns for m in bag.messages([STATE])]
    assert [int(g['logTime']) for g in result['messages'][STATE]] == log_times

    # The signals by name, on the live channel and from the layout's script on the raw topic.
    named = [labelled(m) for m in recorded[STATE]]
    assert {'e_1', 'v', 'theta_hat', 'zeta_d', 'dzeta_d'} <= set(named[0])
    assert [g['message'] for g in result['messages'][SIGNALS]] == named
    (script,) = result['scripts']
    assert script['diagnostics'] == [] and script['inputs'] == [STATE]
    assert [o['message'] for o in result['outputs'][SCRIPT_OUTPUT]] == named

    # The run's parameters, named as foxglove_bridge names a node's.
    params = {p['name']: p['value'] for p in result['parameters']}
    assert params == run_parameters(bag.custom_data)
    assert params['/controller.method'] == 'command_filter'
    assert params['/controller.gains_k'] == [10.0, 10.0]
    assert params['hyst.mode'] == 'lockstep'


def _feed_timed(live: LiveView, bag: Any, speed: float) -> tuple[int, float]:
    """Feed the bag; return the number of messages and the longest offer() [s]."""
    longest = 0.0
    original = live.offer

    def timed(topic: str, log_time_ns: int, cdr: bytes) -> None:
        nonlocal longest
        start = time.perf_counter()
        original(topic, log_time_ns, cdr)
        longest = max(longest, time.perf_counter() - start)

    live.offer = timed  # type: ignore[method-assign]
    try:
        return feed_bag(live, bag, speed=speed), longest
    finally:
        del live.offer


def _settled(live: LiveView, timeout_s: float = 30.0) -> None:
    """Wait until the view has published or dropped everything it was offered."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        s = live.stats
        done = s.published + s.decimated + s.dropped + s.unknown + s.errors
        if s.queued == 0 and done == s.offered:
            return
        time.sleep(0.05)
    raise AssertionError(f'the view did not settle: {live.stats}')


def _healthy_client_gets_everything(js: JsClient, live: LiveView, bag: Any) -> None:
    proc = js.start('collect', collect_config(live, expected_counts(bag), keep=[]))
    with running(proc):
        js.wait_event(proc, 'ready')
        feed_bag(live, bag, speed=2.0)
        result = js.wait_event(proc, 'result')
    assert result['complete'], result['counts']


@pytest.mark.parametrize('mode', ['stall', 'disconnect'])
def test_a_stalled_or_vanished_client_changes_nothing_for_the_producer(
    js: JsClient, view: tuple[LiveView, Any], mode: str
) -> None:
    live, bag = view
    bad = js.start(mode, collect_config(live, None, disconnectAfter=100))
    with running(bad):
        js.wait_event(bad, 'ready')
        total = 0
        for _ in range(10):  # the whole bag ten times, as fast as it goes (some 40 000)
            n, longest = _feed_timed(live, bag, math.inf)
            total += n
            assert longest < 0.5, f'offer() took {longest:.3f} s with a {mode} client'
        _settled(live)
        stats = live.stats
        assert stats.offered == total
        assert stats.published + stats.dropped == total and stats.errors == 0
        if mode == 'disconnect':
            assert js.wait_event(bad, 'result')['received'] == 100
        # The view still serves another client completely, paced, with the bad one around.
        _healthy_client_gets_everything(js, live, bag)


def test_drops_are_counted_and_said_to_the_clients(js: JsClient, run_bag: Path) -> None:
    live, bag = live_view_for_bag(run_bag, port=0, stats_period_s=STATS_PERIOD_S, queue_size=50)
    with live:
        config = collect_config(live, None, keep=[], stream=[STATS_TOPIC])
        proc = js.start('collect', config)
        with running(proc):
            js.wait_event(proc, 'ready')
            for _ in range(3):
                feed_bag(live, bag, speed=math.inf)  # far faster than the view's thread
            _settled(live)
            final = live.stats
            assert final.dropped > 0
            assert final.published + final.dropped == final.offered
            warning, counters = None, None
            assert proc.stdout is not None
            for line in proc.stdout:  # until both are said (or the client times out)
                event = json.loads(line)
                if event['event'] == 'status' and event['id'] == 'hyst.live_view.dropped':
                    if f'dropped {final.dropped} of {final.offered} ' in event['message']:
                        warning = event
                elif event['event'] == 'message' and event['message']['offered'] == final.offered:
                    counters = event['message']
                if warning is not None and counters is not None:
                    break
    assert warning is not None and warning['level'] == 1, 'no warning status of the drops'
    assert counters is not None and counters['dropped'] == final.dropped


@pytest.mark.parametrize('method', ['command_filter', 'dsc'])
def test_the_layout_script_names_the_fields_of_the_bag(js: JsClient, method: str) -> None:
    bag = open_bag(REFERENCE_BAGS / method)
    messages = [m for m, _ in zip(bag.messages([STATE]), range(2000))]
    config = {
        'layout': str(LAYOUT),
        'topic': STATE,
        'schemaName': bag.topics[STATE],
        'schema': _schema_text(REFERENCE_BAGS / method, STATE),
        'messages': [base64.b64encode(m.cdr).decode() for m in messages],
    }
    result = js.run('scripts', config, timeout_s=60)
    (script,) = result['scripts']
    assert script['diagnostics'] == []
    assert script['output'] == SCRIPT_OUTPUT and script['inputs'] == [STATE]
    named = [labelled(m.msg) for m in messages]
    assert set(named[0]) <= set(script['fields'])
    assert [o['message'] for o in result['outputs'][SCRIPT_OUTPUT]] == named


def _schema_text(bag_dir: Path, topic: str) -> str:
    """Return the ros2msg text the bag's MCAP file stores for ``topic``."""
    (file,) = bag_dir.glob('*.mcap')
    with open(file, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    channel = next(c for c in summary.channels.values() if c.topic == topic)
    return summary.schemas[channel.schema_id].data.decode()


def _thinned(times: list[int], rate_hz: float) -> list[int]:
    """Return the indices of the messages a rate limit passes (LiveView's rule)."""
    gap, last, kept = round(1e9 / rate_hz), None, []
    for i, t in enumerate(times):
        if last is None or not 0 <= t - last < gap:
            kept.append(i)
            last = t
    return kept


def test_rate_limits_thin_the_stream_as_said(js: JsClient, run_bag: Path) -> None:
    limits = {'/joint_states': 50.0, STATE: 20.0, '/clock': 10.0}
    live, bag = live_view_for_bag(
        run_bag, port=0, stats_period_s=STATS_PERIOD_S, rate_limits_hz=limits
    )
    recorded = messages_by_topic(run_bag)
    times = {t: [m.log_time_ns for m in bag.messages([t])] for t in bag.topics}
    kept = {
        t: _thinned(times[t], limits[t]) if t in limits else list(range(len(times[t])))
        for t in bag.topics
    }
    expect = {t: len(k) for t, k in kept.items()} | {SIGNALS: len(kept[STATE])}
    with live:
        proc = js.start('collect', collect_config(live, expect))
        with running(proc):
            js.wait_event(proc, 'ready')
            feed_bag(live, bag, speed=math.inf)
            result = js.wait_event(proc, 'result')
        _settled(live)
        stats = live.stats
    assert result['complete'], result['counts']
    assert stats.dropped == 0
    assert stats.decimated == sum(len(times[t]) - len(kept[t]) for t in limits) > 0
    for topic, indices in kept.items():
        got = result['messages'][topic]
        assert [int(g['logTime']) for g in got] == [times[topic][i] for i in indices], topic
        assert [g['message'] for g in got] == [plain(recorded[topic][i]) for i in indices]
    named = [labelled(recorded[STATE][i]) for i in kept[STATE]]
    assert [g['message'] for g in result['messages'][SIGNALS]] == named


def test_closing_the_view_delivers_what_it_published_to_a_subscribed_client(
    js: JsClient, run_bag: Path
) -> None:
    # The SDK drops a client's backlog when its server stops: close() must let it be sent
    # first. The bag is offered as fast as it goes and the view closed at once, so the
    # backlog is at its fullest when the server stops.
    topic = '/joint_states'
    live, bag = live_view_for_bag(run_bag, port=0, stats_period_s=STATS_PERIOD_S)
    with live:
        config = collect_config(live, None, keep=[topic], untilClose=True, readyOnSubscribe=True)
        proc = js.start('collect', config)
        with running(proc):
            js.wait_event(proc, 'ready')
            assert live.wait_for_subscriber(CLIENT_TIMEOUT_MS / 1000.0)
            fed = feed_bag(live, bag, speed=math.inf, topics=[topic])
            live.close()
            result = js.wait_event(proc, 'result')
    assert fed == bag.message_counts[topic] == live.stats.published
    times = [m.log_time_ns for m in bag.messages([topic])]
    assert [int(g['logTime']) for g in result['messages'].get(topic, [])] == times
