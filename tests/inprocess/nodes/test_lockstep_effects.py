"""
Lockstep plant + controller with the plant's effects on reproduce ``hyst sim`` bit for bit.

With ``config/scenarios/realistic.yaml`` (sensor delay, noise, encoder, velocity estimate,
actuation delay, friction, drift; the payload moved to 0.2 s so that a few hundred steps see it)
the plant publishes the measurement on ``joint_states`` and the truth on ``~/true_state``
(``/plant/true_state``): the commands, the measured and the true states equal those of the
kernel's offline closed loop (``hyst_lab.offline.fastsim.simulate_fast``) exactly, as in
``test_lockstep_inprocess.py``. A plant without sensor effects (the paper's run) has no
``~/true_state`` publisher and so sends one state message per step, as before.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from node_helpers import DT_NS, NodeGroup, Recorder, reliable_qos, REPO_ROOT, spin_until
import numpy as np
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from adaptive_ctrl.controller_node import ControllerNode
from hyst_lab.offline.fastsim import simulate_fast
from hyst_lab.offline.params import load_run_config, RunConfig
from hyst_node_common.topics import TRUE_STATE_TOPIC
from hyst_sim.plant_node import PlantNode

REALISTIC = REPO_ROOT / 'config' / 'scenarios' / 'realistic.yaml'
N_STEPS = 400
PAYLOAD_TIME_S = 0.2  # realistic.yaml's payload comes at 10 s: here within the run


def realistic_config() -> RunConfig:
    """Return realistic.yaml's run with the payload at PAYLOAD_TIME_S."""
    cfg = load_run_config(Path(REALISTIC))
    plant = dataclasses.replace(cfg.plant, payload_time_s=PAYLOAD_TIME_S)
    return dataclasses.replace(cfg, plant=plant)


def plant_overrides(cfg: RunConfig) -> list[Parameter]:
    """Return the plant parameters of ``cfg`` that differ from the defaults, as overrides."""
    defaults = load_run_config().plant.to_params()
    return [
        Parameter(name, value=value)
        for name, value in cfg.plant.to_params().items()
        if defaults.get(name) != value
    ]


def truth_recorder(context: Context) -> tuple[Recorder, list[tuple[int, list[Any]]]]:
    """Return a test recorder that also records ~/true_state (stamp ns, name, pos, vel, eff)."""
    recorder = Recorder(context, controller_state=True, joint_states=True, clock=True)
    truths: list[tuple[int, list[Any]]] = []

    def on_truth(msg: JointState) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        truths.append(
            (stamp, [list(msg.name), list(msg.position), list(msg.velocity), list(msg.effort)])
        )

    recorder.create_subscription(JointState, TRUE_STATE_TOPIC, on_truth, reliable_qos(30000))
    return recorder, truths


def controller(context: Context) -> ControllerNode:
    return ControllerNode(
        context=context,
        parameter_overrides=[
            Parameter('use_sim_time', value=True),
            Parameter('time_source', value='lockstep'),
            Parameter('wait_for_state_subscribers', value=1),
        ],
    )


def test_lockstep_with_effects_matches_hyst_sim(ros_context: Context) -> None:
    cfg = realistic_config()
    assert cfg.plant.sensor_params().active
    with NodeGroup(ros_context) as group:
        recorder, truths = truth_recorder(ros_context)
        plant = PlantNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('wait_for_subscribers', value=2),
                *plant_overrides(cfg),
            ],
        )
        ctrl = controller(ros_context)
        assert plant.sim.params.sensor.active and plant.true_state_pub is not None
        assert plant.true_state_pub.topic_name == TRUE_STATE_TOPIC == '/plant/true_state'
        own = dataclasses.replace(
            plant.config, wait_for_subscribers=cfg.plant.wait_for_subscribers
        )
        assert own == cfg.plant, 'the node did not take the scenario'
        group.add(recorder, plant, ctrl)
        spin_until(
            group.executor,
            lambda: min(len(recorder.ctrl.rows), len(recorder.states), len(truths)) >= N_STEPS,
            120.0,
            lambda: (
                f'{N_STEPS} steps (controller_state {len(recorder.ctrl.rows)}, joint_states '
                f'{len(recorder.states)}, true_state {len(truths)}, plant step '
                f'{plant.timeline.steps})'
            ),
        )
        assert ctrl.rejected_states == 0 and ctrl.diverged_events == 0
        assert plant.rejected_commands == 0
        n = min(len(recorder.states), len(truths))
        n_rows = min(len(recorder.ctrl.rows), n)
        states, true_states = recorder.states[:n], truths[:n]

        # One true state per joint state, same stamps 0, dt, 2 dt, ..., same joint, same u.
        stamps = [s[0] for s in states]
        assert stamps == [k * DT_NS for k in range(n)], 'joint_states stamps have gaps'
        assert [t[0] for t in true_states] == stamps, 'true_state stamps differ from joint_states'
        assert all(t[1][0] == s[1] == [cfg.plant.joint_name] for t, s in zip(true_states, states))
        effort = np.array([s[4][0] for s in states])
        assert np.array_equal(np.array([t[1][3][0] for t in true_states]), effort)

        fast = simulate_fast(cfg, n * DT_NS / 1e9)
        assert fast.completed and fast.measured is not None and len(fast.time_s) == n
        measured = np.array([[s[2][0], s[3][0]] for s in states])
        true = np.array([[t[1][1][0], t[1][2][0]] for t in true_states])
        # The effects are there: the measurement is not the truth.
        assert not np.array_equal(measured, true)
        # Bit for bit: the measurement, the truth, the commands and the controller's e_1.
        assert np.array_equal(measured, fast.measured), 'joint_states differ from the measurement'
        assert np.array_equal(true, fast.state), 'true_state differs from the true state'
        v = np.array(recorder.ctrl.column('v'))[:n_rows]
        assert np.array_equal(v, fast.v[:n_rows]), 'the commands differ from hyst sim'
        e1 = np.array(recorder.ctrl.column('e_1'))[:n_rows]
        assert np.array_equal(e1, fast.e1_measured[:n_rows])
        # u published with the state at t_k is the output applied over [t_{k-1}, t_k].
        assert effort[0] == cfg.plant.hysteresis_u0
        assert np.array_equal(effort[1:], fast.u[: n - 1])


def test_nominal_plant_publishes_no_true_state(ros_context: Context) -> None:
    steps = 200
    with NodeGroup(ros_context) as group:
        recorder, truths = truth_recorder(ros_context)
        plant = PlantNode(
            context=ros_context, parameter_overrides=[Parameter('wait_for_subscribers', value=2)]
        )
        ctrl = controller(ros_context)
        assert not plant.sim.params.sensor.active and plant.true_state_pub is None
        group.add(recorder, plant, ctrl)
        spin_until(
            group.executor,
            lambda: len(recorder.ctrl.rows) >= steps and len(recorder.states) >= steps,
            60.0,
            f'{steps} controller_state and joint_states messages',
        )
        assert recorder.count_publishers(TRUE_STATE_TOPIC) == 0
        assert truths == []
        # The sensor off: joint_states is the true state, as hyst sim's.
        n = len(recorder.states)
        fast = simulate_fast(load_run_config(), n * DT_NS / 1e9)
        pos = np.array([s[2][0] for s in recorder.states])
        assert np.array_equal(pos, fast.state[:, 0]) and fast.measured is None
