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
    from live_support import JsClient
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
# holds its domain's lock (tests/support/domain_claims.py: an flock, so a killed session holds
# none); a domain that another pytest session, an xdist worker or a hyst run on this machine
# holds is skipped.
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


TESTS_DIR = Path(__file__).resolve().parent
# The tiers, one folder each; a test's tier is its folder's unless it carries another tier's
# marker (a test that starts node processes among in-process ones, say).
TIERS = ('unit', 'inprocess', 'processes', 'toolchain')
ROS_FIXTURES = {'ros_context', 'ros_domain_id'}


def _tier(item: pytest.Item) -> str:
    """Return the tier of ``item``: its own tier marker, else the folder it lives in."""
    marked = [m.name for m in item.iter_markers() if m.name in TIERS]
    if marked:
        return marked[0]
    folder = Path(str(item.path)).resolve().relative_to(TESTS_DIR).parts[0]
    if folder not in TIERS:
        raise pytest.UsageError(
            f'{item.nodeid}: a test lives in a tier folder (tests/{{{",".join(TIERS)}}}/)'
        )
    return folder


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """
    Mark every test with its tier, and with ``ros`` when it uses a ROS domain.

    A unit test that asks for a ROS domain is refused: ``-m unit`` must never start DDS.
    """
    for item in items:
        tier = _tier(item)
        item.add_marker(getattr(pytest.mark, tier))
        uses_ros = bool(ROS_FIXTURES & set(getattr(item, 'fixturenames', ())))
        if uses_ros:
            item.add_marker(pytest.mark.ros)
        if tier == 'unit' and uses_ros:
            raise pytest.UsageError(
                f'{item.nodeid} uses a ROS domain but is a unit test: move it to '
                'tests/inprocess/ or mark it with its tier'
            )


@pytest.fixture(scope='module')
def node_modules() -> Path:
    """Return the node_modules of the pinned @foxglove/ws-protocol client (installed once)."""
    from live_support import install_js_client

    return install_js_client()


@pytest.fixture
def js(node_modules: Path, tmp_path: Path) -> JsClient:
    """Return the JavaScript client of the live-view tests, its scripts in ``tmp_path``."""
    from live_support import JsClient

    return JsClient(node_modules, tmp_path)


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
