"""The ament_python packages, the colcon workspace, the venv's console scripts and its locks."""

from __future__ import annotations

import ast
import configparser
from dataclasses import dataclass
from importlib import metadata
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

from import_scan import third_party_imports
import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]

ENTRY_POINTS = {
    'hyst_node_common': {},
    'hyst_sim': {'plant': 'hyst_sim.plant_node:main'},
    'adaptive_ctrl': {'controller': 'adaptive_ctrl.controller_node:main'},
    'hyst_lab': {'hyst': 'hyst_lab.cli:main', 'recorder': 'hyst_lab.ros.recorder_node:main'},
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
    # The dependencies themselves: tests/unit/test_declared_imports.py and
    # tests/unit/test_layers.py.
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
    for lock in ('runtime', 'core312'):
        version = read_lock(lock)['setuptools']
        major = int(version.split('.')[0])
        assert major < 80, f'{lock}.txt: setuptools=={version} breaks colcon --symlink-install'


# The locks of requirements/ (docs/DEVELOPING.md, "Pins and locks"): each compiled by uv from
# its .in file for one Python; lock -> the Python version it targets.
REQUIREMENTS = REPO_ROOT / 'requirements'
LOCKS = {'runtime': '3.11', 'dev': '3.11', 'core312': '3.12'}
LOCK_PLATFORM = 'x86_64-manylinux_2_28'
PIN = re.compile(
    r'(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)(?P<extras>\[[a-z0-9,-]+\])?==(?P<version>\S+)'
)


def canonical(name: str) -> str:
    """Return a distribution name normalized as PEP 503 does (``PyYAML`` -> ``pyyaml``)."""
    return re.sub(r'[-_.]+', '-', name).lower()


def compile_command(lock: str) -> str:
    """Return the command that generates ``requirements/<lock>.txt`` (run at the top)."""
    return (
        f'uv pip compile --no-strip-extras requirements/{lock}.in -o requirements/{lock}.txt'
        f' --python-version {LOCKS[lock]} --python-platform {LOCK_PLATFORM}'
    )


def read_lock(lock: str) -> dict[str, str]:
    """Return canonical name -> version of ``requirements/<lock>.txt``; only exact pins there."""
    pins = {}
    for raw in (REQUIREMENTS / f'{lock}.txt').read_text(encoding='utf-8').splitlines():
        line = raw.split('#', 1)[0].strip()
        if line:
            match = PIN.fullmatch(line)
            assert match, f'{lock}.txt: not an exact pin: {raw!r}'
            pins[canonical(match['name'])] = match['version']
    return pins


@dataclass(frozen=True)
class InFile:
    """The direct dependencies of one ``requirements/<name>.in`` and of the files it includes."""

    pins: dict[str, str]  # canonical name -> version
    extras: dict[str, set[str]]  # canonical name -> the extras asked for
    constraints: list[str]  # the files taken as constraints (-c)


def read_in(name: str) -> InFile:
    """Parse ``requirements/<name>.in``, following its includes (-r)."""
    found = InFile({}, {}, [])
    for raw in (REQUIREMENTS / f'{name}.in').read_text(encoding='utf-8').splitlines():
        line = raw.split('#', 1)[0].strip()
        if line.startswith('-r '):
            included = read_in(Path(line[3:].strip()).stem)
            found.pins.update(included.pins)
            found.extras.update(included.extras)
            found.constraints.extend(included.constraints)
        elif line.startswith('-c '):
            found.constraints.append(line[3:].strip())
        elif line:
            match = PIN.fullmatch(line)
            assert match, f'{name}.in: a direct dependency must be an exact pin: {raw!r}'
            dist = canonical(match['name'])
            found.pins[dist] = match['version']
            if match['extras']:
                found.extras[dist] = set(match['extras'].strip('[]').split(','))
    return found


@pytest.mark.parametrize('lock', LOCKS)
def test_lock_is_compiled_from_its_in_file(lock: str) -> None:
    header = (REQUIREMENTS / f'{lock}.txt').read_text(encoding='utf-8').splitlines()[:2]
    assert header == [
        '# This file was autogenerated by uv via the following command:',
        f'#    {compile_command(lock)}',
    ]
    pins = read_lock(lock)
    direct = read_in(lock).pins
    stale = {name: v for name, v in direct.items() if pins.get(name) != v}
    assert not stale, f'{lock}.in pins {stale}, {lock}.txt does not: run {compile_command(lock)}'


def test_locks_agree() -> None:
    runtime, dev, core = read_lock('runtime'), read_lock('dev'), read_lock('core312')
    # dev.txt is the whole venv: the runtime at runtime.txt's versions (-c) plus the tools.
    assert read_in('dev').constraints == ['runtime.txt']
    assert {n: dev.get(n) for n in runtime} == runtime
    assert dev.keys() - runtime.keys() >= read_in('test').pins.keys() | {'ruff', 'mypy', 'uv'}
    # the 3.12 core: the 3.11 lock's versions (-c dev.txt), the ROS-free runtime, no ROS wheel
    assert read_in('core312').constraints == ['dev.txt']
    assert {n: v for n, v in core.items() if n in dev} == {n: dev[n] for n in core if n in dev}
    assert read_in('core').pins.keys() <= core.keys()
    assert not [n for n in core if n.startswith('ros-')]
    assert [n for n in runtime if n.startswith('ros-jazzy-')] == [
        'ros-jazzy-diagnostic-msgs',
        'ros-jazzy-rclpy',
        'ros-jazzy-rosgraph-msgs',
        'ros-jazzy-sensor-msgs',
        'ros-jazzy-std-msgs',
    ]
    # rclpy[fastrtps] pulls the Fast DDS RMW wheels: pinned like every other ROS wheel
    assert {'ros-rclpy', 'ros-rmw-fastrtps-cpp', 'ros-fastrtps', 'ros-fastcdr'} <= runtime.keys()


def test_requirements_txt_is_the_dev_lock() -> None:
    # kept for those who expect `pip install -r requirements.txt` (and tools that read it)
    link = REPO_ROOT / 'requirements.txt'
    assert link.is_symlink() and os.readlink(link) == 'requirements/dev.txt'


def test_locks_are_current(tmp_path: Path) -> None:
    # Re-running the commands on a copy gives the same files: uv keeps the pins of the existing
    # output where the .in files still allow them, so only an edited .in changes a lock.
    uv = Path(sys.prefix, 'bin', 'uv')
    if not uv.is_file():
        pytest.skip('uv is not installed in this venv (requirements/dev.txt pins it)')
    shutil.copytree(REQUIREMENTS, tmp_path / 'requirements')
    env = {**os.environ, 'UV_NO_CONFIG': '1', 'NO_COLOR': '1'}
    for lock in LOCKS:  # in this order: dev.in takes runtime.txt, core312.in dev.txt
        _, *args = compile_command(lock).split()
        for offline in ('1', '0'):  # uv's cache first (a fraction of a second), else the index
            proc = subprocess.run(
                [str(uv), *args, '--quiet'],
                cwd=tmp_path,
                env={**env, 'UV_OFFLINE': offline},
                capture_output=True,
                text=True,
                timeout=300,
            )
            if proc.returncode == 0:
                break
        if proc.returncode != 0 and re.search(r'(?i)network|connect|dns|timed out', proc.stderr):
            pytest.skip(f'uv cannot reach the package index: {proc.stderr.strip()[-300:]}')
        assert proc.returncode == 0, proc.stderr
        fresh = (tmp_path / 'requirements' / f'{lock}.txt').read_text(encoding='utf-8')
        committed = (REQUIREMENTS / f'{lock}.txt').read_text(encoding='utf-8')
        assert fresh == committed, f'requirements/{lock}.txt is stale: run {compile_command(lock)}'


def _embedded_metadata() -> set[str]:
    """
    Return the canonical names of the metadata folders that another distribution installs.

    The ROS 2 wheels carry the egg-info of the packages built into them (``ros-rclpy`` ships
    ``rclpy-7.1.5-py3.11.egg-info``): pip lists them as distributions, but they come and go
    with the wheel that holds them and are no requirement of their own.
    """
    embedded = set()
    for dist in metadata.distributions():
        owner = canonical(dist.metadata['Name'])
        for file in dist.files or ():
            top = file.parts[0]
            if top.endswith(('.egg-info', '.dist-info')):
                name = canonical(top.split('-', 1)[0])
                if name != owner:
                    embedded.add(name)
    return embedded


def test_venv_is_the_lock() -> None:
    # pip freeze of the venv, less the editable project packages, the embedded metadata of the
    # ROS wheels and pip itself (the venv's own installer, left as `python -m venv` made it),
    # is requirements/dev.txt: nothing missing, nothing extra, every version the locked one.
    if Path(sys.prefix).resolve() != (REPO_ROOT / '.venv').resolve():
        pytest.skip(f'not the project venv .venv/: {sys.prefix}')
    proc = subprocess.run(
        [sys.executable, '-m', 'pip', 'freeze', '--all', '--exclude-editable'],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    installed = {}
    for line in proc.stdout.splitlines():
        if line.strip() and not line.startswith('#'):
            name, sep, version = line.partition('==')
            assert sep, f'pip freeze: not a pinned distribution: {line!r}'
            installed[canonical(name)] = version
    embedded = _embedded_metadata()
    assert 'rclpy' in embedded  # ros-rclpy's egg-info: what this rule is for
    frozen = {n: v for n, v in installed.items() if n not in embedded and n != 'pip'}
    lock = read_lock('dev')
    missing = {n: v for n, v in lock.items() if n not in frozen}
    extra = {n: v for n, v in frozen.items() if n not in lock}
    wrong = {n: (frozen[n], v) for n, v in lock.items() if n in frozen and frozen[n] != v}
    assert not (missing or extra or wrong), (
        f'.venv differs from requirements/dev.txt: missing {missing}, not locked {extra}, '
        f'(installed, locked) {wrong}; run scripts/bootstrap.sh (a package the lock dropped '
        f'stays installed: uninstall it, or rm -rf .venv and bootstrap again)'
    )


def _distributions_of(module: str) -> list[str]:
    """Return the canonical names of the installed distributions that provide ``module``."""
    return [canonical(d) for d in metadata.packages_distributions().get(module, [])]


# Test imports of src/<pkg>/test/ that only the colcon venv has (its own pins, not the lock).
COLCON_VENV_ONLY = {'ament_flake8', 'ament_pep257', 'ament_copyright'}


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_import_resolves_to_a_pinned_distribution(pkg: str) -> None:
    # src/<pkg>/<pkg> against the runtime lock, src/<pkg>/test against the venv's (dev) lock.
    # A library the code imports is a direct dependency (pinned in an .in file, as llvmlite,
    # which numba would pull in anyway, or asked for by an extra there, as distributed by
    # dask[distributed]); the ROS modules come from the ros-* wheels that the ros-jazzy-*
    # packages of runtime.in pull in.
    dev_in = read_in('dev')
    direct = set(dev_in.pins)
    for dist, extras in dev_in.extras.items():  # dask[distributed] asks for distributed
        for req in metadata.requires(dist) or []:
            marker = re.search(r'extra\s*==\s*[\'"]([^\'"]+)', req)
            if marker and marker[1] in extras:
                direct.add(canonical(re.split(r'[\s\[;<>=!~(]', req, maxsplit=1)[0]))
    for part, lock in ((pkg, 'runtime'), ('test', 'dev')):
        pins = read_lock(lock)
        found = third_party_imports(pkg, part).keys() - set(PACKAGES)
        if part == 'test':
            colcon = (REPO_ROOT / 'ros2_ws' / 'colcon-requirements.txt').read_text()
            for module in found & COLCON_VENV_ONLY:
                assert f'ros-jazzy-{module.replace("_", "-")}==' in colcon, module
            found -= COLCON_VENV_ONLY
        dists = {m: _distributions_of(m) for m in sorted(found)}
        unpinned = {m: d for m, d in dists.items() if not set(d) & pins.keys()}
        assert not unpinned, (
            f'src/{pkg}/{part} imports modules of no distribution pinned in {lock}.txt: '
            f'{unpinned} (module: installed distributions); add the requirement to an .in file'
        )
        indirect = {
            m: d
            for m, d in dists.items()
            if not any(n.startswith('ros-') for n in d) and not set(d) & direct
        }
        assert not indirect, f'src/{pkg}/{part} imports {indirect}, pinned in no .in file'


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
            # the project venv's own tools, so the versions are requirements/dev.txt's pins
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
