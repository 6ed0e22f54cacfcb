"""Smoke test: the paper's example, simulated offline, starts with its known first step."""

import math

from hyst_lab.offline.fastsim import simulate_fast
from hyst_lab.offline.params import load_run_config


def test_paper_example_first_steps() -> None:
    """Start from e_1(0) = 0.5 rad with the peak command |v| = 6.06061 (README table)."""
    cfg = load_run_config()
    run = simulate_fast(cfg, t_end_s=0.05)
    assert run.completed
    assert len(run.time_s) == 50
    assert run.fields['e_1'][0] == 0.5
    assert math.isclose(abs(run.v[0]), 6.06061, rel_tol=1e-6)
