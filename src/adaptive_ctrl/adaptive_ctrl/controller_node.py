"""
Adaptive controller node: command filters, compensation signals and the RBF adaptive law.

Reads the controlled joint from ``joint_states`` by name (any order, other joints ignored),
publishes the command v on ``effort_controller/commands`` (std_msgs/Float64MultiArray, as
ros2_control's effort controller takes it), both relative to the node's namespace, and one
``~/controller_state`` message per step
(std_msgs/Float64MultiArray whose ``layout.dim[0].label`` lists the field names, comma
separated, in data order).

Timing. A timer at the control rate on the node's ROS clock drives the loop. With
``use_sim_time`` (lockstep), the node's sim time is set from the stamps of the joint states it
takes (no ``/clock`` subscription of its own; the plant still publishes ``/clock`` for other
sim-time users): each new stamp t_k moves the clock to t_k and the sim-time timer steps the
control law once at t_k. A new stamp that does not make the timer due (the first one, one after
time went back, or one less than a period after the last) is stepped from the state callback,
so a step is taken exactly once for each new state stamp, whatever order clock and state
messages arrive in. In real time the loop runs on a dedicated thread
(:class:`~hyst_node_common.realtime.RealtimeLoop`, ``realtime_thread``) that sleeps to absolute
monotonic deadlines, with SCHED_FIFO (``realtime_priority``) and locked memory
(``realtime_lock_memory``) where permitted; each tick takes the joint states waiting on its
shallow subscription itself (``realtime_input_depth``: drained to the newest, never a backlog),
steps with the newest valid state at the current ROS time and publishes
(``realtime_thread: false``: an rclpy wall timer, the executor delivering the states). The
control law's time (reference, ``time_s`` of ``~/controller_state``) is sim time in lockstep
and the time since the first step in real time (the simulated plant holds x(0) until the first
command, so both start from the initial state). The loop's deadlines are judged every second
(:class:`~hyst_node_common.realtime.LoopMonitor`): a controller that cannot hold its rate says
so, with the figures and the rate it can hold. On stop the loop's statistics are logged.

Safety. Bad state input is ignored and counted in ``rejected_states``: the joint missing,
position/velocity lengths that disagree with the names, NaN/Inf, a stamp that is no ROS time
(any int32 sec / uint32 nanosec is taken without error; sec < 0 or nanosec >= 1e9 is
rejected), |position| above ``state_position_limit_rad``, |velocity| above
``state_velocity_limit_rad_s``, or a position more than ``state_max_jump_rad`` from the last
accepted one (unless the sample before made the same jump: a new level). When the newest valid
state is older than ``state_timeout_s`` (ROS time), the node publishes ``safe_command`` instead
and says so; it resumes by itself when fresh state returns. In lockstep sim time stops with the
plant, so a plant that stopped or was killed is noticed on wall time: no new state for
``lockstep_state_timeout_s`` and the node says so, once; it commands nothing meanwhile (a
lockstep command answers a state; one sent into the silence could be taken as the answer to a
state still on its way), and says when a state comes again (a restarted plant's t = 0 resets
the controller: time went back). In real time a state's age is, by
default (``state_age_from: stamp``, as ros2_control's timeouts judge commands), this node's ROS
time minus the state's header stamp: a state that arrives already older than the timeout (a
burst of states that a cut link held up and reliable QoS delivers late) or stamped more than
the timeout ahead of this node's clock is not used, counted in ``late_states`` and reported
(throttled); this needs the hosts' clocks synchronized. With ``state_age_from: receipt`` the
age is the time since the state arrived (stamps need not be on this node's clock). If the
controller's own state becomes non-finite or leaves ``internal_state_limit``, its adaptive
state is reset, the safe command is published for that step, it says so and control resumes at
the next step (``controller_resets``); ``reset_stop_count`` resets within one second stop control
instead (the safe command from then on, an error: ``control_stopped``). A finite v beyond
``command_limit`` is saturated, not reset: the command is clipped to the limit, counted in
``saturated_steps``, flagged in the ``saturated`` field of ``~/controller_state`` (whose ``v``
is the command published) and reported (throttled); the adaptive law goes on. No NaN, Inf or
|v| above ``command_limit`` is ever published. On SIGINT or SIGTERM the last command published
is the safe command.

Parameters. Integers are accepted for doubles; a live set is validated as a whole in the
on-set callback (range, finite, consistency; nothing changes there) and applied in the
post-set callback, from the next step (``set_parameters_atomically``: all or nothing;
``set_parameters``: each parameter on its own, as ROS defines it).
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
import json
import math
import threading
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rclpy.time import Time
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from adaptive_ctrl.config import CONTROLLER_PARAMS, ControllerConfig, LIVE_PARAMS, SECTION
from adaptive_ctrl.control_kernel import make_fast_controller
from adaptive_ctrl.controllers import ControllerDiverged
from hyst_node_common.cdr import ArrayPrefix, decode_joint_state, JointStateFields
from hyst_node_common.diagnostics import DiagnosticsPublisher
from hyst_node_common.health import Counters, Status
from hyst_node_common.lean_executor import drain_serialized, gid_taker, poll_in_loop
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.qos import check_qos_overrides, overridable, reliable_qos
from hyst_node_common.realtime import RealtimeLoop
from hyst_node_common.ros_params import (
    as_declared_type,
    declare_and_read,
    double_kinds,
    plain_value,
)
from hyst_node_common.ros_runtime import drive_sim_time_from_messages, run_node
from hyst_node_common.throttle import Throttle
from hyst_node_common.topics import (
    COMMAND_TOPIC_NAME,
    CONTROLLER_STATE_RELATIVE,
    STATE_TOPIC_NAME,
)

STARTUP_POLL_S = 0.01
LOCKSTEP_WATCH_PERIOD_S = 0.1  # lockstep: how often the wall-time silence of the plant is checked
WARN_THROTTLE_S = 1.0
FINAL_ACK_TIMEOUT_S = 0.3
LOOP_STATS_TAG = 'real-time loop stats:'
DOUBLE_KINDS = double_kinds(CONTROLLER_PARAMS)
NS_PER_S = 1_000_000_000
RESET_WINDOW_S = 1.0  # reset_stop_count resets within this long stop control
SATURATED_FIELD = 'saturated'


@dataclass(frozen=True)
class JointSample:
    """One valid measurement of the controlled joint."""

    stamp_ns: int
    received_ns: int
    position: float
    velocity: float


def stamp_ns_of(sec: int, nanosec: int) -> int | str:
    """
    Return a header stamp as integer nanoseconds, or why it is not a usable ROS time.

    Any int32 ``sec`` and uint32 ``nanosec`` is accepted without raising; usable are
    ``sec >= 0`` and ``nanosec < 1e9`` (rclpy's Time refuses the others).
    """
    if sec < 0:
        return f'stamp sec = {sec} is negative (not a ROS time)'
    if nanosec >= NS_PER_S:
        return f'stamp nanosec = {nanosec} is not below 1e9 (not a ROS time)'
    return sec * NS_PER_S + nanosec


def extract_joint(msg: JointState, joint: str) -> JointSample | str:
    """Return the joint's sample from ``msg``, or a reason string why it is unusable."""
    stamp = msg.header.stamp
    return extract_fields(
        JointStateFields(stamp.sec, stamp.nanosec, list(msg.name), msg.position, msg.velocity, ()),
        joint,
    )


def extract_fields(msg: JointStateFields, joint: str) -> JointSample | str:
    """Return the joint's sample from decoded JointState fields, or why it is unusable."""
    names = msg.names
    if joint not in names:
        return f'joint {joint!r} not in {names[:8]}{" ..." if len(names) > 8 else ""}'
    if len(msg.position) != len(names) or len(msg.velocity) != len(names):
        return (
            f'array lengths disagree: {len(names)} names, {len(msg.position)} positions, '
            f'{len(msg.velocity)} velocities'
        )
    i = names.index(joint)
    q, dq = float(msg.position[i]), float(msg.velocity[i])
    if not (math.isfinite(q) and math.isfinite(dq)):
        return f'non-finite state position={q!r} velocity={dq!r}'
    stamp = stamp_ns_of(msg.sec, msg.nanosec)
    if isinstance(stamp, str):
        return stamp
    return JointSample(stamp, 0, q, dq)


def implausible(
    sample: JointSample,
    accepted: JointSample | None,
    candidate: JointSample | None,
    cfg: ControllerConfig,
) -> tuple[str | None, bool]:
    """
    Return (why a finite sample is implausible or None, whether it is a new-level candidate).

    Bounds: ``|q| <= state_position_limit_rad``, ``|dq| <= state_velocity_limit_rad_s``. Rate
    of change: ``|q - q_accepted| <= state_max_jump_rad`` against the last accepted sample. A
    sample that jumps is rejected and kept as a candidate; the next sample is accepted if it is
    within the jump of that candidate (a real change of level costs one sample, a single glitch
    is rejected and the next valid sample accepted).
    """
    if abs(sample.position) > cfg.state_position_limit_rad:
        return (
            f'position {sample.position!r} outside +-{cfg.state_position_limit_rad} rad '
            '(state_position_limit_rad)'
        ), False
    if abs(sample.velocity) > cfg.state_velocity_limit_rad_s:
        return (
            f'velocity {sample.velocity!r} outside +-{cfg.state_velocity_limit_rad_s} '
            'rad/s (state_velocity_limit_rad_s)'
        ), False
    jump = cfg.state_max_jump_rad
    if accepted is not None and abs(sample.position - accepted.position) > jump:
        if candidate is not None and abs(sample.position - candidate.position) <= jump:
            return None, False  # the new level is confirmed by a second sample
        return (
            f'position jumped from {accepted.position!r} to {sample.position!r} '
            f'(more than state_max_jump_rad = {jump})'
        ), True
    return None, False


class ControllerNode(Node):
    """The adaptive controller as a ROS 2 node (see the module docstring)."""

    def __init__(self, **kwargs: object) -> None:
        """Declare parameters, build the controller, create topics (kwargs go to Node)."""
        super().__init__('controller', **kwargs)  # type: ignore[arg-type]
        self._throttle = Throttle(WARN_THROTTLE_S)  # hot-path log lines, cheaply throttled
        values = declare_and_read(self, CONTROLLER_PARAMS, SECTION)
        self.config = ControllerConfig.from_params(values, SECTION)
        if self.config.order != 2:
            raise ConfigError(
                f'parameter {SECTION}.gains_k has {self.config.order} elements; the controller '
                'node reads one joint (position, velocity) and supports order 2 only'
            )
        # The compiled kernel (same floats as the readable controllers and hyst sim); a
        # throwaway copy is stepped once so that compiling or loading it never happens in the
        # loop. step_into writes into preallocated arrays (no allocation per step).
        self.controller = make_fast_controller(self.config)
        self._x = np.zeros(self.config.order)
        self._out = np.zeros(len(self.controller.field_names))
        try:
            make_fast_controller(self.config).step_into(
                0.0, self._x, self.dt_s_of(self.config), self._out
            )
        except (ControllerDiverged, ValueError):
            pass  # compiled all the same; only the warm-up's made-up state diverged
        self._pending_config: ControllerConfig | None = None
        self._pending_lock = threading.Lock()  # the real-time loop thread takes it over
        use_sim_time = bool(self.get_parameter('use_sim_time').value)
        source = self.config.time_source
        if source == 'lockstep' and not use_sim_time:
            raise ConfigError(
                f"parameter {SECTION}.time_source = 'lockstep' is the project's lockstep "
                'protocol (one step per new joint-state stamp, which is the time): it needs '
                'use_sim_time true'
            )
        if source == 'realtime' and use_sim_time:
            raise ConfigError(
                f"parameter use_sim_time = True with {SECTION}.time_source = 'realtime' (wall "
                "time): choose time_source 'ros_timer' for a /clock that an external simulator "
                "or a bag publishes, or 'lockstep' for the project's lockstep plant"
            )
        self.lockstep = source == 'lockstep'
        self.ros_timer = source == 'ros_timer'
        self._sim_clock = drive_sim_time_from_messages(self) if self.lockstep else None
        self.dt_s = self.config.control_period_ns / 1e9
        self.latest: JointSample | None = None
        self.last_step_stamp_ns: int | None = None
        self._time_origin_ns: int | None = None
        self.rejected_states = 0
        self.states_received = 0
        self.controller_resets = 0
        self.rejected_outputs = 0
        self._accepted: JointSample | None = None
        self._jump_candidate: JointSample | None = None
        self.stale_events = 0
        self.late_states = 0
        self._age_from_stamp = not self.lockstep and self.config.state_age_from == 'stamp'
        self.diverged_events = 0
        self.commands_published = 0
        self.stale = False
        self.ready = False
        cfg = self.config
        qos = reliable_qos(cfg.qos_depth)
        self.command_pub = self.create_publisher(
            Float64MultiArray, COMMAND_TOPIC_NAME, qos, qos_overriding_options=overridable()
        )
        self.state_pub = self.create_publisher(
            Float64MultiArray, CONTROLLER_STATE_RELATIVE, qos, qos_overriding_options=overridable()
        )
        realtime = not self.lockstep
        self.state_sub = self.create_subscription(
            JointState,
            STATE_TOPIC_NAME,
            self._on_state,
            reliable_qos(cfg.realtime_input_depth) if realtime else qos,
            qos_overriding_options=overridable(),
        )
        check_qos_overrides(self)
        self._state_topic = self.state_sub.topic_name  # resolved in the node's namespace
        # Real time with the loop thread: the loop takes the states itself (no hand-over).
        self._polled = cfg.time_source == 'realtime' and cfg.realtime_thread
        if self._polled:
            poll_in_loop(self.state_sub)
            gid_taker(self.state_sub)  # binds rcl once (0.2 s), not in the loop
        self.saturated_steps = 0
        self.control_stopped = False
        self._reset_times: deque[float] = deque()
        self.timer: Timer | None = None
        self.rt_loop: RealtimeLoop | None = None
        if self.lockstep or self.ros_timer or not cfg.realtime_thread:
            # On the node's clock: sim time in lockstep (set from the state stamps) and with
            # ros_timer and use_sim_time (the external /clock), else wall time.
            self.timer = self.create_timer(self.dt_s, self._on_timer)
        else:
            self.rt_loop = RealtimeLoop(
                cfg.control_period_ns,
                self._on_loop_tick,
                self.get_logger(),
                priority=cfg.realtime_priority,
                lock=cfg.realtime_lock_memory,
                name='controller-loop',
            )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._startup_timer = self.create_timer(STARTUP_POLL_S, self._check_ready, clock=steady)
        # Lockstep: sim time stops with the plant, so its silence is judged on wall time.
        self._last_state_mono = 0.0
        self.plant_silent = False
        self.silent_events = 0
        self._watch_timer = (
            self.create_timer(
                min(LOCKSTEP_WATCH_PERIOD_S, cfg.lockstep_state_timeout_s / 2),
                self._watch_lockstep,
                clock=steady,
            )
            if self.lockstep
            else None
        )
        self._health = Counters()
        self.diagnostics = DiagnosticsPublisher(self, cfg.diagnostics_period_s, self.statuses)
        self.add_pre_set_parameters_callback(self._pre_set_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self._layout_label = ','.join((*self.controller.field_names, SATURATED_FIELD))
        self._v_index = self.controller.field_names.index('v')
        # Commands and controller states are published as CDR bytes packed from preallocated
        # layouts (hyst_node_common.cdr): no message conversion per step.
        self._command_cdr = ArrayPrefix(1)
        self._state_cdr = ArrayPrefix(len(self.controller.field_names) + 1, self._layout_label)
        self.get_logger().info(
            f'controller {cfg.method} at {cfg.control_rate_hz} Hz on joint {cfg.joint_name!r} '
            f'(time_source {cfg.time_source}, use_sim_time {use_sim_time})'
        )
        if self.rt_loop is not None:
            self.rt_loop.start()

    @staticmethod
    def dt_s_of(cfg: ControllerConfig) -> float:
        """Return the control period of ``cfg`` [s] as the node steps it."""
        return cfg.control_period_ns / 1e9

    # -- readiness -----------------------------------------------------------------------
    def _check_ready(self) -> None:
        need_cmd = max(self.config.wait_for_subscribers, 1 if self.lockstep else 0)
        if (
            self.command_pub.get_subscription_count() >= need_cmd
            and self.state_pub.get_subscription_count() >= self.config.wait_for_state_subscribers
        ):
            self.ready = True
            self._startup_timer.cancel()
            if self.lockstep:
                self._try_lockstep_step()

    # -- parameters ----------------------------------------------------------------------
    def _pre_set_parameters(self, params: list[Parameter]) -> list[Parameter]:
        """Accept integers (and integer arrays) for double parameters, as ``hyst`` does."""
        return [as_declared_type(p, DOUBLE_KINDS.get(p.name)) for p in params]

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate a set as a whole (range, finite, consistency); change nothing."""
        changes = {p.name: plain_value(p.value) for p in params if p.name in LIVE_PARAMS}
        others = [p.name for p in params if p.name not in LIVE_PARAMS]
        if others:
            return SetParametersResult(
                successful=False, reason=f'parameter {others[0]} cannot change while running'
            )
        if not changes:
            return SetParametersResult(successful=True)
        try:
            self._live_config().replace(changes, SECTION)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, params: list[Parameter]) -> None:
        """Apply a set that succeeded: the config of the node's parameters, next step."""
        names = [p.name for p in params if p.name in LIVE_PARAMS]
        if not names:
            return
        new = self._live_config()
        with self._pending_lock:
            self._pending_config = new
        self.get_logger().info(
            f'parameters changed, effective next step: '
            f'{ {n: plain_value(self.get_parameter(n).value) for n in names} }'
        )

    def _live_config(self) -> ControllerConfig:
        """Return the config with the live parameters' current values (validated)."""
        current = {n: plain_value(self.get_parameter(n).value) for n in LIVE_PARAMS}
        return self.config.replace(current, SECTION)

    # -- inputs --------------------------------------------------------------------------
    def _on_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp
        fields = JointStateFields(
            stamp.sec, stamp.nanosec, list(msg.name), msg.position, msg.velocity, ()
        )
        self._on_state_fields(fields)

    def _on_state_fields(self, msg: JointStateFields) -> None:
        # Counted once the state is taken in (or refused): in real time the loop thread takes
        # states, and a reader of the count then sees what the state did.
        try:
            self._take_state(msg)
        finally:
            self.states_received += 1

    def _take_state(self, msg: JointStateFields) -> None:
        sample = extract_fields(msg, self.config.joint_name)
        if not isinstance(sample, str):
            reason, candidate = implausible(
                sample, self._accepted, self._jump_candidate, self.config
            )
            if reason is None:
                self._accepted, self._jump_candidate = sample, None
            else:
                if candidate:
                    self._jump_candidate = sample
                sample = reason
        if isinstance(sample, str):
            # Said, then counted: a reader of the count (the loop thread takes states in real
            # time) then finds the line too.
            if self._throttle.due('rejected'):
                self.get_logger().warning(
                    f'ignored {self._state_topic} message: {sample} '
                    f'({self.rejected_states + 1} so far)',
                )
            self.rejected_states += 1
            return
        last = self.last_step_stamp_ns
        if self.lockstep and last is not None and sample.stamp_ns < last:
            self.get_logger().warning(
                f'state time went back from {last / 1e9} s to {sample.stamp_ns / 1e9} s '
                '(plant restarted?): controller reset'
            )
            self.controller.reset()
            self.last_step_stamp_ns = None
            self._time_origin_ns = None
        if self._sim_clock is not None:
            self._last_state_mono = time.monotonic()
            if self.plant_silent:
                self.plant_silent = False
                self.get_logger().info(
                    f'lockstep: state again (t = {sample.stamp_ns / 1e9} s): control resumed'
                )
            if sample.stamp_ns != self._sim_clock.now().nanoseconds:
                self._sim_clock.set_ros_time_override(
                    Time(nanoseconds=sample.stamp_ns, clock_type=ClockType.ROS_TIME)
                )
            self.latest = JointSample(
                sample.stamp_ns, sample.stamp_ns, sample.position, sample.velocity
            )
            if self.timer is None or not self.timer.is_ready():
                self._try_lockstep_step()
            return
        now_ns = self.get_clock().now().nanoseconds
        if self._age_from_stamp:
            age_ns = now_ns - sample.stamp_ns
            if abs(age_ns) > self.config.state_timeout_ns:
                self.late_states += 1
                if self._throttle.due('late'):
                    self.get_logger().warning(
                        f'state stamped {sample.stamp_ns / 1e9:.6f} s is {age_ns / 1e9:+.3f} s '
                        f'old on arrival (beyond state_timeout_s = '
                        f'{self.config.state_timeout_s}): '
                        f'not used ({self.late_states} late so far; held up on the way, or clocks '
                        'not synchronized, see state_age_from)',
                    )
                return
        self.latest = JointSample(sample.stamp_ns, now_ns, sample.position, sample.velocity)

    def _watch_lockstep(self) -> None:
        """Lockstep, steady timer: say once when no state came for lockstep_state_timeout_s."""
        if not self.ready or self.latest is None or self.plant_silent:
            return  # not started (waiting for its subscribers), or said already
        silent_s = time.monotonic() - self._last_state_mono
        if silent_s < self.config.lockstep_state_timeout_s:
            return
        self.plant_silent = True
        self.silent_events += 1
        step = self.last_step_stamp_ns
        after = 'no step yet' if step is None else f'the command of t = {step / 1e9} s'
        self.get_logger().warning(
            f'lockstep: no new state for {silent_s:.1f} s of wall time after {after} '
            f'(lockstep_state_timeout_s {self.config.lockstep_state_timeout_s}): the plant '
            'stopped, finished or was killed, or the command has not reached it '
            f'({self.state_sub.get_publisher_count()} publisher(s) still matched on '
            f'{self._state_topic}); commanding nothing until a new state'
        )

    def _on_loop_tick(self, deadline_ns: int, now_ns: int) -> None:
        """Real-time loop thread: take the new states, then one control period."""
        if self._polled:
            for data in drain_serialized(self.state_sub, self.config.realtime_input_depth):
                fields = decode_joint_state(data)
                if fields is None:  # not plain little-endian CDR: rclpy's general path
                    self._on_state(deserialize_message(data, JointState))
                else:
                    self._on_state_fields(fields)
        self._on_timer()

    def _on_timer(self) -> None:
        if self.lockstep:
            self._check_stale(self.get_clock().now().nanoseconds)
            self._try_lockstep_step()
            return
        now_ns = self.get_clock().now().nanoseconds
        if not self.ready:
            return
        if self._check_stale(now_ns):
            return
        assert self.latest is not None
        if self._time_origin_ns is None and self.rt_loop is not None:
            self.rt_loop.reset_stats()  # period statistics of the control phase only
        if self.control_stopped:
            self._publish_command(self.config.safe_command)
            return
        dt_s = self.dt_s
        last = self.last_step_stamp_ns
        if self.ros_timer and last is not None:
            if now_ns < last:
                self.get_logger().warning(
                    f'clock went back from {last / 1e9} s to {now_ns / 1e9} s (a simulator '
                    'reset, a bag replayed again): controller reset'
                )
                self.controller.reset()
                self.last_step_stamp_ns = self._time_origin_ns = None
            elif now_ns == last:
                return  # the timer fired twice at one time (a clock that stands still)
            else:
                dt_s = (now_ns - last) / 1e9  # the true elapsed time, not the nominal period
        self._step(now_ns, self.latest, dt_s)

    # -- stepping ------------------------------------------------------------------------
    def _check_stale(self, now_ns: int) -> bool:
        """Publish the safe command and return True if the state is missing or too old."""
        timeout_ns = self.config.state_timeout_ns
        latest = self.latest
        since_ns = 0 if latest is None else latest.received_ns
        if latest is not None and self._age_from_stamp:
            since_ns = latest.stamp_ns
        stale = latest is None or now_ns - since_ns > timeout_ns
        if self.lockstep and latest is None:
            return True  # nothing to control yet; sim time has not started
        if stale:
            if not self.stale:
                self.stale = True
                self.stale_events += 1
                age = (
                    'none received' if latest is None else f'{(now_ns - since_ns) / 1e9:.3f} s old'
                )
                self.get_logger().warning(
                    f'state of {self.config.joint_name!r} stale ({age}, timeout '
                    f'{self.config.state_timeout_s} s): publishing safe command '
                    f'{self.config.safe_command}'
                )
            self._publish_command(self.config.safe_command)
            return True
        if self.stale:
            self.stale = False
            self.get_logger().info('fresh state again: control resumed')
        return False

    def _try_lockstep_step(self) -> None:
        latest = self.latest
        if not self.ready or latest is None:
            return
        if self.last_step_stamp_ns is not None and latest.stamp_ns <= self.last_step_stamp_ns:
            return
        if self.control_stopped:
            self.last_step_stamp_ns = latest.stamp_ns
            self._publish_command(self.config.safe_command)
            return
        self._step(latest.stamp_ns, latest)

    def _step(self, t_ns: int, sample: JointSample, dt_s: float | None = None) -> None:
        if self._pending_config is not None:
            with self._pending_lock:
                pending, self._pending_config = self._pending_config, None
            if pending is not None:
                self.controller.reconfigure(pending)
                self.config = pending
        self.last_step_stamp_ns = t_ns
        if self._time_origin_ns is None:
            # Lockstep: sim time starts at 0. Real time: the run starts at the first step.
            self._time_origin_ns = 0 if self.lockstep else t_ns
        t_s = (t_ns - self._time_origin_ns) / 1e9
        try:
            x, out = self._x, self._out
            x[0], x[1] = sample.position, sample.velocity
            v = self.controller.step_into(t_s, x, self.dt_s if dt_s is None else dt_s, out)
            values = out.tolist()
            problem = self._out_of_bounds(values)
        except (ControllerDiverged, ValueError, OverflowError) as exc:
            problem = str(exc)
        if problem is not None:
            self._reset_after(problem, t_s)
            return
        limit = self.config.command_limit
        saturated = abs(v) > limit
        if saturated:
            v = math.copysign(limit, v)
            values[self._v_index] = v
            self._say_saturated(t_s, values)
        values.append(1.0 if saturated else 0.0)
        self._publish_command(v)
        self.state_pub.publish(self._state_cdr.encode(values))

    def _out_of_bounds(self, values: Sequence[float]) -> str | None:
        """Return why the controller's own state (v included) is non-finite or too large."""
        limit = self.config.internal_state_limit
        for name, x in zip(self.controller.field_names, values):
            if not (math.isfinite(x) and abs(x) <= limit):
                return f'{name} = {x!r} outside +-{limit} (internal_state_limit)'
        return None

    def _say_saturated(self, t_s: float, values: Sequence[float]) -> None:
        """Count a saturated step and report it (throttled)."""
        self.saturated_steps += 1
        if self._throttle.due('saturated'):
            self.get_logger().warning(
                f'control step at t = {t_s:.3f} s: command saturated at '
                f'+-{self.config.command_limit} (command_limit; {self.saturated_steps} saturated '
                'steps so far); the adaptive law goes on',
            )

    def _reset_after(self, problem: str, t_s: float) -> None:
        """Reset the adaptive state after a divergence, publish the safe command, resume."""
        self.diverged_events += 1
        self.controller_resets += 1
        self.controller.reset()
        now = time.monotonic()
        times = self._reset_times
        times.append(now)
        while times and now - times[0] > RESET_WINDOW_S:
            times.popleft()
        stop_count = self.config.reset_stop_count
        if stop_count and len(times) >= stop_count:
            self.control_stopped = True
            self.get_logger().error(
                f'control step at t = {t_s} s: {problem}; {len(times)} adaptive-state resets '
                f'within {RESET_WINDOW_S:g} s (reset_stop_count {stop_count}): control '
                f'STOPPED, publishing the safe command {self.config.safe_command} until the '
                'node is restarted'
            )
        else:
            if self._throttle.due('reset'):
                self.get_logger().error(
                    f'control step at t = {t_s} s: {problem}; adaptive state reset '
                    f'({self.controller_resets} resets so far), safe command '
                    f'{self.config.safe_command} published, control resumes next step',
                )
        self._publish_command(self.config.safe_command)

    def _publish_command(self, v: float) -> None:
        if not (math.isfinite(v) and abs(v) <= self.config.command_limit):
            self.rejected_outputs += 1  # defence in depth: _step already checked
            v = self.config.safe_command
        self.command_pub.publish(self._command_cdr.encode((float(v),)))
        self.commands_published += 1

    def statuses(self) -> list[Status]:
        """
        Return the controller's health: the control loop and the joint-state input.

        WARN for what happened since the last report (deadlines missed over the 1 % limit,
        saturated steps, resets, rejected or late states) and for a stale state or a silent
        lockstep plant; ERROR when control stopped after repeated resets.
        """
        name = self.get_fully_qualified_name()
        joint = self.config.joint_name
        loop = self.rt_loop
        monitor = loop.monitor if loop is not None else None
        d = self._health.delta(
            {
                'steps': self.commands_published,
                'saturated': self.saturated_steps,
                'resets': self.controller_resets,
                'received': self.states_received,
                'rejected': self.rejected_states,
                'late': self.late_states,
                'missed': monitor.total_missed if monitor is not None else 0,
            }
        )
        control = Status(f'{name}: control loop', joint)
        control.add('time_source', self.config.time_source)
        control.add('rate_hz', self.config.control_rate_hz)
        control.add('method', self.config.method)
        control.add('commands_published', self.commands_published)
        control.add('commands_in_period', d['steps'])
        control.add('saturated_steps', self.saturated_steps)
        control.add('controller_resets', self.controller_resets)
        control.add('control_stopped', self.control_stopped)
        if monitor is not None:
            summary = monitor.summary()
            control.add('deadlines_missed', summary['deadlines_missed'])
            control.add('deadlines_missed_in_period', d['missed'])
            control.add('overloaded_windows', summary['overloaded_windows'])
            control.add('holdable_hz', summary['holdable_hz'])
            if monitor.overloaded:
                control.warn(
                    f'cannot hold {self.config.control_rate_hz:g} Hz (over '
                    f'{100 * monitor.miss_fraction:g} % of the deadlines missed)'
                )
        if self.control_stopped:
            control.error('control stopped after repeated resets: safe command')
        if d['resets']:
            control.warn(f'{d["resets"]} adaptive-state reset(s)')
        if d['saturated']:
            control.warn(f'command saturated in {d["saturated"]} step(s) (command_limit)')
        state = Status(f'{name}: joint state input', joint)
        state.add('topic', self._state_topic)
        state.add('states_received', self.states_received)
        state.add('states_in_period', d['received'])
        state.add('rejected_states', self.rejected_states)
        state.add('late_states', self.late_states)
        state.add('stale', self.stale)
        state.add('stale_events', self.stale_events)
        if self.latest is None:
            state.warn('no valid joint state yet')
        if self.stale:
            state.warn(f'state stale: safe command {self.config.safe_command} published')
        if self.plant_silent:
            state.warn('lockstep: no new state (plant stopped, finished or killed)')
        if d['rejected']:
            state.warn(f'{d["rejected"]} state(s) rejected')
        if d['late']:
            state.warn(f'{d["late"]} state(s) late on arrival (not used)')
        return [control, state]

    def stop_loop(self) -> None:
        """Stop the real-time loop thread (if any) and log its period statistics."""
        loop, self.rt_loop = self.rt_loop, None
        if loop is not None:
            loop.stop()
            stats = loop.stats()
            stats.update(
                saturated_steps=self.saturated_steps,
                controller_resets=self.controller_resets,
                control_stopped=self.control_stopped,
                late_states=self.late_states,
                stale_events=self.stale_events,
            )
            self.get_logger().info(f'{LOOP_STATS_TAG} {json.dumps(stats)}')

    def destroy_node(self) -> None:
        """Stop the real-time loop, then destroy the node."""
        self.stop_loop()
        super().destroy_node()

    def publish_safe_and_flush(self) -> None:
        """Stop the loop, publish the safe command, wait briefly for its acknowledgement."""
        self.stop_loop()
        self._publish_command(self.config.safe_command)
        self.command_pub.wait_for_all_acked(Duration(seconds=FINAL_ACK_TIMEOUT_S))


def _on_stop(node: Node, executor: Executor) -> None:
    if isinstance(node, ControllerNode):
        node.publish_safe_and_flush()
        node.get_logger().info('stopped: safe command published')


def main(args: Sequence[str] | None = None) -> int:
    """Run the controller node (``ros2 run adaptive_ctrl controller``)."""
    return run_node(ControllerNode, args, on_stop=_on_stop)


if __name__ == '__main__':
    raise SystemExit(main())
