"""
Shared pieces of the node tests: bounded spinning, topic recording, node processes.

Every wait here has a wall-clock limit and fails with a message that says what was awaited.
Processes started here get the test's ROS domain and the loopback Fast DDS profile.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import contextlib
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from hyst_node_common.dds_env import dds_env
from hyst_node_common.lean_executor import LeanExecutor
from hyst_node_common.throttle import Throttle
from hyst_node_common.topics import (  # noqa: F401 - re-exported for the node tests
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    CONTROLLER_STATE_TOPIC,
    STATE_TOPIC,
)

REPO_ROOT = Path(__file__).resolve().parents[2]
LOOPBACK_PROFILE = REPO_ROOT / 'config' / 'fastdds_loopback.xml'
PACKAGES = ('hyst_node_common', 'hyst_sim', 'adaptive_ctrl', 'hyst_lab')
SRC_DIRS = [REPO_ROOT / 'src' / p for p in PACKAGES]

DT_NS = 1_000_000  # config/paper.yaml: 1 kHz
# How long a process that does not exit gets to print its stacks after SIGABRT [s].
STACK_DUMP_WAIT_S = 5.0


def reliable_qos(depth: int = 1000) -> QoSProfile:
    """Return the reliable keep-last QoS the nodes use."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


# -- spinning ------------------------------------------------------------------------------
def spin_until(
    executor: Executor,
    predicate: Callable[[], bool],
    timeout_s: float,
    what: str | Callable[[], str],
    poll_s: float = 0.01,
) -> float:
    """
    Spin ``executor`` until ``predicate()`` is true; return the wall time it took.

    :raises AssertionError: after ``timeout_s`` of wall time, naming ``what``.
    """
    start = time.monotonic()
    deadline = start + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            text = what() if callable(what) else what
            raise AssertionError(f'timed out after {timeout_s} s waiting for {text}')
        executor.spin_once(timeout_sec=poll_s)
    return time.monotonic() - start


def spin_sending(
    executor: Executor,
    send: Callable[[], None],
    until: Callable[[], bool],
    timeout_s: float,
    what: str,
    period_s: float = 0.01,
) -> None:
    """Spin, calling ``send()`` every ``period_s``, until ``until()``; bounded."""
    deadline = time.monotonic() + timeout_s
    next_send = time.monotonic()
    while not until():
        now = time.monotonic()
        if now > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        if now >= next_send:
            send()
            next_send = now + period_s
        executor.spin_once(timeout_sec=0.002)


def spin_for(executor: Executor, duration_s: float, poll_s: float = 0.005) -> None:
    """Spin ``executor`` for ``duration_s`` of wall time."""
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=poll_s)


class NodeGroup:
    """
    A single-threaded executor and the nodes added to it, all torn down on exit.

    ``with NodeGroup(context) as group: group.add(a, b)``; on leaving the block every added
    node is removed and destroyed (last added first) and the executor is shut down.
    """

    def __init__(self, context: Context) -> None:
        """Create the executor on ``context``."""
        self.executor = LeanExecutor(context=context)
        self.nodes: list[Node] = []

    def add(self, *nodes: Node) -> None:
        """Add nodes to the executor (and to the teardown)."""
        for node in nodes:
            self.executor.add_node(node)
            self.nodes.append(node)

    def close(self) -> None:
        """Remove and destroy the nodes, shut the executor down."""
        for node in reversed(self.nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        self.nodes.clear()
        self.executor.shutdown()

    def __enter__(self) -> NodeGroup:
        """Return the group."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Tear everything down."""
        self.close()


# -- recording -----------------------------------------------------------------------------
@dataclass
class ControllerStates:
    """Received ``~/controller_state`` messages: the field names and one row per message."""

    names: list[str] = field(default_factory=list)
    rows: list[tuple[float, ...]] = field(default_factory=list)

    def column(self, name: str) -> list[float]:
        """Return one field of every row."""
        j = self.names.index(name)
        return [row[j] for row in self.rows]


class Recorder(Node):
    """
    A test node that records what the nodes under test publish and can play a peer.

    Records /controller/controller_state (rows + field names), /joint_states (stamp ns,
    name, position, velocity, effort), /clock (ns) and /effort_controller/commands (data)
    as asked; publishes commands or joint states for the tests that stand in for a node.
    """

    def __init__(
        self,
        context: Context,
        *,
        controller_state: bool = False,
        joint_states: bool = False,
        clock: bool = False,
        commands: bool = False,
        publish_commands: bool = False,
        publish_states: bool = False,
        publish_clock: bool = False,
        depth: int = 30000,
        name: str = 'test_recorder',
    ) -> None:
        """Create the subscriptions and publishers asked for (all reliable, ``depth``)."""
        super().__init__(name, context=context)
        qos = reliable_qos(depth)
        self.ctrl = ControllerStates()
        self.states: list[tuple[int, list[str], list[float], list[float], list[float]]] = []
        self.clock_ns: list[int] = []
        self.commands: list[list[float]] = []
        self.command_times: list[float] = []
        if controller_state:
            self.create_subscription(Float64MultiArray, CONTROLLER_STATE_TOPIC, self._on_ctrl, qos)
        if joint_states:
            self.create_subscription(JointState, STATE_TOPIC, self._on_state, qos)
        if clock:
            self.create_subscription(Clock, CLOCK_TOPIC, self._on_clock, qos)
        if commands:
            self.create_subscription(Float64MultiArray, COMMAND_TOPIC, self._on_command, qos)
        self.command_pub = (
            self.create_publisher(Float64MultiArray, COMMAND_TOPIC, qos)
            if publish_commands
            else None
        )
        self.state_pub = (
            self.create_publisher(JointState, STATE_TOPIC, qos) if publish_states else None
        )
        self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, qos) if publish_clock else None

    def _on_ctrl(self, msg: Float64MultiArray) -> None:
        if not self.ctrl.names:
            self.ctrl.names = msg.layout.dim[0].label.split(',')
        self.ctrl.rows.append(tuple(msg.data))

    def _on_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.states.append(
            (stamp, list(msg.name), list(msg.position), list(msg.velocity), list(msg.effort))
        )

    def _on_clock(self, msg: Clock) -> None:
        self.clock_ns.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def _on_command(self, msg: Float64MultiArray) -> None:
        self.commands.append(list(msg.data))
        self.command_times.append(time.monotonic())

    def send_command(self, data: Sequence[float]) -> None:
        """Publish a command with ``data`` (any length, any values)."""
        assert self.command_pub is not None
        self.command_pub.publish(Float64MultiArray(data=[float(x) for x in data]))

    def send_state(
        self,
        stamp_ns: int | None,
        names: Sequence[str],
        position: Sequence[float],
        velocity: Sequence[float],
        clock: bool = False,
    ) -> None:
        """
        Publish a joint state (and first /clock at the same time if ``clock``).

        ``stamp_ns`` None stamps it with this node's ROS time now, as a real-time plant does.
        """
        assert self.state_pub is not None
        if stamp_ns is None:
            stamp_ns = self.get_clock().now().nanoseconds
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.name = list(names)
        msg.position = [float(x) for x in position]
        msg.velocity = [float(x) for x in velocity]
        if clock:
            assert self.clock_pub is not None
            self.clock_pub.publish(Clock(clock=msg.header.stamp))
        self.state_pub.publish(msg)


class RecordingLogger:
    """
    Wraps a node's logger and keeps (level, message) of every call, throttled or not.

    Each call is forwarded through a fresh rclpy logger of the same name: rclpy keys its
    filters by call site, and here every call would come from the same line.
    """

    def __init__(self, inner: Any) -> None:
        """Forward to loggers named like ``inner`` (an rclpy logger)."""
        self.name = inner.name
        self.records: list[tuple[str, str]] = []

    def _log(self, level: str, msg: str, **kwargs: Any) -> bool:
        self.records.append((level, msg))
        return bool(getattr(RcutilsLogger(self.name), level)(msg, **kwargs))

    def debug(self, msg: str, **kwargs: Any) -> bool:
        return self._log('debug', msg, **kwargs)

    def info(self, msg: str, **kwargs: Any) -> bool:
        return self._log('info', msg, **kwargs)

    def warning(self, msg: str, **kwargs: Any) -> bool:
        return self._log('warning', msg, **kwargs)

    warn = warning

    def error(self, msg: str, **kwargs: Any) -> bool:
        return self._log('error', msg, **kwargs)

    def messages(self, level: str) -> list[str]:
        """Return the messages logged at ``level``."""
        return [m for lv, m in self.records if lv == level]


def record_logger(node: Node) -> RecordingLogger:
    """
    Make ``node.get_logger()`` return a recording wrapper (instance attribute).

    The node's own hot-path throttle (``_throttle``, a :class:`Throttle`) is replaced by one
    that lets every line through, so that the recorded lines are all the node would say.
    """
    logger = RecordingLogger(node.get_logger())
    node.get_logger = lambda: logger  # type: ignore[method-assign]
    if isinstance(getattr(node, '_throttle', None), Throttle):
        node._throttle = Throttle(0.0)  # type: ignore[attr-defined]
    return logger


def all_finite(values: Sequence[float]) -> bool:
    """Return True if every value is finite."""
    return all(math.isfinite(x) for x in values)


# -- processes -----------------------------------------------------------------------------
def node_env(domain_id: int) -> dict[str, str]:
    """Return the environment for a node process: the test's domain, DDS on loopback."""
    env = dds_env(LOOPBACK_PROFILE, domain_id)
    env['PYTHONUNBUFFERED'] = '1'
    env['PYTHONFAULTHANDLER'] = '1'  # SIGABRT prints every thread's stack (wait_exit)
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    old = env.get('PYTHONPATH', '')
    env['PYTHONPATH'] = os.pathsep.join([str(p) for p in SRC_DIRS] + ([old] if old else []))
    return env


class NodeProcess:
    """A node started as ``python -m <module> <args>``, output in files under ``log_dir``."""

    def __init__(
        self, module: str, args: Sequence[str], domain_id: int, log_dir: Path, tag: str
    ) -> None:
        """Start the process."""
        self.tag = tag
        self.stdout_path = log_dir / f'{tag}.stdout'
        self.stderr_path = log_dir / f'{tag}.stderr'
        self._out = self.stdout_path.open('wb')
        self._err = self.stderr_path.open('wb')
        self.popen = subprocess.Popen(
            [sys.executable, '-m', module, *args],
            env=node_env(domain_id),
            stdin=subprocess.DEVNULL,
            stdout=self._out,
            stderr=self._err,
            cwd=REPO_ROOT,
        )

    @property
    def pid(self) -> int:
        """Return the process id."""
        return self.popen.pid

    def poll(self) -> int | None:
        """Return the exit code, or None while running."""
        return self.popen.poll()

    def output(self) -> str:
        """Return the process's stdout and stderr so far (for failure messages)."""
        self._out.flush()
        self._err.flush()
        out = self.stdout_path.read_text(errors='replace')
        err = self.stderr_path.read_text(errors='replace')
        return (
            f'--- {self.tag} stdout ---\n{out[-4000:]}\n--- {self.tag} stderr ---\n{err[-4000:]}'
        )

    def stderr(self) -> str:
        """Return the stderr so far."""
        return self.stderr_path.read_text(errors='replace')

    def signal(self, signum: int) -> float:
        """Send ``signum``; return the monotonic time it was sent."""
        t = time.monotonic()
        self.popen.send_signal(signum)
        return t

    def kill(self) -> None:
        """Kill the process (this one, by pid) if it still runs, and reap it."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGKILL)
            try:
                self.popen.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
        self._out.close()
        self._err.close()


def wait_exit(
    procs: Sequence[NodeProcess], timeout_s: float, executor: Executor | None = None
) -> dict[str, tuple[int, float]]:
    """
    Wait until every process exited (spinning ``executor`` meanwhile, if given).

    :returns: tag -> (exit code, monotonic time the exit was noticed).
    :raises AssertionError: after ``timeout_s``, with the output of those still running and
        the Python stack of each of their threads where it hangs (SIGABRT to faulthandler).
    """
    deadline = time.monotonic() + timeout_s
    done: dict[str, tuple[int, float]] = {}
    while len(done) < len(procs):
        for p in procs:
            if p.tag not in done:
                rc = p.poll()
                if rc is not None:
                    done[p.tag] = (rc, time.monotonic())
        if len(done) == len(procs):
            break
        if time.monotonic() > deadline:
            running = [p for p in procs if p.tag not in done]
            for p in running:
                p.signal(signal.SIGABRT)
            for p in running:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.popen.wait(STACK_DUMP_WAIT_S)
            raise AssertionError(
                f'processes {[p.tag for p in running]} did not exit within {timeout_s} s\n'
                + '\n'.join(p.output() for p in running)
            )
        if executor is not None:
            executor.spin_once(timeout_sec=0.001)
        else:
            time.sleep(0.001)
    return done
