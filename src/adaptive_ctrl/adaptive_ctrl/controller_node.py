"""
Adaptive controller node: the law of its ``method`` on the controlled joint.

Reads the joint from ``joint_states`` by name (any order, other joints ignored), publishes the
command v on ``effort_controller/commands`` (std_msgs/Float64MultiArray, as ros2_control's
effort controller takes it), both relative to the node's namespace, and one
``~/controller_state`` per step (Float64MultiArray whose ``layout.dim[0].label`` lists the
field names, comma separated, in data order).

Timing: the drive of ``time_source``, chosen once: ``lockstep``
(:mod:`adaptive_ctrl.lockstep_drive`), ``realtime`` or ``ros_timer``
(:mod:`adaptive_ctrl.timed_drives`). The node validates each joint state and hands the valid
ones to its drive, which decides when the law steps.

Safety (every input domain: docs/reference.md). Bad state input is ignored and counted in
``rejected_states`` (:class:`~adaptive_ctrl.supervisor.StateFilter`). When the newest valid
state is older than ``state_timeout_s`` (ROS time), ``safe_command`` is published until fresh
state returns. A controller state that becomes non-finite or leaves ``internal_state_limit``
resets the adaptive state and publishes the safe command for that step
(``controller_resets``); ``reset_stop_count`` resets within one second stop control for good
(``control_stopped``). A finite v beyond ``command_limit`` is clipped, counted in
``saturated_steps`` and flagged in the ``saturated`` field of ``~/controller_state``; the
adaptive law goes on. No NaN, Inf or |v| above ``command_limit`` is ever published, and on
SIGINT or SIGTERM the last command is the safe command.

Parameters: integers are accepted for doubles; a live set is validated as a whole in the
on-set callback and applied from the next step in the post-set callback.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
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
from adaptive_ctrl.lockstep_drive import LockstepDrive
from adaptive_ctrl.supervisor import (
    fields_of,
    Freshness,
    JointSample,
    out_of_bounds,
    publishable,
    RESET_WINDOW_S,
    ResetGuard,
    saturate,
    Silence,
    StateFilter,
)
from adaptive_ctrl.timed_drives import RealtimeDrive, RosTimerDrive
from hyst_node_common.cdr import ArrayPrefix, decode_joint_state, JointStateFields
from hyst_node_common.diagnostics import DiagnosticsPublisher
from hyst_node_common.drive import Drive
from hyst_node_common.health import Counters, Status
from hyst_node_common.lean_executor import drain_serialized, gid_taker, poll_in_loop
from hyst_node_common.qos import check_qos_overrides, overridable, reliable_qos
from hyst_node_common.realtime import node_loop
from hyst_node_common.ros_params import as_declared_type, double_kinds, plain_value
from hyst_node_common.ros_runtime import ConfiguredNode, drive_sim_time_from_messages, run_node
from hyst_node_common.timeconv import ns_to_s
from hyst_node_common.topics import COMMAND_TOPIC_NAME, CONTROLLER_STATE_RELATIVE, STATE_TOPIC_NAME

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
        # The compiled law; a throwaway copy is stepped once so that compiling or loading it
        # never happens in the loop.
        self.controller = Controller(self.config)
        self.dt_s = ns_to_s(self.config.control_period_ns)  # the control period as stepped
        self._x = np.zeros(self.config.order)
        self._out = np.zeros(len(self.controller.field_names))
        try:
            Controller(self.config).step_into(0.0, self._x, self.dt_s, self._out)
        except (ControllerDiverged, ValueError):
            pass  # compiled all the same; only the warm-up's made-up state diverged
        self._pending_config: ControllerConfig | None = None
        self._pending_lock = threading.Lock()  # the real-time loop thread takes it over
        source = self.config.time_source
        self.lockstep = source == 'lockstep'
        sim_clock = drive_sim_time_from_messages(self) if self.lockstep else None
        self.latest: JointSample | None = None
        self.last_step_stamp_ns: int | None = None
        self.rejected_states = 0
        self.states_received = 0
        cfg = self.config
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
        self._commands_needed = 1 if self.lockstep else 0  # the lockstep plant's subscription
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
        self._polled = source == 'realtime' and cfg.realtime_thread
        if self._polled:
            poll_in_loop(self.state_sub)
            gid_taker(self.state_sub)  # binds rcl once (0.2 s), not in the loop
        self.saturated_steps = 0
        self.drive: Drive[[JointSample]]
        watch: Callable[[], None] | None = None
        if sim_clock is not None:
            lockstep = LockstepDrive(self, sim_clock, partial(Time, clock_type=ClockType.ROS_TIME))
            self.drive, tick, watch = lockstep, lockstep.tick, lockstep.watch
        elif source == 'ros_timer':
            ros_timer = RosTimerDrive(self, self._throttle)
            self.drive, tick = ros_timer, ros_timer.tick
        else:
            take = self._take_states if self._polled else None
            realtime = RealtimeDrive(self, self._throttle, take)
            self.drive, tick = realtime, realtime.tick
            if self._polled:
                self.rt_loop = node_loop(
                    cfg, cfg.control_period_ns, realtime.loop_tick, self.get_logger(), LOOP_NAME
                )
        # On the node's clock: sim time in lockstep (set from the state stamps) and with
        # ros_timer and use_sim_time (the external /clock), else wall time.
        self.timer: Timer | None = None if self._polled else self.create_timer(self.dt_s, tick)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._startup_timer = self.create_timer(STARTUP_POLL_S, self._check_ready, clock=steady)
        # Lockstep: sim time stops with the plant, so its silence is judged on wall time.
        watch_s = min(LOCKSTEP_WATCH_PERIOD_S, cfg.lockstep_state_timeout_s / 2)
        self._watch_timer = (
            None if watch is None else self.create_timer(watch_s, watch, clock=steady)
        )
        self._health = Counters()
        self.diagnostics = DiagnosticsPublisher(self, cfg.diagnostics_period_s, self.statuses)
        self.add_pre_set_parameters_callback(self._pre_set_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self._layout_label = ','.join((*self.controller.field_names, SATURATED_FIELD))
        self._v_index = self.controller.field_names.index('v')
        # Published as CDR bytes packed into preallocated layouts: no conversion per step.
        self._command_cdr = ArrayPrefix(1)
        self._state_cdr = ArrayPrefix(len(self.controller.field_names) + 1, self._layout_label)
        self.get_logger().info(
            f'controller {cfg.method} at {cfg.control_rate_hz} Hz on joint {cfg.joint_name!r} '
            f'(time_source {cfg.time_source}, use_sim_time {use_sim_time})'
        )
        if self.rt_loop is not None:
            self.rt_loop.start()

    # -- readiness -----------------------------------------------------------------------
    def _check_ready(self) -> None:
        need_cmd = max(self.config.wait_for_subscribers, self._commands_needed)
        if (
            self.command_pub.get_subscription_count() >= need_cmd
            and self.state_pub.get_subscription_count() >= self.config.wait_for_state_subscribers
        ):
            self.ready = True
            self._startup_timer.cancel()
            self.drive.start()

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
        # Said, then counted, and counted once the state is taken in (or refused): in real time
        # the loop thread takes states, and a reader of a count then sees what the state did.
        try:
            sample = self.filter.take(msg, self.config)
            if isinstance(sample, str):
                if self._throttle.due('rejected'):
                    self.get_logger().warning(
                        f'ignored {self.state_topic} message: {sample} '
                        f'({self.rejected_states + 1} so far)',
                    )
                self.rejected_states += 1
            else:
                self.drive.on_input(sample)  # valid: the drive takes it (and may step)
        finally:
            self.states_received += 1

    def _take_states(self) -> None:
        """Real-time loop thread: pass the states waiting on the subscription to the node."""
        for data in drain_serialized(self.state_sub, self.config.realtime_input_depth):
            fields = decode_joint_state(data)
            if fields is None:  # not plain little-endian CDR: rclpy's general path
                self._on_state(deserialize_message(data, JointState))
            else:
                self._on_state_fields(fields)

    def state_publishers(self) -> int:
        """Return the number of publishers matched on the state topic."""
        return int(self.state_sub.get_publisher_count())

    # -- stepping ------------------------------------------------------------------------
    def check_stale(self, now_ns: int) -> bool:
        """Publish the safe command and return True if the state is missing or too old."""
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
        self.publish_command(self.config.safe_command)
        return True

    def step(self, t_ns: int, t_s: float, sample: JointSample, dt_s: float) -> None:
        """Step the law at ``t_ns`` (its time ``t_s``) with ``sample``; publish v and the state."""
        if self._pending_config is not None:
            with self._pending_lock:
                pending, self._pending_config = self._pending_config, None
            if pending is not None:
                self.controller.reconfigure(pending)
                self.config = pending
        self.last_step_stamp_ns = t_ns
        try:
            x, out = self._x, self._out
            x[0], x[1] = sample.position, sample.velocity
            v = self.controller.step_into(t_s, x, dt_s, out)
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
        self.publish_command(v)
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
        self.publish_command(self.config.safe_command)

    def publish_command(self, v: float) -> None:
        """Publish the command ``v`` (the safe command if it may not leave the node)."""
        if not publishable(v, self.config.command_limit):  # defence in depth: step checked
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

    def on_stop(self) -> None:
        """On SIGINT/SIGTERM: stop the loop, publish the safe command and wait for its ack."""
        self.stop_loop()
        self.publish_command(self.config.safe_command)
        self.command_pub.wait_for_all_acked(Duration(seconds=FINAL_ACK_TIMEOUT_S))
        self.diagnostics.publish_final(FINAL_ACK_TIMEOUT_S)  # the final counts
        self.get_logger().info('stopped: safe command published')


def main(args: Sequence[str] | None = None) -> int:
    """Run the controller node (``ros2 run adaptive_ctrl controller``)."""
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
