"""
Output paths that cannot be written are refused by every ``hyst`` command before it works.

Each command is given an output below a regular file (a folder on the way that is a file), in
process: exit 2, one ``hyst: error:`` line naming the option and the path, nothing created and
no traceback; the run, sweep, tune or fit that would have been lost never starts.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

import hyst_lab.cli as cli
from hyst_lab.cli import options

BAG = 'no-such-bag'  # never opened: the output is checked first


@pytest.mark.parametrize(
    ('argv', 'option'),
    [
        (['run', '--t-end', '0.1', '--out', '{f}/run'], 'output folder'),
        (['sweep', '--samples', '2', '--t-end', '0.1', '--out', '{f}/sweep'], 'output folder'),
        (['tune', '--t-end', '0.1', '--out', '{f}/tuned.yaml'], '--out'),
        (['identify', BAG, '--out', '{f}/plant.yaml'], '--out'),
        (['identify', BAG, '--figure', '{f}/fit.png'], '--figure'),
        (['analyze', BAG, '--figures', '{f}/report'], '--figures'),
    ],
    ids=['run', 'sweep', 'tune', 'identify-out', 'identify-figure', 'analyze'],
)
def test_output_below_a_file_is_refused_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], option: str
) -> None:
    blocker = tmp_path / 'afile'
    blocker.write_text('not a folder')
    before = sorted(tmp_path.rglob('*'))
    code = cli.main([a.format(f=blocker) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in err, err
    assert lines[0].startswith('hyst') and f'{option} {blocker}/' in lines[0], lines[0]
    assert lines[0].endswith(f'{blocker} is not a folder'), lines[0]
    assert sorted(tmp_path.rglob('*')) == before


def test_an_os_error_of_any_command_is_one_line_exit_2(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def run(args: argparse.Namespace) -> int:
        raise NotADirectoryError(20, 'Not a directory', '/data/afile/bag')

    command = options.Command('probe', 'a test command', lambda parser: None, run)
    monkeypatch.setattr(cli, 'COMMANDS', (*cli.COMMANDS, command))
    assert cli.main(['probe']) == 2
    assert capsys.readouterr().err == (
        "hyst: error: [Errno 20] Not a directory: '/data/afile/bag'\n"
    )
