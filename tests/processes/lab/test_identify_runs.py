"""
``hyst identify`` on bags recorded by ``hyst run`` of known plants: the paper's and draws.

``hyst run`` records lockstep runs (plant, controller and recorder as ROS 2 processes) of the
paper's plant and of random draws within +-20 %, once per session (two runs at a time, each on
a free ROS domain that ``hyst run`` picks and locks). Every plant is new to the fit: its
starting values are ``config/paper.yaml``'s, never the bag's. Without noise each parameter is
recovered within 2 %; with white measurement noise added here to the q, dq and effort read
from the bag, the true values fall inside the reported 95 % intervals at the rate asserted
below, and m, gamma, c and the inertia stay within 5 % (the issue's "done when").
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Any

import numpy as np
import pytest
import yaml

from hyst_lab.identify import command
from hyst_lab.identify.core import identify_data
from hyst_lab.identify.data import read_bag
from hyst_lab.offline.params import load_run_config

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[3]
T_END_S = 3.0
SEED = 16
DRAWS = 3
SPREAD = 0.2
DRAWN = (
    'inertia_kg_m2',
    'link_mass_kg',
    'disturbance_amplitude',
    'disturbance_frequency_rad_s',
    'hysteresis_m',
    'hysteresis_gamma',
    'hysteresis_c',
)
PARALLEL_RUNS = 2
RUN_TIMEOUT_S = 420.0
# Measurement noise (standard deviations): an encoder, a velocity estimate, a torque sensor.
NOISE = {'q': 1e-3, 'dq': 1e-2, 'u': 0.05}
NOISE_SEEDS = (1, 2)
# 95 % intervals: of 8 parameters x 4 plants x 2 noise draws, at least this share must hold
# the true value (binomial with p = 0.95: below 0.85 about once in 2000).
MIN_COVERAGE = 0.85
CHECKED = (
    'hysteresis_m',
    'hysteresis_gamma',
    'hysteresis_c',
    'hysteresis_u0',
    'inertia_kg_m2',
    'gravity_term_n_m',
    'disturbance_amplitude',
    'disturbance_frequency_rad_s',
)
DONE_WHEN = ('hysteresis_m', 'hysteresis_gamma', 'hysteresis_c', 'inertia_kg_m2')


def plants() -> list[tuple[str, dict[str, float]]]:
    """Return (name, /plant changes): the paper's plant, then DRAWS draws of +-SPREAD."""
    nominal = load_run_config().plant
    rng = np.random.default_rng(SEED)
    out: list[tuple[str, dict[str, float]]] = [('paper', {})]
    for i in range(DRAWS):
        factors = rng.uniform(1.0 - SPREAD, 1.0 + SPREAD, len(DRAWN))
        out.append(
            (f'draw{i}', {n: float(getattr(nominal, n) * f) for n, f in zip(DRAWN, factors)})
        )
    return out


def truth(changes: dict[str, float]) -> dict[str, float]:
    p = load_run_config().plant.replace(changes)
    return {
        'hysteresis_m': p.hysteresis_m,
        'hysteresis_gamma': p.hysteresis_gamma,
        'hysteresis_c': p.hysteresis_c,
        'hysteresis_u0': p.hysteresis_u0,
        'inertia_kg_m2': p.inertia_kg_m2,
        'gravity_term_n_m': p.link_mass_kg * p.gravity_m_s2 * p.link_length_m,
        'disturbance_amplitude': p.disturbance_amplitude,
        'disturbance_frequency_rad_s': p.disturbance_frequency_rad_s,
    }


@pytest.fixture(scope='session')
def recorded(tmp_path_factory: pytest.TempPathFactory) -> list[tuple[Path, dict[str, float]]]:
    """Record a lockstep run of T_END_S of every plant with ``hyst run``; (bag, truth) each."""
    root = tmp_path_factory.mktemp('identify_runs')
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}  # hyst run picks one
    jobs = []
    for name, changes in plants():
        cfg = root / f'{name}.yaml'
        cfg.write_text(yaml.safe_dump({'/**/plant': {'ros__parameters': changes}}))
        argv = ['run', '--method', 'cf', '--t-end', str(T_END_S), '--config', str(cfg)]
        jobs.append((name, [*argv, '--out', str(root / name)], changes))
    running: list[tuple[str, subprocess.Popen[str], float]] = []
    results: dict[str, tuple[int, str]] = {}
    pending = list(jobs)
    while pending or running:
        while pending and len(running) < PARALLEL_RUNS:
            name, argv, _ = pending.pop(0)
            proc = subprocess.Popen(
                [sys.executable, '-m', 'hyst_lab.cli', *argv],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                stdin=subprocess.DEVNULL,
                text=True,
                env=env,
                cwd=REPO,
            )
            running.append((name, proc, time.monotonic()))
        for item in list(running):
            name, proc, started = item
            if proc.poll() is not None:
                results[name] = (proc.returncode, proc.stderr.read() if proc.stderr else '')
                running.remove(item)
            elif time.monotonic() - started > RUN_TIMEOUT_S:
                proc.kill()
                proc.wait()
                results[name] = (-9, 'killed after RUN_TIMEOUT_S')
                running.remove(item)
        time.sleep(0.2)
    for name, (code, err) in results.items():
        assert code == 0, f'hyst run of {name}: exit {code}: {err[-2000:]}'
    return [(root / name / 'command_filter', truth(changes)) for name, _, changes in jobs]


def identify(*argv: str) -> tuple[int, str, dict[str, Any] | None]:
    """Run ``hyst identify ARGV --json`` through the command module; return code, err, JSON."""
    parser = argparse.ArgumentParser(prog='hyst identify')
    command.add_arguments(parser)
    args = parser.parse_args([*argv, '--json'])
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = command.run(args)
    return code, err.getvalue(), json.loads(out.getvalue()) if code == 0 else None


@pytest.mark.timeout(900)  # the session's recordings run first
def test_noise_free_each_parameter_within_2_percent(
    recorded: list[tuple[Path, dict[str, float]]], tmp_path: Path
) -> None:
    for bag, true in recorded:
        out = tmp_path / f'{bag.parent.name}.yaml'
        code, err, data = identify(str(bag), '--out', str(out))
        assert code == 0, err
        assert data is not None
        found = {e['name']: e for f in (data['hysteresis'], data['arm']) for e in f['estimates']}
        offset = true['hysteresis_gamma'] - true['hysteresis_c']  # the scale of u - gamma v
        for name, value in true.items():
            got = found[name]
            assert got['status'] == 'determined', (bag, name, got)
            if value == 0.0:
                assert abs(got['value']) < 0.02 * offset, (bag, name, got)
            else:
                assert got['value'] == pytest.approx(value, rel=0.02), (bag, name)
        for key in ('nrmse_q', 'nrmse_dq', 'nrmse_u'):
            assert data['validation'][key] < 1e-6, (bag, key)
        written = load_run_config(out).plant
        assert written.inertia_kg_m2 == pytest.approx(true['inertia_kg_m2'], rel=0.02)
        assert written.hysteresis_gamma == pytest.approx(true['hysteresis_gamma'], rel=0.02)


@pytest.mark.timeout(900)
def test_with_noise_the_95_percent_intervals_hold_the_true_values(
    recorded: list[tuple[Path, dict[str, float]]],
) -> None:
    base = load_run_config()
    inside, checks, worst = 0, 0, dict.fromkeys(DONE_WHEN, 0.0)
    misses = []
    for bag, true in recorded:
        data = read_bag(bag)
        seg = data.segment
        for seed in NOISE_SEEDS:
            rng = np.random.default_rng(seed)
            n = seg.samples
            noisy = seg.with_signals(
                seg.u + NOISE['u'] * rng.standard_normal(n),
                seg.q + NOISE['q'] * rng.standard_normal(n),
                seg.dq + NOISE['dq'] * rng.standard_normal(n),
            )
            result = identify_data([dataclasses.replace(data, segment=noisy)], base)
            found = {e.name: e for f in (result.hysteresis, result.arm) for e in f.estimates}
            for name in CHECKED:
                e = found[name]
                checks += 1
                if e.ci95 is not None and e.ci95[0] <= true[name] <= e.ci95[1]:
                    inside += 1
                else:
                    misses.append((bag.parent.name, seed, name, true[name], e.value, e.ci95))
            for name in DONE_WHEN:
                value = found[name].value
                assert value is not None, (bag, seed, name)
                worst[name] = max(worst[name], abs(value / true[name] - 1.0))
    rate = inside / checks
    print(f'\n95 % intervals holding the true value: {inside} of {checks} ({rate:.1%})')
    print(
        'largest relative errors with noise: '
        + ', '.join(f'{k} {v:.2%}' for k, v in worst.items())
    )
    for miss in misses:
        print('outside:', miss)
    assert rate >= MIN_COVERAGE, misses
    assert max(worst.values()) < 0.05, worst
