"""
``hyst compare``: control methods x plant scenarios x seeds, and where each one wins.

Every method runs with its parameter file (default: the paper's gains; ``--config-of
cf=FILE`` for another) unchanged on every scenario (a file of ``config/scenarios/``, its
``/plant`` section over the method's); seed s sets ``noise_seed`` and draws the plant (seed 0:
nominal). Prints the summary per scenario and method (median, p95 with bootstrap 95 %
intervals, worst) or, with ``--json``, the same as JSON; writes ``runs.csv``, ``summary.csv``,
``summary.md``, ``summary.txt``, ``rms_e1.png`` and ``tv_u.png``
(:func:`hyst_lab.studies.compare.run_compare`). Exit code 0, or 2 for a bad method,
scenario, seed count or file (one ``hyst: error:`` line naming it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path
import sys

from adaptive_ctrl.methods import BUILTIN_METHODS
from hyst_lab.cli import options
from hyst_node_common.out_paths import check_new_folder
from hyst_node_common.paramspec import ConfigError

# The output folder without --out: sweeps/compare-YYYYmmdd-HHMMSS.
OUT_DEFAULT = 'sweeps/compare'

# Every built-in method by the name the CLI shows; the first one in examples.
DEFAULT_METHODS = tuple(m.short_name for m in BUILTIN_METHODS)
_EXAMPLE = DEFAULT_METHODS[0]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``hyst compare``."""
    parser.add_argument(
        '--methods',
        default=','.join(DEFAULT_METHODS),
        metavar='NAMES',
        help=f'the control methods, comma-separated (default: {",".join(DEFAULT_METHODS)})',
    )
    parser.add_argument(
        '--scenarios',
        default='all',
        metavar='NAMES',
        help='scenarios of config/scenarios/ by name, or parameter files (.yaml, a /plant '
        'section only), comma-separated; all: every packaged one (default: all)',
    )
    parser.add_argument(
        '--seeds',
        type=int,
        default=20,
        metavar='N',
        help='seeds 0..N-1 per method and scenario: seed s sets noise_seed s and draws the '
        'plant (seed 0: nominal) (default: 20)',
    )
    parser.add_argument(
        '--config-of',
        action='append',
        default=[],
        metavar='METHOD=FILE',
        help=f"a method's parameter file, e.g. {_EXAMPLE}=docs/results/tuned.yaml (default: "
        "the paper's gains, config/paper.yaml); repeatable",
    )
    parser.add_argument(
        '--spread',
        type=float,
        default=0.1,
        help='seeds >= 1: inertia, link mass, hysteresis m, gamma, c each uniform in '
        'x0 (1 +- spread) (default 0.1)',
    )
    parser.add_argument(
        '--peak-torque-limit',
        type=float,
        default=None,
        metavar='N_M',
        help='also count the runs whose peak |u| stays within this',
    )
    options.add_t_end(parser)
    options.add_out_dir(parser, OUT_DEFAULT)
    options.add_json(parser, 'print the summary as JSON instead of a table')
    parser.add_argument(
        '--workers',
        type=int,
        default=None,
        metavar='N',
        help='threads running members of a local batch (default: all cores)',
    )
    options.add_batch_engine(parser)


def config_of(values: list[str]) -> list[tuple[str, Path]]:
    """
    Return the ``(method, file)`` pairs of ``--config-of METHOD=FILE`` values.

    :raises ConfigError: for a value without ``=``, method or file.
    """
    out = []
    for text in values:
        method, sep, file = text.partition('=')
        if not sep or not method.strip() or not file.strip():
            raise ConfigError(
                f'--config-of {text!r}: expected METHOD=FILE, e.g. {_EXAMPLE}=tuned.yaml'
            )
        out.append((method.strip(), Path(file.strip())))
    return out


def run(args: argparse.Namespace) -> int:
    """Run the comparison; print its summary (or JSON); write CSVs, tables and the figure."""
    from hyst_lab.analysis.scenario_figures import plot_scenario_spread
    from hyst_lab.studies.compare import run_compare
    from hyst_lab.studies.compare_setup import (
        check_seeds,
        check_spread,
        method_setups,
        resolve_scenarios,
    )

    t_end = options.check_t_end(args.t_end)
    for name, value in (('--workers', args.workers), ('--chunk-size', args.chunk_size)):
        if value is not None and value < 1:
            raise ConfigError(f'{name} must be at least 1, got {value}')
    check_seeds(args.seeds)
    check_spread(args.spread)
    limit = args.peak_torque_limit
    if limit is not None and not (math.isfinite(limit) and limit > 0.0):
        raise ConfigError(f'--peak-torque-limit must be positive, got {limit}')
    names = [m.strip() for m in args.methods.split(',')]
    if not all(names):
        raise ConfigError(f'--methods {args.methods!r}: empty entry')
    setups = [
        dataclasses.replace(s, source=options.display_path(s.source))
        for s in method_setups(names, config_of(args.config_of))
    ]
    scenarios = [
        dataclasses.replace(s, path=Path(options.display_path(s.path)))
        for s in resolve_scenarios(args.scenarios)
    ]
    out_dir = check_new_folder(options.out_dir(args.out, OUT_DEFAULT), 'output folder')
    n = len(setups) * len(scenarios) * args.seeds
    print(
        f'hyst compare: {len(setups)} methods x {len(scenarios)} scenarios x {args.seeds} '
        f'seeds = {n} runs, output {out_dir}',
        file=sys.stderr,
    )
    result = run_compare(
        setups,
        scenarios,
        args.seeds,
        t_end_s=t_end,
        spread=args.spread,
        out_dir=Path(options.display_path(out_dir)),
        scheduler=args.scheduler,
        chunk_size=args.chunk_size,
        workers=args.workers,
        progress=not args.no_progress,
        description=options.command_line('compare', args),
        peak_torque_limit=args.peak_torque_limit,
        plot=plot_scenario_spread,
    )
    if args.json:
        print(json.dumps(result.as_json(), indent=2))
    else:
        print(result.summary)
    return 0


COMMAND = options.Command(
    'compare',
    'control methods x plant scenarios x seeds: median, p95 and worst of tracking and '
    'effort with bootstrap intervals; CSV, tables, figure',
    add_arguments,
    run,
    description='Runs every method, each with its own parameter file unchanged, on every '
    'plant scenario (config/scenarios/) for N seeds (seed s: noise_seed s and a plant draw '
    'around nominal, seed 0 the nominal plant), with the compiled batch engine on all cores '
    'or on a Dask cluster (--scheduler).',
)
