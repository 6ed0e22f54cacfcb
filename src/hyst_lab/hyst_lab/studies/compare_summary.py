"""
The summary of a method-by-scenario comparison: robust statistics with bootstrap intervals.

Per method and scenario, over the seeds (bounded runs with the metric defined): median, 95th
percentile (``numpy.percentile``, linear) and worst (largest) value of each metric of
:data:`SUMMARY_METRICS`, the median and the p95 each with a percentile-bootstrap 95 % interval
(:func:`bootstrap_ci`: :data:`BOOTSTRAP_RESAMPLES` resamples of the seeds with replacement,
``numpy.random.default_rng(BOOTSTRAP_SEED)``, so the same rows give the same intervals);
the fraction of runs bounded (and, given a limit, of runs bounded with peak |u| within it);
and ``wins``, the seeds on which the method had the lowest rms e_1 of all methods (the seeds
are paired: the same plant and noise for every method).
Tables: :func:`markdown_tables`, :func:`text_table`; CSV rows: :func:`summary_rows`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from hyst_lab.studies.results import format_table

FloatArray = npt.NDArray[np.float64]
Row = dict[str, Any]

SUMMARY_METRICS: tuple[tuple[str, str], ...] = (
    ('rms_e1', 'rms e_1 [rad]'),
    ('max_abs_e1', 'max |e_1| [rad]'),
    ('rms_u', 'rms u [N m]'),
    ('tv_u', 'TV u [N m]'),
    ('peak_abs_u', 'peak |u| [N m]'),
)
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
CI_LEVEL = 0.95
NAN = math.nan


def median(a: FloatArray, axis: int | None = None) -> Any:
    """Return the middle value, along ``axis`` if given."""
    return np.median(a, axis=axis)


def p95(a: FloatArray, axis: int | None = None) -> Any:
    """Return the 95th percentile (linear interpolation, along ``axis``)."""
    return np.percentile(a, 95.0, axis=axis)


def bootstrap_ci(
    values: Sequence[float],
    stat: Callable[[FloatArray, int | None], Any],
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    level: float = CI_LEVEL,
) -> tuple[float, float]:
    """
    Return the percentile-bootstrap interval of ``stat`` of ``values`` at ``level``.

    ``resamples`` samples of ``len(values)`` values drawn with replacement
    (``default_rng(seed)``); the interval is the ``(1 - level) / 2`` and ``(1 + level) / 2``
    quantiles of ``stat`` over them. NaN for no values; the value itself for one.
    """
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return NAN, NAN
    if a.size == 1:
        return float(a[0]), float(a[0])
    idx = np.random.default_rng(seed).integers(0, a.size, size=(resamples, a.size))
    stats = np.asarray(stat(a[idx], 1), dtype=float)
    lo, hi = np.quantile(stats, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return float(lo), float(hi)


@dataclass(frozen=True)
class Spread:
    """The distribution of one metric over the seeds: median, p95 (with intervals), worst."""

    n: int
    median: float
    median_ci: tuple[float, float]
    p95: float
    p95_ci: tuple[float, float]
    worst: float

    @classmethod
    def of(cls, values: Sequence[float]) -> Spread:
        """Return the statistics of ``values`` (NaN where there are none)."""
        a = np.asarray(values, dtype=float)
        if a.size == 0:
            return cls(0, NAN, (NAN, NAN), NAN, (NAN, NAN), NAN)
        return cls(
            int(a.size),
            float(median(a)),
            bootstrap_ci(a.tolist(), median),
            float(p95(a)),
            bootstrap_ci(a.tolist(), p95),
            float(np.max(a)),
        )

    def as_dict(self) -> dict[str, Any]:
        """Return the statistics for JSON (NaN as None)."""

        def j(x: float) -> float | None:
            return None if math.isnan(x) else x

        return {
            'n': self.n,
            'median': j(self.median),
            'median_ci': [j(self.median_ci[0]), j(self.median_ci[1])],
            'p95': j(self.p95),
            'p95_ci': [j(self.p95_ci[0]), j(self.p95_ci[1])],
            'worst': j(self.worst),
        }


@dataclass(frozen=True)
class GroupSummary:
    """One method on one scenario over the seeds."""

    method: str
    scenario: str
    runs: int
    bounded: int
    wins: int
    metrics: Mapping[str, Spread]
    within_limit: int | None = None

    @property
    def bounded_fraction(self) -> float:
        """Return the fraction of runs bounded."""
        return self.bounded / self.runs if self.runs else NAN

    def as_dict(self) -> dict[str, Any]:
        """Return the group for JSON."""
        return {
            'method': self.method,
            'scenario': self.scenario,
            'runs': self.runs,
            'bounded': self.bounded,
            'bounded_fraction': self.bounded_fraction,
            'wins': self.wins,
            'within_limit': self.within_limit,
            'metrics': {k: s.as_dict() for k, s in self.metrics.items()},
        }


def _ordered(rows: Sequence[Row], key: str) -> list[str]:
    seen: list[str] = []
    for r in rows:
        if r[key] not in seen:
            seen.append(r[key])
    return seen


def wins(rows: Sequence[Row]) -> dict[tuple[str, str], int]:
    """
    Return ``(scenario, method) -> seeds won``: lowest rms e_1 among the methods (ties all).

    Only bounded runs with rms e_1 defined compete.
    """
    best: dict[tuple[str, int], float] = {}
    for r in rows:
        if r.get('bounded') and r.get('rms_e1') is not None:
            key = (r['scenario'], r['seed'])
            best[key] = min(best.get(key, math.inf), float(r['rms_e1']))
    out = {(r['scenario'], r['method']): 0 for r in rows}
    for r in rows:
        if r.get('bounded') and r.get('rms_e1') is not None:
            if float(r['rms_e1']) == best[(r['scenario'], r['seed'])]:
                out[(r['scenario'], r['method'])] += 1
    return out


def summarise(rows: Sequence[Row], peak_torque_limit: float | None = None) -> list[GroupSummary]:
    """
    Return one summary per scenario and method (in the rows' order: scenario first).

    With ``peak_torque_limit``, also count the bounded runs whose peak |u| stays within it.
    """
    won = wins(rows)
    out = []
    for scenario in _ordered(rows, 'scenario'):
        for method in _ordered(rows, 'method'):
            group = [r for r in rows if r['scenario'] == scenario and r['method'] == method]
            if not group:
                continue
            ok = [r for r in group if r.get('bounded')]
            metrics = {
                key: Spread.of([float(r[key]) for r in ok if r.get(key) is not None])
                for key, _ in SUMMARY_METRICS
            }
            within = (
                None
                if peak_torque_limit is None
                else sum(
                    1
                    for r in ok
                    if r.get('peak_abs_u') is not None and r['peak_abs_u'] <= peak_torque_limit
                )
            )
            out.append(
                GroupSummary(
                    method, scenario, len(group), len(ok), won[(scenario, method)], metrics, within
                )
            )
    return out


def summary_rows(groups: Sequence[GroupSummary]) -> list[Row]:
    """Return the summary as CSV rows: one per scenario and method, seven columns per metric."""
    out = []
    for g in groups:
        row: Row = {
            'scenario': g.scenario,
            'method': g.method,
            'runs': g.runs,
            'bounded': g.bounded,
            'wins': g.wins,
        }
        if g.within_limit is not None:
            row['within_limit'] = g.within_limit
        for key, _ in SUMMARY_METRICS:
            s = g.metrics[key]
            row.update(
                {
                    f'{key}_median': s.median,
                    f'{key}_median_lo': s.median_ci[0],
                    f'{key}_median_hi': s.median_ci[1],
                    f'{key}_p95': s.p95,
                    f'{key}_p95_lo': s.p95_ci[0],
                    f'{key}_p95_hi': s.p95_ci[1],
                    f'{key}_worst': s.worst,
                }
            )
        out.append(row)
    return out


def _with_ci(value: float, ci: tuple[float, float]) -> str:
    if math.isnan(value):
        return 'n/a'
    return f'{value:.3g} [{ci[0]:.3g}, {ci[1]:.3g}]'


def _g(value: float) -> str:
    return 'n/a' if math.isnan(value) else f'{value:.3g}'


def best_methods(groups: Sequence[GroupSummary], key: str = 'rms_e1') -> dict[str, str]:
    """Return scenario -> the method with the lowest median of ``key`` (all bounded)."""
    out: dict[str, str] = {}
    for scenario in _ordered([{'scenario': g.scenario} for g in groups], 'scenario'):
        cands = [
            g
            for g in groups
            if g.scenario == scenario
            and g.bounded == g.runs
            and not math.isnan(g.metrics[key].median)
        ]
        if cands:
            out[scenario] = min(cands, key=lambda g: g.metrics[key].median).method
    return out


def markdown_tables(groups: Sequence[GroupSummary]) -> str:
    """
    Return two markdown tables: tracking (rms and max e_1) and effort (rms u, TV u, peak |u|).

    Cells ``median [95 % interval]``; the best median rms e_1 of each scenario in bold. The
    effort table has a column ``within limit`` when the groups counted one.
    """
    best = best_methods(groups)
    limit = any(g.within_limit is not None for g in groups)
    track = [
        '| scenario | method | rms e_1 median [95 % CI] | rms e_1 p95 [95 % CI] | rms e_1 worst '
        '| max \\|e_1\\| median | max \\|e_1\\| worst | bounded | wins |',
        '| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |',
    ]
    effort = [
        '| scenario | method | rms u median [95 % CI] | TV u median [95 % CI] | TV u worst '
        '| peak \\|u\\| median | peak \\|u\\| p95 [95 % CI] | peak \\|u\\| worst |'
        + (' within limit |' if limit else ''),
        '| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |' + (' ---: |' if limit else ''),
    ]
    for g in groups:
        e, m = g.metrics['rms_e1'], g.metrics['max_abs_e1']
        rms = _with_ci(e.median, e.median_ci)
        if best.get(g.scenario) == g.method:
            rms = f'**{rms}**'
        track.append(
            f'| {g.scenario} | {g.method} | {rms} | {_with_ci(e.p95, e.p95_ci)} | {_g(e.worst)} '
            f'| {_g(m.median)} | {_g(m.worst)} | {g.bounded} / {g.runs} | {g.wins} |'
        )
        ru, tv, pk = g.metrics['rms_u'], g.metrics['tv_u'], g.metrics['peak_abs_u']
        effort.append(
            f'| {g.scenario} | {g.method} | {_with_ci(ru.median, ru.median_ci)} '
            f'| {_with_ci(tv.median, tv.median_ci)} | {_g(tv.worst)} | {_g(pk.median)} '
            f'| {_with_ci(pk.p95, pk.p95_ci)} | {_g(pk.worst)} |'
            + (f' {g.within_limit} / {g.runs} |' if limit else '')
        )
    return '\n'.join(track) + '\n\n' + '\n'.join(effort) + '\n'


def text_table(groups: Sequence[GroupSummary]) -> str:
    """Return the summary as aligned text (medians and p95 with intervals, worst values)."""
    limit = any(g.within_limit is not None for g in groups)
    table = [
        [
            'scenario',
            'method',
            'rms e_1 median [95% CI]',
            'rms e_1 p95',
            'worst',
            'rms u',
            'TV u',
            'peak |u| p95',
            'bounded',
            *(['in limit'] if limit else []),
            'wins',
        ]
    ]
    for g in groups:
        e = g.metrics['rms_e1']
        table.append(
            [
                g.scenario,
                g.method,
                _with_ci(e.median, e.median_ci),
                _g(e.p95),
                _g(e.worst),
                _g(g.metrics['rms_u'].median),
                _g(g.metrics['tv_u'].median),
                _g(g.metrics['peak_abs_u'].p95),
                f'{g.bounded}/{g.runs}',
                *([f'{g.within_limit}/{g.runs}'] if limit else []),
                str(g.wins),
            ]
        )
    return format_table(table, numbers_right=True)
