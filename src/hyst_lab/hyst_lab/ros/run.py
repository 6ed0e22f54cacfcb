"""
One recorded ROS 2 experiment: plant, controller and recorder as separate processes.

Lockstep (default): the plant owns ``/clock``; every node waits until the others' endpoints
are matched (the ``wait_for_*`` parameters) so that the recorder has every message from t = 0.
The plant exits by itself after the run's steps (``stop_after_steps``); then the controller is
stopped with SIGINT (its last command is the safe one, recorded too) and finally the recorder,
which closes the bag. Real time: the same processes on wall-clock timers.

DDS stays on loopback: the packaged Fast DDS profile is set when the caller did not set one. The
run's domain is ROS_DOMAIN_ID (or ``domain_id``) if given, else a free one, chosen and locked by
:mod:`hyst_lab.ros.domain_choice` for the whole run. A node of hyst's own
(:mod:`hyst_lab.ros.monitor`) follows the run's simulated time for the progress bar.

With a live port (``hyst run --live``) the recorder serves what it records as a Foxglove
WebSocket server on 127.0.0.1 (its ``live_*`` parameters); with a client wait it waits for a
client before subscribing, and the plant, which waits for the recorder's subscriptions, starts
only then. The bag is the same with or without it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, IO

import yaml

from hyst_lab.analysis.realtime_verdict import (
    bag_recording_losses,
    mark_bag,
    process_cpu_s,
    verdict,
)
from hyst_lab.bag import BagError, open_bag
from hyst_lab.offline.params import RunConfig
from hyst_lab.ros.domain_choice import open_monitor, ros_environment
from hyst_node_common.param_file import file_key
from hyst_node_common.timeconv import steps_for
from hyst_node_common.topics import (
    arm_ros_args,
    CLOCK_TOPIC,
    COMMAND_TOPIC_NAME,
    CONTROLLER_NODE_NAME,
    DIAGNOSTICS_TOPIC,
    normalize_namespace,
    STATE_TOPIC_NAME,
    TRUE_STATE_NAME,
)

# Relative names: the recorder resolves them in its (the arm's) namespace; /clock is remapped
# to the arm's clock there (topics.arm_ros_args).
RECORDED_TOPICS = (
    f'{STATE_TOPIC_NAME}:sensor_msgs/msg/JointState',
    f'{COMMAND_TOPIC_NAME}:std_msgs/msg/Float64MultiArray',
    f'{CONTROLLER_NODE_NAME}/controller_state:std_msgs/msg/Float64MultiArray',
    f'{CLOCK_TOPIC}:rosgraph_msgs/msg/Clock',
    f'{DIAGNOSTICS_TOPIC}:diagnostic_msgs/msg/DiagnosticArray',
)
# Recorded only when the plant's sensor has effects (the plant publishes it only then), right
# after joint_states: the recorder subscribes in this order, and the plant starts once the
# later /clock subscription has matched, so none of its messages goes by unrecorded.
TRUE_STATE_RECORDED = f'{TRUE_STATE_NAME}:sensor_msgs/msg/JointState'
STOP_TIMEOUT_S = 10.0
POLL_S = 0.2


class RunError(RuntimeError):
    """A process of the run failed; the message names it and quotes its log."""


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


LOCKSTEP_QOS_DEPTH = 10000


@dataclass(frozen=True)
class LiveOptions:
    """The recorder's live view in a run: its port and how long it waits for a client."""

    port: int
    wait_client_s: float = 0.0

    def recorder_params(self) -> dict[str, Any]:
        """Return the recorder's ``live_*`` parameters."""
        return {'live_port': self.port, 'live_wait_client_s': float(self.wait_client_s)}


def recorded_topics(cfg: RunConfig) -> list[str]:
    """Return the recorder's ``topics`` of a run: ~/true_state too if the sensor has effects."""
    topics = list(RECORDED_TOPICS)
    if cfg.plant.sensor_params().active:
        topics.insert(1, TRUE_STATE_RECORDED)
    return topics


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
            'topics': recorded_topics(cfg),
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
