"""
Rebuilding what a killed recorder did not write: the MCAP summary and metadata.yaml.

The recorder flushes complete chunks every flush interval, so its file holds everything up to
the last flush (the records after it, at most one interval, are lost). The repaired file is
rewritten by :class:`BagWriter` with the same definitions, channels, messages (log and publish
times, sequence numbers) and metadata records; the original is kept as ``<file>.truncated``.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import shutil

import yaml

from hyst_lab.bag.errors import BagError
from hyst_lab.bag.reader import scan_mcap
from hyst_lab.bag.writer import BagWriter, METADATA_FILENAME, ROSBAG2_RECORD


@dataclass(frozen=True)
class RepairResult:
    """What a repair found and wrote (``repaired`` False: the bag was complete)."""

    mcap_path: Path
    messages: int
    repaired: bool


def repair_bag(bag_dir: Path, custom_data_record: str = 'hyst_run') -> RepairResult:
    """
    Rebuild the summary and metadata.yaml of the bag ``bag_dir`` after its writer was killed.

    rosbag2 ``custom_data`` is taken from the MCAP metadata record ``custom_data_record`` (the
    recorder writes its run record there when it starts). Raises BagError naming the problem.
    """
    bag_dir = Path(bag_dir)
    files = sorted(bag_dir.glob('*.mcap')) if bag_dir.is_dir() else []
    if len(files) != 1:
        raise BagError(
            f'{bag_dir}: repair needs a bag directory with one .mcap file, found {len(files)}'
        )
    scan = scan_mcap(files[0])
    if not scan.truncated and (bag_dir / METADATA_FILENAME).is_file():
        return RepairResult(files[0], len(scan.messages), repaired=False)
    tmp = bag_dir.parent / f'.{bag_dir.name}.repairing'
    shutil.rmtree(tmp, ignore_errors=True)
    with BagWriter(
        tmp, custom_data=scan.metadata.get(custom_data_record), file_name=files[0].name
    ) as writer:
        for name, data in scan.metadata.items():
            if name != ROSBAG2_RECORD:
                writer.add_mcap_metadata(name, data)
        for channel in scan.channels.values():
            schema = scan.schemas[channel.schema_id]
            qos = yaml.safe_load(channel.metadata.get('offered_qos_profiles') or '[]')
            writer.add_channel(
                channel.topic,
                schema.name,
                schema.data.decode(),
                qos or [],
                channel.metadata.get('topic_type_hash', ''),
            )
        topic_of = {cid: channel.topic for cid, channel in scan.channels.items()}
        for m in scan.messages:
            if m.channel_id in topic_of:
                writer.write(
                    topic_of[m.channel_id], m.data, m.log_time, m.publish_time, m.sequence
                )
    if scan.truncated:
        os.replace(files[0], files[0].with_name(files[0].name + '.truncated'))
    for name in (files[0].name, METADATA_FILENAME):
        os.replace(tmp / name, bag_dir / name)
    tmp.rmdir()
    return RepairResult(files[0], len(scan.messages), repaired=True)
