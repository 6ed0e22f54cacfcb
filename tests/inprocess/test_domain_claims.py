"""Each test's ROS domain is its own across pytest sessions and hyst runs on one machine."""

from __future__ import annotations

import os
import subprocess
import sys

from domain_claims import claim_domain, DomainsHeld, TEST_NAMESPACE
import pytest

from hyst_lab.ros.domain_lock import SHARED_LOCK_DIR, try_lock

HOLD = (
    'import sys; from hyst_lab.ros.domain_lock import SHARED_LOCK_DIR, try_lock; '
    'lock = try_lock(int(sys.argv[1]), SHARED_LOCK_DIR, sys.argv[2]); '
    'print(lock is not None, flush=True); sys.stdin.read()'
)


def hold(domain_id: int, namespace: str) -> subprocess.Popen[str]:
    """Start a process that holds ``domain_id``'s lock of ``namespace`` until its stdin ends."""
    proc = subprocess.Popen(
        [sys.executable, '-c', HOLD, str(domain_id), namespace],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == 'True'
    return proc


def test_a_test_holds_the_lock_of_its_domain(ros_domain_id: int) -> None:
    """While a test runs, its domain cannot be claimed by another test, but its run may lock."""
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)
    assert try_lock(ros_domain_id, SHARED_LOCK_DIR, TEST_NAMESPACE) is None
    run_lock = try_lock(ros_domain_id, SHARED_LOCK_DIR)  # what the test's own hyst run takes
    assert run_lock is not None
    run_lock.release()


@pytest.mark.parametrize('namespace', [TEST_NAMESPACE, '/'], ids=['another test', 'a hyst run'])
def test_a_domain_held_elsewhere_is_passed_over(namespace: str) -> None:
    """A domain another process holds (as a test or as a run) is skipped for the next one."""
    first = claim_domain(iter(range(90, 102)), 12)
    domain_id = first.domain_id
    first.release()
    holder = hold(domain_id, namespace)
    try:
        lock = claim_domain(iter([domain_id, domain_id + 1]), 2)
        assert lock.domain_id == domain_id + 1
        lock.release()
        with pytest.raises(DomainsHeld, match=rf'ROS domains \[{domain_id}\] are all held'):
            claim_domain(iter([domain_id]), 1)
    finally:
        holder.communicate('', timeout=10)
    lock = claim_domain(iter([domain_id]), 1)  # released with the process
    assert lock.domain_id == domain_id
    lock.release()
