"""Message definitions: rosbags' Jazzy typestore, and typestores for a bag's own definitions."""

from __future__ import annotations

import functools
from typing import Final

from rosbags.typesys import get_types_from_idl, get_types_from_msg, get_typestore, Stores
from rosbags.typesys.store import Typestore

from hyst_lab.bag.errors import BagError, TYPE_ERRORS

DELIMITER: Final = '=' * 80


@functools.lru_cache(maxsize=1)
def jazzy_typestore() -> Typestore:
    """Return the shared ROS 2 Jazzy typestore (never register into it)."""
    return get_typestore(Stores.ROS2_JAZZY)


def has_builtin_definition(type_name: str) -> bool:
    """Whether ``type_name`` is a ROS 2 Jazzy type that rosbags knows (no msgdef needed)."""
    return type_name in jazzy_typestore().fielddefs


def msgdef_and_hash(type_name: str, msgdef: str | None, where: str) -> tuple[str, str]:
    """
    Return ``(full ros2msg text, RIHS01 hash)`` of ``type_name``.

    The text is the one rosbag2_storage_mcap writes: the main definition, then each dependency
    after a line of 80 ``=`` and ``MSG: pkg/Type``. Without ``msgdef`` (such a text) the type
    must be a Jazzy type.
    """
    store = jazzy_typestore() if msgdef is None else get_typestore(Stores.ROS2_JAZZY)
    try:
        if msgdef is not None:
            store.register(get_types_from_msg(msgdef, type_name))
        elif not has_builtin_definition(type_name):
            raise BagError(
                f'{where}: unknown message type {type_name!r} (not a ROS 2 Jazzy '
                'type known to rosbags); pass msgdef= with its full .msg definition'
            )
        text = msgdef or store.generate_msgdef(type_name, ros_version=2)[0]
        return text, store.hash_rihs01(type_name)
    except TYPE_ERRORS as exc:
        raise BagError(f'{where}: invalid msgdef for {type_name}: {exc}') from None


@functools.lru_cache(maxsize=32)
def typestore_for(type_name: str, encoding: str, text: str) -> Typestore:
    """
    Return a typestore that holds ``type_name`` as ``text`` defines it (cached per text).

    Bags of one writer share their definitions, so a process that reads several bags
    generates each deserializer once. Without a definition the Jazzy store is used.
    """
    if not text.strip():
        if not has_builtin_definition(type_name):
            raise BagError(f'no definition for message type {type_name}')
        return jazzy_typestore()
    try:
        if encoding == 'ros2msg':
            typs = dict(get_types_from_msg(text, type_name))
        else:  # ros2idl: one IDL, or blocks of '=' * 80 / 'IDL: name' / text
            sep = DELIMITER + '\n'
            blocks = text.split(sep)[1:] if text.startswith(sep + 'IDL: ') else ['\n' + text]
            typs = {}
            for block in blocks:
                typs.update(get_types_from_idl(block.split('\n', 1)[1]))
        store = get_typestore(Stores.EMPTY)
        store.register(typs)
    except TYPE_ERRORS as exc:
        raise BagError(f'cannot parse the {encoding} schema of {type_name}: {exc}') from None
    return store
