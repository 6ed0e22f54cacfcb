"""``hyst params``: the nodes' parameter tables (markdown), generated from the schemas."""

from __future__ import annotations

import argparse

from hyst_lab.cli import options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``hyst params`` takes no options."""


def run(args: argparse.Namespace) -> int:
    """Print the parameter tables generated from the schemas."""
    from hyst_lab.docs import all_params_markdown

    print(all_params_markdown(), end='')
    return 0


COMMAND = options.Command(
    'params', "print the nodes' parameter tables (markdown)", add_arguments, run
)
