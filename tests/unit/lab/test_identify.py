"""
``hyst identify`` without ROS: bags of other writers made from the offline loop, bad input.

The bags here hold only ``/joint_states`` (position, velocity, effort = the applied u) and
``/effort_controller/commands`` (v), written with rosbags' rosbag2 writer from the compiled
offline loop (the floats the plant node computes), so they exercise the path of a bag that
carries no controller state and no run record. The runs recorded by ``hyst run`` are in
``test_identify_runs.py``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import get_typestore, Stores
from scipy import stats  # type: ignore[import-untyped]

from hyst_lab.identify import command
from hyst_lab.identify.fitting import fit, FreeParam, HELD, UNDETERMINED
from hyst_lab.identify.schema import noise_std
from hyst_lab.offline.fastsim import simulate_fast
from hyst_lab.offline.params import load_run_config, RunConfig

REPO = Path(__file__).resolve().parents[3]
THIRD_ORDER = REPO / 'config' / 'third_order.yaml'
STORE = get_typestore(Stores.ROS2_JAZZY)
JOINT_STATE = 'sensor_msgs/msg/JointState'
COMMANDS = 'std_msgs/msg/Float64MultiArray'
BAG_START_NS = 1_000_000_000  # log times of the written bags start here
# A plant the fit has not seen: every identified parameter off its paper.yaml start.
UNSEEN = {
    'inertia_kg_m2': 0.58,
    'link_mass_kg': 0.85,
    'disturbance_amplitude': 1.15,
    'disturbance_frequency_rad_s': 0.9,
    'hysteresis_m': 1.12,
    'hysteresis_gamma': 3.7,
    'hysteresis_c': 0.47,
}


def plant_config(changes: dict[str, Any], base: Path | None = None) -> RunConfig:
    cfg = load_run_config(base)
    return dataclasses.replace(cfg, plant=cfg.plant.replace(changes))


def _time(ns: int) -> Any:
    return STORE.types['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)


def write_bag(
    path: Path,
    cfg: RunConfig,
    t_end_s: float,
    effort: bool = True,
    commands: bool = True,
    constant_v: float | None = None,
    bad_sample: tuple[int, str, float] | None = None,
) -> Path:
    """
    Write the offline run of ``cfg`` as another writer's bag: joint states and commands only.

    The state at t_k carries the effort u_(k-1) applied before it (u(0) first), the command v_k
    follows it by half a period, as the lockstep plant and controller publish them.
    ``bad_sample``: (k, field, value) writes ``value`` into ``field`` ('position', 'velocity',
    'effort' or 'command') of sample k, as a faulty writer would.
    """
    run = simulate_fast(cfg, t_end_s)
    dt_ns = cfg.plant.control_period_ns
    js_type, cmd_type = STORE.types[JOINT_STATE], STORE.types[COMMANDS]
    layout = STORE.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    header = STORE.types['std_msgs/msg/Header']
    u_before = cfg.plant.hysteresis_u0
    with RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JOINT_STATE, typestore=STORE)
        cmd = writer.add_connection('/effort_controller/commands', COMMANDS, typestore=STORE)
        for k in range(run.time_s.shape[0]):
            stamp = k * dt_ns
            sample = {
                'position': run.state[k, 0],
                'velocity': run.state[k, 1],
                'effort': u_before if k == 0 else run.u[k - 1],
                'command': run.v[k] if constant_v is None else constant_v,
            }
            if bad_sample is not None and bad_sample[0] == k:
                sample[bad_sample[1]] = bad_sample[2]
            msg = js_type(
                header=header(stamp=_time(stamp), frame_id=''),
                name=['joint1'],
                position=np.array([sample['position']]),
                velocity=np.array([sample['velocity']]),
                effort=np.array([sample['effort']]) if effort else np.array([]),
            )
            writer.write(js, BAG_START_NS + stamp, STORE.serialize_cdr(msg, JOINT_STATE))
            if commands:
                data = cmd_type(layout=layout, data=np.array([sample['command']]))
                log_ns = BAG_START_NS + stamp + dt_ns // 2
                writer.write(cmd, log_ns, STORE.serialize_cdr(data, COMMANDS))
    return path


def identify(*argv: str) -> tuple[int, str, str, dict[str, Any] | None]:
    """Run ``hyst identify ARGV`` through the command module; return code, out, err, JSON."""
    parser = argparse.ArgumentParser(prog='hyst identify')
    command.add_arguments(parser)
    args = parser.parse_args(list(argv))
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = command.run(args)
    text = out.getvalue()
    data = json.loads(text) if code == 0 and '--json' in argv else None
    return code, text, err.getvalue(), data


def estimates(data: dict[str, Any]) -> dict[str, dict[str, Any]]:
    fits = [data['hysteresis'], data['arm']]
    return {e['name']: e for f in fits for e in f['estimates']}


def truth_of(cfg: RunConfig) -> dict[str, float]:
    p = cfg.plant
    return {
        'hysteresis_m': p.hysteresis_m,
        'hysteresis_gamma': p.hysteresis_gamma,
        'hysteresis_c': p.hysteresis_c,
        'inertia_kg_m2': p.inertia_kg_m2,
        'gravity_term_n_m': p.link_mass_kg * p.gravity_m_s2 * p.link_length_m,
        'disturbance_amplitude': p.disturbance_amplitude,
        'disturbance_frequency_rad_s': p.disturbance_frequency_rad_s,
        'motor_resistance_ohm': p.motor_resistance_ohm,
        'motor_back_emf_n_m_s': p.motor_back_emf_n_m_s,
    }


@pytest.fixture(scope='module')
def unseen_bags(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunConfig, Path, Path]:
    """Two bags of the unseen plant: the paper's reference and one of another amplitude."""
    root = tmp_path_factory.mktemp('foreign')
    cfg = plant_config(UNSEEN)
    other = dataclasses.replace(
        cfg, controller=cfg.controller.replace({'reference_amplitudes_rad': [0.3]})
    )
    return cfg, write_bag(root / 'fit', cfg, 2.0), write_bag(root / 'held_out', other, 1.0)


def test_foreign_bags_unseen_plant_and_held_out_bag(
    unseen_bags: tuple[RunConfig, Path, Path], tmp_path: Path
) -> None:
    cfg, fit_bag, held_out = unseen_bags
    out, figure = tmp_path / 'plant.yaml', tmp_path / 'fit.png'
    code, _, err, data = identify(
        str(fit_bag), str(held_out), '--json', '--out', str(out), '--figure', str(figure)
    )
    assert code == 0, err
    assert data is not None
    assert data['fit_bags'] == [str(fit_bag)] and data['validation']['bag'] == str(held_out)
    assert data['fit_samples'] == 1999  # the last state closes the last sample
    found = estimates(data)
    for name, true in truth_of(cfg).items():
        if name.startswith('motor_'):
            continue
        assert found[name]['status'] == 'determined', name
        assert found[name]['value'] == pytest.approx(true, rel=0.02), name
    # noise-free data of the same integrator: the validation is exact to rounding
    for key in ('nrmse_q', 'nrmse_dq', 'nrmse_u'):
        assert data['validation'][key] < 1e-6, key
    assert data['controller']['hysteresis_gamma'] == pytest.approx(3.7, rel=0.02)
    assert data['controller']['control_gains_g'][1] == pytest.approx(1.0 / 0.58, rel=0.02)
    written = load_run_config(out)
    assert written.plant.inertia_kg_m2 == pytest.approx(0.58, rel=0.02)
    assert written.plant.link_mass_kg == pytest.approx(0.85, rel=0.02)
    assert written.controller.hysteresis_gamma == written.plant.hysteresis_gamma
    assert figure.stat().st_size > 10_000 and figure.read_bytes()[:4] == b'\x89PNG'
    sim = subprocess.run(
        [sys.executable, '-m', 'hyst_lab.cli', 'sim', '--config', str(out), '--t-end', '1'],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=240,
    )
    assert sim.returncode == 0, sim.stderr
    assert 'rms e_1' in sim.stdout


def test_text_report_names_the_fit(unseen_bags: tuple[RunConfig, Path, Path]) -> None:
    _, fit_bag, _ = unseen_bags
    code, text, err, _ = identify(str(fit_bag), '--arm-input', 'measured')
    assert code == 0, err
    assert 'hysteresis (2.2): u from v' in text
    assert 'arm: q, dq from u (the measured effort)' in text
    assert f'validation on {fit_bag} (second half)' in text
    assert 'NRMSE' in text and 'inertia_kg_m2' in text and '95 % interval' in text


@pytest.fixture(scope='module')
def motor_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunConfig, Path]:
    changes = {
        'inertia_kg_m2': 0.6,
        'link_mass_kg': 1.1,
        'motor_resistance_ohm': 1.2,
        'motor_back_emf_n_m_s': 0.25,
        'disturbance_amplitude': 0.9,
        'disturbance_frequency_rad_s': 1.1,
        'hysteresis_m': 1.1,
        'hysteresis_gamma': 4.5,
        'hysteresis_c': 0.4,
    }
    cfg = plant_config(changes, THIRD_ORDER)
    return cfg, write_bag(tmp_path_factory.mktemp('motor') / 'motor', cfg, 2.0)


def test_arm_with_motor_scale_is_undetermined_unless_one_is_held(
    motor_bag: tuple[RunConfig, Path], tmp_path: Path
) -> None:
    """With tau unmeasured, (M, m_1 g l, L, R, tau(0)) scaled together give the same q."""
    cfg, bag = motor_bag
    args = (str(bag), '--model', 'arm_with_motor', '--config', str(THIRD_ORDER), '--json')
    code, _, err, data = identify(*args)
    assert code == 0, err
    assert data is not None
    found = estimates(data)
    family = (
        'inertia_kg_m2',
        'gravity_term_n_m',
        'motor_inductance_h',
        'motor_resistance_ohm',
        'tau_init[0]',
    )
    for name in family:
        assert found[name]['status'] == UNDETERMINED, name
        assert found[name]['value'] is None and found[name]['ci95'] is None
        assert 'only a combination of' in found[name]['reason']
    truth = truth_of(cfg)
    for name in ('hysteresis_m', 'hysteresis_gamma', 'hysteresis_c', 'motor_back_emf_n_m_s'):
        assert found[name]['value'] == pytest.approx(truth[name], rel=0.02), name
    assert data['validation']['nrmse_q'] < 1e-6  # one member of the family fits exactly
    # held at the true L (the base's), the rest is determined
    out = tmp_path / 'motor.yaml'
    code, _, err, data = identify(*args, '--fix', 'motor_inductance_h', '--out', str(out))
    assert code == 0, err
    assert data is not None
    found = estimates(data)
    assert found['motor_inductance_h']['status'] == HELD
    for name, true in truth.items():
        assert found[name]['status'] == 'determined', name
        assert found[name]['value'] == pytest.approx(true, rel=0.02), name
    assert load_run_config(out).plant.model == 'arm_with_motor'
    # over the paper's two-state controller the file cannot load: said, not written
    code, _, err, _ = identify(
        str(bag), '--model', 'arm_with_motor', '--fix', 'motor_inductance_h', '--out', str(out)
    )
    assert code == 2 and 'third_order.yaml' in err and not out.exists()


BAD_INPUT: dict[str, tuple[dict[str, Any], str]] = {
    'no joint states': ({'joint_states': False}, 'no /joint_states messages'),
    'no commands': ({'commands': False}, 'no commands'),
    'effort missing': ({'effort': False}, 'effort missing in'),
    'too short': ({'t_end_s': 0.3}, 'too short: 149 samples'),
    'constant command': ({'constant_v': 1.5}, 'not excited enough: the command v is constant'),
}


BAD_SAMPLES = [
    (('position', math.nan), 'the joint position is not finite in 1 of'),
    (('velocity', math.inf), 'the joint velocity is not finite in 1 of'),
    (('effort', -math.inf), 'the joint effort is not finite in 1 of'),
    (('command', math.nan), 'the command v is not finite in 1 of'),
    (('position', 1e300), 'the joint position is 1e+300 at t = 0.2 s, beyond /experiment.signal'),
    (('velocity', -2e3), 'the joint velocity is -2000.0 at t = 0.2 s, beyond'),
    (('effort', 1e300), 'the joint effort is 1e+300 at t = 0.199 s, beyond'),
    (('command', 1e300), 'the command v is 1e+300 at t = 0.2 s, beyond'),
]


@pytest.mark.parametrize(
    ('bad', 'message'), BAD_SAMPLES, ids=[f'{b[0]}={b[1]}' for b, _ in BAD_SAMPLES]
)
def test_one_bad_sample_exits_2_naming_it(
    bad: tuple[str, float], message: str, tmp_path: Path
) -> None:
    # A faulty writer's single sample, at t = 0.2 s (the effort of a state is u before it).
    bag = write_bag(tmp_path / 'bag', plant_config({}), 1.0, bad_sample=(200, *bad))
    code, out, err, _ = identify(str(bag), '--json')
    assert code == 2 and out == '', err
    assert err.startswith('hyst identify: error: ') and message in err, err
    assert 'Traceback' not in err


@pytest.mark.parametrize('case', sorted(BAD_INPUT))
def test_bad_input_exits_2_naming_what_is_missing(case: str, tmp_path: Path) -> None:
    options, message = BAD_INPUT[case]
    cfg = plant_config({})
    bag = tmp_path / 'bag'
    if options.get('joint_states', True):
        write_bag(
            bag,
            cfg,
            options.get('t_end_s', 1.0),
            effort=options.get('effort', True),
            commands=options.get('commands', True),
            constant_v=options.get('constant_v'),
        )
    else:
        with RosbagsWriter(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conn = writer.add_connection('/effort_controller/commands', COMMANDS, typestore=STORE)
            layout = STORE.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
            msg = STORE.types[COMMANDS](layout=layout, data=np.array([1.0]))
            writer.write(conn, BAG_START_NS, STORE.serialize_cdr(msg, COMMANDS))
    code, out, err, _ = identify(str(bag), '--json')
    assert code == 2 and out == ''
    assert err.startswith('hyst identify: error: ') and message in err, err


@pytest.mark.parametrize(
    ('argv', 'message'),
    [
        (('{missing}',), 'no such bag file or directory'),
        (('{bag}', '{bag}/'), 'given twice (first as '),
        (('{bag}', '--fix', 'inertia'), "cannot hold 'inertia'"),
        (('{bag}', '--out', '{tmp}/plant.txt'), 'expected a .yaml file'),
        (('{bag}', '--figure', '{tmp}/fit.pdf'), 'expected a .png file'),
    ],
)
def test_bad_arguments_exit_2(
    argv: tuple[str, ...],
    message: str,
    unseen_bags: tuple[RunConfig, Path, Path],
    tmp_path: Path,
) -> None:
    names = {'missing': tmp_path / 'nothing', 'bag': unseen_bags[1], 'tmp': tmp_path}
    code, _, err, _ = identify(*(a.format(**names) for a in argv))
    assert code == 2 and message in err, err


def test_fit_holds_one_of_a_symmetric_pair_and_finds_no_effect() -> None:
    """The model a b x + d x^2 + 0 e: a and b only as a product, e has no effect."""
    x = np.linspace(0.0, 1.0, 50)
    y = 6.0 * x + 0.5 * x**2

    def fun(p: np.ndarray) -> np.ndarray:
        return np.asarray(p[0] * p[1] * x + p[2] * x**2 + 0.0 * p[3] - y)

    params = [
        FreeParam('a', '', 2.0, 0.0, 10.0, 2.0),
        FreeParam('b', '', 2.0, 0.0, 10.0, 2.0),
        FreeParam('d', '', 1.0, -10.0, 10.0, 1.0),
        FreeParam('e', '', 1.0, -10.0, 10.0, 1.0),
    ]
    result = fit(fun, params)
    a, b, d, e = result.estimates
    assert {a.status, b.status} == {UNDETERMINED}
    assert 'only a combination of a, b' in a.reason and 'only a combination of a, b' in b.reason
    assert e.status == UNDETERMINED and 'no effect' in e.reason
    assert d.status == 'determined' and d.value == pytest.approx(0.5, abs=1e-9)
    assert result.value('a') * result.value('b') == pytest.approx(6.0, rel=1e-9)
    assert result.correlation_names == ('d',)


def test_fit_intervals_of_a_linear_model_are_the_textbook_ones() -> None:
    """Straight line with known noise: the 95 % interval is the t interval of OLS."""
    rng = np.random.default_rng(3)
    x = np.linspace(0.0, 2.0, 40)
    y = 0.3 + 2.0 * x + 0.1 * rng.standard_normal(x.size)
    params = [FreeParam('c0', '', 0.0, -5, 5, 1.0), FreeParam('c1', '', 1.0, -5, 5, 1.0)]
    result = fit(lambda p: p[0] + p[1] * x - y, params)
    design = np.column_stack((np.ones_like(x), x))
    coef, ssr, *_ = np.linalg.lstsq(design, y, rcond=None)
    cov = float(ssr[0]) / (x.size - 2) * np.linalg.inv(design.T @ design)
    for i, e in enumerate(result.estimates):
        assert e.value == pytest.approx(coef[i], abs=1e-9)
        assert e.std_error == pytest.approx(math.sqrt(cov[i, i]), rel=1e-5)
    corr = cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1])
    assert result.correlation[0, 1] == pytest.approx(corr, rel=1e-5)
    lo, hi = result.estimates[1].ci95 or (0.0, 0.0)
    half = stats.t.ppf(0.975, x.size - 2) * math.sqrt(cov[1, 1])
    assert (lo, hi) == pytest.approx((coef[1] - half, coef[1] + half), rel=1e-6)


def test_noise_estimate_of_white_noise_on_a_smooth_signal() -> None:
    rng = np.random.default_rng(5)
    t = np.arange(3000) * 1e-3
    for sigma in (1e-3, 0.05):
        x = 0.5 * np.sin(2.0 * t) + sigma * rng.standard_normal(t.size)
        assert noise_std(x) == pytest.approx(sigma, rel=0.1)
    assert 0.0 < noise_std(0.5 * np.sin(2.0 * t)) < 1e-5  # noise-free: a small finite weight
