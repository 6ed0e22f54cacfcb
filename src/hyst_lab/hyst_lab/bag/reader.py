"""
Reading rosbag2 MCAP bags through rosbags; mcap's stream reader for files without a summary.

``open_bag`` takes a rosbag2 directory (metadata.yaml + storage files: rosbags' ``Reader``), a
bare ``.mcap`` file of any ros2-profile writer, or what a killed recorder leaves (no
metadata.yaml, an MCAP file without summary, cut anywhere): such files are read linearly with
mcap's ``StreamReader`` up to their last complete record.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
import heapq
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple
import weakref

from mcap.reader import make_reader
from mcap.records import Channel, DataEnd, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import Reader
import yaml

from hyst_lab.bag.errors import BagError, describe, READ_ERRORS, TYPE_ERRORS
from hyst_lab.bag.msgdefs import typestore_for
from hyst_lab.bag.writer import METADATA_FILENAME, ROSBAG2_RECORD

# What a source yields: messages (a key object, log time, CDR bytes) and id(key) -> topic.
_Source = tuple[Iterator[tuple[Any, int, bytes]], dict[int, str]]
_FORMATS = {MessageDefinitionFormat.MSG: 'ros2msg', MessageDefinitionFormat.IDL: 'ros2idl'}


class BagMessage(NamedTuple):
    """One recorded message; ``msg`` deserializes it (on each access: keep the result)."""

    topic: str
    type_name: str
    log_time_ns: int
    cdr: bytes
    decode: Callable[[bytes], object]

    @property
    def msg(self) -> Any:
        """Return the message, deserialized with the bag's definition of its type."""
        return self.decode(self.cdr)


@dataclass
class Topic:
    """One topic of a bag: type, its definition (schema encoding and text), message count."""

    type_name: str
    encoding: str
    schema: str
    count: int = 0


def _decoder(path: Path, topic: Topic) -> Callable[[bytes], object]:
    """Return a function that deserializes the CDR bytes of the topic's type."""
    name = topic.type_name
    try:
        store = typestore_for(name, topic.encoding, topic.schema)
    except BagError as exc:
        raise BagError(f'{path}: {exc}') from None
    msgdef = store.get_msgdef(name)
    little, cls = msgdef.deserialize_cdr_le, msgdef.cls

    def decode(cdr: bytes) -> object:
        try:
            if cdr[:2] == b'\x00\x01':  # little-endian CDR: rosbags' own step, minus the checks
                return little(cdr[4:], 0, cls, store)[0]
            return store.deserialize_cdr(cdr, name)
        except TYPE_ERRORS as exc:
            raise BagError(f'{path}: cannot deserialize {name}: {exc}') from None

    return decode


class Bag:
    """A bag opened for reading (see :func:`open_bag`)."""

    def __init__(
        self,
        path: Path,
        topics: dict[str, Topic],
        mcap_metadata: dict[str, dict[str, str]],
        custom_data: dict[str, str] | None,
        truncated: bool,
        iterate: Callable[[set[str] | None], _Source],
    ) -> None:
        """Use open_bag() instead."""
        self.path, self._topics, self._iterate = path, topics, iterate
        self.topics = {name: t.type_name for name, t in topics.items()}
        self.message_counts = {name: t.count for name, t in topics.items()}
        self.mcap_metadata = mcap_metadata
        if custom_data is None:  # a bare rosbag2 storage file: its 'rosbag2' record
            try:
                info = yaml.safe_load(
                    mcap_metadata.get(ROSBAG2_RECORD, {}).get('serialized_metadata', '') or 'null'
                )
            except yaml.YAMLError:
                info = None
            data = info.get('custom_data') if isinstance(info, dict) else None
            custom_data = {str(k): str(v or '') for k, v in (data or {}).items()}
        self.custom_data = custom_data
        self.truncated = truncated  # a storage file ended before its summary

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Yield the messages of ``topics`` (default: all) by log time, ties in write order."""
        wanted = None if topics is None else set(topics)
        if wanted is not None and (unknown := sorted(wanted - set(self.topics))):
            raise BagError(f'{self.path}: no such topic(s) in bag: {", ".join(unknown)}')
        decoders = {
            name: _decoder(self.path, t)
            for name, t in self._topics.items()
            if wanted is None or name in wanted
        }
        raw, keys = self._iterate(wanted)
        by_key = {
            key: (name, self.topics[name], decoders[name])
            for key, name in keys.items()
            if name in decoders
        }
        make = BagMessage._make  # tuple.__new__: the cheapest way to build one per message
        try:
            for key, log_time, data in raw:
                name, type_name, decode = by_key[id(key)]
                yield make((name, type_name, log_time, data, decode))
        except READ_ERRORS as exc:
            raise BagError(f'{self.path}: damaged bag: {describe(exc)}') from None


def _add(path: Path, topics: dict[str, Topic], name: str, encoding: str, topic: Topic) -> Topic:
    """Add ``topic`` (CDR messages only) unless known; refuse a second type."""
    if encoding != 'cdr':
        raise BagError(
            f"{path}: topic {name}: unknown message encoding {encoding!r}, expected 'cdr'"
        )
    known = topics.setdefault(name, topic)
    if known.type_name != topic.type_name:
        raise BagError(
            f'{path}: topic {name} has two types: {known.type_name} and {topic.type_name}'
        )
    return known


def _open(path: Path) -> BinaryIO:
    try:
        return open(path, 'rb')  # noqa: SIM115 - the callers close it
    except OSError as exc:
        raise BagError(f'{path}: cannot open: {exc.strerror}') from None


def _with_rosbags(path: Path) -> Bag:
    """Open a rosbag2 directory, or an MCAP file with a summary, with rosbags' Reader."""
    reader = Reader(path)
    reader.open()
    try:
        topics: dict[str, Topic] = {}
        for conn in reader.connections:
            topic = Topic(conn.msgtype, _FORMATS.get(conn.msgdef.format, ''), conn.msgdef.data)
            fmt = getattr(conn.ext, 'serialization_format', '')
            _add(path, topics, conn.topic, fmt, topic).count += conn.msgcount
        meta: dict[str, dict[str, str]] = {}
        for file in sorted(path.glob('*.mcap')) if path.is_dir() else [path]:
            with _open(file) as stream:
                meta.update(
                    {r.name: dict(r.metadata) for r in make_reader(stream).iter_metadata()}
                )
        custom = reader.storage.metadata.custom if path.is_dir() else None
    except BaseException:
        reader.close()
        raise
    conns = list(reader.connections)

    def iterate(wanted: set[str] | None) -> _Source:
        chosen = [c for c in conns if wanted is None or c.topic in wanted]
        # rosbags yields the connection objects it was given: they are the keys.
        return reader.messages(chosen) if chosen else iter(()), {id(c): c.topic for c in chosen}

    bag = Bag(path, topics, meta, None if custom is None else dict(custom), False, iterate)
    weakref.finalize(bag, reader.close)  # the storage files stay open while the bag lives
    return bag


@dataclass
class Scan:
    """What a linear scan of one MCAP file found, up to its last complete record."""

    path: Path
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: bool = True  # no DataEnd record: the writer never finished


def scan_mcap(path: Path) -> Scan:
    """Read every complete record of ``path`` in file order (a killed writer's file too)."""
    scan, header = Scan(Path(path)), None
    add: dict[type, Callable[[Any], None]] = {
        Message: scan.messages.append,
        Channel: lambda r: scan.channels.update({r.id: r}),
        Schema: lambda r: scan.schemas.update({r.id: r}),
        Metadata: lambda r: scan.metadata.update({r.name: dict(r.metadata)}),
    }
    with _open(path) as stream:
        try:
            for rec in StreamReader(stream, record_size_limit=1 << 32).records:
                add.get(type(rec), lambda r: None)(rec)
                header = rec if isinstance(rec, Header) else header
                scan.truncated &= not isinstance(rec, DataEnd)
        except READ_ERRORS as exc:
            if header is None:
                raise BagError(f'{path}: not an MCAP file: {describe(exc)}') from None
    if header is None or header.profile != 'ros2':
        raise BagError(
            f"{path}: MCAP profile is {getattr(header, 'profile', None)!r}, expected 'ros2'"
        )
    return scan


def _by_scan(path: Path, files: list[Path]) -> Bag:
    """Open MCAP files without a summary (a killed recorder's) by a linear scan of each."""
    topics: dict[str, Topic] = {}
    meta: dict[str, dict[str, str]] = {}
    keys: dict[int, str] = {}  # the topic strings of the channels are the keys
    streams, truncated = [], False
    for index, scan in enumerate(scan_mcap(file) for file in files):
        meta.update(scan.metadata)
        truncated |= scan.truncated
        of: dict[int, tuple[str, Topic]] = {}
        for cid, channel in scan.channels.items():
            schema = scan.schemas.get(channel.schema_id)
            if schema is None:
                raise BagError(f'{scan.path}: topic {channel.topic}: channel has no schema')
            of[cid] = (
                channel.topic,
                _add(
                    path,
                    topics,
                    channel.topic,
                    channel.message_encoding,
                    Topic(schema.name, schema.encoding, schema.data.decode('utf-8', 'replace')),
                ),
            )
        rows = sorted(
            (m.log_time, index, pos, (of[m.channel_id][0], m.log_time, m.data))
            for pos, m in enumerate(scan.messages)
            if m.channel_id in of
        )
        keys.update({id(topic): topic for topic, _ in of.values()})
        for row in rows:
            topics[row[3][0]].count += 1
        streams.append(rows)

    def iterate(wanted: set[str] | None) -> _Source:
        merged = (row[3] for row in heapq.merge(*streams))
        return (r for r in merged if wanted is None or r[0] in wanted), keys

    return Bag(path, topics, meta, None, truncated, iterate)


def open_bag(path: Path) -> Bag:
    """
    Open a rosbag2 bag directory or a bare ros2 ``.mcap`` file for reading.

    A directory without metadata.yaml, or a file rosbags cannot open (no summary, cut short),
    is read by a linear scan. Raises BagError naming the path and the problem.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag file or directory')
    files = sorted(path.glob('*.mcap')) if path.is_dir() else [path]
    if path.is_dir() and not (path / METADATA_FILENAME).is_file():
        if not files:
            raise BagError(f'{path}: not a rosbag2 bag: no {METADATA_FILENAME} and no .mcap files')
        return _by_scan(path, files)
    try:
        return _with_rosbags(path)
    except READ_ERRORS as exc:
        if path.is_dir():
            raise BagError(f'{path}: {describe(exc)}') from None
    return _by_scan(path, files)
