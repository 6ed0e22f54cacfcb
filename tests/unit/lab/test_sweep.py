"""Sweeps: grid and sample parsing, the batch engine, CSV rows, Pareto front, Dask, the CLI."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st
from oracle.closed_loop import simulate
import pytest

from hyst_lab.analysis.study_figures import plot_pareto
from hyst_lab.cli import main
from hyst_lab.offline.fastsim import simulate_batch, simulate_fast
from hyst_lab.offline.metrics import compute_metrics
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_lab.studies import engine, points, refs, results, sweep
from hyst_node_common.paramspec import ConfigError

REPO = Path(__file__).resolve().parents[3]
T_END = 1.5
SHORT = """\
/experiment:
  ros__parameters:
    t_end_s: 1.5
    metric_window_start_s: 0.5
    metric_window_end_s: 1.5
"""


@pytest.fixture
def short_config(tmp_path: Path) -> Path:
    path = tmp_path / 'short.yaml'
    path.write_text(SHORT)
    return path


@pytest.fixture
def base(short_config: Path) -> RunConfig:
    return load_run_config(short_config)


def ref(name: str) -> refs.ParamRef:
    found = refs.resolve_param(name)
    assert found is not None
    return found


def batch_member_metrics(cfgs: list[RunConfig], t_end: float) -> list[dict[str, object]]:
    """Return compute_metrics of each member of one simulate_batch call (full signals)."""
    return [
        engine.run_metrics(cfg, run, t_end) for cfg, run in zip(cfgs, simulate_batch(cfgs, t_end))
    ]


def single_run_metrics(cfg: RunConfig, t_end: float) -> dict[str, object]:
    """Return one run's metrics on its own: the kernel's single run."""
    return engine.run_metrics(cfg, simulate_fast(cfg, t_end), t_end)


# --- parsing -------------------------------------------------------------------------------


def test_grid_known_answer() -> None:
    axes = points.parse_grid('gains_k=[5,5]:[20,20]:4,adaptation_rho=0.1:1:3')
    assert [a.param.qualified for a in axes] == [
        '/controller.gains_k',
        '/controller.adaptation_rho',
    ]
    assert axes[0].values == ((5.0, 5.0), (10.0, 10.0), (15.0, 15.0), (20.0, 20.0))
    assert axes[1].values == (0.1, 0.55, 1.0)
    pts = points.grid_points(axes)
    assert len(pts) == 12
    k, rho = axes[0].param, axes[1].param
    assert pts[0] == {k: (5.0, 5.0), rho: 0.1}
    assert pts[1] == {k: (5.0, 5.0), rho: 0.55}  # the last axis varies fastest
    assert pts[11] == {k: (20.0, 20.0), rho: 1.0}


def test_grid_lists_single_values_and_sections() -> None:
    axes = points.parse_grid(
        [
            'method=cf|dsc,gains_a=[1,2]|[3,4]',
            'hysteresis_gamma=4.125',
            '/controller.hysteresis_gamma=4|5,rbf_points_per_dim=3:7:5',
        ]
    )
    values = {a.param.qualified: a.values for a in axes}
    assert values == {
        '/controller.method': ('command_filter', 'dsc'),
        '/controller.gains_a': ((1.0, 2.0), (3.0, 4.0)),
        '/plant.hysteresis_gamma': (4.125,),
        '/controller.hysteresis_gamma': (4.0, 5.0),
        '/controller.rbf_points_per_dim': (3, 4, 5, 6, 7),
    }
    columns = [a.param.column for a in axes]
    assert columns == [
        'method',
        'gains_a',
        'hysteresis_gamma',
        'controller.hysteresis_gamma',
        'rbf_points_per_dim',
    ]
    assert len(points.grid_points(axes)) == 2 * 2 * 1 * 2 * 5
    # YAML 1.1 reads 1e-3 as a string; the grid takes it as the number it is.
    assert points.parse_grid('adaptation_rho=1e-3|2E1')[0].values == (0.001, 20.0)
    assert points.parse_grid('gains_a=[1e-1,1]:[1e1,1]:2')[0].values == ((0.1, 1.0), (10.0, 1.0))
    plant = points.parse_grid('inertia_kg_m2=0.4:0.6:3,hysteresis_m=1|2')
    assert [a.param.section for a in plant] == ['/plant', '/plant']
    assert plant[0].values == (0.4, 0.5, 0.6)


@pytest.mark.parametrize(
    ('spec', 'expected'),
    [
        ('foo=1:2:3', "unknown parameter 'foo'"),
        ('gain_k=[1,1]|[2,2]', 'did you mean gains_k'),
        ('gains_k=5:20:4', 'gains_k is an array'),
        ('adaptation_rho=[1,1]:[2,2]:2', 'adaptation_rho is a scalar'),
        ('gains_k=[5]:[20,20]:4', 'LO has 1 elements and HI 2'),
        ('adaptation_rho=1:2', 'three parts'),
        ('adaptation_rho=1:2:x', "N = 'x' is not an integer"),
        ('adaptation_rho=1:2:0', 'at least 1'),
        ('adaptation_rho=-1:1:3', '/controller.adaptation_rho = -1.0 is invalid'),
        ('adaptation_rho', 'expected NAME=LO:HI:N'),
        ('method=lqr|dsc', "/controller.method = 'lqr' is invalid"),
        ('method=1:2:3', 'a range LO:HI:N needs a number'),
        ('rbf_points_per_dim=3:4:3', 'takes integers'),
        ('qos_depth=1|2', 'in both /plant and /controller'),
        ('/plant.joint_name=a|b', 'cannot be swept'),
        ('adaptation_rho=1|1', 'repeated values'),
        ('gains_k=[5,5]|[x,', 'not a YAML value'),
    ],
)
def test_bad_axis_is_named(spec: str, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        points.parse_grid(spec)
    assert expected in str(info.value)
    assert 'grid axis' in str(info.value)


def test_grid_over_array_elements(base: RunConfig) -> None:
    axes = points.parse_grid('gains_k_1=5:20:4,gains_k_2=5|10')
    assert [(a.param.qualified, a.param.column) for a in axes] == [
        ('/controller.gains_k_1', 'gains_k_1'),
        ('/controller.gains_k_2', 'gains_k_2'),
    ]
    cfgs = points.build_configs(base, points.grid_points(axes))
    assert [c.controller.gains_k for c in cfgs[:3]] == [(5.0, 5.0), (5.0, 10.0), (10.0, 5.0)]
    assert refs.base_value(base, ref('gains_k_2')) == 10.0
    with pytest.raises(ConfigError, match=r'/controller.gains_k_1 = -1 is invalid'):
        points.parse_grid('gains_k_1=-1|2')
    with pytest.raises(ConfigError, match=r'given twice \(as /controller.gains_k\)'):
        points.parse_grid('gains_k=[1,1]|[2,2],gains_k_1=3')
    with pytest.raises(ConfigError, match='/controller.gains_k has 2 elements'):
        points.build_configs(base, points.grid_points(points.parse_grid('gains_k_3=1')))


def test_grid_rejects_repeats_and_empty_axes() -> None:
    with pytest.raises(ConfigError, match='given twice'):
        points.parse_grid('adaptation_rho=1|2,adaptation_rho=3')
    with pytest.raises(ConfigError, match='empty axis'):
        points.parse_grid('adaptation_rho=1|2,')


def test_invalid_combination_names_the_run(base: RunConfig) -> None:
    pts = points.grid_points(points.parse_grid('hysteresis_c=0.4|5'))
    with pytest.raises(ConfigError, match=r'run 1 \(hysteresis_c=5.0\).*need gamma > c'):
        points.build_configs(base, pts)


def test_samples_are_seeded_and_within_the_spread(base: RunConfig) -> None:
    a = points.sample_points(base, 20, seed=3, spread=0.1)
    assert a == points.sample_points(base, 20, seed=3, spread=0.1)
    assert a != points.sample_points(base, 20, seed=4, spread=0.1)
    names = {r.qualified for r in a[0]}
    assert names == {
        '/plant.hysteresis_m',
        '/plant.hysteresis_gamma',
        '/plant.hysteresis_c',
        '/plant.inertia_kg_m2',
        '/plant.disturbance_amplitude',
    }
    for point in a:
        for param, value in point.items():
            x0 = refs.base_value(base, param)
            assert isinstance(value, float) and isinstance(x0, float)
            assert abs(value - x0) <= 0.1 * abs(x0) + 1e-15
    cfgs = points.build_configs(base, a)
    assert cfgs[0].plant.hysteresis_m == a[0][ref('hysteresis_m')]
    # The controller keeps its known slope; only the plant's is drawn.
    assert all(c.controller.hysteresis_gamma == base.controller.hysteresis_gamma for c in cfgs)
    with pytest.raises(ConfigError, match='--spread'):
        points.sample_points(base, 2, 0, spread=1.5)
    with pytest.raises(ConfigError, match='method'):
        points.sample_points(base, 2, 0, names=['method'])


# --- engine ----------------------------------------------------------------------------------


def mixed_configs(base: RunConfig) -> list[RunConfig]:
    pts = points.grid_points(
        points.parse_grid('method=command_filter|dsc|pid,gains_k=[10,10]|[6,14]')
    )
    pts.append({ref('method'): 'pid', ref('pid_kp'): 20.0, ref('pid_ki'): 0.0})
    pts.append({ref('hysteresis_m'): 1.3, ref('gains_a'): (0.5, 2.0)})
    cfgs = points.build_configs(base, pts)
    third = load_run_config(REPO / 'config' / 'third_order.yaml')
    cfgs.append(RunConfig(third.plant, third.controller, base.experiment, third.source))
    return cfgs


def test_mixed_batch_rows_equal_single_runs(base: RunConfig) -> None:
    cfgs = mixed_configs(base)
    assert {c.controller.method for c in cfgs} == {'command_filter', 'dsc', 'pid'}
    batch = engine.evaluate(cfgs, T_END, chunk_size=2)  # chunks mix methods and orders
    assert len(batch) == len(cfgs)
    for cfg, got in zip(cfgs, batch):
        single = single_run_metrics(cfg, T_END)
        assert got == single, cfg.controller.method
        assert got['bounded'] and got['rms_e1'] is not None
        # And the readable reference loop agrees to rounding.
        ref = compute_metrics(
            simulate(cfg, T_END), cfg.experiment.window_s, cfg.experiment.signal_bound, T_END
        )
        for key in ('rms_e1', 'max_abs_e1', 'iae_e1', 'peak_abs_u', 'theta_hat_max'):
            if ref[key] is None:  # theta_hat_max of the PID, which adapts nothing
                assert got[key] is None and key == 'theta_hat_max', key
                continue
            assert got[key] == pytest.approx(ref[key], rel=1e-9, abs=1e-12), key
    # One batch call for everything gives the same numbers as chunks of two, and as the
    # metrics of the full signals of one simulate_batch call.
    assert engine.evaluate(cfgs, T_END, chunk_size=len(cfgs)) == batch
    assert batch_member_metrics(cfgs, T_END) == batch


def test_progress_counts_every_run(base: RunConfig) -> None:
    cfgs = points.build_configs(
        base, points.grid_points(points.parse_grid('adaptation_rho=0.1:1:5'))
    )
    seen: list[int] = []
    engine.evaluate(cfgs, 0.2, chunk_size=2, progress=seen.append)
    assert seen == [2, 2, 1]


def test_chunking() -> None:
    assert engine.chunk_bounds(5, 2) == [(0, 2), (2, 4), (4, 5)]
    assert engine.chunk_bounds(0, 3) == []
    with pytest.raises(ConfigError):
        engine.chunk_bounds(3, 0)
    assert engine.default_chunk_size(1000, 4) == 63
    assert engine.default_chunk_size(3, 8) == 1


# --- rows, CSV, Pareto, robustness ---------------------------------------------------------


def test_csv_has_every_metric_key(base: RunConfig, tmp_path: Path) -> None:
    pts = points.grid_points(points.parse_grid('gains_k=[8,8]:[12,12]:2,method=cf|dsc'))
    result = sweep.run_sweep(base, pts, out_dir=tmp_path / 'out', kind='grid', plot=plot_pareto)
    assert result.csv_path is not None and result.plot_path is not None
    keys = set(
        compute_metrics(
            simulate(base, 0.1), base.experiment.window_s, base.experiment.signal_bound, 0.1
        )
    )
    with open(result.csv_path, newline='') as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames or []
        read = list(reader)
    assert keys <= set(header)
    assert header[:4] == ['run', 'gains_k_1', 'gains_k_2', 'method']
    assert {'completed', 'bounded', 'note'} <= set(header)
    assert len(read) == len(pts) == len(result.rows)
    for row, rec in zip(result.rows, read):
        assert int(rec['run']) == row['run']
        assert float(rec['rms_e1']) == row['rms_e1']  # floats round-trip exactly
        assert float(rec['peak_abs_u']) == row['peak_abs_u']
        assert float(rec['gains_k_1']) == row['gains_k_1']
        assert rec['bounded'] == str(row['bounded'])
    assert result.plot_path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    summary = (tmp_path / 'out' / 'summary.txt').read_text()
    assert 'Pareto front' in summary and 'bounded: 4 / 4' in summary
    assert summary.endswith(f'csv: {result.csv_path}\nplot: {result.plot_path}\n')


def test_sweep_without_a_plot_function_writes_no_plot(base: RunConfig, tmp_path: Path) -> None:
    # The studies do not import the analysis: the CLI passes the figure function.
    pts = points.grid_points(points.parse_grid('adaptation_rho=0.5|1'))
    result = sweep.run_sweep(base, pts, t_end_s=0.6, out_dir=tmp_path / 'out')
    assert result.plot_path is None and result.csv_path is not None
    assert {p.name for p in (tmp_path / 'out').iterdir()} == {'sweep.csv', 'summary.txt'}
    assert result.summary.endswith(f'csv: {result.csv_path}')


def test_rows_expand_arrays_and_keep_notes() -> None:
    k = ref('gains_k')
    rows = results.make_rows(
        [{k: (1.0, 2.0)}], [{'rms_e1': 0.5, 'bounded': False, 'note': 'stopped at t = 1 s'}]
    )
    assert rows == [
        {
            'run': 0,
            'gains_k_1': 1.0,
            'gains_k_2': 2.0,
            'rms_e1': 0.5,
            'bounded': False,
            'note': 'stopped at t = 1 s',
        }
    ]


def test_pareto_front_known_answer() -> None:
    x = [1.0, 2.0, 3.0, 2.0, 1.5, None, 4.0, 1.0, 3.0, math.nan]
    y = [5.0, 3.0, 1.0, 4.0, 5.0, 0.0, 1.0, 5.0, 0.5, 0.1]
    # (1, 5) twice (equal points are both kept), (2, 3), (3, 0.5); (3, 1), (4, 1), (2, 4),
    # (1.5, 5) are dominated; None and NaN are ignored.
    assert results.pareto_front(x, y) == [0, 7, 1, 8]
    assert results.pareto_front([], []) == []


def _dominated(i: int, pts: list[tuple[float, float]]) -> bool:
    a, b = pts[i]
    return any(c <= a and d <= b and (c < a or d < b) for c, d in pts)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), max_size=25))
def test_pareto_front_is_the_set_of_non_dominated_points(pts: list[tuple[int, int]]) -> None:
    fpts = [(float(a), float(b)) for a, b in pts]
    front = results.pareto_front([p[0] for p in fpts], [p[1] for p in fpts])
    assert sorted(front) == [i for i in range(len(fpts)) if not _dominated(i, fpts)]


def test_pareto_rows_skip_unbounded() -> None:
    rows = [
        {'run': 0, 'rms_e1': 0.1, 'peak_abs_u': 1.0, 'bounded': True},
        {'run': 1, 'rms_e1': 0.01, 'peak_abs_u': 0.5, 'bounded': False},
        {'run': 2, 'rms_e1': 0.05, 'peak_abs_u': 2.0, 'bounded': True},
        {'run': 3, 'rms_e1': None, 'peak_abs_u': 0.1, 'bounded': True},
    ]
    assert [r['run'] for r in results.pareto_rows(rows)] == [0, 2]


def test_robustness_table_known_answer() -> None:
    rows = [{'rms_e1': v, 'peak_abs_u': 10.0 * v, 'bounded': True} for v in (1.0, 2.0, 3.0, 4.0)]
    rows.append({'rms_e1': 100.0, 'peak_abs_u': 1e3, 'bounded': False})
    stats = results.robustness_stats(rows)
    assert stats['runs'] == 5 and stats['bounded'] == 4 and stats['bounded_fraction'] == 0.8
    rms = stats['rms_e1']
    assert (rms.n, rms.mean, rms.minimum, rms.maximum) == (4, 2.5, 1.0, 4.0)
    assert rms.std == pytest.approx(math.sqrt(5.0 / 3.0))
    assert rms.p95 == pytest.approx(3.85)
    text = results.robustness_table(rows)
    assert 'bounded: 4 / 5 runs (80.0 %)' in text
    assert 'rms e_1 [rad]' in text and '3.85' in text and '1.29099' in text
    limited = results.robustness_table(rows, peak_torque_limit=25.0)
    assert 'bounded and peak |u| <= 25 N m: 2 / 5 runs (40.0 %)' in limited


# --- Dask ------------------------------------------------------------------------------------


@pytest.mark.timeout(240)
def test_dask_rows_equal_local_rows(base: RunConfig, tmp_path: Path) -> None:
    from distributed import LocalCluster

    pts = points.grid_points(points.parse_grid('gains_k=[6,6]:[14,14]:3,method=cf|dsc'))
    pts += points.sample_points(base, 3, seed=7)
    local = sweep.run_sweep(base, pts, kind='grid')
    with LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None, host='127.0.0.1'
    ) as cluster:
        remote = sweep.run_sweep(
            base,
            pts,
            scheduler=cluster.scheduler_address,
            chunk_size=2,
            kind='grid',
            out_dir=tmp_path / 'dask',
        )
        # A tiny tune on the cluster (one connection, a batch per generation) finds what the
        # local engine finds.
        from hyst_lab.studies import tune

        bounds = tune.parse_bounds('gains_k=4:20', base)
        tuned_remote = tune.tune(
            base, bounds, maxiter=2, popsize=2, seed=3, scheduler=cluster.scheduler_address
        )
    assert remote.rows == local.rows
    assert remote.base_metrics == local.base_metrics
    assert len(remote.rows) == 9 and all(r['bounded'] for r in remote.rows)
    tuned_local = tune.tune(base, bounds, maxiter=2, popsize=2, seed=3)
    assert tuned_remote.values == tuned_local.values
    assert tuned_remote.metrics == tuned_local.metrics
    assert tuned_remote.history == tuned_local.history


def test_unreachable_scheduler_is_a_config_error(
    base: RunConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(engine, 'DASK_CONNECT_TIMEOUT_S', 1.0)
    with pytest.raises(ConfigError, match='cannot connect to the Dask scheduler'):
        engine.evaluate([base], 0.1, scheduler='tcp://127.0.0.1:9')


# --- CLI -------------------------------------------------------------------------------------


def run_cli(*argv: str) -> int:
    return main(list(argv))


def test_cli_sweep_samples(
    short_config: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / 'rob'
    code = run_cli(
        'sweep',
        '--config',
        str(short_config),
        '--samples',
        '6',
        '--seed',
        '2',
        '--spread',
        '0.1',
        '--peak-torque-limit',
        '1000',
        '--out',
        str(out),
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert 'robustness over the random plant draws' in captured.out
    assert 'bounded: 6 / 6 runs (100.0 %)' in captured.out
    assert 'bounded and peak |u| <= 1000 N m: 6 / 6 runs' in captured.out
    assert 'hyst sweep' in captured.err  # the progress bar
    assert {p.name for p in out.iterdir()} == {'sweep.csv', 'pareto.png', 'summary.txt'}
    header = (out / 'sweep.csv').read_text().splitlines()[0].split(',')
    assert header[1:6] == list(points.DEFAULT_SAMPLE_PARAMS)


@pytest.mark.parametrize(
    ('argv', 'expected'),
    [
        (['--grid', 'gains_k=5:20:4'], "grid axis 'gains_k=5:20:4'"),
        (['--grid', 'inertia=1|2'], "unknown parameter 'inertia'"),
        (['--samples', '3', '--vary', 'hysteresis_m,nope'], "unknown parameter 'nope'"),
        (['--samples', '0'], '--samples must be at least 1'),
        (['--grid', 'adaptation_rho=1|2', '--t-end', '-1'], '--t-end'),
        (['--grid', 'hysteresis_c=9'], 'need gamma > c'),
        (['--grid', 'adaptation_rho=1', '--peak-torque-limit', '30'], 'go with --samples'),
    ],
)
def test_cli_sweep_errors_exit_2_without_traceback(
    argv: list[str], expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = run_cli('sweep', *argv, '--out', str(tmp_path / 'x'), '--no-progress')
    captured = capsys.readouterr()
    assert code == 2
    assert captured.err.startswith('hyst: error: ') and expected in captured.err
    assert 'Traceback' not in captured.err
    assert not (tmp_path / 'x').exists()


def test_cli_sweep_refuses_a_non_empty_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / 'keep.txt').write_text('x')
    assert run_cli('sweep', '--grid', 'adaptation_rho=1', '--out', str(tmp_path)) == 2
    assert 'exists and is not empty' in capsys.readouterr().err
