"""compute_metrics on synthetic runs with known answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hyst_lab.offline.metrics import compute_metrics, RunData

DT = 1e-3


def make_run(
    e1: np.ndarray,
    *,
    v=None,
    u=None,
    state=None,
    theta=None,
    completed=True,
    method='command_filter',
) -> RunData:
    n = len(e1)
    t = np.arange(n) * DT
    fields = {'e_1': np.asarray(e1, dtype=float)}
    for name, arr in (theta or {}).items():
        fields[name] = np.asarray(arr, dtype=float)
    return RunData(
        method,
        DT,
        t,
        np.zeros((n, 2)) if state is None else state,
        np.zeros(n) if v is None else v,
        np.zeros(n) if u is None else u,
        fields,
        completed,
    )


def test_rms_of_sine_over_window() -> None:
    t = np.arange(20000) * DT
    amp, period = 0.3, 1.5  # [5, 20) holds exactly 10 periods
    e1 = amp * np.sin(2 * math.pi * t / period) + np.where(t < 5.0, 7.0, 0.0)
    m = compute_metrics(make_run(e1), (5.0, 20.0), 1000.0, 20.0)
    # 15000 samples over whole periods plus nothing at t = 20 (last sample 19.999):
    # mean of sin^2 over whole sampled periods is exactly 1/2.
    assert m['rms_e1'] == pytest.approx(amp / math.sqrt(2.0), rel=1e-9)
    assert m['max_abs_e1'] == pytest.approx(amp, rel=1e-6)  # the pre-window 7 ignored
    assert m['samples'] == 20000 and m['window_s'] == [5.0, 20.0] and m['t_end_s'] == 20.0
    assert m['bounded'] and m['completed']


def test_window_is_inclusive_at_both_ends() -> None:
    e1 = np.zeros(11)
    e1[2], e1[5] = 4.0, 3.0  # t = 0.002 and t = 0.005
    m = compute_metrics(make_run(e1), (0.002, 0.005), 1000.0, 0.011)
    assert m['max_abs_e1'] == 4.0
    assert m['rms_e1'] == pytest.approx(math.sqrt((16.0 + 9.0) / 4.0))


def test_iae_of_constant_and_peaks() -> None:
    n = 3000
    e1 = np.full(n, -0.2)
    v = np.linspace(-3.0, 2.0, n)
    u = np.linspace(1.0, -5.0, n)
    theta = {'theta_hat_1': np.linspace(0.0, 1.5, n), 'theta_hat_2': np.full(n, 2.5)}
    m = compute_metrics(make_run(e1, v=v, u=u, theta=theta, method='dsc'), (1.0, 3.0), 1000.0, 3.0)
    assert m['iae_e1'] == pytest.approx(0.2 * n * DT, rel=1e-12)  # = 0.6 over the whole run
    assert m['rms_e1'] == pytest.approx(0.2, rel=1e-12)
    assert m['peak_abs_v'] == 3.0 and m['peak_abs_u'] == 5.0
    assert m['theta_hat_max'] == 2.5  # over all adaptive parameters
    assert m['method'] == 'dsc'
    json.dumps(m)  # serialisable


@pytest.mark.parametrize(
    'case', ['nan_state', 'nan_e1', 'over_bound_u', 'over_bound_theta', 'not_completed', 'inf_v']
)
def test_bounded_false(case: str) -> None:
    n = 100
    e1 = np.full(n, 0.01)
    state = np.zeros((n, 2))
    v, u = np.zeros(n), np.zeros(n)
    theta = {'theta_hat': np.zeros(n)}
    completed = True
    if case == 'nan_state':
        state[50, 1] = math.nan
    elif case == 'nan_e1':
        e1[10] = math.nan
    elif case == 'over_bound_u':
        u[-1] = 11.0
    elif case == 'over_bound_theta':
        theta['theta_hat'][3] = -12.0
    elif case == 'not_completed':
        completed = False
    elif case == 'inf_v':
        v[0] = math.inf
    m = compute_metrics(
        make_run(e1, v=v, u=u, state=state, theta=theta, completed=completed),
        (0.0, 0.1),
        10.0,
        0.1,
    )
    assert m['bounded'] is False
    assert m['completed'] is completed
    if case == 'nan_e1':
        assert m['rms_e1'] is None and m['iae_e1'] is None  # NaN reported as None (JSON)


def test_bound_is_strict_and_reference_case_bounded() -> None:
    n = 10
    e1 = np.full(n, 0.01)
    u = np.zeros(n)
    u[4] = 10.0
    assert compute_metrics(make_run(e1, u=u), (0.0, 1.0), 10.0, 0.01)['bounded'] is False
    u[4] = 9.999
    assert compute_metrics(make_run(e1, u=u), (0.0, 1.0), 10.0, 0.01)['bounded'] is True


def test_empty_window_gives_none() -> None:
    m = compute_metrics(make_run(np.full(100, 0.5)), (5.0, 6.0), 10.0, 0.1)
    assert m['rms_e1'] is None and m['max_abs_e1'] is None
    assert m['iae_e1'] == pytest.approx(0.05)


def test_window_used_and_reported_is_clipped_at_t_end() -> None:
    """A run shorter than the window's end: window_s is [start, t_end], as the samples allow."""
    t = np.arange(10000) * DT  # a 10 s run, window [5, 20]
    e1 = np.where(t < 5.0, 9.0, 0.1 + 0.1 * t)
    m = compute_metrics(make_run(e1), (5.0, 20.0), 1000.0, 10.0)
    assert m['window_s'] == [5.0, 10.0] and m['t_end_s'] == 10.0
    win = e1[t >= 5.0]
    assert m['rms_e1'] == pytest.approx(math.sqrt(np.mean(win * win)), rel=1e-12)
    assert m['max_abs_e1'] == pytest.approx(0.1 + 0.1 * 9.999, rel=1e-12)
    # A run that ends before the window starts: an empty window, no rms.
    short = compute_metrics(make_run(e1[:3000]), (5.0, 20.0), 1000.0, 3.0)
    assert short['window_s'] == [5.0, 3.0]
    assert short['rms_e1'] is None and short['max_abs_e1'] is None
    # A window inside the run is reported as configured.
    assert compute_metrics(make_run(e1), (2.0, 4.0), 1000.0, 10.0)['window_s'] == [2.0, 4.0]
