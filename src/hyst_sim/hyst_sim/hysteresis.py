"""
Backlash-like hysteresis, paper eq. (2.2), with its exact rate-independent update.

The model between the controller output ``v`` and the plant input ``u`` is

    du/dt = m |dv/dt| (gamma v - u) + c dv/dt,     gamma > c > 0.

Along a monotone stretch of ``v`` from ``v0`` to ``v1`` (s = sign(v1 - v0), lambda = m s,
K = (c - gamma) / lambda) the solution is

    u(v1) = gamma v1 + K + (u0 - gamma v0 - K) exp(-lambda (v1 - v0)),

so a zero-order-held command needs no stiff ODE: the map is applied at each change of ``v``
and ``u`` stays constant while ``v`` is held.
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


def backlash_map(params: HysteresisParams, u0: float, v0: float, v1: float) -> float:
    """
    Return ``u`` after ``v`` moves monotonically from ``v0`` to ``v1`` starting at ``u0``.

    This is the exact solution of (2.2) on a monotone stretch (see the module docstring).
    """
    dv = v1 - v0
    if dv == 0.0:
        return u0
    lam = params.m if dv > 0.0 else -params.m
    k_off = (params.c - params.gamma) / lam
    return params.gamma * v1 + k_off + (u0 - params.gamma * v0 - k_off) * math.exp(-lam * dv)


class BacklashHysteresis:
    """
    Stateful backlash-like hysteresis holding ``(u, last v)``.

    ``apply(v)`` moves the input to ``v`` (one monotone stretch from the last input) and
    returns the new output; ``reset()`` restores the initial state.
    """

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
        Move the input to ``v`` and return the output ``u``.

        :raises ValueError: if ``v`` is not finite (the state is left unchanged).
        """
        if not math.isfinite(v):
            raise ValueError(f'hysteresis input must be finite, got {v!r}')
        self._u = backlash_map(self.params, self._u, self._v, v)
        self._v = v
        return self._u
