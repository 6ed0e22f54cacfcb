"""
The plant in real time: its loop's tick, the commands it takes, the watchdog (ROS-free).

Integration is locked to wall time with the newest valid command. The plant node's loop thread
(:class:`~hyst_node_common.realtime.RealtimeLoop`; SCHED_FIFO and mlockall where permitted)
wakes at absolute CLOCK_MONOTONIC deadlines and calls :meth:`RealtimeDrive.tick`, which drains
the shallow subscription (``realtime_input_depth``) to the newest command: never a backlog.
With ``realtime_thread: false`` an rclpy wall timer calls :meth:`RealtimeDrive.timer_tick` and
the executor delivers the commands.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import threading
import time
from typing import Any

from hyst_node_common.throttle import Throttle
from hyst_sim.plant_status import PlantView

WATCH_PERIOD_S = 0.05  # how often the executor names the command publishers, ends the run


class RealtimeDrive:
    """
    What the plant does in real time, bound to the plant node ``plant``.

    ``take_commands`` (None: the executor delivers them) passes the commands waiting on the
    node's subscription to the node's command callback, from the loop thread.
    """

    def __init__(
        self, plant: PlantView, throttle: Throttle, take_commands: Callable[[], None] | None
    ) -> None:
        """Bind the drive to ``plant``; hot-path lines go through ``throttle``."""
        self._plant = plant
        self._throttle = throttle
        self._take_commands = take_commands
        self._lock = threading.Lock()  # commands may come from the loop or the executor
        self._gid_names: dict[bytes, str] = {}
        self._foreign_said = 0
        self.done = False  # the run's last period integrated; the executor finishes it

    def start(self) -> None:
        """Hold x(0) until the first valid command (the node's peers have matched); tick."""
        p = self._plant
        p.get_logger().info(
            'realtime: holding the initial state x(0) until the first valid command '
            f'(then t = 0), publishing it every {p.dt_s} s'
        )
        # x(0) is published from the loop's first tick on (not before: starting the loop can
        # take a second under load, and a state published before it would start a
        # controller's clock that long before the plant's).
        p.start_watch(WATCH_PERIOD_S, self.watch)
        p.start_ticks(self.tick, self.timer_tick)

    def on_input(self, data: Sequence[float], info: dict[str, Any] | None) -> None:
        """Take one command: from the commander and valid, it is held (the watchdog released)."""
        p = self._plant
        with self._lock:
            reason = p.limits.problem(data, p.sim)
            if info is not None and not p.gate.admit(
                info.get('publisher_gid'),
                int(info.get('source_timestamp', 0)),
                self._gid_names,
                valid=reason is None,
            ):
                return
            v = p.judged(data, reason)
            if v is not None:
                p.held_command = v  # held; a valid command releases the watchdog
                if p.gate.accepted(time.monotonic_ns()):
                    p.get_logger().info('valid command again: watchdog released')

    def watch(self) -> None:
        """
        Executor thread: say who commands and who is ignored; end a finished run.

        The loop only records GIDs (a graph look-up takes milliseconds); names are looked up
        here and the commander's, once known, is kept for the loop.
        """
        p = self._plant
        if self.done and not p.finished:
            p.finish()
            return
        if p.gate.unnamed(self._gid_names):
            self._gid_names = {**self._gid_names, **p.publishers_by_gid()}
        name = p.gate.newly_named(self._gid_names)
        if name is not None:
            p.get_logger().info(
                f'realtime: applying commands from {name} only '
                f'({p.command_publishers()} publisher(s) on {p.command_topic})'
            )
        if p.gate.foreign > self._foreign_said and self._throttle.due('foreign_rt'):
            self._foreign_said = p.gate.foreign
            names = p.gate.foreign_names(self._gid_names)
            if names:
                p.get_logger().warning(
                    f'realtime: commands from {", ".join(names)} ignored: the plant applies '
                    'commands of '
                    f'{p.gate.commander_name or p.config.commander_node or "?"} only '
                    f'({p.gate.foreign} ignored so far)',
                )

    def tick(self, deadline_ns: int, now_mono_ns: int) -> None:
        """
        Real-time loop thread: take the new commands, integrate every period due by now.

        Until the first valid command the plant holds x(0) and publishes it; the tick that
        finds it is t = 0. Then every period due is integrated (:class:`CatchUp`).
        """
        p = self._plant
        if p.finished or self.done:
            return
        if self._take_commands is not None:
            self._take_commands()
        if p.catchup.origin_ns is None:  # not started
            if p.gate.last_command_ns is None:
                p.publish_state(p.now_ns())  # holding x(0)
                return
            # The first valid command: its period [0, dt] is integrated in this tick.
            p.catchup.start(deadline_ns)
            p.get_logger().info(
                f'realtime: first valid command from {p.gate.commander_name or "?"}: t = 0, '
                'integrating'
            )
        due, n = p.catchup.due(now_mono_ns)
        if due <= 0:
            return
        if due > 1 and self._throttle.due('late'):
            p.get_logger().warning(
                f'realtime: {due - 1} period(s) late, integrating {n} now '
                f'({p.catchup.late} late periods so far)',
            )
        for _ in range(n):
            p.catchup.steps += 1
            self._step(now_mono_ns)
            if p.timeline.done:
                break
        p.publish_state(p.now_ns())
        if p.timeline.done:
            self.done = True  # finished by the executor (watch): no waiting here

    def timer_tick(self) -> None:
        """Wall timer (``realtime_thread: false``): what is due, as the loop thread does."""
        now = time.monotonic_ns()
        self.tick(now, now)
        if self.done and self._plant.stop_ticks():
            self._plant.finish()

    def _step(self, now_mono_ns: int) -> None:
        """Integrate one period with the held command, or zero when the watchdog has tripped."""
        p = self._plant
        with self._lock:
            judged = p.gate.tick(now_mono_ns, time.time_ns())
        if judged.tripped:
            if p.catchup.started:
                p.watchdog_trips_after_start += 1
            p.get_logger().warning(
                f'no valid command for {p.config.command_timeout_s} s at t = '
                f'{p.timeline.time_s} s: commanding zero (watchdog)'
            )
        if judged.released is not None:
            p.get_logger().warning(
                f'realtime: commander {judged.released} silent for '
                f'{p.config.realtime_commander_release_s} s: released, the next publisher '
                'to command is applied'
            )
        if judged.timed_out:
            v = 0.0
        else:
            v = p.held_command
            p.commands_applied += 1
        p.advance(v)
