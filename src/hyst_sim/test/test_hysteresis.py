"""Smoke test: the backlash-like hysteresis (2.2) gives its known closed-form answers."""

import math

from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.models.backlash import backlash_map, BacklashHysteresis

# The paper's example (section 4): m = 1, gamma = 4.125, c = 0.432.
PARAMS = HysteresisParams(m=1.0, gamma=4.125, c=0.432)


def test_long_increase_approaches_the_upper_line() -> None:
    """Return u = gamma v - (gamma - c) / m after a long monotone increase from (0, 0)."""
    v = 30.0
    expected = PARAMS.gamma * v - PARAMS.offset_bound
    assert math.isclose(backlash_map(PARAMS, 0.0, 0.0, v), expected, rel_tol=1e-12)


def test_slope_inside_the_loop_is_c() -> None:
    """Start a move from u = gamma v with slope c (the slope inside the loop)."""
    dv = 1e-7
    slope = backlash_map(PARAMS, 0.0, 0.0, dv) / dv
    assert math.isclose(slope, PARAMS.c, rel_tol=1e-5)


def test_reversal_keeps_the_output_continuous() -> None:
    """Keep u where it was when the input reverses, and reset to the initial state."""
    element = BacklashHysteresis(PARAMS)
    up = element.apply(2.0)
    assert element.apply(2.0) == up
    assert math.isclose(element.apply(2.0 - 1e-9), up, abs_tol=1e-6)
    element.reset()
    assert (element.u, element.v) == (0.0, 0.0)
