"""
Markdown report of a comparison run: what was run, the metrics table, and Figures 2-7.

``metrics_table_markdown(metrics)`` is the table alone (one column per method), also used in
the README; ``write_report`` writes ``report.md`` with the table, a computed sentence naming the
method with the lower steady-state rms e_1, and the figures linked relative to the report.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import math
import os
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from adaptive_ctrl.methods import BASELINE, PROPOSED
from hyst_lab.analysis.figures import figure_caption, METHOD_LABELS

REPORT_NAME = 'report.md'

# (metrics key, row label); '{window}' is replaced by the metric window when all runs share it.
METRIC_ROWS: tuple[tuple[str, str], ...] = (
    ('rms_e1', 'rms e_1 in window{window} [rad]'),
    ('rms_e1_measured', 'rms e_1 of the measured state in window{window} [rad]'),
    ('max_abs_e1', 'max |e_1| in window{window} [rad]'),
    ('iae_e1', 'IAE e_1, whole run [rad s]'),
    ('peak_abs_v', 'peak |v| (hysteresis input)'),
    ('peak_abs_u', 'peak |u| [N m]'),
    ('theta_hat_max', 'max theta_hat (all adaptive parameters)'),
    ('bounded', 'bounded'),
)


def shown_rows(metrics: Sequence[Mapping[str, Any]]) -> list[tuple[str, str]]:
    """
    Return the rows of :data:`METRIC_ROWS` that apply to ``metrics``.

    ``rms_e1_measured`` only where a run has a measurement apart from the true state.
    """
    return [
        (key, label)
        for key, label in METRIC_ROWS
        if key != 'rms_e1_measured' or any(key in m for m in metrics)
    ]


def method_label(method: str) -> str:
    """Return the display name of a method (the name itself if unknown)."""
    return METHOD_LABELS.get(method, method)


def format_value(value: Any) -> str:
    """Return a metric value as table text: 6 significant digits, yes/NO, or n/a."""
    if isinstance(value, bool | np.bool_):
        return 'yes' if value else 'NO'
    if value is None:
        return 'n/a'
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return 'n/a' if math.isnan(float(value)) else f'{float(value):.6g}'
    return str(value)


def metrics_table_markdown(metrics: Sequence[Mapping[str, Any]]) -> str:
    """
    Return a markdown table of the metrics, one column per run (in the order given).

    Rows: rms and max |e_1| in the metric window, IAE of e_1, peak |v|, peak |u|,
    max theta_hat and bounded. Numbers have 6 significant digits; a missing value is 'n/a'.
    """
    window = _common_window(metrics)
    window_text = '' if window is None else f' [{window[0]:g}, {window[1]:g}] s'
    header = ['metric'] + _column_labels(metrics)
    lines = [_row(header), _row(['---'] + ['---:'] * len(metrics))]
    for key, label in shown_rows(metrics):
        cells = [label.format(window=window_text)]
        cells += [format_value(m.get(key)) for m in metrics]
        lines.append(_row(cells))
    return '\n'.join(lines)


def better_method(metrics: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """Return the entry with the lowest finite ``rms_e1`` (None if fewer than two have one)."""
    ranked = _ranked(metrics)
    if len(ranked) < 2 or ranked[0][0] == ranked[1][0]:
        return None
    return ranked[0][1]


def comparison_sentence(metrics: Sequence[Mapping[str, Any]]) -> str:
    """Return the sentence naming the method with the lower rms e_1 (computed from ``metrics``)."""
    ranked = _ranked(metrics)
    if not ranked:
        return 'No run has an rms e_1 value, so the methods cannot be compared.'
    if len(ranked) == 1:
        rms, m = ranked[0]
        return (
            f'Only {method_label(str(m.get("method")))} has an rms e_1 value '
            f'({rms:.6g} rad), so there is no comparison.'
        )
    best_rms, best = ranked[0]
    if best_rms == ranked[1][0]:
        return (
            f'{method_label(str(best.get("method")))} and '
            f'{method_label(str(ranked[1][1].get("method")))} have the same rms e_1 in the '
            f'window ({best_rms:.6g} rad).'
        )
    others = ', '.join(
        f'{rms:.6g} rad for {method_label(str(m.get("method")))}' for rms, m in ranked[1:]
    )
    runner_up = ranked[1][0]
    lower = 100.0 * (runner_up - best_rms) / runner_up if runner_up > 0.0 else math.nan
    which = 'lower' if len(ranked) == 2 else 'lowest'
    text = (
        f'**{method_label(str(best.get("method")))}** has the {which} rms e_1 in the metric '
        f'window: {best_rms:.6g} rad against {others} ({lower:.1f} % lower).'
    )
    if best.get('bounded') is False:
        text += ' Note that this run is not bounded.'
    methods = {str(m.get('method')) for _, m in ranked}
    # The paper's claim (section 4): the proposed method tracks better than its baseline.
    if {PROPOSED, BASELINE} <= methods:
        agrees = best.get('method') == PROPOSED
        text += (' This agrees with' if agrees else ' This does not reproduce') + (
            " the paper's claim that the proposed method tracks slightly better than the "
            'existing method [20].'
        )
    return text


def write_report(
    metrics: Sequence[Mapping[str, Any]],
    figures: Sequence[Path],
    out_dir: Path,
    *,
    title: str,
    source: str,
    command: str,
) -> Path:
    """
    Write ``out_dir/report.md`` and return its path.

    :param metrics: one metrics dict per run (``hyst_lab.offline.metrics.compute_metrics``).
    :param figures: PNG files to embed, linked relative to ``out_dir`` (paper captions for
        the files written by ``hyst_lab.analysis.figures.write_figures``).
    :param out_dir: directory of the report (created if missing), normally the figures' one.
    :param title: report title.
    :param source: the parameter file the runs were configured from.
    :param command: the command line that produced the runs.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fence = '~~~~' if '```' in command else '```'
    lines = [
        f'# {title}',
        '',
        '## What was run',
        '',
        f'- source config: `{source}`',
        f'- methods: {", ".join(method_label(str(m.get("method"))) for m in metrics)}',
    ]
    lines += _run_lines(metrics)
    lines += [
        '- command line:',
        '',
        f'  {fence}sh',
        f'  {command}',
        f'  {fence}',
        '',
        '## Metrics',
        '',
        metrics_table_markdown(metrics),
        '',
        comparison_sentence(metrics),
        '',
    ]
    notes = [(m.get('method'), m.get('note')) for m in metrics if m.get('note')]
    for method, note in notes:
        lines += [f'- {method_label(str(method))}: {note}']
    if notes:
        lines.append('')
    if figures:
        lines += ['## Figures', '']
    for fig in figures:
        number, caption = figure_caption(fig)
        name = f'Figure {number}' if number is not None else Path(fig).name
        link = _relative_link(Path(fig), out_dir)
        missing = '' if Path(fig).is_file() else ' (file missing)'
        lines += [f'### {name}', '', f'![{name}]({link})', '', f'*{name}. {caption}*{missing}', '']
    path = out_dir / REPORT_NAME
    path.write_text('\n'.join(lines).rstrip('\n') + '\n', encoding='utf-8')
    return path


# --- helpers -------------------------------------------------------------------------------


def _row(cells: Sequence[str]) -> str:
    """Return one markdown table row (pipes inside cells escaped)."""
    return '| ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |'


def _column_labels(metrics: Sequence[Mapping[str, Any]]) -> list[str]:
    """Return one header per run; repeated methods get a running number."""
    labels: list[str] = []
    seen: dict[str, int] = {}
    for m in metrics:
        label = method_label(str(m.get('method', '?')))
        seen[label] = seen.get(label, 0) + 1
        labels.append(label if seen[label] == 1 else f'{label} #{seen[label]}')
    return labels


def _common_window(metrics: Sequence[Mapping[str, Any]]) -> tuple[float, float] | None:
    """Return the metric window if every run has the same one, else None."""
    windows = {
        tuple(float(x) for x in m['window_s'])
        for m in metrics
        if m.get('window_s') is not None and len(m['window_s']) == 2
    }
    if len(windows) != 1 or any(m.get('window_s') is None for m in metrics):
        return None
    lo, hi = windows.pop()
    return lo, hi


def _ranked(metrics: Sequence[Mapping[str, Any]]) -> list[tuple[float, Mapping[str, Any]]]:
    """Return (rms_e1, entry) of the entries with a finite rms_e1, lowest first (stable)."""
    out = []
    for m in metrics:
        value = m.get('rms_e1')
        if isinstance(value, bool) or value is None:
            continue
        rms = float(value)
        if math.isfinite(rms):
            out.append((rms, m))
    return sorted(out, key=lambda item: item[0])


def _run_lines(metrics: Sequence[Mapping[str, Any]]) -> list[str]:
    """Return bullet lines with run length, metric window and samples (per run if they differ)."""
    lines = []
    for key, label, fmt in (
        ('t_end_s', 'run length', '{:g} s'),
        ('window_s', 'metric window', '[{0:g}, {1:g}] s'),
        ('samples', 'samples', '{}'),
    ):
        values = []
        for m in metrics:
            value = m.get(key)
            if value is None:
                values.append('n/a')
            elif isinstance(value, list | tuple):
                values.append(fmt.format(*value))
            else:
                values.append(fmt.format(value))
        if not values:
            continue
        if len(set(values)) == 1:
            lines.append(f'- {label}: {values[0]}')
        else:
            lines.append(
                f'- {label}: '
                + ', '.join(
                    f'{v} ({method_label(str(m.get("method")))})' for v, m in zip(values, metrics)
                )
            )
    return lines


def _relative_link(path: Path, out_dir: Path) -> str:
    """Return the URL-quoted POSIX path of ``path`` relative to ``out_dir``."""
    rel = os.path.relpath(path.resolve(), out_dir.resolve())
    return quote(Path(rel).as_posix())
