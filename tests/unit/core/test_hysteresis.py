"""
Backlash-like hysteresis (2.2): the exact map against numerical integration, and its properties.

Reference integrators used here (independent of the module under test):

- in the v-parameterisation, du/dv = m sgn(dv) (gamma v - u) + c on a monotone stretch;
- in time, du/dt = m |dv/dt| (gamma v - u) + c dv/dt for a smooth v(t) (RK4, turning points
  of v on step boundaries so that |dv/dt| is smooth inside every step).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.models.backlash import backlash_map, BacklashHysteresis

PAPER = HysteresisParams(m=1.0, gamma=4.125, c=0.432)


def rk4_in_v(p: HysteresisParams, u0: float, v0: float, v1: float, steps: int) -> float:
    """Integrate du/dv = m s (gamma v - u) + c from v0 to v1 with RK4 (s = sign(v1 - v0))."""
    if v1 == v0:
        return u0
    s = 1.0 if v1 > v0 else -1.0

    def f(v: float, u: float) -> float:
        return p.m * s * (p.gamma * v - u) + p.c

    h = (v1 - v0) / steps
    u, v = u0, v0
    for j in range(steps):
        v = v0 + j * h
        k1 = f(v, u)
        k2 = f(v + 0.5 * h, u + 0.5 * h * k1)
        k3 = f(v + 0.5 * h, u + 0.5 * h * k2)
        k4 = f(v + h, u + h * k3)
        u += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return u


def random_path(rng: np.random.Generator, segments: int, v_start: float = 0.0) -> list[float]:
    """Return vertices of a piecewise-linear path whose segments alternate in direction."""
    path = [v_start]
    direction = 1.0 if rng.random() < 0.5 else -1.0
    for _ in range(segments):
        path.append(path[-1] + direction * rng.uniform(0.05, 3.0))
        direction = -direction
    return path


@pytest.mark.parametrize('seed', [0, 1, 2, 3])
def test_exact_map_matches_rk4_in_v_along_random_paths(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = HysteresisParams(
        m=rng.uniform(0.3, 3.0),
        gamma=4.125,
        c=rng.uniform(0.1, 4.0),
        u0=rng.uniform(-3, 3),
        v0=rng.uniform(-1, 1),
    )
    path = random_path(rng, 7, p.v0)
    hyst = BacklashHysteresis(p)
    u_ref = p.u0
    for v_prev, v_next in zip(path[:-1], path[1:]):
        u_ref = rk4_in_v(p, u_ref, v_prev, v_next, steps=2000)
        u_exact = hyst.apply(v_next)
        assert u_exact == pytest.approx(u_ref, abs=1e-6)
        assert hyst.v == v_next and hyst.u == u_exact


def test_backlash_map_known_answers() -> None:
    p = PAPER
    # No move: no change.
    assert backlash_map(p, 1.7, 0.3, 0.3) == 1.7
    # Starting on the ascending line u = gamma v - (gamma - c)/m the output stays on it.
    d = p.offset_bound
    assert d == pytest.approx((4.125 - 0.432) / 1.0)
    assert backlash_map(p, p.gamma * 0.2 - d, 0.2, 1.5) == pytest.approx(
        p.gamma * 1.5 - d, abs=1e-12
    )
    # ... and on the descending line u = gamma v + (gamma - c)/m when v decreases.
    assert backlash_map(p, p.gamma * 0.2 + d, 0.2, -1.5) == pytest.approx(
        p.gamma * -1.5 + d, abs=1e-12
    )
    # Closed form from u = v = 0, increasing: u(v) = gamma v - D (1 - exp(-m v)).
    for v1 in (0.01, 0.5, 2.0):
        assert backlash_map(p, 0.0, 0.0, v1) == pytest.approx(
            p.gamma * v1 - d * (1.0 - math.exp(-p.m * v1)), abs=1e-12
        )
    # Small move: slope du/dv = c when u = gamma v (inside the loop, slope c).
    dv = 1e-7
    assert (backlash_map(p, 0.0, 0.0, dv) - 0.0) / dv == pytest.approx(p.c, rel=1e-5)


def rk4_in_time(
    p: HysteresisParams, amp: float, omega: float, quarters: int, steps_per_quarter: int
) -> list[float]:
    """
    Integrate (2.2) in time for v(t) = amp sin(omega t); return u at each quarter period.

    Turning points t = (pi/2 + j pi)/omega lie on step boundaries.
    """

    def rhs(t: float, u: float) -> float:
        v = amp * math.sin(omega * t)
        dv = amp * omega * math.cos(omega * t)
        return p.m * abs(dv) * (p.gamma * v - u) + p.c * dv

    h = (math.pi / 2.0 / omega) / steps_per_quarter
    u = p.u0
    out = []
    for q in range(quarters):
        t0 = q * (math.pi / 2.0 / omega)
        for j in range(steps_per_quarter):
            t = t0 + j * h
            k1 = rhs(t, u)
            k2 = rhs(t + 0.5 * h, u + 0.5 * h * k1)
            k3 = rhs(t + 0.5 * h, u + 0.5 * h * k2)
            k4 = rhs(t + h, u + h * k3)
            u += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out.append(u)
    return out


def test_rate_independence_in_time_integration_and_agreement_with_exact_map() -> None:
    p = PAPER
    amp, quarters = 1.3, 9
    slow = rk4_in_time(p, amp, omega=1.0, quarters=quarters, steps_per_quarter=3000)
    fast = rk4_in_time(p, amp, omega=7.0, quarters=quarters, steps_per_quarter=1100)
    # The exact map at the quarter points: 0 -> A -> 0 -> -A -> 0 -> A ...
    v_quarter = [amp * math.sin((q + 1) * math.pi / 2.0) for q in range(quarters)]
    hyst = BacklashHysteresis(p)
    exact = [hyst.apply(0.0 if abs(v) < 1e-15 else v) for v in v_quarter]
    np.testing.assert_allclose(slow, fast, rtol=0, atol=1e-8)
    np.testing.assert_allclose(slow, exact, rtol=0, atol=1e-8)
    np.testing.assert_allclose(fast, exact, rtol=0, atol=1e-8)


@pytest.mark.parametrize('seed', [10, 11])
def test_rate_independence_of_exact_map(seed: int) -> None:
    """Traversing the same path with coarse or fine sampling gives the same output."""
    rng = np.random.default_rng(seed)
    path = random_path(rng, 6)
    coarse, fine = BacklashHysteresis(PAPER), BacklashHysteresis(PAPER)
    for a, b in zip(path[:-1], path[1:]):
        u_c = coarse.apply(b)
        for v in np.linspace(a, b, 257)[1:]:
            u_f = fine.apply(float(v))
        assert u_f == pytest.approx(u_c, abs=1e-12)
        # Holding the input (repeated identical v) leaves the output unchanged.
        assert fine.apply(b) == u_f


@pytest.mark.parametrize('seed', [20, 21, 22])
def test_offset_u_minus_gamma_v_stays_bounded(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = HysteresisParams(
        m=rng.uniform(0.5, 2.0),
        gamma=4.125,
        c=0.432,
        u0=rng.uniform(-20, 20),
        v0=rng.uniform(-1, 1),
    )
    bound = max(abs(p.u0 - p.gamma * p.v0), (p.gamma - p.c) / p.m) + 1e-9
    hyst = BacklashHysteresis(p)
    # Random walk with random step sizes (many reversals, some long monotone stretches).
    v = p.v0
    worst = 0.0
    for _ in range(3000):
        v += rng.normal(0.0, 0.3) if rng.random() < 0.9 else rng.normal(0.0, 4.0)
        u = hyst.apply(v)
        worst = max(worst, abs(u - p.gamma * v))
        assert abs(u - p.gamma * v) <= bound
    # The bound is approached (not loose): long moves drive |u - gamma v| to (gamma - c)/m.
    u = hyst.apply(v + 40.0)
    assert abs(u - p.gamma * (v + 40.0)) == pytest.approx(p.offset_bound, rel=1e-9)


def triangle_samples(amp: float, per_quarter: int, cycles: int) -> list[float]:
    """Return a sampled triangle wave 0 -> A -> 0 -> -A -> 0, repeated."""
    quarter = [amp * (j + 1) / per_quarter for j in range(per_quarter)]
    one = (
        quarter + [amp - x for x in quarter] + [-x for x in quarter] + [-amp + x for x in quarter]
    )
    return one * cycles


def test_periodic_input_converges_to_closed_loop_with_known_contraction() -> None:
    """
    Check the contraction onto the limit cycle and the loop's peak value.

    Each full cycle of a triangle wave of amplitude A contracts the deviation from the
    limit cycle by exactly exp(-4 m A) (the map is affine in u with that slope), and at the
    positive peak the limit cycle has u = gamma A - D tanh(m A), D = (gamma - c)/m.
    """
    p = HysteresisParams(m=1.0, gamma=4.125, c=0.432)
    amp, per_quarter, cycles = 0.4, 25, 30
    hyst = BacklashHysteresis(p)
    samples = triangle_samples(amp, per_quarter, cycles)
    us = np.array([hyst.apply(v) for v in samples]).reshape(cycles, 4 * per_quarter)
    diffs = np.abs(np.diff(us, axis=0)).max(axis=1)
    ratios = diffs[1:6] / diffs[:5]
    np.testing.assert_allclose(ratios, math.exp(-4.0 * p.m * amp), rtol=1e-6)
    u_peak = us[-1, per_quarter - 1]
    assert u_peak == pytest.approx(
        p.gamma * amp - p.offset_bound * math.tanh(p.m * amp), abs=1e-12
    )


def test_sampled_sine_zoh_traces_closed_loop_after_first_cycle() -> None:
    """With 4 m A large, exp(-4 m A) is negligible: cycles 2 and 3 coincide to 1e-9."""
    amp, per_cycle = 6.5, 400  # exp(-26) = 5e-12; peaks are sampled (per_cycle % 4 == 0)
    hyst = BacklashHysteresis(PAPER)
    t = np.arange(3 * per_cycle) / per_cycle
    us = np.array([hyst.apply(float(amp * math.sin(2 * math.pi * x))) for x in t])
    cycle = us.reshape(3, per_cycle)
    np.testing.assert_allclose(cycle[2], cycle[1], rtol=0, atol=1e-9)
    # The first cycle (from u = 0, v = 0, off the loop) is not yet on the loop.
    assert np.abs(cycle[1] - cycle[0]).max() > 0.1
    # It is a loop, not a line: at v = 0 on the way up and on the way down, u differs by
    # 2 D (1 - 1/cosh(m A)) (limit-cycle offsets -+D tanh(m A) at the peaks, moved by A).
    up, down = cycle[2][0], cycle[2][per_cycle // 2]
    assert down - up == pytest.approx(
        2 * PAPER.offset_bound * (1.0 - 1.0 / math.cosh(PAPER.m * amp)), abs=1e-9
    )


@pytest.mark.parametrize(
    'kwargs, word',
    [
        ({'m': 1.0, 'gamma': 0.4, 'c': 0.432}, 'gamma'),
        ({'m': 1.0, 'gamma': 0.432, 'c': 0.432}, 'gamma'),
        ({'m': 0.0, 'gamma': 4.125, 'c': 0.432}, 'm'),
        ({'m': -1.0, 'gamma': 4.125, 'c': 0.432}, 'm'),
        ({'m': 1.0, 'gamma': 4.125, 'c': 0.0}, 'c'),
        ({'m': math.nan, 'gamma': 4.125, 'c': 0.432}, 'm'),
        ({'m': 1.0, 'gamma': math.inf, 'c': 0.432}, 'gamma'),
        ({'m': 1.0, 'gamma': 4.125, 'c': 0.432, 'u0': math.nan}, 'u0'),
    ],
)
def test_parameter_validation(kwargs: dict[str, float], word: str) -> None:
    with pytest.raises(ValueError, match=rf'\b{word}\b'):
        HysteresisParams(**kwargs)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_input_raises_and_leaves_state_unchanged(bad: float) -> None:
    hyst = BacklashHysteresis(PAPER)
    hyst.apply(0.7)
    hyst.apply(0.2)
    u, v = hyst.u, hyst.v
    with pytest.raises(ValueError, match='finite'):
        hyst.apply(bad)
    assert (hyst.u, hyst.v) == (u, v)
    twin = BacklashHysteresis(PAPER)
    twin.apply(0.7)
    twin.apply(0.2)
    assert hyst.apply(-0.4) == twin.apply(-0.4)


def test_reset_restores_initial_state() -> None:
    p = HysteresisParams(m=1.0, gamma=4.125, c=0.432, u0=0.3, v0=-0.1)
    hyst = BacklashHysteresis(p)
    first = hyst.apply(1.0)
    hyst.apply(-2.0)
    hyst.reset()
    assert (hyst.u, hyst.v) == (0.3, -0.1)
    assert hyst.apply(1.0) == first
