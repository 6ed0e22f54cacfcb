"""The tracking-error comparison figure (``python -m hyst_lab.studies.compare``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hyst_lab.studies import compare

SHORT = """\
/experiment:
  ros__parameters:
    t_end_s: 1.0
    metric_window_start_s: 0.5
    metric_window_end_s: 1.0
/controller:
  ros__parameters:
    method: {method}
"""


def test_compare_draws_one_run_per_file(tmp_path: Path) -> None:
    files = []
    for method in ('command_filter', 'dsc'):
        path = tmp_path / f'{method}.yaml'
        path.write_text(SHORT.format(method=method))
        files.append(path)
    runs, window = compare.tracking_runs(files)
    assert list(runs) == ['proposed (command_filter.yaml)', 'DSC [20] (dsc.yaml)']
    assert window == (0.5, 1.0) and all(len(r.time_s) == 1000 for r in runs.values())
    out = tmp_path / 'e1.png'
    assert compare.main(['--out', str(out), *map(str, files)]) == 0
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_compare_names_a_bad_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/controller:\n  ros__parameters:\n    method: lqr\n')
    with pytest.raises(SystemExit) as info:
        compare.main(['--out', str(tmp_path / 'x.png'), str(bad)])
    assert info.value.code == 2
    assert '/controller.method' in capsys.readouterr().err
