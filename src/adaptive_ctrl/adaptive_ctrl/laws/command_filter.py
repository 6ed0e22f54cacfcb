"""
The paper's controller: adaptive NN backstepping with command filters and error compensation.

SPEC.md, eqs. (3.1)-(3.8) and (3.29), for any order n >= 2 of the class (2.1) with known
gains g_i and hysteresis slope gamma; one adaptive parameter theta. Symbols as in the paper,
with the compensated errors named ``z_i = e_i - xi_i`` (the paper's v_i) to keep them apart
from the command ``v``:

    e_1 = zeta_1 - zeta_d,  e_i = zeta_i - zeta_{i,c}                          (3.3)
    alpha_1 = (-k_1 e_1 - z_1 + dzeta_d - z_1 theta S_1) / g_1                  (3.6)
    alpha_i = (-k_i e_i - z_i + s g_{i-1} e_{i-1} + dzeta_{i,c} - z_i theta S_i) / g_i
    v       = (-k_n e_n - z_n + s g_{n-1} e_{n-1} + dzeta_{n,c} - z_n theta S_n) / (g_n gamma)
    dxi_i   = -k_i xi_i - g_{i-1} xi_{i-1} + g_i xi_{i+1} + g_i (zeta_{i+1,c} - alpha_i)
    dtheta  = sum_i beta z_i^2 S_i - rho theta,    S_i = P^T P / (2 a_i^2)      (3.29)

with s = -1 (corrected, default) or +1 (as printed); each command filter (3.1)-(3.2)
``dchi_1 = omega_n chi_2``, ``dchi_2 = -2 tau omega_n chi_2 - omega_n (chi_1 - alpha_i)``
gives ``zeta_{i+1,c} = chi_1``, ``dzeta_{i+1,c} = omega_n chi_2`` and starts at
``chi_1 = alpha_i``, ``chi_2 = 0``. Every state advances by forward Euler once per period.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.laws.common import (
    backstepping_params,
    BAD_STATE,
    BAD_V,
    FieldBlock,
    LEADING_FIELDS,
    LIMITED,
    Network,
    OK,
    rbf_squared_norm,
)
from hyst_node_common.numba_jit import c_pow, inline_kernel

FloatArray = npt.NDArray[np.float64]

FIELDS = LEADING_FIELDS + (
    FieldBlock('e', 1),
    FieldBlock('zeta_c', 2),
    FieldBlock('dzeta_c', 2),
    FieldBlock('alpha', 1, -1),
    FieldBlock('xi', 1),
    FieldBlock('z', 1),
    FieldBlock('theta_hat'),
    FieldBlock('v'),
)


class Params(NamedTuple):
    """The law's constants (``cross_sign`` is s; see :func:`.common.backstepping_params`)."""

    k: FloatArray
    two_a_sq: FloatArray
    g: FloatArray
    gamma: float
    cross_sign: float
    omega_n_rad_s: float
    tau: float
    beta: float
    rho: float
    output_limit: float
    net: Network


class State(NamedTuple):
    """xi_i, theta, each filter's (chi_1, chi_2), and whether the filters have started (1.0)."""

    xi: FloatArray
    theta: FloatArray
    chi_1: FloatArray
    chi_2: FloatArray
    started: FloatArray


class Diagnostics(NamedTuple):
    """One step's values, a block of :data:`FIELDS` each (xi, theta_hat: before the step)."""

    time_s: FloatArray
    zeta_d: FloatArray
    dzeta_d: FloatArray
    e: FloatArray
    zeta_c: FloatArray
    dzeta_c: FloatArray
    alpha: FloatArray
    xi: FloatArray
    z: FloatArray
    theta_hat: FloatArray
    v: FloatArray


def make_params(cfg: ControllerConfig) -> Params:
    """Return the constants of ``cfg``; ValueError for a bad filter constant."""
    shared = backstepping_params(cfg)
    if not (math.isfinite(cfg.filter_omega_n_rad_s) and cfg.filter_omega_n_rad_s > 0.0):
        raise ValueError(
            f'filter omega_n must be finite and > 0, got {cfg.filter_omega_n_rad_s!r}'
        )
    if not (math.isfinite(cfg.filter_tau) and 0.0 < cfg.filter_tau <= 1.0):
        raise ValueError(f'filter tau must be in (0, 1], got {cfg.filter_tau!r}')
    return Params(omega_n_rad_s=cfg.filter_omega_n_rad_s, tau=cfg.filter_tau, **shared)


def initial_state(n: int) -> State:
    """Return the initial state: xi = 0, theta = 0, filters not started."""
    return State(np.zeros(n), np.zeros(1), np.zeros(n - 1), np.zeros(n - 1), np.zeros(1))


def theta_hat(s: State) -> float:
    """Return the adaptive estimate theta."""
    return float(s.theta[0])


@inline_kernel
def step(
    p: Params,
    s: State,
    nxt: State,
    x: FloatArray,
    zd: float,
    dzd: float,
    dt: float,
    d: Diagnostics,
) -> tuple[int, float]:
    """One period of (3.1)-(3.8) and (3.29) (the contract: :mod:`adaptive_ctrl.laws`)."""
    n = x.shape[0]
    started = s.started[0] != 0.0
    theta = s.theta[0]
    ptp = rbf_squared_norm(p.net, x)
    zc, dzc = zd, dzd
    e_prev = 0.0
    alpha = 0.0
    v = 0.0
    for i in range(n):
        if i > 0:  # the filter of alpha_{i-1} (3.1)-(3.2), its next state by forward Euler
            chi_1 = s.chi_1[i - 1] if started else alpha
            chi_2 = s.chi_2[i - 1] if started else 0.0
            w = p.omega_n_rad_s
            nxt.chi_1[i - 1] = chi_1 + dt * (w * chi_2)
            nxt.chi_2[i - 1] = chi_2 + dt * (-2.0 * p.tau * w * chi_2 - w * (chi_1 - alpha))
            zc, dzc = chi_1, w * chi_2
            d.zeta_c[i - 1] = zc
            d.dzeta_c[i - 1] = dzc
        e = x[i] - zc
        z = e - s.xi[i]
        d.e[i] = e
        d.xi[i] = s.xi[i]
        d.z[i] = z
        common = -p.k[i] * e - z
        if i > 0:
            common = common + p.cross_sign * p.g[i - 1] * e_prev
        common = common + dzc - z * theta * ptp / p.two_a_sq[i]
        if i < n - 1:
            alpha = common / p.g[i]
            d.alpha[i] = alpha
        else:
            v = common / (p.g[i] * p.gamma)
        e_prev = e
    if not math.isfinite(v):
        return BAD_V, v
    status, v_out = OK, v
    if p.output_limit > 0.0 and abs(v) > p.output_limit:
        status, v_out = LIMITED, math.copysign(p.output_limit, v)
    finite = True
    for i in range(n):  # compensation (3.3)-(3.5)
        dxi = -p.k[i] * s.xi[i]
        if i > 0:
            dxi -= p.g[i - 1] * s.xi[i - 1]
        if i < n - 1:
            dxi += p.g[i] * s.xi[i + 1] + p.g[i] * (d.zeta_c[i] - d.alpha[i])
        nxt.xi[i] = s.xi[i] + dt * dxi
        finite = finite and math.isfinite(nxt.xi[i])
    rate = 0.0
    for i in range(n):  # adaptive law (3.29)
        rate += p.beta * c_pow(d.z[i], 2.0) * ptp / p.two_a_sq[i]
    nxt.theta[0] = theta + dt * (rate - p.rho * theta)
    finite = finite and math.isfinite(nxt.theta[0])
    for i in range(n - 1):
        finite = finite and math.isfinite(nxt.chi_1[i]) and math.isfinite(nxt.chi_2[i])
    if not finite:
        return BAD_STATE, v
    nxt.started[0] = 1.0
    d.theta_hat[0] = theta
    d.v[0] = v_out
    return status, v_out
