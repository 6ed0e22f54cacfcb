"""
``hyst run`` with the plant's effects on: the bag's analysis is ``hyst sim``'s, on the truth.

config/scenarios/realistic.yaml (a metric window inside 1 s added) run as processes in
lockstep: the plant publishes the measurement on /joint_states and the truth on
/plant/true_state, the recorder records both, and ``hyst analyze --json`` of the bag equals
``hyst sim --json`` of the same file in every metric (rms e_1 of the true error included); the
controller replays exactly on the recorded measurement. About 15 s.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from hyst_cli import hyst, REPO_ROOT
import pytest

from hyst_lab.bag import open_bag
from hyst_node_common.topics import STATE_TOPIC, TRUE_STATE_TOPIC

pytestmark = pytest.mark.ros  # starts ROS node processes (conftest: own domain, loopback)

REALISTIC = REPO_ROOT / 'config' / 'scenarios' / 'realistic.yaml'
T_END = '1'
N_STEPS = 1000
KEYS = (
    'method',
    't_end_s',
    'window_s',
    'samples',
    'rms_e1',
    'max_abs_e1',
    'iae_e1',
    'peak_abs_v',
    'peak_abs_u',
    'theta_hat_max',
    'bounded',
    'completed',
)


def as_json(out: Any) -> dict[str, Any]:
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    return result[0] if isinstance(result, list) else result  # type: ignore[no-any-return]


@pytest.mark.timeout(240)
def test_realistic_run_analyzes_as_hyst_sim(ros_domain_id: int, tmp_path: Path) -> None:
    config = tmp_path / 'realistic_1s.yaml'
    config.write_text(
        REALISTIC.read_text()
        + '/experiment:\n  ros__parameters:\n'
        + '    metric_window_start_s: 0.5\n    metric_window_end_s: 1.0\n'
    )
    common = ('--config', str(config), '--method', 'cf', '--t-end', T_END, '--json')
    run = as_json(hyst('run', *common, '--out', str(tmp_path / 'run')))
    bag = Path(run['bag'])
    counts = open_bag(bag).message_counts
    assert counts[TRUE_STATE_TOPIC] == counts[STATE_TOPIC] == N_STEPS + 1, counts
    analyzed = as_json(hyst('analyze', '--json', str(bag)))
    offline = as_json(hyst('sim', *common))
    assert offline['rms_e1'] is not None
    for key in KEYS:
        assert analyzed[key] == offline[key], (key, analyzed[key], offline[key])
        assert run[key] == offline[key], (key, run[key], offline[key])
    assert 'note' not in analyzed, analyzed['note']
    check = as_json(hyst('replay', str(bag), '--check-controller', '--json'))
    assert check['identical'] is True and check['steps'] == N_STEPS, check
