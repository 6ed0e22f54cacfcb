"""
The controller's signals by name: a labelled std_msgs/Float64MultiArray decoded from its CDR.

The controller publishes ``~/controller_state`` as a Float64MultiArray whose
``layout.dim[0].label`` lists the field names, comma-separated (``time_s,zeta_d,...,v``), in
the order of ``data``. :class:`SignalDecoder` turns the serialized message (plain little-endian
CDR, as rclpy and the bag carry it) into ``{name: value}``; the layout part of a message is
the same from one message to the next, so after the first one a message costs one comparison
of its prefix and one ``struct.unpack_from``. No ROS.
"""

from __future__ import annotations

import json
import math
import struct
from typing import Any, Final

from hyst_node_common.topics import CONTROLLER_NODE_NAME

FLOAT64_MULTI_ARRAY: Final = 'std_msgs/msg/Float64MultiArray'
# The last part of the name of the controller's labelled state topic and of its named twin.
STATE_SUFFIX: Final = f'/{CONTROLLER_NODE_NAME}/controller_state'
SIGNALS_SUFFIX: Final = f'/{CONTROLLER_NODE_NAME}/controller_signals'
SIGNALS_SCHEMA_NAME: Final = 'hyst_lab/ControllerSignals'
_CDR_LE: Final = b'\x00\x01'
_HEADER_SIZE: Final = 4
_U32: Final = struct.Struct('<I')


def is_controller_state(topic: str, type_name: str) -> bool:
    """Whether ``topic`` is a controller's labelled state (``.../controller/controller_state``)."""
    return type_name == FLOAT64_MULTI_ARRAY and topic.endswith(STATE_SUFFIX)


def signals_topic(state_topic: str) -> str:
    """Return the named-field twin of a controller state topic: ``.../controller_signals``."""
    if not state_topic.endswith(STATE_SUFFIX):
        raise ValueError(f'{state_topic!r} is not a controller state topic (*{STATE_SUFFIX})')
    return state_topic[: -len(STATE_SUFFIX)] + SIGNALS_SUFFIX


def signals_json_schema(field_names: tuple[str, ...] = ()) -> dict[str, Any]:
    """
    Return the JSON schema of the named-field channel.

    Each field is a number, or null where the controller's value was not finite (JSON has no
    NaN); with ``field_names`` the schema lists them, else it allows any field name.
    """
    value = {'type': ['number', 'null']}
    schema: dict[str, Any] = {
        'title': SIGNALS_SCHEMA_NAME,
        'type': 'object',
        'additionalProperties': value,
    }
    if field_names:
        schema['properties'] = dict.fromkeys(field_names, value)
    return schema


class LabelledArrayError(ValueError):
    """A message is not a labelled Float64MultiArray this module can name; says why."""


class SignalDecoder:
    """Decode serialized labelled Float64MultiArray messages into ``{field name: value}``."""

    def __init__(self) -> None:
        """Start without a known layout (the first message sets it)."""
        self._prefix = b''
        self._names: tuple[str, ...] = ()
        self._values: struct.Struct | None = None

    @property
    def field_names(self) -> tuple[str, ...]:
        """Return the field names of the last layout seen (empty before the first message)."""
        return self._names

    def decode(self, cdr: bytes) -> dict[str, float]:
        """Return the message's fields by name; raise LabelledArrayError if it has no names."""
        values = self._values
        if values is not None and len(cdr) == len(self._prefix) + values.size:
            if cdr.startswith(self._prefix):
                return dict(zip(self._names, values.unpack_from(cdr, len(self._prefix))))
        self._learn(cdr)
        assert self._values is not None
        return dict(zip(self._names, self._values.unpack_from(cdr, len(self._prefix))))

    def _learn(self, cdr: bytes) -> None:
        """Parse the layout of ``cdr`` and keep it for the next messages."""
        if cdr[:2] != _CDR_LE:
            raise LabelledArrayError('not little-endian CDR (XCDR1)')
        if len(cdr) < _HEADER_SIZE + 12:  # dim count, data_offset, data count
            raise LabelledArrayError(f'{len(cdr)} bytes are too short for a Float64MultiArray')
        pos = _HEADER_SIZE

        def u32() -> int:
            nonlocal pos
            pos += -(pos - _HEADER_SIZE) % 4
            (value,) = _U32.unpack_from(cdr, pos)
            pos += 4
            return int(value)

        try:
            n_dims = u32()
            if n_dims > len(cdr):
                raise LabelledArrayError(f'{n_dims} layout dimensions in {len(cdr)} bytes')
            labels = []
            for _ in range(n_dims):
                length = u32()
                if length == 0 or pos + length > len(cdr):
                    raise LabelledArrayError('a layout label runs past the message')
                labels.append(cdr[pos : pos + length - 1].decode('utf-8'))
                pos += length
                u32()  # size
                u32()  # stride
            u32()  # data_offset
            n_values = u32()
            if n_values:
                pos += -(pos - _HEADER_SIZE) % 8
            if pos + 8 * n_values != len(cdr):
                raise LabelledArrayError(
                    f'{n_values} values do not fill the {len(cdr) - pos} bytes after the layout'
                )
        except (struct.error, UnicodeDecodeError) as exc:
            raise LabelledArrayError(f'cannot parse the layout: {exc}') from None
        names = tuple(labels[0].split(',')) if labels and labels[0] else ()
        if len(names) != n_values:
            raise LabelledArrayError(
                f'layout.dim[0].label names {len(names)} fields for {n_values} values'
            )
        if len(set(names)) != len(names) or not all(names):
            raise LabelledArrayError(f'layout.dim[0].label has empty or repeated names: {names}')
        self._prefix = bytes(cdr[:pos])
        self._names = names
        self._values = struct.Struct(f'<{n_values}d')


def signals_json(fields: dict[str, float]) -> bytes:
    """Return the JSON text of named fields; a value that is not finite becomes null."""
    if all(map(math.isfinite, fields.values())):
        return json.dumps(fields).encode()
    return json.dumps({k: v if math.isfinite(v) else None for k, v in fields.items()}).encode()
