"""Known answers of the plant's effects (hyst_sim.models.sensor, arm, plant), one by one."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hyst_lab.offline.fastsim import simulate_batch_metrics, simulate_fast
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_node_common.paramspec import ConfigError
from hyst_sim.config import PlantConfig
from hyst_sim.models.arm import inline_tanh
from hyst_sim.models.sensor import standard_normal
from hyst_sim.plant import config_params, new_state, plant_params, plant_step, work_size
from hyst_sim.plants import LinearActuator, SingleLinkArm

REPO = Path(__file__).resolve().parents[3]
SCENARIOS = sorted(p.stem for p in (REPO / 'config' / 'scenarios').glob('*.yaml'))
DT = 1e-3


def plant_cfg(**changes: object) -> PlantConfig:
    """Return the paper's plant config with ``changes``."""
    return load_run_config().plant.replace(dict(changes))


def drive(cfg: PlantConfig, commands: np.ndarray) -> dict[str, np.ndarray]:
    """Step the plant of ``cfg`` with ``commands``; return x, y, u per step (after it)."""
    p = config_params(cfg)
    s = new_state(p)
    work = np.zeros(work_size(len(p.initial_state)))
    rows: dict[str, list[object]] = {'x': [], 'y': [], 'u': []}
    for k, v in enumerate(commands):
        assert plant_step(p, s, float(v), k * DT, DT, work, np.zeros(0), 0) == 0
        rows['x'].append(s.x.copy())
        rows['y'].append(s.y.copy())
        rows['u'].append(float(s.actuator[0]))
    return {key: np.asarray(val) for key, val in rows.items()}


COMMANDS = np.sin(np.arange(2000) * 0.01) * 3.0


def test_quantized_position_is_an_exact_multiple_of_the_resolution() -> None:
    res = 2 * math.pi / 4096
    out = drive(plant_cfg(encoder_resolution_rad=res), COMMANDS)
    q = out['y'][:, 0]
    assert np.array_equal(q, np.round(q / res) * res)  # the float of n * res, n whole
    assert np.all(np.abs(out['y'][:, 0] - out['x'][:, 0]) <= res / 2 + 1e-15)
    assert np.array_equal(out['y'][:, 1], out['x'][:, 1])  # dq measured as it is


def test_noise_has_its_standard_deviation_and_the_seed_reproduces_it() -> None:
    draws = np.array([standard_normal(7, k, 0) for k in range(100_000)])
    assert abs(draws.std() - 1.0) < 0.03 and abs(draws.mean()) < 0.01
    assert np.array_equal(draws[:50], [standard_normal(7, k, 0) for k in range(50)])
    other = np.array([standard_normal(8, k, 0) for k in range(1000)])
    assert not np.array_equal(other, draws[:1000])
    cfg = plant_cfg(position_noise_std_rad=0.01, velocity_noise_std_rad_s=0.1, noise_seed=3)
    a, b = drive(cfg, COMMANDS), drive(cfg, COMMANDS)
    assert np.array_equal(a['y'], b['y'])
    noise = a['y'] - a['x']
    assert noise[:, 0].std() == pytest.approx(0.01, rel=0.1)
    assert noise[:, 1].std() == pytest.approx(0.1, rel=0.1)


def test_an_actuation_delay_of_n_periods_shifts_the_applied_torque_by_n_samples() -> None:
    free = drive(plant_cfg(), COMMANDS)
    for n in (1, 3):
        late = drive(plant_cfg(actuation_delay_periods=n), np.concatenate([COMMANDS, [0] * n]))
        assert np.array_equal(late['u'][n:], free['u'])
        assert np.all(late['u'][:n] == late['u'][0])  # the initial command held


def test_a_measurement_delay_of_n_periods_shows_the_state_n_steps_late() -> None:
    cfg = plant_cfg(measurement_delay_periods=4)
    out = drive(cfg, COMMANDS)
    assert np.array_equal(out['y'][4:], out['x'][:-4])
    initial = np.asarray(cfg.initial_state)
    assert np.array_equal(out['y'][:3], np.tile(initial, (3, 1)))


def test_the_velocity_estimate_is_the_filtered_difference_of_the_measured_position() -> None:
    res, tc = 2 * math.pi / 4096, 0.005
    out = drive(
        plant_cfg(
            encoder_resolution_rad=res,
            velocity_from_position=True,
            velocity_filter_time_constant_s=tc,
        ),
        COMMANDS,
    )
    q = np.concatenate([[round(0.5 / res) * res], out['y'][:, 0]])
    dqf, want = 0.0, []
    for k in range(1, len(q)):
        dqf += DT / (tc + DT) * ((q[k] - q[k - 1]) / DT - dqf)
        want.append(dqf)
    assert np.allclose(out['y'][:, 1], want, rtol=0, atol=1e-12)
    assert np.max(np.abs(out['y'][:, 1] - out['x'][:, 1])) < 0.5


def _one_step_acceleration(cfg: PlantConfig, q: float, dq: float, torque: float) -> float:
    """Return (dq_1 - dq_0) / h of one tiny RK4 step from (q, dq) under ``torque``."""
    model = cfg.replace({'disturbance_amplitude': 0.0}).build_model()
    p = plant_params(model, LinearActuator(1.0), (q, dq), 1)
    s = new_state(p)
    h = 1e-7
    plant_step(p, s, torque, 0.0, h, np.zeros(work_size(2)), np.zeros(0), 0)
    return float((s.x[1] - dq) / h)


def test_friction_against_a_hand_computed_acceleration() -> None:
    fc, fv, w = 0.5, 0.2, 0.01
    cfg = plant_cfg(friction_coulomb_n_m=fc, friction_viscous_n_m_s=fv, friction_smoothing_rad_s=w)
    arm = SingleLinkArm()
    q, dq, u = 0.3, 0.7, 2.0
    g_torque = 0.5 * arm.link_mass_kg * arm.gravity_m_s2 * arm.link_length_m
    want = (u - g_torque * math.sin(q) - fc * math.tanh(dq / w) - fv * dq) / arm.inertia_kg_m2
    assert _one_step_acceleration(cfg, q, dq, u) == pytest.approx(want, rel=1e-5)


def test_the_friction_tanh_is_within_4_ulp_of_the_c_library() -> None:
    rng = np.random.default_rng(7)
    points = np.concatenate(
        [
            rng.uniform(-20.0, 20.0, 50_000),
            10.0 ** rng.uniform(-300.0, 1.5, 50_000) * rng.choice([-1.0, 1.0], 50_000),
            np.arange(-463, 464) * math.log(2.0) / 16.0,  # the table's edges
            [0.0, 19.06, 19.07, 19.99, 20.0, 20.01, 1e300],
        ]
    )
    ulps = [abs(inline_tanh(float(r)) - math.tanh(r)) / math.ulp(math.tanh(r)) for r in points]
    assert max(ulps) <= 4.0
    assert math.copysign(1.0, inline_tanh(-0.0)) == -1.0
    assert inline_tanh(math.inf) == 1.0 and inline_tanh(-math.inf) == -1.0
    assert math.isnan(inline_tanh(math.nan))


def test_the_payload_changes_the_dynamics_at_its_time_and_not_before() -> None:
    t_pick = 0.5
    free = drive(plant_cfg(), COMMANDS)
    load = drive(plant_cfg(payload_time_s=t_pick, payload_mass_kg=0.5), COMMANDS)
    k = int(round(t_pick / DT))
    assert np.array_equal(load['x'][: k - 1], free['x'][: k - 1])
    assert not np.array_equal(load['x'][k + 1], free['x'][k + 1])
    q, dq, u = 0.3, 0.0, 2.0
    after = plant_cfg(payload_time_s=0.0, payload_mass_kg=0.5, payload_inertia_kg_m2=0.1)
    arm = SingleLinkArm()
    g_torque = (0.5 * arm.link_mass_kg + 0.5) * arm.gravity_m_s2 * arm.link_length_m
    inertia = arm.inertia_kg_m2 + 0.5 * arm.link_length_m**2 + 0.1
    want = (u - g_torque * math.sin(q)) / inertia
    assert _one_step_acceleration(after, q, dq, u) == pytest.approx(want, rel=1e-5)


@pytest.mark.parametrize('kind', ['ramp', 'sine'])
def test_hysteresis_drift_follows_its_law(kind: str) -> None:
    a, period = 0.2, 2.0
    cfg = plant_cfg(
        hysteresis_drift=kind, hysteresis_drift_fraction=a, hysteresis_drift_period_s=period
    )
    p = config_params(cfg)
    from hyst_sim.models.backlash import backlash_step
    from hyst_sim.plant import actuator_apply

    for t in (0.0, 0.7, 1.9, 3.0):
        f = min(t / period, 1.0) if kind == 'ramp' else math.sin(2 * math.pi * t / period)
        scale = 1.0 + a * f
        hs = np.array([0.1, -0.2])
        got = actuator_apply(p.actuator, hs, 0.9, t)
        a0 = p.actuator
        assert got == backlash_step(a0.m * scale, a0.gamma * scale, a0.c * scale, 0.1, -0.2, 0.9)


@pytest.mark.parametrize(
    ('name', 'value'),
    [
        ('encoder_resolution_rad', -0.001),
        ('position_noise_std_rad', math.nan),
        ('measurement_delay_periods', 5000),
        ('actuation_delay_periods', -1),
        ('friction_coulomb_n_m', math.inf),
        ('friction_smoothing_rad_s', 0.0),
        ('payload_mass_kg', -1.0),
        ('hysteresis_drift', 'wobble'),
        ('hysteresis_drift_fraction', 2.0),
    ],
)
def test_bad_effect_parameters_are_refused_with_their_name(name: str, value: object) -> None:
    with pytest.raises(ConfigError, match=name):
        plant_cfg(**{name: value})


def _scenario(name: str) -> RunConfig:
    return load_run_config(REPO / 'config' / 'scenarios' / f'{name}.yaml')


def test_every_scenario_loads_and_the_nominal_one_is_the_paper() -> None:
    assert 'nominal' in SCENARIOS and 'realistic' in SCENARIOS and len(SCENARIOS) == 9
    nominal = simulate_fast(_scenario('nominal'), 20.0)
    paper = simulate_fast(load_run_config(), 20.0)
    assert np.array_equal(nominal.v, paper.v)


def test_a_scenario_gives_the_same_metrics_alone_and_in_a_batch() -> None:
    cfg = _scenario('realistic')
    alone = simulate_batch_metrics([cfg], 2.0, workers=1)[0]
    batch = simulate_batch_metrics([_scenario('noise'), cfg, cfg], 2.0)
    assert batch[1] == alone == batch[2]
    run = simulate_fast(cfg, 2.0)
    assert run.measured is not None and not np.array_equal(run.measured, run.state)
    assert float(np.sqrt(np.mean(run.e1**2))) != float(np.sqrt(np.mean(run.e1_measured**2)))
