"""
The plant in lockstep: one step per valid command of its one commander, its peers watched.

The plant owns the time: it publishes the state at t_k (and /clock t_k), waits for one valid
command that answers it, integrates one control period and publishes t_{k+1}, so the run is
deterministic. The rules are :class:`~hyst_sim.command_gate.CommandGate` (the commander, told
apart by the publisher GID of the message info; stale commands) and
:class:`~hyst_sim.peer_watch.LockstepWatch` (the peers, republishing the state).
"""

from __future__ import annotations

from collections.abc import Sequence
import time
from typing import Any

from hyst_node_common.throttle import Throttle
from hyst_sim.command_gate import Choice
from hyst_sim.peer_watch import Waiting
from hyst_sim.plant_status import PlantView


class LockstepDrive:
    """What the plant does in lockstep, bound to the plant node ``plant``."""

    def __init__(self, plant: PlantView, throttle: Throttle) -> None:
        """Bind the drive to ``plant``; hot-path lines go through ``throttle``."""
        self._plant = plant
        self._throttle = throttle
        self._gid_warned = False

    def start(self) -> None:
        """Publish t = 0 (the node's peers have matched), then watch the peers."""
        p = self._plant
        p.get_logger().info('lockstep: subscribers matched, publishing t = 0')
        p.watch.waiting = True
        self.publish_new_state()
        p.start_watch(p.config.lockstep_watch_period_s, self.watch)

    def on_input(self, data: Sequence[float], info: dict[str, Any] | None) -> None:
        """Apply a valid command of the commander that answers the current state: one step."""
        p = self._plant
        v = p.judged(data, p.limits.problem(data, p.sim))
        if v is None:
            return
        if not p.watch.waiting:
            if p.finished or p.timeline.done:
                p.commands_after_end += 1
                return
            # A command before t = 0 was published: the controller cannot have seen a state.
            if self._throttle.due('early'):
                p.get_logger().warning('lockstep: command before the first state ignored')
            return
        if not self._from_commander(info):
            return
        if info is not None and not p.gate.answers_state(
            info.get('source_timestamp', 0), p.watch.sent_wall_ns
        ):
            if self._throttle.due('stale'):
                p.get_logger().warning(
                    'lockstep: command published before the state at t = '
                    f'{p.timeline.time_s} s ignored ({p.gate.stale} so far): '
                    'one command per state',
                )
            return
        p.held_command = v
        p.advance(v)
        p.commands_applied += 1
        self.publish_new_state()
        if p.timeline.done:
            p.finish()

    def _from_commander(self, info: dict[str, Any] | None) -> bool:
        """Return True if the command comes from the commander (CommandGate.choose_lockstep)."""
        p = self._plant
        gid = None if info is None else info.get('publisher_gid')
        if gid is None:
            if not self._gid_warned:
                self._gid_warned = True
                p.get_logger().warning(
                    "lockstep: no publisher GID in the message info (not run by run_node's "
                    'executor): commands from any publisher are applied'
                )
            return True
        if gid == p.gate.commander_gid:  # (the gate's field: the hot path, each step)
            return True
        names = p.publishers_by_gid()
        name = names.get(gid, '?')
        previous = p.gate.commander_name
        silent_s = time.monotonic() - p.watch.sent_mono_s
        choice = p.gate.choose_lockstep(gid, name, silent_s, p.config.lockstep_republish_after_s)
        if choice is Choice.REPLACED:
            # The commander has not answered the current state for this long (killed: its
            # endpoints linger in discovery until their lease ends): another takes over.
            p.get_logger().warning(
                f'lockstep: commander {previous} silent for {silent_s:.1f} s at '
                f't = {p.timeline.time_s} s: applying commands from {name} now'
            )
        if choice is not Choice.FOREIGN:
            p.get_logger().info(
                f'lockstep: applying commands from {name} only '
                f'({len(names)} publisher(s) on {p.command_topic})'
            )
            return True
        if self._throttle.due('foreign'):
            p.get_logger().warning(
                f'lockstep: command from {name} ignored: the plant applies commands of '
                f'{p.gate.commander_name or p.config.commander_node} only '
                f'({p.gate.foreign} ignored so far)',
            )
        return False

    def watch(self) -> None:
        """Notice peers that come and go, say so; republish while waiting."""
        p = self._plant
        if not p.started or p.finished:
            return
        subs = p.state_subscribers()
        pubs = p.command_publishers()
        old = p.watch.observe(subs, pubs)
        if old is not None:
            old_subs, old_pubs = old
            p.get_logger().info(
                f'lockstep: {p.state_topic} subscribers {old_subs} -> {subs}, '
                f'{p.command_topic} publishers {old_pubs} -> {pubs}'
            )
            if (
                p.gate.commander_gid is not None
                and p.gate.commander_gid not in p.publishers_by_gid()
            ):
                p.get_logger().warning(
                    f'lockstep: commander {p.gate.commander_name} is gone; waiting at t = '
                    f'{p.timeline.time_s} s for a controller '
                    '(the next one to command is applied)'
                )
                p.gate.drop_commander()
            if subs > old_subs and p.watch.waiting:
                self._republish('a new subscriber matched')
                return
        if not p.watch.waiting:
            return
        now = time.monotonic()
        waited = now - p.watch.published_mono_s
        action = p.watch.action(now)
        why = f'no command for {waited:.1f} s ({pubs} publisher(s) on {p.command_topic})'
        if action is Waiting.REPUBLISH:
            # A peer came or went since the last command: a new controller may have missed the
            # state (volatile QoS), so it goes out again.
            self._republish(why)
        elif action is Waiting.SAY:
            p.get_logger().warning(
                f'lockstep: waiting for the command of t = {p.timeline.time_s} s: {why}'
            )

    def _republish(self, why: str) -> None:
        p = self._plant
        p.get_logger().warning(
            f'lockstep: waiting for the command of t = {p.timeline.time_s} s: {why}; '
            'publishing the current state again'
        )
        p.watch.republish(time.monotonic())
        p.publish_state(p.timeline.time_ns)

    def publish_new_state(self) -> None:
        """Publish the state of a new step (commands must be published after it)."""
        p = self._plant
        p.watch.new_state(time.time_ns(), time.monotonic())
        p.publish_state(p.timeline.time_ns)
