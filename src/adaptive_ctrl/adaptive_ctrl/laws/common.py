"""
What every control law shares: the reference, the RBF norm, the diagnostics and the status.

The reference ``(zeta_d, dzeta_d/dt)`` (Assumption 1) and the norm ``P(X)^T P(X)``
(2.4)-(2.5), X = zeta, as kernels. No ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
import itertools
import math
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from adaptive_ctrl.config import ControllerConfig
from hyst_node_common.numba_jit import c_exp, inline_kernel, kernel

FloatArray = npt.NDArray[np.float64]

# The status a step returns with its command.
OK = 0
LIMITED = 1  # ok, the output limit clipped v
BAD_V = 2  # the law gave a non-finite v (returned with it); nothing changed
BAD_STATE = 3  # the next controller state is not finite (the raw v returned); nothing changed
BAD_INPUT = 4  # the measured state is not finite; nothing computed

REFERENCE_SINES = 0
REFERENCE_STEP = 1


class ReferenceParams(NamedTuple):
    """The reference of a config for the kernels: sum of sines or a smooth step [rad, s]."""

    kind: int
    offset_rad: float
    step_height_rad: float
    step_start_s: float
    step_rise_s: float
    amplitudes_rad: FloatArray
    frequencies_rad_s: FloatArray
    phases_rad: FloatArray


def reference_params(cfg: ControllerConfig) -> ReferenceParams:
    """Return the reference of ``cfg`` (kind, ranges and term counts checked by the config)."""
    return ReferenceParams(
        REFERENCE_STEP if cfg.reference_kind == 'step' else REFERENCE_SINES,
        cfg.reference_offset_rad,
        cfg.reference_step_height_rad,
        cfg.reference_step_start_s,
        cfg.reference_step_rise_s,
        np.asarray(cfg.reference_amplitudes_rad, dtype=np.float64),
        np.asarray(cfg.reference_frequencies_rad_s, dtype=np.float64),
        np.asarray(cfg.reference_phases_rad, dtype=np.float64),
    )


def reference_key(ref: ReferenceParams) -> tuple[Any, ...]:
    """Return ``ref`` as a hashable key (runs with equal keys share a reference table)."""
    arrays = (ref.amplitudes_rad, ref.frequencies_rad_s, ref.phases_rad)
    return tuple(ref[:5]) + tuple(tuple(a.tolist()) for a in arrays)


@kernel
def reference_eval(ref: ReferenceParams, t: float) -> tuple[float, float]:
    """
    Return ``(zeta_d(t), dzeta_d/dt(t))``.

    Sum of sines ``offset + sum_j A_j sin(w_j t + phi_j)``, or the cosine-ramped step
    ``offset + height (1 - cos(pi s)) / 2``, ``s = (t - start) / rise`` clipped to [0, 1].
    """
    offset = ref.offset_rad
    if ref.kind == REFERENCE_SINES:
        r = offset
        dr = 0.0
        for j in range(ref.amplitudes_rad.shape[0]):
            a = ref.amplitudes_rad[j]
            w = ref.frequencies_rad_s[j]
            ph = ref.phases_rad[j]
            r += a * math.sin(w * t + ph)
            dr += a * w * math.cos(w * t + ph)
        return r, dr
    height = ref.step_height_rad
    rise = ref.step_rise_s
    s = (t - ref.step_start_s) / rise
    if s <= 0.0:
        return offset, 0.0
    if s >= 1.0:
        return offset + height, 0.0
    r = offset + 0.5 * height * (1.0 - math.cos(math.pi * s))
    dr = 0.5 * height * math.pi * math.sin(math.pi * s) / rise
    return r, dr


@kernel
def reference_table(ref: ReferenceParams, dt_ns: int, k0: int, k1: int, out: FloatArray) -> None:
    """
    Write ``(zeta_d, dzeta_d)`` at ``t_k = k dt_ns / 1e9``, ``k0 <= k < k1``, to ``out``.

    The floats :func:`reference_eval` gives a loop at those instants, shared by the runs of
    a batch with the same reference and period.
    """
    for k in range(k0, k1):
        zd, dzd = reference_eval(ref, (k * dt_ns) / 1e9)
        out[2 * (k - k0)] = zd
        out[2 * (k - k0) + 1] = dzd


class Network(NamedTuple):
    """The Gaussian RBF network (2.4): centres kappa_j (l rows of n) and ``1 / eta^2``."""

    centres: FloatArray
    inv_eta2: float


def network(cfg: ControllerConfig) -> Network:
    """
    Return the network of ``cfg`` over the whole state (nonstrict feedback: X = zeta).

    The centres are the regular grid of ``rbf_points_per_dim`` points per axis from
    ``rbf_grid_min`` to ``rbf_grid_max``, the last axis varying fastest.
    """
    axis = np.linspace(cfg.rbf_grid_min, cfg.rbf_grid_max, cfg.rbf_points_per_dim)
    centres = np.array(list(itertools.product(axis, repeat=cfg.order)), dtype=np.float64)
    return Network(centres, 1.0 / (cfg.rbf_width * cfg.rbf_width))


class Backstepping(NamedTuple):
    """
    The constants the adaptive backstepping laws share (command filter, DSC).

    Gains k_i, ``2 a_i^2``, g_i and gamma, the cross-term sign s, beta and rho of the
    adaptive law, the output limit (0: none) and the network.
    """

    k: FloatArray
    two_a_sq: FloatArray
    g: FloatArray
    gamma: float
    cross_sign: float
    beta: float
    rho: float
    output_limit: float
    net: Network


def backstepping_params(cfg: ControllerConfig) -> Backstepping:
    """Return the shared constants of ``cfg``."""
    return Backstepping(
        np.asarray(cfg.gains_k, dtype=np.float64),
        np.asarray([2.0 * a**2 for a in cfg.gains_a], dtype=np.float64),
        np.asarray(cfg.control_gains_g, dtype=np.float64),
        cfg.hysteresis_gamma,
        cfg.cross_sign,
        cfg.adaptation_beta,
        cfg.adaptation_rho,
        cfg.output_limit,
        network(cfg),
    )


class BacksteppingDiagnostics(NamedTuple):
    """One step's values of a backstepping law, a block of :func:`backstepping_fields` each."""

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


@kernel
def rbf_squared_norm(net: Network, x: FloatArray) -> float:
    """Return ``P(X)^T P(X) = sum_j exp(-||X - kappa_j||^2 / eta^2)^2`` (2.4)-(2.5), X = x."""
    total = 0.0
    for j in range(net.centres.shape[0]):
        d = net.centres[j, 0] - x[0]
        acc = d * d
        for i in range(1, x.shape[0]):
            d = net.centres[j, i] - x[i]
            acc += d * d
        p = c_exp(-acc * net.inv_eta2)
        total += p * p
    return total


@inline_kernel
def backstep(
    p: Backstepping,
    i: int,
    n: int,
    e: float,
    z: float,
    e_prev: float,
    dzc: float,
    theta: float,
    ptp: float,
) -> float:
    """
    Return the virtual control alpha_i of step ``i`` of ``n``, or at the last the command v.

    ``(-k_i e_i - z_i + s g_{i-1} e_{i-1} + dzeta_{i,c} - z_i theta S_i) / g_i`` (3.6)-(3.7),
    divided by ``g_n gamma`` instead at i = n (3.8), ``S_i = ptp / (2 a_i^2)``; no cross
    term at i = 1.
    """
    u: float = -p.k[i] * e - z
    if i > 0:
        u = u + p.cross_sign * p.g[i - 1] * e_prev
    u = u + dzc - z * theta * ptp / p.two_a_sq[i]
    g_i: float = p.g[i]
    return u / g_i if i < n - 1 else u / (g_i * p.gamma)


@inline_kernel
def clip(v: float, limit: float) -> tuple[int, float]:
    """Return ``(LIMITED, +-limit)`` if ``limit > 0`` and ``|v| > limit``, else ``(OK, v)``."""
    if limit > 0.0 and abs(v) > limit:
        return LIMITED, math.copysign(limit, v)
    return OK, v


@dataclass(frozen=True)
class FieldBlock:
    """
    A block of diagnostic fields: the scalar ``name``, or ``name_i`` for ``i = first..n + last``.

    :param name: the field, or the prefix of the indexed fields; the name of the block's
        array in the law's diagnostics.
    :param first: the first index i; 0 for a scalar.
    :param last: the last index relative to n (0: n, -1: n - 1).
    :param present: False for a block the law keeps empty (a PID has no ``theta_hat``).
    """

    name: str
    first: int = 0
    last: int = 0
    present: bool = True

    def names(self, n: int) -> tuple[str, ...]:
        """Return the field names of the block for ``n`` states."""
        if not self.present:
            return ()
        if not self.first:
            return (self.name,)
        return tuple(f'{self.name}_{i}' for i in range(self.first, n + self.last + 1))


# The blocks every law's diagnostics begin with, and the ones every law has.
LEADING_FIELDS = (FieldBlock('time_s'), FieldBlock('zeta_d'), FieldBlock('dzeta_d'))
REQUIRED_FIELDS = frozenset(('time_s', 'zeta_d', 'dzeta_d', 'theta_hat', 'v'))


def backstepping_fields(compensated: bool, theta_per_step: bool) -> tuple[FieldBlock, ...]:
    """
    Return the ``FIELDS`` of a backstepping law (:class:`BacksteppingDiagnostics`).

    The errors e_i, the filter outputs zeta_{i,c} and their rates, alpha_1..alpha_{n-1}; the
    compensation xi_i and the compensated errors z_i (``compensated``, else empty), then
    theta_hat (before the step: ``theta_hat_i`` if ``theta_per_step``, else one) and v.
    """
    return LEADING_FIELDS + (
        FieldBlock('e', 1),
        FieldBlock('zeta_c', 2),
        FieldBlock('dzeta_c', 2),
        FieldBlock('alpha', 1, -1),
        FieldBlock('xi', 1, present=compensated),
        FieldBlock('z', 1, present=compensated),
        FieldBlock('theta_hat', 1 if theta_per_step else 0),
        FieldBlock('v'),
    )


def field_names(blocks: tuple[FieldBlock, ...], n: int) -> tuple[str, ...]:
    """Return the diagnostic field names of ``blocks`` for ``n`` states, in data order."""
    return tuple(name for block in blocks for name in block.names(n))


def new_diagnostics(cls: type[Any], blocks: tuple[FieldBlock, ...], n: int) -> Any:
    """Return the diagnostics named tuple ``cls`` of ``blocks``, zeros, for ``n`` states."""
    return cls(*(np.zeros(len(b.names(n))) for b in blocks))


@kernel
def flatten(d: Any, out: FloatArray, start: int) -> None:
    """Write the arrays of the diagnostics ``d`` one after the other to ``out[start:]``."""
    j = start
    for block in d:
        for value in block:
            out[j] = value
            j += 1
