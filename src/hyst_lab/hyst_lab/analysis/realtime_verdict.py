"""
Whether a real-time run held its rate: the nodes' loop statistics turned into a verdict.

Each real-time node logs its loop statistics at stop (``real-time loop stats: {json}``, see
:class:`hyst_node_common.realtime.RealtimeLoop` and :class:`~hyst_node_common.realtime.
LoopMonitor`). :func:`verdict` reads them from the run's logs and says what makes the run no
real-time result: a loop that could not hold its rate (more than 1 % of the deadlines of some
second missed), control stopped after repeated resets, the plant's watchdog zeroing the drive
after t = 0 (commands came late), statistics missing, or messages the recorder lost
(:func:`bag_recording_losses`, from the counts it stores in the bag). The verdict goes into the
bag's ``metadata.yaml`` as custom data (:data:`VERDICT_KEY`, JSON), so that ``hyst analyze``
marks the run later too. ROS-free.
"""

from __future__ import annotations

from collections.abc import Mapping
import json
import math
import os
from pathlib import Path
from typing import Any

import yaml

from hyst_lab.bag.writer import METADATA_FILENAME
from hyst_node_common.realtime import LOOP_STATS_TAG
from hyst_node_common.recorder_config import RECORDING_STATS_KEY

VERDICT_KEY = 'hyst.realtime_verdict'
LOOP_NODES = ('plant', 'controller')
# By CPU, a rate is holdable when the run's processes together need at most this share of the
# machine's cores at that rate (the rest is left to the middleware's wake-ups, the kernel and
# other processes; measured: see docs/realtime.md).
CPU_SHARE_HOLDABLE = 0.5
STANDARD_RATES_HZ = (5000.0, 2000.0, 1000.0, 500.0, 250.0, 200.0, 100.0, 50.0, 20.0, 10.0)


def loop_stats(log_path: Path) -> dict[str, Any] | None:
    """Return the last loop-statistics record in a node's log, or None if it has none."""
    try:
        lines = log_path.read_text(errors='replace').splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        _, tag, rest = line.partition(LOOP_STATS_TAG)
        if tag:
            try:
                stats = json.loads(rest)
            except json.JSONDecodeError:
                return None
            return stats if isinstance(stats, dict) else None
    return None


def recording_losses(stats: Mapping[str, Any] | None) -> str | None:
    """
    Say what the recorder lost (skipped publisher sequence numbers), None if nothing.

    Those messages were published but dropped before the recorder took them (a DDS history of
    ``qos_depth`` overflowed while it could not keep up): the bag has holes there.
    """
    if not stats:
        return None
    lost_counts, written_counts = stats.get('lost', {}), stats.get('written', {})
    for name, counts in (('lost', lost_counts), ('written', written_counts)):
        if not isinstance(counts, dict):
            return f"the bag's {RECORDING_STATS_KEY} cannot be read: {name} is not a mapping"
        for topic, n in counts.items():
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                return (
                    f"the bag's {RECORDING_STATS_KEY} cannot be read: {name} {topic} = {n!r} "
                    'is not a count'
                )
    lost = {str(t): n for t, n in lost_counts.items() if n > 0}
    if not lost:
        return None
    written = sum(written_counts.get(t, 0) for t in lost)
    total = sum(lost.values())
    per_topic = ', '.join(f'{t}={n}' for t, n in lost.items())
    return (
        f'the recorder lost {total} of {total + written} messages of {", ".join(lost)} before '
        f'it could take them (their DDS histories overflowed; the bag has holes there): '
        f'{per_topic}'
    )


def bag_recording_losses(custom_data: Mapping[str, str]) -> str | None:
    """Say what the recorder of a bag lost (its :data:`RECORDING_STATS_KEY` entry), else None."""
    stats = custom_json(custom_data, RECORDING_STATS_KEY)
    return stats if isinstance(stats, str) else recording_losses(stats)


def custom_json(custom_data: Mapping[str, str], key: str) -> dict[str, Any] | str | None:
    """
    Return the JSON object of a bag's custom data entry ``key``.

    None if the bag has no such entry; a sentence saying what is wrong if it is not a JSON
    object.
    """
    text = custom_data.get(key)
    if text is None:
        return None
    try:
        found = json.loads(text)
    except json.JSONDecodeError:
        return f"the bag's {key} is not valid JSON"
    return found if isinstance(found, dict) else f"the bag's {key} is not a JSON object"


def _problems(node: str, stats: Mapping[str, Any] | None) -> list[str]:
    if stats is None:
        return [f'no loop statistics from the {node} (its log has no "{LOOP_STATS_TAG}" line)']
    out: list[str] = []
    if stats.get('overloaded'):
        rate = float(stats.get('rate_hz', 0.0))
        worst = 100.0 * float(stats.get('worst_window_miss_fraction', 0.0))
        out.append(
            f'the {node} could not hold {rate:g} Hz: up to {worst:.1f} % of the deadlines of a '
            f'second missed ({stats.get("deadlines_missed")} of {stats.get("deadlines")} in the '
            f'run, {stats.get("overloaded_windows")} overloaded seconds); it can hold about '
            f'{float(stats.get("holdable_hz", 0.0)):g} Hz by its tick time (p99 '
            f'{float(stats.get("tick_p99_ms", float("nan"))):.3f} ms)'
        )
    if stats.get('control_stopped'):
        out.append('the controller stopped control after repeated resets (reset_stop_count)')
    trips = int(stats.get('watchdog_trips_after_start', 0) or 0)
    if trips:
        out.append(
            f"the plant's watchdog zeroed the drive {trips} time(s) after t = 0 (no valid "
            'command for command_timeout_s)'
        )
    return out


def verdict(
    logs: Mapping[str, Path],
    extra: Mapping[str, Mapping[str, Any]] | None = None,
    losses: str | None = None,
) -> dict[str, Any]:
    """
    Return the verdict of a real-time run from the logs of its loop nodes.

    :param logs: node name (``plant``, ``controller``) -> its log file.
    :param extra: more figures per process (the recorder's CPU time per period), kept as given.
    :param losses: what the recorder lost (:func:`bag_recording_losses`), a problem if given.
    :returns: ``held`` (no problem), ``problems`` (sentences), ``nodes`` (the statistics).
    """
    nodes: dict[str, Any] = {}
    problems: list[str] = []
    for node in LOOP_NODES:
        stats = loop_stats(logs[node]) if node in logs else None
        nodes[node] = stats
        problems += _problems(node, stats)
    for name, figures in (extra or {}).items():
        nodes.setdefault(name, {}).update(figures)
    if losses is not None:
        problems.append(losses)
    out: dict[str, Any] = {'held': not problems, 'problems': problems, 'nodes': nodes}
    cpu = {n: s.get('cpu_per_period_ms') for n, s in nodes.items() if s}
    rate = next((float(s['rate_hz']) for s in nodes.values() if s and 'rate_hz' in s), 0.0)
    if rate > 0 and cpu and all(isinstance(v, (int, float)) for v in cpu.values()):
        cores = sum(float(v) for v in cpu.values()) * rate / 1e3
        n_cpu = os.cpu_count() or 1
        holdable = cpu_holdable_rate_hz(cores, rate, n_cpu)
        out.update(cores_used=cores, cpu_count=n_cpu, holdable_hz=holdable)
        if problems:
            shares = ', '.join(f'{n} {float(v):.3f}' for n, v in cpu.items())
            problems.append(
                f'the run needed {cores:.2f} of {n_cpu} cores at {rate:g} Hz (CPU ms per '
                f'period: {shares}); by CPU this machine holds about {holdable:g} Hz '
                f'(control_period_s {1.0 / holdable:g})'
            )
    return out


def _count(figures: Mapping[str, str], key: str, node: str, problems: list[str]) -> int:
    """Return the count ``key`` of a status's key-values (text), 0 if absent; note a bad one."""
    text = figures.get(key, '0')
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0 and value == int(value)):
        problems.append(f'the {node} status on /diagnostics has {key} = {text!r}, not a count')
        return 0
    return int(value)


def verdict_from_diagnostics(
    statuses: Mapping[str, Mapping[str, str]], namespace: str = '/'
) -> dict[str, Any] | None:
    """
    Return the verdict of a real-time run from its nodes' statuses on /diagnostics, or None.

    For a bag that stores no verdict (a run started by ``ros2 launch``, not ``hyst run``):
    ``statuses`` maps each status name (``<node>: simulation loop``, ...) to the key-values of
    the last one recorded, which the nodes publish once more at stop with their final counts.
    The same findings as :func:`verdict` where the statuses carry them: a loop with overloaded
    seconds, control stopped, the watchdog after t = 0. None if the arm's plant status is
    missing or says lockstep.
    :param namespace: the arm's namespace (the status names carry the nodes' full names).
    """
    prefix = namespace.rstrip('/')
    sim = statuses.get(f'{prefix}/plant: simulation loop')
    if sim is None or sim.get('mode') != 'realtime':
        return None
    command = statuses.get(f'{prefix}/plant: command input', {})
    control = statuses.get(f'{prefix}/controller: control loop')
    problems: list[str] = []
    for node, figures in (('plant', sim), ('controller', control)):
        if figures is None or 'overloaded_windows' not in figures:
            problems.append(f'no deadline figures of the {node} on /diagnostics')
            continue
        windows = _count(figures, 'overloaded_windows', node, problems)
        missed = _count(figures, 'deadlines_missed', node, problems)
        if windows:
            problems.append(
                f'the {node} could not hold {figures.get("rate_hz", "?")} Hz: {windows} '
                f'overloaded second(s), {missed} deadlines missed; it can hold about '
                f'{figures.get("holdable_hz", "?")} Hz by its tick time'
            )
    if control is not None and control.get('control_stopped') == 'true':
        problems.append('the controller stopped control after repeated resets (reset_stop_count)')
    trips = _count(command, 'watchdog_trips_after_start', 'plant', problems)
    if trips:
        problems.append(
            f"the plant's watchdog zeroed the drive {trips} time(s) after t = 0 (no valid "
            'command for command_timeout_s)'
        )
    nodes = {'plant': dict(sim), 'controller': dict(control or {})}
    return {'held': not problems, 'problems': problems, 'nodes': nodes, 'source': 'diagnostics'}


def cpu_holdable_rate_hz(cores_used: float, rate_hz: float, cpu_count: int) -> float:
    """
    Return the highest standard rate, at most ``rate_hz``, that the CPU time allows.

    The processes needed ``cores_used`` cores at ``rate_hz``; their need scales with the rate,
    and a rate is holdable when it is at most CPU_SHARE_HOLDABLE of ``cpu_count`` cores.
    """
    budget = CPU_SHARE_HOLDABLE * cpu_count
    for rate in STANDARD_RATES_HZ:
        if rate <= rate_hz and cores_used * rate / rate_hz <= budget:
            return rate
    return STANDARD_RATES_HZ[-1]


def mark_bag(bag_dir: Path, record: Mapping[str, Any]) -> bool:
    """Add the verdict to the custom data of the bag's metadata.yaml; False if it has none."""
    path = Path(bag_dir) / METADATA_FILENAME
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return False
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        return False
    custom = info.get('custom_data') or {}
    custom[VERDICT_KEY] = json.dumps(record, sort_keys=True)
    info['custom_data'] = custom
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(yaml.safe_dump(doc, sort_keys=False))
    tmp.replace(path)
    return True


def read_mark(custom_data: Mapping[str, str]) -> dict[str, Any] | None:
    """Return the verdict stored in a bag's custom data, or None if it carries none."""
    record = custom_json(custom_data, VERDICT_KEY)
    if isinstance(record, str):  # a verdict that cannot be read is no pass
        return {'held': False, 'problems': [record], 'nodes': {}}
    return record


def process_cpu_s(pid: int) -> float | None:
    """Return the CPU time (user + system, every thread) of a running process, or None."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
