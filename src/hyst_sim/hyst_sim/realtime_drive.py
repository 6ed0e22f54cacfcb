"""
The plant in real time: its loop's tick, the commands it takes, the watchdog (ROS-free).

Integration is locked to wall time with the newest valid command. Once the node's peers have
matched, :meth:`RealtimeDrive.start` starts the plant node's loop thread
(:class:`~hyst_node_common.realtime.RealtimeLoop`; SCHED_FIFO and mlockall where permitted),
which wakes at absolute CLOCK_MONOTONIC deadlines and calls :meth:`RealtimeDrive.tick`: it
takes the commands waiting on the node's shallow subscription itself (``realtime_input_depth``,
drained to the newest on every tick: never a backlog), integrates every period due since t = 0
(:class:`~hyst_sim.sim_steps.CatchUp`) and publishes the state, so a late wake-up catches up
(counted in ``late_periods``, logged) instead of slowing physics (``realtime_thread: false``:
an rclpy wall timer calls :meth:`RealtimeDrive.timer_tick`, the executor delivering the
commands). Common start: the plant holds and publishes its initial state x(0) until the first
valid command; that tick is t = 0, from which it integrates. Watchdog: the last command is
held for ``command_timeout_s``, then the drive is commanded zero until a valid command arrives
again; a commander silent for ``realtime_commander_release_s`` is released
(:class:`~hyst_sim.command_gate.CommandGate`). :meth:`RealtimeDrive.watch`, on the executor
thread, names the commander and the ignored publishers (the loop only records their GIDs: a
graph look-up takes milliseconds) and ends a finished run. ``hyst_sim.plant_node`` binds it,
as the :class:`~hyst_node_common.drive.Drive` of its realtime mode.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import threading
import time
from typing import Any, Protocol

from hyst_node_common.throttle import Throttle
from hyst_sim.command_gate import CommandGate, CommandLimits
from hyst_sim.config import PlantConfig
from hyst_sim.plant import Plant
from hyst_sim.sim_steps import CatchUp, SimSteps

WATCH_PERIOD_S = 0.05  # how often the executor names the command publishers, ends the run


class RealtimePlant(Protocol):
    """The plant node as the real-time drive uses it: its rules, counters and outputs."""

    config: PlantConfig
    sim: Plant
    limits: CommandLimits
    gate: CommandGate
    catchup: CatchUp
    timeline: SimSteps
    command_topic: str
    dt_s: float
    held_command: float
    commands_applied: int
    watchdog_trips_after_start: int
    finished: bool

    def get_logger(self) -> Any:
        """Return the node's logger."""

    def now_ns(self) -> int:
        """Return the node clock's time [ns]: the stamp of a state published now."""

    def judged(self, data: Sequence[float], reason: str | None) -> float | None:
        """Return the command value of ``data``, or None (counted, warned) if refused."""

    def advance(self, v: float) -> None:
        """Integrate one period with the hysteresis input ``v``."""

    def publish_state(self, stamp_ns: int) -> None:
        """Publish the state stamped ``stamp_ns``."""

    def finish(self) -> None:
        """End the run (the last state flushed)."""

    def publishers_by_gid(self) -> dict[bytes, str]:
        """Return publisher GID -> node name of the command topic."""

    def command_publishers(self) -> int:
        """Return the number of publishers matched on the command topic."""

    def start_watch(self, period_s: float, watch: Callable[[], None]) -> None:
        """Call ``watch`` every ``period_s`` of steady time, on the executor thread."""

    def start_ticks(
        self, loop_tick: Callable[[int, int], None], timer_tick: Callable[[], None]
    ) -> None:
        """Start the loop thread on ``loop_tick`` (``realtime_thread``), else a wall timer."""

    def stop_ticks(self) -> bool:
        """Cancel the wall timer of ``start_ticks``; return False if none was running."""


class RealtimeDrive:
    """
    What the plant does in real time, bound to the plant node ``plant``.

    ``take_commands`` (None: the executor delivers them) passes the commands waiting on the
    node's subscription to the node's command callback, from the loop thread.
    """

    def __init__(
        self,
        plant: RealtimePlant,
        throttle: Throttle,
        take_commands: Callable[[], None] | None,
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
            # Who sent it: another publisher's commands are foreign, whatever their values
            # (not counted as rejected); only a valid command chooses the commander.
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
