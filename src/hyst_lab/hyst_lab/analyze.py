"""
Reading a run back from a bag: RunData, parameters and metrics (no ROS needed).

A run's bag holds ``/controller/controller_state`` (one labelled Float64MultiArray per control
step), ``/joint_states`` and ``/effort_controller/commands``. Sample k is the controller step
at t_k; its state is the joint state stamped t_k (the newest at or before t_k in a real-time
bag) and u_k, the torque applied on [t_k, t_k+1), is the effort of the next joint state. On a
lockstep bag this reproduces the offline simulation exactly, so the metrics equal
``hyst sim``'s.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import json
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hyst_lab.bag import BagError, open_bag
from hyst_lab.metrics import compute_metrics, RunData
from hyst_lab.params import load_run_config, run_config_from_sections, RunConfig
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.topics import COMMAND_TOPIC, CONTROLLER_STATE_TOPIC, STATE_TOPIC

PARAMS_KEY = 'hyst.params_yaml'
VERSION_KEY = 'hyst.version'
MODE_KEY = 'hyst.mode'


@dataclass
class BagRun:
    """A run read from a bag: data, the run's parameters (if recorded) and bag facts."""

    path: Path
    run: RunData
    config: RunConfig | None
    custom_data: dict[str, str]
    message_counts: dict[str, int]
    commands: np.ndarray

    @property
    def mode(self) -> str:
        """Return 'lockstep', 'realtime' or 'unknown'."""
        return self.custom_data.get(MODE_KEY, 'unknown')


def run_config_from_custom_data(custom: Mapping[str, str], where: str) -> RunConfig | None:
    """Return the run config recorded in a bag's custom data, or None if absent."""
    text = custom.get(PARAMS_KEY)
    if text is None:
        return None
    data = yaml.safe_load(text)
    sections = {k: v['ros__parameters'] for k, v in data.items()
                if k in ('/plant', '/controller', '/experiment')}
    return run_config_from_sections(sections, where)


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def read_bag_run(path: Path, joint: str | None = None,
                 fallback_config: RunConfig | None = None) -> BagRun:
    """
    Return the run recorded in the bag at ``path``.

    :param fallback_config: used when the bag carries no run parameters (another writer).
    :raises BagError: if the bag lacks the controller state or joint states.
    """
    bag = open_bag(Path(path))
    custom = dict(bag.custom_data)
    cfg = run_config_from_custom_data(custom, str(path)) or fallback_config
    joint_name = joint or (cfg.plant.joint_name if cfg else None)
    names: tuple[str, ...] | None = None
    rows: list[np.ndarray] = []
    row_log_ns: list[int] = []
    js_t: list[int] = []
    js_log_ns: list[int] = []
    js_x: list[tuple[float, float, float]] = []
    commands: list[float] = []
    for m in bag.messages([CONTROLLER_STATE_TOPIC, STATE_TOPIC, COMMAND_TOPIC]):
        msg = m.msg
        if m.topic == CONTROLLER_STATE_TOPIC:
            label = str(msg.layout.dim[0].label) if len(msg.layout.dim) else ''
            these = tuple(label.split(','))
            if names is None:
                names = these
            elif these != names:
                raise BagError(f'{path}: controller state fields changed within the run')
            rows.append(np.asarray(msg.data, dtype=np.float64))
            row_log_ns.append(m.log_time_ns)
        elif m.topic == STATE_TOPIC:
            jn = list(msg.name)
            name = joint_name if joint_name is not None else (jn[0] if jn else '')
            if name not in jn:
                continue
            i = jn.index(name)
            js_t.append(_stamp_ns(msg))
            js_log_ns.append(m.log_time_ns)
            js_x.append((float(msg.position[i]), float(msg.velocity[i]),
                         float(msg.effort[i]) if len(msg.effort) > i else float('nan')))
        else:
            commands.append(float(msg.data[0]) if len(msg.data) else float('nan'))
    if names is None or not rows:
        raise BagError(f'{path}: no {CONTROLLER_STATE_TOPIC} messages')
    if not js_t:
        raise BagError(f'{path}: no {STATE_TOPIC} messages for the controlled joint')
    values = np.vstack(rows)
    t_end = cfg.experiment.t_end_s if cfg else float('inf')
    keep = values[:, names.index('time_s')] < t_end - 1e-12
    values = values[keep]
    fields = {name: values[:, j].copy() for j, name in enumerate(names)}
    if custom.get(MODE_KEY) == 'realtime':
        # Real time: controller time and joint-state stamps are different clocks; align the
        # two by the recorder's receive times instead.
        step_ns = np.asarray(row_log_ns, dtype=np.int64)[keep]
        run = _align(fields, step_ns, np.asarray(js_log_ns, dtype=np.int64),
                     np.asarray(js_x), cfg)
    else:
        step_ns = np.rint(fields['time_s'] * 1e9).astype(np.int64)
        run = _align(fields, step_ns, np.asarray(js_t, dtype=np.int64), np.asarray(js_x), cfg)
    return BagRun(Path(path), run, cfg, custom, dict(bag.message_counts),
                  np.asarray(commands))


def _align(fields: dict[str, np.ndarray], step_ns: np.ndarray, js_t: np.ndarray,
           js_x: np.ndarray, cfg: RunConfig | None) -> RunData:
    """Pair each step (time ``step_ns``) with the joint state at or before it, u after it."""
    order = np.argsort(js_t, kind='stable')
    js_t, js_x = js_t[order], js_x[order]
    idx = np.searchsorted(js_t, step_ns, side='right') - 1
    idx = np.clip(idx, 0, len(js_t) - 1)
    state = js_x[idx, :2]
    u = js_x[np.clip(idx + 1, 0, len(js_t) - 1), 2]
    t_s = fields['time_s']
    method = 'dsc' if 'theta_hat_1' in fields else 'command_filter'
    if cfg is not None:
        method = cfg.controller.method
        dt_s = cfg.plant.control_period_ns / 1e9
    else:
        dt_s = float(np.median(np.diff(t_s))) if t_s.size > 1 else 0.0
    return RunData(method, dt_s, t_s.copy(), state.copy(), fields['v'].copy(), u.copy(),
                   fields)


def load_bag_run(path: Path, config_override: Path | None = None) -> BagRun:
    """
    Read the run in ``path`` once, with the parameters it should be analysed with.

    A bag that carries its run parameters is analysed with them. For a bag without them
    (another writer) the parameters come from ``config_override`` over the defaults; without
    an override the run length is the recorded one.
    :raises ConfigError: if an override is given for a bag that carries its parameters.
    """
    fallback = load_run_config(config_override) if config_override is not None else None
    br = read_bag_run(path, fallback_config=fallback)
    if fallback is not None and PARAMS_KEY in br.custom_data:
        raise ConfigError(f'{path} carries its run parameters; --config is only for bags '
                          'that carry none')
    return br


def bag_metrics(br: BagRun) -> dict[str, Any]:
    """Return the metrics of a run read from a bag (keys as ``hyst sim --json``)."""
    cfg = br.config or load_run_config()
    t = br.run.time_s
    if br.config is not None:
        t_end = cfg.experiment.t_end_s
    else:
        t_end = float(t[-1] - t[0]) + br.run.dt_s if t.size else 0.0
    metrics = compute_metrics(br.run, cfg.experiment.window_s, cfg.experiment.signal_bound,
                              t_end)
    metrics['bag'] = str(br.path)
    metrics['mode'] = br.mode
    return metrics


def analyze_bag(path: Path, config_override: Path | None = None) -> dict[str, Any]:
    """Return the metrics of the run in ``path`` (see :func:`load_bag_run`)."""
    return bag_metrics(load_bag_run(path, config_override))


def custom_data_for(cfg: RunConfig, mode: str, version: str) -> dict[str, str]:
    """Return the custom data a run's bag carries: its parameters, mode and version."""
    return {
        PARAMS_KEY: yaml.safe_dump(cfg.to_params(), sort_keys=False),
        MODE_KEY: mode,
        VERSION_KEY: version,
        'hyst.method': cfg.controller.method,
    }


def dumps_metrics(metrics: Any) -> str:
    """Return metrics as indented JSON."""
    return json.dumps(metrics, indent=2)
