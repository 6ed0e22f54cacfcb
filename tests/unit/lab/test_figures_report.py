"""
Tests of hyst_lab.analysis.figures (PNG Figures 2-7) and hyst_lab.analysis.report (report.md).

No ROS needed.
"""

from __future__ import annotations

from dataclasses import replace
import os
from pathlib import Path
import re
import subprocess
import sys
from typing import Any

import numpy as np
from oracle.closed_loop import simulate
import pytest

from hyst_lab.analysis.figures import (
    DPI,
    FIGSIZE,
    FIGSIZE_TWO_PANELS,
    plot_run_overview,
    write_figures,
)
from hyst_lab.analysis.report import (
    better_method,
    comparison_sentence,
    METRIC_ROWS,
    metrics_table_markdown,
    shown_rows,
    write_report,
)
from hyst_lab.offline.metrics import compute_metrics, RunData
from hyst_lab.offline.params import load_run_config

REPO_ROOT = Path(__file__).resolve().parents[3]
T_SHORT_S = 2.0
WINDOW_S = (0.5, 2.0)
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
FIGURE_NAMES = (
    'fig2_tracking.png',
    'fig3_tracking_error.png',
    'fig4_zeta2.png',
    'fig5_theta_hat.png',
    'fig6_theta_hat_dsc.png',
    'fig7_v_u.png',
)
TWO_PANEL_FIGURES = {'fig3_tracking_error.png', 'fig7_v_u.png'}
LABELS = {
    'command_filter': 'proposed (command filter)',
    'dsc': 'DSC baseline [20] (reconstruction)',
}


@pytest.fixture(scope='module')
def short_runs() -> dict[str, RunData]:
    """Return 2 s closed-loop runs of both methods (paper config)."""
    cfg = load_run_config()
    return {m: simulate(cfg.with_method(m), T_SHORT_S) for m in ('command_filter', 'dsc')}


@pytest.fixture(scope='module')
def short_metrics(short_runs: dict[str, RunData]) -> list[dict[str, Any]]:
    """Return the metrics of the short runs."""
    bound = load_run_config().experiment.signal_bound
    return [compute_metrics(r, WINDOW_S, bound, T_SHORT_S) for r in short_runs.values()]


def _check_png(path: Path, size_in: tuple[float, float]) -> None:
    """Assert ``path`` is a non-trivial PNG of the expected pixel size with some content."""
    import matplotlib.image as mpimg

    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    assert len(data) > 10_000, f'{path}: only {len(data)} bytes'
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4), img.shape
    assert img.shape[:2] == (round(size_in[1] * DPI), round(size_in[0] * DPI)), img.shape
    assert float(np.std(img[..., :3])) > 0.02, f'{path}: (almost) blank image'


def _check_all_figures(paths: list[Path], out_dir: Path) -> None:
    assert [p.name for p in paths] == list(FIGURE_NAMES)
    for p in paths:
        assert p.parent == out_dir and p.is_file()
        _check_png(p, FIGSIZE_TWO_PANELS if p.name in TWO_PANEL_FIGURES else FIGSIZE)


def test_write_figures_both_methods(short_runs: dict[str, RunData], tmp_path: Path) -> None:
    out = tmp_path / 'figs'
    paths = write_figures(short_runs, out, window_s=WINDOW_S)
    _check_all_figures(paths, out)
    assert sorted(p.name for p in out.iterdir()) == sorted(FIGURE_NAMES)


@pytest.mark.parametrize('method', ['command_filter', 'dsc'])
def test_write_figures_one_method(
    short_runs: dict[str, RunData], tmp_path: Path, method: str
) -> None:
    paths = write_figures({method: short_runs[method]}, tmp_path)
    _check_all_figures(paths, tmp_path)


def test_write_figures_deterministic(short_runs: dict[str, RunData], tmp_path: Path) -> None:
    first = write_figures(short_runs, tmp_path / 'a', window_s=WINDOW_S)
    second = write_figures(short_runs, tmp_path / 'b', window_s=WINDOW_S)
    for a, b in zip(first, second):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_write_figures_incomplete_run_and_bad_input(
    short_runs: dict[str, RunData], tmp_path: Path
) -> None:
    run = short_runs['dsc']
    k = run.time_s.size // 3
    stopped = replace(
        run,
        time_s=run.time_s[:k],
        state=run.state[:k],
        v=run.v[:k],
        u=run.u[:k],
        fields={n: a[:k] for n, a in run.fields.items()},
        completed=False,
        note='stopped early',
    )
    paths = write_figures(
        {'command_filter': short_runs['command_filter'], 'dsc': stopped}, tmp_path
    )
    _check_all_figures(paths, tmp_path)
    with pytest.raises(ValueError, match='no run'):
        write_figures({}, tmp_path)
    with pytest.raises(ValueError, match='second'):
        write_figures({'a': run, 'b': run}, tmp_path)
    with pytest.raises(ValueError, match='unknown method'):
        write_figures({'x': replace(run, method='lqr')}, tmp_path)


def test_plot_run_overview(short_runs: dict[str, RunData], tmp_path: Path) -> None:
    path = plot_run_overview(short_runs['command_filter'], tmp_path / 'sub' / 'overview.png')
    _check_png(path, (8.0, 11.0))


# --- report ---------------------------------------------------------------------------------


def _table(text: str) -> list[list[str]]:
    """Return the cells of the first markdown table in ``text`` (escaped pipes restored)."""
    rows = []
    for line in text.splitlines():
        if line.startswith('|'):
            cells = re.split(r'(?<!\\)\|', line.strip())[1:-1]
            rows.append([c.strip().replace('\\|', '|') for c in cells])
        elif rows:
            break
    return rows


def _expected(value: Any) -> Any:
    return ('yes' if value else 'NO') if isinstance(value, bool) else value


def test_table_numbers_equal_metrics(short_metrics: list[dict[str, Any]]) -> None:
    rows = _table(metrics_table_markdown(short_metrics))
    assert rows[0] == ['metric'] + [LABELS[m['method']] for m in short_metrics]
    assert all(len(r) == 1 + len(short_metrics) for r in rows), rows
    body = rows[2:]
    shown = shown_rows(short_metrics)
    # A run without a measurement apart from its state has no row of it.
    assert len(body) == len(shown) == len(METRIC_ROWS) - 1
    for (key, _), row in zip(shown, body):
        for m, cell in zip(short_metrics, row[1:]):
            value = _expected(m[key])
            if isinstance(value, str):
                assert cell == value, (key, cell)
            else:
                assert float(cell) == pytest.approx(value, rel=1e-5), (key, cell)
    labels = [r[0] for r in body]
    assert labels[0] == 'rms e_1 in window [0.5, 2] s [rad]'
    assert labels[1].startswith('max |e_1| in window')


def _fake(method: str, rms: float | None, **extra: Any) -> dict[str, Any]:
    base = {
        'method': method,
        't_end_s': 20.0,
        'window_s': [5.0, 20.0],
        'samples': 20000,
        'rms_e1': rms,
        'max_abs_e1': None if rms is None else 2 * rms,
        'iae_e1': 0.5,
        'peak_abs_v': 6.0,
        'peak_abs_u': 22.0,
        'theta_hat_max': 1.2,
        'bounded': True,
        'completed': True,
    }
    base.update(extra)
    return base


@pytest.mark.parametrize('swap', [False, True])
def test_report_names_the_better_method(swap: bool, tmp_path: Path) -> None:
    rms = (0.03, 0.05) if not swap else (0.05, 0.03)
    metrics = [_fake('command_filter', rms[0]), _fake('dsc', rms[1])]
    winner, loser = ('dsc', 'command_filter') if swap else ('command_filter', 'dsc')
    best = better_method(metrics)
    assert best is not None and best['method'] == winner
    sentence = comparison_sentence(metrics)
    assert sentence.startswith(f'**{LABELS[winner]}** has the lower rms e_1')
    assert f'0.05 rad for {LABELS[loser]}' in sentence
    assert '40.0 % lower' in sentence
    assert ('does not reproduce' in sentence) == swap
    path = write_report(
        metrics, [], tmp_path, title='T', source='config/paper.yaml', command='hyst sim'
    )
    text = path.read_text(encoding='utf-8')
    assert sentence in text
    rows = _table(text)
    assert [r[1:] for r in rows if r[0].startswith('rms e_1')] == [
        ['0.03', '0.05'] if not swap else ['0.05', '0.03']
    ]


def test_comparison_edge_cases() -> None:
    assert better_method([_fake('dsc', 0.04)]) is None
    assert 'no comparison' in comparison_sentence([_fake('dsc', 0.04)])
    assert 'same rms e_1' in comparison_sentence(
        [_fake('command_filter', 0.04), _fake('dsc', 0.04)]
    )
    assert 'cannot be compared' in comparison_sentence([_fake('dsc', None)])
    table = _table(metrics_table_markdown([_fake('dsc', None, bounded=False)]))
    assert table[2][1] == 'n/a' and table[-1] == ['bounded', 'NO']


def test_write_report_with_figures(
    short_runs: dict[str, RunData], short_metrics: list[dict[str, Any]], tmp_path: Path
) -> None:
    figures = write_figures(short_runs, tmp_path / 'out', window_s=WINDOW_S)
    command = 'hyst sim --t-end 2'
    path = write_report(
        short_metrics,
        figures,
        tmp_path / 'out',
        title='Short run',
        source='config/paper.yaml',
        command=command,
    )
    assert path == tmp_path / 'out' / 'report.md'
    text = path.read_text(encoding='utf-8')
    assert text.startswith('# Short run\n')
    assert 'config/paper.yaml' in text and command in text
    assert comparison_sentence(short_metrics) in text
    links = re.findall(r'!\[([^\]]*)\]\(([^)]+)\)', text)
    assert [link for _, link in links] == list(FIGURE_NAMES)
    for _, link in links:
        assert (path.parent / link).is_file()
    for number in range(2, 8):
        assert re.search(rf'^\*Figure {number}\. .+\*$', text, re.MULTILINE), number
    best = better_method(short_metrics)
    assert best is not None
    assert text.count(f'**{LABELS[best["method"]]}**') == 1
    # Figures in another folder are linked relative to the report.
    other = write_report(
        short_metrics,
        figures,
        tmp_path / 'elsewhere' / 'deeper',
        title='T',
        source='s',
        command='c',
    )
    links = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', other.read_text(encoding='utf-8'))
    assert links[0] == '../../out/fig2_tracking.png'
    assert all((other.parent / link).resolve().is_file() for link in links)


def test_modules_do_not_load_ros_or_pyplot() -> None:
    code = (
        'import sys, hyst_lab.analysis.figures, hyst_lab.analysis.report\n'
        "bad = [m for m in sys.modules if m.split('.')[0] == 'rclpy' "
        "or m in ('matplotlib.pyplot',)]\n"
        'sys.exit(repr(bad) if bad else 0)\n'
    )
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [
            str(REPO_ROOT / 'src' / p)
            for p in ('hyst_node_common', 'hyst_sim', 'adaptive_ctrl', 'hyst_lab')
        ]
        + [env.get('PYTHONPATH', '')]
    ).rstrip(os.pathsep)
    result = subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
