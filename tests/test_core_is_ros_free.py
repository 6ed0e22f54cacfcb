"""
The core modules (`[tool.hyst] core_modules` in pyproject.toml) import without loading ROS.

Each module is imported in a fresh interpreter, which must then hold no rclpy and no ROS message
package in ``sys.modules``. A listed module that does not exist fails the test.
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import tomllib

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ('hyst_node_common', 'hyst_sim', 'adaptive_ctrl', 'hyst_lab')
ROS_MODULES = ('rclpy', 'std_msgs', 'sensor_msgs', 'rosgraph_msgs')


def _core_files() -> list[str]:
    """Return the core module files listed as ``[tool.hyst] core_modules`` in pyproject.toml."""
    with open(REPO_ROOT / 'pyproject.toml', 'rb') as f:
        files = tomllib.load(f)['tool']['hyst']['core_modules']
    assert files, 'pyproject.toml lists no core modules under [tool.hyst] core_modules'
    return list(files)


def _module_name(path: str) -> str:
    """Map ``src/<pkg>/<pkg>/<mod>.py`` to ``<pkg>.<mod>``."""
    parts = Path(path).with_suffix('').parts
    assert len(parts) >= 4 and parts[0] == 'src' and parts[1] == parts[2], path
    return '.'.join(parts[2:])


CHECK = f"""
import importlib, sys
importlib.import_module(sys.argv[1])
loaded = sorted(m for m in sys.modules if m.split('.')[0] in {ROS_MODULES!r})
if loaded:
    sys.exit('loads ROS modules: ' + ', '.join(loaded))
"""


@pytest.mark.parametrize('path', _core_files())
def test_core_module_imports_without_ros(path: str) -> None:
    assert (REPO_ROOT / path).is_file(), f'core module {path} does not exist'
    env = dict(os.environ)
    # Import from the source tree itself, whatever is installed.
    src_dirs = [str(REPO_ROOT / 'src' / p) for p in PACKAGES]
    env['PYTHONPATH'] = os.pathsep.join(src_dirs + [env.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    result = subprocess.run(
        [sys.executable, '-c', CHECK, _module_name(path)],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, f'{path}: {result.stderr.strip()}'
