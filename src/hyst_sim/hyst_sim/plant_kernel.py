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
import ctypes
import ctypes.util
import math
from typing import Any, cast, TYPE_CHECKING, TypeVar

from llvmlite import binding as llvm_binding  # type: ignore[import-untyped]
import numba
import numpy as np
import numpy.typing as npt

from hyst_sim.hysteresis import BacklashHysteresis, HysteresisParams
from hyst_sim.plants import (
    ArmWithMotor,
    IntegratorChain,
    LinearActuator,
    PlantModel,
    SingleLinkArm,
)

if TYPE_CHECKING:
    from hyst_sim.config import PlantConfig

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
# np.int64 for compiled code: makes a run-time int64 of a constant (typed int for mypy).
as_int64 = cast(Callable[[object], int], np.int64)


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

    numba routes ``math.sin`` and ``math.exp`` through wrappers of its own helper library,
    which bind the oldest glibc symbol versions (``exp@GLIBC_2.2.5`` still goes through the
    SVID error wrapper). The same C functions, called directly, return the same floats as
    CPython's ``math`` module (the oracle) and save those hops, a few percent of a step. The
    binding is a named symbol (``hyst_libm_<name>``) so that cached kernels stay valid in
    every process; without a C math library (not glibc) ``fallback`` (``math.<name>``) is
    used.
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
c_sin = _bind_libm('sin', 1, math.sin)
c_exp = _bind_libm('exp', 1, math.exp)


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


def pack_model(
    model: PlantModel, actuator: object, initial_state: Sequence[float] | FloatArray, substeps: int
) -> FloatArray:
    """
    Return the parameter vector of a model, an actuator, an initial state and a substep count.

    ``model`` is a :class:`SingleLinkArm`, :class:`ArmWithMotor` or :class:`IntegratorChain`;
    ``actuator`` a :class:`BacklashHysteresis` (or its :class:`HysteresisParams`) or a
    :class:`LinearActuator`.

    :raises ValueError: for another model or actuator type, or as
        :class:`~hyst_sim.plants.PlantSimulator` does for a bad initial state or substep count.
    """
    init = np.asarray(initial_state, dtype=np.float64).copy()
    n = model.order
    if init.shape != (n,):
        raise ValueError(f'initial_state must have {n} entries, got {init.shape[0]}')
    if not np.all(np.isfinite(init)):
        raise ValueError(f'initial_state must be finite, got {init.tolist()}')
    if substeps < 1:
        raise ValueError(f'substeps must be >= 1, got {substeps}')
    p = np.zeros(P_HEADER + 2 * n)
    p[P_ORDER] = n
    p[P_SUBSTEPS] = substeps
    if isinstance(model, SingleLinkArm):
        p[P_MODEL] = MODEL_SINGLE_LINK_ARM
        p[P_INERTIA] = model.inertia_kg_m2
        p[P_GRAV_COEF] = model.gravity_coefficient
        p[P_DIST_AMP] = model.disturbance.amplitude
        p[P_DIST_FREQ] = model.disturbance.frequency_rad_s
    elif isinstance(model, ArmWithMotor):
        p[P_MODEL] = MODEL_ARM_WITH_MOTOR
        p[P_INERTIA] = model.inertia_kg_m2
        # The same expression as ArmWithMotor.derivative: m_1 g l / (2 M).
        p[P_GRAV_COEF] = (
            model.link_mass_kg
            * model.gravity_m_s2
            * model.link_length_m
            / (2.0 * model.inertia_kg_m2)
        )
        p[P_DIST_AMP] = model.disturbance.amplitude
        p[P_DIST_FREQ] = model.disturbance.frequency_rad_s
        p[P_INDUCTANCE] = model.inductance_h
        p[P_RESISTANCE] = model.resistance_ohm
        p[P_BACK_EMF] = model.back_emf_n_m_s
    elif isinstance(model, IntegratorChain):
        p[P_MODEL] = MODEL_INTEGRATOR_CHAIN
    else:
        raise ValueError(f'no compiled kernel for plant model {type(model).__name__}')
    p[P_HEADER + n : P_HEADER + 2 * n] = model.control_gains
    p[P_HEADER : P_HEADER + n] = init
    if isinstance(actuator, BacklashHysteresis):
        actuator = actuator.params
    if isinstance(actuator, HysteresisParams):
        p[P_ACTUATOR] = ACT_BACKLASH
        p[P_HYST_M] = actuator.m
        p[P_HYST_GAMMA] = actuator.gamma
        p[P_HYST_C] = actuator.c
        p[P_HYST_U0] = actuator.u0
        p[P_HYST_V0] = actuator.v0
    elif isinstance(actuator, LinearActuator):
        p[P_ACTUATOR] = ACT_LINEAR
        p[P_HYST_GAMMA] = actuator.gamma
    else:
        raise ValueError(f'no compiled kernel for actuator {type(actuator).__name__}')
    return p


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
            t = t_s + j * h
            o = 3 * ((k - k0) * substeps + j)
            out[o] = c_sin(freq * t)
            out[o + 1] = c_sin(freq * (t + 0.5 * h))
            out[o + 2] = c_sin(freq * (t + h))


@kernel
def _arm_rates(
    q: float,
    dq: float,
    tau: float,
    d: float,
    u: float,
    u_m: float,
    motor: bool,
    inertia: float,
    gc: float,
    res: float,
    kb: float,
    ind: float,
) -> tuple[float, float, float]:
    """
    Return the rates (dq, ddq, dtau) of the arm (4.2) at one RK4 stage.

    ddq = u / M - gc sin q + d (``u_m`` = u / M); with the motor ddq = tau / M - gc sin q + d
    and dtau = (-R tau - K_b dq + u) / L, else dtau = 0.
    """
    if motor:
        return dq, tau / inertia - gc * c_sin(q) + d, (-res * tau - kb * dq + u) / ind
    return dq, u_m - gc * c_sin(q) + d, 0.0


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
    ``PLANT_DOMAIN_ERROR`` the model state in ``s`` is left unchanged. ``tab`` (empty: not
    used) holds ``sin(w t)`` of this step from offset ``to``, see :func:`disturbance_table`.
    """
    model = int(p[P_MODEL])
    substeps = int(p[P_SUBSTEPS])
    h = dt_s / substeps
    if model == MODEL_INTEGRATOR_CHAIN:
        _integrate_chain(p, s, u, dt_s, w)
        return PLANT_OK
    use_tab = tab.shape[0] > 0
    inertia = p[P_INERTIA]
    gc = p[P_GRAV_COEF]
    amp = p[P_DIST_AMP]
    freq = p[P_DIST_FREQ]
    motor = model == MODEL_ARM_WITH_MOTOR
    ind = p[P_INDUCTANCE]
    res = p[P_RESISTANCE]
    kb = p[P_BACK_EMF]
    q = s[S_X]
    dq = s[S_X + 1]
    # (4.2): ddq = u / M - gc sin q + d(t) (u / M is the same float in every stage); with the
    # motor, ddq = tau / M - gc sin q + d(t) and dtau = (-R tau - K_b dq + u) / L.
    tau = s[S_X + 2] if motor else 0.0
    u_m = u / inertia
    for j in range(substeps):
        t = t_s + j * h
        if use_tab:
            o = to + 3 * j
            d0 = amp * tab[o]
            d_half = amp * tab[o + 1]
            d1 = amp * tab[o + 2]
        else:
            d0 = amp * c_sin(freq * t)
            d_half = amp * c_sin(freq * (t + 0.5 * h))
            d1 = amp * c_sin(freq * (t + h))
        if math.isinf(q):
            return PLANT_DOMAIN_ERROR
        a1, b1, c1 = _arm_rates(q, dq, tau, d0, u, u_m, motor, inertia, gc, res, kb, ind)
        q2 = q + (0.5 * h) * a1
        dq2 = dq + (0.5 * h) * b1
        tau2 = tau + (0.5 * h) * c1
        if math.isinf(q2):
            return PLANT_DOMAIN_ERROR
        a2, b2, c2 = _arm_rates(q2, dq2, tau2, d_half, u, u_m, motor, inertia, gc, res, kb, ind)
        q3 = q + (0.5 * h) * a2
        dq3 = dq + (0.5 * h) * b2
        tau3 = tau + (0.5 * h) * c2
        if math.isinf(q3):
            return PLANT_DOMAIN_ERROR
        a3, b3, c3 = _arm_rates(q3, dq3, tau3, d_half, u, u_m, motor, inertia, gc, res, kb, ind)
        q4 = q + h * a3
        dq4 = dq + h * b3
        tau4 = tau + h * c3
        if math.isinf(q4):
            return PLANT_DOMAIN_ERROR
        a4, b4, c4 = _arm_rates(q4, dq4, tau4, d1, u, u_m, motor, inertia, gc, res, kb, ind)
        q = q + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        dq = dq + (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        if motor:
            tau = tau + (h / 6.0) * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
    s[S_X] = q
    s[S_X + 1] = dq
    if motor:
        s[S_X + 2] = tau
    return PLANT_OK


@kernel
def plant_step(
    p: FloatArray,
    s: FloatArray,
    v: float,
    t_s: float,
    dt_s: float,
    w: FloatArray,
    tab: FloatArray,
    to: int,
) -> int:
    """
    Apply the held command ``v`` at ``t_s`` through the actuator, integrate over ``dt_s``.

    Returns the :func:`plant_integrate` status; the applied ``u`` is ``s[S_U]`` afterwards.
    (:meth:`~hyst_sim.plants.PlantSimulator.step` without its argument checks.)
    """
    u = actuator_apply(p, s, v)
    return plant_integrate(p, s, u, t_s, dt_s, w, tab, to)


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
        self._no_table = np.zeros(0)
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
        status = plant_step(
            self.params, self._s, float(v), float(t_s), float(dt_s), self._w, self._no_table, 0
        )
        if status != PLANT_OK:
            raise ValueError('math domain error')
        return float(self._s[S_U])


def warm_up() -> None:
    """Compile (or load from the on-disk cache) every plant kernel for its one signature."""
    for model in (SingleLinkArm(), ArmWithMotor(), IntegratorChain()):
        for act in (BacklashHysteresis(HysteresisParams(1.0, 4.125, 0.432)), LinearActuator(1.0)):
            plant = FastPlant(model, act, np.full(model.order, 0.1), 2)
            plant.step(0.5, 0.0, 1e-3)
            plant.reset()
    disturbance_table(1.0, 1000000, 2, 0, 1, np.zeros(6))
