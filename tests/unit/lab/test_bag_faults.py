"""
Bags cut short, a killed recorder's bag and a hand-recorded real-time bag, read by hyst.

Synthesised from the committed reference run (no ROS needed): each test fails on the code
before the run record, the repair and the alignment by receive time.
"""

from __future__ import annotations

import json
from pathlib import Path
import shutil

from hyst_cli import hyst
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos
from rosbags.typesys import get_typestore, Stores

from hyst_lab.analysis.analyze import analyze_bag, read_bag_run
from hyst_lab.analysis.replay import regression_replay
from hyst_lab.bag import BagWriter, open_bag
from hyst_lab.bag.run_record import RECORD_NAME

REPO = Path(__file__).resolve().parents[3]
REFERENCE = REPO / 'bags' / 'reference' / 'command_filter'
T_CUT_S = 2.0


def write_first_seconds(
    bag_dir: Path, *, close: bool = True, custom: bool = True, t_cut_s: float = T_CUT_S
) -> None:
    """Copy the reference run's messages logged before ``t_cut_s`` (its run record included)."""
    ref = open_bag(REFERENCE)
    writer = BagWriter(
        bag_dir,
        custom_data=ref.custom_data if custom else None,
        flush_interval_s=1e-9 if not close else None,
    )
    writer.add_mcap_metadata(RECORD_NAME, ref.custom_data)
    for topic, type_name in ref.topics.items():
        writer.add_topic(topic, type_name, [])
    for m in ref.messages():
        if m.log_time_ns < t_cut_s * 1e9:
            writer.write(m.topic, m.cdr, m.log_time_ns)
    if close:
        writer.close()
    else:
        writer.flush()  # what the flush interval leaves on disk; then "SIGKILL": no close


def test_short_bag_is_reported_incomplete_with_its_real_end(tmp_path: Path) -> None:
    write_first_seconds(tmp_path / 'short')
    got = analyze_bag(tmp_path / 'short')
    assert got['completed'] is False
    assert got['t_end_s'] == pytest.approx(T_CUT_S, abs=0.0025)  # reached, not the 20 s planned
    assert got['bounded'] is False  # bounded requires a completed run
    assert 'before' in got['note']
    full = analyze_bag(REFERENCE)
    assert full['completed'] is True and full['t_end_s'] == 20.0
    assert full['window_s'] == [5.0, 20.0]


def test_metric_window_of_a_short_bag_is_the_one_used(tmp_path: Path) -> None:
    """
    The reference's first 10 s (window [5, 20] s): window [5, 10], the metrics of a 10 s sim.

    The label of the table and ``window_s`` name the window the metrics were computed over,
    for ``hyst analyze`` of the bag and for ``hyst sim --t-end 10`` alike.
    """
    write_first_seconds(tmp_path / 'ten', t_cut_s=10.0)
    out = hyst('analyze', str(tmp_path / 'ten'), '--json')
    assert out.returncode == 1, out.stderr  # not completed, so not bounded
    got = json.loads(out.stdout)
    assert got['t_end_s'] == 10.0 and got['window_s'] == [5.0, 10.0]
    sim = hyst('sim', '--method', 'cf', '--t-end', '10', '--json')
    assert sim.returncode == 0, sim.stderr
    expected = json.loads(sim.stdout)
    assert expected['window_s'] == [5.0, 10.0]
    for key in ('rms_e1', 'max_abs_e1', 'iae_e1'):
        assert got[key] == pytest.approx(expected[key], rel=1e-12, abs=1e-15), key
    label = 'rms e_1 in window [5.0, 10.0] [rad]'
    assert label in hyst('analyze', str(tmp_path / 'ten')).stdout
    assert label in hyst('sim', '--method', 'cf', '--t-end', '10').stdout
    # The 2 s bag ends before the window starts: an empty window, no rms.
    write_first_seconds(tmp_path / 'short')
    short = analyze_bag(tmp_path / 'short')
    assert short['window_s'] == [5.0, pytest.approx(T_CUT_S, abs=0.0025)]
    assert short['rms_e1'] is None


@pytest.mark.parametrize('text', ['', '\n  \n'], ids=['zero_bytes', 'whitespace'])
def test_empty_metadata_yaml_is_read_from_the_mcap(tmp_path: Path, text: str) -> None:
    bag_dir = tmp_path / 'empty_metadata'
    shutil.copytree(REFERENCE, bag_dir)
    (bag_dir / 'metadata.yaml').write_text(text)
    out = hyst('analyze', str(bag_dir), '--json')
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got.pop('bag') == str(bag_dir)
    expected = analyze_bag(REFERENCE)
    expected.pop('bag')
    assert got == expected


def test_killed_recorder_bag_carries_its_run_record_in_the_mcap_metadata(tmp_path: Path) -> None:
    bag_dir = tmp_path / 'killed'
    write_first_seconds(bag_dir, close=False, custom=False)
    assert not (bag_dir / 'metadata.yaml').exists()
    bag = open_bag(bag_dir)
    assert bag.truncated and bag.custom_data == {}
    # The reference was recorded by the nodes running the compiled kernel.
    result = regression_replay(bag_dir)
    assert result.identical and result.steps == read_bag_run(bag_dir).run.time_s.size > 1000
    out = hyst('replay', str(bag_dir), '--check-controller')
    assert out.returncode == 0 and 'reproduced exactly' in out.stdout, out.stderr


def test_bag_repair_makes_a_killed_recorders_bag_readable_everywhere(tmp_path: Path) -> None:
    bag_dir = tmp_path / 'killed'
    write_first_seconds(bag_dir, close=False, custom=False)
    with pytest.raises(FileNotFoundError):  # rosbags: no metadata.yaml
        AnyReader([bag_dir]).open()
    before = open_bag(bag_dir).message_counts
    out = hyst('bag', 'repair', str(bag_dir))
    assert out.returncode == 0, out.stderr
    assert f'{sum(before.values())} messages' in out.stdout
    with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert reader.message_count == sum(before.values())
    from mcap.reader import make_reader

    with open(bag_dir / 'killed_0.mcap', 'rb') as stream:
        mcap = make_reader(stream)
        summary = mcap.get_summary()
        assert summary is not None and summary.statistics is not None
        assert {r.name for r in mcap.iter_metadata()} == {RECORD_NAME, 'rosbag2'}
    repaired = open_bag(bag_dir)
    assert not repaired.truncated and repaired.message_counts == before
    assert repaired.custom_data == open_bag(REFERENCE).custom_data  # from the run record
    analysed = json.loads(hyst('analyze', str(bag_dir), '--json').stdout)
    assert analysed['completed'] is False
    again = hyst('bag', 'repair', str(bag_dir))
    assert again.returncode == 0 and 'nothing to repair' in again.stdout
    missing = hyst('bag', 'repair', str(tmp_path / 'nope'))
    assert missing.returncode == 2 and 'nope' in missing.stderr


def test_realtime_bag_recorded_by_hand_is_aligned_by_receive_time(tmp_path: Path) -> None:
    """
    Controller times are its own (from 0), state stamps the plant's wall clock.

    As the README's hand recording gives: no run record, no sim time. Each step must pair
    with the newest state received before it and u with the next state's effort.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    t = store.types
    fields = ['time_s', 'zeta_d', 'e_1', 'v', 'theta_hat']
    wall0 = 1_765_000_000 * 10**9
    n = 200
    efforts = 13.0 + 0.2 * np.arange(n + 1)  # the torque applied, up to 53 N m
    qos: list[Qos] = []
    with BagWriter(tmp_path / 'rt') as writer:
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', qos)
        writer.add_topic('/controller/controller_state', 'std_msgs/msg/Float64MultiArray', qos)
        for k in range(n + 1):
            recv = wall0 + k * 1_000_000 + 300_000  # received 0.3 ms after each period
            stamp = t['builtin_interfaces/msg/Time'](sec=recv // 10**9 + 7, nanosec=k)
            js = t['sensor_msgs/msg/JointState'](
                header=t['std_msgs/msg/Header'](stamp=stamp, frame_id=''),
                name=['joint1'],
                position=np.array([0.01 * k]),
                velocity=np.array([0.1]),
                effort=np.array([efforts[k]]),
            )
            writer.write(
                '/joint_states', bytes(store.serialize_cdr(js, 'sensor_msgs/msg/JointState')), recv
            )
            if k < n:
                dim = t['std_msgs/msg/MultiArrayDimension'](
                    label=','.join(fields), size=len(fields), stride=5
                )
                row = t['std_msgs/msg/Float64MultiArray'](
                    layout=t['std_msgs/msg/MultiArrayLayout'](dim=[dim], data_offset=0),
                    data=np.array([k * 1e-3 + 0.5e-4, 0.0, -0.01 * k, 1.0, 0.1]),
                )
                writer.write(
                    '/controller/controller_state',
                    bytes(store.serialize_cdr(row, 'std_msgs/msg/Float64MultiArray')),
                    recv + 500_000,
                )
    run = read_bag_run(tmp_path / 'rt').run
    assert np.array_equal(run.state[:, 0], 0.01 * np.arange(n))
    assert np.array_equal(run.u, efforts[1:])
    got = analyze_bag(tmp_path / 'rt')
    assert got['peak_abs_u'] == pytest.approx(efforts[-1])
    assert got['mode'] == 'unknown'


def test_lockstep_reference_is_aligned_by_stamp(tmp_path: Path) -> None:
    run = read_bag_run(REFERENCE).run
    assert run.time_s.size == 20000 and np.all(np.isfinite(run.u))
    assert np.abs(run.u).max() > 13.0
