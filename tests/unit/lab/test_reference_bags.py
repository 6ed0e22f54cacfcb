"""
The committed reference runs (bags/reference/) against a fresh offline run of the example.

A change in the numerics (plant, hysteresis, controller, metrics) makes these fail; if the
change is intended, regenerate the references with ``hyst run --out bags/reference``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from oracle.closed_loop import simulate
import pytest

from hyst_lab.analysis.analyze import analyze_bag, read_bag_run
from hyst_lab.offline.metrics import compute_metrics
from hyst_lab.offline.params import load_run_config, RunConfig

REFERENCE = Path(__file__).resolve().parents[3] / 'bags' / 'reference'
TOL = 1e-9


@pytest.mark.parametrize('method', ['command_filter', 'dsc'])
def test_reference_run_reproduced(method: str) -> None:
    bag = REFERENCE / method
    assert (bag / 'metadata.yaml').is_file(), f'missing reference bag {bag}'
    recorded = read_bag_run(bag)
    assert recorded.config is not None

    # The reference was recorded with the default configuration of the paper's example.
    # (``hyst run`` sets the start-up waits for its own recorder and monitor.)
    def controller_params(cfg: RunConfig) -> dict[str, object]:
        params = cfg.to_params()['/controller']['ros__parameters']
        return {k: v for k, v in params.items() if not k.startswith('wait_for_')}

    assert controller_params(recorded.config) == controller_params(
        load_run_config().with_method(method)
    )
    fresh = simulate(recorded.config)
    ref = recorded.run
    assert ref.time_s.size == fresh.time_s.size == 20000
    for name in ('e_1', 'v', 'zeta_c_2'):
        assert np.max(np.abs(ref.fields[name] - fresh.fields[name])) <= TOL, name
    assert np.max(np.abs(ref.state - fresh.state)) <= TOL
    assert np.max(np.abs(ref.u - fresh.u)) <= TOL
    exp = recorded.config.experiment
    expected = compute_metrics(fresh, exp.window_s, exp.signal_bound, exp.t_end_s)
    got = analyze_bag(bag)
    for key in ('rms_e1', 'max_abs_e1', 'iae_e1', 'peak_abs_v', 'peak_abs_u', 'theta_hat_max'):
        assert abs(got[key] - expected[key]) <= TOL, key
    assert got['bounded'] and expected['bounded']


def test_reference_report_present() -> None:
    report = REFERENCE / 'report' / 'report.md'
    assert report.is_file()
    text = report.read_text()
    for fig in ('fig2_tracking.png', 'fig3_tracking_error.png', 'fig7_v_u.png'):
        assert (REFERENCE / 'report' / fig).is_file()
        assert fig in text
