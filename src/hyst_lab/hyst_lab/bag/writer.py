"""
A rosbag2 Jazzy bag writer on the ``mcap`` library's writer.

What rosbags' writer lacks and the project needs: publish time and sequence number of every
message, offered QoS and RIHS01 hash per channel, MCAP metadata records, and the open chunk
flushed and fsync'd every ``flush_interval_s`` (a killed recorder loses at most that much).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from importlib import metadata
import os
from pathlib import Path
import time
from types import TracebackType
from typing import Any, Final, Self

from mcap.exceptions import McapError
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9
import yaml

from hyst_lab.bag.errors import BagError
from hyst_lab.bag.msgdefs import msgdef_and_hash

METADATA_FILENAME: Final = 'metadata.yaml'
ROSBAG2_RECORD: Final = 'rosbag2'  # the MCAP metadata record rosbag2 writes at close
_COMPRESSION: Final = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return 'unknown'


def dump_yaml(data: object) -> str:
    """Dump YAML in block style, keeping key order."""
    return str(yaml.safe_dump(data, sort_keys=False, allow_unicode=True))


def str_mapping(data: Mapping[str, str] | None, what: str) -> dict[str, str]:
    """Return ``data`` as a plain str->str dict or raise BagError naming ``what``."""
    if not isinstance(data, Mapping | None) or any(
        not isinstance(k, str) or not isinstance(v, str) for k, v in (data or {}).items()
    ):
        raise BagError(f'{what} must be a mapping of str to str, got {data!r}')
    return dict(data or {})


class BagWriter:
    """Write a rosbag2 bag ``<bag_dir>/<name>_0.mcap`` + ``metadata.yaml``; from one thread."""

    def __init__(
        self,
        bag_dir: Path,
        *,
        custom_data: Mapping[str, str] | None = None,
        compression: str = 'zstd',
        chunk_size: int = 1024 * 1024,
        flush_interval_s: float | None = None,
        file_name: str | None = None,
    ) -> None:
        """
        Create ``bag_dir`` (absent or empty) and start its MCAP file.

        ``compression``: 'zstd', 'lz4' or 'none'. With ``flush_interval_s`` the open chunk is
        written and fsync'd once that long has passed since the last flush (checked by every
        write and by :meth:`flush_if_due`).
        """
        self.bag_dir = path = Path(bag_dir)
        self.custom_data = str_mapping(custom_data, f'{path}: custom_data')
        if compression not in _COMPRESSION:
            raise BagError(f'unknown compression {compression!r}; use zstd, lz4 or none')
        if flush_interval_s is not None and not flush_interval_s > 0.0:
            raise BagError(f'flush_interval_s must be > 0 s, got {flush_interval_s!r}')
        self.flush_interval_s = flush_interval_s
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise BagError(f'{path}: exists and is not an empty directory')
        try:
            path.mkdir(parents=True, exist_ok=True)
            self.mcap_path = path / (file_name or f'{path.resolve().name}_0.mcap')
            self._file = open(self.mcap_path, 'xb')  # noqa: SIM115 - closed in close()
            self._mcap = McapWriter(
                self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression]
            )
        except (OSError, McapError) as exc:
            raise BagError(f'{path}: cannot create the bag: {exc}') from None
        # mcap 1.6 closes the open chunk only inside finish(); this is that private step.
        self._finish_chunk = self._mcap._Writer__finalize_chunk  # type: ignore[attr-defined]
        self._mcap.start(
            'ros2', f'hyst_lab.bag/{_version("hyst_lab")} (mcap-python/{_version("mcap")})'
        )
        self._topics: dict[str, list[Any]] = {}  # name -> [channel, type, qos, hash, count]
        self._schemas: dict[str, int] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._flush_at = None if flush_interval_s is None else time.monotonic() + flush_interval_s
        self.closed = False

    def __enter__(self) -> Self:
        """Return self."""
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close the bag, also on error, so that what was written stays readable."""
        self.close()

    def _check_open(self, what: str) -> None:
        if self.closed:
            raise BagError(f'{self.mcap_path}: cannot {what}: bag is closed')

    def add_topic(
        self,
        name: str,
        type_name: str,
        offered_qos_profiles: Sequence[Qos],
        *,
        msgdef: str | None = None,
    ) -> None:
        """
        Register topic ``name`` of ``type_name`` (e.g. 'sensor_msgs/msg/JointState').

        ``msgdef`` (the full ros2msg text) is needed only for types rosbags does not know.
        """
        where = f'{self.mcap_path}: topic {name}'
        if not all(isinstance(q, Qos) for q in offered_qos_profiles):
            raise BagError(f'{where}: offered QoS profiles must be rosbags Qos values')
        text, rihs01 = msgdef_and_hash(type_name, msgdef, where)
        self.add_channel(
            name,
            type_name,
            text,
            [dict(q) for q in dump_qos_v9(list(offered_qos_profiles))],
            rihs01,
        )

    def add_channel(
        self, name: str, type_name: str, msgdef: str, qos: Sequence[Mapping[str, Any]], rihs01: str
    ) -> None:
        """Register a topic as given: definition text, QoS (rosbag2 v9 mappings), hash."""
        self._check_open('add topic')
        if name in self._topics:
            raise BagError(f'{self.mcap_path}: topic {name}: topic already added')
        if type_name not in self._schemas:
            self._schemas[type_name] = self._mcap.register_schema(
                type_name, 'ros2msg', msgdef.encode()
            )
        channel = self._mcap.register_channel(
            name,
            'cdr',
            self._schemas[type_name],
            {'offered_qos_profiles': dump_yaml(list(qos)), 'topic_type_hash': rihs01},
        )
        self._topics[name] = [channel, type_name, list(qos), rihs01, 0]

    def write(
        self,
        topic: str,
        cdr: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> None:
        """
        Append one CDR-serialized message of ``topic``.

        ``log_time_ns`` is the receive time, ``publish_time_ns`` the send time (default: the
        log time), ``sequence`` by default a per-topic count from 1 in write order.
        """
        self._check_open('write')
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f'{self.mcap_path}: write to unknown topic {topic!r}; add_topic first')
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        if not (
            isinstance(log_time_ns, int)
            and isinstance(publish, int)
            and 0 <= log_time_ns < 2**64
            and 0 <= publish < 2**64
        ):
            raise BagError(
                f'{self.mcap_path}: topic {topic}: bad log_time_ns {log_time_ns!r} '
                f'or publish_time_ns {publish!r}'
            )
        entry[4] += 1
        self._mcap.add_message(
            entry[0],
            log_time=log_time_ns,
            data=cdr,
            publish_time=publish,
            sequence=(entry[4] if sequence is None else sequence) % 2**32,
        )
        if self._start_ns is None or log_time_ns < self._start_ns:
            self._start_ns = log_time_ns
        if log_time_ns > self._end_ns:
            self._end_ns = log_time_ns
        if self._flush_at is not None and time.monotonic() >= self._flush_at:
            self.flush()

    def add_mcap_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add the MCAP Metadata record ``name``, written and fsync'd at once (not in a chunk)."""
        self._check_open('add metadata')
        where = f'{self.mcap_path}: metadata {name!r}'
        if not name or name == ROSBAG2_RECORD:
            raise BagError(f'{where}: name is empty or reserved for the rosbag2 storage record')
        self._mcap.add_metadata(name, str_mapping(data, where))
        self._sync()

    def _sync(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())

    def flush(self) -> None:
        """Write the open chunk to the file and fsync it."""
        self._check_open('flush')
        self._finish_chunk()
        self._sync()
        if self.flush_interval_s is not None:
            self._flush_at = time.monotonic() + self.flush_interval_s

    def flush_if_due(self) -> None:
        """Flush if ``flush_interval_s`` has passed since the last flush."""
        if self._flush_at is not None and not self.closed and time.monotonic() >= self._flush_at:
            self.flush()

    def close(self) -> None:
        """Finish the MCAP (summary, Statistics), fsync it, write metadata.yaml (idempotent)."""
        if self.closed:
            return
        self.closed = True
        info = self.bagfile_information()
        try:
            self._mcap.add_metadata(ROSBAG2_RECORD, {'serialized_metadata': dump_yaml(info)})
            self._mcap.finish()  # type: ignore[no-untyped-call]
            self._sync()
        finally:
            self._file.close()
        tmp = self.bag_dir / (METADATA_FILENAME + '.tmp')  # atomic: write, fsync, rename
        with open(tmp, 'w', encoding='utf-8') as stream:
            stream.write(dump_yaml({'rosbag2_bagfile_information': info}))
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, self.bag_dir / METADATA_FILENAME)

    def bagfile_information(self) -> dict[str, Any]:
        """Return the bag's rosbag2 Jazzy metadata (version 9, rosbag2_storage/yaml.hpp)."""
        start = self._start_ns or 0
        count = sum(t[4] for t in self._topics.values())

        def span() -> dict[str, Any]:
            return {
                'duration': {'nanoseconds': self._end_ns - start if count else 0},
                'starting_time': {'nanoseconds_since_epoch': start},
            }

        return {
            'version': 9,
            'storage_identifier': 'mcap',
            **span(),
            'message_count': count,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': name,
                        'type': type_name,
                        'serialization_format': 'cdr',
                        'offered_qos_profiles': qos,
                        'type_description_hash': rihs01,
                    },
                    'message_count': n,
                }
                for name, (_, type_name, qos, rihs01, n) in self._topics.items()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.mcap_path.name],
            'files': [{'path': self.mcap_path.name, **span(), 'message_count': count}],
            'custom_data': dict(self.custom_data),
            'ros_distro': 'jazzy',
        }
