"""The ``hyst`` command table, the shared options and their checks (no subprocess, no ROS)."""

from __future__ import annotations

import argparse
import ast
import importlib
from pathlib import Path
import pkgutil
import re

import pytest

from adaptive_ctrl.methods import short_names
import hyst_lab.cli as cli
from hyst_lab.cli import options
from hyst_lab.studies.results import format_table
from hyst_node_common.paramspec import ConfigError

CLI_DIR = Path(cli.__file__).parent
NOT_COMMANDS = {'__main__', 'options'}


def test_every_command_module_is_in_the_table_once() -> None:
    modules = sorted(m.name for m in pkgutil.iter_modules([str(CLI_DIR)]))
    commands = [m for m in modules if m not in NOT_COMMANDS]
    in_table = sorted(
        name
        for name in commands
        if getattr(importlib.import_module(f'hyst_lab.cli.{name}'), 'COMMAND', None)
        in cli.COMMANDS
    )
    assert in_table == commands, 'a module of hyst_lab.cli without its line in COMMANDS'
    names = [c.name for c in cli.COMMANDS]
    assert len(names) == len(set(names)) == len(commands)


def test_help_lists_the_commands_in_table_order(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main(['--help'])
    assert info.value.code == 0
    listed = re.search(r'\{([a-z,-]+)\}', capsys.readouterr().out)
    assert listed is not None
    assert listed.group(1).split(',') == [c.name for c in cli.COMMANDS]


def test_a_new_command_is_one_table_entry(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    seen: list[argparse.Namespace] = []

    def add_arguments(parser: argparse.ArgumentParser) -> None:
        options.add_config(parser)
        options.add_t_end(parser)

    def run(args: argparse.Namespace) -> int:
        seen.append(args)
        options.check_t_end(args.t_end)
        return 7

    command = options.Command('probe', 'a test command', add_arguments, run)
    monkeypatch.setattr(cli, 'COMMANDS', (*cli.COMMANDS, command))
    assert cli.main(['probe', '--t-end', '2', '--config', 'x.yaml']) == 7
    assert seen[0].t_end == 2.0 and seen[0].config == Path('x.yaml')
    assert seen[0].argv_text == ['--t-end', '2', '--config', 'x.yaml']
    # A ConfigError of any command becomes one error line and exit code 2, in main.
    assert cli.main(['probe', '--t-end', '-1']) == 2
    err = capsys.readouterr().err
    assert err == 'hyst: error: --t-end must be a finite positive number of seconds, got -1.0\n'


def test_config_error_is_caught_in_main_only() -> None:
    catching = []
    for path in sorted(CLI_DIR.glob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.ExceptHandler) and node.type is not None:
                if 'ConfigError' in ast.unparse(node.type):
                    catching.append(path.name)
    assert catching == ['__init__.py']


@pytest.mark.parametrize(
    ('t_end', 'period_ns', 'expected'),
    [
        (-1.0, None, '--t-end must be a finite positive number of seconds, got -1.0'),
        (float('nan'), 1_000_000, '--t-end must be a finite positive number of seconds, got nan'),
        (0.0, None, 'got 0.0'),
        (1e-6, 1_000_000, '--t-end 1e-06 s is shorter than one control period (0.001 s)'),
    ],
)
def test_bad_t_end_is_named(t_end: float, period_ns: int | None, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        options.check_t_end(t_end, period_ns)
    assert expected in str(info.value)


def test_good_t_end_passes() -> None:
    assert options.check_t_end(None) is None
    assert options.check_t_end(1e-6) == 1e-6  # without a control period: any positive length
    assert options.check_t_end(0.001, 1_000_000) == 0.001


def test_methods() -> None:
    assert options.methods(None) == ['command_filter', 'dsc']
    assert options.methods(['cf']) == ['command_filter']
    assert options.methods(['dsc,cf', 'command_filter']) == [
        'dsc',
        'command_filter',
        'command_filter',
    ]
    # The built-in methods, then those of installed packages (tests/unit/core/test_methods.py).
    assert short_names()[:3] == ('cf', 'dsc', 'pid')
    with pytest.raises(ConfigError, match=rf"unknown method 'lqr' \({', '.join(short_names())}\)"):
        options.methods(['cf,lqr'])


def test_command_line_quotes_only_when_asked() -> None:
    args = argparse.Namespace(argv_text=['--grid', 'a=1|2', '--out', 'x y'])
    assert options.command_line('sweep', args) == "hyst sweep --grid 'a=1|2' --out 'x y'"
    assert options.command_line('run', args, quote=False) == 'hyst run --grid a=1|2 --out x y'
    assert options.command_line('tune', argparse.Namespace(argv_text=[])) == 'hyst tune'


def test_out_dir_default_is_stamped() -> None:
    assert options.out_dir(Path('given'), 'bags/run') == Path('given')
    made = options.out_dir(None, 'bags/run')
    assert made.parent == Path('bags')
    assert re.fullmatch(r'run-[0-9]{8}-[0-9]{6}', made.name)


def test_format_table_known_answer() -> None:
    table = [['name', 'n', 'value'], ['a', '10', '1.5'], ['long name', '2', 'x']]
    assert format_table(table) == (
        'name       n   value\n---------  --  -----\na          10  1.5\nlong name  2   x'
    )
    assert format_table(table, numbers_right=True) == (
        'name        n  value\n---------  --  -----\na          10    1.5\nlong name   2      x'
    )


def test_building_the_parser_imports_no_heavy_library() -> None:
    """Every ``hyst`` command builds the whole parser: it must not load numba, scipy, rclpy."""
    import subprocess
    import sys

    code = (
        'import sys\n'
        'from hyst_lab.cli import build_parser\n'
        'build_parser()\n'
        "heavy = sorted({m.split('.')[0] for m in sys.modules} & "
        "{'numba', 'scipy', 'matplotlib', 'rclpy', 'dask', 'foxglove'})\n"
        "print(','.join(heavy))\n"
    )
    result = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, timeout=120, check=True
    )
    assert result.stdout.strip() == '', f'building the hyst parser imports {result.stdout}'


def test_a_run_shorter_than_the_metric_window_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    # paper.yaml's window starts at 5 s: a 1 s run has none, and its rms is n/a, not 0.
    assert cli.main(['sim', '--t-end', '1', '--method', 'cf']) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith(
        't_end 1.0 s, no metric window: the run ends before the window starts at 5.0 s'
    )
    rms = next(line for line in out if line.startswith('rms e_1'))
    assert rms.split()[-1] == 'n/a' and '(none: the run ends before it)' in rms


def test_analyze_says_when_a_real_time_bag_is_no_real_time_result(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    from hyst_lab.analysis.realtime_verdict import mark_bag

    reference = Path(__file__).resolve().parents[3] / 'bags' / 'reference' / 'dsc'
    bag = tmp_path / 'dsc'
    shutil.copytree(reference, bag)
    problem = 'the plant could not hold 3003 Hz: up to 7.3 % of the deadlines of a second missed'
    assert mark_bag(bag, {'held': False, 'problems': [problem], 'nodes': {}})
    assert cli.main(['analyze', str(bag)]) == 0  # bounded: the verdict is said, not an error
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == f'dsc: NOT a real-time result: {problem}'
    assert cli.main(['analyze', str(reference)]) == 0  # not marked: no note
    assert not capsys.readouterr().out.splitlines()[-1].startswith('dsc:')
