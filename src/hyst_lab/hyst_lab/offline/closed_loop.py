"""
The one closed loop, compiled: the controller's law and the plant, step after step.

It compiles once per law and model (their ``Params`` types select their steps) and is cached
on disk, dropped when a file it is compiled from changes
(:func:`hyst_node_common.numba_jit.guard_cache`); the tests check it against a numpy closed
loop (tests/support/oracle).
"""

from __future__ import annotations

import math
import sys
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from adaptive_ctrl import laws
from adaptive_ctrl.laws import control_step
from adaptive_ctrl.laws.common import flatten, LIMITED
from hyst_node_common import numba_jit
from hyst_node_common.numba_jit import guard_cache, kernel
from hyst_sim import plant
from hyst_sim.models import kernel_sources as plant_sources
from hyst_sim.plant import PLANT_OK, plant_step, PlantParams, PlantState

FloatArray = npt.NDArray[np.float64]

# Run status codes (controller codes 2-4 pass through).
RUN_OK = 0
RUN_BOUND = 10  # a signal reached signal_bound (the sample is kept)
RUN_PLANT_DOMAIN = 11  # the readable plant raises ValueError('math domain error')


class RunStats(NamedTuple):
    """The running statistics of the metrics mode, one value each (NaN seen: 1.0)."""

    max_abs_x: FloatArray
    max_abs_v: FloatArray
    max_abs_u: FloatArray
    max_abs_theta: FloatArray
    max_theta: FloatArray
    nonfinite: FloatArray
    nan_v: FloatArray
    nan_u: FloatArray
    nan_theta: FloatArray


def new_stats() -> RunStats:
    """Return the statistics before the first step."""
    stats = RunStats(*(np.zeros(1) for _ in RunStats._fields))
    stats.max_theta[0] = -math.inf
    return stats


@kernel
def run_steps(
    pp: PlantParams,
    ps: PlantState,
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
    y_rec: FloatArray,
    v_rec: FloatArray,
    u_rec: FloatArray,
    f_rec: FloatArray,
    nf: int,
    e1_rec: FloatArray,
    stats: RunStats,
    tab: FloatArray,
    rtab: FloatArray,
) -> tuple[int, int, float, bool]:
    """
    Run steps ``k0 <= k < k1`` of one closed loop; return ``(status, samples, aux, swapped)``.

    At ``t_k = k dt_ns / 1e9`` the law (constants ``law``, reference ``ref``, state ``cs``,
    next state ``cw``, diagnostics ``d``; :func:`adaptive_ctrl.laws.control_step`) computes
    ``v`` from what the sensor measured (``ps.y``), and the plant ``pp``
    (:func:`hyst_sim.plant.plant_step`, ``work`` its scratch) applies it over the period; the
    run stops early when the controller diverges, the state is not finite or a signal reaches
    ``bound``. The statistics and ``e_1 = zeta_1 - zeta_d`` are of the true state ``ps.x``.
    ``full``: record time, true and measured state, v, u and the ``nf`` diagnostics of step k
    at row k of the flat ``*_rec`` arrays; otherwise only ``e1_rec`` and ``stats``.
    ``swapped``: the state is in ``cw`` on return; ``aux``: the controller's ``v`` for
    ``BAD_V``. ``tab``, ``rtab``: the disturbance and reference tables from step 0
    (:mod:`hyst_lab.offline.tables`), or empty.
    """
    x = ps.x
    y = ps.y
    n = x.shape[0]
    stride = 3 * pp.substeps
    dt_s = dt_ns / 1e9
    # Running statistics of the metrics mode, kept in locals (no array traffic per step).
    mx_x = stats.max_abs_x[0]
    mx_v = stats.max_abs_v[0]
    mx_u = stats.max_abs_u[0]
    mx_abs_th = stats.max_abs_theta[0]
    mx_th = stats.max_theta[0]
    nonfinite = stats.nonfinite[0] != 0.0
    nan_v = stats.nan_v[0] != 0.0
    nan_u = stats.nan_u[0] != 0.0
    nan_th = stats.nan_theta[0] != 0.0
    status, samples, aux, swapped = RUN_OK, k1, 0.0, False
    for k in range(k0, k1):
        t_s = (k * dt_ns) / 1e9
        st, v = control_step(law, ref, cs, cw, t_s, y, dt_s, d, rtab, 2 * k)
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
                y_rec[k * n + i] = y[i]
            else:
                if abs(xi) > mx_x:
                    mx_x = abs(xi)
                if not math.isfinite(xi):
                    nonfinite = True
        if plant_step(pp, ps, v, t_s, dt_s, work, tab, k * stride) != PLANT_OK:
            status, samples = RUN_PLANT_DOMAIN, k
            break
        u = ps.actuator[0]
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
        stats.max_abs_x[0] = mx_x
        stats.max_abs_v[0] = mx_v
        stats.max_abs_u[0] = mx_u
        stats.max_abs_theta[0] = mx_abs_th
        stats.max_theta[0] = mx_th
        stats.nonfinite[0] = 1.0 if nonfinite else 0.0
        stats.nan_v[0] = 1.0 if nan_v else 0.0
        stats.nan_u[0] = 1.0 if nan_u else 0.0
        stats.nan_theta[0] = 1.0 if nan_th else 0.0
    return status, samples, aux, swapped


# The loop is compiled with the kernels of plant and controller and their binding.
guard_cache(sys.modules[__name__], (plant, numba_jit, *plant_sources(), *laws.kernel_sources()))
# The loop of a law from outside the project (adaptive_ctrl.laws.uncached: not cached).
run_steps_uncached = laws.uncached(
    run_steps, control_step=laws.control_step_uncached, flatten=laws.flatten_uncached
)
