"""Smoke test: the default parameter file is found and read, wherever the package is installed."""

from pathlib import Path

from hyst_node_common.param_file import default_param_file, load_param_file
from hyst_node_common.topics import CONTROLLER_STATE_TOPIC, RUN_TOPICS, STATE_TOPIC


def test_default_param_file_has_every_section() -> None:
    """Find ``paper.yaml`` (installed share/ or source tree) and read its three sections."""
    path = default_param_file()
    assert path.name == 'paper.yaml'
    sections = load_param_file(path)
    assert {'/plant', '/controller', '/experiment'} <= set(sections)


def test_load_param_file_normalises_node_names(tmp_path: Path) -> None:
    """Return node sections with a leading slash and their ``ros__parameters``."""
    path = tmp_path / 'params.yaml'
    path.write_text('plant:\n  ros__parameters:\n    qos_depth: 7\n', encoding='utf-8')
    assert load_param_file(path) == {'/plant': {'qos_depth': 7}}


def test_topic_names() -> None:
    """Name the recorded topics once, the controller state under the controller's name."""
    assert STATE_TOPIC == '/joint_states'
    assert CONTROLLER_STATE_TOPIC == '/controller/controller_state'
    assert STATE_TOPIC in RUN_TOPICS and CONTROLLER_STATE_TOPIC in RUN_TOPICS
