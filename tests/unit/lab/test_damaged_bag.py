"""
A bag whose chunk is damaged is refused with the clean 'damaged bag' error on every read path.

Copies of the committed reference run with bytes overwritten inside a chunk near 25 % of the
``.mcap`` file: read with metadata.yaml (rosbags), as a bare ``.mcap`` file and without
metadata.yaml (the linear Scan), by the library and by ``hyst analyze`` / ``hyst replay``.
"""

from __future__ import annotations

from pathlib import Path
import re
import shutil

from hyst_cli import hyst
from mcap.reader import make_reader
import pytest

from hyst_lab.bag import BagError, open_bag

REPO = Path(__file__).resolve().parents[3]
REFERENCE = REPO / 'bags' / 'reference' / 'command_filter'
MCAP_NAME = 'command_filter_0.mcap'


def damage_chunk(mcap: Path, *, deep: bool = False) -> int:
    """
    Damage the first chunk that ends after 25 % of ``mcap`` in place; return its offset.

    The bytes overwritten are the start of its compressed data (the zstd frame header: the
    chunk cannot be decompressed); with ``deep`` one byte at a tenth of it is changed instead
    (zstd decodes wrong bytes without complaint: only the chunk's checksum tells).
    """
    with open(mcap, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    quarter = mcap.stat().st_size // 4
    chunk = next(
        c for c in summary.chunk_indexes if c.chunk_start_offset + c.chunk_length > quarter
    )
    assert chunk.compression == 'zstd'
    # opcode, length, start and end time, uncompressed size and crc, compression, data length
    data_at = chunk.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + len(chunk.compression) + 8
    data = bytearray(mcap.read_bytes())
    if deep:
        data[data_at + chunk.compressed_size // 10] ^= 0x01
    else:
        data[data_at : data_at + 64] = b'\xff' * 64
    mcap.write_bytes(bytes(data))
    return int(chunk.chunk_start_offset)


def damaged_copy(tmp_path: Path, *, deep: bool = False, metadata: bool = True) -> tuple[Path, int]:
    """Return a damaged copy of the reference bag directory and the damaged chunk's offset."""
    bag_dir = tmp_path / ('deep' if deep else 'damaged')
    shutil.copytree(REFERENCE, bag_dir)
    if not metadata:
        (bag_dir / 'metadata.yaml').unlink()
    return bag_dir, damage_chunk(bag_dir / MCAP_NAME, deep=deep)


def expected_message(bag_dir: Path, offset: int, deep: bool) -> str:
    """Return a pattern of the damaged-bag message for the chunk at ``offset``."""
    what = 'does not match its checksum' if deep else r'cannot be decompressed \(ZstdError: .+\)'
    return f'{re.escape(str(bag_dir / MCAP_NAME))}: damaged bag: chunk at offset {offset} {what}'


@pytest.mark.parametrize('deep', [False, True], ids=['frame_header', 'checksum'])
@pytest.mark.parametrize('how', ['directory', 'mcap_file', 'no_metadata_yaml'])
def test_damaged_chunk_is_a_bag_error_on_every_read_path(
    tmp_path: Path, how: str, deep: bool
) -> None:
    bag_dir, offset = damaged_copy(tmp_path, deep=deep, metadata=how != 'no_metadata_yaml')
    path = bag_dir / MCAP_NAME if how == 'mcap_file' else bag_dir
    with pytest.raises(BagError, match=expected_message(bag_dir, offset, deep)):
        list(open_bag(path).messages())  # the Scan reads at open, rosbags while iterating


@pytest.mark.parametrize('metadata', [True, False], ids=['directory', 'no_metadata_yaml'])
def test_hyst_analyze_and_replay_report_the_damaged_bag(tmp_path: Path, metadata: bool) -> None:
    bag_dir, offset = damaged_copy(tmp_path, metadata=metadata)
    for args in (('analyze', str(bag_dir)), ('replay', str(bag_dir), '--check-controller')):
        out = hyst(*args)
        assert out.returncode == 2, (args, out.stdout, out.stderr)
        assert 'Traceback' not in out.stderr, out.stderr
        assert re.search('hyst: error: ' + expected_message(bag_dir, offset, False), out.stderr)
        assert out.stdout == ''
