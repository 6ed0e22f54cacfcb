"""
The points of a study: grids, random plant draws and search bounds, and their configurations.

A sweep takes one base configuration (a parameter file over ``config/paper.yaml``) and a set of
*points*, each a mapping from parameters of ``/plant`` or ``/controller`` (named as
:mod:`hyst_lab.studies.refs` says) to values:

- a grid (:func:`parse_grid`), ``'gains_k=[5,5]:[20,20]:4,adaptation_rho=0.1:1:3'``: each axis
  is ``NAME=LO:HI:N`` (N values from LO to HI, ``numpy.linspace``; vectors element-wise) or
  ``NAME=A|B|C`` (a list of YAML values) or ``NAME=VALUE`` (one value); the points are the
  Cartesian product of the axes, the last axis varying fastest (``gains_k_1=5:20:4,
  gains_k_2=5:20:4`` is a 4 x 4 grid);
- random plant draws (:func:`sample_points`) for a robustness study: each varied parameter is
  drawn uniformly in ``value * [1 - spread, 1 + spread]`` around the base configuration.

A tuning searches the box of :func:`parse_bounds` (``NAME=LO:HI`` per controller parameter).
:func:`build_configs` turns points into validated run configurations.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import itertools
import math
from typing import Any, cast

import numpy as np

from adaptive_ctrl.methods import aliases
from hyst_lab.offline.params import run_config_from_sections, RunConfig
from hyst_lab.studies.refs import (
    as_numbers,
    base_value,
    param_at,
    ParamRef,
    plain,
    prefixed,
    resolve_param,
    split_top_level,
    yaml_value,
)
from hyst_node_common.paramspec import ConfigError, ParamValue

# The plant parameters varied by default in a robustness study (--samples).
DEFAULT_SAMPLE_PARAMS = (
    'hysteresis_m',
    'hysteresis_gamma',
    'hysteresis_c',
    'inertia_kg_m2',
    'disturbance_amplitude',
)

Point = dict[ParamRef, ParamValue]


@dataclass(frozen=True)
class Axis:
    """One grid axis: a parameter and its values (validated against the schema)."""

    param: ParamRef
    values: tuple[ParamValue, ...]


def _grid_value(text: str, where: str) -> object:
    value = yaml_value(text, where)
    if value is None:
        raise ConfigError(f'{where}: empty value')
    return value


def _numbers(value: object, where: str) -> tuple[float, ...] | float:
    numbers = as_numbers(value)
    if numbers is None:
        raise ConfigError(f'{where}: {value!r} is not a number or a list of numbers')
    return numbers


def _linspace(
    param: ParamRef, lo_text: str, hi_text: str, n_text: str, where: str
) -> list[object]:
    kind = param.kind
    if kind not in ('double', 'int', 'double_array'):
        raise ConfigError(
            f'{where}: {param.qualified} is a {kind} parameter; a range '
            'LO:HI:N needs a number (use A|B|C for a list)'
        )
    lo = _numbers(_grid_value(lo_text, where), where)
    hi = _numbers(_grid_value(hi_text, where), where)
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
    param = param_at(name, where)
    method_aliases = aliases()
    alternatives = [
        method_aliases.get(a.strip(), a) if param.name == 'method' else a
        for a in split_top_level(spec, '|')
    ]
    colon = split_top_level(spec, ':')
    raw: list[object]
    if len(alternatives) > 1:
        raw = [_grid_value(a, where) for a in alternatives]
    elif len(colon) == 3:
        raw = _linspace(param, colon[0], colon[1], colon[2], where)
    elif len(colon) == 1:
        raw = [_grid_value(alternatives[0], where)]
    else:
        raise ConfigError(f'{where}: a range is LO:HI:N (three parts), got {len(colon)}')
    with prefixed(where):
        values = tuple(param.check(v) for v in raw)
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


@dataclass(frozen=True)
class Bound:
    """Search range of one controller parameter: ``lo`` and ``hi`` per element of an array."""

    param: ParamRef
    lo: tuple[float, ...]
    hi: tuple[float, ...]

    @property
    def array(self) -> bool:
        """Return True for a parameter of kind double_array: its elements are searched together."""
        return self.param.kind == 'double_array'

    @property
    def size(self) -> int:
        """Return the number of decision variables."""
        return len(self.lo)

    def text(self) -> str:
        """Return the bound as ``NAME=LO:HI``."""
        if self.array:
            return f'{self.param.label}={list(self.lo)}:{list(self.hi)}'.replace(' ', '')
        return f'{self.param.label}={self.lo[0]}:{self.hi[0]}'


def _bound_end(text: str, where: str) -> tuple[float, ...] | float:
    numbers = as_numbers(yaml_value(text, where))
    if numbers is None:
        raise ConfigError(f'{where}: {text!r} is not a number or a list of numbers')
    return numbers


def parse_bounds(specs: str | Sequence[str], base: RunConfig) -> list[Bound]:
    """
    Return the bounds of ``'gains_k=[2,2]:[40,40],adaptation_beta=0.5:10'``.

    Only ``/controller`` parameters of type double or double array can be tuned; an array
    bound may be given by numbers (the same for every element) or by lists of the array's
    length. :raises ConfigError: naming the bad bound.
    """
    texts = [specs] if isinstance(specs, str) else list(specs)
    out: list[Bound] = []
    for text in texts:
        for part in split_top_level(text, ','):
            where = f'bound {part.strip()!r}'
            name, sep, spec = part.partition('=')
            ends = split_top_level(spec, ':')
            if not sep or not name.strip() or len(ends) != 2:
                raise ConfigError(f'{where}: expected NAME=LO:HI, e.g. gains_k=[2,2]:[40,40]')
            ref = param_at(name, where)
            if ref.section != '/controller':
                raise ConfigError(
                    f'{where}: {ref.qualified} is a plant parameter; hyst tune '
                    'searches controller parameters'
                )
            if ref.kind not in ('double', 'double_array'):
                raise ConfigError(
                    f'{where}: {ref.qualified} is a {ref.kind} parameter; '
                    'only double (array) parameters can be tuned'
                )
            if any(b.param.overlaps(ref) for b in out):
                raise ConfigError(f'{where}: {ref.qualified} given twice')
            lo, hi = (_bound_end(e, where) for e in ends)
            array = ref.kind == 'double_array'
            if array:
                current = base_value(base, ref)
                assert isinstance(current, tuple)
                n = len(current)
                lo_t = lo if isinstance(lo, tuple) else (lo,) * n
                hi_t = hi if isinstance(hi, tuple) else (hi,) * n
                if len(lo_t) != n or len(hi_t) != n:
                    raise ConfigError(
                        f'{where}: {ref.qualified} has {n} elements in the '
                        f'configuration; LO and HI need {n} too'
                    )
            else:
                if isinstance(lo, tuple) or isinstance(hi, tuple):
                    raise ConfigError(
                        f'{where}: {ref.qualified} is a scalar; LO and HI must be numbers'
                    )
                lo_t, hi_t = (lo,), (hi,)
            for a, b in zip(lo_t, hi_t):
                if not a < b:
                    raise ConfigError(f'{where}: need LO < HI, got {a} and {b}')
            with prefixed(where):
                for end in (lo_t, hi_t):
                    ref.check(list(end) if array else end[0])
                base_value(base, ref)  # an element beyond the array's length
            out.append(Bound(ref, lo_t, hi_t))
    if not out:
        raise ConfigError('--bounds: no parameters')
    return out


def base_sections(base: RunConfig) -> dict[str, dict[str, Any]]:
    """Return the base configuration as plain sections ``{'/plant': {name: value}, ...}``."""
    return {k: dict(v['ros__parameters']) for k, v in base.to_params().items()}


def describe_point(point: Mapping[ParamRef, ParamValue]) -> str:
    """Return ``name=value, ...`` for messages."""
    return ', '.join(f'{r.column}={plain(v)}' for r, v in point.items())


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
                    run_sections[ref.section][ref.name] = plain(value)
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
