"""
Bounds of the identified parameters, from the plant's parameter schema, and noise estimates.

Every fitted /plant parameter takes its bounds from :data:`hyst_sim.config.PLANT_PARAMS` (an
exclusive minimum becomes the next float above it); the gravity term ``m_1 g l`` has the
product of the bounds of ``link_mass_kg``, ``gravity_m_s2`` and ``link_length_m``, the initial
conditions those of ``initial_state``. The starting values come from the base configuration
(``config/paper.yaml`` unless another file is given), never from the bag.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from hyst_lab.identify.fitting import FreeParam
from hyst_lab.identify.names import GRAVITY_TERM
from hyst_node_common.paramspec import ParamSpec
from hyst_sim.config import PLANT_PARAMS

FloatArray = npt.NDArray[np.float64]
_BY_NAME = {spec.name: spec for spec in PLANT_PARAMS}
# Robust noise estimate: the MAD of a white sequence's second differences is
# MAD_TO_STD^-1 sqrt(6) sigma (a second difference of white noise has variance 6 sigma^2).
MAD_TO_STD = 1.4826
SECOND_DIFFERENCE_VARIANCE = 6.0
# Floor of a noise estimate, relative to the signal's range (noise-free, smooth data).
NOISE_FLOOR_REL = 1e-9


def spec_bounds(spec: ParamSpec) -> tuple[float, float]:
    """Return the (lower, upper) bounds of a schema entry as floats for the optimiser."""
    lo = -math.inf if spec.minimum is None else float(spec.minimum)
    hi = math.inf if spec.maximum is None else float(spec.maximum)
    if spec.exclusive_minimum:
        lo = float(np.nextafter(lo, math.inf))
    return lo, hi


def plant_bounds(name: str) -> tuple[float, float]:
    """Return the bounds of the fitted parameter ``name`` (see the module docstring)."""
    if name == GRAVITY_TERM:
        hi = 1.0
        for part in ('link_mass_kg', 'gravity_m_s2', 'link_length_m'):
            hi *= spec_bounds(_BY_NAME[part])[1]
        return 0.0, hi
    if name in _BY_NAME:
        return spec_bounds(_BY_NAME[name])
    return spec_bounds(_BY_NAME['initial_state'])


def free_param(
    name: str, unit: str, start: float, scale: float | None = None, nuisance: bool = False
) -> FreeParam:
    """Return the FreeParam ``name`` with the schema's bounds; scale default ``|start|``."""
    lo, hi = plant_bounds(name)
    size = abs(start) if scale is None else scale
    return FreeParam(
        name, unit, min(max(start, lo), hi), lo, hi, size if size > 0.0 else 1.0, nuisance
    )


def noise_std(x: FloatArray) -> float:
    """
    Return a robust estimate of the white measurement noise on the sampled signal ``x``.

    From the median absolute deviation of the second differences, which a smooth signal
    sampled fast leaves nearly zero; at least NOISE_FLOOR_REL of the signal's range, so
    that noise-free data still gives a finite weight.
    """
    d2 = np.diff(np.asarray(x, dtype=np.float64), 2)
    floor = NOISE_FLOOR_REL * max(float(np.ptp(x)) if x.size else 0.0, 1e-300)
    if d2.size == 0:
        return floor
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    return max(MAD_TO_STD * mad / math.sqrt(SECOND_DIFFERENCE_VARIANCE), floor)
