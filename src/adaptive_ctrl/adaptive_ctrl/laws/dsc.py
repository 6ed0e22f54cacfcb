"""
The dynamic-surface baseline ("existing method [20]"): a reconstruction, see SPEC.md.

The recursion of :mod:`adaptive_ctrl.laws.command_filter` without compensation and with one
adaptive parameter per step: first-order filters ``T_f dchi/dt + chi = alpha_i`` (started at
``chi = alpha_i``), surfaces ``s_1 = zeta_1 - zeta_d``, ``s_i = zeta_i - chi^(i-1)``, and

    alpha_i = (-k_i s_i - s_i + s g_{i-1} s_{i-1} + dchi^(i-1) - s_i theta_i S_i) / g_i
    v       = (... the same for i = n ...) / (g_n gamma)
    dtheta_i = beta s_i^2 S_i - rho theta_i,    S_i = P^T P / (2 a_i^2)

(no cross term and ``dchi^(0) = dzeta_d`` for i = 1). Forward Euler once per period. The
diagnostics name the surfaces ``e_i`` and the filter outputs ``zeta_c_i``, ``dzeta_c_i``.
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
    name='dsc',
    law=__name__,
    summary='baseline [20], a reconstruction',
    label='DSC baseline [20] (reconstruction)',
    short_label='DSC [20]',
    plain_label='DSC baseline',
    in_paper=True,
    # The design constants of the proposed method's search space.
    tune_bounds='gains_k=2:40,gains_a=0.1:10,adaptation_rho=0.05:5,adaptation_beta=0.1:20',
    color='tab:red',
    line_style='--',
    params=(
        param_spec(
            'dsc_filter_time_constant_s',
            'double',
            'DSC first-order filter time constant T_f [s]',
            '(0, 10]',
        ),
    ),
    stiff_time_constants=('dsc_filter_time_constant_s',),
)

FIELDS = common.backstepping_fields(compensated=False, theta_per_step=True)


class Params(NamedTuple):
    """The law's constants: the shared ones and the filter time constant T_f."""

    bs: common.Backstepping
    filter_time_constant_s: float


class State(NamedTuple):
    """theta_i, each filter's chi, and whether the filters have started (1.0)."""

    theta: Vector
    chi: Vector
    started: Vector


Diagnostics = common.BacksteppingDiagnostics


def make_params(cfg: ControllerConfig) -> Params:
    """Return the constants of ``cfg``."""
    return Params(common.backstepping_params(cfg), cfg.number('dsc_filter_time_constant_s'))


def initial_state(n: int) -> State:
    """Return the initial state: theta_i = 0, filters not started."""
    return State(np.zeros(n), np.zeros(n - 1), np.zeros(1))


def theta_hat(s: State) -> Vector:
    """Return the adaptive estimates theta_i."""
    return s.theta.copy()


@inline_kernel
def step(
    p: Params, s: State, nxt: State, x: Vector, zd: float, dzd: float, dt: float, d: Diagnostics
) -> tuple[int, float]:
    """One period of the DSC recursion (the contract: :mod:`adaptive_ctrl.laws`)."""
    n = x.shape[0]
    started = s.started[0] != 0.0
    ptp = common.rbf_squared_norm(p.bs.net, x)
    zc, dzc = zd, dzd
    e_prev = 0.0
    alpha = 0.0
    for i in range(n):
        if i > 0:  # the filter of alpha_{i-1}, its next state by forward Euler
            chi = s.chi[i - 1] if started else alpha
            dchi = (alpha - chi) / p.filter_time_constant_s
            nxt.chi[i - 1] = chi + dt * dchi
            zc, dzc = chi, dchi
            d.zeta_c[i - 1] = zc
            d.dzeta_c[i - 1] = dzc
        e = x[i] - zc
        d.e[i] = e
        alpha = common.backstep(p.bs, i, n, e, e, e_prev, dzc, s.theta[i], ptp)
        if i < n - 1:
            d.alpha[i] = alpha
        e_prev = e
    v = alpha  # i = n: the command
    if not math.isfinite(v):
        return common.BAD_V, v
    status, v_out = common.clip(v, p.bs.output_limit)
    finite = True
    for i in range(n):
        theta = s.theta[i]
        rate = p.bs.beta * c_pow(d.e[i], 2.0) * ptp / p.bs.two_a_sq[i] - p.bs.rho * theta
        nxt.theta[i] = theta + dt * rate
        d.theta_hat[i] = theta
        finite = finite and math.isfinite(nxt.theta[i])
    for i in range(n - 1):
        finite = finite and math.isfinite(nxt.chi[i])
    if not finite:
        return common.BAD_STATE, v
    nxt.started[0] = 1.0
    d.v[0] = v_out
    return status, v_out
