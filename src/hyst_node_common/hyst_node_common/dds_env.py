"""
The environment of a process that starts ROS nodes with DDS kept on this host's loopback.

Fast DDS takes its transports from the profile ``FASTRTPS_DEFAULT_PROFILES_FILE`` names
(``config/fastdds_loopback.xml``: UDPv4 on 127.0.0.1 only, no builtin transports) as long as
``ROS_AUTOMATIC_DISCOVERY_RANGE`` is SUBNET, the ROS 2 default. LOCALHOST looks safer and is
not: rmw_fastrtps (Jazzy) then replaces the profile's transports with its own, which adds
shared memory and, as measured here, binds UDP sockets on 0.0.0.0 and on the host's external
address besides 127.0.0.1. Shared memory also stalled plant and controller for seconds when a
peer (the recorder) was SIGKILLed while holding a port lock
(``tests/processes/faults/test_sigkill.py``).
Variables that add peers or servers beyond the profile are removed.
"""

from __future__ import annotations

from collections.abc import Mapping
import os
from pathlib import Path
from typing import Final

from hyst_node_common.param_file import default_param_file

LOOPBACK_PROFILE_NAME: Final = 'fastdds_loopback.xml'  # beside the default parameter file
DISCOVERY_RANGE: Final = 'SUBNET'  # rmw_fastrtps applies the profile as it is (see above)
RMW: Final = 'rmw_fastrtps_cpp'
# Each would add peers, a discovery server or transports that the profile does not list.
BEYOND_PROFILE: Final = (
    'ROS_LOCALHOST_ONLY',
    'ROS_STATIC_PEERS',
    'ROS_DISCOVERY_SERVER',
    'ROS_SUPER_CLIENT',
    'FASTDDS_BUILTIN_TRANSPORTS',
)


def loopback_profile() -> Path:
    """Return the Fast DDS loopback profile beside the default parameter file."""
    path = default_param_file().parent / LOOPBACK_PROFILE_NAME
    if not path.is_file():
        raise FileNotFoundError(f'Fast DDS loopback profile {path} not found')
    return path


def dds_env(
    profile: Path, domain_id: int | None = None, base: Mapping[str, str] | None = None
) -> dict[str, str]:
    """
    Return ``base`` (default: this process's environment) with Fast DDS on ``profile``.

    :param profile: the Fast DDS XML profile (the loopback one, or a host's multi-host one).
    :param domain_id: the ROS domain id to set; None keeps the one in ``base``.
    :param base: the environment to start from.
    """
    env = dict(os.environ if base is None else base)
    for name in BEYOND_PROFILE:
        env.pop(name, None)
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    env['FASTDDS_DEFAULT_PROFILES_FILE'] = str(profile)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = DISCOVERY_RANGE
    env['RMW_IMPLEMENTATION'] = RMW
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    return env
