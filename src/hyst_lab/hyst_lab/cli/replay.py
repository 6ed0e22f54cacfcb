"""
``hyst replay``: publish a bag over ROS, or re-run a fresh controller on its states.

With ``--live`` the bag is served to Foxglove instead (no ROS): a Foxglove WebSocket server on
127.0.0.1 streams it with its recorded timing (``--rate``, ``--fast``), the controller's signals
by name and the run's parameters, thinned by the recorder's default ``live_rate_limits``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import json
import math
import os
from pathlib import Path
import sys

from hyst_lab.cli import options
from hyst_lab.cli.run import add_live_arguments, live_options, say_where_to_connect
from hyst_node_common.paramspec import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``hyst replay``."""
    parser.add_argument('bag', type=Path, help='rosbag2 folder or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0, help='time factor (default 1)')
    parser.add_argument('--fast', action='store_true', help='as fast as possible')
    parser.add_argument('--clock', action='store_true', help='publish /clock from the bag')
    parser.add_argument(
        '--topic', action='append', default=None, help='only this topic (repeatable)'
    )
    parser.add_argument(
        '--wait-for-subscribers',
        type=int,
        default=0,
        metavar='N',
        help='before publishing, wait until each topic has N subscribers '
        '(fails after --discovery-timeout)',
    )
    parser.add_argument(
        '--discovery-timeout',
        type=float,
        default=10.0,
        metavar='S',
        help='how long to wait for the subscribers (default 10 s)',
    )
    parser.add_argument(
        '--check-controller',
        action='store_true',
        help="regression: compare a fresh controller's commands with the bag's",
    )
    parser.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='with --check-controller: change a controller parameter',
    )
    options.add_interpreted(parser)
    parser.add_argument(
        '--namespace',
        default=None,
        metavar='NS',
        help='with --check-controller: the arm to replay in a bag of several (default: the '
        "bag's only one)",
    )
    add_live_arguments(parser, 'bag')
    options.add_json(parser, 'print JSON')


def _parse_set(items: Sequence[str]) -> dict[str, object]:
    import yaml

    changes: dict[str, object] = {}
    for item in items:
        name, sep, text = item.partition('=')
        if not sep or not name:
            raise ConfigError(f'--set takes NAME=VALUE (YAML value), got {item!r}')
        changes[name] = yaml.safe_load(text)
    return changes


def run(args: argparse.Namespace) -> int:
    """Publish a bag over ROS, or regression-replay its states through a fresh controller."""
    if args.live or args.live_port is not None or args.live_wait_client is not None:
        return _live(args)
    if args.check_controller:
        options.run_interpreted(args)
        return _check_controller(args)
    for flag, given in (('--set', args.set), ('--interpreted', args.interpreted)):
        if given:
            raise ConfigError(f'{flag} goes with --check-controller')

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
    from hyst_lab.ros.domain_choice import ros_environment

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


def _live(args: argparse.Namespace) -> int:
    """Serve the bag to Foxglove clients with its recorded timing; 130 if interrupted."""
    for flag, given in (
        ('--check-controller', args.check_controller),
        ('--clock', args.clock),
        ('--wait-for-subscribers', args.wait_for_subscribers),
        ('--set', args.set),
        ('--interpreted', args.interpreted),
    ):
        if given:
            raise ConfigError(f'{flag} does not go with --live (it serves the bag, no ROS)')
    if not (math.isfinite(args.rate) and args.rate > 0.0):
        raise ConfigError(f'--rate must be a finite number > 0, got {args.rate}')
    chosen = live_options(args)
    if chosen is None:
        raise ConfigError('--live-port and --live-wait-client go with --live')
    port, wait_s = chosen
    import signal
    import threading

    from hyst_lab.bag import BagError, open_bag
    from hyst_lab.live import feed_bag, live_view_for_bag, LiveViewError, rate_limits_for
    from hyst_node_common.param_file import default_param_file, load_param_file, node_section
    from hyst_node_common.recorder_config import parse_rate_limits, SECTION

    recorder = node_section(load_param_file(default_param_file()), SECTION)
    limits = parse_rate_limits(recorder.get('live_rate_limits') or [])
    try:
        topics = open_bag(args.bag).topics
        view, bag = live_view_for_bag(
            args.bag, port=port, topics=args.topic, rate_limits_hz=rate_limits_for(limits, topics)
        )
    except (BagError, LiveViewError) as exc:
        raise ConfigError(str(exc)) from None
    stop = threading.Event()
    with view:
        say_where_to_connect(view.port, 'bag')
        if wait_s > 0.0:
            print(f'hyst replay: waiting up to {wait_s:g} s for a live client', file=sys.stderr)
            found = view.wait_for_subscriber(wait_s)  # Ctrl-C here: exit 130
            print(
                f'hyst replay: {"a client subscribed" if found else "no client"}', file=sys.stderr
            )
        previous = {
            sig: signal.signal(sig, lambda *_: stop.set())
            for sig in (signal.SIGINT, signal.SIGTERM)
        }
        try:
            speed = math.inf if args.fast else args.rate
            fed = feed_bag(view, bag, speed=speed, topics=args.topic, stop=stop)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    stats = view.stats
    total = sum(bag.message_counts.get(t, 0) for t in (args.topic or bag.topics))
    print(
        f'{"stopped after" if stop.is_set() else "served"} {fed} of {total} messages live: '
        f'{stats.published} passed on, {stats.decimated} thinned by the rate limits, '
        f'{stats.dropped} dropped'
    )
    return 130 if stop.is_set() else 0


def _check_controller(args: argparse.Namespace) -> int:
    """Re-run a fresh controller on the bag's states; 0 if it reproduces the commands."""
    from hyst_lab.analysis.replay import regression_replay

    result = regression_replay(
        args.bag,
        _parse_set(args.set),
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


COMMAND = options.Command(
    'replay',
    'publish a bag with its recorded timing, or '
    '--check-controller: re-run a fresh controller on its states',
    add_arguments,
    run,
)
