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
(:class:`~hyst_node_common.loop_monitor.LoopMonitor`): a controller that cannot hold its rate says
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

from collections.abc import Sequence
import threading
import time
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rclpy.time import Time
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from adaptive_ctrl.config import (
    CONTROLLER_PARAMS,
    ControllerConfig,
    LIVE_PARAMS,
    refused_live_change,
    SECTION,
)
from adaptive_ctrl.controller import Controller, ControllerDiverged
from adaptive_ctrl.controller_status import controller_statuses
from adaptive_ctrl.supervisor import (
    fields_of,
    Freshness,
    JointSample,
    late_by,
    out_of_bounds,
    publishable,
    RESET_WINDOW_S,
    ResetGuard,
    saturate,
    Silence,
    StateFilter,
)
from hyst_node_common.cdr import ArrayPrefix, decode_joint_state, JointStateFields
from hyst_node_common.diagnostics import DiagnosticsPublisher
from hyst_node_common.health import Counters, Status
from hyst_node_common.lean_executor import drain_serialized, gid_taker, poll_in_loop
from hyst_node_common.qos import check_qos_overrides, overridable, reliable_qos
from hyst_node_common.realtime import node_loop
from hyst_node_common.ros_params import (
    as_declared_type,
    double_kinds,
    plain_value,
)
from hyst_node_common.ros_runtime import ConfiguredNode, drive_sim_time_from_messages, run_node
from hyst_node_common.timeconv import ns_to_s
from hyst_node_common.topics import (
    COMMAND_TOPIC_NAME,
    CONTROLLER_STATE_RELATIVE,
    STATE_TOPIC_NAME,
)

STARTUP_POLL_S = 0.01
LOCKSTEP_WATCH_PERIOD_S = 0.1  # lockstep: how often the wall-time silence of the plant is checked
FINAL_ACK_TIMEOUT_S = 0.3
DOUBLE_KINDS = double_kinds(CONTROLLER_PARAMS)
SATURATED_FIELD = 'saturated'
LOOP_NAME = 'controller-loop'


class ControllerNode(ConfiguredNode[ControllerConfig]):
    """The adaptive controller as a ROS 2 node (see the module docstring)."""

    def __init__(self, **kwargs: object) -> None:
        """Declare parameters, build the controller, create topics (kwargs go to Node)."""
        super().__init__('controller', ControllerConfig, **kwargs)
        use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self.config.check_node(use_sim_time)
        # The compiled law (the floats of hyst sim); a throwaway copy is stepped once so that
        # compiling or loading it never happens in the loop. step_into writes into
        # preallocated arrays (no allocation per step).
        self.controller = Controller(self.config)
        self._x = np.zeros(self.config.order)
        self._out = np.zeros(len(self.controller.field_names))
        try:
            Controller(self.config).step_into(0.0, self._x, self.dt_s_of(self.config), self._out)
        except (ControllerDiverged, ValueError):
            pass  # compiled all the same; only the warm-up's made-up state diverged
        self._pending_config: ControllerConfig | None = None
        self._pending_lock = threading.Lock()  # the real-time loop thread takes it over
        source = self.config.time_source
        self.lockstep = source == 'lockstep'
        self.ros_timer = source == 'ros_timer'
        self._sim_clock = drive_sim_time_from_messages(self) if self.lockstep else None
        self.dt_s = self.dt_s_of(self.config)
        self.latest: JointSample | None = None
        self.last_step_stamp_ns: int | None = None
        self._time_origin_ns: int | None = None
        self.rejected_states = 0
        self.states_received = 0
        self.rejected_outputs = 0
        cfg = self.config
        # The rules, in plain classes the node binds (adaptive_ctrl.supervisor): input
        # validation, stale input, the lockstep plant's silence, the reset accounting.
        self.filter = StateFilter(cfg.joint_name)
        self.freshness = Freshness(
            cfg.state_timeout_ns, not self.lockstep and cfg.state_age_from == 'stamp'
        )
        self.silence = Silence(cfg.lockstep_state_timeout_s)
        self.resets = ResetGuard(cfg.reset_stop_count)
        self.late_states = 0
        self.diverged_events = 0
        self.commands_published = 0
        self.ready = False
        qos = reliable_qos(cfg.qos_depth)
        self.command_pub = self.create_publisher(
            Float64MultiArray, COMMAND_TOPIC_NAME, qos, qos_overriding_options=overridable()
        )
        self.state_pub = self.create_publisher(
            Float64MultiArray, CONTROLLER_STATE_RELATIVE, qos, qos_overriding_options=overridable()
        )
        self.state_sub = self.create_subscription(
            JointState,
            STATE_TOPIC_NAME,
            self._on_state,
            qos if self.lockstep else reliable_qos(cfg.realtime_input_depth),
            qos_overriding_options=overridable(),
        )
        check_qos_overrides(self)
        self.state_topic = self.state_sub.topic_name  # resolved in the node's namespace
        # Real time with the loop thread: the loop takes the states itself (no hand-over).
        self._polled = cfg.time_source == 'realtime' and cfg.realtime_thread
        if self._polled:
            poll_in_loop(self.state_sub)
            gid_taker(self.state_sub)  # binds rcl once (0.2 s), not in the loop
        self.saturated_steps = 0
        self.timer: Timer | None = None
        if self.lockstep or self.ros_timer or not cfg.realtime_thread:
            # On the node's clock: sim time in lockstep (set from the state stamps) and with
            # ros_timer and use_sim_time (the external /clock), else wall time.
            self.timer = self.create_timer(self.dt_s, self._on_timer)
        else:
            self.rt_loop = node_loop(
                cfg, cfg.control_period_ns, self._on_loop_tick, self.get_logger(), LOOP_NAME
            )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._startup_timer = self.create_timer(STARTUP_POLL_S, self._check_ready, clock=steady)
        # Lockstep: sim time stops with the plant, so its silence is judged on wall time.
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
        return ns_to_s(cfg.control_period_ns)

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
        changes = {p.name: plain_value(p.value) for p in params}
        reason = refused_live_change(changes, self._live_config)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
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
        self._on_state_fields(fields_of(msg))

    def _on_state_fields(self, msg: JointStateFields) -> None:
        # Counted once the state is taken in (or refused): in real time the loop thread takes
        # states, and a reader of the count then sees what the state did.
        try:
            self._take_state(msg)
        finally:
            self.states_received += 1

    def _take_state(self, msg: JointStateFields) -> None:
        sample = self.filter.take(msg, self.config)
        if isinstance(sample, str):
            # Said, then counted: a reader of the count (the loop thread takes states in real
            # time) then finds the line too.
            if self._throttle.due('rejected'):
                self.get_logger().warning(
                    f'ignored {self.state_topic} message: {sample} '
                    f'({self.rejected_states + 1} so far)',
                )
            self.rejected_states += 1
            return
        last = self.last_step_stamp_ns
        if self.lockstep and last is not None and sample.stamp_ns < last:
            self.get_logger().warning(
                f'state time went back from {ns_to_s(last)} s to {ns_to_s(sample.stamp_ns)} s '
                '(plant restarted?): controller reset'
            )
            self.controller.reset()
            self.last_step_stamp_ns = None
            self._time_origin_ns = None
        if self._sim_clock is not None:
            if self.silence.heard(time.monotonic()):
                self.get_logger().info(
                    f'lockstep: state again (t = {ns_to_s(sample.stamp_ns)} s): control resumed'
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
        age_ns = (
            late_by(now_ns, sample.stamp_ns, self.config.state_timeout_ns)
            if self.freshness.from_stamp
            else None
        )
        if age_ns is not None:
            self.late_states += 1
            if self._throttle.due('late'):
                self.get_logger().warning(
                    f'state stamped {ns_to_s(sample.stamp_ns):.6f} s is {ns_to_s(age_ns):+.3f} s '
                    f'old on arrival (beyond state_timeout_s = {self.config.state_timeout_s}): '
                    f'not used ({self.late_states} late so far; held up on the way, or clocks '
                    'not synchronized, see state_age_from)',
                )
            return
        self.latest = JointSample(sample.stamp_ns, now_ns, sample.position, sample.velocity)

    def _watch_lockstep(self) -> None:
        """Lockstep, steady timer: say once when no state came for lockstep_state_timeout_s."""
        if not self.ready or self.latest is None:
            return  # not started (waiting for its subscribers)
        silent_s = self.silence.check(time.monotonic())
        if silent_s is None:
            return  # not long enough, or said already
        step = self.last_step_stamp_ns
        after = 'no step yet' if step is None else f'the command of t = {ns_to_s(step)} s'
        self.get_logger().warning(
            f'lockstep: no new state for {silent_s:.1f} s of wall time after {after} '
            f'(lockstep_state_timeout_s {self.config.lockstep_state_timeout_s}): the plant '
            'stopped, finished or was killed, or the command has not reached it '
            f'({self.state_sub.get_publisher_count()} publisher(s) still matched on '
            f'{self.state_topic}); commanding nothing until a new state'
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
        if self.resets.stopped:
            self._publish_command(self.config.safe_command)
            return
        dt_s = self.dt_s
        last = self.last_step_stamp_ns
        if self.ros_timer and last is not None:
            if now_ns < last:
                self.get_logger().warning(
                    f'clock went back from {ns_to_s(last)} s to {ns_to_s(now_ns)} s (a '
                    'simulator reset, a bag replayed again): controller reset'
                )
                self.controller.reset()
                self.last_step_stamp_ns = self._time_origin_ns = None
            elif now_ns == last:
                return  # the timer fired twice at one time (a clock that stands still)
            else:
                dt_s = ns_to_s(now_ns - last)  # the true elapsed time, not the nominal period
        self._step(now_ns, self.latest, dt_s)

    # -- stepping ------------------------------------------------------------------------
    def _check_stale(self, now_ns: int) -> bool:
        """Publish the safe command and return True if the state is missing or too old."""
        if self.lockstep and self.latest is None:
            return True  # nothing to control yet; sim time has not started
        freshness = self.freshness
        if not freshness.check(now_ns, self.latest):
            if freshness.changed:
                self.get_logger().info('fresh state again: control resumed')
            return False
        if freshness.changed:
            age_ns = freshness.age_ns
            age = 'none received' if age_ns is None else f'{ns_to_s(age_ns):.3f} s old'
            self.get_logger().warning(
                f'state of {self.config.joint_name!r} stale ({age}, timeout '
                f'{self.config.state_timeout_s} s): publishing safe command '
                f'{self.config.safe_command}'
            )
        self._publish_command(self.config.safe_command)
        return True

    def _try_lockstep_step(self) -> None:
        latest = self.latest
        if not self.ready or latest is None:
            return
        if self.last_step_stamp_ns is not None and latest.stamp_ns <= self.last_step_stamp_ns:
            return
        if self.resets.stopped:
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
        t_s = ns_to_s(t_ns - self._time_origin_ns)
        try:
            x, out = self._x, self._out
            x[0], x[1] = sample.position, sample.velocity
            v = self.controller.step_into(t_s, x, self.dt_s if dt_s is None else dt_s, out)
            values = out.tolist()
            problem = out_of_bounds(
                self.controller.field_names, values, self.config.internal_state_limit
            )
        except (ControllerDiverged, ValueError, OverflowError) as exc:
            problem = str(exc)
        if problem is not None:
            self._reset_after(problem, t_s)
            return
        v, saturated = saturate(v, self.config.command_limit)
        if saturated:
            values[self._v_index] = v
            self._say_saturated(t_s)
        values.append(1.0 if saturated else 0.0)
        self._publish_command(v)
        self.state_pub.publish(self._state_cdr.encode(values))

    def _say_saturated(self, t_s: float) -> None:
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
        self.controller.reset()
        within = self.resets.reset(time.monotonic())
        if self.resets.stopped:
            self.get_logger().error(
                f'control step at t = {t_s} s: {problem}; {within} adaptive-state resets '
                f'within {RESET_WINDOW_S:g} s (reset_stop_count {self.resets.stop_count}): '
                f'control STOPPED, publishing the safe command {self.config.safe_command} until '
                'the node is restarted'
            )
        elif self._throttle.due('reset'):
            self.get_logger().error(
                f'control step at t = {t_s} s: {problem}; adaptive state reset '
                f'({self.resets.resets} resets so far), safe command '
                f'{self.config.safe_command} published, control resumes next step',
            )
        self._publish_command(self.config.safe_command)

    def _publish_command(self, v: float) -> None:
        if not publishable(v, self.config.command_limit):
            self.rejected_outputs += 1  # defence in depth: _step already checked
            v = self.config.safe_command
        self.command_pub.publish(self._command_cdr.encode((float(v),)))
        self.commands_published += 1

    # -- health and stop -------------------------------------------------------------------
    def statuses(self) -> list[Status]:
        """Return the controller's health: the control loop and the joint-state input."""
        return controller_statuses(
            self, self.get_fully_qualified_name(), self._health, self.loop_monitor()
        )

    def loop_counters(self) -> dict[str, Any]:
        """Return the controller's counters logged with its loop statistics."""
        return {
            'saturated_steps': self.saturated_steps,
            'controller_resets': self.resets.resets,
            'control_stopped': self.resets.stopped,
            'late_states': self.late_states,
            'stale_events': self.freshness.events,
        }

    def publish_safe_and_flush(self) -> None:
        """Stop the loop, publish the safe command, wait briefly for its acknowledgement."""
        self.stop_loop()
        self._publish_command(self.config.safe_command)
        self.command_pub.wait_for_all_acked(Duration(seconds=FINAL_ACK_TIMEOUT_S))

    def on_stop(self) -> None:
        """On SIGINT/SIGTERM: the last command published is the safe command."""
        self.publish_safe_and_flush()
        self.diagnostics.publish_final(FINAL_ACK_TIMEOUT_S)  # the final counts
        self.get_logger().info('stopped: safe command published')


def main(args: Sequence[str] | None = None) -> int:
    """Run the controller node (``ros2 run adaptive_ctrl controller``)."""
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
