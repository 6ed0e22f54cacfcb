"""
Command filters: the second-order filter (3.1)-(3.2) and the DSC first-order filter.

Both have explicit state and are advanced by the caller with a known period (forward Euler,
once per control period, as a digital controller does).
"""

from __future__ import annotations

import math


class SecondOrderCommandFilter:
    """
    Command filter (3.1)-(3.2) for one virtual control alpha.

        dchi_1/dt = omega_n chi_2
        dchi_2/dt = -2 tau omega_n chi_2 - omega_n (chi_1 - alpha)

    Outputs ``zeta_c = chi_1`` and ``dzeta_c/dt = omega_n chi_2`` (SPEC.md: not chi_2 alone).
    The state is initialised on first use with ``chi_1(0) = alpha(0)``, ``chi_2(0) = 0``.
    """

    def __init__(self, omega_n: float, tau: float) -> None:
        """Create the filter; ``omega_n > 0`` [rad/s], ``0 < tau <= 1``."""
        if not (math.isfinite(omega_n) and omega_n > 0.0):
            raise ValueError(f'filter omega_n must be finite and > 0, got {omega_n!r}')
        if not (math.isfinite(tau) and 0.0 < tau <= 1.0):
            raise ValueError(f'filter tau must be in (0, 1], got {tau!r}')
        self.omega_n = omega_n
        self.tau = tau
        self.chi_1 = 0.0
        self.chi_2 = 0.0
        self.initialised = False

    def reset(self) -> None:
        """Forget the state; the next ``initialise`` call sets it again."""
        self.chi_1 = 0.0
        self.chi_2 = 0.0
        self.initialised = False

    def state_or_initial(self, alpha: float) -> tuple[float, float]:
        """Return ``(chi_1, chi_2)``, or the initial state for ``alpha`` if not initialised."""
        if self.initialised:
            return self.chi_1, self.chi_2
        return alpha, 0.0

    def output(self, chi_1: float, chi_2: float) -> tuple[float, float]:
        """Return ``(zeta_c, dzeta_c/dt) = (chi_1, omega_n chi_2)`` for a filter state."""
        return chi_1, self.omega_n * chi_2

    def advanced(
        self, chi_1: float, chi_2: float, alpha: float, dt_s: float
    ) -> tuple[float, float]:
        """Return the state one forward-Euler step of ``dt_s`` after ``(chi_1, chi_2)``."""
        w = self.omega_n
        d1 = w * chi_2
        d2 = -2.0 * self.tau * w * chi_2 - w * (chi_1 - alpha)
        return chi_1 + dt_s * d1, chi_2 + dt_s * d2

    def outputs(self, alpha: float) -> tuple[float, float]:
        """Return ``(zeta_c, dzeta_c/dt)`` now (of the initial state for ``alpha`` if unset)."""
        return self.output(*self.state_or_initial(alpha))

    def next_state(self, alpha: float, dt_s: float) -> tuple[float, float]:
        """Return the state one forward-Euler step of ``dt_s`` on, with input ``alpha``."""
        return self.advanced(*self.state_or_initial(alpha), alpha, dt_s)

    def set_state(self, chi_1: float, chi_2: float) -> None:
        """Set the state (marks the filter initialised)."""
        self.chi_1, self.chi_2, self.initialised = chi_1, chi_2, True


class FirstOrderFilter:
    """
    DSC first-order filter ``T_f dchi/dt + chi = alpha`` (baseline reconstruction).

    Outputs ``chi`` and its derivative ``(alpha - chi) / T_f``.
    """

    def __init__(self, time_constant_s: float) -> None:
        """Create the filter with ``T_f > 0`` [s]."""
        if not (math.isfinite(time_constant_s) and time_constant_s > 0.0):
            raise ValueError(f'time_constant_s must be finite and > 0, got {time_constant_s!r}')
        self.time_constant_s = time_constant_s
        self.chi = 0.0
        self.initialised = False

    def reset(self) -> None:
        """Forget the state."""
        self.chi = 0.0
        self.initialised = False

    def state_or_initial(self, alpha: float) -> float:
        """Return ``chi``, or the initial state ``alpha`` if not initialised."""
        return self.chi if self.initialised else alpha

    def rate(self, chi: float, alpha: float) -> float:
        """Return ``dchi/dt = (alpha - chi) / T_f`` for a filter state ``chi``."""
        return (alpha - chi) / self.time_constant_s

    def outputs(self, alpha: float) -> tuple[float, float]:
        """Return ``(chi, dchi/dt)`` now (of the initial state for ``alpha`` if unset)."""
        chi = self.state_or_initial(alpha)
        return chi, self.rate(chi, alpha)

    def next_state(self, alpha: float, dt_s: float) -> tuple[float]:
        """Return the state one forward-Euler step of ``dt_s`` on, with input ``alpha``."""
        chi = self.state_or_initial(alpha)
        return (chi + dt_s * self.rate(chi, alpha),)

    def set_state(self, chi: float) -> None:
        """Set the state (marks the filter initialised)."""
        self.chi, self.initialised = chi, True
