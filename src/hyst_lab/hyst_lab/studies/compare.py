"""
Control methods across plant scenarios, end to end: every method x scenario x seed.

:func:`run_compare` runs the runs of :func:`hyst_lab.studies.compare_setup.build_runs` (each
method's parameter file unchanged on every scenario; seed s: ``noise_seed`` s and plant draw
s, seed 0 the nominal plant) and writes ``runs.csv`` (one row per run), ``summary.csv``,
``summary.md`` and ``summary.txt`` (:mod:`hyst_lab.studies.compare_summary`) and the figures
of rms e_1 and of TV u per scenario (:data:`FIGURES`, drawn by the function passed as ``plot``,
:func:`hyst_lab.analysis.scenario_figures.plot_scenario_spread`; the studies do not import
the analysis).

Runs go through the compiled batch kernel in full mode
(:func:`hyst_lab.offline.fastsim.simulate_batch`), chunk by chunk, here or on a Dask cluster
(:func:`evaluate`); each run is reduced at once to the metrics of ``hyst sim --json`` (of the
true state; equal to :func:`~hyst_lab.offline.fastsim.simulate_batch_metrics`) plus the
effort metrics of :func:`effort_metrics`, so memory holds one chunk's signals only.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import math
import os
from pathlib import Path
import time
from typing import Any

import numpy as np

from hyst_lab.offline.metrics import metric_window, RunData
from hyst_lab.offline.params import RunConfig
from hyst_lab.studies.compare_setup import (
    build_runs,
    CompareRun,
    DRAW_PARAMS,
    DRAW_SPREAD,
    MethodSetup,
    Scenario,
)
from hyst_lab.studies.compare_summary import (
    GroupSummary,
    markdown_tables,
    summarise,
    summary_rows,
    text_table,
)
from hyst_lab.studies.engine import (
    check_t_end,
    chunk_bounds,
    dask_client,
    default_chunk_size,
    Metrics,
    Progress,
    progress_bar,
    run_metrics,
    warm_up,
)
from hyst_lab.studies.refs import plain
from hyst_lab.studies.results import write_csv
from hyst_node_common.paramspec import ConfigError

# Draws a figure: (run rows, methods, scenarios, path, title, metric, axis label) -> path.
SpreadPlot = Callable[
    [Sequence[dict[str, Any]], Sequence[str], Sequence[str], Path, str, str, str], Path
]
# The figures written: file, metric, axis label, what the title calls it.
FIGURES = (
    ('rms_e1.png', 'rms_e1', 'rms e_1 [rad]', 'rms e_1'),
    ('tv_u.png', 'tv_u', 'TV u [N m]', 'total variation of u'),
)


def effort_metrics(run: RunData, window_s: tuple[float, float]) -> Metrics:
    """
    Return the effort metrics of a run over the samples of the metric window ``window_s``.

    ``rms_u`` = sqrt(mean u_k^2), ``tv_u`` = sum |u_k+1 - u_k| (total variation, the samples
    of the window), ``tv_v`` the same of the command v; None if the window holds no sample.
    """
    t = run.time_s
    mask = (t >= window_s[0]) & (t <= window_s[1])
    u, v = run.u[mask], run.v[mask]
    if not u.size:
        return {'rms_u': None, 'tv_u': None, 'tv_v': None}

    def finite(x: float) -> float | None:
        return x if math.isfinite(x) else None

    return {
        'rms_u': finite(float(np.sqrt(np.mean(u * u)))),
        'tv_u': finite(float(np.sum(np.abs(np.diff(u))))),
        'tv_v': finite(float(np.sum(np.abs(np.diff(v))))),
    }


def run_chunk(
    cfgs: Sequence[RunConfig], t_end_s: float, workers: int | None = None
) -> list[Metrics]:
    """
    Return the metrics of one chunk (one full-mode batch call; also a Dask task).

    Each entry is :func:`hyst_lab.studies.engine.run_metrics` of the run (``hyst sim --json``
    and ``note``) with :func:`effort_metrics` over its window.
    """
    from hyst_lab.offline.fastsim import simulate_batch

    out = []
    for cfg, run in zip(cfgs, simulate_batch(list(cfgs), t_end_s, workers)):
        m = run_metrics(cfg, run, t_end_s)
        m.update(effort_metrics(run, metric_window(cfg.experiment.window_s, t_end_s)))
        out.append(m)
    return out


def evaluate(
    cfgs: Sequence[RunConfig],
    t_end_s: float,
    *,
    chunk_size: int | None = None,
    scheduler: str | Any | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
) -> list[Metrics]:
    """
    Return :func:`run_chunk` of every configuration, in order, here or on a Dask cluster.

    As :func:`hyst_lab.studies.engine.evaluate` (same chunking, scheduler and progress), with
    the full-mode chunk of this module. ``workers``: threads of a local batch (default: all
    cores). Locally a chunk is 8 runs per thread, at least 16: a run of 20 s holds about 3 MB
    of signals until it is reduced, so a chunk takes some 50 MB on two cores.
    """
    check_t_end(t_end_s)
    if not cfgs:
        return []
    if scheduler is None:
        size = chunk_size or max(8 * (workers or os.cpu_count() or 1), 16)
        out: list[Metrics] = []
        for start, stop in chunk_bounds(len(cfgs), size):
            out.extend(run_chunk(cfgs[start:stop], t_end_s, workers))
            if progress is not None:
                progress(stop - start)
        return out
    if isinstance(scheduler, str):
        with dask_client(scheduler) as client:
            return evaluate(
                cfgs, t_end_s, chunk_size=chunk_size, scheduler=client, progress=progress
            )
    import distributed

    dd: Any = distributed  # its API is only partly typed
    client = scheduler
    slots = sum(client.nthreads().values()) or 1
    bounds = chunk_bounds(len(cfgs), chunk_size or default_chunk_size(len(cfgs), slots))
    futures = [client.submit(run_chunk, list(cfgs[a:b]), t_end_s, pure=False) for a, b in bounds]
    sizes = {f.key: b - a for f, (a, b) in zip(futures, bounds)}
    for fut in dd.as_completed(futures, loop=client.loop):
        if progress is not None:
            progress(sizes[fut.key])
    results: list[list[Metrics]] = client.gather(futures)
    return [m for chunk in results for m in chunk]


# Columns of a run's row after method, scenario, seed and the drawn parameters.
METRIC_COLUMNS = (
    'rms_e1',
    'max_abs_e1',
    'iae_e1',
    'rms_u',
    'tv_u',
    'tv_v',
    'peak_abs_v',
    'peak_abs_u',
    'theta_hat_max',
    'bounded',
    'completed',
    'samples',
)


def run_rows(runs: Sequence[CompareRun], metrics: Sequence[Metrics]) -> list[dict[str, Any]]:
    """Return one CSV row per run: method, scenario, seed, the plant drawn, the metrics, note."""
    if len(runs) != len(metrics):
        raise ValueError(f'{len(runs)} runs but {len(metrics)} results')
    rows = []
    for run, m in zip(runs, metrics):
        row: dict[str, Any] = {'method': run.method, 'scenario': run.scenario, 'seed': run.seed}
        row.update(
            {ref.column: plain(v) for ref, v in run.point.items() if ref.name != 'noise_seed'}
        )
        row.update({k: m.get(k) for k in METRIC_COLUMNS})
        row['note'] = m.get('note', '')
        rows.append(row)
    return rows


@dataclass
class CompareResult:
    """What :func:`run_compare` produced."""

    rows: list[dict[str, Any]]
    groups: list[GroupSummary]
    header: dict[str, Any]
    summary: str
    wall_s: float
    paths: dict[str, Path]

    def as_json(self) -> dict[str, Any]:
        """Return the header and the summary per scenario and method (``--json``)."""
        return {
            **self.header,
            'wall_s': self.wall_s,
            'summary': [g.as_dict() for g in self.groups],
        }


def common_experiment(setups: Sequence[MethodSetup]) -> RunConfig:
    """
    Return the configuration whose experiment every method shares (the first's).

    :raises ConfigError: if two methods' files give different run lengths, windows or bounds.
    """
    first = setups[0]
    for s in setups[1:]:
        if s.base.experiment != first.base.experiment:
            raise ConfigError(
                f'the /experiment sections differ: {first.label} ({first.source}) has '
                f'{first.base.experiment}, {s.label} ({s.source}) {s.base.experiment}'
            )
    return first.base


def run_compare(
    setups: Sequence[MethodSetup],
    scenarios: Sequence[Scenario],
    seeds: int,
    *,
    t_end_s: float | None = None,
    spread: float = DRAW_SPREAD,
    out_dir: Path | None = None,
    scheduler: str | None = None,
    chunk_size: int | None = None,
    workers: int | None = None,
    progress: bool = False,
    description: str = '',
    peak_torque_limit: float | None = None,
    plot: SpreadPlot | None = None,
) -> CompareResult:
    """
    Run every method on every scenario for seeds 0 .. ``seeds - 1``; summarise; write files.

    The files go into ``out_dir`` (none without it), the figure only with ``plot``.
    :param t_end_s: run length (default: the methods' common experiment length).
    :param spread: relative half-width of the plant draws (seeds >= 1).
    :param description: the first line of the summary (the command line).
    :param peak_torque_limit: if given, count the bounded runs whose peak |u| stays within it.
    :raises ConfigError: for bad input, named, before any run starts.
    """
    if not setups or not scenarios:
        raise ConfigError('nothing to compare: no methods or no scenarios')
    if peak_torque_limit is not None and not (
        math.isfinite(peak_torque_limit) and peak_torque_limit > 0.0
    ):
        raise ConfigError(f'--peak-torque-limit must be positive, got {peak_torque_limit}')
    exp = common_experiment(setups).experiment
    t_end = check_t_end(exp.t_end_s if t_end_s is None else t_end_s)
    runs = build_runs(setups, scenarios, seeds, spread)
    compile_s = warm_up() if scheduler is None else None
    start = time.perf_counter()
    with progress_bar(len(runs), 'hyst compare', progress) as tick:
        metrics = evaluate(
            [r.cfg for r in runs],
            t_end,
            chunk_size=chunk_size,
            scheduler=scheduler,
            workers=workers,
            progress=tick,
        )
    wall = time.perf_counter() - start
    rows = run_rows(runs, metrics)
    groups = summarise(rows, peak_torque_limit)
    window = list(metric_window(exp.window_s, t_end))
    header: dict[str, Any] = {
        'command': description,
        'methods': {s.label: s.source for s in setups},
        'scenarios': {s.name: str(s.path) for s in scenarios},
        'seeds': seeds,
        'runs': len(rows),
        't_end_s': t_end,
        'window_s': window,
        'draw': {'params': list(DRAW_PARAMS), 'spread': spread},
        'peak_torque_limit': peak_torque_limit,
    }
    where = f'Dask scheduler {scheduler}' if scheduler else f'local, {os.cpu_count()} cores'
    lines = [description] if description else []
    lines += [
        f'{len(rows)} runs: {len(setups)} methods x {len(scenarios)} scenarios x {seeds} seeds, '
        f'{t_end:g} s each, window {window} s; {wall:.1f} s wall ({where}; '
        f'{len(rows) * t_end / wall:.0f} simulated s per wall s'
        + (
            f'; kernel compile or cache load {compile_s:.1f} s before, not included)'
            if compile_s is not None
            else '; worker start-up and compile included)'
        ),
        'methods: ' + ', '.join(f'{s.label} ({s.source})' for s in setups),
        f'seed 0: the nominal plant; seed s >= 1: {", ".join(DRAW_PARAMS)} each uniform in '
        f'x0 (1 +- {spread:g}) (draw s); noise_seed = s',
        'statistics over the bounded runs; intervals: percentile bootstrap, 95 %, of the seeds'
        + (
            f'; in limit: bounded with peak |u| <= {peak_torque_limit:g} N m'
            if peak_torque_limit is not None
            else ''
        ),
    ]
    if window[0] > window[1]:
        lines.append(
            f'note: the metric window {list(exp.window_s)} s is not reached in {t_end:g} s: '
            'rms e_1, max |e_1|, rms u and TV u are undefined'
        )
    lines += ['', text_table(groups)]
    paths: dict[str, Path] = {}
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        paths['runs'] = write_csv(out_dir / 'runs.csv', rows)
        paths['summary_csv'] = write_csv(out_dir / 'summary.csv', summary_rows(groups))
        md = out_dir / 'summary.md'
        md.write_text(
            '\n'.join(f'    {line}' for line in lines[:-2]) + '\n\n' + markdown_tables(groups),
            encoding='utf-8',
        )
        paths['summary_md'] = md
        if plot is not None:
            methods = [s.label for s in setups]
            for name, metric, label, what in FIGURES:
                title = (
                    f'{what} in the window {window} s over {seeds} seeds (seed 0 nominal, plant '
                    f'draws +-{100 * spread:g} %; diamond: seed 0), each method with its file '
                    'on every scenario'
                )
                paths[f'figure_{metric}'] = plot(
                    rows,
                    methods,
                    [s.name for s in scenarios],
                    out_dir / name,
                    title,
                    metric,
                    label,
                )
        lines.append('')
        lines += [f'{k}: {p}' for k, p in paths.items()]
    summary = '\n'.join(lines)
    if out_dir is not None:
        paths['summary_txt'] = out_dir / 'summary.txt'
        paths['summary_txt'].write_text(summary + '\n', encoding='utf-8')
    return CompareResult(rows, groups, header, summary, wall, paths)
