"""
What the recorder records and what it counts, apart from its ROS wiring (no ROS imports).

:func:`plan_topics` turns the ``topics`` and ``best_effort_topics`` entries into the topics to
record (names resolved by the node, type if given, reliability); :class:`Tally` keeps the
counts the node reports: received and written per topic, the global receive order and the
messages lost before recording (gaps in the publishers' sequence numbers, exact for one
publisher per topic); :func:`publish_time_ns` is the publish time a message is written with.
``hyst_lab.ros.recorder_node`` binds them to its subscriptions.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from hyst_node_common.paramspec import ConfigError


@dataclass(frozen=True)
class TopicRequest:
    """One topic to record: resolved name, type (None: from the graph), reliability."""

    name: str
    type_name: str | None
    best_effort: bool


def plan_topics(
    specs: Sequence[tuple[str, str | None]],
    best_effort: Sequence[str],
    resolve: Callable[[str], str],
) -> dict[str, TopicRequest]:
    """
    Return the topics to record by resolved name, in the order of ``specs``.

    :param specs: (name as given, type or None) of each ``topics`` entry.
    :param best_effort: the ``best_effort_topics`` entries (names as given).
    :param resolve: resolves a name as the node does (relative names in its namespace).
    :raises ConfigError: a topic listed twice, or a best-effort entry that is not a topic.
    """
    names: dict[str, str | None] = {}
    for given, type_name in specs:
        name = resolve(given)
        if name in names:
            raise ConfigError(f'parameter topics lists {name} twice')
        names[name] = type_name
    unreliable: set[str] = set()
    for entry in best_effort:
        name = resolve(entry.strip())
        if name not in names:
            raise ConfigError(f'best_effort_topics entry {entry!r} is not in topics')
        unreliable.add(name)
    return {n: TopicRequest(n, t, best_effort=n in unreliable) for n, t in names.items()}


def publish_time_ns(source_timestamp_ns: int, log_time_ns: int) -> int:
    """Return the publish time to record: the DDS source stamp, else the log time if unset."""
    return source_timestamp_ns if source_timestamp_ns > 0 else log_time_ns


class Tally:
    """
    The recorder's counters: received and written per topic, receive order, lost messages.

    A topic is counted once it is subscribed (:meth:`track`); ``lost`` holds only topics whose
    publisher's sequence numbers skipped (messages DDS or a full queue dropped before the
    recorder took them).
    """

    def __init__(self) -> None:
        """Start with no topic and no message."""
        self.received: dict[str, int] = {}
        self.written: dict[str, int] = {}
        self.lost: dict[str, int] = {}
        self.receive_count = 0
        self._last_sequence: dict[str, int] = {}
        self.first_sequence: dict[str, int] = {}
        self._last_progress = 0

    def track(self, topic: str) -> None:
        """Count ``topic`` from zero (again subscribed: the counts are kept)."""
        self.received.setdefault(topic, 0)
        self.written.setdefault(topic, 0)

    def receive(self, topic: str, sequence: int) -> None:
        """Count a message taken with the publisher's sequence number ``sequence``."""
        self.receive_count += 1
        self.received[topic] += 1
        last = self._last_sequence.get(topic)
        self._last_sequence[topic] = sequence
        if last is None:
            self.first_sequence[topic] = sequence
        if last is not None and sequence > last + 1:
            self.lost[topic] = self.lost.get(topic, 0) + sequence - last - 1

    def stats(self) -> dict[str, dict[str, int]]:
        """Return ``written``, ``lost`` and ``first_sequence``, each topic -> count."""
        return {
            'written': dict(self.written),
            'lost': {name: n for name, n in self.lost.items() if n},
            'first_sequence': dict(self.first_sequence),
        }

    def wrote(self, topic: str) -> None:
        """Count a message written to the bag."""
        self.written[topic] += 1

    def counts_text(self, topics: Iterable[str]) -> str:
        """Return 'N messages: /a=n, /b=m' of the written counts, topics in the given order."""
        counts = ', '.join(f'{name}={self.written.get(name, 0)}' for name in topics)
        return f'{sum(self.written.values())} messages: {counts}'

    def gaps_text(self) -> str | None:
        """Return '/a=n, ...' of the topics with lost messages, None if none was lost."""
        gaps = ', '.join(f'{name}={n}' for name, n in self.lost.items() if n)
        return gaps or None

    def progressed(self) -> bool:
        """Whether messages were written since the last call that said so."""
        total = sum(self.written.values())
        if total == self._last_progress:
            return False
        self._last_progress = total
        return True
