"""
The live view's clients: their subscriptions, and the listener that answers their requests.

The Foxglove SDK's threads call :class:`ClientListener` when a client subscribes, leaves a
channel or asks for parameters: the subscriptions are noted in :class:`Subscriptions` (which
:meth:`hyst_lab.live.view.LiveView.wait_for_subscriber` waits on), and the run's parameters
are served read-only. No ROS.
"""

from __future__ import annotations

from collections.abc import Mapping
import threading
import time

from foxglove.websocket import (
    AnyInnerParameterValue,
    AnyNativeParameterValue,
    ChannelView,
    Client,
    Parameter,
    ServerListener,
)

from hyst_lab.live.parameters import ParamValue


class Subscriptions:
    """The clients' subscriptions by topic (the SDK's threads report them), waited on."""

    def __init__(self) -> None:
        """Start with no subscription."""
        self._changed = threading.Condition()
        self._by_topic: dict[str, set[int]] = {}
        self.count = 0  # subscriptions made in all (unsubscribing does not lower it)
        self.last_s = 0.0  # monotonic time of the last one

    def subscribed(self, client_id: int, topic: str) -> None:
        """Note that client ``client_id`` subscribed to ``topic``; wake the waiters."""
        with self._changed:
            self._by_topic.setdefault(topic, set()).add(client_id)
            self.count += 1
            self.last_s = time.monotonic()
            self._changed.notify_all()

    def unsubscribed(self, client_id: int, topic: str) -> None:
        """Note that client ``client_id`` left ``topic``; wake the waiters."""
        with self._changed:
            self._by_topic.get(topic, set()).discard(client_id)
            self._changed.notify_all()

    def topics(self) -> set[str]:
        """Return the topics that have a subscriber now."""
        with self._changed:
            return {t for t, clients in self._by_topic.items() if clients}

    def wait(self, timeout_s: float) -> None:
        """Wait until a subscription changes or ``timeout_s`` passes."""
        with self._changed:
            self._changed.wait(timeout_s)


class ClientListener(ServerListener):
    """Answer the parameter requests with the run's parameters (read-only); note subscriptions."""

    def __init__(self, parameters: Mapping[str, ParamValue], subscriptions: Subscriptions) -> None:
        """Serve ``parameters`` (the run's, as given); note subscriptions in ``subscriptions``."""
        self._subscriptions = subscriptions
        self._values: dict[str, AnyNativeParameterValue] = {}
        for name, value in parameters.items():
            if isinstance(value, list):
                items: list[AnyInnerParameterValue] = list(value)
                self._values[name] = items
            else:
                self._values[name] = value

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        """Note that ``client`` subscribed to ``channel``."""
        self._subscriptions.subscribed(client.id, channel.topic)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        """Note that ``client`` left ``channel`` (or disconnected)."""
        self._subscriptions.unsubscribed(client.id, channel.topic)

    def _params(self, names: list[str]) -> list[Parameter]:
        wanted = names or list(self._values)
        return [Parameter(n, value=self._values[n]) for n in wanted if n in self._values]

    def on_get_parameters(
        self, client: Client, param_names: list[str], request_id: str | None = None
    ) -> list[Parameter]:
        """Return the requested parameters (all of them for an empty list)."""
        return self._params(param_names)

    def on_set_parameters(
        self, client: Client, parameters: list[Parameter], request_id: str | None = None
    ) -> list[Parameter]:
        """Refuse changes: answer with the run's values (a run's parameters are fixed)."""
        return self._params([p.name for p in parameters])
