"""
Compiled controllers: RBF norm, references and both control laws on flat float64 arrays.

The readable classes (:mod:`adaptive_ctrl.controllers`, :mod:`adaptive_ctrl.rbf`,
:mod:`adaptive_ctrl.reference`, :mod:`adaptive_ctrl.command_filter`) stay the oracle; the
numba kernels here (``@njit(cache=True)``, IEEE arithmetic, never ``fastmath``) repeat their
operations in the same order. Two places cannot be bit-identical: numpy's SIMD ``exp`` and the
BLAS dot product in ``P^T P`` round differently from the C library's ``exp`` and a sequential
sum (1 ulp of ``P^T P``); everything else is the same float operation for operation
(``z_i ** 2`` calls the C ``pow``, as numpy's scalar power does, see :func:`_bind_libm`;
LLVM may merge the reference's ``sin`` and ``cos`` of one angle into one ``sincos`` call,
which in glibc returns the same two floats).

Symbols (SPEC.md; ``z_i = e_i - xi_i`` is the paper's compensated error v_i):

- RBF (2.4)-(2.5): ``P^T P = sum_j exp(-||X - kappa_j||^2 / eta^2)^2`` with X = zeta;
- reference (Assumption 1): sum of sines ``offset + sum_j A_j sin(w_j t + phi_j)`` or the
  cosine-ramp step of :class:`~adaptive_ctrl.reference.SmoothStep`;
- command filters (3.1)-(3.2): ``dchi_1 = omega_n chi_2``,
  ``dchi_2 = -2 tau omega_n chi_2 - omega_n (chi_1 - alpha_i)``, ``zeta_{i+1,c} = chi_1``,
  ``dzeta_{i+1,c} = omega_n chi_2``;
- compensation (3.3)-(3.5), virtual controls and law (3.6)-(3.8), adaptive law (3.29) with
  ``S_i = P^T P / (2 a_i^2)`` and the cross-term sign s (-1 corrected, +1 as printed);
- DSC baseline (reconstruction): ``T_f dchi/dt + chi = alpha_i``, surfaces s_i, one
  theta_i per step.

Layouts: controller parameters ``cp`` (:func:`pack_controller`): the header ``C_*``, then
``k_i`` (n), ``2 a_i^2`` (n, computed in Python exactly as the oracle does), ``g_i`` (n), the
sine amplitudes, frequencies and phases (m each), the RBF centres (l rows of n). Controller
state ``cs`` (:func:`state_size`): ``cs[0]`` = filters initialised (0/1); command filter:
``cs[1] = theta_hat``, ``cs[2:2+n] = xi``, then ``(chi_1, chi_2)`` per filter; DSC:
``cs[1:1+n] = theta_hat_i``, then ``chi`` per filter. Diagnostics are written in the order
of the controllers' ``field_names``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import ctypes
import ctypes.util
from dataclasses import dataclass
import math
from typing import Any, cast, TypeVar

from llvmlite import binding as llvm_binding  # type: ignore[import-untyped]
import numba
import numpy as np
import numpy.typing as npt

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.controllers import ControllerDiverged, ControlStep, make_controller
from adaptive_ctrl.rbf import GaussianRBF
from adaptive_ctrl.reference import Reference

FloatArray = npt.NDArray[np.float64]
_F = TypeVar('_F', bound=Callable[..., Any])
# numba options of every kernel (see :func:`kernel`); ``_nrt`` is not in numba's stubs.
KERNEL_OPTIONS: dict[str, Any] = {
    'cache': True,
    'nogil': True,
    'error_model': 'numpy',
    'fastmath': False,
    '_nrt': False,
}


def kernel(fn: _F) -> _F:
    """
    Compile ``fn`` with numba: nopython, cached on disk, IEEE (numpy) float semantics.

    Never ``fastmath``. Without reference counting (``_nrt=False``): the kernels allocate
    nothing and only borrow the caller's arrays, and the atomic reference-count updates of
    every array argument would otherwise cost about a fifth of a closed-loop step.
    """
    return cast(_F, numba.njit(**KERNEL_OPTIONS)(fn))


def _bind_libm(name: str, nargs: int, fallback: Callable[..., float]) -> Callable[..., float]:
    """
    Return the C library's ``name`` as a function compiled code calls directly.

    numba routes ``math.exp`` and ``**`` through wrappers of its own helper library, which
    bind the oldest glibc symbol versions (``exp@GLIBC_2.2.5`` and ``pow@GLIBC_2.2.5`` still
    go through the SVID error wrapper). The same C functions, called directly, return the
    same floats as CPython's ``math`` module and numpy's scalar power (the oracle) and save
    those hops, a few percent of a step. The binding is a named symbol
    (``hyst_libm_<name>``) so that cached kernels stay valid in every process; without a C
    math library (not glibc) ``fallback`` (``math.<name>``) is used.
    """
    path = ctypes.util.find_library('m')
    try:
        lib = ctypes.CDLL(path)
        address = ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
    except (OSError, AttributeError, TypeError):
        return fallback
    if not address:
        return fallback
    symbol = f'hyst_libm_{name}'
    llvm_binding.add_symbol(symbol, address)
    sig = numba.float64(*([numba.float64] * nargs))
    return cast(Callable[..., float], numba.types.ExternalFunction(symbol, sig))


# The C functions the kernels call (same floats as CPython's math module).
c_exp = _bind_libm('exp', 1, math.exp)
c_pow = _bind_libm('pow', 2, math.pow)


METHOD_COMMAND_FILTER = 0
METHOD_DSC = 1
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
C_HEADER = 19


def state_size(order: int) -> int:
    """Return the length of the controller state (and work) vector for ``order`` states."""
    return 3 * order


def n_fields(method: str, order: int) -> int:
    """Return the number of diagnostic values of ``method`` for ``order`` states."""
    return 6 * order + 2 if method == 'command_filter' else 5 * order + 1


def _pack(cfg: ControllerConfig, rbf: GaussianRBF) -> FloatArray:
    """Return the parameter vector of ``cfg`` with the RBF centres of ``rbf``."""
    n = cfg.order
    m = len(cfg.reference_amplitudes_rad)
    centres = np.ascontiguousarray(rbf.centres, dtype=np.float64)
    n_c = int(centres.shape[0])
    cp = np.zeros(C_HEADER + 3 * n + 3 * m + n_c * n)
    cp[C_METHOD] = METHOD_COMMAND_FILTER if cfg.method == 'command_filter' else METHOD_DSC
    cp[C_ORDER] = n
    cp[C_SIGN] = cfg.cross_sign
    cp[C_GAMMA] = cfg.hysteresis_gamma
    cp[C_OMEGA] = cfg.filter_omega_n_rad_s
    cp[C_TAU] = cfg.filter_tau
    cp[C_TF] = cfg.dsc_filter_time_constant_s
    cp[C_RHO] = cfg.adaptation_rho
    cp[C_BETA] = cfg.adaptation_beta
    cp[C_LIMIT] = cfg.output_limit
    cp[C_INV_ETA2] = 1.0 / (rbf.width * rbf.width)
    cp[C_N_CENTRES] = n_c
    cp[C_REF_KIND] = REF_STEP if cfg.reference_kind == 'step' else REF_SINES
    cp[C_REF_OFFSET] = cfg.reference_offset_rad
    cp[C_STEP_HEIGHT] = cfg.reference_step_height_rad
    cp[C_STEP_START] = cfg.reference_step_start_s
    cp[C_STEP_RISE] = cfg.reference_step_rise_s
    cp[C_N_TERMS] = m
    cp[C_TWO] = 2.0
    o = C_HEADER
    cp[o : o + n] = cfg.gains_k
    # 2 a_i^2 with Python's float power, the oracle's expression (2.0 * a[i] ** 2).
    cp[o + n : o + 2 * n] = [2.0 * a**2 for a in cfg.gains_a]
    cp[o + 2 * n : o + 3 * n] = cfg.control_gains_g
    o += 3 * n
    cp[o : o + m] = cfg.reference_amplitudes_rad
    cp[o + m : o + 2 * m] = cfg.reference_frequencies_rad_s
    cp[o + 2 * m : o + 3 * m] = cfg.reference_phases_rad
    cp[o + 3 * m :] = centres.ravel()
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
    names = tuple(ref.field_names)
    if len(names) != n_fields(cfg.method, cfg.order):
        raise AssertionError(f'field layout of {cfg.method!r} changed: {names}')
    return ControllerLayout(_pack(cfg, ref.rbf), names, ref.rbf)


def pack_controller(cfg: ControllerConfig) -> FloatArray:
    """Return the parameter vector of ``cfg`` (validated as by ``make_controller``)."""
    return controller_layout(cfg).params


@kernel
def reference_eval(cp: FloatArray, t: float) -> tuple[float, float]:
    """Return ``(zeta_d(t), dzeta_d/dt(t))`` of the packed reference."""
    offset = cp[C_REF_OFFSET]
    if int(cp[C_REF_KIND]) == REF_SINES:
        m = int(cp[C_N_TERMS])
        o = C_HEADER + 3 * int(cp[C_ORDER])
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
    m = int(cp[C_N_TERMS])
    n_c = int(cp[C_N_CENTRES])
    inv_eta2 = cp[C_INV_ETA2]
    base = C_HEADER + 3 * n + 3 * m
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
def _finish(cp: FloatArray, v: float) -> tuple[int, float]:
    """Return (status, v after the output limit) for a finite ``v``."""
    lim = cp[C_LIMIT]
    if lim > 0.0 and abs(v) > lim:
        return CTRL_LIMITED, math.copysign(lim, v)
    return CTRL_OK, v


@kernel
def _command_filter_step(
    cp: FloatArray,
    cs: FloatArray,
    w: FloatArray,
    t: float,
    x: FloatArray,
    xo: int,
    dt: float,
    out: FloatArray,
    oo: int,
    zd: float,
    dzd: float,
) -> tuple[int, float]:
    """Step the command-filter law (3.1)-(3.8), (3.29); see :func:`controller_step`."""
    n = int(cp[C_ORDER])
    kk = C_HEADER
    dn = kk + n
    gg = kk + 2 * n
    ptp = rbf_squared_norm(cp, x, xo)
    theta = cs[1]
    init = cs[0] != 0.0
    omega = cp[C_OMEGA]
    tau = cp[C_TAU]
    sign = cp[C_SIGN]
    two = cp[C_TWO]
    o_e = oo + 3
    o_zc = o_e + n
    o_dzc = o_zc + n - 1
    o_al = o_dzc + n - 1
    o_xi = o_al + n - 1
    o_z = o_xi + n
    out[oo] = t
    out[oo + 1] = zd
    out[oo + 2] = dzd
    # (3.3)-(3.6): e_1, z_1, alpha_1.
    e_prev = x[xo] - zd
    z_prev = e_prev - cs[2]
    alpha_prev = (-cp[kk] * e_prev - z_prev + dzd - z_prev * theta * ptp / cp[dn]) / cp[gg]
    out[o_e] = e_prev
    out[o_xi] = cs[2]
    out[o_z] = z_prev
    out[o_al] = alpha_prev
    v = 0.0
    for i in range(1, n):
        ci = 2 + n + 2 * (i - 1)
        if init:
            c1 = cs[ci]
            c2 = cs[ci + 1]
        else:
            c1 = alpha_prev
            c2 = 0.0
        zc = c1
        dzc = omega * c2
        e = x[xo + i] - zc
        xi_i = cs[2 + i]
        z = e - xi_i
        common = (
            -cp[kk + i] * e
            - z
            + sign * cp[gg + i - 1] * e_prev
            + dzc
            - z * theta * ptp / cp[dn + i]
        )
        out[o_e + i] = e
        out[o_zc + i - 1] = zc
        out[o_dzc + i - 1] = dzc
        out[o_xi + i] = xi_i
        out[o_z + i] = z
        # Filter i (of alpha_i) advanced one forward-Euler step, (3.1)-(3.2).
        w[ci] = c1 + dt * (omega * c2)
        w[ci + 1] = c2 + dt * (-2.0 * tau * omega * c2 - omega * (c1 - alpha_prev))
        if i < n - 1:
            alpha_prev = common / cp[gg + i]
            out[o_al + i] = alpha_prev
        else:
            v = common / (cp[gg + i] * cp[C_GAMMA])
        e_prev = e
    if not math.isfinite(v):
        return CTRL_BAD_V, v
    status, v_out = _finish(cp, v)
    # Compensation signals (3.3)-(3.5) and the adaptive law (3.29), forward Euler.
    for i in range(n):
        xi_i = cs[2 + i]
        d = -cp[kk + i] * xi_i
        if i > 0:
            d -= cp[gg + i - 1] * cs[1 + i]
        if i < n - 1:
            d += cp[gg + i] * cs[3 + i] + cp[gg + i] * (out[o_zc + i] - out[o_al + i])
        w[2 + i] = xi_i + dt * d
    acc = 0.0
    beta = cp[C_BETA]
    for i in range(n):
        acc += beta * c_pow(out[o_z + i], two) * ptp / cp[dn + i]
    w[1] = theta + dt * (acc - cp[C_RHO] * theta)
    for j in range(1, 3 * n):
        if not math.isfinite(w[j]):
            return CTRL_BAD_STATE, v
    out[o_z + n] = theta
    out[o_z + n + 1] = v_out
    cs[0] = 1.0
    for j in range(1, 3 * n):
        cs[j] = w[j]
    return status, v_out


@kernel
def _dsc_step(
    cp: FloatArray,
    cs: FloatArray,
    w: FloatArray,
    t: float,
    x: FloatArray,
    xo: int,
    dt: float,
    out: FloatArray,
    oo: int,
    zd: float,
    dzd: float,
) -> tuple[int, float]:
    """Step the DSC baseline (SPEC.md reconstruction); see :func:`controller_step`."""
    n = int(cp[C_ORDER])
    kk = C_HEADER
    dn = kk + n
    gg = kk + 2 * n
    ptp = rbf_squared_norm(cp, x, xo)
    init = cs[0] != 0.0
    tf = cp[C_TF]
    sign = cp[C_SIGN]
    two = cp[C_TWO]
    o_s = oo + 3
    o_chi = o_s + n
    o_dchi = o_chi + n - 1
    o_al = o_dchi + n - 1
    o_th = o_al + n - 1
    out[oo] = t
    out[oo + 1] = zd
    out[oo + 2] = dzd
    s_prev = x[xo] - zd
    alpha_prev = (-cp[kk] * s_prev - s_prev + dzd - s_prev * cs[1] * ptp / cp[dn]) / cp[gg]
    out[o_s] = s_prev
    out[o_al] = alpha_prev
    out[o_th] = cs[1]
    v = 0.0
    for i in range(1, n):
        ci = 1 + n + i - 1
        chi = cs[ci] if init else alpha_prev
        dchi = (alpha_prev - chi) / tf
        s = x[xo + i] - chi
        th_i = cs[1 + i]
        common = (
            -cp[kk + i] * s
            - s
            + sign * cp[gg + i - 1] * s_prev
            + dchi
            - s * th_i * ptp / cp[dn + i]
        )
        out[o_s + i] = s
        out[o_chi + i - 1] = chi
        out[o_dchi + i - 1] = dchi
        out[o_th + i] = th_i
        w[ci] = chi + dt * dchi
        if i < n - 1:
            alpha_prev = common / cp[gg + i]
            out[o_al + i] = alpha_prev
        else:
            v = common / (cp[gg + i] * cp[C_GAMMA])
        s_prev = s
    if not math.isfinite(v):
        return CTRL_BAD_V, v
    status, v_out = _finish(cp, v)
    beta = cp[C_BETA]
    rho = cp[C_RHO]
    for i in range(n):
        th_i = cs[1 + i]
        w[1 + i] = th_i + dt * (beta * c_pow(out[o_s + i], two) * ptp / cp[dn + i] - rho * th_i)
    for j in range(1, 2 * n):
        if not math.isfinite(w[j]):
            return CTRL_BAD_STATE, v
    out[o_th + n] = v_out
    cs[0] = 1.0
    for j in range(1, 2 * n):
        cs[j] = w[j]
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
    if int(cp[C_METHOD]) == METHOD_COMMAND_FILTER:
        return _command_filter_step(cp, cs, w, t, x, xo, dt, out, oo, zd, dzd)
    return _dsc_step(cp, cs, w, t, x, xo, dt, out, oo, zd, dzd)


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
    n = int(cp[C_ORDER])
    m = int(cp[C_N_TERMS])
    o = C_HEADER + 3 * n
    return tuple(cp[C_REF_KIND : C_N_TERMS + 1].tolist()) + tuple(cp[o : o + 3 * m].tolist())


_NO_TABLE = np.zeros(0)


def diverged_message(status: int, v: float, t_s: object) -> str:
    """Return the readable controller's ControllerDiverged message for a status code."""
    if status == CTRL_BAD_V:
        # The readable law computes v as a numpy float64 (repr 'np.float64(nan)').
        return f'control law gave v = {np.float64(v)!r}'
    return f'controller state became non-finite at t = {t_s!r} s'


class FastController:
    """
    Compiled drop-in for the readable controllers (the method of the config).

    Replaces :class:`~adaptive_ctrl.controllers.CommandFilterController` or
    :class:`~adaptive_ctrl.controllers.DSCController`: same interface (``step``, ``reset``,
    ``reconfigure``, ``field_names``, ``theta_hat``, ``steps``, ``config``), same floats and
    same exceptions; ``step_into`` is the allocation-free variant for hot loops.
    """

    def __init__(self, cfg: ControllerConfig) -> None:
        """Create the controller in its initial state (xi = 0, theta = 0, filters unset)."""
        layout = controller_layout(cfg)
        self._cfg = cfg
        self._reference: Reference = cfg.reference()
        self.rbf = layout.rbf
        self.n = cfg.order
        self.method = cfg.method
        self.field_names: tuple[str, ...] = layout.field_names
        self._cp = layout.params
        self._cs = np.zeros(state_size(self.n))
        self._w = np.zeros(state_size(self.n))
        self._out = np.zeros(len(self.field_names))
        self.steps = 0
        self.limited = False

    @property
    def config(self) -> ControllerConfig:
        """Return the active configuration."""
        return self._cfg

    @property
    def params(self) -> FloatArray:
        """Return the packed parameter vector (read it, do not change it)."""
        return self._cp

    @property
    def theta_hat(self) -> float | FloatArray:
        """Return the adaptive estimate: a float (command_filter), theta_hat_i (dsc)."""
        if self.method == 'command_filter':
            return float(self._cs[1])
        return self._cs[1 : 1 + self.n].copy()

    @property
    def xi(self) -> FloatArray:
        """Return the compensation signals xi_i (command_filter; zeros for dsc)."""
        if self.method == 'command_filter':
            return self._cs[2 : 2 + self.n].copy()
        return np.zeros(self.n)

    def reset(self) -> None:
        """Return to the initial state."""
        self._cs[:] = 0.0
        self.steps = 0
        self.limited = False

    def reconfigure(self, cfg: ControllerConfig) -> None:
        """
        Switch to ``cfg`` from the next step on, keeping the controller state.

        Only the live parameters (gains k_i, a_i, rho, beta, reference) may differ.
        :raises ValueError: if a read-only parameter differs.
        """
        self._cfg.check_live_change(cfg)
        reference = cfg.reference()
        self._cp = _pack(cfg, self.rbf)
        self._cfg = cfg
        self._reference = reference

    def _check_state(self, state: Sequence[float] | FloatArray) -> FloatArray:
        x = np.asarray(state, dtype=np.float64)
        if x.shape != (self.n,):
            raise ValueError(f'state must have {self.n} entries, got shape {x.shape}')
        if not np.all(np.isfinite(x)):
            raise ValueError(f'state must be finite, got {x.tolist()}')
        return np.ascontiguousarray(x)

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
        """
        Compute the command at ``t_s`` from the measured ``state``; advance by ``dt_s``.

        :raises ValueError: bad state (wrong length, non-finite); nothing changes.
        :raises ControllerDiverged: non-finite result; nothing changes.
        """
        x = self._check_state(state)
        v = self._run(t_s, x, dt_s, self._out)
        return ControlStep(v, tuple(self._out.tolist()), self.limited)

    def step_into(self, t_s: float, state: FloatArray, dt_s: float, out: FloatArray) -> float:
        """
        Like :meth:`step` without allocations: return ``v``, write the diagnostics to ``out``.

        ``state`` must be a contiguous float64 array of n entries and ``out`` a float64 array
        of ``len(field_names)``; ``limited`` tells whether the limit clipped ``v``. Same
        exceptions as :meth:`step` (``out`` is then undefined, the controller unchanged).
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
        x = self._check_state(state)
        zd, _ = self._reference(t_s)
        xi = self._cs[2 : 2 + self.n].copy()
        init = self._cs[0] != 0.0
        total = 0.5 * (x[0] - zd - xi[0]) ** 2
        for i in range(1, self.n):
            zc = float(self._cs[2 + self.n + 2 * (i - 1)]) if init else 0.0
            total += 0.5 * (x[i] - zc - xi[i]) ** 2
        return float(total)


def make_fast_controller(cfg: ControllerConfig) -> FastController:
    """Return the compiled controller of ``cfg.method`` (as ``make_controller``)."""
    return FastController(cfg)


def warm_up(cfg: ControllerConfig | None = None) -> None:
    """
    Compile (or load from the on-disk cache) the controller kernels for their one signature.

    ``cfg`` is any valid controller config (both methods are stepped); without it the
    kernels are compiled on a small built-in configuration.
    """
    cp = np.zeros(C_HEADER + 3 * 2 + 3 + 2)
    cp[C_ORDER] = 2
    cp[C_N_TERMS] = 1
    cp[C_N_CENTRES] = 1
    cp[C_INV_ETA2] = 1.0
    cp[C_HEADER : C_HEADER + 6] = 1.0
    cp[C_OMEGA] = 50.0
    cp[C_TAU] = 0.9
    cp[C_TF] = 0.02
    cp[C_TWO] = 2.0
    if cfg is not None:
        cp = pack_controller(cfg)
    for method in (METHOD_COMMAND_FILTER, METHOD_DSC):
        cp = cp.copy()
        cp[C_METHOD] = method
        n = int(cp[C_ORDER])
        cs = np.zeros(state_size(n))
        w = np.zeros(state_size(n))
        out = np.zeros(6 * n + 2)
        x = np.full(n, 0.1)
        controller_step(cp, cs, w, 0.0, x, 0, 1e-3, out, 0, _NO_TABLE, 0)
    reference_table(cp, 1000000, 0, 2, np.zeros(4))
