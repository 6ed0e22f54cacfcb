"""
The tracking errors of several configurations on their nominal plant, in one figure.

``python -m hyst_lab.analysis.compare --out FIG.png CONFIG...``: each parameter file (over
``config/paper.yaml``) is run by the compiled closed loop
(:func:`hyst_lab.offline.fastsim.simulate_fast`) for its method and experiment, and e_1 of
all of them is drawn by :func:`hyst_lab.analysis.study_figures.plot_tracking_errors`. Used for the
three-way comparison of docs/results (proposed, DSC, PID, each tuned).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from adaptive_ctrl.methods import METHODS
from hyst_lab.offline.metrics import RunData
from hyst_lab.offline.params import load_run_config
from hyst_node_common.paramspec import ConfigError

LABELS = {m.name: m.short_label for m in METHODS}


def tracking_runs(configs: Sequence[Path]) -> tuple[dict[str, RunData], tuple[float, float]]:
    """Return label -> run of each configuration, and the metric window of the first."""
    from hyst_lab.offline.fastsim import simulate_fast

    if not configs:
        raise ConfigError('give at least one parameter file')
    runs: dict[str, RunData] = {}
    window: tuple[float, float] | None = None
    for path in configs:
        cfg = load_run_config(path)
        label = f'{LABELS.get(cfg.controller.method, cfg.controller.method)} ({path.name})'
        runs[label] = simulate_fast(cfg)
        window = window or cfg.experiment.window_s
    assert window is not None
    return runs, window


def main(argv: Sequence[str] | None = None) -> int:
    """Run the configurations and write the figure; exit code 0, 2 for a bad file."""
    from hyst_lab.analysis.study_figures import plot_tracking_errors

    parser = argparse.ArgumentParser(prog='python -m hyst_lab.analysis.compare')
    parser.add_argument('--out', type=Path, required=True, help='the figure (.png)')
    parser.add_argument('--title', default='tracking error e_1, nominal plant')
    parser.add_argument('configs', type=Path, nargs='+', help='ROS 2 parameter files')
    args = parser.parse_args(argv)
    try:
        runs, window = tracking_runs(args.configs)
    except ConfigError as exc:
        parser.exit(2, f'error: {exc}\n')
    plot_tracking_errors(runs, args.out, args.title, window)
    print(f'figure: {args.out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
