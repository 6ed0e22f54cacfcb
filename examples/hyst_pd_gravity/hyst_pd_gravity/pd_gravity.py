"""
``pd_gravity``: PD on the tracking error with gravity feed-forward, a method in one file.

This module is both the method's registry record (:data:`METHOD`, named by the entry point
``pd_gravity`` of the group ``hyst.methods``) and its law (the contract of
:mod:`adaptive_ctrl.laws`: ``FIELDS``, ``Params``, ``State``, ``Diagnostics``,
``make_params``, ``initial_state`` and the kernel ``step``); docs/extending.md explains both.

The law, for the paper's single-link arm ``M q'' + (m_1 g l / 2) sin q = u + M d``, whose
torque ``u`` is the hysteresis output, about ``gamma v``:

    e_1 = zeta_1 - zeta_d,   de_1 = g_1 zeta_2 - dzeta_d,
    v = -K_p e_1 - K_d de_1 + G sin(zeta_1) / gamma,   G = m_1 g l / 2,

so the torque is about ``gamma (-K_p e_1 - K_d de_1) + G sin q``: a PD that cancels the
link's gravity torque. ``v`` is clipped to ``output_limit`` if set (> 0), else to
``command_limit``, as the PID baseline's. No model of the hysteresis beyond its slope, no
adaptation, no memory.

Its own parameters, declared in its record with their defaults, are ``pdg_kp`` and ``pdg_kd``
(``v`` per rad and per rad/s, live) and ``pdg_gravity_torque_n_m`` (G, 4.9 N m for the paper's
arm: m_1 = 1 kg, g = 9.8 m/s^2, l = 1 m); from the controller config it reads
``control_gains_g`` (g_1), ``hysteresis_gamma`` and the limits.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.laws.common import BAD_V, FieldBlock, LEADING_FIELDS, LIMITED, OK
from adaptive_ctrl.methods import Method
from hyst_node_common.numba_jit import c_sin, kernel
from hyst_node_common.paramspec import param_spec

FloatArray = npt.NDArray[np.float64]

# The registry record: read from this source without running it, so literal values only
# (law=__name__: this module is the law; params: param_spec calls of literal arguments).
METHOD = Method(
    name='pd_gravity',
    law=__name__,
    aliases=('pdg',),
    summary='example from outside the project: PD on e_1 with gravity feed-forward',
    label='PD + gravity feed-forward (example)',
    short_label='PD+g',
    plain_label='PD + gravity feed-forward',
    tune_bounds='pdg_kp=0:500,pdg_kd=0:100',
    color='tab:purple',
    # Named after the method (pdg_...); a method from outside gives their defaults.
    params=(
        param_spec('pdg_kp', 'double', 'PD gain K_p on e_1 [1/rad]', '[0, 1e4]', live=True),
        param_spec('pdg_kd', 'double', 'PD gain K_d on de_1/dt [s/rad]', '[0, 1e4]', live=True),
        param_spec(
            'pdg_gravity_torque_n_m',
            'double',
            "gravity torque G = m_1 g l / 2 of the arm's link [N m]",
            '[0, 1e4]',
        ),
    ),
    defaults={'pdg_kp': 18.0, 'pdg_kd': 2.5, 'pdg_gravity_torque_n_m': 4.9},
)

# e_1, its rate, the three terms of v and v.
FIELDS = LEADING_FIELDS + tuple(
    FieldBlock(name) for name in ('e_1', 'de_1', 'p_term', 'd_term', 'g_term', 'v')
)
FIELDS += (FieldBlock('theta_hat', present=False),)


class Params(NamedTuple):
    """The gains, g_1, the gravity feed-forward in units of v and the clip on v."""

    kp: float
    kd: float
    g_1: float
    gravity_v: float
    limit: float


class State(NamedTuple):
    """Nothing: the law has no memory."""


class Diagnostics(NamedTuple):
    """One step's values, a block of :data:`FIELDS` each."""

    time_s: FloatArray
    zeta_d: FloatArray
    dzeta_d: FloatArray
    e_1: FloatArray
    de_1: FloatArray
    p_term: FloatArray
    d_term: FloatArray
    g_term: FloatArray
    v: FloatArray
    theta_hat: FloatArray


def make_params(cfg: ControllerConfig) -> Params:
    """Return the constants of ``cfg``: the gains, g_1, G / gamma and the limit."""
    limit = cfg.output_limit if cfg.output_limit > 0.0 else cfg.command_limit
    gravity_v = cfg.number('pdg_gravity_torque_n_m') / cfg.hysteresis_gamma
    kp, kd = cfg.number('pdg_kp'), cfg.number('pdg_kd')
    return Params(kp, kd, cfg.control_gains_g[0], gravity_v, limit)


def initial_state(n: int) -> State:
    """Return the (empty) state."""
    return State()


@kernel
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
    """Return ``(status, v)`` of one step from the measured ``x`` and the reference now."""
    e1 = x[0] - zd
    de1 = p.g_1 * x[1] - dzd
    p_term = -p.kp * e1
    d_term = -p.kd * de1
    g_term = p.gravity_v * c_sin(x[0])
    v = p_term + d_term + g_term
    if not math.isfinite(v):
        return BAD_V, v
    status, v_out = OK, v
    if abs(v) > p.limit:
        status, v_out = LIMITED, math.copysign(p.limit, v)
    d.e_1[0] = e1
    d.de_1[0] = de1
    d.p_term[0] = p_term
    d.d_term[0] = d_term
    d.g_term[0] = g_term
    d.v[0] = v_out
    return status, v_out
