"""
Write and read rosbag2 (Jazzy) bags in MCAP storage without ROS.

The writer produces a rosbag2 bag directory ``<bag_dir>/<bag_dir.name>_0.mcap`` plus
``metadata.yaml`` (rosbag2 metadata version 9) that ``ros2 bag info/play`` and other rosbag2
readers understand.  The reader accepts such a directory, or a bare ``.mcap`` file written by any
ros2-profile MCAP writer (rosbag2, mcap-ros2-support, Foxglove, rosbags).

This module must not import rclpy; it only depends on ``mcap``, ``rosbags`` and ``yaml``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
import contextlib
from dataclasses import dataclass, field
import functools
from functools import cached_property
import heapq
from importlib import metadata as importlib_metadata
import importlib.util
import itertools
import os
from pathlib import Path
import re
import struct
import sys
from types import TracebackType
from typing import Any, BinaryIO, Final, Self

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.serde import SerdeError
from rosbags.typesys import (
    get_types_from_idl,
    get_types_from_msg,
    get_typestore,
    Stores,
    TypesysError,
)
from rosbags.typesys.store import Typestore
import yaml

__all__ = [
    'Bag',
    'BagError',
    'BagMessage',
    'BagWriter',
    'build_msgdef',
    'has_builtin_definition',
    'METADATA_VERSION',
    'ROS_DISTRO',
    'make_qos_profile',
    'open_bag',
]

METADATA_VERSION: Final = 9
ROS_DISTRO: Final = 'jazzy'
STORAGE_IDENTIFIER: Final = 'mcap'
METADATA_FILENAME: Final = 'metadata.yaml'
ROS2_PROFILE: Final = 'ros2'
MESSAGE_ENCODING: Final = 'cdr'
SCHEMA_ENCODINGS: Final = ('ros2msg', 'ros2idl')
ROSBAG2_RECORD: Final = 'rosbag2'
_DELIMITER: Final = '=' * 80
_UINT64_MAX: Final = 2**64 - 1
_INFINITE: Final = {'sec': 9223372036, 'nsec': 854775807}
_QOS_KEYS: Final = (
    'history',
    'depth',
    'reliability',
    'durability',
    'deadline',
    'lifespan',
    'liveliness',
    'liveliness_lease_duration',
    'avoid_ros_namespace_conventions',
)
_QOS_TIME_KEYS: Final = ('deadline', 'lifespan', 'liveliness_lease_duration')
_QOS_ENUM_KEYS: Final = ('history', 'reliability', 'durability', 'liveliness')
# Errors rosbags raises for bad definitions or data.
_TYPE_ERRORS: Final = (TypesysError, SerdeError, ValueError, KeyError, IndexError, struct.error)


def _zstd_errors() -> tuple[type[Exception], ...]:
    """Return zstandard's error class if the package is installed."""
    try:
        from zstandard import ZstdError
    except ImportError:
        return ()
    return (ZstdError,)


# Errors the mcap library (and its zstd/lz4 decompressors) raise on damaged/truncated input.
_READ_ERRORS: Final[tuple[type[Exception], ...]] = (
    McapError,
    EOFError,
    OSError,
    ValueError,
    KeyError,
    IndexError,
    RuntimeError,
    struct.error,
    *_zstd_errors(),
)


class BagError(Exception):
    """A bag could not be written or read; the message names the path and the problem."""


def _project_version() -> str:
    """Return the installed hyst_lab version, or 'unknown' when running from a source tree."""
    try:
        return importlib_metadata.version('hyst_lab')
    except importlib_metadata.PackageNotFoundError:
        return str(getattr(sys.modules.get('hyst_lab'), '__version__', 'unknown'))


def _mcap_version() -> str:
    """Return the version of the mcap library."""
    try:
        return importlib_metadata.version('mcap')
    except importlib_metadata.PackageNotFoundError:
        return 'unknown'


LIBRARY: Final = f'hyst_lab.bag/{_project_version()} (mcap-python/{_mcap_version()})'


# --------------------------------------------------------------------------------------------
# QoS profiles in rosbag2's v9 YAML shape
# --------------------------------------------------------------------------------------------


def make_qos_profile(
    *,
    history: str = 'keep_last',
    depth: int = 10,
    reliability: str = 'reliable',
    durability: str = 'volatile',
    deadline_ns: int | None = None,
    lifespan_ns: int | None = None,
    liveliness: str = 'automatic',
    liveliness_lease_duration_ns: int | None = None,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """
    Build one offered QoS profile in rosbag2's metadata version 9 shape.

    Durations of ``None`` mean infinite (``RMW_DURATION_INFINITE``), which is what rosbag2
    records for default publishers.
    """
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': _qos_time(deadline_ns),
        'lifespan': _qos_time(lifespan_ns),
        'liveliness': liveliness,
        'liveliness_lease_duration': _qos_time(liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def _qos_time(nanoseconds: int | None) -> dict[str, int]:
    """Convert nanoseconds (None = infinite) to rosbag2's ``{sec, nsec}`` mapping."""
    if nanoseconds is None or nanoseconds >= 2**63 - 1:
        return dict(_INFINITE)
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def _normalize_qos_profiles(value: str | list[dict[str, Any]], where: str) -> list[dict[str, Any]]:
    """Validate offered QoS profiles given as rosbag2 YAML text or a list of dicts."""
    if isinstance(value, str):
        try:
            loaded = yaml.safe_load(value) if value.strip() else []
        except yaml.YAMLError as exc:
            raise BagError(f'{where}: offered_qos_profiles is not valid YAML: {exc}') from None
        value = [] if loaded is None else loaded
    if not isinstance(value, list):
        raise BagError(f'{where}: offered_qos_profiles must be a list of QoS mappings')
    return [_normalize_qos_profile(item, where) for item in value]


def _normalize_qos_profile(item: object, where: str) -> dict[str, Any]:
    """Validate one QoS mapping and return it with keys in rosbag2's order."""
    if not isinstance(item, Mapping):
        raise BagError(f'{where}: offered QoS profile must be a mapping, got {item!r}')
    missing = [key for key in _QOS_KEYS if key not in item]
    if missing:
        raise BagError(f'{where}: offered QoS profile lacks {", ".join(missing)}')
    out: dict[str, Any] = {}
    for key in _QOS_KEYS:
        val = item[key]
        if key in _QOS_ENUM_KEYS and not isinstance(val, str):
            raise BagError(f'{where}: QoS {key} must be a string such as "reliable", got {val!r}')
        if key in _QOS_TIME_KEYS:
            if not isinstance(val, Mapping) or set(val) != {'sec', 'nsec'}:
                raise BagError(f'{where}: QoS {key} must be a mapping with sec and nsec')
            val = {'sec': int(val['sec']), 'nsec': int(val['nsec'])}
        out[key] = val
    out['depth'] = int(out['depth'])
    out['avoid_ros_namespace_conventions'] = bool(out['avoid_ros_namespace_conventions'])
    return out


def _dump_yaml(data: object) -> str:
    """Dump YAML in block style keeping key order."""
    text: str = yaml.safe_dump(data, sort_keys=False, default_flow_style=False, allow_unicode=True)
    return text


def _check_str_mapping(data: Mapping[str, str] | None, what: str) -> dict[str, str]:
    """Return a plain str->str dict or raise BagError naming ``what``."""
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise BagError(f'{what} must be a mapping of str to str, got {type(data).__name__}')
    for key, val in data.items():
        if not isinstance(key, str) or not isinstance(val, str):
            raise BagError(f'{what} must map str to str; bad entry {key!r}: {val!r}')
    return dict(data)


# --------------------------------------------------------------------------------------------
# Message definitions
# --------------------------------------------------------------------------------------------


def _jazzy_typestore() -> Typestore:
    """Return a fresh typestore preloaded with the ROS 2 Jazzy types (safe to extend)."""
    return get_typestore(Stores.ROS2_JAZZY)


@functools.lru_cache(maxsize=1)
def _shared_jazzy_typestore() -> Typestore:
    """Return one shared Jazzy typestore for look-ups only (never register into it)."""
    return _jazzy_typestore()


# rosbag2_cpp local_message_definition_source.cpp: field types of a .msg definition.
_MSG_FIELD_TYPE: Final = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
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


def build_msgdef(type_name: str, load: Callable[[str], str]) -> str:
    """
    Assemble the full ros2msg definition of ``type_name`` from ``.msg`` sources.

    ``load('pkg/msg/Type')`` returns the text of that ``.msg`` file.  Dependencies follow the
    main text depth-first, each after ``'=' * 80`` and ``MSG: <name as written>`` lines, as
    rosbag2's LocalMessageDefinitionSource does.
    """
    seen: set[str] = set()

    def full_name(name: str) -> str:
        match = _TYPE_NAME.match(name)
        if match is None:
            raise BagError(f'message type name {name!r} not understood')
        return f'{match.group(1)}/msg/{match.group(2)}'

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'definition of {type_name} nests too deeply')
        package = full_name(name).split('/')[0]
        text = load(full_name(name))
        deps = set()
        for found in _MSG_FIELD_TYPE.findall(text):
            if found not in _PRIMITIVES:
                deps.add(found if '/' in found else f'{package}/{found}')
        out = text
        for dep in sorted(deps):
            if full_name(dep) not in seen:
                seen.add(full_name(dep))
                out += f'\n{_DELIMITER}\nMSG: {dep}\n' + append(dep, depth - 1)
        return out

    seen.add(full_name(type_name))
    return append(type_name, 50)


def has_builtin_definition(type_name: str) -> bool:
    """Whether BagWriter knows ``type_name`` without ``msgdef`` (a ROS 2 Jazzy type in rosbags)."""
    return type_name in _shared_jazzy_typestore().fielddefs


def _msgdef_for(type_name: str, msgdef: str | None, where: str) -> tuple[str, str]:
    """
    Return ``(ros2msg full text, RIHS01 hash)`` for ``type_name``.

    Without ``msgdef`` the definition comes from the rosbags Jazzy typestore; the text is the main
    definition followed by ``'=' * 80`` / ``MSG: pkg/Type`` blocks for every dependency, the
    format rosbag2_storage_mcap writes (docs/message_definition_encoding.md in rosbag2).
    """
    store = _shared_jazzy_typestore() if msgdef is None else _jazzy_typestore()
    if msgdef is not None:
        try:
            store.register(get_types_from_msg(msgdef, type_name))
        except _TYPE_ERRORS as exc:
            raise BagError(f'{where}: invalid msgdef for {type_name}: {exc}') from None
    elif type_name not in store.fielddefs:
        raise BagError(
            f'{where}: unknown message type {type_name!r} (not a ROS 2 Jazzy type known to '
            'rosbags); pass msgdef= with its full .msg definition'
        )
    try:
        text, _ = store.generate_msgdef(type_name, ros_version=2)
        rihs01 = store.hash_rihs01(type_name)
    except _TYPE_ERRORS as exc:  # missing dependency definitions end up here
        raise BagError(f'{where}: cannot build definition of {type_name}: {exc}') from None
    return (msgdef if msgdef is not None else text), rihs01


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------


@dataclass
class _Topic:
    """Per-topic bookkeeping of the writer."""

    name: str
    type_name: str
    channel_id: int
    offered_qos_profiles: list[dict[str, Any]]
    type_description_hash: str
    count: int = 0


def _module_available(name: str) -> bool:
    """Return whether the (top-level) module ``name`` can be imported."""
    return importlib.util.find_spec(name) is not None


def _compression_type(name: str | None) -> CompressionType:
    """Map a compression name to the mcap enum; None selects zstd, else lz4, else none."""
    available = {'none': CompressionType.NONE}
    if _module_available('zstandard'):
        available['zstd'] = CompressionType.ZSTD
    if _module_available('lz4'):
        available['lz4'] = CompressionType.LZ4
    if name is None:
        name = next(n for n in ('zstd', 'lz4', 'none') if n in available)
    if name not in ('zstd', 'lz4', 'none'):
        raise BagError(f'unknown compression {name!r}; use zstd, lz4 or none')
    if name not in available:
        raise BagError(f'compression {name!r} is not available (python package missing)')
    return available[name]


class BagWriter:
    """
    Write a rosbag2 Jazzy bag directory with a single MCAP storage file.

    Not thread-safe: call it from one thread.  ``close()`` may be called re-entrantly (e.g. from a
    signal handler interrupting ``write()``); it then takes effect when the interrupted call
    returns, so no lock can deadlock and the file is never left half-written by the handler.
    """

    def __init__(
        self,
        bag_dir: Path,
        *,
        custom_data: Mapping[str, str] | None = None,
        compression: str | None = None,
        chunked: bool = True,
        chunk_size: int = 1024 * 1024,
    ) -> None:
        """
        Create ``bag_dir`` and start ``<bag_dir>/<bag_dir.name>_0.mcap``.

        ``compression`` is 'zstd', 'lz4', 'none' or None (zstd if available, else lz4, else
        none); it only applies when ``chunked``.  Raises BagError if ``bag_dir`` exists and is
        not an empty directory.
        """
        self.bag_dir = Path(bag_dir)
        self.custom_data = _check_str_mapping(custom_data, f'{self.bag_dir}: custom_data')
        comp = _compression_type(compression) if chunked else CompressionType.NONE
        self._make_dir()
        self.mcap_path = self.bag_dir / f'{self.bag_dir.resolve().name}_0.mcap'
        self._file: BinaryIO = open(self.mcap_path, 'xb')  # closed in close()
        self._mcap = McapWriter(
            self._file, chunk_size=chunk_size, compression=comp, use_chunking=chunked
        )
        self._mcap.start(profile=ROS2_PROFILE, library=LIBRARY)
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._busy = False
        self._close_pending = False
        self._closed = False

    def _make_dir(self) -> None:
        """Create the bag directory; refuse a non-empty existing path."""
        path = self.bag_dir
        if path.exists() and not path.is_dir():
            raise BagError(f'{path}: exists and is not a directory')
        if path.is_dir() and any(path.iterdir()):
            raise BagError(f'{path}: bag directory exists and is not empty')
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f'{path}: cannot create bag directory: {exc}') from None

    # -- context manager -----------------------------------------------------------------------

    def __enter__(self) -> Self:
        """Return self."""
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close the bag (also on error, so whatever was written stays readable)."""
        self.close()

    # -- properties ----------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        """Whether close() has completed."""
        return self._closed

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return {name: topic.count for name, topic in self._topics.items()}

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics, name -> type."""
        return {name: topic.type_name for name, topic in self._topics.items()}

    # -- writing -------------------------------------------------------------------------------

    def _check_open(self, what: str) -> None:
        """Raise BagError if the bag is closed (or closing)."""
        if self._closed or self._close_pending:
            raise BagError(f'{self.mcap_path}: cannot {what}: bag is closed')

    def add_topic(
        self,
        name: str,
        type_name: str,
        offered_qos_profiles: str | list[dict[str, Any]],
        *,
        msgdef: str | None = None,
    ) -> None:
        """
        Register topic ``name`` of ``type_name`` (e.g. 'sensor_msgs/msg/JointState').

        ``offered_qos_profiles`` is rosbag2 YAML text or a list of mappings as returned by
        make_qos_profile().  ``msgdef`` (full ros2msg text) is needed only for types rosbags does
        not know.
        """
        self._check_open('add topic')
        where = f'{self.mcap_path}: topic {name}'
        if name in self._topics:
            raise BagError(f'{where}: topic already added')
        profiles = _normalize_qos_profiles(offered_qos_profiles, where)
        text, rihs01 = _msgdef_for(type_name, msgdef, where)
        self._busy = True
        try:
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                schema_id = self._mcap.register_schema(type_name, 'ros2msg', text.encode())
                self._schemas[type_name] = schema_id
            channel_id = self._mcap.register_channel(
                name,
                MESSAGE_ENCODING,
                schema_id,
                {'offered_qos_profiles': _dump_yaml(profiles), 'topic_type_hash': rihs01},
            )
            self._topics[name] = _Topic(name, type_name, channel_id, profiles, rihs01)
        finally:
            self._busy = False
        self._run_pending_close()

    def write(
        self,
        topic: str,
        cdr: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """
        Append one CDR-serialized message of ``topic``.

        ``log_time_ns`` is the receive time (rosbag2 ``recv_timestamp``), ``publish_time_ns`` the
        send time (defaults to ``log_time_ns``).  The MCAP sequence is a per-topic counter
        starting at 1 in write order.
        """
        self._check_open('write')
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f'{self.mcap_path}: write to unknown topic {topic!r}; add_topic first')
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        for label, stamp in (('log_time_ns', log_time_ns), ('publish_time_ns', publish)):
            if not isinstance(stamp, int) or not 0 <= stamp <= _UINT64_MAX:
                raise BagError(f'{self.mcap_path}: topic {topic}: bad {label} {stamp!r}')
        self._busy = True
        try:
            self._mcap.add_message(
                entry.channel_id,
                log_time=log_time_ns,
                data=bytes(cdr),
                publish_time=publish,
                sequence=(entry.count + 1) & 0xFFFFFFFF,
            )
            entry.count += 1
            self._start_ns = (
                log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
            )
            self._end_ns = max(self._end_ns, log_time_ns)
        finally:
            self._busy = False
        self._run_pending_close()

    def add_mcap_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add an MCAP Metadata record ``name`` with str->str ``data``."""
        self._check_open('add metadata')
        where = f'{self.mcap_path}: metadata {name!r}'
        if name == ROSBAG2_RECORD:
            raise BagError(f'{where}: name is reserved for the rosbag2 storage metadata')
        if not isinstance(name, str) or not name:
            raise BagError(f'{where}: name must be a non-empty string')
        clean = _check_str_mapping(data, where)
        self._busy = True
        try:
            self._mcap.add_metadata(name, clean)
        finally:
            self._busy = False
        self._run_pending_close()

    # -- closing -------------------------------------------------------------------------------

    def _run_pending_close(self) -> None:
        """Perform a close() that was requested while a write was in progress."""
        if self._close_pending and not self._closed:
            self._close_pending = False
            self.close()

    def close(self) -> None:
        """
        Finish the MCAP (summary, statistics), fsync it and write metadata.yaml.

        Idempotent.  If called while another method of this writer is running (signal handler),
        the close is deferred until that method returns.
        """
        if self._closed:
            return
        if self._busy:
            self._close_pending = True
            return
        self._closed = True
        info = self.bagfile_information()
        try:
            self._mcap.add_metadata(ROSBAG2_RECORD, {'serialized_metadata': _dump_yaml(info)})
            self._mcap.finish()  # type: ignore[no-untyped-call]
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()
        self._write_metadata_yaml({'rosbag2_bagfile_information': info})

    def _write_metadata_yaml(self, document: dict[str, Any]) -> None:
        """Write metadata.yaml atomically (temporary file + rename)."""
        target = self.bag_dir / METADATA_FILENAME
        tmp = target.with_name(METADATA_FILENAME + '.tmp')
        with open(tmp, 'w', encoding='utf-8') as stream:
            stream.write(_dump_yaml(document))
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, target)

    def bagfile_information(self) -> dict[str, Any]:
        """
        Return the ``rosbag2_bagfile_information`` mapping (rosbag2 Jazzy, version 9).

        Keys and nesting follow rosbag2_storage/include/rosbag2_storage/yaml.hpp (jazzy branch).
        """
        start = self._start_ns or 0
        duration = self._end_ns - start if self._start_ns is not None else 0
        count = sum(topic.count for topic in self._topics.values())
        file_name = self.mcap_path.name
        return {
            'version': METADATA_VERSION,
            'storage_identifier': STORAGE_IDENTIFIER,
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': topic.name,
                        'type': topic.type_name,
                        'serialization_format': MESSAGE_ENCODING,
                        'offered_qos_profiles': topic.offered_qos_profiles,
                        'type_description_hash': topic.type_description_hash,
                    },
                    'message_count': topic.count,
                }
                for topic in self._topics.values()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [file_name],
            'files': [
                {
                    'path': file_name,
                    'starting_time': {'nanoseconds_since_epoch': start},
                    'duration': {'nanoseconds': duration},
                    'message_count': count,
                }
            ],
            'custom_data': dict(self.custom_data),
            'ros_distro': ROS_DISTRO,
        }


# --------------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BagMessage:
    """One recorded message; ``msg`` is deserialized on first access."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    cdr: bytes
    _decode: Callable[[bytes, str], object] = field(repr=False, compare=False)

    @cached_property
    def msg(self) -> Any:
        """The message deserialized with the rosbags typestore (Jazzy types + bag schemas)."""
        return self._decode(self.cdr, self.type_name)


class _Types:
    """Lazily builds deserializers from the schemas stored in the bag (Jazzy types as base)."""

    def __init__(self, path: Path, schemas: Mapping[str, tuple[str, str]]) -> None:
        """Keep ``schemas``: type name -> (schema encoding, schema text)."""
        self._path = path
        self._schemas = dict(schemas)
        self._private: dict[str, Typestore] = {}
        self._ready: set[str] = set()

    @cached_property
    def _store(self) -> Typestore:
        """The bag's own extensible typestore (created on first use: it takes ~0.1 s)."""
        return _jazzy_typestore()

    def deserialize(self, cdr: bytes, type_name: str) -> object:
        """Deserialize ``cdr`` as ``type_name``."""
        store = self._store_for(type_name)
        try:
            return store.deserialize_cdr(cdr, type_name)
        except (*_TYPE_ERRORS, UnicodeDecodeError) as exc:
            raise BagError(f'{self._path}: cannot deserialize {type_name}: {exc}') from None

    def _store_for(self, type_name: str) -> Typestore:
        """Return the typestore that holds the bag's definition of ``type_name``."""
        if type_name in self._private:
            return self._private[type_name]
        if type_name not in self._ready:
            self._prepare(type_name)
        return self._private.get(type_name, self._store)

    def _prepare(self, type_name: str) -> None:
        """Register the bag's schema for ``type_name``; fall back to the Jazzy definition."""
        encoding, text = self._schemas.get(type_name, ('', ''))
        if not text.strip():
            if type_name not in self._store.fielddefs:
                raise BagError(f'{self._path}: no definition for message type {type_name}')
            self._ready.add(type_name)
            return
        typs = self._parse(type_name, encoding, text)
        try:
            self._store.register(typs)
        except _TYPE_ERRORS:  # differs from the Jazzy definition: keep it separate
            private = get_typestore(Stores.EMPTY)
            try:
                private.register(typs)
            except _TYPE_ERRORS as exc:
                raise BagError(f'{self._path}: bad schema for {type_name}: {exc}') from None
            self._private[type_name] = private
        self._ready.add(type_name)

    def _parse(self, type_name: str, encoding: str, text: str) -> dict[str, Any]:
        """Parse a ros2msg or ros2idl schema text into a rosbags types dict."""
        try:
            if encoding == 'ros2msg':
                return dict(get_types_from_msg(text, type_name))
            typs: dict[str, Any] = {}
            sep = _DELIMITER + '\n'
            if text.startswith(sep + 'IDL: '):
                for block in text.split(sep)[1:]:
                    typs.update(get_types_from_idl(block.split('\n', 1)[1]))
            else:
                typs.update(get_types_from_idl(text))
            return typs
        except _TYPE_ERRORS as exc:
            raise BagError(
                f'{self._path}: cannot parse {encoding} schema of {type_name}: {exc}'
            ) from None


@dataclass
class _McapFile:
    """What open_bag learned about one MCAP file."""

    path: Path
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    counts: dict[int, int]
    metadata: dict[str, dict[str, str]]
    indexed: bool  # summary with chunk indexes/statistics present (False: scan linearly)
    truncated: bool = False


def _open_mcap_stream(path: Path) -> BinaryIO:
    """Open ``path`` for reading or raise BagError."""
    try:
        return open(path, 'rb')
    except OSError as exc:
        raise BagError(f'{path}: cannot open: {exc.strerror}') from None


def _describe(exc: BaseException) -> str:
    """Return ``'ExcType: message'`` (some mcap errors have an empty message)."""
    text = str(exc)
    return f'{type(exc).__name__}: {text}' if text else type(exc).__name__


def _scan_records(path: Path, stream: BinaryIO) -> tuple[list[Any], bool]:
    """Read all records linearly; stop at the first damaged record (crash-truncated file)."""
    records: list[Any] = []
    stream.seek(0)
    try:
        records.extend(StreamReader(stream, record_size_limit=1 << 32).records)
    except _READ_ERRORS as exc:
        if not records:
            raise BagError(f'{path}: not a readable MCAP file: {_describe(exc)}') from None
        return records, True
    return records, not any(isinstance(rec, Footer) for rec in records)


def _load_mcap(path: Path) -> _McapFile:
    """Read header, schemas, channels, counts and metadata records of one MCAP file."""
    with _open_mcap_stream(path) as stream:
        magic = stream.read(8)
        if magic != b'\x89MCAP0\r\n':
            raise BagError(f'{path}: not an MCAP file (bad magic {magic!r})')
        stream.seek(0)
        reader = make_reader(stream)
        try:
            header = reader.get_header()
            summary = reader.get_summary()
        except _READ_ERRORS:
            summary, header = None, None
        if header is not None and summary is not None and summary.statistics is not None:
            _check_header(path, header)
            counts = dict(summary.statistics.channel_message_counts)
            meta = {rec.name: dict(rec.metadata) for rec in reader.iter_metadata()}
            result = _McapFile(
                path,
                dict(summary.schemas),
                dict(summary.channels),
                counts,
                meta,
                indexed=bool(summary.chunk_indexes),
            )
        else:
            result = _load_by_scan(path, stream)
    _check_channels(result)
    return result


def _load_by_scan(path: Path, stream: BinaryIO) -> _McapFile:
    """Build an _McapFile from a linear scan (no summary, e.g. after a crash)."""
    records, truncated = _scan_records(path, stream)
    if not records or not isinstance(records[0], Header):
        raise BagError(f'{path}: MCAP file has no header record')
    _check_header(path, records[0])
    result = _McapFile(path, {}, {}, {}, {}, indexed=False, truncated=truncated)
    for rec in records:
        if isinstance(rec, Schema):
            result.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            result.channels[rec.id] = rec
        elif isinstance(rec, Message):
            result.counts[rec.channel_id] = result.counts.get(rec.channel_id, 0) + 1
        elif isinstance(rec, Metadata):
            result.metadata[rec.name] = dict(rec.metadata)
    return result


def _check_header(path: Path, header: Header) -> None:
    """Require the ros2 MCAP profile."""
    if header.profile != ROS2_PROFILE:
        raise BagError(f'{path}: MCAP profile is {header.profile!r}, expected {ROS2_PROFILE!r}')


def _check_channels(mcap: _McapFile) -> None:
    """Require cdr messages and ros2msg/ros2idl schemas on every channel."""
    for channel in mcap.channels.values():
        where = f'{mcap.path}: topic {channel.topic}'
        if channel.message_encoding != MESSAGE_ENCODING:
            raise BagError(
                f'{where}: unknown message encoding {channel.message_encoding!r}, '
                f'expected {MESSAGE_ENCODING!r}'
            )
        schema = mcap.schemas.get(channel.schema_id)
        if schema is None:
            raise BagError(f'{where}: channel has no schema (schema id {channel.schema_id})')
        if schema.encoding not in SCHEMA_ENCODINGS and schema.data:
            raise BagError(
                f'{where}: unknown schema encoding {schema.encoding!r}, expected '
                f'one of {", ".join(SCHEMA_ENCODINGS)}'
            )


def _message_key(item: tuple[int, int, int, BagMessage]) -> tuple[int, int, int]:
    """Sort key: log time, then file index, then position in file (stable receive order)."""
    return item[0], item[1], item[2]


class Bag:
    """A rosbag2 bag directory or bare ros2 MCAP file opened for reading (see open_bag)."""

    def __init__(
        self,
        path: Path,
        files: list[_McapFile],
        bag_metadata: dict[str, Any] | None,
    ) -> None:
        """Use open_bag() instead of constructing a Bag directly."""
        self.path = path
        self._files = files
        self.bag_metadata = bag_metadata
        self.topics = self._collect_topics()
        self.message_counts = self._collect_counts()
        self.mcap_metadata: dict[str, dict[str, str]] = {}
        for mcap in files:
            self.mcap_metadata.update(mcap.metadata)
        self.custom_data = self._collect_custom_data()
        schemas = {
            schema.name: (schema.encoding, schema.data.decode('utf-8', 'replace'))
            for mcap in files
            for schema in mcap.schemas.values()
        }
        self._types = _Types(path, schemas)

    @property
    def files(self) -> list[Path]:
        """The MCAP storage files of the bag."""
        return [mcap.path for mcap in self._files]

    @property
    def truncated(self) -> bool:
        """True if a storage file lacked its summary/footer (e.g. the recorder was killed)."""
        return any(mcap.truncated for mcap in self._files)

    @property
    def offered_qos_profiles(self) -> dict[str, list[dict[str, Any]]]:
        """Offered QoS profiles per topic from the MCAP channel metadata (rosbag2 v9 shape)."""
        out: dict[str, list[dict[str, Any]]] = {}
        for mcap in self._files:
            for channel in mcap.channels.values():
                text = channel.metadata.get('offered_qos_profiles', '')
                try:
                    loaded = yaml.safe_load(text) if text.strip() else []
                except yaml.YAMLError:
                    loaded = []
                out.setdefault(channel.topic, loaded if isinstance(loaded, list) else [])
        return out

    def _collect_topics(self) -> dict[str, str]:
        """Topic -> type from the MCAP channels and schemas."""
        topics: dict[str, str] = {}
        for mcap in self._files:
            for channel in mcap.channels.values():
                type_name = mcap.schemas[channel.schema_id].name
                known = topics.setdefault(channel.topic, type_name)
                if known != type_name:
                    raise BagError(
                        f'{self.path}: topic {channel.topic} has two types: '
                        f'{known} and {type_name}'
                    )
        return topics

    def _collect_counts(self) -> dict[str, int]:
        """Topic -> number of messages (MCAP Statistics, or counted when scanning)."""
        counts = dict.fromkeys(self.topics, 0)
        for mcap in self._files:
            for channel_id, count in mcap.counts.items():
                channel = mcap.channels.get(channel_id)
                if channel is not None:
                    counts[channel.topic] += count
        return counts

    def _collect_custom_data(self) -> dict[str, str]:
        """custom_data from metadata.yaml, else from the MCAP 'rosbag2' metadata record."""
        info = self.bag_metadata
        if info is None:
            text = self.mcap_metadata.get(ROSBAG2_RECORD, {}).get('serialized_metadata', '')
            with contextlib.suppress(yaml.YAMLError):
                loaded = yaml.safe_load(text) if text else None
                info = loaded if isinstance(loaded, dict) else None
        data = (info or {}).get('custom_data') or {}
        if not isinstance(data, Mapping):
            raise BagError(f'{self.path}: custom_data is not a mapping')
        return {str(key): '' if val is None else str(val) for key, val in data.items()}

    def messages(
        self, topics: Iterable[str] | None = None, *, order: str = 'log_time'
    ) -> Iterator[BagMessage]:
        """
        Yield the messages of ``topics`` (default: all; unknown names raise BagError).

        ``order='log_time'`` (default) sorts by log time, ties keeping the order in which they
        were written; ``order='write'`` yields them as stored, i.e. in the recorder's receive
        order (file after file).
        """
        if order not in ('log_time', 'write'):
            raise BagError(f"{self.path}: order must be 'log_time' or 'write', not {order!r}")
        wanted = None if topics is None else set(topics)
        if wanted is not None and (unknown := sorted(wanted - set(self.topics))):
            raise BagError(f'{self.path}: no such topic(s) in bag: {", ".join(unknown)}')
        by_time = order == 'log_time'
        streams = [
            self._iter_file(index, mcap, wanted, by_time) for index, mcap in enumerate(self._files)
        ]
        merged = heapq.merge(*streams, key=_message_key) if by_time else itertools.chain(*streams)
        for *_, message in merged:
            yield message

    def _iter_file(
        self, index: int, mcap: _McapFile, wanted: set[str] | None, by_time: bool
    ) -> Iterator[tuple[int, int, int, BagMessage]]:
        """Yield (log_time, file index, position, message) of one file."""
        if mcap.indexed:
            pairs = self._iter_indexed(mcap, wanted, by_time)
        else:
            pairs = self._iter_scan(mcap, wanted, by_time)
        for position, (channel, message) in enumerate(pairs):
            yield message.log_time, index, position, self._wrap(mcap, channel, message)

    def _iter_indexed(
        self, mcap: _McapFile, wanted: set[str] | None, by_time: bool
    ) -> Iterator[tuple[Channel, Message]]:
        """Iterate an indexed file with the mcap library (log-time order has stable ties)."""
        with _open_mcap_stream(mcap.path) as stream:
            reader = make_reader(stream)
            try:
                for _, channel, message in reader.iter_messages(
                    topics=None if wanted is None else sorted(wanted), log_time_order=by_time
                ):
                    yield channel, message
            except _READ_ERRORS as exc:
                raise BagError(f'{mcap.path}: damaged MCAP file: {_describe(exc)}') from None

    def _iter_scan(
        self, mcap: _McapFile, wanted: set[str] | None, by_time: bool
    ) -> Iterator[tuple[Channel, Message]]:
        """Iterate a summary-less or truncated file by a linear scan."""
        with _open_mcap_stream(mcap.path) as stream:
            records, _ = _scan_records(mcap.path, stream)
        pairs = [
            (mcap.channels[rec.channel_id], rec)
            for rec in records
            if isinstance(rec, Message) and rec.channel_id in mcap.channels
        ]
        if wanted is not None:
            pairs = [pair for pair in pairs if pair[0].topic in wanted]
        if by_time:
            pairs.sort(key=lambda pair: pair[1].log_time)  # stable: keeps file order for ties
        yield from pairs

    def _wrap(self, mcap: _McapFile, channel: Channel, message: Message) -> BagMessage:
        """Build a BagMessage from mcap records."""
        return BagMessage(
            topic=channel.topic,
            type_name=mcap.schemas[channel.schema_id].name,
            log_time_ns=message.log_time,
            publish_time_ns=message.publish_time,
            sequence=message.sequence,
            cdr=bytes(message.data),
            _decode=self._types.deserialize,
        )


def _load_metadata_yaml(path: Path) -> dict[str, Any]:
    """Parse ``metadata.yaml`` and return its ``rosbag2_bagfile_information`` mapping."""
    try:
        document = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BagError(f'{path}: cannot read rosbag2 metadata: {exc}') from None
    info = document.get('rosbag2_bagfile_information') if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise BagError(f'{path}: not rosbag2 metadata (no rosbag2_bagfile_information mapping)')
    storage = info.get('storage_identifier')
    if storage != STORAGE_IDENTIFIER:
        raise BagError(
            f'{path}: storage_identifier is {storage!r}; only {STORAGE_IDENTIFIER!r} '
            'bags are supported'
        )
    if info.get('compression_mode'):
        raise BagError(
            f'{path}: compression_mode {info["compression_mode"]!r} is not supported '
            '(MCAP chunk compression is)'
        )
    return info


_SPLIT_INDEX = re.compile(r'_(\d+)\.mcap$')


def _split_key(path: Path) -> tuple[int, str]:
    """Sort storage files by their rosbag2 split index ``_<n>.mcap``."""
    match = _SPLIT_INDEX.search(path.name)
    return (int(match.group(1)) if match else -1, path.name)


def _storage_files(bag_dir: Path, info: dict[str, Any] | None) -> list[Path]:
    """Return the MCAP files of a bag directory, from metadata.yaml or by listing."""
    if info is not None:
        names = info.get('relative_file_paths') or []
        if not isinstance(names, list) or not names:
            raise BagError(f'{bag_dir / METADATA_FILENAME}: relative_file_paths is empty')
        files = [bag_dir / str(name) for name in names]
        for file in files:
            if not file.is_file():
                raise BagError(f'{file}: storage file listed in metadata.yaml is missing')
        return files
    files = sorted(bag_dir.glob('*.mcap'), key=_split_key)
    if not files:
        raise BagError(f'{bag_dir}: not a rosbag2 bag: no {METADATA_FILENAME} and no .mcap files')
    return files


def open_bag(path: Path) -> Bag:
    """
    Open a rosbag2 bag directory (metadata.yaml + MCAP files) or a bare ``.mcap`` file.

    A directory without metadata.yaml (e.g. recorder killed before close) is read from its
    ``*.mcap`` files.  Raises BagError naming the path and the problem.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag file or directory')
    info: dict[str, Any] | None = None
    if path.is_dir():
        meta_path = path / METADATA_FILENAME
        if meta_path.is_file():
            info = _load_metadata_yaml(meta_path)
        files = _storage_files(path, info)
    else:
        files = [path]
    return Bag(path, [_load_mcap(file) for file in files], info)
