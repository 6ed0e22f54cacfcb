"""
Every module of the four packages imports without loading ROS, except the ROS adapters.

The ROS adapters are listed in pyproject.toml as ``[tool.hyst] ros_modules`` (files, or folders
for every module below them): the nodes, the recorder and the process runners. Every other
module under ``src/<pkg>/<pkg>/`` is core, so a new module is checked without being listed.

All core modules are imported in one fresh interpreter, which must then hold no rclpy and no
ROS message package in ``sys.modules``; when it does, each is imported alone so that the
failure names the module that loads ROS. A listed ROS module that does not exist fails, and
so does a listed file that loads no ROS (the list says only what is true).
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import tomllib

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ('hyst_node_common', 'hyst_sim', 'adaptive_ctrl', 'hyst_lab')
ROS_MODULES = ('rclpy', 'std_msgs', 'sensor_msgs', 'rosgraph_msgs', 'diagnostic_msgs')

CHECK = f"""
import importlib, sys
for name in sys.argv[1:]:
    importlib.import_module(name)
loaded = sorted(m for m in sys.modules if m.split('.')[0] in {ROS_MODULES!r})
print(','.join(loaded))
"""


def _listed_ros_paths() -> list[Path]:
    """Return the ``[tool.hyst] ros_modules`` entries of pyproject.toml as paths."""
    with open(REPO_ROOT / 'pyproject.toml', 'rb') as f:
        entries = tomllib.load(f)['tool']['hyst']['ros_modules']
    return [REPO_ROOT / entry for entry in entries]


def _all_modules() -> list[Path]:
    """Return every module file of the four packages (not ``__main__``, which runs)."""
    return sorted(
        path
        for pkg in PACKAGES
        for path in (REPO_ROOT / 'src' / pkg / pkg).rglob('*.py')
        if path.name != '__main__.py'
    )


def _ros_module_files() -> set[Path]:
    """Return the module files the ``ros_modules`` entries cover."""
    covered: set[Path] = set()
    for entry in _listed_ros_paths():
        covered |= set(entry.rglob('*.py')) if entry.is_dir() else {entry}
    return covered


def _module_name(path: Path) -> str:
    """Map ``src/<pkg>/<pkg>/<mod>.py`` to ``<pkg>.<mod>`` (``__init__`` to the package)."""
    parts = path.relative_to(REPO_ROOT / 'src').with_suffix('').parts[1:]
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def _ros_loaded_by(modules: list[str]) -> list[str]:
    """Return the ROS modules loaded after importing ``modules`` in a fresh interpreter."""
    env = dict(os.environ)
    # Import from the source tree itself, whatever is installed.
    src_dirs = [str(REPO_ROOT / 'src' / p) for p in PACKAGES]
    env['PYTHONPATH'] = os.pathsep.join(src_dirs + [env.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    env['MPLBACKEND'] = 'Agg'
    result = subprocess.run(
        [sys.executable, '-c', CHECK, *modules],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert result.returncode == 0, f'importing {modules}: {result.stderr.strip()}'
    out = result.stdout.strip().splitlines()
    return [m for m in (out[-1] if out else '').split(',') if m]


def test_listed_ros_modules_exist() -> None:
    missing = [str(p.relative_to(REPO_ROOT)) for p in _listed_ros_paths() if not p.exists()]
    assert not missing, f'[tool.hyst] ros_modules lists paths that do not exist: {missing}'


def test_core_modules_import_without_ros() -> None:
    core = [p for p in _all_modules() if p not in _ros_module_files()]
    assert len(core) > 40, f'only {len(core)} core modules found'
    names = [_module_name(p) for p in core]
    if not _ros_loaded_by(names):
        return
    culprits = {name: loaded for name in names if (loaded := _ros_loaded_by([name]))}
    pytest.fail(
        'these modules load ROS but are not listed in [tool.hyst] ros_modules: '
        + '; '.join(f'{name} loads {", ".join(loaded)}' for name, loaded in culprits.items())
    )


@pytest.mark.parametrize(
    'path',
    [p for p in _listed_ros_paths() if p.suffix == '.py'],
    ids=lambda p: str(p.relative_to(REPO_ROOT / 'src')),
)
def test_listed_ros_file_loads_ros(path: Path) -> None:
    """A file named in ros_modules loads ROS (a folder is a ROS area as a whole)."""
    assert _ros_loaded_by([_module_name(path)]), (
        f'{path.relative_to(REPO_ROOT)} is listed in [tool.hyst] ros_modules but loads no ROS '
        'module: it is core, take it off the list'
    )
