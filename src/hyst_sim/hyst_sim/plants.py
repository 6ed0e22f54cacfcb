"""
The plant models of the class (2.1): their parameters, order and known gains.

Every model has the nonstrict-feedback chain form

    dzeta_i/dt = f_i(zeta) + g_i zeta_{i+1} + d_i(t),   i = 1..n-1
    dzeta_n/dt = f_n(zeta) + g_n u + d_n(t)

with constant known gains ``g_i`` (``control_gains``, against which a controller config is
checked). Their dynamics are compiled in :mod:`hyst_sim.models`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class PlantModel(Protocol):
    """A plant of the class (2.1): its order and known gains (its dynamics: hyst_sim.models)."""

    @property
    def order(self) -> int:
        """Return the state dimension n."""

    @property
    def control_gains(self) -> tuple[float, ...]:
        """Return the known gains (g_1, ..., g_n)."""


@dataclass(frozen=True)
class Disturbance:
    """
    Bounded sinusoidal disturbance ``d(t) = amplitude sin(frequency t)`` on one state.

    The paper's example has ``d_2 = sin t`` (amplitude 1, frequency 1 rad/s).
    """

    amplitude: float = 1.0
    frequency_rad_s: float = 1.0


@dataclass(frozen=True)
class JointEffects:
    """
    What a real joint adds to the paper's link: friction and a payload picked up at a time.

    Friction ``F = F_c tanh(dq / w) + F_v dq`` against the motion (a smooth Coulomb term of
    width ``w``, no stick-slip); from ``payload_time_s`` on a point mass ``m_p`` at the tip
    (distance l) and an inertia ``J_p`` about its centre: ``M`` grows by ``m_p l^2 + J_p`` and
    the gravity torque ``1/2 m_1 g l sin q`` by ``m_p g l sin q``. All zero: the paper's arm.
    """

    friction_coulomb_n_m: float = 0.0
    friction_viscous_n_m_s: float = 0.0
    friction_smoothing_rad_s: float = 0.01
    payload_time_s: float = 0.0
    payload_mass_kg: float = 0.0
    payload_inertia_kg_m2: float = 0.0

    @property
    def active(self) -> bool:
        """Return whether any effect is on."""
        return any(
            v != 0.0
            for v in (
                self.friction_coulomb_n_m,
                self.friction_viscous_n_m_s,
                self.payload_mass_kg,
                self.payload_inertia_kg_m2,
            )
        )


@dataclass(frozen=True)
class _Link:
    """
    The link of the arms (4.1): inertia M [kg m^2], mass m_1 [kg], length l [m], gravity g.

    The order is the number of known gains, which each arm defines.
    """

    inertia_kg_m2: float = 0.5
    link_mass_kg: float = 1.0
    link_length_m: float = 1.0
    gravity_m_s2: float = 9.8

    @property
    def control_gains(self) -> tuple[float, ...]:
        """Return the known gains (g_1, ..., g_n)."""
        raise NotImplementedError

    @property
    def order(self) -> int:
        """Return the state dimension n (the number of known gains)."""
        return len(self.control_gains)

    @property
    def gravity_coefficient(self) -> float:
        """Return m_1 g l / (2 M) [1/s^2]."""
        return (
            self.link_mass_kg * self.gravity_m_s2 * self.link_length_m / (2.0 * self.inertia_kg_m2)
        )


@dataclass(frozen=True)
class SingleLinkArm(_Link):
    """
    Single-link manipulator (4.1)-(4.2): ``M q'' + 1/2 m_1 g l sin q = u`` plus d(t).

    State ``(zeta_1, zeta_2) = (q [rad], dq/dt [rad/s])``; ``u`` is the joint torque [N m].
    ``g_1 = 1``, ``g_2 = 1/M``, ``f_2 = -(m_1 g l / (2 M)) sin zeta_1``, ``d_2`` = disturbance.
    """

    disturbance: Disturbance = Disturbance()
    effects: JointEffects = JointEffects()

    @property
    def control_gains(self) -> tuple[float, ...]:
        """Return (1, 1/M)."""
        return (1.0, 1.0 / self.inertia_kg_m2)

    def energy_j(self, state: FloatArray) -> float:
        """Return the mechanical energy 1/2 M dq^2 - 1/2 m_1 g l cos q [J] (no input)."""
        q, dq = float(state[0]), float(state[1])
        return 0.5 * self.inertia_kg_m2 * dq * dq - 0.5 * (
            self.link_mass_kg * self.gravity_m_s2 * self.link_length_m * math.cos(q)
        )


@dataclass(frozen=True)
class ArmWithMotor(_Link):
    """
    Single-link arm driven through a motor with electrical dynamics: a third-order plant.

    State ``(q [rad], dq/dt [rad/s], tau [N m])``:

        dq/dt   = dq
        ddq/dt  = tau / M - (m_1 g l / (2 M)) sin q + d(t)
        dtau/dt = -(R / L) tau - (K_b / L) dq + u / L

    (``tau`` is the motor torque, the torque constant folded into ``u``.) Gains
    ``g = (1, 1/M, 1/L)``; ``f_3 = -(R tau + K_b dq) / L`` is unknown to the controller.
    """

    inductance_h: float = 0.5
    resistance_ohm: float = 1.0
    back_emf_n_m_s: float = 0.2
    disturbance: Disturbance = Disturbance()
    effects: JointEffects = JointEffects()

    @property
    def control_gains(self) -> tuple[float, ...]:
        """Return (1, 1/M, 1/L)."""
        return (1.0, 1.0 / self.inertia_kg_m2, 1.0 / self.inductance_h)


@dataclass(frozen=True)
class IntegratorChain:
    """
    The ideal plant of the class: ``f_i = 0``, ``d_i = 0``, ``dzeta_i/dt = g_i zeta_{i+1}``.

    Used to check the Lyapunov decrease of the corrected control law (SPEC.md).
    """

    gains: tuple[float, ...] = (1.0, 2.0)

    @property
    def order(self) -> int:
        """Return n = len(gains)."""
        return len(self.gains)

    @property
    def control_gains(self) -> tuple[float, ...]:
        """Return the gains."""
        return self.gains


class LinearActuator:
    """An ideal actuator ``u = gamma v`` (no hysteresis), for reference experiments."""

    def __init__(self, gamma: float) -> None:
        """Create the actuator with slope ``gamma``."""
        self.gamma = gamma
        self._u = 0.0

    @property
    def u(self) -> float:
        """Return the current plant input."""
        return self._u

    def apply(self, v: float) -> float:
        """Return gamma v."""
        if not math.isfinite(v):
            raise ValueError(f'actuator input must be finite, got {v!r}')
        self._u = self.gamma * v
        return self._u

    def reset(self) -> None:
        """Restore u = 0."""
        self._u = 0.0


def checked_initial_state(
    model: PlantModel, initial_state: Sequence[float] | FloatArray, substeps: int
) -> FloatArray:
    """
    Return a copy of ``initial_state`` as a float array for ``model``, integrated in ``substeps``.

    :raises ValueError: if it has not ``model.order`` entries or is not finite, or if
        ``substeps`` < 1.
    """
    init = np.asarray(initial_state, dtype=np.float64).copy()
    if init.shape != (model.order,):
        raise ValueError(f'initial_state must have {model.order} entries, got {init.shape[0]}')
    if not np.all(np.isfinite(init)):
        raise ValueError(f'initial_state must be finite, got {init.tolist()}')
    if substeps < 1:
        raise ValueError(f'substeps must be >= 1, got {substeps}')
    return init


class SensorParams(NamedTuple):
    """The measurement's effects (``active`` False: the true state is measured)."""

    active: bool
    delay_periods: int
    position_noise_std_rad: float
    velocity_noise_std_rad_s: float
    seed: int
    resolution_rad: float
    velocity_from_position: bool
    velocity_filter_time_constant_s: float


SENSOR_OFF = SensorParams(False, 0, 0.0, 0.0, 0, 0.0, False, 0.0)
