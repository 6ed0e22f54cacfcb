"""
A recorded bag into a live view, paced by its log times (``hyst replay BAG --live``).

:func:`live_view_for_bag` makes a :class:`~hyst_lab.live.view.LiveView` with the bag's topics,
their definitions as the bag stores them, its run record (parameters) and the controller's
field names; :func:`feed_bag` offers the bag's messages to a view in (scaled) real time;
:func:`rate_limits_for` applies rate limits named as the recorder's (``live_rate_limits``) to a
bag's topics. No ROS.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
import math
from pathlib import Path
import threading
import time
from typing import Final

from mcap.exceptions import McapError
from mcap.reader import make_reader

from hyst_lab.bag import BagError, has_builtin_definition, open_bag
from hyst_lab.bag.reader import Bag
from hyst_lab.live.errors import LiveViewError
from hyst_lab.live.ports import DEFAULT_HOST
from hyst_lab.live.signals import is_controller_state, LabelledArrayError, SignalDecoder
from hyst_lab.live.view import (
    DEFAULT_CLIENT_BACKLOG,
    DEFAULT_QUEUE_SIZE,
    DEFAULT_STATS_PERIOD_S,
    LiveView,
)

_MAX_SLEEP_S: Final = 0.1  # the longest single sleep, so that a stop request is seen soon


def bag_definitions(path: Path) -> dict[str, str]:
    """
    Return type -> ros2msg text of the bag's MCAP schemas for types rosbags' Jazzy store lacks.

    Files without a summary (a killed recorder's) give none: their types must then be Jazzy's.
    """
    path = Path(path)
    files = sorted(path.glob('*.mcap')) if path.is_dir() else [path]
    found: dict[str, str] = {}
    for file in files:
        try:
            with open(file, 'rb') as stream:
                summary = make_reader(stream).get_summary()
        except (OSError, McapError, EOFError, ValueError) as exc:
            raise BagError(f'{file}: cannot read its schemas: {exc}') from None
        for schema in summary.schemas.values() if summary is not None else ():
            if schema.encoding == 'ros2msg' and not has_builtin_definition(schema.name):
                found.setdefault(schema.name, schema.data.decode('utf-8', 'replace'))
    return found


def controller_fields(bag: Bag) -> tuple[str, ...]:
    """Return the field names of the bag's first controller state message (none: empty)."""
    for topic, type_name in bag.topics.items():
        if is_controller_state(topic, type_name) and bag.message_counts.get(topic):
            for message in bag.messages([topic]):
                try:
                    return tuple(SignalDecoder().decode(message.cdr))
                except LabelledArrayError:
                    return ()
    return ()


def live_view_for_bag(
    path: Path,
    *,
    port: int,
    host: str = DEFAULT_HOST,
    topics: Iterable[str] | None = None,
    rate_limits_hz: Mapping[str, float] | None = None,
    queue_size: int = DEFAULT_QUEUE_SIZE,
    client_backlog: int = DEFAULT_CLIENT_BACKLOG,
    stats_period_s: float = DEFAULT_STATS_PERIOD_S,
) -> tuple[LiveView, Bag]:
    """
    Open the bag at ``path`` and start a LiveView with its topics (or those of ``topics``).

    The other arguments are LiveView's. Raises BagError or LiveViewError.
    """
    bag = open_bag(Path(path))
    chosen = bag.topics if topics is None else {t: bag.topics[t] for t in _known(bag, topics)}
    definitions = bag_definitions(Path(path))
    view = LiveView(
        chosen,
        port=port,
        host=host,
        definitions=definitions,
        parameters=bag.custom_data,
        signal_fields=controller_fields(bag),
        rate_limits_hz=rate_limits_hz,
        queue_size=queue_size,
        client_backlog=client_backlog,
        stats_period_s=stats_period_s,
    )
    return view, bag


def rate_limits_for(
    limits: Iterable[tuple[str, float]], topics: Iterable[str]
) -> dict[str, float]:
    """
    Return topic -> rate of the ``topics`` that ``limits`` (name, hz) name.

    An absolute name names that topic; a relative one (``joint_states``) the topics that end
    in it (``/joint_states``, ``/arm1/joint_states``), as the recorder resolves it in its
    namespace. A topic named by several entries takes the first.
    """
    out: dict[str, float] = {}
    entries = list(limits)
    for topic in topics:
        for name, rate_hz in entries:
            if topic == name or (not name.startswith('/') and topic.endswith(f'/{name}')):
                out[topic] = rate_hz
                break
    return out


def _known(bag: Bag, topics: Iterable[str]) -> list[str]:
    wanted = list(topics)
    missing = sorted(set(wanted) - set(bag.topics))
    if missing:
        raise LiveViewError(f'{bag.path}: no such topic(s) in bag: {", ".join(missing)}')
    return wanted


def feed_bag(
    view: LiveView,
    bag: Bag,
    *,
    speed: float = 1.0,
    topics: Iterable[str] | None = None,
    end_s: float | None = None,
    stop: threading.Event | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> int:
    """
    Offer the bag's messages to ``view`` at ``speed`` times their recorded pace; return how many.

    ``speed``: > 0, ``math.inf`` for as fast as possible. ``topics``: those of the view by
    default. ``end_s``: stop after this many seconds of log time from the first message.
    ``stop``: set it to end early (seen within 0.1 s). Raises ValueError for a bad speed or end.
    """
    if not isinstance(speed, int | float) or math.isnan(speed) or not speed > 0.0:
        raise ValueError(f'replay speed must be > 0 (inf: as fast as possible), got {speed!r}')
    if end_s is not None and not (isinstance(end_s, int | float) and end_s >= 0.0):
        raise ValueError(f'replay end_s must be >= 0 s, got {end_s!r}')
    chosen = [t for t in (view.topics if topics is None else topics) if t in bag.topics]
    start_wall = clock()
    first_ns: int | None = None
    end_ns = None if end_s is None else round(end_s * 1e9)
    n = 0
    for message in bag.messages(chosen):
        if first_ns is None:
            first_ns = message.log_time_ns
        offset_ns = message.log_time_ns - first_ns
        if end_ns is not None and offset_ns > end_ns:
            break
        if math.isfinite(speed):
            due = start_wall + offset_ns / 1e9 / speed
            while (wait := due - clock()) > 0.0:
                if stop is not None and stop.is_set():
                    return n
                sleep(min(wait, _MAX_SLEEP_S))
        if stop is not None and stop.is_set():
            return n
        view.offer(message.topic, message.log_time_ns, message.cdr)
        n += 1
    return n
