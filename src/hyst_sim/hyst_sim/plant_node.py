"""
Plant-simulator node: the single-link arm behind backlash-like hysteresis.

Subscribes ``effort_controller/commands`` (std_msgs/Float64MultiArray, one value per joint:
the hysteresis input v), publishes ``joint_states`` (sensor_msgs/JointState: position,
velocity, effort = the torque u applied), both relative to the node's namespace, and, in
lockstep mode, ``/clock``.

- ``lockstep``: the plant owns the time. It publishes the state at t_k (and /clock t_k), waits
  for one valid command, integrates one control period and publishes t_{k+1}. Each valid
  command advances exactly one step; the run is deterministic.
- ``realtime``: integration locked to wall time with the newest valid command: a dedicated
  loop thread (:class:`~hyst_node_common.realtime.RealtimeLoop`; SCHED_FIFO and mlockall where
  permitted) wakes at absolute CLOCK_MONOTONIC deadlines, takes the commands waiting on its
  shallow subscription itself (``realtime_input_depth``, drained to the newest on every tick:
  never a backlog), integrates every period due since t = 0 and publishes the state, so a late
  wake-up catches up (counted in ``missed_ticks``, logged) instead of slowing physics
  (``realtime_thread: false``: an rclpy wall timer, the executor delivering the commands).
  Common start: the plant holds and publishes its initial state x(0) until the first valid
  command; that tick is t = 0, from which it integrates. Watchdog: the last command is held for
  ``command_timeout_s``, then the drive is commanded zero until a valid command arrives again.
  The loop's deadlines are judged every second (:class:`~hyst_node_common.realtime.LoopMonitor`):
  a plant that cannot hold its rate says so, with the figures and the rate it can hold.

Bad commands (NaN, Inf, wrong length, empty, |v| above ``command_limit``, or a v whose
hysteresis output |u| would exceed ``torque_limit_n_m``) are rejected with a throttled warning,
counted in ``rejected_commands`` and never reach the hysteresis; the last valid command is
held. The layout of a command is ignored.

One commander, in both modes: commands are applied from one publisher only, told apart by the
publisher GID of the message info (:mod:`hyst_node_common.lean_executor`): the one named by
``commander_node``, else the publisher of the first valid command; others are ignored, counted
in ``foreign_commands`` and warned about, naming both. In real time a commander whose commands
stopped for ``command_timeout_s`` (the watchdog) is released: the next one to command is applied
(a restarted controller takes over). A commander silent for
``lockstep_republish_after_s`` while the plant waits is replaced by the next one to command.
At most one command is applied per published state: a command published before the current
state went out (a burst, a duplicate) is ignored and counted in ``stale_commands``. The plant
watches its peers (``lockstep_watch_period_s``): it says when subscribers or publishers come
and go, and while it waits it says so, and publishes its current state again after a peer
change, so that a restarted controller resumes from the plant's current state.

``use_sim_time`` true is ignored in lockstep (the plant is the time source; its own /clock
subscription is dropped) and refused in realtime; it cannot change while running.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from collections.abc import Sequence
import json
import math
import threading
import time
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from hyst_node_common.cdr import JointStatePrefix
from hyst_node_common.diagnostics import DiagnosticsPublisher
from hyst_node_common.health import Counters, Status
from hyst_node_common.lean_executor import (
    drain,
    gid_bytes,
    poll_in_loop,
    take_with_publisher_gid,
)
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.qos import check_qos_overrides, overridable, reliable_qos
from hyst_node_common.realtime import RealtimeLoop
from hyst_node_common.ros_params import declare_and_read
from hyst_node_common.ros_runtime import drop_clock_subscription, run_node
from hyst_node_common.throttle import Throttle
from hyst_node_common.topics import CLOCK_TOPIC, COMMAND_TOPIC_NAME, STATE_TOPIC_NAME
from hyst_sim.command_gate import CommandGate, periods_due
from hyst_sim.config import PLANT_PARAMS, PlantConfig, SECTION
from hyst_sim.hysteresis import backlash_map
from hyst_sim.plant_kernel import FastPlant

STARTUP_POLL_S = 0.01
REALTIME_WATCH_PERIOD_S = 0.05  # realtime: names of command publishers, the end of the run
WARN_THROTTLE_S = 1.0
FINAL_ACK_TIMEOUT_S = 2.0
STOP_ACK_TIMEOUT_S = 0.3
NS_PER_S = 1_000_000_000
LOOP_STATS_TAG = 'real-time loop stats:'


class PlantNode(Node):
    """The plant simulator as a ROS 2 node (see the module docstring)."""

    def __init__(self, **kwargs: object) -> None:
        """Declare parameters, build the simulator, create topics (kwargs go to Node)."""
        super().__init__('plant', **kwargs)  # type: ignore[arg-type]
        self._throttle = Throttle(WARN_THROTTLE_S)  # hot-path log lines, cheaply throttled
        values = declare_and_read(self, PLANT_PARAMS, SECTION)
        self.config = PlantConfig.from_params(values, SECTION)
        # The compiled kernel (same floats as PlantSimulator and hyst sim); a throwaway copy is
        # stepped once so that compiling or loading it never happens inside the loop.
        self.sim = FastPlant.from_config(self.config)
        FastPlant.from_config(self.config).step(0.0, 0.0, self.config.control_period_s)
        if self.sim.model.order != 2:
            raise ConfigError(
                f'parameter {SECTION}.model = {self.config.model!r} has '
                f'{self.sim.model.order} states; the plant node publishes one joint '
                '(position, velocity) and supports order-2 models only'
            )
        cfg = self.config
        # The commander, the watchdog and the release (real time; lockstep shares the commander
        # fields): a plain class the node binds (hyst_sim.command_gate).
        self.gate = CommandGate(
            int(round(cfg.command_timeout_s * 1e9)),
            int(round(cfg.realtime_commander_release_s * 1e9)),
            cfg.commander_node,
        )
        self.dt_ns = cfg.control_period_ns
        self.dt_s = self.dt_ns / 1e9
        self.step_index = 0
        self.held_command = 0.0
        self.commands_applied = 0
        self.rejected_commands = 0
        self._waiting_for_command = False
        self._started = False
        self._run_start_wall = 0.0
        self.finished = False
        self.commands_after_end = 0
        self.commands_received = 0
        self.republished_states = 0
        self._gid_warned = False
        self._state_sent_ns = 0
        self._last_publish_mono = 0.0
        self._state_sent_mono = 0.0
        self._peer_counts = (0, 0)
        self._peers_changed = False
        self._wait_warned = False
        self._hyst_params = cfg.hysteresis_params()
        if self.get_parameter('use_sim_time').value:
            if cfg.mode != 'lockstep':
                raise ConfigError(
                    f'parameter use_sim_time = True: the plant is the time source; in '
                    f'{SECTION}.mode = {cfg.mode!r} it runs on wall time (set use_sim_time '
                    'false for the plant)'
                )
            drop_clock_subscription(self)
            self.get_logger().info(
                'use_sim_time is true: ignored, the plant is the time source (it publishes /clock)'
            )
        qos = reliable_qos(cfg.qos_depth)
        self.state_pub = self.create_publisher(
            JointState, STATE_TOPIC_NAME, qos, qos_overriding_options=overridable()
        )
        self.clock_pub = (
            self.create_publisher(Clock, CLOCK_TOPIC, qos, qos_overriding_options=overridable())
            if cfg.mode == 'lockstep'
            else None
        )
        # (msg, info) callback: the publisher GID picks the one commander (rclpy 7.1 supports
        # the form; its type hint names only (msg)).
        realtime = cfg.mode == 'realtime'
        self.command_sub = self.create_subscription(
            Float64MultiArray,
            COMMAND_TOPIC_NAME,
            self._on_command,  # type: ignore[arg-type]
            reliable_qos(cfg.realtime_input_depth) if realtime else qos,
            qos_overriding_options=overridable(),
        )
        check_qos_overrides(self)
        self._state_topic = self.state_pub.topic_name  # resolved in the node's namespace
        self._command_topic = self.command_sub.topic_name
        # Real time with the loop thread: the loop takes the commands itself (no hand-over).
        self._polled = realtime and cfg.realtime_thread
        if self._polled:
            poll_in_loop(self.command_sub)
            take_with_publisher_gid(self.command_sub)  # binds rcl once (0.2 s), not in the loop
        self._rt_lock = threading.Lock()  # commands may come from the loop or the executor
        self._rt_origin_ns: int | None = None  # CLOCK_MONOTONIC time of t = 0 (real time)
        self._gid_names: dict[bytes, str] = {}
        self.watchdog_trips_after_start = 0
        self._created_mono = time.monotonic()
        self._rt_done = False
        self._announced_commander: bytes | None = None
        self._foreign_said = 0
        self._start_wait_warned = False
        self._state_cdr = JointStatePrefix(cfg.joint_name)
        self._clock_msg = Clock()
        self._tick_timer: Timer | None = None
        self.rt_loop: RealtimeLoop | None = None
        self._rt_steps = 0
        self.missed_ticks = 0
        self._steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self._startup_timer = self.create_timer(
            STARTUP_POLL_S, self._try_start, clock=self._steady
        )
        self._watch_timer: Timer | None = None
        self._health = Counters()
        self.diagnostics = DiagnosticsPublisher(self, cfg.diagnostics_period_s, self.statuses)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f'plant {cfg.model} ({cfg.mode}), joint {cfg.joint_name!r}, period '
            f'{cfg.control_period_s} s, {cfg.physics_substeps} RK4 substeps'
        )

    # -- the gate's fields, as the node's (tests and the lockstep commander use them) --------
    @property
    def commander_gid(self) -> bytes | None:
        """Return the GID of the publisher whose commands are applied (None: not chosen)."""
        return self.gate.commander_gid

    @commander_gid.setter
    def commander_gid(self, gid: bytes | None) -> None:
        self.gate.commander_gid = gid

    @property
    def commander_name(self) -> str:
        """Return the node name of the commander ('' while unknown)."""
        return self.gate.commander_name

    @commander_name.setter
    def commander_name(self, name: str) -> None:
        self.gate.commander_name = name

    @property
    def foreign_commands(self) -> int:
        """Return the count of commands of other publishers, ignored."""
        return self.gate.foreign

    @foreign_commands.setter
    def foreign_commands(self, n: int) -> None:
        self.gate.foreign = n

    @property
    def stale_commands(self) -> int:
        """Return the count of commands that answered an older state or a released commander."""
        return self.gate.stale

    @stale_commands.setter
    def stale_commands(self, n: int) -> None:
        self.gate.stale = n

    @property
    def watchdog_active(self) -> bool:
        """Return True while the watchdog commands zero (real time)."""
        return self.gate.watchdog_active

    @property
    def watchdog_trips(self) -> int:
        """Return how often the watchdog tripped (real time)."""
        return self.gate.trips

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a live change of use_sim_time (the plant is the time source)."""
        for p in params:
            if p.name == 'use_sim_time':
                return SetParametersResult(
                    successful=False,
                    reason='use_sim_time cannot change while running: the plant is the time '
                    'source',
                )
        return SetParametersResult(successful=True)

    # -- helpers -------------------------------------------------------------------------
    @property
    def time_ns(self) -> int:
        """Return the simulated time of the current state (integer ns)."""
        return self.step_index * self.dt_ns

    def _validate(self, data: Sequence[float]) -> float | None:
        """Return the command value, or None (counted, warned) if it is not acceptable."""
        reason = ''
        if len(data) != 1:
            reason = f'expected 1 value (one joint), got {len(data)}'
        elif not math.isfinite(data[0]):
            reason = f'non-finite value {data[0]!r}'
        elif abs(data[0]) > self.config.command_limit:
            reason = f'|v| = {abs(data[0])!r} above command_limit {self.config.command_limit}'
        else:
            u = backlash_map(self._hyst_params, self.sim.u, self.sim.v, float(data[0]))
            if not (math.isfinite(u) and abs(u) <= self.config.torque_limit_n_m):
                reason = (
                    f'v = {data[0]!r} would give torque u = {u!r}, above '
                    f'torque_limit_n_m {self.config.torque_limit_n_m}'
                )
        if reason:
            self.rejected_commands += 1
            if self._throttle.due('rejected'):
                self.get_logger().warning(
                    f'rejected command on {self._command_topic}: {reason} '
                    f'({self.rejected_commands} rejected so far); holding {self.held_command}',
                )
            return None
        return float(data[0])

    def _publish_state(self, stamp_ns: int) -> None:
        """Publish the state (and, in lockstep, /clock) stamped ``stamp_ns``; messages reused."""
        x = self.sim.state_view
        if self.clock_pub is not None:
            clock = self._clock_msg.clock
            clock.sec, clock.nanosec = divmod(stamp_ns, NS_PER_S)
            self.clock_pub.publish(self._clock_msg)
        # CDR bytes packed from a preallocated layout (hyst_node_common.cdr): no conversion.
        self.state_pub.publish(
            self._state_cdr.encode(stamp_ns, float(x[0]), float(x[1]), float(self.sim.u))
        )

    def _advance(self, v: float) -> None:
        t_s = self.time_ns / 1e9
        self.sim.step(v, t_s, self.dt_s)
        self.step_index += 1
        period_ns = int(round(self.config.progress_log_period_s * 1e9))
        if period_ns > 0 and self.time_ns % period_ns < self.dt_ns:
            self.get_logger().info(f'sim time {self.time_ns / 1e9:.3f} s')

    # -- lockstep ------------------------------------------------------------------------
    def _subscribers_ready(self) -> bool:
        """Return True when the outputs have their subscribers (lockstep: and a commander)."""
        lockstep = self.config.mode == 'lockstep'
        need = max(self.config.wait_for_subscribers, 1 if lockstep else 0)
        if self.state_pub.get_subscription_count() < need:
            return False
        if self.clock_pub is not None and (
            self.clock_pub.get_subscription_count() < self.config.wait_for_clock_subscribers
        ):
            return False
        return not lockstep or self.command_sub.get_publisher_count() >= 1

    def _try_start(self) -> None:
        if self._started:
            return
        if not self._subscribers_ready():
            self._say_what_start_waits_for()
            return
        self._started = True
        self._run_start_wall = time.perf_counter()
        self._startup_timer.cancel()
        if self.config.mode == 'lockstep':
            self.get_logger().info('lockstep: subscribers matched, publishing t = 0')
            self._waiting_for_command = True
            self._peer_counts = (
                self.state_pub.get_subscription_count(),
                self.command_sub.get_publisher_count(),
            )
            self._publish_new_state()
            self._watch_timer = self.create_timer(
                self.config.lockstep_watch_period_s, self._on_watch, clock=self._steady
            )
        else:
            self.get_logger().info(
                'realtime: holding the initial state x(0) until the first valid command '
                f'(then t = 0), publishing it every {self.dt_s} s'
            )
            # x(0) is published from the loop's first tick on (not before: starting the loop
            # can take a second under load, and a state published before it would start a
            # controller's clock that long before the plant's).
            self._watch_timer = self.create_timer(
                REALTIME_WATCH_PERIOD_S, self._on_rt_watch, clock=self._steady
            )
            if self.config.realtime_thread:
                self.rt_loop = RealtimeLoop(
                    self.dt_ns,
                    self._on_loop_tick,
                    self.get_logger(),
                    priority=self.config.realtime_priority,
                    lock=self.config.realtime_lock_memory,
                    name='plant-loop',
                )
                self.rt_loop.start()
            else:
                self._tick_timer = self.create_timer(self.dt_s, self._on_realtime_tick)

    def _say_what_start_waits_for(self) -> None:
        """Say once, after a while, which peers the plant still waits for before t = 0."""
        waited = time.monotonic() - self._created_mono
        if self._start_wait_warned or waited < self.config.lockstep_republish_after_s:
            return
        self._start_wait_warned = True
        lockstep = self.config.mode == 'lockstep'
        need = max(self.config.wait_for_subscribers, 1 if lockstep else 0)
        parts = [
            f'{self._state_topic} has {self.state_pub.get_subscription_count()} of {need} '
            'subscriber(s) (wait_for_subscribers)'
        ]
        if self.clock_pub is not None:
            parts.append(
                f'{CLOCK_TOPIC} has {self.clock_pub.get_subscription_count()} of '
                f'{self.config.wait_for_clock_subscribers} (wait_for_clock_subscribers)'
            )
        if lockstep:
            parts.append(
                f'{self._command_topic} has {self.command_sub.get_publisher_count()} of 1 '
                'publisher (a controller)'
            )
        self.get_logger().warning(
            f'{self.config.mode}: not started after {waited:.1f} s, waiting for its peers: '
            + '; '.join(parts)
        )

    # -- callbacks -----------------------------------------------------------------------
    def _on_command(self, msg: Float64MultiArray, info: dict[str, Any] | None) -> None:
        self.commands_received += 1
        if self.config.mode != 'lockstep':
            with self._rt_lock:
                # Who sent it first: another publisher's commands are foreign, whatever their
                # values (not counted as rejected), and never reach the validation.
                if not self._realtime_commander(info):
                    return
                v = self._validate(msg.data)
                if v is not None:
                    self._realtime_command(v)
            return
        v = self._validate(msg.data)
        if v is None:
            return
        if not self._waiting_for_command:
            if self.finished or self._done():
                self.commands_after_end += 1
                return
            # A command before t = 0 was published: the controller cannot have seen a state.
            if self._throttle.due('early'):
                self.get_logger().warning(
                    'lockstep: command before the first state ignored',
                )
            return
        if not self._from_commander(info):
            return
        if info is not None and info.get('source_timestamp', 0) < self._state_sent_ns:
            # Published before the current state went out: it answers an older state (a
            # burst, a duplicate). At most one command is applied per published state.
            self.stale_commands += 1
            if self._throttle.due('stale'):
                self.get_logger().warning(
                    f'lockstep: command published before the state at t = {self.time_ns / 1e9} s '
                    f'ignored ({self.stale_commands} so far): one command per state',
                )
            return
        self.held_command = v
        self._advance(v)
        self.commands_applied += 1
        self._publish_new_state()
        if self._done():
            self._finish()

    def _realtime_commander(self, info: dict[str, Any] | None) -> bool:
        """Real time: return True if a command comes from the commander (CommandGate.admit)."""
        if info is None:
            return True
        return self.gate.admit(
            info.get('publisher_gid'), int(info.get('source_timestamp', 0)), self._gid_names
        )

    def _realtime_command(self, v: float) -> None:
        """Real time: hold the commander's valid ``v``; release the watchdog."""
        self.held_command = v
        if self.gate.accepted(time.monotonic_ns()):
            self.get_logger().info('valid command again: watchdog released')

    def _on_rt_watch(self) -> None:
        """
        Real time, executor thread: say who commands and who is ignored; end a finished run.

        The loop only records GIDs (a graph look-up takes milliseconds); names are looked up
        here and the commander's, once known, is kept for the loop.
        """
        if self._rt_done and not self.finished:
            self._finish()
            return
        gid = self.commander_gid
        unknown = [g for g in (gid, *self.gate.foreign_gids) if g is not None]
        if any(g not in self._gid_names for g in unknown):
            self._gid_names = {**self._gid_names, **self._publishers_by_gid()}
        if gid is not None and gid != self._announced_commander and gid in self._gid_names:
            self._announced_commander = gid
            name = self._gid_names[gid]
            self.commander_name = name
            self.get_logger().info(
                f'realtime: applying commands from {name} only '
                f'({self.command_sub.get_publisher_count()} publisher(s) on {self._command_topic})'
            )
        if self.foreign_commands > self._foreign_said and self._throttle.due('foreign_rt'):
            self._foreign_said = self.foreign_commands
            names = sorted(
                self._gid_names.get(g, '?')
                for g in self.gate.foreign_gids
                if g != self.commander_gid
            )
            self.gate.foreign_gids = {
                g for g in self.gate.foreign_gids if g not in self._gid_names
            }
            if names:
                self.get_logger().warning(
                    f'realtime: commands from {", ".join(names)} ignored: the plant applies '
                    f'commands of {self.commander_name or self.config.commander_node or "?"} only '
                    f'({self.foreign_commands} ignored so far)',
                )

    # -- one commander (lockstep) ----------------------------------------------------------
    def _publishers_by_gid(self) -> dict[bytes, str]:
        """Return publisher GID -> fully qualified node name of the command topic."""
        out: dict[bytes, str] = {}
        for ep in self.get_publishers_info_by_topic(self._command_topic):
            if ep.node_name.startswith('_NODE_NAME_UNKNOWN'):
                continue  # discovered, its node not yet: looked up again on the next watch
            ns = ep.node_namespace.rstrip('/')
            out[gid_bytes(ep.endpoint_gid)] = f'{ns}/{ep.node_name}'
        return out

    def _from_commander(self, info: dict[str, Any] | None) -> bool:
        """Return True if the command comes from the commander (chosen on first use)."""
        gid = None if info is None else info.get('publisher_gid')
        if gid is None:
            if not self._gid_warned:
                self._gid_warned = True
                self.get_logger().warning(
                    "lockstep: no publisher GID in the message info (not run by run_node's "
                    'executor): commands from any publisher are applied'
                )
            return True
        if gid == self.commander_gid:
            return True
        names = self._publishers_by_gid()
        name = names.get(gid, '?')
        wanted = self.config.commander_node
        silent_s = time.monotonic() - self._state_sent_mono
        if (not wanted or name == wanted) and (
            self.commander_gid is None or silent_s >= self.config.lockstep_republish_after_s
        ):
            if self.commander_gid is not None:
                # The commander has not answered the current state for this long (killed: its
                # endpoints linger in discovery until their lease ends): another takes over.
                self.get_logger().warning(
                    f'lockstep: commander {self.commander_name} silent for {silent_s:.1f} s at '
                    f't = {self.time_ns / 1e9} s: applying commands from {name} now'
                )
            self.commander_gid, self.commander_name = gid, name
            self.get_logger().info(
                f'lockstep: applying commands from {name} only '
                f'({len(names)} publisher(s) on {self._command_topic})'
            )
            return True
        self.foreign_commands += 1
        if self._throttle.due('foreign'):
            self.get_logger().warning(
                f'lockstep: command from {name} ignored: the plant applies commands of '
                f'{self.commander_name or wanted} only ({self.foreign_commands} ignored so far)',
            )
        return False

    def _on_watch(self) -> None:
        """Lockstep: notice peers that come and go, say so; republish while waiting."""
        if not self._started or self.finished:
            return
        subs = self.state_pub.get_subscription_count()
        pubs = self.command_sub.get_publisher_count()
        if (subs, pubs) != self._peer_counts:
            old_subs, old_pubs = self._peer_counts
            self._peer_counts = (subs, pubs)
            self._peers_changed = True
            self.get_logger().info(
                f'lockstep: {self._state_topic} subscribers {old_subs} -> {subs}, '
                f'{self._command_topic} publishers {old_pubs} -> {pubs}'
            )
            if (
                self.commander_gid is not None
                and self.commander_gid not in self._publishers_by_gid()
            ):
                self.get_logger().warning(
                    f'lockstep: commander {self.commander_name} is gone; waiting at t = '
                    f'{self.time_ns / 1e9} s for a controller (the next one to command is '
                    'applied)'
                )
                self.commander_gid, self.commander_name = None, ''
            if subs > old_subs and self._waiting_for_command:
                self._republish('a new subscriber matched')
                return
        waited = time.monotonic() - self._last_publish_mono
        if self._waiting_for_command and waited >= self.config.lockstep_republish_after_s:
            why = f'no command for {waited:.1f} s ({pubs} publisher(s) on {self._command_topic})'
            if self._peers_changed:
                # A peer came or went since the last command: a new controller may have missed
                # the state (volatile QoS), so it goes out again.
                self._republish(why)
            elif not self._wait_warned:
                self._wait_warned = True
                self.get_logger().warning(
                    f'lockstep: waiting for the command of t = {self.time_ns / 1e9} s: {why}'
                )

    def _republish(self, why: str) -> None:
        self.republished_states += 1
        self.get_logger().warning(
            f'lockstep: waiting for the command of t = {self.time_ns / 1e9} s: {why}; '
            'publishing the current state again'
        )
        self._last_publish_mono = time.monotonic()
        self._publish_state(self.time_ns)

    def _publish_new_state(self) -> None:
        """Lockstep: publish the state of a new step (commands must be published after it)."""
        self._state_sent_ns = time.time_ns()
        self._state_sent_mono = self._last_publish_mono = time.monotonic()
        self._peers_changed = self._wait_warned = False
        self._publish_state(self.time_ns)

    def _done(self) -> bool:
        n = self.config.stop_after_steps
        return n > 0 and self.step_index >= n

    def _finish(self) -> None:
        """Stop stepping after ``stop_after_steps``: flush the last state, then end."""
        self._waiting_for_command = False
        for pub in (self.state_pub, self.clock_pub):
            if pub is not None:
                pub.wait_for_all_acked(Duration(seconds=FINAL_ACK_TIMEOUT_S))
        wall_s = time.perf_counter() - self._run_start_wall
        self.get_logger().info(
            f'run complete after {self.step_index} steps '
            f'(t = {self.time_ns / 1e9} s): {self.step_index} steps in '
            f'{wall_s:.6f} s of wall time'
        )
        self.finished = True

    def _on_loop_tick(self, deadline_ns: int, now_mono_ns: int) -> None:
        """
        Real-time loop thread: take the new commands, integrate every period due by now.

        Until the first valid command the plant holds x(0) and publishes it; the tick that
        finds the first command is t = 0. The periods due are counted from t = 0 on
        CLOCK_MONOTONIC, so a late tick integrates the periods it missed (at most
        ``realtime_max_catchup_steps`` per tick, the rest on the next ticks); each catch-up is
        counted in ``missed_ticks`` and logged. Physics never slows down silently.
        """
        if self.finished or self._rt_done:
            return
        if self._polled:
            for msg, info in drain(self.command_sub, with_gid=True):
                self._on_command(msg, info)
        if self._rt_origin_ns is None:
            if self.gate.last_command_ns is None:
                self._publish_state(self.get_clock().now().nanoseconds)  # holding x(0)
                return
            # The first valid command: its period [0, dt] is integrated in this tick.
            self._rt_origin_ns = deadline_ns - self.dt_ns
            self.get_logger().info(
                f'realtime: first valid command from {self.commander_name or "?"}: t = 0, '
                'integrating'
            )
        due, n = periods_due(
            now_mono_ns,
            self._rt_origin_ns,
            self.dt_ns,
            self._rt_steps,
            self.config.realtime_max_catchup_steps,
        )
        if due <= 0:
            return
        if due > 1:
            self.missed_ticks += due - 1
            if self._throttle.due('late'):
                self.get_logger().warning(
                    f'realtime: {due - 1} period(s) late, integrating {n} now '
                    f'({self.missed_ticks} late periods so far)',
                )
        for _ in range(n):
            self._rt_steps += 1
            self._realtime_step(now_mono_ns)
            if self._done():
                break
        self._publish_state(self.get_clock().now().nanoseconds)
        if self._done():
            self._rt_done = True  # finished by the executor (_on_rt_watch): no waiting here

    def _realtime_step(self, now_mono_ns: int) -> None:
        """Integrate one period with the held command, or zero when the watchdog has tripped."""
        with self._rt_lock:
            judged = self.gate.tick(now_mono_ns, time.time_ns())
        if judged.tripped:
            if self._rt_origin_ns is not None:
                self.watchdog_trips_after_start += 1
            self.get_logger().warning(
                f'no valid command for {self.config.command_timeout_s} s at t = '
                f'{self.time_ns / 1e9} s: commanding zero (watchdog)'
            )
        if judged.released is not None:
            self._announced_commander = None
            self.get_logger().warning(
                f'realtime: commander {judged.released} silent for '
                f'{self.config.realtime_commander_release_s} s: released, the next publisher '
                'to command is applied'
            )
        if judged.timed_out:
            v = 0.0
        else:
            v = self.held_command
            self.commands_applied += 1
        self._advance(v)

    def _on_realtime_tick(self) -> None:
        """Wall timer (``realtime_thread: false``): what is due, as the loop thread does."""
        now = time.monotonic_ns()
        self._on_loop_tick(now, now)
        if self._rt_done and self._tick_timer is not None:
            self._tick_timer.cancel()
            self._tick_timer = None
            self._finish()

    def stop_loop(self) -> None:
        """Stop the real-time loop thread (if any) and log its period statistics."""
        loop, self.rt_loop = self.rt_loop, None
        if loop is not None:
            loop.stop()
            stats = loop.stats()
            stats.update(
                late_periods=self.missed_ticks,
                watchdog_trips_after_start=self.watchdog_trips_after_start,
                foreign_commands=self.foreign_commands,
                started=self._rt_origin_ns is not None,
            )
            self.get_logger().info(f'{LOOP_STATS_TAG} {json.dumps(stats)}')

    def statuses(self) -> list[Status]:
        """
        Return the plant's health: the simulation loop and the command input.

        WARN for what happened since the last report (late periods, deadlines over the 1 %
        limit, rejected or foreign commands) and while the watchdog commands zero after t = 0.
        """
        name = self.get_fully_qualified_name()
        joint = self.config.joint_name
        monitor = self.rt_loop.monitor if self.rt_loop is not None else None
        d = self._health.delta(
            {
                'steps': self.step_index,
                'late': self.missed_ticks,
                'rejected': self.rejected_commands,
                'foreign': self.foreign_commands,
                'stale': self.stale_commands,
            }
        )
        sim = Status(f'{name}: simulation loop', joint)
        sim.add('mode', self.config.mode)
        sim.add('rate_hz', 1.0 / self.dt_s)
        sim.add('sim_time_s', self.time_ns / 1e9)
        sim.add('steps', self.step_index)
        sim.add('steps_in_period', d['steps'])
        sim.add('late_periods', self.missed_ticks)
        started = (
            self._rt_origin_ns is not None if self.config.mode == 'realtime' else self._started
        )
        sim.add('started', started)
        if monitor is not None:
            summary = monitor.summary()
            sim.add('deadlines_missed', summary['deadlines_missed'])
            sim.add('overloaded_windows', summary['overloaded_windows'])
            sim.add('holdable_hz', summary['holdable_hz'])
            if monitor.overloaded:
                sim.warn(f'cannot hold {1.0 / self.dt_s:g} Hz')
        if d['late']:
            sim.warn(f'{d["late"]} period(s) integrated late (caught up)')
        if self.finished:
            sim.add('finished', True)
        elif not started:
            sim.warn(
                'holding x(0) until the first valid command'
                if self.config.mode == 'realtime'
                else 'waiting for its peers to start'
            )
        cmd = Status(f'{name}: command input', joint)
        cmd.add('topic', self._command_topic)
        cmd.add('commander', self.commander_name or '')
        cmd.add('commands_received', self.commands_received)
        cmd.add('commands_applied', self.commands_applied)
        cmd.add('rejected_commands', self.rejected_commands)
        cmd.add('foreign_commands', self.foreign_commands)
        cmd.add('stale_commands', self.stale_commands)
        cmd.add('held_command', self.held_command)
        cmd.add('watchdog_active', self.watchdog_active)
        cmd.add('watchdog_trips', self.watchdog_trips)
        if self.watchdog_active and started:
            cmd.warn(f'watchdog: no valid command for {self.config.command_timeout_s} s, drive 0')
        if d['rejected']:
            cmd.warn(f'{d["rejected"]} command(s) rejected')
        if d['foreign']:
            cmd.warn(f'{d["foreign"]} command(s) of another publisher ignored')
        return [sim, cmd]

    def destroy_node(self) -> None:
        """Stop the real-time loop, then destroy the node."""
        self.stop_loop()
        super().destroy_node()


def _on_stop(node: Node, executor: Executor) -> None:
    """On SIGINT/SIGTERM: stop the loop, let subscribers acknowledge the last states."""
    if isinstance(node, PlantNode):
        node.stop_loop()
        for pub in (node.state_pub, node.clock_pub):
            if pub is not None:
                pub.wait_for_all_acked(Duration(seconds=STOP_ACK_TIMEOUT_S))
        node.get_logger().info(f'stopped at t = {node.time_ns / 1e9} s ({node.step_index} steps)')


def main(args: Sequence[str] | None = None) -> int:
    """Run the plant node (``ros2 run hyst_sim plant``)."""
    return run_node(PlantNode, args, on_stop=_on_stop)


if __name__ == '__main__':
    raise SystemExit(main())
