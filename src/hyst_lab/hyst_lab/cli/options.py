"""
What the ``hyst`` subcommands share: the command record, common options and their checks, output.

A subcommand is a module of :mod:`hyst_lab.cli` with a :class:`Command` named ``COMMAND``: its
name, help, a function adding its arguments to its parser and the function running it (it
returns the exit code; a ``ConfigError`` it raises becomes ``hyst: error: ...`` and exit code
2 in :func:`hyst_lab.cli.main`). The options several commands take are added here, once:
``--config`` (:func:`add_config`), ``--method`` (:func:`add_method`, read by :func:`methods`),
``--t-end`` (:func:`add_t_end`, checked by :func:`check_t_end`) and ``--json``
(:func:`add_json`).

Heavy modules are imported inside the functions: ``hyst --help`` loads neither numpy nor ROS.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
import os
from pathlib import Path
import shlex
import sys
from typing import Any

from adaptive_ctrl.methods import aliases, BY_NAME, METHODS, PAPER_METHODS, short_names, word_list
from hyst_node_common.paramspec import ConfigError

CONFIG_HELP = 'ROS 2 parameter file (default: the packaged config/paper.yaml)'
JSON_HELP = 'print JSON instead of a table'
# --method when not given: both methods of the paper, the proposed one first.
DEFAULT_METHODS = (','.join(BY_NAME[m].short_name for m in PAPER_METHODS),)
METHOD_HELP = (
    f'{word_list(m.short_name for m in METHODS if m.proposed)} (proposed), '
    f'{word_list(m.short_name for m in METHODS if not m.proposed)} (baselines), '
    f'comma-separated, e.g. {",".join(short_names())} (default: {DEFAULT_METHODS[0]})'
)


@dataclass(frozen=True)
class Command:
    """One ``hyst`` subcommand (see the module docstring)."""

    name: str
    summary: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    description: str | None = None


def add_config(parser: argparse.ArgumentParser, help_text: str = CONFIG_HELP) -> None:
    """Add ``--config FILE`` (a ROS 2 parameter file; default None)."""
    parser.add_argument('--config', type=Path, default=None, help=help_text)


def add_method(parser: argparse.ArgumentParser) -> None:
    """Add ``--method`` (repeatable, comma-separated; read it with :func:`methods`)."""
    parser.add_argument(
        '--method',
        action='append',
        default=None,
        help=METHOD_HELP,
    )


def add_t_end(parser: argparse.ArgumentParser) -> None:
    """Add ``--t-end SECONDS`` (default None: the configuration's; check it with check_t_end)."""
    parser.add_argument('--t-end', type=float, default=None, help='run length [s]')


def add_out_dir(parser: argparse.ArgumentParser, default: str) -> None:
    """Add ``--out FOLDER``; ``default`` is the stem of a time-stamped folder (see out_dir)."""
    parser.add_argument(
        '--out',
        type=Path,
        default=None,
        help=f'output folder (default: {default}-YYYYmmdd-HHMMSS)',
    )


def out_dir(given: Path | None, default: str) -> Path:
    """Return ``--out`` if given, else ``default`` + the local time (``-%Y%m%d-%H%M%S``)."""
    from datetime import datetime

    return given or Path(datetime.now().strftime(f'{default}-%Y%m%d-%H%M%S'))


def add_json(parser: argparse.ArgumentParser, help_text: str = JSON_HELP) -> None:
    """Add ``--json``."""
    parser.add_argument('--json', action='store_true', help=help_text)


def methods(values: Sequence[str] | None) -> list[str]:
    """
    Return the control methods of ``--method`` values (None: both), by their full names.

    :raises ConfigError: naming an unknown method.
    """
    by_name = aliases()
    out = []
    for v in DEFAULT_METHODS if values is None else values:
        for part in v.split(','):
            if part not in by_name:
                raise ConfigError(f'unknown method {part!r} ({", ".join(short_names())})')
            out.append(by_name[part])
    return out


def check_t_end(t_end_s: float | None, control_period_ns: int | None = None) -> float | None:
    """
    Return the run length ``t_end_s`` (None: not given) if it is a finite positive number.

    With ``control_period_ns``, it must also hold one control period at least.
    :raises ConfigError: naming ``--t-end`` and the value.
    """
    if t_end_s is None:
        return None
    from hyst_lab.studies.engine import check_t_end as check_run_length

    check_run_length(t_end_s)
    if control_period_ns is not None:
        from hyst_node_common.timeconv import ns_to_s, steps_for

        if steps_for(t_end_s, control_period_ns) < 1:
            raise ConfigError(
                f'--t-end {t_end_s} s is shorter than one control period '
                f'({ns_to_s(control_period_ns)} s)'
            )
    return t_end_s


def display_path(path: str | Path) -> str:
    """Return ``path`` relative to the working directory when it lies below it."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def command_line(name: str, args: argparse.Namespace, *, quote: bool = True) -> str:
    """
    Return the command line that ran ``hyst NAME`` (for reports and file headers).

    :param quote: quote the arguments for a shell (:func:`shlex.join`); else join them with
        spaces (``hyst run``'s and ``hyst analyze``'s reports).
    """
    argv: list[str] = getattr(args, 'argv_text', None) or []
    if not quote:
        return f'hyst {name} ' + ' '.join(argv)
    return f'hyst {name} ' + shlex.join(argv) if argv else f'hyst {name}'


def print_notes(cfg: Any) -> None:
    """Print the notes of a run configuration (``RunConfig.notes``) on stderr."""
    for note in cfg.notes():
        print(f'hyst: note: {note}', file=sys.stderr)


def print_result_notes(results: Sequence[dict[str, Any]]) -> None:
    """Print the note of each result that has one (``method: note``), below its table."""
    for r in results:
        if r.get('note'):
            print(f'{r["method"]}: {r["note"]}')


def metrics_table(results: Sequence[dict[str, Any]]) -> str:
    """Return a readable metrics table, one column per run (rows as in the report)."""
    from hyst_lab.analysis.report import format_value, method_label, shown_rows
    from hyst_lab.studies.results import format_table

    window = results[0].get('window_s') if results else None
    suffix = f' {window}' if window and all(r.get('window_s') == window for r in results) else ''
    if window and window[0] > window[1]:  # the run ends before the window starts: n/a below
        suffix = ' (none: the run ends before it)'
    rows = [['metric'] + [method_label(r['method']) for r in results]]
    for key, label in shown_rows(results):
        rows.append([label.format(window=suffix)] + [format_value(r.get(key)) for r in results])
    return format_table(rows)


INTERPRETED_HELP = (
    'step the same law and plant code in the Python interpreter instead of compiled '
    "(numba's NUMBA_DISABLE_JIT=1): to debug a law with pdb or print; the same numbers, slower"
)


def add_interpreted(parser: argparse.ArgumentParser) -> None:
    """Add ``--interpreted`` (the kernels run as Python, see :func:`run_interpreted`)."""
    parser.add_argument('--interpreted', action='store_true', help=INTERPRETED_HELP)


def run_interpreted(args: argparse.Namespace) -> None:
    """
    Run this command again with numba's JIT disabled if ``--interpreted`` asks for it.

    numba reads ``NUMBA_DISABLE_JIT`` when it is first imported, so the command starts anew
    in a fresh interpreter with it set (this process is replaced; it does not return).
    """
    if not args.interpreted or os.environ.get('NUMBA_DISABLE_JIT') == '1':
        return
    env = {**os.environ, 'NUMBA_DISABLE_JIT': '1'}
    code = 'import sys; from hyst_lab.cli import main; sys.exit(main())'
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, '-c', code, *args.argv_list], env)


def add_batch_engine(parser: argparse.ArgumentParser) -> None:
    """Add where a study's batches run: ``--scheduler``, ``--chunk-size``, ``--no-progress``."""
    parser.add_argument(
        '--scheduler',
        default=None,
        metavar='ADDRESS',
        help='run on this Dask distributed scheduler (e.g. tcp://host:8786); '
        'default: here, all cores',
    )
    parser.add_argument(
        '--chunk-size',
        type=int,
        default=None,
        help='runs per batch call (default: from the cores or workers)',
    )
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
