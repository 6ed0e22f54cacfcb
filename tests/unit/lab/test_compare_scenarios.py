"""``hyst compare``: methods x scenarios x seeds through the library and the CLI."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from hyst_cli import hyst
import numpy as np
import pytest

from hyst_lab.analysis.scenario_figures import plot_scenario_spread
from hyst_lab.cli import main
from hyst_lab.offline.fastsim import simulate_batch_metrics
from hyst_lab.offline.metrics import RunData
from hyst_lab.offline.params import load_run_config
from hyst_lab.studies import compare, compare_setup, compare_summary
from hyst_node_common.paramspec import ConfigError

REPO = Path(__file__).resolve().parents[3]
PAPER = REPO / 'config' / 'paper.yaml'
TUNED_DSC = REPO / 'docs' / 'results' / 'tuned_dsc.yaml'
T_END = 1.0
EXPERIMENT = """\
/experiment:
  ros__parameters:
    t_end_s: 1.0
    metric_window_start_s: 0.5
    metric_window_end_s: 1.0
"""
FILES = ('runs.csv', 'summary.csv', 'summary.md', 'summary.txt', 'rms_e1.png', 'tv_u.png')


@pytest.fixture
def method_files(tmp_path: Path) -> dict[str, Path]:
    """Return parameter files of cf (the paper's gains) and dsc with a 1 s metric window."""
    cf = tmp_path / 'cf.yaml'
    cf.write_text(EXPERIMENT)
    dsc = tmp_path / 'dsc.yaml'
    dsc.write_text('/controller:\n  ros__parameters:\n    method: dsc\n' + EXPERIMENT)
    return {'cf': cf, 'dsc': dsc}


def tiny(
    files: dict[str, Path], out_dir: Path | None = None, **kw: object
) -> compare.CompareResult:
    """Run 2 methods x 2 scenarios (nominal, noise) x 2 seeds x 1 s."""
    setups = compare_setup.method_setups(['cf', 'dsc'], list(files.items()))
    scenarios = compare_setup.resolve_scenarios('nominal,noise')
    return compare.run_compare(
        setups,
        scenarios,
        2,
        t_end_s=T_END,
        out_dir=out_dir,
        plot=plot_scenario_spread if out_dir is not None else None,
        **kw,  # type: ignore[arg-type]
    )


def test_tiny_run_rows_files_and_repeatability(
    method_files: dict[str, Path], tmp_path: Path
) -> None:
    result = tiny(method_files, tmp_path / 'a')
    keys = [(r['method'], r['scenario'], r['seed']) for r in result.rows]
    assert keys == [
        (m, s, seed) for m in ('cf', 'dsc') for s in ('nominal', 'noise') for seed in (0, 1)
    ]
    assert all(r['bounded'] and r['samples'] == 1000 for r in result.rows)
    assert all(r[k] is not None for r in result.rows for k in ('rms_e1', 'rms_u', 'tv_u'))
    assert {p.name for p in (tmp_path / 'a').iterdir()} == set(FILES)
    with open(tmp_path / 'a' / 'runs.csv', newline='') as f:
        csv_rows = list(csv.DictReader(f))
    assert len(csv_rows) == 8
    for row, r in zip(csv_rows, result.rows):
        assert (row['method'], row['scenario'], int(row['seed'])) == (
            r['method'],
            r['scenario'],
            r['seed'],
        )
        assert float(row['rms_e1']) == r['rms_e1'] and float(row['tv_u']) == r['tv_u']
    # The same seeds give the same numbers again, whatever else is in the batch.
    again = tiny(method_files, chunk_size=3, workers=1)
    assert again.rows == result.rows
    alone = compare.run_compare(
        compare_setup.method_setups(['dsc'], [('dsc', method_files['dsc'])]),
        compare_setup.resolve_scenarios('noise'),
        2,
        t_end_s=T_END,
    )
    assert alone.rows == [
        r for r in result.rows if r['method'] == 'dsc' and r['scenario'] == 'noise'
    ]
    # Seed 1 is another plant and other noise than seed 0, the same for both methods.
    by_key = {(r['method'], r['scenario'], r['seed']): r for r in result.rows}
    for name in compare_setup.DRAW_PARAMS:
        x0, x1 = by_key['cf', 'noise', 0][name], by_key['cf', 'noise', 1][name]
        assert x1 != x0 and abs(x1 / x0 - 1.0) <= compare_setup.DRAW_SPREAD
        assert by_key['dsc', 'nominal', 1][name] == x1
    assert by_key['cf', 'noise', 0]['rms_e1'] != by_key['cf', 'noise', 1]['rms_e1']


def test_nominal_seed_0_is_the_plain_run(method_files: dict[str, Path]) -> None:
    result = tiny(method_files)
    for method, path in method_files.items():
        cfg = load_run_config(path)
        expected = simulate_batch_metrics([cfg], T_END)[0]
        row = next(
            r
            for r in result.rows
            if r['method'] == method and r['scenario'] == 'nominal' and r['seed'] == 0
        )
        for key in ('rms_e1', 'max_abs_e1', 'iae_e1', 'peak_abs_u', 'peak_abs_v', 'bounded'):
            assert row[key] == expected[key], key


def test_summary_intervals_contain_the_median(method_files: dict[str, Path]) -> None:
    result = tiny(method_files, peak_torque_limit=1000.0)
    assert [(g.scenario, g.method) for g in result.groups] == [
        ('nominal', 'cf'),
        ('nominal', 'dsc'),
        ('noise', 'cf'),
        ('noise', 'dsc'),
    ]
    for g in result.groups:
        assert g.runs == g.bounded == g.within_limit == 2
        for key, _ in compare_summary.SUMMARY_METRICS:
            s = g.metrics[key]
            assert s.n == 2
            assert s.median_ci[0] <= s.median <= s.median_ci[1]
            assert s.p95_ci[0] <= s.p95 <= s.p95_ci[1] <= s.worst
    assert sum(g.wins for g in result.groups if g.scenario == 'noise') == 2
    json.dumps(result.as_json())  # valid JSON


def test_bootstrap_known_answers() -> None:
    values = [float(v) for v in range(1, 21)]
    lo, hi = compare_summary.bootstrap_ci(values, compare_summary.median)
    assert lo < 10.5 < hi and 1.0 <= lo and hi <= 20.0
    assert compare_summary.bootstrap_ci(values, compare_summary.median) == (lo, hi)  # seeded
    assert compare_summary.bootstrap_ci([3.0], compare_summary.p95) == (3.0, 3.0)
    spread = compare_summary.Spread.of(values)
    assert (spread.median, spread.p95, spread.worst) == (10.5, 19.05, 20.0)
    assert compare_summary.Spread.of([]).n == 0


def test_effort_metrics_known_answer() -> None:
    t = np.arange(5) * 0.1
    u = np.array([5.0, 0.0, 1.0, 0.0, 2.0])
    run = RunData('pid', 0.1, t, np.zeros((5, 2)), 2.0 * u, u, {})
    m = compare.effort_metrics(run, (0.1, 0.4))  # samples 1..4
    assert m['tv_u'] == 4.0 and m['tv_v'] == 8.0
    assert m['rms_u'] == pytest.approx(np.sqrt(5.0 / 4.0))
    assert compare.effort_metrics(run, (1.0, 2.0)) == {'rms_u': None, 'tv_u': None, 'tv_v': None}


def test_cli_tiny_run_json(method_files: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / 'cli'
    done = hyst(
        'compare',
        '--methods',
        'cf,dsc',
        '--scenarios',
        'nominal,noise',
        '--seeds',
        '2',
        '--t-end',
        '1',
        '--config-of',
        f'cf={method_files["cf"]}',
        '--config-of',
        f'dsc={method_files["dsc"]}',
        '--out',
        str(out),
        '--json',
    )
    assert done.returncode == 0, done.stderr
    assert 'hyst compare' in done.stderr  # the progress bar
    data = json.loads(done.stdout)
    assert data['runs'] == 8 and data['seeds'] == 2 and data['window_s'] == [0.5, 1.0]
    assert [(g['scenario'], g['method']) for g in data['summary']] == [
        ('nominal', 'cf'),
        ('nominal', 'dsc'),
        ('noise', 'cf'),
        ('noise', 'dsc'),
    ]
    assert {p.name for p in out.iterdir()} == set(FILES)
    # The subprocess gives the library's numbers.
    with open(out / 'runs.csv', newline='') as f:
        cli_rms = [float(r['rms_e1']) for r in csv.DictReader(f)]
    assert cli_rms == [r['rms_e1'] for r in tiny(method_files).rows]


@pytest.mark.parametrize(
    ('argv', 'expected'),
    [
        (['--scenarios', 'nominal,nope'], "unknown scenario 'nope' (known: nominal,"),
        (['--scenarios', 'missing/x.yaml'], 'scenario file missing/x.yaml not found'),
        (['--seeds', '0'], '--seeds must be at least 1, got 0'),
        (['--seeds', '99999999999'], '--seeds must be at most 10000, got 99999999999'),
        (['--methods', 'cf,xyz'], "unknown method 'xyz'"),
        (['--methods', 'cf,command_filter'], 'a method given twice'),
        (['--config-of', 'cf=/no/such.yaml'], '--config-of cf=/no/such.yaml: no such file'),
        (['--config-of', 'cf'], "--config-of 'cf': expected METHOD=FILE"),
        (['--methods', 'cf', '--config-of', f'pid={PAPER}'], "'pid' is not in --methods"),
        (['--config-of', f'cf={TUNED_DSC}'], "sets /controller.method = 'dsc'"),
        (['--spread', '1.5'], '--spread must be in [0, 1), got 1.5'),
        (['--t-end', '-1'], '--t-end must be a finite positive number'),
        (['--peak-torque-limit', '0'], '--peak-torque-limit must be positive'),
    ],
)
def test_cli_bad_input_exits_2_naming_it(
    argv: list[str], expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / 'x'
    code = main(['compare', '--t-end', '0.01', *argv, '--out', str(out), '--no-progress'])
    captured = capsys.readouterr()
    assert code == 2, captured
    assert captured.err.startswith('hyst: error: ') and expected in captured.err
    assert 'Traceback' not in captured.err
    assert not out.exists() or not any(out.iterdir())


def test_scenario_file_with_other_sections_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/controller:\n  ros__parameters:\n    gains_k: [1.0, 1.0]\n')
    with pytest.raises(ConfigError, match='section /controller .a scenario sets /plant'):
        compare_setup.resolve_scenarios(str(bad))
    with pytest.raises(ConfigError, match="scenario 'noise' given twice"):
        compare_setup.resolve_scenarios('noise,all')


@pytest.mark.timeout(240)
def test_dask_rows_equal_local_rows(method_files: dict[str, Path]) -> None:
    from distributed import LocalCluster

    local = tiny(method_files)
    with LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None, host='127.0.0.1'
    ) as cluster:
        remote = tiny(method_files, scheduler=cluster.scheduler_address, chunk_size=3)
    assert remote.rows == local.rows
