"""
Markdown tables of the nodes' parameters, generated from the schemas and the defaults.

``hyst params`` prints them; docs/parameters.md embeds the same text (linked from the README)
and tests/lab/test_readme.py keeps the two equal.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from adaptive_ctrl.config import CONTROLLER_PARAMS
from hyst_node_common.param_file import default_param_file, load_param_file, node_section
from hyst_node_common.paramspec import ParamSpec
from hyst_sim.config import PLANT_PARAMS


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


def all_params_markdown() -> str:
    """Return both nodes' parameter tables with headings."""
    return (
        '#### Plant node (`/plant`)\n\n'
        + params_table(PLANT_PARAMS, '/plant')
        + '\n\n#### Controller node (`/controller`)\n\n'
        + params_table(CONTROLLER_PARAMS, '/controller')
        + '\n'
    )
