"""The bag layer's one error type, and the library errors it stands for."""

from __future__ import annotations

import struct
from typing import Final

from mcap.exceptions import McapError
from rosbags.rosbag2 import ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError


class BagError(Exception):
    """A bag could not be written or read; the message names the path and the problem."""


_DATA: Final = (ValueError, KeyError, IndexError, struct.error)
# What mcap, its decompressors and rosbags raise for damaged files, and for bad definitions.
READ_ERRORS: Final = (McapError, ReaderError, EOFError, OSError, RuntimeError, *_DATA)
TYPE_ERRORS: Final = (TypesysError, SerdeError, UnicodeDecodeError, *_DATA)


def describe(exc: BaseException) -> str:
    """Return ``'ExcType: message'`` (some library errors have an empty message)."""
    return f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__
