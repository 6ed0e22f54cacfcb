"""
``hyst bench``: the project's speed figures, measured in one run on the machine it runs on.

Every figure is measured here, now, by this process and the processes it starts (DDS on the
project's loopback profile, ROS domains of their own), so the ratios compare numbers taken
under the same load. Keys (JSON with ``--json``):

- ``offline_compile_s``: compiling every numba kernel in a fresh process with an empty cache;
  ``offline_cache_load_s``: loading them from the on-disk cache (what a second run pays).
- ``offline_rt_factor``: one 20 s paper run through the compiled kernel, simulated seconds per
  wall second, compile excluded; ``interpreted_rt_factor``: the same run with the same code in
  the Python interpreter (``NUMBA_DISABLE_JIT=1``, ``hyst sim --interpreted``);
  ``offline_vs_interpreted``: their ratio.
- ``batch_rt_factor``: ``batch_runs`` runs of 20 s in one parallel batch call (metrics mode),
  aggregate simulated seconds per wall second, the best of ``batch_rounds`` calls;
  ``batch_realistic_rt_factor``: the same with the plant of config/scenarios/realistic.yaml
  (every effect at once), its calls taking turns with the nominal ones;
  ``batch_realistic_vs_nominal`` their ratio; ``batch_wall_s``, ``batch_realistic_wall_s``:
  the wall time of all the calls.
- ``pingpong_roundtrips_per_s``: a bare rclpy two-process ping-pong with the lockstep loop's
  message types and QoS; ``lockstep_steps_per_s``: plant and controller processes in lockstep;
  ``lockstep_vs_pingpong``.
- ``run_startup_s``: the wall time of ``hyst run --method cf --t-end 0.1``, command to exit.
  ``run_steps_per_s``: a 10 s ``hyst run`` (plant, controller and recorder processes), the
  plant's steps over its wall time from t = 0 to its last step; ``run_vs_pingpong``;
  ``run_wall_s``: that whole command, start-up and analysis included;
  ``run_end_to_end_steps_per_s``: its steps over ``run_wall_s``; ``run_end_to_end_vs_pingpong``.
- ``rt_period_error_{p50,p99,max}_ms``, ``rt_periods_over_2x``, ``rt_sched_fifo``: the
  controller's real-time loop at 1 kHz; the same with ``rclpy_timer_`` for a bare rclpy timer
  measured beside it.
- ``recorder_lossless_msgs_per_s``: the highest message rate the recorder took without loss.
- ``live_off_steps_per_s``, ``live_on_steps_per_s``, ``live_client_steps_per_s``: the plant's
  step rate in a lockstep ``hyst run`` (command filter, ``live_t_end_s``) without the live view,
  with ``--live`` and no client, and with a client subscribed to every channel from the start
  (:mod:`hyst_lab.bench.live`), interleaved, medians of ``live_repeats`` rounds;
  ``live_on_vs_off``, ``live_client_vs_off``: their ratios to the run without;
  ``live_{off,on,client}_recorder_cpu_s``: the recorder process's CPU time in those runs (its
  every thread, the view's included); ``live_rounds``: each run; ``live_dropped``: messages the
  view dropped in those runs; ``live_client_messages``: what the client received in the last
  one (``live_passed_on`` of ``live_offered`` after the rate limits, plus the named signals and
  the view's counters).
- ``rt_rms_e1``, ``rt_bounded``, ``rt_held``: a 20 s real-time paper run at 1 kHz with recording,
  through ``hyst run --realtime`` (``rt_held``: its loops held the rate, exit 0 rather than 3);
  ``rt_cpu_per_period_ms``: CPU time per control period of the plant, controller and recorder
  processes in that run (every thread); ``rt_cores_used``: their sum as cores;
  ``rt_max_rate_hz``: the highest of 1000, 500, 250, 200 Hz at which the paper run tracks
  (bounded, rms e_1 within 1.5x the lockstep run at that rate, which equals ``hyst sim``);
  ``rt_max_held_rate_hz``: the highest at which it also held its rate; ``rt_rates``: each
  rate tried, with its rms e_1, the lockstep rms and the verdict.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import json
import os
from pathlib import Path
import platform
import subprocess
import sys
import tempfile
import time
from typing import Any

PAPER_T_END_S = 20.0
STARTUP_T_END_S = 0.1  # run_startup_s: the shortest run, start-up and shutdown alone
END_TO_END_T_END_S = 10.0  # run_end_to_end_vs_pingpong: a 10 s run, command to exit
SECTIONS = (
    'offline',
    'batch',
    'pingpong',
    'lockstep',
    'run',
    'realtime',
    'recorder',
    'rt_run',
    'live',
)
RT_RATES_HZ = (1000.0, 500.0, 250.0, 200.0)
RT_TRACK_FACTOR = 1.5  # tracks: rms e_1 within this factor of the lockstep run at that rate


def machine_facts() -> dict[str, Any]:
    """Return what the figures depend on: CPU, cores, kernel, Python and library versions."""
    from importlib import metadata

    cpu = platform.processor()
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    versions: dict[str, str | None] = {}
    for dist in ('numpy', 'numba', 'ros-jazzy-rclpy', 'mcap', 'rosbags'):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    return {
        'cpu': cpu,
        'cpu_count': os.cpu_count(),
        'kernel': platform.release(),
        'python': platform.python_version(),
        'versions': versions,
    }


def _compile_in_fresh_process() -> float:
    """Return the seconds a fresh interpreter with an empty numba cache takes to compile."""
    code = 'from hyst_lab.offline.fastsim import warm_up; print(warm_up())'
    with tempfile.TemporaryDirectory(prefix='hyst-numba-cache-') as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run(
            [sys.executable, '-c', code],
            env=env,
            check=True,
            capture_output=True,
            text=True,
            timeout=600,
        )
    return float(out.stdout.strip().splitlines()[-1])


def _interpreted_run_s() -> float:
    """Return the wall seconds of the 20 s paper run with numba's JIT disabled (a subprocess)."""
    code = (
        'import time; from hyst_lab.offline.fastsim import simulate_fast; '
        'from hyst_lab.offline.params import load_run_config; cfg = load_run_config(); '
        f'start = time.perf_counter(); run = simulate_fast(cfg, {PAPER_T_END_S!r}); '
        'assert run.completed; print(time.perf_counter() - start)'
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT='1')
    out = subprocess.run(
        [sys.executable, '-c', code], env=env, check=True, capture_output=True, text=True,
        timeout=600,
    )  # fmt: skip
    return float(out.stdout.strip().splitlines()[-1])


def bench_offline() -> dict[str, Any]:
    """Return compile time, compiled and interpreted real-time factors of the 20 s paper run."""
    from hyst_lab.offline.fastsim import simulate_fast, warm_up
    from hyst_lab.offline.params import load_run_config

    compile_s = _compile_in_fresh_process()
    cache_s = warm_up()
    cfg = load_run_config()
    best = float('inf')
    for _ in range(5):
        start = time.perf_counter()
        fast = simulate_fast(cfg, PAPER_T_END_S)
        best = min(best, time.perf_counter() - start)
    if not fast.completed:
        raise RuntimeError('the 20 s paper run did not complete')
    interpreted_s = _interpreted_run_s()
    return {
        'offline_compile_s': compile_s,
        'offline_cache_load_s': cache_s,
        'offline_rt_factor': PAPER_T_END_S / best,
        'interpreted_rt_factor': PAPER_T_END_S / interpreted_s,
        'offline_vs_interpreted': interpreted_s / best,
    }


BATCH_ROUNDS = 3


def bench_batch(runs: int) -> dict[str, Any]:
    """
    Return the aggregate real-time factor of batch calls of ``runs`` 20 s runs.

    Nominal (every plant effect off) and the plant of config/scenarios/realistic.yaml
    (``batch_realistic_*``, its ratio to nominal) take turns, :data:`BATCH_ROUNDS` calls each;
    each rate is its best call, so a slow spell of the machine does not fall on one side of
    the ratio only.
    """
    from adaptive_ctrl.methods import DSC
    from hyst_lab.offline.fastsim import simulate_batch_metrics, warm_up
    from hyst_lab.offline.params import load_run_config
    from hyst_node_common.param_file import default_param_file

    warm_up()
    out: dict[str, Any] = {'batch_runs': runs, 'batch_rounds': BATCH_ROUNDS}
    scenario = default_param_file().parent / 'scenarios' / 'realistic.yaml'
    members = {}
    for key, path in (('batch', None), ('batch_realistic', scenario)):
        cfg = load_run_config(path)
        members[key] = [cfg if r % 2 == 0 else cfg.with_method(DSC) for r in range(runs)]
        simulate_batch_metrics(members[key][:2], 0.01)  # compiled for this plant before the clock
    walls: dict[str, list[float]] = {key: [] for key in members}
    for _ in range(BATCH_ROUNDS):
        for key, cfgs in members.items():
            start = time.perf_counter()
            metrics = simulate_batch_metrics(cfgs, PAPER_T_END_S)
            walls[key].append(time.perf_counter() - start)
            if not all(m['completed'] for m in metrics):
                raise RuntimeError(f'a {key} member did not complete')
    for key, wall in walls.items():
        out[f'{key}_wall_s'] = sum(wall)
        out[f'{key}_rt_factor'] = runs * PAPER_T_END_S / min(wall)
    out['batch_realistic_vs_nominal'] = out['batch_realistic_rt_factor'] / out['batch_rt_factor']
    return out


def bench_pingpong(n: int) -> dict[str, Any]:
    """Return the bare rclpy ping-pong round trips per second."""
    from hyst_lab.bench.nodes import measure_pingpong

    return {'pingpong_roundtrips_per_s': measure_pingpong(n)}


def bench_lockstep(n_steps: int) -> dict[str, Any]:
    """Return plant + controller lockstep steps per second (separate processes)."""
    from hyst_lab.bench.nodes import measure_lockstep

    return {'lockstep_steps_per_s': measure_lockstep(n_steps)}


def _plant_step_rate(log: Path) -> tuple[int, float]:
    """Return (steps, steps per wall second) the plant reported from its t = 0 to its last step."""
    from hyst_lab.bench.nodes import STEPS_RE

    match = STEPS_RE.search(log.read_text(errors='replace'))
    if match is None:
        raise RuntimeError(f'{log}: the plant reported no step rate')
    steps, wall_s = int(match.group(1)), float(match.group(2))
    return steps, steps / wall_s


def _timed_run(out: Path, t_end_s: float) -> float:
    """Return the wall time of one recorded ``hyst run`` into ``out``, command to exit."""
    from hyst_lab.bench.nodes import hyst_run_command

    start = time.perf_counter()
    proc = subprocess.run(
        hyst_run_command(out, t_end_s), capture_output=True, text=True, timeout=600, check=False
    )
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f'hyst run failed ({proc.returncode}):\n{proc.stderr[-3000:]}')
    return wall


def bench_run(t_end_s: float, startup_t_end_s: float = STARTUP_T_END_S) -> dict[str, Any]:
    """
    Return the start-up and the step rates of a full recorded ``hyst run`` (command filter).

    ``run_startup_s`` is the whole command for ``startup_t_end_s`` of simulated time (process
    starts, domain check, discovery, shutdown, analysis). Of the ``t_end_s`` run,
    ``run_steps_per_s`` is the plant's own report (steps over the wall time from its t = 0
    state to its last step, with controller and recorder running) and
    ``run_end_to_end_steps_per_s`` the steps over ``run_wall_s``, the whole command.
    """
    with tempfile.TemporaryDirectory(prefix='hyst-bench-run-') as tmp:
        startup = _timed_run(Path(tmp) / 'startup', startup_t_end_s)
        out = Path(tmp) / 'run'
        wall = _timed_run(out, t_end_s)
        logs = sorted(out.rglob('*_plant.log'))
        if not logs:
            raise RuntimeError(f'hyst run left no plant log in {out}')
        steps, rate = _plant_step_rate(logs[0])
    return {
        'run_startup_t_end_s': startup_t_end_s,
        'run_startup_s': startup,
        'run_t_end_s': t_end_s,
        'run_steps': steps,
        'run_steps_per_s': rate,
        'run_wall_s': wall,
        'run_end_to_end_steps_per_s': steps / wall,
    }


def bench_realtime(duration_s: float) -> dict[str, Any]:
    """Return the 1 kHz real-time loop's period statistics and a bare rclpy timer's."""
    from hyst_lab.bench.nodes import measure_realtime

    result = measure_realtime(duration_s, 1000.0)
    result['rt_duration_s'] = duration_s
    return result


def _period_config(path: Path, rate_hz: float) -> Path:
    period = 1.0 / rate_hz
    path.write_text(
        ''.join(
            f'{section}:\n  ros__parameters:\n    control_period_s: {period!r}\n'
            for section in ('/plant', '/controller')
        )
    )
    return path


def _hyst_json(args: Sequence[str], timeout_s: float) -> tuple[int, dict[str, Any], str]:
    proc = subprocess.run(
        [sys.executable, '-m', 'hyst_lab.cli', *args, '--json'],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )
    try:
        data = json.loads(proc.stdout)
    except json.JSONDecodeError:
        data = {}
    if isinstance(data, list):
        data = data[0]
    return proc.returncode, data, proc.stderr


def _rt_paper_run(tmp: Path, rate_hz: float, t_end_s: float) -> dict[str, Any]:
    """Run the paper's example in real time at ``rate_hz`` and the lockstep reference."""
    from adaptive_ctrl.methods import BY_NAME, PROPOSED
    from hyst_lab.analysis.realtime_verdict import read_mark
    from hyst_lab.bag import open_bag

    config = _period_config(tmp / f'rate_{rate_hz:g}.yaml', rate_hz)
    method = BY_NAME[PROPOSED].short_name
    common = ['--config', str(config), '--method', method, '--t-end', repr(t_end_s)]
    code, lockstep, err = _hyst_json(['sim', *common], 600.0)
    if code != 0:
        raise RuntimeError(f'hyst sim failed ({code}):\n{err[-3000:]}')
    out = tmp / f'rt_{rate_hz:g}'
    code, result, err = _hyst_json(
        ['run', '--realtime', *common, '--out', str(out)], t_end_s + 300.0
    )
    if code not in (0, 1, 3):
        raise RuntimeError(f'hyst run --realtime failed ({code}):\n{err[-3000:]}')
    mark = read_mark(open_bag(out / PROPOSED).custom_data) or {}
    rms, ref = result.get('rms_e1'), lockstep.get('rms_e1')
    tracks = bool(
        result.get('bounded')
        and rms is not None
        and ref is not None
        and rms <= RT_TRACK_FACTOR * ref
    )
    return {
        'rate_hz': rate_hz,
        'rms_e1': rms,
        'lockstep_rms_e1': ref,
        'bounded': bool(result.get('bounded')),
        'tracks': tracks,
        'held': code != 3 and bool(mark.get('held', False)),
        'exit_code': code,
        'cpu_per_period_ms': {
            name: (stats or {}).get('cpu_per_period_ms')
            for name, stats in (mark.get('nodes') or {}).items()
        },
        'cores_used': mark.get('cores_used'),
        'problems': mark.get('problems', []),
    }


def bench_rt_run(t_end_s: float, rates_hz: Sequence[float] = RT_RATES_HZ) -> dict[str, Any]:
    """
    Return the real-time paper run at 1 kHz and the highest rate at which it tracks.

    The rates are tried from the highest down until one tracks and holds its rate; the first
    (1 kHz) gives the ``rt_*`` figures of the paper's example.
    """
    tried: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix='hyst-bench-rt-') as tmp:
        for rate in sorted(rates_hz, reverse=True):
            tried.append(_rt_paper_run(Path(tmp), rate, t_end_s))
            if tried[-1]['tracks'] and tried[-1]['held']:
                break
    first = tried[0]
    return {
        'rt_t_end_s': t_end_s,
        'rt_rate_hz': first['rate_hz'],
        'rt_rms_e1': first['rms_e1'],
        'rt_bounded': first['bounded'],
        'rt_held': first['held'],
        'rt_cpu_per_period_ms': first['cpu_per_period_ms'],
        'rt_cores_used': first['cores_used'],
        'rt_max_rate_hz': next((t['rate_hz'] for t in tried if t['tracks']), None),
        'rt_max_held_rate_hz': next(
            (t['rate_hz'] for t in tried if t['tracks'] and t['held']), None
        ),
        'rt_rates': tried,
    }


def bench_recorder() -> dict[str, Any]:
    """Return the highest message rate the recorder takes without losing a message."""
    from hyst_lab.bench.recorder import measure_recorder_lossless

    return {'recorder_lossless_msgs_per_s': measure_recorder_lossless()}


def bench_live(t_end_s: float, repeats: int) -> dict[str, Any]:
    """Return the lockstep run's step rate without and with the live view (and a client)."""
    from hyst_lab.bench.live import measure_live

    return measure_live(t_end_s, repeats)


def run_bench(
    sections: Sequence[str],
    *,
    quick: bool = False,
    rt_duration_s: float = 60.0,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """
    Measure the chosen ``sections`` (of :data:`SECTIONS`) and return every figure.

    ``quick`` shrinks every measurement (for a smoke test; its figures are not the ones to quote).
    """
    say = log or (lambda text: None)
    result: dict[str, Any] = {'machine': machine_facts(), 'quick': quick}
    steps: dict[str, Callable[[], dict[str, Any]]] = {
        'offline': bench_offline,
        'batch': lambda: bench_batch(20 if quick else 400),
        'pingpong': lambda: bench_pingpong(500 if quick else 5000),
        'lockstep': lambda: bench_lockstep(500 if quick else 20000),
        'run': lambda: bench_run(0.5 if quick else END_TO_END_T_END_S),
        'realtime': lambda: bench_realtime(2.0 if quick else rt_duration_s),
        'recorder': bench_recorder,
        'rt_run': lambda: bench_rt_run(
            6.0 if quick else PAPER_T_END_S, (200.0,) if quick else RT_RATES_HZ
        ),
        'live': lambda: bench_live(0.5 if quick else PAPER_T_END_S, 1 if quick else 3),
    }
    for name in sections:
        if name not in steps:
            raise ValueError(f'unknown bench section {name!r} (one of {", ".join(SECTIONS)})')
        say(f'hyst bench: {name} ...')
        start = time.perf_counter()
        result.update(steps[name]())
        say(f'hyst bench: {name} done in {time.perf_counter() - start:.1f} s')
    ping = result.get('pingpong_roundtrips_per_s')
    if ping:
        for key, ratio in (
            ('lockstep_steps_per_s', 'lockstep_vs_pingpong'),
            ('run_steps_per_s', 'run_vs_pingpong'),
            ('run_end_to_end_steps_per_s', 'run_end_to_end_vs_pingpong'),
        ):
            if key in result:
                result[ratio] = result[key] / ping
    return result


def format_bench(result: dict[str, Any]) -> str:
    """Return the figures as an aligned two-column table."""
    rows = [(k, v) for k, v in result.items() if k not in ('machine',)]
    width = max(len(k) for k, _ in rows)
    lines = [f'machine: {json.dumps(result.get("machine"))}']
    for key, value in rows:
        text = f'{value:.4g}' if isinstance(value, float) else str(value)
        lines.append(f'{key.ljust(width)}  {text}')
    return '\n'.join(lines)
