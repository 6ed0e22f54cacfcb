"""``hyst identify``: the plant's hysteresis and arm parameters from recorded bags."""

from __future__ import annotations

import argparse

from hyst_lab.cli import options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``hyst identify`` (defined with the identification itself)."""
    from hyst_lab.identify import command

    command.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Identify the plant; exit 0 done, 2 for bad input naming what is missing."""
    from hyst_lab.identify import command

    return command.run(args)


COMMAND = options.Command(
    'identify',
    'identify the hysteresis (m, gamma, c) and the arm from recorded bags; write a parameter '
    'file for sim, run and tune',
    add_arguments,
    run,
)
