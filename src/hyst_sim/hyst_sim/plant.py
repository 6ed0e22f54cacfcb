"""
The simulated plant: the actuator (backlash-like hysteresis, zero-order hold) and a model.

:func:`plant_step` is the plant's step every driver runs, compiled: the plant node (through
:class:`Plant`) and the batch engine (:mod:`hyst_lab.offline.fastsim`). It moves the
actuator to the held command ``v`` (the exact map of (2.2), :func:`hyst_sim.models.backlash.
backlash_step`, or the ideal ``u = gamma v``) and integrates the model over the period in
RK4 substeps (:mod:`hyst_sim.models`). State: the model's ``x`` and the actuator's
``(u, v)``, arrays changed in place. No ROS.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
import sys
from typing import Any, NamedTuple, TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from hyst_node_common.numba_jit import guard_cache, kernel
from hyst_sim import models
from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.models import backlash, model_integrate, model_module
from hyst_sim.models.backlash import backlash_step, BacklashHysteresis
from hyst_sim.plants import checked_initial_state, LinearActuator, PlantModel

if TYPE_CHECKING:
    from hyst_sim.config import PlantConfig

FloatArray = npt.NDArray[np.float64]

PLANT_OK = models.common.OK
PLANT_DOMAIN_ERROR = models.common.DOMAIN_ERROR


class ActuatorParams(NamedTuple):
    """The backlash-like hysteresis (2.2) with its initial ``(u0, v0)``, or ``u = gamma v``."""

    backlash: bool
    m: float
    gamma: float
    c: float
    u0: float
    v0: float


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
    """A plant: its model's constants, the actuator, the RK4 substeps and ``zeta(0)``."""

    model: Any
    actuator: ActuatorParams
    substeps: int
    initial_state: FloatArray


def plant_params(
    model: PlantModel, actuator: object, initial_state: Sequence[float] | FloatArray, substeps: int
) -> PlantParams:
    """
    Return the constants of a readable model, an actuator, an initial state and substeps.

    :raises ValueError: for a model or actuator with no kernel, a bad initial state (length,
        not finite) or fewer than one substep.
    """
    init = checked_initial_state(model, initial_state, substeps)
    params = model_module(model).make_params(model)
    return PlantParams(params, actuator_params(actuator), int(substeps), init)


def config_params(cfg: PlantConfig) -> PlantParams:
    """Return the plant (model + hysteresis) of a plant config."""
    return plant_params(
        cfg.build_model(), cfg.hysteresis_params(), cfg.initial_state, cfg.physics_substeps
    )


def work_size(order: int) -> int:
    """Return the scratch a model of ``order`` states integrates in (five RK4 rows)."""
    return 5 * order


@kernel
def plant_reset(p: PlantParams, x: FloatArray, hs: FloatArray) -> None:
    """Write the initial state: ``x = zeta(0)``, actuator ``(u, v) = (u0, v0)``."""
    for i in range(x.shape[0]):
        x[i] = p.initial_state[i]
    hs[0] = p.actuator.u0
    hs[1] = p.actuator.v0


@kernel
def actuator_apply(a: ActuatorParams, hs: FloatArray, v: float) -> float:
    """Move the actuator input to ``v`` (its state ``hs = (u, v)`` updated); return ``u``."""
    if a.backlash:
        u = backlash_step(a.m, a.gamma, a.c, hs[0], hs[1], v)
    else:
        u = a.gamma * v
    hs[0] = u
    hs[1] = v
    return u


@kernel
def plant_step(
    p: PlantParams,
    x: FloatArray,
    hs: FloatArray,
    v: float,
    t: float,
    dt: float,
    work: FloatArray,
    tab: FloatArray,
    to: int,
) -> int:
    """
    Apply the held command ``v`` at ``t`` through the actuator and integrate over ``dt``.

    Returns the model's status (on ``PLANT_DOMAIN_ERROR`` the actuator has moved and ``x``
    is unchanged); the applied ``u`` is ``hs[0]``. ``tab`` (empty: not used) holds the
    disturbance's sines of this step from ``to`` (:func:`hyst_sim.models.common.
    disturbance_table`).
    """
    u = actuator_apply(p.actuator, hs, v)
    return model_integrate(p.model, x, u, t, dt, p.substeps, work, tab, to)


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
    ) -> None:
        """Create the plant in its initial state (ValueError for bad arguments)."""
        self.params = plant_params(model, actuator, initial_state, substeps)
        self.model = model
        self.actuator = actuator
        self.substeps = substeps
        self.order = model.order
        self._linear = isinstance(actuator, LinearActuator)
        self._x = np.empty(self.order)
        self._hs = np.empty(2)
        self._work = np.zeros(work_size(self.order))
        plant_reset(self.params, self._x, self._hs)

    @classmethod
    def from_config(cls, cfg: PlantConfig) -> Plant:
        """Return the plant of a plant config."""
        return cls(
            cfg.build_model(),
            BacklashHysteresis(cfg.hysteresis_params()),
            cfg.initial_state,
            cfg.physics_substeps,
        )

    @property
    def state(self) -> FloatArray:
        """Return a copy of the current model state zeta."""
        return self._x.copy()

    @property
    def state_view(self) -> FloatArray:
        """
        Return the current model state itself (no copy; it changes with every step).

        For hot loops (``Controller.step_into``); do not write to it. (It is not marked
        read-only: numba would compile its kernels again for a read-only array type.)
        """
        return self._x

    @property
    def u(self) -> float:
        """Return the plant input currently applied."""
        return float(self._hs[0])

    @property
    def v(self) -> float:
        """Return the last actuator input (hysteresis input v)."""
        return float(self._hs[1])

    def reset(self) -> None:
        """Restore the initial state of model and actuator."""
        plant_reset(self.params, self._x, self._hs)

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
        status = plant_step(
            self.params, self._x, self._hs, float(v), float(t_s), float(dt_s), self._work,
            _NO_TABLE, 0,
        )  # fmt: skip
        if status != PLANT_OK:
            raise ValueError('math domain error')
        return float(self._hs[0])


def warm_up() -> None:
    """Compile (or load from the on-disk cache) the plant kernels for every model."""
    for cls in models.MODELS:
        model = cls()
        for act in (BacklashHysteresis(HysteresisParams(1.0, 4.125, 0.432)), LinearActuator(1.0)):
            plant = Plant(model, act, np.full(model.order, 0.1), 2)
            plant.step(0.5, 0.0, 1e-3)
            plant.reset()
    models.common.disturbance_table(1.0, 1000000, 2, 0, 1, np.zeros(6))


# Last, once every kernel is defined: plant_step is compiled with every model it binds.
guard_cache(sys.modules[__name__], (backlash, *models.kernel_sources()))
