"""
The batch subcommands of ``hyst``: ``sweep`` (grids and random plant draws) and ``tune``.

:func:`register` adds both to the ``hyst`` argument parser; each handler returns the exit
code: 0 done, 1 if ``tune`` found no gains within the torque limit (the file is written all
the same), 2 for a bad parameter, axis, bound or file (one ``hyst: error:`` line naming it,
no traceback).
"""

from __future__ import annotations

import argparse
import dataclasses
from datetime import datetime
import math
from pathlib import Path
import shlex
import sys
from typing import Any

from hyst_node_common.paramspec import ConfigError


def register(subparsers: Any) -> None:
    """Add the ``sweep`` and ``tune`` subcommands to ``subparsers`` (of ``add_subparsers``)."""
    sw = subparsers.add_parser(
        'sweep',
        help='many offline runs over a parameter grid or random plant draws: CSV, '
        'Pareto plot (rms e_1 vs peak |u|), robustness table',
        description='Runs the offline closed loop for every point of a grid (--grid) or for '
        'random plant draws around the configuration (--samples), with the compiled batch '
        'engine on all cores or on a Dask cluster (--scheduler).',
    )
    sw.add_argument(
        '--config',
        type=Path,
        default=None,
        help='ROS 2 parameter file (default: the packaged config/paper.yaml)',
    )
    mode = sw.add_mutually_exclusive_group(required=True)
    mode.add_argument(
        '--grid',
        action='append',
        default=None,
        metavar='AXES',
        help='axes NAME=LO:HI:N (linspace; arrays element-wise: '
        'gains_k=[5,5]:[20,20]:4; one element: gains_k_2=5:20:4), NAME=A|B|C '
        'or NAME=VALUE, separated by commas; the runs are their Cartesian '
        'product (repeatable)',
    )
    mode.add_argument(
        '--samples',
        type=int,
        default=None,
        metavar='N',
        help='N random plant draws around the configuration (robustness)',
    )
    sw.add_argument('--seed', type=int, default=0, help='with --samples: the random seed')
    sw.add_argument(
        '--spread',
        type=float,
        default=0.2,
        help='with --samples: each value uniform in x0 (1 +- spread) (default 0.2)',
    )
    sw.add_argument(
        '--vary',
        default=None,
        metavar='NAMES',
        help='with --samples: the parameters drawn, comma-separated (default: '
        'hysteresis_m, hysteresis_gamma, hysteresis_c, inertia_kg_m2, '
        'disturbance_amplitude)',
    )
    sw.add_argument(
        '--peak-torque-limit',
        type=float,
        default=None,
        metavar='N_M',
        help='with --samples: also count the runs whose peak |u| stays within this',
    )
    sw.add_argument('--t-end', type=float, default=None, help='run length [s]')
    sw.add_argument(
        '--out',
        type=Path,
        default=None,
        help='output folder (default: sweeps/sweep-YYYYmmdd-HHMMSS)',
    )
    sw.add_argument(
        '--scheduler',
        default=None,
        metavar='ADDRESS',
        help='run on this Dask distributed scheduler (e.g. tcp://host:8786); '
        'default: here, all cores',
    )
    sw.add_argument(
        '--chunk-size',
        type=int,
        default=None,
        help='runs per batch call (default: from the cores or workers)',
    )
    sw.add_argument('--no-progress', action='store_true', help='no progress bar')
    sw.set_defaults(func=cmd_sweep)

    tu = subparsers.add_parser(
        'tune',
        help='search the controller gains for the lowest rms e_1 under a peak-torque '
        'limit (differential evolution on the batch engine); writes a parameter file',
        description='Differential evolution (scipy, vectorized: one batch call per '
        'generation) over the controller parameters of --bounds; the winner is written as a '
        'ROS 2 parameter file for hyst sim/run --config.',
    )
    tu.add_argument(
        '--config',
        type=Path,
        default=None,
        help='ROS 2 parameter file (default: the packaged config/paper.yaml)',
    )
    tu.add_argument(
        '--peak-torque-limit',
        type=float,
        default=30.0,
        metavar='N_M',
        help='largest allowed peak |u| [N m] (default 30)',
    )
    tu.add_argument(
        '--bounds',
        action='append',
        default=None,
        metavar='BOUNDS',
        help="NAME=LO:HI, comma-separated, e.g. 'gains_k=[2,2]:[40,40]' "
        '(a number for every element of an array; NAME_i for element i alone); '
        '/controller double parameters (default: gains_k=2:40, gains_a=0.1:10, '
        'adaptation_rho=0.05:5, adaptation_beta=0.1:20)',
    )
    tu.add_argument('--maxiter', type=int, default=60, help='generations (default 60)')
    tu.add_argument(
        '--popsize', type=int, default=10, help='population = popsize x variables (default 10)'
    )
    tu.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    tu.add_argument(
        '--tol', type=float, default=0.01, help='relative convergence tolerance (default 0.01)'
    )
    tu.add_argument('--t-end', type=float, default=None, help='run length [s]')
    tu.add_argument(
        '--scheduler',
        default=None,
        metavar='ADDRESS',
        help='run the populations on this Dask distributed scheduler',
    )
    tu.add_argument('--out', type=Path, required=True, help='the tuned parameter file (.yaml)')
    tu.add_argument('--no-progress', action='store_true', help='no progress bar')
    tu.set_defaults(func=cmd_tune)


def _command(name: str, args: argparse.Namespace) -> str:
    argv = getattr(args, 'argv_text', None)
    return f'hyst {name} ' + shlex.join(argv) if argv else f'hyst {name}'


def _display(path: Path | str) -> str:
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def _t_end(value: float | None) -> float | None:
    if value is not None and not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f'--t-end must be a finite positive number of seconds, got {value}')
    return value


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run a sweep; print its summary (Pareto front or robustness table); write CSV and PNG."""
    try:
        return _sweep(args)
    except ConfigError as exc:
        print(f'hyst: error: {exc}', file=sys.stderr)
        return 2


def _sweep(args: argparse.Namespace) -> int:
    from hyst_lab.offline.params import load_run_config
    from hyst_lab.studies import sweep

    t_end = _t_end(args.t_end)
    if args.chunk_size is not None and args.chunk_size < 1:
        raise ConfigError(f'--chunk-size must be at least 1, got {args.chunk_size}')
    base = load_run_config(args.config)
    base = dataclasses.replace(base, source=_display(base.source))
    limit = args.peak_torque_limit
    if limit is not None and not (math.isfinite(limit) and limit > 0.0):
        raise ConfigError(f'--peak-torque-limit must be positive, got {limit}')
    if args.grid is not None:
        if args.vary is not None or limit is not None:
            raise ConfigError('--vary and --peak-torque-limit go with --samples')
        axes = sweep.parse_grid(args.grid)
        points = sweep.grid_points(axes)
        kind = 'grid'
        shape = ' x '.join(f'{a.param.column} ({len(a.values)})' for a in axes)
        what = f'grid {shape}'
    else:
        names = (
            sweep.DEFAULT_SAMPLE_PARAMS
            if args.vary is None
            else tuple(n.strip() for n in args.vary.split(',') if n.strip())
        )
        points = sweep.sample_points(base, args.samples, args.seed, args.spread, names)
        kind = 'samples'
        what = (
            f'{args.samples} random plant draws, +-{100 * args.spread:g} % around the '
            f'configuration (seed {args.seed}): ' + ', '.join(names)
        )
    out_dir = args.out or Path('sweeps') / datetime.now().strftime('sweep-%Y%m%d-%H%M%S')
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise ConfigError(f'output folder {out_dir} exists and is not empty')
    configs = sweep.build_configs(base, points)  # every run is valid before any starts
    description = (
        f'{_command("sweep", args)}\n{what}; config {base.source}, method {base.controller.method}'
    )
    print(f'hyst sweep: {len(points)} runs, output {out_dir}', file=sys.stderr)
    result = sweep.run_sweep(
        base,
        points,
        t_end_s=t_end,
        out_dir=out_dir,
        scheduler=args.scheduler,
        chunk_size=args.chunk_size,
        progress=not args.no_progress,
        kind=kind,
        description=description,
        configs=configs,
        peak_torque_limit=limit,
    )
    print(result.summary)
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """Tune the controller gains; print the result; write the parameter file."""
    try:
        return _tune(args)
    except ConfigError as exc:
        print(f'hyst: error: {exc}', file=sys.stderr)
        return 2


def _tune(args: argparse.Namespace) -> int:
    from hyst_lab.offline.params import load_run_config
    from hyst_lab.studies import tune

    t_end = _t_end(args.t_end)
    if args.out.suffix not in ('.yaml', '.yml'):
        raise ConfigError(f'--out {args.out}: expected a .yaml file')
    base = load_run_config(args.config)
    bounds = tune.parse_bounds(args.bounds, base) if args.bounds else None
    print(
        f'hyst tune: config {_display(base.source)}, method {base.controller.method}, '
        f'peak |u| <= {args.peak_torque_limit:g} N m',
        file=sys.stderr,
    )
    result = tune.tune(
        base,
        bounds,
        peak_torque_limit=args.peak_torque_limit,
        maxiter=args.maxiter,
        popsize=args.popsize,
        seed=args.seed,
        t_end_s=t_end,
        scheduler=args.scheduler,
        tol=args.tol,
        progress=not args.no_progress,
    )
    path = tune.write_tuned_file(args.out, result, args.config, _command('tune', args))
    print(tune.format_result(result))
    print(f'parameter file: {_display(path)} (hyst sim --config {_display(path)})')
    return 0 if result.feasible else 1
