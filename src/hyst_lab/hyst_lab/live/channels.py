"""
The live view's channels: a topic's CDR channel with its ros2msg schema, a state's named twin.

:func:`ros2msg_definition` gives the full definition text of a Jazzy type as the bag writer
stores it, so that one layout works on the bag, on the view and on foxglove_bridge;
:func:`open_route` advertises a topic and, for a controller state, its named twin
(:mod:`hyst_lab.live.signals`); a :class:`Route` is where the view logs the topic's messages.
No ROS.
"""

from __future__ import annotations

import functools

from foxglove import Channel, Context, Schema
from rosbags.typesys import get_typestore, Stores, TypesysError

from hyst_lab.bag import has_builtin_definition
from hyst_lab.live.errors import LiveViewError
from hyst_lab.live.signals import (
    is_controller_state,
    SignalDecoder,
    signals_json_schema,
    signals_topic,
)


@functools.cache
def ros2msg_definition(type_name: str) -> str:
    """
    Return the full ros2msg text of a ROS 2 Jazzy type that rosbags knows; raise LiveViewError.

    It is the text the bag writer stores for such a type (rosbags' ``generate_msgdef``).
    """
    if not has_builtin_definition(type_name):
        raise LiveViewError(
            f'live view: {type_name} is not a ROS 2 Jazzy type rosbags knows; give its ros2msg '
            'definition (definitions=...)'
        )
    try:
        return str(get_typestore(Stores.ROS2_JAZZY).generate_msgdef(type_name, ros_version=2)[0])
    except (TypesysError, KeyError) as exc:
        raise LiveViewError(f'live view: no definition of {type_name}: {exc}') from None


class Route:
    """Where the messages of one topic go: its channel, and the named twin of a state."""

    __slots__ = ('channel', 'decoder', 'signals')

    def __init__(
        self, channel: Channel, signals: Channel | None, decoder: SignalDecoder | None
    ) -> None:
        """Bind the topic's ``channel``, its named twin ``signals`` and that twin's decoder."""
        self.channel = channel
        self.signals = signals
        self.decoder = decoder

    def close(self) -> None:
        """Close the topic's channel and its twin."""
        self.channel.close()
        if self.signals is not None:
            self.signals.close()


def open_route(
    context: Context, topic: str, type_name: str, definition: str, signal_fields: tuple[str, ...]
) -> Route:
    """
    Advertise ``topic`` of ``type_name`` in ``context``: CDR, ros2msg schema ``definition``.

    A controller state gets its named twin too (JSON, one field per label; ``signal_fields``
    go into its schema when known before the first message).
    """
    schema = Schema(name=type_name, encoding='ros2msg', data=definition.encode())
    channel = Channel(topic, schema=schema, message_encoding='cdr', context=context)
    signals = decoder = None
    if is_controller_state(topic, type_name):
        signals = Channel(
            signals_topic(topic),
            schema=signals_json_schema(signal_fields),
            context=context,
        )
        decoder = SignalDecoder()
    return Route(channel, signals, decoder)
