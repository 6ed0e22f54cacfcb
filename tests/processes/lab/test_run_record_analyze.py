"""
Recorded lockstep runs: plant, controller, recorder as processes.

Nothing lost, analysis equal to the offline simulation, regression replay, ROS replay.
"""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
import dataclasses
from pathlib import Path
import threading
import time
from typing import Any

import numpy as np
import pytest

from hyst_lab.analysis.analyze import analyze_bag, read_bag_run
from hyst_lab.analysis.replay import regression_replay
from hyst_lab.bag import open_bag
from hyst_lab.offline.fastsim import simulate_fast as simulate  # what the nodes run, bit for bit
from hyst_lab.offline.metrics import compute_metrics
from hyst_lab.offline.params import load_run_config, RunConfig

T_END_S = 1.0
WINDOW = (0.5, 1.0)
DT_NS = 1_000_000
N_STEPS = 1000
METHODS = ('command_filter', 'dsc')
OUTCOMES: dict[str, Any] = {}


def short_config(method: str) -> RunConfig:
    cfg = load_run_config().with_method(method)
    exp = dataclasses.replace(
        cfg.experiment,
        t_end_s=T_END_S,
        metric_window_start_s=WINDOW[0],
        metric_window_end_s=WINDOW[1],
    )
    return dataclasses.replace(cfg, experiment=exp)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Record one short lockstep run per method (DDS on loopback, own domain)."""
    import os

    from hyst_lab.ros.run import run_experiment

    out = tmp_path_factory.mktemp('runs')
    old = os.environ.get('ROS_DOMAIN_ID')
    os.environ['ROS_DOMAIN_ID'] = str(os.getpid() % 50 + 150)
    try:
        OUTCOMES.update(
            {m: run_experiment(short_config(m), out, timeout_s=120.0) for m in METHODS}
        )
        bags = {m: outcome.bag_dir for m, outcome in OUTCOMES.items()}
    finally:
        if old is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = old
    return bags


@contextlib.contextmanager
def spinning(executor: Any) -> Iterator[None]:
    """Spin ``executor`` in a background thread while the block runs."""
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def stamp_ns(msg: object) -> int:
    return int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)  # type: ignore


@pytest.mark.timeout(300)
@pytest.mark.parametrize('method', METHODS)
def test_every_message_recorded_exactly_once(recorded: dict[str, Path], method: str) -> None:
    bag = open_bag(recorded[method])
    counts = dict(bag.message_counts)
    # /diagnostics: once a second of wall time from each node, so as many as the run lasted.
    diagnostics = counts.pop('/diagnostics', 0)
    assert diagnostics >= 2, 'the health of plant and controller was not recorded'
    for m in bag.messages(['/diagnostics']):
        assert {s.name.split(': ')[0] for s in m.msg.status} <= {'/plant', '/controller'}
    # States and clock for t_0 .. t_N; one command per state plus the safe command at stop.
    assert counts == {
        '/joint_states': N_STEPS + 1,
        '/clock': N_STEPS + 1,
        '/controller/controller_state': N_STEPS + 1,
        '/effort_controller/commands': N_STEPS + 2,
    }
    js = [stamp_ns(m.msg) for m in bag.messages(['/joint_states'])]
    assert js == [k * DT_NS for k in range(N_STEPS + 1)]
    clock = [
        int(m.msg.clock.sec) * 10**9 + int(m.msg.clock.nanosec) for m in bag.messages(['/clock'])
    ]
    assert clock == js
    times = [float(m.msg.data[0]) for m in bag.messages(['/controller/controller_state'])]
    assert [round(t * 1e9) for t in times] == js
    commands = [float(m.msg.data[0]) for m in bag.messages(['/effort_controller/commands'])]
    assert commands[-1] == 0.0  # the controller's safe command at shutdown
    states = [m.msg for m in bag.messages(['/controller/controller_state'])]
    v_index = str(states[0].layout.dim[0].label).split(',').index('v')
    assert commands[:-1] == [float(s.data[v_index]) for s in states]
    assert bag.custom_data['hyst.mode'] == 'lockstep'
    assert bag.custom_data['hyst.method'] == method
    assert 'hyst.params_yaml' in bag.custom_data and bag.custom_data['hyst.version']


@pytest.mark.timeout(300)
def test_progress_follows_the_simulated_time_the_plant_published(
    recorded: dict[str, Path],
) -> None:
    """The monitor node of hyst saw the plant's last /clock (t_end), not a scraped log line."""
    assert {m: o.sim_time_s for m, o in OUTCOMES.items()} == dict.fromkeys(METHODS, T_END_S)
    assert all(o.domain_id == OUTCOMES['dsc'].domain_id for o in OUTCOMES.values())
    import yaml

    params = yaml.safe_load((recorded['dsc'].parent / 'dsc_params.yaml').read_text())
    assert params['/**/plant']['ros__parameters'].get('progress_log_period_s', 0.0) == 0.0


@pytest.mark.timeout(300)
@pytest.mark.parametrize('method', METHODS)
def test_analysis_equals_offline_simulation(recorded: dict[str, Path], method: str) -> None:
    cfg = short_config(method)
    offline = simulate(cfg)
    expected = compute_metrics(offline, WINDOW, cfg.experiment.signal_bound, T_END_S)
    got = analyze_bag(recorded[method])
    for key, value in expected.items():
        assert got[key] == value, key
    run = read_bag_run(recorded[method]).run
    assert np.array_equal(run.time_s, offline.time_s)
    assert np.max(np.abs(run.e1 - offline.e1)) <= 1e-9
    assert np.array_equal(run.state, offline.state)
    assert np.array_equal(run.u, offline.u)
    assert np.array_equal(run.v, offline.v)


@pytest.mark.timeout(300)
def test_regression_replay_identical_and_detects_gain_change(recorded: dict[str, Path]) -> None:
    same = regression_replay(recorded['command_filter'])
    assert same.identical and same.steps == N_STEPS and same.max_abs_diff == 0.0
    changed = regression_replay(recorded['command_filter'], {'gains_k': [5.0, 5.0]})
    assert not changed.identical
    assert changed.first_diff_step == 0
    assert changed.max_abs_diff > 0.1


@pytest.mark.timeout(300)
def test_ros_replay_delivers_every_message(recorded: dict[str, Path], ros_context: object) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from hyst_lab.ros.replay import replay_bag

    node = Node('replay_listener', context=ros_context)
    got: list[int] = []
    node.create_subscription(
        JointState,
        '/joint_states',
        lambda m: got.append(stamp_ns(m)),
        QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE),
    )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        with spinning(executor):
            stats = replay_bag(
                recorded['dsc'],
                rate=4.0,
                topics=['/joint_states'],
                context=ros_context,
                wait_for_subscribers=1,
            )
            deadline = time.monotonic() + 10.0
            while len(got) < N_STEPS + 1 and time.monotonic() < deadline:
                time.sleep(0.02)
    finally:
        executor.shutdown()
        node.destroy_node()
    assert stats.published == {'/joint_states': N_STEPS + 1}
    assert got == [k * DT_NS for k in range(N_STEPS + 1)]
    # Recorded timing: 1 s of sim time at rate 4 takes about 0.25 s (loose: not a timed test).
    assert stats.wall_s >= 0.2


@pytest.mark.timeout(300)
def test_ros_replay_clock_from_bag(recorded: dict[str, Path], ros_context: object) -> None:
    """With clock=True the replay publishes /clock at each message's recorded log time."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from hyst_lab.ros.replay import replay_bag

    node = Node('clock_listener', context=ros_context)
    got: list[int] = []
    node.create_subscription(
        Clock,
        '/clock',
        lambda m: got.append(m.clock.sec * 10**9 + m.clock.nanosec),
        QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE),
    )
    node.create_subscription(  # the replay waits for a subscriber on every topic it plays
        Float64MultiArray,
        '/controller/controller_state',
        lambda m: None,
        QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE),
    )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        with spinning(executor):
            stats = replay_bag(
                recorded['command_filter'],
                fast=True,
                clock=True,
                topics=['/controller/controller_state'],
                context=ros_context,
                wait_for_subscribers=1,
            )
            deadline = time.monotonic() + 10.0
            while len(got) < N_STEPS + 1 and time.monotonic() < deadline:
                time.sleep(0.02)
    finally:
        executor.shutdown()
        node.destroy_node()
    log_times = [
        m.log_time_ns
        for m in open_bag(recorded['command_filter']).messages(['/controller/controller_state'])
    ]
    assert stats.published == {'/controller/controller_state': N_STEPS + 1, '/clock': N_STEPS + 1}
    assert got == log_times
    assert got == sorted(got)


def test_ros_replay_fails_clearly_without_its_subscribers(ros_context: object) -> None:
    """Instead of publishing into the void after a silent wait, the replay names the topics."""
    from hyst_lab.ros.replay import replay_bag, ReplayError

    reference = Path(__file__).resolve().parents[3] / 'bags' / 'reference' / 'dsc'
    with pytest.raises(
        ReplayError,
        match=r'after 0.3 s, fewer than 1 subscriber\(s\) on '
        r'/joint_states; nothing was published',
    ):
        replay_bag(
            reference,
            fast=True,
            topics=['/joint_states'],
            context=ros_context,
            wait_for_subscribers=1,
            discovery_timeout_s=0.3,
        )
