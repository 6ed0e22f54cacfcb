"""
The backlash-like hysteresis (2.2), compiled: its exact map and the element holding (u, v).

See :mod:`hyst_sim.hysteresis` for the model and its constants. No ROS.
"""

from __future__ import annotations

import math
import sys

from hyst_node_common import numba_jit
from hyst_node_common.numba_jit import c_exp, guard_cache, kernel
from hyst_sim.hysteresis import HysteresisParams


@kernel
def backlash_step(m: float, gamma: float, c: float, u0: float, v0: float, v1: float) -> float:
    """
    Return ``u`` after ``v`` moves monotonically from ``v0`` to ``v1``, starting at ``u0``.

    The exact solution of (2.2) on a monotone stretch, ``lambda = m sign(v1 - v0)``,
    ``K = (c - gamma) / lambda`` (:mod:`hyst_sim.hysteresis`).
    """
    dv = v1 - v0
    if dv == 0.0:
        return u0
    lam = m if dv > 0.0 else -m
    k_off = (c - gamma) / lam
    return gamma * v1 + k_off + (u0 - gamma * v0 - k_off) * c_exp(-lam * dv)


def backlash_map(params: HysteresisParams, u0: float, v0: float, v1: float) -> float:
    """Return :func:`backlash_step` of the constants ``params``."""
    return float(backlash_step(params.m, params.gamma, params.c, u0, v0, v1))


class BacklashHysteresis:
    """Stateful backlash-like hysteresis holding ``(u, last v)``."""

    def __init__(self, params: HysteresisParams) -> None:
        """Create the element in its initial state ``(u0, v0)``."""
        self.params = params
        self._u = params.u0
        self._v = params.v0

    @property
    def u(self) -> float:
        """Return the current output (plant input torque)."""
        return self._u

    @property
    def v(self) -> float:
        """Return the last input (controller output)."""
        return self._v

    def reset(self) -> None:
        """Restore the initial state."""
        self._u = self.params.u0
        self._v = self.params.v0

    def apply(self, v: float) -> float:
        """
        Move the input to ``v`` (one monotone stretch) and return the output ``u``.

        :raises ValueError: if ``v`` is not finite (the state is left unchanged).
        """
        if not math.isfinite(v):
            raise ValueError(f'hysteresis input must be finite, got {v!r}')
        self._u = backlash_map(self.params, self._u, self._v, v)
        self._v = v
        return self._u


# Last, once the kernel is defined: it compiles with numba_jit's options and C functions.
guard_cache(sys.modules[__name__], (numba_jit,))
