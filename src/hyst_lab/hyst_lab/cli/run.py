"""
``hyst run``: the main job: one recorded ROS run per method, then the analysis.

The metrics table (or ``--json``) is printed at once; ``--report`` also writes the figures and
``report.md`` to ``<out>/report`` (``scripts/run.sh`` asks for them).

Exit codes: 0 done and tracked, 1 a run failed or did not track (bounded false), 2 a bad
configuration (a live port in use included), 3 a real-time run whose loops did not hold their
rate (no result).

``--live`` serves each run as it goes on ws://127.0.0.1:PORT (the recorder's live view, a
Foxglove WebSocket server); ``--live-wait-client S`` makes each run wait up to S s for a
client before it starts, so that the client sees it from t = 0.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path
import signal
import sys
from typing import Any

from hyst_lab.cli import options
from hyst_lab.cli.analyze import analyze_and_report
from hyst_node_common.out_paths import check_new_folder
from hyst_node_common.paramspec import ConfigError

# The output folder without --out: bags/run-YYYYmmdd-HHMMSS.
OUT_DEFAULT = 'bags/run'
# The live view's port without --live-port: Foxglove's (and foxglove_bridge's) usual one.
LIVE_PORT_DEFAULT = 8765
LAYOUT_FILE = 'config/foxglove/hyst_layout.json'


def add_live_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    """Add ``--live``, ``--live-port`` and ``--live-wait-client`` (``what``: run or bag)."""
    parser.add_argument(
        '--live',
        action='store_true',
        help=f'serve the {what} live to Foxglove (a Foxglove WebSocket server on 127.0.0.1)',
    )
    parser.add_argument(
        '--live-port',
        type=int,
        default=None,
        metavar='PORT',
        help=f'with --live: its port (default {LIVE_PORT_DEFAULT}); in use: exit 2',
    )
    parser.add_argument(
        '--live-wait-client',
        type=float,
        default=None,
        metavar='S',
        help=f'with --live: wait up to S s for a client to subscribe before the {what} starts, '
        'so that it sees it from the start (default: do not wait)',
    )


def live_options(args: argparse.Namespace) -> tuple[int, float] | None:
    """
    Return (port, client wait [s]) of ``--live`` (None without it); check the port is free.

    :raises ConfigError: a live option without ``--live``, a bad wait, a port in use (named).
    """
    if not args.live:
        for flag, value in (
            ('--live-port', args.live_port),
            ('--live-wait-client', args.live_wait_client),
        ):
            if value is not None:
                raise ConfigError(f'{flag} goes with --live')
        return None
    import math

    wait_s = 0.0 if args.live_wait_client is None else float(args.live_wait_client)
    if not (math.isfinite(wait_s) and 0.0 <= wait_s <= 3600.0):
        raise ConfigError(
            f'--live-wait-client must be in [0, 3600] s, got {args.live_wait_client}'
        )
    port = LIVE_PORT_DEFAULT if args.live_port is None else args.live_port
    if not 1 <= port <= 65535:
        raise ConfigError(f'--live-port must be in 1..65535, got {port}')
    from hyst_lab.live import ensure_port_free, LiveViewError

    try:
        ensure_port_free(port)
    except LiveViewError as exc:
        raise ConfigError(f'--live-port {port}: {exc}') from None
    return port, wait_s


def say_where_to_connect(port: int, what: str) -> None:
    """Print the live view's address and how to open it in Foxglove."""
    print(
        f'hyst: live view of the {what} on ws://127.0.0.1:{port}: in Foxglove, Open connection '
        f'-> Foxglove WebSocket, that URL; layout {LAYOUT_FILE} (Layouts -> Import from file)',
        file=sys.stderr,
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``hyst run``."""
    options.add_config(parser)
    options.add_method(parser)
    options.add_t_end(parser)
    parser.add_argument(
        '--realtime', action='store_true', help='wall-clock timers instead of lockstep sim time'
    )
    options.add_out_dir(parser, OUT_DEFAULT)
    options.add_json(parser)
    parser.add_argument(
        '--report',
        action='store_true',
        help='also write the figures and report.md to <out>/report',
    )
    add_live_arguments(parser, 'run')
    parser.add_argument(
        '--domain',
        type=int,
        default=None,
        metavar='N',
        help='ROS domain of the run (default: ROS_DOMAIN_ID if set, else a free '
        'one); refused if it has a plant, controller or recorder already',
    )
    parser.add_argument(
        '--namespace',
        default='/',
        metavar='NS',
        help="the arm's ROS namespace: the nodes and topics run in it, with its own clock in "
        'lockstep; arms in other namespaces may share the domain (default /)',
    )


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


def run(args: argparse.Namespace) -> int:
    """Record one ROS run per method, analyse the bags (``--report``: figures and a report)."""
    _interrupt_on_signals()
    import dataclasses

    from hyst_lab.offline.params import load_run_config
    from hyst_lab.ros.domain_choice import DomainBusyError, MAX_DOMAIN_ID
    from hyst_lab.ros.run import LiveOptions, run_experiment, RunError

    cfg = load_run_config(args.config)
    options.print_notes(cfg)
    if args.t_end is not None:
        options.check_t_end(args.t_end, cfg.plant.control_period_ns)
        cfg = dataclasses.replace(
            cfg, experiment=dataclasses.replace(cfg.experiment, t_end_s=args.t_end)
        )
    from hyst_node_common.topics import normalize_namespace

    try:
        args.namespace = normalize_namespace(args.namespace)
    except ValueError as exc:
        raise ConfigError(f'--namespace: {exc}') from None
    if args.domain is not None and not 0 <= args.domain <= MAX_DOMAIN_ID:
        raise ConfigError(f'--domain must be in 0..{MAX_DOMAIN_ID}, got {args.domain}')
    out_dir = check_new_folder(options.out_dir(args.out, OUT_DEFAULT), 'output folder')
    chosen = live_options(args)  # before any node starts: a port in use is exit 2
    live = None if chosen is None else LiveOptions(*chosen)
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    mode = 'real time' if args.realtime else 'lockstep'
    print(
        f'hyst run: {mode}, config {options.display_path(cfg.source)}, '
        f't_end {cfg.experiment.t_end_s} s, output {out_dir}',
        file=sys.stderr,
    )
    if live is not None:
        say_where_to_connect(live.port, 'run')
        if live.wait_client_s > 0.0:
            print(
                f'hyst run: each run waits up to {live.wait_client_s:g} s for a live client',
                file=sys.stderr,
            )
    bags: list[Path] = []
    verdicts: dict[str, dict[str, Any]] = {}
    for method in options.methods(args.method):
        try:
            outcome = run_experiment(
                cfg.with_method(method),
                out_dir,
                realtime=args.realtime,
                progress=_progress_bars(),
                domain_id=args.domain,
                namespace=args.namespace,
                live=live,
            )
        except DomainBusyError as exc:
            if created and not bags:  # nothing ran: leave no empty folder behind
                out_dir.rmdir()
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
            verdicts[method] = outcome.realtime_verdict  # the losses are among its problems
        elif outcome.recorder_losses is not None:
            print(f'hyst run: {method}: {outcome.recorder_losses}', file=sys.stderr)
    command = options.command_line('run', args, quote=False)
    code = analyze_and_report(
        bags,
        out_dir / 'report' if args.report else None,
        args.json,
        command.strip(),
        source=options.display_path(cfg.source),
        notes=False,  # the verdict is said below, with the advice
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


COMMAND = options.Command(
    'run',
    'the main job: lockstep ROS runs of both methods, '
    'recorded to MCAP bags, then the analysis (--report: figures)',
    add_arguments,
    run,
)
