"""
Markdown tables of the nodes' parameters, generated from the schemas and the defaults.

The plant's, the controller's and the recorder's, in that order (:data:`NODES`).

``hyst params`` prints them; docs/parameters.md embeds the same text (linked from the README)
and tests/unit/lab/test_readme.py keeps the two equal.
"""

from __future__ import annotations

from typing import Any

from adaptive_ctrl.config import ControllerConfig
from hyst_node_common.param_file import config_defaults
from hyst_node_common.paramspec import NodeConfig
from hyst_node_common.recorder_config import RecorderConfig
from hyst_sim.config import PlantConfig


def _fmt(value: Any) -> str:
    if isinstance(value, list):
        return '[' + ', '.join(_fmt(v) for v in value) + ']'
    if isinstance(value, bool):
        return str(value).lower()
    return str(value)


def params_table(config: type[NodeConfig]) -> str:
    """Return a markdown table of a node's parameters: name, default, allowed, live, meaning."""
    defaults = config_defaults(config)
    lines = [
        '| parameter | default | allowed | live | description |',
        '| --- | --- | --- | --- | --- |',
    ]
    for s in config.PARAMS:
        allowed = s.allowed().replace('|', '\\|')
        live = 'yes' if not s.read_only else 'no'
        lines.append(
            f'| `{s.name}` | `{_fmt(defaults.get(s.name))}` | {allowed} | {live} | '
            f'{s.description} |'
        )
    return '\n'.join(lines)


NODES: tuple[tuple[str, type[NodeConfig]], ...] = (
    ('Plant', PlantConfig),
    ('Controller', ControllerConfig),
    ('Recorder', RecorderConfig),
)


def all_params_markdown() -> str:
    """Return the parameter tables of the nodes (plant, controller, recorder) with headings."""
    return (
        '\n\n'.join(
            f'#### {title} node (`{config.SECTION}`)\n\n' + params_table(config)
            for title, config in NODES
        )
        + '\n'
    )
