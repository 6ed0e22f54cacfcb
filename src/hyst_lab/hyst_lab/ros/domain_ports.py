"""
Which DDS participants of a ROS domain live on this host, read from the kernel's socket table.

Every RTPS participant binds the well-known metatraffic unicast port of its domain and participant
id (RTPS 2.2 section 9.6.1.1: ``PB + DG * domain + d1 + PG * participant_id``, with ``PB = 7400``,
``DG = 250``, ``d1 = 10``, ``PG = 2``), and the user unicast port right above it (``d3 = 11``), as
long as it lives. So whether a domain has participants on this host (in this network namespace) is
known at once, without waiting for discovery: ``hyst run`` takes a domain where none is bound as
free, and on a domain that has some it waits until discovery has shown the nodes of every one of
them. ROS-free (Linux ``/proc/net/udp`` and ``udp6``); elsewhere the count is unknown (None).
"""

from __future__ import annotations

from pathlib import Path

PORT_BASE = 7400
DOMAIN_GAIN = 250
PARTICIPANT_GAIN = 2
METATRAFFIC_UNICAST_OFFSET = 10
USER_UNICAST_OFFSET = 11
MAX_PARTICIPANTS = 120  # participant ids 0..119 (the range Fast DDS allocates from)
MAX_PORT = 65535
SOCKET_TABLES = ('udp', 'udp6')


def metatraffic_port(domain_id: int, participant_id: int) -> int:
    """Return the metatraffic unicast port of ``participant_id`` on ``domain_id``."""
    return (
        PORT_BASE
        + DOMAIN_GAIN * domain_id
        + METATRAFFIC_UNICAST_OFFSET
        + PARTICIPANT_GAIN * participant_id
    )


def user_port(domain_id: int, participant_id: int) -> int:
    """Return the user-traffic unicast port of ``participant_id`` on ``domain_id``."""
    return (
        metatraffic_port(domain_id, participant_id)
        - METATRAFFIC_UNICAST_OFFSET
        + (USER_UNICAST_OFFSET)
    )


def bound_udp_ports(proc_net: Path = Path('/proc/net')) -> set[int] | None:
    """
    Return the local ports of every UDP socket of this network namespace (None: unreadable).

    The tables list one socket per line after a header; the second column is
    ``<hex address>:<hex port>``.
    """
    ports: set[int] = set()
    read_any = False
    for table in SOCKET_TABLES:
        try:
            lines = (proc_net / table).read_text().splitlines()[1:]
        except OSError:
            continue
        read_any = True
        for line in lines:
            columns = line.split()
            if len(columns) > 1 and ':' in columns[1]:
                try:
                    ports.add(int(columns[1].rsplit(':', 1)[1], 16))
                except ValueError:
                    continue
    return ports if read_any else None


def participant_ids(domain_id: int, ports: set[int] | None = None) -> list[int] | None:
    """
    Return the ids of the participants of ``domain_id`` bound on this host (None: unknown).

    A participant is a bound pair of its metatraffic and user unicast ports: for the higher
    domains the ports reach into the kernel's ephemeral range, where one socket alone may be
    anyone's.

    :param ports: the bound UDP ports (default: read now with :func:`bound_udp_ports`).
    """
    bound = bound_udp_ports() if ports is None else ports
    if bound is None:
        return None
    return [
        participant
        for participant in range(MAX_PARTICIPANTS)
        if user_port(domain_id, participant) <= MAX_PORT
        and metatraffic_port(domain_id, participant) in bound
        and user_port(domain_id, participant) in bound
    ]
