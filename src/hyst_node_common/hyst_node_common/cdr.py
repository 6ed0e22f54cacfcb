"""
Plain CDR (XCDR1, little endian) for the two message types of the real-time hot path.

rclpy converts a Python message to its C struct on every ``publish`` and back on every take
(about 15-20 us each here, three times that on a slower machine); a real-time tick publishes
two or three messages and takes one or two. A publisher also accepts the serialized bytes,
and a serialized take gives them, so the loop encodes and decodes these messages with
:mod:`struct` instead, in a few microseconds:

- sensor_msgs/JointState: ``header`` (stamp sec/nanosec, frame_id), ``name``, ``position``,
  ``velocity``, ``effort``;
- std_msgs/Float64MultiArray: ``layout`` (dim: label, size, stride; data_offset), ``data``.

The bytes equal those of rclpy's ``serialize_message`` except for the alignment padding, which
rclpy leaves uninitialised and this module writes as zeros (tests compare the decoded
messages). Anything this module does not expect to decode (another encapsulation, a truncated
buffer) returns None, and the caller takes rclpy's general path. ROS-free.
"""

from __future__ import annotations

from collections.abc import Sequence
import struct
from typing import NamedTuple

from hyst_node_common.timeconv import NS_PER_S

CDR_LE_HEADER = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
_I32U32 = struct.Struct('<iI')


class _Buffer:
    """An append-only CDR body with alignment relative to its start (after the header)."""

    __slots__ = ('parts', 'size')

    def __init__(self) -> None:
        self.parts: list[bytes] = [CDR_LE_HEADER]
        self.size = 0

    def align(self, n: int) -> None:
        pad = -self.size % n
        if pad:
            self.parts.append(b'\x00' * pad)
            self.size += pad

    def raw(self, data: bytes) -> None:
        self.parts.append(data)
        self.size += len(data)

    def u32(self, value: int) -> None:
        self.align(4)
        self.raw(_U32.pack(value))

    def string(self, text: str) -> None:
        data = text.encode('utf-8') + b'\x00'
        self.u32(len(data))
        self.raw(data)

    def doubles(self, values: Sequence[float]) -> None:
        self.u32(len(values))
        if values:
            self.align(8)
            self.raw(struct.pack(f'<{len(values)}d', *values))

    def data(self) -> bytes:
        return b''.join(self.parts)


def encode_joint_state(
    stamp_ns: int,
    frame_id: str,
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float],
    effort: Sequence[float],
) -> bytes:
    """Return a serialized sensor_msgs/JointState stamped ``stamp_ns`` (>= 0)."""
    buf = _Buffer()
    sec, nanosec = divmod(stamp_ns, NS_PER_S)
    buf.raw(_I32U32.pack(sec, nanosec))
    buf.string(frame_id)
    buf.u32(len(names))
    for name in names:
        buf.string(name)
    buf.doubles(position)
    buf.doubles(velocity)
    buf.doubles(effort)
    return buf.data()


class JointStatePrefix:
    """
    The constant part of a one-joint JointState, so that a tick packs only numbers.

    :meth:`encode` gives the same bytes as :func:`encode_joint_state` for one joint with an
    empty frame_id.
    """

    def __init__(self, joint: str) -> None:
        """Prepare the bytes that follow the stamp for the joint ``joint``."""
        buf = _Buffer()
        buf.raw(b'\x00' * 8)  # the stamp
        buf.string('')
        buf.u32(1)
        buf.string(joint)
        self._middle = b''.join(buf.parts[2:])  # after the header and the stamp
        # Three one-element double sequences: a count (4-aligned), padding to 8, the value.
        fmt, offset = '<', buf.size
        for _ in range(3):
            pad = -offset % 4
            fmt += f'{pad}x' if pad else ''
            offset += pad
            fmt += 'I'
            offset += 4
            if offset % 8:
                fmt += '4x'
                offset += 4
            fmt += 'd'
            offset += 8
        self._tail = struct.Struct(fmt)

    def encode(self, stamp_ns: int, position: float, velocity: float, effort: float) -> bytes:
        """Return the serialized JointState of one joint."""
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        return b''.join(
            (
                CDR_LE_HEADER,
                _I32U32.pack(sec, nanosec),
                self._middle,
                self._tail.pack(1, position, 1, velocity, 1, effort),
            )
        )


def encode_float64_multi_array(
    values: Sequence[float], label: str = '', size: int = 0, stride: int = 0
) -> bytes:
    """Return a serialized std_msgs/Float64MultiArray with one dimension if ``label`` is set."""
    buf = _Buffer()
    if label:
        buf.u32(1)
        buf.string(label)
        buf.u32(size)
        buf.u32(stride)
    else:
        buf.u32(0)
    buf.u32(0)  # data_offset
    buf.doubles(values)
    return buf.data()


class ArrayPrefix:
    """The constant layout part of a Float64MultiArray, so that a tick packs only numbers."""

    def __init__(self, n_values: int, label: str = '') -> None:
        """Prepare the bytes before the data of ``n_values`` doubles with the given layout."""
        reference = encode_float64_multi_array([0.0] * n_values, label, n_values, n_values)
        self.n_values = n_values
        self._prefix = reference[: len(reference) - 8 * n_values]
        self._data = struct.Struct(f'<{n_values}d')

    def encode(self, values: Sequence[float]) -> bytes:
        """Return the serialized message with ``values`` (exactly ``n_values`` of them)."""
        return self._prefix + self._data.pack(*values)


class JointStateFields(NamedTuple):
    """The fields of a JointState that the controller reads."""

    sec: int
    nanosec: int
    names: list[str]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


def decode_joint_state(cdr: bytes) -> JointStateFields | None:
    """Return the fields of a serialized sensor_msgs/JointState, or None if not plain LE CDR."""
    if len(cdr) < 12 or cdr[:2] != CDR_LE_HEADER[:2]:
        return None
    try:
        pos = 4

        def u32() -> int:
            nonlocal pos
            pos += -(pos - 4) % 4
            (value,) = _U32.unpack_from(cdr, pos)
            pos += 4
            return int(value)

        def string() -> str:
            nonlocal pos
            n = u32()
            if n == 0 or pos + n > len(cdr):
                raise ValueError('bad string')
            text = cdr[pos : pos + n - 1].decode('utf-8')
            pos += n
            return text

        def doubles() -> tuple[float, ...]:
            nonlocal pos
            n = u32()
            if not n:
                return ()
            pos += -(pos - 4) % 8
            values = struct.unpack_from(f'<{n}d', cdr, pos)
            pos += 8 * n
            return values

        sec, nanosec = _I32U32.unpack_from(cdr, pos)
        pos += 8
        string()  # frame_id
        count = u32()
        if count > len(cdr):
            return None
        names = [string() for _ in range(count)]
        position, velocity, effort = doubles(), doubles(), doubles()
    except (struct.error, ValueError, UnicodeDecodeError):
        return None
    return JointStateFields(int(sec), int(nanosec), names, position, velocity, effort)
