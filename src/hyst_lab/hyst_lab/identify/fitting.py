"""
Output-error least squares with scipy's ``least_squares`` and the statistics of its estimates.

A fit minimises the sum of squared weighted residuals ``r(x)`` (simulated minus measured, each
channel divided by its noise estimate) over the free parameters within their bounds. At the
solution the Jacobian J (from ``least_squares``) gives, with the residual variance
``s^2 = |r|^2 / (m - p)``, the covariance ``s^2 (J^T J)^-1``, standard errors, 95 % intervals
(Student t) and the correlation matrix.

A parameter is **undetermined** when the data cannot fix it: its column of J is zero (it has
no effect), it lies in a numerically null direction of the column-scaled J (rank deficiency,
e.g. a product of two parameters that only appears together), or it ends at a bound. Such a
parameter is held at its starting value and the others are fitted again, so that what is
reported is determined by the data, conditional on the held values; it gets no value. A
determined parameter whose 95 % half-width exceeds its scale is **poorly determined**: its
value and interval are reported, flagged.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
import math
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import optimize, stats  # type: ignore[import-untyped]

FloatArray = npt.NDArray[np.float64]
Residuals = Callable[[FloatArray], FloatArray]

# Singular values of the column-scaled Jacobian below this fraction of the largest: null.
RANK_RTOL = 1e-7
# A parameter whose squared share of the null directions exceeds this is undetermined.
NULL_SHARE = 0.01
# Within this fraction of its scale from a bound: the estimate is at the bound.
AT_BOUND_RTOL = 1e-6
CONFIDENCE = 0.95
DETERMINED = 'determined'
POORLY_DETERMINED = 'poorly determined'
UNDETERMINED = 'undetermined'
HELD = 'held'
HELD_REASON = 'held at its starting value on request'
# least_squares tolerances: the fits are smooth and cheap, so iterate to the last digits.
TOLERANCE = 1e-12
MAX_NFEV = 200
# Relative step of the forward differences of the symmetry check (about sqrt(eps)).
JACOBIAN_STEP = 1.5e-8


@dataclass(frozen=True)
class FreeParam:
    """
    One parameter of a fit.

    :param name: the parameter name (a /plant parameter where there is one).
    :param unit: its unit, for the report.
    :param start: the starting value (from the base configuration).
    :param lower: lower bound (the parameter schema's).
    :param upper: upper bound.
    :param scale: typical magnitude: the optimiser's scale and the yardstick of
        ``poorly determined``.
    :param nuisance: an initial condition of one segment rather than a plant parameter.
    """

    name: str
    unit: str
    start: float
    lower: float
    upper: float
    scale: float
    nuisance: bool = False


@dataclass(frozen=True)
class Estimate:
    """The estimate of one parameter; ``value`` is None if undetermined (held at ``start``)."""

    name: str
    unit: str
    start: float
    value: float | None
    std_error: float | None
    ci95: tuple[float, float] | None
    status: str
    reason: str = ''
    nuisance: bool = False

    def as_dict(self) -> dict[str, object]:
        """Return the estimate as JSON-ready values."""
        return {
            'name': self.name,
            'unit': self.unit,
            'value': self.value,
            'std_error': self.std_error,
            'ci95': list(self.ci95) if self.ci95 is not None else None,
            'status': self.status,
            'reason': self.reason,
            'start': self.start,
            'nuisance': self.nuisance,
        }


@dataclass(frozen=True)
class FitResult:
    """A finished fit: estimates, correlation of the determined ones, the solver's facts."""

    estimates: tuple[Estimate, ...]
    x: FloatArray  # every parameter's value used (held ones at their start)
    correlation_names: tuple[str, ...]
    correlation: FloatArray
    residual_rms: float  # of the weighted residuals (1: the noise estimates were right)
    samples: int  # residuals
    nfev: int
    message: str
    success: bool
    held: tuple[str, ...] = ()  # kept at their start values (on request, or undetermined)

    def marks(self) -> dict[str, str]:
        """Return name -> reason of the held and undetermined parameters (for a later fit)."""
        return {e.name: e.reason for e in self.estimates if e.status in (HELD, UNDETERMINED)}

    def get(self, name: str) -> Estimate:
        """Return the estimate of ``name``."""
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(name)

    def subset(self, names: Sequence[str]) -> FitResult:
        """Return the part of the fit of the parameters ``names`` (correlations among them)."""
        keep = [i for i, e in enumerate(self.estimates) if e.name in names]
        corr = [i for i, n in enumerate(self.correlation_names) if n in names]
        return replace(
            self,
            held=tuple(n for n in self.held if n in names),
            estimates=tuple(self.estimates[i] for i in keep),
            x=self.x[keep].copy(),
            correlation_names=tuple(self.correlation_names[i] for i in corr),
            correlation=self.correlation[np.ix_(corr, corr)].copy(),
        )

    def value(self, name: str) -> float:
        """Return the value used for ``name`` (the start value if it is undetermined)."""
        for i, e in enumerate(self.estimates):
            if e.name == name:
                return float(self.x[i])
        raise KeyError(name)


def _solve(
    fun: Residuals, x0: FloatArray, lo: FloatArray, hi: FloatArray, scale: FloatArray
) -> Any:
    """Run least_squares (trust region reflective, 2-point Jacobian) from ``x0``."""
    return optimize.least_squares(
        fun,
        np.clip(x0, lo, hi),
        bounds=(lo, hi),
        x_scale=scale,
        xtol=TOLERANCE,
        ftol=TOLERANCE,
        gtol=TOLERANCE,
        max_nfev=MAX_NFEV,
        method='trf',
    )


def _undetermined(
    jac: FloatArray, x: FloatArray, params: Sequence[FreeParam], at_start: bool = False
) -> tuple[dict[int, str], dict[int, str]]:
    """
    Return what the data do not determine among the free ``params``: (held, relative).

    ``held``: index -> reason for the parameters to hold at their start: no effect, at a bound,
    and one per null direction of the column-scaled Jacobian (its largest component);
    ``relative``: the other parameters of a null direction, which follow the held one.
    ``at_start``: only the null directions of several parameters (a symmetry of the model,
    such as a scale that only a ratio sees, holds everywhere; whether a parameter has an
    effect or ends at a bound is known only at the solution).
    """
    held: dict[int, str] = {}
    relative: dict[int, str] = {}
    js = jac * np.array([p.scale for p in params])
    norms = np.linalg.norm(js, axis=0)
    top = float(norms.max()) if norms.size else 0.0
    for j, p in enumerate(params):
        if not norms[j] > RANK_RTOL * top:
            held[j] = 'no effect on the fit (its Jacobian column is zero)'
        elif min(x[j] - p.lower, p.upper - x[j]) <= AT_BOUND_RTOL * p.scale:
            held[j] = 'ends at its bound'
    keep = [j for j in range(len(params)) if j not in held]
    if at_start:
        held = {}
    if not keep:
        return held, relative
    _, sv, vt = np.linalg.svd(js[:, keep] / norms[keep], full_matrices=False)
    for null in vt[sv < RANK_RTOL * sv[0]]:
        # the direction in the scaled parameters (the columns were normalised for the rank)
        vec = null / norms[keep]
        vec /= np.linalg.norm(vec)
        members = [keep[i] for i in np.flatnonzero(vec**2 > NULL_SHARE)]
        if at_start and len(members) < 2:
            continue
        names = ', '.join(params[j].name for j in members)
        # hold a plant parameter rather than an initial condition, the largest component
        pick = max(
            (j for j in members if j not in held),
            key=lambda j: (not params[j].nuisance, abs(vec[keep.index(j)])),
        )
        held[pick] = f'only a combination of {names} is determined: held at its start value'
        for j in members:
            if j != pick and j not in held:
                relative[j] = (
                    f'only a combination of {names} is determined: follows the held '
                    f'{params[pick].name}'
                )
    return held, relative


def fit(
    fun: Residuals,
    params: Sequence[FreeParam],
    warm: Sequence[Residuals] = (),
    held: Sequence[str] = (),
    warm_held: Sequence[str] = (),
    x_init: FloatArray | None = None,
    marks: Mapping[str, str] | None = None,
) -> FitResult:
    """
    Fit ``params`` to the residual function ``fun`` (of the full parameter vector).

    ``warm``: residual functions solved first, in order, each from the previous solution
    (shorter horizons of an output-error fit, so that a start far from the answer does not
    end in a local minimum); ``warm_held``: names kept at their start values in those (what
    short horizons cannot tell apart). ``held``: names kept at their start values (the
    user's choice, status ``held``, or what an earlier fit found undetermined: their reasons
    in ``marks``). ``marks`` also names parameters that are fitted but undetermined (they
    follow a held one). ``x_init``: where the solver starts (default: the start values, which
    are also the values of held and undetermined parameters). See the module docstring.
    """
    n = len(params)
    marks = dict(marks or {})
    start = np.array([p.start for p in params])
    lo = np.array([p.lower for p in params])
    hi = np.array([p.upper for p in params])
    scale = np.array([p.scale for p in params])
    hold = {j: marks.get(p.name, HELD_REASON) for j, p in enumerate(params) if p.name in held}
    relative = {
        j: marks[p.name] for j, p in enumerate(params) if p.name in marks and j not in hold
    }
    x = start.copy() if x_init is None else np.array(x_init, dtype=np.float64)
    x[list(hold)] = start[list(hold)]
    # A symmetry of the model is held before any solve: the solver would wander along it.
    free = [j for j in range(n) if j not in hold]
    if free:
        jac = _jacobian(_restricted(fun, x, free), x[free], scale[free])
        found, follow = _undetermined(jac, x[free], [params[j] for j in free], at_start=True)
        hold.update({free[i]: reason for i, reason in found.items()})
        relative.update({free[i]: reason for i, reason in follow.items()})
    for stage in warm:
        free = [j for j in range(n) if j not in hold and params[j].name not in warm_held]
        x[free] = _solve(_restricted(stage, x, free), x[free], lo[free], hi[free], scale[free]).x
    nfev = 0
    res = None
    while True:
        free = [j for j in range(n) if j not in hold]
        if not free:
            res = None
            break
        before = x.copy()
        res = _solve(_restricted(fun, x, free), x[free], lo[free], hi[free], scale[free])
        nfev += int(res.nfev)
        x[free] = res.x
        found, follow = _undetermined(np.asarray(res.jac), x[free], [params[j] for j in free])
        if not found:
            break
        # Again from where this solve started: along a null direction it may have wandered
        # far, and the others would have to come back along a curved valley.
        x = before
        for i, reason in found.items():
            hold[free[i]] = reason
            relative.pop(free[i], None)
            x[free[i]] = start[free[i]]
        relative.update({free[i]: reason for i, reason in follow.items()})
    return _statistics(fun, params, x, hold, relative, res, nfev)


def _jacobian(fun: Residuals, x: FloatArray, scale: FloatArray) -> FloatArray:
    """Return the forward-difference Jacobian of ``fun`` at ``x`` (steps relative to scale)."""
    r0 = fun(x)
    jac = np.empty((r0.size, x.size))
    for j in range(x.size):
        step = JACOBIAN_STEP * max(abs(float(x[j])), float(scale[j]))
        xj = x.copy()
        xj[j] += step
        jac[:, j] = (fun(xj) - r0) / (xj[j] - x[j])
    return jac


def _restricted(fun: Residuals, x: FloatArray, free: list[int]) -> Residuals:
    """Return ``fun`` of the ``free`` entries, the others as in ``x`` (copied now)."""
    base = x.copy()

    def sub(z: FloatArray) -> FloatArray:
        full = base.copy()
        full[free] = z
        return fun(full)

    return sub


def _statistics(
    fun: Residuals,
    params: Sequence[FreeParam],
    x: FloatArray,
    hold: dict[int, str],
    relative: dict[int, str],
    res: Any,
    nfev: int,
) -> FitResult:
    """Return the FitResult of the final solution (see the module docstring)."""
    free = [j for j in range(len(params)) if j not in hold]
    r = fun(x)
    m = int(r.size)
    dof = max(m - len(free), 1)
    s2 = float(r @ r) / dof
    cov = np.zeros((len(free), len(free)))
    if res is not None and free:
        scales = np.array([params[j].scale for j in free])
        _, sv, vt = np.linalg.svd(np.asarray(res.jac) * scales, full_matrices=False)
        inv = (vt.T / sv**2) @ vt  # (J_s^T J_s)^-1, J_s the Jacobian of the scaled parameters
        cov = s2 * inv * np.outer(scales, scales)
    t95 = float(stats.t.ppf(0.5 + CONFIDENCE / 2.0, dof))
    estimates = []
    for j, p in enumerate(params):
        if j in hold or j in relative:
            # held on request: the value is the user's, not the data's; undetermined: none
            requested = hold.get(j) == HELD_REASON
            status = HELD if requested else UNDETERMINED
            value = p.start if requested else None
            reason = hold[j] if j in hold else relative[j]
            estimates.append(
                Estimate(p.name, p.unit, p.start, value, None, None, status, reason, p.nuisance)
            )
            continue
        i = free.index(j)
        se = math.sqrt(max(float(cov[i, i]), 0.0))
        half = t95 * se
        poor = half > p.scale
        reason = f'the 95 % half-width exceeds the scale {p.scale:.3g}' if poor else ''
        ci = (float(x[j] - half), float(x[j] + half))
        estimates.append(
            Estimate(
                p.name,
                p.unit,
                p.start,
                float(x[j]),
                se,
                ci,
                POORLY_DETERMINED if poor else DETERMINED,
                reason,
                p.nuisance,
            )
        )
    shown = [i for i, j in enumerate(free) if j not in relative]
    se_free = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide='ignore', invalid='ignore'):
        corr = cov / np.outer(se_free, se_free)
    corr = np.where(np.isfinite(corr), corr, 0.0)[np.ix_(shown, shown)]
    return FitResult(
        tuple(estimates),
        x.copy(),
        tuple(params[free[i]].name for i in shown),
        corr,
        math.sqrt(s2),
        m,
        nfev,
        str(res.message) if res is not None else 'every parameter undetermined',
        bool(res.success) if res is not None else False,
        tuple(params[j].name for j in sorted(hold)),
    )
