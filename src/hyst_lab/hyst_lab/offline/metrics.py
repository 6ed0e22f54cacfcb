"""
Closed-loop run data and the metrics reported by ``hyst sim`` and ``hyst analyze``.

Definitions (samples k = 0..N-1 at the control instants t_k, e_1 = zeta_1 - zeta_d):

- ``window_s``: the metric window used, ``[start, min(end, t_end_s)]`` of the configured
  ``[start, end]`` (:func:`metric_window`; empty, end < start, if the run ends before start);
- ``rms_e1``, ``max_abs_e1``: over samples with ``window_s[0] <= t_k <= window_s[1]``;
- ``iae_e1`` = sum_k |e_1(t_k)| dt over the whole run (rectangle rule, dt = control period);
- ``peak_abs_v``, ``peak_abs_u``: max |v_k|, max |u_k| (u_k = torque applied on [t_k, t_k+1));
- ``theta_hat_max``: max over k and over the adaptive parameters of theta_hat;
- ``bounded``: the run completed and every signal stayed finite with |.| < bound.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass
class RunData:
    """
    Sampled signals of one closed-loop run.

    :param method: controller method.
    :param dt_s: control period.
    :param time_s: (N,) control instants.
    :param state: (N, n) true state at t_k (from a bag: what it recorded as such).
    :param v: (N,) command applied on [t_k, t_k+1).
    :param u: (N,) hysteresis output applied on [t_k, t_k+1).
    :param fields: controller diagnostics, name -> (N,) array.
    :param completed: False if the run stopped early (divergence, bound exceeded).
    :param note: why the run stopped early, if it did.
    :param measured: (N, n) what the controller was given at t_k (None: the state itself).
    """

    method: str
    dt_s: float
    time_s: FloatArray
    state: FloatArray
    v: FloatArray
    u: FloatArray
    fields: dict[str, FloatArray]
    completed: bool = True
    note: str = ''
    measured: FloatArray | None = None

    @property
    def e1(self) -> FloatArray:
        """
        Return the tracking error of the true state, ``e_1 = zeta_1 - zeta_d``.

        Without a measurement apart from the state it is the controller's ``e_1``.
        """
        if self.measured is None:
            return self.fields['e_1']
        e1: FloatArray = self.state[:, 0] - self.fields['zeta_d']
        return e1

    @property
    def e1_measured(self) -> FloatArray:
        """Return the tracking error the controller saw (of the measured state)."""
        return self.fields['e_1']

    def theta_columns(self) -> list[str]:
        """Return the names of the adaptive-parameter fields."""
        return [k for k in self.fields if k.startswith('theta_hat')]


def metric_window(window_s: tuple[float, float], t_end_s: float) -> tuple[float, float]:
    """Return ``(start, min(end, t_end_s))``: the part of ``window_s`` a run covers."""
    return float(window_s[0]), min(float(window_s[1]), float(t_end_s))


def compute_metrics(
    run: RunData, window_s: tuple[float, float], bound: float, t_end_s: float
) -> dict[str, Any]:
    """
    Return the metrics dictionary (keys as in the module docstring).

    :param window_s: the configured metric window; the one used and reported is
        ``metric_window(window_s, t_end_s)``.
    :param t_end_s: the run's length (planned, or reached when a bag ends early).
    """
    t = run.time_s
    e1 = run.e1
    window_s = metric_window(window_s, t_end_s)
    mask = (t >= window_s[0]) & (t <= window_s[1])
    win = e1[mask]
    thetas = [run.fields[c] for c in run.theta_columns()]
    theta = np.concatenate(thetas) if thetas else np.zeros(0)
    signals = [run.state.ravel(), run.v, run.u, theta, e1]
    finite = all(bool(np.all(np.isfinite(s))) for s in signals)
    peak = max((float(np.max(np.abs(s))) for s in signals if s.size), default=0.0)
    out = metrics_dict(
        run.method,
        t_end_s,
        window_s,
        int(t.size),
        e1,
        win,
        run.dt_s,
        (
            float(np.max(np.abs(run.v))) if run.v.size else math.nan,
            float(np.max(np.abs(run.u))) if run.u.size else math.nan,
            float(np.max(theta)) if theta.size else math.nan,
        ),
        bool(run.completed and finite and peak < bound),
        bool(run.completed),
    )
    if run.measured is not None:  # the error the controller saw, named as such
        out['rms_e1_measured'] = _or_nan(_rms(run.e1_measured[mask]))
    return out


def metrics_dict(
    method: str,
    t_end_s: float,
    window_s: tuple[float, float],
    samples: int,
    e1: FloatArray,
    win: FloatArray,
    dt_s: float,
    peaks: tuple[float, float, float],
    bounded: bool,
    completed: bool,
) -> dict[str, Any]:
    """
    Return the metrics dictionary of a run from its figures (NaN becomes None).

    ``window_s`` is the window used, ``samples`` the run's, ``e1`` the whole run's e_1,
    ``win`` its samples in the window, ``peaks`` ``(peak_abs_v, peak_abs_u, theta_hat_max)``
    (NaN: no samples, or NaN among them).
    """
    return {
        'method': method,
        't_end_s': float(t_end_s),
        'window_s': [float(window_s[0]), float(window_s[1])],
        'samples': samples,
        'rms_e1': _or_nan(_rms(win)),
        'max_abs_e1': _or_nan(float(np.max(np.abs(win))) if win.size else math.nan),
        'iae_e1': _or_nan(float(np.sum(np.abs(e1)) * dt_s)),
        'peak_abs_v': _or_nan(peaks[0]),
        'peak_abs_u': _or_nan(peaks[1]),
        'theta_hat_max': _or_nan(peaks[2]),
        'bounded': bounded,
        'completed': completed,
    }


def _rms(a: FloatArray) -> float:
    """Return the root mean square of ``a`` (NaN if empty)."""
    return float(np.sqrt(np.mean(a * a))) if a.size else math.nan


def _or_nan(x: float) -> float | None:
    """Return ``x``, or None for NaN so that JSON output stays valid."""
    return None if math.isnan(x) else x
