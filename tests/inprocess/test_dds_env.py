"""
The network rule, checked on a live node: with the project's DDS environment it uses loopback.

A node process (a publisher and a subscription, discovery running) started with
``hyst_node_common.dds_env.dds_env`` on ``config/fastdds_loopback.xml`` may bind UDP and TCP
sockets on 127.0.0.1 only and maps no Fast DDS shared-memory segment. (With
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps replaced the profile's transports and
the same node bound sockets on 0.0.0.0 and the host's external address and mapped
``/dev/shm/fastrtps_*``: measured, the reason dds_env sets SUBNET.)
"""

from __future__ import annotations

import os
from pathlib import Path
import socket
import subprocess
import sys

import pytest

from hyst_node_common.dds_env import BEYOND_PROFILE, dds_env

REPO_ROOT = Path(__file__).resolve().parents[2]
LOOPBACK_PROFILE = REPO_ROOT / 'config' / 'fastdds_loopback.xml'
NODE = """
import sys, time
import rclpy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node('loopback_probe')
pub = node.create_publisher(Float64MultiArray, 'probe', 10)
sub = node.create_subscription(Float64MultiArray, 'probe', lambda msg: None, 10)
end = time.monotonic() + 1.0
while time.monotonic() < end:  # discovery and a few messages on the way
    pub.publish(Float64MultiArray(data=[1.0]))
    rclpy.spin_once(node, timeout_sec=0.05)
print('ready', flush=True)
sys.stdin.readline()
"""


def socket_inodes(pid: int) -> set[str]:
    """Return the inodes of the sockets process ``pid`` holds open."""
    inodes = set()
    for fd in Path(f'/proc/{pid}/fd').iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith('socket:['):
            inodes.add(target[len('socket:[') : -1])
    return inodes


def bound_addresses(pid: int) -> list[tuple[str, str]]:
    """Return (protocol, local address) of every IP socket of ``pid`` (from /proc/<pid>/net)."""
    inodes = socket_inodes(pid)
    found = []
    for proto, family in (('udp', socket.AF_INET), ('tcp', socket.AF_INET)):
        for line in Path(f'/proc/{pid}/net/{proto}').read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                host_hex = fields[1].split(':')[0]
                packed = int(host_hex, 16).to_bytes(4, 'little')
                found.append((proto, socket.inet_ntop(family, packed)))
    for proto in ('udp6', 'tcp6'):
        for line in Path(f'/proc/{pid}/net/{proto}').read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                found.append((proto, fields[1].split(':')[0]))
    return found


def test_dds_env_sets_the_profile_and_removes_what_adds_peers() -> None:
    base = dict.fromkeys(BEYOND_PROFILE, 'x') | {'ROS_DOMAIN_ID': '7', 'KEEP': 'me'}
    env = dds_env(LOOPBACK_PROFILE, base=base)
    assert not set(BEYOND_PROFILE) & env.keys()
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(LOOPBACK_PROFILE)
    assert env['FASTDDS_DEFAULT_PROFILES_FILE'] == str(LOOPBACK_PROFILE)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert env['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    assert (env['ROS_DOMAIN_ID'], env['KEEP']) == ('7', 'me')
    assert dds_env(LOOPBACK_PROFILE, 42, base)['ROS_DOMAIN_ID'] == '42'


@pytest.mark.processes  # starts node processes
def test_a_node_binds_loopback_only_and_maps_no_shared_memory(ros_domain_id: int) -> None:
    env = dds_env(LOOPBACK_PROFILE, ros_domain_id)
    proc = subprocess.Popen(
        [sys.executable, '-c', NODE],
        env=env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdin is not None
        line = proc.stdout.readline()
        assert line.strip() == 'ready', f'node did not start: {line!r} {proc.stderr.read()}'
        addresses = bound_addresses(proc.pid)
        maps = Path(f'/proc/{proc.pid}/maps').read_text()
        shm = sorted({ln.split()[-1] for ln in maps.splitlines() if '/dev/shm/fastrtps' in ln})
        proc.stdin.write('\n')
        proc.stdin.flush()
        assert proc.wait(timeout=30) == 0
    finally:
        proc.kill()
        proc.wait()
    assert addresses, 'the node opened no socket: the probe measured nothing'
    off_loopback = [(p, a) for p, a in addresses if a not in ('127.0.0.1',)]
    assert not off_loopback, f'sockets beyond 127.0.0.1: {off_loopback} (all: {addresses})'
    assert not shm, f'Fast DDS shared memory mapped: {shm}'
