"""
The plant's command rules: validation, one commander, stale commands, the watchdog (ROS-free).

The plant node binds a :class:`CommandGate` and :class:`CommandLimits` to its command
subscription and loop and keeps the ROS wiring (GIDs and node names from the graph, messages,
logs). Times are explicit: monotonic ns for silence and the loop, the publishers' wall-clock
source stamps for staleness.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import enum
import math
from typing import Protocol

from hyst_node_common.timeconv import s_to_ns
from hyst_sim.config import PlantConfig
from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.models.backlash import backlash_map


class HysteresisState(Protocol):
    """The hysteresis input and output a command starts from (the plant simulator)."""

    @property
    def u(self) -> float:
        """Return the output applied now."""

    @property
    def v(self) -> float:
        """Return the input applied now."""


@dataclass(frozen=True)
class CommandLimits:
    """The commands a plant accepts: one finite v within both limits."""

    command_limit: float
    torque_limit_n_m: float
    hysteresis: HysteresisParams

    @classmethod
    def of(cls, cfg: PlantConfig) -> CommandLimits:
        """Return the limits of the plant configuration ``cfg``."""
        return cls(cfg.command_limit, cfg.torque_limit_n_m, cfg.hysteresis_params())

    def problem(self, data: Sequence[float], now: HysteresisState) -> str | None:
        """Return why the command ``data`` is not acceptable from the state ``now``, or None."""
        if len(data) != 1:
            return f'expected 1 value (one joint), got {len(data)}'
        if not math.isfinite(data[0]):
            return f'non-finite value {data[0]!r}'
        if abs(data[0]) > self.command_limit:
            return f'|v| = {abs(data[0])!r} above command_limit {self.command_limit}'
        u = backlash_map(self.hysteresis, now.u, now.v, float(data[0]))
        if not (math.isfinite(u) and abs(u) <= self.torque_limit_n_m):
            return (
                f'v = {data[0]!r} would give torque u = {u!r}, above '
                f'torque_limit_n_m {self.torque_limit_n_m}'
            )
        return None


class Choice(enum.Enum):
    """Lockstep: what a command's publisher is to the plant."""

    COMMANDER = 'the commander'
    CHOSEN = 'chosen as the commander now'
    REPLACED = 'the commander now, in place of a silent one'
    FOREIGN = 'another publisher (ignored, counted)'


@dataclass
class GateTick:
    """What one period of the loop found: drive zero, just tripped, a commander released."""

    timed_out: bool
    tripped: bool = False
    released: str | None = None


@dataclass
class CommandGate:
    """
    The commander choice, the watchdog and the release of a silent commander.

    Commands of other publishers are foreign: counted, never applied, not rejected. An invalid
    command chooses no one, so a publisher of bad commands cannot hold the arm against the
    controller. Watchdog (real time): no valid command for ``timeout_ns`` commands zero until
    one comes again; a commander silent for ``release_ns`` (longer) is released, so the next
    publisher to command takes over (a restarted controller).
    """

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
    announced: bytes | None = None  # the commander whose name was said

    @classmethod
    def of(cls, cfg: PlantConfig) -> CommandGate:
        """Return the gate of the plant configuration ``cfg`` (no commander yet)."""
        return cls(
            s_to_ns(cfg.command_timeout_s),
            s_to_ns(cfg.realtime_commander_release_s),
            cfg.commander_node,
        )

    def admit(
        self,
        gid: bytes | None,
        source_wall_ns: int,
        names: Mapping[bytes, str],
        valid: bool = True,
    ) -> bool:
        """
        Real time: return True if a command of publisher ``gid`` is to be judged.

        It is the commander's, or chooses its publisher: the first of a valid command, or the
        one named ``wanted``. ``names`` maps the GIDs known from the graph to node names; a
        publisher not named yet while ``wanted`` is set is neither chosen nor counted. Without
        a commander an invalid command is judged (rejected) without choosing anyone. One
        published before the last release (a killed controller's, delivered late) is stale.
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
            if valid:
                self.commander_gid, self.commander_name = gid, name
                self.foreign_gids.discard(gid)
            return True
        self.foreign += 1
        self.foreign_gids.add(gid)
        return False

    def choose_lockstep(self, gid: bytes, name: str, silent_s: float, patience_s: float) -> Choice:
        """
        Lockstep: return what publisher ``gid`` (node ``name``) is; choose it if it may command.

        The first publisher to command (the one named ``wanted``, if set) is chosen; while the
        plant waits, a commander that has not answered the current state for ``patience_s``
        (``silent_s`` so far) is replaced by the next one to command.
        """
        if gid == self.commander_gid:
            return Choice.COMMANDER
        if (not self.wanted or name == self.wanted) and (
            self.commander_gid is None or silent_s >= patience_s
        ):
            replaced = self.commander_gid is not None
            self.commander_gid, self.commander_name = gid, name
            return Choice.REPLACED if replaced else Choice.CHOSEN
        self.foreign += 1
        return Choice.FOREIGN

    def unnamed(self, names: Mapping[bytes, str]) -> bool:
        """Return True if the commander or a foreign publisher has no name in ``names`` yet."""
        known = (self.commander_gid, *self.foreign_gids)
        return any(g is not None and g not in names for g in known)

    def newly_named(self, names: Mapping[bytes, str]) -> str | None:
        """
        Return the commander's name the first time ``names`` knows it (then kept), else None.

        Real time: the loop records GIDs only, the names come from the graph later.
        """
        gid = self.commander_gid
        if gid is None or gid == self.announced or gid not in names:
            return None
        self.announced = gid
        self.commander_name = names[gid]
        return self.commander_name

    def foreign_names(self, names: Mapping[bytes, str]) -> list[str]:
        """
        Return the sorted names of the foreign publishers ('?' if unknown), to report them.

        The named ones are forgotten (reported once; a publisher that commands again is added
        again), the unknown ones kept until their names are known.
        """
        out = sorted(names.get(g, '?') for g in self.foreign_gids if g != self.commander_gid)
        self.foreign_gids = {g for g in self.foreign_gids if g not in names}
        return out

    def drop_commander(self) -> None:
        """Forget the commander (gone from the graph): the next publisher to command is chosen."""
        self.commander_gid, self.commander_name = None, ''

    def answers_state(self, source_wall_ns: int, state_sent_wall_ns: int) -> bool:
        """
        Lockstep: return True if a command was published after the current state went out.

        One published before it (a burst, a duplicate) answers an older state: it is stale,
        counted, and not applied; at most one command is applied per published state.
        """
        if source_wall_ns < state_sent_wall_ns:
            self.stale += 1
            return False
        return True

    def accepted(self, now_ns: int) -> bool:
        """Record a valid command of the commander at ``now_ns``; True if it ends a watchdog."""
        self.last_command_ns = now_ns
        ended, self.watchdog_active = self.watchdog_active, False
        return ended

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
            self.commander_gid, self.commander_name, self.announced = None, '', None
            self.released_at_wall_ns = wall_ns
        return out
