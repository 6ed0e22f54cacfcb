"""
Many closed-loop runs at once: parameter grids and random plant draws, the batch engine, CSV.

A sweep takes one base configuration (a parameter file over ``config/paper.yaml``) and a set of
*points*, each a mapping from parameters of ``/plant`` or ``/controller`` to values:

- a grid (:func:`parse_grid`), ``'gains_k=[5,5]:[20,20]:4,adaptation_rho=0.1:1:3'``: each axis
  is ``NAME=LO:HI:N`` (N values from LO to HI, ``numpy.linspace``; vectors element-wise) or
  ``NAME=A|B|C`` (a list of YAML values) or ``NAME=VALUE`` (one value); the points are the
  Cartesian product of the axes, the last axis varying fastest;
- random plant draws (:func:`sample_points`) for a robustness study: each varied parameter is
  drawn uniformly in ``value * [1 - spread, 1 + spread]`` around the base configuration.

A name maps to its section through the schemas (:data:`hyst_sim.config.PLANT_PARAMS`,
:data:`adaptive_ctrl.config.CONTROLLER_PARAMS`); ``/plant.NAME`` or ``/controller.NAME`` picks
a section explicitly, and ``NAME_i`` is element i (1-based) of an array (``gains_k_2`` is k_2,
so ``gains_k_1=5:20:4,gains_k_2=5:20:4`` is a 4 x 4 grid). ``hysteresis_gamma`` is in both
sections: unqualified it is the plant's (the real hysteresis; the controller keeps its known
value unless ``/controller.hysteresis_gamma`` is swept as well).

:func:`evaluate` runs configurations in chunks, each chunk one call of the compiled batch
kernel (:func:`hyst_lab.offline.fastsim.simulate_batch_metrics`:
:func:`~hyst_lab.offline.fastsim.simulate_batch` keeping only what the metrics need, parallel
over the cores), either here or on a Dask distributed cluster (one chunk per task), and
returns the metrics of ``hyst sim --json`` for every run, in order. Each run's numbers do not
depend on the chunking nor on where the chunk ran. :func:`make_rows` and :func:`write_csv` give
one CSV row per run; :func:`pareto_front`, :func:`plot_pareto` and :func:`robustness_table`
summarise them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
import dataclasses
from dataclasses import dataclass
import itertools
import json
import math
import os
from pathlib import Path
import re
from typing import Any, cast

import numpy as np

from adaptive_ctrl.config import CONTROLLER_PARAMS
from hyst_lab.offline.metrics import compute_metrics, RunData
from hyst_lab.offline.params import run_config_from_sections, RunConfig
from hyst_node_common.paramspec import ConfigError, ParamSpec, ParamValue
from hyst_sim.config import PLANT_PARAMS

SECTIONS: dict[str, tuple[ParamSpec, ...]] = {
    '/plant': PLANT_PARAMS,
    '/controller': CONTROLLER_PARAMS,
}
# Names in both schemas that mean the same physical quantity: unqualified, the plant's.
PREFERRED_SECTION = {'hysteresis_gamma': '/plant'}
# The plant parameters varied by default in a robustness study (--samples).
DEFAULT_SAMPLE_PARAMS = (
    'hysteresis_m',
    'hysteresis_gamma',
    'hysteresis_c',
    'inertia_kg_m2',
    'disturbance_amplitude',
)
METHOD_ALIASES = {'cf': 'command_filter'}
# How long to wait for a Dask scheduler to answer, and for it to have a worker.
DASK_CONNECT_TIMEOUT_S = 20.0
DASK_WORKER_TIMEOUT_S = 60.0
SWEEPABLE_KINDS = ('double', 'int', 'double_array', 'bool', 'string')

Metrics = dict[str, Any]
Row = dict[str, Any]
Progress = Callable[[int], None]


@dataclass(frozen=True)
class ParamRef:
    """
    One parameter of the ``/plant`` or ``/controller`` section, or one element of an array.

    ``element`` (0-based) selects one element of a double array, written ``NAME_i``
    (1-based, as the paper's k_1, k_2): ``gains_k_2`` is k_2.
    """

    section: str
    spec: ParamSpec
    element: int | None = None

    @property
    def name(self) -> str:
        """Return the parameter name in the file (the array's, for an element)."""
        return self.spec.name

    @property
    def label(self) -> str:
        """Return ``NAME`` or, for an element, ``NAME_i``."""
        return self.name if self.element is None else f'{self.name}_{self.element + 1}'

    @property
    def kind(self) -> str:
        """Return the value type (``double`` for an array element)."""
        return self.spec.kind if self.element is None else 'double'

    @property
    def qualified(self) -> str:
        """Return ``/section.label``."""
        return f'{self.section}.{self.label}'

    @property
    def column(self) -> str:
        """Return the CSV column name: the bare label unless it needs its section."""
        if resolve_param(self.label, strict=False) == self:
            return self.label
        return f'{self.section[1:]}.{self.label}'

    def check(self, value: object) -> ParamValue:
        """Return ``value`` validated against the schema, or raise ConfigError naming it."""
        if self.element is None:
            return self.spec.check(value, self.section)
        element_spec = dataclasses.replace(self.spec, name=self.label, kind='double', min_length=0)
        return element_spec.check(value, self.section)

    def overlaps(self, other: ParamRef) -> bool:
        """Return True if both refer to the same value (an array and one of its elements)."""
        return (self.section, self.name) == (other.section, other.name) and (
            self.element is None or other.element is None or self.element == other.element
        )


def _lookup(name: str, section: str | None) -> list[ParamRef]:
    found = [
        ParamRef(sec, spec)
        for sec, specs in SECTIONS.items()
        for spec in specs
        if spec.name == name and (section is None or sec == section)
    ]
    if found:
        return found
    match = re.fullmatch(r'(.+)_([0-9]+)', name)
    if match and int(match.group(2)) >= 1:
        return [
            ParamRef(sec, spec, int(match.group(2)) - 1)
            for sec, specs in SECTIONS.items()
            for spec in specs
            if spec.name == match.group(1)
            and spec.kind == 'double_array'
            and (section is None or sec == section)
        ]
    return []


def resolve_param(text: str, *, strict: bool = True) -> ParamRef | None:
    """
    Return the parameter named ``text`` (``NAME``, ``/plant.NAME``, ``controller.NAME``).

    ``NAME_i`` names element i (1-based) of a double array, e.g. ``gains_k_1``.
    :raises ConfigError: naming ``text`` if it is unknown, ambiguous or not sweepable (only if
        ``strict``; otherwise return None).
    """
    name = text.strip()
    section: str | None = None
    for sec in SECTIONS:
        for prefix in (sec + '.', sec[1:] + '.'):
            if name.startswith(prefix):
                section, name = sec, name[len(prefix) :]
    found = _lookup(name, section)
    if len(found) > 1:
        preferred = PREFERRED_SECTION.get(found[0].name)
        found = [r for r in found if r.section == preferred]
        if not found:
            if not strict:
                return None
            raise ConfigError(
                f'parameter {text!r} is in both /plant and /controller: write '
                f'/plant.{name} or /controller.{name}'
            )
    if not found:
        if not strict:
            return None
        import difflib

        known = sorted({s.name for specs in SECTIONS.values() for s in specs})
        close = difflib.get_close_matches(name, known, n=3)
        hint = f'; did you mean {" or ".join(close)}?' if close else ''
        raise ConfigError(
            f'unknown parameter {text!r}: not a /plant or /controller parameter '
            f'(`hyst params` lists them){hint}'
        )
    ref = found[0]
    if ref.kind not in SWEEPABLE_KINDS or (ref.kind == 'string' and ref.spec.choices is None):
        if not strict:
            return None
        raise ConfigError(f'parameter {ref.qualified} ({ref.kind}) cannot be swept')
    return ref


@dataclass(frozen=True)
class Axis:
    """One grid axis: a parameter and its values (validated against the schema)."""

    param: ParamRef
    values: tuple[ParamValue, ...]


Point = dict[ParamRef, ParamValue]


def split_top_level(text: str, sep: str) -> list[str]:
    """Split ``text`` at ``sep`` outside brackets (``[5,5]`` stays whole)."""
    parts, depth, current = [], 0, ''
    for ch in text:
        if ch in '[(':
            depth += 1
        elif ch in '])':
            depth -= 1
        if ch == sep and depth == 0:
            parts.append(current)
            current = ''
        else:
            current += ch
    parts.append(current)
    return parts


def _yaml_value(text: str, where: str) -> object:
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise ConfigError(f'{where}: {text!r} is not a YAML value') from None
    if value is None:
        raise ConfigError(f'{where}: empty value')
    return floatish(value)


def floatish(value: object) -> object:
    """Return YAML strings that are numbers to Python (``1e-3``: YAML 1.1 reads a string)."""
    if isinstance(value, list):
        return [floatish(v) for v in value]
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def _numbers(value: object, where: str) -> tuple[float, ...] | float:
    if isinstance(value, list):
        if not value or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
        ):
            raise ConfigError(f'{where}: {value!r} is not a number or a list of numbers')
        return tuple(float(v) for v in value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f'{where}: {value!r} is not a number or a list of numbers')
    return float(value)


def _linspace(
    param: ParamRef, lo_text: str, hi_text: str, n_text: str, where: str
) -> list[object]:
    kind = param.kind
    if kind not in ('double', 'int', 'double_array'):
        raise ConfigError(
            f'{where}: {param.qualified} is a {kind} parameter; a range '
            'LO:HI:N needs a number (use A|B|C for a list)'
        )
    lo = _numbers(_yaml_value(lo_text, where), where)
    hi = _numbers(_yaml_value(hi_text, where), where)
    try:
        n = int(n_text.strip())
    except ValueError:
        raise ConfigError(
            f'{where}: the number of values N = {n_text.strip()!r} is not an integer'
        ) from None
    if n < 1:
        raise ConfigError(f'{where}: the number of values N = {n} must be at least 1')
    if isinstance(lo, tuple) != isinstance(hi, tuple):
        raise ConfigError(f'{where}: LO and HI must both be numbers or both be lists')
    if isinstance(lo, tuple) and isinstance(hi, tuple):
        if kind != 'double_array':
            raise ConfigError(f'{where}: {param.qualified} is a scalar; LO and HI must be numbers')
        if len(lo) != len(hi):
            raise ConfigError(f'{where}: LO has {len(lo)} elements and HI {len(hi)}')
        grid = np.linspace(np.array(lo), np.array(hi), n)
        return [[float(x) for x in row] for row in grid]
    assert isinstance(lo, float) and isinstance(hi, float)
    if kind == 'double_array':
        raise ConfigError(
            f'{where}: {param.qualified} is an array; LO and HI must be lists '
            'such as [5,5]:[20,20]:4'
        )
    values = [float(x) for x in np.linspace(lo, hi, n)]
    if kind == 'int':
        if any(v != round(v) for v in values):
            raise ConfigError(
                f'{where}: {param.qualified} takes integers; {lo}:{hi}:{n} gives fractions'
            )
        return [int(round(v)) for v in values]
    return list(values)


def parse_axis(text: str) -> Axis:
    """
    Return the axis of ``NAME=LO:HI:N``, ``NAME=A|B|C`` or ``NAME=VALUE``.

    :raises ConfigError: naming the axis and what is wrong with it.
    """
    name, sep, spec = text.partition('=')
    where = f'grid axis {text.strip()!r}'
    if not sep or not name.strip() or not spec.strip():
        raise ConfigError(f'{where}: expected NAME=LO:HI:N, NAME=A|B|C or NAME=VALUE')
    try:
        param = resolve_param(name)
    except ConfigError as exc:
        raise ConfigError(f'{where}: {exc}') from None
    assert param is not None
    alternatives = [
        METHOD_ALIASES.get(a.strip(), a) if param.name == 'method' else a
        for a in split_top_level(spec, '|')
    ]
    colon = split_top_level(spec, ':')
    raw: list[object]
    if len(alternatives) > 1:
        raw = [_yaml_value(a, where) for a in alternatives]
    elif len(colon) == 3:
        raw = _linspace(param, colon[0], colon[1], colon[2], where)
    elif len(colon) == 1:
        raw = [_yaml_value(alternatives[0], where)]
    else:
        raise ConfigError(f'{where}: a range is LO:HI:N (three parts), got {len(colon)}')
    try:
        values = tuple(param.check(v) for v in raw)
    except ConfigError as exc:
        raise ConfigError(f'{where}: {exc}') from None
    if len(set(values)) != len(values):
        raise ConfigError(f'{where}: repeated values')
    return Axis(param, values)


def parse_grid(specs: str | Sequence[str]) -> list[Axis]:
    """
    Return the axes of one or more grid specs (axes separated by commas outside brackets).

    :raises ConfigError: for a bad axis or a parameter given twice.
    """
    texts = [specs] if isinstance(specs, str) else list(specs)
    axes: list[Axis] = []
    for text in texts:
        for part in split_top_level(text, ','):
            if not part.strip():
                raise ConfigError(f'grid {text!r}: empty axis')
            axis = parse_axis(part)
            for a in axes:
                if a.param.overlaps(axis.param):
                    raise ConfigError(
                        f'grid: parameter {axis.param.qualified} given twice'
                        + ('' if a.param == axis.param else f' (as {a.param.qualified})')
                    )
            axes.append(axis)
    if not axes:
        raise ConfigError('grid: no axes')
    return axes


def grid_points(axes: Sequence[Axis]) -> list[Point]:
    """Return the Cartesian product of the axes (the last axis varies fastest)."""
    return [
        dict(zip((a.param for a in axes), combo))
        for combo in itertools.product(*(a.values for a in axes))
    ]


def base_value(base: RunConfig, param: ParamRef) -> ParamValue:
    """Return the value of ``param`` in the base configuration."""
    section = base.plant if param.section == '/plant' else base.controller
    value: ParamValue = getattr(section, param.name)
    if param.element is None:
        return value
    assert isinstance(value, tuple)
    if param.element >= len(value):
        raise ConfigError(
            f'parameter {param.qualified}: {param.section}.{param.name} has {len(value)} elements'
        )
    element: float = value[param.element]  # type: ignore[assignment]
    return element


def sample_points(
    base: RunConfig,
    n: int,
    seed: int,
    spread: float = 0.2,
    names: Sequence[str] = DEFAULT_SAMPLE_PARAMS,
) -> list[Point]:
    """
    Return ``n`` random draws of the parameters ``names`` around their ``base`` values.

    Each value is ``x0 * (1 + d)``, ``d`` uniform in ``[-spread, spread]``
    (``numpy.random.default_rng(seed)``, one row of draws per sample, in the order of
    ``names``); array parameters are drawn element-wise.
    :raises ConfigError: for a bad count, spread or parameter.
    """
    if n < 1:
        raise ConfigError(f'--samples must be at least 1, got {n}')
    if not (math.isfinite(spread) and 0.0 <= spread < 1.0):
        raise ConfigError(f'--spread must be in [0, 1), got {spread}')
    refs: list[ParamRef] = []
    for name in names:
        ref = resolve_param(name)
        assert ref is not None
        if ref.kind not in ('double', 'double_array'):
            raise ConfigError(
                f'parameter {ref.qualified} ({ref.kind}) cannot be drawn '
                'at random; only double parameters'
            )
        if any(ref.overlaps(r) for r in refs):
            raise ConfigError(f'parameter {ref.qualified} given twice')
        refs.append(ref)
    sizes = [len(v) if isinstance(v := base_value(base, r), tuple) else 1 for r in refs]
    rng = np.random.default_rng(seed)
    draws = rng.uniform(-spread, spread, size=(n, sum(sizes)))
    points: list[Point] = []
    for row in draws:
        point: Point = {}
        j = 0
        for ref, size in zip(refs, sizes):
            x0 = base_value(base, ref)
            if isinstance(x0, tuple):
                xs = cast('tuple[float, ...]', x0)
                point[ref] = tuple(x * (1.0 + float(d)) for x, d in zip(xs, row[j : j + size]))
            else:
                assert isinstance(x0, float)
                point[ref] = x0 * (1.0 + float(row[j]))
            j += size
        points.append(point)
    return points


def base_sections(base: RunConfig) -> dict[str, dict[str, Any]]:
    """Return the base configuration as plain sections ``{'/plant': {name: value}, ...}``."""
    return {k: dict(v['ros__parameters']) for k, v in base.to_params().items()}


def describe_point(point: Mapping[ParamRef, ParamValue]) -> str:
    """Return ``name=value, ...`` for messages."""
    return ', '.join(f'{r.column}={_plain(v)}' for r, v in point.items())


def build_configs(
    base: RunConfig, points: Sequence[Mapping[ParamRef, ParamValue]]
) -> list[RunConfig]:
    """
    Return one validated configuration per point (the base with the point's values).

    :raises ConfigError: naming the run and its values if one is invalid.
    """
    sections = base_sections(base)
    out = []
    for i, point in enumerate(points):
        run_sections = {k: dict(v) for k, v in sections.items()}
        try:
            for ref, value in point.items():
                if ref.element is None:
                    run_sections[ref.section][ref.name] = _plain(value)
                    continue
                array = list(run_sections[ref.section][ref.name])
                if ref.element >= len(array):
                    raise ConfigError(
                        f'parameter {ref.qualified}: {ref.section}.{ref.name} '
                        f'has {len(array)} elements'
                    )
                array[ref.element] = value
                run_sections[ref.section][ref.name] = array
            out.append(run_config_from_sections(run_sections, base.source))
        except ConfigError as exc:
            raise ConfigError(f'run {i} ({describe_point(point)}): {exc}') from None
    return out


# ---------------------------------------------------------------------------------------------
# The batch engine


def _run_batch(cfgs: Sequence[RunConfig], t_end_s: float) -> list[RunData]:
    """Run the configurations with the compiled batch kernel (the reference loop if absent)."""
    try:
        from hyst_lab.offline.fastsim import simulate_batch
    except ImportError:  # pragma: no cover - the kernel is part of the package
        from hyst_lab.offline.simulate import simulate

        return [simulate(cfg, t_end_s) for cfg in cfgs]
    return list(simulate_batch(list(cfgs), t_end_s))


def warm_up() -> float:
    """Compile or load the batch kernel here; return the seconds it took (0 without it)."""
    try:
        from hyst_lab.offline.fastsim import warm_up as kernel_warm_up
    except ImportError:  # pragma: no cover - the kernel is part of the package
        return 0.0
    return float(kernel_warm_up())


def run_metrics(cfg: RunConfig, run: RunData, t_end_s: float) -> Metrics:
    """Return the metrics of ``hyst sim --json`` for one run (with ``note`` if it stopped)."""
    metrics = compute_metrics(run, cfg.experiment.window_s, cfg.experiment.signal_bound, t_end_s)
    metrics['note'] = run.note
    return metrics


def run_chunk(cfgs: Sequence[RunConfig], t_end_s: float) -> list[Metrics]:
    """
    Return the metrics of one chunk, run as one batch call (also a Dask task on a worker).

    Uses :func:`hyst_lab.offline.fastsim.simulate_batch_metrics` (the batch kernel keeping only
    what the metrics need, so long runs of big chunks fit in memory); each entry equals
    :func:`run_metrics` of the member's single run.
    """
    try:
        from hyst_lab.offline.fastsim import simulate_batch_metrics
    except ImportError:  # pragma: no cover - the kernel is part of the package
        return [
            run_metrics(cfg, run, t_end_s) for cfg, run in zip(cfgs, _run_batch(cfgs, t_end_s))
        ]
    out = simulate_batch_metrics(list(cfgs), t_end_s)
    for m in out:
        m.setdefault('note', '')
    return out


def chunk_bounds(n: int, chunk_size: int) -> list[tuple[int, int]]:
    """Return ``[(start, stop), ...]`` covering ``range(n)`` in chunks of ``chunk_size``."""
    if chunk_size < 1:
        raise ConfigError(f'chunk size must be at least 1, got {chunk_size}')
    return [(i, min(i + chunk_size, n)) for i in range(0, n, chunk_size)]


def default_chunk_size(n_runs: int, n_slots: int) -> int:
    """Return a chunk size giving each of ``n_slots`` parallel slots several chunks."""
    return max(1, min(64, math.ceil(n_runs / (4 * max(n_slots, 1)))))


def evaluate(
    cfgs: Sequence[RunConfig],
    t_end_s: float,
    *,
    chunk_size: int | None = None,
    scheduler: str | Any | None = None,
    progress: Progress | None = None,
) -> list[Metrics]:
    """
    Return the metrics of every configuration, in order.

    :param t_end_s: run length of every run.
    :param chunk_size: runs per batch call (default: from the number of cores or workers).
    :param scheduler: address of a Dask distributed scheduler, or a client of one
        (:func:`dask_client`); None runs here, all cores.
    :param progress: called with the number of runs finished since its last call.
    """
    if not (math.isfinite(t_end_s) and t_end_s > 0.0):
        raise ConfigError(f'--t-end must be a finite positive number of seconds, got {t_end_s}')
    if not cfgs:
        return []
    if scheduler is not None:
        return _evaluate_dask(cfgs, t_end_s, scheduler, chunk_size, progress)
    size = chunk_size or max(8 * (os.cpu_count() or 1), 16)
    out: list[Metrics] = []
    for start, stop in chunk_bounds(len(cfgs), size):
        out.extend(run_chunk(cfgs[start:stop], t_end_s))
        if progress is not None:
            progress(stop - start)
    return out


@contextmanager
def dask_client(address: str) -> Iterator[Any]:
    """
    Yield a ``distributed.Client`` of the scheduler at ``address`` with a worker; close it.

    Pass it as ``scheduler`` to :func:`evaluate` to reuse one connection for many calls.
    :raises ConfigError: if the scheduler does not answer or has no worker.
    """
    import distributed

    dd: Any = distributed  # its API is only partly typed
    try:
        client = dd.Client(address, timeout=f'{DASK_CONNECT_TIMEOUT_S}s', set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f'cannot connect to the Dask scheduler {address}: {exc}') from None
    with client:
        try:
            client.wait_for_workers(1, timeout=DASK_WORKER_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f'the Dask scheduler {address} has no workers: {exc}') from None
        yield client


def _evaluate_dask(
    cfgs: Sequence[RunConfig],
    t_end_s: float,
    scheduler: Any,
    chunk_size: int | None,
    progress: Progress | None,
) -> list[Metrics]:
    """Run the chunks as tasks on a Dask cluster (address or client); gather them in order."""
    if isinstance(scheduler, str):
        with dask_client(scheduler) as client:
            return _evaluate_dask(cfgs, t_end_s, client, chunk_size, progress)
    import distributed

    dd: Any = distributed
    client = scheduler
    slots = sum(client.nthreads().values()) or 1
    size = chunk_size or default_chunk_size(len(cfgs), slots)
    bounds = chunk_bounds(len(cfgs), size)
    futures = [client.submit(run_chunk, list(cfgs[a:b]), t_end_s, pure=False) for a, b in bounds]
    sizes = {f.key: b - a for f, (a, b) in zip(futures, bounds)}
    for fut in dd.as_completed(futures, loop=client.loop):
        if progress is not None:
            progress(sizes[fut.key])
    results: list[list[Metrics]] = client.gather(futures)
    return [m for chunk in results for m in chunk]


# ---------------------------------------------------------------------------------------------
# Rows, CSV


def _plain(value: object) -> Any:
    """Return tuples as lists (YAML and JSON friendly), everything else unchanged."""
    return list(value) if isinstance(value, tuple) else value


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


# ---------------------------------------------------------------------------------------------
# Pareto front, plot, robustness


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


def plot_pareto(
    rows: Sequence[Row], path: Path, *, title: str = '', highlight: Mapping[str, Any] | None = None
) -> Path:
    """
    Draw rms e_1 (window) against peak |u| for every bounded run, the Pareto front marked.

    :param highlight: an optional extra point (e.g. the base configuration) with keys
        ``peak_abs_u``, ``rms_e1`` and ``label``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig: Figure = Figure(figsize=(7.0, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ok = [r for r in rows if feasible(r)]
    front = pareto_rows(rows)
    methods = sorted({str(r.get('method')) for r in ok})
    colors = ['0.55', 'tab:green', 'tab:purple', 'tab:orange']
    for j, method in enumerate(methods):
        group = [r for r in ok if str(r.get('method')) == method] if len(methods) > 1 else ok
        label = (
            f'{method} runs ({len(group)})' if len(methods) > 1 else f'bounded runs ({len(ok)})'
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
    values = [r['rms_e1'] for r in ok]
    if values and min(values) > 0 and max(values) / min(values) > 30:
        ax.set_yscale('log')
    ax.set_xlabel('peak |u| [N m]')
    ax.set_ylabel('rms e_1 in the metric window [rad]')
    unbounded = len(rows) - len(ok)
    text = title + (
        f' ({unbounded} run(s) unbounded or without a window, not shown)' if unbounded else ''
    )
    import textwrap

    ax.set_title(
        '\n'.join(textwrap.fill(line, 110, break_on_hyphens=False) for line in text.splitlines()),
        fontsize=8,
    )
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format='png', dpi=120, metadata={'Software': None})
    return path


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


def _fmt(x: float) -> str:
    return 'n/a' if not math.isfinite(x) else f'{x:.6g}'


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
            + [_fmt(v) for v in (st.mean, st.std, st.minimum, st.maximum, st.p95)]
        )
    lines.extend(_format_table(table))
    return '\n'.join(lines)


def pareto_table(rows: Sequence[Row], param_cols: Sequence[str]) -> str:
    """Return the Pareto-front runs as a table: run, swept parameters, rms e_1, peak |u|."""
    table = [['run', *param_cols, 'rms e_1 [rad]', 'peak |u| [N m]']]
    for r in pareto_rows(rows):
        table.append(
            [str(r['run'])]
            + [_fmt(r[c]) if isinstance(r[c], float) else str(r[c]) for c in param_cols]
            + [_fmt(r['rms_e1']), _fmt(r['peak_abs_u'])]
        )
    return '\n'.join(_format_table(table))


def _format_table(table: Sequence[Sequence[str]]) -> list[str]:
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    out = [
        '  '.join(
            c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths))
        ).rstrip()
        for row in table
    ]
    out.insert(1, '  '.join('-' * w for w in widths))
    return out


@contextmanager
def progress_bar(total: int, desc: str, enabled: bool = True) -> Iterator[Progress]:
    """Yield a progress callback drawing a tqdm bar on stderr (a no-op if not ``enabled``)."""
    if not enabled:
        yield lambda n: None
        return
    import sys

    from tqdm import tqdm

    bar = tqdm(
        total=total, desc=desc, unit='run', file=sys.stderr, dynamic_ncols=True, mininterval=0.5
    )
    try:
        yield lambda n: bar.update(n)
    finally:
        bar.close()


# ---------------------------------------------------------------------------------------------
# One sweep, end to end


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
) -> SweepResult:
    """
    Run every point over ``base``, write ``sweep.csv``, ``pareto.png`` and ``summary.txt``.

    The base configuration itself is run as well (not a row): the plot marks it and the
    summary compares with it.
    :param kind: ``'grid'`` (the summary lists the Pareto front) or ``'samples'`` (the
        summary is the robustness table).
    :param description: the first line of the summary (what was swept, how).
    :param configs: ``build_configs(base, points)`` if already built (validated).
    :param peak_torque_limit: if given, the robustness table counts the runs within it.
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
        f'base ({base.source}): rms e_1 {_fmt_opt(base_metrics["rms_e1"])} rad, '
        f'peak |u| {_fmt_opt(base_metrics["peak_abs_u"])} N m, bounded '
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
        plot_path = plot_pareto(
            rows,
            out_dir / 'pareto.png',
            title=description or f'{len(rows)} runs over {base.source}',
            highlight=dict(base_metrics, label='base configuration'),
        )
        lines.append('')
        lines.append(f'csv: {csv_path}')
        lines.append(f'plot: {plot_path}')
    summary = '\n'.join(lines)
    if out_dir is not None:
        (out_dir / 'summary.txt').write_text(summary + '\n', encoding='utf-8')
    return SweepResult(rows, base_metrics, csv_path, plot_path, summary, wall)


def _fmt_opt(x: float | None) -> str:
    return 'n/a' if x is None else f'{x:.6g}'
