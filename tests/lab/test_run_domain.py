"""``hyst run`` picks a free ROS domain and refuses one that already has a run's nodes."""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[2]


def test_domain_with_a_plant_of_another_run_is_refused(
    ros_context: object, ros_domain_id: int, tmp_path: Path
) -> None:
    from rclpy.node import Node

    from hyst_lab.ros_run import DomainBusyError, open_monitor

    other = Node('plant', namespace='/other_run', context=ros_context)
    try:
        with pytest.raises(
            DomainBusyError, match=f'ROS domain {ros_domain_id} already has /other_run/plant'
        ):
            open_monitor(ros_domain_id)
        out = subprocess.run(
            [
                sys.executable,
                '-m',
                'hyst_lab.cli',
                'run',
                '--method',
                'cf',
                '--t-end',
                '0.1',
                '--domain',
                str(ros_domain_id),
                '--out',
                str(tmp_path / 'run'),
            ],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=REPO,
        )
    finally:
        other.destroy_node()
    assert out.returncode == 2, out.stderr
    assert f'ROS domain {ros_domain_id} already has /other_run/plant of another run' in out.stderr
    assert not (tmp_path / 'run' / 'command_filter').exists()  # nothing was started


def test_a_free_domain_is_picked_when_none_is_given(
    ros_domain_id: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from hyst_lab.ros_run import open_monitor

    first = os.getpid() % 100 + 1  # the domain the search tries first
    context = Context()
    rclpy.init(context=context, domain_id=first)
    squatter = Node('someone_else', context=context)
    monkeypatch.delenv('ROS_DOMAIN_ID')
    try:
        monitor = open_monitor()
        try:
            assert monitor.domain_id != first
            assert monitor.other_nodes(wait_s=0.3) == []
        finally:
            monitor.close()
    finally:
        squatter.destroy_node()
        rclpy.try_shutdown(context=context)


def test_a_defaulted_domain_that_is_busy_is_left_for_a_free_one(
    ros_context: object, ros_domain_id: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """env.sh's own pick (HYST_DOMAIN_DEFAULTED=1) is a starting point, not a demand."""
    from rclpy.node import Node

    from hyst_lab.ros_run import open_monitor

    squatter = Node('someone_else', context=ros_context)
    monkeypatch.setenv('HYST_DOMAIN_DEFAULTED', '1')
    try:
        monitor = open_monitor()
        try:
            assert monitor.domain_id != ros_domain_id
        finally:
            monitor.close()
    finally:
        squatter.destroy_node()


pytestmark = pytest.mark.ros
