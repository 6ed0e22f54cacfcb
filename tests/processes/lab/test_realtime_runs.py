"""
``hyst run --realtime``: the closed loop of plant, controller and recorder as processes.

Behaviour, not timing: at 100 Hz, a rate a loaded 2-core machine (and one 3x slower) holds, the
real-time run tracks like the offline loop at the same rate; started 1.5 rad off the reference
with a tight ``command_limit`` it saturates, recovers and tracks without a reset; at 10 kHz, a
rate no Python loop holds, the run says so and exits 3 instead of printing a result. Whether a
loaded machine held 100 Hz in every second is its business: a run that did not exits 3 and says
why (checked), and it must track all the same. Without the verdict ``hyst run`` stores (a
launched run's bag), ``hyst analyze`` finds the same one in the nodes' final /diagnostics.
"""

from __future__ import annotations

import json
from pathlib import Path
import shutil
from typing import Any

from hyst_cli import hyst
import pytest
import yaml

from hyst_lab.analysis.realtime_verdict import loop_stats, read_mark, VERDICT_KEY

pytestmark = pytest.mark.ros  # starts ROS node processes (conftest: own domain, loopback)

RATE_100_HZ = 0.01


def write_config(path: Path, period_s: float, **extra: dict[str, Any]) -> Path:
    """Write a parameter file that sets both nodes' period (and ``extra`` per section)."""
    sections: dict[str, dict[str, Any]] = {
        '/plant': {'control_period_s': period_s},
        '/controller': {'control_period_s': period_s},
    }
    for key, values in extra.items():
        sections.setdefault(f'/{key}', {}).update(values)
    text = ''.join(
        f'{section}:\n  ros__parameters:\n'
        + ''.join(f'    {name}: {json.dumps(value)}\n' for name, value in params.items())
        for section, params in sections.items()
    )
    path.write_text(text)
    return path


def offline(config: Path, t_end: float) -> dict[str, Any]:
    out = hyst('sim', '--config', str(config), '--method', 'cf', '--t-end', str(t_end), '--json')
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    return result[0] if isinstance(result, list) else result


def realtime(config: Path, t_end: float, out_dir: Path) -> tuple[int, dict[str, Any], str]:
    out = hyst(
        'run',
        '--realtime',
        '--config',
        str(config),
        '--method',
        'cf',
        '--t-end',
        str(t_end),
        '--json',
        '--out',
        str(out_dir),
        timeout=t_end + 150.0,
    )
    try:
        result = json.loads(out.stdout)
    except json.JSONDecodeError:
        result = {}
    return out.returncode, result, out.stderr


def analyzed_without_the_stored_verdict(bag: Path, copy: Path) -> dict[str, Any]:
    """Return ``hyst analyze --json`` of a copy of ``bag`` whose stored verdict is removed."""
    shutil.copytree(bag, copy)
    meta = copy / 'metadata.yaml'
    doc = yaml.safe_load(meta.read_text())
    del doc['rosbag2_bagfile_information']['custom_data'][VERDICT_KEY]
    meta.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = hyst('analyze', '--json', str(copy))
    assert out.returncode in (0, 1), out.stderr  # 1: not bounded (a rate it cannot hold)
    result: dict[str, Any] = json.loads(out.stdout)
    return result


def held_or_said_so(code: int, stderr: str) -> None:
    """Exit 0 (held), or 3 with the reason (a loaded machine missed deadlines)."""
    assert code in (0, 3), stderr
    if code == 3:
        assert 'did not hold its rate' in stderr and 'could not hold' in stderr, stderr


def test_realtime_closed_loop_tracks_like_the_offline_loop(
    ros_domain_id: int, tmp_path: Path
) -> None:
    config = write_config(tmp_path / 'rate100.yaml', RATE_100_HZ)
    nominal = offline(config, 10.0)
    code, result, stderr = realtime(config, 10.0, tmp_path / 'run')
    held_or_said_so(code, stderr)
    assert result['bounded'] is True and result['completed'] is True, result
    assert result['window_s'] == [5.0, 10.0]
    assert result['rms_e1'] <= 1.5 * nominal['rms_e1'], (result['rms_e1'], nominal['rms_e1'])
    # The common start: the plant held x(0) until the first command, so the first command is
    # the offline loop's first one (e_1(0) = 0.5 rad), not that of an arm that fell meanwhile.
    assert result['peak_abs_v'] <= 1.5 * nominal['peak_abs_v'], result['peak_abs_v']
    logs = tmp_path / 'run' / 'logs'
    for node in ('plant', 'controller'):
        stats = loop_stats(logs / f'command_filter_{node}.log')
        assert stats is not None
        if code == 0:
            assert stats['overloaded'] is False, stats
    if code == 0:  # held: the nodes' last /diagnostics say so too
        bag = tmp_path / 'run' / 'command_filter'
        result = analyzed_without_the_stored_verdict(bag, tmp_path / 'launched')
        assert result['realtime_held'] is True, result.get('note')
    plant_log = (logs / 'command_filter_plant.log').read_text()
    assert 'holding the initial state x(0) until the first valid command' in plant_log
    assert 'first valid command from' in plant_log


def test_released_off_the_reference_it_saturates_recovers_and_tracks(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """1.5 rad off with |v| limited to 5 (the nominal first command is 26): no reset."""
    config = write_config(
        tmp_path / 'off.yaml',
        RATE_100_HZ,
        plant={'initial_state': [1.5, 0.0]},
        controller={'command_limit': 5.0},
        experiment={'metric_window_start_s': 2.0, 'metric_window_end_s': 12.0},
    )
    nominal = offline(write_config(tmp_path / 'nominal.yaml', RATE_100_HZ), 12.0)
    code, result, stderr = realtime(config, 12.0, tmp_path / 'run')
    held_or_said_so(code, stderr)
    assert result['bounded'] is True, result
    assert result['window_s'] == [2.0, 12.0]
    assert result['peak_abs_v'] == pytest.approx(5.0), 'the command was not saturated'
    assert result['rms_e1'] <= 2.0 * nominal['rms_e1'], (result['rms_e1'], nominal['rms_e1'])
    stats = loop_stats(tmp_path / 'run' / 'logs' / 'command_filter_controller.log')
    assert stats is not None
    assert stats['saturated_steps'] > 0 and stats['controller_resets'] == 0, stats
    assert (
        'command saturated at +-5.0'
        in (tmp_path / 'run' / 'logs' / 'command_filter_controller.log').read_text()
    )


def test_a_rate_the_machine_cannot_hold_exits_3_saying_so(
    ros_domain_id: int, tmp_path: Path
) -> None:
    config = write_config(tmp_path / 'rate10k.yaml', 0.0001)
    code, _, stderr = realtime(config, 2.0, tmp_path / 'run')
    assert code == 3, stderr
    assert 'the real-time loop at 10000 Hz did not hold its rate' in stderr
    assert 'could not hold 10000 Hz' in stderr
    assert 'by CPU this machine holds about' in stderr
    # The bag is marked too, for a later hyst analyze.
    from hyst_lab.bag import open_bag

    mark = read_mark(open_bag(tmp_path / 'run' / 'command_filter').custom_data)
    assert mark is not None and mark['held'] is False, VERDICT_KEY
    # Without it, the nodes' final /diagnostics give the verdict: the same loops overloaded.
    result = analyzed_without_the_stored_verdict(
        tmp_path / 'run' / 'command_filter', tmp_path / 'launched'
    )
    assert result['realtime_held'] is False
    assert 'NOT a real-time result (by /diagnostics)' in result['note']
    for node in ('plant', 'controller'):
        overloaded = bool(mark['nodes'][node]['overloaded'])
        assert (f'the {node} could not hold 10000 Hz' in result['note']) == overloaded, node
    for node in ('plant', 'controller'):
        text = (tmp_path / 'run' / 'logs' / f'command_filter_{node}.log').read_text()
        if 'cannot hold 10000 Hz' in text:
            break
    else:
        pytest.fail('neither node said that it cannot hold 10000 Hz while running')
