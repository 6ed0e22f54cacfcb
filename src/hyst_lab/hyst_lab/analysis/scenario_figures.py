"""
The figure of a method-by-scenario comparison (``hyst compare``): one panel per scenario.

Each panel shows, per method, the distribution of a metric over the seeds as a box (median,
quartiles, whiskers to the extremes) with every seed's value as a dot on it, seed 0 (the
nominal plant) as a diamond. The style (DPI, PNG metadata) is that of
:mod:`hyst_lab.analysis.figures`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import math
from pathlib import Path
import textwrap
from typing import Any

import numpy as np

from hyst_lab.analysis.figures import _new_figure, _save

COLORS = ('tab:blue', 'tab:orange', 'tab:green', 'tab:purple', 'tab:red', 'tab:brown')


def _values(rows: Sequence[Mapping[str, Any]], metric: str) -> tuple[list[float], float | None]:
    """Return the bounded rows' values of ``metric`` and that of seed 0 (None if absent)."""
    ok = [r for r in rows if r.get('bounded') and r.get(metric) is not None]
    seed0 = [float(r[metric]) for r in ok if r.get('seed') == 0]
    return [float(r[metric]) for r in ok], (seed0[0] if seed0 else None)


def plot_scenario_spread(
    rows: Sequence[Mapping[str, Any]],
    methods: Sequence[str],
    scenarios: Sequence[str],
    path: Path,
    title: str = '',
    metric: str = 'rms_e1',
    label: str = 'rms e_1 [rad]',
) -> Path:
    """
    Draw the distribution of ``metric`` over the seeds, per method, one panel per scenario.

    :param rows: one per run, with ``method``, ``scenario``, ``seed``, ``bounded`` and
        ``metric`` (:func:`hyst_lab.studies.compare.run_rows`); unbounded runs are left out
        (each panel's title counts them).
    :param methods: the methods, in the order of the boxes.
    :param scenarios: the scenarios, in the order of the panels (three per row).
    :param title: the figure title (wrapped at 120 characters).
    """
    ncols = min(3, max(len(scenarios), 1))
    nrows = max(1, math.ceil(len(scenarios) / ncols))
    fig = _new_figure((3.6 * ncols, 2.7 * nrows + 0.5))
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax, scenario in zip(axes, scenarios):
        data, nominal, hidden = [], [], 0
        for method in methods:
            group = [r for r in rows if r['scenario'] == scenario and r['method'] == method]
            values, seed0 = _values(group, metric)
            hidden += len(group) - len(values)
            data.append(values)
            nominal.append(seed0)
        positions = list(range(1, len(methods) + 1))
        shown = [(p, d) for p, d in zip(positions, data) if d]
        if shown:
            box = ax.boxplot(
                [d for _, d in shown],
                positions=[p for p, _ in shown],
                whis=(0, 100),
                widths=0.55,
                patch_artist=True,
                medianprops={'color': 'black', 'lw': 1.2},
            )
            for patch, (p, _) in zip(box['boxes'], shown):
                patch.set_facecolor(COLORS[(p - 1) % len(COLORS)])
                patch.set_alpha(0.35)
        for p, d, s0 in zip(positions, data, nominal):
            if d:
                offsets = np.linspace(-0.16, 0.16, len(d)) if len(d) > 1 else np.zeros(1)
                ax.scatter(p + offsets, d, s=7, color=COLORS[(p - 1) % len(COLORS)], zorder=3)
            if s0 is not None:
                ax.scatter([p], [s0], marker='D', s=22, color='black', zorder=4)
        values = [v for d in data for v in d]
        if values and min(values) > 0 and max(values) / min(values) > 10:
            ax.set_yscale('log')
        ax.set_xticks(positions, list(methods))
        ax.set_xlim(0.4, len(methods) + 0.6)
        ax.set_title(
            scenario + (f' ({hidden} unbounded, not shown)' if hidden else ''), fontsize=9
        )
        ax.tick_params(labelsize=8)
        ax.grid(True, axis='y', color='0.85', lw=0.7)
    for ax in axes[: len(scenarios) : ncols]:
        ax.set_ylabel(label, fontsize=8)
    for ax in axes[len(scenarios) :]:
        ax.set_visible(False)
    if title:
        fig.suptitle(textwrap.fill(title, 120, break_on_hyphens=False), fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _save(fig, path)
    return path
