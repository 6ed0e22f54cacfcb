"""
Two network namespaces joined by a veth pair: two "hosts" on one machine, for fault tests.

Everything here stays off the real network: the namespaces have only their loopback and their
end of the veth pair (created directly inside them, never in the caller's namespace), with
addresses of a private /30 that exists only there. Fast DDS in each namespace gets the profile
``hyst dds-profile`` makes for a host: only that namespace's veth address, static peers, no
multicast, no shared memory.

The link is cut with ``ip link set ... down`` on one end (the other end loses carrier, so both
directions stop; local traffic on the address keeps working) and, where the kernel has it,
disturbed with ``tc qdisc ... netem`` (loss, delay).

Needs root (CAP_NET_ADMIN) and ``ip``; :func:`unavailable_reason` says why not otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time
from typing import IO

from hyst_lab.ros.dds_profile import multi_host_profile
from hyst_node_common.dds_env import dds_env

PREFIX = 'hystft'  # every namespace made here is named PREFIX<pid>x<n><a|b>
SUBNET_A = '10.231.77.1'
SUBNET_B = '10.231.77.2'
PREFIX_LEN = 30
CMD_TIMEOUT_S = 10.0


class NetnsError(RuntimeError):
    """An ``ip`` or ``tc`` command failed; the message quotes it and its output."""


class NetnsUnavailable(NetnsError):
    """The kernel refuses a veth pair (no veth support): a reason to skip, not a failure."""


def _run(args: Sequence[str], check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run a command, capture its output; raise NetnsError on failure if ``check``."""
    proc = subprocess.run(
        list(args), capture_output=True, text=True, timeout=CMD_TIMEOUT_S, stdin=subprocess.DEVNULL
    )
    if check and proc.returncode != 0:
        raise NetnsError(
            f'{" ".join(args)} failed ({proc.returncode}): {(proc.stderr or proc.stdout).strip()}'
        )
    return proc


def unavailable_reason() -> str | None:
    """Return why namespaces cannot be made here (not root, no ``ip``, refused), else None."""
    if shutil.which('ip') is None:
        return 'the ip command (iproute2) is not installed'
    if os.geteuid() != 0:
        return f'network namespaces need root (CAP_NET_ADMIN); running as uid {os.geteuid()}'
    probe = f'{PREFIX}{os.getpid()}probe'
    proc = _run(['ip', 'netns', 'add', probe], check=False)
    if proc.returncode != 0:
        return f'ip netns add refused: {(proc.stderr or proc.stdout).strip()}'
    _run(['ip', 'netns', 'del', probe], check=False)
    return None


def remove_stale_namespaces() -> list[str]:
    """Delete namespaces left by earlier runs of these helpers whose process is gone."""
    proc = _run(['ip', 'netns', 'list'], check=False)
    removed = []
    for line in proc.stdout.splitlines():
        name = line.split()[0] if line.split() else ''
        if not name.startswith(PREFIX):
            continue
        digits = ''.join(ch for ch in name[len(PREFIX) :].split('x')[0] if ch.isdigit())
        if digits and not Path(f'/proc/{digits}').exists():
            _run(['ip', 'netns', 'del', name], check=False)
            removed.append(name)
    return removed


@dataclass(frozen=True)
class Host:
    """One namespace of the pair: its name, its veth end and that end's address."""

    netns: str
    dev: str
    address: str
    peer_address: str

    def exec_prefix(self) -> list[str]:
        """Return the command prefix that runs a program inside this namespace."""
        return ['ip', 'netns', 'exec', self.netns]

    def fastdds_profile(self, non_blocking_send: bool = True) -> str:
        """
        Return the Fast DDS profile for participants in this namespace.

        The profile ``hyst dds-profile`` makes for a host (this veth address, the peer's as
        the static peer); ``non_blocking_send`` False only to show why it is on by default.
        """
        return multi_host_profile(self.address, [self.peer_address], non_blocking_send)


class VethPair:
    """
    Two namespaces ``a`` and ``b`` joined by a veth pair (``a`` = .1, ``b`` = .2 of a /30).

    Use as a context manager, or call :meth:`create` and (always, e.g. in a finalizer)
    :meth:`destroy`. Names are unique per process and instance.
    """

    _count = 0

    def __init__(self) -> None:
        """Choose the names (nothing is created yet)."""
        VethPair._count += 1
        base = f'{PREFIX}{os.getpid()}x{VethPair._count}'
        tag = f'hf{os.getpid() % 100000}x{VethPair._count}'  # interface names: <= 15 chars
        self.a = Host(f'{base}a', f'{tag}a', SUBNET_A, SUBNET_B)
        self.b = Host(f'{base}b', f'{tag}b', SUBNET_B, SUBNET_A)
        self.created: list[str] = []
        self.netem: str | None = None

    def create(self) -> VethPair:
        """Create both namespaces, the veth pair inside them, addresses, links up."""
        for host in (self.a, self.b):
            _run(['ip', 'netns', 'add', host.netns])
            self.created.append(host.netns)
        try:
            _run(
                [
                    'ip',
                    'link',
                    'add',
                    self.a.dev,
                    'netns',
                    self.a.netns,
                    'type',
                    'veth',
                    'peer',
                    'name',
                    self.b.dev,
                    'netns',
                    self.b.netns,
                ]
            )
        except NetnsError as exc:
            raise NetnsUnavailable(f'no veth pair: {exc}') from None
        for host in (self.a, self.b):
            _run(
                [
                    'ip',
                    '-n',
                    host.netns,
                    'addr',
                    'add',
                    f'{host.address}/{PREFIX_LEN}',
                    'dev',
                    host.dev,
                ]
            )
            _run(['ip', '-n', host.netns, 'link', 'set', 'lo', 'up'])
            _run(['ip', '-n', host.netns, 'link', 'set', host.dev, 'up'])
        self.wait_carrier()
        return self

    def _operstate(self, host: Host) -> str:
        out = _run(['ip', '-n', host.netns, '-o', 'link', 'show', host.dev]).stdout
        return out.partition(' state ')[2].split(' ')[0]

    def wait_carrier(self, timeout_s: float = 5.0) -> None:
        """
        Wait until both ends report operstate UP (carrier).

        Fast DDS drops a whitelisted interface that is not running when a participant starts,
        and a veth end gets its carrier a moment after ``link set up``.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            states = {h.dev: self._operstate(h) for h in (self.a, self.b)}
            if all(s == 'UP' for s in states.values()):
                return
            if time.monotonic() > deadline:
                raise NetnsError(f'veth pair has no carrier after {timeout_s} s: {states}')
            time.sleep(0.01)

    def destroy(self) -> None:
        """Delete the namespaces (the veth pair goes with them); safe to call twice."""
        for name in reversed(self.created):
            _run(['ip', 'netns', 'del', name], check=False)
        self.created.clear()

    def __enter__(self) -> VethPair:
        """Create the pair."""
        try:
            return self.create()
        except BaseException:
            self.destroy()
            raise

    def __exit__(self, *exc: object) -> None:
        """Destroy the pair."""
        self.destroy()

    # -- faults ---------------------------------------------------------------------------
    def cut(self) -> float:
        """Take the link down (a's end; b loses carrier); return the wall time (time.time)."""
        _run(['ip', '-n', self.a.netns, 'link', 'set', self.a.dev, 'down'])
        return time.time()

    def restore(self) -> float:
        """Bring the link back up; return the wall time (time.time) when it was done."""
        _run(['ip', '-n', self.a.netns, 'link', 'set', self.a.dev, 'up'])
        self.wait_carrier()
        return time.time()

    def link_is_up(self) -> bool:
        """Return True if a's end of the link is administratively up."""
        out = _run(['ip', '-n', self.a.netns, '-o', 'link', 'show', self.a.dev]).stdout
        flags = out.partition('<')[2].partition('>')[0].split(',')
        return 'UP' in flags

    def netem_unavailable_reason(self) -> str | None:
        """Return why ``tc qdisc ... netem`` cannot be used on the link, else None."""
        if shutil.which('tc') is None:
            return 'the tc command (iproute2) is not installed'
        proc = _run(
            [
                'ip',
                'netns',
                'exec',
                self.a.netns,
                'tc',
                'qdisc',
                'add',
                'dev',
                self.a.dev,
                'root',
                'netem',
                'delay',
                '1ms',
            ],
            check=False,
        )
        if proc.returncode != 0:
            return (
                'tc netem is not available in this kernel (sch_netem): '
                f'{(proc.stderr or proc.stdout).strip()}'
            )
        _run(
            ['ip', 'netns', 'exec', self.a.netns, 'tc', 'qdisc', 'del', 'dev', self.a.dev, 'root'],
            check=False,
        )
        return None

    def set_netem(self, loss_percent: float, delay_ms: float) -> None:
        """Put netem loss and delay on both ends (each direction gets both)."""
        spec = ['delay', f'{delay_ms}ms', 'loss', f'{loss_percent}%']
        for host in (self.a, self.b):
            _run(
                [
                    'ip',
                    'netns',
                    'exec',
                    host.netns,
                    'tc',
                    'qdisc',
                    'replace',
                    'dev',
                    host.dev,
                    'root',
                    'netem',
                    *spec,
                ]
            )
        self.netem = ' '.join(spec)

    def clear_netem(self) -> None:
        """Remove the netem qdiscs again."""
        for host in (self.a, self.b):
            _run(
                ['ip', 'netns', 'exec', host.netns, 'tc', 'qdisc', 'del', 'dev', host.dev, 'root'],
                check=False,
            )
        self.netem = None


# -- processes inside a namespace ---------------------------------------------------------
def host_env(
    base: Mapping[str, str], profile: Path, domain_id: int, python_path: Sequence[Path] = ()
) -> dict[str, str]:
    """
    Return the environment of a ROS process in a namespace with Fast DDS profile ``profile``.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is SUBNET so that rmw_fastrtps applies the profile as it
    is (LOCALHOST would replace its transport by a loopback one); the namespace's only
    non-loopback interface is the veth end, and the profile allows only its address.
    """
    env = dds_env(profile, domain_id, base)
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    # wall-clock log stamps with the logger name, so that the tests can time the log lines
    env['RCUTILS_CONSOLE_OUTPUT_FORMAT'] = '[{severity}] [{time}] [{name}]: {message}'
    if python_path:
        old = env.get('PYTHONPATH', '')
        env['PYTHONPATH'] = os.pathsep.join([str(p) for p in python_path] + ([old] if old else []))
    return env


class HostProcess:
    """``python -m <module> <args>`` inside a namespace; stdout and stderr in one log file."""

    def __init__(
        self,
        host: Host,
        module: str,
        args: Sequence[str],
        env: Mapping[str, str],
        log_path: Path,
        cwd: Path,
        tag: str,
    ) -> None:
        """Start the process (``ip netns exec`` execs it: the pid is the program's)."""
        self.tag = tag
        self.host = host
        self.log_path = log_path
        self._log: IO[bytes] = log_path.open('wb')
        self.popen = subprocess.Popen(
            [*host.exec_prefix(), sys.executable, '-m', module, *args],
            env=dict(env),
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            cwd=cwd,
        )

    @property
    def pid(self) -> int:
        """Return the process id."""
        return self.popen.pid

    def poll(self) -> int | None:
        """Return the exit code, or None while running."""
        return self.popen.poll()

    def log(self) -> str:
        """Return the whole log so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def output(self) -> str:
        """Return the tail of the log (for failure messages)."""
        return f'--- {self.tag} ({self.host.netns}) ---\n{self.log()[-4000:]}'

    def interrupt(self, timeout_s: float = 10.0) -> int:
        """Send SIGINT, wait for the exit (SIGKILL after ``timeout_s``); return the code."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.kill()
        return int(self.popen.returncode)

    def kill(self) -> None:
        """Kill this process (by its pid) if it still runs, and reap it."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGKILL)
            try:
                self.popen.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
        self._log.close()
