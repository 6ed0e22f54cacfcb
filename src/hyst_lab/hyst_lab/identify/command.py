"""
``hyst identify BAG... [--json] [--out FILE] [--model ...] [--figure FILE]``: the command.

Exit 0 when done, 2 for bad input (a bag without the needed topics, too short, not excited
enough, effort missing, an option that does not fit), the message naming what is missing.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
from typing import Any

from hyst_lab.identify.names import ARM_INPUTS, ARM_PARAMS, HYSTERESIS_NAMES, U0_NAME
from hyst_sim.config import MODELS

DESCRIPTION = (
    'Identify the plant from recorded bags: the hysteresis (m, gamma, c, u0 of (2.2)) from the '
    'command v and the effort u, the arm (inertia, m_1 g l, disturbance; the motor for '
    'arm_with_motor) from u, q, dq by output-error least squares on the plant integrator, with '
    'standard errors, 95 % intervals and correlations; validated on the last bag (several '
    'bags: the others are fitted) or on the second half of one bag.'
)
_FIXABLE = sorted({*HYSTERESIS_NAMES, U0_NAME, *(n for p in ARM_PARAMS.values() for n, _ in p)})


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``hyst identify`` to ``parser``."""
    parser.description = DESCRIPTION
    parser.add_argument(
        'bags', nargs='+', type=Path, metavar='BAG', help='rosbag2 bag directory or .mcap file'
    )
    parser.add_argument(
        '--model',
        choices=MODELS,
        default=None,
        help="plant model (default: the bag's recorded model, else the base configuration's)",
    )
    parser.add_argument(
        '--config',
        type=Path,
        default=None,
        help='base ROS 2 parameter file: starting values, g and l (default: the packaged '
        'config/paper.yaml; the bag is never used for them)',
    )
    parser.add_argument(
        '--fix',
        default='',
        metavar='NAME[,NAME]',
        help='hold these parameters at their starting values: ' + ', '.join(_FIXABLE),
    )
    parser.add_argument(
        '--arm-input',
        choices=ARM_INPUTS,
        default='model',
        help='torque driving the arm fit: the identified hysteresis on the exact commands '
        '(model, default) or the measured effort',
    )
    parser.add_argument('--namespace', default=None, metavar='NS', help="the arm's namespace")
    parser.add_argument('--joint', default=None, help='joint name (default: the first)')
    parser.add_argument('--json', action='store_true', help='print JSON instead of a report')
    parser.add_argument(
        '--out', type=Path, default=None, help='write the identified plant (.yaml parameter file)'
    )
    parser.add_argument(
        '--figure', type=Path, default=None, help='write measured vs simulated (.png)'
    )


def _finite(value: Any) -> Any:
    """Return ``value`` with non-finite floats as None (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _check_paths(args: argparse.Namespace) -> None:
    from hyst_lab.identify.data import IdentifyInputError

    if args.out is not None and args.out.suffix not in ('.yaml', '.yml'):
        raise IdentifyInputError(f'--out {args.out}: expected a .yaml file')
    if args.figure is not None and args.figure.suffix != '.png':
        raise IdentifyInputError(f'--figure {args.figure}: expected a .png file')
    from hyst_node_common.out_paths import check_output_file

    for option, path in (('--out', args.out), ('--figure', args.figure)):
        if path is not None:
            check_output_file(path, option)  # ConfigError: before the fit is spent


def run(args: argparse.Namespace) -> int:
    """Run ``hyst identify``; return the exit code (0 done, 2 bad input)."""
    from hyst_lab.bag import BagError
    from hyst_lab.identify.core import identify
    from hyst_lab.identify.data import IdentifyInputError
    from hyst_lab.identify.figure import plot_validation
    from hyst_lab.identify.output import write_param_file
    from hyst_lab.identify.result import result_dict, result_text
    from hyst_node_common.paramspec import ConfigError

    held = [name.strip() for name in args.fix.split(',') if name.strip()]
    argv = getattr(args, 'argv_text', None)
    command = 'hyst identify' + (' ' + ' '.join(argv) if argv else '')
    try:
        _check_paths(args)
        result = identify(
            args.bags,
            model=args.model,
            base_file=args.config,
            held=held,
            arm_input=args.arm_input,
            namespace=args.namespace,
            joint=args.joint,
        )
        out = write_param_file(args.out, result, args.config, command) if args.out else None
        figure = plot_validation(result, args.figure) if args.figure else None
    except (IdentifyInputError, BagError, ConfigError) as exc:
        print(f'hyst identify: error: {exc}', file=sys.stderr)
        return 2
    if args.json:
        data = result_dict(result)
        data['out'] = str(out) if out else None
        data['figure'] = str(figure) if figure else None
        print(json.dumps(_finite(data), indent=2))
    else:
        print(result_text(result))
        for what, path in (('parameter file', out), ('figure', figure)):
            if path is not None:
                print(f'{what}: {path}')
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the command on its own (``python -m hyst_lab.identify.command``)."""
    parser = argparse.ArgumentParser(prog='hyst identify')
    add_arguments(parser)
    args = parser.parse_args(argv)
    args.argv_text = list(sys.argv[1:] if argv is None else argv)
    return run(args)


if __name__ == '__main__':
    sys.exit(main())
