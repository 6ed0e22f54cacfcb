"""
``hyst run --live`` and ``hyst replay --live`` end to end, with the JavaScript client.

The client (``tests/support/js/client.js``: ``@foxglove/ws-protocol`` over a WebSocket offering
``foxglove.sdk.v1``) connects to the recorder's live view of a short lockstep run, which waits
for it (``--live-wait-client``), subscribes to every channel and collects until the run ends;
its messages are checked against the bag of the same run, thinned as the recorder's default
``live_rate_limits`` say. A stalled client and a port in use change nothing / fail cleanly.

What "the same bag" can mean, measured here: two lockstep runs without the live view (0.5 s,
command-filter method) record the same bytes in the same order on every topic but
``/diagnostics``, whose messages come from wall-clock timers (their number and stamps vary);
the log times, the recorder's sim-time clock when it takes a message, vary by up to tens of
milliseconds between runs (the recorder is not part of the lockstep loop). So the runs are
compared by their topics and, per topic but ``/diagnostics``, their messages' bytes in order;
the first test checks that two runs without ``--live`` agree so, so that a difference in the
others can come only from the live view. Skipped, saying so, without Node.js.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
import os
from pathlib import Path
import socket
import subprocess
import sys
import time
from typing import Any

from live_support import (
    JsClient,
    labelled,
    LAYOUT,
    messages_by_topic,
    plain,
    running,
    short_run_bag,
    SUBPROTOCOL,
)
import pytest

from hyst_lab.bag import open_bag
from hyst_lab.live import ensure_port_free, LiveViewError, rate_limits_for
from hyst_lab.live.parameters import run_parameters
from hyst_lab.live.view import STATS_TOPIC
from hyst_node_common.param_file import default_param_file, load_param_file, node_section
from hyst_node_common.recorder_config import parse_rate_limits, SECTION

T_END_S = '0.5'
METHOD_DIR = 'command_filter'
DIAGNOSTICS = '/diagnostics'
STATE = '/controller/controller_state'
SIGNALS = '/controller/controller_signals'
SCRIPT_OUTPUT = '/studio_script/controller_signals'
RUN_TIMEOUT_S = 240.0
WAIT_CLIENT_S = '120'
CLIENT_TIMEOUT_MS = 240_000

pytestmark = pytest.mark.ros


def free_port() -> int:
    """Return a TCP port of 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(('127.0.0.1', 0))
        return int(sock.getsockname()[1])


def run_env() -> dict[str, str]:
    """Return the environment of a ``hyst run``: it picks (and locks) a free ROS domain."""
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    env.pop('ROS_DOMAIN_ID', None)
    env.pop('HYST_DOMAIN_DEFAULTED', None)
    return env


def hyst(*args: str) -> list[str]:
    return [sys.executable, '-m', 'hyst_lab.cli', *args]


def run_command(out: Path, *extra: str) -> list[str]:
    return hyst('run', '--method', 'cf', '--t-end', T_END_S, '--out', str(out), *extra)


def start(command: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        command,
        env=run_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
    )


def finish(proc: subprocess.Popen[str]) -> tuple[int, str]:
    """Wait for a started command; return its exit code and stderr."""
    try:
        _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return int(proc.returncode), err


def wait_listening(port: int, proc: subprocess.Popen[str], limit_s: float = 120.0) -> None:
    """Wait until something listens on ``port`` (the live view); fail if ``proc`` ends first."""
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        try:
            ensure_port_free(port)
        except LiveViewError:
            return
        if proc.poll() is not None:
            _, err = proc.communicate()
            pytest.fail(f'the command ended ({proc.returncode}) before listening: {err[-3000:]}')
        time.sleep(0.05)
    pytest.fail(f'nothing listened on port {port} within {limit_s} s')


def same_bag_key(bag_dir: Path) -> tuple[list[str], dict[str, list[bytes]]]:
    """Return a bag's topics and, per topic but /diagnostics, its messages' bytes in order."""
    bag = open_bag(bag_dir)
    data: dict[str, list[bytes]] = {}
    for message in bag.messages():
        if message.topic != DIAGNOSTICS:
            data.setdefault(message.topic, []).append(bytes(message.cdr))
    return sorted(bag.topics), data


def recorder_log(out: Path) -> str:
    return (out / 'logs' / f'{METHOD_DIR}_recorder.log').read_text(errors='replace')


def default_rate_limits(topics: Mapping[str, str]) -> dict[str, float]:
    """Return the recorder's default live rate limits of a root-namespace bag's topics."""
    section = node_section(load_param_file(default_param_file()), SECTION)
    return rate_limits_for(parse_rate_limits(section['live_rate_limits']), topics)


def thinned(times: list[int], rate_hz: float) -> list[int]:
    """Return the indices of the messages a rate limit passes (LiveView's rule)."""
    gap, last, kept = round(1e9 / rate_hz), None, []
    for i, t in enumerate(times):
        if last is None or not 0 <= t - last < gap:
            kept.append(i)
            last = t
    return kept


def check_client_saw_the_bag(result: dict[str, Any], bag_dir: Path) -> None:
    """Check what the client collected against the bag: channels, messages, names, parameters."""
    bag = open_bag(bag_dir)
    recorded = messages_by_topic(bag_dir)
    limits = default_rate_limits(bag.topics)
    assert limits, 'the default rate limits name none of the run topics'
    assert result['complete'] and result['protocol'] == SUBPROTOCOL
    assert result['errors'] == [] and result['statuses'] == []
    channels = {c['topic']: c for c in result['channels']}
    assert set(channels) == set(bag.topics) | {SIGNALS, STATS_TOPIC}
    for topic, type_name in bag.topics.items():
        assert channels[topic]['schemaName'] == type_name
        assert (channels[topic]['encoding'], channels[topic]['schemaEncoding']) == (
            'cdr',
            'ros2msg',
        )
    for topic, messages in recorded.items():
        times = [m.log_time_ns for m in bag.messages([topic])]
        kept = thinned(times, limits[topic]) if topic in limits else list(range(len(times)))
        got = result['messages'].get(topic, [])
        assert [int(g['logTime']) for g in got] == [times[i] for i in kept], topic
        assert [g['message'] for g in got] == [plain(messages[i]) for i in kept], topic
    kept_states = thinned([m.log_time_ns for m in bag.messages([STATE])], limits[STATE])
    named = [labelled(recorded[STATE][i]) for i in kept_states]
    assert {'e_1', 'v', 'theta_hat', 'zeta_d', 'dzeta_d'} <= set(named[0])
    assert [g['message'] for g in result['messages'][SIGNALS]] == named
    (script,) = result['scripts']
    assert script['diagnostics'] == [] and script['inputs'] == [STATE]
    assert [o['message'] for o in result['outputs'][SCRIPT_OUTPUT]] == named
    params = {p['name']: p['value'] for p in result['parameters']}
    assert params == run_parameters(bag.custom_data)
    assert params['hyst.mode'] == 'lockstep'
    assert params['/controller.method'] == 'command_filter'


@pytest.fixture(scope='module')
def plain_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Record two short lockstep runs without the live view; return their bags."""
    bags = []
    for n in (1, 2):
        out = tmp_path_factory.mktemp(f'plain{n}') / 'run'
        code, err = finish(start(run_command(out)))
        assert code == 0, err[-3000:]
        bags.append(out / METHOD_DIR)
    return bags


@pytest.fixture
def collector_config() -> Iterator[dict[str, Any]]:
    yield {
        'readyOnSubscribe': True,
        'untilClose': True,
        'timeoutMs': CLIENT_TIMEOUT_MS,
        'expect': None,
        'layout': str(LAYOUT),
    }


@pytest.mark.timeout(300)
def test_two_lockstep_runs_record_the_same_messages(plain_runs: list[Path]) -> None:
    first, second = (same_bag_key(b) for b in plain_runs)
    assert first[0] == second[0] and DIAGNOSTICS in first[0]
    assert first[1] == second[1]
    assert all(len(v) > 400 for v in first[1].values())  # 0.5 s at 1 kHz (/clock too)


@pytest.mark.timeout(360)
def test_a_client_watches_a_live_run_and_the_bag_is_the_same(
    plain_runs: list[Path], js: JsClient, tmp_path: Path, collector_config: dict[str, Any]
) -> None:
    port = free_port()
    out = tmp_path / 'live'
    proc = start(
        run_command(out, '--live', '--live-port', str(port), '--live-wait-client', WAIT_CLIENT_S)
    )
    wait_listening(port, proc)
    client = js.start('collect', {'url': f'ws://127.0.0.1:{port}', **collector_config})
    with running(client):
        js.wait_event(client, 'ready')
        result = js.wait_event(client, 'result')  # at the end of the run
    code, err = finish(proc)
    assert code == 0, err[-3000:]
    assert f'ws://127.0.0.1:{port}' in err
    assert same_bag_key(out / METHOD_DIR) == same_bag_key(plain_runs[0])
    log = recorder_log(out)
    assert 'live view: a client subscribed to 7 of 7 channels' in log
    assert ' 0 dropped (queue full), 0 not publishable' in log
    check_client_saw_the_bag(result, out / METHOD_DIR)


@pytest.mark.timeout(360)
def test_a_stalled_client_changes_nothing_in_the_run(
    plain_runs: list[Path], js: JsClient, tmp_path: Path
) -> None:
    """
    A client that stops reading at its first message: the run and its bag are as without it.

    In a 0.5 s run thinned by the rate limits the stalled socket's buffers do not fill (the
    view's own tests stall a client under 40 000 messages); here it is the run that must not
    notice.
    """
    port = free_port()
    out = tmp_path / 'stalled'
    proc = start(
        run_command(out, '--live', '--live-port', str(port), '--live-wait-client', WAIT_CLIENT_S)
    )
    wait_listening(port, proc)
    config = {'url': f'ws://127.0.0.1:{port}', 'readyOnSubscribe': True}
    with running(js.start('stall', config)) as client:
        js.wait_event(client, 'ready')
        js.wait_event(client, 'stalled')
        code, err = finish(proc)
    assert code == 0, err[-3000:]
    assert same_bag_key(out / METHOD_DIR) == same_bag_key(plain_runs[0])
    assert 'live view: a client subscribed to 7 of 7 channels' in recorder_log(out)


def test_a_live_port_in_use_is_exit_2_naming_it(tmp_path: Path) -> None:
    out = tmp_path / 'busy'
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(('127.0.0.1', 0))
        sock.listen()
        port = int(sock.getsockname()[1])
        for command in (
            run_command(out, '--live', '--live-port', str(port)),
            hyst('replay', str(tmp_path), '--live', '--live-port', str(port)),
        ):
            code, err = finish(start(command))
            assert code == 2, err
            assert f'127.0.0.1:{port}' in err and 'in use' in err and 'Traceback' not in err
    assert not out.exists()  # refused before any node or folder


def test_live_options_go_with_live(tmp_path: Path) -> None:
    code, err = finish(start(run_command(tmp_path / 'x', '--live-port', '9')))
    assert code == 2 and '--live-port goes with --live' in err
    code, err = finish(start(hyst('replay', str(tmp_path), '--live', '--clock')))
    assert code == 2 and '--clock does not go with --live' in err


@pytest.mark.timeout(180)
def test_a_client_watches_a_bag_replayed_live(
    js: JsClient, tmp_path: Path, collector_config: dict[str, Any]
) -> None:
    bag_dir = short_run_bag(tmp_path / 'bag', 'command_filter', 1.0)
    port = free_port()
    proc = start(
        hyst(
            'replay',
            str(bag_dir),
            '--live',
            '--live-port',
            str(port),
            '--live-wait-client',
            WAIT_CLIENT_S,
            '--rate',
            '4',
        )
    )
    wait_listening(port, proc)
    client = js.start('collect', {'url': f'ws://127.0.0.1:{port}', **collector_config})
    with running(client):
        js.wait_event(client, 'ready')
        result = js.wait_event(client, 'result')
    try:
        stdout, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    total = sum(open_bag(bag_dir).message_counts.values())
    assert f'served {total} of {total} messages live' in stdout
    check_client_saw_the_bag(result, bag_dir)
