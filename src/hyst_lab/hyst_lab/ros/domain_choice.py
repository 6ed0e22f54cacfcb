"""
The ROS domain of a run: a free one, or the given one if no other run is on it.

A run holds its domain's machine-wide lock (:mod:`hyst_lab.ros.domain_lock`) from before it
looks at the domain until its nodes have stopped: a domain locked by another run is refused at
once (two runs started together each see no node of the other). A domain is free when no DDS
participant is bound on it on this host (:mod:`hyst_lab.ros.domain_ports`); on a given domain
that has participants, discovery is watched until every one of them has shown its nodes, and a
plant, controller or recorder of another run (outside the lock) is refused.
"""

from __future__ import annotations

from collections.abc import Mapping
import os
from typing import TYPE_CHECKING

from hyst_lab.ros.domain_lock import DomainLock, holder, lock_dir, LOCK_DIR_ENV, try_lock
from hyst_lab.ros.domain_ports import participant_ids
from hyst_node_common.dds_env import BEYOND_PROFILE, dds_env, loopback_profile
from hyst_node_common.topics import normalize_namespace

if TYPE_CHECKING:
    from hyst_lab.ros.monitor import RunMonitor

DOMAIN_IDS = range(1, 102)  # searched for a free domain; 0 is everyone's default
MAX_DOMAIN_ID = 232  # the largest domain id Fast DDS accepts on Linux
FREE_DOMAIN_TRIES = 20
DISCOVERY_TIMEOUT_S = 20.0  # the longest wait for the nodes of a domain's participants


class DomainBusyError(RuntimeError):
    """
    The run's ROS domain is in use by another run (or no free domain was found).

    In use: locked by another run on this machine, or with nodes of another run.
    """


def ros_environment(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Return an environment that keeps DDS on loopback, with a ROS domain of its own."""
    env = dds_env(loopback_profile(), base=os.environ if base is None else base)
    if not env.get('ROS_DOMAIN_ID'):
        env['ROS_DOMAIN_ID'] = str(os.getpid() % 100 + 1)
    return env


def _lock(domain: int, namespace: str = '/') -> DomainLock | None:
    """Take the lock of ``domain`` (one arm's, in a namespace) without waiting (None: taken)."""
    try:
        return try_lock(domain, namespace=namespace)
    except OSError as exc:
        raise DomainBusyError(
            f'cannot lock ROS domain {domain} in {lock_dir()} ({exc}); set {LOCK_DIR_ENV} to a '
            'folder that every run of this machine can write'
        ) from None


def _locked_message(domain: int, namespace: str = '/') -> str:
    where = f'ROS domain {domain}' + (f' namespace {namespace}' if namespace != '/' else '')
    return (
        f'{where} is in use by another hyst run on this machine '
        f'({holder(domain, namespace=namespace)}); stop it or choose another domain (--domain '
        'N, or unset ROS_DOMAIN_ID to pick a free one)'
    )


def open_monitor(domain_id: int | None = None, namespace: str = '/') -> RunMonitor:
    """
    Return hyst's monitor node on the run's domain, holding the domain's lock until it closes.

    The domain is ``domain_id``, else ROS_DOMAIN_ID if set, else the first free domain (not locked,
    no DDS participant bound on this host) from one derived from the PID. A ROS_DOMAIN_ID that a
    shell set up only as a default (``HYST_DOMAIN_DEFAULTED=1`` beside it) is where the search for
    a free one starts. The lock is taken before the domain is looked at, so that two runs started
    together never take the same domain.

    With a ``namespace`` other than ``/``, the run is one arm of several on a given domain:
    the lock and the check for a plant, controller or recorder of another run are those of
    that namespace only (two arms in two namespaces share a domain).

    :raises DomainBusyError: if the given domain is locked by another run (at once) or has a
        plant, controller or recorder, or no free domain was found.
    """
    namespace = normalize_namespace(namespace)
    env = ros_environment()
    for key in BEYOND_PROFILE:  # hyst's own node stays on loopback too
        os.environ.pop(key, None)
    for key in (
        'FASTRTPS_DEFAULT_PROFILES_FILE',
        'FASTDDS_DEFAULT_PROFILES_FILE',
        'ROS_AUTOMATIC_DISCOVERY_RANGE',
        'RMW_IMPLEMENTATION',
    ):
        os.environ[key] = env[key]
    given = os.environ.get('ROS_DOMAIN_ID', '').strip() if domain_id is None else str(domain_id)
    first = os.getpid() % (len(DOMAIN_IDS) - 1) + 1
    if domain_id is None and os.environ.get('HYST_DOMAIN_DEFAULTED') == '1':
        first = int(given) if given.isdigit() and int(given) in DOMAIN_IDS else first
        given = ''
    if given:
        if not given.isdigit() or int(given) > MAX_DOMAIN_ID:
            raise DomainBusyError(f'ROS domain {given!r} is not an integer in 0..{MAX_DOMAIN_ID}')
        lock = _lock(int(given), namespace)
        if lock is None:
            raise DomainBusyError(_locked_message(int(given), namespace))
        from hyst_lab.ros.monitor import RUN_NODE_NAMES

        monitor = _monitor(int(given), lock)
        try:
            others = _domain_nodes(monitor)
        except BaseException:
            monitor.close()
            raise
        busy = [
            n
            for n in others
            if n.rsplit('/', 1)[-1] in RUN_NODE_NAMES
            and (namespace == '/' or (n.rsplit('/', 1)[0] or '/') == namespace)
        ]
        if busy:
            monitor.close()
            raise DomainBusyError(
                f'ROS domain {given} already has {", ".join(busy)} of another run; stop it or '
                'choose another domain (--domain N, or unset ROS_DOMAIN_ID to pick a free one)'
            )
        return monitor
    tried: list[int] = []
    locked: list[int] = []
    for domain in [d for d in DOMAIN_IDS if d >= first] + [d for d in DOMAIN_IDS if d < first]:
        if len(tried) == FREE_DOMAIN_TRIES:
            break
        lock = _lock(domain, namespace)
        if lock is None:  # another run's: skipped at once, not counted as a try
            locked.append(domain)
            continue
        tried.append(domain)
        if participant_ids(domain):  # someone's participants on this host: not free
            lock.release()
            continue
        monitor = _monitor(domain, lock)
        try:
            found = _domain_nodes(monitor)
        except BaseException:
            monitor.close()
            raise
        if not found:
            return monitor
        monitor.close()
    if not tried:
        raise DomainBusyError(
            f'no free ROS domain: every one of {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} is in '
            'use by another hyst run on this machine; pass --domain'
        )
    also = (
        f' and {len(locked)} more are in use by other hyst runs on this machine' if locked else ''
    )
    raise DomainBusyError(
        f'no free ROS domain: every one of {tried} has nodes or DDS participants{also}; pass '
        '--domain'
    )


def _domain_nodes(monitor: RunMonitor) -> list[str]:
    """
    Return the other nodes of the monitor's domain, once discovery has shown every one of them.

    The host's participants on the domain are counted from its sockets (:mod:`.domain_ports`),
    so the wait lasts as long as discovery needs and no longer: on a domain where only the
    monitor is bound it returns at once. Where the sockets cannot be read, the domain is
    watched for DISCOVERY_S.

    :raises DomainBusyError: if participants stay without known nodes for DISCOVERY_TIMEOUT_S.
    """
    from hyst_lab.ros.monitor import DISCOVERY_S

    domain = monitor.domain_id

    def bound() -> int:
        return len(participant_ids(domain) or ())

    if participant_ids(domain) is None:
        return monitor.other_nodes(DISCOVERY_S, stop_at=None)
    nodes = monitor.domain_nodes(bound, DISCOVERY_TIMEOUT_S)
    if nodes is None:
        count = bound() - 1
        raise DomainBusyError(
            f'ROS domain {domain} has {count} other DDS participant(s) on this host whose nodes '
            f'discovery did not show within {DISCOVERY_TIMEOUT_S:g} s; stop them or choose '
            'another domain (--domain N, or unset ROS_DOMAIN_ID to pick a free one)'
        )
    return nodes


def _monitor(domain: int, lock: DomainLock) -> RunMonitor:
    """Start the monitor on ``domain``; it releases ``lock`` when it closes (or fails to start)."""
    from hyst_lab.ros.monitor import RunMonitor

    try:
        return RunMonitor(domain, lock)
    except BaseException:
        lock.release()
        raise
