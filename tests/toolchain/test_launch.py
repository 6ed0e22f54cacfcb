"""
The launch files of hyst_lab: paper.launch.py (plant, controller, recorder) and arm.launch.py.

Their logic (``hyst_lab.ros.launch_args``) is ROS-free and tested everywhere: the arguments, their
checks, the parameters of one arm against those ``hyst run`` gives its nodes, the namespace
and its clock remapping, the parameter file written. Where ``launch`` and ``launch_ros`` are
importable (a ROS 2 Jazzy installation; they have no wheels on PyPI, so not in the project venv
or CI), each launch file's ``generate_launch_description()`` is loaded and its declared
arguments and actions checked, and paper.launch.py runs plant, controller and recorder in a
namespace for a short lockstep run that ends the launch by itself; elsewhere those tests skip,
saying so.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
import runpy
import shutil
import subprocess
import sys
from types import ModuleType
from typing import Any
import xml.etree.ElementTree as ET

import pytest

from adaptive_ctrl.methods import aliases
from hyst_lab.bag.run_record import RunRecord
from hyst_lab.offline.params import load_run_config
from hyst_lab.ros import launch_args
from hyst_lab.ros.launch_args import ARGUMENTS, Settings
from hyst_lab.ros.run import RECORDED_TOPICS, run_params
from hyst_node_common.param_file import file_key, load_param_file
from hyst_node_common.paramspec import ConfigError

REPO_ROOT = Path(__file__).resolve().parents[2]
LAB = REPO_ROOT / 'src' / 'hyst_lab'
LAUNCH_DIR = LAB / 'launch'
LAUNCH_FILES = {'paper': LAUNCH_DIR / 'paper.launch.py', 'arm': LAUNCH_DIR / 'arm.launch.py'}
PAPER = REPO_ROOT / 'config' / 'paper.yaml'
NOW = datetime(2025, 1, 2, 3, 4, 5)
NO_LAUNCH = 'launch / launch_ros are not installed (ros-jazzy-launch-ros; no wheels on PyPI)'


def values(**overrides: str) -> dict[str, str]:
    """Return the launch arguments' defaults (paper.yaml as params_file) with ``overrides``."""
    out = {a.name: a.default for a in ARGUMENTS if a.default is not None}
    out['params_file'] = str(PAPER)
    out.update(overrides)
    return out


def settings(tmp_path: Path, **overrides: str) -> Settings:
    return launch_args.parse_settings(values(**overrides), now=NOW, cwd=tmp_path)


# -- the arguments ---------------------------------------------------------------------------


def test_arguments_of_each_launch_file() -> None:
    paper = [a.name for a in launch_args.arguments(recorder=True)]
    arm = [a.name for a in launch_args.arguments(recorder=False)]
    assert paper == ['params_file', 'method', 'mode', 'namespace', 'record', 'bag_dir', 't_end']
    assert arm == ['params_file', 'method', 'mode', 'namespace', 't_end']
    defaults = {a.name: a.default for a in ARGUMENTS}
    assert defaults == {
        'params_file': None,  # the launch file's: the installed paper.yaml
        'method': 'cf',
        'mode': 'lockstep',
        'namespace': '',
        'record': 'true',
        'bag_dir': 'bags/launch-<time>',
        't_end': '0',
    }
    choices = {a.name: a.choices for a in ARGUMENTS if a.choices}
    assert choices == {
        'method': tuple(aliases()),  # the built-in methods, then installed packages' methods
        'mode': ('lockstep', 'realtime'),
        'record': ('true', 'false'),
    }
    assert tuple(aliases())[:4] == ('cf', 'command_filter', 'dsc', 'pid')
    assert all(a.description.strip() for a in ARGUMENTS)


def test_defaults_give_the_paper_run_recorded_in_lockstep(tmp_path: Path) -> None:
    s = settings(tmp_path)
    assert s == Settings(
        PAPER.resolve(),
        'command_filter',
        False,
        '/',
        True,
        tmp_path / 'bags' / 'launch-20250102-030405',
        0.0,
    )


@pytest.mark.parametrize(
    ('given', 'base', 'expected'),
    [
        ('', None, '/'),
        ('arm1', None, '/arm1'),
        ('/arm1/', None, '/arm1'),
        ('lab/arm_2', None, '/lab/arm_2'),
        ('arm1', '/robots', '/robots/arm1'),  # a PushRosNamespace around the include
        ('', 'robots', '/robots'),
        ('/arm1', '/robots', '/arm1'),  # absolute: the pushed namespace does not apply
    ],
)
def test_namespace(tmp_path: Path, given: str, base: str | None, expected: str) -> None:
    s = launch_args.parse_settings(
        values(namespace=given), base_namespace=base, now=NOW, cwd=tmp_path
    )
    assert s.namespace == expected
    suffix = '' if expected == '/' else '-' + expected.strip('/').replace('/', '-')
    assert s.bag_dir == tmp_path / 'bags' / f'launch-20250102-030405{suffix}'


@pytest.mark.parametrize('given', ['1arm', 'arm-1', 'arm//1', 'a b'])
def test_namespace_refused(tmp_path: Path, given: str) -> None:
    with pytest.raises(ConfigError, match='namespace'):
        settings(tmp_path, namespace=given)


def test_method_mode_record_and_t_end(tmp_path: Path) -> None:
    assert settings(tmp_path, method='cf').method == 'command_filter'
    assert settings(tmp_path, method='command_filter').method == 'command_filter'
    assert settings(tmp_path, method='dsc').method == 'dsc'
    assert settings(tmp_path, method='pid').method == 'pid'
    assert settings(tmp_path, mode='realtime').realtime
    assert not settings(tmp_path, mode='lockstep').realtime
    off = settings(tmp_path, record='false')
    assert not off.record and off.bag_dir is None
    assert settings(tmp_path, record='True').record
    assert settings(tmp_path, t_end='2').t_end_s == 2.0
    assert settings(tmp_path, t_end='0.5').t_end_s == 0.5


def test_arm_launch_never_records(tmp_path: Path) -> None:
    arm_values = {k: v for k, v in values().items() if k not in ('record', 'bag_dir')}
    s = launch_args.parse_settings(arm_values, now=NOW, cwd=tmp_path)
    assert not s.record and s.bag_dir is None


@pytest.mark.parametrize(
    ('name', 'value', 'message'),
    [
        ('method', 'lqr', 'method must be one of cf, command_filter, dsc, pid'),
        ('mode', 'fast', 'mode must be one of lockstep, realtime'),
        ('record', 'yes', 'record must be true or false'),
        ('t_end', 'abc', 't_end must be a number'),
        ('t_end', '-1', 't_end must be finite and >= 0'),
        ('t_end', 'nan', 't_end must be finite and >= 0'),
        ('t_end', 'inf', 't_end must be finite and >= 0'),
        ('params_file', '/nonexistent/x.yaml', 'params_file: no such file'),
        ('bag_dir', '', 'bag_dir is empty'),
    ],
)
def test_bad_arguments(tmp_path: Path, name: str, value: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        settings(tmp_path, **{name: value})


def test_bag_dir(tmp_path: Path) -> None:
    assert settings(tmp_path, bag_dir='out/b1').bag_dir == tmp_path / 'out' / 'b1'
    assert settings(tmp_path, bag_dir=str(tmp_path / 'abs')).bag_dir == tmp_path / 'abs'
    assert settings(tmp_path, bag_dir='x-<time>').bag_dir == tmp_path / 'x-20250102-030405'
    (tmp_path / 'empty').mkdir()
    assert settings(tmp_path, bag_dir='empty').bag_dir == tmp_path / 'empty'
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'metadata.yaml').write_text('')
    with pytest.raises(ConfigError, match='exists and is not empty'):
        settings(tmp_path, bag_dir='full')
    (tmp_path / 'afile').write_text('')
    with pytest.raises(ConfigError, match=f'{tmp_path}/afile/b: {tmp_path}/afile is not a'):
        settings(tmp_path, bag_dir='afile/b')
    with pytest.raises(ConfigError, match='afile exists and is not a folder'):
        settings(tmp_path, bag_dir='afile')
    # not recording: bag_dir is not looked at
    assert settings(tmp_path, record='false', bag_dir='full').bag_dir is None


# -- the parameters of one arm ---------------------------------------------------------------


def differences(ours: dict[str, Any], theirs: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    """Return section.parameter -> (ours, theirs) where the two parameter sets differ."""
    out = {}
    for section in ours.keys() | theirs.keys():
        a = ours.get(section, {}).get('ros__parameters', {})
        b = theirs.get(section, {}).get('ros__parameters', {})
        for key in a.keys() | b.keys():
            if a.get(key, '<absent>') != b.get(key, '<absent>'):
                out[f'{section}.{key}'] = (a.get(key, '<absent>'), b.get(key, '<absent>'))
    return out


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_parameters_are_hyst_runs_less_its_monitor(tmp_path: Path, mode: str) -> None:
    s = settings(tmp_path, mode=mode, t_end='2', method='dsc')
    cfg = launch_args.load_config(s)
    assert s.bag_dir is not None
    run_file = tmp_path / 'run.yaml'
    ours = launch_args.run_parameters(cfg, s, run_file)
    theirs = run_params(cfg, s.bag_dir, run_file, realtime=s.realtime)
    # hyst run's monitor node subscribes to /clock in lockstep, to joint_states in real time;
    # a launch has no monitor: one subscriber less to wait for, nothing else differs.
    if mode == 'lockstep':
        assert differences(ours, theirs) == {'/plant.wait_for_clock_subscribers': (2, 3)}
    else:
        assert differences(ours, theirs) == {'/plant.wait_for_subscribers': (2, 3)}
    plant = ours['/plant']['ros__parameters']
    assert plant['mode'] == mode and plant['stop_after_steps'] == 2000
    assert ours['/controller']['ros__parameters']['method'] == 'dsc'
    assert ours['/controller']['ros__parameters']['use_sim_time'] is (mode == 'lockstep')
    assert ours['/controller']['ros__parameters']['time_source'] == mode
    assert ours['/experiment']['ros__parameters']['t_end_s'] == 2.0
    recorder = ours['/recorder']['ros__parameters']
    assert recorder['output_dir'] == str(s.bag_dir)
    assert recorder['run_params_file'] == str(run_file)
    assert recorder['run_mode'] == mode


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_parameters_without_recorder(tmp_path: Path, mode: str) -> None:
    s = settings(tmp_path, mode=mode, record='false')
    ours = launch_args.run_parameters(launch_args.load_config(s), s, tmp_path / 'run.yaml')
    assert '/recorder' not in ours
    plant = ours['/plant']['ros__parameters']
    ctrl = ours['/controller']['ros__parameters']
    # only each other to wait for: the controller on joint_states, the plant on the commands
    assert (plant['wait_for_subscribers'], plant['wait_for_clock_subscribers']) == (1, 0)
    assert (ctrl['wait_for_subscribers'], ctrl['wait_for_state_subscribers']) == (1, 0)


def test_t_end_zero_runs_until_stopped(tmp_path: Path) -> None:
    s = settings(tmp_path)
    ours = launch_args.run_parameters(launch_args.load_config(s), s, tmp_path / 'run.yaml')
    assert ours['/plant']['ros__parameters']['stop_after_steps'] == 0
    assert ours['/experiment']['ros__parameters']['t_end_s'] == 20.0  # paper.yaml's


def test_t_end_shorter_than_a_period_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match='shorter than one control period'):
        launch_args.load_config(settings(tmp_path, t_end='0.0004'))


def test_params_file_is_read_as_hyst_run_reads_it(tmp_path: Path) -> None:
    partial = tmp_path / 'gains.yaml'
    partial.write_text('/**/controller:\n  ros__parameters:\n    gains_k: [5.0, 5.0]\n')
    cfg = launch_args.load_config(settings(tmp_path, params_file=str(partial)))
    assert list(cfg.controller.gains_k) == [5.0, 5.0]
    assert cfg.plant == load_run_config(PAPER).plant  # the rest from paper.yaml
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**/plant:\n  ros__parameters:\n    control_period_s: 0.002\n')
    with pytest.raises(ConfigError, match='does not match'):
        launch_args.load_config(settings(tmp_path, params_file=str(bad)))


def test_namespace_topics_and_clock(tmp_path: Path) -> None:
    assert launch_args.remappings('/') == []
    assert launch_args.remappings('/arm1') == [('/clock', '/arm1/clock')]
    assert launch_args.remappings('/lab/arm1') == [('/clock', '/lab/arm1/clock')]
    s = settings(tmp_path, namespace='arm1')
    ours = launch_args.run_parameters(launch_args.load_config(s), s, tmp_path / 'run.yaml')
    # hyst run's: relative names, resolved by the recorder in its namespace (and remap)
    assert ours['/recorder']['ros__parameters']['topics'] == list(RECORDED_TOPICS)


@pytest.mark.parametrize(('record', 'namespace'), [('true', ''), ('false', 'arm2')])
def test_plan_writes_the_arms_parameter_file(tmp_path: Path, record: str, namespace: str) -> None:
    s = settings(tmp_path, record=record, namespace=namespace, t_end='1.5')
    plan = launch_args.plan(s, tmp_path / 'log')
    name = 'hyst_params.yaml' if not namespace else f'hyst_params_{namespace}.yaml'
    assert plan.params_file == tmp_path / 'log' / name
    assert plan.stop_after_steps == 1500
    text = plan.params_file.read_text()
    keys = [line for line in text.splitlines() if line and not line.startswith(' ')]
    assert keys == [f'{file_key(k)}:' for k in plan.params]
    assert {'/**/plant:', '/**/controller:'} <= set(keys)
    assert ('/**/recorder:' in keys) == (record == 'true')
    loaded = load_param_file(plan.params_file)
    for section, body in plan.params.items():
        assert loaded[section] == body['ros__parameters']
    if record == 'true':
        assert plan.nodes == (launch_args.RECORDER, launch_args.CONTROLLER, launch_args.PLANT)
        # what the recorder stores in the bag as the run record
        record_params = RunRecord.from_param_file(plan.params_file, 'lockstep', '0').params
        assert record_params['/plant']['stop_after_steps'] == 1500
        assert f'recording to {s.bag_dir}' in plan.summary()
    else:
        assert plan.nodes == (launch_args.CONTROLLER, launch_args.PLANT)
        assert 'not recording' in plan.summary()
    assert plan.remappings == tuple(launch_args.remappings(s.namespace))
    assert '1500 steps (t_end 1.5 s)' in plan.summary()


def test_notes_of_a_mismatched_controller(tmp_path: Path) -> None:
    other = tmp_path / 'other.yaml'
    other.write_text('/**/controller:\n  ros__parameters:\n    hysteresis_gamma: 4.0\n')
    plan = launch_args.plan(settings(tmp_path, params_file=str(other)), tmp_path)
    assert any('hysteresis_gamma' in note for note in plan.notes)


def entry_points(pkg: str) -> set[str]:
    """Return the console script names of ``src/<pkg>/setup.py``."""
    tree = ast.parse((REPO_ROOT / 'src' / pkg / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    scripts = ast.literal_eval(value)
                    return {s.split('=')[0].strip() for s in scripts}
    raise AssertionError(f'{pkg}/setup.py has no console_scripts')


def test_node_specs_name_installed_executables() -> None:
    for spec in (launch_args.PLANT, launch_args.CONTROLLER, launch_args.RECORDER):
        assert spec.executable in entry_points(spec.package), spec


def setup_kwargs(pkg: str, monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """Return the keyword arguments ``src/<pkg>/setup.py`` passes to setuptools.setup."""
    import setuptools

    captured: dict[str, Any] = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kwargs: captured.update(kwargs))
    monkeypatch.chdir(REPO_ROOT / 'src' / pkg)
    runpy.run_path('setup.py', run_name='__main__')
    return captured


def test_launch_files_are_installed_and_their_dependencies_declared(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    data_files = dict(setup_kwargs('hyst_lab', monkeypatch)['data_files'])
    installed = data_files['share/hyst_lab/launch']
    assert sorted(installed) == sorted(
        str(p.relative_to(LAB)) for p in LAUNCH_DIR.glob('*.launch.py')
    )
    assert {Path(f).name for f in installed} == {
        'paper.launch.py',
        'arm.launch.py',
        'ros2_control.launch.py',
    }
    assert all((LAB / f).is_file() for f in installed)
    xml = ET.parse(LAB / 'package.xml').getroot()
    exec_depends = {e.text for e in xml.iter('exec_depend')}
    assert {'launch', 'launch_ros', 'ament_index_python'} <= exec_depends


def test_launch_args_imports_no_ros() -> None:
    code = (
        'import sys, hyst_lab.ros.launch_args;'
        " roots = {m.split('.')[0] for m in sys.modules};"
        " print(sorted(roots & {'rclpy', 'launch', 'launch_ros', 'rosidl_runtime_py',"
        " 'ament_index_python', 'std_msgs', 'sensor_msgs', 'rosgraph_msgs'}))"
    )
    proc = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, timeout=120, check=True
    )
    assert proc.stdout.strip() == '[]', proc.stdout + proc.stderr


@pytest.mark.parametrize(
    ('node', 'code', 'shutting_down', 'expected'),
    [
        ('plant', 0, False, None),
        ('recorder', 0, True, None),
        ('plant', 2, False, 'hyst_lab: arm /arm1: plant failed (exit code 2); the launch fails'),
        ('controller', -11, False, 'controller failed (killed by signal 11)'),
        ('recorder', 1, True, 'recorder failed (exit code 1)'),  # its bag is closed at shutdown
        ('plant', -2, True, None),  # stopped by the launch while starting
        ('controller', 1, True, None),
    ],
)
def test_exit_failure(node: str, code: int, shutting_down: bool, expected: str | None) -> None:
    failure = launch_args.exit_failure('/arm1', node, code, shutting_down)
    if expected is None:
        assert failure is None
    else:
        assert failure is not None and expected in failure


# -- with launch and launch_ros (a ROS 2 Jazzy installation) ---------------------------------


@pytest.fixture
def launch_modules() -> tuple[ModuleType, ModuleType]:
    """Return launch and launch_ros; skip where they are not importable."""
    launch = pytest.importorskip('launch', reason=NO_LAUNCH)
    launch_ros = pytest.importorskip('launch_ros', reason=NO_LAUNCH)
    return launch, launch_ros


EXECUTABLES = {
    ('hyst_sim', 'plant'): 'hyst_sim.plant_node',
    ('adaptive_ctrl', 'controller'): 'adaptive_ctrl.controller_node',
    ('hyst_lab', 'recorder'): 'hyst_lab.ros.recorder_node',
}


@pytest.fixture
def ament_prefix(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, launch_modules: tuple[ModuleType, ModuleType]
) -> Iterator[Path]:
    """
    Return an install prefix of the four packages, as colcon makes one, on AMENT_PREFIX_PATH.

    The installed paper.yaml, the ament index markers and, in lib/<pkg>/, the node executables
    (scripts running this interpreter's modules); the launch's log folder is in tmp_path.
    """
    from launch.logging import launch_config

    prefix = tmp_path / 'install'
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True)
    for pkg in ('hyst_node_common', 'hyst_sim', 'adaptive_ctrl', 'hyst_lab'):
        (index / pkg).write_text('')
        (prefix / 'share' / pkg).mkdir(parents=True)
    config = prefix / 'share' / 'hyst_node_common' / 'config'
    config.mkdir()
    shutil.copy(PAPER, config / 'paper.yaml')
    for (pkg, exe), module in EXECUTABLES.items():
        script = prefix / 'lib' / pkg / exe
        script.parent.mkdir(parents=True, exist_ok=True)
        script.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m {module} "$@"\n')
        script.chmod(0o755)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    log_dir = tmp_path / 'log'
    log_dir.mkdir()
    monkeypatch.setenv('ROS_LOG_DIR', str(log_dir))
    launch_config.reset()
    launch_config.log_dir = str(log_dir)
    try:
        yield prefix
    finally:
        launch_config.reset()


def load_description(name: str) -> Any:
    """Return ``generate_launch_description()`` of the launch file ``name``."""
    from launch.launch_description_sources.python_launch_file_utilities import (
        load_python_launch_file_as_module,
    )

    module = load_python_launch_file_as_module(str(LAUNCH_FILES[name]))
    return module.generate_launch_description()


@pytest.mark.parametrize('name', ['paper', 'arm'])
def test_declared_arguments(ament_prefix: Path, name: str) -> None:
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    description = load_description(name)
    declared = [e for e in description.entities if isinstance(e, DeclareLaunchArgument)]
    expected = launch_args.arguments(recorder=name == 'paper')
    assert [d.name for d in declared] == [a.name for a in expected]
    installed = ament_prefix / 'share' / 'hyst_node_common' / 'config' / 'paper.yaml'
    for arg, decl in zip(expected, declared):
        default = ''.join(s.text for s in decl.default_value)
        assert default == (str(installed) if arg.default is None else arg.default)
        assert decl.choices == (list(arg.choices) if arg.choices else None)
        assert decl.description.startswith(arg.description)
    rest = [e for e in description.entities if not isinstance(e, DeclareLaunchArgument)]
    assert len(rest) == 1 and isinstance(rest[0], OpaqueFunction)


def launch_actions(name: str, **overrides: str) -> tuple[Any, list[Any]]:
    """Return the launch context and the actions the launch file's OpaqueFunction returns."""
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    description = load_description(name)
    context = LaunchContext()
    context.launch_configurations.update(overrides)
    for entity in description.entities:
        if isinstance(entity, DeclareLaunchArgument):
            entity.execute(context)  # the default where not given; the choices checked
    opaque = next(e for e in description.entities if isinstance(e, OpaqueFunction))
    return context, list(opaque.execute(context) or [])


@pytest.mark.parametrize(
    ('name', 'namespace', 'nodes'),
    [
        ('paper', '', ['recorder', 'controller', 'plant']),
        ('paper', 'arm1', ['recorder', 'controller', 'plant']),
        ('arm', 'arm2', ['controller', 'plant']),
    ],
)
def test_actions(
    ament_prefix: Path, tmp_path: Path, name: str, namespace: str, nodes: list[str]
) -> None:
    from launch.actions import LogInfo, RegisterEventHandler
    from launch.event_handlers import OnProcessExit
    from launch.utilities import perform_substitutions
    from launch_ros.actions import Node

    overrides = {'namespace': namespace, 't_end': '2'}
    if name == 'paper':
        overrides['bag_dir'] = str(tmp_path / 'bag')
    context, actions = launch_actions(name, **overrides)
    found = [a for a in actions if isinstance(a, Node)]
    assert [n.node_executable for n in found] == nodes
    packages = {'recorder': 'hyst_lab', 'controller': 'adaptive_ctrl', 'plant': 'hyst_sim'}
    ns = f'/{namespace}' if namespace else '/'
    params_file = tmp_path / 'log' / launch_args.params_file_name(ns)
    for node in found:
        assert node.node_package == packages[node.node_executable]
        node._perform_substitutions(context)
        assert node.node_name == f'{ns.rstrip("/")}/{node.node_executable}'
        assert node.expanded_node_namespace == ns
        assert (node.expanded_remapping_rules or []) == (
            [('/clock', f'/{namespace}/clock')] if namespace else []
        )
        # what Node.execute puts into the context for the -r __node / __ns arguments
        ros_args = {'name': f'__node:={node.node_executable}', 'ns': f'__ns:={ns}'}
        context.extend_locals({'ros_specific_arguments': ros_args})
        argv = [perform_substitutions(context, part) for part in node.cmd[1:]]
        assert f'__ns:={ns}' in argv
        assert argv.count('--params-file') == 1, argv
        assert argv[argv.index('--params-file') + 1] == str(params_file)
    params = load_param_file(params_file)
    assert params['/plant']['stop_after_steps'] == 2000
    assert ('/recorder' in params) == (name == 'paper')
    if name == 'paper':
        assert params['/recorder']['output_dir'] == str(tmp_path / 'bag')
    handlers = [a for a in actions if isinstance(a, RegisterEventHandler)]
    assert len(handlers) == len(found)  # every node's exit ends the arm
    assert all(isinstance(h.event_handler, OnProcessExit) for h in handlers)
    logs = [a for a in actions if isinstance(a, LogInfo)]
    assert logs and 'hyst_lab: arm' in ''.join(s.text for s in logs[0].msg)


@pytest.mark.ros
@pytest.mark.timeout(240)
def test_paper_launch_runs_in_a_namespace_and_ends_by_itself(
    ament_prefix: Path, tmp_path: Path, ros_domain_id: int
) -> None:
    from launch import LaunchDescription, LaunchService
    from launch.actions import EmitEvent, IncludeLaunchDescription, TimerAction
    from launch.events import Shutdown
    from launch.launch_description_sources import PythonLaunchDescriptionSource

    from hyst_lab.bag.reader import open_bag

    bag = tmp_path / 'bag'
    steps = 300
    include = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(str(LAUNCH_FILES['paper'])),
        launch_arguments={
            'namespace': 'arm1',
            't_end': str(steps / 1000),
            'bag_dir': str(bag),
        }.items(),
    )
    guard = TimerAction(period=180.0, actions=[EmitEvent(event=Shutdown(reason='test timeout'))])
    service = LaunchService(argv=[])
    service.include_launch_description(LaunchDescription([include, guard]))
    assert service.run() == 0
    opened = open_bag(bag)
    counts = opened.message_counts
    assert counts['/arm1/joint_states'] == steps + 1, counts
    assert counts['/arm1/clock'] == steps + 1, counts
    assert counts['/arm1/controller/controller_state'] == steps + 1, counts
    # every command of the run and, after the plant's exit, the controller's safe command
    assert counts['/arm1/effort_controller/commands'] == steps + 2, counts
    assert '/clock' not in counts and '/joint_states' not in counts
    assert 'hyst.params_yaml' in opened.custom_data


@pytest.mark.ros
@pytest.mark.timeout(240)
@pytest.mark.parametrize('failing', ['recorder', 'plant'])
def test_a_failing_node_fails_the_launch(
    ament_prefix: Path, tmp_path: Path, ros_domain_id: int, failing: str
) -> None:
    from launch import LaunchDescription, LaunchService
    from launch.actions import EmitEvent, IncludeLaunchDescription, TimerAction
    from launch.events import Shutdown
    from launch.launch_description_sources import PythonLaunchDescriptionSource

    package = {'recorder': 'hyst_lab', 'plant': 'hyst_sim'}[failing]
    script = ament_prefix / 'lib' / package / failing
    script.write_text('#!/bin/sh\necho "cannot start" >&2\nexit 3\n')
    include = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(str(LAUNCH_FILES['paper'])),
        launch_arguments={'t_end': '0.3', 'bag_dir': str(tmp_path / 'bag')}.items(),
    )
    guard = TimerAction(period=180.0, actions=[EmitEvent(event=Shutdown(reason='test timeout'))])
    service = LaunchService(argv=[])
    service.include_launch_description(LaunchDescription([include, guard]))
    # launch alone returns 0 here; the arm's exit handler makes it 1 (the other nodes stopped)
    assert service.run() == 1
