"""
The offline closed loop (:func:`hyst_lab.offline.closed_loop.run_steps`), single and batched.

A batch runs its members on a pool of threads (the loop releases the GIL), longest first; a
member equals its single run exactly, members with the same disturbance or reference sharing
a table of its floats (:mod:`hyst_lab.offline.tables`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
import math
import os
import time
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from adaptive_ctrl import laws
from adaptive_ctrl.controller import Controller, diverged_message
from adaptive_ctrl.laws import law_module
from adaptive_ctrl.laws.common import (
    BAD_INPUT,
    BAD_STATE,
    BAD_V,
    field_names,
    new_diagnostics,
    reference_params,
)
from adaptive_ctrl.methods import BUILTIN_METHODS
from hyst_lab.offline.closed_loop import (
    new_stats,
    RUN_BOUND,
    RUN_OK,
    RUN_PLANT_DOMAIN,
    run_steps,
    run_steps_uncached,
    RunStats,
)
from hyst_lab.offline.metrics import metric_window, metrics_dict, RunData
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_lab.offline.tables import disturbance_tables, reference_tables
from hyst_node_common.timeconv import ns_to_s, steps_for
from hyst_sim import plant
from hyst_sim.plant import config_params, new_state, PlantParams, PlantState, work_size

FloatArray = npt.NDArray[np.float64]

_PROGRESS_EVERY = 1000
_EMPTY = np.zeros(0)


@dataclass
class _Run:
    """One run of a batch: its config, compiled plant and controller, and what it records."""

    cfg: RunConfig
    t_end_s: float
    n_steps: int
    full: bool
    names: tuple[str, ...]
    plant: PlantParams
    ps: PlantState
    work: FloatArray
    builtin: bool
    law: Any
    reference: Any
    state: Any
    spare: Any
    diagnostics: Any
    record: dict[str, FloatArray]
    stats: RunStats
    tab: FloatArray = field(default_factory=lambda: _EMPTY)
    rtab: FloatArray = field(default_factory=lambda: _EMPTY)
    status: int = RUN_OK
    samples: int = 0
    aux: float = 0.0
    k_begin: int = 0
    k_end: int = 0

    def run(self) -> None:
        """Run steps ``k_begin`` to ``k_end`` (the compiled loop releases the GIL)."""
        if self.status != RUN_OK or self.k_begin >= self.k_end:
            return
        rec = self.record
        loop = run_steps if self.builtin else run_steps_uncached
        self.status, self.samples, self.aux, swapped = loop(
            self.plant, self.ps, self.work,
            self.law, self.reference, self.state, self.spare, self.diagnostics,
            self.cfg.plant.control_period_ns, self.k_begin, self.k_end,
            self.cfg.experiment.signal_bound, self.full,
            rec['t'], rec['x'], rec['y'], rec['v'], rec['u'], rec['f'], len(self.names),
            rec['e1'],
            self.stats, self.tab, self.rtab,
        )  # fmt: skip
        if swapped:
            self.state, self.spare = self.spare, self.state


def _make_run(cfg: RunConfig, t_end_s: float | None, full: bool) -> _Run:
    """Return the run of ``cfg`` in its initial state (ValueError for bad values)."""
    t_end = cfg.experiment.t_end_s if t_end_s is None else t_end_s
    n_steps = steps_for(t_end, cfg.plant.control_period_ns)
    pp = config_params(cfg.plant)
    n = len(pp.initial_state)
    ctrl = cfg.controller
    law = law_module(ctrl.method)
    ref = reference_params(ctrl)
    names = field_names(law.FIELDS, ctrl.order)
    rows = n_steps if full else 0
    widths = {'t': 1, 'x': n, 'y': n, 'v': 1, 'u': 1, 'f': len(names)}
    record = {key: np.zeros(rows * width) for key, width in widths.items()}
    record['e1'] = np.zeros(n_steps)
    run = _Run(
        cfg, t_end, n_steps, full, names, pp, new_state(pp), np.zeros(work_size(n)),
        laws.is_builtin(law), law.make_params(ctrl), ref,
        law.initial_state(ctrl.order), law.initial_state(ctrl.order),
        new_diagnostics(law.Diagnostics, law.FIELDS, ctrl.order), record, new_stats(),
        k_end=n_steps,
    )  # fmt: skip
    if ctrl.order != n:
        run.status = BAD_INPUT  # the controller refuses the first state
    return run


def _pack(cfgs: Sequence[RunConfig], t_end_s: float | None, full: bool) -> list[_Run]:
    """Return the runs of ``cfgs``, members sharing input tables (ValueError for bad values)."""
    runs = [_make_run(cfg, t_end_s, full) for cfg in cfgs]
    n_steps = np.asarray([r.n_steps for r in runs], dtype=np.int64)
    tab, lo, hi = disturbance_tables(cfgs, [r.plant for r in runs], n_steps)
    rtab, rlo, rhi = reference_tables(cfgs, [r.reference for r in runs], n_steps)
    for i, r in enumerate(runs):
        r.tab, r.rtab = tab[lo[i] : hi[i]], rtab[rlo[i] : rhi[i]]
    return runs


_T = TypeVar('_T')


def _batch(result: Callable[[_Run], _T], runs: Sequence[_Run], workers: int | None) -> list[_T]:
    """
    Run the members on ``workers`` threads at once, longest first; ``result`` of each, in order.

    :raises ValueError: that ``result`` raised for a member, prefixed with its index.
    """
    order = sorted(runs, key=lambda r: -r.n_steps)
    workers = default_workers() if workers is None else workers
    if workers <= 1 or len(order) <= 1:
        for run in order:
            run.run()
    else:
        with ThreadPoolExecutor(max_workers=min(workers, len(order))) as pool:
            for future in [pool.submit(run.run) for run in order]:
                future.result()
    out = []
    for r, run in enumerate(runs):
        try:
            out.append(result(run))
        except ValueError as exc:
            raise ValueError(f'batch member {r}: {exc}') from exc
    return out


def default_workers() -> int:
    """Return the number of threads a batch runs on: the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _note(run: _Run) -> tuple[bool, str]:
    """Return ``(completed, note)`` of a run: why it stopped early, if it did."""
    st, k, cfg = run.status, run.samples, run.cfg
    if st == RUN_OK:
        return True, ''
    dt_ns = cfg.plant.control_period_ns
    if st == RUN_BOUND:
        t_s = ns_to_s((k - 1) * dt_ns)
        return False, f'stopped at t = {t_s} s: a signal exceeded {cfg.experiment.signal_bound}'
    t_s = ns_to_s(k * dt_ns)
    if st == RUN_PLANT_DOMAIN:
        raise ValueError('math domain error')
    if st == BAD_INPUT:
        n_ctrl, n = cfg.controller.order, run.ps.y.shape[0]
        if n_ctrl != n:
            msg = f'state must have {n_ctrl} entries, got shape {(n,)}'
        else:
            msg = f'state must be finite, got {run.ps.y.tolist()}'
    elif st in (BAD_V, BAD_STATE):
        msg = diverged_message(st, run.aux, t_s)
    else:  # pragma: no cover - no other codes exist
        raise AssertionError(f'unknown run status {st}')
    return False, f'stopped at t = {t_s} s: {msg}'


def _run_data(run: _Run) -> RunData:
    """Return a run (full mode) as RunData."""
    completed, note = _note(run)
    k, n, rec = run.samples, run.ps.x.shape[0], run.record
    values = rec['f'].reshape(run.n_steps, len(run.names))
    # One transposing copy, each field a contiguous row of it (one pass over memory).
    by_field = np.ascontiguousarray(values[:k].T)
    return RunData(
        run.cfg.controller.method,
        ns_to_s(run.cfg.plant.control_period_ns),
        rec['t'][:k],
        rec['x'].reshape(run.n_steps, n)[:k],
        rec['v'][:k],
        rec['u'][:k],
        {name: by_field[j] for j, name in enumerate(run.names)},
        completed,
        note,
        # None: the sensor has no effect, the controller was given the state itself.
        rec['y'].reshape(run.n_steps, n)[:k] if run.plant.sensor.active else None,
    )


def simulate_fast(
    cfg: RunConfig,
    t_end_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RunData:
    """
    Run the closed loop of ``cfg`` for ``t_end_s`` (default: the experiment's); its RunData.

    The run stops early (``completed = False``, with a note) if the controller diverges or a
    signal reaches the experiment's ``signal_bound``. ``progress(k, n_steps)`` is called
    after steps k = 0, 1000, 2000, ... (the loop then runs in chunks of 1000 steps).
    """
    run = _pack([cfg], t_end_s, full=True)[0]
    if progress is None:
        run.run()
        return _run_data(run)
    k = 0
    while k < run.n_steps and run.status == RUN_OK:
        stop = min(run.n_steps, k + _PROGRESS_EVERY) if k else 1
        run.k_begin, run.k_end = k, stop
        run.run()
        if run.status == RUN_OK and (stop - 1) % _PROGRESS_EVERY == 0:
            progress(stop - 1, run.n_steps)
        k = stop
    return _run_data(run)


def simulate_batch(
    cfgs: Sequence[RunConfig], t_end_s: float | None = None, workers: int | None = None
) -> list[RunData]:
    """
    Run every configuration of ``cfgs`` (any mix) and return their RunData, in order.

    Member r equals ``simulate_fast(cfgs[r], t_end_s)``. ``workers``: threads running members
    at once (default: :func:`default_workers`; 1: this thread only).

    :raises ValueError: for a member whose plant reached an infinite angle, naming it.
    """
    return _batch(_run_data, _pack(cfgs, t_end_s, full=True), workers)


def _metrics(run: _Run) -> dict[str, Any]:
    """Return ``compute_metrics`` of a run (plus ``note``) from the metrics mode."""
    cfg, k, st = run.cfg, run.samples, run.stats
    completed, note = _note(run)
    dt_ns = cfg.plant.control_period_ns
    window = metric_window(cfg.experiment.window_s, run.t_end_s)
    t = np.arange(k, dtype=np.int64) * dt_ns / 1e9
    e1 = run.record['e1'][:k]
    win = e1[(t >= window[0]) & (t <= window[1])]
    has_theta = any(name.startswith('theta_hat') for name in run.names)
    finite = bool(st.nonfinite[0] == 0.0 and np.all(np.isfinite(e1)))
    maxima = (st.max_abs_x, st.max_abs_v, st.max_abs_u, st.max_abs_theta)
    peak = max(*(float(m[0]) for m in maxima), float(np.max(np.abs(e1)))) if k else 0.0

    def peak_of(value: FloatArray, nan: FloatArray) -> float:
        return math.nan if not k or nan[0] else float(value[0])

    out = metrics_dict(
        cfg.controller.method,
        run.t_end_s,
        window,
        k,
        e1,
        win,
        ns_to_s(dt_ns),
        (
            peak_of(st.max_abs_v, st.nan_v),
            peak_of(st.max_abs_u, st.nan_u),
            # No adaptive parameter (pid): NaN, as compute_metrics gives.
            peak_of(st.max_theta, st.nan_theta) if has_theta else math.nan,
        ),
        bool(completed and finite and peak < cfg.experiment.signal_bound),
        completed,
    )
    if note:
        out['note'] = note
    return out


def simulate_batch_metrics(
    cfgs: Sequence[RunConfig], t_end_s: float | None = None, workers: int | None = None
) -> list[dict[str, Any]]:
    """
    Run every configuration of ``cfgs`` and return the ``hyst sim --json`` metrics of each.

    Each entry equals ``compute_metrics`` of ``simulate_fast(cfg, t)`` over the run's window
    and bound, plus ``note`` when the run stopped early. Only ``e_1`` is kept per step (8
    bytes), the other signals are folded into running maxima. ``workers`` as for
    :func:`simulate_batch`.
    """
    return _batch(_metrics, _pack(cfgs, t_end_s, full=False), workers)


def warm_up() -> float:
    """
    Compile (or load from the on-disk cache) every kernel; return the seconds it took.

    Runs the plant, every built-in law and each way of running the closed loop once, briefly.
    """
    start = time.perf_counter()
    plant.warm_up()
    cfg = load_run_config()
    # The built-in laws (a law from outside compiles where it first runs, uncached).
    cfgs = [cfg.with_method(m.name) for m in BUILTIN_METHODS]
    for member in cfgs:  # the controller node's step, per law
        Controller(member.controller).step(0.0, np.full(member.controller.order, 0.1), 1e-3)
    simulate_fast(cfg, 0.002)
    simulate_fast(cfg, 0.002, progress=lambda k, n: None)
    simulate_batch(cfgs, 0.002)
    simulate_batch(cfgs[:1], 0.002)
    simulate_batch_metrics(cfgs, 0.002)
    simulate_batch_metrics(cfgs, 0.002, workers=1)
    # The arm with joint effects (config/scenarios) is compiled apart from the paper's.
    joint = cfg.plant.replace({'friction_viscous_n_m_s': 0.1})
    effects = [RunConfig(joint, m.controller, m.experiment, m.source) for m in cfgs]
    simulate_fast(effects[0], 0.002)
    simulate_batch_metrics(effects, 0.002)
    return time.perf_counter() - start
