"""
Measurements of the node layer: ping-pong, lockstep pair, real-time loop jitter.

Each function starts its ROS processes itself, with Fast DDS on the project's loopback profile
(``config/fastdds_loopback.xml``), discovery limited to this host and a ROS domain of its own
(102..232, derived from the caller's pid, outside the test fixtures' 1..101), and returns plain
numbers, so that a ``hyst bench`` can call them:

- :func:`measure_pingpong`: round trips/s of a bare rclpy two-process ping-pong with the
  message types and QoS of the lockstep loop (JointState out, Float64MultiArray back,
  reliable keep-last ``qos_depth``).
- :func:`measure_lockstep`: steps/s of plant and controller processes in lockstep (the plant
  reports the wall time from its t = 0 state to its last step).
- :func:`measure_realtime`: period error of the controller's real-time loop and, beside it, of a
  bare rclpy timer at the same rate.

``python -m hyst_lab.bench.nodes [pingpong|lockstep|realtime] ...`` prints JSON; the
``_ping``/``_pong``/``_rclpy_timer`` roles are the child processes.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

import argparse
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any

from adaptive_ctrl.methods import BY_NAME, PROPOSED
from hyst_node_common.dds_env import dds_env, loopback_profile
from hyst_node_common.param_file import default_param_file, load_param_file
from hyst_node_common.timeconv import NS_PER_S, s_to_ns

BENCH_DOMAINS = range(102, 233)
WARMUP = 200
MATCH_TIMEOUT_S = 20.0
RESULT_PREFIX = 'RESULT '
PLANT_MODULE = 'hyst_sim.plant_node'
CONTROLLER_MODULE = 'adaptive_ctrl.controller_node'
PING_PERIOD_NS = 1_000_000  # the ping's header stamps advance 1 ms per message
STEPS_RE = re.compile(r'(\d+) steps in ([0-9.eE+-]+) s of wall time')


def hyst_run_command(out: Path, t_end_s: float, *extra: str) -> list[str]:
    """Return the argv of a recorded ``hyst run`` of the proposed method into ``out``."""
    return [
        sys.executable,
        '-m',
        'hyst_lab.cli',
        'run',
        '--method',
        BY_NAME[PROPOSED].short_name,
        '--t-end',
        repr(t_end_s),
        '--out',
        str(out),
        *extra,
    ]


# -- environment ------------------------------------------------------------------------------
def bench_domain_id() -> int:
    """Return a ROS domain id for this caller's measurements (102..232)."""
    return BENCH_DOMAINS[os.getpid() % len(BENCH_DOMAINS)]


def bench_env(domain_id: int | None = None) -> dict[str, str]:
    """Return the environment for a measured process: loopback DDS, own domain."""
    env = dds_env(loopback_profile(), bench_domain_id() if domain_id is None else domain_id)
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    return env


def _start(args: Sequence[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    out = log.open('wb')
    return subprocess.Popen(
        [sys.executable, *args],
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=out,
        stderr=subprocess.STDOUT,
    )


def _start_node(
    module: str,
    params: dict[str, str],
    env: dict[str, str],
    log: Path,
    params_file: str | None = None,
) -> subprocess.Popen[bytes]:
    """Start ``python -m module --ros-args [--params-file F] -p name:=value ...``."""
    ros_args = ['--params-file', params_file] if params_file is not None else []
    for name, value in params.items():
        ros_args += ['-p', f'{name}:={value}']
    return _start(['-m', module, '--ros-args', *ros_args], env, log)


def _stop(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> None:
    """Stop a process that this module started: SIGINT, then SIGKILL."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _result(log: Path) -> dict[str, Any]:
    for line in log.read_text(errors='replace').splitlines():
        if line.startswith(RESULT_PREFIX):
            return dict(json.loads(line[len(RESULT_PREFIX) :]))
    raise RuntimeError(f'no result in {log}:\n{log.read_text(errors="replace")[-3000:]}')


def _qos_depth() -> int:
    return int(load_param_file(default_param_file())['/plant']['qos_depth'])


# -- ping-pong ---------------------------------------------------------------------------------
def measure_pingpong(n: int, executor: str = 'single') -> float:
    """
    Return round trips/s of a two-process rclpy ping-pong (JointState -> Float64MultiArray).

    :param n: round trips timed (after a warm-up of ``WARMUP``).
    :param executor: ``single`` (rclpy's SingleThreadedExecutor: the bare baseline) or
        ``lean`` (:class:`~hyst_node_common.lean_executor.LeanExecutor`).
    """
    env = bench_env()
    with tempfile.TemporaryDirectory(prefix='hyst-pingpong-') as tmp:
        logs = Path(tmp)
        module = 'hyst_lab.bench.nodes'
        pong = _start(['-m', module, '_pong', '--executor', executor], env, logs / 'pong')
        ping = _start(
            ['-m', module, '_ping', '--executor', executor, '--n', str(n)], env, logs / 'ping'
        )
        try:
            ping.wait(timeout=MATCH_TIMEOUT_S + n / 100.0)
        finally:
            _stop(ping)
            _stop(pong)
        return float(_result(logs / 'ping')['roundtrips_per_s'])


@contextmanager
def _child_node(
    name: str, kind: str = 'single', *, stop_on_sigint: bool = True
) -> Iterator[tuple[Any, Any, list[bool]]]:
    """
    Yield ``(node, executor, stop)`` of a child role: its own context, node and executor.

    With ``stop_on_sigint`` SIGINT sets ``stop[0]`` (rclpy's signal handlers are not installed)
    instead of raising; the executor, node and context are shut down on the way out.
    :param kind: the executor, ``single`` (rclpy's SingleThreadedExecutor) or ``lean``.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import try_shutdown

    from hyst_node_common.lean_executor import LeanExecutor

    stop = [False]
    options: dict[str, Any] = {}
    if stop_on_sigint:
        signal.signal(signal.SIGINT, lambda s, f: stop.__setitem__(0, True))
        options['signal_handler_options'] = SignalHandlerOptions.NO
    context = Context()
    rclpy.init(context=context, **options)
    node = rclpy.create_node(name, context=context)
    ex = (
        LeanExecutor(context=context)
        if kind == 'lean'
        else SingleThreadedExecutor(context=context)
    )
    try:
        yield node, ex, stop
    finally:
        ex.shutdown()
        node.destroy_node()
        try_shutdown(context=context)


def _spin_until_stopped(ex: Any, stop: list[bool]) -> None:
    while not stop[0]:
        ex.spin_once(timeout_sec=0.05)


def _ping_main(n: int, kind: str) -> int:
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from hyst_node_common.qos import reliable_qos
    from hyst_node_common.topics import COMMAND_TOPIC, STATE_TOPIC

    with _child_node('bench_ping', kind, stop_on_sigint=False) as (node, ex, _):
        qos = reliable_qos(_qos_depth())
        got = [0]
        node.create_subscription(
            Float64MultiArray, COMMAND_TOPIC, lambda m: got.__setitem__(0, got[0] + 1), qos
        )
        pub = node.create_publisher(JointState, STATE_TOPIC, qos)
        ex.add_node(node)
        deadline = time.monotonic() + MATCH_TIMEOUT_S
        while pub.get_subscription_count() < 1 or node.count_publishers(COMMAND_TOPIC) < 1:
            if time.monotonic() > deadline:
                raise RuntimeError('ping: no pong matched')
            ex.spin_once(timeout_sec=0.01)
        time.sleep(0.2)
        msg = JointState(name=['joint1'], position=[0.0], velocity=[0.0], effort=[0.0])
        t0 = 0.0
        for k in range(n + WARMUP):
            if k == WARMUP:
                t0 = time.perf_counter()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * PING_PERIOD_NS, NS_PER_S)
            msg.position[0] = float(k)
            want = got[0] + 1
            pub.publish(msg)
            while got[0] < want:
                ex.spin_once(timeout_sec=1.0)
        elapsed = time.perf_counter() - t0
        print(RESULT_PREFIX + json.dumps({'roundtrips_per_s': n / elapsed, 'n': n}), flush=True)
    return 0


def _pong_main(kind: str) -> int:
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from hyst_node_common.qos import reliable_qos
    from hyst_node_common.topics import COMMAND_TOPIC, STATE_TOPIC

    with _child_node('bench_pong', kind) as (node, ex, stop):
        qos = reliable_qos(_qos_depth())
        pub = node.create_publisher(Float64MultiArray, COMMAND_TOPIC, qos)
        reply = Float64MultiArray(data=[0.0])

        def on_state(msg: Any) -> None:
            reply.data = [msg.position[0]]
            pub.publish(reply)

        node.create_subscription(JointState, STATE_TOPIC, on_state, qos)
        ex.add_node(node)
        _spin_until_stopped(ex, stop)
    return 0


# -- lockstep pair -----------------------------------------------------------------------------
def measure_lockstep(n_steps: int, config_path: str | Path | None = None) -> float:
    """
    Return steps/s of a lockstep plant + controller pair in separate processes.

    :param n_steps: steps of the run (the plant's ``stop_after_steps``).
    :param config_path: parameter file for both nodes (default: the packaged paper.yaml).
    """
    env = bench_env()
    path = str(default_param_file() if config_path is None else config_path)
    with tempfile.TemporaryDirectory(prefix='hyst-lockstep-') as tmp:
        logs = Path(tmp)
        ctrl = _start_node(
            CONTROLLER_MODULE,
            {'use_sim_time': 'true', 'time_source': 'lockstep'},
            env,
            logs / 'controller',
            params_file=path,
        )
        plant = _start_node(
            PLANT_MODULE,
            {'mode': 'lockstep', 'stop_after_steps': str(n_steps)},
            env,
            logs / 'plant',
            params_file=path,
        )
        try:
            plant.wait(timeout=MATCH_TIMEOUT_S + n_steps / 50.0)
        finally:
            _stop(plant)
            _stop(ctrl)
        text = (logs / 'plant').read_text(errors='replace')
        match = STEPS_RE.search(text)
        if match is None:
            raise RuntimeError(
                f'plant reported no step rate:\n{text[-3000:]}\n'
                + (logs / 'controller').read_text(errors='replace')[-3000:]
            )
        return int(match.group(1)) / float(match.group(2))


# -- real time ---------------------------------------------------------------------------------
def measure_realtime(
    duration_s: float, rate_hz: float, priority: int | None = None
) -> dict[str, Any]:
    """
    Return the period statistics of the controller's real-time loop and of a bare rclpy timer.

    Plant and controller run in real time (``control_period_s`` = 1/``rate_hz`` for both
    1/``rate_hz``) for ``duration_s``, a bare rclpy timer process at ``rate_hz`` beside them.
    Keys: ``rt_period_error_p50_ms``, ``rt_period_error_p99_ms``, ``rt_period_error_max_ms``,
    ``rt_periods_over_2x``, ``rt_sched_fifo``, the same with ``rclpy_timer_`` instead of
    ``rt_``, the plant's ``plant_late_periods`` (periods integrated late, to catch up with wall
    time) and ``plant_watchdog_trips_after_start`` (watchdog trips once commands flowed).
    ``priority`` overrides both nodes' ``realtime_priority`` (0: no SCHED_FIFO, as where it is
    not permitted).
    """
    env = bench_env()
    period_s = 1.0 / rate_hz
    common = {'control_period_s': repr(period_s)}
    if priority is not None:
        common['realtime_priority'] = str(priority)
    with tempfile.TemporaryDirectory(prefix='hyst-realtime-') as tmp:
        logs = Path(tmp)
        plant = _start_node(PLANT_MODULE, {'mode': 'realtime', **common}, env, logs / 'plant')
        ctrl = _start_node(CONTROLLER_MODULE, common, env, logs / 'controller')
        bare = _start(
            ['-m', 'hyst_lab.bench.nodes', '_rclpy_timer', '--rate', str(rate_hz)],
            env,
            logs / 'timer',
        )
        try:
            time.sleep(duration_s)
        finally:
            for proc in (plant, ctrl, bare):  # the plant first: no watchdog trip at the end
                _stop(proc)
        ctrl_stats = _loop_stats(logs / 'controller')
        plant_text = (logs / 'plant').read_text(errors='replace')
        plant_stats = _loop_stats(logs / 'plant')
        timer_stats = _result(logs / 'timer')
    out: dict[str, Any] = {}
    for key in (
        'period_error_p50_ms',
        'period_error_p99_ms',
        'period_error_max_ms',
        'periods_over_2x',
        'sched_fifo',
        'periods',
    ):
        out[f'rt_{key}'] = ctrl_stats.get(key)
        out[f'rclpy_timer_{key}'] = timer_stats.get(key)
    out['plant_late_periods'] = plant_stats.get('late_periods')
    # The watchdog holds zero until the first command; trips after that one are spurious.
    released = plant_text.split('watchdog released', 1)
    out['plant_watchdog_trips_after_start'] = (
        released[1].count('commanding zero (watchdog)') if len(released) == 2 else None
    )
    return out


def _loop_stats(log: Path) -> dict[str, Any]:
    from hyst_lab.analysis.realtime_verdict import loop_stats

    stats = loop_stats(log)
    if stats is None:
        text = log.read_text(errors='replace')
        raise RuntimeError(f'no loop statistics in {log}:\n{text[-3000:]}')
    return stats


def _rclpy_timer_main(rate_hz: float) -> int:
    from hyst_node_common.loop_monitor import period_stats

    with _child_node('bench_rclpy_timer') as (node, ex, stop):
        stamps: list[int] = []
        node.create_timer(1.0 / rate_hz, lambda: stamps.append(time.monotonic_ns()))
        ex.add_node(node)
        _spin_until_stopped(ex, stop)
        stats = period_stats(stamps, len(stamps), s_to_ns(1.0 / rate_hz), sched_fifo=False)
        print(RESULT_PREFIX + json.dumps(stats), flush=True)
    return 0


# -- command line ------------------------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    """Run one measurement (or a child role) and print JSON."""
    parser = argparse.ArgumentParser(prog='python -m hyst_lab.bench.nodes')
    parser.add_argument(
        'what', choices=['pingpong', 'lockstep', 'realtime', '_ping', '_pong', '_rclpy_timer']
    )
    parser.add_argument('--n', type=int, default=5000)
    parser.add_argument('--executor', default='single', choices=['single', 'lean'])
    parser.add_argument('--config', default=None)
    parser.add_argument('--duration', type=float, default=30.0)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--priority', type=int, default=None)
    args = parser.parse_args(argv)
    if args.what == '_ping':
        return _ping_main(args.n, args.executor)
    if args.what == '_pong':
        return _pong_main(args.executor)
    if args.what == '_rclpy_timer':
        return _rclpy_timer_main(args.rate)
    if args.what == 'pingpong':
        result: dict[str, Any] = {
            'pingpong_roundtrips_per_s': measure_pingpong(args.n, args.executor),
            'executor': args.executor,
        }
    elif args.what == 'lockstep':
        result = {'lockstep_steps_per_s': measure_lockstep(args.n, args.config)}
    else:
        result = measure_realtime(args.duration, args.rate, args.priority)
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
