"""
Compiled controllers: RBF norm, references and both control laws on flat float64 arrays.

The readable classes (:mod:`adaptive_ctrl.controllers`, ``rbf``, ``reference``,
``command_filter``) stay the oracle and do the configuration, its checks and the layout of the
diagnostics; the numba kernels here (:func:`hyst_node_common.numba_jit.kernel`) repeat their
operations in the same order. Two places cannot be bit-identical: numpy's SIMD ``exp`` and the
BLAS dot product in ``P^T P`` round differently from the C library's ``exp`` and a sequential
sum (1 ulp of ``P^T P``); everything else is the same float operation for operation
(``z_i ** 2`` calls the C ``pow``, as numpy's scalar power does, see
:mod:`hyst_node_common.numba_jit`; LLVM may merge the reference's ``sin`` and ``cos`` of one
angle into one ``sincos`` call, which in glibc returns the same two floats).

Symbols as in :mod:`adaptive_ctrl.controllers` (SPEC.md): RBF (2.4)-(2.5)
``P^T P = sum_j exp(-||X - kappa_j||^2 / eta^2)^2`` with X = zeta; the references of
:mod:`adaptive_ctrl.reference`; command filters (3.1)-(3.2) with ``zeta_{i+1,c} = chi_1``,
``dzeta_{i+1,c} = omega_n chi_2``; compensation (3.3)-(3.5), virtual controls and law
(3.6)-(3.8), adaptive law (3.29); the DSC baseline's recursion with ``z_i = e_i = s_i``.

Layouts: controller parameters ``cp`` (:func:`pack_controller`): the header ``C_*``, then
``k_i`` (n), ``2 a_i^2`` (n, computed in Python exactly as the oracle does), ``g_i`` (n), the
sine amplitudes, frequencies and phases (m each), the RBF centres (l rows of n). Its layout
slots (:func:`_set_layout`) say where the sines and centres are, the parts of the controller
state ``cs`` (:func:`_state_layout`) and each block of the diagnostics, whose order is the
one declaration :data:`adaptive_ctrl.controllers.FIELD_LAYOUTS`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
import sys

import numpy as np
import numpy.typing as npt

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.controllers import (
    controller_class,
    ControllerBase,
    ControllerDiverged,
    ControlStep,
    FIELD_LAYOUTS,
    field_names,
    field_offsets,
    make_controller,
    pid_limit,
)
from adaptive_ctrl.rbf import GaussianRBF
from hyst_node_common import numba_jit
from hyst_node_common.numba_jit import c_exp, c_pow, guard_cache, kernel

FloatArray = npt.NDArray[np.float64]

METHOD_COMMAND_FILTER = 0
METHOD_DSC = 1
METHOD_PID = 2
METHOD_CODES = {'command_filter': METHOD_COMMAND_FILTER, 'dsc': METHOD_DSC, 'pid': METHOD_PID}
REF_SINES = 0
REF_STEP = 1

# Status codes of controller_step.
CTRL_OK = 0
CTRL_LIMITED = 1  # ok, the output limit clipped v
CTRL_BAD_V = 2  # ControllerDiverged: the law gave a non-finite v (returned)
CTRL_BAD_STATE = 3  # ControllerDiverged: the next controller state is non-finite
CTRL_BAD_INPUT = 4  # ValueError: the measured state is not finite

# Parameter vector header.
C_METHOD = 0
C_ORDER = 1
C_SIGN = 2  # s of s g_{i-1} e_{i-1}: -1 corrected, +1 paper_printed
C_GAMMA = 3  # known hysteresis slope gamma
C_OMEGA = 4  # command filter omega_n [rad/s]
C_TAU = 5  # command filter damping tau
C_TF = 6  # DSC filter time constant T_f [s]
C_RHO = 7  # sigma-modification rho of (3.29)
C_BETA = 8  # adaptation gain beta of (3.29)
C_LIMIT = 9  # output limit on v (0: none)
C_INV_ETA2 = 10  # 1 / eta^2
C_N_CENTRES = 11  # l
C_REF_KIND = 12
C_REF_OFFSET = 13
C_STEP_HEIGHT = 14
C_STEP_START = 15
C_STEP_RISE = 16
C_N_TERMS = 17  # m, sine terms
C_TWO = 18  # the exponent 2.0, read at run time so z ** 2 stays a C pow call
# Layout slots (indices into cp and cs, exact floats), written by _set_layout.
C_O_SINES = 19  # cp index of the first sine amplitude
C_O_CENTRES = 20  # cp index of the first RBF centre
C_S_XI = 21  # cs index of xi_1 (-1: none)
C_S_FILTERS = 22  # cs index of the first filter's state
C_S_WIDTH = 23  # values per filter state
C_S_USED = 24  # cs[1:C_S_USED] is the controller state
C_N_THETA = 25  # theta estimates at cs[1:1 + C_N_THETA]
# PID baseline.
C_KP = 26  # K_p
C_KI = 27  # K_i
C_KD = 28  # K_d
C_PID_LIMIT = 29  # the clip on v: output_limit if set, else command_limit
# The offset of each block of the diagnostics (-1: the method has none).
FIELD_SLOTS: tuple[str, ...] = ('time_s', 'zeta_d', 'dzeta_d', 'e', 'zeta_c', 'dzeta_c', 'alpha')
FIELD_SLOTS += ('xi', 'z', 'theta_hat', 'v')
FIELD_SLOTS += ('e_1', 'de_1', 'int_e_1', 'p_term', 'i_term', 'd_term')
(C_F_TIME, C_F_ZD, C_F_DZD, C_F_E, C_F_ZC, C_F_DZC, C_F_ALPHA, C_F_XI, C_F_Z, C_F_THETA, C_F_V) = (
    range(30, 41)
)
(C_F_E1, C_F_DE1, C_F_INT, C_F_P, C_F_I, C_F_D) = range(41, 30 + len(FIELD_SLOTS))
C_HEADER = 30 + len(FIELD_SLOTS)
if {b.name for layout in FIELD_LAYOUTS.values() for b in layout} != set(FIELD_SLOTS):
    raise AssertionError('FIELD_SLOTS must name every block of controllers.FIELD_LAYOUTS')

# The controller state vector.
S_INIT = 0
S_THETA = 1
S_INTEGRAL = 1  # PID: the integral of e_1


def state_size(order: int) -> int:
    """Return the length of the controller state (and work) vector for ``order`` states."""
    return 3 * order


def n_fields(method: str, order: int) -> int:
    """Return the number of diagnostic values of ``method`` for ``order`` states."""
    return len(field_names(method, order))


def _state_layout(method: str, n: int) -> tuple[int, int, int, int, int]:
    """
    Return the cs slots of ``method``: (xi_1, first filter, width, used, thetas).

    ``cs[0]``: filters initialised (0/1); the theta estimates from ``cs[1]``; command filter:
    ``xi`` at ``cs[2:2+n]``, then ``(chi_1, chi_2)`` per filter; DSC: ``chi`` per filter.
    """
    if method == 'command_filter':
        return 2, 2 + n, 2, 3 * n, 1
    if method == 'pid':
        return -1, 2, 0, 2, 0
    return -1, 1 + n, 1, 2 * n, n


def _set_layout(cp: FloatArray, method: str, n: int, m: int) -> None:
    """Write the layout slots of ``method`` for ``n`` states and ``m`` sine terms into ``cp``."""
    cp[C_O_SINES] = C_HEADER + 3 * n
    cp[C_O_CENTRES] = C_HEADER + 3 * n + 3 * m
    cp[C_S_XI : C_N_THETA + 1] = _state_layout(method, n)
    offsets = field_offsets(method, n)
    for slot, name in enumerate(FIELD_SLOTS):
        cp[C_F_TIME + slot] = offsets[name][0] if name in offsets else -1
    if method == 'pid':
        # C_F_E is where every method's e_1 is (the batch engine reads it there).
        cp[C_F_E] = cp[C_F_E1]


def _pack(cfg: ControllerConfig, rbf: GaussianRBF) -> FloatArray:
    """Return the parameter vector of ``cfg`` with the RBF centres of ``rbf``."""
    n = cfg.order
    m = len(cfg.reference_amplitudes_rad)
    centres = np.ascontiguousarray(rbf.centres, dtype=np.float64)
    n_c = int(centres.shape[0])
    cp = np.zeros(C_HEADER + 3 * n + 3 * m + n_c * n)
    cp[C_METHOD] = METHOD_CODES[cfg.method]
    cp[C_ORDER] = n
    cp[C_SIGN] = cfg.cross_sign
    cp[C_GAMMA] = cfg.hysteresis_gamma
    cp[C_OMEGA] = cfg.filter_omega_n_rad_s
    cp[C_TAU] = cfg.filter_tau
    cp[C_TF] = cfg.dsc_filter_time_constant_s
    cp[C_RHO] = cfg.adaptation_rho
    cp[C_BETA] = cfg.adaptation_beta
    cp[C_LIMIT] = cfg.output_limit
    cp[C_KP] = cfg.pid_kp
    cp[C_KI] = cfg.pid_ki
    cp[C_KD] = cfg.pid_kd
    cp[C_PID_LIMIT] = pid_limit(cfg)
    cp[C_INV_ETA2] = 1.0 / (rbf.width * rbf.width)
    cp[C_N_CENTRES] = n_c
    cp[C_REF_KIND] = REF_STEP if cfg.reference_kind == 'step' else REF_SINES
    cp[C_REF_OFFSET] = cfg.reference_offset_rad
    cp[C_STEP_HEIGHT] = cfg.reference_step_height_rad
    cp[C_STEP_START] = cfg.reference_step_start_s
    cp[C_STEP_RISE] = cfg.reference_step_rise_s
    cp[C_N_TERMS] = m
    cp[C_TWO] = 2.0
    _set_layout(cp, cfg.method, n, m)
    o = C_HEADER
    cp[o : o + n] = cfg.gains_k
    # 2 a_i^2 with Python's float power, the oracle's expression (2.0 * a[i] ** 2).
    cp[o + n : o + 2 * n] = [2.0 * a**2 for a in cfg.gains_a]
    cp[o + 2 * n : o + 3 * n] = cfg.control_gains_g
    o = int(cp[C_O_SINES])
    cp[o : o + m] = cfg.reference_amplitudes_rad
    cp[o + m : o + 2 * m] = cfg.reference_frequencies_rad_s
    cp[o + 2 * m : o + 3 * m] = cfg.reference_phases_rad
    cp[int(cp[C_O_CENTRES]) :] = centres.ravel()
    return cp


@dataclass(frozen=True)
class ControllerLayout:
    """A packed controller: parameter vector, diagnostic names and the RBF network."""

    params: FloatArray
    field_names: tuple[str, ...]
    rbf: GaussianRBF


def controller_layout(cfg: ControllerConfig) -> ControllerLayout:
    """
    Validate ``cfg`` exactly as the readable controller does and return its packed form.

    :raises ValueError: where :func:`~adaptive_ctrl.controllers.make_controller` raises.
    """
    ref = make_controller(cfg)
    return ControllerLayout(_pack(cfg, ref.rbf), ref.field_names, ref.rbf)


def pack_controller(cfg: ControllerConfig) -> FloatArray:
    """Return the parameter vector of ``cfg`` (validated as by ``make_controller``)."""
    return controller_layout(cfg).params


@kernel
def reference_eval(cp: FloatArray, t: float) -> tuple[float, float]:
    """Return ``(zeta_d(t), dzeta_d/dt(t))`` of the packed reference."""
    offset = cp[C_REF_OFFSET]
    if int(cp[C_REF_KIND]) == REF_SINES:
        m = int(cp[C_N_TERMS])
        o = int(cp[C_O_SINES])
        r = offset
        dr = 0.0
        for j in range(m):
            a = cp[o + j]
            w = cp[o + m + j]
            ph = cp[o + 2 * m + j]
            r += a * math.sin(w * t + ph)
            dr += a * w * math.cos(w * t + ph)
        return r, dr
    height = cp[C_STEP_HEIGHT]
    rise = cp[C_STEP_RISE]
    s = (t - cp[C_STEP_START]) / rise
    if s <= 0.0:
        return offset, 0.0
    if s >= 1.0:
        return offset + height, 0.0
    r = offset + 0.5 * height * (1.0 - math.cos(math.pi * s))
    dr = 0.5 * height * math.pi * math.sin(math.pi * s) / rise
    return r, dr


@kernel
def rbf_squared_norm(cp: FloatArray, x: FloatArray, xo: int) -> float:
    """Return ``P(X)^T P(X)`` over the packed centres for ``X = x[xo:xo + n]`` (2.4)-(2.5)."""
    n = int(cp[C_ORDER])
    n_c = int(cp[C_N_CENTRES])
    inv_eta2 = cp[C_INV_ETA2]
    base = int(cp[C_O_CENTRES])
    total = 0.0
    for j in range(n_c):
        cb = base + j * n
        d = cp[cb] - x[xo]
        acc = d * d
        for i in range(1, n):
            d = cp[cb + i] - x[xo + i]
            acc += d * d
        p = c_exp(-acc * inv_eta2)
        total += p * p
    return total


@kernel
def _filter_step(
    cp: FloatArray, cs: FloatArray, w: FloatArray, ci: int, init: bool, alpha: float, dt: float
) -> tuple[float, float]:
    """
    Return ``(zeta_c, dzeta_c)`` of the filter at ``cs[ci]`` (unset: it starts at ``alpha``).

    Writes its state one forward-Euler step on to ``w[ci]``: (3.1)-(3.2), DSC its first order.
    """
    if int(cp[C_METHOD]) == METHOD_COMMAND_FILTER:
        c1 = cs[ci] if init else alpha
        c2 = cs[ci + 1] if init else 0.0
        omega = cp[C_OMEGA]
        w[ci] = c1 + dt * (omega * c2)
        w[ci + 1] = c2 + dt * (-2.0 * cp[C_TAU] * omega * c2 - omega * (c1 - alpha))
        return c1, omega * c2
    chi = cs[ci] if init else alpha
    dchi = (alpha - chi) / cp[C_TF]
    w[ci] = chi + dt * dchi
    return chi, dchi


@kernel
def _virtual_controls(
    cp: FloatArray,
    cs: FloatArray,
    w: FloatArray,
    x: FloatArray,
    xo: int,
    dt: float,
    out: FloatArray,
    oo: int,
    zd: float,
    dzd: float,
    ptp: float,
) -> float:
    """
    Return ``v`` of the recursion (3.3)-(3.8) (DSC: with ``z_i = e_i``, theta_i per step).

    Writes e_i, zeta_c, dzeta_c, alpha_i (command filter also xi_i, z_i) to ``out`` and the
    filters' next states to ``w``, as the readable controllers' ``_virtual_controls``.
    """
    n = int(cp[C_ORDER])
    cf = int(cp[C_METHOD]) == METHOD_COMMAND_FILTER
    init = cs[S_INIT] != 0.0
    sign = cp[C_SIGN]
    kk = C_HEADER
    dn = kk + n
    gg = kk + 2 * n
    s_xi = int(cp[C_S_XI])
    s_f = int(cp[C_S_FILTERS])
    s_w = int(cp[C_S_WIDTH])
    o_e = oo + int(cp[C_F_E])
    o_zc = oo + int(cp[C_F_ZC])
    o_dzc = oo + int(cp[C_F_DZC])
    o_al = oo + int(cp[C_F_ALPHA])
    o_xi = oo + int(cp[C_F_XI])
    o_z = oo + int(cp[C_F_Z])
    zc = zd
    dzc = dzd
    e_prev = 0.0
    alpha = 0.0
    v = 0.0
    for i in range(n):
        if i > 0:
            zc, dzc = _filter_step(cp, cs, w, s_f + s_w * (i - 1), init, alpha, dt)
            out[o_zc + i - 1] = zc
            out[o_dzc + i - 1] = dzc
        e = x[xo + i] - zc
        out[o_e + i] = e
        if cf:
            xi_i = cs[s_xi + i]
            z = e - xi_i
            out[o_xi + i] = xi_i
            out[o_z + i] = z
            theta = cs[S_THETA]
        else:
            z = e
            theta = cs[S_THETA + i]
        common = -cp[kk + i] * e - z
        if i > 0:
            common = common + sign * cp[gg + i - 1] * e_prev
        common = common + dzc - z * theta * ptp / cp[dn + i]
        if i < n - 1:
            alpha = common / cp[gg + i]
            out[o_al + i] = alpha
        else:
            v = common / (cp[gg + i] * cp[C_GAMMA])
        e_prev = e
    return v


@kernel
def _adapt(
    cp: FloatArray, cs: FloatArray, w: FloatArray, dt: float, out: FloatArray, oo: int, ptp: float
) -> None:
    """Write xi (3.3)-(3.5) and theta (3.29) one Euler step on to ``w`` (DSC: theta_i)."""
    n = int(cp[C_ORDER])
    dn = C_HEADER + n
    gg = C_HEADER + 2 * n
    beta = cp[C_BETA]
    rho = cp[C_RHO]
    two = cp[C_TWO]
    if int(cp[C_METHOD]) != METHOD_COMMAND_FILTER:
        o_e = oo + int(cp[C_F_E])
        for i in range(n):
            th_i = cs[S_THETA + i]
            w[S_THETA + i] = th_i + dt * (
                beta * c_pow(out[o_e + i], two) * ptp / cp[dn + i] - rho * th_i
            )
        return
    sx = int(cp[C_S_XI])
    o_zc = oo + int(cp[C_F_ZC])
    o_al = oo + int(cp[C_F_ALPHA])
    o_z = oo + int(cp[C_F_Z])
    for i in range(n):
        xi_i = cs[sx + i]
        d = -cp[C_HEADER + i] * xi_i
        if i > 0:
            d -= cp[gg + i - 1] * cs[sx + i - 1]
        if i < n - 1:
            d += cp[gg + i] * cs[sx + i + 1] + cp[gg + i] * (out[o_zc + i] - out[o_al + i])
        w[sx + i] = xi_i + dt * d
    acc = 0.0
    for i in range(n):
        acc += beta * c_pow(out[o_z + i], two) * ptp / cp[dn + i]
    theta = cs[S_THETA]
    w[S_THETA] = theta + dt * (acc - rho * theta)


@kernel
def _pid_step(
    cp: FloatArray,
    cs: FloatArray,
    x: FloatArray,
    xo: int,
    dt: float,
    out: FloatArray,
    oo: int,
    zd: float,
    dzd: float,
) -> tuple[int, float]:
    """
    Step the PID baseline: :class:`adaptive_ctrl.controllers.PIDController`, compiled.

    ``v = -K_p e_1 - K_i I - K_d de_1``, ``de_1 = g_1 zeta_2 - dzeta_d``, clipped to
    ``C_PID_LIMIT``; the integral I is held while clipped where ``e_1 v < 0`` (anti-windup).
    Commits into ``cs`` only on success; returns ``(status, v)`` as :func:`controller_step`.
    """
    n = int(cp[C_ORDER])
    e1 = x[xo] - zd
    de1 = cp[C_HEADER + 2 * n] * x[xo + 1] - dzd
    integral = cs[S_INTEGRAL]
    p_term = -cp[C_KP] * e1
    i_term = -cp[C_KI] * integral
    d_term = -cp[C_KD] * de1
    v = p_term + i_term + d_term
    if not math.isfinite(v):
        return CTRL_BAD_V, v
    lim = cp[C_PID_LIMIT]
    status = CTRL_OK
    v_out = v
    if abs(v) > lim:
        status = CTRL_LIMITED
        v_out = math.copysign(lim, v)
    if status == CTRL_LIMITED and e1 * v < 0.0:
        new_integral = integral
    else:
        new_integral = integral + dt * e1
    if not math.isfinite(new_integral):
        return CTRL_BAD_STATE, v
    out[oo + int(cp[C_F_E1])] = e1
    out[oo + int(cp[C_F_DE1])] = de1
    out[oo + int(cp[C_F_INT])] = integral
    out[oo + int(cp[C_F_P])] = p_term
    out[oo + int(cp[C_F_I])] = i_term
    out[oo + int(cp[C_F_D])] = d_term
    out[oo + int(cp[C_F_V])] = v_out
    cs[S_INIT] = 1.0
    cs[S_INTEGRAL] = new_integral
    return status, v_out


@kernel
def controller_step(
    cp: FloatArray,
    cs: FloatArray,
    w: FloatArray,
    t: float,
    x: FloatArray,
    xo: int,
    dt: float,
    out: FloatArray,
    oo: int,
    rtab: FloatArray,
    ro: int,
) -> tuple[int, float]:
    """
    One control step at ``t`` from the measured state ``x[xo:xo + n]``; advance by ``dt``.

    Writes the diagnostics to ``out[oo:oo + n_fields]`` (``field_names`` order) and commits
    the new controller state into ``cs`` only on success (``w`` is scratch of the same size).
    Returns ``(status, v)``: ``CTRL_OK``/``CTRL_LIMITED`` with the command after the limit,
    ``CTRL_BAD_V`` with the non-finite law output, ``CTRL_BAD_STATE`` with the raw ``v``, or
    ``CTRL_BAD_INPUT`` (nothing computed). On an error nothing in ``cs`` changes.
    ``rtab`` (empty: not used) holds ``(zeta_d, dzeta_d)`` of ``t`` at ``rtab[ro:ro + 2]``,
    see :func:`reference_table`.
    """
    n = int(cp[C_ORDER])
    for i in range(n):
        if not math.isfinite(x[xo + i]):
            return CTRL_BAD_INPUT, 0.0
    if rtab.shape[0] > 0:
        zd = rtab[ro]
        dzd = rtab[ro + 1]
    else:
        zd, dzd = reference_eval(cp, t)
    out[oo + int(cp[C_F_TIME])] = t
    out[oo + int(cp[C_F_ZD])] = zd
    out[oo + int(cp[C_F_DZD])] = dzd
    if int(cp[C_METHOD]) == METHOD_PID:
        return _pid_step(cp, cs, x, xo, dt, out, oo, zd, dzd)
    ptp = rbf_squared_norm(cp, x, xo)
    v = _virtual_controls(cp, cs, w, x, xo, dt, out, oo, zd, dzd, ptp)
    if not math.isfinite(v):
        return CTRL_BAD_V, v
    status, v_out, lim = CTRL_OK, v, cp[C_LIMIT]
    if lim > 0.0 and abs(v) > lim:  # the output limit
        status, v_out = CTRL_LIMITED, math.copysign(lim, v)
    _adapt(cp, cs, w, dt, out, oo, ptp)
    used = int(cp[C_S_USED])
    for j in range(1, used):
        if not math.isfinite(w[j]):
            return CTRL_BAD_STATE, v
    o_th = oo + int(cp[C_F_THETA])
    for j in range(int(cp[C_N_THETA])):
        out[o_th + j] = cs[S_THETA + j]
    out[oo + int(cp[C_F_V])] = v_out
    cs[S_INIT] = 1.0
    for j in range(1, used):
        cs[j] = w[j]
    return status, v_out


@kernel
def reference_table(cp: FloatArray, dt_ns: int, k0: int, k1: int, out: FloatArray) -> None:
    """
    Write ``(zeta_d, dzeta_d)`` at ``t_k = k dt_ns / 1e9``, ``k0 <= k < k1``, to ``out``.

    The floats :func:`reference_eval` gives the loop at those instants, shared by all runs of
    a batch with the same reference and period.
    """
    for k in range(k0, k1):
        zd, dzd = reference_eval(cp, (k * dt_ns) / 1e9)
        out[2 * (k - k0)] = zd
        out[2 * (k - k0) + 1] = dzd


def reference_key(cp: FloatArray) -> tuple[float, ...]:
    """Return the packed reference of ``cp`` (kind, offset, step, sine terms) as a key."""
    m = int(cp[C_N_TERMS])
    o = int(cp[C_O_SINES])
    return tuple(cp[C_REF_KIND : C_N_TERMS + 1].tolist()) + tuple(cp[o : o + 3 * m].tolist())


_NO_TABLE = np.zeros(0)


def diverged_message(status: int, v: float, t_s: object) -> str:
    """Return the readable controller's ControllerDiverged message for a status code."""
    if status == CTRL_BAD_V:
        # The readable law computes v as a numpy float64 (repr 'np.float64(nan)').
        return f'control law gave v = {np.float64(v)!r}'
    return f'controller state became non-finite at t = {t_s!r} s'


class FastController(ControllerBase):
    """
    Compiled drop-in for the readable controller of the config's method.

    Same interface, floats and exceptions; ``step_into`` is the allocation-free variant for
    hot loops. Config, checks and Lyapunov function are the readable ones (ControllerBase).
    """

    def __init__(self, cfg: ControllerConfig) -> None:
        """Create the controller in its initial state (xi = 0, theta = 0, filters unset)."""
        readable = controller_class(cfg.method)
        super().__init__(cfg)
        readable.make_filters(cfg)  # their parameters checked as the readable one does
        self.method = cfg.method
        self.field_names = field_names(cfg.method, self.n)
        self._cp = _pack(cfg, self.rbf)
        self._cs = np.zeros(state_size(self.n))
        self._w = np.zeros(state_size(self.n))
        self._out = np.zeros(len(self.field_names))
        self.limited = False

    @property
    def params(self) -> FloatArray:
        """Return the packed parameter vector (read it, do not change it)."""
        return self._cp

    @property
    def theta_hat(self) -> float | FloatArray:
        """Return the adaptive estimate: a float (command_filter), theta_hat_i (dsc; pid none)."""
        if self.method == 'command_filter':
            return float(self._cs[S_THETA])
        return self._cs[S_THETA : S_THETA + int(self._cp[C_N_THETA])].copy()

    @property
    def integral(self) -> float:
        """Return the PID's integral of e_1 [rad s] (0 for the other methods)."""
        return float(self._cs[S_INTEGRAL]) if self.method == 'pid' else 0.0

    @property
    def xi(self) -> FloatArray:
        """Return the compensation signals xi_i (command_filter; zeros for dsc)."""
        s_xi = int(self._cp[C_S_XI])
        if s_xi < 0:
            return np.zeros(self.n)
        return self._cs[s_xi : s_xi + self.n].copy()

    def reset(self) -> None:
        """Return to the initial state."""
        self._cs[:] = 0.0
        self.steps = 0
        self.limited = False

    def reconfigure(self, cfg: ControllerConfig) -> None:
        """Switch to ``cfg`` as the readable controller does; the parameters are packed anew."""
        super().reconfigure(cfg)
        self._cp = _pack(cfg, self.rbf)

    def _run(self, t_s: float, x: FloatArray, dt_s: float, out: FloatArray) -> float:
        status, v = controller_step(
            self._cp, self._cs, self._w, float(t_s), x, 0, float(dt_s), out, 0, _NO_TABLE, 0
        )
        if status > CTRL_LIMITED:
            if status == CTRL_BAD_INPUT:
                raise ValueError(f'state must be finite, got {x.tolist()}')
            raise ControllerDiverged(diverged_message(status, v, t_s))
        self.limited = status == CTRL_LIMITED
        self.steps += 1
        return float(v)

    def step(self, t_s: float, state: Sequence[float] | FloatArray, dt_s: float) -> ControlStep:
        """Return the readable controller's step (same floats, same errors), compiled."""
        x = self._check_state(state)
        v = self._run(t_s, x, dt_s, self._out)
        return ControlStep(v, tuple(self._out.tolist()), self.limited)

    def step_into(self, t_s: float, state: FloatArray, dt_s: float, out: FloatArray) -> float:
        """
        Like :meth:`step` without allocations: return ``v``, write the diagnostics to ``out``.

        ``state``: contiguous float64, n entries; ``out``: float64, ``len(field_names)``
        (undefined after an exception, as :meth:`step` raises). ``limited``: v was clipped.
        """
        if state.shape[0] != self.n:
            raise ValueError(f'state must have {self.n} entries, got shape {state.shape}')
        if out.shape[0] != len(self.field_names):
            raise ValueError(f'out must have {len(self.field_names)} entries, got {out.shape[0]}')
        return self._run(t_s, state, dt_s, out)

    def lyapunov(self, t_s: float, state: Sequence[float] | FloatArray) -> float:
        """Return V_n = 1/2 sum z_i^2 for the current controller state (command_filter)."""
        if self.method != 'command_filter':
            raise ValueError('lyapunov() is defined for the command_filter method only')
        init = self._cs[S_INIT] != 0.0
        s_f, s_w = int(self._cp[C_S_FILTERS]), int(self._cp[C_S_WIDTH])
        zeta_c = [float(self._cs[s_f + s_w * j]) if init else 0.0 for j in range(self.n - 1)]
        return self._lyapunov(t_s, state, self.xi, zeta_c)


def make_fast_controller(cfg: ControllerConfig) -> FastController:
    """Return the compiled controller of ``cfg.method`` (as ``make_controller``)."""
    return FastController(cfg)


def warm_up(cfg: ControllerConfig | None = None) -> None:
    """
    Compile (or load from the on-disk cache) the controller kernels for their one signature.

    On ``cfg`` (any valid config, both methods stepped) or a small built-in one.
    """
    if cfg is None:  # one centre, all values 0: the kernels compile all the same
        n, m = 2, 1
        cp = np.zeros(C_HEADER + 3 * n + 3 * m + n)
        cp[C_ORDER], cp[C_N_TERMS], cp[C_N_CENTRES] = n, m, 1
    else:
        n, m = cfg.order, len(cfg.reference_amplitudes_rad)
        cp = pack_controller(cfg)
    for method, code in METHOD_CODES.items():
        cp = cp.copy()
        cp[C_METHOD] = code
        _set_layout(cp, method, n, m)
        cs = np.zeros(state_size(n))
        w = np.zeros(state_size(n))
        out = np.zeros(n_fields(method, n))
        controller_step(cp, cs, w, 0.0, np.full(n, 0.1), 0, 1e-3, out, 0, _NO_TABLE, 0)
    reference_table(cp, 1000000, 0, 2, np.zeros(4))


# Last, once every kernel is defined: they compile with numba_jit's options and C functions.
guard_cache(sys.modules[__name__], (numba_jit,))
