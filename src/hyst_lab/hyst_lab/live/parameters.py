"""
The run's parameters as the live view serves them: names as foxglove_bridge gives ROS's.

The input is a run record (``hyst_node_common.run_record``: the bag's ``custom_data``, or what
the recorder puts there): ``hyst.params_yaml`` is a ROS 2 parameter file, whose entries become
``<node>.<parameter>`` (``/controller.gains_k``), the name foxglove_bridge gives a node's
parameter on a Jazzy machine; every other entry (``hyst.mode``, ``hyst.method``,
``hyst.version``) is served as its text, but for the recorder's counts at close
(``hyst.recording``), which are no parameter of the run. No ROS, no foxglove.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Final, TypeAlias

import yaml

from hyst_node_common.recorder_config import RECORDING_STATS_KEY

# The run record's key of the parameter file (hyst.params_yaml); the record's module is being
# moved (hyst_node_common.run_record -> hyst_lab.bag.run_record), so it is named here too.
PARAMS_KEY: Final = 'hyst.params_yaml'
ParamValue: TypeAlias = bool | int | float | str | list[bool | int | float | str]
_SECTION_KEY: Final = 'ros__parameters'


class RunParametersError(ValueError):
    """The run record's parameters cannot be served; the message says what is wrong."""


def _value(name: str, value: object) -> ParamValue:
    if isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, list) and all(isinstance(v, bool | int | float | str) for v in value):
        return list(value)
    raise RunParametersError(
        f'{PARAMS_KEY}: parameter {name} is {value!r}; expected a number, text, bool or a list '
        'of them'
    )


def run_parameters(record: Mapping[str, str]) -> dict[str, ParamValue]:
    """Return parameter name -> value of a run record (empty for an empty record)."""
    out: dict[str, ParamValue] = {}
    for key, text in record.items():
        if not isinstance(key, str) or not isinstance(text, str):
            raise RunParametersError(f'run record entry {key!r}: {text!r} is not text')
        if key == RECORDING_STATS_KEY:
            continue
        if key != PARAMS_KEY:
            out[key] = text
            continue
        try:
            data = yaml.safe_load(text) if text.strip() else {}
        except yaml.YAMLError as exc:
            raise RunParametersError(f'{PARAMS_KEY} is not YAML: {exc}') from None
        if not isinstance(data, dict):
            raise RunParametersError(f'{PARAMS_KEY} is not a ROS 2 parameter file (a mapping)')
        for node, section in data.items():
            params = section.get(_SECTION_KEY) if isinstance(section, dict) else None
            if not isinstance(params, dict):
                raise RunParametersError(f'{PARAMS_KEY}: {node!r} has no {_SECTION_KEY} mapping')
            for name, value in params.items():
                full = f'{node}.{name}'
                out[full] = _value(full, value)
    return out
