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
  wake-up catches up (counted in ``late_periods``, logged) instead of slowing physics
  (``realtime_thread: false``: an rclpy wall timer, the executor delivering the commands).
  Common start: the plant holds and publishes its initial state x(0) until the first valid
  command; that tick is t = 0, from which it integrates. Watchdog: the last command is held for
  ``command_timeout_s``, then the drive is commanded zero until a valid command arrives again.
  The loop's deadlines are judged every second
  (:class:`~hyst_node_common.loop_monitor.LoopMonitor`): a plant that cannot hold its rate says
  so, with the figures and the rate it can hold.

The rules are plain classes the node binds (:mod:`hyst_sim.command_gate`,
:mod:`hyst_sim.peer_watch`; their docstrings say them in full). Bad commands (NaN, Inf, wrong
length, |v| above ``command_limit``, a hysteresis output |u| above ``torque_limit_n_m``) are
rejected with a throttled warning, counted in ``rejected_commands``, and the last valid command
is held; the layout of a command is ignored. One commander, told apart by the publisher GID of
the message info (:mod:`hyst_node_common.lean_executor`): the node named ``commander_node``,
else the publisher of the first valid command; the others' commands are ignored, counted in
``foreign_commands`` and warned about, naming both. A commander silent for
``realtime_commander_release_s`` (real time) or ``lockstep_republish_after_s`` while the plant
waits (lockstep) is replaced by the next one to command. Stale commands (``stale_commands``):
in lockstep one published before the current state went out (one command per state), in real
time one published before its commander's release. In lockstep the plant watches its peers
(``lockstep_watch_period_s``), says when they come and go and that it waits, and publishes its
current state again after a peer change, so that a restarted controller resumes from it.

``use_sim_time`` true is ignored in lockstep (the plant is the time source; its own /clock
subscription is dropped) and refused in realtime; it cannot change while running.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from collections.abc import Sequence
import threading
import time
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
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
    poll_in_loop,
    publisher_names,
    take_with_publisher_gid,
)
from hyst_node_common.qos import check_qos_overrides, overridable, reliable_qos
from hyst_node_common.realtime import node_loop
from hyst_node_common.ros_runtime import ConfiguredNode, drop_clock_subscription, run_node
from hyst_node_common.timeconv import NS_PER_S, ns_to_s
from hyst_node_common.topics import CLOCK_TOPIC, COMMAND_TOPIC_NAME, STATE_TOPIC_NAME
from hyst_sim.command_gate import Choice, CommandGate, CommandLimits
from hyst_sim.config import PlantConfig
from hyst_sim.peer_watch import LockstepWatch, StartWait, Waiting
from hyst_sim.plant_kernel import FastPlant
from hyst_sim.plant_status import plant_statuses
from hyst_sim.sim_steps import CatchUp, SimSteps

STARTUP_POLL_S = 0.01
REALTIME_WATCH_PERIOD_S = 0.05  # realtime: names of command publishers, the end of the run
FINAL_ACK_TIMEOUT_S = 2.0
STOP_ACK_TIMEOUT_S = 0.3


class PlantNode(ConfiguredNode[PlantConfig]):
    """The plant simulator as a ROS 2 node (see the module docstring)."""

    def __init__(self, **kwargs: object) -> None:
        """Declare parameters, build the simulator, create topics (kwargs go to Node)."""
        super().__init__('plant', PlantConfig, **kwargs)
        # The compiled kernel (same floats as PlantSimulator and hyst sim); a throwaway copy is
        # stepped once so that compiling or loading it never happens inside the loop.
        self.sim = FastPlant.from_config(self.config)
        FastPlant.from_config(self.config).step(0.0, 0.0, self.config.control_period_s)
        use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self.config.check_node(use_sim_time)
        cfg = self.config
        lockstep = cfg.mode == 'lockstep'
        # The rules, in plain classes the node binds (hyst_sim.command_gate, peer_watch): the
        # commander (both modes), validation, stale commands, the watchdog and the release,
        # the catch-up (real time), the peers (lockstep).
        self.gate = CommandGate.of(cfg)
        self.limits = CommandLimits.of(cfg)
        self.catchup = CatchUp.of(cfg)
        self.watch = LockstepWatch(cfg.lockstep_republish_after_s)
        self.dt_ns = cfg.control_period_ns
        self.dt_s = ns_to_s(self.dt_ns)
        self.timeline = SimSteps.of(cfg)
        self.held_command = 0.0
        self.commands_applied = 0
        self.rejected_commands = 0
        self._started = False
        self._run_start_wall = 0.0
        self.finished = False
        self.commands_after_end = 0
        self.commands_received = 0
        self._gid_warned = False
        if use_sim_time:  # lockstep (check_node): the plant is the time source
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
            if lockstep
            else None
        )
        # (msg, info) callback: the publisher GID picks the one commander (rclpy 7.1 supports
        # the form; its type hint names only (msg)).
        self.command_sub = self.create_subscription(
            Float64MultiArray,
            COMMAND_TOPIC_NAME,
            self._on_command,  # type: ignore[arg-type]
            qos if lockstep else reliable_qos(cfg.realtime_input_depth),
            qos_overriding_options=overridable(),
        )
        check_qos_overrides(self)
        self._state_topic = self.state_pub.topic_name  # resolved in the node's namespace
        self.command_topic = self.command_sub.topic_name
        # Real time with the loop thread: the loop takes the commands itself (no hand-over).
        self._polled = not lockstep and cfg.realtime_thread
        if self._polled:
            poll_in_loop(self.command_sub)
            take_with_publisher_gid(self.command_sub)  # binds rcl once (0.2 s), not in the loop
        self._rt_lock = threading.Lock()  # commands may come from the loop or the executor
        self._gid_names: dict[bytes, str] = {}
        self.watchdog_trips_after_start = 0
        self._start_wait = StartWait.of(cfg, time.monotonic())
        self._rt_done = False
        self._foreign_said = 0
        self._state_cdr = JointStatePrefix(cfg.joint_name)
        self._clock_msg = Clock()
        self._tick_timer: Timer | None = None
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
    def _validate(self, data: Sequence[float]) -> float | None:
        """Return the command value, or None (counted, warned) if it is not acceptable."""
        return self._judged(data, self.limits.problem(data, self.sim))

    def _judged(self, data: Sequence[float], reason: str | None) -> float | None:
        """Return the value of ``data``, or None (counted, warned) if ``reason`` refuses it."""
        if reason is None:
            return float(data[0])
        self.rejected_commands += 1
        if self._throttle.due('rejected'):
            self.get_logger().warning(
                f'rejected command on {self.command_topic}: {reason} '
                f'({self.rejected_commands} rejected so far); holding {self.held_command}',
            )
        return None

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
        timeline = self.timeline
        self.sim.step(v, timeline.time_s, self.dt_s)
        if timeline.advance():
            self.get_logger().info(f'sim time {timeline.time_s:.3f} s')

    def _wait_acked(self, timeout_s: float) -> None:
        """Wait (at most ``timeout_s`` each) until the subscribers acknowledged the outputs."""
        for pub in (self.state_pub, self.clock_pub):
            if pub is not None:
                pub.wait_for_all_acked(Duration(seconds=timeout_s))

    # -- start ---------------------------------------------------------------------------
    def _try_start(self) -> None:
        if self._started:
            return
        clock = self.clock_pub.get_subscription_count() if self.clock_pub is not None else 0
        counts = (
            self.state_pub.get_subscription_count(),
            clock,
            self.command_sub.get_publisher_count(),
        )
        if not self._start_wait.needs.met(*counts):
            topics = (self._state_topic, CLOCK_TOPIC, self.command_topic)
            missing = self._start_wait.report(time.monotonic(), counts, topics)
            if missing is not None:
                self.get_logger().warning(f'{self.config.mode}: {missing}')
            return
        self._started = True
        self._run_start_wall = time.perf_counter()
        self._startup_timer.cancel()
        if self.config.mode == 'lockstep':
            self.get_logger().info('lockstep: subscribers matched, publishing t = 0')
            self.watch.waiting = True
            self.watch.counts = (counts[0], counts[2])
            self._publish_new_state()
            self._watch_timer = self.create_timer(
                self.config.lockstep_watch_period_s, self._on_watch, clock=self._steady
            )
            return
        self.get_logger().info(
            'realtime: holding the initial state x(0) until the first valid command '
            f'(then t = 0), publishing it every {self.dt_s} s'
        )
        # x(0) is published from the loop's first tick on (not before: starting the loop can
        # take a second under load, and a state published before it would start a
        # controller's clock that long before the plant's).
        self._watch_timer = self.create_timer(
            REALTIME_WATCH_PERIOD_S, self._on_rt_watch, clock=self._steady
        )
        if self.config.realtime_thread:
            self.rt_loop = node_loop(
                self.config, self.dt_ns, self._on_loop_tick, self.get_logger(), 'plant-loop'
            )
            self.rt_loop.start()
        else:
            self._tick_timer = self.create_timer(self.dt_s, self._on_realtime_tick)

    # -- callbacks -----------------------------------------------------------------------
    def _on_command(self, msg: Float64MultiArray, info: dict[str, Any] | None) -> None:
        self.commands_received += 1
        if self.config.mode != 'lockstep':
            with self._rt_lock:
                # Who sent it: another publisher's commands are foreign, whatever their values
                # (not counted as rejected); only a valid command chooses the commander.
                reason = self.limits.problem(msg.data, self.sim)
                if info is not None and not self.gate.admit(
                    info.get('publisher_gid'),
                    int(info.get('source_timestamp', 0)),
                    self._gid_names,
                    valid=reason is None,
                ):
                    return
                v = self._judged(msg.data, reason)
                if v is not None:
                    self.held_command = v  # held; a valid command releases the watchdog
                    if self.gate.accepted(time.monotonic_ns()):
                        self.get_logger().info('valid command again: watchdog released')
            return
        v = self._validate(msg.data)
        if v is None:
            return
        if not self.watch.waiting:
            if self.finished or self.timeline.done:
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
        if info is not None and not self.gate.answers_state(
            info.get('source_timestamp', 0), self.watch.sent_wall_ns
        ):
            if self._throttle.due('stale'):
                self.get_logger().warning(
                    'lockstep: command published before the state at t = '
                    f'{self.timeline.time_s} s ignored ({self.gate.stale} so far): '
                    'one command per state',
                )
            return
        self.held_command = v
        self._advance(v)
        self.commands_applied += 1
        self._publish_new_state()
        if self.timeline.done:
            self._finish()

    def _on_rt_watch(self) -> None:
        """
        Real time, executor thread: say who commands and who is ignored; end a finished run.

        The loop only records GIDs (a graph look-up takes milliseconds); names are looked up
        here and the commander's, once known, is kept for the loop.
        """
        if self._rt_done and not self.finished:
            self._finish()
            return
        if self.gate.unnamed(self._gid_names):
            self._gid_names = {**self._gid_names, **self._publishers_by_gid()}
        name = self.gate.newly_named(self._gid_names)
        if name is not None:
            self.get_logger().info(
                f'realtime: applying commands from {name} only '
                f'({self.command_sub.get_publisher_count()} publisher(s) on {self.command_topic})'
            )
        if self.gate.foreign > self._foreign_said and self._throttle.due('foreign_rt'):
            self._foreign_said = self.gate.foreign
            names = self.gate.foreign_names(self._gid_names)
            if names:
                self.get_logger().warning(
                    f'realtime: commands from {", ".join(names)} ignored: the plant applies '
                    'commands of '
                    f'{self.gate.commander_name or self.config.commander_node or "?"} only '
                    f'({self.gate.foreign} ignored so far)',
                )

    # -- one commander (lockstep) ----------------------------------------------------------
    def _publishers_by_gid(self) -> dict[bytes, str]:
        """Return publisher GID -> fully qualified node name of the command topic."""
        return publisher_names(self, self.command_topic)

    def _from_commander(self, info: dict[str, Any] | None) -> bool:
        """Return True if the command comes from the commander (CommandGate.choose_lockstep)."""
        gid = None if info is None else info.get('publisher_gid')
        if gid is None:
            if not self._gid_warned:
                self._gid_warned = True
                self.get_logger().warning(
                    "lockstep: no publisher GID in the message info (not run by run_node's "
                    'executor): commands from any publisher are applied'
                )
            return True
        if gid == self.gate.commander_gid:  # (the gate's field: the hot path, each step)
            return True
        names = self._publishers_by_gid()
        name = names.get(gid, '?')
        previous = self.gate.commander_name
        silent_s = time.monotonic() - self.watch.sent_mono_s
        choice = self.gate.choose_lockstep(
            gid, name, silent_s, self.config.lockstep_republish_after_s
        )
        if choice is Choice.REPLACED:
            # The commander has not answered the current state for this long (killed: its
            # endpoints linger in discovery until their lease ends): another takes over.
            self.get_logger().warning(
                f'lockstep: commander {previous} silent for {silent_s:.1f} s at '
                f't = {self.timeline.time_s} s: applying commands from {name} now'
            )
        if choice is not Choice.FOREIGN:
            self.get_logger().info(
                f'lockstep: applying commands from {name} only '
                f'({len(names)} publisher(s) on {self.command_topic})'
            )
            return True
        if self._throttle.due('foreign'):
            self.get_logger().warning(
                f'lockstep: command from {name} ignored: the plant applies commands of '
                f'{self.gate.commander_name or self.config.commander_node} only '
                f'({self.gate.foreign} ignored so far)',
            )
        return False

    def _on_watch(self) -> None:
        """Lockstep: notice peers that come and go, say so; republish while waiting."""
        if not self._started or self.finished:
            return
        subs = self.state_pub.get_subscription_count()
        pubs = self.command_sub.get_publisher_count()
        old = self.watch.observe(subs, pubs)
        if old is not None:
            old_subs, old_pubs = old
            self.get_logger().info(
                f'lockstep: {self._state_topic} subscribers {old_subs} -> {subs}, '
                f'{self.command_topic} publishers {old_pubs} -> {pubs}'
            )
            if (
                self.gate.commander_gid is not None
                and self.gate.commander_gid not in self._publishers_by_gid()
            ):
                self.get_logger().warning(
                    f'lockstep: commander {self.gate.commander_name} is gone; waiting at t = '
                    f'{self.timeline.time_s} s for a controller '
                    '(the next one to command is applied)'
                )
                self.gate.drop_commander()
            if subs > old_subs and self.watch.waiting:
                self._republish('a new subscriber matched')
                return
        if not self.watch.waiting:
            return
        now = time.monotonic()
        waited = now - self.watch.published_mono_s
        action = self.watch.action(now)
        why = f'no command for {waited:.1f} s ({pubs} publisher(s) on {self.command_topic})'
        if action is Waiting.REPUBLISH:
            # A peer came or went since the last command: a new controller may have missed the
            # state (volatile QoS), so it goes out again.
            self._republish(why)
        elif action is Waiting.SAY:
            self.get_logger().warning(
                f'lockstep: waiting for the command of t = {self.timeline.time_s} s: {why}'
            )

    def _republish(self, why: str) -> None:
        self.get_logger().warning(
            f'lockstep: waiting for the command of t = {self.timeline.time_s} s: {why}; '
            'publishing the current state again'
        )
        self.watch.republish(time.monotonic())
        self._publish_state(self.timeline.time_ns)

    def _publish_new_state(self) -> None:
        """Lockstep: publish the state of a new step (commands must be published after it)."""
        self.watch.new_state(time.time_ns(), time.monotonic())
        self._publish_state(self.timeline.time_ns)

    def _finish(self) -> None:
        """Stop stepping after ``stop_after_steps``: flush the last state, then end."""
        self.watch.waiting = False
        self._wait_acked(FINAL_ACK_TIMEOUT_S)
        wall_s = time.perf_counter() - self._run_start_wall
        self.get_logger().info(
            f'run complete after {self.timeline.steps} steps '
            f'(t = {self.timeline.time_s} s): {self.timeline.steps} steps in '
            f'{wall_s:.6f} s of wall time'
        )
        self.finished = True

    # -- real time -------------------------------------------------------------------------
    def _on_loop_tick(self, deadline_ns: int, now_mono_ns: int) -> None:
        """
        Real-time loop thread: take the new commands, integrate every period due by now.

        Until the first valid command the plant holds x(0) and publishes it; the tick that
        finds it is t = 0. Then every period due is integrated (:class:`CatchUp`).
        """
        if self.finished or self._rt_done:
            return
        if self._polled:
            for msg, info in drain(self.command_sub, with_gid=True):
                self._on_command(msg, info)
        if self.catchup.origin_ns is None:  # not started
            if self.gate.last_command_ns is None:
                self._publish_state(self.get_clock().now().nanoseconds)  # holding x(0)
                return
            # The first valid command: its period [0, dt] is integrated in this tick.
            self.catchup.start(deadline_ns)
            self.get_logger().info(
                f'realtime: first valid command from {self.gate.commander_name or "?"}: t = 0, '
                'integrating'
            )
        due, n = self.catchup.due(now_mono_ns)
        if due <= 0:
            return
        if due > 1 and self._throttle.due('late'):
            self.get_logger().warning(
                f'realtime: {due - 1} period(s) late, integrating {n} now '
                f'({self.catchup.late} late periods so far)',
            )
        for _ in range(n):
            self.catchup.steps += 1
            self._realtime_step(now_mono_ns)
            if self.timeline.done:
                break
        self._publish_state(self.get_clock().now().nanoseconds)
        if self.timeline.done:
            self._rt_done = True  # finished by the executor (_on_rt_watch): no waiting here

    def _realtime_step(self, now_mono_ns: int) -> None:
        """Integrate one period with the held command, or zero when the watchdog has tripped."""
        with self._rt_lock:
            judged = self.gate.tick(now_mono_ns, time.time_ns())
        if judged.tripped:
            if self.catchup.started:
                self.watchdog_trips_after_start += 1
            self.get_logger().warning(
                f'no valid command for {self.config.command_timeout_s} s at t = '
                f'{self.timeline.time_s} s: commanding zero (watchdog)'
            )
        if judged.released is not None:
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

    def loop_counters(self) -> dict[str, Any]:
        """Return the plant's counters logged with its loop statistics."""
        return {
            'late_periods': self.catchup.late,
            'watchdog_trips_after_start': self.watchdog_trips_after_start,
            'foreign_commands': self.gate.foreign,
            'started': self.catchup.started,
        }

    # -- health and stop -------------------------------------------------------------------
    @property
    def started(self) -> bool:
        """Return True after t = 0 (real time: the first valid command) or the start (lockstep)."""
        return self.catchup.started if self.config.mode == 'realtime' else self._started

    def statuses(self) -> list[Status]:
        """Return the plant's health: the simulation loop and the command input."""
        return plant_statuses(
            self, self.get_fully_qualified_name(), self._health, self.loop_monitor()
        )

    def on_stop(self) -> None:
        """On SIGINT/SIGTERM: stop the loop, let subscribers acknowledge the last states."""
        self.stop_loop()
        self._wait_acked(STOP_ACK_TIMEOUT_S)
        self.diagnostics.publish_final(STOP_ACK_TIMEOUT_S)  # the final counts
        self.get_logger().info(
            f'stopped at t = {self.timeline.time_s} s ({self.timeline.steps} steps)'
        )


def main(args: Sequence[str] | None = None) -> int:
    """Run the plant node (``ros2 run hyst_sim plant``)."""
    return run_node(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
