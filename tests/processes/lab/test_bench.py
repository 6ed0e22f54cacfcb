"""``hyst bench``: every section runs and reports its figures (no timing is asserted)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from hyst_lab.bench import run_bench


def test_offline_and_batch_sections_report_positive_rates() -> None:
    result = run_bench(['batch'], quick=True)
    assert result['batch_runs'] == 20
    assert result['batch_rt_factor'] > 0.0 and math.isfinite(result['batch_rt_factor'])
    assert result['batch_realistic_rt_factor'] > 0.0
    ratio = result['batch_realistic_rt_factor'] / result['batch_rt_factor']
    assert result['batch_realistic_vs_nominal'] == pytest.approx(ratio)
    assert result['machine']['cpu_count'] >= 1


@pytest.mark.ros
def test_cli_json_has_ratios_from_one_run(ros_domain_id: int) -> None:
    out = subprocess.run(
        [
            sys.executable,
            '-m',
            'hyst_lab.cli',
            'bench',
            '--quick',
            '--json',
            '--only',
            'pingpong,lockstep',
        ],
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data['quick'] is True
    ratio = data['lockstep_steps_per_s'] / data['pingpong_roundtrips_per_s']
    assert data['lockstep_vs_pingpong'] == pytest.approx(ratio)


def test_unknown_section_is_a_clean_error() -> None:
    out = subprocess.run(
        [sys.executable, '-m', 'hyst_lab.cli', 'bench', '--only', 'warp'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 2
    assert "unknown section 'warp'" in out.stderr and 'Traceback' not in out.stderr


@pytest.mark.ros
def test_rt_run_section_reports_the_real_time_paper_run(ros_domain_id: int) -> None:
    result = run_bench(['rt_run'], quick=True)
    assert result['rt_rate_hz'] == 200.0 and result['rt_t_end_s'] == 6.0
    assert result['rt_bounded'] is True and math.isfinite(result['rt_rms_e1'])
    assert set(result['rt_cpu_per_period_ms']) == {'plant', 'controller', 'recorder'}
    assert all(v > 0.0 for v in result['rt_cpu_per_period_ms'].values())
    (tried,) = result['rt_rates']
    assert tried['lockstep_rms_e1'] > 0.0
    assert result['rt_max_rate_hz'] in (200.0, None)


@pytest.mark.ros
@pytest.mark.timeout(400)
def test_live_section_reports_the_run_with_and_without_the_live_view(ros_domain_id: int) -> None:
    result = run_bench(['live'], quick=True)
    assert result['live_t_end_s'] == 0.5 and result['live_repeats'] == 1
    off, on, client = (result[f'live_{k}_steps_per_s'] for k in ('off', 'on', 'client'))
    assert all(math.isfinite(r) and r > 0.0 for r in (off, on, client))
    assert result['live_on_vs_off'] == pytest.approx(on / off)
    assert result['live_client_vs_off'] == pytest.approx(client / off)
    assert result['live_dropped'] == 0
    assert [r['mode'] for r in result['live_rounds']] == ['off', 'on', 'client']
    for mode in ('off', 'on', 'client'):
        assert result[f'live_{mode}_recorder_cpu_s'] > 0.0
    # The client subscribed to every channel (the run's 5 topics, the named signals, the
    # view's counters) and got at least what the rate limits passed on.
    assert result['live_client_channels'] == 7
    assert result['live_client_messages'] >= result['live_passed_on'] > 0
    assert result['live_offered'] > result['live_passed_on']


def test_run_section_reports_start_up_and_end_to_end_rate(ros_domain_id: int) -> None:
    result = run_bench(['pingpong', 'run'], quick=True)
    assert result['run_startup_t_end_s'] == 0.1
    assert 0.0 < result['run_startup_s'] < result['run_wall_s'] + 60.0
    assert result['run_steps'] == 500  # the quick run: 0.5 s at 1 kHz
    assert result['run_end_to_end_steps_per_s'] == pytest.approx(
        result['run_steps'] / result['run_wall_s']
    )
    assert result['run_end_to_end_vs_pingpong'] == pytest.approx(
        result['run_end_to_end_steps_per_s'] / result['pingpong_roundtrips_per_s']
    )
    assert result['run_end_to_end_steps_per_s'] < result['run_steps_per_s']
