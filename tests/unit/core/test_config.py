"""Parameter files and validation: messages name the parameter, the value and what is allowed."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from adaptive_ctrl.config import CONTROLLER_PARAMS, ControllerConfig, LIVE_PARAMS
from hyst_lab.offline.params import load_run_config
from hyst_node_common.param_file import default_param_file, load_param_file, node_section
from hyst_node_common.paramspec import ConfigError
from hyst_sim.config import PLANT_PARAMS
from hyst_sim.plants import SingleLinkArm

REPO = Path(__file__).resolve().parents[3]


def write(tmp_path: Path, sections: dict, name: str = 'bad.yaml') -> Path:
    body = {node: {'ros__parameters': params} for node, params in sections.items()}
    path = tmp_path / name
    path.write_text(yaml.safe_dump(body), encoding='utf-8')
    return path


def error_of(tmp_path: Path, sections: dict) -> str:
    with pytest.raises(ConfigError) as info:
        load_run_config(write(tmp_path, sections))
    return str(info.value)


@pytest.mark.parametrize(
    'sections, needles',
    [
        # unknown parameter
        ({'/controller': {'gains_kk': [1.0, 1.0]}}, ['/controller.gains_kk', 'unknown']),
        ({'/plant': {'mass': 1.0}}, ['/plant.mass', 'unknown']),
        # wrong type
        (
            {'/controller': {'filter_tau': 'high'}},
            ['/controller.filter_tau', "'high'", 'expected a number', '(0.0, 1.0]'],
        ),
        (
            {'/plant': {'physics_substeps': 2.5}},
            ['/plant.physics_substeps', '2.5', 'expected an integer', '[1, 10000]'],
        ),
        ({'/controller': {'gains_k': 10.0}}, ['/controller.gains_k', '10.0', 'expected an array']),
        (
            {'/controller': {'method': 'lqr'}},
            ['/controller.method', "'lqr'", "'command_filter', 'dsc', 'pid'"],
        ),
        (
            {'/controller': {'cross_term_sign': 'plus'}},
            ['/controller.cross_term_sign', "'plus'", "'corrected', 'paper_printed'"],
        ),
        # out of range
        (
            {'/controller': {'filter_tau': 1.5}},
            ['/controller.filter_tau', '1.5', 'above the maximum', '(0.0, 1.0]'],
        ),
        (
            {'/controller': {'filter_omega_n_rad_s': 0.0}},
            ['/controller.filter_omega_n_rad_s', '0.0', 'below the minimum', '(0.0, '],
        ),
        (
            {'/controller': {'gains_k': [10.0, -1.0]}},
            ['/controller.gains_k', '-1.0', 'below the minimum'],
        ),
        (
            {'/plant': {'hysteresis_m': -1.0}},
            ['/plant.hysteresis_m', '-1.0', 'below the minimum', '(0.0, 1000000.0]'],
        ),
        ({'/experiment': {'t_end_s': -5.0}}, ['/experiment.t_end_s', '-5.0', 'below the minimum']),
        # the PID baseline's gains
        ({'/controller': {'pid_kp': -1.0}}, ['/controller.pid_kp', '-1.0', 'below the minimum']),
        ({'/controller': {'pid_ki': 1e5}}, ['/controller.pid_ki', 'above the maximum']),
        ({'/controller': {'pid_kd': math.nan}}, ['/controller.pid_kd', 'nan', 'not finite']),
        (
            {'/controller': {'pid_kp': 'high'}},
            ['/controller.pid_kp', "'high'", 'expected a number'],
        ),
        # non-finite
        ({'/plant': {'hysteresis_c': math.nan}}, ['/plant.hysteresis_c', 'nan', 'not finite']),
        (
            {'/controller': {'gains_a': [1.0, math.inf]}},
            ['/controller.gains_a', 'inf', 'not finite'],
        ),
        # wrong array length
        (
            {'/controller': {'gains_k': [10.0]}},
            ['/controller.gains_k', 'has 1 elements', 'at least 2 elements'],
        ),
        (
            {'/controller': {'gains_a': [1.0, 1.0, 1.0]}},
            ['/controller.gains_a', '3 elements', '/controller.gains_k has 2'],
        ),
        (
            {'/plant': {'initial_state': [0.5, 0.0, 0.0]}},
            ['/plant.initial_state', '3 elements', "'single_link_arm' has 2 states"],
        ),
        (
            {
                '/controller': {
                    'gains_k': [10.0] * 3,
                    'gains_a': [1.0] * 3,
                    'control_gains_g': [1.0, 2.0, 2.0],
                }
            },
            ['/controller.gains_k has 3 elements', "'single_link_arm' has 2 states"],
        ),
        # gamma <= c
        (
            {'/plant': {'hysteresis_c': 5.0}},
            ['/plant.hysteresis_gamma = 4.125', '/plant.hysteresis_c = 5.0', 'gamma > c'],
        ),
        (
            {'/plant': {'hysteresis_c': 4.125}},
            ['hysteresis_gamma = 4.125', 'hysteresis_c = 4.125'],
        ),
        # control rate mismatch between /plant and /controller
        (
            {'/controller': {'control_period_s': 0.002}},
            ['/controller.control_period_s = 0.002', '/plant.control_period_s = 0.001'],
        ),
        (
            {'/plant': {'control_period_s': 0.002}},
            ['/controller.control_period_s = 0.001', '/plant.control_period_s = 0.002'],
        ),
        # other cross checks
        (
            {'/controller': {'joint_name': 'elbow'}},
            ['/controller.joint_name', "'elbow'", "'joint1'"],
        ),
        (
            {'/experiment': {'metric_window_start_s': 30.0}},
            ['metric_window_start_s = 30.0', 'metric_window_end_s = 20.0', 'end > start'],
        ),
        ({'/controller': {'rbf_grid_min': 3.0}}, ['rbf_grid_min = 3.0', 'rbf_grid_max = 2.0']),
        # the input and output bounds of the nodes
        (
            {'/controller': {'safe_command': 200.0}},
            ['/controller.safe_command = 200.0', 'command_limit = 100.0', '|safe_command|'],
        ),
        (
            {'/controller': {'output_limit': 150.0}},
            ['/controller.output_limit = 150.0', 'command_limit = 100.0'],
        ),
        ({'/plant': {'command_limit': 0.0}}, ['/plant.command_limit = 0.0', '(0.0, 1000000.0]']),
        ({'/controller': {'realtime_priority': 100}}, ['/controller.realtime_priority = 100']),
        (
            {'/controller': {'control_period_s': 0.02}, '/plant': {'control_period_s': 0.02}},
            ['/controller.control_period_s = 0.02', 'too long', '0.01 s'],
        ),
        # the parameter that binds the forward-Euler step is named, a method's own ones too
        (
            {'/controller': {'filter_omega_n_rad_s': 2000.0}},
            ['too long for /controller.filter_omega_n_rad_s = 2000.0', '0.00025 s'],
        ),
        (
            {'/controller': {'dsc_filter_time_constant_s': 0.0005}},
            ['too long for /controller.dsc_filter_time_constant_s = 0.0005', '0.00025 s'],
        ),
        (
            {'/controller': {'gains_k': [1200.0, 10.0]}},
            ['too long for /controller.gains_k = 1200.0', '0.00041632 s'],
        ),
    ],
)
def test_validation_messages(tmp_path: Path, sections: dict, needles: list[str]) -> None:
    message = error_of(tmp_path, sections)
    for needle in needles:
        assert needle in message, (needle, message)


def test_unknown_section_and_broken_files(tmp_path: Path) -> None:
    assert '/contoller' in error_of(tmp_path, {'/contoller': {'gains_k': [1.0, 1.0]}})
    missing = tmp_path / 'nope.yaml'
    with pytest.raises(ConfigError, match='cannot read parameter file'):
        load_run_config(missing)
    bad = tmp_path / 'bad_yaml.yaml'
    bad.write_text('/plant: [unclosed', encoding='utf-8')
    with pytest.raises(ConfigError, match='not valid YAML'):
        load_run_config(bad)
    no_params = tmp_path / 'no_params.yaml'
    no_params.write_text('/plant:\n  model: single_link_arm\n', encoding='utf-8')
    with pytest.raises(ConfigError, match='/plant has no ros__parameters'):
        load_run_config(no_params)
    not_mapping = tmp_path / 'list.yaml'
    not_mapping.write_text('- 1\n- 2\n', encoding='utf-8')
    with pytest.raises(ConfigError, match='mapping'):
        load_run_config(not_mapping)


def test_missing_parameter_named() -> None:
    values = load_run_config().controller.to_params()
    del values['filter_tau']
    with pytest.raises(ConfigError, match=r'missing parameter /controller\.filter_tau'):
        ControllerConfig.from_params(values)


def test_node_names_without_slash_and_valid_override(tmp_path: Path) -> None:
    path = tmp_path / 'ok.yaml'
    path.write_text('controller:\n  ros__parameters:\n    gains_k: [5.0, 6.0]\n', encoding='utf-8')
    assert set(load_param_file(path)) == {'/controller'}
    cfg = load_run_config(path)
    assert cfg.controller.gains_k == (5.0, 6.0)
    assert cfg.controller.gains_a == (1.0, 1.0)  # the rest from the defaults
    assert cfg.source == str(path)


def test_default_param_file_is_config_paper_yaml() -> None:
    path = default_param_file()
    assert path.name == 'paper.yaml' and path.is_file()
    # Source tree run (no colcon install): the repository's config/paper.yaml.
    assert (
        path.resolve() == (REPO / 'config' / 'paper.yaml').resolve()
        or path.read_bytes() == (REPO / 'config' / 'paper.yaml').read_bytes()
    )
    sections = load_param_file(path)
    # No /** section: with one in the file, rcl merges `-p` overrides into it and the node's
    # own section then overrides them (measured: `-p stop_after_steps:=N` was ignored).
    assert set(sections) == {'/plant', '/controller', '/recorder', '/experiment'}
    # One control period: the same parameter, the same value, in both node sections.
    assert sections['/plant']['control_period_s'] == sections['/controller']['control_period_s']
    # The file holds every schema parameter (it is the single source of defaults) but those of
    # methods from other packages, whose records give theirs.
    assert set(node_section(sections, '/plant')) == {s.name for s in PLANT_PARAMS}
    project = {s.name for s in CONTROLLER_PARAMS} - set(ControllerConfig.DEFAULTS)
    assert set(node_section(sections, '/controller')) == project


def test_paper_defaults_match_spec_table() -> None:
    cfg = load_run_config()
    c, p, e = cfg.controller, cfg.plant, cfg.experiment
    # Paper example (section 4).
    assert c.method == 'command_filter' and c.cross_term_sign == 'corrected'
    assert c.gains_k == (10.0, 10.0) and c.gains_a == (1.0, 1.0)
    assert c.adaptation_rho == 0.5 and c.adaptation_beta == 2.0
    assert (p.hysteresis_m, p.hysteresis_gamma, p.hysteresis_c) == (1.0, 4.125, 0.432)
    assert c.hysteresis_gamma == p.hysteresis_gamma  # gamma known to the controller
    assert p.initial_state == (0.5, 0.0)
    assert (p.inertia_kg_m2, p.link_mass_kg, p.link_length_m, p.gravity_m_s2) == (
        0.5,
        1.0,
        1.0,
        9.8,
    )
    assert (p.disturbance_amplitude, p.disturbance_frequency_rad_s) == (1.0, 1.0)
    assert c.reference_kind == 'sine' and c.reference_amplitudes_rad == (0.5,)
    assert c.reference_frequencies_rad_s == (2.0,) and c.reference_phases_rad == (0.0,)
    # g = (1, 1/M) and it agrees with the plant model.
    assert c.control_gains_g == (1.0, 2.0)
    model = p.build_model()
    assert isinstance(model, SingleLinkArm) and model.control_gains == c.control_gains_g
    # The project's defaults for what the paper leaves open (SPEC.md table).
    assert (c.number('filter_omega_n_rad_s'), c.number('filter_tau')) == (50.0, 0.9)
    assert (c.rbf_grid_min, c.rbf_grid_max, c.rbf_points_per_dim, c.rbf_width) == (
        -2.0,
        2.0,
        5,
        1.0,
    )
    assert c.control_period_s == 0.001 and p.control_period_s == 0.001
    assert c.control_rate_hz == 1000.0
    assert c.control_period_ns == p.control_period_ns == 1_000_000
    assert p.physics_substeps == 10
    assert (p.hysteresis_u0, p.hysteresis_v0) == (0.0, 0.0)
    assert e.t_end_s == 20.0 and e.window_s == (5.0, 20.0)
    assert c.output_limit == 0.0  # no limit by default
    assert c.number('dsc_filter_time_constant_s') == 0.02  # SPEC.md: T_f = 0.02 s


def test_third_order_file() -> None:
    cfg = load_run_config(REPO / 'config' / 'third_order.yaml')
    assert cfg.plant.model == 'arm_with_motor' and cfg.controller.order == 3
    assert cfg.plant.build_model().control_gains == cfg.controller.control_gains_g


def test_replace_revalidates_and_live_params() -> None:
    cfg = load_run_config().controller
    with pytest.raises(ConfigError, match='gains_k'):
        cfg.replace({'gains_k': [1.0, 0.0]})
    assert cfg.replace({'cross_term_sign': 'paper_printed'}).cross_sign == 1.0
    assert cfg.cross_sign == -1.0
    assert {'gains_k', 'gains_a', 'adaptation_rho', 'adaptation_beta'} <= LIVE_PARAMS
    assert (
        not {
            'filter_tau',
            'filter_omega_n_rad_s',
            'control_gains_g',
            'hysteresis_gamma',
            'cross_term_sign',
            'method',
            'control_period_s',
        }
        & LIVE_PARAMS
    )
    # to_params/from_params round trip.
    assert ControllerConfig.from_params(cfg.to_params()) == cfg


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / 'params.yaml'
    path.write_text(text, encoding='utf-8')
    return path


def test_wildcard_section_reaches_every_node_that_declares_it(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        (
            '/**:\n  ros__parameters:\n    use_sim_time: true\n    qos_depth: 500\n'
            '/controller:\n  ros__parameters:\n    qos_depth: 600\n    gains_k: [5.0, 5.0]\n'
        ),
    )
    cfg = load_run_config(path)
    assert cfg.plant.qos_depth == 500
    assert cfg.controller.qos_depth == 600  # the node's own section wins
    assert cfg.controller.gains_k == (5.0, 5.0)


def test_wildcard_section_alone_and_without_slash(tmp_path: Path) -> None:
    cfg = load_run_config(_write(tmp_path, '"**":\n  ros__parameters:\n    joint_name: j7\n'))
    assert cfg.plant.joint_name == 'j7' and cfg.controller.joint_name == 'j7'
    assert load_param_file(tmp_path / 'params.yaml') == {'/**': {'joint_name': 'j7'}}


def test_wildcard_parameter_no_node_declares_is_an_error(tmp_path: Path) -> None:
    path = _write(tmp_path, '/**:\n  ros__parameters:\n    bogus_gain: 1.0\n')
    with pytest.raises(ConfigError, match=r'/\*\*\.bogus_gain is declared by no node'):
        load_run_config(path)


def test_recorded_control_rate_becomes_the_one_control_period() -> None:
    from hyst_lab.bag.run_record import upgraded

    assert upgraded('/controller', {'control_rate_hz': 1000.0, 'gains_k': [1.0]}) == {
        'control_period_s': 0.001,
        'gains_k': [1.0],
    }
    assert upgraded('/plant', {'control_rate_hz': 5.0}) == {'control_rate_hz': 5.0}
    # A bad recorded value stays for validation to name.
    assert upgraded('/controller', {'control_rate_hz': -1.0}) == {'control_rate_hz': -1.0}
