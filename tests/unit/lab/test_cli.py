"""The ``hyst`` command end to end: sim, run (the main job, short), analyze, replay, errors."""

from __future__ import annotations

import json
import os
from pathlib import Path
import re
import subprocess
import sys

from hyst_cli import hyst
import pytest

REPO = Path(__file__).resolve().parents[3]
REFERENCE = REPO / 'bags' / 'reference'
KEYS = {
    'method',
    't_end_s',
    'window_s',
    'rms_e1',
    'max_abs_e1',
    'iae_e1',
    'peak_abs_v',
    'peak_abs_u',
    'theta_hat_max',
    'bounded',
}


def test_sim_json_has_the_documented_keys() -> None:
    out = hyst('sim', '--method', 'cf', '--t-end', '6', '--json')
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert KEYS <= set(data)
    assert data['method'] == 'command_filter' and data['t_end_s'] == 6.0
    assert data['window_s'] == [5.0, 6.0] and data['bounded'] is True


def test_sim_table_lists_both_methods() -> None:
    out = hyst('sim', '--t-end', '1')
    assert out.returncode == 0, out.stderr
    assert 'proposed (command filter)' in out.stdout and 'DSC baseline' in out.stdout
    assert 'rms e_1' in out.stdout


def test_bad_parameter_file_fails_with_named_parameter(tmp_path: Path) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/controller:\n  ros__parameters:\n    filter_tau: 2.0\n')
    out = hyst('sim', '--config', str(bad))
    assert out.returncode == 2
    assert '/controller.filter_tau' in out.stderr and '2.0' in out.stderr
    assert '(0.0, 1.0]' in out.stderr
    unknown = tmp_path / 'unknown.yaml'
    unknown.write_text('/plant:\n  ros__parameters:\n    inertia: 0.5\n')
    out = hyst('sim', '--config', str(unknown))
    assert out.returncode == 2 and 'unknown parameter /plant.inertia' in out.stderr


@pytest.mark.processes  # starts node processes
@pytest.mark.timeout(400)
def test_run_main_job_short(tmp_path: Path, ros_domain_id: int) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    out_dir = tmp_path / 'run'
    out = hyst(
        'run', '--t-end', '0.3', '--out', str(out_dir), '--json', '--report', env=env, timeout=360
    )
    assert out.returncode == 0, out.stderr[-3000:]
    results = json.loads(out.stdout)
    assert [r['method'] for r in results] == ['command_filter', 'dsc']
    assert all(r['bounded'] and r['samples'] == 300 for r in results)
    for method in ('command_filter', 'dsc'):
        assert (out_dir / method / 'metadata.yaml').is_file()
        assert list((out_dir / method).glob('*.mcap'))
    report = out_dir / 'report'
    assert (report / 'report.md').is_file()
    assert len(list(report.glob('fig*.png'))) == 6
    assert '0.30/0.30 s sim time' in out.stderr  # the progress bar reached the end
    again = hyst('analyze', str(out_dir / 'dsc'), '--json')
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout)['rms_e1'] == results[1]['rms_e1']


def test_replay_check_controller_on_reference() -> None:
    # The references were recorded by the nodes running the compiled law: exact, and the
    # same law run in the interpreter reproduces them too.
    out = hyst('replay', str(REFERENCE / 'dsc'), '--check-controller')
    assert out.returncode == 0, out.stderr
    assert 'all 20000 commands reproduced exactly' in out.stdout
    interpreted = hyst(
        'replay', str(REFERENCE / 'dsc'), '--check-controller', '--json', '--interpreted'
    )
    assert interpreted.returncode == 0, interpreted.stderr
    assert json.loads(interpreted.stdout)['identical'] is True
    changed = hyst(
        'replay',
        str(REFERENCE / 'dsc'),
        '--check-controller',
        '--json',
        '--set',
        'adaptation_beta=4.0',
    )
    data = json.loads(changed.stdout)
    assert data['identical'] is False and data['max_abs_diff'] > 0.0
    bad = hyst(
        'replay', str(REFERENCE / 'dsc'), '--check-controller', '--set', 'adaptation_beta=-1'
    )
    assert bad.returncode == 2 and 'adaptation_beta' in bad.stderr


@pytest.mark.timeout(200)
def sim_time_reached(log_path: Path) -> float:
    """Return the largest sim time that ``hyst run``'s progress bar printed in a log, else 0."""
    text = log_path.read_text(errors='replace') if log_path.is_file() else ''
    return max((float(t) for t in re.findall(r'([0-9.]+)/[0-9.]+ s sim time', text)), default=0.0)


@pytest.mark.processes  # starts node processes
def test_run_interrupted_leaves_a_closed_consistent_bag(
    tmp_path: Path, ros_domain_id: int
) -> None:
    """Ctrl-C (SIGINT to the process group) mid-run: exit 130, every node stopped, bag ok."""
    import signal
    import time

    from hyst_lab.bag import open_bag

    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    out_dir = tmp_path / 'run'
    log = open(tmp_path / 'hyst.log', 'w')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'hyst_lab.cli', 'run', '--method', 'cf', '--out', str(out_dir)],
        cwd=REPO,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        # Interrupt once the run has stepped (its progress bar, from /clock, shows sim time):
        # the bag's size said nothing, its schemas and run record fill the first flush.
        while sim_time_reached(tmp_path / 'hyst.log') < 0.5:
            assert proc.poll() is None, (tmp_path / 'hyst.log').read_text()
            assert time.monotonic() < deadline, 'the run did not start stepping'
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=30) == 130
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        log.close()
    bag = open_bag(out_dir / 'command_filter')
    counts = bag.message_counts
    assert not bag.truncated
    steps = counts['/controller/controller_state']
    assert 0 < steps < 20001
    assert counts['/joint_states'] in (steps, steps + 1)
    assert counts['/effort_controller/commands'] == steps + 1  # plus the safe command


def test_bad_run_length_rate_and_topic_are_clean_errors() -> None:
    """No traceback, no run that never ends: exit 2 and a message naming the value."""
    for args, text in (
        (('sim', '--t-end', '0.0001'), '--t-end 0.0001 s is shorter than one control'),
        (('run', '--t-end', '0.0004'), '--t-end 0.0004 s is shorter than one control'),
        (('replay', str(REFERENCE / 'dsc'), '--rate', '0'), '--rate must be a finite'),
        (('replay', str(REFERENCE / 'dsc'), '--rate', 'nan'), '--rate must be a finite'),
        (('replay', str(REFERENCE / 'dsc'), '--topic', '/nope'), '--topic /nope: no such topic'),
    ):
        out = hyst(*args)
        assert out.returncode == 2, (args, out.stderr)
        assert text in out.stderr and 'Traceback' not in out.stderr, (args, out.stderr)


def test_model_mismatch_is_noted(tmp_path: Path) -> None:
    cfg = tmp_path / 'mismatch.yaml'
    cfg.write_text(
        '/controller:\n  ros__parameters:\n    control_gains_g: [1.0, 1.5]\n'
        '    hysteresis_gamma: 4.0\n'
    )
    out = hyst('sim', '--config', str(cfg), '--t-end', '0.2')
    assert out.returncode == 0, out.stderr
    assert (
        'control_gains_g = [1.0, 1.5] differs from the plant model gains [1.0, 2.0]' in out.stderr
    )
    assert 'hysteresis_gamma = 4.0 differs from /plant.hysteresis_gamma = 4.125' in out.stderr
    clean = hyst('sim', '--t-end', '0.2')
    assert 'note:' not in clean.stderr
