"""
What the live view costs a run: ``hyst run`` with and without ``--live``, in one bench run.

:func:`measure_live` runs the paper's command-filter run in lockstep, interleaved: without the
live view, with it and no client, and with it and a client subscribed to every channel from
the start (``--live-wait-client``); each figure is the plant's own step rate (steps over the
wall time from its t = 0 state to its last step, start-up and the client wait excluded), and
the recorder process's CPU time (every thread: the view's and the WebSocket server's too),
which the machine's load disturbs less than a rate.

The client (:class:`DrainingClient`) is a minimal Foxglove WebSocket client on the standard
library: it offers the ``foxglove.sdk.v1`` subprotocol, subscribes to every channel the server
advertises and reads (and counts) everything it is sent, as a Foxglove app showing every
topic would; it runs in a thread of the bench's process, on the same cores as the run.
"""

from __future__ import annotations

import base64
from collections.abc import Sequence
import json
import os
from pathlib import Path
import re
import socket
import statistics
import struct
import subprocess
import tempfile
import threading
import time
from typing import Any, Final

SUBPROTOCOL: Final = 'foxglove.sdk.v1'
CONNECT_TIMEOUT_S: Final = 120.0  # the recorder starts listening a few seconds into a run
WAIT_CLIENT_S: Final = 120.0
RUN_TIMEOUT_S: Final = 900.0
_OP_TEXT, _OP_BINARY, _OP_CLOSE, _OP_PING, _OP_PONG = 1, 2, 8, 9, 10
_CPU_LINE: Final = re.compile(r'recorder process CPU time ([0-9.]+) s')
_LIVE_LINE: Final = re.compile(
    r'live view: (\d+) messages offered, (\d+) passed on, (\d+) thinned by the rate limits, '
    r'(\d+) dropped'
)


class DrainingClient:
    """A Foxglove WebSocket client in a thread: subscribes to everything, reads and counts."""

    def __init__(self, port: int, host: str = '127.0.0.1') -> None:
        """Connect (retrying until the server listens) and serve in a daemon thread."""
        self.host, self.port = host, port
        self.messages = 0  # data messages received
        self.channels = 0  # channels subscribed
        self.error: str | None = None
        self._sock: socket.socket | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='bench-live-client', daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop reading and close the connection."""
        self._stop.set()
        if self._sock is not None:
            try:
                self._sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        try:
            sock = self._connect()
            self._sock = sock
            buffer = self._handshake(sock)
            self._serve(sock, buffer)
        except (OSError, ValueError) as exc:
            if not self._stop.is_set():
                self.error = f'{type(exc).__name__}: {exc}'

    def _connect(self) -> socket.socket:
        deadline = time.monotonic() + CONNECT_TIMEOUT_S
        while True:
            try:
                return socket.create_connection((self.host, self.port), timeout=1.0)
            except OSError:
                if self._stop.is_set() or time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def _handshake(self, sock: socket.socket) -> bytes:
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f'GET / HTTP/1.1\r\nHost: {self.host}:{self.port}\r\nUpgrade: websocket\r\n'
            f'Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n'
            f'Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n'
        )
        sock.sendall(request.encode())
        sock.settimeout(None)
        data = b''
        while b'\r\n\r\n' not in data:
            chunk = sock.recv(4096)
            if not chunk:
                raise ValueError('the server closed the connection during the handshake')
            data += chunk
        head, _, rest = data.partition(b'\r\n\r\n')
        if b' 101 ' not in head.split(b'\r\n', 1)[0]:
            raise ValueError(f'handshake refused: {head.decode(errors="replace")[:200]}')
        return rest

    def _send(self, sock: socket.socket, opcode: int, payload: bytes) -> None:
        """Send one masked frame (a client's frames are masked)."""
        mask = os.urandom(4)
        size = len(payload)
        if size < 126:
            header = struct.pack('!BB', 0x80 | opcode, 0x80 | size)
        elif size < 1 << 16:
            header = struct.pack('!BBH', 0x80 | opcode, 0x80 | 126, size)
        else:
            header = struct.pack('!BBQ', 0x80 | opcode, 0x80 | 127, size)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        sock.sendall(header + mask + masked)

    def _serve(self, sock: socket.socket, buffer: bytes) -> None:
        reader = _FrameReader(sock, buffer)
        next_id = 0
        while not self._stop.is_set():
            frame = reader.read()
            if frame is None:
                return
            opcode, payload = frame
            if opcode == _OP_BINARY:
                self.messages += 1
            elif opcode == _OP_TEXT:
                message = json.loads(payload)
                if message.get('op') == 'advertise':
                    subscriptions = []
                    for channel in message.get('channels', []):
                        subscriptions.append({'id': next_id, 'channelId': channel['id']})
                        next_id += 1
                    self.channels += len(subscriptions)
                    request = {'op': 'subscribe', 'subscriptions': subscriptions}
                    self._send(sock, _OP_TEXT, json.dumps(request).encode())
            elif opcode == _OP_PING:
                self._send(sock, _OP_PONG, payload)
            elif opcode == _OP_CLOSE:
                return


class _FrameReader:
    """Read WebSocket frames (unmasked, from a server), joining fragments."""

    def __init__(self, sock: socket.socket, buffer: bytes) -> None:
        self._sock = sock
        self._buffer = bytearray(buffer)

    def _take(self, n: int) -> bytes | None:
        while len(self._buffer) < n:
            chunk = self._sock.recv(1 << 16)
            if not chunk:
                return None
            self._buffer += chunk
        out = bytes(self._buffer[:n])
        del self._buffer[:n]
        return out

    def read(self) -> tuple[int, bytes] | None:
        """Return the next message (opcode, payload); None when the connection ended."""
        opcode, parts = 0, []
        while True:
            head = self._take(2)
            if head is None:
                return None
            fin, code, size = head[0] & 0x80, head[0] & 0x0F, head[1] & 0x7F
            if size >= 126:
                extra = self._take(2 if size == 126 else 8)
                if extra is None:
                    return None
                size = struct.unpack('!H' if len(extra) == 2 else '!Q', extra)[0]
            payload = self._take(size) if size else b''
            if payload is None:
                return None
            if code:
                opcode = code
            parts.append(payload)
            if fin:
                return opcode, b''.join(parts)


def free_port() -> int:
    """Return a TCP port of 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(('127.0.0.1', 0))
        return int(sock.getsockname()[1])


def _run_once(out: Path, t_end_s: float, live: str) -> dict[str, Any]:
    """Run ``hyst run`` (``live``: off, on, client); return its plant step rate and counters."""
    from adaptive_ctrl.methods import PROPOSED
    from hyst_lab.bench.nodes import hyst_run_command, STEPS_RE

    command = hyst_run_command(out, t_end_s)
    port = free_port()
    if live != 'off':
        command += ['--live', '--live-port', str(port)]
    if live == 'client':
        command += ['--live-wait-client', repr(WAIT_CLIENT_S)]
    client = DrainingClient(port) if live == 'client' else None
    try:
        proc = subprocess.run(
            command, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False
        )
    finally:
        if client is not None:
            client.close()
    if proc.returncode != 0:
        raise RuntimeError(f'hyst run ({live}) failed ({proc.returncode}):\n{proc.stderr[-3000:]}')
    logs = out / 'logs'
    match = STEPS_RE.search((logs / f'{PROPOSED}_plant.log').read_text(errors='replace'))
    if match is None:
        raise RuntimeError(f'{logs}: the plant reported no step rate')
    result: dict[str, Any] = {
        'mode': live,
        'steps_per_s': int(match.group(1)) / float(match.group(2)),
    }
    recorder_log = (logs / f'{PROPOSED}_recorder.log').read_text('utf-8', 'replace')
    cpu = _CPU_LINE.search(recorder_log)
    if cpu is None:
        raise RuntimeError(f'{logs}: the recorder reported no CPU time')
    result['recorder_cpu_s'] = float(cpu.group(1))
    counters = _LIVE_LINE.search(recorder_log)
    if counters is not None:
        result['offered'], result['passed_on'], result['thinned'], result['dropped'] = (
            int(g) for g in counters.groups()
        )
    if client is not None:
        if client.error is not None or not client.channels:
            raise RuntimeError(f'the live client did not subscribe: {client.error}')
        result['client_messages'] = client.messages
        result['client_channels'] = client.channels
    return result


def measure_live(
    t_end_s: float, repeats: int, modes: Sequence[str] = ('off', 'on', 'client')
) -> dict[str, Any]:
    """
    Return the plant step rates of ``hyst run`` without and with the live view, and ratios.

    Each of ``repeats`` rounds runs every mode once, in turn; a figure is the median over the
    rounds (``live_rounds``: every run). ``live_dropped``: messages the view dropped (queue
    full) in all live runs.
    """
    rates: dict[str, list[float]] = {m: [] for m in modes}
    cpu: dict[str, list[float]] = {m: [] for m in modes}
    rounds: list[dict[str, Any]] = []
    last: dict[str, dict[str, Any]] = {}
    dropped = 0
    with tempfile.TemporaryDirectory(prefix='hyst-bench-live-') as tmp:
        for r in range(repeats):
            for mode in modes:
                got = _run_once(Path(tmp) / f'{mode}_{r}', t_end_s, mode)
                rates[mode].append(got['steps_per_s'])
                cpu[mode].append(got['recorder_cpu_s'])
                rounds.append(got)
                dropped += int(got.get('dropped', 0))
                last[mode] = got
    off = statistics.median(rates['off'])
    out: dict[str, Any] = {
        'live_t_end_s': t_end_s,
        'live_repeats': repeats,
        'live_off_steps_per_s': off,
        'live_off_recorder_cpu_s': statistics.median(cpu['off']),
        'live_dropped': dropped,
        'live_rounds': rounds,
    }
    for mode in ('on', 'client'):
        if mode in rates:
            out[f'live_{mode}_steps_per_s'] = statistics.median(rates[mode])
            out[f'live_{mode}_vs_off'] = out[f'live_{mode}_steps_per_s'] / off
            out[f'live_{mode}_recorder_cpu_s'] = statistics.median(cpu[mode])
    if 'client' in rates:
        out['live_client_messages'] = last['client']['client_messages']
        out['live_client_channels'] = last['client']['client_channels']
        out['live_passed_on'] = last['client'].get('passed_on')
        out['live_offered'] = last['client'].get('offered')
    return out
