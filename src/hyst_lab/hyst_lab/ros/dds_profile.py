"""
A Fast DDS profile for running the nodes on more than one host (``hyst dds-profile``).

The repository's ``config/fastdds_loopback.xml`` keeps every participant on 127.0.0.1. Across
hosts each host needs its own profile: UDPv4 only on this host's address (interface whitelist,
unicast metatraffic and user-data locators; no shared memory, which would bypass the network
between processes that share ``/dev/shm``, and no multicast), static initial peers (this
address, for the other participants of the same host, and every peer host), reliable writers
that heartbeat every 50 ms, and 30 initial announcements 0.1 s apart, as in the loopback
profile.

Sends are non-blocking: with Fast DDS's default blocking sockets, a publisher whose peer became
unreachable (link without carrier, neighbour entry incomplete) blocks in ``sendto`` once the
kernel's queue of packets awaiting ARP fills the socket's send buffer, for up to the ARP
timeout (about 3 s, measured as a 1 s freeze of the real-time loop in
``tests/processes/faults/test_two_hosts.py``); rclpy holds the GIL meanwhile, so the whole node
stalls. A non-blocking send drops the datagram instead and reliable QoS repairs it.
"""

from __future__ import annotations

from collections.abc import Sequence
import ipaddress
from typing import Final

from hyst_node_common.timeconv import NS_PER_S

HEARTBEAT_NS: Final = 50_000_000  # as in config/fastdds_loopback.xml
INITIAL_ANNOUNCEMENTS: Final = 30  # as in config/fastdds_loopback.xml
ANNOUNCEMENT_PERIOD_NS: Final = 100_000_000


class ProfileError(ValueError):
    """An address given for the profile is not an IPv4 host address."""


def _ipv4(text: str, what: str) -> str:
    try:
        address = ipaddress.IPv4Address(text)
    except ValueError:
        raise ProfileError(f'{what} {text!r} is not an IPv4 address') from None
    if address.is_multicast or address.is_unspecified or address.is_loopback:
        raise ProfileError(
            f'{what} {text!r} is not an address other hosts reach (multicast, any or loopback; '
            'for one host use config/fastdds_loopback.xml)'
        )
    return str(address)


def _locator(address: str) -> str:
    return f'<locator><udpv4><address>{address}</address></udpv4></locator>'


def multi_host_profile(
    address: str,
    peers: Sequence[str],
    non_blocking_send: bool = True,
    heartbeat_ns: int = HEARTBEAT_NS,
) -> str:
    """
    Return the Fast DDS XML profile for the participants of the host at ``address``.

    :param address: this host's IPv4 address on the network the hosts share.
    :param peers: the other hosts' addresses (at least one).
    :param non_blocking_send: non-blocking UDP sends (see the module docstring).
    :param heartbeat_ns: reliable writers' heartbeat period [ns].
    :raises ProfileError: an address is not an IPv4 host address, no peer, or a duplicate.
    """
    own = _ipv4(address, 'address')
    others = [_ipv4(p, 'peer') for p in peers]
    if not others:
        raise ProfileError('at least one peer address is needed')
    if own in others or len(set(others)) != len(others):
        raise ProfileError(f'addresses repeat: address {own}, peers {others}')
    if not 0 < heartbeat_ns < NS_PER_S:
        raise ProfileError(f'heartbeat_ns = {heartbeat_ns} outside (0, 1e9)')
    initial_peers = ''.join(_locator(a) for a in [own, *others])
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- Made by hyst dds-profile for the host at {own} (peers: {', '.join(others)}). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_host</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>{own}</address></interfaceWhiteList>
      <non_blocking_send>{'true' if non_blocking_send else 'false'}</non_blocking_send>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="hyst_multi_host" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>udp_host</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>{INITIAL_ANNOUNCEMENTS}</count>
            <period><sec>0</sec><nanosec>{ANNOUNCEMENT_PERIOD_NS}</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
        <metatrafficUnicastLocatorList>{_locator(own)}</metatrafficUnicastLocatorList>
        <initialPeersList>{initial_peers}</initialPeersList>
      </builtin>
      <defaultUnicastLocatorList>{_locator(own)}</defaultUnicastLocatorList>
    </rtps>
  </participant>
  <data_writer profile_name="default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>{heartbeat_ns}</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""
