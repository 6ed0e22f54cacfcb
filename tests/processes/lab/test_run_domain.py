"""
``hyst run`` picks a free ROS domain and refuses one that is in use by another run.

A domain is in use if another run on this machine holds its lock (:mod:`hyst_lab.ros.domain_lock`)
or if its graph already has a plant, controller or recorder. Every test locks in a folder of
its own (HYST_LOCK_DIR), so that it never meets a real run's locks.
"""

from __future__ import annotations

from collections.abc import Mapping
import os
from pathlib import Path
import re
import subprocess
import sys
import time

import pytest

REPO = Path(__file__).resolve().parents[3]
RUN_TIMEOUT_S = 150.0  # a run of 0.5 s takes about 8 s; today's hang fails after about 70 s
REFUSED_WITHIN_S = 10.0


@pytest.fixture(autouse=True)
def lock_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Point the domain locks of this process and of the runs it starts at a tmp folder."""
    path = tmp_path / 'locks'
    monkeypatch.setenv('HYST_LOCK_DIR', str(path))
    return path


def _start_run(out: Path, env: Mapping[str, str], *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, '-m', 'hyst_lab.cli', 'run', '--method', 'cf', '--t-end', '0.5']
        + ['--out', str(out), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        env=dict(env),
        cwd=REPO,
    )


def _finish(procs: list[subprocess.Popen[str]]) -> list[tuple[int, float, str]]:
    """
    Wait for every process; return (exit code, seconds since the call, stderr) of each.

    Kills all of them if one is still running after RUN_TIMEOUT_S.
    """
    started = time.monotonic()
    exited: dict[int, float] = {}
    try:
        while len(exited) < len(procs):
            for i, proc in enumerate(procs):
                if i not in exited and proc.poll() is not None:
                    exited[i] = time.monotonic() - started
            if time.monotonic() - started > RUN_TIMEOUT_S:
                raise AssertionError(f'runs still going after {RUN_TIMEOUT_S} s: two hangs?')
            time.sleep(0.05)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
    return [
        (int(proc.returncode), exited.get(i, -1.0), proc.communicate()[1])
        for i, proc in enumerate(procs)
    ]


def test_two_runs_given_the_same_domain_at_once_one_is_refused_at_once(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """Both lock the domain before they look at it: one runs, the other is refused at once."""
    procs = [
        _start_run(tmp_path / f'run{i}', os.environ, '--domain', str(ros_domain_id))
        for i in (0, 1)
    ]
    results = _finish(procs)
    codes = sorted(code for code, _, _ in results)
    assert codes == [0, 2], results
    winner = next(i for i, (code, _, _) in enumerate(results) if code == 0)
    _, refused_after_s, refused_err = results[1 - winner]
    assert (
        f'ROS domain {ros_domain_id} is in use by another hyst run on this machine '
        f'(PID {procs[winner].pid}: ' in refused_err
    ), refused_err
    assert refused_after_s < REFUSED_WITHIN_S, results
    assert f'(ROS domain {ros_domain_id})' in results[winner][2]
    assert not (tmp_path / f'run{1 - winner}' / 'command_filter').exists()  # nothing started


@pytest.mark.parametrize('start', ['unset', 'same start'])
def test_two_runs_without_a_domain_at_once_take_two_domains(
    start: str, ros_domain_id: int, tmp_path: Path
) -> None:
    """
    Both complete, each on a domain of its own.

    'unset': no ROS_DOMAIN_ID (the search starts from the PID). 'same start': ROS_DOMAIN_ID
    as env.sh defaults it (HYST_DOMAIN_DEFAULTED=1), the same for both, so that both searches
    start at the same domain, and only the locks keep them apart.
    """
    env = {
        k: v for k, v in os.environ.items() if k not in ('ROS_DOMAIN_ID', 'HYST_DOMAIN_DEFAULTED')
    }
    if start == 'same start':
        env.update(ROS_DOMAIN_ID=str(ros_domain_id), HYST_DOMAIN_DEFAULTED='1')
    results = _finish([_start_run(tmp_path / f'run{i}', env) for i in (0, 1)])
    assert [code for code, _, _ in results] == [0, 0], results
    domains = set()
    for _, _, err in results:
        found = re.findall(r'\(ROS domain (\d+)\)', err)
        assert len(found) == 1, err
        domains.add(int(found[0]))
    assert len(domains) == 2, results


def test_domain_with_a_plant_of_another_run_is_refused(
    ros_context: object, ros_domain_id: int, tmp_path: Path
) -> None:
    from rclpy.node import Node

    from hyst_lab.ros.domain_choice import DomainBusyError, open_monitor

    other = Node('plant', namespace='/other_run', context=ros_context)
    try:
        with pytest.raises(
            DomainBusyError, match=f'ROS domain {ros_domain_id} already has /other_run/plant'
        ):
            open_monitor(ros_domain_id)
        out = subprocess.run(
            [
                sys.executable,
                '-m',
                'hyst_lab.cli',
                'run',
                '--method',
                'cf',
                '--t-end',
                '0.1',
                '--domain',
                str(ros_domain_id),
                '--out',
                str(tmp_path / 'run'),
            ],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=REPO,
        )
    finally:
        other.destroy_node()
    assert out.returncode == 2, out.stderr
    assert f'ROS domain {ros_domain_id} already has /other_run/plant of another run' in out.stderr
    assert not (tmp_path / 'run').exists()  # nothing was started, no folder left behind


@pytest.mark.parametrize('domain', ['-1', '233', '300'])
def test_a_domain_out_of_range_is_refused_before_anything(tmp_path: Path, domain: str) -> None:
    out = subprocess.run(
        [sys.executable, '-m', 'hyst_lab.cli', 'run', '--t-end', '0.1', '--domain', domain]
        + ['--out', str(tmp_path / 'run')],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().endswith(f'--domain must be in 0..232, got {domain}'), out.stderr
    assert not (tmp_path / 'run').exists()


def test_a_free_domain_is_picked_when_none_is_given(
    ros_domain_id: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from hyst_lab.ros.domain_choice import open_monitor

    first = os.getpid() % 100 + 1  # the domain the search tries first
    context = Context()
    rclpy.init(context=context, domain_id=first)
    squatter = Node('someone_else', context=context)
    monkeypatch.delenv('ROS_DOMAIN_ID')
    try:
        monitor = open_monitor()
        try:
            assert monitor.domain_id != first
            assert monitor.other_nodes(wait_s=0.3) == []
        finally:
            monitor.close()
    finally:
        squatter.destroy_node()
        rclpy.try_shutdown(context=context)


def test_a_defaulted_domain_that_is_busy_is_left_for_a_free_one(
    ros_context: object, ros_domain_id: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """env.sh's own pick (HYST_DOMAIN_DEFAULTED=1) is a starting point, not a demand."""
    from rclpy.node import Node

    from hyst_lab.ros.domain_choice import open_monitor

    squatter = Node('someone_else', context=ros_context)
    monkeypatch.setenv('HYST_DOMAIN_DEFAULTED', '1')
    try:
        monitor = open_monitor()
        try:
            assert monitor.domain_id != ros_domain_id
        finally:
            monitor.close()
    finally:
        squatter.destroy_node()


pytestmark = pytest.mark.ros


HOLDER = """
import sys, time
from hyst_lab.ros.domain_lock import try_lock
lock = try_lock(int(sys.argv[1]))
print('locked' if lock is not None else 'refused', flush=True)
time.sleep(300)
"""


def test_domain_lock_is_held_by_one_process_and_freed_when_it_dies(
    ros_domain_id: int, lock_dir: Path
) -> None:
    from hyst_lab.ros.domain_choice import DomainBusyError, open_monitor
    from hyst_lab.ros.domain_lock import holder, lock_path, try_lock

    proc = subprocess.Popen(
        [sys.executable, '-c', HOLDER, str(ros_domain_id)],
        stdout=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == 'locked'
        assert lock_path(ros_domain_id) == lock_dir / f'domain-{ros_domain_id}.lock'
        assert try_lock(ros_domain_id) is None
        assert holder(ros_domain_id).startswith(f'PID {proc.pid}: ')
        started = time.monotonic()
        with pytest.raises(DomainBusyError) as refused:
            open_monitor(ros_domain_id)
        assert time.monotonic() - started < REFUSED_WITHIN_S  # no discovery wait
        assert str(refused.value) == (
            f'ROS domain {ros_domain_id} is in use by another hyst run on this machine '
            f'({holder(ros_domain_id)}); stop it or choose another domain (--domain N, or unset '
            'ROS_DOMAIN_ID to pick a free one)'
        )
        assert try_lock(ros_domain_id + 1) is not None  # one domain's lock, not all
    finally:
        proc.kill()  # SIGKILL: no cleanup of its own; the kernel drops the flock
        proc.wait(timeout=30)
        if proc.stdout is not None:
            proc.stdout.close()
    lock = try_lock(ros_domain_id)
    assert lock is not None
    with lock:
        assert holder(ros_domain_id).startswith(f'PID {os.getpid()}: ')
        assert try_lock(ros_domain_id) is None  # another open in the same process is refused too
    assert not lock.held
    again = try_lock(ros_domain_id)
    assert again is not None
    again.release()


def test_the_free_domain_search_skips_a_locked_domain_and_locks_its_own(
    ros_domain_id: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    from hyst_lab.ros.domain_choice import open_monitor
    from hyst_lab.ros.domain_lock import try_lock

    taken = try_lock(ros_domain_id)
    assert taken is not None
    monkeypatch.setenv('HYST_DOMAIN_DEFAULTED', '1')  # the search starts at ros_domain_id
    try:
        monitor = open_monitor()
        try:
            assert monitor.domain_id != ros_domain_id
            assert try_lock(monitor.domain_id) is None  # held for the run
        finally:
            monitor.close()
        mine = try_lock(monitor.domain_id)
        assert mine is not None  # released with the monitor
        mine.release()
    finally:
        taken.release()
