"""
The ideal plant of the class, compiled: ``dzeta_i = g_i zeta_{i+1}``, ``dzeta_n = g_n u``.

No f_i, no disturbance. :func:`integrate` takes ``substeps`` classical RK4 steps (the stages
of :mod:`hyst_sim.models.arm`) over an array state, its stages in ``work``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from hyst_node_common.numba_jit import kernel
from hyst_sim.models.common import OK
from hyst_sim.plants import IntegratorChain

FloatArray = npt.NDArray[np.float64]


class Params(NamedTuple):
    """The gains g_i."""

    gains: FloatArray


def make_params(model: IntegratorChain) -> Params:
    """Return the constants of a readable integrator chain."""
    return Params(np.asarray(model.gains, dtype=np.float64))


@kernel
def _rates(p: Params, x: FloatArray, u: float, out: FloatArray) -> None:
    """Write ``g_i x_{i+1}`` and ``g_n u`` to ``out``."""
    n = x.shape[0]
    for i in range(n - 1):
        out[i] = p.gains[i] * x[i + 1]
    out[n - 1] = p.gains[n - 1] * u


@kernel
def integrate(
    p: Params,
    x: FloatArray,
    u: float,
    t: float,
    dt: float,
    substeps: int,
    work: FloatArray,
    tab: FloatArray,
    to: int,
) -> int:
    """Integrate ``x`` in place from ``t`` over ``dt`` with ``u`` held; return ``OK``."""
    n = x.shape[0]
    h = dt / substeps
    k1 = work[0:n]
    k2 = work[n : 2 * n]
    k3 = work[2 * n : 3 * n]
    k4 = work[3 * n : 4 * n]
    stage = work[4 * n : 5 * n]
    for _ in range(substeps):
        _rates(p, x, u, k1)
        for i in range(n):
            stage[i] = x[i] + (0.5 * h) * k1[i]
        _rates(p, stage, u, k2)
        for i in range(n):
            stage[i] = x[i] + (0.5 * h) * k2[i]
        _rates(p, stage, u, k3)
        for i in range(n):
            stage[i] = x[i] + h * k3[i]
        _rates(p, stage, u, k4)
        for i in range(n):
            x[i] = x[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return OK
