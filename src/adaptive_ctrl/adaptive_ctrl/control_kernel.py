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

Layouts: the packed parameters, state and diagnostics of :mod:`adaptive_ctrl.control_layout`.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
import sys

import numpy as np
import numpy.typing as npt

from adaptive_ctrl import control_layout, methods
from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.control_layout import (
    C_BETA,
    C_F_ALPHA,
    C_F_D,
    C_F_DE1,
    C_F_DZC,
    C_F_DZD,
    C_F_E,
    C_F_E1,
    C_F_I,
    C_F_INT,
    C_F_P,
    C_F_THETA,
    C_F_TIME,
    C_F_V,
    C_F_XI,
    C_F_Z,
    C_F_ZC,
    C_F_ZD,
    C_GAMMA,
    C_HEADER,
    C_INV_ETA2,
    C_KD,
    C_KI,
    C_KP,
    C_LIMIT,
    C_METHOD,
    C_N_CENTRES,
    C_N_TERMS,
    C_N_THETA,
    C_O_CENTRES,
    C_O_SINES,
    C_OMEGA,
    C_ORDER,
    C_PID_LIMIT,
    C_REF_KIND,
    C_REF_OFFSET,
    C_RHO,
    C_S_FILTERS,
    C_S_USED,
    C_S_WIDTH,
    C_S_XI,
    C_SIGN,
    C_STEP_HEIGHT,
    C_STEP_RISE,
    C_STEP_START,
    C_TAU,
    C_TF,
    C_TWO,
    METHOD_CODES,
    METHOD_COMMAND_FILTER,
    METHOD_PID,
    n_fields,
    pack_controller,
    pack_params,
    REF_SINES,
    S_INIT,
    S_INTEGRAL,
    S_THETA,
    set_layout,
    state_size,
)
from adaptive_ctrl.controllers import (
    controller_class,
    ControllerBase,
    ControllerDiverged,
    ControlStep,
    field_names,
)
from adaptive_ctrl.methods import COMMAND_FILTER, PID
from hyst_node_common import numba_jit
from hyst_node_common.numba_jit import c_exp, c_pow, guard_cache, kernel

FloatArray = npt.NDArray[np.float64]

# Status codes of controller_step.
CTRL_OK = 0
CTRL_LIMITED = 1  # ok, the output limit clipped v
CTRL_BAD_V = 2  # ControllerDiverged: the law gave a non-finite v (returned)
CTRL_BAD_STATE = 3  # ControllerDiverged: the next controller state is non-finite
CTRL_BAD_INPUT = 4  # ValueError: the measured state is not finite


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
    cp: FloatArray, cs: FloatArray, x: FloatArray, xo: int, dt: float, out: FloatArray, oo: int
) -> tuple[int, float]:
    """
    Step the PID baseline: :class:`adaptive_ctrl.controllers.PIDController`, compiled.

    ``v = -K_p e_1 - K_i I - K_d de_1``, ``de_1 = g_1 zeta_2 - dzeta_d``, clipped to
    ``C_PID_LIMIT``; the integral I is held while clipped where ``e_1 v < 0`` (anti-windup).
    Commits into ``cs`` only on success; returns ``(status, v)`` as :func:`controller_step`.
    The reference ``(zeta_d, dzeta_d)`` is read from ``out``, where controller_step put it.
    """
    n = int(cp[C_ORDER])
    zd = out[oo + int(cp[C_F_ZD])]
    dzd = out[oo + int(cp[C_F_DZD])]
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
        return _pid_step(cp, cs, x, xo, dt, out, oo)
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
        self._cp = pack_params(cfg, self.rbf)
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
        if self.method == COMMAND_FILTER:
            return float(self._cs[S_THETA])
        return self._cs[S_THETA : S_THETA + int(self._cp[C_N_THETA])].copy()

    @property
    def integral(self) -> float:
        """Return the PID's integral of e_1 [rad s] (0 for the other methods)."""
        return float(self._cs[S_INTEGRAL]) if self.method == PID else 0.0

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
        self._cp = pack_params(cfg, self.rbf)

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
        """Advance one control period, compiled: the same floats and errors as the readable one."""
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
        if self.method != COMMAND_FILTER:
            raise ValueError(f'lyapunov() is defined for the {COMMAND_FILTER} method only')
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
        set_layout(cp, method, n, m)
        cs = np.zeros(state_size(n))
        w = np.zeros(state_size(n))
        out = np.zeros(n_fields(method, n))
        controller_step(cp, cs, w, 0.0, np.full(n, 0.1), 0, 1e-3, out, 0, _NO_TABLE, 0)
    reference_table(cp, 1000000, 0, 2, np.zeros(4))


# Last, once every kernel is defined: they compile with numba_jit's options and C functions
# and control_layout's constants (the method codes among them from the methods registry).
guard_cache(sys.modules[__name__], (numba_jit, control_layout, methods))
