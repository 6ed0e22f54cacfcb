"""The three ament_python packages, the colcon workspace and the venv's console scripts."""

from __future__ import annotations

import ast
import configparser
from importlib import metadata
import os
from pathlib import Path
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent

ENTRY_POINTS = {
    'hyst_node_common': {},
    'hyst_sim': {'plant': 'hyst_sim.plant_node:main'},
    'adaptive_ctrl': {'controller': 'adaptive_ctrl.controller_node:main'},
    'hyst_lab': {'hyst': 'hyst_lab.cli:main', 'recorder': 'hyst_lab.recorder_node:main'},
}
PACKAGES = tuple(ENTRY_POINTS)
SCRIPTS = sorted(name for eps in ENTRY_POINTS.values() for name in eps)
TEST_DEPENDS = {'ament_flake8', 'ament_pep257', 'python3-pytest'}
# The committers' identity (git log --format='%an <%ae>'): package.xml and setup.py name it.
MAINTAINER = 'Hystadaptive maintainers'
MAINTAINER_EMAIL = 'maintainers@users.noreply.hystadaptive.example'


def _setup_strings(pkg: str) -> set[str]:
    """Return every string literal in ``src/<pkg>/setup.py``."""
    tree = ast.parse((REPO_ROOT / 'src' / pkg / 'setup.py').read_text())
    return {
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str)
    }


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml(pkg: str) -> None:
    # The dependencies themselves: tests/test_declared_imports.py and tests/test_layers.py.
    root = ET.parse(REPO_ROOT / 'src' / pkg / 'package.xml').getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == pkg
    assert root.findtext('version') == '0.1.0'
    assert root.findtext('license') == 'Apache-2.0'
    assert root.findtext('export/build_type') == 'ament_python'
    maintainers = root.findall('maintainer')
    assert [(m.text, m.get('email')) for m in maintainers] == [(MAINTAINER, MAINTAINER_EMAIL)]
    assert 'rclpy' in {e.text for e in root.findall('exec_depend')}
    assert TEST_DEPENDS <= {e.text for e in root.findall('test_depend')}


@pytest.mark.parametrize('pkg', PACKAGES)
def test_setup_py(pkg: str) -> None:
    strings = _setup_strings(pkg)
    for name, target in ENTRY_POINTS[pkg].items():
        assert f'{name} = {target}' in strings
    assert 'share/ament_index/resource_index/packages' in strings
    assert 'package.xml' in strings
    assert {MAINTAINER, MAINTAINER_EMAIL, 'Apache-2.0'} <= strings
    # setuptools >= 72 rejects tests_require ('Unknown distribution option').
    assert 'tests_require' not in (REPO_ROOT / 'src' / pkg / 'setup.py').read_text()
    # The parameter files and the Fast DDS profile: installed once, by hyst_node_common, to
    # share/hyst_node_common/config/ (param_file.default_param_file looks there).
    ships_config = '../../config/fastdds_loopback.xml' in strings
    assert ships_config == (pkg == 'hyst_node_common')


def test_license_file() -> None:
    text = (REPO_ROOT / 'LICENSE').read_text(encoding='utf-8')
    assert text.lstrip().startswith('Apache License')
    assert 'Version 2.0, January 2004' in text
    assert 'END OF TERMS AND CONDITIONS' in text


def test_setuptools_pin_keeps_symlink_install() -> None:
    # colcon build --symlink-install runs `setup.py develop --editable`, which setuptools 80
    # removed ('option --editable not recognized'); colcon-core requires setuptools < 80.
    pins = dict(
        line.split('==', 1)
        for line in (REPO_ROOT / 'requirements.txt').read_text().splitlines()
        if '==' in line and not line.startswith('#')
    )
    major = int(pins['setuptools'].split('.')[0])
    assert major < 80, f'setuptools=={pins["setuptools"]} breaks colcon --symlink-install'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_tests_run_here(pkg: str, tmp_path: Path) -> None:
    # src/<pkg>/test/ is what `colcon test` runs; its smoke tests run in the project venv too
    # (the ament linters skip where ament_flake8 / ament_pep257 are not installed).
    junit = tmp_path / 'junit.xml'
    proc = subprocess.run(
        [
            sys.executable,
            '-m',
            'pytest',
            '-q',
            '-p',
            'no:cacheprovider',
            f'--junitxml={junit}',
            str(REPO_ROOT / 'src' / pkg / 'test'),
        ],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    suite = ET.parse(junit).getroot().find('testsuite')
    assert suite is not None
    ran = int(suite.get('tests', '0')) - int(suite.get('skipped', '0'))
    assert ran >= 1, f'src/{pkg}/test ran no test outside the linters'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_resource_marker(pkg: str) -> None:
    marker = REPO_ROOT / 'src' / pkg / 'resource' / pkg
    assert marker.is_file()


@pytest.mark.parametrize('pkg', PACKAGES)
def test_setup_cfg_script_dir(pkg: str) -> None:
    cfg = configparser.ConfigParser(interpolation=None)
    cfg.read(REPO_ROOT / 'src' / pkg / 'setup.cfg')
    assert cfg.get('develop', 'script_dir') == f'$base/lib/{pkg}'
    assert cfg.get('install', 'install_scripts') == f'$base/lib/{pkg}'


@pytest.mark.parametrize('name', ['src', 'config'])
def test_colcon_workspace_links(name: str) -> None:
    # ros2_ws/config makes the setup.py paths '../../config/...' resolve from
    # ros2_ws/src/<pkg> even where they are normalised as text (colcon --symlink-install).
    link = REPO_ROOT / 'ros2_ws' / name
    assert link.is_symlink()
    assert os.readlink(link) == f'../{name}'
    assert link.resolve() == (REPO_ROOT / name).resolve()


def test_colcon_workspace_holds_the_packages() -> None:
    for pkg in PACKAGES:
        assert (REPO_ROOT / 'ros2_ws' / 'src' / pkg / 'package.xml').is_file()


@pytest.mark.parametrize('pkg', PACKAGES)
def test_installed_entry_points(pkg: str) -> None:
    eps = metadata.distribution(pkg).entry_points
    found = {ep.name: ep.value for ep in eps if ep.group == 'console_scripts'}
    assert found == ENTRY_POINTS[pkg]


@pytest.mark.parametrize('script', SCRIPTS)
def test_console_script_on_path(script: str) -> None:
    path = shutil.which(script)
    assert path is not None, f'{script} is not on PATH (source scripts/env.sh)'
    assert Path(path).resolve().parent == Path(sys.prefix, 'bin').resolve(), path


def test_env_sh_exports() -> None:
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    out = subprocess.run(
        ['bash', '-c', 'source scripts/env.sh && env'],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    exported = dict(line.split('=', 1) for line in out.splitlines() if '=' in line)
    profile = REPO_ROOT / 'config' / 'fastdds_loopback.xml'
    assert Path(exported['FASTRTPS_DEFAULT_PROFILES_FILE']) == profile
    assert exported['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'  # see hyst_node_common.dds_env
    assert exported['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    assert exported['MPLBACKEND'] == 'Agg'
    assert 1 <= int(exported['ROS_DOMAIN_ID']) <= 100
    assert Path(exported['VIRTUAL_ENV']).resolve() == (REPO_ROOT / '.venv').resolve()


def test_ros_context_fixture(ros_context: object, ros_domain_id: int) -> None:
    import rclpy
    from std_msgs.msg import Float64

    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)
    assert ros_domain_id != 0
    node = rclpy.create_node('packaging_probe', context=ros_context)
    try:
        assert node.get_name() == 'packaging_probe'
        node.create_publisher(Float64, 'probe', 10).publish(Float64(data=1.0))
    finally:
        node.destroy_node()


def test_fastdds_profile_is_loopback_only() -> None:
    """The project's profile keeps every participant on 127.0.0.1 (the network rule)."""
    import xml.etree.ElementTree as ET

    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ET.parse(REPO_ROOT / 'config' / 'fastdds_loopback.xml').getroot()
    participants = root.findall('f:participant', ns)
    assert len(participants) == 1 and participants[0].get('is_default_profile') == 'true'
    rtps = participants[0].find('f:rtps', ns)
    assert rtps is not None
    assert rtps.findtext('f:useBuiltinTransports', namespaces=ns) == 'false'
    whitelist = [a.text for a in root.iter(f'{{{ns["f"]}}}address')]
    assert whitelist and set(whitelist) == {'127.0.0.1'}
    transports = root.findall('f:transport_descriptors/f:transport_descriptor', ns)
    assert [t.findtext('f:type', namespaces=ns) for t in transports] == ['UDPv4']


def test_pre_commit_runs_the_test_commands_checks() -> None:
    import yaml

    config = yaml.safe_load((REPO_ROOT / '.pre-commit-config.yaml').read_text())
    hooks = {h['id']: h for repo in config['repos'] for h in repo['hooks']}
    assert all(repo['repo'] == 'local' for repo in config['repos'])
    commands = {}
    for hook_id, hook in hooks.items():
        assert hook['language'] == 'system', hook_id
        tool, *args = hook['entry'].split()
        if tool.startswith('.venv/bin/'):
            # the project venv's own tools, so the versions are requirements.txt's pins
            assert (REPO_ROOT / tool).is_file(), f'{tool} missing (run scripts/bootstrap.sh)'
            commands[hook_id] = ' '.join([Path(tool).name, *(a for a in args if a[:2] != '--')])
    assert commands == {
        'ruff-check': 'ruff check',
        'ruff-format': 'ruff format',
        'mypy': 'mypy',
    }
    assert '--check' in hooks['ruff-format']['entry'].split()
    assert hooks['mypy']['pass_filenames'] is False  # mypy checks the files of pyproject.toml
    assert hooks['pytest']['stages'] == ['manual']
    test_sh = (REPO_ROOT / 'scripts' / 'test.sh').read_text()
    for command in ('ruff check', 'mypy', 'pytest -q tests'):
        assert command in test_sh
