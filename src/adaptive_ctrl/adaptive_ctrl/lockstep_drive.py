"""
The controller in lockstep: one step per new joint-state stamp, on sim time (ROS-free).

The node's sim time, the law's time, is set from the stamps of the joint states it takes (no
``/clock`` subscription of its own): each new stamp t_k moves the clock to t_k
(:meth:`LockstepDrive.on_input`) and the sim-time timer steps the law once at t_k
(:meth:`LockstepDrive.tick`). A new stamp that does not make the timer due (the first one, one
after time went back, or one less than a period after the last) is stepped from the state
callback, and the state waiting when the node becomes ready from :meth:`LockstepDrive.start`:
exactly one step per new stamp, whatever order clock and state messages arrive in. A stamp
earlier than the last step's (a restarted plant) resets the controller.

Sim time stops with the plant, so its silence is judged on wall time (:meth:`LockstepDrive.watch`,
:class:`~adaptive_ctrl.supervisor.Silence`): said once, and nothing is commanded meanwhile (a
command sent into the silence could be taken as the answer to a state still on its way).
"""

from __future__ import annotations

from collections.abc import Callable
import time
from typing import Any, Protocol

from adaptive_ctrl.supervisor import JointSample, Silence
from adaptive_ctrl.timed_drives import DrivenController
from hyst_node_common.timeconv import ns_to_s


class SimClock(Protocol):
    """The node's ROS clock with sim time, which the drive moves (an rclpy ``ROSClock``)."""

    def now(self) -> Any:
        """Return the clock's time (``.nanoseconds``)."""

    def set_ros_time_override(self, time: Any) -> None:
        """Move sim time to ``time``."""


class Due(Protocol):
    """The node's sim-time control timer (an rclpy ``Timer``)."""

    def is_ready(self) -> bool:
        """Return True if the timer is due at the clock's current time."""


class LockstepController(DrivenController, Protocol):
    """The controller node as the lockstep drive uses it."""

    silence: Silence
    state_topic: str

    @property
    def timer(self) -> Due | None:
        """Return the sim-time timer that calls :meth:`LockstepDrive.tick`."""

    def state_publishers(self) -> int:
        """Return the number of publishers matched on the state topic."""


class LockstepDrive:
    """
    What the controller does in lockstep, bound to the controller node ``ctrl``.

    ``clock`` is the node's sim-time clock; ``ros_time(nanoseconds=...)`` makes the time it is
    moved to (rclpy's ``Time`` on ROS time).
    """

    def __init__(
        self, ctrl: LockstepController, clock: SimClock, ros_time: Callable[..., Any]
    ) -> None:
        """Bind the drive to ``ctrl`` and its sim-time ``clock``."""
        self._ctrl = ctrl
        self._clock = clock
        self._ros_time = ros_time

    def start(self) -> None:
        """Step the state waiting, if any (the node is ready: its subscribers matched)."""
        self._try_step()

    def on_input(self, sample: JointSample) -> None:
        """Take a valid state: move sim time to its stamp; step unless the timer is due."""
        p = self._ctrl
        last = p.last_step_stamp_ns
        if last is not None and sample.stamp_ns < last:
            p.get_logger().warning(
                f'state time went back from {ns_to_s(last)} s to {ns_to_s(sample.stamp_ns)} s '
                '(plant restarted?): controller reset'
            )
            p.controller.reset()
            p.last_step_stamp_ns = None
        if p.silence.heard(time.monotonic()):
            p.get_logger().info(
                f'lockstep: state again (t = {ns_to_s(sample.stamp_ns)} s): control resumed'
            )
        clock = self._clock
        if sample.stamp_ns != clock.now().nanoseconds:
            clock.set_ros_time_override(self._ros_time(nanoseconds=sample.stamp_ns))
        p.latest = JointSample(sample.stamp_ns, sample.stamp_ns, sample.position, sample.velocity)
        timer = p.timer
        if timer is None or not timer.is_ready():
            self._try_step()

    def tick(self) -> None:
        """Sim-time timer: judge the state's age, then step the new stamp (if not yet)."""
        if self._ctrl.latest is not None:  # else nothing to control yet: sim time not started
            self._ctrl.check_stale(self._clock.now().nanoseconds)
        self._try_step()

    def _try_step(self) -> None:
        """Step once at the newest state's stamp, if it is new (the safe command if stopped)."""
        p = self._ctrl
        latest = p.latest
        if not p.ready or latest is None:
            return
        if p.last_step_stamp_ns is not None and latest.stamp_ns <= p.last_step_stamp_ns:
            return
        if p.resets.stopped:
            p.last_step_stamp_ns = latest.stamp_ns
            p.publish_command(p.config.safe_command)
            return
        # Sim time starts at 0: the law's time is the stamp.
        p.step(latest.stamp_ns, ns_to_s(latest.stamp_ns), latest, p.dt_s)

    def watch(self) -> None:
        """Steady timer: say once when no state came for ``lockstep_state_timeout_s``."""
        p = self._ctrl
        if not p.ready or p.latest is None:
            return  # not started (waiting for its subscribers)
        silent_s = p.silence.check(time.monotonic())
        if silent_s is None:
            return  # not long enough, or said already
        step = p.last_step_stamp_ns
        after = 'no step yet' if step is None else f'the command of t = {ns_to_s(step)} s'
        p.get_logger().warning(
            f'lockstep: no new state for {silent_s:.1f} s of wall time after {after} '
            f'(lockstep_state_timeout_s {p.config.lockstep_state_timeout_s}): the plant '
            'stopped, finished or was killed, or the command has not reached it '
            f'({p.state_publishers()} publisher(s) still matched on '
            f'{p.state_topic}); commanding nothing until a new state'
        )
