"""
Compiled plant side: backlash-like hysteresis (2.2) and the plants of (2.1) on flat arrays.

The readable classes in :mod:`hyst_sim.hysteresis` and :mod:`hyst_sim.plants` stay the oracle;
this module computes the same floats with numba (``@njit(cache=True)``, IEEE arithmetic, no
``fastmath``), in the same operation order, so a compiled step and a
:class:`~hyst_sim.plants.PlantSimulator` step agree to the last bit (both call the C library's
``sin`` and ``exp``).

Layout (all float64, integer fields stored as exact floats):

- parameter vector ``p`` (:func:`pack_plant`, :func:`pack_model`): the header fields ``P_*``
  below, then the initial state ``zeta(0)`` (n entries), then the gains ``g_i`` (n entries,
  used by the integrator chain);
- state vector ``s`` (:func:`initial_state`): ``s[S_U] = u`` (hysteresis output, the plant
  input torque), ``s[S_V] = v`` (last hysteresis input), ``s[S_X:S_X + n] = zeta``;
- work vector (:func:`work_size` entries): RK4 scratch of the generic (array) path.

Models (``p[P_MODEL]``), symbols of SPEC.md / paper section 4:

- ``MODEL_SINGLE_LINK_ARM``, (4.2): dzeta_1 = zeta_2,
  dzeta_2 = u / M - (m_1 g l / (2 M)) sin zeta_1 + A sin(w t);
- ``MODEL_ARM_WITH_MOTOR``: dq = dq, ddq = tau / M - (m_1 g l / (2 M)) sin q + A sin(w t),
  dtau = (-R tau - K_b dq + u) / L;
- ``MODEL_INTEGRATOR_CHAIN``: dzeta_i = g_i zeta_{i+1}, dzeta_n = g_n u (the ideal plant).

Actuators (``p[P_ACTUATOR]``): ``ACT_BACKLASH``, the exact monotone-stretch map of (2.2),
``u(v1) = gamma v1 + K + (u0 - gamma v0 - K) exp(-lambda (v1 - v0))`` with lambda = m sign(dv),
K = (c - gamma) / lambda; ``ACT_LINEAR``, ``u = gamma v`` (no hysteresis).

Status codes of :func:`plant_integrate`: ``PLANT_OK``, or ``PLANT_DOMAIN_ERROR`` where the
Python model raises ``ValueError('math domain error')`` (``math.sin`` of an infinite angle).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import math
import sys
from typing import Any, cast, TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from hyst_node_common import numba_jit
from hyst_node_common.numba_jit import c_exp, c_sin, guard_cache, kernel
from hyst_sim.hysteresis import BacklashHysteresis, HysteresisParams
from hyst_sim.plants import (
    ArmWithMotor,
    checked_initial_state,
    IntegratorChain,
    LinearActuator,
    PlantModel,
    SingleLinkArm,
)

if TYPE_CHECKING:
    from hyst_sim.config import PlantConfig

FloatArray = npt.NDArray[np.float64]
# np.int64 for compiled code: makes a run-time int64 of a constant (typed int for mypy).
as_int64 = cast(Callable[[object], int], np.int64)

MODEL_SINGLE_LINK_ARM = 0
MODEL_ARM_WITH_MOTOR = 1
MODEL_INTEGRATOR_CHAIN = 2
ACT_BACKLASH = 0
ACT_LINEAR = 1

PLANT_OK = 0
PLANT_DOMAIN_ERROR = 1

# Parameter vector header.
P_MODEL = 0
P_ORDER = 1
P_SUBSTEPS = 2
P_ACTUATOR = 3
P_HYST_M = 4  # m of (2.2)
P_HYST_GAMMA = 5  # gamma of (2.2)
P_HYST_C = 6  # c of (2.2)
P_HYST_U0 = 7  # u(0)
P_HYST_V0 = 8  # v(0)
P_INERTIA = 9  # M [kg m^2]
P_GRAV_COEF = 10  # m_1 g l / (2 M) [1/s^2]
P_DIST_AMP = 11  # A of d(t) = A sin(w t)
P_DIST_FREQ = 12  # w [rad/s]
P_INDUCTANCE = 13  # L [H]
P_RESISTANCE = 14  # R [ohm]
P_BACK_EMF = 15  # K_b [N m s]
P_HEADER = 16

# State vector.
S_U = 0
S_V = 1
S_X = 2


def state_size(order: int) -> int:
    """Return the length of the plant state vector for a model of ``order`` states."""
    return S_X + order


def work_size(order: int) -> int:
    """Return the length of the work vector (five RK4 scratch rows of ``order``)."""
    return 5 * order


def _arm_fields(model: Any) -> dict[int, float]:
    """Return the header values of an arm (the motor's too for :class:`ArmWithMotor`)."""
    fields = {
        P_INERTIA: model.inertia_kg_m2,
        P_GRAV_COEF: model.gravity_coefficient,
        P_DIST_AMP: model.disturbance.amplitude,
        P_DIST_FREQ: model.disturbance.frequency_rad_s,
    }
    if isinstance(model, ArmWithMotor):
        fields[P_INDUCTANCE] = model.inductance_h
        fields[P_RESISTANCE] = model.resistance_ohm
        fields[P_BACK_EMF] = model.back_emf_n_m_s
    return fields


# The models the kernels integrate: readable class -> (P_MODEL code, its header values).
# A new model: its class in hyst_sim.plants, a code and a row here, its branch of
# plant_integrate (warm_up and the batch engine take it from this table).
KERNEL_MODELS: dict[type, tuple[int, Callable[[Any], dict[int, float]]]] = {
    SingleLinkArm: (MODEL_SINGLE_LINK_ARM, _arm_fields),
    ArmWithMotor: (MODEL_ARM_WITH_MOTOR, _arm_fields),
    IntegratorChain: (MODEL_INTEGRATOR_CHAIN, lambda model: {}),
}


def pack_model(
    model: PlantModel, actuator: object, initial_state: Sequence[float] | FloatArray, substeps: int
) -> FloatArray:
    """
    Return the parameter vector of a model, an actuator, an initial state and a substep count.

    ``model`` is one of :data:`KERNEL_MODELS` (:class:`SingleLinkArm`, :class:`ArmWithMotor`,
    :class:`IntegratorChain`); ``actuator`` a :class:`BacklashHysteresis` (or its
    :class:`HysteresisParams`) or a :class:`LinearActuator`.

    :raises ValueError: for another model or actuator type, or as
        :class:`~hyst_sim.plants.PlantSimulator` does for a bad initial state or substep count.
    """
    init = checked_initial_state(model, initial_state, substeps)
    n = model.order
    p = np.zeros(P_HEADER + 2 * n)
    p[P_ORDER] = n
    p[P_SUBSTEPS] = substeps
    for cls, (code, fields) in KERNEL_MODELS.items():
        if isinstance(model, cls):
            p[P_MODEL] = code
            for index, value in fields(model).items():
                p[index] = value
            break
    else:
        raise ValueError(f'no compiled kernel for plant model {type(model).__name__}')
    for index, value in _actuator_fields(actuator).items():
        p[index] = value
    p[P_HEADER + n : P_HEADER + 2 * n] = model.control_gains
    p[P_HEADER : P_HEADER + n] = init
    return p


def _actuator_fields(actuator: object) -> dict[int, float]:
    """Return the header values of an actuator (ValueError: no kernel for its type)."""
    if isinstance(actuator, BacklashHysteresis):
        actuator = actuator.params
    if isinstance(actuator, HysteresisParams):
        return {
            P_ACTUATOR: ACT_BACKLASH,
            P_HYST_M: actuator.m,
            P_HYST_GAMMA: actuator.gamma,
            P_HYST_C: actuator.c,
            P_HYST_U0: actuator.u0,
            P_HYST_V0: actuator.v0,
        }
    if isinstance(actuator, LinearActuator):
        return {P_ACTUATOR: ACT_LINEAR, P_HYST_GAMMA: actuator.gamma}
    raise ValueError(f'no compiled kernel for actuator {type(actuator).__name__}')


def pack_plant(cfg: PlantConfig) -> FloatArray:
    """Return the parameter vector of the plant (model + hysteresis) of a plant config."""
    return pack_model(
        cfg.build_model(), cfg.hysteresis_params(), cfg.initial_state, cfg.physics_substeps
    )


def initial_state(p: FloatArray) -> FloatArray:
    """Return a new state vector ``(u(0), v(0), zeta(0))`` for the parameter vector ``p``."""
    s = np.empty(state_size(int(p[P_ORDER])))
    plant_reset(p, s)
    return s


@kernel
def plant_reset(p: FloatArray, s: FloatArray) -> None:
    """Write the initial state ``(u(0), v(0), zeta(0))`` of ``p`` into ``s``."""
    n = int(p[P_ORDER])
    if int(p[P_ACTUATOR]) == ACT_BACKLASH:
        s[S_U] = p[P_HYST_U0]
        s[S_V] = p[P_HYST_V0]
    else:
        s[S_U] = 0.0
        s[S_V] = 0.0
    for i in range(n):
        s[S_X + i] = p[P_HEADER + i]


@kernel
def backlash_map(m: float, gamma: float, c: float, u0: float, v0: float, v1: float) -> float:
    """
    Return ``u`` after ``v`` moves monotonically from ``v0`` to ``v1``, starting at ``u0``.

    The exact solution of (2.2) on a monotone stretch:
    ``gamma v1 + K + (u0 - gamma v0 - K) exp(-lambda (v1 - v0))``, ``lambda = m sign(v1 - v0)``,
    ``K = (c - gamma) / lambda`` (same operations as :func:`hyst_sim.hysteresis.backlash_map`).
    """
    dv = v1 - v0
    if dv == 0.0:
        return u0
    lam = m if dv > 0.0 else -m
    k_off = (c - gamma) / lam
    return gamma * v1 + k_off + (u0 - gamma * v0 - k_off) * c_exp(-lam * dv)


@kernel
def actuator_apply(p: FloatArray, s: FloatArray, v: float) -> float:
    """Move the actuator input to ``v`` (updating ``s[S_U]``, ``s[S_V]``); return ``u``."""
    if int(p[P_ACTUATOR]) == ACT_BACKLASH:
        u = backlash_map(p[P_HYST_M], p[P_HYST_GAMMA], p[P_HYST_C], s[S_U], s[S_V], v)
    else:
        u = p[P_HYST_GAMMA] * v
    s[S_U] = u
    s[S_V] = v
    return u


@kernel
def _chain_derivative(
    p: FloatArray, n: int, x: FloatArray, xo: int, u: float, out: FloatArray, oo: int
) -> None:
    """Write ``g_i x_{i+1}`` and ``g_n u`` (integrator chain) to ``out[oo:oo + n]``."""
    g0 = P_HEADER + n
    for i in range(n - 1):
        out[oo + i] = p[g0 + i] * x[xo + i + 1]
    out[oo + n - 1] = p[g0 + n - 1] * u


@kernel
def _integrate_chain(p: FloatArray, s: FloatArray, u: float, dt_s: float, w: FloatArray) -> None:
    """RK4 substeps of the integrator chain, the array path of :func:`plants.rk4_step`."""
    n = int(p[P_ORDER])
    substeps = int(p[P_SUBSTEPS])
    h = dt_s / substeps
    # Offsets as run-time int64 (a literal constant argument would compile a second
    # specialisation of the callee).
    xo = as_int64(S_X)
    k1, k2, k3, k4, tmp = as_int64(0), n, 2 * n, 3 * n, 4 * n
    for _ in range(substeps):
        _chain_derivative(p, n, s, xo, u, w, k1)
        for i in range(n):
            w[tmp + i] = s[S_X + i] + (0.5 * h) * w[k1 + i]
        _chain_derivative(p, n, w, tmp, u, w, k2)
        for i in range(n):
            w[tmp + i] = s[S_X + i] + (0.5 * h) * w[k2 + i]
        _chain_derivative(p, n, w, tmp, u, w, k3)
        for i in range(n):
            w[tmp + i] = s[S_X + i] + h * w[k3 + i]
        _chain_derivative(p, n, w, tmp, u, w, k4)
        for i in range(n):
            s[S_X + i] = s[S_X + i] + (h / 6.0) * (
                w[k1 + i] + 2.0 * w[k2 + i] + 2.0 * w[k3 + i] + w[k4 + i]
            )


@kernel
def _sines(freq: float, t: float, h: float) -> tuple[float, float, float]:
    """Return ``sin(w t)`` at the RK4 stage times ``t``, ``t + h / 2``, ``t + h``."""
    return c_sin(freq * t), c_sin(freq * (t + 0.5 * h)), c_sin(freq * (t + h))


@kernel
def disturbance_table(
    freq: float, dt_ns: int, substeps: int, k0: int, k1: int, out: FloatArray
) -> None:
    """
    Write ``sin(w t)`` at the RK4 stage times of steps ``k0 <= k < k1`` to ``out``.

    Row ``(k - k0) * substeps + j`` holds the values at ``t``, ``t + h / 2`` and ``t + h`` with
    ``t = t_k + j h``, ``t_k = k dt_ns / 1e9``, ``h = (dt_ns / 1e9) / substeps``: the floats
    :func:`plant_integrate` computes, shared by all runs with the same frequency and period.
    """
    dt_s = dt_ns / 1e9
    h = dt_s / substeps
    for k in range(k0, k1):
        t_s = (k * dt_ns) / 1e9
        for j in range(substeps):
            o = 3 * ((k - k0) * substeps + j)
            out[o], out[o + 1], out[o + 2] = _sines(freq, t_s + j * h, h)


@kernel
def _arm_rates(
    q: float, dq: float, tau: float, d: float, motor: bool, con: tuple[float, ...]
) -> tuple[float, float, float]:
    """
    Return the rates (dq, ddq, dtau) of the arm (4.2) at one RK4 stage.

    ``con = (u, u / M, M, m_1 g l / (2 M), R, K_b, L)``. ddq = u / M - gc sin q + d; with the
    motor ddq = tau / M - gc sin q + d and dtau = (-R tau - K_b dq + u) / L, else dtau = 0.
    """
    u, u_m, inertia, gc, res, kb, ind = con
    if motor:
        return dq, tau / inertia - gc * c_sin(q) + d, (-res * tau - kb * dq + u) / ind
    return dq, u_m - gc * c_sin(q) + d, 0.0


@kernel
def _arm_stage(
    q: float,
    dq: float,
    tau: float,
    step: float,
    rate: tuple[float, float, float],
    d: float,
    motor: bool,
    con: tuple[float, ...],
) -> tuple[float, tuple[float, float, float]]:
    """Return the angle of the RK4 stage ``(q, dq, tau) + step * rate`` and the rates there."""
    q1 = q + step * rate[0]
    return q1, _arm_rates(q1, dq + step * rate[1], tau + step * rate[2], d, motor, con)


@kernel
def plant_integrate(
    p: FloatArray,
    s: FloatArray,
    u: float,
    t_s: float,
    dt_s: float,
    w: FloatArray,
    tab: FloatArray,
    to: int,
) -> int:
    """
    Integrate the model from ``t_s`` over ``dt_s`` with ``u`` held; return a status code.

    ``substeps`` classical RK4 steps of ``h = dt_s / substeps`` starting at ``t_s + j h``,
    the operations of :func:`hyst_sim.plants.rk4_step` and the models' ``derivative``. On
    ``PLANT_DOMAIN_ERROR`` (a stage at an infinite angle, whose ``math.sin`` raises in the
    readable model) the model state in ``s`` is left unchanged. ``tab`` (empty: not used)
    holds ``sin(w t)`` of this step from offset ``to``, see :func:`disturbance_table`.
    """
    model = int(p[P_MODEL])
    substeps = int(p[P_SUBSTEPS])
    h = dt_s / substeps
    if model == MODEL_INTEGRATOR_CHAIN:
        _integrate_chain(p, s, u, dt_s, w)
        return PLANT_OK
    use_tab = tab.shape[0] > 0
    amp = p[P_DIST_AMP]
    freq = p[P_DIST_FREQ]
    motor = model == MODEL_ARM_WITH_MOTOR
    # u / M is the same float in every stage.
    inertia = p[P_INERTIA]
    con = (
        u,
        u / inertia,
        inertia,
        p[P_GRAV_COEF],
        p[P_RESISTANCE],
        p[P_BACK_EMF],
        p[P_INDUCTANCE],
    )
    q = s[S_X]
    dq = s[S_X + 1]
    tau = s[S_X + 2] if motor else 0.0
    for j in range(substeps):
        if use_tab:
            o = to + 3 * j
            sin0, sin_half, sin1 = tab[o], tab[o + 1], tab[o + 2]
        else:
            sin0, sin_half, sin1 = _sines(freq, t_s + j * h, h)
        r1 = _arm_rates(q, dq, tau, amp * sin0, motor, con)
        q2, r2 = _arm_stage(q, dq, tau, 0.5 * h, r1, amp * sin_half, motor, con)
        q3, r3 = _arm_stage(q, dq, tau, 0.5 * h, r2, amp * sin_half, motor, con)
        q4, r4 = _arm_stage(q, dq, tau, h, r3, amp * sin1, motor, con)
        if math.isinf(q) or math.isinf(q2) or math.isinf(q3) or math.isinf(q4):
            return PLANT_DOMAIN_ERROR
        q = q + (h / 6.0) * (r1[0] + 2.0 * r2[0] + 2.0 * r3[0] + r4[0])
        dq = dq + (h / 6.0) * (r1[1] + 2.0 * r2[1] + 2.0 * r3[1] + r4[1])
        if motor:
            tau = tau + (h / 6.0) * (r1[2] + 2.0 * r2[2] + 2.0 * r3[2] + r4[2])
    s[S_X] = q
    s[S_X + 1] = dq
    if motor:
        s[S_X + 2] = tau
    return PLANT_OK


@kernel
def plant_step(
    p: FloatArray, s: FloatArray, v: float, t_s: float, dt_s: float, w: FloatArray
) -> int:
    """
    Apply the held command ``v`` at ``t_s`` through the actuator, integrate over ``dt_s``.

    Returns the :func:`plant_integrate` status (no disturbance table); the applied ``u`` is
    ``s[S_U]`` afterwards. (:meth:`~hyst_sim.plants.PlantSimulator.step` without its
    argument checks.)
    """
    u = actuator_apply(p, s, v)
    return plant_integrate(p, s, u, t_s, dt_s, w, w[:0], as_int64(0))


class FastPlant:
    """
    Compiled drop-in for :class:`~hyst_sim.plants.PlantSimulator` (same floats, same errors).

    ``step(v, t_s, dt_s)`` applies the held command ``v`` through the hysteresis at ``t_s``
    and integrates the model to ``t_s + dt_s`` in RK4 substeps; ``state`` (a copy), ``u`` and
    ``reset()`` as in the simulator. ``model`` (the readable model) is kept for its metadata.
    """

    def __init__(
        self,
        model: PlantModel,
        actuator: BacklashHysteresis | LinearActuator,
        initial_state: FloatArray | tuple[float, ...],
        substeps: int,
    ) -> None:
        """Create the plant in its initial state (arguments as for ``PlantSimulator``)."""
        self.params = pack_model(model, actuator, initial_state, substeps)
        self.model = model
        self.actuator = actuator
        self.substeps = substeps
        self.order = model.order
        self._linear = isinstance(actuator, LinearActuator)
        self._s = np.empty(state_size(self.order))
        self._w = np.zeros(work_size(self.order))
        plant_reset(self.params, self._s)

    @classmethod
    def from_config(cls, cfg: PlantConfig) -> FastPlant:
        """Return the plant of a plant config (as ``cfg.build_simulator()``)."""
        return cls(
            cfg.build_model(),
            BacklashHysteresis(cfg.hysteresis_params()),
            cfg.initial_state,
            cfg.physics_substeps,
        )

    @property
    def state(self) -> FloatArray:
        """Return a copy of the current model state zeta."""
        return self._s[S_X:].copy()

    @property
    def state_view(self) -> FloatArray:
        """
        Return the current model state as a view (no copy; it changes with every step).

        For hot loops (``FastController.step_into``); do not write to it. (It is not marked
        read-only: numba would compile its kernels again for a read-only array type.)
        """
        view: FloatArray = self._s[S_X:]
        return view

    @property
    def u(self) -> float:
        """Return the plant input currently applied."""
        return float(self._s[S_U])

    @property
    def v(self) -> float:
        """Return the last actuator input (hysteresis input v)."""
        return float(self._s[S_V])

    def reset(self) -> None:
        """Restore the initial state of model and actuator."""
        plant_reset(self.params, self._s)

    def step(self, v: float, t_s: float, dt_s: float) -> float:
        """
        Apply command ``v`` at ``t_s``, integrate over ``dt_s``; return the applied ``u``.

        :raises ValueError: for a non-finite command or a non-positive period (nothing
            changes), or ``math domain error`` where the readable model's ``math.sin`` raises
            (the actuator has moved, the model state is unchanged, as in ``PlantSimulator``).
        """
        if not dt_s > 0.0:
            raise ValueError(f'dt_s must be > 0, got {dt_s!r}')
        if not math.isfinite(v):
            what = 'actuator' if self._linear else 'hysteresis'
            raise ValueError(f'{what} input must be finite, got {v!r}')
        status = plant_step(self.params, self._s, float(v), float(t_s), float(dt_s), self._w)
        if status != PLANT_OK:
            raise ValueError('math domain error')
        return float(self._s[S_U])


def warm_up() -> None:
    """Compile (or load from the on-disk cache) every plant kernel for its one signature."""
    for model in (cls() for cls in KERNEL_MODELS):
        for act in (BacklashHysteresis(HysteresisParams(1.0, 4.125, 0.432)), LinearActuator(1.0)):
            plant = FastPlant(model, act, np.full(model.order, 0.1), 2)
            plant.step(0.5, 0.0, 1e-3)
            plant.reset()
    disturbance_table(1.0, 1000000, 2, 0, 1, np.zeros(6))


# Last, once every kernel is defined: they compile with numba_jit's options and C functions.
guard_cache(sys.modules[__name__], (numba_jit,))
