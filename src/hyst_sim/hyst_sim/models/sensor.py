"""
What the controller measures of the arm: delay, noise, encoder resolution, velocity estimate.

From the true state after step k (k = 0: the initial state), in this order:

1. delay: the true ``(q, dq)`` of step ``k - D`` (the initial state before that);
2. noise: ``q + sigma_q n_q``, ``dq + sigma_dq n_dq`` with ``n`` standard normal numbers of
   the seed and k alone (a counter-based generator: the same in every driver and process);
3. resolution: ``q`` rounded to a multiple of the encoder step;
4. velocity estimate (if chosen, instead of the measured dq): the backward difference of the
   measured q over the control period, through a first-order filter of time constant T
   (backward Euler: ``dq_f += dt / (T + dt) (raw - dq_f)``; T = 0: the difference itself;
   0 at k = 0).

A state of more than two entries (the motor's torque) is measured as it is. All off: the
measurement is the true state itself.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from hyst_node_common.numba_jit import inline_kernel, kernel
from hyst_sim.plants import SensorParams

FloatArray = npt.NDArray[np.float64]

_MASK = (1 << 64) - 1


@kernel
def _mix(z: np.uint64) -> np.uint64:
    """Return the splitmix64 finaliser of ``z``."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@kernel
def standard_normal(seed: int, k: int, channel: int) -> float:
    """
    Return the standard normal number of ``(seed, k, channel)`` (Box-Muller of two uniforms).

    A pure function of its arguments: step k's noise is the same whichever driver asks.
    """
    base = np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(k) * np.uint64(4)
    z1 = _mix(base + np.uint64(2 * channel) + np.uint64(1))
    z2 = _mix(base + np.uint64(2 * channel) + np.uint64(2))
    u1 = (float(z1 >> np.uint64(11)) + 1.0) / 9007199254740993.0  # (0, 1]
    u2 = float(z2 >> np.uint64(11)) / 9007199254740992.0  # [0, 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def history_rows(p: SensorParams) -> int:
    """Return the rows of true states the delay keeps."""
    return p.delay_periods + 1


@kernel
def sensor_reset(p: SensorParams, x: FloatArray, history: FloatArray, filt: FloatArray) -> None:
    """Fill the delay's history with the initial state ``x``; clear the velocity filter."""
    n = x.shape[0]
    for row in range(p.delay_periods + 1):
        for i in range(n):
            history[row * n + i] = x[i]
    filt[0] = 0.0
    filt[1] = 0.0


@inline_kernel
def measure(
    p: SensorParams,
    x: FloatArray,
    k: int,
    dt: float,
    history: FloatArray,
    filt: FloatArray,
    y: FloatArray,
) -> None:
    """Write the measurement of the true state ``x`` after step ``k`` to ``y``."""
    n = x.shape[0]
    if not p.active:
        for i in range(n):
            y[i] = x[i]
        return
    rows = p.delay_periods + 1
    now = (k % rows) * n
    for i in range(n):
        history[now + i] = x[i]
    then = ((k + 1) % rows) * n  # written at step k - D, or still the initial state
    for i in range(n):
        y[i] = history[then + i]
    q = y[0]
    if p.position_noise_std_rad > 0.0:
        q += p.position_noise_std_rad * standard_normal(p.seed, k, 0)
    if p.resolution_rad > 0.0:
        q = math.floor(q / p.resolution_rad + 0.5) * p.resolution_rad
    y[0] = q
    if p.velocity_from_position:
        if k == 0:
            filt[1] = 0.0
        else:
            raw = (q - filt[0]) / dt
            filt[1] += dt / (p.velocity_filter_time_constant_s + dt) * (raw - filt[1])
        filt[0] = q
        y[1] = filt[1]
    elif p.velocity_noise_std_rad_s > 0.0:
        y[1] += p.velocity_noise_std_rad_s * standard_normal(p.seed, k, 1)
