"""
The ``hyst`` command: experiment tools for the hysteresis control stack.

Subcommands: ``sim`` (offline closed loop, no ROS).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import json
import math
from pathlib import Path
import sys
from typing import Any

from adaptive_ctrl.paramspec import ConfigError

METHOD_ALIASES = {'cf': 'command_filter', 'command_filter': 'command_filter', 'dsc': 'dsc'}
METRIC_ROWS = (
    ('rms_e1', 'rms e_1 in window [rad]'),
    ('max_abs_e1', 'max |e_1| in window [rad]'),
    ('iae_e1', 'IAE e_1 whole run [rad s]'),
    ('peak_abs_v', 'peak |v|'),
    ('peak_abs_u', 'peak |u| [N m]'),
    ('theta_hat_max', 'max theta_hat'),
    ('bounded', 'bounded'),
)
METHOD_LABELS = {'command_filter': 'proposed (command filter)',
                 'dsc': 'DSC baseline (reconstruction)'}


def _methods(values: Sequence[str]) -> list[str]:
    out = []
    for v in values:
        for part in v.split(','):
            if part not in METHOD_ALIASES:
                raise ConfigError(f'unknown method {part!r} (cf, dsc)')
            out.append(METHOD_ALIASES[part])
    return out


def format_table(results: Sequence[dict[str, Any]]) -> str:
    """Return a readable metrics table, one column per run."""
    header = ['metric'] + [METHOD_LABELS.get(r['method'], r['method']) for r in results]
    rows = [header]
    for key, label in METRIC_ROWS:
        cells = [label]
        for r in results:
            value = r.get(key)
            if isinstance(value, bool):
                cells.append('yes' if value else 'NO')
            elif isinstance(value, float):
                cells.append(f'{value:.6g}')
            else:
                cells.append('n/a' if value is None else str(value))
        rows.append(cells)
    widths = [max(len(row[i]) for row in rows) for i in range(len(header))]
    lines = ['  '.join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(lines)


def cmd_sim(args: argparse.Namespace) -> int:
    """Run the offline closed loop for each method and print metrics."""
    from hyst_lab.metrics import compute_metrics
    from hyst_lab.params import load_run_config
    from hyst_lab.simulate import simulate

    cfg = load_run_config(args.config)
    t_end = cfg.experiment.t_end_s if args.t_end is None else args.t_end
    if not (math.isfinite(t_end) and t_end > 0.0):
        raise ConfigError(f'--t-end must be a finite positive number of seconds, got {t_end}')
    results = []
    for method in _methods(args.method):
        run_cfg = cfg.with_method(method)
        run = simulate(run_cfg, t_end)
        metrics = compute_metrics(run, run_cfg.experiment.window_s,
                                  run_cfg.experiment.signal_bound, t_end)
        if run.note:
            metrics['note'] = run.note
        results.append(metrics)
    if args.json:
        out: Any = results[0] if len(results) == 1 else results
        print(json.dumps(out, indent=2))
    else:
        print(f'offline closed loop, config {cfg.source}, t_end {t_end} s, window '
              f'{list(cfg.experiment.window_s)} s')
        print(format_table(results))
        for r in results:
            if 'note' in r:
                print(f'{r["method"]}: {r["note"]}')
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``hyst``."""
    parser = argparse.ArgumentParser(
        prog='hyst', description='Adaptive command-filter control of a single-link arm with '
        'backlash-like hysteresis: experiment tools.')
    sub = parser.add_subparsers(dest='command', required=True)
    sim = sub.add_parser('sim', help='offline closed loop (no ROS)')
    sim.add_argument('--config', type=Path, default=None,
                     help='ROS 2 parameter file (default: the packaged config/paper.yaml)')
    sim.add_argument('--method', action='append', default=None,
                     help='cf (proposed), dsc (baseline), or cf,dsc (default: both)')
    sim.add_argument('--t-end', type=float, default=None, help='run length [s]')
    sim.add_argument('--json', action='store_true', help='print JSON instead of a table')
    sim.set_defaults(func=cmd_sim)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``hyst``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, 'method', None) is None and args.command == 'sim':
        args.method = ['cf,dsc']
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f'hyst: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
