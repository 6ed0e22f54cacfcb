"""
Hostile input against live nodes, one kind of failure per number.

(1) enormous and large commands, (2) stamps that are legal int32/uint32 but not ROS times,
(3) a finite outlier state and a diverged adaptive state, (4) two commanders and command
bursts in lockstep, (5) the plant with use_sim_time, (8) a controller restarted in lockstep,
(9) parameter files, integers for doubles, live sets. Every wait is bounded; nothing is timed.
"""

from __future__ import annotations

import math
from pathlib import Path
import subprocess
import sys

from node_helpers import (
    all_finite,
    DT_NS,
    node_env,
    NodeGroup,
    NodeProcess,
    record_logger,
    Recorder,
    REPO_ROOT,
    spin_for,
    spin_until,
)
from oracle.closed_loop import simulate
import pytest
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from adaptive_ctrl.controller import Controller
from adaptive_ctrl.controller_node import ControllerNode
from hyst_lab.offline.params import load_run_config
from hyst_node_common.paramspec import ConfigError
from hyst_sim.plant_node import PlantNode

WAIT_S = 10.0
JOINT = 'joint1'
BIG = 1.7976931348623157e308


def lockstep_plant_rig(
    context: Context, group: NodeGroup, **overrides: object
) -> tuple[Recorder, PlantNode]:
    """Return a stand-in controller and a lockstep plant that has published t = 0."""
    peer = Recorder(
        context, joint_states=True, clock=True, publish_commands=True, name='test_controller'
    )
    plant = PlantNode(
        context=context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]
    )
    group.add(peer, plant)
    spin_until(group.executor, lambda: len(peer.states) == 1, WAIT_S, 'the state at t = 0')
    return peer, plant


def send_and_settle(group: NodeGroup, plant: PlantNode, peer: Recorder, data: list[float]) -> None:
    """Send one command and spin until the plant has taken it."""
    n = plant.commands_received + 1
    peer.send_command(data)
    spin_until(
        group.executor, lambda: plant.commands_received >= n, WAIT_S, f'the plant to take {data}'
    )


# -- (1) enormous and large commands ----------------------------------------------------------
@pytest.mark.parametrize('value', [BIG, -BIG, 1e200, 1e6, 101.0, -250.0])
def test_plant_rejects_commands_beyond_limits(ros_context: Context, value: float) -> None:
    with NodeGroup(ros_context) as group:
        peer, plant = lockstep_plant_rig(ros_context, group)
        log = record_logger(plant)
        send_and_settle(group, plant, peer, [value])
        assert plant.rejected_commands == 1, f'{value} was not rejected'
        assert plant.timeline.steps == 0 and plant.held_command == 0.0
        assert 'command_limit' in log.messages('warning')[-1]
        # A command within the limits is applied next; the state stays finite.
        send_and_settle(group, plant, peer, [3.0])
        spin_until(group.executor, lambda: len(peer.states) == 2, WAIT_S, 'the state after 3.0')
        assert plant.timeline.steps == 1 and plant.held_command == 3.0
        for _, _, pos, vel, eff in peer.states:
            assert all_finite(pos + vel + eff)
            assert abs(eff[0]) <= plant.config.torque_limit_n_m


def test_plant_rejects_command_whose_torque_exceeds_limit(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        # gamma = 4.125: v = 60 is within command_limit 100 but gives |u| > 200 N m.
        peer, plant = lockstep_plant_rig(ros_context, group)
        send_and_settle(group, plant, peer, [60.0])
        assert plant.rejected_commands == 1 and plant.timeline.steps == 0
        send_and_settle(group, plant, peer, [40.0])
        assert plant.rejected_commands == 1 and plant.timeline.steps == 1
        assert abs(plant.sim.u) <= plant.config.torque_limit_n_m


# -- (2) stamps ---------------------------------------------------------------------------------
STAMPS = [
    pytest.param(-1, 0, False, id='sec=-1'),
    pytest.param(-(2**31), 0, False, id='sec=int32-min'),
    pytest.param(0, 2**32 - 1, False, id='nanosec=uint32-max'),
    pytest.param(0, 1_000_000_000, False, id='nanosec=1e9'),
    pytest.param(2**31 - 1, 999_999_999, True, id='sec=int32-max'),
    pytest.param(0, 0, True, id='zero'),
]


@pytest.mark.parametrize('lockstep', [True, False], ids=['lockstep', 'realtime'])
@pytest.mark.parametrize(('sec', 'nanosec', 'usable'), STAMPS)
def test_controller_accepts_any_int_stamp(
    ros_context: Context, lockstep: bool, sec: int, nanosec: int, usable: bool
) -> None:
    with NodeGroup(ros_context) as group:
        peer = Recorder(ros_context, commands=True, publish_states=True, name='test_plant')
        ctrl = ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('use_sim_time', value=lockstep),
                Parameter('time_source', value='lockstep' if lockstep else 'realtime'),
            ],
        )
        group.add(peer, ctrl)
        spin_until(
            group.executor,
            lambda: peer.state_pub.get_subscription_count() > 0,
            WAIT_S,
            'discovery',
        )
        msg = JointState(name=[JOINT], position=[0.3], velocity=[0.1])
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        peer.state_pub.publish(msg)
        spin_until(group.executor, lambda: ctrl.states_received == 1, WAIT_S, 'the state')
        assert ctrl.rejected_states == (0 if usable else 1)
        # In real time the usable stamps here (1970, 2038) are far from the node's clock: late
        # (state_age_from: stamp), counted apart from bad input, and not used.
        late = usable and not lockstep
        assert ctrl.late_states == (1 if late else 0)
        assert (ctrl.latest is not None) == (usable and not late)
        # Still alive: a valid state is taken and controlled (real time: stamped now).
        stamp = (5 * DT_NS if not usable else 0) if lockstep else None
        peer.send_state(stamp, [JOINT], [0.3], [0.1])
        spin_until(group.executor, lambda: ctrl.states_received == 2, WAIT_S, 'a valid state')
        assert ctrl.latest is not None
        spin_for(group.executor, 0.05)
        assert all(all_finite(c) for c in peer.commands)


# -- (3) outlier states, diverged adaptive state ---------------------------------------------
def lockstep_controller_rig(context: Context, group: NodeGroup) -> tuple[Recorder, ControllerNode]:
    """Return a stand-in plant and a ready lockstep controller."""
    peer = Recorder(context, commands=True, publish_states=True, name='test_plant')
    ctrl = ControllerNode(
        context=context,
        parameter_overrides=[
            Parameter('use_sim_time', value=True),
            Parameter('time_source', value='lockstep'),
        ],
    )
    group.add(peer, ctrl)
    spin_until(
        group.executor,
        lambda: ctrl.ready and peer.state_pub.get_subscription_count() > 0,
        WAIT_S,
        'discovery',
    )
    return peer, ctrl


def feed(
    group: NodeGroup, peer: Recorder, ctrl: ControllerNode, k: int, q: float, dq: float
) -> None:
    """Publish the state of step k and spin until the controller took it."""
    n = ctrl.states_received + 1
    peer.send_state(k * DT_NS, [JOINT], [q], [dq])
    spin_until(group.executor, lambda: ctrl.states_received >= n, WAIT_S, f'state {k}')


@pytest.mark.parametrize('outlier', [1e6, -1e6, 50.0, BIG])
def test_controller_rejects_an_outlier_and_continues(ros_context: Context, outlier: float) -> None:
    cfg = load_run_config()
    states = simulate(cfg, 0.05).state
    with NodeGroup(ros_context) as group:
        peer, ctrl = lockstep_controller_rig(ros_context, group)
        glitch = 20
        for k in range(40):
            if k == glitch:
                feed(group, peer, ctrl, k, outlier, states[k][1])
                assert ctrl.rejected_states == 1
            feed(group, peer, ctrl, k, states[k][0], states[k][1])
            spin_until(
                group.executor, lambda k=k: len(peer.commands) == k + 1, WAIT_S, f'command {k}'
            )
        got = [c[0] for c in peer.commands]
    offline = Controller(cfg.controller)
    expected = [offline.step(k * DT_NS / 1e9, states[k], DT_NS / 1e9).v for k in range(40)]
    assert got == expected, 'the outlier changed the commands'
    assert ctrl.rejected_states == 1 and ctrl.resets.resets == 0


def test_controller_accepts_a_new_level_after_one_sample(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        peer, ctrl = lockstep_controller_rig(ros_context, group)
        feed(group, peer, ctrl, 0, 0.5, 0.0)
        feed(group, peer, ctrl, 1, 5.0, 0.0)  # a jump: rejected, kept as candidate
        assert ctrl.rejected_states == 1
        feed(group, peer, ctrl, 2, 5.001, 0.0)  # confirms the new level
        assert ctrl.rejected_states == 1
        assert ctrl.latest is not None and ctrl.latest.position == 5.001


def test_controller_resets_a_diverged_adaptive_state_and_resumes(ros_context: Context) -> None:
    cfg = load_run_config()
    states = simulate(cfg, 0.05).state
    with NodeGroup(ros_context) as group:
        peer, ctrl = lockstep_controller_rig(ros_context, group)
        log = record_logger(ctrl)
        for k in range(10):
            feed(group, peer, ctrl, k, states[k][0], states[k][1])
        spin_until(group.executor, lambda: len(peer.commands) == 10, WAIT_S, '10 commands')
        ctrl.controller.state.theta[0] = 1e300  # corrupt theta_hat in the law's state
        feed(group, peer, ctrl, 10, states[10][0], states[10][1])
        spin_until(group.executor, lambda: len(peer.commands) == 11, WAIT_S, 'command 10')
        assert peer.commands[10] == [ctrl.config.safe_command]
        assert ctrl.resets.resets == 1
        assert any('adaptive state reset' in m for m in log.messages('error'))
        for k in range(11, 20):
            feed(group, peer, ctrl, k, states[k][0], states[k][1])
        spin_until(group.executor, lambda: len(peer.commands) == 20, WAIT_S, '20 commands')
    fresh = Controller(cfg.controller)
    expected = [fresh.step(k * DT_NS / 1e9, states[k], DT_NS / 1e9).v for k in range(11, 20)]
    assert [c[0] for c in peer.commands[11:]] == expected, 'control did not resume from reset'
    assert ctrl.resets.resets == 1
    assert all(abs(c[0]) <= ctrl.config.command_limit for c in peer.commands)


# -- (4) one commander, one command per state ----------------------------------------------
def test_lockstep_plant_applies_one_commander(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        peer, plant = lockstep_plant_rig(ros_context, group)
        other = Recorder(ros_context, publish_commands=True, name='second_controller')
        group.add(other)
        log = record_logger(plant)
        spin_until(
            group.executor,
            lambda: plant.command_sub.get_publisher_count() == 2,
            WAIT_S,
            'the second publisher',
        )
        send_and_settle(group, plant, peer, [1.0])  # the first valid command: the commander
        assert plant.timeline.steps == 1 and plant.gate.commander_name == '/test_controller'
        spin_until(group.executor, lambda: len(peer.states) == 2, WAIT_S, 'state 1')
        for _ in range(5):
            send_and_settle(group, plant, other, [2.0])
        assert plant.timeline.steps == 1 and plant.gate.foreign == 5
        assert any('second_controller' in m for m in log.messages('warning'))
        send_and_settle(group, plant, peer, [1.5])
        assert plant.timeline.steps == 2 and plant.held_command == 1.5


def test_lockstep_plant_named_commander(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        peer, plant = lockstep_plant_rig(ros_context, group, commander_node='/second_controller')
        other = Recorder(ros_context, publish_commands=True, name='second_controller')
        group.add(other)
        spin_until(
            group.executor,
            lambda: plant.command_sub.get_publisher_count() == 2,
            WAIT_S,
            'the second publisher',
        )
        send_and_settle(group, plant, peer, [1.0])
        assert plant.timeline.steps == 0 and plant.gate.foreign == 1
        send_and_settle(group, plant, other, [2.0])
        assert plant.timeline.steps == 1 and plant.gate.commander_name == '/second_controller'


def test_lockstep_burst_advances_one_step_per_state(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        peer, plant = lockstep_plant_rig(ros_context, group)
        for _ in range(50):  # all published before the plant takes any
            peer.send_command([0.5])
        spin_until(group.executor, lambda: plant.commands_received >= 50, WAIT_S, 'the burst')
        spin_for(group.executor, 0.05)
        assert plant.timeline.steps == 1, f'a burst of 50 advanced {plant.timeline.steps} steps'
        assert plant.gate.stale == 49
        assert [s[0] for s in peer.states] == [0, DT_NS]


# -- (5) use_sim_time in the plant ----------------------------------------------------------
def test_plant_with_use_sim_time_steps_in_lockstep(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        peer, plant = lockstep_plant_rig(ros_context, group, use_sim_time=True)
        assert '/clock' not in [s.topic_name for s in plant.subscriptions]
        send_and_settle(group, plant, peer, [0.5])
        spin_until(group.executor, lambda: len(peer.states) == 2, WAIT_S, 'state 1')
        assert [s[0] for s in peer.states] == [0, DT_NS] and peer.clock_ns[:2] == [0, DT_NS]
        result = plant.set_parameters([Parameter('use_sim_time', value=False)])[0]
        assert not result.successful and 'time source' in result.reason


def test_plant_realtime_with_use_sim_time_is_refused(ros_context: Context) -> None:
    with pytest.raises(ConfigError, match='use_sim_time'):
        PlantNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('mode', value='realtime'),
            ],
        )


# -- (8) a restarted controller in lockstep --------------------------------------------------
def test_lockstep_plant_resumes_with_a_restarted_controller(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        recorder = Recorder(ros_context, joint_states=True, name='test_recorder')
        plant = PlantNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('lockstep_watch_period_s', value=0.05),
                Parameter('lockstep_republish_after_s', value=0.3),
            ],
        )
        log = record_logger(plant)
        first = ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('time_source', value='lockstep'),
            ],
        )
        group.add(recorder, plant, first)
        spin_until(group.executor, lambda: plant.timeline.steps >= 50, WAIT_S, '50 steps')
        group.executor.remove_node(first)
        group.nodes.remove(first)
        first.destroy_node()  # the controller dies
        spin_until(
            group.executor,
            lambda: any('is gone' in m for m in log.messages('warning')),
            WAIT_S,
            'the plant to notice the controller is gone',
        )
        k = plant.timeline.steps
        second = ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('time_source', value='lockstep'),
            ],
        )
        group.add(second)
        spin_until(
            group.executor,
            lambda: plant.timeline.steps >= k + 50,
            WAIT_S,
            'the plant to step with the restarted controller',
        )
        assert plant.watch.republished >= 1
        # The new controller started from the plant's state at t_k, not from t = 0.
        assert second.last_step_stamp_ns is not None and second.last_step_stamp_ns >= k * DT_NS
        assert any('publishing the current state again' in m for m in log.messages('warning'))
        stamps = sorted({s[0] for s in recorder.states})
        assert stamps == [i * DT_NS for i in range(len(stamps))], 'a step was skipped'


# -- (9) parameter files, integers, live sets --------------------------------------------------
@pytest.mark.parametrize(
    ('text', 'needle'),
    [
        pytest.param(None, 'cannot read parameter file', id='missing'),
        pytest.param(
            '/plant:\n  ros__parameters:\n    mode: [unclosed\n', 'not valid YAML', id='malformed'
        ),
        pytest.param('just text\n', 'must be a mapping', id='not-a-mapping'),
    ],
)
@pytest.mark.processes  # starts node processes
@pytest.mark.parametrize('module', ['hyst_sim.plant_node', 'adaptive_ctrl.controller_node'])
def test_bad_param_file_exits_2_cleanly(
    ros_domain_id: int, tmp_path: Path, module: str, text: str | None, needle: str
) -> None:
    path = tmp_path / 'params.yaml'
    if text is not None:
        path.write_text(text)
    proc = subprocess.run(
        [sys.executable, '-m', module, '--ros-args', '--params-file', str(path)],
        env=node_env(ros_domain_id),
        cwd=REPO_ROOT,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=30.0,
    )
    assert proc.returncode == 2, proc.stderr
    assert 'error: ' in proc.stderr and needle in proc.stderr, proc.stderr
    assert 'Traceback' not in proc.stderr and 'RCLError' not in proc.stderr, proc.stderr


def test_integers_for_doubles_are_accepted(ros_context: Context) -> None:
    plant = PlantNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('inertia_kg_m2', value=1),
            Parameter('initial_state', value=[1, 0]),
        ],
    )
    ctrl = ControllerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('gains_k', value=[5, 5]),
            Parameter('adaptation_beta', value=3),
        ],
    )
    try:
        assert plant.config.inertia_kg_m2 == 1.0
        assert plant.config.initial_state == (1.0, 0.0)
        assert ctrl.config.gains_k == (5.0, 5.0) and ctrl.config.adaptation_beta == 3.0
        result = ctrl.set_parameters([Parameter('adaptation_rho', value=1)])[0]
        assert result.successful, result.reason
        assert ctrl.get_parameter('adaptation_rho').value == 1.0
        assert ctrl._pending_config is not None and ctrl._pending_config.adaptation_rho == 1.0
    finally:
        plant.destroy_node()
        ctrl.destroy_node()


def test_live_sets_apply_exactly_what_succeeded(ros_context: Context) -> None:
    ctrl = ControllerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('use_sim_time', value=True),
            Parameter('time_source', value='lockstep'),
        ],
    )
    try:
        # Atomic: one bad value refuses the whole set, nothing changes.
        result = ctrl.set_parameters_atomically(
            [Parameter('gains_k', value=[20.0, 20.0]), Parameter('gains_a', value=[-1.0, 1.0])]
        )
        assert not result.successful
        assert ctrl._pending_config is None
        assert list(ctrl.get_parameter('gains_k').value) == [10.0, 10.0]
        # Non-atomic: each parameter on its own (ROS semantics); the node's effective config
        # is exactly its parameters afterwards, never a half-validated mixture.
        results = ctrl.set_parameters(
            [
                Parameter('gains_k', value=[20.0, 20.0]),
                Parameter('gains_a', value=[-1.0, 1.0]),
                Parameter('adaptation_rho', value=0.7),
            ]
        )
        assert [r.successful for r in results] == [True, False, True]
        pending = ctrl._pending_config
        assert pending is not None
        assert pending.gains_k == (20.0, 20.0) and pending.gains_a == (1.0, 1.0)
        assert pending.adaptation_rho == 0.7
        for name in ('gains_k', 'gains_a', 'adaptation_rho'):
            value = ctrl.get_parameter(name).value
            want = tuple(value) if not isinstance(value, float) else value
            assert getattr(pending, name) == want
        assert math.isfinite(pending.adaptation_beta)
    finally:
        ctrl.destroy_node()


@pytest.mark.processes  # starts node processes
def test_lockstep_resumes_after_controller_sigkill_across_processes(
    ros_context: Context, ros_domain_id: int, tmp_path: Path
) -> None:
    """SIGKILL the controller process mid-run, start a new one: the run goes on from t_k."""
    with NodeGroup(ros_context) as group:
        recorder = Recorder(ros_context, joint_states=True, name='test_recorder')
        group.add(recorder)
        fast = [
            '-p',
            'lockstep_watch_period_s:=0.1',
            '-p',
            'lockstep_republish_after_s:=0.5',
            '-p',
            'wait_for_subscribers:=2',
        ]
        plant = NodeProcess(
            'hyst_sim.plant_node', ['--ros-args', *fast], ros_domain_id, tmp_path, 'plant'
        )
        ctrl_args = ['--ros-args', '-p', 'use_sim_time:=true', '-p', 'time_source:=lockstep']
        first = NodeProcess(
            'adaptive_ctrl.controller_node', ctrl_args, ros_domain_id, tmp_path, 'controller1'
        )
        second = None
        try:
            spin_until(
                group.executor,
                lambda: len(recorder.states) >= 200,
                60.0,
                lambda: 'steps with the first controller\n' + plant.output(),
            )
            first.kill()
            group.executor.spin_once(timeout_sec=0.1)
            k = max(s[0] for s in recorder.states) // DT_NS
            second = NodeProcess(
                'adaptive_ctrl.controller_node', ctrl_args, ros_domain_id, tmp_path, 'controller2'
            )
            spin_until(
                group.executor,
                lambda: max(s[0] for s in recorder.states) >= (k + 200) * DT_NS,
                60.0,
                lambda: 'steps with the restarted controller\n' + plant.output() + second.output(),
            )
        finally:
            for p in (first, second, plant):
                if p is not None:
                    p.kill()
        log = plant.stderr()
        assert 'publishing the current state again' in log
        assert 'Traceback' not in log
        stamps = sorted({s[0] for s in recorder.states})
        assert stamps == [i * DT_NS for i in range(len(stamps))], 'a step was skipped'
