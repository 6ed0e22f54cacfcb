"""
The Foxglove layout config/foxglove/hyst_layout.json: it parses and plots what a bag records.

Every Plot path must name a topic the runs record (with the type the reference bags have), a
field of that message and an index that exists: for ``/controller/controller_state``
(std_msgs/Float64MultiArray, the field names in ``layout.dim[0].label``) an index of the
controller's field list for the method of the tab, labelled with that field's name. Messages
with a header are plotted by header stamp, the others by receive (log) time.
"""

from __future__ import annotations

from collections.abc import Iterator
import dataclasses
import json
from pathlib import Path
import re
from typing import Any

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores

from adaptive_ctrl.controllers import make_controller
from hyst_lab.offline.params import load_run_config
from hyst_node_common.topics import (
    COMMAND_TOPIC,
    CONTROLLER_STATE_TOPIC,
    RUN_TOPICS,
    STATE_TOPIC,
)

REPO_ROOT = Path(__file__).resolve().parent.parent
LAYOUT = REPO_ROOT / 'config' / 'foxglove' / 'hyst_layout.json'
REFERENCE_BAGS = REPO_ROOT / 'bags' / 'reference'
METHODS = ('command_filter', 'dsc')
PATH_RE = re.compile(r'^(?P<topic>/[A-Za-z0-9_/]+)\.(?P<field>[a-z_]+)\[(?P<index>\d+)\]$')
JOINT_FIELDS = ('position', 'velocity', 'effort')
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


@dataclasses.dataclass(frozen=True)
class PlotPath:
    """One series of a Plot panel, with the method of the tab it is in."""

    method: str
    panel: str
    value: str
    timestamp_method: str
    label: str | None


def load_layout() -> dict[str, Any]:
    """Return the parsed layout."""
    data = json.loads(LAYOUT.read_text(encoding='utf-8'))
    assert isinstance(data, dict)
    return data


def panels_of(node: Any) -> Iterator[str]:
    """Yield the panel ids of a mosaic layout tree (a panel id or a split)."""
    if isinstance(node, str):
        yield node
        return
    assert isinstance(node, dict) and node['direction'] in ('row', 'column'), node
    yield from panels_of(node['first'])
    yield from panels_of(node['second'])


def plot_paths(layout: dict[str, Any]) -> list[PlotPath]:
    """Return every Plot series of the layout, each with the method named by its tab."""
    config = layout['configById']
    found = []
    tab = config[layout['layout']]
    for entry in tab['tabs']:
        method = entry['title'].split()[0]
        for panel in panels_of(entry['layout']):
            assert panel.startswith('Plot!'), panel
            for path in config[panel]['paths']:
                found.append(
                    PlotPath(
                        method, panel, path['value'], path['timestampMethod'], path.get('label')
                    )
                )
    return found


def has_header(msgtype: str) -> bool:
    """Return True if messages of ``msgtype`` have a ``header`` field."""
    return any(name == 'header' for name, _ in TYPESTORE.fielddefs[msgtype][1])


@pytest.fixture(scope='module')
def recorded() -> dict[str, dict[str, Any]]:
    """Return method -> topic types and the first message of each topic of its reference bag."""
    out: dict[str, dict[str, Any]] = {}
    for method in METHODS:
        with AnyReader([REFERENCE_BAGS / method], default_typestore=TYPESTORE) as reader:
            types = {c.topic: c.msgtype for c in reader.connections}
            first: dict[str, Any] = {}
            for topic in (STATE_TOPIC, CONTROLLER_STATE_TOPIC):
                conns = [c for c in reader.connections if c.topic == topic]
                for conn, _, raw in reader.messages(connections=conns):
                    first[topic] = reader.deserialize(raw, conn.msgtype)
                    break
        out[method] = {'types': types, 'first': first}
    return out


def field_names(method: str) -> list[str]:
    """Return the controller's diagnostic field names (``layout.dim[0].label``) for ``method``."""
    cfg = load_run_config()
    return list(make_controller(dataclasses.replace(cfg.controller, method=method)).field_names)


def test_layout_structure() -> None:
    layout = load_layout()
    assert {'configById', 'layout', 'globalVariables', 'userNodes', 'playbackConfig'} <= set(
        layout
    )
    config = layout['configById']
    root = layout['layout']
    assert root.startswith('Tab!')
    tabs = config[root]['tabs']
    assert [t['title'].split()[0] for t in tabs] == list(METHODS)
    assert 0 <= config[root]['activeTabIdx'] < len(tabs)
    referenced = [root] + [p for t in tabs for p in panels_of(t['layout'])]
    assert len(referenced) == len(set(referenced)), 'a panel id is used twice'
    assert set(referenced) == set(config), 'configById and the layout tree differ'
    for panel, panel_config in config.items():
        if panel.startswith('Plot!'):
            assert panel_config['xAxisVal'] == 'timestamp' and panel_config['isSynced'] is True
            assert panel_config['paths'], f'{panel} plots nothing'
            assert panel_config['foxglovePanelTitle']


def test_every_path_names_a_recorded_field(recorded: dict[str, dict[str, Any]]) -> None:
    paths = plot_paths(load_layout())
    assert paths
    for path in paths:
        match = PATH_RE.match(path.value)
        assert match is not None, f'{path.panel}: {path.value!r} is not topic.field[index]'
        topic, field, index = match['topic'], match['field'], int(match['index'])
        assert topic in RUN_TOPICS, f'{path.value}: {topic} is not a recorded topic'
        types = recorded[path.method]['types']
        assert topic in types, f'{path.value}: the {path.method} reference bag lacks {topic}'
        expected_method = 'headerStamp' if has_header(types[topic]) else 'receiveTime'
        assert path.timestamp_method == expected_method, path
        if topic == CONTROLLER_STATE_TOPIC:
            names = field_names(path.method)
            assert field == 'data' and index < len(names), path
            assert path.label == names[index], f'{path.value} is {names[index]}, not {path.label}'
            first = recorded[path.method]['first'][topic]
            assert first.layout.dim[0].label.split(',')[index] == names[index]
        elif topic == STATE_TOPIC:
            first = recorded[path.method]['first'][topic]
            assert field in JOINT_FIELDS and index < len(first.name), path
        else:
            assert topic == COMMAND_TOPIC and field == 'data' and index == 0, path


@pytest.mark.parametrize('method', METHODS)
def test_each_tab_plots_the_signals_of_the_run(method: str) -> None:
    paths = [p for p in plot_paths(load_layout()) if p.method == method]
    names = field_names(method)
    labels = {p.label for p in paths if p.value.startswith(CONTROLLER_STATE_TOPIC + '.')}
    thetas = {n for n in names if n.startswith('theta_hat')}
    assert thetas and {'e_1', 'v'} | thetas <= labels
    joint = {PATH_RE.match(p.value)['field'] for p in paths if p.value.startswith(STATE_TOPIC)}
    assert joint == set(JOINT_FIELDS)  # y, its rate and u = effort
