"""``hyst dds-profile``: the Fast DDS profile of one host of a multi-host run."""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from hyst_lab.cli import options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``hyst dds-profile``."""
    parser.add_argument('--address', required=True, help="this host's IPv4 address")
    parser.add_argument(
        '--peer', action='append', required=True, help="another host's IPv4 address (repeatable)"
    )
    parser.add_argument('--out', type=Path, help='write to this file (default: standard output)')


def run(args: argparse.Namespace) -> int:
    """Print or write the multi-host Fast DDS profile of one host."""
    from hyst_lab.ros.dds_profile import multi_host_profile, ProfileError

    try:
        text = multi_host_profile(args.address, args.peer)
    except ProfileError as exc:
        print(f'hyst dds-profile: error: {exc}', file=sys.stderr)
        return 2
    if args.out is None:
        sys.stdout.write(text)
    else:
        try:
            args.out.write_text(text)
        except OSError as exc:
            print(f'hyst dds-profile: error: cannot write {args.out}: {exc}', file=sys.stderr)
            return 2
        print(f'wrote {args.out}: export FASTRTPS_DEFAULT_PROFILES_FILE={args.out.resolve()}')
    return 0


COMMAND = options.Command(
    'dds-profile',
    'write the Fast DDS profile for one host of a multi-host run '
    '(export FASTRTPS_DEFAULT_PROFILES_FILE to it on that host)',
    add_arguments,
    run,
)
