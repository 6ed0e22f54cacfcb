"""``hyst analyze``: the metrics of recorded bags, optionally their figures and a report."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import json
from pathlib import Path

from hyst_lab.cli import options
from hyst_node_common.out_paths import check_new_folder


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``hyst analyze``."""
    parser.add_argument('bags', type=Path, nargs='+', help='rosbag2 folders or .mcap files')
    options.add_json(parser)
    options.add_config(parser, 'parameters for bags that carry none (written by other tools)')
    parser.add_argument(
        '--figures',
        type=Path,
        default=None,
        help='write the figures and report.md into this folder',
    )
    parser.add_argument(
        '--namespace',
        default=None,
        metavar='NS',
        help="the arm to analyse in a bag of several (default: the bag's only one)",
    )


def run(args: argparse.Namespace) -> int:
    """Print the metrics of bags; optionally write figures and a report."""
    return analyze_and_report(
        args.bags,
        args.figures,
        args.json,
        options.command_line('analyze', args, quote=False),
        args.config,
        namespace=args.namespace,
    )


def analyze_and_report(
    bags: Sequence[Path],
    report_dir: Path | None,
    as_json: bool,
    command: str,
    config: Path | None = None,
    source: str = '',
    namespace: str | None = None,
    notes: bool = True,
) -> int:
    """
    Print the metrics of ``bags`` (a table or JSON); with ``report_dir`` write figures, report.

    Also the end of ``hyst run``. Return 0 if every run is bounded, else 1. ``notes``: print
    each run's note below the table (a real-time verdict that the loops did not hold).
    """
    from hyst_lab.analysis.analyze import bag_metrics, load_bag_run

    if report_dir is not None:
        check_new_folder(report_dir, '--figures', empty=False)
    bag_runs = [load_bag_run(b, config, namespace) for b in bags]
    results = [bag_metrics(br) for br in bag_runs]
    if report_dir is not None:
        from hyst_lab.analysis.figures import write_figures
        from hyst_lab.analysis.report import write_report

        runs = {br.run.method: br.run for br in bag_runs}
        report_dir.mkdir(parents=True, exist_ok=True)
        window = tuple(results[0]['window_s'])
        figures = write_figures(runs, report_dir, window_s=(window[0], window[1]))
        if not source:
            source = 'parameters recorded in ' + ', '.join(str(b) for b in bags)
        report = write_report(
            results, figures, report_dir, title='Recorded runs', source=source, command=command
        )
    if as_json:
        print(json.dumps(results[0] if len(results) == 1 else results, indent=2))
    else:
        print(options.metrics_table(results))
        if notes:  # e.g. a real-time bag whose loops did not hold their rate
            options.print_result_notes(results)
        if report_dir is not None:
            print(f'report: {report}')
    return 0 if all(r['bounded'] for r in results) else 1


COMMAND = options.Command(
    'analyze', 'metrics (and figures) from recorded bags', add_arguments, run
)
