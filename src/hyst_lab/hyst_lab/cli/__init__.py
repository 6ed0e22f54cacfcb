"""
The ``hyst`` command: experiment tools for the hysteresis control stack.

Each subcommand is a module of this package with its arguments and its run, a
:class:`~hyst_lab.cli.options.Command` named ``COMMAND``; :data:`COMMANDS` lists them in the
order ``hyst --help`` shows. A new command is one module and one line of :data:`COMMANDS`.
Options that several commands take (``--config``, ``--method``, ``--t-end``, ``--json``) and
their checks are in :mod:`hyst_lab.cli.options`.

:func:`main` (the ``hyst`` console script, ``python -m hyst_lab.cli``) runs one: a bad
configuration, parameter or bag (``ConfigError``, ``BagError``) is one ``hyst: error:`` line
and exit code 2, an interrupt exit code 130; otherwise the command's own exit code.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import os
import sys

from hyst_lab.cli import (
    analyze,
    bag,
    bench,
    compare,
    dds_profile,
    identify,
    params,
    replay,
    run,
    sim,
    sweep,
    tune,
)
from hyst_lab.cli.options import Command
from hyst_node_common.paramspec import ConfigError

COMMANDS: tuple[Command, ...] = (
    sim.COMMAND,
    run.COMMAND,
    analyze.COMMAND,
    replay.COMMAND,
    bag.COMMAND,
    dds_profile.COMMAND,
    params.COMMAND,
    sweep.COMMAND,
    compare.COMMAND,
    tune.COMMAND,
    identify.COMMAND,
    bench.COMMAND,
)


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``hyst``: one subparser per entry of :data:`COMMANDS`."""
    parser = argparse.ArgumentParser(
        prog='hyst',
        description='Adaptive command-filter control of a single-link arm with '
        'backlash-like hysteresis: experiment tools.',
    )
    sub = parser.add_subparsers(dest='command', required=True)
    for command in COMMANDS:
        sub_parser = sub.add_parser(
            command.name, help=command.summary, description=command.description
        )
        command.add_arguments(sub_parser)
        sub_parser.set_defaults(func=command.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``hyst``."""
    parser = build_parser()
    argv_list = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv_list)
    args.argv_text = argv_list[1:]
    args.argv_list = argv_list
    from hyst_lab.bag import BagError

    try:
        return int(args.func(args))
    except (ConfigError, BagError) as exc:
        print(f'hyst: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            '\nhyst: interrupted (bags recorded so far are closed and readable)', file=sys.stderr
        )
        return 130
    except BrokenPipeError:  # output piped into a reader that stopped early (e.g. head)
        sys.stdout = open(os.devnull, 'w')
        return 0
    except OSError as exc:  # a path that cannot be read or written: errno and path, no traceback
        print(f'hyst: error: {exc}', file=sys.stderr)
        return 2
