"""
A control method from another package (docs/extending.md): the registry's entry points.

The registry (adaptive_ctrl.methods) reads the ``Method`` record an entry point of the group
``hyst.methods`` names from its module's source, and refuses, naming the entry point, a record
that is not a literal ``Method(...)``, a name, alias or law module another method has, and a
module that is not a law; the law is checked in full where it is loaded. Fake entry points
(modules written to a temporary folder) test that, in the test process and, as installed
distributions, in a fresh ``python``.

The example examples/hyst_pd_gravity (installed into the project venv by scripts/bootstrap.sh)
runs where the built-in methods run: ``hyst sim`` (a subprocess, compiled and interpreted),
``hyst sweep``, ``hyst tune``, the figures (the lockstep nodes:
tests/inprocess/nodes/test_external_method_node.py).
"""

from __future__ import annotations

from importlib import metadata
from importlib.metadata import EntryPoint
import json
import math
import os
from pathlib import Path
import subprocess
import sys

from hyst_cli import hyst
import numpy as np
import pytest
import yaml

from adaptive_ctrl import methods
from adaptive_ctrl.controller import Controller
from adaptive_ctrl.laws import law_module
from adaptive_ctrl.methods import (
    BUILTIN_METHODS,
    ENTRY_POINT_GROUP,
    external_methods,
    Method,
    MethodEntryPointError,
    read_record,
)
from hyst_lab.cli import main
from hyst_lab.offline.fastsim import simulate_fast
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_lab.studies import engine, points, sweep, tune
from hyst_node_common.paramspec import param_spec

REPO = Path(__file__).resolve().parents[3]
EXAMPLE = 'pd_gravity'
EXAMPLE_DIST = 'hyst-pd-gravity'
needs_example = pytest.mark.skipif(
    EXAMPLE not in methods.BY_NAME,
    reason='the example examples/hyst_pd_gravity is not installed (scripts/bootstrap.sh does)',
)

# A module that binds every name of the law contract (enough for the registry, which reads
# the source; adaptive_ctrl.laws.check_law would refuse it).
RECORD = """\
from adaptive_ctrl.methods import Method

METHOD = Method(
    name={name!r},
    law={law},
    aliases={aliases!r},
    summary='a test method',
    label='test method',
    short_label='test',
    plain_label='test method',
    proposed={proposed!r},
    in_paper=False,
    tune_bounds='pid_kp=0:1',
    color='tab:gray',
    line_style=None,
)
"""
LAW_NAMES = 'FIELDS = Params = State = Diagnostics = make_params = initial_state = step = None\n'


def write_module(
    folder: Path,
    module: str,
    *,
    name: str | None = None,
    aliases: tuple[str, ...] = (),
    law: str = '__name__',
    proposed: bool = False,
    body: str = LAW_NAMES,
) -> EntryPoint:
    """Write ``folder/module.py`` (a record and ``body``); return an entry point naming it."""
    name = module if name is None else name
    text = RECORD.format(name=name, law=law, aliases=aliases, proposed=proposed) + body
    (folder / f'{module}.py').write_text(text, encoding='utf-8')
    return EntryPoint(name, f'{module}:METHOD', ENTRY_POINT_GROUP)


@pytest.fixture
def mods(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Return a folder on sys.path for the modules of fake entry points."""
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def refused(eps: list[EntryPoint], *words: str, name: str | None = None) -> str:
    """Return the refusal of ``eps``; check that it names the entry point (default: the last)."""
    with pytest.raises(MethodEntryPointError) as info:
        external_methods(eps, BUILTIN_METHODS)
    text = str(info.value)
    name = eps[-1].name if name is None else name
    assert text.startswith(f'{ENTRY_POINT_GROUP} entry point {name!r} = ')
    for word in words:
        assert word in text, text
    return text


# --- the registry ----------------------------------------------------------------------------


def test_a_record_is_read_from_the_source_without_running_it(mods: Path) -> None:
    ep = write_module(mods, 'ext_a', aliases=('exa',), body=LAW_NAMES + 'raise SystemExit(1)\n')
    m = read_record(ep)
    assert m == Method(
        name='ext_a',
        law='ext_a',  # law=__name__: the module itself
        aliases=('exa',),
        summary='a test method',
        label='test method',
        short_label='test',
        plain_label='test method',
        proposed=False,
        in_paper=False,
        tune_bounds='pid_kp=0:1',
        color='tab:gray',
        line_style=None,
    )
    assert 'ext_a' not in sys.modules
    assert external_methods([ep], BUILTIN_METHODS) == (m,)


def test_entry_points_are_loaded_in_the_order_of_their_names(mods: Path) -> None:
    eps = [write_module(mods, name) for name in ('ext_c', 'ext_a', 'ext_b')]
    assert [m.name for m in external_methods(eps, BUILTIN_METHODS)] == ['ext_a', 'ext_b', 'ext_c']
    assert external_methods([], BUILTIN_METHODS) == ()


def test_the_installed_entry_points_are_appended_unless_switched_off(
    mods: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    eps = [write_module(mods, 'ext_b'), write_module(mods, 'ext_a')]
    asked = []

    def fake_entry_points(*, group: str) -> list[EntryPoint]:
        asked.append(group)
        return eps

    monkeypatch.setattr(methods, 'entry_points', fake_entry_points)
    monkeypatch.delenv(methods.EXTERNAL_METHODS_ENV, raising=False)
    assert [m.name for m in methods._installed_methods()] == ['ext_a', 'ext_b']
    assert asked == ['hyst.methods']
    monkeypatch.setenv(methods.EXTERNAL_METHODS_ENV, '0')
    assert methods._installed_methods() == ()
    assert methods.METHODS == BUILTIN_METHODS + methods.EXTERNAL_METHODS


def test_a_record_that_is_not_a_literal_method_is_refused(mods: Path) -> None:
    (mods / 'ext_n.py').write_text('METHOD = 42\n' + LAW_NAMES)
    ep = EntryPoint('ext_n', 'ext_n:METHOD', ENTRY_POINT_GROUP)
    refused([ep], 'METHOD = 42 is not a Method record')
    (mods / 'ext_f.py').write_text('METHOD = make_method()\n')
    refused([EntryPoint('ext_f', 'ext_f:METHOD', ENTRY_POINT_GROUP)], 'is not a Method record')
    (mods / 'ext_none.py').write_text(LAW_NAMES)
    refused([EntryPoint('ext_none', 'ext_none:METHOD', ENTRY_POINT_GROUP)], 'assigns no METHOD')
    text = RECORD.format(name='ext_v', law='__name__', aliases=(), proposed=False)
    (mods / 'ext_v.py').write_text(text.replace("'a test method'", 'SUMMARY'))
    refused([EntryPoint('ext_v', 'ext_v:METHOD', ENTRY_POINT_GROUP)], 'summary = SUMMARY')
    (mods / 'ext_w.py').write_text(text.replace("'a test method'", '3'))
    refused([EntryPoint('ext_w', 'ext_w:METHOD', ENTRY_POINT_GROUP)], 'wrong type: summary')
    (mods / 'ext_x.py').write_text(text.replace("    color='tab:gray',\n", ''))
    refused([EntryPoint('ext_x', 'ext_x:METHOD', ENTRY_POINT_GROUP)], 'lacks color')
    # The fields with defaults may be left out.
    optional = ('    in_paper=False,\n', '    line_style=None,\n', '    aliases=(),\n')
    minimal = text
    for line in optional:
        assert line in minimal
        minimal = minimal.replace(line, '')
    (mods / 'ext_min.py').write_text(minimal.replace("'ext_v'", "'ext_min'") + LAW_NAMES)
    (m,) = external_methods([EntryPoint('ext_min', 'ext_min:METHOD', ENTRY_POINT_GROUP)], ())
    assert (m.aliases, m.in_paper, m.line_style, m.params) == ((), False, None, ())
    refused([EntryPoint('ext_y', 'ext_y', ENTRY_POINT_GROUP)], 'expected MODULE:ATTR')
    refused([EntryPoint('ext_z', 'no_such_module:METHOD', ENTRY_POINT_GROUP)], 'no module')


@pytest.mark.parametrize(
    ('kwargs', 'expected'),
    [
        ({'name': 'pid'}, "the name 'pid' is taken by the method 'pid'"),
        ({'aliases': ('cf',)}, "the name 'cf' is taken by the method 'command_filter'"),
        (
            {'law': "'adaptive_ctrl.laws.dsc'"},
            "the law module adaptive_ctrl.laws.dsc is that of the method 'dsc'",
        ),
        ({'aliases': ('Bad-Name',)}, 'method names must match'),
        ({'aliases': ('ext_c',)}, 'repeat a name'),
        ({'proposed': True}, 'proposed and in_paper must be False'),
    ],
)
def test_a_clash_or_a_bad_record_is_refused(
    mods: Path, kwargs: dict[str, object], expected: str
) -> None:
    ep = write_module(mods, 'ext_c', **kwargs)  # type: ignore[arg-type]
    refused([ep], expected)


PARAMS = """\
    params=(
        param_spec('ext_p_gain', 'double', 'a gain [1/rad]', '[0, 10]', live=True),
        paramspec.param_spec('ext_p_mode', 'string', 'a mode', choices=('a', 'b')),
    ),
    defaults={'ext_p_gain': 2, 'ext_p_mode': 'b'},
    stiff_rates=('ext_p_gain',),
"""


def write_params(mods: Path, module: str, params: str = PARAMS) -> EntryPoint:
    """Write a record of ``module`` with the fields ``params``; return its entry point."""
    ep = write_module(mods, module)
    path = mods / f'{module}.py'
    text = path.read_text().replace(
        '    line_style=None,\n)', '    line_style=None,\n' + params + ')'
    )
    path.write_text(text)
    return ep


def test_a_record_declares_its_parameters_with_defaults(mods: Path) -> None:
    ep = write_params(mods, 'ext_p')
    (m,) = external_methods([ep], BUILTIN_METHODS)
    assert m.params == (
        param_spec('ext_p_gain', 'double', 'a gain [1/rad]', '[0, 10]', live=True),
        param_spec('ext_p_mode', 'string', 'a mode', choices=('a', 'b')),
    )
    assert m.defaults == {'ext_p_gain': 2.0, 'ext_p_mode': 'b'}  # checked: a double
    assert m.stiff_rates == ('ext_p_gain',) and m.stiff_time_constants == ()


@pytest.mark.parametrize(
    ('old', 'new', 'expected'),
    [
        ("'ext_p_mode', 'string'", "'mode', 'string'", 'parameter mode must begin with ext_p_'),
        ("'[0, 10]'", "'[0, 1'", "malformed interval '[0, 1'"),
        ("'[0, 10]'", 'RANGE', 'param_spec = RANGE is not a literal'),
        ("param_spec('ext_p_gain'", "spec('ext_p_gain'", 'is not a param_spec(...) call'),
        ('live=True', 'alive=True', "unexpected keyword argument 'alive'"),
        ("'ext_p_gain': 2,", "'ext_p_gain': 20,", 'the default of parameter ext_p_gain = 20'),
        ("'ext_p_gain': 2,", '', 'parameter ext_p_gain has no default'),
        (
            "'ext_p_mode': 'b'",
            "'ext_p_mode': 'b', 'ext_p_x': 1",
            'defaults given for no parameter',
        ),
        ("stiff_rates=('ext_p_gain',)", "stiff_rates=('ext_p_rate',)", 'name no parameter'),
        ("'ext_p_mode', 'string'", "'ext_p_gain', 'string'", 'repeat a name'),
    ],
)
def test_a_bad_parameter_of_a_record_is_refused(
    mods: Path, old: str, new: str, expected: str
) -> None:
    assert old in PARAMS
    refused([write_params(mods, 'ext_p', PARAMS.replace(old, new))], expected)


def test_a_parameter_of_another_method_is_refused(mods: Path) -> None:
    one = """\
    params=(param_spec('ext_p_q_gain', 'double', 'a gain', '[0, 1]'),),
    defaults={'ext_p_q_gain': 0.5},
"""
    first = write_params(mods, 'ext_p', one)  # ext_p_q_gain begins with ext_p_
    second = write_params(mods, 'ext_p_q', one)
    refused([first, second], "parameter ext_p_q_gain is that of the method 'ext_p'")


def test_an_entry_point_not_named_after_its_method_is_refused(mods: Path) -> None:
    ep = write_module(mods, 'ext_d', name='other')
    ep = EntryPoint('ext_d', ep.value, ENTRY_POINT_GROUP)
    refused([ep], "the entry point must be named after its method 'other'")


def test_two_entry_points_with_one_name_are_refused(mods: Path) -> None:
    first = write_module(mods, 'ext_a', aliases=('same',))
    second = write_module(mods, 'ext_b', aliases=('same',))
    refused([second, first], "the name 'same' is taken by the method 'ext_a'", name='ext_b')


def test_a_module_that_is_not_a_law_is_refused(mods: Path) -> None:
    ep = write_module(mods, 'ext_nolaw', body='FIELDS = ()\nfrom math import sin as step\n')
    refused(
        [ep],
        'law module ext_nolaw is not a law: it defines no Params, State, Diagnostics, '
        'make_params, initial_state (the law contract: adaptive_ctrl.laws)',
    )
    ep = write_module(mods, 'ext_elsewhere', law="'ext_missing_law'")
    refused([ep], 'no law module ext_missing_law')
    # A law in a module of its own is read from there.
    (mods / 'ext_law_only.py').write_text(LAW_NAMES)
    ep = write_module(mods, 'ext_split', law="'ext_law_only'", body='')
    assert external_methods([ep], BUILTIN_METHODS)[0].law == 'ext_law_only'


def test_a_module_is_found_without_running_its_packages(mods: Path) -> None:
    package = mods / 'ext_pkg'
    package.mkdir()
    (package / '__init__.py').write_text('raise SystemExit("the registry ran the package")\n')
    ep = write_module(package, 'law', name='ext_pkg_law')
    ep = EntryPoint('ext_pkg_law', 'ext_pkg.law:METHOD', ENTRY_POINT_GROUP)
    (m,) = external_methods([ep], BUILTIN_METHODS)
    assert m.law == 'ext_pkg.law' and 'ext_pkg' not in sys.modules


# Fake installed distributions: a dist-info folder on PYTHONPATH that importlib.metadata finds.
BAD_LAW = """\
from typing import NamedTuple

from adaptive_ctrl.laws.common import FieldBlock, LEADING_FIELDS

FIELDS = LEADING_FIELDS + (FieldBlock('v'), FieldBlock('theta_hat', present=False))


class Params(NamedTuple):
    k: float


class State(NamedTuple):
    pass


class Diagnostics(NamedTuple):  # not the blocks of FIELDS
    time_s: object
    v: object


def make_params(cfg):
    return Params(1.0)


def initial_state(n):
    return State()


def step(p, s, nxt, x, zd, dzd, dt, d):
    return 0, 0.0
"""


def install_fake(folder: Path, module: str, source: str) -> dict[str, str]:
    """Install ``module`` (with an entry point of its name) in ``folder``; return the env."""
    folder.mkdir(exist_ok=True)
    (folder / f'{module}.py').write_text(source, encoding='utf-8')
    info = folder / f'{module}-0.1.dist-info'
    info.mkdir()
    (info / 'METADATA').write_text(f'Metadata-Version: 2.1\nName: {module}\nVersion: 0.1\n')
    (info / 'entry_points.txt').write_text(f'[hyst.methods]\n{module} = {module}:METHOD\n')
    path = os.pathsep.join(p for p in (str(folder), os.environ.get('PYTHONPATH', '')) if p)
    env = {**os.environ, 'PYTHONPATH': path}
    env.pop(methods.EXTERNAL_METHODS_ENV, None)
    return env


def run_python(code: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """Run ``python -c code`` in the repository with ``env``."""
    return subprocess.run(
        [sys.executable, '-c', code],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=REPO,
    )


def test_an_installed_clash_stops_the_registry_and_the_switch_leaves_it_out(
    tmp_path: Path,
) -> None:
    record = RECORD.format(name='ext_clash', law='__name__', aliases=('cf',), proposed=False)
    env = install_fake(tmp_path / 'site', 'ext_clash', record + LAW_NAMES)
    done = run_python('import adaptive_ctrl.config', env)
    assert done.returncode != 0
    assert (
        "adaptive_ctrl.methods.MethodEntryPointError: hyst.methods entry point 'ext_clash' = "
        "'ext_clash:METHOD' of ext_clash 0.1: the name 'cf' is taken by the method "
        "'command_filter' (fix or uninstall its package; HYST_EXTERNAL_METHODS=0 leaves every "
        'hyst.methods entry point out)'
    ) in done.stderr
    off = {**env, methods.EXTERNAL_METHODS_ENV: '0'}
    done = run_python('from adaptive_ctrl import methods; print(methods.method_names())', off)
    assert done.returncode == 0, done.stderr
    assert 'ext_clash' not in done.stdout and 'pid' in done.stdout


def test_an_installed_law_that_check_law_refuses_fails_where_it_is_loaded(
    tmp_path: Path,
) -> None:
    record = RECORD.format(name='ext_bad', law='__name__', aliases=(), proposed=False)
    env = install_fake(tmp_path / 'site', 'ext_bad', record + BAD_LAW)
    code = 'from adaptive_ctrl import methods; print(methods.BY_NAME["ext_bad"].law)'
    done = run_python(code, env)  # the registry has it: the law is checked when loaded
    assert done.returncode == 0 and done.stdout == 'ext_bad\n', done.stderr
    done = hyst('sim', '--method', 'ext_bad', '--t-end', '0.01', env=env)
    assert done.returncode != 0
    assert (
        "ValueError: law module ext_bad: Diagnostics fields ('time_s', 'v') must be the FIELDS "
        'blocks'
    ) in done.stderr


# --- the example: examples/hyst_pd_gravity ---------------------------------------------------


def test_the_project_venv_has_the_example() -> None:
    if Path(sys.prefix).resolve() != (REPO / '.venv').resolve():
        pytest.skip(f'not the project venv .venv/: {sys.prefix}')
    if os.environ.get(methods.EXTERNAL_METHODS_ENV, '').strip() == '0':
        pytest.skip(f'{methods.EXTERNAL_METHODS_ENV}=0')
    dist = metadata.distribution(EXAMPLE_DIST)
    (ep,) = [e for e in dist.entry_points if e.group == ENTRY_POINT_GROUP]
    assert (ep.name, ep.value) == (EXAMPLE, 'hyst_pd_gravity.pd_gravity:METHOD')
    assert EXAMPLE in methods.BY_NAME


@needs_example
def test_the_example_is_registered_and_its_law_is_its_module() -> None:
    m = methods.method('pdg')
    assert m is methods.BY_NAME[EXAMPLE] and m in methods.EXTERNAL_METHODS
    law = law_module(EXAMPLE)
    assert law.__name__ == m.law == 'hyst_pd_gravity.pd_gravity'
    assert law.METHOD == m  # the record the registry read is the one the module builds
    assert methods.aliases()['pdg'] == EXAMPLE
    assert tune.DEFAULT_BOUNDS[EXAMPLE] == 'pdg_kp=0:500,pdg_kd=0:100'
    from hyst_lab.analysis import figures

    assert figures.METHOD_LABELS[EXAMPLE] == 'PD + gravity feed-forward (example)'
    assert EXAMPLE in figures.OVERVIEW_METHODS and EXAMPLE not in figures.METHODS


@needs_example
def test_the_example_law_is_pd_plus_gravity_feed_forward() -> None:
    cfg = load_run_config().with_method(EXAMPLE).controller
    c = Controller(cfg)
    step = c.step(0.0, [0.5, 0.3], 1e-3)
    e1 = 0.5 - 0.0  # zeta_d(0) = 0, dzeta_d(0) = 0.5 * 2 = 1
    de1 = cfg.control_gains_g[0] * 0.3 - 1.0
    g = 0.5 * 1.0 * 9.8 * 1.0 / cfg.hysteresis_gamma * math.sin(0.5)
    v = -18.0 * e1 - 2.5 * de1 + g  # the defaults of its record
    assert step.v == pytest.approx(v, rel=1e-15) and not step.limited
    values = dict(zip(c.field_names, step.values))
    assert values['g_term'] == pytest.approx(g, rel=1e-15) and values['v'] == step.v
    assert c.field_names == (
        'time_s', 'zeta_d', 'dzeta_d', 'e_1', 'de_1', 'p_term', 'd_term', 'g_term', 'v'
    )  # fmt: skip
    assert c.theta_hat.shape == (0,)
    limited = Controller(cfg.replace({'output_limit': 2.0}))
    out = limited.step(0.0, [-0.5, 0.0], 1e-3)
    assert out.limited and out.v == 2.0


@needs_example
def test_hyst_sim_runs_the_example_compiled_and_interpreted() -> None:
    done = hyst('sim', '--method', 'pdg', '--json')  # the paper's example, 20 s
    assert done.returncode == 0, done.stderr
    metrics = json.loads(done.stdout)
    assert metrics['method'] == EXAMPLE and metrics['completed'] and metrics['bounded']
    cfg = load_run_config().with_method(EXAMPLE)
    offline = engine.run_metrics(cfg, simulate_fast(cfg), cfg.experiment.t_end_s)
    for key in ('rms_e1', 'max_abs_e1', 'iae_e1', 'peak_abs_v', 'peak_abs_u'):
        assert metrics[key] == offline[key]
    # It tracks: rms e_1 0.0258 rad over [5, 20] s (proposed 0.0401, hand-chosen PID 0.028).
    assert 0.02 < metrics['rms_e1'] < 0.03
    assert metrics['theta_hat_max'] is None
    compiled = hyst('sim', '--method', 'pd_gravity', '--t-end', '0.05', '--json')
    interpreted = hyst(
        'sim', '--method', 'pd_gravity', '--t-end', '0.05', '--json', '--interpreted'
    )
    assert compiled.returncode == interpreted.returncode == 0, interpreted.stderr
    assert json.loads(compiled.stdout) == json.loads(interpreted.stdout)


@pytest.fixture
def short(tmp_path: Path) -> Path:
    """Return a 1 s parameter file of the example method."""
    path = tmp_path / 'short.yaml'
    path.write_text(
        yaml.safe_dump(
            {
                '/**/controller': {'ros__parameters': {'method': EXAMPLE}},
                '/experiment': {
                    'ros__parameters': {
                        't_end_s': 1.0,
                        'metric_window_start_s': 0.5,
                        'metric_window_end_s': 1.0,
                    }
                },
            }
        )
    )
    return path


@needs_example
def test_hyst_sweep_runs_the_example(short: Path, tmp_path: Path) -> None:
    base = load_run_config(short)
    pts = points.grid_points(points.parse_grid('method=pdg|pid,pdg_kp=10|30'))
    result = sweep.run_sweep(base, pts, out_dir=tmp_path / 'out')
    assert [(r['method'], r['pdg_kp']) for r in result.rows] == [
        (EXAMPLE, 10.0),
        (EXAMPLE, 30.0),
        ('pid', 10.0),
        ('pid', 30.0),
    ]
    assert all(r['bounded'] for r in result.rows)
    # Its own gain moves its runs, not the PID's.
    assert result.rows[0]['rms_e1'] != result.rows[1]['rms_e1']
    assert result.rows[2]['rms_e1'] == result.rows[3]['rms_e1']
    one = base.with_method(EXAMPLE)
    alone = engine.run_metrics(one, simulate_fast(one, 1.0), 1.0)
    assert result.base_metrics['rms_e1'] == alone['rms_e1']
    argv = ['--config', str(short), '--grid', 'pdg_kd=1|4', '--no-progress']
    code = main(['sweep', *argv, '--out', str(tmp_path / 'cli')])
    assert code == 0
    assert (tmp_path / 'cli' / 'sweep.csv').read_text().count('\n') == 3


@needs_example
def test_hyst_tune_tunes_the_example_over_its_default_bounds(
    short: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base: RunConfig = load_run_config(short)
    bounds = tune.default_bounds(base)
    assert [b.text() for b in bounds] == ['pdg_kp=0.0:500.0', 'pdg_kd=0.0:100.0']
    result = tune.tune(base, maxiter=2, popsize=2, seed=3)
    assert set(result.params) == {'pdg_kp', 'pdg_kd'}
    assert result.objective <= result.start_objective
    out = tmp_path / 'tuned.yaml'
    argv = ['--config', str(short), '--maxiter', '1', '--popsize', '2', '--no-progress']
    code = main(['tune', *argv, '--out', str(out)])
    captured = capsys.readouterr()
    assert code in (0, 1), captured.err
    assert f'method {EXAMPLE}' in captured.err and 'pdg_kd' in captured.out
    tuned = load_run_config(out)
    assert tuned.controller.method == EXAMPLE
    assert 0.0 <= tuned.controller.number('pdg_kp') <= 500.0


@needs_example
def test_the_figures_draw_the_example_s_run_overview(tmp_path: Path) -> None:
    from hyst_lab.analysis.figures import write_figures

    cfg = load_run_config().with_method(EXAMPLE)
    run = simulate_fast(cfg, 1.0)
    assert np.all(np.isfinite(run.v))
    paths = write_figures({EXAMPLE: run}, tmp_path)
    assert [p.name for p in paths] == [f'overview_{EXAMPLE}.png']
