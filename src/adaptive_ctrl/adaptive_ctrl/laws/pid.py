"""
The PID baseline on the tracking error, with conditional-integration anti-windup.

``e_1 = zeta_1 - zeta_d``, ``de_1 = g_1 zeta_2 - dzeta_d`` (the measured velocity and the
reference generator's rate: no differentiation of data) and
``v = -K_p e_1 - K_i I - K_d de_1`` with ``I`` the integral of e_1 (forward Euler). ``v`` is
clipped to ``output_limit`` if set (> 0), else to the node's ``command_limit``: the limit the
other methods are held to. Anti-windup by conditional integration: while ``v`` is clipped,
the integral is held wherever ``e_1`` would drive it further into the limit (``e_1 v < 0``)
and integrates where it unwinds it. No model, no RBF network, no adaptive parameter.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.laws.common import BAD_STATE, BAD_V, clip, FieldBlock, LEADING_FIELDS, LIMITED
from adaptive_ctrl.methods import Method
from hyst_node_common.numba_jit import inline_kernel
from hyst_node_common.paramspec import param_spec

Vector = npt.NDArray[np.float64]

# The record (adaptive_ctrl.methods: literal values, read without running this module). The
# gains are live; 0 switches a term off.
METHOD = Method(
    name='pid',
    law=__name__,
    summary='baseline: PID on e_1 with conditional-integration anti-windup',
    label='PID baseline',
    short_label='PID',
    plain_label='PID baseline',
    # Its three gains, from 0 (term off) to 25-125 times the hand-chosen ones.
    tune_bounds='pid_kp=0:500,pid_ki=0:5000,pid_kd=0:100',
    color='tab:green',
    params=(
        param_spec(
            'pid_kp',
            'double',
            'PID proportional gain K_p on e_1 = zeta_1 - zeta_d (method pid) [1/rad]: '
            'v = -(K_p e_1 + K_i int e_1 dt + K_d de_1/dt)',
            '[0, 1e4]',
            live=True,
        ),
        param_spec(
            'pid_ki',
            'double',
            'PID integral gain K_i (method pid) [1/(rad s)]; the integral is held while the '
            'command is clipped (by output_limit, else command_limit) and integrating would '
            'push it further into the limit (conditional-integration anti-windup)',
            '[0, 1e4]',
            live=True,
        ),
        param_spec(
            'pid_kd',
            'double',
            'PID derivative gain K_d (method pid) [s/rad], on de_1/dt = g_1 zeta_2 - dzeta_d: '
            'the measured velocity and the reference rate, no differentiation of data',
            '[0, 1e4]',
            live=True,
        ),
    ),
)

# e_1, its rate de_1, the integral of e_1 used in this step [rad s], the three terms and v.
FIELDS = LEADING_FIELDS + tuple(
    FieldBlock(name) for name in ('e_1', 'de_1', 'int_e_1', 'p_term', 'i_term', 'd_term', 'v')
)
FIELDS += (FieldBlock('theta_hat', present=False),)


class Params(NamedTuple):
    """The gains, g_1 and the clip on v."""

    kp: float
    ki: float
    kd: float
    g_1: float
    limit: float


class State(NamedTuple):
    """The integral of e_1 [rad s]."""

    integral: Vector


class Diagnostics(NamedTuple):
    """One step's values, a block of :data:`FIELDS` each (int_e_1: before the step)."""

    time_s: Vector
    zeta_d: Vector
    dzeta_d: Vector
    e_1: Vector
    de_1: Vector
    int_e_1: Vector
    p_term: Vector
    i_term: Vector
    d_term: Vector
    v: Vector
    theta_hat: Vector


def limit(cfg: ControllerConfig) -> float:
    """Return the clip on ``v``: ``output_limit`` if set (> 0), else ``command_limit``."""
    return cfg.output_limit if cfg.output_limit > 0.0 else cfg.command_limit


def make_params(cfg: ControllerConfig) -> Params:
    """Return the constants of ``cfg``."""
    kp, ki, kd = (cfg.number(name) for name in ('pid_kp', 'pid_ki', 'pid_kd'))
    return Params(kp, ki, kd, cfg.control_gains_g[0], limit(cfg))


def initial_state(n: int) -> State:
    """Return the initial state: integral 0."""
    return State(np.zeros(1))


@inline_kernel
def step(
    p: Params, s: State, nxt: State, x: Vector, zd: float, dzd: float, dt: float, d: Diagnostics
) -> tuple[int, float]:
    """One period of the PID law (the contract: :mod:`adaptive_ctrl.laws`)."""
    e1 = x[0] - zd
    de1 = p.g_1 * x[1] - dzd
    integral = s.integral[0]
    p_term = -p.kp * e1
    i_term = -p.ki * integral
    d_term = -p.kd * de1
    v = p_term + i_term + d_term
    if not math.isfinite(v):
        return BAD_V, v
    status, v_out = clip(v, p.limit)
    if status == LIMITED and e1 * v < 0.0:  # held: e_1 would push v further out
        nxt.integral[0] = integral
    else:
        nxt.integral[0] = integral + dt * e1
    if not math.isfinite(nxt.integral[0]):
        return BAD_STATE, v
    d.e_1[0] = e1
    d.de_1[0] = de1
    d.int_e_1[0] = integral
    d.p_term[0] = p_term
    d.i_term[0] = i_term
    d.d_term[0] = d_term
    d.v[0] = v_out
    return status, v_out
