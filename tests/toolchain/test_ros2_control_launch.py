"""
ros2_control.launch.py: the description loads and starts the ros2_control chain and our node.

Needs ``launch`` and ``launch_ros`` (no wheels: skipped here unless the Jazzy CLI and launch are
on the path, as ../shared/tools/ros2cli/setup.sh provides). The nodes themselves (ros2_control,
robot_state_publisher) are not run: this checks what the launch file would start and with which
files.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LAUNCH_FILE = REPO / 'src' / 'hyst_lab' / 'launch' / 'ros2_control.launch.py'


def test_the_launch_file_starts_the_ros2_control_chain_and_the_controller(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    pytest.importorskip('launch', reason='launch is not installed (no wheel on PyPI)')
    pytest.importorskip('launch_ros', reason='launch_ros is not installed (no wheel on PyPI)')
    import ament_index_python.packages as index
    from launch import LaunchContext
    from launch.launch_description_sources import get_launch_description_from_python_launch_file

    # share/hyst_node_common/config is the repository's config/ once installed.
    monkeypatch.setattr(index, 'get_package_share_directory', lambda package: str(REPO))
    description = get_launch_description_from_python_launch_file(str(LAUNCH_FILE))
    context = LaunchContext()
    context.launch_configurations['namespace'] = 'arm1'
    nodes = []
    for entity in description.entities:
        nodes += entity.visit(context) or []
    started = [(n.node_package, n.node_executable) for n in nodes if hasattr(n, 'node_package')]
    assert started == [
        ('robot_state_publisher', 'robot_state_publisher'),
        ('controller_manager', 'ros2_control_node'),
        ('controller_manager', 'spawner'),
        ('adaptive_ctrl', 'controller'),
    ]
    # launch_ros keeps the namespace given to Node() until the action runs.
    given = {
        getattr(n, '_Node__node_namespace', None) for n in nodes if hasattr(n, 'node_package')
    }
    assert given == {'arm1'}
