"""
The health of a node as diagnostic statuses, by the conventions of diagnostic_updater (ROS-free).

A node fills :class:`Status` entries from its counters once per diagnostics period; the ROS
adapter (:mod:`hyst_node_common.diagnostics`) publishes them as a
``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics``, which rqt_robot_monitor, the
diagnostic aggregator and Foxglove's diagnostics panel read. As diagnostic_updater does, each
status is named ``<node>: <task>``, carries the hardware id (here the joint), a level (OK,
WARN, ERROR, STALE), a one-line message (the worst finding, or 'OK') and key/value pairs.

:class:`Counters` turns cumulative counters into "since the last report" deltas, so that a
status says WARN for what happened in the last period and recovers by itself when it stops.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Final

OK: Final = 0
WARN: Final = 1
ERROR: Final = 2
STALE: Final = 3
LEVEL_NAMES: Final = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}


@dataclass
class Status:
    """One diagnostic status: name, hardware id, level, message and key/value pairs."""

    name: str
    hardware_id: str
    level: int = OK
    messages: list[str] = field(default_factory=list)
    values: dict[str, str] = field(default_factory=dict)

    def add(self, key: str, value: object) -> None:
        """Add a key/value pair (floats with 6 significant digits, bools as true/false)."""
        if isinstance(value, bool):
            text = 'true' if value else 'false'
        elif isinstance(value, float):
            text = f'{value:.6g}'
        else:
            text = str(value)
        self.values[key] = text

    def add_all(self, values: Mapping[str, object]) -> None:
        """Add each key/value pair of ``values``, in order (as :meth:`add`)."""
        for key, value in values.items():
            self.add(key, value)

    def warn(self, message: str) -> None:
        """Raise the level to WARN (at least) with ``message``."""
        self._raise(WARN, message)

    def error(self, message: str) -> None:
        """Raise the level to ERROR with ``message``."""
        self._raise(ERROR, message)

    def warn_counts(self, counts: Mapping[str, int], messages: Mapping[str, str]) -> None:
        """
        Warn with ``messages[key]`` for each key whose count in ``counts`` is not zero.

        In the order of ``messages``; ``{n}`` in a message is replaced by the count.
        """
        for key, text in messages.items():
            n = counts[key]
            if n:
                self.warn(text.format(n=n))

    def _raise(self, level: int, message: str) -> None:
        if level > self.level:
            self.level = level
            self.messages.insert(0, message)
        else:
            self.messages.append(message)

    @property
    def message(self) -> str:
        """Return the summary line: the findings, worst first, or 'OK'."""
        return '; '.join(self.messages) if self.messages else LEVEL_NAMES[self.level]


class Counters:
    """Deltas of cumulative counters between two reports."""

    def __init__(self) -> None:
        """Start with every counter at zero."""
        self._last: dict[str, int] = {}

    def delta(self, values: Mapping[str, int]) -> dict[str, int]:
        """Return each counter's increase since the previous call, and remember the values."""
        out = {k: int(v) - self._last.get(k, 0) for k, v in values.items()}
        self._last.update({k: int(v) for k, v in values.items()})
        return out
