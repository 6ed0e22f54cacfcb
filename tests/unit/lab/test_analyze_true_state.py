"""
``hyst analyze`` of a bag whose plant published the truth on ``~/true_state``.

A lockstep bag written as the nodes write it (joint_states = the measurement, true_state = the
truth, controller_state; the run record of config/scenarios/realistic.yaml), from the kernel's
offline closed loop, is read back as ``hyst sim`` has it: state = truth, measured = the joint
states, so the metrics are ``hyst sim``'s to the last bit and the controller replays exactly
on the measurement. Without true_state messages (a nominal run, or a bag recorded before the
plant published them) it reads as before: the joint states are the state, measured None.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
import struct
from typing import Any

import numpy as np
import pytest

from hyst_lab.analysis.analyze import analyze_bag, read_bag_run
from hyst_lab.analysis.replay import regression_replay
from hyst_lab.bag import BagWriter
from hyst_lab.bag.run_record import RunRecord, SECTIONS
from hyst_lab.offline.fastsim import simulate_fast
from hyst_lab.offline.metrics import compute_metrics, RunData
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_lab.ros.run import RECORDED_TOPICS, recorded_topics, TRUE_STATE_RECORDED
from hyst_node_common.cdr import CDR_LE_HEADER, encode_float64_multi_array, JointStatePrefix
from hyst_node_common.topics import (
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    CONTROLLER_STATE_TOPIC,
    STATE_TOPIC,
    TRUE_STATE_TOPIC,
)

REPO = Path(__file__).resolve().parents[3]
REALISTIC = REPO / 'config' / 'scenarios' / 'realistic.yaml'
T_END_S = 1.0
WINDOW = (0.5, 1.0)
DT_NS = 1_000_000
N_STEPS = 1000
JOINT_STATE = 'sensor_msgs/msg/JointState'
MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
CLOCK = 'rosgraph_msgs/msg/Clock'
KEYS = (
    'samples',
    'rms_e1',
    'max_abs_e1',
    'iae_e1',
    'peak_abs_v',
    'peak_abs_u',
    'theta_hat_max',
    'bounded',
    'completed',
)


def short(cfg: RunConfig) -> RunConfig:
    exp = dataclasses.replace(
        cfg.experiment,
        t_end_s=T_END_S,
        metric_window_start_s=WINDOW[0],
        metric_window_end_s=WINDOW[1],
    )
    return dataclasses.replace(cfg, experiment=exp)


@pytest.fixture(scope='module')
def realistic() -> RunConfig:
    return short(load_run_config(REALISTIC))


@pytest.fixture(scope='module')
def offline(realistic: RunConfig) -> RunData:
    """One step beyond t_end: the nodes publish the state at t_end and step once more."""
    run = simulate_fast(realistic, T_END_S + DT_NS / 1e9)
    assert run.completed and run.measured is not None and len(run.time_s) == N_STEPS + 1
    return run


def write_run_bag(
    bag_dir: Path,
    cfg: RunConfig,
    run: RunData,
    truth: str = 'all',
) -> Path:
    """
    Write ``run`` as the lockstep nodes and the recorder would (log time = sim time).

    ``truth``: ``all`` (a true state per joint state), ``none`` (the topic recorded, no
    message), ``absent`` (no such topic: an older bag), ``late`` (the first one missing).
    """
    params = cfg.to_params()
    record = RunRecord({s: params[s]['ros__parameters'] for s in SECTIONS}, 'lockstep', 'test')
    assert run.measured is not None
    names = list(run.fields)
    label = ','.join(names)
    state = JointStatePrefix(cfg.plant.joint_name)
    with BagWriter(bag_dir, custom_data=record.to_custom_data()) as writer:
        writer.add_topic(STATE_TOPIC, JOINT_STATE, [])
        if truth != 'absent':
            writer.add_topic(TRUE_STATE_TOPIC, JOINT_STATE, [])
        writer.add_topic(COMMAND_TOPIC, MULTI_ARRAY, [])
        writer.add_topic(CONTROLLER_STATE_TOPIC, MULTI_ARRAY, [])
        writer.add_topic(CLOCK_TOPIC, CLOCK, [])
        for k in range(len(run.time_s)):
            t = k * DT_NS
            u = cfg.plant.hysteresis_u0 if k == 0 else float(run.u[k - 1])
            writer.write(CLOCK_TOPIC, CDR_LE_HEADER + struct.pack('<iI', *divmod(t, 10**9)), t)
            if truth == 'all' or (truth == 'late' and k > 0):
                x = run.state[k]
                writer.write(TRUE_STATE_TOPIC, state.encode(t, float(x[0]), float(x[1]), u), t)
            y = run.measured[k]
            writer.write(STATE_TOPIC, state.encode(t, float(y[0]), float(y[1]), u), t)
            row = [float(run.fields[name][k]) for name in names]
            writer.write(
                CONTROLLER_STATE_TOPIC,
                encode_float64_multi_array(row, label, len(row), len(row)),
                t,
            )
            writer.write(COMMAND_TOPIC, encode_float64_multi_array([float(run.v[k])]), t)
    return bag_dir


def expected_metrics(cfg: RunConfig) -> dict[str, Any]:
    """Return what ``hyst sim --json`` gives for ``cfg`` (t_end, window of the bag)."""
    run = simulate_fast(cfg)
    return compute_metrics(run, cfg.experiment.window_s, cfg.experiment.signal_bound, T_END_S)


def test_a_bag_with_truth_gives_the_metrics_of_hyst_sim(
    tmp_path: Path, realistic: RunConfig, offline: RunData
) -> None:
    bag = write_run_bag(tmp_path / 'realistic', realistic, offline)
    br = read_bag_run(bag)
    run = br.run
    assert run.measured is not None and run.note == ''
    assert np.array_equal(run.state, offline.state[:N_STEPS]), 'state is not the truth'
    assert np.array_equal(run.measured, offline.measured[:N_STEPS])
    assert np.array_equal(run.u, offline.u[:N_STEPS]) and np.array_equal(
        run.v, offline.v[:N_STEPS]
    )
    assert np.array_equal(run.e1, offline.e1[:N_STEPS])  # the true error, not the controller's
    assert not np.array_equal(run.e1, run.e1_measured)
    got = analyze_bag(bag)
    want = expected_metrics(realistic)
    for key in KEYS:
        assert got[key] == want[key], (key, got[key], want[key])
    assert 'note' not in got
    # The controller is replayed on what it was given (the measurement): every command again.
    check = regression_replay(bag)
    assert check.identical and check.steps == N_STEPS and check.max_abs_diff == 0.0


@pytest.mark.parametrize('truth', ['absent', 'none'])
def test_a_bag_without_truth_reads_as_before(
    tmp_path: Path, realistic: RunConfig, offline: RunData, truth: str
) -> None:
    """No true_state messages: the joint states are the state (what such a bag recorded)."""
    bag = write_run_bag(tmp_path / truth, realistic, offline, truth)
    run = read_bag_run(bag).run
    assert run.measured is None
    assert np.array_equal(run.state, offline.measured[:N_STEPS])
    assert np.array_equal(run.e1, offline.e1_measured[:N_STEPS])
    got = analyze_bag(bag)
    assert got['samples'] == N_STEPS and got['completed'] is True


def test_a_missing_true_state_is_said(
    tmp_path: Path, realistic: RunConfig, offline: RunData
) -> None:
    bag = write_run_bag(tmp_path / 'late', realistic, offline, 'late')
    run = read_bag_run(bag).run
    assert run.measured is not None and math.isnan(run.state[0, 0])
    assert np.array_equal(run.state[1:], offline.state[1:N_STEPS])
    assert run.note == f'1 of {N_STEPS} steps have no {TRUE_STATE_TOPIC} of their state'
    got = analyze_bag(bag)
    assert got['bounded'] is False and TRUE_STATE_TOPIC in got['note']


def test_hyst_run_records_the_truth_only_with_sensor_effects(realistic: RunConfig) -> None:
    assert recorded_topics(load_run_config()) == list(RECORDED_TOPICS)
    topics = recorded_topics(realistic)
    assert topics == [RECORDED_TOPICS[0], TRUE_STATE_RECORDED, *RECORDED_TOPICS[1:]]
    assert TRUE_STATE_RECORDED == 'plant/true_state:sensor_msgs/msg/JointState'
