"""
One recorded ROS 2 experiment: plant, controller and recorder as separate processes.

Lockstep (default): the plant owns ``/clock``; every node waits until the others' endpoints
are matched (the ``wait_for_*`` parameters) so that the recorder has every message from t = 0.
The plant exits by itself after the run's steps (``stop_after_steps``); then the controller is
stopped with SIGINT (its last command is the safe one, recorded too) and finally the recorder,
which closes the bag. Real time: the same processes on wall-clock timers.

DDS stays on loopback: the packaged Fast DDS profile is set when the caller did not set one.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, IO

import yaml

from hyst_lab import __version__
from hyst_lab.analyze import custom_data_for
from hyst_lab.params import RunConfig
from hyst_lab.simulate import steps_for
from hyst_node_common.param_file import default_param_file
from hyst_node_common.topics import (
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    CONTROLLER_STATE_TOPIC,
    STATE_TOPIC,
)

RECORDED_TOPICS = (
    f'{STATE_TOPIC}:sensor_msgs/msg/JointState',
    f'{COMMAND_TOPIC}:std_msgs/msg/Float64MultiArray',
    f'{CONTROLLER_STATE_TOPIC}:std_msgs/msg/Float64MultiArray',
    f'{CLOCK_TOPIC}:rosgraph_msgs/msg/Clock',
)
STOP_TIMEOUT_S = 10.0
PROGRESS_LOG_PERIOD_S = 0.5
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


def ros_environment(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Return an environment that keeps DDS on loopback, with a ROS domain of its own."""
    env = dict(os.environ if base is None else base)
    profile = default_param_file().parent / 'fastdds_loopback.xml'
    if not env.get('FASTRTPS_DEFAULT_PROFILES_FILE'):
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if not env.get('ROS_DOMAIN_ID'):
        env['ROS_DOMAIN_ID'] = str(os.getpid() % 100 + 1)
    return env


def run_params(cfg: RunConfig, bag_dir: Path, realtime: bool) -> dict[str, Any]:
    """Return the parameter file of one run: plant, controller, recorder, experiment."""
    params = cfg.to_params()
    n_steps = steps_for(cfg.experiment.t_end_s, cfg.plant.control_period_ns)
    plant = params['/plant']['ros__parameters']
    plant.update(mode='realtime' if realtime else 'lockstep', stop_after_steps=n_steps,
                 wait_for_subscribers=2, progress_log_period_s=PROGRESS_LOG_PERIOD_S,
                 # controller and recorder time sources, and the recorder's own subscription
                 wait_for_clock_subscribers=0 if realtime else 3)
    ctrl = params['/controller']['ros__parameters']
    ctrl.update(wait_for_subscribers=2, wait_for_state_subscribers=1,
                use_sim_time=not realtime)
    mode = 'realtime' if realtime else 'lockstep'
    custom = custom_data_for(cfg, mode, __version__)
    params['/recorder'] = {'ros__parameters': {
        'output_dir': str(bag_dir),
        'topics': list(RECORDED_TOPICS),
        'custom_data_json': json.dumps(custom),
        'qos_depth': max(1000, cfg.plant.qos_depth),
        'use_sim_time': not realtime,
    }}
    return params


def _start(module: str, params_file: Path, log: IO[bytes], env: Mapping[str, str]
           ) -> subprocess.Popen[bytes]:
    # A session of its own: a Ctrl-C at the terminal reaches only hyst, which then stops the
    # nodes in order (recorder last, so the controller's final safe command is recorded).
    return subprocess.Popen(
        [sys.executable, '-m', module, '--ros-args', '--params-file', str(params_file)],
        stdout=log, stderr=subprocess.STDOUT, env=dict(env), stdin=subprocess.DEVNULL,
        start_new_session=True)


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
        raise RunError(f'{name} did not stop within {STOP_TIMEOUT_S} s after SIGINT; '
                       f'log {log}:\n{_tail(log)}')
    return int(proc.returncode)


def run_experiment(cfg: RunConfig, out_dir: Path, *, realtime: bool = False,
                   progress: Callable[[str, float, float], None] | None = None,
                   timeout_s: float | None = None) -> RunOutcome:
    """
    Run ``cfg`` (its method, its t_end) as separate ROS processes and record a bag.

    :param out_dir: the bag goes to ``out_dir/<method>``, logs to ``out_dir/logs``.
    :param progress: called with (method, t_s, t_end_s) about every 0.2 s.
    :raises RunError: if a process fails or the run does not finish in time.
    """
    method = cfg.controller.method
    bag_dir = out_dir / method
    log_dir = out_dir / 'logs'
    log_dir.mkdir(parents=True, exist_ok=True)
    params_file = out_dir / f'{method}_params.yaml'
    params_file.write_text(yaml.safe_dump(run_params(cfg, bag_dir, realtime),
                                          sort_keys=False))
    t_end = cfg.experiment.t_end_s
    n_steps = steps_for(t_end, cfg.plant.control_period_ns)
    limit = timeout_s if timeout_s is not None else (
        t_end + 60.0 if realtime else 60.0 + 10.0 * t_end)
    env = ros_environment()
    procs: dict[str, tuple[subprocess.Popen[bytes], Path]] = {}
    started = time.monotonic()
    try:
        for name, module in (('recorder', 'hyst_lab.recorder_node'),
                             ('controller', 'adaptive_ctrl.controller_node'),
                             ('plant', 'hyst_sim.plant_node')):
            log_path = log_dir / f'{method}_{name}.log'
            with open(log_path, 'wb') as log:
                procs[name] = (_start(module, params_file, log, env), log_path)
        plant, plant_log = procs['plant']
        while plant.poll() is None:
            for name, (proc, log_path) in procs.items():
                if name != 'plant' and proc.poll() is not None:
                    raise RunError(f'{name} exited early with code {proc.returncode}; log '
                                   f'{log_path}:\n{_tail(log_path)}')
            elapsed = time.monotonic() - started
            if elapsed > limit:
                raise RunError(f'run of {method} did not finish within {limit:.0f} s; plant '
                               f'log {plant_log}:\n{_tail(plant_log)}')
            if progress is not None:
                progress(method, _progress_from_log(plant_log, t_end), t_end)
            time.sleep(POLL_S)
        if plant.returncode != 0:
            raise RunError(f'plant exited with code {plant.returncode}; log {plant_log}:\n'
                           f'{_tail(plant_log)}')
        for name in ('controller', 'recorder'):
            proc, log_path = procs[name]
            code = _stop(proc, name, log_path)
            if code != 0:
                raise RunError(f'{name} exited with code {code}; log {log_path}:\n'
                               f'{_tail(log_path)}')
    finally:
        # On an error or Ctrl-C: stop what still runs with SIGINT (the recorder last, so that
        # it closes its bag with everything the others sent), SIGKILL only if that fails.
        for name in ('plant', 'controller', 'recorder'):
            if name in procs and procs[name][0].poll() is None:
                _interrupt(procs[name][0])
    if progress is not None:
        progress(method, t_end, t_end)
    return RunOutcome(method, bag_dir, log_dir, params_file, time.monotonic() - started,
                      n_steps)


def _progress_from_log(plant_log: Path, t_end_s: float) -> float:
    """Return the simulated time reached: the plant's last 'sim time' log line."""
    try:
        with open(plant_log, 'rb') as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            tail = f.read().decode(errors='replace')
    except OSError:
        return 0.0
    marks = [line.rsplit('sim time ', 1)[1].split()[0] for line in tail.splitlines()
             if 'sim time ' in line]
    if not marks:
        return 0.0
    try:
        return min(float(marks[-1]), t_end_s)
    except ValueError:
        return 0.0
