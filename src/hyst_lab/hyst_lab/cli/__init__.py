"""
The ``hyst`` command: experiment tools for the hysteresis control stack.

Subcommands: ``run`` (the main job: recorded ROS runs of both methods, then the analysis),
``sim`` (offline closed loop, no ROS), ``analyze`` (metrics and figures from bags),
``replay`` (publish a bag, or re-run a fresh controller on its recorded states) and
``bag repair`` (rebuild the summary and metadata.yaml of a killed recorder's bag).
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
import json
import math
import os
from pathlib import Path
import signal
import sys
from typing import Any

from hyst_node_common.paramspec import ConfigError

METHOD_ALIASES = {'cf': 'command_filter', 'command_filter': 'command_filter', 'dsc': 'dsc'}


def _methods(values: Sequence[str]) -> list[str]:
    out = []
    for v in values:
        for part in v.split(','):
            if part not in METHOD_ALIASES:
                raise ConfigError(f'unknown method {part!r} (cf, dsc)')
            out.append(METHOD_ALIASES[part])
    return out


def _check_t_end(t_end: float, control_period_ns: int) -> None:
    """Refuse a run length that is not finite or shorter than one control period."""
    from hyst_lab.offline.simulate import steps_for

    if not (math.isfinite(t_end) and t_end > 0.0):
        raise ConfigError(f'--t-end must be a finite positive number of seconds, got {t_end}')
    if steps_for(t_end, control_period_ns) < 1:
        raise ConfigError(
            f'--t-end {t_end} s is shorter than one control period ({control_period_ns / 1e9} s)'
        )


def display_path(path: str | Path) -> str:
    """Return ``path`` relative to the working directory when it lies below it."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def format_table(results: Sequence[dict[str, Any]]) -> str:
    """Return a readable metrics table, one column per run (rows as in the report)."""
    from hyst_lab.analysis.report import format_value, method_label, METRIC_ROWS

    window = results[0].get('window_s') if results else None
    suffix = f' {window}' if window and all(r.get('window_s') == window for r in results) else ''
    rows = [['metric'] + [method_label(r['method']) for r in results]]
    for key, label in METRIC_ROWS:
        rows.append([label.format(window=suffix)] + [format_value(r.get(key)) for r in results])
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ['  '.join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(lines)


def _print_notes(cfg: Any) -> None:
    for note in cfg.notes():
        print(f'hyst: note: {note}', file=sys.stderr)


def cmd_sim(args: argparse.Namespace) -> int:
    """Run the offline closed loop for each method and print metrics."""
    from hyst_lab.offline.metrics import compute_metrics, metric_window
    from hyst_lab.offline.params import load_run_config

    if args.numpy_reference:
        from hyst_lab.offline.simulate import simulate as run_loop
    else:
        from hyst_lab.offline.fastsim import simulate_fast as run_loop

    cfg = load_run_config(args.config)
    _print_notes(cfg)
    t_end = cfg.experiment.t_end_s if args.t_end is None else args.t_end
    _check_t_end(t_end, cfg.plant.control_period_ns)
    results = []
    for method in _methods(args.method):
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
        print(
            f'offline closed loop, config {display_path(cfg.source)}, t_end {t_end} s, window '
            f'{list(metric_window(cfg.experiment.window_s, t_end))} s'
        )
        print(format_table(results))
        for r in results:
            if 'note' in r:
                print(f'{r["method"]}: {r["note"]}')
    return 0


def _progress_bars(stream: Any = None) -> Any:
    """Return a progress callback that draws one tqdm bar per method (simulated seconds)."""
    from tqdm import tqdm

    out = sys.stderr if stream is None else stream
    tty = out.isatty()
    bars: dict[str, Any] = {}

    def show(method: str, t_s: float, t_end_s: float) -> None:
        bar = bars.get(method)
        if bar is None:
            bar = bars[method] = tqdm(
                total=t_end_s,
                desc=f'  {method}',
                file=out,
                leave=True,
                dynamic_ncols=tty,
                mininterval=0.2 if tty else 5.0,
                bar_format='{desc} |{bar:30}| {n:.2f}/{total:.2f} s sim time '
                '[{elapsed}<{remaining}]',
            )
        bar.update(max(0.0, min(t_s, t_end_s) - bar.n))
        if t_s >= t_end_s and not bar.disable:
            bar.close()
            bar.disable = True

    return show


def _interrupt_on_signals() -> None:
    """
    Make SIGINT and SIGTERM raise KeyboardInterrupt, even if SIGINT came in ignored.

    A background job of a non-interactive shell starts with SIGINT ignored; ``hyst run``
    still has to stop its nodes and close the bags when asked to.
    """

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)


def cmd_run(args: argparse.Namespace) -> int:
    """Record one ROS run per method, analyse the bags, write figures and a report."""
    _interrupt_on_signals()
    import dataclasses
    from datetime import datetime

    from hyst_lab.offline.params import load_run_config
    from hyst_lab.ros.run import DomainBusyError, run_experiment, RunError

    cfg = load_run_config(args.config)
    _print_notes(cfg)
    if args.t_end is not None:
        _check_t_end(args.t_end, cfg.plant.control_period_ns)
        cfg = dataclasses.replace(
            cfg, experiment=dataclasses.replace(cfg.experiment, t_end_s=args.t_end)
        )
    from hyst_node_common.topics import normalize_namespace

    try:
        args.namespace = normalize_namespace(args.namespace)
    except ValueError as exc:
        raise ConfigError(f'--namespace: {exc}') from None
    out_dir = args.out or Path('bags') / datetime.now().strftime('run-%Y%m%d-%H%M%S')
    if out_dir.exists() and any(out_dir.iterdir()):
        raise ConfigError(f'output folder {out_dir} exists and is not empty')
    out_dir.mkdir(parents=True, exist_ok=True)
    mode = 'real time' if args.realtime else 'lockstep'
    print(
        f'hyst run: {mode}, config {display_path(cfg.source)}, '
        f't_end {cfg.experiment.t_end_s} s, output {out_dir}',
        file=sys.stderr,
    )
    bags = []
    verdicts: dict[str, dict[str, Any]] = {}
    for method in _methods(args.method):
        try:
            outcome = run_experiment(
                cfg.with_method(method),
                out_dir,
                realtime=args.realtime,
                progress=_progress_bars(),
                domain_id=args.domain,
                namespace=args.namespace,
            )
        except DomainBusyError as exc:
            raise ConfigError(str(exc)) from None
        except RunError as exc:
            print(f'\nhyst run: {method} failed: {exc}', file=sys.stderr)
            return 1
        print(
            f'  {method}: {outcome.steps} steps in {outcome.wall_s:.1f} s wall (ROS domain '
            f'{outcome.domain_id}), bag {outcome.bag_dir}',
            file=sys.stderr,
        )
        bags.append(outcome.bag_dir)
        if outcome.realtime_verdict is not None:
            verdicts[method] = outcome.realtime_verdict
    command = 'hyst run ' + ' '.join(args.argv_text)
    code = _analyze_and_report(
        bags, out_dir / 'report', args.json, command.strip(), source=display_path(cfg.source)
    )
    return _realtime_exit(code, verdicts, cfg.plant.control_period_s)


def _realtime_exit(code: int, verdicts: Mapping[str, Mapping[str, Any]], period_s: float) -> int:
    """
    Say why a real-time run is no result; return the exit code.

    3 when a loop could not hold its rate (or control stopped, or the watchdog zeroed the drive),
    else the analysis code (1 when a run did not track: bounded false).
    """
    held = True
    for method, judged in verdicts.items():
        if judged.get('held', False):
            continue
        held = False
        print(
            f'hyst run: {method}: the real-time loop at {1.0 / period_s:g} Hz did not hold '
            'its rate; the figures above are not a real-time result:',
            file=sys.stderr,
        )
        for problem in judged.get('problems', []):
            print(f'  - {problem}', file=sys.stderr)
    if not held:
        print(
            "hyst run: run at a rate this machine holds (both nodes' control_period_s; "
            '`hyst bench --only realtime` measures it)',
            file=sys.stderr,
        )
        return 3
    if code != 0 and verdicts:
        print(
            'hyst run: the real-time run did not track (bounded: false): a signal left '
            '/experiment.signal_bound or the bag ends before t_end, although the loops held '
            "their rate; see the report and the nodes' logs",
            file=sys.stderr,
        )
    return code


def _analyze_and_report(
    bags: Sequence[Path],
    report_dir: Path | None,
    as_json: bool,
    command: str,
    config: Path | None = None,
    source: str = '',
    namespace: str | None = None,
) -> int:
    from hyst_lab.analysis.analyze import bag_metrics, load_bag_run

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
        print(format_table(results))
        if report_dir is not None:
            print(f'report: {report}')
    return 0 if all(r['bounded'] for r in results) else 1


def cmd_analyze(args: argparse.Namespace) -> int:
    """Print the metrics of bags; optionally write figures and a report."""
    return _analyze_and_report(
        args.bags,
        args.figures,
        args.json,
        'hyst analyze ' + ' '.join(args.argv_text),
        args.config,
        namespace=args.namespace,
    )


def _parse_set(items: Sequence[str]) -> dict[str, object]:
    import yaml

    changes: dict[str, object] = {}
    for item in items:
        name, sep, text = item.partition('=')
        if not sep or not name:
            raise ConfigError(f'--set takes NAME=VALUE (YAML value), got {item!r}')
        changes[name] = yaml.safe_load(text)
    return changes


def cmd_replay(args: argparse.Namespace) -> int:
    """Publish a bag over ROS, or regression-replay its states through a fresh controller."""
    if args.check_controller:
        from hyst_lab.analysis.replay import regression_replay

        result = regression_replay(
            args.bag,
            _parse_set(args.set),
            reference=args.numpy_reference,
            namespace=args.namespace,
        )
        if args.json:
            print(json.dumps(result.as_dict(), indent=2))
        elif result.identical:
            print(f'{args.bag}: all {result.steps} commands reproduced exactly')
        else:
            print(
                f'{args.bag}: commands differ from step {result.first_diff_step} '
                f'(t = {result.first_diff_time_s} s); max |dv| = {result.max_abs_diff:.6g} '
                f'over {result.steps} steps; changes {result.changes}'
            )
        return 0 if result.identical or args.set else 1
    if args.set:
        raise ConfigError('--set goes with --check-controller')

    if not (math.isfinite(args.rate) and args.rate > 0.0):
        raise ConfigError(f'--rate must be a finite number > 0, got {args.rate}')
    if not (math.isfinite(args.discovery_timeout) and args.discovery_timeout > 0.0):
        raise ConfigError(f'--discovery-timeout must be > 0 s, got {args.discovery_timeout}')
    if args.wait_for_subscribers < 0:
        raise ConfigError(f'--wait-for-subscribers must be >= 0, got {args.wait_for_subscribers}')
    from hyst_lab.bag import open_bag

    known = open_bag(args.bag).topics
    unknown = sorted(set(args.topic or ()) - set(known))
    if unknown:
        raise ConfigError(
            f'--topic {unknown[0]}: no such topic in {args.bag} (it has '
            f'{", ".join(sorted(known))})'
        )
    from hyst_lab.ros.run import ros_environment

    os.environ.update(ros_environment())
    from hyst_lab.ros.replay import replay_bag, ReplayError

    try:
        stats = replay_bag(
            args.bag,
            rate=args.rate,
            fast=args.fast,
            clock=args.clock,
            topics=args.topic or None,
            wait_for_subscribers=args.wait_for_subscribers,
            discovery_timeout_s=args.discovery_timeout,
        )
    except ReplayError as exc:
        print(f'hyst: error: {exc}', file=sys.stderr)
        return 1
    total = sum(stats.published.values())
    print(
        f'published {total} messages in {stats.wall_s:.2f} s: '
        + ', '.join(f'{t}={n}' for t, n in sorted(stats.published.items()))
    )
    return 0


def cmd_dds_profile(args: argparse.Namespace) -> int:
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


def cmd_bag_repair(args: argparse.Namespace) -> int:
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


def cmd_params(args: argparse.Namespace) -> int:
    """Print the parameter tables generated from the schemas."""
    from hyst_lab.docs import all_params_markdown

    print(all_params_markdown(), end='')
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``hyst``."""
    parser = argparse.ArgumentParser(
        prog='hyst',
        description='Adaptive command-filter control of a single-link arm with '
        'backlash-like hysteresis: experiment tools.',
    )
    sub = parser.add_subparsers(dest='command', required=True)
    sim = sub.add_parser('sim', help='offline closed loop (no ROS)')
    sim.add_argument(
        '--config',
        type=Path,
        default=None,
        help='ROS 2 parameter file (default: the packaged config/paper.yaml)',
    )
    sim.add_argument(
        '--method',
        action='append',
        default=None,
        help='cf (proposed), dsc (baseline), or cf,dsc (default: both)',
    )
    sim.add_argument('--t-end', type=float, default=None, help='run length [s]')
    sim.add_argument('--json', action='store_true', help='print JSON instead of a table')
    sim.add_argument(
        '--numpy-reference',
        action='store_true',
        help='run the readable numpy reference loop (the test oracle) instead of '
        'the compiled kernel the nodes run',
    )
    sim.set_defaults(func=cmd_sim)

    run = sub.add_parser(
        'run',
        help='the main job: lockstep ROS runs of both methods, '
        'recorded to MCAP bags, then the analysis and figures',
    )
    run.add_argument(
        '--config',
        type=Path,
        default=None,
        help='ROS 2 parameter file (default: the packaged config/paper.yaml)',
    )
    run.add_argument(
        '--method',
        action='append',
        default=None,
        help='cf (proposed), dsc (baseline), or cf,dsc (default: both)',
    )
    run.add_argument('--t-end', type=float, default=None, help='run length [s]')
    run.add_argument(
        '--realtime', action='store_true', help='wall-clock timers instead of lockstep sim time'
    )
    run.add_argument(
        '--out', type=Path, default=None, help='output folder (default: bags/run-YYYYmmdd-HHMMSS)'
    )
    run.add_argument('--json', action='store_true', help='print JSON instead of a table')
    run.add_argument(
        '--domain',
        type=int,
        default=None,
        metavar='N',
        help='ROS domain of the run (default: ROS_DOMAIN_ID if set, else a free '
        'one); refused if it has a plant, controller or recorder already',
    )
    run.add_argument(
        '--namespace',
        default='/',
        metavar='NS',
        help="the arm's ROS namespace: the nodes and topics run in it, with its own clock in "
        'lockstep; arms in other namespaces may share the domain (default /)',
    )
    run.set_defaults(func=cmd_run)

    ana = sub.add_parser('analyze', help='metrics (and figures) from recorded bags')
    ana.add_argument('bags', type=Path, nargs='+', help='rosbag2 folders or .mcap files')
    ana.add_argument('--json', action='store_true', help='print JSON instead of a table')
    ana.add_argument(
        '--config',
        type=Path,
        default=None,
        help='parameters for bags that carry none (written by other tools)',
    )
    ana.add_argument(
        '--figures',
        type=Path,
        default=None,
        help='write the figures and report.md into this folder',
    )
    ana.add_argument(
        '--namespace',
        default=None,
        metavar='NS',
        help="the arm to analyse in a bag of several (default: the bag's only one)",
    )
    ana.set_defaults(func=cmd_analyze)

    rep = sub.add_parser(
        'replay',
        help='publish a bag with its recorded timing, or '
        '--check-controller: re-run a fresh controller on its states',
    )
    rep.add_argument('bag', type=Path, help='rosbag2 folder or .mcap file')
    rep.add_argument('--rate', type=float, default=1.0, help='time factor (default 1)')
    rep.add_argument('--fast', action='store_true', help='as fast as possible')
    rep.add_argument('--clock', action='store_true', help='publish /clock from the bag')
    rep.add_argument('--topic', action='append', default=None, help='only this topic (repeatable)')
    rep.add_argument(
        '--wait-for-subscribers',
        type=int,
        default=0,
        metavar='N',
        help='before publishing, wait until each topic has N subscribers '
        '(fails after --discovery-timeout)',
    )
    rep.add_argument(
        '--discovery-timeout',
        type=float,
        default=10.0,
        metavar='S',
        help='how long to wait for the subscribers (default 10 s)',
    )
    rep.add_argument(
        '--check-controller',
        action='store_true',
        help="regression: compare a fresh controller's commands with the bag's",
    )
    rep.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='with --check-controller: change a controller parameter',
    )
    rep.add_argument(
        '--numpy-reference',
        action='store_true',
        help='with --check-controller: the readable numpy controller instead of '
        'the compiled kernel the node runs (bags recorded before the kernel)',
    )
    rep.add_argument(
        '--namespace',
        default=None,
        metavar='NS',
        help='with --check-controller: the arm to replay in a bag of several (default: the '
        "bag's only one)",
    )
    rep.add_argument('--json', action='store_true', help='print JSON')
    rep.set_defaults(func=cmd_replay)

    bag = sub.add_parser('bag', help='bag tools')
    bag_sub = bag.add_subparsers(dest='bag_command', required=True)
    repair = bag_sub.add_parser(
        'repair',
        help="rebuild a killed recorder's bag: MCAP summary "
        'and metadata.yaml, so that rosbags, mcap tools and hyst read it',
    )
    repair.add_argument('bag', type=Path, help='rosbag2 folder')
    repair.set_defaults(func=cmd_bag_repair)

    dds = sub.add_parser(
        'dds-profile',
        help='write the Fast DDS profile for one host of a multi-host run '
        '(export FASTRTPS_DEFAULT_PROFILES_FILE to it on that host)',
    )
    dds.add_argument('--address', required=True, help="this host's IPv4 address")
    dds.add_argument(
        '--peer', action='append', required=True, help="another host's IPv4 address (repeatable)"
    )
    dds.add_argument('--out', type=Path, help='write to this file (default: standard output)')
    dds.set_defaults(func=cmd_dds_profile)

    par = sub.add_parser('params', help="print the nodes' parameter tables (markdown)")
    par.set_defaults(func=cmd_params)

    from hyst_lab.cli.batch import register as register_batch
    from hyst_lab.cli.bench import register as register_bench

    register_batch(sub)
    register_bench(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``hyst``."""
    parser = build_parser()
    argv_list = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv_list)
    args.argv_text = argv_list[1:]
    if getattr(args, 'method', 'unset') is None:
        args.method = ['cf,dsc']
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
