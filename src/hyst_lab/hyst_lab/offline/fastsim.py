"""
Compiled offline closed loop: :func:`simulate_fast` and the parallel batch engine.

One numba loop (``@njit(cache=True)``, IEEE arithmetic, no ``fastmath``), :func:`_run_one`, is
the offline closed loop: at ``t_k = k dt_ns / 1e9`` the controller's law
(:func:`adaptive_ctrl.laws.control_step`) computes ``v`` from the measured state, the plant
step (:func:`hyst_sim.plant.plant_step`) applies it through the hysteresis (zero-order hold) and
integrates the model over the period in RK4 substeps; the run stops early, with its note,
when the controller diverges, the state is not finite or a signal reaches ``signal_bound``.
The loop compiles once per law (the law's ``Params`` type selects its step). The tests check
it against an independent numpy closed loop written from docs/SPEC.md (tests/support/oracle).

:func:`simulate_batch` runs many configurations (any mix of methods, orders, gains, plants)
in one call, one run per core at a time: the compiled loop releases the GIL, so a pool of
threads (one per core) runs the members side by side, longest first. (numba's ``prange``
would do the same but costs a second, parallel compilation of the whole loop, about as long
as the first.) :func:`simulate_batch_metrics` does the same but keeps only what
:func:`hyst_lab.offline.metrics.compute_metrics` needs, so that thousands of long runs fit in
memory.
A batch member equals its single run exactly: both go through the same compiled loop
:func:`_run_one`; members of a batch with the same disturbance frequency and period share one
table of ``sin(w t)`` at the RK4 stage times, and members with the same reference one table
of ``(zeta_d, dzeta_d)`` at the control instants (the floats the kernels would compute,
:mod:`hyst_lab.offline.tables`).

Compilation: the loop compiles once per process for its one signature (or loads from the
on-disk cache); :func:`warm_up` triggers it. numba re-validates a cached function only
against its own file, so the loop's cache is dropped when a kernel file it is compiled from
changes (:func:`hyst_node_common.numba_jit.guard_cache`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
import math
import os
import sys
import time
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from adaptive_ctrl import laws
from adaptive_ctrl.controller import Controller, diverged_message
from adaptive_ctrl.laws import control_step, law_module
from adaptive_ctrl.laws.common import (
    BAD_INPUT,
    BAD_STATE,
    BAD_V,
    field_names,
    flatten,
    LIMITED,
    new_diagnostics,
    reference_params,
)
from adaptive_ctrl.methods import METHODS
from hyst_lab.offline.metrics import metric_window, metrics_dict, RunData
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_lab.offline.tables import disturbance_tables, reference_tables
from hyst_node_common import numba_jit
from hyst_node_common.numba_jit import guard_cache, kernel
from hyst_node_common.timeconv import ns_to_s, steps_for
from hyst_sim import plant
from hyst_sim.models import kernel_sources as plant_sources
from hyst_sim.plant import config_params, PLANT_OK, plant_step, PlantParams, work_size

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Run status codes (controller codes 2-4 pass through).
RUN_OK = 0
RUN_BOUND = 10  # a signal reached signal_bound (the sample is kept)
RUN_PLANT_DOMAIN = 11  # the readable plant raises ValueError('math domain error')

# Per-run statistics of the metrics mode.
ST_MAX_ABS_X = 0
ST_MAX_ABS_V = 1
ST_MAX_ABS_U = 2
ST_MAX_ABS_THETA = 3
ST_MAX_THETA = 4
ST_NONFINITE = 5
ST_NAN_V = 6
ST_NAN_U = 7
ST_NAN_THETA = 8
ST_SIZE = 9

_PROGRESS_EVERY = 1000


@kernel
def _run_one(
    pp: PlantParams,
    x: FloatArray,
    hs: FloatArray,
    work: FloatArray,
    law: Any,
    ref: Any,
    cs: Any,
    cw: Any,
    d: Any,
    dt_ns: int,
    k0: int,
    k1: int,
    bound: float,
    full: bool,
    t_rec: FloatArray,
    x_rec: FloatArray,
    v_rec: FloatArray,
    u_rec: FloatArray,
    f_rec: FloatArray,
    nf: int,
    e1_rec: FloatArray,
    stats: FloatArray,
    so: int,
    tab: FloatArray,
    rtab: FloatArray,
) -> tuple[int, int, float, bool]:
    """
    Run steps ``k0 <= k < k1`` of one closed loop; return ``(status, samples, aux, swapped)``.

    The plant is ``pp`` with its state ``x`` and actuator state ``hs``
    (:func:`hyst_sim.plant.plant_step`, ``work`` its scratch). The controller is the law's
    constants ``law``, the reference ``ref``, its state ``cs``
    (and ``cw`` of the same shape for the next one; ``swapped``: the state is in ``cw`` on
    return) and the diagnostics ``d`` (:func:`adaptive_ctrl.laws.control_step`). ``full``:
    record time, state, v, u and the ``nf`` diagnostics of step k at row k of the ``*_rec``
    arrays (flat, row-major); otherwise only ``e_1 = zeta_1 - zeta_d`` and the running
    statistics ``stats[so:so + ST_SIZE]``. ``aux`` is the controller's ``v`` for ``BAD_V``.
    ``tab``, ``rtab``: the run's disturbance and reference tables from step 0
    (:func:`hyst_sim.models.common.disturbance_table`,
    :func:`adaptive_ctrl.laws.common.reference_table`), or empty.
    """
    n = x.shape[0]
    stride = 3 * pp.substeps
    dt_s = dt_ns / 1e9
    # Running statistics of the metrics mode, kept in locals (no array traffic per step).
    mx_x = stats[so + ST_MAX_ABS_X]
    mx_v = stats[so + ST_MAX_ABS_V]
    mx_u = stats[so + ST_MAX_ABS_U]
    mx_abs_th = stats[so + ST_MAX_ABS_THETA]
    mx_th = stats[so + ST_MAX_THETA]
    nonfinite = stats[so + ST_NONFINITE] != 0.0
    nan_v = stats[so + ST_NAN_V] != 0.0
    nan_u = stats[so + ST_NAN_U] != 0.0
    nan_th = stats[so + ST_NAN_THETA] != 0.0
    status, samples, aux, swapped = RUN_OK, k1, 0.0, False
    for k in range(k0, k1):
        t_s = (k * dt_ns) / 1e9
        st, v = control_step(law, ref, cs, cw, t_s, x, dt_s, d, rtab, 2 * k)
        if st > LIMITED:
            status, samples, aux = st, k, v
            break
        cs, cw = cw, cs
        swapped = not swapped
        inside = abs(v) < bound
        e1_rec[k] = x[0] - d.zeta_d[0]
        for i in range(n):
            xi = x[i]
            if not abs(xi) < bound:
                inside = False
            if full:
                x_rec[k * n + i] = xi
            else:
                if abs(xi) > mx_x:
                    mx_x = abs(xi)
                if not math.isfinite(xi):
                    nonfinite = True
        if plant_step(pp, x, hs, v, t_s, dt_s, work, tab, k * stride) != PLANT_OK:
            status, samples = RUN_PLANT_DOMAIN, k
            break
        u = hs[0]
        if full:
            t_rec[k] = t_s
            v_rec[k] = v
            u_rec[k] = u
            flatten(d, f_rec, k * nf)
        else:
            # np.max propagates NaN: note it apart from the maximum of the numbers.
            if abs(v) > mx_v:
                mx_v = abs(v)
            if abs(u) > mx_u:
                mx_u = abs(u)
            nan_v |= v != v
            nan_u |= u != u
            nonfinite |= not (math.isfinite(v) and math.isfinite(u))
            for th in d.theta_hat:
                if th > mx_th:
                    mx_th = th
                if abs(th) > mx_abs_th:
                    mx_abs_th = abs(th)
                nan_th |= th != th
                nonfinite |= not math.isfinite(th)
        if not (inside and abs(u) < bound):
            status, samples = RUN_BOUND, k + 1
            break
    if not full:
        stats[so + ST_MAX_ABS_X] = mx_x
        stats[so + ST_MAX_ABS_V] = mx_v
        stats[so + ST_MAX_ABS_U] = mx_u
        stats[so + ST_MAX_ABS_THETA] = mx_abs_th
        stats[so + ST_MAX_THETA] = mx_th
        stats[so + ST_NONFINITE] = 1.0 if nonfinite else 0.0
        stats[so + ST_NAN_V] = 1.0 if nan_v else 0.0
        stats[so + ST_NAN_U] = 1.0 if nan_u else 0.0
        stats[so + ST_NAN_THETA] = 1.0 if nan_th else 0.0
    return status, samples, aux, swapped


# The loop is compiled with the kernels of plant and controller and their binding.
guard_cache(sys.modules[__name__], (plant, numba_jit, *plant_sources(), *laws.kernel_sources()))
# The loop of a law from outside the project (adaptive_ctrl.laws.uncached: not cached).
_run_one_uncached = laws.uncached(
    _run_one, control_step=laws.control_step_uncached, flatten=laws.flatten_uncached
)


@dataclass
class _Member:
    """A member's plant (constants, state, scratch) and controller (law, state, diagnostics)."""

    plant: PlantParams
    x: FloatArray
    hs: FloatArray
    work: FloatArray
    builtin: bool
    law: Any
    reference: Any
    state: Any
    spare: Any
    diagnostics: Any


@dataclass
class _Batch:
    """A batch packed into flat arrays (``*_ptr``: member r owns ``[ptr[r], ptr[r + 1])``)."""

    cfgs: list[RunConfig]
    names: list[tuple[str, ...]]
    orders: list[int]
    n_steps: IntArray
    arrays: dict[str, Any]
    controllers: list[_Member]

    def run_member(self, r: int) -> None:
        """Run member ``r`` from ``k_begin[r]`` to ``k_end[r]`` (releases the GIL)."""
        a = self.arrays
        if a['status'][r] != RUN_OK or a['k_begin'][r] >= a['k_end'][r]:
            return

        def part(name: str, ptr: str) -> FloatArray:
            out: FloatArray = a[name][a[ptr][r] : a[ptr][r + 1]]
            return out

        full = bool(a['full'])
        ta, tb = int(a['t_ptr'][r]), int(a['t_ptr'][r + 1])
        if full:
            t_rec, x_rec, v_rec = a['t'][ta:tb], part('x', 'x_ptr'), a['v'][ta:tb]
            u_rec, f_rec = a['u'][ta:tb], part('f', 'f_ptr')
        else:  # empty arrays: only e_1 and the statistics are kept
            t_rec, x_rec, v_rec, u_rec, f_rec = a['t'], a['x'], a['v'], a['u'], a['f']
        c = self.controllers[r]
        loop = _run_one if c.builtin else _run_one_uncached
        st, k, aux, swapped = loop(
            c.plant,
            c.x,
            c.hs,
            c.work,
            c.law,
            c.reference,
            c.state,
            c.spare,
            c.diagnostics,
            int(a['dt_ns'][r]),
            int(a['k_begin'][r]),
            int(a['k_end'][r]),
            float(a['bound'][r]),
            full,
            t_rec,
            x_rec,
            v_rec,
            u_rec,
            f_rec,
            len(self.names[r]),
            a['e1'][ta:tb],
            a['stats'],
            r * ST_SIZE,
            a['tab'][a['tab_lo'][r] : a['tab_hi'][r]],
            a['rtab'][a['rtab_lo'][r] : a['rtab_hi'][r]],
        )
        a['status'][r], a['samples'][r], a['aux'][r] = st, k, aux
        if swapped:
            c.state, c.spare = c.spare, c.state

    def call(self, workers: int) -> None:
        """
        Run every member, on ``workers`` threads at once (the compiled loop runs without the GIL).

        Members are handed out longest first, one at a time, so the threads stay busy.
        """
        members = sorted(range(len(self.cfgs)), key=lambda r: -int(self.n_steps[r]))
        if workers <= 1 or len(members) <= 1:
            for r in members:
                self.run_member(r)
            return
        with ThreadPoolExecutor(max_workers=min(workers, len(members))) as pool:
            for future in [pool.submit(self.run_member, r) for r in members]:
                future.result()


def default_workers() -> int:
    """Return the number of threads a batch runs on: the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _ptr(sizes: Sequence[int] | IntArray) -> IntArray:
    """Return the offsets ``[0, s_0, s_0 + s_1, ...]`` of consecutive blocks."""
    out = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(np.asarray(sizes, dtype=np.int64), out=out[1:])
    return out


def _pack(cfgs: Sequence[RunConfig], t_end_s: float | None, full: bool) -> _Batch:
    """Validate and pack the runs of ``cfgs`` (ValueError where ``simulate`` raises)."""
    names, orders, steps, dts, bounds = [], [], [], [], []
    members: list[_Member] = []
    for cfg in cfgs:
        t_end = cfg.experiment.t_end_s if t_end_s is None else t_end_s
        dt_ns = cfg.plant.control_period_ns
        pp = config_params(cfg.plant)
        n = len(pp.initial_state)
        x, hs = np.empty(n), np.empty(2)
        plant.plant_reset(pp, x, hs)
        ctrl = cfg.controller
        law = law_module(ctrl.method)
        n_ctrl = ctrl.order
        ref = reference_params(ctrl)
        members.append(
            _Member(
                pp,
                x,
                hs,
                np.zeros(work_size(n)),
                laws.is_builtin(law),
                law.make_params(ctrl),
                ref,
                law.initial_state(n_ctrl),
                law.initial_state(n_ctrl),
                new_diagnostics(law.Diagnostics, law.FIELDS, n_ctrl),
            )
        )
        names.append(field_names(law.FIELDS, n_ctrl))
        orders.append(n)
        steps.append(steps_for(t_end, dt_ns))
        dts.append(dt_ns)
        bounds.append(cfg.experiment.signal_bound)
    n_steps = np.asarray(steps, dtype=np.int64)
    n_arr = np.asarray(orders, dtype=np.int64)
    nf = np.asarray([len(nm) for nm in names], dtype=np.int64)
    t_ptr = _ptr(n_steps)
    x_ptr = _ptr(n_steps * n_arr) if full else np.zeros(len(cfgs) + 1, dtype=np.int64)
    f_ptr = _ptr(n_steps * nf) if full else np.zeros(len(cfgs) + 1, dtype=np.int64)
    status = np.zeros(len(cfgs), dtype=np.int64)
    for r, cfg in enumerate(cfgs):
        if cfg.controller.order != orders[r]:
            status[r] = BAD_INPUT  # the controller refuses the first state
    tab, tab_lo, tab_hi = disturbance_tables(cfgs, [m.plant for m in members], n_steps)
    rtab, rtab_lo, rtab_hi = reference_tables(cfgs, [m.reference for m in members], n_steps)
    arrays: dict[str, Any] = {
        'tab': tab,
        'tab_lo': tab_lo,
        'tab_hi': tab_hi,
        'rtab': rtab,
        'rtab_lo': rtab_lo,
        'rtab_hi': rtab_hi,
        'dt_ns': np.asarray(dts, dtype=np.int64),
        'k_begin': np.zeros(len(cfgs), dtype=np.int64),
        'k_end': n_steps.copy(),
        'bound': np.asarray(bounds, dtype=np.float64),
        'full': bool(full),
        't': np.zeros(int(t_ptr[-1])) if full else np.zeros(0),
        't_ptr': t_ptr,
        'x': np.zeros(int(x_ptr[-1])),
        'x_ptr': x_ptr,
        'v': np.zeros(int(t_ptr[-1])) if full else np.zeros(0),
        'u': np.zeros(int(t_ptr[-1])) if full else np.zeros(0),
        'f': np.zeros(int(f_ptr[-1])),
        'f_ptr': f_ptr,
        'e1': np.zeros(int(t_ptr[-1])),
        'stats': _initial_stats(len(cfgs)),
        'status': status,
        'samples': np.zeros(len(cfgs), dtype=np.int64),
        'aux': np.zeros(len(cfgs)),
    }
    return _Batch(list(cfgs), names, orders, n_steps, arrays, members)


def _initial_stats(runs: int) -> FloatArray:
    stats = np.zeros((runs, ST_SIZE))
    stats[:, ST_MAX_THETA] = -math.inf
    return stats.ravel()


def _note(batch: _Batch, r: int) -> tuple[bool, str]:
    """Return ``(completed, note)`` of member ``r`` as ``simulate`` words them."""
    a = batch.arrays
    st = int(a['status'][r])
    if st == RUN_OK:
        return True, ''
    cfg = batch.cfgs[r]
    k = int(a['samples'][r])
    dt_ns = cfg.plant.control_period_ns
    if st == RUN_BOUND:
        t_s = ns_to_s((k - 1) * dt_ns)
        return False, f'stopped at t = {t_s} s: a signal exceeded {cfg.experiment.signal_bound}'
    t_s = ns_to_s(k * dt_ns)
    if st == RUN_PLANT_DOMAIN:
        raise ValueError('math domain error')
    if st == BAD_INPUT:
        n_ctrl = cfg.controller.order
        if n_ctrl != batch.orders[r]:
            msg = f'state must have {n_ctrl} entries, got shape {(batch.orders[r],)}'
        else:
            msg = f'state must be finite, got {batch.controllers[r].x.tolist()}'
    elif st in (BAD_V, BAD_STATE):
        msg = diverged_message(st, float(a['aux'][r]), t_s)
    else:  # pragma: no cover - no other codes exist
        raise AssertionError(f'unknown run status {st}')
    return False, f'stopped at t = {t_s} s: {msg}'


def _run_data(batch: _Batch, r: int) -> RunData:
    """Return member ``r`` as the RunData ``simulate`` returns (full mode)."""
    a = batch.arrays
    completed, note = _note(batch, r)
    k = int(a['samples'][r])
    n, names = batch.orders[r], batch.names[r]
    ns = int(batch.n_steps[r])
    ta, tb = a['t_ptr'][r], a['t_ptr'][r + 1]
    state = a['x'][a['x_ptr'][r] : a['x_ptr'][r + 1]].reshape(ns, n)
    values = a['f'][a['f_ptr'][r] : a['f_ptr'][r + 1]].reshape(ns, len(names))
    # One transposing copy, each field a contiguous row of it (the same values as the
    # column copies simulate() makes, with one pass over memory instead of one per field).
    by_field = np.ascontiguousarray(values[:k].T)
    fields = {name: by_field[j] for j, name in enumerate(names)}
    cfg = batch.cfgs[r]
    return RunData(
        cfg.controller.method,
        ns_to_s(cfg.plant.control_period_ns),
        a['t'][ta:tb][:k],
        state[:k],
        a['v'][ta:tb][:k],
        a['u'][ta:tb][:k],
        fields,
        completed,
        note,
    )


def simulate_fast(
    cfg: RunConfig,
    t_end_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RunData:
    """
    Run the closed loop of ``cfg`` compiled; the same RunData as :func:`simulate`.

    ``progress(k, n_steps)`` is called after steps k = 0, 1000, 2000, ... as ``simulate``
    calls it (the loop then runs in chunks of 1000 steps).
    """
    batch = _pack([cfg], t_end_s, full=True)
    if progress is None:
        batch.run_member(0)
    else:
        a = batch.arrays
        n_steps = int(batch.n_steps[0])
        k = 0
        while k < n_steps:
            stop = (
                k + 1
                if k % _PROGRESS_EVERY == 0
                else min(n_steps, (k // _PROGRESS_EVERY + 1) * _PROGRESS_EVERY + 1)
            )
            a['k_begin'][0], a['k_end'][0] = k, stop
            batch.run_member(0)
            if a['status'][0] != RUN_OK:
                break
            k = stop
            if (k - 1) % _PROGRESS_EVERY == 0:
                progress(k - 1, n_steps)
        if a['status'][0] == RUN_OK:
            a['samples'][0] = n_steps
    return _run_data(batch, 0)


def simulate_batch(
    cfgs: Sequence[RunConfig], t_end_s: float | None = None, workers: int | None = None
) -> list[RunData]:
    """
    Run every configuration of ``cfgs`` (any mix) and return their RunData, in order.

    Member r equals ``simulate_fast(cfgs[r], t_end_s)``; ``t_end_s`` defaults to each
    run's own experiment length. ``workers``: threads running members at once (default: one
    per core, :func:`default_workers`; 1: this thread only).

    :raises ValueError: where ``simulate`` raises for a member (its plant's ``math.sin`` of
        an infinite angle), naming the member.
    """
    batch = _pack(cfgs, t_end_s, full=True)
    batch.call(default_workers() if workers is None else workers)
    return [_member(_run_data, batch, r) for r in range(len(cfgs))]


_T = TypeVar('_T')


def _member(result: Callable[[_Batch, int], _T], batch: _Batch, r: int) -> _T:
    """Return ``result(batch, r)``; a ValueError (as ``simulate`` raises it) names member r."""
    try:
        return result(batch, r)
    except ValueError as exc:
        raise ValueError(f'batch member {r}: {exc}') from exc


def _metrics(batch: _Batch, r: int, t_end_s: float | None) -> dict[str, Any]:
    """Return ``compute_metrics`` of member ``r`` (plus ``note``) from the metrics mode."""
    a = batch.arrays
    cfg = batch.cfgs[r]
    completed, note = _note(batch, r)
    k = int(a['samples'][r])
    dt_ns = cfg.plant.control_period_ns
    t_end = cfg.experiment.t_end_s if t_end_s is None else t_end_s
    window = metric_window(cfg.experiment.window_s, t_end)
    bound = cfg.experiment.signal_bound
    t = np.arange(k, dtype=np.int64) * dt_ns / 1e9
    e1 = a['e1'][a['t_ptr'][r] : a['t_ptr'][r] + k]
    st = a['stats'][r * ST_SIZE : (r + 1) * ST_SIZE]
    win = e1[(t >= window[0]) & (t <= window[1])]
    nan = math.nan
    has_theta = any(name.startswith('theta_hat') for name in batch.names[r])
    finite = bool(st[ST_NONFINITE] == 0.0 and np.all(np.isfinite(e1)))
    if k:
        peak = max(
            float(st[ST_MAX_ABS_X]),
            float(st[ST_MAX_ABS_V]),
            float(st[ST_MAX_ABS_U]),
            float(st[ST_MAX_ABS_THETA]),
            float(np.max(np.abs(e1))),
        )
    else:
        peak = 0.0

    def peak_of(idx: int, nan_idx: int) -> float:
        return nan if not k or st[nan_idx] else float(st[idx])

    out = metrics_dict(
        cfg.controller.method,
        t_end,
        window,
        k,
        e1,
        win,
        ns_to_s(dt_ns),
        (
            peak_of(ST_MAX_ABS_V, ST_NAN_V),
            peak_of(ST_MAX_ABS_U, ST_NAN_U),
            # No adaptive parameter (pid): NaN, as compute_metrics gives.
            peak_of(ST_MAX_THETA, ST_NAN_THETA) if has_theta else nan,
        ),
        bool(completed and finite and peak < bound),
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

    Each entry equals ``compute_metrics(simulate(cfg, t))`` over the run's window and bound,
    with ``note`` added when the run stopped early, as ``hyst sim`` prints it. Only ``e_1``
    is kept per step (8 bytes), the other signals are folded into running maxima.
    ``workers`` as for :func:`simulate_batch`.
    """
    batch = _pack(cfgs, t_end_s, full=False)
    batch.call(default_workers() if workers is None else workers)
    return [_member(lambda b, i: _metrics(b, i, t_end_s), batch, r) for r in range(len(cfgs))]


def warm_up() -> float:
    """
    Compile (or load from the on-disk cache) every kernel; return the seconds it took.

    Runs the plant kernels (:class:`~hyst_sim.plant.Plant`), every law
    (:class:`~adaptive_ctrl.controller.Controller`) and the closed loop (single, with
    progress, batch, metrics) once on tiny runs of every method, so later calls only run.
    """
    start = time.perf_counter()
    plant.warm_up()
    cfg = load_run_config()
    cfgs = [cfg.with_method(m.name) for m in METHODS]
    for member in cfgs:  # the controller node's step, per law
        Controller(member.controller).step(0.0, np.full(member.controller.order, 0.1), 1e-3)
    simulate_fast(cfg, 0.002)
    simulate_fast(cfg, 0.002, progress=lambda k, n: None)
    simulate_batch(cfgs, 0.002)
    simulate_batch(cfgs[:1], 0.002)
    simulate_batch_metrics(cfgs, 0.002)
    simulate_batch_metrics(cfgs, 0.002, workers=1)
    return time.perf_counter() - start
