"""
The run record: what a recorded run's bag says about the run, defined once.

A bag of ``hyst run`` carries, as rosbag2 ``custom_data`` (metadata.yaml and the MCAP
``rosbag2`` record, written when the bag is closed) and as the MCAP metadata record
``hyst_run`` (written when the recorder starts, so a killed recorder's bag has it too):

- ``hyst.params_yaml``: the run's parameters, a ROS 2 parameter file (``/plant``,
  ``/controller``, ``/experiment`` sections with ``ros__parameters``) as YAML text;
- ``hyst.mode``: ``lockstep`` or ``realtime`` (``unknown`` if absent); ``hyst.method``: the
  controller's method;
- ``hyst.version``: the version of hyst_lab that recorded it.

The recorder (``hyst_lab.ros.recorder_node``) builds it from the run's parameter file
(``RunRecord.from_param_file``); the analysis reads it back (``RunRecord.from_custom_data``).
No ROS imports.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import yaml

from hyst_node_common.param_file import load_param_file
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.recorder_config import RUN_MODES

RECORD_NAME: Final = 'hyst_run'
PARAMS_KEY: Final = 'hyst.params_yaml'
MODE_KEY: Final = 'hyst.mode'
METHOD_KEY: Final = 'hyst.method'
VERSION_KEY: Final = 'hyst.version'
SECTIONS: Final = ('/plant', '/controller', '/experiment')
MODES: Final = RUN_MODES  # the recorder's run_mode parameter states one of these
# Parameters every rclpy node has; not part of a node's schema, so not of the record.
ROS_PARAMETERS: Final = frozenset({'use_sim_time', 'start_type_description_service'})


def upgraded(section: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """
    Return a recorded section in today's parameter names.

    Bags recorded before the control period was stated once carry the controller's
    ``control_rate_hz``; it becomes ``control_period_s = 1 / control_rate_hz`` (the value the
    plant section of the same record holds).
    """
    out = dict(params)
    rate = out.get('control_rate_hz')
    if section == '/controller' and rate is not None and 'control_period_s' not in out:
        del out['control_rate_hz']
        if isinstance(rate, (int, float)) and not isinstance(rate, bool) and rate > 0:
            out['control_period_s'] = 1.0 / float(rate)
        else:
            out['control_rate_hz'] = rate  # left for validation to report
    return out


@dataclass(frozen=True)
class RunRecord:
    """A run's parameters (node section -> parameter -> value), mode and recording version."""

    params: Mapping[str, Mapping[str, Any]]
    mode: str
    version: str

    def __post_init__(self) -> None:
        """Check the mode and the sections."""
        if self.mode not in MODES:
            raise ConfigError(f'run record: mode {self.mode!r} is not one of {", ".join(MODES)}')
        missing = [s for s in SECTIONS if not isinstance(self.params.get(s), Mapping)]
        if missing:
            raise ConfigError(f'run record: parameter section {missing[0]} is missing')

    @property
    def method(self) -> str:
        """Return the controller's method."""
        return str(self.params['/controller'].get('method', ''))

    def to_custom_data(self) -> dict[str, str]:
        """Return the record as bag custom data (str -> str)."""
        doc = {s: {'ros__parameters': dict(self.params[s])} for s in SECTIONS}
        return {
            PARAMS_KEY: yaml.safe_dump(doc, sort_keys=False),
            MODE_KEY: self.mode,
            VERSION_KEY: self.version,
            METHOD_KEY: self.method,
        }

    @classmethod
    def from_custom_data(cls, data: Mapping[str, str], where: str) -> RunRecord | None:
        """Return the record in a bag's custom data, None if it carries none."""
        text = data.get(PARAMS_KEY)
        if text is None:
            return None
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f'{where}: {PARAMS_KEY} is not valid YAML: {exc}') from None
        # Only the run's sections count; a text that holds none of them (not even a mapping)
        # is reported below as a record whose first section is missing.
        params: dict[str, Mapping[str, Any]] = {
            key: upgraded(key, body['ros__parameters'])
            for key, body in (doc.items() if isinstance(doc, dict) else ())
            if key in SECTIONS
            and isinstance(body, dict)
            and isinstance(body.get('ros__parameters'), dict)
        }
        try:
            return cls(params, data.get(MODE_KEY, 'unknown'), data.get(VERSION_KEY, 'unknown'))
        except ConfigError as exc:
            raise ConfigError(f'{where}: {exc}') from None

    @classmethod
    def from_param_file(cls, path: Path, mode: str, version: str) -> RunRecord:
        """Return the record of the run whose parameter file is ``path`` (ROS's own dropped)."""
        sections = load_param_file(Path(path))
        return cls(
            {
                s: {k: v for k, v in sections[s].items() if k not in ROS_PARAMETERS}
                for s in SECTIONS
                if s in sections
            },
            mode,
            version,
        )
