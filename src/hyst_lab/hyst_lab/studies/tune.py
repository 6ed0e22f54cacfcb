"""
Gain tuning: the lowest rms e_1 under a peak-torque limit, by differential evolution.

The paper chose its gains "by trial and error"; :func:`tune` searches them with
``scipy.optimize.differential_evolution(vectorized=True, updating='deferred')``, so that each
generation (the whole population) is one call of the batch engine
(:func:`hyst_lab.studies.engine.evaluate`: the compiled batch kernel over the cores, or a Dask
cluster). The search is deterministic for a seed: the optimiser's draws come from
``numpy.random.default_rng(seed)`` and every run is deterministic.

Objective of one candidate (to minimise), with ``rms`` the rms e_1 over the metric window and
``peak`` the peak |u| (the torque applied to the link) over the run:

- ``rms`` if the run is bounded and ``peak <= limit``;
- ``PENALTY + (peak - limit) / limit`` if it is bounded but over the limit;
- ``UNBOUNDED`` if it is not bounded, and ``INVALID`` if the gains make an invalid
  configuration (e.g. too stiff for the control rate).

Every feasible candidate is thus better than every infeasible one, and among infeasible ones
the smaller violation is better. The search stops after ``maxiter`` generations, or earlier
when every member is feasible and the spread (std) of their rms e_1 is within ``tol`` of the
mean (judged here: scipy's own test would call a population of penalties converged).
The starting gains (the configuration's, clipped to the bounds) are a member of the initial
population, so the result is never worse than them.
:func:`write_tuned_file` writes the winner as a ROS 2 parameter file over ``config/paper.yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
import math
from pathlib import Path
import textwrap
import time
from typing import Any

import numpy as np
import numpy.typing as npt

from adaptive_ctrl.methods import METHODS
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_lab.studies.engine import (
    check_t_end,
    dask_client,
    evaluate,
    Metrics,
    progress_bar,
    warm_up,
)
from hyst_lab.studies.points import Bound, build_configs, parse_bounds, Point
from hyst_lab.studies.refs import base_value, plain
from hyst_lab.studies.results import fmt_optional, format_table
from hyst_node_common.param_file import file_key, load_param_file
from hyst_node_common.paramspec import ConfigError

PENALTY = 1e6
UNBOUNDED = 1e9
INVALID = 2e9
DEFAULT_LIMIT_N_M = 30.0
# The default search space of each method (adaptive_ctrl.methods.Method.tune_bounds).
DEFAULT_BOUNDS = {m.name: m.tune_bounds for m in METHODS}
SIGNIFICANT_DIGITS = 6


def default_bounds(base: RunConfig) -> list[Bound]:
    """Return the default search space of the configuration's method (:data:`DEFAULT_BOUNDS`)."""
    method = base.controller.method
    if method not in DEFAULT_BOUNDS:
        raise ConfigError(f'no default tuning bounds for method {method!r}: give --bounds')
    return parse_bounds(DEFAULT_BOUNDS[method], base)


def objective(m: Mapping[str, Any], limit: float) -> float:
    """Return the value to minimise for one run's metrics (see the module docstring)."""
    rms, peak = m.get('rms_e1'), m.get('peak_abs_u')
    if not m.get('bounded') or rms is None or peak is None:
        return UNBOUNDED
    if peak > limit:
        return PENALTY + (float(peak) - limit) / limit
    return float(rms)


def feasible(m: Mapping[str, Any], limit: float) -> bool:
    """Return True if the run is bounded, has an rms e_1 and stays within the torque limit."""
    return objective(m, limit) < PENALTY


def _point(bounds: Sequence[Bound], x: Sequence[float]) -> Point:
    point: Point = {}
    j = 0
    for b in bounds:
        values = tuple(float(v) for v in x[j : j + b.size])
        point[b.param] = values if b.array else values[0]
        j += b.size
    return point


def _start_vector(base: RunConfig, bounds: Sequence[Bound]) -> tuple[list[float], bool]:
    """Return the configuration's values clipped to the bounds, and whether any was clipped."""
    x0: list[float] = []
    for b in bounds:
        value = base_value(base, b.param)
        if isinstance(value, tuple):
            x0.extend(float(v) for v in value)
        else:
            x0.append(float(value))
    lo = [v for b in bounds for v in b.lo]
    hi = [v for b in bounds for v in b.hi]
    clipped = [min(max(v, a), c) for v, a, c in zip(x0, lo, hi)]
    return clipped, clipped != x0


def _round(x: float, digits: int = SIGNIFICANT_DIGITS) -> float:
    if x == 0.0 or not math.isfinite(x):
        return x
    return round(x, digits - 1 - int(math.floor(math.log10(abs(x)))))


@dataclass
class TuneResult:
    """Outcome of :func:`tune`."""

    bounds: list[Bound]
    values: Point
    metrics: Metrics
    objective: float
    start_values: Point
    start_metrics: Metrics
    start_objective: float
    start_clipped: bool
    peak_torque_limit: float
    t_end_s: float
    seed: int
    maxiter: int
    popsize: int
    generations: int
    runs: int
    wall_s: float
    message: str
    history: list[float] = field(default_factory=list)
    params: dict[str, Any] = field(default_factory=dict)
    compile_s: float = 0.0

    @property
    def feasible(self) -> bool:
        """Return True if the winner is bounded and within the torque limit."""
        return self.objective < PENALTY

    def tuned_params(self) -> dict[str, Any]:
        """Return the winning values as /controller parameter-file entries (arrays whole)."""
        return dict(self.params)


def tune(
    base: RunConfig,
    bounds: Sequence[Bound] | None = None,
    *,
    peak_torque_limit: float = DEFAULT_LIMIT_N_M,
    maxiter: int = 60,
    popsize: int = 10,
    seed: int = 0,
    t_end_s: float | None = None,
    scheduler: str | None = None,
    tol: float = 0.01,
    progress: bool = False,
) -> TuneResult:
    """
    Search the controller parameters of ``bounds`` (default: the method's :data:`DEFAULT_BOUNDS`).

    :param peak_torque_limit: the largest allowed peak |u| [N m].
    :param maxiter: generations of differential evolution after the initial population.
    :param popsize: population size multiplier (population = popsize x number of variables).
    :param seed: seed of the optimiser's random generator.
    :param t_end_s: run length of every candidate (default: the experiment's).
    :param scheduler: Dask scheduler address for the runs (default: here, all cores).
    :param tol: relative convergence tolerance of differential evolution.
    :param progress: draw a progress bar (runs) on stderr.
    :raises ConfigError: for bad settings, or if the metric window is not reached.
    """
    from scipy.optimize import differential_evolution  # type: ignore[import-untyped]

    bounds = list(bounds) if bounds is not None else default_bounds(base)
    t_end = check_t_end(base.experiment.t_end_s if t_end_s is None else float(t_end_s))
    if not base.experiment.metric_window_start_s < t_end:
        raise ConfigError(
            f'the metric window {list(base.experiment.window_s)} s starts after '
            f'--t-end {t_end:g} s: rms e_1 would be undefined'
        )
    if not (math.isfinite(peak_torque_limit) and peak_torque_limit > 0.0):
        raise ConfigError(f'--peak-torque-limit must be positive, got {peak_torque_limit}')
    if maxiter < 1 or popsize < 1:
        raise ConfigError(
            f'--maxiter and --popsize must be at least 1, got {maxiter} and {popsize}'
        )
    if not (math.isfinite(tol) and tol >= 0.0):
        raise ConfigError(f'tol must be non-negative, got {tol}')
    n_vars = sum(b.size for b in bounds)
    population = popsize * n_vars
    x0, clipped = _start_vector(base, bounds)
    history: list[float] = []
    converged: list[bool] = []
    runs = 0
    runner: Any = None

    def run_points(points: Sequence[Point], tick: Any) -> list[Metrics | None]:
        nonlocal runs
        cfgs: list[RunConfig] = []
        slots: list[int] = []
        for i, point in enumerate(points):
            try:
                cfgs.extend(build_configs(base, [point]))
                slots.append(i)
            except ConfigError:
                tick(1)
        metrics = evaluate(cfgs, t_end, scheduler=runner, progress=tick)
        runs += len(cfgs)
        out: list[Metrics | None] = [None] * len(points)
        for i, m in zip(slots, metrics):
            out[i] = m
        return out

    def score(m: Metrics | None) -> float:
        return INVALID if m is None else objective(m, peak_torque_limit)

    compile_s = warm_up() if scheduler is None else 0.0
    start = time.perf_counter()
    with ExitStack() as stack:
        if scheduler is not None:  # one connection for every generation
            runner = stack.enter_context(dask_client(scheduler))
        tick = stack.enter_context(
            progress_bar(population * (maxiter + 1) + 3, 'hyst tune', progress)
        )

        def func(X: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
            pts = [_point(bounds, [float(v) for v in X[:, s]]) for s in range(X.shape[1])]
            return np.array([score(m) for m in run_points(pts, tick)], dtype=float)

        def callback(intermediate_result: Any) -> bool:
            # Convergence is judged here, not by scipy: with every member infeasible the
            # penalties (about PENALTY each) would look converged to a relative tolerance.
            history.append(float(intermediate_result.fun))
            energies = np.asarray(intermediate_result.population_energies, dtype=float)
            if np.all(energies < PENALTY) and float(np.std(energies)) <= tol * abs(
                float(np.mean(energies))
            ):
                converged.append(True)
                return True
            return False

        res = differential_evolution(
            func,
            [(lo, hi) for b in bounds for lo, hi in zip(b.lo, b.hi)],
            maxiter=maxiter,
            popsize=popsize,
            rng=seed,
            tol=0.0,
            atol=0.0,
            polish=False,
            updating='deferred',
            vectorized=True,
            workers=1,
            x0=np.array(x0),
            init='latinhypercube',
            callback=callback,
        )
        best_exact = _point(bounds, [float(v) for v in res.x])
        best_round = _point(bounds, [_round(float(v)) for v in res.x])
        start_point = _point(bounds, x0)
        m_exact, m_round, m_start = run_points([best_exact, best_round, start_point], tick)
    wall = time.perf_counter() - start
    # The rounded winner (a readable parameter file) unless rounding made it worse by more
    # than a relative 1e-6, or worse than the start.
    exact, rounded = score(m_exact), score(m_round)
    if (rounded < PENALTY) == (exact < PENALTY) and rounded <= min(
        exact + 1e-6 * abs(exact), score(m_start)
    ):
        values, metrics = best_round, m_round
    else:
        values, metrics = best_exact, m_exact
    assert metrics is not None and m_start is not None
    if converged:
        message = (
            f'converged: the spread of rms e_1 over the population is within tol = '
            f'{tol:g} of its mean'
        )
    elif int(res.nit) >= maxiter:
        message = f'stopped after maxiter = {maxiter} generations (not converged to tol)'
    else:
        message = str(res.message)
    winner = build_configs(base, [values])[0].controller.to_params()
    params = {name: winner[name] for name in dict.fromkeys(b.param.name for b in bounds)}
    return TuneResult(
        bounds,
        values,
        metrics,
        score(metrics),
        start_point,
        m_start,
        score(m_start),
        clipped,
        peak_torque_limit,
        t_end,
        seed,
        maxiter,
        popsize,
        int(res.nit),
        runs,
        wall,
        message,
        history,
        params,
        compile_s,
    )


def write_tuned_file(
    path: Path, result: TuneResult, base_file: Path | None = None, command: str = ''
) -> Path:
    """
    Write the winning values as a ROS 2 parameter file over ``config/paper.yaml``.

    The file holds the sections of ``base_file`` (the configuration tuned, if not the
    defaults) with the tuned ``/controller`` values in place, so that
    ``hyst sim --config FILE`` and ``hyst run --config FILE`` run the tuned controller on the
    same plant. The file is checked by loading it back.
    :raises ConfigError: if it does not load (it should).
    """
    import yaml

    sections: dict[str, dict[str, Any]] = {}
    if base_file is not None:
        sections = {k: dict(v) for k, v in load_param_file(base_file).items()}
    ctrl = sections.setdefault('/controller', {})
    ctrl.update({k: plain(v) for k, v in result.tuned_params().items()})
    data = {file_key(key): {'ros__parameters': values} for key, values in sections.items()}
    m, s = result.metrics, result.start_metrics
    start_text = ', '.join(f'{r.label} = {plain(v)}' for r, v in result.start_values.items())
    with_base = f' (with the sections of {base_file.name})' if base_file else ''
    text = (
        f'Controller tuned by `{command or "hyst tune"}`: differential evolution (seed '
        f'{result.seed}, popsize {result.popsize}, maxiter {result.maxiter}; '
        f'{result.generations} generations, {result.runs} runs of {result.t_end_s:g} s) over '
        + ', '.join(b.text() for b in result.bounds)
        + f' with peak |u| <= {result.peak_torque_limit:g} N m. '
        f'Result: rms e_1 {fmt_optional(m.get("rms_e1"))} rad, '
        f'peak |u| {fmt_optional(m.get("peak_abs_u"))} N m (bounded {m.get("bounded")}); '
        f'start ({start_text}): rms e_1 {fmt_optional(s.get("rms_e1"))} rad, '
        f'peak |u| {fmt_optional(s.get("peak_abs_u"))} N m. '
        f'Overrides config/paper.yaml{with_base}: '
        '`hyst sim --config FILE`, `hyst run --config FILE`.'
    )
    header = [
        '# ' + line
        for line in textwrap.wrap(text, 96, break_on_hyphens=False, break_long_words=False)
    ]

    class Dumper(yaml.SafeDumper):
        """Block mappings, flow lists: the layout of config/*.yaml."""

    def flow_list(dumper: yaml.SafeDumper, value: list[Any]) -> yaml.Node:
        return dumper.represent_sequence('tag:yaml.org,2002:seq', value, flow_style=True)

    Dumper.add_representer(list, flow_list)
    body = yaml.dump(data, Dumper=Dumper, sort_keys=False, default_flow_style=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('\n'.join(header) + '\n' + body, encoding='utf-8')
    load_run_config(path)
    return path


def format_result(result: TuneResult) -> str:
    """Return a readable summary: winner, start, feasibility, cost."""
    m, s = result.metrics, result.start_metrics
    rows = [['', 'tuned', 'start']]
    for ref in result.values:
        rows.append(
            [ref.label, str(plain(result.values[ref])), str(plain(result.start_values[ref]))]
        )
    for key, label in (
        ('rms_e1', 'rms e_1 [rad]'),
        ('max_abs_e1', 'max |e_1| [rad]'),
        ('peak_abs_u', 'peak |u| [N m]'),
        ('peak_abs_v', 'peak |v|'),
        ('bounded', 'bounded'),
    ):
        rows.append(
            [
                label,
                fmt_optional(m.get(key)) if key != 'bounded' else str(m.get(key)),
                fmt_optional(s.get(key)) if key != 'bounded' else str(s.get(key)),
            ]
        )
    lines = [format_table(rows)]
    status = 'within' if result.feasible else 'NOT within'
    lines.append('')
    lines.append(
        f'peak |u| limit {result.peak_torque_limit:g} N m: the tuned gains are {status} it'
    )
    if result.start_clipped:
        lines.append('note: the starting values lay outside the bounds and were clipped')
    lines.append(
        f'{result.generations} generations, {result.runs} runs of '
        f'{result.t_end_s:g} s in {result.wall_s:.1f} s wall '
        f'({result.runs * result.t_end_s / max(result.wall_s, 1e-9):.0f} simulated s '
        f'per wall s; kernel compile or cache load {result.compile_s:.1f} s before, '
        f'not included); {result.message}'
    )
    return '\n'.join(lines)
