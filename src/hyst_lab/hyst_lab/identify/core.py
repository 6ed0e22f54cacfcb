"""
Identification of a plant from bags: the hysteresis fit, the arm fit, and their validation.

:func:`identify` reads the bags, fits the hysteresis (m, gamma, c, u0) to v and u, then the
arm to q and dq driven by the hysteresis model's torque (``arm_input='model'``: the exact
commands through the identified hysteresis, free of the effort's measurement noise, whose
integral would otherwise wander through the simulated q; then both are refined together,
:mod:`hyst_lab.identify.joint_fit`; ``'measured'``: the recorded effort, used as well when the
hysteresis is not determined), and re-simulates the identified model on held-out data: the
last bag if there are several (the others are fitted), else the second half of the one bag
(the first half is fitted). Starting values, the gravity g and the link length l
come from the base configuration, never from the bag; a bag's run record gives only the run's
settings (model, RK4 substeps, the hysteresis input v(0) before the first sample).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hyst_lab.identify.arm_fit import build_model, fit_arm, simulate_arm, split_values
from hyst_lab.identify.data import BagData, check_segment, IdentifyInputError, read_bag, Segment
from hyst_lab.identify.fitting import (
    DETERMINED,
    FitResult,
    HELD,
    POORLY_DETERMINED,
    UNDETERMINED,
)
from hyst_lab.identify.hysteresis_fit import fit_hysteresis, simulate_segments
from hyst_lab.identify.joint_fit import fit_joint
from hyst_lab.identify.names import ARM_INPUTS, ARM_PARAMS, GRAVITY_TERM, HYSTERESIS_NAMES, U0_NAME
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_node_common.paramspec import ConfigError
from hyst_sim.config import MODELS, PlantConfig

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Validation:
    """The identified model re-simulated on held-out samples, against the measured ones."""

    source: str
    time_s: FloatArray
    measured: dict[str, FloatArray]  # 'q', 'dq', 'u'
    simulated: dict[str, FloatArray]
    nrmse: dict[str, float]  # rms(simulated - measured) / std(measured), per signal


@dataclass(frozen=True)
class IdentifyResult:
    """What :func:`identify` found (see :mod:`hyst_lab.identify.result` for the report)."""

    model: str
    fit_sources: tuple[str, ...]
    fit_samples: int
    base_source: str
    hysteresis: FitResult  # (the part of the joint fit, if there is one)
    arm: FitResult
    joint: FitResult | None  # hysteresis and arm together (arm_input 'model')
    arm_input: str
    validation: Validation
    plant: PlantConfig  # the base plant with the identified values (held ones at the start)
    notes: tuple[str, ...]

    @property
    def gravity_term_n_m(self) -> float:
        """Return the identified m_1 g l [N m] (the start value if undetermined)."""
        return self.arm.value(GRAVITY_TERM)

    def controller_values(self) -> dict[str, Any]:
        """Return the /controller values the method needs from the plant: gamma and g_i."""
        gains = self.plant.build_model().control_gains
        return {
            'hysteresis_gamma': self.plant.hysteresis_gamma,
            'control_gains_g': [float(g) for g in gains],
        }

    def all_determined(self, names: Sequence[str]) -> bool:
        """Whether every parameter of ``names`` was determined by the data."""
        fits = (self.hysteresis, self.arm)
        found = [e for f in fits for e in f.estimates if e.name in names]
        return len(found) == len(names) and all(
            e.status in (DETERMINED, POORLY_DETERMINED) for e in found
        )


def nrmse(simulated: FloatArray, measured: FloatArray) -> float:
    """Return rms(simulated - measured) / std(measured) (inf for a constant measurement)."""
    err = float(np.sqrt(np.mean((simulated - measured) ** 2)))
    spread = float(np.std(measured))
    return err / spread if spread > 0.0 else float('inf')


def _order(model: str) -> int:
    return 3 if model == 'arm_with_motor' else 2


def _identified_plant(
    base: PlantConfig, model: str, hyst: FitResult, arm: FitResult, v_before: float
) -> tuple[PlantConfig, list[str]]:
    """Return the base plant with the fitted values, and notes on what was chosen."""
    notes = []
    values: dict[str, Any] = {'model': model}
    for name in HYSTERESIS_NAMES:
        values[name] = hyst.value(name)
    if hyst.get(U0_NAME).status in (DETERMINED, POORLY_DETERMINED):
        values[U0_NAME] = hyst.value(U0_NAME)
        values['hysteresis_v0'] = v_before
    arm_values, _ = split_values(model, arm.x, 0)
    g, length = base.gravity_m_s2, base.link_length_m
    for name, value in arm_values.items():
        if name == GRAVITY_TERM:
            values['link_mass_kg'] = value / (g * length)
        else:
            values[name] = value
    notes.append(
        f'link_mass_kg = (m_1 g l) / (g l) with g = {g:g} m/s^2 and l = {length:g} m of the '
        'base configuration: the data determine only the product m_1 g l'
    )
    init = list(base.initial_state)
    n = _order(model)
    if len(init) != n:
        init = (init + [0.0] * n)[:n]
        notes.append(f'initial_state {list(base.initial_state)} of the base made {init}')
    values['initial_state'] = init
    params = {**base.to_params(), **values}
    return PlantConfig.from_params(params), notes


def _validate(
    model: str,
    plant: PlantConfig,
    seg: Segment,
    arm_input: str,
    substeps: int,
) -> Validation:
    """Re-simulate ``plant`` on ``seg``, its initial conditions alone fitted."""
    hyst = fit_hysteresis([seg], plant, held=HYSTERESIS_NAMES)
    u_sim = simulate_segments(hyst.x, [seg])[0]
    u_in = u_sim if arm_input == 'model' else seg.u
    names = [name for name, _ in ARM_PARAMS[model]]
    arm = fit_arm(model, [seg], [u_in], plant, substeps, held=names)
    values, inits = split_values(model, arm.x, 1)
    states = simulate_arm(
        build_model(model, values, plant), inits[0], u_in, seg.time_s, seg.dt_s, substeps
    )
    measured = {'q': seg.q, 'dq': seg.dq, 'u': seg.u}
    simulated = {'q': states[:, 0], 'dq': states[:, 1], 'u': u_sim}
    return Validation(
        seg.source,
        seg.time_s,
        measured,
        simulated,
        {k: nrmse(simulated[k], measured[k]) for k in measured},
    )


def kept_and_relative(fits: Sequence[FitResult]) -> tuple[list[str], list[str]]:
    """
    Return the plant parameters the data did not determine: (kept, relative).

    ``kept``: held at their starting values (on request or undetermined); ``relative``:
    undetermined but fitted relative to a held one (a combination is determined).
    """
    kept: list[str] = []
    relative: list[str] = []
    for f in fits:
        for e in f.estimates:
            if not e.nuisance and e.status in (UNDETERMINED, HELD):
                (kept if e.name in f.held else relative).append(e.name)
    return kept, relative


def _undetermined_notes(*fits: FitResult) -> list[str]:
    """Return a note per undetermined plant parameter held, one per group that follows it."""
    notes = []
    follows: dict[str, list[str]] = {}
    for f in fits:
        for e in f.estimates:
            if e.nuisance or e.status != UNDETERMINED:
                continue
            if e.name in f.held:
                notes.append(
                    f'{e.name} not determined by the data ({e.reason}): kept at its starting '
                    f'value {e.start:g}'
                )
            else:
                leader = e.reason.rsplit('follows the held ', 1)[-1]
                follows.setdefault(leader, []).append(e.name)
    for leader, names in follows.items():
        notes.append(
            ', '.join(names)
            + f' not determined by the data (only their combination with {leader} is): '
            f'written as fitted with {leader} at its starting value, valid only together'
        )
    return notes


def _held_names(model: str, held: Sequence[str]) -> tuple[str, ...]:
    """Check the names of ``--fix``; return them."""
    known = [*HYSTERESIS_NAMES, U0_NAME, *(name for name, _ in ARM_PARAMS[model])]
    for name in held:
        if name not in known:
            raise IdentifyInputError(
                f'cannot hold {name!r}: not a parameter of the {model} fit (known: '
                + ', '.join(known)
                + ')'
            )
    return tuple(held)


def identify_data(
    bags: Sequence[BagData],
    base: RunConfig,
    model: str | None = None,
    held: Sequence[str] = (),
    arm_input: str = 'model',
) -> IdentifyResult:
    """
    Identify the plant from bags already read (see the module docstring).

    :raises IdentifyInputError: too few samples in a part, an unknown model or held name.
    """
    if not bags:
        raise IdentifyInputError('no bag given')
    record = bags[0].config
    model = model or (record.plant.model if record is not None else base.plant.model)
    if model not in MODELS:
        raise IdentifyInputError(f'unknown model {model!r} (known: {", ".join(MODELS)})')
    if arm_input not in ARM_INPUTS:
        raise IdentifyInputError(f'unknown arm input {arm_input!r} (known: model, measured)')
    if not base.plant.gravity_m_s2 * base.plant.link_length_m > 0.0:
        raise ConfigError(
            f'{base.source}: /plant.gravity_m_s2 * /plant.link_length_m must be > 0 to give '
            'the link mass from the gravity term'
        )
    held = _held_names(model, held)
    substeps = record.plant.physics_substeps if record is not None else base.plant.physics_substeps
    if len(bags) > 1:
        fit_segments = [b.segment for b in bags[:-1]]
        held_out = bags[-1].segment
    else:
        first, held_out = bags[0].segment.halves()
        fit_segments = [first]
    for seg in (*fit_segments, held_out):
        check_segment(seg, signal_bound=base.experiment.signal_bound)
    notes = []
    hyst = fit_hysteresis(fit_segments, base.plant, held=held)
    use = arm_input
    if use == 'model' and not all(
        hyst.get(n).status in (DETERMINED, POORLY_DETERMINED) for n in HYSTERESIS_NAMES
    ):
        use = 'measured'
        notes.append('the hysteresis is not determined: the arm is driven by the measured effort')
    inputs = (
        simulate_segments(hyst.x, fit_segments) if use == 'model' else [s.u for s in fit_segments]
    )
    arm = fit_arm(model, fit_segments, inputs, base.plant, substeps, held=held)
    joint = None
    if use == 'model':
        joint = fit_joint(model, fit_segments, base.plant, substeps, hyst, arm, held=held)
        hyst = joint.subset([e.name for e in hyst.estimates])
        arm = joint.subset([e.name for e in arm.estimates])
    plant, more = _identified_plant(base.plant, model, hyst, arm, fit_segments[0].v_before)
    notes.extend(more)
    notes.extend(_undetermined_notes(hyst, arm))
    validation = _validate(model, plant, held_out, use, substeps)
    return IdentifyResult(
        model,
        tuple(s.source for s in fit_segments),
        sum(s.samples for s in fit_segments),
        base.source,
        hyst,
        arm,
        joint,
        use,
        validation,
        plant,
        tuple(notes),
    )


def identify(
    paths: Sequence[Path],
    model: str | None = None,
    base_file: Path | None = None,
    held: Sequence[str] = (),
    arm_input: str = 'model',
    namespace: str | None = None,
    joint: str | None = None,
) -> IdentifyResult:
    """
    Identify the plant recorded in the bags ``paths`` (see the module docstring).

    :raises IdentifyInputError: bad input, naming the bag and what is missing.
    :raises BagError: a bag that cannot be read.
    :raises ConfigError: a base configuration that does not load.
    """
    resolved = [Path(p).resolve() for p in paths]
    for i, path in enumerate(resolved):
        if path in resolved[:i]:  # the last bag is held out: it would validate on itself
            raise IdentifyInputError(
                f'{paths[i]}: given twice (first as {paths[resolved.index(path)]}); each bag is '
                'fitted on or held out once'
            )
    base = load_run_config(base_file)
    bags = [read_bag(Path(p), joint=joint, namespace=namespace) for p in paths]
    return identify_data(bags, base, model=model, held=held, arm_input=arm_input)
