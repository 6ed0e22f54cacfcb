"""Tests of hyst_lab.bag: rosbag2/MCAP writer and reader (no ROS needed)."""

from __future__ import annotations

from pathlib import Path
import re
import sys
from typing import Any

from mcap.reader import make_reader, NonSeekingReader
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2McapWriter
import numpy as np
import pytest
from rosbags.highlevel import AnyReaderError
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import get_typestore, Stores
from rosbags.typesys.store import Typestore
import yaml

from hyst_lab import bag as bagmod
from hyst_lab.bag import BagError, BagWriter, has_builtin_definition, open_bag, repair_bag
from hyst_lab.bag.msgdefs import build_msgdef

JOINT_STATE = 'sensor_msgs/msg/JointState'
MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
CLOCK = 'rosgraph_msgs/msg/Clock'
T0 = 1_700_000_000_000_000_000
INF = QosTime(9223372036, 854775807)


def make_qos(depth: int = 10, reliability: QosReliability = QosReliability.RELIABLE) -> Qos:
    """Return an offered QoS profile with infinite durations, as rosbag2 records them."""
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        reliability,
        QosDurability.VOLATILE,
        INF,
        INF,
        QosLiveliness.AUTOMATIC,
        INF,
        False,
    )


@pytest.fixture(scope='module')
def store() -> Typestore:
    """Return a ROS 2 Jazzy typestore."""
    return get_typestore(Stores.ROS2_JAZZY)


def joint_state(store: Typestore, i: int) -> bytes:
    """Serialize a JointState with values derived from ``i``."""
    t = store.types
    msg = t[JOINT_STATE](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=i, nanosec=i * 10), frame_id='plant'
        ),
        name=['q1', 'q2'],
        position=np.array([0.5 * i, -0.5 * i]),
        velocity=np.array([float(i), 2.0 * i]),
        effort=np.array([], dtype=np.float64),
    )
    return bytes(store.serialize_cdr(msg, JOINT_STATE))


def multi_array(store: Typestore, i: int) -> bytes:
    """Serialize a Float64MultiArray with a labelled 1-D layout."""
    t = store.types
    dim = t['std_msgs/msg/MultiArrayDimension'](label='theta', size=3, stride=3)
    msg = t[MULTI_ARRAY](
        layout=t['std_msgs/msg/MultiArrayLayout'](dim=[dim], data_offset=0),
        data=np.array([i, i + 0.25, i + 0.5], dtype=np.float64),
    )
    return bytes(store.serialize_cdr(msg, MULTI_ARRAY))


def clock(store: Typestore, i: int) -> bytes:
    """Serialize a Clock message at ``i`` milliseconds."""
    t = store.types
    stamp = t['builtin_interfaces/msg/Time'](sec=i // 1000, nanosec=(i % 1000) * 1_000_000)
    return bytes(store.serialize_cdr(t[CLOCK](clock=stamp), CLOCK))


def write_sample_bag(bag_dir: Path, store: Typestore, n: int = 30, **kwargs: Any) -> None:
    """Write n messages on each of /joint_states, /theta and /clock, interleaved."""
    qos = [make_qos(depth=7)]
    with BagWriter(bag_dir, custom_data={'run': 'r1', 'params': '{"k": 2}'}, **kwargs) as writer:
        writer.add_topic('/joint_states', JOINT_STATE, qos)
        writer.add_topic('/theta', MULTI_ARRAY, qos)
        writer.add_topic('/clock', CLOCK, [make_qos(reliability=QosReliability.BEST_EFFORT)])
        writer.add_mcap_metadata('hyst_run', {'version': '0.1.0', 'seed': '7'})
        for i in range(n):
            t = T0 + i * 1000
            writer.write('/clock', clock(store, i), t)
            writer.write('/joint_states', joint_state(store, i), t + 1, publish_time_ns=t)
            writer.write('/theta', multi_array(store, i), t + 2)


def test_round_trip_contents_and_order(tmp_path: Path, store: Typestore) -> None:
    bag_dir = tmp_path / 'run1'
    write_sample_bag(bag_dir, store)
    assert sorted(p.name for p in bag_dir.iterdir()) == ['metadata.yaml', 'run1_0.mcap']
    bag = open_bag(bag_dir)
    assert bag.topics == {'/joint_states': JOINT_STATE, '/theta': MULTI_ARRAY, '/clock': CLOCK}
    assert bag.message_counts == {'/joint_states': 30, '/theta': 30, '/clock': 30}
    assert bag.custom_data == {'run': 'r1', 'params': '{"k": 2}'}
    assert bag.mcap_metadata['hyst_run'] == {'version': '0.1.0', 'seed': '7'}
    messages = list(bag.messages())
    assert len(messages) == 90
    assert [m.log_time_ns for m in messages] == sorted(m.log_time_ns for m in messages)
    assert [m.topic for m in messages[:3]] == ['/clock', '/joint_states', '/theta']
    js = [m for m in messages if m.topic == '/joint_states']
    assert js[4].type_name == JOINT_STATE
    assert js[4].cdr == joint_state(store, 4)
    msg = js[4].msg
    assert list(msg.name) == ['q1', 'q2']
    assert msg.header.frame_id == 'plant'
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (4, 40)
    np.testing.assert_allclose(msg.position, [2.0, -2.0])
    theta = [m.msg for m in bag.messages(['/theta'])]
    assert len(theta) == 30
    assert theta[3].layout.dim[0].label == 'theta'
    assert theta[3].layout.dim[0].size == 3
    np.testing.assert_allclose(theta[3].data, [3.0, 3.25, 3.5])
    clocks = [m.msg.clock for m in bag.messages(['/clock'])]
    assert [(c.sec, c.nanosec) for c in clocks[:2]] == [(0, 0), (0, 1_000_000)]


def test_metadata_yaml_is_rosbag2_jazzy_v9(tmp_path: Path, store: Typestore) -> None:
    bag_dir = tmp_path / 'meta'
    write_sample_bag(bag_dir, store, n=5)
    doc = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())
    assert list(doc) == ['rosbag2_bagfile_information']
    info = doc['rosbag2_bagfile_information']
    assert set(info) == {
        'version',
        'storage_identifier',
        'duration',
        'starting_time',
        'message_count',
        'topics_with_message_count',
        'compression_format',
        'compression_mode',
        'relative_file_paths',
        'files',
        'custom_data',
        'ros_distro',
    }
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['message_count'] == 15
    assert info['starting_time'] == {'nanoseconds_since_epoch': T0}
    assert info['duration'] == {'nanoseconds': 4 * 1000 + 2}
    assert info['relative_file_paths'] == ['meta_0.mcap']
    assert info['files'] == [
        {
            'path': 'meta_0.mcap',
            'starting_time': {'nanoseconds_since_epoch': T0},
            'duration': {'nanoseconds': 4002},
            'message_count': 15,
        }
    ]
    assert info['custom_data'] == {'run': 'r1', 'params': '{"k": 2}'}
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == {'/joint_states', '/theta', '/clock'}
    js = topics['/joint_states']
    assert js['message_count'] == 5
    meta = js['topic_metadata']
    assert set(meta) == {
        'name',
        'type',
        'serialization_format',
        'offered_qos_profiles',
        'type_description_hash',
    }
    assert meta['type'] == JOINT_STATE
    assert meta['serialization_format'] == 'cdr'
    assert meta['type_description_hash'] == store.hash_rihs01(JOINT_STATE)
    (qos,) = meta['offered_qos_profiles']
    assert qos == {
        'history': 'keep_last',
        'depth': 7,
        'reliability': 'reliable',
        'durability': 'volatile',
        'deadline': {'sec': 9223372036, 'nsec': 854775807},
        'lifespan': {'sec': 9223372036, 'nsec': 854775807},
        'liveliness': 'automatic',
        'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
        'avoid_ros_namespace_conventions': False,
    }
    clock_qos = topics['/clock']['topic_metadata']['offered_qos_profiles']
    assert clock_qos[0]['reliability'] == 'best_effort'


def test_mcap_summary_schema_and_channels(tmp_path: Path, store: Typestore) -> None:
    bag_dir = tmp_path / 'summary'
    write_sample_bag(bag_dir, store, n=12)
    with open(bag_dir / 'summary_0.mcap', 'rb') as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
        records = {rec.name: rec.metadata for rec in reader.iter_metadata()}
    with open(bag_dir / 'summary_0.mcap', 'rb') as stream:  # CRCs of chunks and data section
        stored = list(NonSeekingReader(stream, validate_crcs=True).iter_messages())
    assert len(stored) == 36
    js = [message for _, channel, message in stored if channel.topic == '/joint_states']
    assert [m.sequence for m in js] == list(range(1, 13))  # per topic, from 1
    assert all(m.publish_time == m.log_time - 1 for m in js)
    assert header.profile == 'ros2'
    assert header.library.startswith('hyst_lab.bag/')
    assert summary is not None and summary.statistics is not None
    stats = summary.statistics
    assert stats.message_count == 36
    assert stats.message_start_time == T0
    assert stats.message_end_time == T0 + 11 * 1000 + 2
    by_topic = {
        ch.topic: stats.channel_message_counts[cid] for cid, ch in summary.channels.items()
    }
    assert by_topic == {'/joint_states': 12, '/theta': 12, '/clock': 12}
    assert summary.chunk_indexes
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        schema = summary.schemas[channel.schema_id]
        assert schema.encoding == 'ros2msg'
        qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        assert isinstance(qos, list) and len(qos) == 1
        assert channel.metadata['topic_type_hash'] == store.hash_rihs01(schema.name)
    schemas = {s.name: s.data.decode() for s in summary.schemas.values()}
    expected, _ = store.generate_msgdef(JOINT_STATE, ros_version=2)
    assert schemas[JOINT_STATE] == expected
    delimiter = '\n' + '=' * 80 + '\n'
    assert schemas[JOINT_STATE].startswith('std_msgs/Header header\n')
    assert delimiter + 'MSG: std_msgs/Header\n' in schemas[JOINT_STATE]
    assert delimiter + 'MSG: builtin_interfaces/Time\n' in schemas[JOINT_STATE]
    assert delimiter + 'MSG: std_msgs/MultiArrayDimension\n' in schemas[MULTI_ARRAY]
    assert records['hyst_run'] == {'version': '0.1.0', 'seed': '7'}
    rosbag2 = yaml.safe_load(records['rosbag2']['serialized_metadata'])
    assert rosbag2['version'] == 9 and rosbag2['message_count'] == 36


def test_rosbags_reads_our_bag(tmp_path: Path, store: Typestore) -> None:
    """An independent rosbag2 reader accepts the bag (including the RIHS01 hash check)."""
    from rosbags.highlevel import AnyReader

    bag_dir = tmp_path / 'compat'
    write_sample_bag(bag_dir, store, n=4)
    with AnyReader([bag_dir]) as reader:
        assert reader.message_count == 12
        positions = [
            list(reader.deserialize(raw, conn.msgtype).position)
            for conn, _, raw in reader.messages()
            if conn.topic == '/joint_states'
        ]
    assert positions[2] == [1.0, -1.0]


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_compression(tmp_path: Path, store: Typestore, compression: str) -> None:
    bag_dir = tmp_path / f'c_{compression}'
    write_sample_bag(bag_dir, store, n=6, compression=compression, chunk_size=256)
    bag = open_bag(bag_dir)
    assert bag.message_counts == {'/joint_states': 6, '/theta': 6, '/clock': 6}
    assert [m.msg.data[0] for m in bag.messages(['/theta'])] == [0.0, 1, 2, 3, 4, 5]


def test_equal_log_times_keep_write_order(tmp_path: Path, store: Typestore) -> None:
    with BagWriter(tmp_path / 'ties', chunk_size=200) as writer:
        writer.add_topic('/a', CLOCK, [])
        writer.add_topic('/b', CLOCK, [])
        for i in range(50):
            writer.write('/a' if i % 3 else '/b', clock(store, i), T0 + i // 10)
    messages = list(open_bag(tmp_path / 'ties').messages())
    assert [m.msg.clock.nanosec // 1_000_000 for m in messages] == list(range(50))


def test_out_of_order_log_times_are_sorted(tmp_path: Path, store: Typestore) -> None:
    with BagWriter(tmp_path / 'ooo', chunk_size=100) as writer:
        writer.add_topic('/c', CLOCK, [])
        for i in (5, 1, 4, 2, 3, 0):
            writer.write('/c', clock(store, i), T0 + i)
    bag = open_bag(tmp_path / 'ooo')
    assert [m.log_time_ns - T0 for m in bag.messages()] == list(range(6))


def test_empty_bag(tmp_path: Path) -> None:
    with BagWriter(tmp_path / 'empty') as writer:
        writer.add_topic('/clock', CLOCK, [])
    bag = open_bag(tmp_path / 'empty')
    assert bag.topics == {'/clock': CLOCK}
    assert bag.message_counts == {'/clock': 0}
    assert bag.custom_data == {}
    assert list(bag.messages()) == []


def test_read_rosbags_writer_mcap_bag(tmp_path: Path, store: Typestore) -> None:
    bag_dir = tmp_path / 'by_rosbags'
    qos = Qos(
        QosHistory.KEEP_LAST,
        3,
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL,
        QosTime(0, 0),
        QosTime(0, 0),
        QosLiveliness.AUTOMATIC,
        QosTime(0, 0),
        False,
    )
    with RosbagsWriter(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.set_custom_data('origin', 'rosbags')
        js = writer.add_connection('/js', JOINT_STATE, typestore=store, offered_qos_profiles=[qos])
        th = writer.add_connection('/theta', MULTI_ARRAY, typestore=store)
        for i in range(10):
            writer.write(js, T0 + 2 * i, joint_state(store, i))
            writer.write(th, T0 + 2 * i + 1, multi_array(store, i))
    bag = open_bag(bag_dir)
    assert bag.topics == {'/js': JOINT_STATE, '/theta': MULTI_ARRAY}
    assert bag.message_counts == {'/js': 10, '/theta': 10}
    assert bag.custom_data == {'origin': 'rosbags'}
    messages = list(bag.messages())
    assert [m.topic for m in messages[:4]] == ['/js', '/theta', '/js', '/theta']
    assert [m.log_time_ns - T0 for m in messages] == list(range(20))
    np.testing.assert_allclose(messages[6].msg.position, [1.5, -1.5])
    np.testing.assert_allclose(messages[7].msg.data, [3.0, 3.25, 3.5])


CUSTOM_MSGDEF = """\
# a custom message unknown to the Jazzy typestore
std_msgs/Header header
hyst_test/Gain[] gains
string note
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: hyst_test/Gain
string name
float64 value
"""


def test_read_bare_mcap_from_mcap_ros2_support(tmp_path: Path) -> None:
    path = tmp_path / 'foxglove.mcap'
    with open(path, 'wb') as stream:
        writer = Ros2McapWriter(stream)
        schema = writer.register_msgdef('hyst_test/msg/Tuning', CUSTOM_MSGDEF)
        clock_schema = writer.register_msgdef(
            CLOCK,
            'builtin_interfaces/Time clock\n'
            + '=' * 80
            + '\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n',
        )
        for i in range(5):
            writer.write_message(
                '/tuning',
                schema,
                {
                    'header': {'stamp': {'sec': i, 'nanosec': 0}, 'frame_id': 'ctrl'},
                    'gains': [{'name': 'kp', 'value': 1.0 + i}, {'name': 'ki', 'value': 0.1 * i}],
                    'note': f'step {i}',
                },
                log_time=T0 + 10 * i,
                sequence=i,
            )
            writer.write_message(
                '/clock',
                clock_schema,
                {'clock': {'sec': i, 'nanosec': 5}},
                log_time=T0 + 10 * i + 5,
            )
        writer.add_metadata('hyst_run', {'who': 'foxglove'})
        writer.finish()
    bag = open_bag(path)
    assert bag.topics == {'/tuning': 'hyst_test/msg/Tuning', '/clock': CLOCK}
    assert bag.message_counts == {'/tuning': 5, '/clock': 5}
    assert bag.custom_data == {}
    assert bag.mcap_metadata == {'hyst_run': {'who': 'foxglove'}}
    messages = list(bag.messages())
    assert [m.topic for m in messages[:2]] == ['/tuning', '/clock']
    tuning = [m.msg for m in messages if m.topic == '/tuning']
    assert tuning[3].note == 'step 3'
    assert tuning[3].header.frame_id == 'ctrl'
    assert [(g.name, g.value) for g in tuning[3].gains] == [
        ('kp', 4.0),
        ('ki', pytest.approx(0.3)),
    ]
    assert [m.msg.clock.sec for m in messages if m.topic == '/clock'] == [0, 1, 2, 3, 4]


def test_schema_that_differs_from_jazzy_definition(tmp_path: Path) -> None:
    """A foreign bag's own definition wins over the built-in one of the same name."""
    path = tmp_path / 'old.mcap'
    with open(path, 'wb') as stream:
        writer = Ros2McapWriter(stream)
        schema = writer.register_msgdef('std_msgs/msg/Float64', 'float32 data\nint8 extra\n')
        writer.write_message('/f', schema, {'data': 1.5, 'extra': -3}, log_time=T0)
        writer.finish()
    (message,) = open_bag(path).messages()
    assert (message.msg.data, message.msg.extra) == (1.5, -3)


def test_custom_type_written_with_msgdef(tmp_path: Path) -> None:
    with BagWriter(tmp_path / 'custom') as writer:
        writer.add_topic('/tuning', 'hyst_test/msg/Tuning', [], msgdef=CUSTOM_MSGDEF)
        types = get_typestore(Stores.EMPTY)
        from rosbags.typesys import get_types_from_msg

        types.register(get_types_from_msg(CUSTOM_MSGDEF, 'hyst_test/msg/Tuning'))
        t = types.types
        msg = t['hyst_test/msg/Tuning'](
            header=t['std_msgs/msg/Header'](
                stamp=t['builtin_interfaces/msg/Time'](sec=1, nanosec=2), frame_id='x'
            ),
            gains=[t['hyst_test/msg/Gain'](name='kd', value=0.5)],
            note='n',
        )
        writer.write('/tuning', bytes(types.serialize_cdr(msg, 'hyst_test/msg/Tuning')), T0)
    (message,) = open_bag(tmp_path / 'custom').messages()
    assert message.msg.gains[0].name == 'kd'
    info = yaml.safe_load((tmp_path / 'custom' / 'metadata.yaml').read_text())
    topic = info['rosbag2_bagfile_information']['topics_with_message_count'][0]
    assert topic['topic_metadata']['type_description_hash'].startswith('RIHS01_')


def test_directory_without_metadata_and_truncated_mcap(tmp_path: Path, store: Typestore) -> None:
    """A crash leaves no metadata.yaml and an MCAP without summary; what is there is read."""
    bag_dir = tmp_path / 'full'
    write_sample_bag(bag_dir, store, n=40, chunk_size=512)
    data = (bag_dir / 'full_0.mcap').read_bytes()
    crashed = tmp_path / 'crashed'
    crashed.mkdir()
    (crashed / 'crashed_0.mcap').write_bytes(data[: len(data) // 2])
    bag = open_bag(crashed)
    assert bag.truncated
    assert bag.topics == {'/joint_states': JOINT_STATE, '/theta': MULTI_ARRAY, '/clock': CLOCK}
    messages = list(bag.messages())
    assert 10 < len(messages) < 120
    assert sum(bag.message_counts.values()) == len(messages)
    assert [m.log_time_ns for m in messages] == sorted(m.log_time_ns for m in messages)
    assert messages[-1].msg is not None
    assert [m.topic for m in messages[:3]] == ['/clock', '/joint_states', '/theta']


def test_writer_errors(tmp_path: Path, store: Typestore) -> None:
    occupied = tmp_path / 'occupied'
    occupied.mkdir()
    (occupied / 'x').write_text('x')
    with pytest.raises(BagError, match=f'{re.escape(str(occupied))}: .*not an empty directory'):
        BagWriter(occupied)
    (tmp_path / 'empty_ok').mkdir()
    BagWriter(tmp_path / 'empty_ok').close()
    with pytest.raises(BagError, match='custom_data'):
        BagWriter(tmp_path / 'bad_custom', custom_data={'a': 1})  # type: ignore[dict-item]
    with BagWriter(tmp_path / 'w') as writer:
        with pytest.raises(BagError, match='unknown message type'):
            writer.add_topic('/x', 'nope_msgs/msg/Nope', [])
        with pytest.raises(BagError, match='rosbags Qos'):
            writer.add_topic('/x', CLOCK, [{'history': 'keep_last'}])  # type: ignore[list-item]
        writer.add_topic('/clock', CLOCK, [])
        with pytest.raises(BagError, match='already added'):
            writer.add_topic('/clock', CLOCK, [])
        with pytest.raises(BagError, match="unknown topic '/other'"):
            writer.write('/other', clock(store, 0), T0)
        with pytest.raises(BagError, match='log_time_ns'):
            writer.write('/clock', clock(store, 0), -1)
        with pytest.raises(BagError, match='reserved'):
            writer.add_mcap_metadata('rosbag2', {})
    with pytest.raises(BagError, match='flush_interval_s must be > 0'):
        BagWriter(tmp_path / 'bad_flush', flush_interval_s=0.0)
    with pytest.raises(BagError, match="unknown compression 'rar'"):
        BagWriter(tmp_path / 'bad_comp', compression='rar')
    with pytest.raises(BagError, match='bag is closed'):
        writer.write('/clock', clock(store, 0), T0)


def test_reader_errors_name_the_path(tmp_path: Path, store: Typestore) -> None:
    missing = tmp_path / 'missing'
    with pytest.raises(BagError, match=re.escape(f'{missing}: no such')):
        open_bag(missing)
    empty = tmp_path / 'empty_dir'
    empty.mkdir()
    with pytest.raises(BagError, match=re.escape(f'{empty}: not a rosbag2 bag')):
        open_bag(empty)
    not_mcap = tmp_path / 'notes.mcap'
    not_mcap.write_text('hello, this is not an mcap file')
    with pytest.raises(BagError, match=re.escape(f'{not_mcap}: not an MCAP file: InvalidMagic')):
        open_bag(not_mcap)
    json_mcap = tmp_path / 'json.mcap'
    with open(json_mcap, 'wb') as stream:
        writer = McapWriter(stream)
        writer.start(profile='', library='test')
        sid = writer.register_schema('Thing', 'jsonschema', b'{}')
        cid = writer.register_channel('/thing', 'json', sid)
        writer.add_message(cid, log_time=1, data=b'{}', publish_time=1)
        writer.finish()
    with pytest.raises(
        BagError, match=re.escape(f"{json_mcap}: MCAP profile is '', expected 'ros2'")
    ):
        open_bag(json_mcap)
    json_ros2 = tmp_path / 'json_ros2.mcap'
    with open(json_ros2, 'wb') as stream:
        writer = McapWriter(stream)
        writer.start(profile='ros2', library='test')
        sid = writer.register_schema('Thing', 'jsonschema', b'{}')
        writer.register_channel('/thing', 'json', sid)
        writer.finish()
    with pytest.raises(
        BagError, match=re.escape(f'{json_ros2}: topic /thing: unknown message encoding')
    ):
        open_bag(json_ros2)
    broken_meta = tmp_path / 'broken_meta'
    broken_meta.mkdir()
    (broken_meta / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9}\n')
    with pytest.raises(BagError, match=re.escape(f'{broken_meta}: ReaderError: A metadata key')):
        open_bag(broken_meta)
    lost = tmp_path / 'lost_file'
    write_sample_bag(lost, store, n=1)
    (lost / 'lost_file_0.mcap').unlink()
    with pytest.raises(BagError, match=re.escape(f'{lost}: ReaderError: Some database files')):
        open_bag(lost)
    write_sample_bag(tmp_path / 'ok', store, n=1)
    with pytest.raises(BagError, match='no such topic'):
        list(open_bag(tmp_path / 'ok').messages(['/nope']))


def test_bag_module_does_not_import_rclpy() -> None:
    import subprocess

    code = 'import sys, hyst_lab.bag; sys.exit(int("rclpy" in sys.modules))'
    result = subprocess.run(
        [sys.executable, '-c', code],
        check=False,
        timeout=60,
        env={'PYTHONPATH': str(Path(bagmod.__file__).parents[1])},
    )
    assert result.returncode == 0


def test_build_msgdef_follows_rosbag2_layout() -> None:
    sources = {
        'hyst_test/msg/Tuning': '# tuning\nstd_msgs/Header header\nGain[] gains\nstring note\n',
        'hyst_test/msg/Gain': 'string name\nfloat64 value  # [1]\nint32 LIMIT=3\n',
        'std_msgs/msg/Header': 'builtin_interfaces/Time stamp\nstring frame_id\n',
        'builtin_interfaces/msg/Time': 'int32 sec\nuint32 nanosec\n',
    }
    loaded: list[str] = []

    def load(name: str) -> str:
        loaded.append(name)
        return sources[name]

    text = build_msgdef('hyst_test/msg/Tuning', load)
    sep = '\n' + '=' * 80 + '\n'
    assert text == (
        sources['hyst_test/msg/Tuning']
        + sep
        + 'MSG: hyst_test/Gain\n'
        + sources['hyst_test/msg/Gain']
        + sep
        + 'MSG: std_msgs/Header\n'
        + sources['std_msgs/msg/Header']
        + sep
        + 'MSG: builtin_interfaces/Time\n'
        + sources['builtin_interfaces/msg/Time']
    )
    assert sorted(loaded) == sorted(sources)
    assert has_builtin_definition(JOINT_STATE)
    assert not has_builtin_definition('hyst_test/msg/Tuning')
    with pytest.raises(BagError, match='not understood'):
        build_msgdef('not a type', load)


def killed_copy(source: Path, target: Path, length: int | None = None) -> Path:
    """Copy the MCAP file of ``source`` into ``target`` (no metadata.yaml), cut at ``length``."""
    data = next(source.glob('*.mcap')).read_bytes()
    target.mkdir()
    (target / f'{target.name}_0.mcap').write_bytes(data if length is None else data[:length])
    return target


def test_flush_interval_puts_complete_chunks_on_disk(tmp_path: Path, store: Typestore) -> None:
    """What the file holds while the writer is open is what a SIGKILL would leave."""
    with BagWriter(tmp_path / 'live', custom_data={'run': 'x'}, flush_interval_s=1e-9) as writer:
        writer.add_topic('/clock', CLOCK, [make_qos()])
        writer.add_mcap_metadata('hyst_run', {'run': 'x'})
        for i in range(20):
            writer.write('/clock', clock(store, i), T0 + i)
        killed = killed_copy(tmp_path / 'live', tmp_path / 'killed')
    bag = open_bag(killed)
    assert bag.truncated
    assert bag.message_counts == {'/clock': 20}  # every write flushed its own chunk
    assert [m.msg.clock.nanosec // 1_000_000 for m in bag.messages()] == list(range(20))
    assert bag.mcap_metadata['hyst_run'] == {'run': 'x'}
    with BagWriter(tmp_path / 'unflushed') as writer:
        writer.add_mcap_metadata('hyst_run', {'run': 'y'})  # on disk at once
        writer.add_topic('/clock', CLOCK, [make_qos()])
        writer.write('/clock', clock(store, 0), T0)
        unflushed = open_bag(killed_copy(tmp_path / 'unflushed', tmp_path / 'unflushed_killed'))
    assert unflushed.mcap_metadata['hyst_run'] == {'run': 'y'}
    assert unflushed.message_counts == {}  # the open chunk held the channel and the message


def test_repair_rebuilds_summary_and_metadata(tmp_path: Path, store: Typestore) -> None:
    from rosbags.highlevel import AnyReader

    full = tmp_path / 'full'
    write_sample_bag(full, store, n=40, chunk_size=512)
    cut = len(next(full.glob('*.mcap')).read_bytes()) * 2 // 3
    bag_dir = killed_copy(full, tmp_path / 'crashed', cut)
    before = open_bag(bag_dir)
    assert before.truncated
    with pytest.raises((AnyReaderError, FileNotFoundError)):
        with AnyReader([bag_dir]):  # rosbags cannot open it: no metadata.yaml
            pass
    result = repair_bag(bag_dir)
    assert result.repaired and result.messages == sum(before.message_counts.values())
    assert (bag_dir / 'crashed_0.mcap.truncated').read_bytes() == next(
        full.glob('*.mcap')
    ).read_bytes()[:cut]
    after = open_bag(bag_dir)
    assert not after.truncated
    assert after.message_counts == before.message_counts
    assert [m.cdr for m in after.messages()] == [m.cdr for m in before.messages()]
    with AnyReader([bag_dir]) as reader:  # rosbags: metadata.yaml, summary, RIHS01 hashes
        assert reader.message_count == result.messages
    with open(bag_dir / 'crashed_0.mcap', 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == result.messages
    info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['message_count'] == result.messages
    topics = {
        t['topic_metadata']['name']: t['topic_metadata'] for t in info['topics_with_message_count']
    }
    assert topics['/clock']['offered_qos_profiles'][0]['reliability'] == 'best_effort'
    assert not repair_bag(bag_dir).repaired  # a complete bag is left alone


def damage_chunk(mcap: Path, index: int = 1) -> int:
    """Overwrite the first 16 data bytes of chunk ``index`` of ``mcap``; return its offset."""
    with open(mcap, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > index
    chunk = summary.chunk_indexes[index]
    # opcode, length, start and end time, uncompressed size and crc, compression, data length
    at = chunk.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + len(chunk.compression) + 8
    data = bytearray(mcap.read_bytes())
    data[at : at + 16] = b'\xff' * 16
    mcap.write_bytes(bytes(data))
    return int(chunk.chunk_start_offset)


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
@pytest.mark.parametrize('metadata', [True, False], ids=['rosbags', 'scan'])
def test_damaged_chunk_is_a_bag_error(
    tmp_path: Path, store: Typestore, compression: str, metadata: bool
) -> None:
    """A chunk that cannot be decompressed, or whose checksum fails, names file and offset."""
    bag_dir = tmp_path / 'damaged'
    write_sample_bag(bag_dir, store, n=40, compression=compression, chunk_size=512)
    if not metadata:
        (bag_dir / 'metadata.yaml').unlink()
    mcap = bag_dir / 'damaged_0.mcap'
    offset = damage_chunk(mcap)
    what = 'does not match its checksum' if compression == 'none' else 'cannot be decompressed'
    pattern = re.escape(f'{mcap}: damaged bag: chunk at offset {offset} {what} (')
    with pytest.raises(BagError, match=pattern):
        list(open_bag(bag_dir).messages())
    with pytest.raises(BagError, match=pattern):
        list(open_bag(mcap).messages())


@pytest.mark.parametrize('text', ['', ' \n\n\t\n'], ids=['zero_bytes', 'whitespace'])
def test_empty_metadata_yaml_is_read_like_a_missing_one(
    tmp_path: Path, store: Typestore, text: str
) -> None:
    full = tmp_path / 'full'
    write_sample_bag(full, store, n=20, chunk_size=512)
    bag_dir = killed_copy(full, tmp_path / 'empty_meta')  # a complete file, no metadata.yaml
    missing = open_bag(bag_dir)
    (bag_dir / 'metadata.yaml').write_text(text)
    empty = open_bag(bag_dir)
    assert not empty.truncated
    assert empty.topics == missing.topics
    assert empty.message_counts == missing.message_counts == dict.fromkeys(missing.topics, 20)
    assert empty.custom_data == missing.custom_data == {'run': 'r1', 'params': '{"k": 2}'}
    assert empty.mcap_metadata == missing.mcap_metadata
    rows = [(m.topic, m.log_time_ns, m.cdr) for m in empty.messages()]
    assert rows == [(m.topic, m.log_time_ns, m.cdr) for m in missing.messages()]
    result = repair_bag(bag_dir)  # as without metadata.yaml: a metadata.yaml is written
    assert result.repaired and result.messages == 60
    info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['message_count'] == 60
    assert [m.cdr for m in open_bag(bag_dir).messages()] == [r[2] for r in rows]
