"""
Reading a run back from a bag: RunData, parameters and metrics (no ROS needed).

A run's bag holds ``/controller/controller_state`` (one labelled Float64MultiArray per control
step) and ``/joint_states``. Sample k is the controller step at t_k; its state is the newest
joint state at or before the step and u_k, the torque applied on [t_k, t_k+1), is the effort of
the next joint state. Steps and states are paired by the states' header stamps when the
controller's times are those stamps (lockstep: every step time is a state stamp), else by the
recorder's receive times (real time: controller and plant clocks differ). On a lockstep bag
this reproduces the offline simulation exactly, so the metrics equal ``hyst sim``'s. A bag with
messages on the plant's ``~/true_state`` (``/plant/true_state``: a plant whose sensor has
effects, ``/joint_states`` then the measurement) gives the true state as ``RunData.state`` and
the joint states as ``RunData.measured``, each true state paired with the joint state of the
same header stamp, so that the metrics are on the truth, as ``hyst sim``'s; a bag without them
(the sensor off, older bags) gives the joint states as the state. A bag that
ends before its run's t_end (a killed run) is reported ``completed: false`` with the time reached.
A real-time run's verdict (whether the loops held their rate) is the one ``hyst run`` stored in
the bag, or, for a launched run, the one the nodes' last /diagnostics statuses give.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from adaptive_ctrl.methods import COMMAND_FILTER, DSC, PID
from hyst_lab.analysis.realtime_verdict import (
    bag_recording_losses,
    read_mark,
    verdict_from_diagnostics,
)
from hyst_lab.bag import BagError, open_bag
from hyst_lab.bag.reader import Bag
from hyst_lab.bag.run_record import RECORD_NAME, RunRecord
from hyst_lab.offline.metrics import compute_metrics, RunData
from hyst_lab.offline.params import (
    default_sections,
    load_run_config,
    run_config_from_sections,
    RunConfig,
)
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.timeconv import NS_PER_S, ns_to_s
from hyst_node_common.topics import (
    CONTROLLER_NODE_NAME,
    DIAGNOSTICS_TOPIC,
    normalize_namespace,
    run_topics,
)

# The type of /diagnostics whose statuses give a launched real-time run's verdict.
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'


@dataclass
class BagRun:
    """A run read from a bag: data, the run's record and parameters (if recorded), bag facts."""

    path: Path
    run: RunData
    config: RunConfig | None
    record: RunRecord | None
    message_counts: dict[str, int]
    t_end_s: float  # the run's t_end if it completed, else the time it reached
    # Real time: whether the loops held their rate (hyst_lab.analysis.realtime_verdict), stored
    # by hyst run or derived from /diagnostics
    realtime_verdict: dict[str, Any] | None = None
    namespace: str = '/'
    # What the bag's recorder lost before it could take it (a sentence), None if nothing
    recording_losses: str | None = None

    @property
    def mode(self) -> str:
        """Return 'lockstep', 'realtime' or 'unknown'."""
        return self.record.mode if self.record is not None else 'unknown'


def _record(
    path: Path, custom: dict[str, str], meta: dict[str, dict[str, str]]
) -> RunRecord | None:
    """Return the run record from custom data, else from the MCAP record (a killed recorder)."""
    return RunRecord.from_custom_data(custom, str(path)) or RunRecord.from_custom_data(
        meta.get(RECORD_NAME, {}), f'{path} (MCAP {RECORD_NAME})'
    )


CONTROLLER_STATE_SUFFIX = f'/{CONTROLLER_NODE_NAME}/controller_state'


def _method_of_fields(fields: dict[str, Any]) -> str:
    """Return the method whose diagnostic fields a bag without a run record carries."""
    if 'int_e_1' in fields:
        return PID
    return DSC if 'theta_hat_1' in fields else COMMAND_FILTER


def bag_namespace(topics: Iterable[str], namespace: str | None, where: object) -> str:
    """
    Return the namespace of the arm whose run a bag holds (``namespace`` if given).

    Found from the controller-state topic (``<ns>/controller/controller_state``); a bag of
    several arms needs ``namespace``.
    :raises BagError: if ``namespace`` is no namespace, or several arms and none was chosen.
    """
    found = sorted(
        t[: -len(CONTROLLER_STATE_SUFFIX)] or '/'
        for t in topics
        if t.endswith(CONTROLLER_STATE_SUFFIX)
    )
    if namespace is not None:
        try:
            return normalize_namespace(namespace)
        except ValueError as exc:
            raise BagError(f'{where}: {exc}') from None
    if len(found) > 1:
        raise BagError(
            f'{where}: the bag holds the runs of the namespaces {", ".join(found)}: choose one '
            '(--namespace)'
        )
    return found[0] if found else '/'


def read_bag_run(
    path: Path,
    joint: str | None = None,
    fallback_config: RunConfig | None = None,
    namespace: str | None = None,
) -> BagRun:
    """
    Return the run recorded in the bag at ``path``.

    :param fallback_config: used when the bag carries no run parameters (another writer).
    :param namespace: the arm's namespace (default: the one the bag holds, see
        :func:`bag_namespace`).
    :raises BagError: if the bag lacks the controller state or joint states.
    """
    path = Path(path)
    bag = open_bag(path)
    arm = bag_namespace(bag.topics, namespace, path)
    topics = run_topics(arm)
    ctrl_topic, state_topic, true_topic = topics.controller_state, topics.state, topics.true_state
    record = _record(path, bag.custom_data, bag.mcap_metadata)
    cfg = fallback_config
    if record is not None:  # parameters added since the bag was recorded: today's defaults
        sections = default_sections()
        for key, recorded in record.params.items():
            sections.setdefault(key, {}).update(recorded)
        cfg = run_config_from_sections(sections, str(path))
    joint_name = joint or (cfg.plant.joint_name if cfg else None)
    names: tuple[str, ...] | None = None
    rows: list[np.ndarray] = []
    row_log_ns: list[int] = []
    js_t: list[int] = []
    js_log_ns: list[int] = []
    js_x: list[tuple[float, float, float]] = []
    truth: dict[int, tuple[float, float]] = {}  # header stamp -> true (position, velocity)
    wanted = [ctrl_topic, state_topic] + ([true_topic] if true_topic in bag.topics else [])
    for m in bag.messages(wanted):
        msg = m.msg
        if m.topic == true_topic:
            jn = list(msg.name)
            name = joint_name if joint_name is not None else (jn[0] if jn else '')
            if name in jn:
                i = jn.index(name)
                stamp = int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)
                truth[stamp] = (float(msg.position[i]), float(msg.velocity[i]))
        elif m.topic == ctrl_topic:
            label = str(msg.layout.dim[0].label) if len(msg.layout.dim) else ''
            these = tuple(label.split(','))
            if names is None:
                names = these
            elif these != names:
                raise BagError(f'{path}: controller state fields changed within the run')
            rows.append(np.asarray(msg.data, dtype=np.float64))
            row_log_ns.append(m.log_time_ns)
        else:
            jn = list(msg.name)
            name = joint_name if joint_name is not None else (jn[0] if jn else '')
            if name not in jn:
                continue
            i = jn.index(name)
            js_t.append(int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec))
            js_log_ns.append(m.log_time_ns)
            js_x.append(
                (
                    float(msg.position[i]),
                    float(msg.velocity[i]),
                    float(msg.effort[i]) if len(msg.effort) > i else float('nan'),
                )
            )
    if names is None or not rows:
        raise BagError(f'{path}: no {ctrl_topic} messages')
    if 'time_s' not in names or 'v' not in names:
        raise BagError(f'{path}: {ctrl_topic} lacks the fields time_s and v')
    if not js_t:
        raise BagError(f'{path}: no {state_topic} messages for the controlled joint')
    values = np.vstack(rows)
    t_col = names.index('time_s')
    t_end = cfg.experiment.t_end_s if cfg else float('inf')
    # Completed: the controller stepped up to t_end, judged before the steps from t_end on are
    # cut (a real-time controller that skipped the last periods before t_end still got there).
    first_step_s = float(values[:, t_col].min())
    last_step_s = float(values[:, t_col].max()) - first_step_s
    keep = values[:, t_col] < t_end - 1e-12
    values = values[keep]
    fields = {name: values[:, j].copy() for j, name in enumerate(names)}
    step_ns = np.rint(fields['time_s'] * NS_PER_S).astype(np.int64)
    stamps = np.asarray(js_t, dtype=np.int64)
    if not np.isin(step_ns, stamps).all():  # not the plant's clock: pair by receive time
        step_ns = np.asarray(row_log_ns, dtype=np.int64)[keep]
        stamps = np.asarray(js_log_ns, dtype=np.int64)
    method = cfg.controller.method if cfg else _method_of_fields(fields)
    t_s = fields['time_s']
    dt_s = (
        ns_to_s(cfg.plant.control_period_ns)
        if cfg
        else (float(np.median(np.diff(t_s))) if t_s.size > 1 else 0.0)
    )
    reached = float(t_s[-1] - t_s[0]) + dt_s if t_s.size else 0.0
    completed = cfg is None or max(reached, last_step_s) >= t_end - 0.5 * dt_s
    note = '' if completed else "the bag ends before the run's t_end"
    if cfg is not None and first_step_s > 0.5 * dt_s:
        # A run of these nodes steps from t = 0: a bag whose first step is later lacks the
        # run's beginning (a recorder that joined late, or lost those messages).
        completed = False
        note = (
            f"the bag begins at t = {first_step_s:g} s, after the run's start (its first "
            'controller steps are not recorded)'
        )
    js_true = None
    if truth:  # the true state of each joint state, by its stamp (NaN: none recorded)
        nan2 = (float('nan'), float('nan'))
        js_true = np.asarray([truth.get(t, nan2) for t in js_t], dtype=np.float64)
    run = _align(method, dt_s, fields, step_ns, stamps, np.asarray(js_x), completed, note, js_true)
    if js_true is not None:
        missing = int(np.count_nonzero(np.isnan(run.state[:, 0])))
        if missing:
            lack = f'{missing} of {run.time_s.size} steps have no {true_topic} of their state'
            run.note = f'{run.note}; {lack}' if run.note else lack
    return BagRun(
        path,
        run,
        cfg,
        record,
        dict(bag.message_counts),
        t_end if cfg is not None and completed else reached,
        _realtime_verdict(bag, arm, record),
        arm,
        bag_recording_losses(bag.custom_data),
    )


def _realtime_verdict(bag: Bag, namespace: str, record: RunRecord | None) -> dict[str, Any] | None:
    """Return the verdict stored in ``bag``, else the one of its /diagnostics, else None."""
    stored = read_mark(bag.custom_data)
    if stored is not None or bag.topics.get(DIAGNOSTICS_TOPIC) != DIAGNOSTIC_ARRAY:
        return stored
    if record is not None and record.mode == 'lockstep':  # no loop to judge: not read
        return None
    last: dict[str, dict[str, str]] = {}
    for m in bag.messages([DIAGNOSTICS_TOPIC]):
        for status in m.msg.status:
            last[str(status.name)] = {str(kv.key): str(kv.value) for kv in status.values}
    return verdict_from_diagnostics(last, namespace)


def _align(
    method: str,
    dt_s: float,
    fields: dict[str, np.ndarray],
    step_ns: np.ndarray,
    js_t: np.ndarray,
    js_x: np.ndarray,
    completed: bool,
    note: str,
    js_true: np.ndarray | None = None,
) -> RunData:
    """
    Pair each step (time ``step_ns``) with the joint state at or before it, u after it.

    ``js_true``: the true (position, velocity) of each joint state, if the bag has them: then
    the state is the truth and the joint state the measurement.
    """
    order = np.argsort(js_t, kind='stable')
    js_t, js_x = js_t[order], js_x[order]
    idx = np.clip(np.searchsorted(js_t, step_ns, side='right') - 1, 0, len(js_t) - 1)
    state = js_x[idx, :2]
    u = js_x[np.clip(idx + 1, 0, len(js_t) - 1), 2]
    measured = None
    if js_true is not None:
        measured, state = state, js_true[order][idx]
    return RunData(
        method,
        dt_s,
        fields['time_s'].copy(),
        state.copy(),
        fields['v'].copy(),
        u.copy(),
        fields,
        completed=completed,
        note=note,
        measured=None if measured is None else measured.copy(),
    )


def load_bag_run(
    path: Path, config_override: Path | None = None, namespace: str | None = None
) -> BagRun:
    """
    Read the run in ``path`` once, with the parameters it should be analysed with.

    A bag that carries its run record is analysed with its parameters. For a bag without one
    (another writer) the parameters come from ``config_override`` over the defaults; without
    an override the run length is the recorded one.
    :raises ConfigError: if an override is given for a bag that carries its parameters.
    """
    fallback = load_run_config(config_override) if config_override is not None else None
    br = read_bag_run(path, fallback_config=fallback, namespace=namespace)
    if fallback is not None and br.record is not None:
        raise ConfigError(
            f'{path} carries its run parameters; --config is only for bags that carry none'
        )
    return br


def bag_metrics(br: BagRun) -> dict[str, Any]:
    """Return the metrics of a run read from a bag (keys as ``hyst sim --json``)."""
    cfg = br.config or load_run_config()
    t_end = br.t_end_s
    if br.config is None:
        t = br.run.time_s
        t_end = float(t[-1] - t[0]) + br.run.dt_s if t.size else 0.0
    metrics = compute_metrics(br.run, cfg.experiment.window_s, cfg.experiment.signal_bound, t_end)
    metrics['bag'] = str(br.path)
    metrics['mode'] = br.mode
    if br.namespace != '/':
        metrics['namespace'] = br.namespace
    notes = [br.run.note] if br.run.note else []
    if br.realtime_verdict is not None:
        held = bool(br.realtime_verdict.get('held', False))
        metrics['realtime_held'] = held
        if not held:
            source = ' (by /diagnostics)' if br.realtime_verdict.get('source') else ''
            notes.append(
                f'NOT a real-time result{source}: '
                + '; '.join(str(p) for p in br.realtime_verdict.get('problems', []))
            )
    verdict = br.realtime_verdict
    if br.recording_losses is not None and (verdict is None or verdict.get('source')):
        notes.append(br.recording_losses)  # a verdict of hyst run names them already
    if notes:
        metrics['note'] = '; '.join(notes)
    return metrics


def analyze_bag(
    path: Path, config_override: Path | None = None, namespace: str | None = None
) -> dict[str, Any]:
    """Return the metrics of the run in ``path`` (see :func:`load_bag_run`)."""
    return bag_metrics(load_bag_run(path, config_override, namespace))
