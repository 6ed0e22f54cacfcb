"""
Message definitions of the bag layer: typestores, and ros2msg texts from ``.msg`` files.

A bag's schema record carries each type's full definition. For the ROS 2 Jazzy types rosbags
knows (:func:`has_builtin_definition`) the writer generates it; for others the recorder
assembles it from the installed interface packages' ``share/<pkg>/msg/<Type>.msg`` files
(:func:`msgdef_for`), in the layout of rosbag2's LocalMessageDefinitionSource. The reader
parses recorded schemas back into typestores (:func:`typestore_for`). No ROS imports.
"""

from __future__ import annotations

from collections.abc import Callable
import functools
import os
from pathlib import Path
import re
import struct
import sys
from typing import Final

from rosbags.serde import SerdeError
from rosbags.typesys import get_typestore, Stores, TypesysError
from rosbags.typesys.idl import get_types_from_idl
from rosbags.typesys.msg import get_types_from_msg
from rosbags.typesys.store import Typestore

from hyst_lab.bag.errors import BagError

# What rosbags raises for bad definitions or data (the last four: mcap and struct too).
TYPE_ERRORS: Final = (TypesysError, SerdeError, ValueError, KeyError, IndexError, struct.error)
# The shared ROS 2 Jazzy typestore, made on first use (never register into it).
jazzy_typestore: Final = functools.cache(lambda: get_typestore(Stores.ROS2_JAZZY))
# rosbag2_cpp local_message_definition_source.cpp: field types of a .msg definition.
_FIELD_TYPE: Final = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES: Final = frozenset(
    {
        'bool',
        'byte',
        'char',
        'float32',
        'float64',
        'int8',
        'uint8',
        'int16',
        'uint16',
        'int32',
        'uint32',
        'int64',
        'uint64',
        'string',
        'wstring',
    }
)
_TYPE_NAME: Final = re.compile(r'^([A-Za-z0-9_]+)/(?:msg/)?([A-Za-z0-9_]+)$')
_MAX_DEPTH: Final = 50  # nesting of message types beyond this is refused


def has_builtin_definition(type_name: str) -> bool:
    """Whether ``type_name`` is a ROS 2 Jazzy type that rosbags knows (no msgdef needed)."""
    return type_name in jazzy_typestore().fielddefs


@functools.lru_cache(maxsize=32)
def typestore_for(type_name: str, encoding: str, text: str) -> Typestore:
    """Return a typestore of ``type_name`` as the full ros2msg or ros2idl ``text`` defines it."""
    if not text.strip():
        if not has_builtin_definition(type_name):
            raise BagError(f'unknown message type {type_name!r}: no msgdef, not a Jazzy type')
        return jazzy_typestore()
    try:
        if encoding == 'ros2msg':
            typs = dict(get_types_from_msg(text, type_name))
        else:  # ros2idl: one IDL, or blocks of '=' * 80 / 'IDL: name' / text
            sep = '=' * 80 + '\n'
            blocks = text.split(sep)[1:] if text.startswith(sep + 'IDL: ') else ['\n' + text]
            typs = dict(t for b in blocks for t in get_types_from_idl(b.split('\n', 1)[1]).items())
        store = get_typestore(Stores.EMPTY)
        store.register(typs)
    except TYPE_ERRORS as exc:
        raise BagError(f'cannot parse the {encoding} schema of {type_name}: {exc}') from None
    return store


def interface_share_dirs() -> list[Path]:
    """Return the share directories searched for .msg files: AMENT_PREFIX_PATH, then the venv."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    dirs = [Path(p) / 'share' for p in prefixes]
    dirs.append(Path(sys.prefix) / 'share')  # the ROS 2 wheels install their share/ here
    return dirs


def load_local_msg(type_name: str) -> str:
    """Return the text of ``share/<pkg>/msg/<Type>.msg`` of an installed interface package."""
    package, _, name = type_name.split('/')
    searched = [d / package / 'msg' / f'{name}.msg' for d in interface_share_dirs()]
    for path in searched:
        if path.is_file():
            return path.read_text(encoding='utf-8')
    where = ', '.join(str(p) for p in searched)
    raise BagError(f'no definition for {type_name}: none of {where} exists')


def build_msgdef(type_name: str, load: Callable[[str], str]) -> str:
    """
    Assemble the full ros2msg definition of ``type_name`` from ``.msg`` sources.

    ``load('pkg/msg/Type')`` returns the text of that ``.msg`` file. Dependencies follow the
    main text depth-first, sorted by name, each after a line of 80 ``=`` and ``MSG: <name as
    written>``, as rosbag2's LocalMessageDefinitionSource does.
    """

    def full_name(name: str) -> str:
        match = _TYPE_NAME.match(name)
        if match is None:
            raise BagError(f'message type name {name!r} not understood')
        return f'{match.group(1)}/msg/{match.group(2)}'

    seen = {full_name(type_name)}

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'definition of {type_name} nests too deeply')
        package = full_name(name).split('/')[0]
        text = load(full_name(name))
        deps = {
            found if '/' in found else f'{package}/{found}'
            for found in _FIELD_TYPE.findall(text)
            if found not in _PRIMITIVES
        }
        for dep in sorted(deps):
            if full_name(dep) not in seen:
                seen.add(full_name(dep))
                text += f'\n{"=" * 80}\nMSG: {dep}\n' + append(dep, depth - 1)
        return text

    return append(type_name, _MAX_DEPTH)


def msgdef_for(type_name: str) -> str | None:
    """Return the definition to record for ``type_name``: None for a Jazzy type rosbags knows."""
    if has_builtin_definition(type_name):
        return None
    return build_msgdef(type_name, load_local_msg)
