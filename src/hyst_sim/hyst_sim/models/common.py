"""
What the compiled plant models share: their status codes and the disturbance's sines.

No ROS.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from hyst_node_common.numba_jit import c_sin, kernel

FloatArray = npt.NDArray[np.float64]

OK = 0
DOMAIN_ERROR = 1  # a stage reached an infinite angle (Python's math.sin raises there)


@kernel
def stage_sines(freq: float, t: float, h: float) -> tuple[float, float, float]:
    """Return ``sin(w t)`` at the RK4 stage times ``t``, ``t + h / 2``, ``t + h``."""
    return c_sin(freq * t), c_sin(freq * (t + 0.5 * h)), c_sin(freq * (t + h))


@kernel
def disturbance_table(
    freq: float, dt_ns: int, substeps: int, k0: int, k1: int, out: FloatArray
) -> None:
    """
    Write ``sin(w t)`` at the RK4 stage times of steps ``k0 <= k < k1`` to ``out``.

    Row ``(k - k0) * substeps + j`` holds the values at ``t``, ``t + h / 2`` and ``t + h`` with
    ``t = t_k + j h``, ``t_k = k dt_ns / 1e9``, ``h = (dt_ns / 1e9) / substeps``: the floats a
    model computes itself, shared by the runs of a batch with the same frequency and period.
    """
    dt_s = dt_ns / 1e9
    h = dt_s / substeps
    for k in range(k0, k1):
        t_s = (k * dt_ns) / 1e9
        for j in range(substeps):
            o = 3 * ((k - k0) * substeps + j)
            out[o], out[o + 1], out[o + 2] = stage_sines(freq, t_s + j * h, h)
