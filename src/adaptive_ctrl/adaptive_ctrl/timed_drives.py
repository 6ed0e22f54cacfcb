"""
The controller on a clock of its own: the real-time loop and a ROS timer (ROS-free).

- ``time_source: realtime`` (:class:`RealtimeDrive`, wall time): a loop thread
  (:class:`~hyst_node_common.realtime.RealtimeLoop`, ``realtime_thread``) on absolute monotonic
  deadlines takes the states waiting on the node's shallow subscription itself
  (``realtime_input_depth``: drained to the newest) and steps with the newest valid state
  (``realtime_thread: false``: an rclpy wall timer calls :meth:`RealtimeDrive.tick`). Its
  deadlines are judged over the control phase only (statistics restart at the first step).
- ``time_source: ros_timer`` (:class:`RosTimerDrive`): a ROS timer on the node clock (with
  ``use_sim_time`` the ``/clock`` of Gazebo or of ``ros2 bag play --clock``) steps with the true
  elapsed time since the last step; a clock that went back resets the controller.

The law's time is the time since the first step. A state is judged on arrival
(:meth:`TimedDrive.on_input`): with ``state_age_from: stamp`` (the default, as ros2_control
judges commands; the hosts' clocks must be synchronized) one older than ``state_timeout_s``, or
stamped more than that ahead of this node's clock, is not used, counted in ``late_states`` and
reported (throttled); with ``state_age_from: receipt`` the age is the time since it arrived.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.controller import Controller
from adaptive_ctrl.supervisor import Freshness, JointSample, late_by, ResetGuard
from hyst_node_common.throttle import Throttle
from hyst_node_common.timeconv import ns_to_s


class LoopStats(Protocol):
    """The node's real-time loop (a :class:`~hyst_node_common.realtime.RealtimeLoop`)."""

    def reset_stats(self) -> None:
        """Restart the period statistics."""


class DrivenController(Protocol):
    """The controller node as a drive uses it: its law, rules, counters, outputs."""

    config: ControllerConfig
    controller: Controller
    latest: JointSample | None
    last_step_stamp_ns: int | None
    ready: bool
    resets: ResetGuard
    dt_s: float

    def get_logger(self) -> Any:
        """Return the node's logger."""

    def check_stale(self, now_ns: int) -> bool:
        """Publish the safe command and return True if the state is missing or too old."""

    def step(self, t_ns: int, t_s: float, sample: JointSample, dt_s: float) -> None:
        """Step the law once at ``t_ns`` (law time ``t_s``) with ``sample``; publish."""

    def publish_command(self, v: float) -> None:
        """Publish the command ``v`` (the safe command if it may not leave the node)."""


class TimedController(DrivenController, Protocol):
    """The controller node as the timed drives use it."""

    freshness: Freshness
    late_states: int

    @property
    def rt_loop(self) -> LoopStats | None:
        """Return the node's loop thread (None: none, or stopped)."""

    def get_clock(self) -> Any:
        """Return the node's clock (``.now().nanoseconds``: the ROS time)."""


class TimedDrive:
    """What both timed drives do: take a state unless late; the time origin of the law."""

    def __init__(self, ctrl: TimedController, throttle: Throttle) -> None:
        """Bind the drive to ``ctrl``; hot-path lines go through ``throttle``."""
        self._ctrl = ctrl
        self._throttle = throttle
        self.origin_ns: int | None = None  # ROS time of the first step (the law's t = 0)

    def start(self) -> None:
        """Do nothing: the node is ready (its subscribers matched), and its next tick steps."""

    def on_input(self, sample: JointSample) -> None:
        """Take a valid state as the newest, unless it is late on arrival (counted, said)."""
        p = self._ctrl
        now_ns = p.get_clock().now().nanoseconds
        age_ns = (
            late_by(now_ns, sample.stamp_ns, p.config.state_timeout_ns)
            if p.freshness.from_stamp
            else None
        )
        if age_ns is not None:
            p.late_states += 1
            if self._throttle.due('late'):
                p.get_logger().warning(
                    f'state stamped {ns_to_s(sample.stamp_ns):.6f} s is {ns_to_s(age_ns):+.3f} s '
                    f'old on arrival (beyond state_timeout_s = {p.config.state_timeout_s}): '
                    f'not used ({p.late_states} late so far; held up on the way, or clocks '
                    'not synchronized, see state_age_from)',
                )
            return
        p.latest = JointSample(sample.stamp_ns, now_ns, sample.position, sample.velocity)

    def due(self) -> tuple[int, JointSample] | None:
        """
        Return the ROS time and the newest state if a step is due, else None.

        Once control has stopped, publish the safe command instead.
        """
        p = self._ctrl
        now_ns: int = p.get_clock().now().nanoseconds
        if not p.ready or p.check_stale(now_ns) or p.latest is None:
            return None
        if p.resets.stopped:
            p.publish_command(p.config.safe_command)
            return None
        return now_ns, p.latest

    def tick(self) -> None:
        """One control period (timer or loop tick), with the newest valid state if one is due."""
        due = self.due()
        if due is not None:
            self._step(*due)

    def _step(self, now_ns: int, latest: JointSample) -> None:
        raise NotImplementedError


class RealtimeDrive(TimedDrive):
    """
    What the controller does in real time, bound to the controller node ``ctrl``.

    ``take_states`` (None: the executor delivers them) passes the states waiting on the node's
    subscription to the node's state callback, from the loop thread.
    """

    def __init__(
        self,
        ctrl: TimedController,
        throttle: Throttle,
        take_states: Callable[[], None] | None,
    ) -> None:
        """Bind the drive to ``ctrl``; hot-path lines go through ``throttle``."""
        super().__init__(ctrl, throttle)
        self._take_states = take_states

    def loop_tick(self, deadline_ns: int, now_ns: int) -> None:
        """Real-time loop thread: take the new states, then one control period."""
        if self._take_states is not None:
            self._take_states()
        self.tick()

    def _step(self, now_ns: int, latest: JointSample) -> None:
        """Step at the current ROS time ``now_ns``."""
        p = self._ctrl
        if self.origin_ns is None:
            if p.rt_loop is not None:
                p.rt_loop.reset_stats()  # period statistics of the control phase only
            self.origin_ns = now_ns  # the run starts at the first step
        p.step(now_ns, ns_to_s(now_ns - self.origin_ns), latest, p.dt_s)


class RosTimerDrive(TimedDrive):
    """What the controller does on a ROS timer (Gazebo, bag play), bound to the node ``ctrl``."""

    def _step(self, now_ns: int, latest: JointSample) -> None:
        """Step with the true elapsed time since the last step."""
        p = self._ctrl
        dt_s = p.dt_s
        last = p.last_step_stamp_ns
        if last is not None:
            if now_ns < last:
                p.get_logger().warning(
                    f'clock went back from {ns_to_s(last)} s to {ns_to_s(now_ns)} s (a '
                    'simulator reset, a bag replayed again): controller reset'
                )
                p.controller.reset()
                p.last_step_stamp_ns = self.origin_ns = None
            elif now_ns == last:
                return  # the timer fired twice at one time (a clock that stands still)
            else:
                dt_s = ns_to_s(now_ns - last)  # the true elapsed time, not the nominal period
        if self.origin_ns is None:
            self.origin_ns = now_ns  # the run starts at the first step
        p.step(now_ns, ns_to_s(now_ns - self.origin_ns), latest, dt_s)
