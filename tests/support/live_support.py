"""
Helpers of the live-view tests: the JavaScript client (tests/support/js/), bags, plain messages.

The client's npm packages are pinned in ``tests/support/js/package-lock.json`` and installed with
``npm ci`` into a cache directory named by the lock's hash (``$HYST_LIVE_JS_CACHE``, else
``$XDG_CACHE_HOME/hyst_lab/live-js`` or ``~/.cache/hyst_lab/live-js``), once per lock; the
tests that need it are skipped, saying why, where node or npm is missing or ``npm ci`` fails.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
import contextlib
import fcntl
import hashlib
import json
import os
from pathlib import Path
import shutil
import subprocess
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores

from hyst_lab.bag import BagWriter, open_bag

REPO_ROOT = Path(__file__).resolve().parents[2]
JS_DIR = REPO_ROOT / 'tests' / 'support' / 'js'
CLIENT = JS_DIR / 'client.js'
LAYOUT = REPO_ROOT / 'config' / 'foxglove' / 'hyst_layout.json'
REFERENCE_BAGS = REPO_ROOT / 'bags' / 'reference'
SUBPROTOCOL = 'foxglove.sdk.v1'
NPM_CI_TIMEOUT_S = 300
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _cache_root() -> Path:
    if os.environ.get('HYST_LIVE_JS_CACHE'):
        return Path(os.environ['HYST_LIVE_JS_CACHE'])
    base = os.environ.get('XDG_CACHE_HOME') or str(Path.home() / '.cache')
    return Path(base) / 'hyst_lab' / 'live-js'


def install_js_client() -> Path:
    """Return the node_modules of the client's pinned packages (npm ci once per lock)."""
    node, npm = shutil.which('node'), shutil.which('npm')
    if node is None or npm is None:
        missing = ' and '.join(n for n, p in (('node', node), ('npm', npm)) if p is None)
        pytest.skip(f'{missing} not found on PATH: the JavaScript client test needs Node.js')
    lock = JS_DIR / 'package-lock.json'
    digest = hashlib.sha256(lock.read_bytes() + (JS_DIR / 'package.json').read_bytes())
    root = _cache_root()
    target = root / digest.hexdigest()[:16]
    modules = target / 'node_modules'
    if (modules / '.package-lock.json').is_file():
        return modules
    root.mkdir(parents=True, exist_ok=True)
    with open(root / '.lock', 'w') as lock_file:
        fcntl.flock(lock_file, fcntl.LOCK_EX)  # another test run may be installing it
        if (modules / '.package-lock.json').is_file():
            return modules
        work = root / f'.{target.name}.{os.getpid()}'
        shutil.rmtree(work, ignore_errors=True)
        work.mkdir()
        for name in ('package.json', 'package-lock.json'):
            shutil.copy2(JS_DIR / name, work / name)
        proc = subprocess.run(
            [npm, 'ci', '--no-audit', '--no-fund', '--ignore-scripts'],
            cwd=work,
            capture_output=True,
            text=True,
            timeout=NPM_CI_TIMEOUT_S,
        )
        if proc.returncode != 0:
            shutil.rmtree(work, ignore_errors=True)
            pytest.skip(f'npm ci of tests/support/js failed: {(proc.stdout + proc.stderr)[-500:]}')
        shutil.rmtree(target, ignore_errors=True)
        os.replace(work, target)
    return modules


class JsClient:
    """Runs tests/support/js/client.js with the installed packages."""

    def __init__(self, modules: Path, tmp_path: Path) -> None:
        self.modules = modules
        self.tmp_path = tmp_path
        self._n = 0

    def start(self, mode: str, config: Mapping[str, Any]) -> subprocess.Popen[str]:
        """Start the client in ``mode``; its stdout gives JSON lines."""
        self._n += 1
        path = self.tmp_path / f'client_{self._n}_{mode}.json'
        path.write_text(json.dumps(config), encoding='utf-8')
        env = dict(os.environ, NODE_PATH=str(self.modules))
        return subprocess.Popen(
            ['node', str(CLIENT), mode, str(path)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )

    @staticmethod
    def wait_event(proc: subprocess.Popen[str], event: str) -> dict[str, Any]:
        """Read the client's lines until ``event``; fail with its stderr if it ends first."""
        assert proc.stdout is not None
        for line in proc.stdout:
            data = json.loads(line)
            if data.get('event') == event:
                assert isinstance(data, dict)
                return data
        proc.wait()
        stderr = proc.stderr.read() if proc.stderr else ''
        raise AssertionError(f'client ended (exit {proc.returncode}) before {event!r}: {stderr}')

    def run(self, mode: str, config: Mapping[str, Any], timeout_s: float) -> dict[str, Any]:
        """Run the client to its result (modes without a server)."""
        proc = self.start(mode, config)
        try:
            result = self.wait_event(proc, 'result')
            proc.wait(timeout=timeout_s)
        finally:
            stop(proc)
        return result


def stop(proc: subprocess.Popen[str]) -> None:
    """Kill the client if it still runs and reap it."""
    if proc.poll() is None:
        proc.kill()
    proc.wait()
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()


def plain(value: Any) -> Any:
    """Return a rosbags message (or field) as JSON-like Python: dicts, lists, numbers, text."""
    msgtype = getattr(value, '__msgtype__', None)
    if isinstance(msgtype, str):  # the fields of its definition (no constants, no __msgtype__)
        fields = [name for name, _ in TYPESTORE.fielddefs[msgtype][1]]
        return {name: plain(getattr(value, name)) for name in fields}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    return value


def labelled(msg: Any) -> dict[str, float]:
    """Return a labelled Float64MultiArray (rosbags) as {label: value}."""
    names = msg.layout.dim[0].label.split(',')
    return dict(zip(names, msg.data.tolist(), strict=True))


def diagnostics_cdr(stamp_ns: int, name: str, message: str) -> bytes:
    """Return a serialized diagnostic_msgs/DiagnosticArray with one status."""
    types = TYPESTORE.types
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=''
    )
    status = types['diagnostic_msgs/msg/DiagnosticStatus'](
        level=0,
        name=name,
        message=message,
        hardware_id='',
        values=[types['diagnostic_msgs/msg/KeyValue'](key='periods', value='250')],
    )
    array = types['diagnostic_msgs/msg/DiagnosticArray'](header=header, status=[status])
    return bytes(TYPESTORE.serialize_cdr(array, 'diagnostic_msgs/msg/DiagnosticArray'))


DIAGNOSTICS = '/diagnostics'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'


def short_run_bag(path: Path, method: str, end_s: float) -> Path:
    """
    Write a bag of the first ``end_s`` of a reference run, with /diagnostics added.

    Every message of the reference bag up to ``end_s`` of log time, as recorded, plus a
    DiagnosticArray of plant and controller every quarter of ``end_s`` (the reference bags
    predate /diagnostics); the run record is the reference bag's.
    """
    ref = open_bag(REFERENCE_BAGS / method)
    with BagWriter(path, custom_data=ref.custom_data) as writer:
        for topic, type_name in ref.topics.items():
            writer.add_topic(topic, type_name, [])
        writer.add_topic(DIAGNOSTICS, DIAGNOSTICS_TYPE, [])
        end_ns = round(end_s * 1e9)
        stamps = [end_ns * k // 4 for k in (1, 2, 3)]
        for message in ref.messages():
            if message.log_time_ns > end_ns:
                break
            while stamps and stamps[0] <= message.log_time_ns:
                stamp = stamps.pop(0)
                for node in ('plant: simulation loop', 'controller: control loop'):
                    writer.write(DIAGNOSTICS, diagnostics_cdr(stamp, node, 'ok'), stamp)
            writer.write(message.topic, message.cdr, message.log_time_ns)
    return path


def messages_by_topic(bag_path: Path) -> dict[str, list[Any]]:
    """Return topic -> its messages in order, deserialized (rosbags)."""
    out: dict[str, list[Any]] = {}
    for message in open_bag(bag_path).messages():
        out.setdefault(message.topic, []).append(message.msg)
    return out


@contextlib.contextmanager
def running(proc: subprocess.Popen[str]) -> Iterator[subprocess.Popen[str]]:
    """Stop the client on leaving the block."""
    try:
        yield proc
    finally:
        stop(proc)
