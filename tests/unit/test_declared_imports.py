"""
Every import of a package is declared in its package.xml by its rosdep key, and every key used.

A Jazzy user installs the dependencies with ``rosdep install --from-paths src``; an import
without its key fails there with ModuleNotFoundError. The keys of the Python libraries are the
ones of ros/rosdistro ``rosdep/python.yaml``; ROS packages are keyed by their own names.
"""

from __future__ import annotations

from import_scan import ImportSite, PACKAGES, read_package_xml, third_party_imports
import pytest

# Python module -> rosdep key (ros/rosdistro rosdep/python.yaml).
PYTHON_KEYS = {
    'numpy': 'python3-numpy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'numba': 'python3-numba',
    # llvmlite is numba's own compiler backend (a hard requirement of numba on PyPI and of the
    # Debian/Ubuntu python3-numba package): the kernels bind the C math library through it. In
    # the venv it is a direct pin of its own (requirements/core.in;
    # tests/toolchain/test_packaging.py checks every import against the locks).
    'llvmlite': 'python3-numba',
    'scipy': 'python3-scipy',
    'tqdm': 'python3-tqdm',
    'pytest': 'python3-pytest',
    # pip-installed keys: rosbags has 'python3-rosbags-pip'; mcap has no key of its own, the
    # key 'mcap-ros2-support' installs mcap-ros2-support, which requires mcap.
    'rosbags': 'python3-rosbags-pip',
    'mcap': 'mcap-ros2-support',
    'mcap_ros2': 'mcap-ros2-support',
    # foxglove (PyPI foxglove-sdk, the live view) has no key in ros/rosdistro (checked at its
    # commit 8468e88 of 2026-08-22: Jazzy has foxglove_bridge and foxglove_msgs, not the Python
    # SDK); package.xml declares this pip key, named as rosbags' is, and says so.
    'foxglove': 'python3-foxglove-sdk-pip',
}
# ROS 2 packages (rosdep resolves them from the distribution); the module is the package.
ROS_PACKAGES = {
    'rclpy',
    'rcl_interfaces',
    'ament_index_python',
    'builtin_interfaces',
    'std_msgs',
    'sensor_msgs',
    'rosgraph_msgs',
    'diagnostic_msgs',
    'launch',
    'launch_ros',
    'ament_flake8',
    'ament_pep257',
    'ament_copyright',
    *PACKAGES,
}
# Modules with no rosdep key at all: the package.xml names the PyPI requirement in a comment.
NO_ROSDEP_KEY = {'dask': 'dask[distributed]', 'distributed': 'dask[distributed]'}
# Imports that are genuinely optional: only inside functions, guarded (ImportError handled or a
# clear error raised); package -> module -> why. They need no key. None at present (the bag
# layer's guarded zstandard import is gone with bag.py).
OPTIONAL_IMPORTS: dict[str, dict[str, str]] = {}
# Keys used without an import statement: the recorder and ``hyst replay`` import the recorded
# message types by name (importlib) and read their .msg files from the packages' share/.
USED_BY_NAME = {
    'hyst_node_common': set(),
    'hyst_sim': set(),
    'adaptive_ctrl': set(),
    'hyst_lab': {'std_msgs', 'sensor_msgs', 'rosgraph_msgs'},
}


def rosdep_key(module: str) -> str | None:
    """Return the rosdep key of a top-level module, or None if it has none."""
    if module in ROS_PACKAGES:
        return module
    return PYTHON_KEYS.get(module)


def _unknown(found: dict[str, list[ImportSite]]) -> list[str]:
    return sorted(m for m in found if rosdep_key(m) is None and m not in NO_ROSDEP_KEY)


def required_imports(pkg: str) -> dict[str, list[ImportSite]]:
    """
    Return the imports of ``src/<pkg>/<pkg>`` and ``src/<pkg>/launch`` less the optional ones.

    The launch files are installed to ``share/<pkg>/launch`` and run by ``ros2 launch``: their
    imports are the package's run-time dependencies too. The optional ones are checked lazy.
    """
    found = third_party_imports(pkg, pkg)
    for module, sites in third_party_imports(pkg, 'launch').items():
        found.setdefault(module, []).extend(sites)
    for module in OPTIONAL_IMPORTS.get(pkg, {}).keys() & found.keys():
        eager = [s.where() for s in found.pop(module) if not s.lazy]
        assert not eager, f'optional import {module} runs at module import: {eager}'
    return found


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_import_is_declared(pkg: str) -> None:
    found = required_imports(pkg)
    assert not _unknown(found), (
        f'{pkg} imports modules with no known rosdep key: {_unknown(found)}; look the key up '
        'in ros/rosdistro rosdep/python.yaml and add it to PYTHON_KEYS'
    )
    xml = read_package_xml(pkg)
    missing = {
        key: [s.where() for s in sites]
        for module, sites in found.items()
        if (key := rosdep_key(module)) is not None and key not in xml.exec_depends
    }
    assert not missing, f'{pkg}/package.xml lacks <exec_depend> for {missing}'
    for module in found.keys() & NO_ROSDEP_KEY.keys():
        assert NO_ROSDEP_KEY[module] in xml.comments, (
            f'{pkg} imports {module}, which has no rosdep key: package.xml must name the PyPI '
            f'requirement {NO_ROSDEP_KEY[module]!r} in a comment'
        )


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_declared_dependency_is_used(pkg: str) -> None:
    xml = read_package_xml(pkg)
    used = {rosdep_key(m) for m in required_imports(pkg)}
    unused = xml.exec_depends - used - USED_BY_NAME[pkg]
    assert not unused, f'{pkg}/package.xml declares <exec_depend> it does not import: {unused}'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_test_imports_are_declared(pkg: str) -> None:
    found = third_party_imports(pkg, 'test')
    assert found, f'src/{pkg}/test/ imports nothing: no package tests?'
    assert not _unknown(found), f'src/{pkg}/test imports modules with no known key'
    xml = read_package_xml(pkg)
    declared = xml.exec_depends | xml.test_depends
    missing = {
        key: [s.where() for s in sites]
        for module, sites in found.items()
        if (key := rosdep_key(module)) is not None and key not in declared
    }
    assert not missing, f'{pkg}/package.xml lacks <test_depend> for {missing}'
    test_keys = {rosdep_key(m) for m in found}
    unused = xml.test_depends - test_keys
    assert not unused, f'{pkg}/package.xml declares <test_depend> no test uses: {unused}'


def test_the_scan_sees_lazy_and_optional_imports() -> None:
    # param_file imports ament_index_python inside a function: a lazy import counts too.
    sites = third_party_imports('hyst_node_common', 'hyst_node_common')['ament_index_python']
    assert sites and all(s.lazy for s in sites)
    # importorskip('ament_flake8.main') counts as an import of ament_flake8.
    assert 'ament_flake8' in third_party_imports('hyst_sim', 'test')
