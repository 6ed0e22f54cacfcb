"""
Machine-wide claims of the tests' ROS domains, on the locks ``hyst run`` uses (ROS-free).

A test holds the lock of its domain in the namespace ``TEST_NAMESPACE`` of
:mod:`hyst_lab.ros.domain_lock` (``domain-<N>.hyst_pytest.lock`` in the shared lock folder,
whatever ``HYST_LOCK_DIR`` a test sets) for its whole duration. A domain is passed over when
another test, of this pytest session or another one on the machine, holds it, or when a
``hyst run`` holds the domain's own lock. The test's own ``hyst run`` can take the domain's
lock, since the test holds only its namespace one.
"""

from __future__ import annotations

from collections.abc import Iterator

from hyst_lab.ros.domain_lock import DomainLock, SHARED_LOCK_DIR, try_lock

TEST_NAMESPACE = '/hyst_pytest'


class DomainsHeld(RuntimeError):
    """Every domain tried is held by another test or a run."""


def claim_domain(ids: Iterator[int], tries: int) -> DomainLock:
    """
    Return the lock of the first of up to ``tries`` domains from ``ids`` that nobody holds.

    The namespace lock is taken first, so that no other test can be on the domain while its
    run lock is looked at.

    :raises DomainsHeld: if every domain tried is held.
    """
    tried = []
    for _ in range(tries):
        domain_id = next(ids)
        tried.append(domain_id)
        lock = try_lock(domain_id, SHARED_LOCK_DIR, TEST_NAMESPACE)
        if lock is None:
            continue  # another test's
        run_lock = try_lock(domain_id, SHARED_LOCK_DIR)
        if run_lock is None:
            lock.release()  # a hyst run's
            continue
        run_lock.release()
        return lock
    raise DomainsHeld(
        f'ROS domains {tried} are all held by other tests or hyst runs ({SHARED_LOCK_DIR})'
    )
