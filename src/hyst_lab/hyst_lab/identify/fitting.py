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

from collections.abc import Callable, Sequence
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
MAX_NFEV = 400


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


def _undetermined(jac: FloatArray, x: FloatArray, params: Sequence[FreeParam]) -> dict[int, str]:
    """Return index -> reason for the free parameters the data do not determine."""
    out: dict[int, str] = {}
    scales = np.array([p.scale for p in params])
    js = jac * scales
    norms = np.linalg.norm(js, axis=0)
    top = float(norms.max()) if norms.size else 0.0
    for j, p in enumerate(params):
        if not norms[j] > RANK_RTOL * top:
            out[j] = 'no effect on the fit (its Jacobian column is zero)'
        elif min(x[j] - p.lower, p.upper - x[j]) <= AT_BOUND_RTOL * p.scale:
            out[j] = 'ends at its bound'
    keep = [j for j in range(len(params)) if j not in out]
    if keep:
        sub = js[:, keep] / norms[keep]
        _, sv, vt = np.linalg.svd(sub, full_matrices=False)
        null = vt[sv < RANK_RTOL * sv[0]]
        if null.size:
            share = np.sum(null**2, axis=0)
            names = [params[keep[i]].name for i in range(len(keep)) if share[i] > NULL_SHARE]
            for i, j in enumerate(keep):
                if share[i] > NULL_SHARE:
                    out[j] = (
                        'rank-deficient Jacobian: only a combination of '
                        + ', '.join(names)
                        + ' is determined'
                    )
    return out


def fit(
    fun: Residuals,
    params: Sequence[FreeParam],
    warm: Sequence[Residuals] = (),
    held: Sequence[str] = (),
    warm_held: Sequence[str] = (),
    x_init: FloatArray | None = None,
) -> FitResult:
    """
    Fit ``params`` to the residual function ``fun`` (of the full parameter vector).

    ``warm``: residual functions solved first, in order, each from the previous solution
    (shorter horizons of an output-error fit, so that a start far from the answer does not
    end in a local minimum); ``warm_held``: names kept at their start values in those (what
    short horizons cannot tell apart). ``held``: names kept at their start values (the user's
    choice, status ``held``). ``x_init``: where the solver starts (default: the start
    values, which are also the values of held and undetermined parameters). See the module
    docstring for the undetermined parameters.
    """
    n = len(params)
    start = np.array([p.start for p in params])
    lo = np.array([p.lower for p in params])
    hi = np.array([p.upper for p in params])
    scale = np.array([p.scale for p in params])
    fixed = {j: HELD_REASON for j, p in enumerate(params) if p.name in held}
    x = start.copy() if x_init is None else np.array(x_init, dtype=np.float64)
    x[list(fixed)] = start[list(fixed)]
    for stage in warm:
        free = [j for j in range(n) if j not in fixed and params[j].name not in warm_held]
        x[free] = _solve(_restricted(stage, x, free), x[free], lo[free], hi[free], scale[free]).x
    held_at: dict[int, str] = dict(fixed)
    nfev = 0
    res = None
    while True:
        free = [j for j in range(n) if j not in held_at]
        if not free:
            res = None
            break
        res = _solve(_restricted(fun, x, free), x[free], lo[free], hi[free], scale[free])
        nfev += int(res.nfev)
        x[free] = res.x
        found = _undetermined(np.asarray(res.jac), x[free], [params[j] for j in free])
        if not found:
            break
        for i, reason in found.items():
            held_at[free[i]] = reason
            x[free[i]] = start[free[i]]
    return _statistics(fun, params, x, held_at, res, nfev)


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
    held: dict[int, str],
    res: Any,
    nfev: int,
) -> FitResult:
    """Return the FitResult of the final solution (see the module docstring)."""
    free = [j for j in range(len(params)) if j not in held]
    r = fun(x)
    m = int(r.size)
    dof = max(m - len(free), 1)
    s2 = float(r @ r) / dof
    cov = np.zeros((len(free), len(free)))
    if res is not None and free:
        jac = np.asarray(res.jac)
        scales = np.array([params[j].scale for j in free])
        u, sv, vt = np.linalg.svd(jac * scales, full_matrices=False)
        inv = (vt.T / sv**2) @ vt  # (J_s^T J_s)^-1, the Jacobian of the scaled parameters
        cov = s2 * inv * np.outer(scales, scales)
    t95 = float(stats.t.ppf(0.5 + CONFIDENCE / 2.0, dof))
    estimates = []
    for j, p in enumerate(params):
        if j in held:
            # held on request: the value is the user's, not the data's; undetermined: none
            value = p.start if held[j] == HELD_REASON else None
            status = HELD if held[j] == HELD_REASON else UNDETERMINED
            estimates.append(
                Estimate(p.name, p.unit, p.start, value, None, None, status, held[j], p.nuisance)
            )
            continue
        i = free.index(j)
        se = math.sqrt(max(float(cov[i, i]), 0.0))
        half = t95 * se
        status = POORLY_DETERMINED if half > p.scale else DETERMINED
        reason = f'the 95 % half-width exceeds the scale {p.scale:.3g}' if half > p.scale else ''
        ci = (float(x[j] - half), float(x[j] + half))
        estimates.append(
            Estimate(p.name, p.unit, p.start, float(x[j]), se, ci, status, reason, p.nuisance)
        )
    se_free = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide='ignore', invalid='ignore'):
        corr = cov / np.outer(se_free, se_free)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    return FitResult(
        tuple(estimates),
        x.copy(),
        tuple(params[j].name for j in free),
        corr,
        math.sqrt(s2),
        m,
        nfev,
        str(res.message) if res is not None else 'every parameter undetermined',
        bool(res.success) if res is not None else False,
    )
