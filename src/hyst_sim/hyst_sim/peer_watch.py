"""
The plant's peers: what it waits for before t = 0, and what it does while it waits (ROS-free).

The plant node counts its matched peers from the graph (subscribers of the state and the
clock, publishers of commands) and hands the counts here.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum

from hyst_sim.config import PlantConfig


@dataclass(frozen=True)
class StartNeeds:
    """The matched peers the plant waits for before t = 0."""

    state_subscribers: int
    clock_subscribers: int
    command_publishers: int

    @classmethod
    def of(cls, cfg: PlantConfig) -> StartNeeds:
        """Return the needs of ``cfg`` (lockstep: the state must reach a controller)."""
        if cfg.mode != 'lockstep':
            return cls(cfg.wait_for_subscribers, 0, 0)
        return cls(max(cfg.wait_for_subscribers, 1), cfg.wait_for_clock_subscribers, 1)

    def met(self, state_subscribers: int, clock_subscribers: int, command_publishers: int) -> bool:
        """Return True when every count reaches its need."""
        return (
            state_subscribers >= self.state_subscribers
            and clock_subscribers >= self.clock_subscribers
            and command_publishers >= self.command_publishers
        )

    def shortfall(self, counts: tuple[int, int, int], topics: tuple[str, str, str]) -> str:
        """
        Return what the plant waits for, given ``counts`` matched on ``topics``.

        Both are (state subscribers, clock subscribers, command publishers); the clock and the
        commands are named only where they are needed (lockstep).
        """
        (state, clock, commands), (state_topic, clock_topic, command_topic) = counts, topics
        parts = [
            f'{state_topic} has {state} of {self.state_subscribers} subscriber(s) '
            '(wait_for_subscribers)'
        ]
        if self.command_publishers:
            parts.append(
                f'{clock_topic} has {clock} of {self.clock_subscribers} '
                '(wait_for_clock_subscribers)'
            )
            parts.append(f'{command_topic} has {commands} of 1 publisher (a controller)')
        return '; '.join(parts)


@dataclass
class StartWait:
    """Before t = 0: the needs, and one report of what is missing after a while."""

    needs: StartNeeds
    patience_s: float
    since_s: float  # monotonic time the wait began
    said: bool = False

    @classmethod
    def of(cls, cfg: PlantConfig, since_s: float) -> StartWait:
        """Return the wait of the plant configuration ``cfg``, begun at ``since_s``."""
        return cls(StartNeeds.of(cfg), cfg.lockstep_republish_after_s, since_s)

    def report(
        self, now_s: float, counts: tuple[int, int, int], topics: tuple[str, str, str]
    ) -> str | None:
        """Return once, ``patience_s`` after the start, what is still missing; else None."""
        waited = now_s - self.since_s
        if self.said or waited < self.patience_s:
            return None
        self.said = True
        return (
            f'not started after {waited:.1f} s, waiting for its peers: '
            f'{self.needs.shortfall(counts, topics)}'
        )


class Waiting(enum.Enum):
    """What a plant that waits for a command does now."""

    NOTHING = 'nothing (not waited long enough, or said already)'
    REPUBLISH = 'publish the current state again (a peer came or went)'
    SAY = 'say that it waits (once per state)'


@dataclass
class LockstepWatch:
    """Lockstep: the state out, the wait for its command, and the peers meanwhile."""

    patience_s: float
    waiting: bool = False  # a state is out and its command not applied yet
    sent_wall_ns: int = 0  # the current state went out (wall clock, as publishers stamp)
    sent_mono_s: float = 0.0  # the same on the monotonic clock (the commander's silence)
    published_mono_s: float = 0.0  # the last publish of the state, republished ones too
    republished: int = 0
    counts: tuple[int, int] = (0, 0)  # (state subscribers, command publishers)
    changed: bool = False  # a peer came or went since the state went out
    said: bool = False  # said that it waits for the current state's command

    def new_state(self, wall_ns: int, mono_s: float) -> None:
        """Record that a new state went out at ``wall_ns`` / ``mono_s``: its command is awaited."""
        self.sent_wall_ns = wall_ns
        self.sent_mono_s = self.published_mono_s = mono_s
        self.changed = self.said = False

    def republish(self, mono_s: float) -> None:
        """Record that the current state goes out again at ``mono_s`` (counted)."""
        self.republished += 1
        self.published_mono_s = mono_s

    def observe(self, state_subscribers: int, command_publishers: int) -> tuple[int, int] | None:
        """Record the counts; return the previous ones if they changed, else None."""
        counts = (state_subscribers, command_publishers)
        if counts == self.counts:
            return None
        old, self.counts = self.counts, counts
        self.changed = True
        return old

    def action(self, now_mono_s: float) -> Waiting:
        """
        Return what to do at ``now_mono_s`` while the current state's command is awaited.

        After ``patience_s``: publish the state again if a peer came or went since it went out
        (a restarted controller may have missed it), else say once that the plant waits.
        """
        if now_mono_s - self.published_mono_s < self.patience_s:
            return Waiting.NOTHING
        if self.changed:
            return Waiting.REPUBLISH
        if self.said:
            return Waiting.NOTHING
        self.said = True
        return Waiting.SAY
