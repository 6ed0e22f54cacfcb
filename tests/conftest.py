"""
Shared pytest setup: ROS 2 stays on loopback and each test gets a ROS domain of its own.

rclpy is imported lazily, inside the fixtures, so the tests of the ROS-free core never load it.
"""

from __future__ import annotations

from collections.abc import Iterator
import fcntl
import os
from pathlib import Path
import tempfile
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
# holds a lock file of its domain (an flock, so a killed session leaves none held) and a domain
# whose lock another pytest session on this machine holds is skipped: two sessions at once
# (two terminals, a test beside a CI rehearsal) once shared domain 94 here, and one test's
# plant at rest was seen by the other's observer as the arm's state.
_DOMAIN_IDS = range(1, 102)
_DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / 'hyst-ros-domains'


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


def _lock_domain(domain_id: int) -> int | None:
    """Return an open descriptor holding ``domain_id``'s lock, or None if another holds it."""
    _DOMAIN_LOCK_DIR.mkdir(mode=0o777, exist_ok=True)
    fd = os.open(_DOMAIN_LOCK_DIR / f'{domain_id}.lock', os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def claim_domain(ids: Iterator[int], tries: int) -> tuple[int, int]:
    """
    Return the first of up to ``tries`` domains from ``ids`` whose lock is free, and its lock.

    The lock is an open descriptor; closing it frees the domain.
    """
    for _ in range(tries):
        domain_id = next(ids)
        fd = _lock_domain(domain_id)
        if fd is not None:
            return domain_id, fd
    pytest.fail(f'{tries} ROS domains tried, all held by other tests ({_DOMAIN_LOCK_DIR})')


@pytest.fixture
def ros_domain_id(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """
    Yield a ROS domain id that no other test uses at the same time, of this run or another.

    ROS_DOMAIN_ID is set to it for the test's duration, so node processes that the test starts
    inherit it (the lock's descriptor is not inherited: it is released when the test ends).
    """
    domain_id, fd = claim_domain(_next_domain_ids, len(_DOMAIN_IDS))
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    try:
        yield domain_id
    finally:
        os.close(fd)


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
