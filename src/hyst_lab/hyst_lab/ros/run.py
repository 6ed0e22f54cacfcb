"""
One recorded ROS 2 experiment: plant, controller and recorder as separate processes.

Lockstep (default): the plant owns ``/clock``; every node waits until the others' endpoints
are matched (the ``wait_for_*`` parameters) so that the recorder has every message from t = 0.
The plant exits by itself after the run's steps (``stop_after_steps``); then the controller is
stopped with SIGINT (its last command is the safe one, recorded too) and finally the recorder,
which closes the bag. Real time: the same processes on wall-clock timers.

DDS stays on loopback: the packaged Fast DDS profile is set when the caller did not set one.
The run's domain is ROS_DOMAIN_ID (or ``domain_id``) if given, else a free one (not locked, no
DDS participant bound on this host). The run holds the domain's machine-wide lock
(:mod:`hyst_lab.ros.domain_lock`) from before it looks at the domain until its nodes have
stopped: a domain locked by another run is refused at once (two runs started together each see
no node of the other), and so is one that already has a plant, controller or recorder (a run
outside the lock), found by a discovery that lasts until every participant the host has bound
on the domain has shown its nodes (:mod:`hyst_lab.ros.domain_ports`). A node
of hyst's own (:mod:`hyst_lab.ros.monitor`) follows the run's simulated time for the progress
bar.

With a live port (``hyst run --live``) the recorder serves what it records as a Foxglove
WebSocket server on 127.0.0.1 (its ``live_*`` parameters); with a client wait it waits for a
client before subscribing, and the plant, which waits for the recorder's subscriptions, starts
only then. The bag is the same with or without it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, IO, TYPE_CHECKING

import yaml

from hyst_lab.analysis.realtime_verdict import (
    bag_recording_losses,
    mark_bag,
    process_cpu_s,
    verdict,
)
from hyst_lab.bag import BagError, open_bag
from hyst_lab.offline.params import RunConfig
from hyst_lab.offline.simulate import steps_for
from hyst_lab.ros.domain_lock import DomainLock, holder, lock_dir, LOCK_DIR_ENV, try_lock
from hyst_lab.ros.domain_ports import participant_ids
from hyst_node_common.dds_env import BEYOND_PROFILE, dds_env, loopback_profile
from hyst_node_common.param_file import file_key
from hyst_node_common.topics import (
    arm_ros_args,
    CLOCK_TOPIC,
    COMMAND_TOPIC_NAME,
    CONTROLLER_NODE_NAME,
    DIAGNOSTICS_TOPIC,
    normalize_namespace,
    STATE_TOPIC_NAME,
)

if TYPE_CHECKING:
    from hyst_lab.ros.monitor import RunMonitor

# Relative names: the recorder resolves them in its (the arm's) namespace; /clock is remapped
# to the arm's clock there (topics.arm_ros_args).
RECORDED_TOPICS = (
    f'{STATE_TOPIC_NAME}:sensor_msgs/msg/JointState',
    f'{COMMAND_TOPIC_NAME}:std_msgs/msg/Float64MultiArray',
    f'{CONTROLLER_NODE_NAME}/controller_state:std_msgs/msg/Float64MultiArray',
    f'{CLOCK_TOPIC}:rosgraph_msgs/msg/Clock',
    f'{DIAGNOSTICS_TOPIC}:diagnostic_msgs/msg/DiagnosticArray',
)
STOP_TIMEOUT_S = 10.0
POLL_S = 0.2
DOMAIN_IDS = range(1, 102)  # searched for a free domain; 0 is everyone's default
MAX_DOMAIN_ID = 232  # the largest domain id Fast DDS accepts on Linux
FREE_DOMAIN_TRIES = 20
DISCOVERY_TIMEOUT_S = 20.0  # the longest wait for the nodes of a domain's participants


class RunError(RuntimeError):
    """A process of the run failed; the message names it and quotes its log."""


class DomainBusyError(RunError):
    """
    The run's ROS domain is in use by another run (or no free domain was found).

    In use: locked by another run on this machine, or with nodes of another run.
    """


@dataclass
class RunOutcome:
    """Where a run left its bag and logs, and how long it took."""

    method: str
    bag_dir: Path
    log_dir: Path
    params_file: Path
    wall_s: float
    steps: int
    domain_id: int
    sim_time_s: float  # the last simulated time the run itself published
    # Real time: whether the loops held their rate (hyst_lab.analysis.realtime_verdict.verdict).
    realtime_verdict: dict[str, Any] | None = None
    # What the recorder lost before it could take it (a sentence), None if nothing.
    recorder_losses: str | None = None


def ros_environment(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Return an environment that keeps DDS on loopback, with a ROS domain of its own."""
    env = dds_env(loopback_profile(), base=os.environ if base is None else base)
    if not env.get('ROS_DOMAIN_ID'):
        env['ROS_DOMAIN_ID'] = str(os.getpid() % 100 + 1)
    return env


LOCKSTEP_QOS_DEPTH = 10000


@dataclass(frozen=True)
class LiveOptions:
    """The recorder's live view in a run: its port and how long it waits for a client."""

    port: int
    wait_client_s: float = 0.0

    def recorder_params(self) -> dict[str, Any]:
        """Return the recorder's ``live_*`` parameters."""
        return {'live_port': self.port, 'live_wait_client_s': float(self.wait_client_s)}


def run_params(
    cfg: RunConfig,
    bag_dir: Path,
    params_file: Path,
    realtime: bool,
    live: LiveOptions | None = None,
) -> dict[str, Any]:
    """Return the parameter file of one run: plant, controller, recorder, experiment."""
    params = cfg.to_params()
    n_steps = steps_for(cfg.experiment.t_end_s, cfg.plant.control_period_ns)
    plant = params['/plant']['ros__parameters']
    # Subscribers the plant waits for: /joint_states: controller and recorder (and hyst's
    # monitor in real time); /clock in lockstep: the recorder's time source, its recording
    # subscription and hyst's monitor (the controller takes sim time from the state stamps).
    plant.update(
        mode='realtime' if realtime else 'lockstep',
        stop_after_steps=n_steps,
        wait_for_subscribers=3 if realtime else 2,
        wait_for_clock_subscribers=0 if realtime else 3,
    )
    ctrl = params['/controller']['ros__parameters']
    ctrl.update(
        wait_for_subscribers=2,
        wait_for_state_subscribers=1,
        use_sim_time=not realtime,
        time_source='realtime' if realtime else 'lockstep',
    )
    depth = max(1000, cfg.plant.qos_depth)
    if not realtime:
        # Lockstep runs as fast as the loop allows; the recorder, a third process on two
        # cores, can fall behind by more than 1000 messages of a keep-last history (measured
        # in the 10-minute soak: 0.03-0.2 % lost, counted as sequence gaps). A deeper history
        # on every recorded publisher keeps the bag complete (soak: complete, RSS flat).
        depth = max(LOCKSTEP_QOS_DEPTH, depth)
        plant['qos_depth'] = ctrl['qos_depth'] = depth
    params['/recorder'] = {
        'ros__parameters': {
            'output_dir': str(bag_dir),
            'topics': list(RECORDED_TOPICS),
            'run_params_file': str(params_file),  # the recorder takes its run record from here
            'run_mode': 'realtime' if realtime else 'lockstep',
            'qos_depth': depth,
            'use_sim_time': not realtime,
            **(live.recorder_params() if live is not None else {}),
        }
    }
    return params


def _start(
    module: str,
    params_file: Path,
    log: IO[bytes],
    env: Mapping[str, str],
    namespace: str = '/',
) -> subprocess.Popen[bytes]:
    # A session of its own: a Ctrl-C at the terminal reaches only hyst, which then stops the
    # nodes in order (recorder last, so the controller's final safe command is recorded).
    ros_args = ['--ros-args', '--params-file', str(params_file), *arm_ros_args(namespace)]
    return subprocess.Popen(
        [sys.executable, '-m', module, *ros_args],
        stdout=log,
        stderr=subprocess.STDOUT,
        env=dict(env),
        stdin=subprocess.DEVNULL,
        start_new_session=True,
    )


def _tail(path: Path, lines: int = 15) -> str:
    try:
        text = path.read_text(errors='replace').splitlines()
    except OSError:
        return ''
    return '\n'.join('    ' + line for line in text[-lines:])


def _interrupt(proc: subprocess.Popen[bytes]) -> bool:
    """Send SIGINT and wait; kill the process if it does not stop in time (return False)."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(STOP_TIMEOUT_S)
        return True
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return False


def _stop(proc: subprocess.Popen[bytes], name: str, log: Path) -> int:
    """Stop a node that should still run; return its exit code or raise RunError."""
    if proc.poll() is None and not _interrupt(proc):
        raise RunError(
            f'{name} did not stop within {STOP_TIMEOUT_S} s after SIGINT; log {log}:\n{_tail(log)}'
        )
    return int(proc.returncode)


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
    if participant_ids(domain) is None:
        return monitor.other_nodes(DISCOVERY_S, stop_at=None)
    nodes = monitor.domain_nodes(lambda: len(participant_ids(domain) or ()), DISCOVERY_TIMEOUT_S)
    if nodes is None:
        count = len(participant_ids(domain) or ()) - 1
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


def run_experiment(
    cfg: RunConfig,
    out_dir: Path,
    *,
    realtime: bool = False,
    progress: Callable[[str, float, float], None] | None = None,
    timeout_s: float | None = None,
    domain_id: int | None = None,
    namespace: str = '/',
    live: LiveOptions | None = None,
) -> RunOutcome:
    """
    Run ``cfg`` (its method, its t_end) as separate ROS processes and record a bag.

    :param out_dir: the bag goes to ``out_dir/<method>``, logs to ``out_dir/logs``.
    :param progress: called with (method, t_s, t_end_s) about every 0.2 s; t_s is the
        simulated time the plant published last.
    :param domain_id: the ROS domain (default: ROS_DOMAIN_ID if set, else a free one).
    :param namespace: the arm's namespace: every node runs in it, with its own clock in
        lockstep (``<ns>/clock``), and the bag's topics are the namespace's.
    :param live: the recorder's live view (None: none); its client wait adds to the time limit.
    :raises DomainBusyError: if the domain is locked by or has nodes of another run.
    :raises RunError: if a process fails or the run does not finish in time.
    """
    method = cfg.controller.method
    bag_dir = out_dir / method
    t_end = cfg.experiment.t_end_s
    n_steps = steps_for(t_end, cfg.plant.control_period_ns)
    limit = (
        timeout_s if timeout_s is not None else (t_end + 60.0 if realtime else 60.0 + 10.0 * t_end)
    ) + (live.wait_client_s if live is not None else 0.0)
    namespace = normalize_namespace(namespace)
    monitor = open_monitor(domain_id, namespace)  # a busy domain: nothing written yet
    log_dir = out_dir / 'logs'
    params_file = out_dir / f'{method}_params.yaml'
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
        params = run_params(cfg, bag_dir, params_file, realtime, live)
        params_file.write_text(
            yaml.safe_dump({file_key(k): v for k, v in params.items()}, sort_keys=False)
        )
    except BaseException:
        monitor.close()
        raise
    env = ros_environment()
    env['ROS_DOMAIN_ID'] = str(monitor.domain_id)
    procs: dict[str, tuple[subprocess.Popen[bytes], Path]] = {}
    started = time.monotonic()
    recorder_cpu0: float | None = None  # the recorder's CPU time at t = 0 (real time)
    recorder_cpu_s: float | None = None
    try:
        monitor.follow(realtime, namespace)
        for name, module in (
            ('recorder', 'hyst_lab.ros.recorder_node'),
            ('controller', 'adaptive_ctrl.controller_node'),
            ('plant', 'hyst_sim.plant_node'),
        ):
            log_path = log_dir / f'{method}_{name}.log'
            with open(log_path, 'wb') as log:
                procs[name] = (_start(module, params_file, log, env, namespace), log_path)
        plant, plant_log = procs['plant']
        while plant.poll() is None:
            for name, (proc, log_path) in procs.items():
                if name != 'plant' and proc.poll() is not None:
                    raise RunError(
                        f'{name} exited early with code {proc.returncode}; log '
                        f'{log_path}:\n{_tail(log_path)}'
                    )
            elapsed = time.monotonic() - started
            if elapsed > limit:
                raise RunError(
                    f'run of {method} did not finish within {limit:.0f} s; plant '
                    f'log {plant_log}:\n{_tail(plant_log)}'
                )
            if progress is not None:
                progress(method, min(monitor.sim_time_s, t_end), t_end)
            if realtime and recorder_cpu0 is None and monitor.sim_time_s > 0.0:
                recorder_cpu0 = process_cpu_s(procs['recorder'][0].pid)
            try:  # back at once when the plant exits, else after POLL_S
                plant.wait(POLL_S)
            except subprocess.TimeoutExpired:
                pass
        if plant.returncode != 0:
            raise RunError(
                f'plant exited with code {plant.returncode}; log {plant_log}:\n{_tail(plant_log)}'
            )
        cpu = process_cpu_s(procs['recorder'][0].pid)
        if cpu is not None and recorder_cpu0 is not None:
            recorder_cpu_s = cpu - recorder_cpu0
        for name in ('controller', 'recorder'):
            proc, log_path = procs[name]
            code = _stop(proc, name, log_path)
            if code != 0:
                raise RunError(
                    f'{name} exited with code {code}; log {log_path}:\n{_tail(log_path)}'
                )
    finally:
        # On an error or Ctrl-C: stop what still runs with SIGINT (the recorder last, so that
        # it closes its bag with everything the others sent), SIGKILL only if that fails.
        for name in ('plant', 'controller', 'recorder'):
            if name in procs and procs[name][0].poll() is None:
                _interrupt(procs[name][0])
        monitor.close()
    if progress is not None:
        progress(method, min(monitor.sim_time_s, t_end), t_end)
    try:  # the recorder's counts at close, in the bag it closed
        losses = bag_recording_losses(open_bag(bag_dir).custom_data)
    except BagError as exc:
        losses = f"the bag cannot be read for the recorder's counts: {exc}"
    judged = None
    if realtime:
        extra = {}
        if recorder_cpu_s is not None:
            extra['recorder'] = {
                'process_cpu_s': recorder_cpu_s,
                'cpu_per_period_ms': 1e3 * recorder_cpu_s / max(1, n_steps),
            }
        judged = verdict({n: procs[n][1] for n in ('plant', 'controller')}, extra, losses)
        mark_bag(bag_dir, judged)
    return RunOutcome(
        method,
        bag_dir,
        log_dir,
        params_file,
        time.monotonic() - started,
        n_steps,
        monitor.domain_id,
        monitor.sim_time_s,
        judged,
        losses,
    )
