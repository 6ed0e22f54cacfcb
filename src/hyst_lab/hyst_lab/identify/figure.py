"""
The validation figure of an identification: measured against simulated q, dq and u.

matplotlib's ``Figure`` is used through the Agg canvas (no pyplot, no global state), as in
:mod:`hyst_lab.analysis.figures`.
"""

from __future__ import annotations

from pathlib import Path

from hyst_lab.identify.core import IdentifyResult

FIGSIZE = (8.0, 7.5)
DPI = 120
_PNG_METADATA: dict[str, str | None] = {'Software': None}
_PANELS = (('q', 'q [rad]'), ('dq', 'dq/dt [rad/s]'), ('u', 'u [N m]'))


def plot_validation(result: IdentifyResult, path: Path) -> Path:
    """Write the validation figure of ``result`` to ``path`` (PNG); return the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    val = result.validation
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout='constrained')
    axes = fig.subplots(len(_PANELS), 1, sharex=True)
    for ax, (key, label) in zip(axes, _PANELS):
        ax.plot(val.time_s, val.measured[key], color='0.55', lw=1.6, label='measured')
        ax.plot(
            val.time_s,
            val.simulated[key],
            color='tab:blue',
            lw=1.0,
            ls='--',
            label=f'identified model (NRMSE {val.nrmse[key]:.3g})',
        )
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize='small')
    axes[-1].set_xlabel('t [s] (from the start of the bag)')
    fig.suptitle(f'hyst identify, {result.model}: validation on\n{val.source}', fontsize='medium')
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, format='png', dpi=DPI, metadata=_PNG_METADATA)
    fig.clear()
    return path
