"""
PNG figures reproducing Figures 2-7 of the paper from closed-loop runs, and a sweep's Pareto plot.

``write_figures(runs, out_dir)`` writes one PNG per paper figure (names in ``FIGURE_FILES``);
the proposed method is the ``command_filter`` run, the existing method [20] is the ``dsc`` run
(a reconstruction, labelled so). A missing run leaves its curves out and the figure says so;
a figure that needs only the missing run shows a notice instead of curves. Figure 3 has a
second panel and Figure 7 insets zoomed on the steady-state window (``window_s``), where the
small difference between the methods and the backlash in u are visible.
``plot_pareto`` draws rms e_1 against peak |u| of the runs of a ``hyst sweep``.

matplotlib is imported inside the functions and only ``matplotlib.figure.Figure`` is used
(no pyplot): rendering goes through the Agg canvas whatever the session's backend, no global
figure state is kept, and the same runs give the same PNG bytes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, TYPE_CHECKING

import numpy as np

from adaptive_ctrl.methods import BASELINE, BY_NAME, PAPER_METHODS, PROPOSED
from hyst_lab.offline.metrics import FloatArray, RunData

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

# The methods of the paper's figures (PROPOSED, BASELINE) and, outside them, the methods whose
# run gets its run overview instead; labels, colours and line styles: adaptive_ctrl.methods.
METHODS = PAPER_METHODS
OVERVIEW_METHODS = tuple(m.name for m in BY_NAME.values() if not m.in_paper)

METHOD_LABELS = {m.name: m.label for m in BY_NAME.values()}
SHORT_LABELS = {m.name: m.short_label for m in BY_NAME.values()}
COLORS = {m.name: m.color for m in BY_NAME.values()}
STYLES = {m.name: m.line_style for m in BY_NAME.values() if m.line_style is not None}

LegendLoc = Literal['best', 'upper right', 'upper center', 'lower right', 'lower left']

FIGSIZE = (8.0, 4.5)
FIGSIZE_TWO_PANELS = (8.0, 6.5)
DPI = 120

# File name -> (paper figure number, one-line caption). The report uses the same captions.
FIGURE_FILES: dict[str, tuple[int, str]] = {
    'fig2_tracking.png': (
        2,
        'Tracking performance: reference zeta_d and output y of the proposed method and of '
        'the DSC baseline [20] (reconstruction).',
    ),
    'fig3_tracking_error.png': (
        3,
        'Tracking error e_1 of both methods; lower panel: the steady-state metric window.',
    ),
    'fig4_zeta2.png': (
        4,
        'The state variable zeta_2 of both methods, with dzeta_d/dt for reference.',
    ),
    'fig5_theta_hat.png': (5, 'Response of the adaptive law theta_hat of the proposed method.'),
    'fig6_theta_hat_dsc.png': (
        6,
        'Response of the adaptive laws theta_hat_1 and theta_hat_2 of the DSC baseline [20] '
        '(reconstruction).',
    ),
    'fig7_v_u.png': (
        7,
        'Control signal v and hysteresis output u (upper: proposed, lower: DSC baseline).',
    ),
}

# PNG metadata: no matplotlib version string, so equal figures give equal bytes across versions.
_PNG_METADATA: dict[str, str | None] = {'Software': None}


def figure_caption(path: Path | str) -> tuple[int | None, str]:
    """Return (paper figure number, caption) of a figure file written by this module."""
    name = Path(path).name
    if name in FIGURE_FILES:
        return FIGURE_FILES[name]
    return None, Path(path).stem.replace('_', ' ')


def write_figures(
    runs: Mapping[str, RunData], out_dir: Path, *, window_s: tuple[float, float] | None = None
) -> list[Path]:
    """
    Write the PNGs of Figures 2-7 into ``out_dir`` and return their paths (figure order).

    :param runs: runs by method; each run is placed by its own ``method``
        ('command_filter' = proposed, 'dsc' = baseline), at most one of each. A run of a
        method the paper does not have (:data:`OVERVIEW_METHODS`: pid) gets its run overview
        ``overview_<method>.png`` instead (after the paper's figures, if there are any).
    :param out_dir: directory for the PNG files (created if missing).
    :param window_s: steady-state window zoomed in Figure 3 (default: the last three quarters
        of the longest run, which is [5, 20] s for the paper's 20 s run).
    :raises ValueError: no run, an unknown method, or two runs of the same method.
    """
    extra: dict[str, RunData] = {}
    for key, run in runs.items():
        if run.method in OVERVIEW_METHODS:
            if run.method in extra:
                raise ValueError(f'run {key!r}: a second {run.method!r} run')
            extra[run.method] = run
    paper = {key: run for key, run in runs.items() if run.method not in OVERVIEW_METHODS}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    overviews = [plot_run_overview(r, out_dir / f'overview_{m}.png') for m, r in extra.items()]
    if extra and not paper:
        return overviews
    by_method = _runs_by_method(paper)
    window = _window(by_method, window_s)
    writers = (
        ('fig2_tracking.png', _fig2_tracking),
        ('fig3_tracking_error.png', lambda r: _fig3_tracking_error(r, window)),
        ('fig4_zeta2.png', _fig4_zeta2),
        ('fig5_theta_hat.png', _fig5_theta_hat),
        ('fig6_theta_hat_dsc.png', _fig6_theta_hat_dsc),
        ('fig7_v_u.png', lambda r: _fig7_v_u(r, window)),
    )
    paths = []
    for name, build in writers:
        path = out_dir / name
        _save(build(by_method), path)
        paths.append(path)
    return paths + overviews


def plot_run_overview(run: RunData, path: Path) -> Path:
    """Write a one-page overview of one run (y, e_1, zeta_2, theta_hat, v and u) to ``path``."""
    fig = _new_figure((8.0, 11.0))
    axes = fig.subplots(5, 1, sharex=True)
    t = run.time_s
    label = METHOD_LABELS.get(run.method, run.method) + _incomplete(run)
    ax = axes[0]
    if 'zeta_d' in run.fields:
        ax.plot(t, run.fields['zeta_d'], 'k:', lw=1.4, label='zeta_d')
    ax.plot(t, _output(run), color=COLORS.get(run.method, 'tab:blue'), lw=1.2, label='y')
    ax.set_ylabel('angle [rad]')
    ax = axes[1]
    ax.plot(t, _e1(run), color='tab:green', lw=1.0, label='e_1')
    ax.set_ylabel('e_1 [rad]')
    ax = axes[2]
    if 'dzeta_d' in run.fields:
        ax.plot(t, run.fields['dzeta_d'], 'k:', lw=1.4, label='dzeta_d/dt')
    ax.plot(t, _zeta2(run), color='tab:purple', lw=1.0, label='zeta_2')
    ax.set_ylabel('zeta_2 [rad/s]')
    ax = axes[3]
    for name in run.theta_columns():
        ax.plot(t, run.fields[name], lw=1.2, label=name)
    ax.set_ylabel('theta_hat [-]')
    ax = axes[4]
    ax.plot(t, run.u, color='tab:orange', lw=1.0, label='u (hysteresis output)')
    ax.plot(t, run.v, color='tab:blue', lw=1.0, label='v (controller command)')
    ax.set_ylabel('v, u [N m]')
    ax.set_xlabel('t [s]')
    _headroom(axes[0], 0.3)
    _finish_axes(axes[0], legend_loc='upper right', ncol=2)
    for ax in axes[1:]:
        _finish_axes(ax)
    fig.suptitle(f'Run overview: {label}')
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _save(fig, path)
    return path


# --- the figures ---------------------------------------------------------------------------


def _fig2_tracking(runs: dict[str, RunData]) -> Figure:
    """Return Figure 2: zeta_d and y of both methods."""
    fig, ax = _reference_figure(runs, ('zeta_d', 'zeta_d'), ('y', _output, 1.2))
    ax.set_ylabel('angle [rad]')
    ax.set_title('Figure 2: tracking performance' + _missing_note(runs))
    _headroom(ax, 0.3)
    _finish_axes(ax, legend_loc='upper center', ncol=3)
    return fig


def _fig3_tracking_error(runs: dict[str, RunData], window: tuple[float, float]) -> Figure:
    """Return Figure 3: e_1 of both methods, whole run and zoomed on the steady-state window."""
    fig = _new_figure(FIGSIZE_TWO_PANELS)
    ax_full, ax_zoom = fig.subplots(2, 1)
    lo, hi = window
    zoom_peak, stats = 0.0, []
    for method, run in _present(runs):
        t, e1 = run.time_s, _e1(run)
        style = {'color': COLORS[method], 'ls': STYLES[method], 'lw': 1.1}
        ax_full.plot(t, e1, label=f'e_1, {METHOD_LABELS[method]}{_incomplete(run)}', **style)
        mask = (t >= lo) & (t <= hi) & np.isfinite(e1)
        if np.any(mask):
            win = e1[mask]
            rms, peak = float(np.sqrt(np.mean(win * win))), float(np.max(np.abs(win)))
            zoom_peak = max(zoom_peak, peak)
            stats.append(f'{SHORT_LABELS[method]} {rms:.4g} rad')
            ax_zoom.plot(t[mask], win, **style)
    ax_full.axvspan(lo, hi, color='0.85', alpha=0.5, lw=0, label='steady-state window')
    ax_full.axhline(0.0, color='0.3', lw=0.6)
    ax_full.set_xlabel('t [s]')
    ax_full.set_ylabel('e_1 [rad]')
    ax_full.set_title('Figure 3: tracking error e_1' + _missing_note(runs))
    _finish_axes(ax_full, legend_loc='upper right')
    ax_zoom.axhline(0.0, color='0.3', lw=0.6)
    ax_zoom.set_xlim(lo, hi)
    if zoom_peak > 0.0:
        ax_zoom.set_ylim(-1.15 * zoom_peak, 1.15 * zoom_peak)
    ax_zoom.set_xlabel('t [s]')
    ax_zoom.set_ylabel('e_1 [rad]')
    zoom_title = f'zoom: steady-state window t in [{lo:g}, {hi:g}] s'
    if stats:
        zoom_title += '; rms e_1: ' + ', '.join(stats)
    ax_zoom.set_title(zoom_title, fontsize=10)
    _finish_axes(ax_zoom)
    return fig


def _fig4_zeta2(runs: dict[str, RunData]) -> Figure:
    """Return Figure 4: zeta_2 of both methods with dzeta_d for reference."""
    fig, ax = _reference_figure(runs, ('dzeta_d', 'dzeta_d/dt'), ('zeta_2', _zeta2, 1.1))
    ax.set_ylabel('zeta_2 [rad/s]')
    ax.set_title('Figure 4: the state variable zeta_2' + _missing_note(runs))
    _finish_axes(ax, legend_loc='lower right')
    return fig


def _fig5_theta_hat(runs: dict[str, RunData]) -> Figure:
    """Return Figure 5: theta_hat of the proposed method."""
    label = METHOD_LABELS[PROPOSED]
    return _theta_figure(
        runs,
        (PROPOSED, BY_NAME[PROPOSED].plain_label),
        ('Figure 5: adaptive law theta_hat, proposed method', 'theta_hat [-]'),
        lambda j, name, run: {
            'color': COLORS[PROPOSED],
            'label': f'{name}, {label}{_incomplete(run)}',
        },
    )


def _fig6_theta_hat_dsc(runs: dict[str, RunData]) -> Figure:
    """Return Figure 6: theta_hat_1 and theta_hat_2 of the DSC baseline."""
    colors = ('tab:red', 'tab:orange', 'tab:brown', 'tab:pink')
    styles = ('-', '--', '-.', ':')

    def style(j: int, name: str, run: RunData) -> dict[str, Any]:
        return {'color': colors[j % 4], 'ls': styles[j % 4], 'label': f'{name}{_incomplete(run)}'}

    title = f'Figure 6: theta_hat_1, theta_hat_2, {METHOD_LABELS[BASELINE]}'
    plain = BY_NAME[BASELINE].plain_label
    return _theta_figure(runs, (BASELINE, plain), (title, 'theta_hat_i [-]'), style)


def _fig7_v_u(runs: dict[str, RunData], window: tuple[float, float]) -> Figure:
    """Return Figure 7: v and u, proposed method (upper) and DSC baseline (lower)."""
    fig = _new_figure(FIGSIZE_TWO_PANELS)
    axes = fig.subplots(2, 1, sharex=True, sharey=True)
    lo, hi = window
    insets = []
    for ax, method in zip(axes, METHODS):
        run = runs.get(method)
        if run is None:
            _notice(ax, f'no {METHOD_LABELS[method]} run given', _t_end(runs))
            ax.set_title(f'{METHOD_LABELS[method]}: run not available', fontsize=10)
        else:
            ax.plot(
                run.time_s,
                run.u,
                color='tab:orange',
                lw=1.0,
                label='u (hysteresis output, torque)',
            )
            ax.plot(run.time_s, run.v, color='tab:blue', lw=1.0, label='v (controller command)')
            ax.set_title(METHOD_LABELS[method] + _incomplete(run), fontsize=10)
            mask = (run.time_s >= lo) & (run.time_s <= hi)
            if np.any(mask):
                inset = ax.inset_axes((0.30, 0.07, 0.69, 0.40))
                inset.plot(run.time_s[mask], run.u[mask], color='tab:orange', lw=0.9)
                inset.plot(run.time_s[mask], run.v[mask], color='tab:blue', lw=0.9)
                inset.set_xlim(lo, hi)
                inset.set_title(f'zoom: t in [{lo:g}, {hi:g}] s', fontsize=8, pad=2)
                inset.tick_params(labelsize=7)
                inset.grid(True, color='0.85', lw=0.6)
                insets.append(inset)
        ax.set_ylabel('v, u [N m]')
        _finish_axes(ax, legend_loc='upper right', ncol=2)
    if len(insets) == 2:
        insets[0].sharey(insets[1])
        ylo = min(i.get_ylim()[0] for i in insets)
        yhi = max(i.get_ylim()[1] for i in insets)
        insets[1].set_ylim(ylo, yhi)
    axes[-1].set_xlabel('t [s]')
    fig.suptitle('Figure 7: trajectory of v and u' + _missing_note(runs))
    return fig


# --- helpers -------------------------------------------------------------------------------


def _reference_figure(
    runs: dict[str, RunData],
    reference: tuple[str, str],
    signal: tuple[str, Callable[[RunData], FloatArray], float],
) -> tuple[Figure, Axes]:
    """
    Return a figure of one signal of every run over t, a reference signal dotted; its axes.

    :param reference: (field of ``RunData.fields`` drawn from the longest run, its name in the
        legend); left out if that run has no such field.
    :param signal: (name in the legend, the signal of a run, line width).
    """
    field, field_name = reference
    name, of_run, width = signal
    fig = _new_figure(FIGSIZE)
    ax = fig.subplots()
    ref = _reference_run(runs)
    if ref is not None and field in ref.fields:
        ax.plot(
            ref.time_s,
            ref.fields[field],
            color='black',
            ls=':',
            lw=1.8,
            label=f'{field_name} (reference)',
            zorder=3,
        )
    for method, run in _present(runs):
        ax.plot(
            run.time_s,
            of_run(run),
            color=COLORS[method],
            ls=STYLES[method],
            lw=width,
            label=f'{name}, {METHOD_LABELS[method]}{_incomplete(run)}',
        )
    ax.set_xlabel('t [s]')
    return fig, ax


def _theta_figure(
    runs: dict[str, RunData],
    method: tuple[str, str],
    text: tuple[str, str],
    style: Callable[[int, str, RunData], dict[str, Any]],
) -> Figure:
    """
    Return a figure of the adaptive parameters of one method's run (a notice without it).

    :param method: (the method, its name in the notice of a missing run).
    :param text: (title, y-axis label).
    :param style: the line style of column j, named name, of the run: plot keywords.
    """
    fig = _new_figure(FIGSIZE)
    ax = fig.subplots()
    title, ylabel = text
    run = runs.get(method[0])
    if run is None:
        _notice(ax, f'no {method[1]} run given', _t_end(runs))
        title += f'\n(run not available: {method[1]})'
    else:
        for j, name in enumerate(run.theta_columns()):
            ax.plot(run.time_s, run.fields[name], lw=1.4, **style(j, name, run))
    ax.set_xlabel('t [s]')
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    _finish_axes(ax, legend_loc='lower right')
    return fig


def _runs_by_method(runs: Mapping[str, RunData]) -> dict[str, RunData]:
    """Return the runs keyed by their method; raise ValueError on bad input."""
    out: dict[str, RunData] = {}
    for key, run in runs.items():
        if run.method not in METHODS:
            raise ValueError(
                f'run {key!r}: unknown method {run.method!r} (known: ' + ', '.join(METHODS) + ')'
            )
        if run.method in out:
            raise ValueError(f'run {key!r}: a second {run.method!r} run')
        out[run.method] = run
    if not out:
        raise ValueError('no run to plot')
    return out


def _t_end(runs: dict[str, RunData]) -> float:
    """Return the end of the longest run, last sample + dt (1 s if no run has samples)."""
    ends = [float(r.time_s[-1]) + r.dt_s for r in runs.values() if r.time_s.size]
    return max(ends) if ends and max(ends) > 0.0 else 1.0


def _window(runs: dict[str, RunData], window_s: tuple[float, float] | None) -> tuple[float, float]:
    """Return the zoom window of Figure 3: ``window_s`` if it holds samples, else a default."""
    t_end = _t_end(runs)
    if window_s is not None:
        lo, hi = float(window_s[0]), float(window_s[1])
        if hi > lo and any(np.any((r.time_s >= lo) & (r.time_s <= hi)) for r in runs.values()):
            return lo, hi
    return 0.25 * t_end, t_end


def _present(runs: dict[str, RunData]) -> list[tuple[str, RunData]]:
    """Return (method, run) of the runs given, proposed first."""
    return [(m, runs[m]) for m in METHODS if m in runs]


def _reference_run(runs: dict[str, RunData]) -> RunData | None:
    """Return the longest run (its reference signals are drawn once)."""
    present = [r for _, r in _present(runs)]
    return max(present, key=lambda r: r.time_s.size) if present else None


def _missing_note(runs: dict[str, RunData]) -> str:
    """Return a title suffix naming the method whose run is missing, if any."""
    missing = [METHOD_LABELS[m] for m in METHODS if m not in runs]
    return '' if not missing else '\n(run not available: ' + ', '.join(missing) + ')'


def _incomplete(run: RunData) -> str:
    """Return a label suffix for a run that stopped early."""
    if run.completed:
        return ''
    end = float(run.time_s[-1]) if run.time_s.size else 0.0
    return f' [stopped early at {end:.3g} s]'


def _output(run: RunData) -> FloatArray:
    """Return y = zeta_1."""
    return run.state[:, 0] if run.state.ndim == 2 and run.state.shape[1] else run.state


def _zeta2(run: RunData) -> FloatArray:
    """Return zeta_2 (NaN if the plant has one state only)."""
    if run.state.ndim == 2 and run.state.shape[1] >= 2:
        return run.state[:, 1]
    return np.full(run.time_s.shape, np.nan)


def _e1(run: RunData) -> FloatArray:
    """Return e_1 (from the controller, else y - zeta_d)."""
    if 'e_1' in run.fields:
        return run.fields['e_1']
    if 'zeta_d' in run.fields:
        return _output(run) - run.fields['zeta_d']
    return np.full(run.time_s.shape, np.nan)


def _new_figure(size: tuple[float, float]) -> Figure:
    """Return a new Agg-rendered figure that no global figure manager holds."""
    from matplotlib.figure import Figure

    return Figure(figsize=size, dpi=DPI, layout='constrained')


def _finish_axes(ax: Axes, *, legend_loc: LegendLoc = 'best', ncol: int = 1) -> None:
    """Add grid and legend (if there is anything to label)."""
    ax.grid(True, color='0.85', lw=0.7)
    ax.margins(x=0.0)
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        ax.legend(loc=legend_loc, fontsize=8.5, ncol=ncol, framealpha=0.9)


def _headroom(ax: Axes, fraction: float) -> None:
    """Extend the y-axis upwards by ``fraction`` of its span (room for a legend)."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + fraction * (hi - lo))


def _notice(ax: Axes, text: str, t_end: float) -> None:
    """Write a centred notice in an otherwise empty axes spanning [0, t_end] s."""
    ax.set_xlim(0.0, t_end)
    ax.text(
        0.5, 0.5, text, transform=ax.transAxes, ha='center', va='center', fontsize=11, color='0.35'
    )


def _save(fig: Figure, path: Path) -> None:
    """Save ``fig`` as PNG through the Agg canvas and release it."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    fig.savefig(path, format='png', dpi=DPI, metadata=_PNG_METADATA)
    fig.clear()


__all__: Sequence[str] = (
    'FIGURE_FILES',
    'figure_caption',
    'plot_run_overview',
    'write_figures',
)
