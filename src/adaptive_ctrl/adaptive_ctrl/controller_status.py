"""
The controller's health as diagnostic statuses, from what the node counts (ROS-free).

WARN for what happened since the last report (deadlines missed over the 1 % limit, saturated
steps, resets, rejected or late states) and for a stale state or a silent lockstep plant;
ERROR when control stopped after repeated resets.
"""

from __future__ import annotations

from typing import Protocol

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.supervisor import Freshness, JointSample, ResetGuard, Silence
from hyst_node_common.health import Counters, Status
from hyst_node_common.loop_monitor import LoopMonitor


class ControllerView(Protocol):
    """What the controller's statuses read (the controller node has these; counts cumulative)."""

    config: ControllerConfig
    state_topic: str
    latest: JointSample | None  # the newest valid state
    commands_published: int
    saturated_steps: int
    resets: ResetGuard  # the adaptive-state resets, control stopped after too many
    states_received: int
    rejected_states: int
    late_states: int
    freshness: Freshness  # stale input and how often it became stale
    silence: Silence  # lockstep: a silent plant


def controller_statuses(
    ctrl: ControllerView, name: str, health: Counters, monitor: LoopMonitor | None
) -> list[Status]:
    """
    Return the statuses of the controller node ``name``: the control loop and the state input.

    What happened is counted since the report before (``health``); the deadlines are those of
    the loop thread's ``monitor``, if the controller runs one.
    """
    cfg = ctrl.config
    d = health.delta(
        {
            'steps': ctrl.commands_published,
            'saturated': ctrl.saturated_steps,
            'resets': ctrl.resets.resets,
            'received': ctrl.states_received,
            'rejected': ctrl.rejected_states,
            'late': ctrl.late_states,
            'missed': monitor.total_missed if monitor is not None else 0,
        }
    )
    control = Status(f'{name}: control loop', cfg.joint_name)
    control.add_all(
        {
            'time_source': cfg.time_source,
            'rate_hz': cfg.control_rate_hz,
            'method': cfg.method,
            'commands_published': ctrl.commands_published,
            'commands_in_period': d['steps'],
            'saturated_steps': ctrl.saturated_steps,
            'controller_resets': ctrl.resets.resets,
            'control_stopped': ctrl.resets.stopped,
        }
    )
    if monitor is not None:
        overloaded = (
            f'cannot hold {cfg.control_rate_hz:g} Hz (over {100 * monitor.miss_fraction:g} % '
            'of the deadlines missed)'
        )
        monitor.add_figures(control, overloaded, d['missed'])
    if ctrl.resets.stopped:
        control.error('control stopped after repeated resets: safe command')
    control.warn_counts(
        d,
        {
            'resets': '{n} adaptive-state reset(s)',
            'saturated': 'command saturated in {n} step(s) (command_limit)',
        },
    )
    state = Status(f'{name}: joint state input', cfg.joint_name)
    state.add_all(
        {
            'topic': ctrl.state_topic,
            'states_received': ctrl.states_received,
            'states_in_period': d['received'],
            'rejected_states': ctrl.rejected_states,
            'late_states': ctrl.late_states,
            'stale': ctrl.freshness.stale,
            'stale_events': ctrl.freshness.events,
        }
    )
    if ctrl.latest is None:
        state.warn('no valid joint state yet')
    if ctrl.freshness.stale:
        state.warn(f'state stale: safe command {cfg.safe_command} published')
    if ctrl.silence.silent:
        state.warn('lockstep: no new state (plant stopped, finished or killed)')
    state.warn_counts(
        d,
        {
            'rejected': '{n} state(s) rejected',
            'late': '{n} state(s) late on arrival (not used)',
        },
    )
    return [control, state]
