"""
Run configuration: the plant, controller and experiment sections of one parameter file.

``load_run_config(path)`` reads ``config/paper.yaml`` (the defaults) and overlays the given
file, validates all three sections and checks that they agree with each other.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adaptive_ctrl.config import CONTROLLER_PARAMS, ControllerConfig
from hyst_node_common.param_file import default_param_file, load_param_file, WILDCARD
from hyst_node_common.paramspec import ConfigError, node_config, NodeConfig, param
from hyst_sim.config import PLANT_PARAMS, PlantConfig

EXPERIMENT_SECTION = '/experiment'
KNOWN_SECTIONS = ('/plant', '/controller', EXPERIMENT_SECTION)
# Node sections a parameter file may hold that are not part of a run's configuration.
OTHER_NODE_SECTIONS = ('/recorder',)


@node_config
class ExperimentConfig(NodeConfig):
    """Run length, metric window and the bound used for ``bounded``."""

    SECTION = EXPERIMENT_SECTION

    t_end_s: float = param('double', 'run length [s]', '(0, 1e5]')
    metric_window_start_s: float = param(
        'double', 'start of the steady-state metric window [s]', '[0, 1e5]'
    )
    metric_window_end_s: float = param(
        'double', 'end of the steady-state metric window [s]', '[0, 1e5]'
    )
    signal_bound: float = param(
        'double', 'a run is bounded if every signal stays below this', '(0, 1e300]'
    )

    def check_consistency(self, section: str) -> None:
        """Check that the metric window ends after it starts."""
        if not self.metric_window_end_s > self.metric_window_start_s:
            raise ConfigError(
                f'parameters {section}.metric_window_start_s = '
                f'{self.metric_window_start_s!r} and metric_window_end_s = '
                f'{self.metric_window_end_s!r}: need end > start'
            )

    @property
    def window_s(self) -> tuple[float, float]:
        """Return the metric window."""
        return self.metric_window_start_s, self.metric_window_end_s


@dataclass(frozen=True)
class RunConfig:
    """The three validated sections of a run."""

    plant: PlantConfig
    controller: ControllerConfig
    experiment: ExperimentConfig
    source: str

    def with_method(self, method: str) -> RunConfig:
        """Return a copy with the controller method replaced (validated)."""
        return RunConfig(
            self.plant, self.controller.replace({'method': method}), self.experiment, self.source
        )

    def notes(self) -> list[str]:
        """
        Return remarks on a run whose controller's model differs from the plant's.

        Allowed (robustness studies), but worth saying: the known gains g_i and the slope
        gamma of the controller should match the plant's.
        """
        out = []
        plant_g = self.plant.build_model().control_gains
        if tuple(self.controller.control_gains_g) != tuple(plant_g):
            out.append(
                f'/controller.control_gains_g = {list(self.controller.control_gains_g)} '
                f'differs from the plant model gains {list(plant_g)}'
            )
        if self.controller.hysteresis_gamma != self.plant.hysteresis_gamma:
            out.append(
                f'/controller.hysteresis_gamma = {self.controller.hysteresis_gamma} '
                f'differs from /plant.hysteresis_gamma = {self.plant.hysteresis_gamma}'
            )
        return out

    def to_params(self) -> dict[str, dict[str, Any]]:
        """Return the run as a ROS 2 parameter-file mapping."""
        return {
            '/plant': {'ros__parameters': self.plant.to_params()},
            '/controller': {'ros__parameters': self.controller.to_params()},
            EXPERIMENT_SECTION: {'ros__parameters': self.experiment.to_params()},
        }


def run_config_from_sections(sections: Mapping[str, Mapping[str, Any]], source: str) -> RunConfig:
    """Validate the sections (already merged with defaults) and check their agreement."""
    unknown = sorted(set(sections) - set(KNOWN_SECTIONS) - set(OTHER_NODE_SECTIONS))
    if unknown:
        raise ConfigError(
            f'{source}: unknown section {unknown[0]} (known: ' + ', '.join(KNOWN_SECTIONS) + ')'
        )
    plant = PlantConfig.from_params(sections.get('/plant', {}))
    ctrl = ControllerConfig.from_params(sections.get('/controller', {}))
    exp = ExperimentConfig.from_params(sections.get(EXPERIMENT_SECTION, {}))
    n_plant = len(plant.initial_state)
    if ctrl.order != n_plant:
        raise ConfigError(
            f'{source}: /controller.gains_k has {ctrl.order} elements but the plant model '
            f'{plant.model!r} has {n_plant} states'
        )
    if ctrl.control_period_ns != plant.control_period_ns:
        raise ConfigError(
            f'{source}: /controller.control_period_s = {ctrl.control_period_s!r} does not match '
            f'/plant.control_period_s = {plant.control_period_s!r}'
        )
    if ctrl.joint_name != plant.joint_name:
        raise ConfigError(
            f'{source}: /controller.joint_name = {ctrl.joint_name!r} differs from '
            f'/plant.joint_name = {plant.joint_name!r}'
        )
    return RunConfig(plant, ctrl, exp, source)


def default_sections() -> dict[str, dict[str, Any]]:
    """
    Return the sections of the packaged defaults, its ``/**`` section given to the nodes.

    Over the defaults of the parameters the file does not list (a method's from another
    package, :attr:`~hyst_node_common.paramspec.NodeConfig.DEFAULTS`).
    """
    sections: dict[str, dict[str, Any]] = {'/controller': dict(ControllerConfig.DEFAULTS)}
    path = default_param_file()
    _merge_file(sections, load_param_file(path), str(path))
    return sections


def load_run_config(path: Path | None = None) -> RunConfig:
    """Return the run config of ``path`` over the defaults (defaults alone if None)."""
    sections = default_sections()
    if path is not None:
        _merge_file(sections, load_param_file(Path(path)), str(path))
    return run_config_from_sections(sections, str(path or default_param_file()))


def _merge_file(
    sections: dict[str, dict[str, Any]], loaded: Mapping[str, Mapping[str, Any]], source: str
) -> None:
    """
    Update ``sections`` with one parameter file's sections, its ``/**`` section first.

    A ``/**`` value goes to each node that declares that parameter (as ROS 2 gives it to every
    node); one that no node declares is an error. ``use_sim_time`` (ROS's own, set by the run
    mode) is left to the nodes wherever it appears.
    """
    wildcard = dict(loaded.get(WILDCARD, {}))
    wildcard.pop('use_sim_time', None)
    declared = {
        '/plant': {s.name for s in PLANT_PARAMS},
        '/controller': {s.name for s in CONTROLLER_PARAMS},
    }
    unused = sorted(k for k in wildcard if not any(k in names for names in declared.values()))
    if unused:
        raise ConfigError(
            f'{source}: {WILDCARD}.{unused[0]} is declared by no node (plant, controller)'
        )
    for node, names in declared.items():
        sections.setdefault(node, {}).update({k: v for k, v in wildcard.items() if k in names})
    for key, values in loaded.items():
        if key != WILDCARD:
            sections.setdefault(key, {}).update(
                {k: v for k, v in values.items() if k != 'use_sim_time'}
            )
