"""
A Jazzy user's workspace: colcon builds, tests and installs the four packages, and they run.

In the colcon venv of ``scripts/colcon_venv.sh`` (colcon, its ROS extensions and the ament
linters from PyPI, with the ROS 2 Jazzy wheels of requirements.txt; no ROS installation), a
workspace of this repository is built with ``colcon build`` and ``colcon build
--symlink-install``, tested with ``colcon test``, and the installed ``plant`` and
``controller`` executables run a few lockstep steps with the installed default parameter
file, in a sourced workspace and (copy install) with only PYTHONPATH pointing into it.

Skipped with the reason where the colcon venv cannot be made (no CPython 3.11, no PyPI). The
first run creates ``ros2_ws/.venv-colcon/`` (about 30 s with a warm pip cache); then the module
takes about 30 s. Every process has DDS on loopback and the test's own ROS domain.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
import importlib.util
import os
from pathlib import Path
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from hyst_node_common.dds_env import dds_env

REPO_ROOT = Path(__file__).resolve().parents[2]
COLCON_VENV_SCRIPT = REPO_ROOT / 'scripts' / 'colcon_venv.sh'
LOOPBACK_PROFILE = REPO_ROOT / 'config' / 'fastdds_loopback.xml'
PACKAGES = ('hyst_node_common', 'hyst_sim', 'adaptive_ctrl', 'hyst_lab')
EXECUTABLES = {
    'hyst_sim': ('plant',),
    'adaptive_ctrl': ('controller',),
    'hyst_lab': ('hyst', 'recorder'),
}
LINT_TESTS = {'test_flake8', 'test_pep257'}
LOCKSTEP_STEPS = 200
VENV_TIMEOUT_S = 1200.0
BUILD_TIMEOUT_S = 300.0
NODE_TIMEOUT_S = 90.0

# The first run creates the colcon venv inside the first test's fixtures: more than the
# default 300 s per test may be needed. The mark exists only with pytest-timeout (in the
# project's requirements; without it the mark would be unknown under --strict-markers).
pytestmark = (
    [pytest.mark.timeout(VENV_TIMEOUT_S + 600)]
    if importlib.util.find_spec('pytest_timeout') is not None
    else []
)


@dataclass(frozen=True)
class Install:
    """One colcon build of the workspace: its mode and folders."""

    mode: str  # 'copy' (colcon build) or 'symlink' (colcon build --symlink-install)
    workspace: Path
    build: Path
    install: Path
    output: str


def base_env(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """
    Return a clean environment for colcon and the installed nodes.

    Nothing of the project venv (PATH, VIRTUAL_ENV, PYTHONPATH, and the LD_LIBRARY_PATH the ROS
    wheels set up for it) leaks in; DDS stays on loopback.
    """
    env = {
        'HOME': os.environ.get('HOME', '/root'),
        'PATH': '/usr/local/bin:/usr/bin:/bin',
        'LANG': 'C.UTF-8',
        'PYTHONUNBUFFERED': '1',
        'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
    }
    env.update(extra or {})
    return dds_env(LOOPBACK_PROFILE, base=env)


@pytest.fixture(scope='module')
def colcon_venv() -> Path:
    """Return the colcon venv made (or reused) by scripts/colcon_venv.sh; skip if it fails."""
    # The interpreter the project venv was made from (CPython 3.11), not whatever is on PATH.
    base_python = (
        Path(sys.base_prefix) / 'bin' / f'python{sys.version_info[0]}.{sys.version_info[1]}'
    )
    extra = {'PYTHON': str(base_python)} if base_python.is_file() else {}
    try:
        proc = subprocess.run(
            ['bash', str(COLCON_VENV_SCRIPT)],
            cwd=REPO_ROOT,
            env=base_env(extra),
            capture_output=True,
            text=True,
            timeout=VENV_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        pytest.skip(f'colcon cannot be installed: {COLCON_VENV_SCRIPT.name} took too long')
    if proc.returncode != 0:
        tail = '\n'.join(proc.stderr.strip().splitlines()[-8:])
        pytest.skip(f'colcon cannot be installed here ({COLCON_VENV_SCRIPT.name}):\n{tail}')
    venv = Path(proc.stdout.strip().splitlines()[-1])
    assert (venv / 'bin' / 'colcon').is_file(), proc.stdout + proc.stderr
    return venv


@pytest.fixture(scope='module')
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Return a fresh colcon workspace like ros2_ws/: src and config link to the repository."""
    ws = tmp_path_factory.mktemp('colcon_ws')
    (ws / 'src').symlink_to(REPO_ROOT / 'src')
    # setup.py's data files '../../config/...' resolve from <ws>/build/<pkg> (symlink install)
    (ws / 'config').symlink_to(REPO_ROOT / 'config')
    return ws


def colcon(venv: Path, ws: Path, args: Sequence[str]) -> subprocess.CompletedProcess[str]:
    """Run ``colcon <args>`` in ``ws`` with the clean environment; return the result."""
    return subprocess.run(
        [str(venv / 'bin' / 'colcon'), '--log-base', str(ws / 'log'), *args],
        cwd=ws,
        env=base_env({'COLCON_HOME': str(ws / 'colcon-home')}),
        capture_output=True,
        text=True,
        timeout=BUILD_TIMEOUT_S,
    )


def build(venv: Path, ws: Path, mode: str) -> Install:
    """Build the workspace into ``build-<mode>/`` and ``install-<mode>/``."""
    install = Install(mode, ws, ws / f'build-{mode}', ws / f'install-{mode}', '')
    args = ['build', '--build-base', str(install.build), '--install-base', str(install.install)]
    if mode == 'symlink':
        args.append('--symlink-install')
    proc = colcon(venv, ws, args)
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, f'colcon {" ".join(args)} failed:\n{output[-6000:]}'
    return Install(install.mode, ws, install.build, install.install, output)


@pytest.fixture(scope='module')
def installs(colcon_venv: Path, workspace: Path) -> dict[str, Install]:
    """Return both builds of the workspace: 'copy' and 'symlink'."""
    return {mode: build(colcon_venv, workspace, mode) for mode in ('copy', 'symlink')}


def in_install(install: Install, sourced: bool, argv: Sequence[str]) -> list[str]:
    """
    Return a command line that runs ``argv`` with the install's environment.

    ``sourced``: after ``source <install>/setup.bash`` (what ``ros2 run`` users do); else with
    only PYTHONPATH set to the packages' site-packages (an unsourced copy install).
    """
    if sourced:
        return ['bash', '-c', 'source "$0/setup.bash" && exec "$@"', str(install.install), *argv]
    site = sorted(str(p) for p in install.install.glob('*/lib/python3.11/site-packages'))
    assert len(site) == len(PACKAGES), site
    return ['env', f'PYTHONPATH={os.pathsep.join(site)}', *argv]


RUN_CASES = [('copy', True), ('copy', False), ('symlink', True)]
RUN_IDS = ['copy-sourced', 'copy-unsourced', 'symlink-sourced']


@pytest.mark.parametrize('mode', ['copy', 'symlink'])
def test_colcon_build(installs: dict[str, Install], mode: str) -> None:
    install = installs[mode]
    for pkg in PACKAGES:
        assert f'Finished <<< {pkg}' in install.output, install.output
    # no setuptools warning either (e.g. 'Unknown distribution option', deprecated options)
    assert '--- stderr:' not in install.output, install.output
    for pkg, names in EXECUTABLES.items():
        for name in names:
            exe = install.install / pkg / 'lib' / pkg / name
            assert exe.is_file() and os.access(exe, os.X_OK), exe
    for pkg in PACKAGES:
        assert (install.install / pkg / 'share' / pkg / 'package.xml').exists()
        marker = install.install / pkg / 'share' / 'ament_index' / 'resource_index' / 'packages'
        assert (marker / pkg).exists()
    config = install.install / 'hyst_node_common' / 'share' / 'hyst_node_common' / 'config'
    paper = config / 'paper.yaml'
    assert paper.is_file() and (config / 'fastdds_loopback.xml').is_file()
    assert paper.read_bytes() == (REPO_ROOT / 'config' / 'paper.yaml').read_bytes()
    layout = install.install / 'hyst_lab' / 'share' / 'hyst_lab' / 'foxglove' / 'hyst_layout.json'
    assert layout.is_file(), 'the Foxglove layout is not installed'
    # --symlink-install links the data files (and, through the build folder, the modules)
    # to the sources, so that an edit needs no rebuild; a copy install copies them.
    assert paper.is_symlink() == (mode == 'symlink')
    assert paper.resolve() == (
        (REPO_ROOT / 'config' / 'paper.yaml').resolve() if mode == 'symlink' else paper
    )


@pytest.mark.parametrize(('mode', 'sourced'), RUN_CASES, ids=RUN_IDS)
def test_installed_default_param_file(
    colcon_venv: Path, installs: dict[str, Install], mode: str, sourced: bool
) -> None:
    install = installs[mode]
    code = (
        'from pathlib import Path; import hyst_sim;'
        ' from hyst_node_common.param_file import default_param_file;'
        ' print(Path(hyst_sim.__file__).resolve()); print(default_param_file())'
    )
    proc = subprocess.run(
        in_install(install, sourced, [str(colcon_venv / 'bin' / 'python'), '-c', code]),
        env=base_env(),
        capture_output=True,
        text=True,
        timeout=NODE_TIMEOUT_S,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    module, found = (Path(line) for line in proc.stdout.strip().splitlines()[-2:])
    # the installed package: a copy in the install, or (symlink install) the source itself
    package_root = REPO_ROOT / 'src' if mode == 'symlink' else install.install
    assert module.is_relative_to(package_root.resolve()), module
    # the nodes' defaults: the installed paper.yaml, found with and without the ament index
    expected = install.install / 'hyst_node_common' / 'share' / 'hyst_node_common' / 'config'
    assert found == expected / 'paper.yaml'


class Node:
    """An installed node executable started in the install's environment, output to a file."""

    def __init__(self, argv: list[str], env: dict[str, str], log: Path) -> None:
        """Start the process."""
        self.log = log
        self._out = log.open('wb')
        self.popen = subprocess.Popen(
            argv, env=env, stdin=subprocess.DEVNULL, stdout=self._out, stderr=subprocess.STDOUT
        )

    def text(self) -> str:
        """Return the output so far."""
        self._out.flush()
        return self.log.read_text(errors='replace')

    def stop(self) -> None:
        """Kill the process (this one, by pid) if it still runs; close the log."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGKILL)
            self.popen.wait(timeout=10)
        self._out.close()


@pytest.fixture
def nodes() -> Iterator[list[Node]]:
    """Collect the nodes a test starts; kill those still running at teardown."""
    started: list[Node] = []
    yield started
    for node in started:
        node.stop()


@pytest.mark.ros
@pytest.mark.parametrize(('mode', 'sourced'), RUN_CASES, ids=RUN_IDS)
def test_installed_plant_and_controller_lockstep(
    installs: dict[str, Install],
    nodes: list[Node],
    ros_domain_id: int,
    tmp_path: Path,
    mode: str,
    sourced: bool,
) -> None:
    install = installs[mode]
    env = base_env({'ROS_DOMAIN_ID': str(ros_domain_id)})
    lib = install.install
    controller = Node(
        in_install(
            install,
            sourced,
            [
                str(lib / 'adaptive_ctrl' / 'lib' / 'adaptive_ctrl' / 'controller'),
                '--ros-args',
                '-p',
                'use_sim_time:=true',
                '-p',
                'time_source:=lockstep',
            ],
        ),
        env,
        tmp_path / 'controller.log',
    )
    nodes.append(controller)
    plant = Node(
        in_install(
            install,
            sourced,
            [
                str(lib / 'hyst_sim' / 'lib' / 'hyst_sim' / 'plant'),
                '--ros-args',
                '-p',
                f'stop_after_steps:={LOCKSTEP_STEPS}',
                '-p',
                'wait_for_subscribers:=1',
            ],
        ),
        env,
        tmp_path / 'plant.log',
    )
    nodes.append(plant)
    # In lockstep each step waits for the controller's command: the plant finishing its steps
    # shows that the installed controller answered every state.
    try:
        plant_rc = plant.popen.wait(timeout=NODE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        pytest.fail(
            f'the plant did not finish {LOCKSTEP_STEPS} steps in {NODE_TIMEOUT_S} s\n'
            f'--- plant ---\n{plant.text()}\n--- controller ---\n{controller.text()}'
        )
    assert plant_rc == 0, plant.text() + controller.text()
    assert f'run complete after {LOCKSTEP_STEPS} steps' in plant.text(), plant.text()
    assert controller.popen.poll() is None, 'the controller exited early\n' + controller.text()
    controller.popen.send_signal(signal.SIGINT)
    assert controller.popen.wait(timeout=NODE_TIMEOUT_S) == 0, controller.text()
    for node in (plant, controller):
        assert 'Traceback' not in node.text(), node.text()


def test_colcon_test_runs_every_package(colcon_venv: Path, installs: dict[str, Install]) -> None:
    install = installs['copy']
    proc = colcon(
        colcon_venv,
        install.workspace,
        ['test', '--build-base', str(install.build), '--install-base', str(install.install)],
    )
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr
    for pkg in PACKAGES:
        assert f'Finished <<< {pkg}' in proc.stdout, proc.stdout[-6000:] + proc.stderr
        results = install.build / pkg / 'pytest.xml'
        assert results.is_file(), f'colcon test wrote no results for {pkg}'
        cases = {
            case.get('name', ''): case for case in ET.parse(results).getroot().iter('testcase')
        }
        # The ament linters the package.xml declares run (they are installed in the venv).
        assert LINT_TESTS <= cases.keys(), (pkg, sorted(cases))
        for name in LINT_TESTS:
            assert cases[name].find('skipped') is None, f'{pkg}: {name} was skipped'
        # Every test passes, the ament linters included, and the package has tests of its own.
        own = {name: case for name, case in cases.items() if name not in LINT_TESTS}
        assert own, f'{pkg}: colcon test ran no test of its own'
        for name, case in cases.items():
            problems = [case.find(tag) for tag in ('failure', 'error', 'skipped')]
            details = [p.get('message', '') for p in problems if p is not None]
            assert not details, f'{pkg}: {name}: {details}'
