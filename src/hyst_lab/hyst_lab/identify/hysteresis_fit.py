"""
The hysteresis fit: m, gamma, c and u0 of (2.2) from the command v and the measured effort u.

Output error: the hysteresis element (its exact rate-independent update,
:class:`~hyst_sim.models.backlash.BacklashHysteresis`) is driven by the recorded commands, which
are exact, from its state before the first sample, and its output is compared with the measured
effort, weighted by the effort's noise estimate. Each segment has its own initial output: the
plant's ``hysteresis_u0`` for the first segment if it starts at its bag's start (the input before
it is the ``hysteresis_v0`` of the bag's run record; a bag without one starts at rest at its
first command, see :class:`~hyst_lab.identify.data.Segment`), an initial condition otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from hyst_lab.identify.data import Segment
from hyst_lab.identify.fitting import fit, FitResult, FreeParam
from hyst_lab.identify.names import U0_NAME
from hyst_lab.identify.schema import free_param, noise_std, plant_bounds
from hyst_sim.config import PlantConfig
from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.models.backlash import BacklashHysteresis

FloatArray = npt.NDArray[np.float64]
# Residual of an infeasible trial (gamma <= c): far worse than any feasible one.
INFEASIBLE_RESIDUAL = 1e8


def simulate_hysteresis(
    m: float, gamma: float, c: float, u_init: float, v_init: float, v: FloatArray
) -> FloatArray:
    """
    Return the outputs u_k of the hysteresis driven by the commands ``v`` from (u_init, v_init).

    :raises ValueError: for constants that HysteresisParams refuses (e.g. gamma <= c).
    """
    element = BacklashHysteresis(HysteresisParams(m=m, gamma=gamma, c=c, u0=u_init, v0=v_init))
    apply = element.apply
    return np.fromiter((apply(x) for x in v.tolist()), dtype=np.float64, count=v.size)


def initial_name(index: int, seg: Segment) -> str:
    """Return the name of segment ``index``'s initial hysteresis output."""
    return U0_NAME if index == 0 and seg.at_start else f'u_init[{index}]'


def hysteresis_params(segments: Sequence[Segment], base: PlantConfig) -> list[FreeParam]:
    """Return the free parameters: m, gamma, c, then one initial output per segment."""
    scale_u = (base.hysteresis_gamma - base.hysteresis_c) / base.hysteresis_m
    out = [
        free_param('hysteresis_m', '', base.hysteresis_m),
        free_param('hysteresis_gamma', '', base.hysteresis_gamma),
        free_param('hysteresis_c', '', base.hysteresis_c),
    ]
    for i, seg in enumerate(segments):
        name = initial_name(i, seg)
        start = base.hysteresis_u0 if seg.u_before is None else seg.u_before
        lo, hi = plant_bounds(U0_NAME)
        out.append(
            FreeParam(name, 'N m', min(max(start, lo), hi), lo, hi, scale_u, name != U0_NAME)
        )
    return out


def simulate_segments(x: FloatArray, segments: Sequence[Segment]) -> list[FloatArray]:
    """Return each segment's simulated u for the parameter vector ``x`` (m, gamma, c, u_i)."""
    m, gamma, c = float(x[0]), float(x[1]), float(x[2])
    return [
        simulate_hysteresis(m, gamma, c, float(x[3 + i]), seg.v_before, seg.v)
        for i, seg in enumerate(segments)
    ]


class HysteresisProblem:
    """The weighted output errors of the hysteresis on some segments."""

    def __init__(self, segments: Sequence[Segment]) -> None:
        """Weigh each segment's effort by its noise estimate."""
        self.segments = list(segments)
        self.weights = [1.0 / noise_std(seg.u) for seg in self.segments]
        self.size = sum(seg.samples for seg in self.segments)

    def simulate(self, x: FloatArray) -> list[FloatArray] | None:
        """Return each segment's simulated u, None for infeasible constants (gamma <= c)."""
        try:
            return simulate_segments(x, self.segments)
        except ValueError:
            return None

    def residuals(self, x: FloatArray, sims: list[FloatArray] | None) -> FloatArray:
        """Return the weighted errors of the simulated ``sims`` (of ``x``)."""
        if sims is None:
            return np.full(self.size, INFEASIBLE_RESIDUAL)
        r = np.concatenate(
            [(s - seg.u) * w for s, seg, w in zip(sims, self.segments, self.weights)]
        )
        return np.where(np.isfinite(r), r, INFEASIBLE_RESIDUAL)  # exp overflow of a wild trial


def fit_hysteresis(
    segments: Sequence[Segment], base: PlantConfig, held: Sequence[str] = ()
) -> FitResult:
    """
    Fit m, gamma, c and the initial outputs to the segments (see the module docstring).

    ``held``: names kept at their starting value (the base configuration's).
    """
    problem = HysteresisProblem(segments)

    def residuals(x: FloatArray) -> FloatArray:
        return problem.residuals(x, problem.simulate(x))

    return fit(residuals, hysteresis_params(segments, base), held=held)
