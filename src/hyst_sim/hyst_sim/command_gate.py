"""
Which commands a real-time plant applies, and when its watchdog zeroes the drive (ROS-free).

The plant node binds a :class:`CommandGate` to its command subscription and its loop, as
ros2/demos' pendulum_control keeps motor logic out of the node: the gate holds the rules,
the node the ROS wiring (GIDs and node names from the graph, log lines).

- One commander: the first publisher (GID) of a command, or the one named ``wanted``; the
  others' commands are foreign (counted, never validated or applied).
- Watchdog: no valid command for ``timeout_ns`` commands zero until one comes again.
- Release: a commander silent for ``release_ns`` (longer than the watchdog) is released, so the
  next publisher to command takes over (a restarted controller); commands published before the
  release (a killed controller's last ones, delivered late) are stale.

Times are explicit: monotonic ns for silence, the publishers' wall-clock source stamps for
staleness.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field


@dataclass
class GateTick:
    """What one period of the loop found: drive zero, just tripped, a commander released."""

    timed_out: bool
    tripped: bool = False
    released: str | None = None


@dataclass
class CommandGate:
    """The commander choice, the watchdog and the release of a silent commander."""

    timeout_ns: int
    release_ns: int
    wanted: str = ''
    commander_gid: bytes | None = None
    commander_name: str = ''
    last_command_ns: int | None = None
    released_at_wall_ns: int = 0
    watchdog_active: bool = False
    trips: int = 0
    foreign: int = 0
    stale: int = 0
    foreign_gids: set[bytes] = field(default_factory=set)

    def admit(self, gid: bytes | None, source_wall_ns: int, names: Mapping[bytes, str]) -> bool:
        """
        Return True if a command of publisher ``gid`` is the commander's (chosen on first use).

        ``names`` maps the GIDs known from the graph to node names; a publisher whose name is
        not known yet while ``wanted`` is set is neither chosen nor counted.
        """
        if gid is None or gid == self.commander_gid:
            return True
        if source_wall_ns < self.released_at_wall_ns:
            self.stale += 1
            return False
        name = names.get(gid, '')
        if self.wanted and not name:
            self.foreign_gids.add(gid)
            return False
        if self.commander_gid is None and (not self.wanted or name == self.wanted):
            self.commander_gid, self.commander_name = gid, name
            self.foreign_gids.discard(gid)
            return True
        self.foreign += 1
        self.foreign_gids.add(gid)
        return False

    def accepted(self, now_ns: int) -> bool:
        """Record a valid command of the commander at ``now_ns``; True if it ends a watchdog."""
        self.last_command_ns = now_ns
        if self.watchdog_active:
            self.watchdog_active = False
            return True
        return False

    def tick(self, now_ns: int, wall_ns: int) -> GateTick:
        """Judge one period at ``now_ns`` (monotonic); ``wall_ns`` stamps a release."""
        last = self.last_command_ns
        out = GateTick(timed_out=last is None or now_ns - last > self.timeout_ns)
        if out.timed_out and not self.watchdog_active:
            self.watchdog_active = True
            self.trips += 1
            out.tripped = True
        if self.commander_gid is not None and last is not None and now_ns - last > self.release_ns:
            out.released = self.commander_name or '?'
            self.commander_gid, self.commander_name = None, ''
            self.released_at_wall_ns = wall_ns
        return out


def periods_due(
    now_ns: int, origin_ns: int, period_ns: int, done: int, max_catchup: int
) -> tuple[int, int]:
    """
    Return (periods due since t = 0 at ``origin_ns`` and not yet integrated, how many now).

    A late tick integrates what it missed, at most ``max_catchup`` at once (the rest on the
    next ticks): physics stays locked to the clock and never slows silently.
    """
    due = (now_ns - origin_ns) // period_ns - done
    return due, max(0, min(due, max_catchup))
