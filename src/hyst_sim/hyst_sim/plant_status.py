"""
The plant's health as diagnostic statuses, from what the node counts (ROS-free).

:func:`plant_statuses` reads a :class:`PlantView` (the plant node is one) and gives two
statuses by diagnostic_updater's conventions (:mod:`hyst_node_common.health`): the simulation
loop and the command input, WARN for what happened since the last report and while the
watchdog commands zero after t = 0.
"""

from __future__ import annotations

from typing import Protocol

from hyst_node_common.health import Counters, Status
from hyst_node_common.loop_monitor import LoopMonitor
from hyst_sim.command_gate import CommandGate
from hyst_sim.config import PlantConfig
from hyst_sim.sim_steps import CatchUp, SimSteps


class PlantView(Protocol):
    """What the plant's statuses read (the plant node has these; counters are cumulative)."""

    config: PlantConfig
    command_topic: str
    finished: bool
    dt_s: float
    timeline: SimSteps  # the steps integrated, the simulated time of the current state
    catchup: CatchUp  # real time: the periods integrated late
    gate: CommandGate  # the commander ('' while unknown), foreign and stale commands, watchdog
    commands_received: int
    commands_applied: int
    rejected_commands: int
    held_command: float
    watchdog_trips_after_start: int  # real time: with a command flowing since t = 0

    @property
    def started(self) -> bool:
        """Return True after t = 0 (real time) or the start (lockstep)."""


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
