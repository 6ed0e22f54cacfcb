"""``hyst sim``: the offline closed loop (no ROS) for each method; a metrics table or JSON."""

from __future__ import annotations

import argparse
import json
from typing import Any

from hyst_lab.cli import options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``hyst sim``."""
    options.add_config(parser)
    options.add_method(parser)
    options.add_t_end(parser)
    options.add_json(parser)
    options.add_interpreted(parser)


def run(args: argparse.Namespace) -> int:
    """Run the offline closed loop for each method and print metrics."""
    from hyst_lab.offline.metrics import compute_metrics, metric_window
    from hyst_lab.offline.params import load_run_config

    options.run_interpreted(args)
    from hyst_lab.offline.fastsim import simulate_fast as run_loop

    cfg = load_run_config(args.config)
    options.print_notes(cfg)
    t_end = cfg.experiment.t_end_s if args.t_end is None else args.t_end
    options.check_t_end(t_end, cfg.plant.control_period_ns)
    results = []
    for method in options.methods(args.method):
        run_cfg = cfg.with_method(method)
        run = run_loop(run_cfg, t_end)
        metrics = compute_metrics(
            run, run_cfg.experiment.window_s, run_cfg.experiment.signal_bound, t_end
        )
        if run.note:
            metrics['note'] = run.note
        results.append(metrics)
    if args.json:
        out: Any = results[0] if len(results) == 1 else results
        print(json.dumps(out, indent=2))
    else:
        start, end = metric_window(cfg.experiment.window_s, t_end)
        window = (
            f'window [{start}, {end}] s'
            if start <= end
            else f'no metric window: the run ends before the window starts at {start} s'
        )
        print(
            f'offline closed loop, config {options.display_path(cfg.source)}, t_end {t_end} s, '
            + window
        )
        print(options.metrics_table(results))
        options.print_result_notes(results)
    return 0


COMMAND = options.Command('sim', 'offline closed loop (no ROS)', add_arguments, run)
