"""The report of an identification: JSON-ready values and the human text."""

from __future__ import annotations

from typing import Any

import numpy as np

from hyst_lab.identify.core import IdentifyResult
from hyst_lab.identify.fitting import Estimate, FitResult

# Correlations at least this strong are named in the text report.
STRONG_CORRELATION = 0.9


def fit_dict(fit: FitResult) -> dict[str, Any]:
    """Return a fit as JSON-ready values."""
    return {
        'estimates': [e.as_dict() for e in fit.estimates],
        'correlation': {
            'names': list(fit.correlation_names),
            'matrix': np.round(fit.correlation, 6).tolist(),
        },
        'residual_rms': fit.residual_rms,
        'residuals': fit.samples,
        'nfev': fit.nfev,
        'solver': fit.message,
        'success': fit.success,
    }


def result_dict(result: IdentifyResult) -> dict[str, Any]:
    """Return the identification as JSON-ready values (``hyst identify --json``)."""
    val = result.validation
    return {
        'model': result.model,
        'fit_bags': list(result.fit_sources),
        'fit_samples': result.fit_samples,
        'base_config': result.base_source,
        'hysteresis': fit_dict(result.hysteresis),
        'arm': fit_dict(result.arm),
        'joint': fit_dict(result.joint) if result.joint is not None else None,
        'arm_input': result.arm_input,
        'validation': {
            'bag': val.source,
            'samples': int(val.time_s.shape[0]),
            'nrmse_q': val.nrmse['q'],
            'nrmse_dq': val.nrmse['dq'],
            'nrmse_u': val.nrmse['u'],
        },
        'plant': plant_values(result),
        'controller': result.controller_values(),
        'notes': list(result.notes),
    }


def plant_values(result: IdentifyResult) -> dict[str, Any]:
    """Return the /plant values that describe the identified plant (what ``--out`` writes)."""
    params = result.plant.to_params()
    names = [
        'model',
        'inertia_kg_m2',
        'link_mass_kg',
        'link_length_m',
        'gravity_m_s2',
        'disturbance_amplitude',
        'disturbance_frequency_rad_s',
        'hysteresis_m',
        'hysteresis_gamma',
        'hysteresis_c',
        'hysteresis_u0',
        'hysteresis_v0',
        'initial_state',
    ]
    if result.model == 'arm_with_motor':
        names[5:5] = ['motor_inductance_h', 'motor_resistance_ohm', 'motor_back_emf_n_m_s']
    return {name: params[name] for name in names}


def _num(x: float | None) -> str:
    return '-' if x is None else f'{x:.6g}'


def _estimate_row(e: Estimate) -> list[str]:
    ci = '-' if e.ci95 is None else f'[{e.ci95[0]:.6g}, {e.ci95[1]:.6g}]'
    rel = '-'
    if e.value is not None and e.std_error is not None and e.value != 0.0:
        rel = f'{100.0 * e.std_error / abs(e.value):.2g} %'
    status = e.status if not e.reason else f'{e.status}: {e.reason}'
    return [e.name, _num(e.value), _num(e.std_error), rel, ci, e.unit, _num(e.start), status]


def _table(rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    out = []
    for n, row in enumerate(rows):
        cells = [c.ljust(w) for c, w in zip(row, widths)] + [row[-1]]
        out.append('  ' + '  '.join(cells).rstrip())
        if n == 0:
            out.append('  ' + '  '.join('-' * w for w in widths) + '  ' + '-' * len(row[-1]))
    return out


def correlation_text(fit: FitResult) -> str:
    """Return the line naming the strong correlations of ``fit``."""
    names = fit.correlation_names
    strong = [
        f'{names[i]} ~ {names[j]}: {fit.correlation[i, j]:+.3f}'
        for i in range(len(names))
        for j in range(i + 1, len(names))
        if abs(fit.correlation[i, j]) >= STRONG_CORRELATION
    ]
    return f'  correlation |r| >= {STRONG_CORRELATION}: ' + ('; '.join(strong) or 'none')


def solver_text(fit: FitResult) -> str:
    """Return the line of the solver's facts of ``fit``."""
    return (
        f'  {fit.samples} residuals, weighted rms {fit.residual_rms:.4g} (1: the noise '
        f'estimates held), {fit.nfev} evaluations: {fit.message}'
    )


def fit_text(title: str, fit: FitResult, facts: bool = True) -> list[str]:
    """Return the lines of one fit: estimates and (``facts``) correlations and the solver."""
    head = ['parameter', 'value', 'std error', 'rel', '95 % interval', 'unit', 'start', 'status']
    lines = [title]
    lines += _table([head] + [_estimate_row(e) for e in fit.estimates])
    if facts:
        lines += [correlation_text(fit), solver_text(fit)]
    return lines


def result_text(result: IdentifyResult) -> str:
    """Return the human report of ``hyst identify``."""
    val = result.validation
    lines = [
        f'hyst identify: model {result.model}, fitted on {result.fit_samples} samples of '
        + ', '.join(result.fit_sources),
        f'  starting values and bounds: {result.base_source} and the /plant parameter schema',
        '',
    ]
    joint = result.joint
    lines += fit_text('hysteresis (2.2): u from v', result.hysteresis, joint is None)
    lines.append('')
    drive = 'the hysteresis model' if result.arm_input == 'model' else 'the measured effort'
    lines += fit_text(f'arm: q, dq from u ({drive})', result.arm, joint is None)
    if joint is not None:
        lines += ['', 'hysteresis and arm fitted together (u, q, dq):']
        lines += [correlation_text(joint), solver_text(joint)]
    lines.append('')
    lines.append(f'validation on {val.source} ({val.time_s.shape[0]} samples):')
    lines.append(
        '  NRMSE (rms error / std of the measured signal): '
        + ', '.join(f'{k} {v:.4g}' for k, v in val.nrmse.items())
    )
    for note in result.notes:
        lines.append(f'note: {note}')
    return '\n'.join(lines)
