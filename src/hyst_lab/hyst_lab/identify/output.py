"""
The identified plant as a ROS 2 parameter file for ``hyst sim``, ``hyst run``, ``hyst tune``.

The file holds the sections of the base configuration file (if one was given) with the
identified ``/plant`` values in place, and the ``/controller`` values the method takes from the
plant: ``hysteresis_gamma`` (the controller divides by g_n gamma) and ``control_gains_g``
(g_2 = 1/M, and 1/L for the motor). Held and undetermined parameters keep their starting
values; the header says which. The file is checked by loading it as a run configuration.
"""

from __future__ import annotations

from pathlib import Path
import textwrap
from typing import Any

import yaml

from hyst_lab.identify.core import IdentifyResult, kept_and_relative
from hyst_lab.identify.result import plant_values
from hyst_lab.offline.params import load_run_config
from hyst_node_common.param_file import file_key, load_param_file
from hyst_node_common.paramspec import ConfigError

HEADER_WIDTH = 96


class _Dumper(yaml.SafeDumper):
    """Block mappings, flow lists: the layout of config/*.yaml."""


def _flow_list(dumper: yaml.SafeDumper, value: list[Any]) -> yaml.Node:
    return dumper.represent_sequence('tag:yaml.org,2002:seq', value, flow_style=True)


_Dumper.add_representer(list, _flow_list)


def _header(result: IdentifyResult, base_file: Path | None, command: str) -> list[str]:
    kept, relative = kept_and_relative((result.hysteresis, result.arm))
    nrmse = result.validation.nrmse
    with_base = f' (with the sections of {base_file.name})' if base_file else ''
    text = (
        f'Plant identified by `{command or "hyst identify"}` ({result.model}) from '
        + ', '.join(result.fit_sources)
        + f'; validated on {result.validation.source}: NRMSE q {nrmse["q"]:.3g}, '
        f'dq {nrmse["dq"]:.3g}, u {nrmse["u"]:.3g}. '
        + (f'Kept at the starting value: {", ".join(kept)}. ' if kept else '')
        + (
            f'Not determined by the data, fitted relative to those: {", ".join(relative)}. '
            if relative
            else ''
        )
        + f'Overrides config/paper.yaml{with_base}: '
        '`hyst sim --config FILE`, `hyst run --config FILE`, `hyst tune --config FILE`.'
    )
    return [
        '# ' + line
        for line in textwrap.wrap(
            text, HEADER_WIDTH, break_on_hyphens=False, break_long_words=False
        )
    ]


def write_param_file(
    path: Path, result: IdentifyResult, base_file: Path | None = None, command: str = ''
) -> Path:
    """
    Write the identified plant to ``path`` (see the module docstring); return the path.

    :raises ConfigError: if the file does not load as a run configuration (then it is not
        left behind), e.g. a third-order model over a base whose controller has two states.
    """
    path = Path(path)
    sections: dict[str, dict[str, Any]] = {}
    if base_file is not None:
        sections = {k: dict(v) for k, v in load_param_file(Path(base_file)).items()}
    sections.setdefault('/plant', {}).update(plant_values(result))
    sections.setdefault('/controller', {}).update(result.controller_values())
    data = {file_key(key): {'ros__parameters': values} for key, values in sections.items()}
    body = yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('\n'.join(_header(result, base_file, command)) + '\n' + body, 'utf-8')
    try:
        load_run_config(path)
    except ConfigError as exc:
        path.unlink()
        hint = (
            ' (give the base configuration of a third-order run with --config, e.g. '
            'config/third_order.yaml)'
            if result.model == 'arm_with_motor'
            else ''
        )
        raise ConfigError(
            f'--out {path}: the identified file does not load: {exc}{hint}'
        ) from None
    return path
