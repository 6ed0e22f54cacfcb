"""
Tests of the controllers on closed loops and single steps.

Covered: the paper's example, order-n generality, the Lyapunov sharp test of the cross-term
sign (SPEC.md), live reconfiguration, input checks and determinism.

Run lengths: the paper example runs the full 20 s once per method (one module fixture);
everything else uses 3-10 s of simulated time.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from oracle.closed_loop import simulate
from oracle.controllers import (
    CommandFilterController,
    ControllerDiverged,
    DSCController,
    make_controller,
)
from oracle.plants import PlantSimulator
import pytest

from adaptive_ctrl.config import ControllerConfig
from hyst_lab.offline.metrics import compute_metrics, RunData
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.models.backlash import BacklashHysteresis
from hyst_sim.plants import IntegratorChain, LinearActuator

REPO = Path(__file__).resolve().parents[3]
DT = 1e-3


def field(ctrl, values, name: str) -> float:
    return values[ctrl.field_names.index(name)]


def closed_loop(ctrl, plant: PlantSimulator, dt: float, t_end: float):
    """Run controller and plant; return times, e_1, V_k = 1/2 sum z_i^2 at t_k, lyapunov()."""
    steps = int(round(t_end / dt))
    z_idx = [i for i, nm in enumerate(ctrl.field_names) if nm.startswith('z_')]
    e1 = np.empty(steps)
    v_step = np.empty(steps)  # V from the step's own diagnostics, at t_k
    v_after = np.empty(steps)  # lyapunov(t_{k+1}, x_{k+1}) after the step
    states = np.empty((steps, plant.model.order))
    for k in range(steps):
        t = k * dt
        x = plant.state
        out = ctrl.step(t, x, dt)
        vals = np.asarray(out.values)
        e1[k] = vals[3]
        states[k] = x
        if z_idx:
            v_step[k] = 0.5 * float(vals[z_idx] @ vals[z_idx])
        plant.step(out.v, t, dt)
        if isinstance(ctrl, CommandFilterController):
            v_after[k] = ctrl.lyapunov((k + 1) * dt, plant.state)
    return np.arange(steps) * dt, e1, v_step, v_after, states


# ---------------------------------------------------------------- the paper's example


@pytest.fixture(scope='module')
def paper_runs() -> dict[str, tuple[RunData, dict]]:
    cfg = load_run_config()
    out = {}
    for method in ('command_filter', 'dsc'):
        run = simulate(cfg.with_method(method))
        metrics = compute_metrics(
            run, cfg.experiment.window_s, cfg.experiment.signal_bound, cfg.experiment.t_end_s
        )
        out[method] = (run, metrics)
    return out


@pytest.mark.parametrize('method', ['command_filter', 'dsc'])
def test_paper_example_bounded_with_small_steady_error(paper_runs, method: str) -> None:
    run, m = paper_runs[method]
    assert m['completed'] and m['bounded']
    assert m['samples'] == 20000 and run.time_s[-1] == pytest.approx(19.999)
    # Initial error 0.5 rad; in [5, 20] s |e_1| stays in a band of < 20 % of the reference
    # amplitude 0.5 rad (measured: 0.067 proposed, 0.076 DSC) with rms < 0.06 (0.040, 0.047).
    assert abs(run.e1[0]) == pytest.approx(0.5)
    assert m['max_abs_e1'] < 0.1
    assert m['rms_e1'] < 0.06
    # The band does not grow: the last 5 s are no worse than [5, 10] s (+10 %).
    t, e1 = run.time_s, run.e1
    first = np.sqrt(np.mean(e1[(t >= 5) & (t < 10)] ** 2))
    last = np.sqrt(np.mean(e1[t >= 15] ** 2))
    assert last <= 1.1 * first
    # theta-hat (and the baseline's theta-hat_1,2) bounded and nonnegative.
    for col in run.theta_columns():
        assert np.all(run.fields[col] >= 0.0) and np.all(run.fields[col] < 10.0)


def test_paper_example_proposed_tracks_better_than_dsc(paper_runs) -> None:
    cf, dsc = paper_runs['command_filter'][1], paper_runs['dsc'][1]
    assert cf['rms_e1'] < dsc['rms_e1']
    assert cf['iae_e1'] < dsc['iae_e1']
    assert cf['max_abs_e1'] < dsc['max_abs_e1']


def test_paper_example_hysteresis_offset_within_bound(paper_runs) -> None:
    """u(0) = v(0) = 0, so |u - gamma v| <= (gamma - c)/m on the whole closed-loop run."""
    cfg = load_run_config()
    p = cfg.plant
    for run, _ in paper_runs.values():
        offset = np.abs(run.u - p.hysteresis_gamma * run.v)
        assert offset.max() <= (p.hysteresis_gamma - p.hysteresis_c) / p.hysteresis_m + 1e-9
        assert offset.max() > 1.0  # the hysteresis is exercised


def test_determinism_bit_identical(paper_runs) -> None:
    cfg = load_run_config()
    a, b = simulate(cfg, 2.0), simulate(cfg, 2.0)
    full = paper_runs['command_filter'][0]
    for other, n in ((b, len(a.time_s)), (full, len(a.time_s))):
        np.testing.assert_array_equal(a.time_s, other.time_s[:n])
        np.testing.assert_array_equal(a.state, other.state[:n])
        np.testing.assert_array_equal(a.v, other.v[:n])
        np.testing.assert_array_equal(a.u, other.u[:n])
        for name, arr in a.fields.items():
            np.testing.assert_array_equal(arr, other.fields[name][:n])
    assert len(a.time_s) == 2000


# ---------------------------------------------------------------- order n


@pytest.fixture(scope='module')
def third_order_run() -> tuple[RunData, dict]:
    cfg = load_run_config(REPO / 'config' / 'third_order.yaml')
    run = simulate(cfg, 10.0)
    return run, compute_metrics(run, (5.0, 10.0), cfg.experiment.signal_bound, 10.0)


def test_third_order_arm_with_motor_is_tracked(third_order_run) -> None:
    run, m = third_order_run
    assert run.state.shape == (10000, 3)
    assert m['completed'] and m['bounded']
    # Steady-state band in [5, 10] s: measured max |e_1| 0.044, rms 0.022. Threshold 0.06 =
    # 12 % of the reference amplitude, the same band as the n = 2 paper example (0.067 max):
    # the extra motor state costs no tracking accuracy.
    assert m['max_abs_e1'] < 0.06
    assert m['rms_e1'] < 0.03
    t = run.time_s
    first = np.sqrt(np.mean(run.e1[(t >= 5) & (t < 7.5)] ** 2))
    last = np.sqrt(np.mean(run.e1[t >= 7.5] ** 2))
    assert last <= 1.25 * first
    assert 'alpha_2' in run.fields and 'xi_3' in run.fields and 'zeta_c_3' in run.fields


def test_fourth_order_integrator_chain_with_hysteresis_is_tracked() -> None:
    base = load_run_config().controller
    g = (1.0, 1.0, 1.0, 2.0)
    # k = 5: with the default filter (w_n = 50) this n = 4 loop tracks; k = 10 at w_n = 50
    # diverges even in the continuous-time limit (see the report), w_n = 200 fixes that.
    cfg = base.replace(
        {
            'gains_k': [5.0] * 4,
            'gains_a': [1.0] * 4,
            'control_gains_g': list(g),
            'rbf_points_per_dim': 3,
        }
    )
    ctrl = make_controller(cfg)
    assert ctrl.rbf.size == 81 and ctrl.n == 4 and len(ctrl.filters) == 3
    plant = PlantSimulator(
        IntegratorChain(g),
        BacklashHysteresis(HysteresisParams(1.0, 4.125, 0.432)),
        (0.5, 0.0, 0.0, 0.0),
        2,
    )
    t, e1, _, _, states = closed_loop(ctrl, plant, DT, 5.0)
    late = t >= 3.0
    # Measured: max |e_1| 0.016 and rms 0.010 on [3, 5] s.
    assert np.abs(e1[late]).max() < 0.03
    assert np.abs(states).max() < 1e3 and math.isfinite(ctrl.theta_hat)


# ---------------------------------------------------------------- Lyapunov sharp test


def ideal_loop(n: int, sign: str, t_end: float = 3.0):
    """
    Run the ideal plant of the class and return V_0..V_N and e_1.

    f = 0, d = 0, u = gamma v, gains g, nonzero initial error, moving reference 0.5 sin 2t,
    k_i = 1 (slow decay, so V stays far above the floor set by the 1 kHz discretisation
    during the run).
    """
    g = [1.0, 2.0, 2.0][:n]
    base = load_run_config().controller
    cfg = base.replace(
        {
            'control_gains_g': g,
            'gains_k': [1.0] * n,
            'gains_a': [1.0] * n,
            'cross_term_sign': sign,
            'rbf_points_per_dim': 5 if n == 2 else 3,
        }
    )
    ctrl = CommandFilterController(cfg)
    plant = PlantSimulator(
        IntegratorChain(tuple(g)),
        LinearActuator(cfg.hysteresis_gamma),
        (0.5,) + (0.0,) * (n - 1),
        1,
    )
    _, e1, v_step, v_after, _ = closed_loop(ctrl, plant, DT, t_end)
    # V at t_0 .. t_N: the first from the step diagnostics, then lyapunov() after each step.
    V = np.concatenate(([v_step[0]], v_after))
    # lyapunov() after step k agrees with the diagnostics (z_i) of step k + 1.
    np.testing.assert_allclose(v_after[:-1], v_step[1:], rtol=1e-12, atol=1e-300)
    return V, e1


@pytest.mark.parametrize('n', [2, 3])
def test_lyapunov_non_increasing_with_corrected_sign(n: int) -> None:
    V, e1 = ideal_loop(n, 'corrected')
    assert V[0] > 0.1 and abs(e1[0]) == 0.5
    rise = np.diff(V) / V[:-1]
    # Measured: every step decreases V by at least 0.29 % (n = 3) / 0.4 % (n = 2).
    assert rise.max() <= 1e-9, rise.max()
    # And at the rate of the proof: dV/dt <= -2 (1 + k) V, k = 1; 5 % slack for Euler.
    assert math.log(V[-1] / V[0]) <= -0.95 * 2.0 * 2.0 * 3.0


@pytest.mark.parametrize('n', [2, 3])
def test_lyapunov_rises_with_paper_printed_sign(n: int) -> None:
    V, _ = ideal_loop(n, 'paper_printed')
    rise = np.diff(V) / V[:-1]
    # Measured max one-step rise 2.7e-3 (n = 2), 1.3e-3 (n = 3): far above the 1e-9 above.
    assert rise.max() > 1e-4
    # Over an interval V climbs by > 20 % above its running minimum (measured 40 %, 43 %)
    # and it does not converge (measured V(3 s)/V(0) = 1e-3, 1.6e-2 vs 4.7e-6, 7.5e-6 corrected).
    rebound = np.max(V / np.minimum.accumulate(V))
    assert rebound > 1.2
    assert V[-1] / V[0] > 1e-4


# ---------------------------------------------------------------- low gains


@pytest.fixture(scope='module')
def low_gain_runs() -> dict[str, tuple[RunData, dict, float]]:
    cfg = load_run_config()
    out = {}
    for sign in ('corrected', 'paper_printed'):
        ctrl_cfg = cfg.controller.replace({'gains_k': [0.5, 0.5], 'cross_term_sign': sign})
        run = simulate(RunConfig(cfg.plant, ctrl_cfg, cfg.experiment, 'low-gain'), 10.0)
        m = compute_metrics(run, (5.0, 10.0), cfg.experiment.signal_bound, 10.0)
        win = run.time_s >= 5.0
        mean_v = float(np.mean(0.5 * (run.fields['z_1'] ** 2 + run.fields['z_2'] ** 2)[win]))
        out[sign] = (run, m, mean_v)
    return out


def test_low_gains_printed_vs_corrected(low_gain_runs) -> None:
    """
    Compare the two signs at k = 0.5 on the paper's plant, 10 s, window [5, 10] s.

    Measured: rms_e1 0.2262 corrected
    vs 0.2247 printed (the printed sign is *not* worse in rms here), max |e_1| 0.379 vs 0.384,
    iae 2.005 vs 2.032, mean V = mean(1/2 sum z_i^2) 0.412 vs 0.430 on [5, 10] s.
    """
    (_, mc, vc), (_, mp, vp) = low_gain_runs['corrected'], low_gain_runs['paper_printed']
    assert mc['bounded'] and mp['bounded']
    # Tracking error alone barely separates the two signs (SPEC.md: a weak test) ...
    assert abs(mc['rms_e1'] - mp['rms_e1']) < 0.02 * mc['rms_e1']
    # ... the Lyapunov-like measure and the whole-run error do, in the corrected sign's favour.
    assert vc < vp
    assert mc['iae_e1'] < mp['iae_e1']
    assert mc['max_abs_e1'] < mp['max_abs_e1']


# ---------------------------------------------------------------- one step by hand


def first_command_by_hand(cfg: ControllerConfig, x, sign: float) -> tuple[float, float, float]:
    """(3.6)-(3.8) at t = 0 for n = 2, theta = 0, xi = 0, chi_1 = alpha_1, chi_2 = 0."""
    k1, k2 = cfg.gains_k
    g1, g2 = cfg.control_gains_g
    zd, dzd = 0.0, 0.5 * 2.0  # 0.5 sin 2t at t = 0
    e1 = x[0] - zd
    alpha1 = (-k1 * e1 - e1 + dzd) / g1
    e2 = x[1] - alpha1
    v = (-k2 * e2 - e2 + sign * g1 * e1 + 0.0) / (g2 * cfg.hysteresis_gamma)
    return v, alpha1, e2


@pytest.mark.parametrize('sign_name, sign', [('corrected', -1.0), ('paper_printed', 1.0)])
def test_first_command_equals_hand_computation(sign_name: str, sign: float) -> None:
    cfg = load_run_config().controller.replace({'cross_term_sign': sign_name})
    ctrl = CommandFilterController(cfg)
    x = np.array([0.5, 0.0])
    v, alpha1, e2 = first_command_by_hand(cfg, x, sign)
    # Paper numbers: alpha_1 = -10*0.5 - 0.5 + 1 = -4.5, e_2 = 4.5,
    # v = (-45 - 4.5 -+ 0.5) / (2 * 4.125) = -50/8.25 (corrected), -49/8.25 (printed).
    assert alpha1 == -4.5 and e2 == 4.5
    assert v == pytest.approx((-50.0 if sign < 0 else -49.0) / 8.25, rel=1e-15)
    out = ctrl.step(0.0, x, DT)
    assert math.isfinite(out.v) and not out.limited
    assert out.v == pytest.approx(v, rel=1e-14)
    vals = out.values
    assert field(ctrl, vals, 'alpha_1') == pytest.approx(alpha1, rel=1e-14)
    assert field(ctrl, vals, 'zeta_c_2') == pytest.approx(alpha1, rel=1e-14)
    assert field(ctrl, vals, 'dzeta_c_2') == 0.0
    assert field(ctrl, vals, 'e_2') == pytest.approx(e2, rel=1e-14)
    assert field(ctrl, vals, 'z_2') == pytest.approx(e2, rel=1e-14)
    assert field(ctrl, vals, 'v') == out.v
    # The Euler update after the first step: xi stays 0 (zeta_c = alpha), chi unchanged,
    # theta = dt beta (z_1^2 + z_2^2) P^T P / (2 a^2).
    ptp = ctrl.rbf.squared_norm(x)
    np.testing.assert_array_equal(ctrl.xi, [0.0, 0.0])
    assert (ctrl.filters[0].chi_1, ctrl.filters[0].chi_2) == (alpha1, 0.0)
    assert ctrl.theta_hat == pytest.approx(DT * 2.0 * (0.25 + e2 * e2) * ptp / 2.0, rel=1e-14)


def test_dsc_first_command_equals_hand_computation() -> None:
    cfg = load_run_config().controller.replace({'method': 'dsc'})
    ctrl = make_controller(cfg)
    assert isinstance(ctrl, DSCController)
    x = np.array([0.5, 0.0])
    out = ctrl.step(0.0, x, DT)
    assert out.v == pytest.approx(-50.0 / 8.25, rel=1e-14)
    ptp = ctrl.rbf.squared_norm(x)
    np.testing.assert_allclose(
        ctrl.theta_hat, [DT * 2.0 * 0.25 * ptp / 2.0, DT * 2.0 * 4.5**2 * ptp / 2.0], rtol=1e-14
    )
    # The filter starts at alpha_1 = -4.5 and moves at (alpha - chi)/T_f = 0.
    assert ctrl.filters[0].chi == -4.5


# ---------------------------------------------------------------- live changes, bad input


def stepped(cfg: ControllerConfig, steps: int = 25):
    """Return a controller after `steps` steps on a fixed, deterministic state sequence."""
    ctrl = make_controller(cfg)
    for k in range(steps):
        ctrl.step(k * DT, state_at(k), DT)
    return ctrl


def state_at(k: int) -> np.ndarray:
    return np.array([0.5 - 0.01 * k, 0.3 * math.sin(0.1 * k)])


@pytest.mark.parametrize('method', ['command_filter', 'dsc'])
def test_reconfigure_gains_changes_next_command_and_keeps_state(method: str) -> None:
    cfg = load_run_config().controller.replace({'method': method})
    a, b = stepped(cfg), stepped(cfg)
    theta_before = np.copy(b.theta_hat)
    b.reconfigure(cfg.replace({'gains_k': [5.0, 5.0]}))
    assert b.config.gains_k == (5.0, 5.0)
    np.testing.assert_array_equal(b.theta_hat, theta_before)  # state kept
    out_a, out_b = a.step(25 * DT, state_at(25), DT), b.step(25 * DT, state_at(25), DT)
    assert abs(out_a.v - out_b.v) > 1e-3
    # Re-applying the same config changes nothing.
    c = stepped(cfg)
    c.reconfigure(cfg.replace({}))
    assert c.step(25 * DT, state_at(25), DT).v == out_a.v


def test_reconfigure_gains_by_hand_on_first_step() -> None:
    cfg = load_run_config().controller
    ctrl = CommandFilterController(cfg)
    new = cfg.replace({'gains_k': [5.0, 5.0]})
    ctrl.reconfigure(new)
    v, _, _ = first_command_by_hand(new, (0.5, 0.0), -1.0)
    assert v == pytest.approx(-12.5 / 8.25)
    assert ctrl.step(0.0, (0.5, 0.0), DT).v == pytest.approx(v, rel=1e-14)


@pytest.mark.parametrize(
    'change',
    [
        {'filter_tau': 0.8},
        {'control_gains_g': [1.0, 3.0]},
        {'cross_term_sign': 'paper_printed'},
        {'rbf_points_per_dim': 4},
    ],
)
def test_reconfigure_read_only_param_raises(change: dict) -> None:
    cfg = load_run_config().controller
    a, b = stepped(cfg), stepped(cfg)
    name = next(iter(change))
    with pytest.raises(ValueError, match=name):
        b.reconfigure(cfg.replace(change))
    assert b.config == cfg
    assert b.step(25 * DT, state_at(25), DT).v == a.step(25 * DT, state_at(25), DT).v


@pytest.mark.parametrize('method', ['command_filter', 'dsc'])
@pytest.mark.parametrize(
    'bad', [[math.nan, 0.0], [0.5, math.inf], [0.5], [0.5, 0.0, 0.0], [[0.5, 0.0]]]
)
def test_bad_state_raises_and_leaves_controller_unchanged(method: str, bad) -> None:
    cfg = load_run_config().controller.replace({'method': method})
    a, b = stepped(cfg), stepped(cfg)
    with pytest.raises(ValueError, match='state'):
        b.step(25 * DT, bad, DT)
    assert b.steps == a.steps
    for k in (25, 26):
        oa, ob = a.step(k * DT, state_at(k), DT), b.step(k * DT, state_at(k), DT)
        assert oa.v == ob.v and oa.values == ob.values


def test_diverged_law_raises_and_leaves_controller_unchanged() -> None:
    cfg = load_run_config().controller
    a, b = stepped(cfg), stepped(cfg)
    with pytest.raises(ControllerDiverged), np.errstate(over='ignore', invalid='ignore'):
        b.step(25 * DT, [1e308, 0.0], DT)  # -k e_1 overflows
    assert b.step(25 * DT, state_at(25), DT).values == a.step(25 * DT, state_at(25), DT).values


def test_output_limit_clips_and_flags() -> None:
    cfg = load_run_config().controller
    x = (0.5, 0.0)  # unlimited first command -6.06
    out = CommandFilterController(cfg.replace({'output_limit': 1.0})).step(0.0, x, DT)
    assert out.v == -1.0 and out.limited
    assert out.values[-1] == -1.0
    out = CommandFilterController(cfg.replace({'output_limit': 10.0})).step(0.0, x, DT)
    assert out.v == pytest.approx(-50.0 / 8.25) and not out.limited
    out = DSCController(cfg.replace({'output_limit': 2.0, 'method': 'dsc'})).step(0.0, x, DT)
    assert out.v == -2.0 and out.limited


@pytest.mark.parametrize('method', ['command_filter', 'dsc'])
def test_reset_returns_to_initial_state(method: str) -> None:
    cfg = load_run_config().controller.replace({'method': method})
    ctrl = stepped(cfg)
    ctrl.reset()
    assert ctrl.steps == 0
    fresh = make_controller(cfg)
    for k in range(3):
        assert (
            ctrl.step(k * DT, state_at(k), DT).values == fresh.step(k * DT, state_at(k), DT).values
        )


def test_make_controller_and_field_names() -> None:
    cfg = load_run_config().controller
    cf = make_controller(cfg)
    assert isinstance(cf, CommandFilterController)
    out = cf.step(0.0, (0.5, 0.0), DT)
    assert len(out.values) == len(cf.field_names)
    assert cf.field_names[:4] == ('time_s', 'zeta_d', 'dzeta_d', 'e_1')
    dsc = make_controller(cfg.replace({'method': 'dsc'}))
    assert 'theta_hat_1' in dsc.field_names and 'theta_hat_2' in dsc.field_names
    assert len(dsc.step(0.0, (0.5, 0.0), DT).values) == len(dsc.field_names)
