"""
The arm fit: inertia, gravity term m_1 g l, disturbance (and the motor) by output error.

The plant's own integrator (:func:`hyst_sim.models.model_integrate`, the compiled RK4
substeps the plant runs, same floats) is driven by the torque u_k
held on [t_k, t_k+1) from an initial state, and the simulated q and dq are compared with the
measured ones, each weighted by its noise estimate: a simulation error, no derivative of the
data is taken. The models are those of :mod:`hyst_sim.plants`:

- ``single_link_arm``: M ddq = u - 1/2 m_1 g l sin q + M A sin(w t); fitted M, m_1 g l, A, w;
- ``arm_with_motor``: the same with the motor torque tau, L dtau = -R tau - K_b dq + u; fitted
  also L, R, K_b. With tau unmeasured, (M, m_1 g l, L, R, tau) scaled by k, 1/k... give the
  same q: only their ratios are determined unless one of them is held (``--fix``).

Each segment has its initial state (q, dq [, tau]) as initial conditions. The fit runs first on
shorter horizons (1/8, 1/4, 1/2 of each segment), each from the previous answer, so that a
start far from the answer does not drift into a local minimum of the long simulation; the
disturbance is held there (over a short horizon A sin(w t) is A w t: A and w would wander
along A w = const, far from the answer).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import sys
from typing import Any, cast, TypeVar

import numba
import numpy as np
import numpy.typing as npt

from hyst_lab.identify.data import Segment
from hyst_lab.identify.fitting import fit, FitResult, FreeParam
from hyst_lab.identify.names import ARM_PARAMS, GRAVITY_TERM
from hyst_lab.identify.schema import free_param, noise_std
from hyst_node_common import numba_jit
from hyst_node_common.numba_jit import guard_cache
from hyst_sim import models, plant
from hyst_sim.config import PlantConfig
from hyst_sim.models import model_integrate
from hyst_sim.plant import PLANT_OK, plant_params, PlantParams, work_size
from hyst_sim.plants import ArmWithMotor, Disturbance, LinearActuator, SingleLinkArm

FloatArray = npt.NDArray[np.float64]
INITIAL_NAMES = (('q_init', 'rad'), ('dq_init', 'rad/s'), ('tau_init', 'N m'))
WARM_FRACTIONS = (0.125, 0.25, 0.5)
# Held in the short horizons: a slow disturbance looks there like A w t, any A w alike.
WARM_HELD = ('disturbance_amplitude', 'disturbance_frequency_rad_s')
MIN_WARM_SAMPLES = 50
# Residual of a diverged or failed simulation sample: far worse than any real one.
DIVERGED_RESIDUAL = 1e8


_F = TypeVar('_F', bound=Callable[..., Any])


def _compiled(fn: _F) -> _F:
    """
    Compile ``fn`` with numba as the plant's kernels are (IEEE floats, never fastmath).

    Cached on disk; numba checks only this file, so :func:`guard_cache` at the end of the
    module drops the cache when a plant module (the integrator compiled in) or the numba
    binding changed.
    """
    return cast(_F, numba.njit(cache=True, nogil=True, error_model='numpy', fastmath=False)(fn))


@_compiled
def _integrate_run(
    p: PlantParams,
    x: FloatArray,
    w: FloatArray,
    tab: FloatArray,
    u: FloatArray,
    t_s: FloatArray,
    dt_s: FloatArray,
    out: FloatArray,
) -> int:
    """Write the states of ``p`` driven by ``u`` to ``out`` (rows); return the rows written."""
    n = x.shape[0]
    for i in range(n):
        x[i] = p.initial_state[i]
    steps: int = u.shape[0]
    for i in range(n):
        out[0, i] = x[i]
    for k in range(steps - 1):
        status = model_integrate(p.model, x, u[k], t_s[k], dt_s[k], p.substeps, w, tab, 0)
        if status != PLANT_OK:
            return k + 1
        for i in range(n):
            out[k + 1, i] = x[i]
    return steps


def build_model(
    model: str, values: Mapping[str, float], base: PlantConfig
) -> SingleLinkArm | ArmWithMotor:
    """Return the plant model of the fitted ``values`` (g and l: the base configuration's)."""
    g, length = base.gravity_m_s2, base.link_length_m
    mass = values[GRAVITY_TERM] / (g * length)
    dist = Disturbance(values['disturbance_amplitude'], values['disturbance_frequency_rad_s'])
    if model == 'single_link_arm':
        return SingleLinkArm(values['inertia_kg_m2'], mass, length, g, dist)
    return ArmWithMotor(
        values['inertia_kg_m2'],
        mass,
        length,
        g,
        values['motor_inductance_h'],
        values['motor_resistance_ohm'],
        values['motor_back_emf_n_m_s'],
        dist,
    )


def simulate_arm(
    arm: SingleLinkArm | ArmWithMotor,
    x0: Sequence[float] | FloatArray,
    u: FloatArray,
    time_s: FloatArray,
    dt_s: FloatArray,
    substeps: int,
) -> FloatArray:
    """
    Return the (N, n) states from ``x0`` under the torques ``u``; NaN after a failure.

    Step k integrates from ``time_s[k]`` over ``dt_s[k]`` (as the plant does).
    """
    p = plant_params(arm, LinearActuator(1.0), np.asarray(x0, float), substeps)
    n = arm.order
    out = np.full((u.shape[0], n), np.nan)
    w = np.zeros(work_size(n))
    n_u = u.shape[0]
    _integrate_run(
        p,
        np.empty(n),
        w,
        np.zeros(0),
        np.ascontiguousarray(u, dtype=np.float64),
        np.ascontiguousarray(time_s[:n_u], dtype=np.float64),
        np.ascontiguousarray(dt_s[:n_u], dtype=np.float64),
        out,
    )
    return out


def gravity_term(base: PlantConfig) -> float:
    """Return m_1 g l of a plant configuration [N m]."""
    return base.link_mass_kg * base.gravity_m_s2 * base.link_length_m


def arm_params(
    model: str, segments: Sequence[Segment], inputs: Sequence[FloatArray], base: PlantConfig
) -> list[FreeParam]:
    """Return the free parameters: the model's, then the initial state of each segment."""
    starts = {
        'inertia_kg_m2': base.inertia_kg_m2,
        GRAVITY_TERM: gravity_term(base),
        'disturbance_amplitude': base.disturbance_amplitude,
        'disturbance_frequency_rad_s': base.disturbance_frequency_rad_s,
        'motor_inductance_h': base.motor_inductance_h,
        'motor_resistance_ohm': base.motor_resistance_ohm,
        'motor_back_emf_n_m_s': base.motor_back_emf_n_m_s,
    }
    out = [free_param(name, unit, starts[name]) for name, unit in ARM_PARAMS[model]]
    order = 3 if model == 'arm_with_motor' else 2
    for i, (seg, u) in enumerate(zip(segments, inputs)):
        # tau at rest under u: (u - K_b dq) / R (the base's motor constants)
        r = base.motor_resistance_ohm
        tau = (u[0] - base.motor_back_emf_n_m_s * seg.dq[0]) / r if r > 0.0 else 0.0
        first = (float(seg.q[0]), float(seg.dq[0]), float(tau))
        signals = (seg.q, seg.dq, u)
        for j in range(order):
            name, unit = INITIAL_NAMES[j]
            scale = max(float(np.std(signals[j])), noise_std(signals[j]))
            out.append(free_param(f'{name}[{i}]', unit, first[j], scale, nuisance=True))
    return out


def split_values(
    model: str, x: FloatArray, segments: int
) -> tuple[dict[str, float], list[FloatArray]]:
    """Return the model values and the initial state of each segment from a parameter vector."""
    names = [name for name, _ in ARM_PARAMS[model]]
    k = len(names)
    order = 3 if model == 'arm_with_motor' else 2
    values = {name: float(x[i]) for i, name in enumerate(names)}
    return values, [x[k + order * i : k + order * (i + 1)] for i in range(segments)]


class ArmProblem:
    """The weighted output errors of the arm ``model`` on some segments."""

    def __init__(
        self, model: str, segments: Sequence[Segment], base: PlantConfig, substeps: int
    ) -> None:
        """Weigh each segment's q and dq by their noise estimates."""
        self.model = model
        self.segments = list(segments)
        self.base = base
        self.substeps = substeps
        self.weights = [(1.0 / noise_std(s.q), 1.0 / noise_std(s.dq)) for s in self.segments]
        self.full = [seg.samples for seg in self.segments]

    def residuals(
        self, x: FloatArray, inputs: Sequence[FloatArray], horizons: Sequence[int] | None = None
    ) -> FloatArray:
        """Return the weighted errors of q and dq over the first ``horizons`` samples."""
        horizons = self.full if horizons is None else horizons
        values, inits = split_values(self.model, x, len(self.segments))
        try:
            arm = build_model(self.model, values, self.base)
        except ValueError:
            return np.full(2 * sum(horizons), DIVERGED_RESIDUAL)
        parts = []
        for seg, u, x0, (wq, wdq), h in zip(self.segments, inputs, inits, self.weights, horizons):
            sim = simulate_arm(arm, x0, u[:h], seg.time_s, seg.dt_s, self.substeps)
            r = np.concatenate(((sim[:, 0] - seg.q[:h]) * wq, (sim[:, 1] - seg.dq[:h]) * wdq))
            parts.append(np.where(np.isfinite(r), r, DIVERGED_RESIDUAL))
        return np.concatenate(parts)

    def warm_horizons(self) -> list[list[int]]:
        """Return the horizons of the warm-up fits (see the module docstring)."""
        return [
            [int(f * n) for n in self.full]
            for f in WARM_FRACTIONS
            if all(int(f * n) >= MIN_WARM_SAMPLES for n in self.full)
        ]


def fit_arm(
    model: str,
    segments: Sequence[Segment],
    inputs: Sequence[FloatArray],
    base: PlantConfig,
    substeps: int,
    held: Sequence[str] = (),
) -> FitResult:
    """
    Fit the arm of ``model`` to the segments driven by ``inputs`` (the torque of each).

    ``held``: names kept at their starting value (the base configuration's).
    """
    problem = ArmProblem(model, segments, base, substeps)

    def residuals_for(horizons: Sequence[int] | None) -> Callable[[FloatArray], FloatArray]:
        return lambda x: problem.residuals(x, inputs, horizons)

    warm = [residuals_for(h) for h in problem.warm_horizons()]
    params = arm_params(model, segments, inputs, base)
    return fit(residuals_for(None), params, warm=warm, held=held, warm_held=WARM_HELD)


guard_cache(sys.modules[__name__], (plant, numba_jit, *models.kernel_sources()))
