"""
Plant-simulator node: the single-link arm behind backlash-like hysteresis.

Subscribes ``effort_controller/commands`` (std_msgs/Float64MultiArray, one value per joint:
the hysteresis input v), publishes ``joint_states`` (sensor_msgs/JointState: position,
velocity = what the sensor measured, effort = the torque u applied), both relative to the
node's namespace, and, in lockstep mode, ``/clock``. With the sensor's effects on (delay,
noise, encoder resolution, velocity estimate) it publishes the true state as well, on its
private ``~/true_state`` (same stamp, joint and effort), just before each joint state.

The mode's :class:`~hyst_node_common.drive.Drive` is chosen once: :mod:`hyst_sim.lockstep_drive`
(the plant owns the time, one step per valid command: deterministic) or
:mod:`hyst_sim.realtime_drive` (integration locked to wall time on a loop thread whose deadlines
:class:`~hyst_node_common.loop_monitor.LoopMonitor` judges every second). Bad commands (NaN,
Inf, wrong length, |v| above ``command_limit``, |u| above ``torque_limit_n_m``) are rejected
with a throttled warning, counted in ``rejected_commands``, and the last valid command is held.
One commander (``commander_node``, else the first publisher of a valid command; the others'
counted in ``foreign_commands``) and stale commands: :mod:`hyst_sim.command_gate`.

``use_sim_time`` true is ignored in lockstep (the plant is the time source; its own /clock
subscription is dropped) and refused in realtime; it cannot change while running.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from collections.abc import Callable, Sequence
import time
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from hyst_node_common.cdr import JointStatePrefix
from hyst_node_common.diagnostics import DiagnosticsPublisher
from hyst_node_common.drive import Drive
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
from hyst_node_common.topics import (
    CLOCK_TOPIC,
    COMMAND_TOPIC_NAME,
    STATE_TOPIC_NAME,
    TRUE_STATE_RELATIVE,
)
from hyst_sim.command_gate import CommandGate, CommandLimits
from hyst_sim.config import PlantConfig
from hyst_sim.lockstep_drive import LockstepDrive
from hyst_sim.peer_watch import LockstepWatch, StartWait
from hyst_sim.plant import Plant
from hyst_sim.plant_status import plant_statuses
from hyst_sim.realtime_drive import RealtimeDrive
from hyst_sim.sim_steps import CatchUp, SimSteps

STARTUP_POLL_S = 0.01
FINAL_ACK_TIMEOUT_S = 2.0
STOP_ACK_TIMEOUT_S = 0.3


class PlantNode(ConfiguredNode[PlantConfig]):
    """The plant simulator as a ROS 2 node (see the module docstring)."""

    def __init__(self, **kwargs: object) -> None:
        """Declare parameters, build the simulator, create topics (kwargs go to Node)."""
        super().__init__('plant', PlantConfig, **kwargs)
        # The compiled plant (the floats of hyst sim); a throwaway copy is stepped once so
        # that compiling or loading it never happens inside the loop.
        self.sim = Plant.from_config(self.config)
        Plant.from_config(self.config).step(0.0, 0.0, self.config.control_period_s)
        use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self.config.check_node(use_sim_time)
        cfg = self.config
        lockstep = cfg.mode == 'lockstep'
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
        if use_sim_time:  # lockstep (check_node): the plant is the time source
            drop_clock_subscription(self)
            self.get_logger().info(
                'use_sim_time is true: ignored, the plant is the time source (it publishes /clock)'
            )
        qos = reliable_qos(cfg.qos_depth)

        def publisher(kind: Any, topic: str) -> Publisher:
            return self.create_publisher(kind, topic, qos, qos_overriding_options=overridable())

        self.state_pub = publisher(JointState, STATE_TOPIC_NAME)
        self.clock_pub = publisher(Clock, CLOCK_TOPIC) if lockstep else None
        effects = self.sim.params.sensor.active  # only then can the truth differ from y
        self.true_state_pub = publisher(JointState, TRUE_STATE_RELATIVE) if effects else None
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
        self.state_topic = self.state_pub.topic_name  # resolved in the node's namespace
        self.command_topic = self.command_sub.topic_name
        # Real time with the loop thread: the loop takes the commands itself (no hand-over).
        self._polled = not lockstep and cfg.realtime_thread
        if self._polled:
            poll_in_loop(self.command_sub)
            take_with_publisher_gid(self.command_sub)  # binds rcl once (0.2 s), not in the loop
        self.watchdog_trips_after_start = 0
        self.drive: Drive[[Sequence[float], dict[str, Any] | None]] = (
            LockstepDrive(self, self._throttle)
            if lockstep
            else RealtimeDrive(self, self._throttle, self._take_commands if self._polled else None)
        )
        self._start_wait = StartWait.of(cfg, time.monotonic())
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
    def judged(self, data: Sequence[float], reason: str | None) -> float | None:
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

    def publish_state(self, stamp_ns: int) -> None:
        """
        Publish the state (and, in lockstep, /clock) stamped ``stamp_ns``; messages reused.

        ``joint_states`` carries the measurement; ``~/true_state``, if the sensor has effects,
        the true state, published first.
        """
        if self.clock_pub is not None:
            clock = self._clock_msg.clock
            clock.sec, clock.nanosec = divmod(stamp_ns, NS_PER_S)
            self.clock_pub.publish(self._clock_msg)
        u = float(self.sim.u)
        # CDR bytes packed from a preallocated layout (hyst_node_common.cdr): no conversion.
        if self.true_state_pub is not None:
            x = self.sim.state_view
            self.true_state_pub.publish(
                self._state_cdr.encode(stamp_ns, float(x[0]), float(x[1]), u)
            )
        y = self.sim.measured_view
        self.state_pub.publish(self._state_cdr.encode(stamp_ns, float(y[0]), float(y[1]), u))

    def advance(self, v: float) -> None:
        """Integrate one period with the hysteresis input ``v``; log the simulated time."""
        timeline = self.timeline
        self.sim.step(v, timeline.time_s, self.dt_s)
        if timeline.advance():
            self.get_logger().info(f'sim time {timeline.time_s:.3f} s')

    def _wait_acked(self, timeout_s: float) -> None:
        """Wait (at most ``timeout_s`` each) until the subscribers acknowledged the outputs."""
        for pub in (self.state_pub, self.clock_pub, self.true_state_pub):
            if pub is not None:
                pub.wait_for_all_acked(Duration(seconds=timeout_s))

    def now_ns(self) -> int:
        """Return the node clock's time [ns] (real time: the stamp of a state sent now)."""
        return int(self.get_clock().now().nanoseconds)

    def state_subscribers(self) -> int:
        """Return the number of subscribers matched on the state topic."""
        return int(self.state_pub.get_subscription_count())

    def command_publishers(self) -> int:
        """Return the number of publishers matched on the command topic."""
        return int(self.command_sub.get_publisher_count())

    def publishers_by_gid(self) -> dict[bytes, str]:
        """Return publisher GID -> fully qualified node name of the command topic."""
        return publisher_names(self, self.command_topic)

    # -- start ---------------------------------------------------------------------------
    def _try_start(self) -> None:
        if self._started:
            return
        clock = self.clock_pub.get_subscription_count() if self.clock_pub is not None else 0
        counts = (self.state_subscribers(), clock, self.command_publishers())
        if not self._start_wait.needs.met(*counts):
            topics = (self.state_topic, CLOCK_TOPIC, self.command_topic)
            missing = self._start_wait.report(time.monotonic(), counts, topics)
            if missing is not None:
                self.get_logger().warning(f'{self.config.mode}: {missing}')
            return
        self._started = True
        self._run_start_wall = time.perf_counter()
        self._startup_timer.cancel()
        self.watch.counts = (counts[0], counts[2])  # the peers the lockstep watch starts from
        self.drive.start()

    def start_watch(self, period_s: float, watch: Callable[[], None]) -> None:
        """Call the drive's ``watch`` every ``period_s`` of steady time, on the executor."""
        self._watch_timer = self.create_timer(period_s, watch, clock=self._steady)

    def start_ticks(
        self, loop_tick: Callable[[int, int], None], timer_tick: Callable[[], None]
    ) -> None:
        """Real time: start the loop thread on ``loop_tick``, or a wall timer on ``timer_tick``."""
        if self.config.realtime_thread:
            self.rt_loop = node_loop(
                self.config, self.dt_ns, loop_tick, self.get_logger(), 'plant-loop'
            )
            self.rt_loop.start()
        else:
            self._tick_timer = self.create_timer(self.dt_s, timer_tick)

    def stop_ticks(self) -> bool:
        """Cancel the wall timer of :meth:`start_ticks`; return False if there is none."""
        if self._tick_timer is None:
            return False
        self._tick_timer.cancel()
        self._tick_timer = None
        return True

    # -- callbacks -----------------------------------------------------------------------
    def _on_command(self, msg: Float64MultiArray, info: dict[str, Any] | None) -> None:
        self.commands_received += 1
        self.drive.on_input(msg.data, info)

    def _take_commands(self) -> None:
        """Real-time loop thread: pass the commands waiting on the subscription to the node."""
        for msg, info in drain(self.command_sub, with_gid=True):
            self._on_command(msg, info)

    def finish(self) -> None:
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
