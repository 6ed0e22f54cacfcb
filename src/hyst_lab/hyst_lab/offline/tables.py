"""
The input tables that the members of a batch share (:mod:`hyst_lab.offline.fastsim`).

Members with the same disturbance (frequency, period, substeps) share a table of ``sin(w t)``
at the RK4 stage times, members with the same reference and period one of
``(zeta_d, dzeta_d)`` at the control instants: the floats the kernels would compute, so a
member with a table equals its run without one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from adaptive_ctrl.laws.common import reference_key, reference_table, ReferenceParams
from hyst_lab.offline.params import RunConfig
from hyst_sim.models.common import disturbance_table
from hyst_sim.plant import PlantParams

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# The tables of one batch hold at most this many values (256 MB).
TABLE_BUDGET_VALUES = 1 << 25


def disturbance_tables(
    cfgs: Sequence[RunConfig], plants: Sequence[PlantParams], n_steps: IntArray
) -> tuple[FloatArray, IntArray, IntArray]:
    """Return the shared disturbance tables and each member's slice of them (empty: none)."""
    groups: dict[Any, list[int]] = {}
    for r, pp in enumerate(plants):
        freq = getattr(pp.model, 'disturbance_frequency_rad_s', None)
        if freq is None:  # a model without a disturbance
            continue
        key = (float(freq), cfgs[r].plant.control_period_ns, pp.substeps)
        groups.setdefault(key, []).append(r)

    def fill(key: Any, first: int, steps: int, table: FloatArray) -> None:
        disturbance_table(key[0], key[1], key[2], 0, steps, table)

    return _shared_tables(len(cfgs), groups, n_steps, lambda key: 3 * key[2], fill)


def reference_tables(
    cfgs: Sequence[RunConfig], refs: Sequence[ReferenceParams], n_steps: IntArray
) -> tuple[FloatArray, IntArray, IntArray]:
    """Return the shared reference tables and each member's slice of them (empty: none)."""
    groups: dict[Any, list[int]] = {}
    for r, ref in enumerate(refs):
        key = reference_key(ref) + (cfgs[r].plant.control_period_ns,)
        groups.setdefault(key, []).append(r)

    def fill(key: Any, first: int, steps: int, table: FloatArray) -> None:
        reference_table(refs[first], cfgs[first].plant.control_period_ns, 0, steps, table)

    return _shared_tables(len(cfgs), groups, n_steps, lambda key: 2, fill)


def _shared_tables(
    runs: int,
    groups: dict[Any, list[int]],
    n_steps: IntArray,
    per_step: Callable[[Any], int],
    fill: Callable[[Any, int, int, FloatArray], None],
) -> tuple[FloatArray, IntArray, IntArray]:
    """
    Return the tables of the groups (key -> members) and each member's slice of them.

    A group of two or more members gets one table of ``per_step(key)`` values per step of its
    longest member, written by ``fill(key, first member, steps, table)``; the most shared
    first, at most :data:`TABLE_BUDGET_VALUES` values in all. A member without one: empty.
    """
    lo = np.zeros(runs, dtype=np.int64)
    hi = np.zeros(runs, dtype=np.int64)
    parts: list[FloatArray] = []
    used = 0
    for key, members in sorted(groups.items(), key=lambda g: -len(g[1])):
        width = per_step(key)
        longest = int(max(n_steps[r] for r in members))
        size = width * longest
        if len(members) < 2 or used + size > TABLE_BUDGET_VALUES:
            continue
        table = np.empty(size)
        fill(key, members[0], longest, table)
        parts.append(table)
        for r in members:
            lo[r] = used
            hi[r] = used + width * int(n_steps[r])
        used += size
    return (np.concatenate(parts) if parts else np.zeros(0)), lo, hi
