"""
The Foxglove layout config/foxglove/hyst_layout.json: it parses and plots what a bag records.

The controller's signals are picked by field name: the layout's user script
``controller_signals`` turns ``/controller/controller_state`` (std_msgs/Float64MultiArray, the
field names in ``layout.dim[0].label``) into ``/studio_script/controller_signals`` with one
field per label, on a bag, on ``hyst run --live`` and on foxglove_bridge alike (the raw topic
is the same everywhere). Every Plot path must name a topic the runs record (with the type the
reference bags have) and a field that exists: for the script's output, a field its return
type declares, that the controller of the tab's method has and that the reference bag of that
method labels, with the field's name as label; no path picks a controller signal by position.
Messages with a header are plotted by header stamp, the others by receive (log) time.
tests/toolchain/test_live_js_client.py compiles the script as the app does and runs it on the bags
and on live data.
"""

from __future__ import annotations

from collections.abc import Iterator
import copy
import dataclasses
import json
from pathlib import Path
import re
from typing import Any

from oracle.controllers import make_controller
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores

from hyst_lab.offline.params import load_run_config
from hyst_node_common.topics import (
    COMMAND_TOPIC,
    CONTROLLER_STATE_TOPIC,
    RUN_TOPICS,
    STATE_TOPIC,
)

REPO_ROOT = Path(__file__).resolve().parents[3]
LAYOUT = REPO_ROOT / 'config' / 'foxglove' / 'hyst_layout.json'
REFERENCE_BAGS = REPO_ROOT / 'bags' / 'reference'
METHODS = ('command_filter', 'dsc')
SCRIPT_PREFIX = '/studio_script/'
SIGNALS_TOPIC = SCRIPT_PREFIX + 'controller_signals'
INDEXED_RE = re.compile(r'^(?P<topic>/[A-Za-z0-9_/]+)\.(?P<field>[a-z_]+)\[(?P<index>\d+)\]$')
NAMED_RE = re.compile(r'^(?P<topic>/studio_script/[A-Za-z0-9_]+)\.(?P<field>[A-Za-z0-9_]+)$')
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


@dataclasses.dataclass(frozen=True)
class Script:
    """A user script of the layout: its input topics, output topic and output fields."""

    name: str
    inputs: list[str]
    output: str
    fields: list[str]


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


def parse_script(name: str, source: str) -> Script:
    """
    Return what a user script declares: ``inputs``, ``output`` and its return type's fields.

    The app reads ``export const output = "..."`` with a pattern and ``inputs`` as an array of
    string literals; the output's fields are the properties of the type the default export
    returns (here ``Signals``, each ``name?: number``).
    """
    inputs = re.search(r'^export const inputs = \[([^\]]*)\];$', source, re.MULTILINE)
    output = re.search(r'^\s*export\s+const\s+output\s*=\s*"([^"]+)"', source, re.MULTILINE)
    returns = re.search(
        r'^export default function \w+\([^)]*\): (\w+) \| undefined \{$', source, re.MULTILINE
    )
    assert inputs and output and returns, f'script {name}: inputs, output or main not found'
    body = re.search(
        rf'^type {returns.group(1)} = \{{\n(.*?)\n\}};$', source, re.MULTILINE | re.DOTALL
    )
    assert body, f'script {name}: no type {returns.group(1)} = {{...}};'
    fields = []
    for line in body.group(1).splitlines():
        if line.strip().startswith('//'):
            continue
        member = re.fullmatch(r'  ([A-Za-z_][A-Za-z0-9_]*)\??: number;', line)
        assert member, f'script {name}: {line!r} is not a number field'
        fields.append(member.group(1))
    topics = [t.strip().strip('"') for t in inputs.group(1).split(',')]
    return Script(name, topics, output.group(1), fields)


def scripts_of(layout: dict[str, Any]) -> dict[str, Script]:
    """Return output topic -> script, for the layout's user scripts."""
    out = {}
    for node in layout['userNodes'].values():
        script = parse_script(node['name'], node['sourceCode'])
        assert script.output not in out, f'two scripts write {script.output}'
        out[script.output] = script
    return out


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


def check_path(path: PlotPath, scripts: dict[str, Script], recorded: dict[str, Any]) -> None:
    """Assert that one Plot series names a recorded field (by name for controller signals)."""
    types = recorded[path.method]['types']
    named = NAMED_RE.match(path.value)
    if named is not None:
        topic, field = named['topic'], named['field']
        assert topic in scripts, f'{path.value}: no user script writes {topic}'
        script = scripts[topic]
        assert field in script.fields, f'{path.value}: script {script.name} has no {field}'
        (source,) = script.inputs
        assert source in types, f'{path.value}: the {path.method} reference bag lacks {source}'
        assert path.timestamp_method == 'receiveTime', path  # the script's input has no header
        labels = recorded[path.method]['first'][source].layout.dim[0].label.split(',')
        assert field in field_names(path.method), f'{path.value}: no {field} in {path.method}'
        assert field in labels, f'{path.value}: the {path.method} bag does not label {field}'
        assert path.label == field, f'{path.value} is labelled {path.label}'
        return
    match = INDEXED_RE.match(path.value)
    assert match is not None, f'{path.panel}: {path.value!r} is not topic.field[index]'
    topic, field, index = match['topic'], match['field'], int(match['index'])
    assert topic in RUN_TOPICS, f'{path.value}: {topic} is not a recorded topic'
    assert topic != CONTROLLER_STATE_TOPIC, f'{path.value}: a controller signal by position'
    assert topic in types, f'{path.value}: the {path.method} reference bag lacks {topic}'
    expected_method = 'headerStamp' if has_header(types[topic]) else 'receiveTime'
    assert path.timestamp_method == expected_method, path
    if topic == STATE_TOPIC:
        first = recorded[path.method]['first'][topic]
        assert field in JOINT_FIELDS and index < len(first.name), path
    else:
        assert topic == COMMAND_TOPIC and field == 'data' and index == 0, path


def check_layout(layout: dict[str, Any], recorded: dict[str, Any]) -> None:
    """Assert that every Plot series of ``layout`` names a field that exists."""
    scripts = scripts_of(layout)
    paths = plot_paths(layout)
    assert paths
    for path in paths:
        check_path(path, scripts, recorded)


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
    for node in layout['userNodes'].values():
        assert set(node) == {'name', 'sourceCode'}, node


def test_the_script_names_every_field_of_both_controllers() -> None:
    (script,) = scripts_of(load_layout()).values()
    assert script.inputs == [CONTROLLER_STATE_TOPIC]
    assert script.output == SIGNALS_TOPIC and script.output.startswith(SCRIPT_PREFIX)
    every = [f for m in METHODS for f in field_names(m)]
    assert set(script.fields) == set(every), 'the script type and the controllers differ'
    assert len(script.fields) == len(set(script.fields))


def test_every_path_names_a_recorded_field(recorded: dict[str, dict[str, Any]]) -> None:
    check_layout(load_layout(), recorded)


@pytest.mark.parametrize(
    ('old', 'new', 'why'),
    [
        ('controller_signals.e_1', 'controller_signals.e_9', 'script controller_signals has no'),
        ('controller_signals.theta_hat_1', 'controller_signals.theta_hat', 'no theta_hat in dsc'),
        ('controller_signals.v', 'controller_state.data[13]', 'a controller signal by position'),
        ('/joint_states.effort[0]', '/joint_states.effort[3]', 'joint_states.effort'),
    ],
)
def test_the_check_fails_on_a_field_that_does_not_exist(
    recorded: dict[str, dict[str, Any]], old: str, new: str, why: str
) -> None:
    layout = copy.deepcopy(load_layout())
    dsc_paths = [
        p
        for panel, conf in layout['configById'].items()
        if panel.startswith('Plot!dsc')
        for p in conf['paths']
    ]
    hits = [p for p in dsc_paths if p['value'].endswith(old)]
    assert hits, f'the layout has no dsc path ending in {old}'
    hits[0]['value'] = hits[0]['value'].replace(old, new)
    if new.startswith('controller_state'):
        hits[0]['value'] = '/controller/' + new
    with pytest.raises(AssertionError, match=re.escape(why)):
        check_layout(layout, recorded)


@pytest.mark.parametrize('method', METHODS)
def test_each_tab_plots_the_signals_of_the_run(method: str) -> None:
    paths = [p for p in plot_paths(load_layout()) if p.method == method]
    names = field_names(method)
    labels = {p.label for p in paths if p.value.startswith(SIGNALS_TOPIC + '.')}
    thetas = {n for n in names if n.startswith('theta_hat')}
    assert thetas and {'e_1', 'v', 'zeta_d'} | thetas <= labels
    joint = {
        INDEXED_RE.match(p.value)['field']  # type: ignore[index]
        for p in paths
        if p.value.startswith(STATE_TOPIC)
    }
    assert joint == set(JOINT_FIELDS)  # y, its rate and u = effort
