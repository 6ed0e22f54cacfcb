"""
Reading ROS 2 parameter files (``/node: ros__parameters: ...``) without ROS.

The same YAML files are passed to the nodes with ``--ros-args --params-file`` on a Jazzy
machine and read here by the project's tools. :func:`default_param_file` finds the installed
or source copy of ``config/paper.yaml``, the single source of default values.

The project's files key each node's section ``/**/plant`` (the node named ``plant`` in any
namespace, as rcl matches it), so that they apply to namespaced nodes too and ``-p`` overrides
on the command line still win (measured with rclpy: a ``/**/plant`` value is overridden by
``-p``, at the root and in ``/arm1``; a plain ``/plant`` section does not reach ``/arm1/plant``).
The tools read ``/**/plant``, ``/plant`` and ``plant`` alike as the plant's section.
"""

from __future__ import annotations

from pathlib import Path
import sys
from typing import Any

import yaml

from hyst_node_common.paramspec import ConfigError, NodeConfig
from hyst_node_common.topics import CONTROLLER_NODE_NAME, PLANT_NODE_NAME, RECORDER_NODE_NAME

DEFAULT_FILE_NAME = 'paper.yaml'
PACKAGE = 'hyst_node_common'
WILDCARD = '/**'
ANY_NAMESPACE = '/**/'
NODE_SECTIONS = tuple(f'/{n}' for n in (PLANT_NODE_NAME, CONTROLLER_NODE_NAME, RECORDER_NODE_NAME))


def section_key(key: object) -> str:
    """Return a file's node key as the tools name the section: ``/**/plant`` -> ``/plant``."""
    text = str(key)
    if text.startswith(ANY_NAMESPACE) and '/' not in text[len(ANY_NAMESPACE) :]:
        return '/' + text[len(ANY_NAMESPACE) :]
    return text if text.startswith('/') else '/' + text


def file_key(section: str) -> str:
    """
    Return the key a file written by the tools gives a section: ``/plant`` -> ``/**/plant``.

    Only the project's nodes get the any-namespace form; other sections (``/experiment``, read
    by hyst only) and explicit keys keep theirs.
    """
    if section in NODE_SECTIONS:
        return ANY_NAMESPACE + section.lstrip('/')
    return section


def load_param_file(path: Path) -> dict[str, dict[str, Any]]:
    """
    Return ``{'/node': {param: value}}`` from a ROS 2 parameter file.

    Node keys are normalised to a leading slash; a wildcard section ``/**`` (or ``**``), which
    ROS 2 applies to every node, is returned under :data:`WILDCARD` (see :func:`node_section`).
    :raises ConfigError: naming the file and the problem (unreadable, not a mapping, no
    ``ros__parameters``).
    """
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as exc:
        raise ConfigError(f'cannot read parameter file {path}: {exc.strerror}') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f'parameter file {path} is not valid YAML: {exc}') from None
    if not isinstance(data, dict):
        raise ConfigError(f'parameter file {path} must be a mapping of node names')
    out: dict[str, dict[str, Any]] = {}
    for node, body in data.items():
        key = section_key(node)
        if not isinstance(body, dict) or 'ros__parameters' not in body:
            raise ConfigError(f'parameter file {path}: section {key} has no ros__parameters')
        params = body['ros__parameters']
        if not isinstance(params, dict):
            raise ConfigError(f'parameter file {path}: {key}.ros__parameters is not a mapping')
        out[key] = {**out.get(key, {}), **params}
    return out


def node_section(sections: dict[str, dict[str, Any]], node: str) -> dict[str, Any]:
    """
    Return the parameters a node named ``node`` gets from one file's ``sections``.

    That is the wildcard section's values beneath the node's own section's, as rcl applies
    them.
    """
    return {**sections.get(WILDCARD, {}), **sections.get(node, {})}


def default_param_file() -> Path:
    """
    Return the path of the default parameter file ``paper.yaml``.

    Looked up in the ament share directory of ``hyst_node_common`` (a sourced colcon
    workspace), then beside this module's own install prefix (an unsourced colcon install:
    ``<prefix>/lib/pythonX.Y/site-packages/hyst_node_common/``), then under ``sys.prefix/share``
    (pip install), then in the source tree's ``config/``.
    :raises ConfigError: if none exists.
    """
    candidates: list[Path] = []
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)) / 'config')
    except Exception:  # noqa: BLE001 - ament index absent or package not registered
        pass
    here = Path(__file__).resolve()
    if len(here.parents) > 4:
        candidates.append(here.parents[4] / 'share' / PACKAGE / 'config')
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / 'config')
    candidates.append(here.parents[3] / 'config')
    for folder in candidates:
        path = folder / DEFAULT_FILE_NAME
        if path.is_file():
            return path
    raise ConfigError(
        f'default parameter file {DEFAULT_FILE_NAME} not found in: '
        + ', '.join(str(c) for c in candidates)
    )


def config_defaults(config: type[NodeConfig]) -> dict[str, Any]:
    """
    Return the default values of a node's parameters.

    Its section of the packaged ``paper.yaml`` (with its ``/**`` values) over the config's
    ``DEFAULTS``, those of parameters the file does not list.
    """
    return {
        **config.DEFAULTS,
        **node_section(load_param_file(default_param_file()), config.SECTION),
    }
