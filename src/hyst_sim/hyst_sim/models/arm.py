"""
The arms of the paper's example, compiled: the link (4.1)-(4.2), with or without a motor.

Symbols of SPEC.md / paper section 4, ``gc = m_1 g l / (2 M)``, ``d(t) = A sin(w t)``:

- single-link arm, (4.2): ``dq = dq``, ``ddq = u / M - gc sin q + d(t)``;
- arm with motor: ``ddq = tau / M - gc sin q + d(t)``, ``dtau = (-R tau - K_b dq + u) / L``;
- with the joint's effects (:class:`hyst_sim.plants.JointEffects`), the torque ``T`` (u, or
  tau with the motor): ``ddq = (T - G sin q - F_c tanh(dq / w) - F_v dq) / M' + d(t)`` with
  ``G = m_1 g l / 2`` and ``M' = M``, from the payload's time on ``G + m_p g l`` and
  ``M + m_p l^2 + J_p`` (at each RK4 stage's time).

:func:`integrate` takes ``substeps`` classical RK4 steps of ``h = dt / substeps`` with ``u``
held, stage by stage: ``k1 = f(t, x)``, ``k2 = f(t + h/2, x + h/2 k1)``,
``k3 = f(t + h/2, x + h/2 k2)``, ``k4 = f(t + h, x + h k3)``,
``x + h/6 (k1 + 2 k2 + 2 k3 + k4)``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba.extending import overload
import numpy as np
import numpy.typing as npt

from hyst_node_common.numba_jit import c_sin, inline_kernel, kernel, UNCACHED_OPTIONS
from hyst_sim.models.common import DOMAIN_ERROR, OK, stage_sines
from hyst_sim.plants import ArmWithMotor, SingleLinkArm

FloatArray = npt.NDArray[np.float64]


class Params(NamedTuple):
    """The arm's constants (the motor's are unused without it)."""

    inertia_kg_m2: float
    gravity_coefficient: float  # m_1 g l / (2 M) [1/s^2]
    disturbance_amplitude: float
    disturbance_frequency_rad_s: float
    motor: bool
    inductance_h: float
    resistance_ohm: float
    back_emf_n_m_s: float
    gravity_torque_n_m: float  # G = m_1 g l / 2
    friction_coulomb_n_m: float
    friction_viscous_n_m_s: float
    inverse_friction_smoothing_s_rad: float  # 1 / w
    payload_time_s: float
    inverse_inertia: float  # 1 / M
    loaded_inverse_inertia: float  # 1 / (M + m_p l^2 + J_p)
    loaded_gravity_torque_n_m: float  # G + m_p g l


class JointParams(Params):
    """The constants of an arm whose joint has friction or a payload (compiled on its own)."""


def joint_effects(p: Params) -> bool:
    """Return whether ``p`` is an arm with joint effects (a constant in compiled code)."""
    return isinstance(p, JointParams)


@overload(joint_effects, jit_options=UNCACHED_OPTIONS, inline='always')  # type: ignore[arg-type]
def _joint_effects_compiled(p: object) -> object:
    on = p.instance_class is JointParams  # type: ignore[attr-defined]

    def constant(p: object) -> bool:
        return on

    return constant


def make_params(model: SingleLinkArm | ArmWithMotor) -> Params:
    """Return the constants of a readable arm model."""
    motor = isinstance(model, ArmWithMotor)
    fx = model.effects
    length = model.link_length_m
    cls = JointParams if fx.active else Params
    return cls(
        model.inertia_kg_m2,
        model.gravity_coefficient,
        model.disturbance.amplitude,
        model.disturbance.frequency_rad_s,
        motor,
        model.inductance_h if isinstance(model, ArmWithMotor) else 0.0,
        model.resistance_ohm if isinstance(model, ArmWithMotor) else 0.0,
        model.back_emf_n_m_s if isinstance(model, ArmWithMotor) else 0.0,
        0.5 * model.link_mass_kg * model.gravity_m_s2 * length,
        fx.friction_coulomb_n_m,
        fx.friction_viscous_n_m_s,
        1.0 / fx.friction_smoothing_rad_s,
        fx.payload_time_s,
        1.0 / model.inertia_kg_m2,
        1.0
        / (model.inertia_kg_m2 + fx.payload_mass_kg * length * length + fx.payload_inertia_kg_m2),
        0.5 * model.link_mass_kg * model.gravity_m_s2 * length
        + fx.payload_mass_kg * model.gravity_m_s2 * length,
    )


# tanh(a) = -E / (2 + E) with E = expm1(-2a), -2a = -j ln2 / 8 + f, |f| <= ln2 / 16:
# E = (2^(-j/8) - 1) + 2^(-j/8) expm1(f), the first two from tables, expm1(f) by its Taylor
# polynomial of degree 9 (error below 1e-17 relative); ln2 split in two (fdlibm's constants)
# so that j ln2_hi is exact.
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_TABLE_STEPS = 8
_TANH_SATURATED = 20.0  # tanh is +-1.0 in double precision beyond 19.1
_J = range(int(2 * _TANH_SATURATED * _TABLE_STEPS / _LN2_HI) + 2)
_POW2 = np.array([2.0 ** (-j / _TABLE_STEPS) for j in _J])
_POW2_M1 = np.array([math.expm1(-j * math.log(2.0) / _TABLE_STEPS) for j in _J])
_C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8, _C9 = (1.0 / math.factorial(i) for i in range(1, 10))


@kernel
def inline_tanh(r: float) -> float:
    """
    Return ``tanh(r)`` within 4 ulp of the C library's, computed inline.

    Arithmetic and two table reads instead of a C call in every RK4 stage, which spills
    every live register (docs/performance.md has the batch rates).
    """
    a = abs(r)
    if not a < _TANH_SATURATED:
        return r if math.isnan(r) else math.copysign(1.0, r)
    x = 2.0 * a
    j = int(x * (_TABLE_STEPS / _LN2_HI) + 0.5)
    f = (j * (_LN2_HI / _TABLE_STEPS) - x) + j * (_LN2_LO / _TABLE_STEPS)
    f2 = f * f
    f4 = f2 * f2
    poly = ((_C1 + _C2 * f) + (_C3 + _C4 * f) * f2) + ((_C5 + _C6 * f) + (_C7 + _C8 * f) * f2) * f4
    expm1_f = f * (poly + _C9 * (f4 * f4))
    expm1_x = _POW2_M1[j] + _POW2[j] * expm1_f
    return math.copysign(-expm1_x / (2.0 + expm1_x), r)


@kernel
def _joint_acceleration(p: Params, q: float, dq: float, torque: float, t: float) -> float:
    """Return ``(T - G sin q - F) / M'`` of the joint with its effects at time ``t``."""
    if t >= p.payload_time_s:
        inverse, gravity = p.loaded_inverse_inertia, p.loaded_gravity_torque_n_m
    else:
        inverse, gravity = p.inverse_inertia, p.gravity_torque_n_m
    friction = p.friction_viscous_n_m_s * dq
    if p.friction_coulomb_n_m != 0.0:
        r = dq * p.inverse_friction_smoothing_s_rad
        friction += p.friction_coulomb_n_m * inline_tanh(r)
    return (torque - gravity * c_sin(q) - friction) * inverse


@kernel
def _rates(
    p: Params, q: float, dq: float, tau: float, d: float, u: float, u_m: float, t: float
) -> tuple[float, float, float]:
    """Return (dq, ddq, dtau) at one stage; ``u_m = u / M`` (dtau = 0 without the motor)."""
    if joint_effects(p):
        ddq = _joint_acceleration(p, q, dq, tau if p.motor else u, t) + d
        if p.motor:
            return dq, ddq, (-p.resistance_ohm * tau - p.back_emf_n_m_s * dq + u) / p.inductance_h
        return dq, ddq, 0.0
    if p.motor:
        ddq = tau / p.inertia_kg_m2 - p.gravity_coefficient * c_sin(q) + d
        return dq, ddq, (-p.resistance_ohm * tau - p.back_emf_n_m_s * dq + u) / p.inductance_h
    return dq, u_m - p.gravity_coefficient * c_sin(q) + d, 0.0


@kernel
def _stage(
    p: Params,
    q: float,
    dq: float,
    tau: float,
    step: float,
    rate: tuple[float, float, float],
    d: float,
    u: float,
    u_m: float,
    t: float,
) -> tuple[float, tuple[float, float, float]]:
    """Return the angle of the stage ``(q, dq, tau) + step * rate`` and the rates there."""
    q1 = q + step * rate[0]
    return q1, _rates(p, q1, dq + step * rate[1], tau + step * rate[2], d, u, u_m, t)


@inline_kernel
def integrate(
    p: Params,
    x: FloatArray,
    u: float,
    t: float,
    dt: float,
    substeps: int,
    work: FloatArray,
    tab: FloatArray,
    to: int,
) -> int:
    """
    Integrate ``x = (q, dq[, tau])`` in place from ``t`` over ``dt`` with ``u`` held.

    Returns ``OK``, or ``DOMAIN_ERROR`` (x unchanged) where a stage reaches an infinite
    angle. ``tab`` (empty: not used) holds ``sin(w t)`` of this step's stages from ``to``.
    """
    h = dt / substeps
    amp = p.disturbance_amplitude
    u_m = u / p.inertia_kg_m2  # the same float in every stage
    q = x[0]
    dq = x[1]
    tau = x[2] if p.motor else 0.0
    for j in range(substeps):
        if tab.shape[0] > 0:
            o = to + 3 * j
            sin0, sin_half, sin1 = tab[o], tab[o + 1], tab[o + 2]
        else:
            sin0, sin_half, sin1 = stage_sines(p.disturbance_frequency_rad_s, t + j * h, h)
        t0 = t + j * h
        r1 = _rates(p, q, dq, tau, amp * sin0, u, u_m, t0)
        q2, r2 = _stage(p, q, dq, tau, 0.5 * h, r1, amp * sin_half, u, u_m, t0 + 0.5 * h)
        q3, r3 = _stage(p, q, dq, tau, 0.5 * h, r2, amp * sin_half, u, u_m, t0 + 0.5 * h)
        q4, r4 = _stage(p, q, dq, tau, h, r3, amp * sin1, u, u_m, t0 + h)
        if math.isinf(q) or math.isinf(q2) or math.isinf(q3) or math.isinf(q4):
            return DOMAIN_ERROR
        q = q + (h / 6.0) * (r1[0] + 2.0 * r2[0] + 2.0 * r3[0] + r4[0])
        dq = dq + (h / 6.0) * (r1[1] + 2.0 * r2[1] + 2.0 * r3[1] + r4[1])
        if p.motor:
            tau = tau + (h / 6.0) * (r1[2] + 2.0 * r2[2] + 2.0 * r3[2] + r4[2])
    x[0] = q
    x[1] = dq
    if p.motor:
        x[2] = tau
    return OK
