"""
The plant node as its drives and statuses use it, and its health as diagnostic statuses.

:func:`plant_statuses` gives two statuses by diagnostic_updater's conventions
(:mod:`hyst_node_common.health`): the simulation loop and the command input, WARN for what
happened since the last report and while the watchdog commands zero after t = 0. ROS-free.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from hyst_node_common.health import Counters, Status
from hyst_node_common.loop_monitor import LoopMonitor
from hyst_sim.command_gate import CommandGate, CommandLimits
from hyst_sim.config import PlantConfig
from hyst_sim.peer_watch import LockstepWatch
from hyst_sim.plant import Plant
from hyst_sim.sim_steps import CatchUp, SimSteps


class PlantView(Protocol):
    """The plant node's rules, counters (cumulative) and outputs, as its drives use them."""

    config: PlantConfig
    sim: Plant
    limits: CommandLimits
    gate: CommandGate  # the commander ('' while unknown), foreign and stale commands, watchdog
    watch: LockstepWatch  # lockstep: the state out and the peers
    timeline: SimSteps  # the steps integrated, the simulated time of the current state
    catchup: CatchUp  # real time: the periods integrated late
    state_topic: str
    command_topic: str
    dt_s: float
    held_command: float
    commands_received: int
    commands_applied: int
    commands_after_end: int
    rejected_commands: int
    watchdog_trips_after_start: int  # real time: with a command flowing since t = 0
    finished: bool

    @property
    def started(self) -> bool:
        """Return True after t = 0 (real time) or the start (lockstep)."""

    def get_logger(self) -> Any:
        """Return the node's logger."""

    def now_ns(self) -> int:
        """Return the node clock's time [ns]: the stamp of a state published now."""

    def judged(self, data: Sequence[float], reason: str | None) -> float | None:
        """Return the command value of ``data``, or None (counted, warned) if refused."""

    def advance(self, v: float) -> None:
        """Integrate one period with the hysteresis input ``v``."""

    def publish_state(self, stamp_ns: int) -> None:
        """Publish the state (and, in lockstep, /clock) stamped ``stamp_ns``."""

    def finish(self) -> None:
        """End the run (the last state flushed)."""

    def publishers_by_gid(self) -> dict[bytes, str]:
        """Return publisher GID -> node name of the command topic."""

    def state_subscribers(self) -> int:
        """Return the number of subscribers matched on the state topic."""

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


def plant_statuses(
    plant: PlantView, name: str, health: Counters, monitor: LoopMonitor | None
) -> list[Status]:
    """
    Return the statuses of the plant node ``name``: the simulation loop and the command input.

    ``health`` holds the counts of the last report, for what happened since; ``monitor`` judges
    the loop thread's deadlines (None in lockstep and with ``realtime_thread`` false).
    """
    cfg = plant.config
    d = health.delta(
        {
            'steps': plant.timeline.steps,
            'late': plant.catchup.late,
            'rejected': plant.rejected_commands,
            'foreign': plant.gate.foreign,
            'stale': plant.gate.stale,
        }
    )
    started = plant.started
    sim = Status(f'{name}: simulation loop', cfg.joint_name)
    sim.add_all(
        {
            'mode': cfg.mode,
            'rate_hz': 1.0 / plant.dt_s,
            'sim_time_s': plant.timeline.time_s,
            'steps': plant.timeline.steps,
            'steps_in_period': d['steps'],
            'late_periods': plant.catchup.late,
            'started': started,
        }
    )
    if monitor is not None:
        monitor.add_figures(sim, f'cannot hold {1.0 / plant.dt_s:g} Hz')
    sim.warn_counts(d, {'late': '{n} period(s) integrated late (caught up)'})
    if plant.finished:
        sim.add('finished', True)
    elif not started:
        sim.warn(
            'holding x(0) until the first valid command'
            if cfg.mode == 'realtime'
            else 'waiting for its peers to start'
        )
    cmd = Status(f'{name}: command input', cfg.joint_name)
    cmd.add_all(
        {
            'topic': plant.command_topic,
            'commander': plant.gate.commander_name or '',
            'commands_received': plant.commands_received,
            'commands_applied': plant.commands_applied,
            'rejected_commands': plant.rejected_commands,
            'foreign_commands': plant.gate.foreign,
            'stale_commands': plant.gate.stale,
            'held_command': plant.held_command,
            'watchdog_active': plant.gate.watchdog_active,
            'watchdog_trips': plant.gate.trips,
            'watchdog_trips_after_start': plant.watchdog_trips_after_start,
        }
    )
    if plant.gate.watchdog_active and started:
        cmd.warn(f'watchdog: no valid command for {cfg.command_timeout_s} s, drive 0')
    cmd.warn_counts(
        d,
        {
            'rejected': '{n} command(s) rejected',
            'foreign': '{n} command(s) of another publisher ignored',
        },
    )
    return [sim, cmd]
