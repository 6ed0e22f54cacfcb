"""Reading rosbag2 MCAP bags with rosbags (files cut short: mcap's StreamReader), and repair."""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
import os
from pathlib import Path
import shutil
from typing import Any, BinaryIO, Final, NamedTuple
import weakref

from mcap import stream_reader as mcap_stream_reader
from mcap.exceptions import McapError, UnsupportedCompressionError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Header, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, CRCValidationError, StreamReader
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.rosbag2 import storage_mcap as rosbags_mcap
from rosbags.rosbag2.metadata import parse_qos
import yaml

from hyst_lab.bag.errors import BagError
from hyst_lab.bag.msgdefs import TYPE_ERRORS, typestore_for
from hyst_lab.bag.writer import BagWriter, METADATA_FILENAME, ROSBAG2_RECORD

_Errors = tuple[type[Exception], ...]


def _zstd_errors() -> _Errors:
    """Return the ZstdError classes of the zstd modules that mcap and rosbags decompress with."""
    # mcap uses zstandard, rosbags backports.zstd (compression.zstd on Python 3.14): the
    # project imports neither itself, so their errors are taken from where they are used.
    found: list[type[Exception]] = []
    for module in (
        getattr(mcap_stream_reader, 'zstandard', None),
        getattr(rosbags_mcap, 'zstd', None),
    ):
        cls = getattr(module, 'ZstdError', None)
        if isinstance(cls, type) and issubclass(cls, Exception) and cls not in found:
            found.append(cls)
    return tuple(found)


# What the chunk decompressors raise for damaged data (lz4.frame: RuntimeError).
DECOMPRESS_ERRORS: Final[_Errors] = (*_zstd_errors(), RuntimeError, UnsupportedCompressionError)
# What mcap, its decompressors and rosbags raise for damaged files.
READ_ERRORS: Final[_Errors] = (
    McapError,
    ReaderError,
    EOFError,
    OSError,
    OverflowError,
    *DECOMPRESS_ERRORS,
    *TYPE_ERRORS,
)
_MAGIC_SIZE: Final = 8  # the MCAP magic before the first record


def describe(exc: BaseException) -> str:
    """Return ``'ExcType: message'`` (some library errors have an empty message)."""
    return f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__


def _chunk_records(file: Path, offset: int, chunk: Chunk) -> list[McapRecord]:
    """Return the records of the chunk at ``offset`` of ``file``; BagError if it is damaged."""
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except READ_ERRORS as exc:
        if isinstance(exc, CRCValidationError):
            what = 'does not match its checksum'
        elif isinstance(exc, DECOMPRESS_ERRORS):
            what = 'cannot be decompressed'
        else:  # decompressed without a checksum to check, but its records are garbage
            what = 'cannot be read'
        raise BagError(
            f'{file}: damaged bag: chunk at offset {offset} {what} ({describe(exc)})'
        ) from None


def _file_records(file: Path, stream: BinaryIO) -> Iterator[McapRecord]:
    """
    Yield the records of the MCAP ``stream`` (of ``file``) in file order, chunks broken up.

    A chunk that cannot be decompressed or fails its checksum raises BagError; a file cut
    short raises what mcap raises (a chunk is yielded only when all its bytes are there).
    """
    offset = _MAGIC_SIZE
    for rec in StreamReader(stream, emit_chunks=True, record_size_limit=1 << 32).records:
        if isinstance(rec, Chunk):
            yield from _chunk_records(file, offset, rec)
        else:
            yield rec
        offset = stream.tell()  # the reader stops after each record: the next one's offset


def _damaged_chunk(files: Iterable[Path]) -> BagError | None:
    """Return the BagError of the first chunk of ``files`` that is damaged, if one is."""
    for file in files:
        try:
            with open(file, 'rb') as stream:
                summary = make_reader(stream).get_summary()
                if summary is None or not summary.chunk_indexes:
                    stream.seek(0)
                    deque(_file_records(file, stream), maxlen=0)
                    continue
                for index in summary.chunk_indexes:
                    stream.seek(index.chunk_start_offset)
                    reader = StreamReader(stream, skip_magic=True, emit_chunks=True)
                    rec = next(iter(reader.records))
                    if isinstance(rec, Chunk):
                        _chunk_records(file, index.chunk_start_offset, rec)
        except BagError as exc:
            return exc
        except READ_ERRORS:  # damaged elsewhere (its summary): not a chunk to name
            continue
    return None


def _has_metadata(bag_dir: Path) -> bool:
    """Whether ``bag_dir`` has a metadata.yaml with content (an empty one counts as none)."""
    file = bag_dir / METADATA_FILENAME
    try:
        return file.is_file() and bool(file.read_bytes().strip())
    except OSError:  # unreadable: rosbags reports it
        return True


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
    count: int

    def decoder(self, path: Path) -> Callable[[bytes], object]:
        """Return a function that deserializes the CDR bytes of the topic's type."""
        name = self.type_name
        try:
            store = typestore_for(name, self.encoding, self.schema)
        except BagError as exc:
            raise BagError(f'{path}: {exc}') from None
        msgdef = store.get_msgdef(name)
        little, cls = msgdef.deserialize_cdr_le, msgdef.cls

        def decode(cdr: bytes) -> object:
            try:
                if cdr[:2] == b'\x00\x01':  # little-endian: rosbags' own step, no checks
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
        conns: list[tuple[Any, str, Topic]],
        stream: Callable[[list[Any]], Iterator[tuple[Any, int, bytes]]],
        mcap_metadata: dict[str, dict[str, str]],
        custom_data: dict[str, str] | None,
        truncated: bool,
        files: Sequence[Path] = (),
    ) -> None:
        """
        Use open_bag(); ``stream`` yields (key, log time, CDR) of ``conns``' keys (.topic).

        ``files``: the storage files that ``stream`` reads (to name a damaged one).
        """
        self.path, self._conns, self._stream = path, conns, stream
        self._files = tuple(files)
        self._topics: dict[str, Topic] = {}
        for key, encoding, topic in conns:
            name = key.topic
            if encoding != 'cdr':
                raise BagError(f'{path}: topic {name}: unknown message encoding {encoding!r}')
            known = self._topics.setdefault(name, replace(topic, count=0))
            if known.type_name != topic.type_name:
                raise BagError(
                    f'{path}: topic {name} has two types: {known.type_name} and {topic.type_name}'
                )
            known.count += topic.count
        self.topics = {name: t.type_name for name, t in self._topics.items()}
        self.message_counts = {name: t.count for name, t in self._topics.items()}
        self.mcap_metadata = mcap_metadata
        if custom_data is None:  # a bare rosbag2 storage file: its 'rosbag2' record, if any
            try:
                info = yaml.safe_load(mcap_metadata[ROSBAG2_RECORD]['serialized_metadata'])
                custom_data = {str(k): str(v or '') for k, v in info['custom_data'].items()}
            except (KeyError, TypeError, AttributeError, yaml.YAMLError):
                custom_data = {}
        self.custom_data = dict(custom_data)
        self.truncated = truncated  # a storage file ended before its summary

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Yield the messages of ``topics`` (default: all) by log time, ties in write order."""
        wanted = None if topics is None else set(topics)
        if wanted is not None and (unknown := sorted(wanted - set(self.topics))):
            raise BagError(f'{self.path}: no such topic(s) in bag: {", ".join(unknown)}')
        keys = [key for key, _, _ in self._conns if wanted is None or key.topic in wanted]
        decoders = {k.topic: self._topics[k.topic].decoder(self.path) for k in keys}
        by_key = {id(k): (k.topic, self.topics[k.topic], decoders[k.topic]) for k in keys}
        make = BagMessage._make  # tuple.__new__: the cheapest way to build one per message
        try:
            for key, log_time, data in self._stream(keys) if keys else ():
                name, type_name, decode = by_key[id(key)]
                yield make((name, type_name, log_time, data, decode))
        except READ_ERRORS as exc:
            damaged = _damaged_chunk(self._files)  # name the file and the chunk, if it is one
            raise damaged or BagError(f'{self.path}: damaged bag: {describe(exc)}') from None


def _with_rosbags(path: Path) -> Bag:
    """Open a rosbag2 directory, or an MCAP file with a summary, with rosbags' Reader."""
    reader = Reader(path)
    reader.open()
    try:
        conns: list[tuple[Any, str, Topic]] = []
        for c in reader.connections:
            encoding = 'ros2' + c.msgdef.format.name.lower()  # MSG, IDL: MCAP's ros2msg, ros2idl
            topic = Topic(c.msgtype, encoding, c.msgdef.data, c.msgcount)
            conns.append((c, getattr(c.ext, 'serialization_format', ''), topic))
        meta: dict[str, dict[str, str]] = {}
        files = sorted(path.glob('*.mcap')) if path.is_dir() else [path]
        for file in files:
            with open(file, 'rb') as stream:
                meta.update({r.name: r.metadata for r in make_reader(stream).iter_metadata()})
        custom = reader.storage.metadata.custom if path.is_dir() else None
        bag = Bag(path, conns, reader.messages, meta, custom, False, files)
    except BaseException:
        reader.close()
        raise
    weakref.finalize(bag, reader.close)  # the storage files stay open while the bag lives
    return bag


class Scan:
    """The complete records of an MCAP file (a killed writer's too), read in file order."""

    def __init__(self, path: Path) -> None:
        """Read ``path`` up to its last complete record; raise BagError if it is no ros2 MCAP."""
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.messages: list[Message] = []  # those of known channels
        self.metadata: dict[str, dict[str, str]] = {}
        self.truncated = True  # no DataEnd record: the writer never finished
        header = None
        try:
            stream = open(path, 'rb')  # noqa: SIM115 - closed below
        except OSError as exc:
            raise BagError(f'{path}: cannot open: {exc.strerror}') from None
        with stream:
            try:
                for rec in _file_records(path, stream):
                    if isinstance(rec, Message) and rec.channel_id in self.channels:
                        self.messages.append(rec)
                    elif isinstance(rec, Channel):
                        if rec.schema_id not in self.schemas:
                            raise BagError(f'{path}: topic {rec.topic}: channel has no schema')
                        self.channels[rec.id] = rec
                    elif isinstance(rec, Schema):
                        self.schemas[rec.id] = rec
                    elif isinstance(rec, Metadata):
                        self.metadata[rec.name] = rec.metadata
                    header = rec if isinstance(rec, Header) else header
                    self.truncated &= not isinstance(rec, DataEnd)
            except READ_ERRORS as exc:
                if header is None:
                    raise BagError(f'{path}: not an MCAP file: {describe(exc)}') from None
        if header is None or header.profile != 'ros2':
            profile = getattr(header, 'profile', None)
            raise BagError(f"{path}: MCAP profile is {profile!r}, expected 'ros2'")


def _by_scan(path: Path, files: list[Path]) -> Bag:
    """Open MCAP files without a summary (a killed recorder's) by a linear scan of each."""
    conns: list[tuple[Any, str, Topic]] = []
    meta: dict[str, dict[str, str]] = {}
    rows, truncated = [], False
    for index, scan in enumerate(Scan(file) for file in files):
        meta.update(scan.metadata)
        truncated |= scan.truncated
        counts = Counter(m.channel_id for m in scan.messages)
        for ch in scan.channels.values():
            s = scan.schemas[ch.schema_id]
            topic = Topic(s.name, s.encoding, s.data.decode('utf-8', 'replace'), counts[ch.id])
            conns.append((ch, ch.message_encoding, topic))
        for pos, m in enumerate(scan.messages):
            rows.append((m.log_time, index, pos, scan.channels[m.channel_id], m.data))
    rows.sort()  # by log time, then file and position: write order

    def stream(keys: list[Any]) -> Iterator[tuple[Any, int, bytes]]:
        ids = {id(key) for key in keys}
        return ((r[3], r[0], r[4]) for r in rows if id(r[3]) in ids)

    return Bag(path, conns, stream, meta, None, truncated)


def open_bag(path: Path) -> Bag:
    """
    Open a rosbag2 bag directory or a bare ros2 ``.mcap`` file (any writer's); raise BagError.

    A directory without metadata.yaml (or with an empty one), or a file rosbags cannot open,
    is read by a Scan. A chunk that cannot be decompressed or fails its checksum is reported
    as ``<file>: damaged bag: chunk at offset N ...``, here or while reading the messages.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag file or directory')
    files = sorted(path.glob('*.mcap')) if path.is_dir() else [path]
    if path.is_dir() and not _has_metadata(path):
        if not files:
            raise BagError(f'{path}: not a rosbag2 bag: no {METADATA_FILENAME} and no .mcap files')
        return _by_scan(path, files)
    try:
        return _with_rosbags(path)
    except READ_ERRORS as exc:
        if path.is_dir():
            # rosbags reads chunks on opening a file without chunk index (its errors: 'Chunk ...')
            chunk = isinstance(exc, DECOMPRESS_ERRORS) or 'chunk' in str(exc).lower()
            damaged = _damaged_chunk(files) if chunk else None
            raise damaged or BagError(f'{path}: {describe(exc)}') from None
    return _by_scan(path, files)


class RepairResult(NamedTuple):
    """What a repair found and wrote (``repaired`` False: the bag was complete)."""

    mcap_path: Path
    messages: int
    repaired: bool


def repair_bag(bag_dir: Path, custom_data_record: str = 'hyst_run') -> RepairResult:
    """
    Rebuild the summary and metadata.yaml of ``bag_dir`` after its writer was killed.

    The complete records are rewritten by BagWriter (custom_data: the MCAP record
    ``custom_data_record``); the original file is kept as ``<file>.truncated``.
    """
    bag_dir = Path(bag_dir)
    files = sorted(bag_dir.glob('*.mcap')) if bag_dir.is_dir() else []
    if len(files) != 1:
        raise BagError(f'{bag_dir}: repair needs a directory of one .mcap file, has {len(files)}')
    file, scan = files[0], Scan(files[0])
    if not scan.truncated and _has_metadata(bag_dir):
        return RepairResult(file, len(scan.messages), repaired=False)
    tmp = bag_dir.parent / f'.{bag_dir.name}.repairing'
    shutil.rmtree(tmp, ignore_errors=True)
    custom = scan.metadata.get(custom_data_record)
    with BagWriter(tmp, custom_data=custom, file_name=file.name) as writer:
        for name, data in scan.metadata.items():
            if name != ROSBAG2_RECORD:
                writer.add_mcap_metadata(name, data)
        for ch in scan.channels.values():
            qos = parse_qos(yaml.safe_load(ch.metadata.get('offered_qos_profiles') or '[]') or [])
            text = scan.schemas[ch.schema_id].data.decode()
            writer.add_topic(ch.topic, scan.schemas[ch.schema_id].name, qos, msgdef=text)
        for m in scan.messages:
            topic = scan.channels[m.channel_id].topic
            writer.write(topic, m.data, m.log_time, m.publish_time, m.sequence)
    if scan.truncated:
        os.replace(file, file.with_name(file.name + '.truncated'))
    for name in (file.name, METADATA_FILENAME):
        os.replace(tmp / name, bag_dir / name)
    tmp.rmdir()
    return RepairResult(file, len(scan.messages), repaired=True)
