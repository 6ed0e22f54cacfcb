"""
``hyst sweep``: many offline runs over a parameter grid or random plant draws.

Prints the summary (Pareto front or robustness table) and writes ``sweep.csv``,
``pareto.png`` and ``summary.txt`` (:func:`hyst_lab.studies.sweep.run_sweep`). Exit code 0,
or 2 for a bad parameter, axis or file (one ``hyst: error:`` line naming it).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

from hyst_lab.cli import options
from hyst_node_common.out_paths import check_new_folder
from hyst_node_common.paramspec import ConfigError

# The output folder without --out: sweeps/sweep-YYYYmmdd-HHMMSS.
OUT_DEFAULT = 'sweeps/sweep'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``hyst sweep``."""
    options.add_config(parser)
    mode = parser.add_mutually_exclusive_group(required=True)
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
    parser.add_argument('--seed', type=int, default=0, help='with --samples: the random seed')
    parser.add_argument(
        '--spread',
        type=float,
        default=0.2,
        help='with --samples: each value uniform in x0 (1 +- spread) (default 0.2)',
    )
    parser.add_argument(
        '--vary',
        default=None,
        metavar='NAMES',
        help='with --samples: the parameters drawn, comma-separated (default: '
        'hysteresis_m, hysteresis_gamma, hysteresis_c, inertia_kg_m2, '
        'disturbance_amplitude)',
    )
    parser.add_argument(
        '--peak-torque-limit',
        type=float,
        default=None,
        metavar='N_M',
        help='with --samples: also count the runs whose peak |u| stays within this',
    )
    options.add_t_end(parser)
    options.add_out_dir(parser, OUT_DEFAULT)
    options.add_batch_engine(parser)


def run(args: argparse.Namespace) -> int:
    """Run a sweep; print its summary (Pareto front or robustness table); write CSV and PNG."""
    from hyst_lab.analysis.study_figures import plot_pareto
    from hyst_lab.offline.params import load_run_config
    from hyst_lab.studies.points import (
        build_configs,
        DEFAULT_SAMPLE_PARAMS,
        grid_points,
        parse_grid,
        sample_points,
    )
    from hyst_lab.studies.sweep import run_sweep

    t_end = options.check_t_end(args.t_end)
    if args.chunk_size is not None and args.chunk_size < 1:
        raise ConfigError(f'--chunk-size must be at least 1, got {args.chunk_size}')
    base = load_run_config(args.config)
    base = dataclasses.replace(base, source=options.display_path(base.source))
    limit = args.peak_torque_limit
    if limit is not None and not (math.isfinite(limit) and limit > 0.0):
        raise ConfigError(f'--peak-torque-limit must be positive, got {limit}')
    if args.grid is not None:
        if args.vary is not None or limit is not None:
            raise ConfigError('--vary and --peak-torque-limit go with --samples')
        axes = parse_grid(args.grid)
        points = grid_points(axes)
        kind = 'grid'
        shape = ' x '.join(f'{a.param.column} ({len(a.values)})' for a in axes)
        what = f'grid {shape}'
    else:
        names = (
            DEFAULT_SAMPLE_PARAMS
            if args.vary is None
            else tuple(n.strip() for n in args.vary.split(',') if n.strip())
        )
        points = sample_points(base, args.samples, args.seed, args.spread, names)
        kind = 'samples'
        what = (
            f'{args.samples} random plant draws, +-{100 * args.spread:g} % around the '
            f'configuration (seed {args.seed}): ' + ', '.join(names)
        )
    out_dir = check_new_folder(options.out_dir(args.out, OUT_DEFAULT), 'output folder')
    configs = build_configs(base, points)  # every run is valid before any starts
    description = (
        f'{options.command_line("sweep", args)}\n{what}; config {base.source}, '
        f'method {base.controller.method}'
    )
    print(f'hyst sweep: {len(points)} runs, output {out_dir}', file=sys.stderr)
    result = run_sweep(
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
        plot=plot_pareto,
    )
    print(result.summary)
    return 0


COMMAND = options.Command(
    'sweep',
    'many offline runs over a parameter grid or random plant draws: CSV, '
    'Pareto plot (rms e_1 vs peak |u|), robustness table',
    add_arguments,
    run,
    description='Runs the offline closed loop for every point of a grid (--grid) or for '
    'random plant draws around the configuration (--samples), with the compiled batch '
    'engine on all cores or on a Dask cluster (--scheduler).',
)
