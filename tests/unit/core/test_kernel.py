"""
The compiled kernels (plant_kernel, control_kernel, fastsim) against the readable numpy code.

The readable classes are the oracle and stay unchanged. One of their operations cannot be
repeated bit for bit by scalar code: ``GaussianRBF.squared_norm`` uses numpy's SIMD ``exp`` and
a BLAS dot product, which round differently from the C library's ``exp`` and a sequential sum
(1 ulp of P^T P), and the closed loop amplifies that to about 1e-13 relative over 20 s. The
fixture ``libm_rbf`` replaces that one method, in the oracle only, by the same sum written out
with ``math.exp`` in sequence; with it every trajectory must agree to 1e-12 (in practice to
the bit). Against the unmodified oracle the paper example agrees to 1e-12 relative to each
signal's peak.

Run lengths: the paper example runs 20 s (both methods, once per oracle variant); the third
order 5 s; the random configurations 2 s.
"""

from __future__ import annotations

from collections.abc import Iterator
import dataclasses
import math
from pathlib import Path
import re
from typing import Any

import numba
import numpy as np
from oracle.closed_loop import simulate
from oracle.controllers import ControllerDiverged, make_controller
from oracle.plants import backlash_map as oracle_map
from oracle.plants import PlantSimulator, simulator
from oracle.rbf import GaussianRBF
from oracle.reference import reference_of
import pytest

from adaptive_ctrl import laws
from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.controller import Controller
from adaptive_ctrl.laws.common import network, rbf_squared_norm, reference_eval, reference_params
from hyst_lab.offline import closed_loop, fastsim
from hyst_lab.offline.fastsim import simulate_batch, simulate_batch_metrics, simulate_fast
from hyst_lab.offline.metrics import compute_metrics, RunData
from hyst_lab.offline.params import load_run_config, run_config_from_sections, RunConfig
from hyst_sim import models
from hyst_sim import plant as pk
from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.models.backlash import backlash_step, BacklashHysteresis
from hyst_sim.plant import Plant
from hyst_sim.plants import (
    ArmWithMotor,
    Disturbance,
    IntegratorChain,
    LinearActuator,
    SingleLinkArm,
)

REPO = Path(__file__).resolve().parents[3]
TOL = 1e-12


def _libm_squared_norm(self: GaussianRBF, x: Any) -> float:
    """P^T P with math.exp and a sequential sum (the kernel's order of operations)."""
    xs = [float(v) for v in np.asarray(x, dtype=np.float64)]
    inv_eta2 = 1.0 / (self.width * self.width)
    total = 0.0
    for row in self.centres.tolist():
        acc = 0.0
        for j, (c, xi) in enumerate(zip(row, xs)):
            d = c - xi
            acc = d * d if j == 0 else acc + d * d
        p = math.exp(-acc * inv_eta2)
        total += p * p
    return total


@pytest.fixture
def libm_rbf(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(GaussianRBF, 'squared_norm', _libm_squared_norm)


@pytest.fixture(scope='module')
def paper() -> RunConfig:
    return load_run_config()


@pytest.fixture(scope='module')
def third() -> RunConfig:
    return load_run_config(REPO / 'config' / 'third_order.yaml')


@pytest.fixture(scope='module', autouse=True)
def compiled() -> None:
    fastsim.warm_up()


@pytest.fixture(autouse=True)
def quiet_numpy() -> Iterator[None]:
    # Divergence tests overflow on purpose in the oracle's numpy scalars.
    with np.errstate(all='ignore'):
        yield


def run_diff(a: RunData, b: RunData) -> float:
    """Check the run metadata agrees; return the max abs difference of all signals."""
    assert (a.method, a.dt_s, a.completed, a.note) == (b.method, b.dt_s, b.completed, b.note)
    assert list(a.fields) == list(b.fields)
    assert a.time_s.shape == b.time_s.shape and a.state.shape == b.state.shape
    pairs = [(a.time_s, b.time_s), (a.state, b.state), (a.v, b.v), (a.u, b.u)]
    pairs += [(a.fields[k], b.fields[k]) for k in a.fields]
    return max((float(np.max(np.abs(x - y))) if x.size else 0.0 for x, y in pairs), default=0.0)


def run_rel_diff(a: RunData, b: RunData) -> float:
    """Return the max over signals of |a - b| / max(1, peak |a|)."""
    run_diff(a, b)
    pairs = [(a.state, b.state), (a.v, b.v), (a.u, b.u)]
    pairs += [(a.fields[k], b.fields[k]) for k in a.fields]
    return max(float(np.max(np.abs(x - y))) / max(1.0, float(np.max(np.abs(x)))) for x, y in pairs)


def assert_identical(a: RunData, b: RunData) -> None:
    """Two runs of the compiled loop: every array equal to the bit."""
    assert run_diff(a, b) == 0.0
    for x, y in [(a.state, b.state), (a.v, b.v), (a.u, b.u)]:
        assert np.array_equal(x, y)
    for k in a.fields:
        assert np.array_equal(a.fields[k], b.fields[k])


def make_run(
    base: RunConfig,
    plant: dict[str, Any] | None = None,
    ctrl: dict[str, Any] | None = None,
    exp: dict[str, Any] | None = None,
) -> RunConfig:
    """Return a validated run config: ``base`` with changes per section."""
    e = base.experiment
    sections = {
        '/plant': {**base.plant.to_params(), **(plant or {})},
        '/controller': {**base.controller.to_params(), **(ctrl or {})},
        '/experiment': {
            't_end_s': e.t_end_s,
            'metric_window_start_s': e.metric_window_start_s,
            'metric_window_end_s': e.metric_window_end_s,
            'signal_bound': e.signal_bound,
            **(exp or {}),
        },
    }
    return run_config_from_sections(sections, 'test')


def random_config(
    rng: np.random.Generator, paper: RunConfig, third: RunConfig, method: str | None = None
) -> RunConfig:
    """Return a random valid run: plant, hysteresis, gains, limit, reference, sign, method."""
    n = int(rng.choice([2, 3]))
    base = paper if n == 2 else third
    inertia = float(rng.uniform(0.3, 1.2))
    gamma = float(rng.uniform(2.0, 6.0))
    plant: dict[str, Any] = {
        'inertia_kg_m2': inertia,
        'link_mass_kg': float(rng.uniform(0.5, 2.0)),
        'link_length_m': float(rng.uniform(0.5, 1.5)),
        'disturbance_amplitude': float(rng.uniform(-2.0, 2.0)),
        'disturbance_frequency_rad_s': float(rng.uniform(0.0, 4.0)),
        'hysteresis_m': float(rng.uniform(0.3, 3.0)),
        'hysteresis_gamma': gamma,
        'hysteresis_c': float(rng.uniform(0.05, 0.9) * gamma),
        'hysteresis_u0': float(rng.uniform(-0.5, 0.5)),
        'hysteresis_v0': float(rng.uniform(-0.2, 0.2)),
        'initial_state': [float(x) for x in rng.uniform(-0.8, 0.8, n)],
        'physics_substeps': int(rng.choice([4, 10])),
    }
    g = [1.0, 1.0 / inertia]
    if n == 3:
        ind = float(rng.uniform(0.2, 1.0))
        plant.update(
            motor_inductance_h=ind,
            motor_resistance_ohm=float(rng.uniform(0.5, 2)),
            motor_back_emf_n_m_s=float(rng.uniform(0.0, 0.5)),
        )
        g.append(1.0 / ind)
    kind = str(rng.choice(['sine', 'sum_of_sines', 'step']))
    terms = 1 if kind == 'sine' else int(rng.integers(2, 4))
    ctrl: dict[str, Any] = {
        'method': method or str(rng.choice(['command_filter', 'dsc'])),
        'gains_k': [float(x) for x in rng.uniform(2.0, 30.0, n)],
        'gains_a': [float(x) for x in rng.uniform(0.3, 3.0, n)],
        'adaptation_rho': float(rng.uniform(0.1, 2.0)),
        'adaptation_beta': float(rng.uniform(0.5, 5.0)),
        'control_gains_g': [x * float(rng.uniform(0.8, 1.2)) for x in g],
        'hysteresis_gamma': gamma * float(rng.uniform(0.9, 1.1)),
        'filter_omega_n_rad_s': float(rng.uniform(20.0, 120.0)),
        'filter_tau': float(rng.uniform(0.4, 1.0)),
        'dsc_filter_time_constant_s': float(rng.uniform(0.01, 0.05)),
        'rbf_points_per_dim': int(rng.integers(2, 6)),
        'rbf_width': float(rng.uniform(0.5, 2.0)),
        'cross_term_sign': str(rng.choice(['corrected', 'paper_printed'])),
        'output_limit': float(rng.choice([0.0, rng.uniform(1.0, 8.0)])),
        'reference_kind': kind,
        'reference_amplitudes_rad': [float(x) for x in rng.uniform(-0.6, 0.6, terms)],
        'reference_frequencies_rad_s': [float(x) for x in rng.uniform(0.0, 5.0, terms)],
        'reference_phases_rad': [float(x) for x in rng.uniform(-3.0, 3.0, terms)],
        'reference_offset_rad': float(rng.uniform(-0.3, 0.3)),
        'reference_step_height_rad': float(rng.uniform(-0.8, 0.8)),
        'reference_step_start_s': float(rng.uniform(0.0, 1.0)),
        'reference_step_rise_s': float(rng.uniform(0.05, 0.8)),
    }
    # A wide bound: most random runs go the whole way (the bound tests are separate).
    return make_run(base, plant, ctrl, {'signal_bound': 1e4})


RANDOM_SEEDS = range(10)


def seeded_config(seed: int, paper: RunConfig, third: RunConfig) -> RunConfig:
    """Return random configuration ``seed``: even seeds command_filter, odd ones dsc."""
    return random_config(
        np.random.default_rng(seed), paper, third, ('command_filter', 'dsc')[seed % 2]
    )


# --- plant -----------------------------------------------------------------------------------


def test_backlash_map_is_the_readable_map() -> None:
    rng = np.random.default_rng(1)
    for _ in range(2000):
        m, c = rng.uniform(0.1, 5.0), rng.uniform(0.05, 2.0)
        params = HysteresisParams(m, c + rng.uniform(0.01, 5.0), c)
        u0, v0, v1 = rng.normal(0, 3, 3)
        v1 = v0 if rng.random() < 0.05 else v1
        assert backlash_step(params.m, params.gamma, params.c, u0, v0, v1) == oracle_map(
            params, u0, v0, v1
        )


PLANTS = [
    (SingleLinkArm(), 'backlash', (0.5, 0.0), 10),
    (SingleLinkArm(0.8, 1.3, 0.7, 9.81, Disturbance(-1.5, 2.5)), 'backlash', (-0.3, 1.2), 3),
    (ArmWithMotor(), 'backlash', (0.5, 0.0, 0.0), 10),
    (
        ArmWithMotor(0.4, 1.1, 0.9, 9.8, 0.3, 1.7, 0.4, Disturbance(0.7, 3.0)),
        'linear',
        (0.1, -0.5, 0.2),
        5,
    ),
    (IntegratorChain((1.0, 2.0)), 'linear', (0.5, 0.0), 10),
    (IntegratorChain((1.0, 0.5, 3.0, 2.0)), 'backlash', (0.2, -0.1, 0.3, 0.0), 7),
]


def _actuators(kind: str) -> tuple[Any, Any]:
    if kind == 'linear':
        return LinearActuator(3.0), LinearActuator(3.0)
    params = HysteresisParams(1.3, 4.125, 0.432, u0=0.2, v0=-0.1)
    return BacklashHysteresis(params), BacklashHysteresis(params)


@pytest.mark.parametrize('model,act,x0,substeps', PLANTS)
def test_fast_plant_steps_like_plant_simulator(
    model: Any, act: str, x0: tuple[float, ...], substeps: int
) -> None:
    ref_act, fast_act = _actuators(act)
    ref = PlantSimulator(model, ref_act, x0, substeps)
    fast = Plant(model, fast_act, x0, substeps)
    rng = np.random.default_rng(7)
    for _ in range(2):
        for k in range(300):
            v = float(rng.normal(0.0, 2.0)) if k % 7 else fast.v  # some held commands
            t_s = k * 2e-3 + 0.1
            assert fast.step(v, t_s, 2e-3) == ref.step(v, t_s, 2e-3)
            assert np.array_equal(fast.state, ref.state)
            assert fast.u == ref.u
        ref.reset()
        fast.reset()
        assert np.array_equal(fast.state, ref.state) and fast.u == ref.u
    view = fast.state_view  # no copy: follows the steps
    fast.step(1.0, 0.0, 2e-3)
    assert np.array_equal(view, fast.state) and fast.model is model


@pytest.mark.parametrize('act', ['backlash', 'linear'])
def test_fast_plant_rejects_what_plant_simulator_rejects(act: str) -> None:
    ref_act, fast_act = _actuators(act)
    ref = PlantSimulator(SingleLinkArm(), ref_act, (0.5, 0.0), 10)
    fast = Plant(SingleLinkArm(), fast_act, (0.5, 0.0), 10)
    for v, dt in [(1.0, 0.0), (1.0, -1e-3), (math.nan, 1e-3), (math.inf, 1e-3)]:
        with pytest.raises(ValueError) as ref_exc:
            ref.step(v, 0.0, dt)
        with pytest.raises(ValueError) as fast_exc:
            fast.step(v, 0.0, dt)
        assert str(fast_exc.value) == str(ref_exc.value)
    assert np.array_equal(fast.state, ref.state) and fast.u == ref.u
    bad_args: list[dict[str, Any]] = [
        {'initial_state': (0.5,)},
        {'initial_state': (0.5, math.nan)},
        {'substeps': 0},
    ]
    for bad in bad_args:
        args: dict[str, Any] = {'initial_state': (0.5, 0.0), 'substeps': 10, **bad}
        with pytest.raises(ValueError) as ref_exc:
            PlantSimulator(SingleLinkArm(), ref_act, **args)
        with pytest.raises(ValueError) as fast_exc:
            Plant(SingleLinkArm(), fast_act, **args)
        assert str(fast_exc.value) == str(ref_exc.value)


def test_fast_plant_raises_where_math_sin_raises() -> None:
    params = HysteresisParams(1.0, 4.125, 0.432)
    ref = PlantSimulator(SingleLinkArm(), BacklashHysteresis(params), (0.5, 1e308), 10)
    fast = Plant(SingleLinkArm(), BacklashHysteresis(params), (0.5, 1e308), 10)
    for _ in range(3):
        outcomes = []
        for plant in (ref, fast):
            try:
                outcomes.append(('ok', plant.step(1.0, 0.0, 1.0)))
            except ValueError as exc:
                outcomes.append(('error', str(exc)))
        assert outcomes[0] == outcomes[1]
        assert np.array_equal(fast.state, ref.state, equal_nan=True) and fast.u == ref.u
    assert outcomes[0] == ('error', 'math domain error')


def test_fast_plant_from_config_is_build_simulator(paper: RunConfig, third: RunConfig) -> None:
    for cfg in (paper, third):
        ref = simulator(cfg.plant)
        fast = Plant.from_config(cfg.plant)
        for k in range(500):
            v = math.sin(k * 0.01) * 3.0
            assert fast.step(v, k * 1e-3, 1e-3) == ref.step(v, k * 1e-3, 1e-3)
        assert np.array_equal(fast.state, ref.state)


# --- controller pieces -----------------------------------------------------------------------


def test_rbf_norm_and_reference_kernels(paper: RunConfig, third: RunConfig) -> None:
    rng = np.random.default_rng(3)
    for seed in RANDOM_SEEDS:
        cfg = seeded_config(seed, paper, third).controller
        rbf = make_controller(cfg).rbf
        net = network(cfg)
        assert np.array_equal(net.centres, rbf.centres)
        assert net.inv_eta2 == 1.0 / (rbf.width * rbf.width)
        ref = reference_of(cfg)
        compiled = reference_params(cfg)
        for _ in range(50):
            x = rng.uniform(-3.0, 3.0, cfg.order)
            got = rbf_squared_norm(net, x)
            assert got == _libm_squared_norm(rbf, x)
            assert got == pytest.approx(rbf.squared_norm(x), rel=1e-14, abs=1e-300)
        for t in [
            0.0,
            *np.linspace(0.0, 60.0, 3001),
            cfg.reference_step_start_s,
            cfg.reference_step_start_s + cfg.reference_step_rise_s,
        ]:
            assert reference_eval(compiled, float(t)) == ref(float(t))


def _controller_pair(cfg: ControllerConfig) -> tuple[Any, Controller]:
    ref = make_controller(cfg)
    fast = Controller(cfg)
    assert fast.field_names == ref.field_names
    assert fast.config is cfg and fast.steps == 0
    return ref, fast


def _same_step(ref: Any, fast: Controller, t: float, x: Any, dt: float) -> Any:
    """Step both controllers; return the step, or None if both raised the same error."""
    try:
        a = ref.step(t, x, dt)
    except (ValueError, ControllerDiverged) as exc:
        with pytest.raises(type(exc)) as fast_exc:
            fast.step(t, x, dt)
        assert str(fast_exc.value) == str(exc)
        return None
    b = fast.step(t, x, dt)
    assert (b.v, b.values, b.limited) == (a.v, a.values, a.limited)
    assert fast.steps == ref.steps
    assert np.array_equal(np.asarray(fast.theta_hat), np.asarray(ref.theta_hat))
    return a


@pytest.mark.usefixtures('libm_rbf')
@pytest.mark.parametrize('seed', RANDOM_SEEDS)
def test_fast_controller_steps_like_the_readable_one(
    seed: int, paper: RunConfig, third: RunConfig
) -> None:
    run = seeded_config(seed, paper, third)
    ref, fast = _controller_pair(run.controller)
    plant = simulator(run.plant)
    dt = run.controller.control_period_s
    out = np.empty(len(fast.field_names))
    for k in range(400):
        t, x = k * dt, plant.state
        a = _same_step(ref, fast, t, x, dt)
        if a is None:  # diverged (both the same way)
            break
        plant.step(a.v, t, dt)
        if k == 200:
            ref.reset()
            fast.reset()
            assert fast.steps == 0 and np.all(np.asarray(fast.theta_hat) == 0.0)
    # step_into: same numbers without allocating.
    ref2, fast2 = _controller_pair(run.controller)
    for k in range(50):
        t, x = k * dt, np.array([0.01 * k, -0.005 * k, 0.01][: run.controller.order])
        try:
            a = ref2.step(t, x, dt)
        except ControllerDiverged as exc:
            with pytest.raises(ControllerDiverged, match=re.escape(str(exc))):
                fast2.step_into(t, x, dt, out)
            break
        assert fast2.step_into(t, x, dt, out) == a.v
        assert tuple(out.tolist()) == a.values and fast2.limited == a.limited
    if run.controller.method == 'command_filter':
        x = plant.state
        assert fast.lyapunov(0.7, x) == ref.lyapunov(0.7, x)
        assert np.array_equal(fast.xi, ref.xi)


@pytest.mark.usefixtures('libm_rbf')
def test_fast_controller_rejects_bad_states(paper: RunConfig, third: RunConfig) -> None:
    for cfg in (paper.controller, third.controller, paper.with_method('dsc').controller):
        ref, fast = _controller_pair(cfg)
        n = cfg.order
        bad_states: list[Any] = [
            np.zeros(n + 1),
            np.zeros(n - 1),
            [0.0] * (n + 2),
            np.full(n, math.nan),
            [math.inf] + [0.0] * (n - 1),
            np.zeros((n, 1)),
        ]
        for bad in bad_states:
            with pytest.raises(ValueError) as ref_exc:
                ref.step(0.0, bad, 1e-3)
            with pytest.raises(ValueError) as fast_exc:
                fast.step(0.0, bad, 1e-3)
            assert str(fast_exc.value) == str(ref_exc.value)
        out = np.empty(len(fast.field_names))
        for bad in [np.zeros(n + 1), np.full(n, math.nan)]:
            with pytest.raises(ValueError) as ref_exc:
                ref.step(0.0, bad, 1e-3)
            with pytest.raises(ValueError) as fast_exc:
                fast.step_into(0.0, bad, 1e-3, out)
            assert str(fast_exc.value) == str(ref_exc.value)
        assert fast.steps == 0 and ref.steps == 0
        _same_step(ref, fast, 0.0, np.full(n, 0.1), 1e-3)


@pytest.mark.usefixtures('libm_rbf')
@pytest.mark.parametrize('method', ['command_filter', 'dsc'])
def test_fast_controller_diverges_like_the_readable_one(method: str, paper: RunConfig) -> None:
    # A non-finite law output (huge gains, set past validation) ...
    cfg = dataclasses.replace(paper.controller, method=method, gains_k=(1e160, 1e160))
    ref, fast = _controller_pair(cfg)
    for c in (ref, fast):
        with pytest.raises(ControllerDiverged) as exc:
            c.step(0.0, (0.5, 0.0), 1e-3)
        assert str(exc.value).startswith('control law gave v = np.float64(')
    assert str(exc.value) == 'control law gave v = np.float64(-inf)'
    # ... and a finite v whose next controller state is not (a huge period).
    ref, fast = _controller_pair(paper.with_method(method).controller)
    _same_step(ref, fast, 0.0, (0.5, 0.0), 1e-3)
    messages = []
    for c in (ref, fast):
        with pytest.raises(ControllerDiverged) as exc:
            c.step(1e-3, (0.4, 0.3), 1e308)
        messages.append(str(exc.value))
    assert messages[0] == messages[1] == 'controller state became non-finite at t = 0.001 s'
    # Nothing changed: the next steps agree again.
    for k in range(2, 20):
        _same_step(ref, fast, k * 1e-3, (0.4 - 0.01 * k, 0.3), 1e-3)


@pytest.mark.usefixtures('libm_rbf')
def test_fast_controller_reconfigures_like_the_readable_one(paper: RunConfig) -> None:
    for method in ('command_filter', 'dsc'):
        cfg = paper.with_method(method).controller
        ref, fast = _controller_pair(cfg)
        for k in range(100):
            _same_step(ref, fast, k * 1e-3, (0.5 - 0.002 * k, 0.1), 1e-3)
        live = cfg.replace(
            {
                'gains_k': [5.0, 20.0],
                'adaptation_beta': 3.0,
                'reference_kind': 'sum_of_sines',
                'reference_amplitudes_rad': [0.3, 0.1],
                'reference_frequencies_rad_s': [1.0, 3.0],
                'reference_phases_rad': [0.0, 0.5],
            }
        )
        ref.reconfigure(live)
        fast.reconfigure(live)
        assert fast.config is live
        for k in range(100, 200):
            _same_step(ref, fast, k * 1e-3, (0.3, -0.1 + 0.001 * k), 1e-3)
        for bad in (
            cfg.replace({'filter_tau': 0.5}),
            cfg.replace({'method': 'dsc' if method == 'command_filter' else 'command_filter'}),
        ):
            with pytest.raises(ValueError) as ref_exc:
                ref.reconfigure(bad)
            with pytest.raises(ValueError) as fast_exc:
                fast.reconfigure(bad)
            assert str(fast_exc.value) == str(ref_exc.value)
        _same_step(ref, fast, 0.2, (0.3, 0.1), 1e-3)


def test_fast_controller_rejects_unknown_method(paper: RunConfig) -> None:
    cfg = dataclasses.replace(paper.controller, method='lqr')
    with pytest.raises(ValueError) as ref_exc:
        make_controller(cfg)
    with pytest.raises(ValueError) as fast_exc:
        Controller(cfg)
    assert str(fast_exc.value).startswith(str(ref_exc.value))  # + the accepted names
    assert 'accepted: cf, command_filter, dsc, pid' in str(fast_exc.value)


# --- closed loop -----------------------------------------------------------------------------


@pytest.mark.usefixtures('libm_rbf')
@pytest.mark.parametrize('method', ['command_filter', 'dsc', 'pid'])
def test_paper_example_20s(method: str, paper: RunConfig) -> None:
    cfg = paper.with_method(method)
    ref = simulate(cfg)
    fast = simulate_fast(cfg)
    assert ref.completed and len(fast.time_s) == 20000
    assert run_diff(ref, fast) <= TOL


@pytest.mark.parametrize('method', ['command_filter', 'dsc', 'pid'])
def test_paper_example_20s_against_numpy_rounding(method: str, paper: RunConfig) -> None:
    cfg = paper.with_method(method)
    ref = simulate(cfg)
    fast = simulate_fast(cfg)
    assert run_rel_diff(ref, fast) <= TOL
    window, bound = cfg.experiment.window_s, cfg.experiment.signal_bound
    m_ref = compute_metrics(ref, window, bound, 20.0)
    m_fast = compute_metrics(fast, window, bound, 20.0)
    for key, value in m_ref.items():
        if isinstance(value, float):
            assert m_fast[key] == pytest.approx(value, rel=1e-10)
        else:
            assert m_fast[key] == value


@pytest.mark.usefixtures('libm_rbf')
@pytest.mark.parametrize('method', ['command_filter', 'dsc', 'pid'])
def test_third_order_plant(method: str, third: RunConfig) -> None:
    cfg = third.with_method(method)
    ref = simulate(cfg, 5.0)
    fast = simulate_fast(cfg, 5.0)
    assert ref.completed and fast.state.shape == (5000, 3)
    assert run_diff(ref, fast) <= TOL


@pytest.mark.usefixtures('libm_rbf')
@pytest.mark.parametrize('seed', RANDOM_SEEDS)
def test_random_configurations(seed: int, paper: RunConfig, third: RunConfig) -> None:
    cfg = seeded_config(seed, paper, third)
    ref = simulate(cfg, 2.0)
    fast = simulate_fast(cfg, 2.0)
    assert run_diff(ref, fast) <= TOL


def _step_run(base: RunConfig, method: str) -> RunConfig:
    """Return a run whose 2 rad step at 1 s drives the torque past 40 N m at about 1.05 s."""
    return make_run(
        base,
        exp={'signal_bound': 40.0},
        ctrl={
            'method': method,
            'reference_kind': 'step',
            'reference_step_height_rad': 2.0,
            'reference_step_start_s': 1.0,
            'reference_step_rise_s': 0.3,
        },
    )


def _stopping_runs(paper: RunConfig, third: RunConfig) -> dict[str, RunConfig]:
    def raw(base: RunConfig, bound: float, **ctrl: Any) -> RunConfig:
        # dataclasses.replace: past validation, as the divergence cases need.
        return RunConfig(
            base.plant,
            dataclasses.replace(base.controller, **ctrl),
            dataclasses.replace(base.experiment, signal_bound=bound),
            'test',
        )

    return {
        'bound_mid_run': _step_run(paper, 'command_filter'),
        'bound_mid_run_dsc': _step_run(paper, 'dsc'),
        'bound_first_step': make_run(paper, exp={'signal_bound': 0.6}),
        'bound_third_order': make_run(third, exp={'signal_bound': 20.0}),
        'law_overflows': raw(paper, 1000.0, gains_k=(1e160, 1e160)),
        'law_overflows_dsc': raw(paper, 1000.0, gains_k=(1e160, 1e160), method='dsc'),
        'state_overflows': raw(paper, 1e300, gains_k=(1e4, 1e4), cross_term_sign='paper_printed'),
        'state_overflows_dsc': raw(
            paper, 1e300, gains_k=(3e4, 3e4), method='dsc', cross_term_sign='paper_printed'
        ),
        'order_mismatch': RunConfig(paper.plant, third.controller, paper.experiment, 'test'),
    }


@pytest.mark.usefixtures('libm_rbf')
def test_runs_stop_like_simulate(paper: RunConfig, third: RunConfig) -> None:
    stopped_mid_run = 0
    for name, cfg in _stopping_runs(paper, third).items():
        ref = simulate(cfg, 3.0)
        fast = simulate_fast(cfg, 3.0)
        assert not ref.completed, name
        assert run_diff(ref, fast) <= TOL, name
        stopped_mid_run += 10 < len(ref.time_s) < 3000
    assert stopped_mid_run >= 4


def test_plant_math_domain_error_raises_like_simulate(paper: RunConfig) -> None:
    # A finite v past 1.8e308 / gamma makes u = -inf, the next RK4 stage angle -inf, and
    # math.sin(-inf) raises in the readable plant: simulate() lets that ValueError out.
    ctrl = dataclasses.replace(
        paper.controller, gains_k=(1e153, 1e154), control_gains_g=(1.0, 0.01)
    )
    cfg = RunConfig(paper.plant, ctrl, paper.experiment, 'test')
    for run in (simulate, simulate_fast):
        with pytest.raises(ValueError, match='^math domain error$'):
            run(cfg, 0.1)
    for batch_run in (simulate_batch, simulate_batch_metrics):
        with pytest.raises(ValueError, match='^batch member 1: math domain error$'):
            batch_run([paper, cfg], 0.1)


@pytest.mark.usefixtures('libm_rbf')
def test_progress_calls_like_simulate(paper: RunConfig) -> None:
    for cfg, t_end in [(paper, 2.5), (_step_run(paper, 'dsc'), 3.0)]:
        calls: list[list[tuple[int, int]]] = [[], []]
        ref = simulate(cfg, t_end, progress=lambda k, n, c=calls[0]: c.append((k, n)))
        fast = simulate_fast(cfg, t_end, progress=lambda k, n, c=calls[1]: c.append((k, n)))
        assert calls[0] == calls[1] and calls[0][:2] == [
            (0, int(t_end * 1000)),
            (1000, int(t_end * 1000)),
        ]
        assert run_diff(ref, fast) <= TOL
        assert_identical(fast, simulate_fast(cfg, t_end))


# --- batch -----------------------------------------------------------------------------------


def _mixed_batch(paper: RunConfig, third: RunConfig) -> list[RunConfig]:
    rng = np.random.default_rng(11)
    cfgs = [
        paper,
        paper.with_method('dsc'),
        third,
        third.with_method('dsc'),
        make_run(paper, ctrl={'gains_k': [4.0, 25.0], 'cross_term_sign': 'paper_printed'}),
        _step_run(paper, 'command_filter'),
        make_run(third, ctrl={'method': 'dsc', 'gains_k': [5.0, 8.0, 12.0], 'output_limit': 3.0}),
    ]
    cfgs += [random_config(rng, paper, third) for _ in range(5)]
    stops = _stopping_runs(paper, third)
    cfgs += [stops['state_overflows'], stops['law_overflows_dsc'], stops['order_mismatch']]
    return cfgs


@pytest.mark.parametrize('workers', [None, 1, 3])
def test_mixed_batch_members_equal_their_single_runs(
    workers: int | None, paper: RunConfig, third: RunConfig
) -> None:
    cfgs = _mixed_batch(paper, third)
    runs = simulate_batch(cfgs, 1.5, workers=workers)
    assert len(runs) == len(cfgs)
    for cfg, run in zip(cfgs, runs):
        assert_identical(run, simulate_fast(cfg, 1.5))
    assert {r.method for r in runs} == {'command_filter', 'dsc'}
    assert {r.state.shape[1] for r in runs} == {2, 3}
    assert sum(not r.completed for r in runs) >= 4


def test_batch_metrics_equal_compute_metrics_of_single_runs(
    paper: RunConfig, third: RunConfig
) -> None:
    cfgs = _mixed_batch(paper, third)
    cfgs += [
        make_run(
            cfg,
            exp={
                't_end_s': 1.0 + 0.5 * i,
                'metric_window_start_s': 0.2 * i,
                'metric_window_end_s': 1.0 + 0.5 * i,
            },
        )
        for i, cfg in enumerate(cfgs[:4])
    ]
    for t_end in (None, 1.2):
        metrics = simulate_batch_metrics(cfgs, t_end)
        for cfg, got in zip(cfgs, metrics):
            te = cfg.experiment.t_end_s if t_end is None else t_end
            run = simulate_fast(cfg, te)
            want = compute_metrics(run, cfg.experiment.window_s, cfg.experiment.signal_bound, te)
            if run.note:
                want['note'] = run.note
            assert got == want


@pytest.mark.usefixtures('libm_rbf')
def test_batch_metrics_are_hyst_sim_json_of_the_readable_loop(paper: RunConfig) -> None:
    cfgs = [paper, paper.with_method('dsc'), make_run(paper, exp={'signal_bound': 0.6})]
    for cfg, got in zip(cfgs, simulate_batch_metrics(cfgs, 2.0)):
        run = simulate(cfg, 2.0)
        want = compute_metrics(run, cfg.experiment.window_s, cfg.experiment.signal_bound, 2.0)
        if run.note:
            want['note'] = run.note
        assert got == want


@pytest.mark.usefixtures('libm_rbf')
def test_hot_loop_of_the_drop_ins(paper: RunConfig) -> None:
    # The loop a node runs: Controller.step_into on Plant.state_view.
    ref = simulate(paper, 0.5)
    plant = Plant.from_config(paper.plant)
    ctrl = Controller(paper.controller)
    out = np.empty(len(ctrl.field_names))
    for k in range(500):
        t = k / 1000
        assert np.array_equal(plant.state_view, ref.state[k])
        v = ctrl.step_into(t, plant.state_view, 1e-3, out)
        assert (v, tuple(out.tolist())) == (ref.v[k], tuple(ref_values(ref, k)))
        assert plant.step(v, t, 1e-3) == ref.u[k]


def ref_values(run: RunData, k: int) -> list[float]:
    return [float(run.fields[name][k]) for name in run.fields]


def test_kernels_compile_once_per_process(paper: RunConfig, third: RunConfig) -> None:
    plant = Plant.from_config(paper.plant)
    ctrl = Controller(paper.controller)
    ctrl.step_into(0.0, plant.state_view, 1e-3, np.empty(len(ctrl.field_names)))
    simulate_batch(_mixed_batch(paper, third), 0.05)
    simulate_batch_metrics(_mixed_batch(paper, third), 0.05)
    simulate_fast(third, 0.05, progress=lambda k, n: None)
    kernels = [
        getattr(mod, name)
        for mod in (
            pk,
            *models.kernel_sources()[1:],
            laws,
            laws.common,
            *laws.kernel_sources()[4:],
            fastsim,
            closed_loop,
        )
        for name in dir(mod)
        if hasattr(getattr(mod, name), 'signatures')
    ]
    assert len(kernels) > 10
    # Once per kind of constants (a law's or a model's named tuples), else once: never a
    # second specialisation for another array layout or a literal argument.
    for fn in kernels:
        kinds = [
            tuple(a for a in sig if isinstance(a, numba.types.BaseNamedTuple))
            for sig in fn.signatures
        ]
        assert len(kinds) == len(set(kinds)), (fn.__name__, fn.signatures)
