"""
Figures of many runs: a sweep's Pareto plot, the tracking errors of several controllers.

The per-run figures (the paper's Figures 2-7, a run's overview) are in
:mod:`hyst_lab.analysis.figures`, whose style (size, DPI, PNG metadata, axes) these share.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
import textwrap
from typing import Any

import numpy as np

from hyst_lab.analysis.figures import _e1, _finish_axes, _new_figure, _PNG_METADATA, _save, DPI
from hyst_lab.offline.metrics import RunData


def plot_tracking_errors(
    runs: Mapping[str, RunData], path: Path, title: str, window_s: tuple[float, float]
) -> Path:
    """
    Draw e_1 of several runs on one axis (upper: whole run, lower: the metric window).

    :param runs: label -> run, e.g. the three tuned controllers on the nominal plant; each
        label is followed by the run's rms e_1 over ``window_s`` in the legend.
    :param title: the figure title.
    :param window_s: the metric window [s] shown below.
    """
    fig = _new_figure((8.0, 5.6))
    top, bottom = fig.subplots(2, 1)
    lo, hi = window_s
    for label, run in runs.items():
        e1 = _e1(run)
        inside = (run.time_s >= lo) & (run.time_s <= hi)
        rms = float(np.sqrt(np.mean(e1[inside] ** 2))) if np.any(inside) else float('nan')
        top.plot(run.time_s, e1, lw=0.9, label=f'{label} (rms in window {rms:.3g} rad)')
        bottom.plot(run.time_s[inside], e1[inside], lw=0.9, label=label)
    top.set_title(title, fontsize=10)
    for ax, text in (
        (top, 'e_1 [rad], whole run'),
        (bottom, f'e_1 [rad], t in [{lo:g}, {hi:g}] s'),
    ):
        ax.set_ylabel(text)
        ax.set_xlabel('t [s]')
        _finish_axes(ax, legend_loc='upper right')
    path = Path(path)
    _save(fig, path)
    return path


def plot_pareto(
    runs: Sequence[Mapping[str, Any]],
    front: Sequence[Mapping[str, Any]],
    path: Path,
    title: str = '',
    highlight: Mapping[str, Any] | None = None,
) -> Path:
    """
    Draw rms e_1 (window) against peak |u| of a sweep's bounded runs, the Pareto front marked.

    :param runs: the bounded runs, each with ``peak_abs_u``, ``rms_e1`` and ``method`` (one
        colour per method when there are several).
    :param front: the runs on the Pareto front (:func:`hyst_lab.studies.results.pareto_rows`),
        sorted by peak |u|.
    :param title: the title, wrapped at 110 characters (its own line breaks are kept).
    :param highlight: an optional extra point (e.g. the base configuration) with keys
        ``peak_abs_u``, ``rms_e1`` and ``label``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    methods = sorted({str(r.get('method')) for r in runs})
    colors = ['0.55', 'tab:green', 'tab:purple', 'tab:orange']
    for j, method in enumerate(methods):
        group = [r for r in runs if str(r.get('method')) == method] if len(methods) > 1 else runs
        label = (
            f'{method} runs ({len(group)})' if len(methods) > 1 else f'bounded runs ({len(runs)})'
        )
        ax.scatter(
            [r['peak_abs_u'] for r in group],
            [r['rms_e1'] for r in group],
            s=14,
            color=colors[j % len(colors)],
            label=label,
            zorder=2,
        )
    ax.plot(
        [r['peak_abs_u'] for r in front],
        [r['rms_e1'] for r in front],
        '-o',
        ms=5,
        color='tab:red',
        label=f'Pareto front ({len(front)})',
        zorder=3,
        drawstyle='steps-post',
    )
    if highlight is not None and highlight.get('rms_e1') is not None:
        ax.scatter(
            [highlight['peak_abs_u']],
            [highlight['rms_e1']],
            marker='*',
            s=160,
            color='tab:blue',
            label=str(highlight.get('label', 'base')),
            zorder=4,
        )
    values = [r['rms_e1'] for r in runs]
    if values and min(values) > 0 and max(values) / min(values) > 30:
        ax.set_yscale('log')
    ax.set_xlabel('peak |u| [N m]')
    ax.set_ylabel('rms e_1 in the metric window [rad]')
    ax.set_title(
        '\n'.join(textwrap.fill(line, 110, break_on_hyphens=False) for line in title.splitlines()),
        fontsize=8,
    )
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format='png', dpi=DPI, metadata=_PNG_METADATA)
    return path
