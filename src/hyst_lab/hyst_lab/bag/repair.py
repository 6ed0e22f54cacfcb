"""
Rebuilding what a killed recorder did not write: the MCAP summary and metadata.yaml.

The recorder flushes complete chunks every flush interval, so the file holds everything up to
the last flush; the records after it (at most one interval) are lost. The repaired file is a
new MCAP with the same schemas, channels, messages (log and publish times, sequence numbers)
and metadata records, plus summary, Statistics and the rosbag2 record; the original stays
beside it as ``<name>.mcap.truncated``.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path

from mcap.writer import Writer as McapWriter
import yaml

from hyst_lab.bag.errors import BagError
from hyst_lab.bag.reader import scan_mcap
from hyst_lab.bag.writer import (
    bagfile_information,
    dump_yaml,
    METADATA_FILENAME,
    ROSBAG2_RECORD,
    TopicInfo,
    write_metadata_yaml,
)


@dataclass(frozen=True)
class RepairResult:
    """What a repair found and wrote."""

    mcap_path: Path
    messages: int
    repaired: bool  # False: the bag was complete, nothing written


def repair_bag(bag_dir: Path, custom_data_record: str = 'hyst_run') -> RepairResult:
    """
    Rebuild the summary and metadata.yaml of the bag ``bag_dir`` after its writer was killed.

    rosbag2 ``custom_data`` is taken from the MCAP metadata record ``custom_data_record`` (the
    recorder writes the run record there when it starts). Raises BagError naming the problem.
    """
    bag_dir = Path(bag_dir)
    files = sorted(bag_dir.glob('*.mcap')) if bag_dir.is_dir() else []
    if len(files) != 1:
        raise BagError(f'{bag_dir}: repair needs a bag directory with one .mcap file, found '
                       f'{len(files)}')
    path = files[0]
    scan = scan_mcap(path)
    if not scan.truncated and (bag_dir / METADATA_FILENAME).is_file():
        return RepairResult(path, len(scan.messages), repaired=False)
    tmp = path.with_name(path.name + '.repairing')
    with open(tmp, 'wb') as stream:
        writer = McapWriter(stream)
        writer.start(profile='ros2', library=scan.header.library if scan.header else '')
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data)
                      for sid, s in scan.schemas.items()}
        channel_ids = {cid: writer.register_channel(c.topic, c.message_encoding,
                                                    schema_ids.get(c.schema_id, 0), c.metadata)
                       for cid, c in scan.channels.items()}
        for name, data in scan.metadata.items():
            if name != ROSBAG2_RECORD:
                writer.add_metadata(name, data)
        counts = dict.fromkeys(scan.channels, 0)
        for m in scan.messages:
            if m.channel_id in channel_ids:
                counts[m.channel_id] += 1
                writer.add_message(channel_ids[m.channel_id], log_time=m.log_time, data=m.data,
                                   publish_time=m.publish_time, sequence=m.sequence)
        times = [m.log_time for m in scan.messages]
        topics: list[TopicInfo] = []
        for cid, channel in scan.channels.items():
            qos = yaml.safe_load(channel.metadata.get('offered_qos_profiles', '') or '[]')
            topics.append((channel.topic, scan.schemas[channel.schema_id].name, qos or [],
                           channel.metadata.get('topic_type_hash', ''), counts[cid]))
        info = bagfile_information(path.name, min(times, default=None), max(times, default=0),
                                   topics, scan.metadata.get(custom_data_record, {}))
        writer.add_metadata(ROSBAG2_RECORD, {'serialized_metadata': dump_yaml(info)})
        writer.finish()  # type: ignore[no-untyped-call]
        stream.flush()
        os.fsync(stream.fileno())
    if scan.truncated:
        os.replace(path, path.with_name(path.name + '.truncated'))
    os.replace(tmp, path)
    write_metadata_yaml(bag_dir, info)
    return RepairResult(path, len(scan.messages), repaired=True)
