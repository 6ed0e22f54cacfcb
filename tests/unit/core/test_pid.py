"""
The PID baseline (method pid): known answers, anti-windup, the compiled kernel, bad input.

The readable :class:`~adaptive_ctrl.controllers.PIDController` is the oracle; the compiled
:class:`~adaptive_ctrl.control_kernel.Controller` must give the same floats (no RBF norm
is involved, so there is no rounding exception) and the closed loop of the kernel must equal
the readable loop to 1e-12.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from oracle.closed_loop import simulate
from oracle.controllers import (
    ControllerDiverged,
    field_names,
    make_controller,
    pid_limit,
    PIDController,
)
import pytest

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.controller import Controller
from hyst_lab.offline.fastsim import simulate_fast
from hyst_lab.offline.metrics import RunData
from hyst_lab.offline.params import load_run_config, RunConfig

DT = 1e-3
TOL = 1e-12
STEP_AT_100 = {'reference_kind': 'step', 'reference_step_start_s': 100.0}


@pytest.fixture(scope='module')
def pid() -> RunConfig:
    return load_run_config(None).with_method('pid')


def _config(pid: RunConfig, changes: Mapping[str, object]) -> ControllerConfig:
    return pid.controller.replace(changes)


def _readable(cfg: ControllerConfig) -> PIDController:
    ctrl = make_controller(cfg)
    assert isinstance(ctrl, PIDController)
    return ctrl


def test_fields_and_known_answer(pid: RunConfig) -> None:
    assert field_names('pid', 2) == (
        'time_s',
        'zeta_d',
        'dzeta_d',
        'e_1',
        'de_1',
        'int_e_1',
        'p_term',
        'i_term',
        'd_term',
        'v',
    )
    changes = {'pid_kp': 2.0, 'pid_ki': 4.0, 'pid_kd': 0.5, 'control_gains_g': [2.0, 2.0]}
    ctrl = _readable(_config(pid, {**changes, **STEP_AT_100, 'reference_offset_rad': 0.25}))
    # zeta_d = 0.25, dzeta_d = 0 before the step: e_1 = 0.75, de_1 = 2 * (-0.25) = -0.5.
    a = ctrl.step(0.0, [1.0, -0.25], DT)
    assert a.values == (0.0, 0.25, 0.0, 0.75, -0.5, 0.0, -1.5, -0.0, 0.25, -1.25)
    assert a.v == -1.25 and not a.limited
    assert ctrl.integral == 0.75 * DT
    # Next step: the integral of the first enters (i_term = -4 * 0.00075 = -0.003).
    b = ctrl.step(DT, [0.75, 0.0], DT)
    assert b.values[3:9] == (0.5, 0.0, 0.75 * DT, -1.0, -4.0 * (0.75 * DT), -0.0)
    assert b.v == -1.0 + -4.0 * (0.75 * DT) + -0.0
    assert ctrl.integral == 0.75 * DT + DT * 0.5 and ctrl.steps == 2
    ctrl.reset()
    assert ctrl.integral == 0.0 and ctrl.steps == 0


def test_reference_rate_enters_the_derivative_term(pid: RunConfig) -> None:
    # On the sine reference (0.5 sin 2t: dzeta_d(0) = 1) with the state on the reference at
    # rest, de_1 = -1 and the derivative term is +K_d.
    ctrl = _readable(_config(pid, {'pid_kd': 3.0}))
    a = ctrl.step(0.0, [0.0, 0.0], DT)
    assert a.values[2] == 1.0 and a.values[4] == -1.0 and a.values[8] == 3.0


@pytest.mark.parametrize('limit_from', ['output_limit', 'command_limit'])
def test_anti_windup_holds_the_integral_while_clipped(pid: RunConfig, limit_from: str) -> None:
    limits = {'output_limit': 2.0} if limit_from == 'output_limit' else {'command_limit': 2.0}
    cfg = _config(pid, {'pid_kp': 10.0, 'pid_ki': 5.0, 'pid_kd': 0.0, **limits, **STEP_AT_100})
    assert pid_limit(cfg) == 2.0
    ctrl = _readable(cfg)
    # e_1 = 1: v = -10 - 5 I is clipped to -2 and the integral must not grow.
    for k in range(50):
        a = ctrl.step(k * DT, [1.0, 0.0], DT)
        assert a.limited and a.v == -2.0
        assert ctrl.integral == 0.0
    # Within the limit (e_1 = 0.1: v = -1) it integrates again.
    a = ctrl.step(0.05, [0.1, 0.0], DT)
    assert not a.limited and ctrl.integral == 0.1 * DT
    # Clipped, but e_1 of the other sign drives v back from the limit: it integrates (unwinds).
    ctrl.reset()
    ctrl.integral = 10.0  # v = -5 (i) + 2 (p) = -3, clipped to -2; e_1 = -0.2 unwinds
    a = ctrl.step(0.0, [-0.2, 0.0], DT)
    assert a.limited and a.v == -2.0 and ctrl.integral == 10.0 + DT * -0.2


def test_without_anti_windup_the_integral_would_have_grown(pid: RunConfig) -> None:
    # The same clipped run with a limit that is never reached integrates every step: the
    # hold above is the anti-windup, not an integral that does not integrate.
    cfg = _config(pid, {'pid_kp': 10.0, 'pid_ki': 5.0, 'pid_kd': 0.0, **STEP_AT_100})
    ctrl = _readable(cfg)
    for k in range(50):
        assert not ctrl.step(k * DT, [1.0, 0.0], DT).limited
    assert ctrl.integral == pytest.approx(50 * DT, rel=1e-12)


def test_diverged_and_bad_state_change_nothing(pid: RunConfig) -> None:
    cfg = _config(pid, {'pid_kp': 1e4, 'pid_ki': 1e4})
    for ctrl in (_readable(cfg), Controller(cfg)):
        with pytest.raises(ValueError, match='state must be finite'):
            ctrl.step(0.0, [float('nan'), 0.0], DT)
        with pytest.raises(ControllerDiverged, match='control law gave v'):
            ctrl.step(0.0, [1e306, 0.0], DT)  # K_p e_1 overflows
        assert ctrl.steps == 0
    # All gains 0: v = 0 is finite, but the next integral overflows.
    zero = _config(pid, {'pid_kp': 0.0, 'pid_ki': 0.0, 'pid_kd': 0.0})
    ctrl = _readable(zero)
    ctrl.integral = 1.797e308
    with pytest.raises(ControllerDiverged, match='non-finite'):
        ctrl.step(0.0, [1e308, 0.0], DT)
    assert ctrl.integral == 1.797e308 and ctrl.steps == 0


def _same(ref: PIDController, fast: Controller, t: float, x: list[float]) -> None:
    try:
        a = ref.step(t, x, DT)
    except ControllerDiverged as exc:
        with pytest.raises(ControllerDiverged) as info:
            fast.step(t, x, DT)
        assert str(info.value) == str(exc)
        return
    b = fast.step(t, x, DT)
    assert (b.v, b.values, b.limited) == (a.v, a.values, a.limited)
    assert fast.integral == ref.integral and fast.steps == ref.steps


@pytest.mark.parametrize('seed', range(6))
def test_kernel_steps_like_the_readable_pid(pid: RunConfig, seed: int) -> None:
    rng = np.random.default_rng(seed)
    changes = {
        'pid_kp': float(rng.uniform(0, 100)),
        'pid_ki': float(rng.uniform(0, 300)),
        'pid_kd': float(rng.uniform(0, 10)),
        'output_limit': float(rng.choice([0.0, 3.0])),
        'control_gains_g': [float(rng.uniform(0.5, 2)), 2.0],
    }
    cfg = _config(pid, changes)
    ref, fast = _readable(cfg), Controller(cfg)
    assert fast.field_names == ref.field_names
    for k in range(300):
        _same(ref, fast, k * DT, [float(v) for v in rng.normal(0.0, 0.3, 2)])
        if k == 150:
            ref.reset()
            fast.reset()
    out = np.empty(len(fast.field_names))
    a = ref.step(0.3, [0.2, -0.1], DT)
    assert fast.step_into(0.3, np.array([0.2, -0.1]), DT, out) == a.v
    assert tuple(out.tolist()) == a.values


def test_kernel_reconfigures_like_the_readable_pid(pid: RunConfig) -> None:
    ref, fast = _readable(pid.controller), Controller(pid.controller)
    for k in range(20):
        _same(ref, fast, k * DT, [0.1, 0.0])
    new = pid.controller.replace({'pid_kp': 5.0, 'pid_ki': 1.0, 'pid_kd': 0.1})
    ref.reconfigure(new)
    fast.reconfigure(new)
    for k in range(20, 40):
        _same(ref, fast, k * DT, [0.1, 0.0])
    assert ref.integral == fast.integral != 0.0


def _max_diff(a: RunData, b: RunData) -> float:
    assert list(a.fields) == list(b.fields)
    diffs = [np.max(np.abs(a.state - b.state)), np.max(np.abs(a.v - b.v))]
    diffs += [np.max(np.abs(a.u - b.u))]
    diffs += [np.max(np.abs(a.fields[k] - b.fields[k])) for k in a.fields]
    return float(max(diffs))


def test_closed_loop_kernel_equals_readable_loop(pid: RunConfig) -> None:
    ref = simulate(pid, 5.0)
    fast = simulate_fast(pid, 5.0)
    assert ref.completed and len(fast.time_s) == 5000
    assert _max_diff(ref, fast) <= TOL
    # The hand-chosen gains of paper.yaml track the sine (well below its 0.5 rad amplitude).
    e1 = ref.fields['e_1'][2000:]
    assert float(np.sqrt(np.mean(e1**2))) < 0.05
