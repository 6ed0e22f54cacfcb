"""BagWriter: rosbag2 Jazzy bags (MCAP storage and metadata.yaml) on mcap's writer."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextlib import AbstractContextManager
import functools
import os
from pathlib import Path
import time
from typing import Any, Final

import mcap
from mcap.exceptions import McapError
from mcap.writer import CompressionType, Writer
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9
import yaml

from hyst_lab import __version__
from hyst_lab.bag.errors import BagError
from hyst_lab.bag.msgdefs import TYPE_ERRORS, typestore_for

METADATA_FILENAME: Final = 'metadata.yaml'
ROSBAG2_RECORD: Final = 'rosbag2'  # the MCAP metadata record rosbag2 writes at close
# rosbag2's topic_metadata keys, in its order: what BagWriter keeps per topic after the channel.
_TOPIC_KEYS = 'name type serialization_format offered_qos_profiles type_description_hash'.split()
_dump_yaml: Final = functools.partial(yaml.safe_dump, sort_keys=False, allow_unicode=True)


def _str_mapping(data: Mapping[str, str] | None, what: str) -> dict[str, str]:
    if not isinstance(data, Mapping | None) or not all(
        isinstance(s, str) for item in (data or {}).items() for s in item
    ):
        raise BagError(f'{what} must be a mapping of str to str, got {data!r}')
    return dict(data or {})


class BagWriter(AbstractContextManager['BagWriter']):
    """
    Write a rosbag2 bag ``<bag_dir>/<name>_0.mcap`` + ``metadata.yaml``, from one thread.

    Beyond rosbags' writer: publish times, sequence numbers, QoS, RIHS01, fsync'd flushes.
    """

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
        """Create ``bag_dir`` (absent or empty), start its MCAP file (zstd, lz4 or none)."""
        self.bag_dir = path = Path(bag_dir)
        self.custom_data = _str_mapping(custom_data, f'{path}: custom_data')
        if compression not in ('zstd', 'lz4', 'none'):
            raise BagError(f'unknown compression {compression!r}; use zstd, lz4 or none')
        if flush_interval_s is not None and not flush_interval_s > 0.0:
            raise BagError(f'flush_interval_s must be > 0 s, got {flush_interval_s!r}')
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise BagError(f'{path}: exists and is not an empty directory')
        try:
            path.mkdir(parents=True, exist_ok=True)
            self.mcap_path = path / (file_name or f'{path.resolve().name}_0.mcap')
            self._file = open(self.mcap_path, 'xb')  # noqa: SIM115 - closed in close()
            self._mcap = Writer(self._file, chunk_size, CompressionType[compression.upper()])
        except (OSError, McapError) as exc:
            raise BagError(f'{path}: cannot create the bag: {exc}') from None
        # mcap 1.6 closes the open chunk only in finish() and keeps the Statistics (message
        # counts, first and last log time) to itself: these are those private members.
        self._finish_chunk = self._mcap._Writer__finalize_chunk  # type: ignore[attr-defined]
        self._stats = self._mcap._Writer__statistics  # type: ignore[attr-defined]
        self._mcap.start('ros2', f'hyst_lab.bag/{__version__} (mcap-python/{mcap.__version__})')
        self._topics: dict[str, tuple[Any, ...]] = {}  # name -> channel id, _TOPIC_KEYS values
        self._sids: dict[str, int] = {}  # schema id per type
        self.flush_interval_s = flush_interval_s
        self._flush_at = time.monotonic() + (flush_interval_s or 0.0)
        self.closed = False

    def __exit__(self, *exc_info: object) -> None:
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

        ``msgdef``, for types rosbags lacks: the full ros2msg text in rosbag2's layout.
        """
        where = f'{self.mcap_path}: topic {name}'
        self._check_open('add topic')
        if name in self._topics:
            raise BagError(f'{where}: topic already added')
        if not all(isinstance(q, Qos) for q in offered_qos_profiles):
            raise BagError(f'{where}: offered QoS profiles must be rosbags Qos values')
        try:
            store = typestore_for(type_name, 'ros2msg', msgdef or '')
            text = msgdef or store.generate_msgdef(type_name, ros_version=2)[0]
            rihs01 = store.hash_rihs01(type_name)
        except BagError as exc:
            raise BagError(f'{where}: {exc}') from None
        except TYPE_ERRORS as exc:
            raise BagError(f'{where}: invalid msgdef for {type_name}: {exc}') from None
        if type_name not in self._sids:
            self._sids[type_name] = self._mcap.register_schema(type_name, 'ros2msg', text.encode())
        qos = [dict(q) for q in dump_qos_v9(list(offered_qos_profiles))]
        meta = {'offered_qos_profiles': str(_dump_yaml(qos)), 'topic_type_hash': rihs01}
        channel = self._mcap.register_channel(name, 'cdr', self._sids[type_name], meta)
        self._topics[name] = (channel, name, type_name, 'cdr', qos, rihs01)

    def write(
        self,
        topic: str,
        cdr: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> None:
        """Append a CDR message received at ``log_time_ns``; sequence default: per-topic count."""
        self._check_open('write')
        if topic not in self._topics:
            raise BagError(f'{self.mcap_path}: write to unknown topic {topic!r}; add_topic first')
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        if not (isinstance(log_time_ns, int) and isinstance(publish, int)) or not (
            0 <= log_time_ns < 2**64 and 0 <= publish < 2**64
        ):
            raise BagError(
                f'{self.mcap_path}: topic {topic}: bad log_time_ns {log_time_ns!r} '
                f'or publish_time_ns {publish!r}'
            )
        channel = self._topics[topic][0]
        seq = self._stats.channel_message_counts[channel] + 1 if sequence is None else sequence
        self._mcap.add_message(channel, log_time_ns, cdr, publish, seq % 2**32)
        self.flush_if_due()

    def add_mcap_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add the MCAP Metadata record ``name``, written and fsync'd at once (not in a chunk)."""
        self._check_open('add metadata')
        where = f'{self.mcap_path}: metadata {name!r}'
        if not name or name == ROSBAG2_RECORD:
            raise BagError(f'{where}: name is empty or reserved for the rosbag2 storage record')
        self._mcap.add_metadata(name, _str_mapping(data, where))
        self._sync()

    def _sync(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())

    def flush(self) -> None:
        """Write the open chunk to the file and fsync it."""
        self._check_open('flush')
        self._finish_chunk()
        self._sync()
        self._flush_at = time.monotonic() + (self.flush_interval_s or 0.0)

    def flush_if_due(self) -> None:
        """Flush (the open chunk, fsync'd) if ``flush_interval_s`` passed since the last flush."""
        if self.flush_interval_s and not self.closed and time.monotonic() >= self._flush_at:
            self.flush()

    def close(self) -> None:
        """Finish the MCAP (summary, Statistics), fsync it, write metadata.yaml (idempotent)."""
        if self.closed:
            return
        self.closed = True
        stats, path = self._stats, self.mcap_path.name
        span = {
            'duration': {'nanoseconds': stats.message_end_time - stats.message_start_time},
            'starting_time': {'nanoseconds_since_epoch': stats.message_start_time},
        }
        info = {  # rosbag2 Jazzy metadata, version 9 (rosbag2_storage/yaml.hpp)
            'version': 9,
            'storage_identifier': 'mcap',
            **span,
            'message_count': stats.message_count,
            'topics_with_message_count': [
                {
                    'topic_metadata': dict(zip(_TOPIC_KEYS, t[1:], strict=True)),
                    'message_count': stats.channel_message_counts.get(t[0], 0),
                }
                for t in self._topics.values()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [path],
            'files': [{'path': path, **span, 'message_count': stats.message_count}],
            'custom_data': self.custom_data,
            'ros_distro': 'jazzy',
        }
        try:
            self._mcap.add_metadata(ROSBAG2_RECORD, {'serialized_metadata': str(_dump_yaml(info))})
            self._mcap.finish()  # type: ignore[no-untyped-call]
            self._sync()
        finally:
            self._file.close()
        tmp = self.bag_dir / (METADATA_FILENAME + '.tmp')  # atomic: write, fsync, rename
        with open(tmp, 'w', encoding='utf-8') as stream:
            _dump_yaml({'rosbag2_bagfile_information': info}, stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, self.bag_dir / METADATA_FILENAME)
