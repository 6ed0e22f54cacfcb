"""
Offline closed loop without ROS: controller at the control rate, ZOH, hysteresis, RK4 plant.

The time of step k is ``t_k = k dt_ns / 1e9`` computed from integer nanoseconds, exactly as
the ROS nodes compute it from message stamps, so a lockstep ROS run with the same config
produces the same floating-point numbers.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hyst_lab.offline.metrics import RunData
from hyst_lab.offline.params import RunConfig
from hyst_node_common.timeconv import ns_to_s, steps_for
from oracle.controllers import ControllerDiverged, make_controller
from oracle.plants import simulator


def simulate(
    cfg: RunConfig,
    t_end_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RunData:
    """
    Run the closed loop of ``cfg`` for ``t_end_s`` (default: the experiment's) and return it.

    The run stops early (``completed = False``) if the controller diverges or a signal
    exceeds the experiment's ``signal_bound``.
    """
    t_end = cfg.experiment.t_end_s if t_end_s is None else t_end_s
    dt_ns = cfg.plant.control_period_ns
    dt_s = ns_to_s(dt_ns)
    n_steps = steps_for(t_end, dt_ns)
    plant = simulator(cfg.plant)
    ctrl = make_controller(cfg.controller)
    names = ctrl.field_names
    n = plant.model.order
    time_s = np.zeros(n_steps)
    state = np.zeros((n_steps, n))
    v_arr = np.zeros(n_steps)
    u_arr = np.zeros(n_steps)
    values = np.zeros((n_steps, len(names)))
    bound = cfg.experiment.signal_bound
    completed, note, k = True, '', 0
    for k in range(n_steps):
        t_s = ns_to_s(k * dt_ns)
        x = plant.state
        try:
            out = ctrl.step(t_s, x, dt_s)
        except (ControllerDiverged, ValueError) as exc:
            completed, note = False, f'stopped at t = {t_s} s: {exc}'
            break
        u = plant.step(out.v, t_s, dt_s)
        time_s[k], state[k], v_arr[k], u_arr[k] = t_s, x, out.v, u
        values[k] = out.values
        if not (np.all(np.abs(x) < bound) and abs(u) < bound and abs(out.v) < bound):
            completed, note = False, f'stopped at t = {t_s} s: a signal exceeded {bound}'
            k += 1
            break
        if progress is not None and k % 1000 == 0:
            progress(k, n_steps)
    else:
        k = n_steps
    fields = {name: values[:k, j].copy() for j, name in enumerate(names)}
    return RunData(
        cfg.controller.method,
        dt_s,
        time_s[:k],
        state[:k],
        v_arr[:k],
        u_arr[:k],
        fields,
        completed,
        note,
    )
