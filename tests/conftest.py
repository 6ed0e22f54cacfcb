"""
Shared pytest setup: ROS 2 stays on loopback and each test gets a ROS domain of its own.

rclpy is imported lazily, inside the fixtures, so the tests of the ROS-free core never load it.
"""

from __future__ import annotations

from collections.abc import Iterator
import os
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from hyst_node_common.dds_env import BEYOND_PROFILE, dds_env

if TYPE_CHECKING:
    from rclpy.context import Context

REPO_ROOT = Path(__file__).resolve().parent.parent
LOOPBACK_PROFILE = REPO_ROOT / 'config' / 'fastdds_loopback.xml'

# Before any test module can import rclpy: Fast DDS on the project's loopback-only profile and
# discovery limited to this host (scripts/env.sh sets the same; this covers a bare `pytest`).
os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', str(LOOPBACK_PROFILE))
os.environ.setdefault(
    'FASTDDS_DEFAULT_PROFILES_FILE', os.environ['FASTRTPS_DEFAULT_PROFILES_FILE']
)
os.environ.update(dds_env(Path(os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'])))
for _name in BEYOND_PROFILE:
    os.environ.pop(_name, None)
os.environ.setdefault('MPLBACKEND', 'Agg')

# Domain ids handed to tests: 1..101 (valid for Fast DDS on Linux; 0 is everyone's default),
# never the session's own ROS_DOMAIN_ID, starting just after it and wrapping around. A test
# holds its domain's lock (tests/domain_claims.py: an flock, so a killed session holds none) and
# a domain that another pytest session or a hyst run on this machine holds is skipped: two
# sessions at once (two terminals, a test beside a CI rehearsal) shared domain 94 here.
_DOMAIN_IDS = range(1, 102)


def _session_domain_id() -> int:
    """Return the session's ROS domain: ROS_DOMAIN_ID if set, else one derived from the PID."""
    value = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if value.isdigit():
        return int(value)
    return os.getpid() % 100 + 1


def _domain_id_sequence(session_id: int) -> Iterator[int]:
    """Yield domain ids from ``_DOMAIN_IDS`` forever, skipping ``session_id``."""
    ids = [d for d in _DOMAIN_IDS if d != session_id]
    start = sum(1 for d in ids if d < session_id)
    while True:
        yield from ids[start:]
        yield from ids[:start]
        start = 0


_SESSION_DOMAIN_ID = _session_domain_id()
_next_domain_ids = _domain_id_sequence(_SESSION_DOMAIN_ID)


def pytest_configure(config: pytest.Config) -> None:
    """Refuse to run unless DDS is pinned to an existing (loopback) Fast DDS profile."""
    profile = os.environ['FASTRTPS_DEFAULT_PROFILES_FILE']
    if not Path(profile).is_file():
        raise pytest.UsageError(
            f'FASTRTPS_DEFAULT_PROFILES_FILE={profile!r} is not a file; ROS tests must run on '
            f'the loopback profile {LOOPBACK_PROFILE}'
        )
    if os.environ['RMW_IMPLEMENTATION'] != 'rmw_fastrtps_cpp':
        raise pytest.UsageError(
            'RMW_IMPLEMENTATION must be rmw_fastrtps_cpp: the loopback profile is a Fast DDS one'
        )


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark every test that uses ``ros_context`` with ``ros`` (so ``-m 'not ros'`` skips it)."""
    for item in items:
        if 'ros_context' in getattr(item, 'fixturenames', ()):
            item.add_marker(pytest.mark.ros)


@pytest.fixture
def ros_domain_id(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """
    Yield a ROS domain id that no other test uses at the same time, of this run or another.

    ROS_DOMAIN_ID is set to it for the test's duration, so node processes that the test starts
    inherit it (the lock's descriptor is not inherited: it is released when the test ends).
    """
    from domain_claims import claim_domain, DomainsHeld

    try:
        lock = claim_domain(_next_domain_ids, len(_DOMAIN_IDS))
    except DomainsHeld as exc:
        pytest.fail(str(exc))
    monkeypatch.setenv('ROS_DOMAIN_ID', str(lock.domain_id))
    with lock:
        yield lock.domain_id


@pytest.fixture
def ros_context(ros_domain_id: int) -> Iterator[Context]:
    """Yield an initialised rclpy context on the test's own domain; shut it down afterwards."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)
