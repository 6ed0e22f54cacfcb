"""
Namespaces: two arms on one domain, the shipped parameter file for namespaced nodes.

The nodes' topics are relative, the shipped file keys its sections ``/**/plant``: a node in
``/arm1`` gets the file's values, and ``-p`` still wins over them. Two lockstep runs in two
namespaces of one domain (each with its own clock) run side by side, and each equals the
offline loop bit for bit.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys
from typing import Any

from hyst_cli import hyst, REPO_ROOT
import pytest

from hyst_node_common.topics import arm_ros_args, normalize_namespace, run_topics

pytestmark = pytest.mark.ros

PAPER = REPO_ROOT / 'config' / 'paper.yaml'
T_END = '0.5'
# Metrics that are derived from the recorded arrays: equal to the last bit if the runs are.
EXACT_KEYS = ('rms_e1', 'max_abs_e1', 'iae_e1', 'peak_abs_v', 'peak_abs_u', 'theta_hat_max')


def declared(namespace: str, ros_args: list[str], domain_id: int) -> dict[str, Any]:
    """Return the plant's qos_depth and joint_name as a node in ``namespace`` declares them."""
    code = (
        'import json, sys, rclpy\n'
        'from rclpy.context import Context\n'
        'from hyst_sim.plant_node import PlantNode\n'
        'ctx = Context()\n'
        f'rclpy.init(context=ctx, domain_id={domain_id}, args=sys.argv)\n'
        'node = PlantNode(context=ctx)\n'
        "print(json.dumps({n: node.get_parameter(n).value for n in ('qos_depth', 'joint_name')}"
        ' | {"ns": node.get_namespace(), "topic": node.state_pub.topic_name}))\n'
        'node.destroy_node()\n'
    )
    args = ['--ros-args', *ros_args, *arm_ros_args(namespace)]
    out = subprocess.run(
        [sys.executable, '-c', code, *args], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize('namespace', ['/', '/arm1'])
def test_shipped_file_reaches_namespaced_nodes_and_p_overrides_win(
    namespace: str, ros_domain_id: int, tmp_path: Path
) -> None:
    own = tmp_path / 'own.yaml'
    own.write_text('/**/plant:\n  ros__parameters:\n    qos_depth: 33\n    joint_name: elbow\n')
    got = declared(
        namespace, ['--params-file', str(PAPER), '--params-file', str(own)], ros_domain_id
    )
    assert got['ns'] == namespace and got['topic'] == run_topics(namespace).state
    assert (got['qos_depth'], got['joint_name']) == (33, 'elbow'), 'the file did not apply'
    got = declared(
        namespace,
        ['--params-file', str(PAPER), '--params-file', str(own), '-p', 'qos_depth:=7'],
        ros_domain_id,
    )
    assert (got['qos_depth'], got['joint_name']) == (7, 'elbow'), '-p did not win'


def test_two_arms_in_two_namespaces_share_a_domain(ros_domain_id: int, tmp_path: Path) -> None:
    runs = {
        ns: subprocess.Popen(
            [
                sys.executable,
                '-m',
                'hyst_lab.cli',
                'run',
                '--method',
                'cf',
                '--t-end',
                T_END,
                '--namespace',
                ns,
                '--domain',
                str(ros_domain_id),
                '--json',
                '--out',
                str(tmp_path / ns.strip('/')),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO_ROOT,
        )
        for ns in ('/arm1', '/arm2')
    }
    results = {}
    for ns, proc in runs.items():
        out, err = proc.communicate(timeout=240)
        assert proc.returncode == 0, err
        results[ns] = json.loads(out)
    sim = hyst('sim', '--method', 'cf', '--t-end', T_END, '--json')
    assert sim.returncode == 0, sim.stderr
    offline = json.loads(sim.stdout)
    for ns, result in results.items():
        assert result['namespace'] == ns
        for key in EXACT_KEYS:
            assert result[key] == offline[key], (ns, key, result[key], offline[key])
        bag = tmp_path / ns.strip('/') / 'command_filter'
        check = hyst('replay', str(bag), '--check-controller', '--json')
        assert check.returncode == 0, check.stderr
        assert json.loads(check.stdout)['identical'] is True
        from hyst_lab.bag import open_bag

        topics = set(open_bag(bag).topics)
        assert set(run_topics(ns)[:3]) <= topics and f'{ns}/clock' in topics, topics


def test_a_bag_of_two_arms_needs_a_namespace(tmp_path: Path) -> None:
    from hyst_lab.analysis.analyze import bag_namespace
    from hyst_lab.bag import BagError

    topics = ['/arm1/controller/controller_state', '/arm2/controller/controller_state']
    with pytest.raises(BagError, match='namespaces /arm1, /arm2: choose one'):
        bag_namespace(topics, None, 'b')
    assert bag_namespace(topics, 'arm2', 'b') == '/arm2'
    assert bag_namespace(['/controller/controller_state'], None, 'b') == '/'


@pytest.mark.parametrize('bad', ['1arm', 'arm-1', 'a//b', 'a b'])
def test_bad_namespaces_are_refused(bad: str, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match='is not a ROS 2 namespace'):
        normalize_namespace(bad)
    out = hyst('run', '--t-end', '0.1', '--namespace', bad, '--out', str(tmp_path / 'r'))
    assert out.returncode == 2 and '--namespace' in out.stderr, out.stderr
    assert 'Traceback' not in out.stderr
