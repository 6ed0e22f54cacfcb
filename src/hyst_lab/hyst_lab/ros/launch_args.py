"""
The launch files' logic without ROS: arguments, the run's parameters, the nodes of one arm.

``share/hyst_lab/launch/paper.launch.py`` (plant, controller, recorder) and ``arm.launch.py``
(plant and controller) declare :func:`arguments`, then, when launched, turn the values into a
:class:`Plan` with :func:`plan`: the configuration is read as ``hyst run`` reads it (the
params file over the packaged ``paper.yaml``, validated, control periods agreeing), the
launch arguments set method, mode and run length, and one parameter file for the arm's nodes
is written (sections ``/**/plant``, ``/**/controller``, ``/**/recorder`` and ``/experiment``;
the recorder stores it in the bag as the run record). Every node gets that file only, so no
precedence between parameter files and overrides is involved.

The parameters are those ``hyst run`` gives its nodes (:func:`hyst_lab.ros.run.run_params`:
lockstep histories as deep, the controller's time source, the recorder's topics, relative
names it resolves in its namespace), with the subscribers to wait for counted for a launch,
which has no monitor node of hyst's own, and without the recorder when there is none: lockstep
with the recorder, the plant waits for two subscribers of ``joint_states`` (controller,
recorder) and two of its clock (the recorder's time source and its recording subscription);
the controller for two of its commands (plant, recorder) and one of ``~/controller_state``
(recorder). So the recorder misses nothing. In a namespace other than ``/`` every node of the
arm has ``/clock`` remapped to ``/<ns>/clock``: each lockstep arm keeps its own simulated time.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from datetime import datetime
import math
from pathlib import Path
from typing import Any

import yaml

from adaptive_ctrl.methods import aliases, BY_NAME, PROPOSED, word_list
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_lab.ros.run import run_params
from hyst_node_common.out_paths import check_new_folder
from hyst_node_common.param_file import file_key
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.timeconv import ns_to_s, steps_for
from hyst_node_common.topics import (
    arm_clock_topic,
    CLOCK_TOPIC,
    CONTROLLER_NODE_NAME,
    normalize_namespace,
    PLANT_NODE_NAME,
    RECORDER_NODE_NAME,
)

# Every name of a method -> the method (adaptive_ctrl.methods: aliases first).
METHODS = aliases()
_PROPOSED = BY_NAME[PROPOSED]
MODES = ('lockstep', 'realtime')
BOOLEANS = ('true', 'false')
TIME_PLACEHOLDER = '<time>'
DEFAULT_BAG_DIR = f'bags/launch-{TIME_PLACEHOLDER}'
TIME_FORMAT = '%Y%m%d-%H%M%S'


@dataclass(frozen=True)
class Argument:
    """One launch argument: name, default (None: the launch file supplies it), help text."""

    name: str
    default: str | None
    description: str
    choices: tuple[str, ...] | None = None


ARGUMENTS: tuple[Argument, ...] = (
    Argument(
        'params_file',
        None,
        'ROS 2 parameter file, read over the packaged paper.yaml as hyst run reads --config '
        '(default: share/hyst_node_common/config/paper.yaml)',
    ),
    Argument(
        'method',
        _PROPOSED.short_name,
        f'controller method: {_PROPOSED.short_name} (= {_PROPOSED.name}, the proposed one), '
        f'{word_list(m.short_name for m in BY_NAME.values() if not m.proposed)} (the baselines)',
        tuple(METHODS),
    ),
    Argument(
        'mode',
        'lockstep',
        'lockstep: the plant publishes /clock and steps on each command (sim time); '
        'realtime: wall-clock loops',
        MODES,
    ),
    Argument(
        'namespace',
        '',
        "the arm's namespace (e.g. arm1); outside / the arm's /clock is remapped to "
        '/<namespace>/clock',
    ),
    Argument('record', 'true', 'record the arm with the recorder node (MCAP bag)', BOOLEANS),
    Argument(
        'bag_dir',
        DEFAULT_BAG_DIR,
        f'the bag folder to create (absent or empty); {TIME_PLACEHOLDER} is the start time '
        'YYYYmmdd-HHMMSS, followed by -<namespace> in a namespace; relative to the current '
        'folder',
    ),
    Argument(
        't_end',
        '0',
        'run length [s]: the plant stops after t_end / control_period_s steps and the launch '
        'ends; 0: run until stopped',
    ),
)
RECORD_ONLY = frozenset({'record', 'bag_dir'})


def arguments(recorder: bool) -> tuple[Argument, ...]:
    """Return the launch arguments of paper.launch.py (``recorder``) or arm.launch.py."""
    return tuple(a for a in ARGUMENTS if recorder or a.name not in RECORD_ONLY)


@dataclass(frozen=True)
class Settings:
    """The launch arguments, checked."""

    params_file: Path
    method: str  # command_filter, dsc or pid
    realtime: bool
    namespace: str  # absolute, normalised: / or /arm1
    record: bool
    bag_dir: Path | None  # absolute; None without recording
    t_end_s: float  # 0: until stopped


def effective_namespace(namespace: str, base: str | None = None) -> str:
    """
    Return the absolute namespace of a node given ``namespace`` inside ``base``.

    As launch_ros resolves it: an absolute ``namespace`` stands alone, a relative one goes
    below ``base`` (a PushRosNamespace around the include).
    :raises ConfigError: for a name ROS 2 refuses.
    """
    text = namespace.strip()
    if base and not text.startswith('/'):
        text = f'{base.rstrip("/")}/{text}' if text else base
    try:
        return normalize_namespace(text)
    except ValueError as exc:
        raise ConfigError(f'launch argument namespace: {exc}') from None


def parse_bool(name: str, text: str) -> bool:
    """Return the value of a true|false launch argument (case-insensitive, also 1|0)."""
    value = text.strip().lower()
    if value in ('true', '1'):
        return True
    if value in ('false', '0'):
        return False
    raise ConfigError(f'launch argument {name} must be true or false, got {text!r}')


def parse_t_end(text: str) -> float:
    """Return the run length of the ``t_end`` launch argument (finite, >= 0)."""
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(
            f'launch argument t_end must be a number of seconds, got {text!r}'
        ) from None
    if not math.isfinite(value) or value < 0.0:
        raise ConfigError(
            f'launch argument t_end must be finite and >= 0 (0: until stopped), got {text!r}'
        )
    return value


def bag_folder(text: str, namespace: str, now: datetime, cwd: Path) -> Path:
    """Return the absolute bag folder of ``bag_dir``: ``<time>`` replaced, relative to ``cwd``."""
    stamp = now.strftime(TIME_FORMAT)
    if namespace != '/':
        stamp += '-' + namespace.strip('/').replace('/', '-')
    path = Path(text.strip().replace(TIME_PLACEHOLDER, stamp)).expanduser()
    if not str(path) or str(path) == '.':
        raise ConfigError('launch argument bag_dir is empty')
    return path if path.is_absolute() else cwd / path


def parse_settings(
    values: Mapping[str, str],
    *,
    base_namespace: str | None = None,
    now: datetime | None = None,
    cwd: Path | None = None,
) -> Settings:
    """
    Check the launch arguments ``values`` (name -> text) and return them as settings.

    Without ``record`` (arm.launch.py) nothing is recorded. ``base_namespace``: the namespace
    pushed around the launch file; ``now`` and ``cwd`` make the default bag folder.
    :raises ConfigError: naming the argument and the problem.
    """
    method = values['method'].strip()
    if method not in METHODS:
        raise ConfigError(
            f'launch argument method must be one of {", ".join(METHODS)}, got {method!r}'
        )
    mode = values['mode'].strip()
    if mode not in MODES:
        raise ConfigError(f'launch argument mode must be one of {", ".join(MODES)}, got {mode!r}')
    params_file = Path(values['params_file'].strip()).expanduser()
    if not params_file.is_file():
        raise ConfigError(f'launch argument params_file: no such file {params_file}')
    namespace = effective_namespace(values.get('namespace', ''), base_namespace)
    record = parse_bool('record', values['record']) if 'record' in values else False
    bag_dir = None
    if record:
        bag_dir = bag_folder(
            values.get('bag_dir', DEFAULT_BAG_DIR),
            namespace,
            now or datetime.now(),
            cwd or Path.cwd(),
        )
        check_new_folder(bag_dir, 'launch argument bag_dir')
    return Settings(
        params_file.resolve(),
        METHODS[method],
        mode == 'realtime',
        namespace,
        record,
        bag_dir,
        parse_t_end(values['t_end']),
    )


def load_config(settings: Settings) -> RunConfig:
    """
    Return the run configuration: the params file over paper.yaml, method and t_end applied.

    :raises ConfigError: for a bad file (as hyst run refuses it) or a t_end shorter than one
        control period.
    """
    cfg = load_run_config(settings.params_file).with_method(settings.method)
    if settings.t_end_s > 0.0:
        if steps_for(settings.t_end_s, cfg.plant.control_period_ns) < 1:
            raise ConfigError(
                f'launch argument t_end = {settings.t_end_s} s is shorter than one control '
                f'period ({ns_to_s(cfg.plant.control_period_ns)} s)'
            )
        cfg = replace(cfg, experiment=replace(cfg.experiment, t_end_s=settings.t_end_s))
    return cfg


def remappings(namespace: str) -> list[tuple[str, str]]:
    """Return the remappings of every node of an arm: ``/clock`` to the arm's own clock."""
    own = arm_clock_topic(namespace)
    return [] if own == CLOCK_TOPIC else [(CLOCK_TOPIC, own)]


def run_parameters(
    cfg: RunConfig, settings: Settings, params_file: Path
) -> dict[str, dict[str, Any]]:
    """
    Return the parameter sections of one arm: those ``hyst run`` gives its nodes, for a launch.

    :func:`hyst_lab.ros.run.run_params` less hyst's monitor (and the recorder without one)
    among the subscribers to wait for, ``stop_after_steps`` from ``t_end`` (0: until stopped)
    and no ``/recorder`` section without recording. ``params_file`` is where they will be
    written (the recorder's run record).
    """
    params = run_params(cfg, settings.bag_dir or Path(), params_file, settings.realtime)
    realtime, recorders = settings.realtime, 1 if settings.record else 0
    params['/plant']['ros__parameters'].update(
        stop_after_steps=(
            steps_for(settings.t_end_s, cfg.plant.control_period_ns) if settings.t_end_s else 0
        ),
        # joint_states: the controller and the recorder; /clock (lockstep): the recorder's
        # time source and its recording subscription (the controller takes its sim time from
        # the state stamps and has no /clock subscription).
        wait_for_subscribers=1 + recorders,
        wait_for_clock_subscribers=0 if realtime else 2 * recorders,
    )
    params['/controller']['ros__parameters'].update(
        wait_for_subscribers=1 + recorders,  # the commands: the plant and the recorder
        wait_for_state_subscribers=recorders,  # ~/controller_state: the recorder
    )
    if not settings.record:
        del params['/recorder']
    return params


@dataclass(frozen=True)
class NodeSpec:
    """One node of an arm: its package, executable and node name."""

    package: str
    executable: str
    name: str


PLANT = NodeSpec('hyst_sim', 'plant', PLANT_NODE_NAME)
CONTROLLER = NodeSpec('adaptive_ctrl', 'controller', CONTROLLER_NODE_NAME)
RECORDER = NodeSpec('hyst_lab', 'recorder', RECORDER_NODE_NAME)


@dataclass(frozen=True)
class Plan:
    """What a launch file starts for one arm."""

    settings: Settings
    params: dict[str, dict[str, Any]]
    params_file: Path  # the one parameter file of every node
    nodes: tuple[NodeSpec, ...]  # in start order: recorder first, plant last
    remappings: tuple[tuple[str, str], ...]
    stop_after_steps: int
    notes: tuple[str, ...]  # remarks on the configuration (RunConfig.notes)

    def summary(self) -> str:
        """Return one line saying what runs where."""
        s = self.settings
        length = (
            f'{self.stop_after_steps} steps (t_end {s.t_end_s:g} s), then the launch ends'
            if self.stop_after_steps
            else 'until stopped'
        )
        parts = [
            f'hyst_lab: arm {s.namespace}: {"realtime" if s.realtime else "lockstep"}, '
            f'{s.method}, {length}',
            f'recording to {s.bag_dir}' if s.bag_dir is not None else 'not recording',
            f'clock {arm_clock_topic(s.namespace)}',
            f'run parameters {self.params_file}',
        ]
        return '; '.join(parts)


def exit_failure(
    namespace: str, node_name: str, returncode: int | None, shutting_down: bool
) -> str | None:
    """
    Return why the launch fails when a node of the arm exits, or None if it does not.

    ``ros2 launch`` itself exits 0 whatever its processes did; the launch files raise with this
    message so that it exits 1. A node that exits non-zero by itself fails the launch. Once the
    launch is shutting down, the plant and the controller are being stopped (a signal to a node
    that is still starting shows as a negative code) and only the recorder's code counts: it
    closes the bag then.
    :param returncode: the process's exit code; negative: killed by that signal.
    """
    if returncode == 0 or (shutting_down and node_name != RECORDER.name):
        return None
    if returncode is not None and returncode < 0:
        how = f'killed by signal {-returncode}'
    else:
        how = f'exit code {returncode}'
    return f'hyst_lab: arm {namespace}: {node_name} failed ({how}); the launch fails'


def params_file_name(namespace: str) -> str:
    """Return the name of an arm's parameter file: hyst_params[_<ns>].yaml."""
    tokens = namespace.strip('/').replace('/', '_')
    return f'hyst_params_{tokens}.yaml' if tokens else 'hyst_params.yaml'


def plan(settings: Settings, params_dir: Path) -> Plan:
    """
    Return the plan of one arm and write its parameter file into ``params_dir``.

    :raises ConfigError: for a bad configuration (see :func:`load_config`).
    """
    cfg = load_config(settings)
    params_dir.mkdir(parents=True, exist_ok=True)
    path = (params_dir / params_file_name(settings.namespace)).resolve()
    params = run_parameters(cfg, settings, path)
    write_params(path, params)
    nodes = (RECORDER, CONTROLLER, PLANT) if settings.record else (CONTROLLER, PLANT)
    return Plan(
        settings,
        params,
        path,
        nodes,
        tuple(remappings(settings.namespace)),
        int(params['/plant']['ros__parameters']['stop_after_steps']),
        tuple(cfg.notes()),
    )


def write_params(path: Path, params: Mapping[str, Mapping[str, Any]]) -> None:
    """Write ``params`` as a ROS 2 parameter file, node sections keyed for any namespace."""
    keyed = {file_key(key): dict(values) for key, values in params.items()}
    path.write_text(yaml.safe_dump(keyed, sort_keys=False), encoding='utf-8')
