"""
``hyst tune``: the controller gains of the lowest rms e_1 under a peak-torque limit.

Differential evolution on the batch engine (:func:`hyst_lab.studies.tune.tune`); prints the
result and writes the winner as a parameter file. Exit code 0, 1 if no gains within the
torque limit were found (the file is written all the same), 2 for a bad bound or file.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from adaptive_ctrl.methods import METHODS, word_list
from hyst_lab.cli import options
from hyst_node_common.out_paths import check_output_file
from hyst_node_common.paramspec import ConfigError


def _default_bounds_text() -> str:
    """Return the methods' default bounds for the help, the methods of equal ones together."""
    groups: dict[str, list[str]] = {}
    for m in METHODS:
        groups.setdefault(m.tune_bounds, []).append(m.short_name)
    return 'default ' + '; '.join(
        f'for {word_list(names, "and")}: {bounds.replace(",", ", ")}'
        for bounds, names in groups.items()
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``hyst tune``."""
    options.add_config(parser)
    parser.add_argument(
        '--peak-torque-limit',
        type=float,
        default=30.0,
        metavar='N_M',
        help='largest allowed peak |u| [N m] (default 30)',
    )
    parser.add_argument(
        '--bounds',
        action='append',
        default=None,
        metavar='BOUNDS',
        help="NAME=LO:HI, comma-separated, e.g. 'gains_k=[2,2]:[40,40]' "
        '(a number for every element of an array; NAME_i for element i alone); '
        f'/controller double parameters ({_default_bounds_text()})',
    )
    parser.add_argument('--maxiter', type=int, default=60, help='generations (default 60)')
    parser.add_argument(
        '--popsize', type=int, default=10, help='population = popsize x variables (default 10)'
    )
    parser.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    parser.add_argument(
        '--tol', type=float, default=0.01, help='relative convergence tolerance (default 0.01)'
    )
    options.add_t_end(parser)
    parser.add_argument(
        '--scheduler',
        default=None,
        metavar='ADDRESS',
        help='run the populations on this Dask distributed scheduler',
    )
    parser.add_argument('--out', type=Path, required=True, help='the tuned parameter file (.yaml)')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')


def run(args: argparse.Namespace) -> int:
    """Tune the controller gains; print the result; write the parameter file."""
    from hyst_lab.offline.params import load_run_config
    from hyst_lab.studies.points import parse_bounds
    from hyst_lab.studies.tune import format_result, tune, write_tuned_file

    t_end = options.check_t_end(args.t_end)
    if args.out.suffix not in ('.yaml', '.yml'):
        raise ConfigError(f'--out {args.out}: expected a .yaml file')
    check_output_file(args.out, '--out')
    base = load_run_config(args.config)
    bounds = parse_bounds(args.bounds, base) if args.bounds else None
    print(
        f'hyst tune: config {options.display_path(base.source)}, method {base.controller.method}, '
        f'peak |u| <= {args.peak_torque_limit:g} N m',
        file=sys.stderr,
    )
    result = tune(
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
    path = write_tuned_file(args.out, result, args.config, options.command_line('tune', args))
    print(format_result(result))
    shown = options.display_path(path)
    print(f'parameter file: {shown} (hyst sim --config {shown})')
    return 0 if result.feasible else 1


COMMAND = options.Command(
    'tune',
    'search the controller gains for the lowest rms e_1 under a peak-torque '
    'limit (differential evolution on the batch engine); writes a parameter file',
    add_arguments,
    run,
    description='Differential evolution (scipy, vectorized: one batch call per '
    'generation) over the controller parameters of --bounds; the winner is written as a '
    'ROS 2 parameter file for hyst sim/run --config.',
)
