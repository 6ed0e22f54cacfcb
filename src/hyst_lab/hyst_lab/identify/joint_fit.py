"""
The joint fit: hysteresis and arm together, the arm driven by the hysteresis model.

When the arm is driven by the identified hysteresis (its torque from the exact commands), an
error of m, gamma or c moves the simulated q as well: fitted apart, the arm's intervals would
leave that out and be too narrow. The joint fit minimises the weighted errors of u, q and dq
over all parameters at once, from the answers of the two separate fits, so that the
covariance (and the intervals and correlations) covers both and their coupling.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from hyst_lab.identify.arm_fit import arm_params, ArmProblem
from hyst_lab.identify.data import Segment
from hyst_lab.identify.fitting import fit, FitResult
from hyst_lab.identify.hysteresis_fit import hysteresis_params, HysteresisProblem
from hyst_sim.config import PlantConfig

FloatArray = npt.NDArray[np.float64]


def fit_joint(
    model: str,
    segments: Sequence[Segment],
    base: PlantConfig,
    substeps: int,
    hysteresis: FitResult,
    arm: FitResult,
    held: Sequence[str] = (),
) -> FitResult:
    """
    Fit every parameter of both fits to u, q and dq, from the separate fits' answers.

    The start values (what held and undetermined parameters keep) stay the base's; what the
    separate fits held or found undetermined stays so.
    """
    hyst = HysteresisProblem(segments)
    arm_problem = ArmProblem(model, segments, base, substeps)
    inputs = hyst.simulate(hysteresis.x)
    if inputs is None:  # the separate fit ended feasible: cannot happen
        raise ValueError('the hysteresis fit ended with gamma <= c')
    hp = hysteresis_params(segments, base)
    params = [*hp, *arm_params(model, segments, inputs, base)]
    k = len(hp)

    def residuals(x: FloatArray) -> FloatArray:
        sims = hyst.simulate(x[:k])
        r_u = hyst.residuals(x[:k], sims)
        if sims is None:
            return np.concatenate((r_u, np.full(2 * sum(arm_problem.full), r_u[0])))
        return np.concatenate((r_u, arm_problem.residuals(x[k:], sims)))

    x0 = np.concatenate((hysteresis.x, arm.x))
    marks = {**hysteresis.marks(), **arm.marks()}
    return fit(
        residuals, params, held=[*held, *hysteresis.held, *arm.held], x_init=x0, marks=marks
    )
