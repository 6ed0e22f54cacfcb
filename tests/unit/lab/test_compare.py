"""The tracking-error comparison figure (``python -m hyst_lab.analysis.compare``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hyst_lab.analysis import compare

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


def test_report_figures_of_a_pid_run(tmp_path: Path) -> None:
    from dataclasses import replace

    from hyst_lab.analysis.figures import write_figures
    from hyst_lab.offline.fastsim import simulate_fast
    from hyst_lab.offline.params import load_run_config

    path = tmp_path / 'pid.yaml'
    path.write_text(SHORT.format(method='pid'))
    run = simulate_fast(load_run_config(path))
    # The paper's figures have no PID: a PID run alone gets its run overview.
    assert write_figures({'pid': run}, tmp_path / 'a') == [tmp_path / 'a' / 'overview_pid.png']
    with pytest.raises(ValueError, match="a second 'pid' run"):
        write_figures({'x': run, 'y': run}, tmp_path / 'b')
    with pytest.raises(ValueError, match="unknown method 'lqr'"):
        write_figures({'x': replace(run, method='lqr')}, tmp_path / 'c')
