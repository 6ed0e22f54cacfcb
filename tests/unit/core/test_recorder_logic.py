"""The recorder's configuration and logic without ROS: schema, config, topic plan, counters."""

from __future__ import annotations

from typing import Any

import pytest

from hyst_lab.ros.recording import plan_topics, publish_time_ns, Tally
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.recorder_config import (
    parse_custom_data,
    parse_topic_spec,
    RECORDER_PARAMS,
    RecorderConfig,
    RUN_MODES,
)


def valid_params(**changes: Any) -> dict[str, Any]:
    """Return a complete, valid parameter mapping of the recorder with ``changes``."""
    params: dict[str, Any] = {
        'output_dir': '/tmp/bag',
        'topics': ['/joint_states', 'theta:std_msgs/msg/Float64MultiArray'],
        'best_effort_topics': [],
        'custom_data': ['run=r1', 'note=a=b'],
        'run_params_file': '',
        'run_mode': 'lockstep',
        'qos_depth': 1000,
        'expected_publishers': 0,
        'progress_period': 0.0,
        'flush_interval_s': 1.0,
        'live_port': 0,
        'live_rate_limits': ['joint_states=100'],
        'live_wait_client_s': 0.0,
    }
    params.update(changes)
    return params


def test_config_from_valid_params() -> None:
    cfg = RecorderConfig.from_params(valid_params())
    assert cfg.topics == ('/joint_states', 'theta:std_msgs/msg/Float64MultiArray')
    assert cfg.topic_specs() == [
        ('/joint_states', None),
        ('theta', 'std_msgs/msg/Float64MultiArray'),
    ]
    assert cfg.custom_data_mapping() == {'run': 'r1', 'note': 'a=b'}
    assert cfg.to_params()['topics'] == list(cfg.topics)
    assert [s.name for s in RECORDER_PARAMS] == list(valid_params())


@pytest.mark.parametrize(
    ('changes', 'message'),
    [
        ({'output_dir': ''}, 'output_dir is required'),
        ({'topics': []}, 'topics is required'),
        ({'custom_data': ['novalue']}, "entry 'novalue' is not key=value"),
        ({'custom_data': ['=v']}, "entry '=v' is not key=value"),
        ({'topics': ['/a:Float64']}, 'type must look like pkg/msg/Type'),
        ({'topics': [':std_msgs/msg/Float64']}, 'empty topic name'),
        ({'run_mode': 'fast'}, 'run_mode'),
        ({'qos_depth': 0}, 'qos_depth'),
        ({'flush_interval_s': 0.0}, 'flush_interval_s'),
        ({'expected_publishers': -1}, 'expected_publishers'),
    ],
)
def test_bad_params_are_named(changes: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        RecorderConfig.from_params(valid_params(**changes))


def test_missing_and_unknown_params_are_errors() -> None:
    params = valid_params()
    del params['qos_depth']
    with pytest.raises(ConfigError, match='missing parameter /recorder.qos_depth'):
        RecorderConfig.from_params(params)
    with pytest.raises(ConfigError, match='unknown parameter /recorder.depth'):
        RecorderConfig.from_params(valid_params(depth=3))


def test_topic_spec_and_custom_data_parsing() -> None:
    assert parse_topic_spec(' /a : std_msgs/msg/Float64 ') == ('/a', 'std_msgs/msg/Float64')
    assert parse_topic_spec('rel') == ('rel', None)
    assert parse_custom_data(['k=1', 'k=2', 'e=']) == {'k': '2', 'e': ''}
    assert RUN_MODES == ('lockstep', 'realtime', 'unknown')


def resolve_in(namespace: str) -> Any:
    """Return a name resolver of a node in ``namespace`` (relative names inside it)."""
    return lambda name: name if name.startswith('/') else f'{namespace}/{name}'


def test_plan_resolves_names_keeps_order_and_marks_best_effort() -> None:
    plan = plan_topics(
        [('b', 'std_msgs/msg/Float64'), ('/a', None)], [' /a '], resolve_in('/arm1')
    )
    assert list(plan) == ['/arm1/b', '/a']
    assert plan['/arm1/b'].type_name == 'std_msgs/msg/Float64'
    assert not plan['/arm1/b'].best_effort
    assert plan['/a'].type_name is None and plan['/a'].best_effort


def test_plan_refuses_a_topic_twice_and_a_foreign_best_effort_entry() -> None:
    with pytest.raises(ConfigError, match='lists /arm1/x twice'):
        plan_topics([('x', None), ('/arm1/x', None)], [], resolve_in('/arm1'))
    with pytest.raises(ConfigError, match="best_effort_topics entry 'y' is not in topics"):
        plan_topics([('x', None)], ['y'], resolve_in('/arm1'))


def test_tally_counts_receipts_writes_and_sequence_gaps() -> None:
    tally = Tally()
    tally.track('/a')
    tally.track('/b')
    for seq in (1, 2, 5, 6, 10):  # 3, 4 and 7..9 never arrived: 5 lost
        tally.receive('/a', seq)
        tally.wrote('/a')
    tally.receive('/b', 7)  # a first message starts the count wherever it is
    tally.track('/a')  # subscribing again keeps the counts
    assert tally.received == {'/a': 5, '/b': 1}
    assert tally.written == {'/a': 5, '/b': 0}
    assert tally.receive_count == 6
    assert tally.lost == {'/a': 5}
    assert tally.gaps_text() == '/a=5'
    assert tally.counts_text(['/b', '/a', '/never']) == '5 messages: /b=0, /a=5, /never=0'
    assert tally.stats() == {
        'written': {'/a': 5, '/b': 0},
        'lost': {'/a': 5},
        'first_sequence': {'/a': 1, '/b': 7},  # /b: 6 published before its first one taken
    }


def test_tally_without_gaps_and_progress() -> None:
    tally = Tally()
    assert tally.gaps_text() is None and not tally.progressed()
    tally.track('/a')
    tally.receive('/a', 1)
    tally.receive('/a', 1)  # a repeated or older number is no loss
    tally.wrote('/a')
    assert tally.lost == {} and tally.gaps_text() is None
    assert tally.progressed() and not tally.progressed()
    tally.wrote('/a')
    assert tally.progressed()


def test_publish_time_is_the_source_stamp_unless_unset() -> None:
    assert publish_time_ns(123, 456) == 123
    assert publish_time_ns(0, 456) == 456
