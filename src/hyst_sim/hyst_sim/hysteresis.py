"""
Backlash-like hysteresis, paper eq. (2.2), with its exact rate-independent update.

The model between the controller output ``v`` and the plant input ``u`` is

    du/dt = m |dv/dt| (gamma v - u) + c dv/dt,     gamma > c > 0.

Along a monotone stretch of ``v`` from ``v0`` to ``v1`` (s = sign(v1 - v0), lambda = m s,
K = (c - gamma) / lambda) the solution is

    u(v1) = gamma v1 + K + (u0 - gamma v0 - K) exp(-lambda (v1 - v0)),

so a zero-order-held command needs no stiff ODE: the map is applied at each change of ``v``
and ``u`` stays constant while ``v`` is held. The map, compiled, and the element that holds
``(u, v)`` are :mod:`hyst_sim.models.backlash`; this module holds the constants (no numba).
"""

from __future__ import annotations

from dataclasses import dataclass
import math


@dataclass(frozen=True)
class HysteresisParams:
    """
    Constants of the backlash-like hysteresis (2.2).

    :param m: rate of approach to the lines ``u = gamma v +- const`` (paper ``m``), > 0.
    :param gamma: slope of the lines (paper ``gamma``), > c.
    :param c: slope inside the loop (paper ``c``), > 0.
    :param u0: initial output ``u(0)``.
    :param v0: initial input ``v(0)``.
    """

    m: float
    gamma: float
    c: float
    u0: float = 0.0
    v0: float = 0.0

    def __post_init__(self) -> None:
        """Validate the constants; raise ValueError naming the offending one."""
        for name in ('m', 'gamma', 'c', 'u0', 'v0'):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f'hysteresis {name} must be finite, got {value!r}')
        if self.m <= 0.0:
            raise ValueError(f'hysteresis m must be > 0, got {self.m!r}')
        if self.c <= 0.0:
            raise ValueError(f'hysteresis c must be > 0, got {self.c!r}')
        if self.gamma <= self.c:
            raise ValueError(f'hysteresis gamma must be > c (gamma={self.gamma!r}, c={self.c!r})')

    @property
    def offset_bound(self) -> float:
        """Return the bound (gamma - c) / m that ``|u - gamma v|`` approaches on monotone moves."""
        return (self.gamma - self.c) / self.m
