"""The multi-host Fast DDS profile (`hyst dds-profile`); tests/faults runs it on a veth pair."""

from __future__ import annotations

from pathlib import Path
import xml.etree.ElementTree as ET

import pytest

from hyst_lab.cli import main
from hyst_lab.ros.dds_profile import multi_host_profile, ProfileError

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def addresses(root: ET.Element, path: str) -> list[str]:
    """Return the text of every ``address`` element under ``path``."""
    return [a.text or '' for a in root.findall(f'{path}//f:address', NS)]


def test_profile_names_this_host_and_its_peers() -> None:
    root = ET.fromstring(multi_host_profile('192.168.10.5', ['192.168.10.6', '192.168.10.7']))
    transport = root.find('f:transport_descriptors/f:transport_descriptor', NS)
    assert transport is not None
    assert transport.findtext('f:type', namespaces=NS) == 'UDPv4'
    assert transport.findtext('f:non_blocking_send', namespaces=NS) == 'true'
    assert addresses(transport, 'f:interfaceWhiteList') == ['192.168.10.5']
    rtps = root.find('f:participant/f:rtps', NS)
    assert rtps is not None
    assert rtps.findtext('f:useBuiltinTransports', namespaces=NS) == 'false'  # no SHM
    builtin = 'f:builtin/'
    assert addresses(rtps, builtin + 'f:metatrafficUnicastLocatorList') == ['192.168.10.5']
    assert addresses(rtps, builtin + 'f:initialPeersList') == [
        '192.168.10.5',
        '192.168.10.6',
        '192.168.10.7',
    ]
    assert addresses(rtps, 'f:defaultUnicastLocatorList') == ['192.168.10.5']
    period = root.find('f:data_writer/f:times/f:heartbeatPeriod', NS)
    assert period is not None and period.findtext('f:nanosec', namespaces=NS) == '50000000'


def test_blocking_sends_only_when_asked() -> None:
    root = ET.fromstring(multi_host_profile('10.0.0.1', ['10.0.0.2'], non_blocking_send=False))
    assert root.findtext('.//f:non_blocking_send', namespaces=NS) == 'false'


@pytest.mark.parametrize(
    ('address', 'peers', 'message'),
    [
        ('10.0.0.300', ['10.0.0.2'], "address '10.0.0.300' is not an IPv4 address"),
        ('host-a', ['10.0.0.2'], "address 'host-a' is not an IPv4 address"),
        ('127.0.0.1', ['10.0.0.2'], 'fastdds_loopback.xml'),
        ('0.0.0.0', ['10.0.0.2'], 'not an address other hosts reach'),
        ('10.0.0.1', ['239.255.0.1'], "peer '239.255.0.1'"),
        ('10.0.0.1', [], 'at least one peer'),
        ('10.0.0.1', ['10.0.0.1'], 'addresses repeat'),
        ('10.0.0.1', ['10.0.0.2', '10.0.0.2'], 'addresses repeat'),
    ],
)
def test_bad_addresses_are_named(address: str, peers: list[str], message: str) -> None:
    with pytest.raises(ProfileError, match=message.replace('.', r'\.')):
        multi_host_profile(address, peers)


def test_cli_writes_the_profile_or_names_the_bad_address(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / 'host_a.xml'
    argv = ['dds-profile', '--address', '10.1.2.3', '--peer', '10.1.2.4', '--out', str(out)]
    assert main(argv) == 0
    assert out.read_text() == multi_host_profile('10.1.2.3', ['10.1.2.4'])
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE=' in capsys.readouterr().out
    assert main(['dds-profile', '--address', '10.1.2.3', '--peer', 'nohost']) == 2
    assert "peer 'nohost' is not an IPv4 address" in capsys.readouterr().err


@pytest.mark.parametrize('where', ['missing_dir/host.xml', '.'])
def test_cli_names_an_out_path_it_cannot_write(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str
) -> None:
    out = tmp_path / where
    argv = ['dds-profile', '--address', '10.1.2.3', '--peer', '10.1.2.4', '--out', str(out)]
    assert main(argv) == 2
    assert f'cannot write {out}' in capsys.readouterr().err


def test_initial_announcements_as_in_the_loopback_profile() -> None:
    generated = ET.fromstring(multi_host_profile('10.0.0.1', ['10.0.0.2']))
    loopback = ET.parse(Path(__file__).resolve().parents[3] / 'config' / 'fastdds_loopback.xml')
    path = './/f:builtin/f:discovery_config/f:initialAnnouncements'
    for root in (generated, loopback.getroot()):
        announcements = root.find(path, NS)
        assert announcements is not None
        assert announcements.findtext('f:count', namespaces=NS) == '30'
        assert announcements.findtext('f:period/f:nanosec', namespaces=NS) == '100000000'
