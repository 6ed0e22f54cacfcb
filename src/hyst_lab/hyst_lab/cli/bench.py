"""``hyst bench``: argument parsing and output of :mod:`hyst_lab.bench`."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from hyst_lab.cli import options
from hyst_node_common.paramspec import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``hyst bench``."""
    from hyst_lab.bench import SECTIONS

    options.add_json(parser)
    parser.add_argument(
        '--only',
        default=','.join(SECTIONS),
        help=f'comma-separated sections (default: all of {",".join(SECTIONS)})',
    )
    parser.add_argument(
        '--rt-duration',
        type=float,
        default=60.0,
        help='seconds of the 1 kHz real-time measurement (default 60)',
    )
    parser.add_argument(
        '--quick',
        action='store_true',
        help='tiny measurements (a smoke test; not the figures to quote)',
    )


def run(args: argparse.Namespace) -> int:
    """Run the benchmark sections and print their figures."""
    from hyst_lab.bench import format_bench, run_bench, SECTIONS
    from hyst_lab.ros.domain_choice import ros_environment

    sections = [s for s in args.only.split(',') if s]
    unknown = [s for s in sections if s not in SECTIONS]
    if unknown or not sections:
        bad = unknown[0] if unknown else ''
        raise ConfigError(
            f'--only {args.only!r}: unknown section {bad!r} (sections: {", ".join(SECTIONS)})'
        )
    if not (math.isfinite(args.rt_duration) and args.rt_duration > 0.0):
        raise ConfigError(
            f'--rt-duration must be a positive number of seconds, got {args.rt_duration}'
        )
    os.environ.update(ros_environment())
    result = run_bench(
        sections,
        quick=args.quick,
        rt_duration_s=args.rt_duration,
        log=lambda text: print(text, file=sys.stderr, flush=True),
    )
    print(json.dumps(result, indent=2) if args.json else format_bench(result))
    return 0


COMMAND = options.Command(
    'bench',
    'measure the speed figures (offline kernel, batch, ping-pong, lockstep, '
    'full run, real time, recorder, live view) in one run on this machine',
    add_arguments,
    run,
)
