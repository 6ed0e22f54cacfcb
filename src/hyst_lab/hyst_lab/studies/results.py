"""
The results of a study: one row per run, the CSV, the Pareto front and the summary tables.

:func:`make_rows` and :func:`write_csv` give one CSV row per run (the swept parameters, every
metric of ``hyst sim --json``, ``note``); :func:`pareto_front` and :func:`pareto_rows` find the
runs not dominated in rms e_1 and peak |u|; :func:`robustness_table` and :func:`pareto_table`
summarise them as text (:func:`format_table`, which ``hyst sim`` and ``hyst tune`` print with
too). The Pareto plot is :func:`hyst_lab.analysis.study_figures.plot_pareto`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from hyst_lab.studies.engine import Metrics
from hyst_lab.studies.refs import ParamRef
from hyst_node_common.paramspec import ParamValue

Row = dict[str, Any]


def param_columns(points: Sequence[Mapping[ParamRef, ParamValue]]) -> list[tuple[str, Any]]:
    """Return ``(column, (ref, element or None))`` in order; arrays get ``NAME_1..NAME_n``."""
    cols: list[tuple[str, Any]] = []
    seen: set[ParamRef] = set()
    for point in points:
        for ref, value in point.items():
            if ref in seen:
                continue
            seen.add(ref)
            if isinstance(value, tuple) and ref.kind == 'double_array':
                cols.extend((f'{ref.column}_{j + 1}', (ref, j)) for j in range(len(value)))
            else:
                cols.append((ref.column, (ref, None)))
    return cols


def make_rows(
    points: Sequence[Mapping[ParamRef, ParamValue]], metrics: Sequence[Metrics]
) -> list[Row]:
    """
    Return one row per run: ``run`` (index), the swept parameters, every metric, ``note``.

    Array parameters are expanded to one column per element (``gains_k_1``, ``gains_k_2``).
    """
    if len(points) != len(metrics):
        raise ValueError(f'{len(points)} points but {len(metrics)} results')
    cols = param_columns(points)
    rows = []
    for i, (point, m) in enumerate(zip(points, metrics)):
        row: Row = {'run': i}
        for col, (ref, j) in cols:
            value = point.get(ref)
            row[col] = value[j] if j is not None and isinstance(value, tuple) else value
        row.update({k: v for k, v in m.items() if k != 'note'})
        row['note'] = m.get('note', '')
        rows.append(row)
    return rows


def _cell(value: object) -> str:
    if value is None:
        return ''
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return json.dumps(list(value))
    return str(value)


def write_csv(path: Path, rows: Sequence[Row]) -> Path:
    """Write the rows (columns of the first row) to ``path``; floats round-trip exactly."""
    import csv

    path.parent.mkdir(parents=True, exist_ok=True)
    columns = list(rows[0]) if rows else ['run']
    with open(path, 'w', newline='', encoding='utf-8') as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(c)) for c in columns])
    return path


def pareto_front(x: Sequence[float | None], y: Sequence[float | None]) -> list[int]:
    """
    Return the indices of the points not dominated when minimising both ``x`` and ``y``.

    A point is dominated if another is no worse in both and better in one; equal points are
    all kept. Points with a None or non-finite coordinate are ignored. Sorted by ``x``.
    """
    pts = [
        (float(a), float(b), i)
        for i, (a, b) in enumerate(zip(x, y))
        if a is not None and b is not None and math.isfinite(a) and math.isfinite(b)
    ]
    pts.sort()
    front: list[int] = []
    best_y = math.inf
    last: tuple[float, float] | None = None
    for a, b, i in pts:
        if b < best_y or (a, b) == last:
            front.append(i)
            best_y, last = b, (a, b)
    return front


def feasible(row: Mapping[str, Any]) -> bool:
    """Return True for a bounded run with both plotted metrics defined."""
    return (
        bool(row.get('bounded'))
        and row.get('rms_e1') is not None
        and row.get('peak_abs_u') is not None
    )


def pareto_rows(rows: Sequence[Row]) -> list[Row]:
    """Return the rows on the front of rms e_1 against peak |u| (bounded runs only)."""
    ok = [r for r in rows if feasible(r)]
    front = pareto_front([r['peak_abs_u'] for r in ok], [r['rms_e1'] for r in ok])
    return [ok[i] for i in front]


@dataclass(frozen=True)
class Stats:
    """Summary statistics of one metric over the bounded runs."""

    n: int
    mean: float
    std: float
    minimum: float
    maximum: float
    p95: float

    @classmethod
    def of(cls, values: Sequence[float]) -> Stats:
        """Return the statistics (std with ddof = 1; NaN where undefined)."""
        a = np.asarray(values, dtype=float)
        if a.size == 0:
            return cls(0, math.nan, math.nan, math.nan, math.nan, math.nan)
        std = float(np.std(a, ddof=1)) if a.size > 1 else math.nan
        return cls(
            int(a.size),
            float(np.mean(a)),
            std,
            float(np.min(a)),
            float(np.max(a)),
            float(np.percentile(a, 95)),
        )


def robustness_stats(rows: Sequence[Row]) -> dict[str, Any]:
    """Return the bounded fraction and the statistics of rms e_1 and peak |u| (bounded runs)."""
    ok = [r for r in rows if feasible(r)]
    return {
        'runs': len(rows),
        'bounded': sum(1 for r in rows if r.get('bounded')),
        'bounded_fraction': (
            sum(1 for r in rows if r.get('bounded')) / len(rows) if rows else math.nan
        ),
        'rms_e1': Stats.of([r['rms_e1'] for r in ok]),
        'peak_abs_u': Stats.of([r['peak_abs_u'] for r in ok]),
    }


def fmt_number(x: float) -> str:
    """Return ``x`` to six significant digits, ``n/a`` if it is not finite."""
    return 'n/a' if not math.isfinite(x) else f'{x:.6g}'


def fmt_optional(x: Any) -> str:
    """Return ``x`` to six significant digits, ``n/a`` for None (a metric left undefined)."""
    return 'n/a' if x is None else f'{x:.6g}'


def robustness_table(
    rows: Sequence[Row], heading: str = '', peak_torque_limit: float | None = None
) -> str:
    """
    Return the robustness table: bounded fraction; rms e_1 and peak |u| statistics.

    With ``peak_torque_limit``, also the fraction of bounded runs within that peak |u|.
    """
    s = robustness_stats(rows)
    lines = [heading] if heading else []
    lines.append(
        f'bounded: {s["bounded"]} / {s["runs"]} runs ({100.0 * s["bounded_fraction"]:.1f} %)'
    )
    if peak_torque_limit is not None:
        within = sum(1 for r in rows if feasible(r) and r['peak_abs_u'] <= peak_torque_limit)
        lines.append(
            f'bounded and peak |u| <= {peak_torque_limit:g} N m: {within} / '
            f'{len(rows)} runs ({100.0 * within / max(len(rows), 1):.1f} %)'
        )
    table = [['metric (bounded runs)', 'n', 'mean', 'std', 'min', 'max', 'p95']]
    for key, label in (('rms_e1', 'rms e_1 [rad]'), ('peak_abs_u', 'peak |u| [N m]')):
        st: Stats = s[key]
        table.append(
            [label, str(st.n)]
            + [fmt_number(v) for v in (st.mean, st.std, st.minimum, st.maximum, st.p95)]
        )
    lines.append(format_table(table, numbers_right=True))
    return '\n'.join(lines)


def pareto_table(rows: Sequence[Row], param_cols: Sequence[str]) -> str:
    """Return the Pareto-front runs as a table: run, swept parameters, rms e_1, peak |u|."""
    table = [['run', *param_cols, 'rms e_1 [rad]', 'peak |u| [N m]']]
    for r in pareto_rows(rows):
        table.append(
            [str(r['run'])]
            + [fmt_number(r[c]) if isinstance(r[c], float) else str(r[c]) for c in param_cols]
            + [fmt_number(r['rms_e1']), fmt_number(r['peak_abs_u'])]
        )
    return format_table(table, numbers_right=True)


def format_table(table: Sequence[Sequence[str]], *, numbers_right: bool = False) -> str:
    """
    Return ``table`` (a header row, then the rows) as aligned text, a rule under the header.

    Columns are two spaces apart and left-aligned; with ``numbers_right`` every column but
    the first is right-aligned. Trailing spaces are stripped.
    """
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    out = [
        '  '.join(
            c.rjust(w) if i and numbers_right else c.ljust(w)
            for i, (c, w) in enumerate(zip(row, widths))
        ).rstrip()
        for row in table
    ]
    out.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(out)
