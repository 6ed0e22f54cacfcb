"""
The Jazzy ``main()`` pattern shared by the project's nodes, with a clean signal path.

SIGINT and SIGTERM stop the spin loop from Python (rclpy's own handlers are not installed),
so that a node can still publish its final message (the controller's safe command) before
the context is shut down. The loop wakes at least every ``POLL_S`` to notice a signal. A node
says what it does then by being a :class:`StoppableNode`: ``main()`` of each node is one call
of :func:`run_node`.

The hot loop runs on :class:`~hyst_node_common.lean_executor.LeanExecutor` (one reused wait
set, direct takes); :func:`drive_sim_time_from_messages` lets a node set its sim time from the
stamps of the messages it already takes instead of a ``/clock`` subscription of its own.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
import signal
import sys
from types import FrameType
from typing import Any, Generic, TypeVar

import rclpy
from rclpy.clock import ROSClock
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import ok, try_shutdown

from hyst_node_common.lean_executor import LeanExecutor
from hyst_node_common.loop_monitor import LoopMonitor
from hyst_node_common.param_file import config_defaults, load_param_file
from hyst_node_common.paramspec import ConfigError, NodeConfig
from hyst_node_common.realtime import RealtimeLoop, stop_and_report
from hyst_node_common.ros_params import declare_and_read
from hyst_node_common.throttle import Throttle
from hyst_node_common.topics import CLOCK_TOPIC

POLL_S = 0.05
WARN_THROTTLE_S = 1.0  # hot-path warnings of a node: at most one per key this often
ConfigT = TypeVar('ConfigT', bound=NodeConfig)
RCLError = _rclpy.RCLError


class StoppableNode(Node):
    """
    A node that :func:`run_node` stops in two steps, both its own.

    :meth:`on_stop` runs after a stop signal while the context is still valid (publish a last
    message, wait for its acknowledgement, write what was received); :meth:`release` runs
    first in :meth:`destroy_node` (stop a loop thread, close a bag), so that a node destroyed
    without a signal (a test, a finished run) releases what it holds too.
    """

    def on_stop(self) -> None:
        """Do what must happen after a stop signal, before the node is destroyed."""

    def release(self) -> None:
        """Release what the node holds; called first by :meth:`destroy_node`."""

    def destroy_node(self) -> None:
        """Release what the node holds, then destroy the node."""
        self.release()
        super().destroy_node()


class ConfiguredNode(StoppableNode, Generic[ConfigT]):
    """
    A plant or controller node: its config, throttled hot-path lines, its real-time loop.

    The config is validated from the node's declared parameters (the schema and section of
    ``config_type``); ``_throttle`` lets a hot-path warning through once per key and
    ``WARN_THROTTLE_S``; ``rt_loop``, if the node starts one, is stopped on release and its
    statistics logged with :meth:`loop_counters`; :meth:`loop_monitor` gives its deadline
    figures after the stop too (the final diagnostics).
    """

    def __init__(self, name: str, config_type: type[ConfigT], **kwargs: object) -> None:
        """Create the node ``name`` and read its config (kwargs go to Node)."""
        super().__init__(name, **kwargs)  # type: ignore[arg-type]
        self._throttle = Throttle(WARN_THROTTLE_S)  # hot-path log lines, cheaply throttled
        section = config_type.SECTION
        values = declare_and_read(self, config_type.PARAMS, section, config_defaults(config_type))
        self.config: ConfigT = config_type.from_params(values, config_type.SECTION)
        self.rt_loop: RealtimeLoop | None = None
        self._stopped_monitor: LoopMonitor | None = None

    def loop_monitor(self) -> LoopMonitor | None:
        """Return the deadline monitor of the real-time loop, running or stopped (None: none)."""
        return self.rt_loop.monitor if self.rt_loop is not None else self._stopped_monitor

    def loop_counters(self) -> dict[str, Any]:
        """Return the node's counters logged with its loop statistics (none here)."""
        return {}

    def stop_loop(self) -> None:
        """Stop the real-time loop thread (if any) and log its period statistics."""
        loop, self.rt_loop = self.rt_loop, None
        if loop is not None:
            self._stopped_monitor = loop.monitor
        stop_and_report(loop, self.get_logger(), self.loop_counters)

    def release(self) -> None:
        """Stop the real-time loop (before the node is destroyed)."""
        self.stop_loop()


class _Stop:
    """Set by the signal handler."""

    requested = False
    signum = 0


def run_node(
    factory: Callable[..., Node],
    argv: Sequence[str] | None = None,
    on_stop: Callable[[Node, Executor], None] | None = None,
    config_errors: tuple[type[Exception], ...] = (ConfigError,),
) -> int:
    """
    Create the node with ``factory(**kwargs)``, spin until a signal, then shut down.

    :param factory: node class or function; called with no arguments.
    :param argv: command-line arguments (``--ros-args`` ...); default ``sys.argv``.
    :param on_stop: called with the node and its executor before the node is destroyed
        (context still valid), after the node's own :meth:`StoppableNode.on_stop`: for a
        node that is not a :class:`StoppableNode` (the recorder writes the messages already
        received).
    :param config_errors: exceptions from the factory reported as configuration errors.

    The loop also ends when the node sets an attribute ``finished`` to True.
    :returns: process exit code: 0 after a signal, 2 for a configuration error.
    """
    stop = _Stop()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.requested, stop.signum = True, signum

    args = list(sys.argv if argv is None else argv)
    try:
        # The files rcl would parse, read first: a missing or malformed file gets the same
        # clean message (and exit code 2) as a bad value, not an RCLError traceback.
        for path in params_files(args):
            load_param_file(Path(path))
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    except RCLError as exc:
        print(f'error: invalid ROS arguments: {exc}', file=sys.stderr)
        return 2
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    node: Node | None = None
    executor = LeanExecutor()
    code = 0
    try:
        node = factory()
        executor.add_node(node)
        while not stop.requested and ok() and not getattr(node, 'finished', False):
            executor.spin_once(timeout_sec=POLL_S)
    except config_errors as exc:
        print(f'error: {exc}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if ok():
                if isinstance(node, StoppableNode):
                    node.on_stop()
                if on_stop is not None:
                    on_stop(node, executor)
            executor.remove_node(node)
            node.destroy_node()
        try_shutdown()
        for s, h in old.items():
            signal.signal(s, h)
    return code


def params_files(args: Sequence[str]) -> list[str]:
    """Return the ``--params-file`` paths inside the ``--ros-args`` sections of ``args``."""
    out: list[str] = []
    in_ros = False
    for i, arg in enumerate(args):
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--':
            in_ros = False
        elif in_ros and arg == '--params-file' and i + 1 < len(args):
            out.append(args[i + 1])
    return out


def drive_sim_time_from_messages(node: Node) -> ROSClock:
    """
    Return the node's ROS clock, to be set from message stamps, with no /clock subscription.

    For a node with ``use_sim_time`` true: the subscription that rclpy's time source made on
    ``/clock`` is destroyed (one take and one callback less per step); the clock stays a ROS
    clock with ROS time active, so sim-time timers created on it fire when the node moves it with
    ``clock.set_ros_time_override(Time(...))``. ``/clock`` itself is still published (by the
    plant) for other sim-time users.
    """
    clock = node.get_clock()
    if not isinstance(clock, ROSClock) or not clock.ros_time_is_active:
        raise ValueError('drive_sim_time_from_messages needs use_sim_time true')
    drop_clock_subscription(node)
    return clock


def drop_clock_subscription(node: Node) -> None:
    """Destroy the ``/clock`` subscription that rclpy's time source made for ``use_sim_time``."""
    clock = node.resolve_topic_name(CLOCK_TOPIC)  # remapped in an arm's namespace
    for sub in list(node.subscriptions):
        if sub.topic_name == clock:
            node.destroy_subscription(sub)
