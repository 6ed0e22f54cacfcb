"""
Reference trajectories zeta_d(t) with their time derivative (Assumption 1: smooth, bounded).

The paper's reference is ``0.5 sin 2t`` (SPEC.md): a :class:`SumOfSines` with one term. The
compiled laws evaluate the same formulas in ``adaptive_ctrl.laws.common.reference_eval``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
from typing import Protocol

from adaptive_ctrl.config import ControllerConfig


class Reference(Protocol):
    """A reference trajectory."""

    def __call__(self, t_s: float) -> tuple[float, float]:
        """Return ``(zeta_d(t), dzeta_d/dt(t))``."""
        ...


@dataclass(frozen=True)
class SumOfSines:
    """``zeta_d = offset + sum_j A_j sin(w_j t + phi_j)`` [rad]."""

    amplitudes: tuple[float, ...]
    frequencies_rad_s: tuple[float, ...]
    phases_rad: tuple[float, ...]
    offset: float = 0.0

    def __post_init__(self) -> None:
        """Check that the term arrays have equal lengths."""
        n = len(self.amplitudes)
        if len(self.frequencies_rad_s) != n or len(self.phases_rad) != n:
            raise ValueError(
                'reference amplitudes, frequencies and phases must have equal lengths, got '
                f'{n}, {len(self.frequencies_rad_s)}, {len(self.phases_rad)}'
            )

    def __call__(self, t_s: float) -> tuple[float, float]:
        """Return the value and derivative at ``t_s``."""
        r = self.offset
        dr = 0.0
        for a, w, p in zip(self.amplitudes, self.frequencies_rad_s, self.phases_rad):
            r += a * math.sin(w * t_s + p)
            dr += a * w * math.cos(w * t_s + p)
        return r, dr


@dataclass(frozen=True)
class SmoothStep:
    """
    Step from ``offset`` to ``offset + height`` at ``start_s`` with a cosine ramp.

    The ramp lasts ``rise_s`` (> 0) so that the derivative stays bounded, as Assumption 1
    requires: ``zeta_d = offset + height (1 - cos(pi s)) / 2`` with ``s = (t - start)/rise``.
    """

    height: float
    start_s: float
    rise_s: float
    offset: float = 0.0

    def __post_init__(self) -> None:
        """Check the ramp length."""
        if not self.rise_s > 0.0:
            raise ValueError(f'step rise_s must be > 0, got {self.rise_s!r}')

    def __call__(self, t_s: float) -> tuple[float, float]:
        """Return the value and derivative at ``t_s``."""
        s = (t_s - self.start_s) / self.rise_s
        if s <= 0.0:
            return self.offset, 0.0
        if s >= 1.0:
            return self.offset + self.height, 0.0
        r = self.offset + 0.5 * self.height * (1.0 - math.cos(math.pi * s))
        dr = 0.5 * self.height * math.pi * math.sin(math.pi * s) / self.rise_s
        return r, dr


def make_reference(
    kind: str,
    amplitudes: Sequence[float],
    frequencies_rad_s: Sequence[float],
    phases_rad: Sequence[float],
    offset: float,
    step_height: float,
    step_start_s: float,
    step_rise_s: float,
) -> Reference:
    """Build the reference named by ``kind`` ('sine', 'sum_of_sines' or 'step')."""
    if kind in ('sine', 'sum_of_sines'):
        if kind == 'sine' and len(amplitudes) != 1:
            raise ValueError(f"reference 'sine' takes one term, got {len(amplitudes)}")
        return SumOfSines(tuple(amplitudes), tuple(frequencies_rad_s), tuple(phases_rad), offset)
    if kind == 'step':
        return SmoothStep(step_height, step_start_s, step_rise_s, offset)
    raise ValueError(f'unknown reference kind {kind!r} (sine, sum_of_sines, step)')


def reference_of(cfg: ControllerConfig) -> Reference:
    """Build the reference of the ``reference_*`` parameters of ``cfg``."""
    return make_reference(
        cfg.reference_kind,
        cfg.reference_amplitudes_rad,
        cfg.reference_frequencies_rad_s,
        cfg.reference_phases_rad,
        cfg.reference_offset_rad,
        cfg.reference_step_height_rad,
        cfg.reference_step_start_s,
        cfg.reference_step_rise_s,
    )
