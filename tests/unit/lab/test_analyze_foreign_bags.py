"""
Analysis of runs written by other tools.

The first 2 s of the committed reference run, re-written once with rosbags' rosbag2 MCAP
writer and once as a bare .mcap with mcap-ros2-support, give the metrics of the offline
simulation of the same 2 s.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from mcap_ros2.writer import Writer as Ros2McapWriter
import pytest
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import get_typestore, Stores
import yaml

from hyst_lab.analysis.analyze import analyze_bag
from hyst_lab.bag import open_bag
from hyst_lab.bag.run_record import PARAMS_KEY
from hyst_lab.offline.fastsim import simulate_fast
from hyst_lab.offline.metrics import compute_metrics
from hyst_lab.offline.params import load_run_config
from hyst_node_common.recorder_config import RECORDING_STATS_KEY

REFERENCE = Path(__file__).resolve().parents[3] / 'bags' / 'reference' / 'command_filter'
T_END_S = 2.0
WINDOW = [1.0, 2.0]
KEYS = (
    'samples',
    'rms_e1',
    'max_abs_e1',
    'iae_e1',
    'peak_abs_v',
    'peak_abs_u',
    'theta_hat_max',
    'bounded',
)


def first_seconds() -> list[Any]:
    """Return the reference messages of the first T_END_S seconds (states up to T_END_S)."""
    out = []
    commands = 0
    for m in open_bag(REFERENCE).messages():
        msg = m.msg
        if m.topic == '/joint_states':
            keep = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 <= T_END_S
        elif m.topic == '/clock':
            keep = msg.clock.sec + msg.clock.nanosec * 1e-9 <= T_END_S
        elif m.topic == '/controller/controller_state':
            keep = float(msg.data[0]) < T_END_S
        else:
            commands += 1
            keep = commands <= round(T_END_S * 1000)
        if keep:
            out.append(m)
    return out


def short_params() -> dict[str, Any]:
    params = yaml.safe_load(open_bag(REFERENCE).custom_data[PARAMS_KEY])
    params['/experiment']['ros__parameters'].update(
        t_end_s=T_END_S, metric_window_start_s=WINDOW[0], metric_window_end_s=WINDOW[1]
    )
    return params


def write_rosbags_bag(
    bag_dir: Path, messages: list[Any], custom: dict[str, str] | None = None
) -> Path:
    """Write ``messages`` with rosbags' writer, the short run's parameters as custom data."""
    store = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsWriter(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for key, text in {PARAMS_KEY: yaml.safe_dump(short_params()), **(custom or {})}.items():
            writer.set_custom_data(key, text)
        conns = {}
        for m in messages:
            if m.topic not in conns:
                conns[m.topic] = writer.add_connection(m.topic, m.type_name, typestore=store)
            writer.write(conns[m.topic], m.log_time_ns, m.cdr)
    return bag_dir


@pytest.fixture(scope='module')
def expected() -> dict[str, Any]:
    cfg = load_run_config()
    cfg = dataclasses.replace(
        cfg,
        experiment=dataclasses.replace(
            cfg.experiment,
            t_end_s=T_END_S,
            metric_window_start_s=WINDOW[0],
            metric_window_end_s=WINDOW[1],
        ),
    )
    run = simulate_fast(cfg)  # the reference bags come from the nodes running the kernel
    return compute_metrics(run, cfg.experiment.window_s, cfg.experiment.signal_bound, T_END_S)


def test_rosbags_written_rosbag2_mcap(tmp_path: Path, expected: dict[str, Any]) -> None:
    got = analyze_bag(write_rosbags_bag(tmp_path / 'rosbags_copy', first_seconds()))
    for key in KEYS:
        assert got[key] == expected[key], key


def _as_dict(msg: Any) -> Any:
    if hasattr(msg, '__dataclass_fields__'):
        return {
            k: _as_dict(getattr(msg, k)) for k in msg.__dataclass_fields__ if k != '__msgtype__'
        }
    if hasattr(msg, 'tolist'):
        return msg.tolist()
    if isinstance(msg, list):
        return [_as_dict(x) for x in msg]
    return msg


def test_mcap_ros2_support_bare_mcap(tmp_path: Path, expected: dict[str, Any]) -> None:
    bag = open_bag(REFERENCE)
    path = tmp_path / 'foxglove.mcap'
    with open(path, 'wb') as stream:
        writer = Ros2McapWriter(stream)
        store = get_typestore(Stores.ROS2_JAZZY)
        schemas = {
            topic: writer.register_msgdef(
                type_name, store.generate_msgdef(type_name, ros_version=2)[0]
            )
            for topic, type_name in bag.topics.items()
        }
        for m in first_seconds():
            writer.write_message(
                m.topic, schemas[m.topic], _as_dict(m.msg), log_time=m.log_time_ns
            )
        writer.finish()
    override = tmp_path / 'short.yaml'
    override.write_text(yaml.safe_dump({'/experiment': short_params()['/experiment']}))
    got = analyze_bag(path, override)
    assert open_bag(path).custom_data == {}
    for key in KEYS:
        assert got[key] == expected[key], key


def test_a_controller_that_skipped_its_last_periods_before_t_end_completed(
    tmp_path: Path,
) -> None:
    # As a real-time controller that missed deadlines: no steps at 1.998 and 1.999 s, one at
    # t_end = 2 s. The run got to t_end: completed (and bounded), not 'ends before t_end'.
    bag_dir = tmp_path / 'skipped'
    state = '/controller/controller_state'
    at_t_end = next(
        m for m in open_bag(REFERENCE).messages([state]) if float(m.msg.data[0]) == T_END_S
    )
    messages = [
        m
        for m in [*first_seconds(), at_t_end]
        if m.topic != state or not 1.9975 < float(m.msg.data[0]) < T_END_S
    ]
    assert sum(m.topic == state for m in messages) == round(T_END_S * 1000) - 1
    got = analyze_bag(write_rosbags_bag(bag_dir, sorted(messages, key=lambda m: m.log_time_ns)))
    assert got['completed'] is True and got['bounded'] is True, got
    assert got['t_end_s'] == T_END_S


def test_a_bag_that_lacks_the_runs_beginning_says_so(tmp_path: Path) -> None:
    # A recorder that joined late (or lost the first messages): the first controller step in
    # the bag is at 0.5 s. Not complete, and not 'ends before t_end' (it does not).
    bag_dir = tmp_path / 'late'
    state = '/controller/controller_state'
    messages = [
        m for m in first_seconds() if m.topic != state or float(m.msg.data[0]) >= 0.5 - 1e-9
    ]
    got = analyze_bag(write_rosbags_bag(bag_dir, messages))
    assert got['completed'] is False and got['bounded'] is False, got
    assert got['note'] == (
        "the bag begins at t = 0.5 s, after the run's start (its first controller steps are "
        'not recorded)'
    )


def test_the_messages_a_recorder_lost_are_noted(tmp_path: Path) -> None:
    # The recorder stores its counts in the bag (custom data hyst.recording): a launched or
    # lockstep run's bag says what it lacks; analysis goes on with what is there.
    stats = {
        'written': {'/joint_states': 1990, '/controller/controller_state': 2000},
        'lost': {'/joint_states': 11},
        'first_sequence': {'/joint_states': 1},
    }
    notes = {}
    for name, text in (('lost', json.dumps(stats)), ('garbled', '{"lost": ')):
        bag_dir = write_rosbags_bag(tmp_path / name, first_seconds(), {RECORDING_STATS_KEY: text})
        notes[name] = analyze_bag(bag_dir)['note']
    assert notes['lost'] == (
        'the recorder lost 11 of 2001 messages of /joint_states before it could take them '
        '(their DDS histories overflowed; the bag has holes there): /joint_states=11'
    )
    assert notes['garbled'] == f"the bag's {RECORDING_STATS_KEY} is not valid JSON"
