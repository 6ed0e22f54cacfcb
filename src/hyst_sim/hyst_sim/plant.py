"""
The simulated plant: actuator (backlash-like hysteresis, zero-order hold), model and sensor.

:func:`plant_step` is the plant's step every driver runs, compiled: the plant node (through
:class:`Plant`) and the closed loop (:mod:`hyst_lab.offline.closed_loop`). It moves the
actuator to the held command ``v`` (the exact map of (2.2), :func:`hyst_sim.models.backlash.
backlash_step`, or the ideal ``u = gamma v``; with an actuation delay of D periods the
command of D steps before, the hysteresis constants drifting if so set), integrates the
model over the period in RK4 substeps (:mod:`hyst_sim.models`) and measures the new state
(:mod:`hyst_sim.models.sensor`). State: :class:`PlantState`, arrays changed in place. No ROS.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
import sys
from typing import Any, NamedTuple, TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from hyst_node_common.numba_jit import entry_point, guard_cache, inline_kernel, kernel
from hyst_sim import models
from hyst_sim.config import DRIFT_KINDS
from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.models import backlash, model_integrate, model_module, sensor
from hyst_sim.models.backlash import backlash_step, BacklashHysteresis
from hyst_sim.plants import (
    ArmWithMotor,
    checked_initial_state,
    JointEffects,
    LinearActuator,
    PlantModel,
    SENSOR_OFF,
    SensorParams,
    SingleLinkArm,
)

if TYPE_CHECKING:
    from hyst_sim.config import PlantConfig

FloatArray = npt.NDArray[np.float64]

PLANT_OK = models.common.OK
PLANT_DOMAIN_ERROR = models.common.DOMAIN_ERROR


class ActuatorParams(NamedTuple):
    """
    The backlash-like hysteresis (2.2) with its initial ``(u0, v0)``, or ``u = gamma v``.

    Drift: m, gamma and c times ``1 + a f(t)``, ``f = min(t / T, 1)`` (ramp) or
    ``sin(2 pi t / T)`` (sine), ``a = drift_fraction``, ``T = drift_period_s``.
    """

    backlash: bool
    m: float
    gamma: float
    c: float
    u0: float
    v0: float
    drift: int = 0  # index into DRIFT_KINDS
    drift_fraction: float = 0.0
    drift_period_s: float = 1.0


def actuator_params(actuator: object) -> ActuatorParams:
    """Return the constants of a readable actuator (ValueError: no kernel for its type)."""
    if isinstance(actuator, BacklashHysteresis):
        actuator = actuator.params
    if isinstance(actuator, HysteresisParams):
        a = actuator
        return ActuatorParams(True, a.m, a.gamma, a.c, a.u0, a.v0)
    if isinstance(actuator, LinearActuator):
        return ActuatorParams(False, 0.0, actuator.gamma, 0.0, 0.0, 0.0)
    raise ValueError(f'no compiled kernel for actuator {type(actuator).__name__}')


class PlantParams(NamedTuple):
    """A plant: model, actuator, RK4 substeps, ``zeta(0)``, actuation delay and sensor."""

    model: Any
    actuator: ActuatorParams
    substeps: int
    initial_state: FloatArray
    actuation_delay_periods: int = 0
    sensor: SensorParams = SENSOR_OFF


class PlantState(NamedTuple):
    """
    The plant's state: true ``x``, actuator ``(u, v)``, what the sensor measured ``y``.

    ``commands``: the delayed commands (a ring); ``history`` and ``velocity_filter``: the
    sensor's; ``steps``: the steps taken.
    """

    x: FloatArray
    actuator: FloatArray
    y: FloatArray
    commands: FloatArray
    history: FloatArray
    velocity_filter: FloatArray
    steps: FloatArray


def plant_params(
    model: PlantModel,
    actuator: object,
    initial_state: Sequence[float] | FloatArray,
    substeps: int,
    actuation_delay_periods: int = 0,
    sensor_params: SensorParams = SENSOR_OFF,
) -> PlantParams:
    """
    Return the constants of a readable model, an actuator, an initial state and substeps.

    :raises ValueError: for a model or actuator with no kernel, a bad initial state (length,
        not finite) or fewer than one substep.
    """
    init = checked_initial_state(model, initial_state, substeps)
    params = model_module(model).make_params(model)
    return PlantParams(
        params,
        actuator_params(actuator),
        int(substeps),
        init,
        int(actuation_delay_periods),
        sensor_params,
    )


def config_params(cfg: PlantConfig) -> PlantParams:
    """Return the plant (model, hysteresis and its drift, delays, sensor) of a plant config."""
    p = plant_params(
        cfg.build_model(),
        cfg.hysteresis_params(),
        cfg.initial_state,
        cfg.physics_substeps,
        cfg.actuation_delay_periods,
        cfg.sensor_params(),
    )
    drift = DRIFT_KINDS.index(cfg.hysteresis_drift)
    actuator = p.actuator._replace(
        drift=drift,
        drift_fraction=cfg.hysteresis_drift_fraction,
        drift_period_s=cfg.hysteresis_drift_period_s,
    )
    return p._replace(actuator=actuator)


def new_state(p: PlantParams) -> PlantState:
    """Return a plant state in the initial state of ``p``."""
    n = len(p.initial_state)
    s = PlantState(
        np.empty(n),
        np.empty(2),
        np.empty(n),
        np.empty(max(p.actuation_delay_periods, 1)),
        np.empty(sensor.history_rows(p.sensor) * n),
        np.zeros(2),
        np.zeros(1),
    )
    plant_reset(p, s)
    return s


def work_size(order: int) -> int:
    """Return the scratch a model of ``order`` states integrates in (five RK4 rows)."""
    return 5 * order


@kernel
def plant_reset(p: PlantParams, s: PlantState) -> None:
    """
    Write the initial state into ``s``.

    ``x = zeta(0)``, actuator ``(u, v) = (u0, v0)``, the delayed commands ``v0``, no steps,
    and the sensor's measurement of ``zeta(0)``.
    """
    for i in range(s.x.shape[0]):
        s.x[i] = p.initial_state[i]
    s.actuator[0] = p.actuator.u0
    s.actuator[1] = p.actuator.v0
    for j in range(s.commands.shape[0]):
        s.commands[j] = p.actuator.v0
    s.steps[0] = 0.0
    sensor.sensor_reset(p.sensor, s.x, s.history, s.velocity_filter)
    sensor.measure(p.sensor, s.x, 0, 0.0, s.history, s.velocity_filter, s.y)


@inline_kernel
def actuator_apply(a: ActuatorParams, hs: FloatArray, v: float, t: float) -> float:
    """Move the actuator input to ``v`` at ``t`` (``hs = (u, v)`` updated); return ``u``."""
    m, gamma, c = a.m, a.gamma, a.c
    if a.drift != 0:
        phase = t / a.drift_period_s
        shape = min(phase, 1.0) if a.drift == 1 else math.sin(2.0 * math.pi * phase)
        scale = 1.0 + a.drift_fraction * shape
        m, gamma, c = m * scale, gamma * scale, c * scale
    if a.backlash:
        u = backlash_step(m, gamma, c, hs[0], hs[1], v)
    else:
        u = gamma * v
    hs[0] = u
    hs[1] = v
    return u


@inline_kernel
def plant_step(
    p: PlantParams,
    s: PlantState,
    v: float,
    t: float,
    dt: float,
    work: FloatArray,
    tab: FloatArray,
    to: int,
) -> int:
    """
    Apply the held command ``v`` at ``t`` through the actuator, integrate over ``dt``, measure.

    Returns the model's status (on ``PLANT_DOMAIN_ERROR`` the actuator has moved and the
    state is unchanged otherwise); the applied ``u`` is ``s.actuator[0]``, the measurement
    ``s.y``. ``tab`` (empty: not used) holds the disturbance's sines of this step from ``to``
    (:func:`hyst_sim.models.common.disturbance_table`).
    """
    k = int(s.steps[0])
    if p.actuation_delay_periods > 0:
        slot = k % p.actuation_delay_periods
        v_now = s.commands[slot]
        s.commands[slot] = v
        v = v_now
    u = actuator_apply(p.actuator, s.actuator, v, t)
    status = model_integrate(p.model, s.x, u, t, dt, p.substeps, work, tab, to)
    if status != PLANT_OK:
        return status
    s.steps[0] = k + 1
    sensor.measure(p.sensor, s.x, k + 1, dt, s.history, s.velocity_filter, s.y)
    return PLANT_OK


_NO_TABLE = np.zeros(0)


class Plant:
    """
    The plant of a model and an actuator: ``step(v, t_s, dt_s)`` once per control period.

    ``step`` applies the held command ``v`` through the actuator at ``t_s`` and integrates
    the model to ``t_s + dt_s``; ``state`` (a copy), ``state_view``, ``u``, ``v`` and
    ``reset()``. ``model`` and ``actuator`` (the readable descriptions) are kept for their
    metadata.
    """

    def __init__(
        self,
        model: PlantModel,
        actuator: BacklashHysteresis | LinearActuator,
        initial_state: FloatArray | tuple[float, ...],
        substeps: int,
        params: PlantParams | None = None,
    ) -> None:
        """
        Create the plant in its initial state (ValueError for bad arguments).

        ``params``: the plant's constants with its effects (:func:`config_params`); None:
        those of the arguments, no effects.
        """
        if params is None:
            params = plant_params(model, actuator, initial_state, substeps)
        self.params = params
        self.model = model
        self.actuator = actuator
        self.substeps = substeps
        self.order = model.order
        self._linear = isinstance(actuator, LinearActuator)
        self._s = new_state(self.params)
        self._work = np.zeros(work_size(self.order))
        self._bind()

    def _bind(self) -> None:
        """Bind the compiled step for this plant's argument types."""
        self._step_code = entry_point(
            plant_step, self.params, self._s, 0.0, 0.0, 1e-3, self._work, _NO_TABLE, 0
        )

    @classmethod
    def from_config(cls, cfg: PlantConfig) -> Plant:
        """Return the plant of a plant config (its effects included)."""
        return cls(
            cfg.build_model(),
            BacklashHysteresis(cfg.hysteresis_params()),
            cfg.initial_state,
            cfg.physics_substeps,
            config_params(cfg),
        )

    @property
    def state(self) -> FloatArray:
        """Return a copy of the current (true) model state zeta."""
        return self._s.x.copy()

    @property
    def state_view(self) -> FloatArray:
        """
        Return the current true model state itself (no copy; it changes with every step).

        For hot loops; do not write to it. (It is not marked read-only: numba would compile
        its kernels again for a read-only array type.)
        """
        return self._s.x

    @property
    def measured_view(self) -> FloatArray:
        """Return what the sensor measured of the current state (a view, as state_view)."""
        return self._s.y

    @property
    def u(self) -> float:
        """Return the plant input currently applied."""
        return float(self._s.actuator[0])

    @property
    def v(self) -> float:
        """Return the last actuator input (hysteresis input v)."""
        return float(self._s.actuator[1])

    def reset(self) -> None:
        """Restore the initial state of model, actuator and sensor."""
        plant_reset(self.params, self._s)

    def step(self, v: float, t_s: float, dt_s: float) -> float:
        """
        Apply command ``v`` at ``t_s``, integrate over ``dt_s``; return the applied ``u``.

        :raises ValueError: for a non-finite command or a non-positive period (nothing
            changes), or ``math domain error`` where a stage reaches an infinite angle (the
            actuator has moved, the model state is unchanged).
        """
        if not dt_s > 0.0:
            raise ValueError(f'dt_s must be > 0, got {dt_s!r}')
        if not math.isfinite(v):
            what = 'actuator' if self._linear else 'hysteresis'
            raise ValueError(f'{what} input must be finite, got {v!r}')
        status = self._step_code(
            self.params, self._s, float(v), float(t_s), float(dt_s), self._work, _NO_TABLE, 0
        )
        if status != PLANT_OK:
            raise ValueError('math domain error')
        return float(self._s.actuator[0])


def warm_up() -> None:
    """Compile (or load from the on-disk cache) the plant kernels for every model."""
    joint = JointEffects(friction_viscous_n_m_s=0.1)  # an arm with effects compiles apart
    arms = (SingleLinkArm(effects=joint), ArmWithMotor(effects=joint))
    variants: list[PlantModel] = [*(cls() for cls in models.MODELS), *arms]
    actuators = (BacklashHysteresis(HysteresisParams(1.0, 4.125, 0.432)), LinearActuator(1.0))
    for model in variants:
        for act in actuators:
            plant = Plant(model, act, np.full(model.order, 0.1), 2)
            plant.step(0.5, 0.0, 1e-3)
            plant.reset()
    models.common.disturbance_table(1.0, 1000000, 2, 0, 1, np.zeros(6))


# Last, once every kernel is defined: plant_step is compiled with every model it binds.
guard_cache(sys.modules[__name__], (backlash, sensor, *models.kernel_sources()))
