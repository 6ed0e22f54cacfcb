"""
The recorder's live view: opened on ``live_port``, given the recorded topics, closed after the bag.

:func:`open_live_view` starts a :class:`hyst_lab.live.LiveView` (imported only then) with the
topics whose type is known and the rate limits of ``live_rate_limits`` that name a recorded
topic; a port in use is a ConfigError, before any bag is made. :func:`add_live_topic` gives it
the channel of a topic whose type the recorder found in the graph, :func:`wait_for_live_client`
holds the start for ``live_wait_client_s``, :func:`close_live_view` closes it and logs its
counters. What the view drops is counted on the live side only, never in the bag.
``hyst_lab.ros.recorder_node`` calls these with its logger; they load no ROS.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Protocol, TYPE_CHECKING

from hyst_lab.bag import BagError
from hyst_lab.bag.msgdefs import msgdef_for
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.recorder_config import RecorderConfig, SECTION

if TYPE_CHECKING:
    from hyst_lab.live import LiveView


class Logger(Protocol):
    """The part of an rclpy logger used here."""

    def info(self, message: str) -> Any:
        """Log at info level."""

    def warning(self, message: str) -> Any:
        """Log at warning level."""


def open_live_view(
    config: RecorderConfig,
    topics: Mapping[str, str | None],
    resolve: Callable[[str], str],
    parameters: Mapping[str, str],
    logger: Logger,
) -> LiveView | None:
    """
    Start the live view on ``live_port`` with the ``topics`` whose type is given (0: none).

    ``topics``: resolved name -> type (None: from the graph, added later); ``resolve``
    resolves a ``live_rate_limits`` entry's name as the node does; ``parameters``: the bag's
    custom data, served to the clients. A port in use is a ConfigError.
    """
    if not config.live_port:
        return None
    from hyst_lab.live import LiveView, LiveViewError

    limits = {}
    for given, rate_hz in config.rate_limits():
        name = resolve(given)
        if name in topics:
            limits[name] = rate_hz
    try:
        live = LiveView(
            {},
            port=config.live_port,
            parameters=parameters,
            rate_limits_hz=limits,
        )
    except LiveViewError as exc:
        raise ConfigError(f'parameter {SECTION}.live_port: {exc}') from None
    for name, type_name in topics.items():
        if type_name is not None:
            add_live_topic(live, name, type_name, logger)
    logger.info(
        f'live view on ws://{live.host}:{live.port} (Foxglove: Open connection -> '
        f'Foxglove WebSocket); rate limits {limits or "none"}'
    )
    return live


def add_live_topic(live: LiveView | None, name: str, type_name: str, logger: Logger) -> None:
    """Give the live view a channel of ``name``; a type it cannot describe is left out."""
    if live is None:
        return
    from hyst_lab.live import LiveViewError

    try:
        live.add_topic(name, type_name, msgdef_for(type_name))
    except (LiveViewError, BagError, OSError, ValueError) as exc:
        logger.warning(f'live view: {name} left out (recorded all the same): {exc}')


def wait_for_live_client(live: LiveView | None, wait_s: float, logger: Logger) -> None:
    """Wait up to ``wait_s`` (``live_wait_client_s``) for a client of the view to subscribe."""
    if live is None or wait_s <= 0.0:
        return
    logger.info(f'live view: waiting up to {wait_s:g} s for a client')
    if live.wait_for_subscriber(wait_s):
        taken, offered = len(live.subscribed_topics), len(live.topics)
        logger.info(f'live view: a client subscribed to {taken} of {offered} channels')
    else:
        logger.warning(f'live view: no client within {wait_s:g} s; recording without one')


def close_live_view(live: LiveView | None, logger: Logger) -> None:
    """Close the live view (after the bag) and log its counters."""
    if live is None:
        return
    live.close()
    s = live.stats
    logger.info(
        f'live view: {s.offered} messages offered, {s.published} passed on, {s.decimated} '
        f'thinned by the rate limits, {s.dropped} dropped (queue full), {s.errors} not '
        'publishable; the bag has every message'
    )
