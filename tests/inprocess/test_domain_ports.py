"""
The host's participants of a ROS domain, counted from its UDP sockets.

``hyst run``'s domain check waits for discovery exactly as long as those participants need.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
import socket

import pytest

from hyst_lab.ros.domain_ports import (
    bound_udp_ports,
    metatraffic_port,
    participant_ids,
    user_port,
)

HEADER = '  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid\n'


def _table(*ports: int) -> str:
    rows = [
        f'  {i}: 0100007F:{port:04X} 00000000:0000 07 00000000:00000000 00:00000000 00000000  0'
        for i, port in enumerate(ports)
    ]
    return HEADER + '\n'.join(rows) + '\n'


def test_the_well_known_ports_of_rtps() -> None:
    # RTPS 2.2 9.6.1.1: 7400 + 250 d + 10 + 2 p (metatraffic), + 11 + 2 p (user traffic).
    assert metatraffic_port(0, 0) == 7410
    assert user_port(0, 0) == 7411
    assert metatraffic_port(42, 3) == 7400 + 250 * 42 + 10 + 6 == 17916
    assert user_port(42, 3) == 17917


def test_participants_are_read_from_the_socket_tables(tmp_path: Path) -> None:
    (tmp_path / 'udp').write_text(_table(17910, 17911, 17916, 17917, 17912, 53))
    (tmp_path / 'udp6').write_text(_table(17914, 17915))
    ports = bound_udp_ports(tmp_path)
    assert ports == {17910, 17911, 17916, 17917, 17912, 53, 17914, 17915}
    # Participant 1 has its metatraffic port alone (17912, no 17913): not a participant.
    assert participant_ids(42, ports) == [0, 2, 3]
    assert participant_ids(43, ports) == []


def test_unreadable_tables_leave_the_count_unknown(tmp_path: Path) -> None:
    assert bound_udp_ports(tmp_path / 'absent') is None
    (tmp_path / 'udp').write_text(HEADER + '  0: garbage\n  1: 0100007F:zz 0\n')
    assert bound_udp_ports(tmp_path) == set()


@pytest.fixture
def fake_participant(ros_domain_id: int) -> Iterator[int]:
    """Bind the two ports of participant 7 on the test's domain, as a silent participant would."""
    sockets = []
    try:
        for port in (metatraffic_port(ros_domain_id, 7), user_port(ros_domain_id, 7)):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(('127.0.0.1', port))
            sockets.append(sock)
        yield 7
    finally:
        for sock in sockets:
            sock.close()


def test_a_bound_pair_of_ports_is_a_participant(ros_domain_id: int, fake_participant: int) -> None:
    assert fake_participant in (participant_ids(ros_domain_id) or [])
    assert fake_participant not in (participant_ids(ros_domain_id + 1) or [])


pytestmark = pytest.mark.ros


def test_a_participant_whose_nodes_never_show_is_refused_after_the_wait(
    ros_domain_id: int, fake_participant: int, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from hyst_lab.ros import domain_choice

    monkeypatch.setenv('HYST_LOCK_DIR', str(tmp_path / 'locks'))
    monkeypatch.setattr(domain_choice, 'DISCOVERY_TIMEOUT_S', 0.5)
    with pytest.raises(domain_choice.DomainBusyError) as refused:
        domain_choice.open_monitor(ros_domain_id)
    assert str(refused.value).startswith(
        f'ROS domain {ros_domain_id} has 1 other DDS participant(s) on this host whose nodes '
        'discovery did not show within 0.5 s'
    )


def test_the_free_domain_search_passes_over_a_domain_with_participants(
    ros_domain_id: int, fake_participant: int, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from hyst_lab.ros import domain_choice

    monkeypatch.setenv('HYST_LOCK_DIR', str(tmp_path / 'locks'))
    monkeypatch.setenv('HYST_DOMAIN_DEFAULTED', '1')  # the search starts at ros_domain_id
    monitor = domain_choice.open_monitor()
    try:
        assert monitor.domain_id != ros_domain_id
    finally:
        monitor.close()


def test_a_free_domain_is_taken_without_a_discovery_wait(
    ros_domain_id: int, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from hyst_lab.ros import domain_choice
    from hyst_lab.ros import monitor as monitor_module

    monkeypatch.setenv('HYST_LOCK_DIR', str(tmp_path / 'locks'))
    waits: list[float] = []
    real = monitor_module.RunMonitor.other_nodes

    def spy(self: monitor_module.RunMonitor, wait_s: float = 0.0, **kwargs: object) -> list[str]:
        waits.append(wait_s)
        return real(self, wait_s, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(monitor_module.RunMonitor, 'other_nodes', spy)
    assert participant_ids(ros_domain_id) == []
    monitor = domain_choice.open_monitor(ros_domain_id)
    try:
        assert monitor.domain_id == ros_domain_id
        assert waits == [0.0]  # read once discovery is complete, never watched for a while
    finally:
        monitor.close()
