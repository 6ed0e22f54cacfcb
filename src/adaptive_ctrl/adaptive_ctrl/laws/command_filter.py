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
from adaptive_ctrl.laws import common
from adaptive_ctrl.methods import Method
from hyst_node_common.numba_jit import c_pow, inline_kernel
from hyst_node_common.paramspec import param_spec

Vector = npt.NDArray[np.float64]

# The record (adaptive_ctrl.methods: literal values, read without running this module).
METHOD = Method(
    name='command_filter',
    law=__name__,
    aliases=('cf',),
    summary='the paper',
    label='proposed (command filter)',
    short_label='proposed',
    plain_label='proposed (command filter)',
    proposed=True,
    in_paper=True,
    # The design constants the paper chose by trial and error: k_i, a_i (every element in
    # the range), rho and beta.
    tune_bounds='gains_k=2:40,gains_a=0.1:10,adaptation_rho=0.05:5,adaptation_beta=0.1:20',
    color='tab:blue',
    line_style='-',
    params=(
        param_spec(
            'filter_omega_n_rad_s',
            'double',
            'command filter natural frequency omega_n [rad/s]',
            '(0, 1e5]',
        ),
        param_spec('filter_tau', 'double', 'command filter damping tau', '(0, 1]'),
    ),
    stiff_rates=('filter_omega_n_rad_s',),
)

FIELDS = common.backstepping_fields(compensated=True, theta_per_step=False)


class Params(NamedTuple):
    """The law's constants: the shared ones (``bs.cross_sign`` is s), omega_n and tau."""

    bs: common.Backstepping
    omega_n_rad_s: float
    tau: float


class State(NamedTuple):
    """xi_i, theta, each filter's (chi_1, chi_2), and whether the filters have started (1.0)."""

    xi: Vector
    theta: Vector
    chi_1: Vector
    chi_2: Vector
    started: Vector


Diagnostics = common.BacksteppingDiagnostics


def make_params(cfg: ControllerConfig) -> Params:
    """Return the constants of ``cfg``."""
    omega_n, tau = cfg.number('filter_omega_n_rad_s'), cfg.number('filter_tau')
    return Params(common.backstepping_params(cfg), omega_n, tau)


def initial_state(n: int) -> State:
    """Return the initial state: xi = 0, theta = 0, filters not started."""
    return State(np.zeros(n), np.zeros(1), np.zeros(n - 1), np.zeros(n - 1), np.zeros(1))


def theta_hat(s: State) -> float:
    """Return the adaptive estimate theta."""
    return float(s.theta[0])


@inline_kernel
def step(
    p: Params, s: State, nxt: State, x: Vector, zd: float, dzd: float, dt: float, d: Diagnostics
) -> tuple[int, float]:
    """One period of (3.1)-(3.8) and (3.29) (the contract: :mod:`adaptive_ctrl.laws`)."""
    n = x.shape[0]
    started = s.started[0] != 0.0
    theta = s.theta[0]
    ptp = common.rbf_squared_norm(p.bs.net, x)
    zc, dzc = zd, dzd
    e_prev = 0.0
    alpha = 0.0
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
        alpha = common.backstep(p.bs, i, n, e, z, e_prev, dzc, theta, ptp)
        if i < n - 1:
            d.alpha[i] = alpha
        e_prev = e
    v = alpha  # i = n: the command
    if not math.isfinite(v):
        return common.BAD_V, v
    status, v_out = common.clip(v, p.bs.output_limit)
    finite = True
    for i in range(n):  # compensation (3.3)-(3.5)
        dxi = -p.bs.k[i] * s.xi[i]
        if i > 0:
            dxi -= p.bs.g[i - 1] * s.xi[i - 1]
        if i < n - 1:
            dxi += p.bs.g[i] * s.xi[i + 1] + p.bs.g[i] * (d.zeta_c[i] - d.alpha[i])
        nxt.xi[i] = s.xi[i] + dt * dxi
        finite = finite and math.isfinite(nxt.xi[i])
    rate = 0.0
    for i in range(n):  # adaptive law (3.29)
        rate += p.bs.beta * c_pow(d.z[i], 2.0) * ptp / p.bs.two_a_sq[i]
    nxt.theta[0] = theta + dt * (rate - p.bs.rho * theta)
    finite = finite and math.isfinite(nxt.theta[0])
    for i in range(n - 1):
        finite = finite and math.isfinite(nxt.chi_1[i]) and math.isfinite(nxt.chi_2[i])
    if not finite:
        return common.BAD_STATE, v
    nxt.started[0] = 1.0
    d.theta_hat[0] = theta
    d.v[0] = v_out
    return status, v_out
