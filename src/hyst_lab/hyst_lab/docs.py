"""
Markdown tables of the nodes' parameters, generated from the schemas and the defaults.

The plant's, the controller's and the recorder's, in that order (:data:`NODES`).

``hyst params`` prints them; docs/parameters.md embeds the same text (linked from the README)
and tests/unit/lab/test_readme.py keeps the two equal.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from adaptive_ctrl.config import CONTROLLER_PARAMS
from adaptive_ctrl.config import SECTION as CONTROLLER_SECTION
from hyst_node_common.param_file import default_param_file, load_param_file, node_section
from hyst_node_common.paramspec import ParamSpec
from hyst_node_common.recorder_config import RECORDER_PARAMS
from hyst_node_common.recorder_config import SECTION as RECORDER_SECTION
from hyst_sim.config import PLANT_PARAMS
from hyst_sim.config import SECTION as PLANT_SECTION


def _fmt(value: Any) -> str:
    if isinstance(value, list):
        return '[' + ', '.join(_fmt(v) for v in value) + ']'
    if isinstance(value, bool):
        return str(value).lower()
    return str(value)


def params_table(specs: Sequence[ParamSpec], section: str) -> str:
    """Return a markdown table: name, default, allowed, live, description."""
    defaults = node_section(load_param_file(default_param_file()), section)
    lines = [
        '| parameter | default | allowed | live | description |',
        '| --- | --- | --- | --- | --- |',
    ]
    for s in specs:
        allowed = s.allowed().replace('|', '\\|')
        live = 'yes' if not s.read_only else 'no'
        lines.append(
            f'| `{s.name}` | `{_fmt(defaults.get(s.name))}` | {allowed} | {live} | '
            f'{s.description} |'
        )
    return '\n'.join(lines)


NODES: tuple[tuple[str, Sequence[ParamSpec], str], ...] = (
    ('Plant', PLANT_PARAMS, PLANT_SECTION),
    ('Controller', CONTROLLER_PARAMS, CONTROLLER_SECTION),
    ('Recorder', RECORDER_PARAMS, RECORDER_SECTION),
)


def all_params_markdown() -> str:
    """Return the parameter tables of the nodes (plant, controller, recorder) with headings."""
    return (
        '\n\n'.join(
            f'#### {title} node (`{section}`)\n\n' + params_table(specs, section)
            for title, specs, section in NODES
        )
        + '\n'
    )
