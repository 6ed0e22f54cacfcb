"""``hyst bag``: bag tools; ``hyst bag repair`` rebuilds the bag of a killed recorder."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from hyst_lab.cli import options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``hyst bag`` subcommands (``repair``)."""
    sub = parser.add_subparsers(dest='bag_command', required=True)
    repair = sub.add_parser(
        'repair',
        help="rebuild a killed recorder's bag: MCAP summary "
        'and metadata.yaml, so that rosbags, mcap tools and hyst read it',
    )
    repair.add_argument('bag', type=Path, help='rosbag2 folder')


def repair(args: argparse.Namespace) -> int:
    """Rebuild the MCAP summary and metadata.yaml of a bag whose recorder was killed."""
    from hyst_lab.bag import repair_bag

    result = repair_bag(args.bag)
    if not result.repaired:
        print(f'{args.bag}: complete (summary and metadata.yaml present), nothing to repair')
    else:
        print(
            f'{args.bag}: rebuilt the summary of {result.mcap_path.name} and metadata.yaml: '
            f'{result.messages} messages (the damaged file is kept as '
            f'{result.mcap_path.name}.truncated)'
        )
    return 0


# hyst bag SUBCOMMAND -> its run.
BAG_COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {'repair': repair}


def run(args: argparse.Namespace) -> int:
    """Run the ``hyst bag`` subcommand given."""
    return BAG_COMMANDS[args.bag_command](args)


COMMAND = options.Command('bag', 'bag tools', add_arguments, run)
