"""
The oracle's plant: the models' derivatives and a zero-order-hold RK4 simulator in numpy.

Written from docs/SPEC.md (paper section 4) independently of the compiled models
(:mod:`hyst_sim.models`), which the tests check against it. The model descriptions (their
parameters) and the hysteresis map are the project's.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
import numpy.typing as npt

from hyst_sim.config import PlantConfig
from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.plants import (
    ArmWithMotor,
    checked_initial_state,
    IntegratorChain,
    PlantModel,
    SingleLinkArm,
)

FloatArray = npt.NDArray[np.float64]


class Actuator(Protocol):
    """Maps the controller output v to the plant input u (with memory)."""

    @property
    def u(self) -> float:
        """Return the current plant input."""
        ...

    def apply(self, v: float) -> float:
        """Move the controller output to ``v`` and return the plant input."""
        ...

    def reset(self) -> None:
        """Restore the initial state."""
        ...


def backlash_map(params: HysteresisParams, u0: float, v0: float, v1: float) -> float:
    """
    Return ``u`` after ``v`` moves monotonically from ``v0`` to ``v1`` starting at ``u0`` (2.2).

    ``gamma v1 + K + (u0 - gamma v0 - K) exp(-lambda (v1 - v0))``, ``lambda = m sign(dv)``,
    ``K = (c - gamma) / lambda``.
    """
    dv = v1 - v0
    if dv == 0.0:
        return u0
    lam = params.m if dv > 0.0 else -params.m
    k_off = (params.c - params.gamma) / lam
    return params.gamma * v1 + k_off + (u0 - params.gamma * v0 - k_off) * math.exp(-lam * dv)


class Hysteresis:
    """The oracle's backlash-like hysteresis element holding ``(u, last v)``."""

    def __init__(self, params: HysteresisParams) -> None:
        """Create the element in its initial state ``(u0, v0)``."""
        self.params = params
        self.u = params.u0
        self.v = params.v0

    def reset(self) -> None:
        """Restore the initial state."""
        self.u, self.v = self.params.u0, self.params.v0

    def apply(self, v: float) -> float:
        """Move the input to ``v`` and return the output (ValueError if not finite)."""
        if not math.isfinite(v):
            raise ValueError(f'hysteresis input must be finite, got {v!r}')
        self.u = backlash_map(self.params, self.u, self.v, v)
        self.v = v
        return self.u


def derivative(model: PlantModel, t_s: float, state: FloatArray, u: float) -> FloatArray:
    """Return dzeta/dt of ``model`` at ``t_s`` for the plant input ``u``."""
    if isinstance(model, IntegratorChain):
        out = np.empty(len(model.gains))
        for i, g in enumerate(model.gains[:-1]):
            out[i] = g * float(state[i + 1])
        out[-1] = model.gains[-1] * u
        return out
    if not isinstance(model, (SingleLinkArm, ArmWithMotor)):
        raise TypeError(f'no oracle for {type(model).__name__}')
    d = model.disturbance.amplitude * math.sin(model.disturbance.frequency_rad_s * t_s)
    q, dq = float(state[0]), float(state[1])
    torque = float(state[2]) if isinstance(model, ArmWithMotor) else u
    # (4.2): ddq = torque / M - (m_1 g l / (2 M)) sin q + d
    ddq = torque / model.inertia_kg_m2 - model.gravity_coefficient * math.sin(q) + d
    if isinstance(model, ArmWithMotor):
        tau = float(state[2])
        dtau = (-model.resistance_ohm * tau - model.back_emf_n_m_s * dq + u) / model.inductance_h
        return np.array((dq, ddq, dtau))
    return np.array((dq, ddq))


def rk4_step(model: PlantModel, t_s: float, state: FloatArray, u: float, h_s: float) -> FloatArray:
    """Return the state after one classical RK4 step of length ``h_s`` with ``u`` held."""
    k1 = derivative(model, t_s, state, u)
    k2 = derivative(model, t_s + 0.5 * h_s, state + (0.5 * h_s) * k1, u)
    k3 = derivative(model, t_s + 0.5 * h_s, state + (0.5 * h_s) * k2, u)
    k4 = derivative(model, t_s + h_s, state + h_s * k3, u)
    result: FloatArray = state + (h_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return result


class PlantSimulator:
    """Zero-order-hold plant: actuator (hysteresis) followed by the model, RK4 substeps."""

    def __init__(
        self,
        model: PlantModel,
        actuator: Actuator,
        initial_state: FloatArray | tuple[float, ...],
        substeps: int,
    ) -> None:
        """Create the simulator; ``initial_state`` must have ``model.order`` entries."""
        init = checked_initial_state(model, initial_state, substeps)
        self.model = model
        self.actuator = actuator
        self.substeps = substeps
        self._initial_state = init
        self._state = init.copy()

    @property
    def state(self) -> FloatArray:
        """Return a copy of the current state."""
        return self._state.copy()

    @property
    def u(self) -> float:
        """Return the plant input currently applied."""
        return self.actuator.u

    def reset(self) -> None:
        """Restore the initial state of model and actuator."""
        self._state = self._initial_state.copy()
        self.actuator.reset()

    def step(self, v: float, t_s: float, dt_s: float) -> float:
        """
        Apply command ``v`` at ``t_s``, integrate over ``dt_s``; return the applied ``u``.

        :raises ValueError: for a non-finite command or a non-positive period.
        """
        if not dt_s > 0.0:
            raise ValueError(f'dt_s must be > 0, got {dt_s!r}')
        u = self.actuator.apply(v)
        h_s = dt_s / self.substeps
        x = self._state
        for j in range(self.substeps):
            x = rk4_step(self.model, t_s + j * h_s, x, u, h_s)
        self._state = x
        return u


def simulator(cfg: PlantConfig) -> PlantSimulator:
    """Return the oracle's simulator of a plant config (model + hysteresis), initial state."""
    return PlantSimulator(
        cfg.build_model(),
        Hysteresis(cfg.hysteresis_params()),
        cfg.initial_state,
        cfg.physics_substeps,
    )
