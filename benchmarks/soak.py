"""
Soak: one long lockstep run of plant, controller and recorder as separate processes.

Run: ``source scripts/env.sh && python benchmarks/soak.py [--steps 600000]`` (600 000 steps =
10 simulated minutes at the paper's 1 kHz; not part of the test suite). The three nodes run
as ``hyst run`` starts them (lockstep, DDS on loopback, a ROS domain of the soak's own, the
recorder with sim time recording /joint_states, /effort_controller/commands,
/controller/controller_state and /clock), from config/paper.yaml plus the run's overrides
(``stop_after_steps``, the ``wait_for_*`` counts). While it runs, each process's resident
memory (VmRSS of /proc/<pid>/status) is sampled every ``--sample-s``; afterwards the bag is
read with rosbags and checked: every stamp 0, dt, ..., N dt exactly once on /joint_states and
/clock, controller_state times consecutive, a command per step.

The domain is one in which no other node shows up before the start (102..232 unless
``--domain``), and a watch node counts the publishers of the recorded topics during the run:
a second run in the same domain would corrupt a lockstep run and is reported.

Prints a JSON summary: steps, wall time, steps/s, RSS start (end of warm-up)/end/max and growth
after warm-up per process, message counts, missing, doubled (different content) and
republished (same bytes) stamps, foreign nodes, and ``passed`` (bag complete, no step skipped
or doubled, every process's RSS within ``--flat-mib`` after warm-up, alone in the domain,
clean exits). Exit code 0 if passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import json
import os
from pathlib import Path
import re
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from typing import Any, IO

import numpy as np
import yaml

from hyst_node_common.dds_env import dds_env
from hyst_node_common.param_file import node_section, section_key
from hyst_node_common.timeconv import NS_PER_S, ns_to_s, s_to_ns

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_PARAMS = REPO_ROOT / 'config' / 'paper.yaml'
LOOPBACK_PROFILE = REPO_ROOT / 'config' / 'fastdds_loopback.xml'
PACKAGES = ('hyst_node_common', 'hyst_sim', 'adaptive_ctrl', 'hyst_lab')
TOPICS = {
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/effort_controller/commands': 'std_msgs/msg/Float64MultiArray',
    '/controller/controller_state': 'std_msgs/msg/Float64MultiArray',
    '/clock': 'rosgraph_msgs/msg/Clock',
}
NODES = (
    ('recorder', 'hyst_lab.ros.recorder_node'),
    ('controller', 'adaptive_ctrl.controller_node'),
    ('plant', 'hyst_sim.plant_node'),
)
MIB = 1024.0
STOP_TIMEOUT_S = 30.0


def soak_params(
    steps: int, bag_dir: Path, progress_s: float, qos_depth: int | None = None
) -> dict[str, Any]:
    """
    Return config/paper.yaml with the soak's overrides and a /recorder section.

    ``qos_depth``: history depth of every node's publishers and subscriptions (default: the
    file's, at least 1000 for the recorder, as ``hyst run``).
    """
    params: dict[str, Any] = {
        section_key(k): v for k, v in yaml.safe_load(DEFAULT_PARAMS.read_text()).items()
    }
    plant = params['/plant']['ros__parameters']
    ctrl = params['/controller']['ros__parameters']
    if qos_depth is not None:
        plant['qos_depth'] = ctrl['qos_depth'] = qos_depth
    # /joint_states: controller + recorder; /clock: the recorder's time source and its
    # recording subscription (the controller takes sim time from the state stamps).
    plant.update(
        mode='lockstep',
        stop_after_steps=steps,
        wait_for_subscribers=2,
        wait_for_clock_subscribers=2,
        progress_log_period_s=progress_s,
    )
    ctrl.update(use_sim_time=True, wait_for_subscribers=2, wait_for_state_subscribers=1)
    params['/recorder'] = {
        'ros__parameters': {
            'output_dir': str(bag_dir),
            'topics': [f'{name}:{kind}' for name, kind in TOPICS.items()],
            'qos_depth': qos_depth or max(1000, int(plant.get('qos_depth', 1000))),
            'use_sim_time': True,
        }
    }
    return params


def control_period_s(params: dict[str, Any]) -> float:
    """Return the control period of a parameter file (the plant's, or the shared ``/**``)."""
    sections = {name: body.get('ros__parameters', {}) for name, body in params.items()}
    return float(node_section(sections, '/plant')['control_period_s'])


def node_env(domain_id: int) -> dict[str, str]:
    """Return the nodes' environment: DDS on loopback, the soak's domain, the source tree."""
    env = dds_env(LOOPBACK_PROFILE, domain_id)
    env['PYTHONUNBUFFERED'] = '1'
    src = [str(REPO_ROOT / 'src' / p) for p in PACKAGES]
    old = env.get('PYTHONPATH', '')
    env['PYTHONPATH'] = os.pathsep.join(src + ([old] if old else []))
    return env


def rss_kib(pid: int) -> int | None:
    """Return VmRSS of ``pid`` in KiB, or None if the process is gone."""
    try:
        text = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return None
    m = re.search(r'^VmRSS:\s+(\d+)\s+kB', text, re.MULTILINE)
    return int(m.group(1)) if m else None


@dataclass
class Node:
    """One node process, its log and its memory samples (wall s since start, KiB)."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path
    log: IO[bytes]
    rss: list[tuple[float, int]] = field(default_factory=list)

    def tail(self, n: int = 20) -> str:
        """Return the last ``n`` log lines."""
        self.log.flush()
        lines = self.log_path.read_text(errors='replace').splitlines()
        return '\n'.join(lines[-n:])


def start(
    name: str, module: str, params_file: Path, log_dir: Path, env: Mapping[str, str]
) -> Node:
    """Start ``python -m module`` with the parameter file, output to ``log_dir/name.log``."""
    log_path = log_dir / f'{name}.log'
    log = log_path.open('wb')
    popen = subprocess.Popen(
        [sys.executable, '-m', module, '--ros-args', '--params-file', str(params_file)],
        stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        env=dict(env),
        cwd=REPO_ROOT,
        start_new_session=True,
    )
    return Node(name, popen, log_path, log)


def interrupt(node: Node) -> int:
    """Stop a node with SIGINT (SIGKILL after ``STOP_TIMEOUT_S``); return its exit code."""
    if node.popen.poll() is None:
        node.popen.send_signal(signal.SIGINT)
        try:
            node.popen.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            node.popen.kill()
            node.popen.wait()
    return int(node.popen.returncode)


def sim_time_reached(plant: Node) -> float:
    """Return the plant's last 'sim time X s' progress mark (0 before the first)."""
    with open(plant.log_path, 'rb') as f:
        f.seek(0, os.SEEK_END)
        f.seek(max(0, f.tell() - 4096))
        tail = f.read().decode(errors='replace')
    marks = re.findall(r'sim time (\d+(?:\.\d+)?) s', tail)
    return float(marks[-1]) if marks else 0.0


def memory_summary(samples: Sequence[tuple[float, int]], warmup_s: float) -> dict[str, Any]:
    """Return RSS start (first sample after warm-up), end, max, growth and slope in MiB."""
    if not samples:
        return {'samples': 0}
    t = np.array([s[0] for s in samples])
    kib = np.array([s[1] for s in samples], dtype=float)
    after = t >= warmup_s
    if after.sum() < 2:
        after = np.ones_like(t, dtype=bool)
    ta, ka = t[after], kib[after]
    slope = float(np.polyfit(ta, ka, 1)[0]) * 3600.0 / MIB if len(ta) > 2 else 0.0
    return {
        'samples': len(samples),
        'rss_first_mib': round(kib[0] / MIB, 2),
        'rss_start_mib': round(ka[0] / MIB, 2),
        'rss_end_mib': round(ka[-1] / MIB, 2),
        'rss_max_mib': round(kib.max() / MIB, 2),
        'rss_min_after_warmup_mib': round(ka.min() / MIB, 2),
        'rss_max_after_warmup_mib': round(ka.max() / MIB, 2),
        'growth_after_warmup_mib': round((ka[-1] - ka[0]) / MIB, 2),
        'spread_after_warmup_mib': round((ka.max() - ka.min()) / MIB, 2),
        'slope_mib_per_h': round(slope, 2),
    }


def cdr_stamp_ns(raw: bytes) -> int | None:
    """
    Return the leading builtin_interfaces/Time of a little-endian CDR message, else None.

    JointState (header.stamp) and Clock (clock) both start with it: int32 sec, uint32
    nanosec right after the 4-byte encapsulation header. A fast path for 1.2 M messages.
    """
    if len(raw) < 12 or raw[1] != 1:
        return None
    sec, nanosec = struct.unpack_from('<iI', raw, 4)
    return sec * NS_PER_S + nanosec


def stamp_ranges(stamps: np.ndarray, dt_ns: int) -> list[list[float]]:
    """Return [first, last] simulated seconds of each run of consecutive stamps."""
    if len(stamps) == 0:
        return []
    breaks = np.nonzero(np.diff(stamps) != dt_ns)[0] + 1
    return [[ns_to_s(int(r[0])), ns_to_s(int(r[-1]))] for r in np.split(stamps, breaks)]


def check_bag(bag_dir: Path, steps: int, dt_ns: int) -> dict[str, Any]:
    """
    Read the bag with rosbags; count messages, missing stamps and duplicated stamps.

    A stamp recorded twice with the same bytes is a republished state (the lockstep plant
    republishes its state while it waits for a command); with different bytes it is a doubled
    step, or a second plant in the domain.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores

    store = get_typestore(Stores.ROS2_JAZZY)
    stamps: dict[str, list[int]] = {'/joint_states': [], '/clock': []}
    first_raw: dict[str, dict[int, bytes]] = {'/joint_states': {}, '/clock': {}}
    conflicting = {'/joint_states': 0, '/clock': 0}
    ctrl_times: list[float] = []
    n_cmd = 0
    time_index = -1
    with AnyReader([bag_dir], default_typestore=store) as reader:
        for con, _, raw in reader.messages():
            topic = con.topic
            if topic == '/effort_controller/commands':
                n_cmd += 1
                continue
            if topic in stamps:
                stamp = cdr_stamp_ns(raw)
                if stamp is None:
                    msg = reader.deserialize(raw, con.msgtype)
                    t = msg.header.stamp if topic == '/joint_states' else msg.clock
                    stamp = t.sec * NS_PER_S + t.nanosec
                stamps[topic].append(stamp)
                seen = first_raw[topic].setdefault(stamp, bytes(raw))
                if seen != bytes(raw):
                    conflicting[topic] += 1
            elif topic == '/controller/controller_state':
                msg = reader.deserialize(raw, con.msgtype)
                if time_index < 0:
                    time_index = msg.layout.dim[0].label.split(',').index('time_s')
                ctrl_times.append(float(msg.data[time_index]))
    expected = np.arange(steps + 1, dtype=np.int64) * dt_ns
    out: dict[str, Any] = {'commands': n_cmd}
    complete = n_cmd >= steps
    for topic, values in stamps.items():
        arr = np.array(values, dtype=np.int64)
        uniq, counts = np.unique(arr, return_counts=True)
        absent = np.setdiff1d(expected, uniq, assume_unique=True)
        missing = int(len(absent))
        duplicates = int(np.sum(counts - 1))
        unexpected = int(len(np.setdiff1d(uniq, expected, assume_unique=True)))
        in_order = bool(np.all(np.diff(arr) >= 0))
        key = topic.strip('/')
        out[key] = {
            'messages': len(arr),
            'missing_stamps': missing,
            'doubled_stamps': conflicting[topic],
            'republished_stamps': duplicates - conflicting[topic],
            'unexpected_stamps': unexpected,
            'in_order': in_order,
        }
        if missing:
            out[key]['missing_ranges_sim_s'] = stamp_ranges(absent, dt_ns)[:10]
        complete = (
            complete and missing == 0 and conflicting[topic] == 0 and unexpected == 0 and in_order
        )
    t_ctrl = np.array(ctrl_times)
    expected_ctrl = np.arange(len(t_ctrl), dtype=np.int64) * dt_ns / NS_PER_S
    ctrl_ok = len(t_ctrl) >= steps and bool(np.array_equal(t_ctrl, expected_ctrl))
    out['controller_state'] = {'messages': len(t_ctrl), 'consecutive': ctrl_ok}
    out['complete'] = bool(complete and ctrl_ok)
    return out


class DomainWatch:
    """
    An rclpy node in the soak's domain that sees who else is there.

    Before the run: a domain is taken only if no other node shows up within ``settle_s``.
    During the run: the publishers of the recorded topics are counted (one each is the soak's
    own), so that a second run in the same domain is noticed instead of corrupting the result.
    """

    def __init__(self, domain_id: int) -> None:
        """Join ``domain_id`` on the loopback profile (the environment must be node_env's)."""
        import rclpy
        from rclpy.context import Context

        self.domain_id = domain_id
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('soak_watch', context=self.context)
        self.max_publishers: dict[str, int] = dict.fromkeys(TOPICS, 0)
        self.foreign_nodes: set[str] = set()

    def others(self, settle_s: float) -> list[str]:
        """Return the other nodes seen within ``settle_s`` (discovery on loopback is fast)."""
        deadline = time.monotonic() + settle_s
        found: set[str] = set()
        while time.monotonic() < deadline:
            names = self.node.get_node_names_and_namespaces()
            found |= {f'{ns.rstrip("/")}/{n}' for n, ns in names if n != 'soak_watch'}
            time.sleep(0.1)
        return sorted(found)

    def sample(self, own_nodes: Sequence[str]) -> None:
        """Record the publisher counts and any node that is not one of ``own_nodes``."""
        for topic in TOPICS:
            count = self.node.count_publishers(topic)
            self.max_publishers[topic] = max(self.max_publishers[topic], count)
        for name, _ in self.node.get_node_names_and_namespaces():
            if name != 'soak_watch' and name not in own_nodes:
                self.foreign_nodes.add(name)

    def close(self) -> None:
        """Leave the domain."""
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def free_domain(candidates: Sequence[int], settle_s: float = 2.0) -> DomainWatch:
    """Return a watch on the first candidate domain in which no other node shows up."""
    for domain_id in candidates:
        watch = DomainWatch(domain_id)
        busy = watch.others(settle_s)
        if not busy:
            return watch
        print(
            f'soak: domain {domain_id} busy ({", ".join(busy[:5])}), trying another',
            file=sys.stderr,
        )
        watch.close()
    raise RuntimeError(f'no free ROS domain among {list(candidates)}')


def main(argv: Sequence[str] | None = None) -> int:
    """Run the soak and print its JSON summary."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        '--steps',
        type=int,
        default=600_000,
        help='lockstep steps (default 600000 = 600 s at 1 kHz)',
    )
    parser.add_argument('--sample-s', type=float, default=5.0, help='RSS sampling period [s]')
    parser.add_argument(
        '--warmup-s',
        type=float,
        default=60.0,
        help='wall time after the first step excluded from the RSS check [s]',
    )
    parser.add_argument(
        '--flat-mib',
        type=float,
        default=4.0,
        help='allowed RSS spread per process after warm-up [MiB]',
    )
    parser.add_argument(
        '--domain',
        type=int,
        default=None,
        help='ROS domain id (default: the first of 102..232, from a pid-based '
        'start, with no other node in it)',
    )
    parser.add_argument(
        '--out',
        type=Path,
        default=None,
        help='directory for bag, logs and parameters (default: a temp dir)',
    )
    parser.add_argument(
        '--qos-depth',
        type=int,
        default=None,
        help='history depth of all nodes (default: config/paper.yaml)',
    )
    parser.add_argument('--keep', action='store_true', help='keep the bag afterwards')
    parser.add_argument('--json-out', type=Path, default=None, help='also write the JSON here')
    args = parser.parse_args(argv)

    out = args.out or Path(tempfile.mkdtemp(prefix='hyst-soak-'))
    out.mkdir(parents=True, exist_ok=True)
    bag_dir = out / 'bag'
    params = soak_params(args.steps, bag_dir, progress_s=10.0, qos_depth=args.qos_depth)
    dt_ns = s_to_ns(control_period_s(params))
    params_file = out / 'soak_params.yaml'
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    start_at = os.getpid() % 131
    candidates = (
        [args.domain]
        if args.domain is not None
        else [102 + (start_at + k) % 131 for k in range(131)]
    )
    # The watch joins with the nodes' DDS settings (loopback profile, localhost discovery).
    os.environ.update(
        {
            k: v
            for k, v in node_env(candidates[0]).items()
            if k.startswith(('FASTRTPS', 'FASTDDS', 'ROS_AUTOMATIC', 'RMW'))
        }
    )
    watch = free_domain(candidates)
    args.domain = watch.domain_id
    env = node_env(args.domain)
    nodes: dict[str, Node] = {}
    exit_codes: dict[str, int] = {}
    error = ''
    started = time.monotonic()
    loop_start = loop_end = 0.0
    limit_s = 600.0 + args.steps / 50.0  # a generous bound: 50 steps/s
    load: list[float] = []  # 1-min load average at each sample (context for the rate)
    try:
        for name, module in NODES:
            nodes[name] = start(name, module, params_file, out, env)
        plant = nodes['plant']
        next_sample = time.monotonic()
        last_progress = 0.0
        while plant.popen.poll() is None:
            now = time.monotonic()
            for name, node in nodes.items():
                if name != 'plant' and node.popen.poll() is not None:
                    raise RuntimeError(
                        f'{name} exited early ({node.popen.returncode}):\n' + node.tail()
                    )
            if (
                not loop_start
                and 'publishing t = 0' in plant.log_path.read_text(errors='replace')[:20000]
            ):
                loop_start = now
            if now >= next_sample:
                load.append(os.getloadavg()[0])
                watch.sample([name for name, _ in NODES])
                for node in nodes.values():
                    kib = rss_kib(node.popen.pid)
                    if kib is not None:
                        node.rss.append((now - (loop_start or now), kib))
                next_sample += args.sample_s
                sim_s = sim_time_reached(plant)
                if sim_s >= last_progress + 60.0 or (sim_s and not last_progress):
                    last_progress = sim_s
                    rate = sim_s * NS_PER_S / dt_ns / max(now - (loop_start or now), 1e-9)
                    print(
                        f'soak: sim {sim_s:.0f} s, {rate:.0f} steps/s, load {load[-1]:.1f}, '
                        'RSS MiB '
                        + ', '.join(
                            f'{n}={v.rss[-1][1] / MIB:.1f}' for n, v in nodes.items() if v.rss
                        ),
                        file=sys.stderr,
                    )
            if now - started > limit_s:
                raise RuntimeError(f'not finished within {limit_s:.0f} s:\n' + plant.tail())
            time.sleep(0.1)
        loop_end = time.monotonic()
        exit_codes['plant'] = int(plant.popen.returncode)
        for name in ('controller', 'recorder'):
            exit_codes[name] = interrupt(nodes[name])
    except (RuntimeError, KeyboardInterrupt) as exc:
        error = str(exc) or type(exc).__name__
    finally:
        for name in ('plant', 'controller', 'recorder'):
            if name in nodes:
                exit_codes.setdefault(name, interrupt(nodes[name]))
                nodes[name].log.close()
        watch.close()

    wall_s = (loop_end or time.monotonic()) - (loop_start or started)
    summary: dict[str, Any] = {
        'steps': args.steps,
        'sim_s': ns_to_s(args.steps * dt_ns),
        'wall_s': round(wall_s, 1),
        'steps_per_s': round(args.steps / wall_s, 1) if wall_s > 0 else None,
        'qos_depth': int(params['/plant']['ros__parameters']['qos_depth']),
        'domain_id': args.domain,
        'cpu_count': os.cpu_count(),
        'load_avg_1min_mean': round(float(np.mean(load)), 2) if load else None,
        'load_avg_1min_max': round(float(np.max(load)), 2) if load else None,
        'exit_codes': exit_codes,
        'warmup_s': args.warmup_s,
        'processes': {n: memory_summary(v.rss, args.warmup_s) for n, v in nodes.items()},
        'max_publishers_per_topic': watch.max_publishers,
        'foreign_nodes_seen': sorted(watch.foreign_nodes),
    }
    alone = not watch.foreign_nodes and all(n <= 1 for n in watch.max_publishers.values())
    if error:
        summary['error'] = error[-2000:]
    try:
        summary['bag'] = check_bag(bag_dir, args.steps, dt_ns)
        summary['bag_bytes'] = sum(p.stat().st_size for p in bag_dir.rglob('*') if p.is_file())
    except Exception as exc:  # reported in the summary
        summary['bag'] = {'complete': False, 'error': f'{type(exc).__name__}: {exc}'}
    flat = all(
        p.get('spread_after_warmup_mib', 1e9) <= args.flat_mib
        for p in summary['processes'].values()
    )
    summary['rss_flat_within_mib'] = args.flat_mib
    summary['rss_flat'] = flat
    summary['alone_in_domain'] = alone
    summary['passed'] = bool(
        not error
        and flat
        and alone
        and summary['bag'].get('complete')
        and all(c == 0 for c in exit_codes.values())
    )
    summary['out_dir'] = str(out)
    if not args.keep and bag_dir.exists():
        shutil.rmtree(bag_dir)
        summary['bag_deleted'] = True
    text = json.dumps(summary, indent=2)
    print(text)
    if args.json_out is not None:
        args.json_out.write_text(text + '\n')
    return 0 if summary['passed'] else 1


if __name__ == '__main__':
    raise SystemExit(main())
