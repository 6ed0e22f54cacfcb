"""Each test's ROS domain is its own across pytest sessions on one machine (tests/conftest.py)."""

from __future__ import annotations

import os
import subprocess
import sys

from conftest import _lock_domain, claim_domain
import pytest


def test_a_test_holds_the_lock_of_its_domain(ros_domain_id: int) -> None:
    """While a test runs, its domain cannot be claimed by another session."""
    assert _lock_domain(ros_domain_id) is None
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)


def test_a_domain_held_by_another_process_is_skipped() -> None:
    """A domain whose lock another process holds is passed over for the next free one."""
    first, fd = claim_domain(iter([97, 98, 99]), 3)
    os.close(fd)  # free again
    holder = subprocess.Popen(
        [
            sys.executable,
            '-c',
            'import fcntl, os, sys; from conftest import _lock_domain; '
            f'fd = _lock_domain({first}); print(fd is not None, flush=True); sys.stdin.read()',
        ],
        cwd=os.path.dirname(__file__),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == 'True'
        domain_id, fd = claim_domain(iter([first, first + 1]), 2)
        os.close(fd)
        assert domain_id == first + 1
        with pytest.raises(pytest.fail.Exception, match='all held by other tests'):
            claim_domain(iter([first]), 1)
    finally:
        holder.communicate('', timeout=10)
    domain_id, fd = claim_domain(iter([first]), 1)  # released with the process
    os.close(fd)
    assert domain_id == first
