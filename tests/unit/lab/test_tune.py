"""Gain tuning: bounds, objective, a tiny deterministic search, the written parameter file."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hyst_lab.cli import main
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_lab.studies import engine, points, tune
from hyst_node_common.paramspec import ConfigError

SHORT = """\
/experiment:
  ros__parameters:
    t_end_s: 2.0
    metric_window_start_s: 0.5
    metric_window_end_s: 2.0
"""
TINY = {'maxiter': 3, 'popsize': 3, 'seed': 5}


@pytest.fixture
def short_config(tmp_path: Path) -> Path:
    path = tmp_path / 'short.yaml'
    path.write_text(SHORT)
    return path


@pytest.fixture
def base(short_config: Path) -> RunConfig:
    return load_run_config(short_config)


def test_parse_bounds_known_answers(base: RunConfig) -> None:
    b = points.parse_bounds('gains_k=[2,3]:[40,41],adaptation_beta=0.5:10', base)
    assert [x.param.qualified for x in b] == ['/controller.gains_k', '/controller.adaptation_beta']
    assert (b[0].lo, b[0].hi, b[0].array) == ((2.0, 3.0), (40.0, 41.0), True)
    assert (b[1].lo, b[1].hi, b[1].array) == ((0.5,), (10.0,), False)
    # A scalar range for an array applies to every element.
    assert points.parse_bounds('gains_a=0.1:5', base)[0].lo == (0.1, 0.1)
    assert points.parse_bounds('adaptation_rho=1e-2:5e0', base)[0].lo == (0.01,)
    assert [b.text() for b in tune.default_bounds(base)] == [
        'gains_k=[2.0,2.0]:[40.0,40.0]',
        'gains_a=[0.1,0.1]:[10.0,10.0]',
        'adaptation_rho=0.05:5.0',
        'adaptation_beta=0.1:20.0',
    ]
    # The PID baseline has a bound table of its own: its three gains.
    pid = base.with_method('pid')
    assert [b.text() for b in tune.default_bounds(pid)] == [
        'pid_kp=0.0:500.0',
        'pid_ki=0.0:5000.0',
        'pid_kd=0.0:100.0',
    ]


@pytest.mark.parametrize(
    ('spec', 'expected'),
    [
        ('gains_k=[2,2]', 'expected NAME=LO:HI'),
        ('gains_k=[2,2,2]:[40,40,40]', 'has 2 elements in the configuration'),
        ('inertia_kg_m2=0.1:1', 'is a plant parameter'),
        ('method=1:2', 'only double (array) parameters'),
        ('adaptation_rho=2:1', 'need LO < HI'),
        ('adaptation_rho=[1]:[2]', 'is a scalar'),
        ('adaptation_rho=-1:1', '/controller.adaptation_rho = -1.0 is invalid'),
        ('gains=1:2', "unknown parameter 'gains'"),
        ('gains_k=1:2,gains_k=3:4', 'given twice'),
        ('gains_k=1:2,gains_k_1=3:4', 'given twice'),
        ('gains_k_3=1:2', '/controller.gains_k has 2 elements'),
    ],
)
def test_bad_bounds_are_named(base: RunConfig, spec: str, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        points.parse_bounds(spec, base)
    assert expected in str(info.value)


def test_objective_orders_feasible_before_infeasible() -> None:
    ok = {'bounded': True, 'rms_e1': 0.04, 'peak_abs_u': 20.0}
    over = {'bounded': True, 'rms_e1': 0.01, 'peak_abs_u': 33.0}
    worse = {'bounded': True, 'rms_e1': 0.01, 'peak_abs_u': 36.0}
    unbounded = {'bounded': False, 'rms_e1': 0.01, 'peak_abs_u': 1.0}
    assert tune.objective(ok, 30.0) == 0.04
    assert tune.objective(over, 30.0) == pytest.approx(tune.PENALTY + 0.1)
    assert tune.objective(ok, 30.0) < tune.objective(over, 30.0) < tune.objective(worse, 30.0)
    assert tune.objective(worse, 30.0) < tune.objective(unbounded, 30.0)
    assert tune.feasible(ok, 30.0) and not tune.feasible(over, 30.0)


def test_tiny_tune_is_deterministic_within_the_limit_and_no_worse(
    base: RunConfig, short_config: Path, tmp_path: Path
) -> None:
    limit = 20.0  # the paper's gains give 22.17 N m: the start is over the limit
    k_only = points.parse_bounds('gains_k=2:40', base)
    first = tune.tune(base, k_only, peak_torque_limit=limit, **TINY)
    second = tune.tune(base, k_only, peak_torque_limit=limit, **TINY)
    assert first.values == second.values and first.metrics == second.metrics
    assert first.history == second.history and first.runs == second.runs
    assert first.runs == 3 * 2 * (first.generations + 1) + 3
    assert first.feasible
    assert first.metrics['bounded'] and first.metrics['peak_abs_u'] <= limit
    assert first.objective <= first.start_objective
    assert not tune.feasible(first.start_metrics, limit)
    # A limit the paper's gains meet, every design constant searched (the default): the
    # tuned rms e_1 is at most theirs.
    loose = tune.tune(base, peak_torque_limit=30.0, **TINY)
    assert loose.feasible and loose.metrics['peak_abs_u'] <= 30.0
    assert loose.metrics['rms_e1'] <= loose.start_metrics['rms_e1']
    assert loose.values == tune.tune(base, peak_torque_limit=30.0, **TINY).values
    k = loose.values[k_only[0].param]
    assert isinstance(k, tuple) and all(2.0 <= v <= 40.0 for v in k)
    assert set(loose.params) == {'gains_k', 'gains_a', 'adaptation_rho', 'adaptation_beta'}

    out = tune.write_tuned_file(tmp_path / 'tuned.yaml', loose, short_config, 'hyst tune x')
    data = yaml.safe_load(out.read_text())
    assert data['/**/controller']['ros__parameters'] == loose.params
    assert loose.params['gains_k'] == list(k)
    assert data['/experiment']['ros__parameters']['t_end_s'] == 2.0  # the base file's sections
    cfg = load_run_config(out)
    assert cfg.controller.gains_k == k
    assert cfg.controller.adaptation_beta == loose.params['adaptation_beta']
    assert cfg.controller.control_gains_g == base.controller.control_gains_g
    # The file reproduces the reported metrics.
    assert engine.evaluate([cfg], 2.0) == [loose.metrics]
    assert out.read_text().startswith('# Controller tuned by `hyst tune x`')


def test_tune_more_parameters(base: RunConfig) -> None:
    bounds = points.parse_bounds('gains_k=[5,5]:[15,15],adaptation_beta=0.5:4', base)
    result = tune.tune(base, bounds, maxiter=2, popsize=2, seed=1)
    assert set(result.tuned_params()) == {'gains_k', 'adaptation_beta'}
    assert 0.5 <= result.tuned_params()['adaptation_beta'] <= 4.0
    assert result.objective <= result.start_objective


def test_tune_one_element_keeps_the_others(base: RunConfig) -> None:
    bounds = points.parse_bounds('gains_k_2=4:16', base)
    assert (bounds[0].lo, bounds[0].hi, bounds[0].array) == ((4.0,), (16.0,), False)
    result = tune.tune(base, bounds, maxiter=2, popsize=3, seed=2)
    k = result.tuned_params()['gains_k']
    assert k[0] == base.controller.gains_k[0] and 4.0 <= k[1] <= 16.0
    assert result.objective <= result.start_objective


def test_infeasible_population_is_not_taken_for_converged(base: RunConfig) -> None:
    # No gains reach 1 N m: every member is penalised, and the search runs all generations.
    bounds = points.parse_bounds('gains_k=5:20', base)
    result = tune.tune(base, bounds, peak_torque_limit=1.0, maxiter=4, popsize=2, seed=0)
    assert not result.feasible and result.generations == 4
    assert 'not converged' in result.message
    assert result.objective <= result.start_objective  # the least violation found
    assert result.metrics['peak_abs_u'] <= result.start_metrics['peak_abs_u']


def test_tune_stops_when_converged(base: RunConfig) -> None:
    bounds = points.parse_bounds('gains_k=2:40', base)
    result = tune.tune(base, bounds, maxiter=200, popsize=4, seed=0, tol=0.05)
    assert result.generations < 200 and result.message.startswith('converged')
    assert result.feasible


def test_tune_rejects_a_window_beyond_the_run(base: RunConfig) -> None:
    with pytest.raises(ConfigError, match='metric window'):
        tune.tune(base, t_end_s=0.4, maxiter=1, popsize=1)
    with pytest.raises(ConfigError, match='--peak-torque-limit'):
        tune.tune(base, peak_torque_limit=0.0, maxiter=1, popsize=1)


def run_cli(*argv: str) -> int:
    return main(list(argv))


def test_cli_tune_writes_a_loadable_file(
    short_config: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / 'tuned.yaml'
    code = run_cli(
        'tune',
        '--config',
        str(short_config),
        '--maxiter',
        '2',
        '--popsize',
        '2',
        '--bounds',
        'gains_k=[4,4]:[20,20]',
        '--out',
        str(out),
        '--no-progress',
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert 'within it' in captured.out and 'gains_k' in captured.out
    cfg = load_run_config(out)
    assert all(4.0 <= v <= 20.0 for v in cfg.controller.gains_k)
    text = out.read_text()
    assert "--bounds 'gains_k=[4,4]:[20,20]'" in text
    assert '/experiment:\n  ros__parameters:\n    t_end_s: 2.0\n' in text  # block style


@pytest.mark.parametrize(
    ('argv', 'expected'),
    [
        (['--bounds', 'inertia_kg_m2=1:2'], 'is a plant parameter'),
        (['--bounds', 'gains_k=1'], 'expected NAME=LO:HI'),
        (['--maxiter', '0'], '--maxiter'),
    ],
)
def test_cli_tune_errors_exit_2(
    argv: list[str], expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = run_cli('tune', *argv, '--out', str(tmp_path / 't.yaml'))
    err = capsys.readouterr().err
    assert code == 2 and expected in err and 'Traceback' not in err
    assert not (tmp_path / 't.yaml').exists()
