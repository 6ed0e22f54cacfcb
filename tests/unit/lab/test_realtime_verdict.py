"""
The real-time verdict from the nodes' /diagnostics statuses (a launched run's bag), ROS-free.

Known answers: statuses as the nodes publish them (key-values as text) give the same findings
as the loop-statistics verdict of ``hyst run``; a lockstep arm or another arm gives none.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from hyst_lab.analysis.realtime_verdict import (
    bag_recording_losses,
    read_mark,
    verdict,
    verdict_from_diagnostics,
    VERDICT_KEY,
)
from hyst_node_common.realtime import LOOP_STATS_TAG
from hyst_node_common.recorder_config import RECORDING_STATS_KEY

HELD = {'mode': 'realtime', 'rate_hz': '1000', 'deadlines_missed': '2', 'overloaded_windows': '0'}


def statuses(prefix: str = '', **changes: dict[str, str]) -> dict[str, dict[str, str]]:
    """Return the last statuses of an arm whose loops held; ``changes`` per status key."""
    base = {
        'plant: simulation loop': dict(HELD, holdable_hz='1000'),
        'plant: command input': {'watchdog_trips': '0', 'watchdog_trips_after_start': '0'},
        'controller: control loop': {
            'time_source': 'realtime',
            'rate_hz': '1000',
            'control_stopped': 'false',
            'deadlines_missed': '0',
            'overloaded_windows': '0',
            'holdable_hz': '500',
        },
    }
    keys = {'sim': 'plant: simulation loop', 'cmd': 'plant: command input'}
    keys['control'] = 'controller: control loop'
    for short, values in changes.items():
        base[keys[short]] = dict(base[keys[short]], **values)
    return {f'{prefix}/{name}': values for name, values in base.items()}


def test_loops_that_held_give_a_held_verdict() -> None:
    out = verdict_from_diagnostics(statuses())
    assert out is not None
    assert out['held'] is True and out['problems'] == [] and out['source'] == 'diagnostics'
    assert out['nodes']['plant']['deadlines_missed'] == '2'


@pytest.mark.parametrize(
    ('changes', 'expected'),
    [
        (
            {'sim': {'overloaded_windows': '3', 'deadlines_missed': '462'}},
            [
                'the plant could not hold 1000 Hz: 3 overloaded second(s), 462 deadlines missed; '
                'it can hold about 1000 Hz by its tick time'
            ],
        ),
        (
            {'control': {'overloaded_windows': '1'}},
            [
                'the controller could not hold 1000 Hz: 1 overloaded second(s), 0 deadlines '
                'missed; it can hold about 500 Hz by its tick time'
            ],
        ),
        (
            {'control': {'control_stopped': 'true'}},
            ['the controller stopped control after repeated resets (reset_stop_count)'],
        ),
        (
            {'cmd': {'watchdog_trips_after_start': '2'}},
            [
                "the plant's watchdog zeroed the drive 2 time(s) after t = 0 (no valid command "
                'for command_timeout_s)'
            ],
        ),
    ],
    ids=['plant-overloaded', 'controller-overloaded', 'control-stopped', 'watchdog'],
)
def test_each_finding_is_named(changes: dict[str, Any], expected: list[str]) -> None:
    out = verdict_from_diagnostics(statuses(**changes))
    assert out is not None and out['held'] is False
    assert out['problems'] == expected


def test_missing_figures_are_a_finding_not_a_pass() -> None:
    given = statuses()
    del given['/controller: control loop']
    given['/plant: simulation loop'].pop('overloaded_windows')
    out = verdict_from_diagnostics(given)
    assert out is not None and out['held'] is False
    assert out['problems'] == [
        'no deadline figures of the plant on /diagnostics',
        'no deadline figures of the controller on /diagnostics',
    ]


def test_the_arm_in_its_namespace_only() -> None:
    both = {**statuses('/arm1'), **statuses('/arm2', sim={'overloaded_windows': '4'})}
    arm1 = verdict_from_diagnostics(both, '/arm1')
    arm2 = verdict_from_diagnostics(both, '/arm2')
    assert arm1 is not None and arm1['held'] is True
    assert arm2 is not None and arm2['held'] is False
    assert verdict_from_diagnostics(both, '/') is None, 'no plant of the root namespace'


def test_lockstep_or_no_plant_gives_no_verdict() -> None:
    assert verdict_from_diagnostics(statuses(sim={'mode': 'lockstep'})) is None
    assert verdict_from_diagnostics({}) is None


@pytest.mark.parametrize('text', ['many', 'nan', '-1', '2.5', 'inf'])
def test_a_count_that_is_not_one_is_a_finding(text: str) -> None:
    out = verdict_from_diagnostics(statuses(sim={'overloaded_windows': text}))
    assert out is not None and out['held'] is False
    assert out['problems'] == [
        f'the plant status on /diagnostics has overloaded_windows = {text!r}, not a count'
    ]


def _held_verdict(tmp_path: Path, custom_data: dict[str, str]) -> dict[str, Any]:
    """Judge loops that held (their logs) with the recorder's counts of a bag's custom data."""
    logs = {}
    for node in ('plant', 'controller'):
        logs[node] = tmp_path / f'{node}.log'
        logs[node].write_text(f'[INFO] [1.0] [{node}]: {LOOP_STATS_TAG} {{"rate_hz": 1000.0}}\n')
    return verdict(logs, None, bag_recording_losses(custom_data))


def test_messages_the_recorder_lost_are_a_finding(tmp_path: Path) -> None:
    stats = {
        'written': {'/joint_states': 900, '/clock': 10, '/effort_controller/commands': 970},
        'lost': {'/joint_states': 100, '/effort_controller/commands': 30},
        'first_sequence': {'/joint_states': 1},
    }
    judged = _held_verdict(tmp_path, {RECORDING_STATS_KEY: json.dumps(stats)})
    assert not judged['held']
    assert judged['problems'] == [
        'the recorder lost 130 of 2000 messages of /joint_states, /effort_controller/commands '
        'before it could take them (their DDS histories overflowed; the bag has holes there): '
        '/joint_states=100, /effort_controller/commands=30'
    ]


def test_a_recorder_that_lost_nothing_leaves_the_verdict_held(tmp_path: Path) -> None:
    stats = {'written': {'/joint_states': 1000}, 'lost': {}, 'first_sequence': {}}
    assert _held_verdict(tmp_path, {RECORDING_STATS_KEY: json.dumps(stats)})['held']
    assert _held_verdict(tmp_path, {})['held']  # no counts (a bag of a recorder before them)


def test_unreadable_recording_counts_are_a_finding(tmp_path: Path) -> None:
    stats = {'written': {'/joint_states': 'many'}, 'lost': {'/joint_states': 3}}
    judged = _held_verdict(tmp_path, {RECORDING_STATS_KEY: json.dumps(stats)})
    assert not judged['held']
    (problem,) = judged['problems']
    assert problem.startswith(f"the bag's {RECORDING_STATS_KEY} cannot be read")


def test_a_stored_verdict_that_cannot_be_read_is_no_pass() -> None:
    assert read_mark({}) is None
    assert read_mark({VERDICT_KEY: '{"held": true, "problems": []}'}) == {
        'held': True,
        'problems': [],
    }
    for text, why in (('{"held": tr', 'is not valid JSON'), ('[true]', 'is not a JSON object')):
        assert read_mark({VERDICT_KEY: text}) == {
            'held': False,
            'problems': [f"the bag's {VERDICT_KEY} {why}"],
            'nodes': {},
        }


@pytest.mark.parametrize(
    'counts',
    [
        '{"lost": {"/a": Infinity}}',
        '{"lost": {"/a": 1e400}}',
        '{"lost": {"/a": NaN}}',
        '{"lost": {"/a": -5}}',
        '{"lost": {"/a": "3"}}',
        '{"lost": {"/a": true}}',
        '{"lost": {"/a": 2}, "written": {"/a": 1.5}}',
        '{"lost": [1]}',
        '{"lost": {"/a": 2}, "written": []}',
    ],
)
def test_counts_that_are_not_counts_are_named(counts: str) -> None:
    text = bag_recording_losses({RECORDING_STATS_KEY: counts})
    assert text is not None and text.startswith(f"the bag's {RECORDING_STATS_KEY} cannot be read")
