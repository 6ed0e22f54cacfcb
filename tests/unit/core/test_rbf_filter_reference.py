"""RBF network (2.4)-(2.5), command filters (3.1)-(3.2) and the DSC filter, references."""

from __future__ import annotations

import math

import numpy as np
from oracle.command_filter import FirstOrderFilter, SecondOrderCommandFilter
from oracle.controllers import make_rbf
from oracle.rbf import GaussianRBF
from oracle.reference import make_reference, reference_of, SmoothStep, SumOfSines
import pytest

from hyst_lab.offline.params import load_run_config

# ---------------------------------------------------------------- RBF


def test_rbf_value_one_at_centre_and_gaussian_in_distance() -> None:
    rng = np.random.default_rng(5)
    centres = rng.uniform(-2, 2, size=(7, 3))
    eta = 0.8
    net = GaussianRBF(centres, eta)
    for j in range(7):
        assert net.basis(centres[j])[j] == 1.0
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        for d in (0.1, 0.5, 1.7):
            assert net.basis(centres[j] + d * direction)[j] == pytest.approx(
                math.exp(-d * d / (eta * eta)), rel=1e-12
            )
    # Every value in (0, 1], and the full vector against the definition.
    x = np.array([0.3, -1.0, 0.25])
    expected = np.exp(-np.sum((centres - x) ** 2, axis=1) / eta**2)
    np.testing.assert_allclose(net.basis(x), expected, rtol=1e-14)
    assert np.all((net.basis(x) > 0) & (net.basis(x) <= 1))


def test_rbf_batch_equals_per_point_and_squared_norm() -> None:
    net = GaussianRBF.grid(-2.0, 2.0, 4, 3, 1.3)
    xs = np.random.default_rng(6).normal(size=(11, 3)) * 1.5
    batch = net.basis_batch(xs)
    assert batch.shape == (11, net.size)
    for i, x in enumerate(xs):
        p = net.basis(x)
        np.testing.assert_allclose(batch[i], p, rtol=1e-13, atol=0)
        assert net.squared_norm(x) == pytest.approx(float(p @ p), rel=1e-14)
    # A single point passed to the batch form.
    np.testing.assert_allclose(net.basis_batch(xs[0])[0], net.basis(xs[0]), rtol=1e-13)


def test_rbf_paper_default_grid() -> None:
    net = make_rbf(load_run_config().controller)
    assert net.size == 25
    assert net.input_dim == 2
    assert net.width == 1.0
    axis = {-2.0, -1.0, 0.0, 1.0, 2.0}
    assert {tuple(c) for c in net.centres} == {(a, b) for a in axis for b in axis}
    # At the origin P^T P = (sum_a exp(-2 a^2))^2 over the axis values (separable Gaussian).
    s = sum(math.exp(-2.0 * a * a) for a in axis)
    assert net.squared_norm(np.zeros(2)) == pytest.approx(s * s, rel=1e-13)


def test_rbf_grid_counts_and_validation() -> None:
    assert GaussianRBF.grid(-1, 1, 3, 4, 1.0).size == 81
    with pytest.raises(ValueError, match='width'):
        GaussianRBF(np.zeros((2, 2)), 0.0)
    with pytest.raises(ValueError, match='width'):
        GaussianRBF(np.zeros((2, 2)), math.nan)
    with pytest.raises(ValueError, match='shape'):
        GaussianRBF(np.zeros(3), 1.0)
    with pytest.raises(ValueError, match='finite'):
        GaussianRBF(np.array([[0.0, math.nan]]), 1.0)
    with pytest.raises(ValueError, match='upper > lower'):
        GaussianRBF.grid(1.0, -1.0, 3, 2, 1.0)
    with pytest.raises(ValueError, match='points_per_dim'):
        GaussianRBF.grid(-1.0, 1.0, 0, 2, 1.0)


# ---------------------------------------------------------------- command filter

W, TAU = 50.0, 0.9


def run_filter(filt: SecondOrderCommandFilter, alpha, dt: float, steps: int) -> np.ndarray:
    """Advance with ``alpha(k)`` and return the (steps + 1, 2) states."""
    c = filt.state_or_initial(alpha(0))
    out = [c]
    for k in range(steps):
        c = filt.advanced(*c, alpha(k), dt)
        out.append(c)
    filt.set_state(*c)
    return np.array(out)


def test_filter_initial_state_and_constant_alpha() -> None:
    filt = SecondOrderCommandFilter(W, TAU)
    assert filt.state_or_initial(0.7) == (0.7, 0.0)  # chi_1(0) = alpha(0), chi_2(0) = 0
    # Constant alpha from its initial state: stays exactly there.
    states = run_filter(filt, lambda k: 0.7, 1e-3, 100)
    np.testing.assert_array_equal(states[-1], [0.7, 0.0])
    # From elsewhere: converges to alpha, with derivative output -> 0.
    filt.set_state(-1.0, 0.3)
    states = run_filter(filt, lambda k: 0.7, 1e-3, 1000)
    assert states[-1, 0] == pytest.approx(0.7, abs=1e-9)
    assert filt.output(*states[-1])[1] == pytest.approx(0.0, abs=1e-7)
    filt.reset()
    assert not filt.initialised and filt.state_or_initial(2.0) == (2.0, 0.0)


def test_filter_derivative_output_is_omega_chi2() -> None:
    """dzeta_c/dt = omega_n chi_2 (not chi_2): check against the numerical derivative."""
    filt = SecondOrderCommandFilter(W, TAU)
    dt = 1e-4
    states = run_filter(filt, lambda k: math.sin(3.0 * k * dt) + 0.5, dt, 4000)
    zc = states[:, 0]
    dzc = np.array([filt.output(c1, c2)[1] for c1, c2 in states])
    central = (zc[2:] - zc[:-2]) / (2 * dt)
    # Central difference of the Euler sequence vs the mean of the two adjacent outputs.
    np.testing.assert_allclose(central, 0.5 * (dzc[:-2] + dzc[1:-1]), rtol=0, atol=1e-9)
    assert np.abs(dzc).max() > 1.0  # nontrivial (and far from chi_2 itself)
    np.testing.assert_allclose(dzc, W * states[:, 1], rtol=1e-15)
    # After the transient it tracks the true derivative of alpha with a small lag.
    t = np.arange(len(zc)) * dt
    late = t > 0.2
    lag_err = np.abs(dzc[late] - 3.0 * np.cos(3.0 * t[late])).max()
    # Group delay 2 tau / w_n = 36 ms on a 3 rad/s input: |error| <= 3 * 3 * 0.036 = 0.32
    # (measured 0.29); a filter whose derivative output were chi_2 alone would be 50x off.
    assert lag_err < 0.35


@pytest.mark.parametrize('dt', [1e-3, 5e-4])
def test_filter_step_response_matches_analytic_second_order(dt: float) -> None:
    """chi_1'' + 2 tau w chi_1' + w^2 chi_1 = w^2 alpha; forward Euler error O(w dt)."""
    filt = SecondOrderCommandFilter(W, TAU)
    filt.set_state(0.0, 0.0)
    steps = int(round(0.3 / dt))
    states = run_filter(filt, lambda k: 1.0, dt, steps)
    t = np.arange(steps + 1) * dt
    wd = W * math.sqrt(1 - TAU**2)
    y = 1 - np.exp(-TAU * W * t) * (np.cos(wd * t) + TAU / math.sqrt(1 - TAU**2) * np.sin(wd * t))
    err = np.abs(states[:, 0] - y).max()
    assert err < 0.25 * W * dt  # measured about 0.19 w dt


def test_filter_euler_error_is_first_order() -> None:
    errs = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        filt = SecondOrderCommandFilter(W, TAU)
        filt.set_state(0.0, 0.0)
        steps = int(round(0.3 / dt))
        states = run_filter(filt, lambda k: 1.0, dt, steps)
        t = np.arange(steps + 1) * dt
        wd = W * math.sqrt(1 - TAU**2)
        y = 1 - np.exp(-TAU * W * t) * (
            np.cos(wd * t) + TAU / math.sqrt(1 - TAU**2) * np.sin(wd * t)
        )
        errs.append(np.abs(states[:, 0] - y).max())
    for a, b in zip(errs[:-1], errs[1:]):
        assert 1.8 < a / b < 2.2


@pytest.mark.parametrize(
    'w, tau',
    [(0.0, 0.9), (-1.0, 0.9), (math.inf, 0.9), (50.0, 0.0), (50.0, 1.01), (50.0, math.nan)],
)
def test_filter_validation(w: float, tau: float) -> None:
    with pytest.raises(ValueError):
        SecondOrderCommandFilter(w, tau)


def test_first_order_filter() -> None:
    tf, dt, alpha = 0.02, 1e-3, 1.5
    filt = FirstOrderFilter(tf)
    assert filt.state_or_initial(0.3) == 0.3
    assert filt.rate(0.3, alpha) == pytest.approx((alpha - 0.3) / tf)
    chi = 0.3
    for _ in range(100):
        chi = chi + dt * filt.rate(chi, alpha)
    # Forward Euler, exactly: chi_k = alpha + (chi_0 - alpha)(1 - dt/T)^k ...
    assert chi == pytest.approx(alpha + (0.3 - alpha) * (1 - dt / tf) ** 100, rel=1e-12)
    # ... close to the continuous exp(-t/T).
    assert chi == pytest.approx(alpha + (0.3 - alpha) * math.exp(-0.1 / tf), abs=2e-3)
    filt.set_state(chi)
    assert filt.initialised and filt.state_or_initial(9.0) == chi
    filt.reset()
    assert not filt.initialised
    for bad in (0.0, -0.1, math.nan):
        with pytest.raises(ValueError):
            FirstOrderFilter(bad)


# ---------------------------------------------------------------- references


def finite_difference(ref, t: float, h: float = 1e-6) -> float:
    return (ref(t + h)[0] - ref(t - h)[0]) / (2 * h)


def test_paper_reference_values() -> None:
    ref = reference_of(load_run_config().controller)
    for t in (0.0, 0.3, 1.7, 12.0):
        r, dr = ref(t)
        assert r == pytest.approx(0.5 * math.sin(2 * t), abs=1e-15)
        assert dr == pytest.approx(math.cos(2 * t), abs=1e-15)


def test_sum_of_sines_value_and_derivative() -> None:
    ref = SumOfSines((0.5, -0.2, 0.1), (2.0, 5.0, 0.3), (0.0, 1.0, -2.0), offset=0.25)
    for t in np.linspace(0.0, 7.0, 23):
        r, dr = ref(float(t))
        expected = (
            0.25 + 0.5 * math.sin(2 * t) - 0.2 * math.sin(5 * t + 1) + 0.1 * math.sin(0.3 * t - 2)
        )
        assert r == pytest.approx(expected, abs=1e-14)
        assert dr == pytest.approx(finite_difference(ref, float(t)), abs=1e-7)
    with pytest.raises(ValueError, match='equal lengths'):
        SumOfSines((1.0, 2.0), (1.0,), (0.0, 0.0))


def test_smooth_step_continuity_and_bounded_derivative() -> None:
    h, start, rise, off = 0.8, 1.0, 0.5, -0.1
    ref = SmoothStep(h, start, rise, off)
    assert ref(0.0) == (off, 0.0)
    assert ref(start) == (off, 0.0)
    assert ref(start + rise) == (off + h, 0.0)
    assert ref(10.0) == (off + h, 0.0)
    r_mid, dr_mid = ref(start + rise / 2)
    assert r_mid == pytest.approx(off + h / 2)
    assert dr_mid == pytest.approx(math.pi * h / (2 * rise))  # the maximum slope
    ts = np.linspace(0.0, 3.0, 3001)
    vals = np.array([ref(float(t)) for t in ts])
    # Continuous value and derivative (no jumps between neighbouring samples).
    assert np.abs(np.diff(vals[:, 0])).max() < 1.1 * math.pi * h / (2 * rise) * 1e-3
    assert np.abs(np.diff(vals[:, 1])).max() < 0.05
    assert np.abs(vals[:, 1]).max() <= math.pi * h / (2 * rise) + 1e-12
    for t in (1.1, 1.25, 1.4):
        assert ref(t)[1] == pytest.approx(finite_difference(ref, t), abs=1e-6)
    # Just inside the ramp, at both ends, value and derivative tend to the outside values.
    eps = 1e-7
    assert ref(start + eps)[0] == pytest.approx(off, abs=1e-12)
    assert ref(start + rise - eps)[0] == pytest.approx(off + h, abs=1e-12)
    assert abs(ref(start + eps)[1]) < 1e-5 and abs(ref(start + rise - eps)[1]) < 1e-5
    with pytest.raises(ValueError, match='rise_s'):
        SmoothStep(1.0, 0.0, 0.0)


def test_make_reference() -> None:
    ref = make_reference('sine', [0.5], [2.0], [0.0], 0.0, 0.5, 1.0, 0.5)
    assert isinstance(ref, SumOfSines)
    ref = make_reference('sum_of_sines', [0.5, 0.1], [2.0, 1.0], [0.0, 0.0], 0.0, 0.5, 1.0, 0.5)
    assert ref(1.0)[0] == pytest.approx(0.5 * math.sin(2.0) + 0.1 * math.sin(1.0))
    ref = make_reference('step', [0.5], [2.0], [0.0], 0.1, 0.5, 1.0, 0.5)
    assert isinstance(ref, SmoothStep) and ref(5.0)[0] == pytest.approx(0.6)
    with pytest.raises(ValueError, match='one term'):
        make_reference('sine', [0.5, 0.1], [2.0, 1.0], [0.0, 0.0], 0.0, 0.5, 1.0, 0.5)
    with pytest.raises(ValueError, match='unknown reference kind'):
        make_reference('square', [0.5], [2.0], [0.0], 0.0, 0.5, 1.0, 0.5)
    with pytest.raises(ValueError, match='equal lengths'):
        make_reference('sum_of_sines', [0.5, 0.1], [2.0], [0.0], 0.0, 0.5, 1.0, 0.5)
    with pytest.raises(ValueError, match='rise_s'):
        make_reference('step', [0.5], [2.0], [0.0], 0.0, 0.5, 1.0, -1.0)
