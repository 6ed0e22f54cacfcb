"""
A controller: the law of a config's method, its state and its diagnostics, stepped in Python.

What the controller node, replays and tests step: the compiled
:func:`adaptive_ctrl.laws.control_step` once per period, the next state committed only when the
step succeeded. No ROS.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.laws import drivers, law_module
from adaptive_ctrl.laws.common import (
    BAD_INPUT,
    BAD_V,
    field_names,
    LIMITED,
    new_diagnostics,
    reference_eval,
    reference_params,
)
from hyst_node_common.numba_jit import entry_point

FloatArray = npt.NDArray[np.float64]

_NO_TABLE = np.zeros(0)


class ControllerDiverged(ArithmeticError):
    """The control law produced a non-finite value; the controller state was not changed."""


@dataclass(frozen=True)
class ControlStep:
    """
    Result of one control step.

    :param v: the command (hysteresis input), finite, after the optional output limit.
    :param values: diagnostic values, aligned with the controller's ``field_names``.
    :param limited: True if the output limit clipped ``v``.
    """

    v: float
    values: tuple[float, ...]
    limited: bool


def diverged_message(status: int, v: float, t_s: object) -> str:
    """Return the ControllerDiverged message of a step's status."""
    if status == BAD_V:
        return f'control law gave v = {np.float64(v)!r}'
    return f'controller state became non-finite at t = {t_s!r} s'


def method_fields(method: str, n: int) -> tuple[str, ...]:
    """Return the diagnostic field names of ``method`` for ``n`` states, in data order."""
    return field_names(law_module(method).FIELDS, n)


class Controller:
    """
    The controller of ``cfg.method``: ``step(t_s, state, dt_s)`` once per control period.

    ``step_into`` is the allocation-free variant for hot loops. On an error nothing changes.
    """

    def __init__(self, cfg: ControllerConfig) -> None:
        """Create the controller in its initial state (ValueError for bad values in ``cfg``)."""
        self.law = law_module(cfg.method)
        self._control_step, self._flatten = drivers(self.law)
        self.method = cfg.method
        self.n = cfg.order
        self.reference = reference_params(cfg)
        self.params = self.law.make_params(cfg)
        self._cfg = cfg
        self._state = self.law.initial_state(self.n)
        self._next = self.law.initial_state(self.n)
        self.diagnostics = new_diagnostics(self.law.Diagnostics, self.law.FIELDS, self.n)
        self.field_names = field_names(self.law.FIELDS, self.n)
        self._out = np.zeros(len(self.field_names))
        self.steps = 0
        self.limited = False
        self._bind()

    def _bind(self) -> None:
        """Bind the compiled step and flatten for this controller's argument types."""
        example = np.zeros(self.n)
        self._step_code = entry_point(
            self._control_step, self.params, self.reference, self._state, self._next, 0.0,
            example, 0.0, self.diagnostics, _NO_TABLE, 0,
        )  # fmt: skip
        self._flatten_code = entry_point(self._flatten, self.diagnostics, self._out, 0)

    @property
    def config(self) -> ControllerConfig:
        """Return the active configuration."""
        return self._cfg

    @property
    def state(self) -> Any:
        """Return the law's state, a named tuple of arrays: read it, do not change it."""
        return self._state

    def reconfigure(self, cfg: ControllerConfig) -> None:
        """
        Switch to ``cfg`` from the next step on, keeping the controller state.

        Only the live parameters (gains k_i, a_i, rho, beta, reference) may differ.
        :raises ValueError: if a read-only parameter differs.
        """
        self._cfg.check_live_change(cfg)
        reference = reference_params(cfg)
        self.params = self.law.make_params(cfg)
        self.reference = reference
        self._cfg = cfg

    def reset(self) -> None:
        """Return to the initial state."""
        self._state = self.law.initial_state(self.n)
        self._next = self.law.initial_state(self.n)
        self.steps = 0
        self.limited = False

    def _check_state(self, state: Sequence[float] | FloatArray) -> FloatArray:
        """Return ``state`` as a contiguous float64 array; ValueError if bad (shape, finite)."""
        x = np.ascontiguousarray(state, dtype=np.float64)
        if x.shape != (self.n,):
            raise ValueError(f'state must have {self.n} entries, got shape {x.shape}')
        if not np.all(np.isfinite(x)):
            raise ValueError(f'state must be finite, got {x.tolist()}')
        return x

    def _run(self, t_s: float, x: FloatArray, dt_s: float, out: FloatArray) -> float:
        d = self.diagnostics
        status, v = self._step_code(
            self.params, self.reference, self._state, self._next, float(t_s), x, float(dt_s),
            d, _NO_TABLE, 0,
        )  # fmt: skip
        if status > LIMITED:
            if status == BAD_INPUT:
                raise ValueError(f'state must be finite, got {x.tolist()}')
            raise ControllerDiverged(diverged_message(status, v, t_s))
        self._flatten_code(d, out, 0)
        self._state, self._next = self._next, self._state
        self.limited = status == LIMITED
        self.steps += 1
        return float(v)

    def step(self, t_s: float, state: Sequence[float] | FloatArray, dt_s: float) -> ControlStep:
        """
        Compute the command at ``t_s`` from the measured ``state``; advance by ``dt_s``.

        :raises ValueError: bad state (wrong length, non-finite); nothing changes.
        :raises ControllerDiverged: non-finite result; nothing changes.
        """
        v = self._run(t_s, self._check_state(state), dt_s, self._out)
        return ControlStep(v, tuple(self._out.tolist()), self.limited)

    def step_into(self, t_s: float, state: FloatArray, dt_s: float, out: FloatArray) -> float:
        """
        Like :meth:`step` without allocations: return ``v``, write the diagnostics to ``out``.

        ``state``: contiguous float64, n entries; ``out``: float64, ``len(field_names)``.
        ``limited``: v was clipped.
        """
        if state.shape[0] != self.n:
            raise ValueError(f'state must have {self.n} entries, got shape {state.shape}')
        if out.shape[0] != len(self.field_names):
            raise ValueError(f'out must have {len(self.field_names)} entries, got {out.shape[0]}')
        for name, a in (('state', state), ('out', out)):
            if a.ndim != 1 or a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError(f'{name} must be a contiguous float64 array, got {a.dtype}')
        return self._run(t_s, state, dt_s, out)

    @property
    def xi(self) -> FloatArray:
        """Return the compensation signals xi_i (zeros for a law without them)."""
        s = self._state
        return s.xi.copy() if hasattr(s, 'xi') else np.zeros(self.n)

    @property
    def integral(self) -> float:
        """Return the integral of e_1 [rad s] of a law that has one (else 0)."""
        s = self._state
        return float(s.integral[0]) if hasattr(s, 'integral') else 0.0

    @property
    def theta_hat(self) -> float | FloatArray:
        """Return the adaptive estimates as the law gives them (a law without any: empty)."""
        estimate = getattr(self.law, 'theta_hat', None)
        return np.zeros(0) if estimate is None else estimate(self._state)

    def lyapunov(self, t_s: float, state: Sequence[float] | FloatArray) -> float:
        """
        Return V_n = 1/2 sum z_i^2, z_i = x_i - zeta_{i,c} - xi_i, for the current state.

        For a law with compensation signals and command filters (its state has ``xi`` and
        ``chi_1``); ValueError for another.
        """
        s = self._state
        if not hasattr(s, 'xi') or not hasattr(s, 'chi_1'):
            raise ValueError(f'lyapunov() is not defined for the method {self.method!r}')
        x = self._check_state(state)
        zd, _ = reference_eval(self.reference, float(t_s))
        total = 0.5 * (x[0] - zd - s.xi[0]) ** 2
        for i in range(1, self.n):
            total += 0.5 * (x[i] - s.chi_1[i - 1] - s.xi[i]) ** 2
        return float(total)
