"""
One sweep, end to end: every point over a base configuration; CSV, Pareto plot and summary.

:func:`run_sweep` builds the configurations of the points (:mod:`hyst_lab.studies.points`),
runs them and the base configuration on the batch engine (:mod:`hyst_lab.studies.engine`),
and writes ``sweep.csv``, the Pareto plot and ``summary.txt`` (:mod:`hyst_lab.studies.results`).
The plot is drawn by the function passed as ``plot`` (``hyst sweep`` passes
:func:`hyst_lab.analysis.study_figures.plot_pareto`; the studies do not import the analysis).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
import os
from pathlib import Path
from typing import Any

from hyst_lab.offline.params import RunConfig
from hyst_lab.studies.engine import evaluate, Metrics, progress_bar, warm_up
from hyst_lab.studies.points import build_configs, Point
from hyst_lab.studies.results import (
    feasible,
    fmt_optional,
    make_rows,
    param_columns,
    pareto_rows,
    pareto_table,
    robustness_table,
    Row,
    write_csv,
)

# Draws the Pareto plot: (the bounded runs, the front, path, title, highlighted point) -> path.
ParetoPlot = Callable[[Sequence[Row], Sequence[Row], Path, str, Mapping[str, Any] | None], Path]


@dataclass
class SweepResult:
    """What :func:`run_sweep` produced."""

    rows: list[Row]
    base_metrics: Metrics
    csv_path: Path | None
    plot_path: Path | None
    summary: str
    wall_s: float


def run_sweep(
    base: RunConfig,
    points: Sequence[Point],
    *,
    t_end_s: float | None = None,
    out_dir: Path | None = None,
    scheduler: str | None = None,
    chunk_size: int | None = None,
    progress: bool = False,
    kind: str = 'grid',
    description: str = '',
    configs: Sequence[RunConfig] | None = None,
    peak_torque_limit: float | None = None,
    plot: ParetoPlot | None = None,
) -> SweepResult:
    """
    Run every point over ``base``; write ``sweep.csv``, ``summary.txt`` (and ``pareto.png``).

    The files go into ``out_dir`` (none without it), the plot only with ``plot``. The base
    configuration itself is run as well (not a row): the plot marks it and the summary
    compares with it.
    :param kind: ``'grid'`` (the summary lists the Pareto front) or ``'samples'`` (the
        summary is the robustness table).
    :param description: the first line of the summary (what was swept, how).
    :param configs: ``build_configs(base, points)`` if already built (validated).
    :param peak_torque_limit: if given, the robustness table counts the runs within it.
    :param plot: draws ``pareto.png`` (:func:`hyst_lab.analysis.study_figures.plot_pareto`).
    """
    import time

    t_end = base.experiment.t_end_s if t_end_s is None else t_end_s
    cfgs = list(configs) if configs is not None else build_configs(base, points)
    if len(cfgs) != len(points):
        raise ValueError(f'{len(points)} points but {len(cfgs)} configurations')
    compile_s = warm_up() if scheduler is None else None
    start = time.perf_counter()
    with progress_bar(len(cfgs) + 1, 'hyst sweep', progress) as tick:
        metrics = evaluate(
            [*cfgs, base], t_end, chunk_size=chunk_size, scheduler=scheduler, progress=tick
        )
    wall = time.perf_counter() - start
    base_metrics = metrics.pop()
    rows = make_rows(points, metrics)
    cols = [c for c, _ in param_columns(points)]
    lines = [description] if description else []
    where = f'Dask scheduler {scheduler}' if scheduler else f'local, {os.cpu_count()} cores'
    lines.append(
        f'{len(rows)} runs + the base configuration, {t_end:g} s each, window '
        f'{list(base.experiment.window_s)} s; {wall:.1f} s wall ({where}; '
        f'{(len(rows) + 1) * t_end / wall:.0f} simulated s per wall s; '
        + (
            f'kernel compile or cache load {compile_s:.1f} s before, not included)'
            if compile_s is not None
            else 'worker start-up and compile included)'
        )
    )
    lines.append(
        f'base ({base.source}): rms e_1 {fmt_optional(base_metrics["rms_e1"])} rad, '
        f'peak |u| {fmt_optional(base_metrics["peak_abs_u"])} N m, bounded '
        f'{base_metrics["bounded"]}'
    )
    if base_metrics['rms_e1'] is None:
        lines.append(
            f'note: the metric window {list(base.experiment.window_s)} s is not '
            f'reached in {t_end:g} s: rms e_1 is undefined'
        )
    if kind == 'samples':
        lines.append('')
        lines.append(
            robustness_table(rows, 'robustness over the random plant draws:', peak_torque_limit)
        )
    else:
        bounded = sum(1 for r in rows if r['bounded'])
        lines.append(f'bounded: {bounded} / {len(rows)}')
        lines.append('')
        lines.append('Pareto front, rms e_1 against peak |u| (bounded runs):')
        lines.append(pareto_table(rows, cols))
    csv_path = plot_path = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        csv_path = write_csv(out_dir / 'sweep.csv', rows)
        if plot is not None:
            shown = [r for r in rows if feasible(r)]
            hidden = len(rows) - len(shown)
            title = (description or f'{len(rows)} runs over {base.source}') + (
                f' ({hidden} run(s) unbounded or without a window, not shown)' if hidden else ''
            )
            highlight = dict(base_metrics, label='base configuration')
            plot_path = plot(shown, pareto_rows(rows), out_dir / 'pareto.png', title, highlight)
        lines.append('')
        lines.append(f'csv: {csv_path}')
        if plot_path is not None:
            lines.append(f'plot: {plot_path}')
    summary = '\n'.join(lines)
    if out_dir is not None:
        (out_dir / 'summary.txt').write_text(summary + '\n', encoding='utf-8')
    return SweepResult(rows, base_metrics, csv_path, plot_path, summary, wall)
