"""
Bad inputs never reach the numerics: plant command checks and watchdog, controller checks.

The plant's command validation and realtime watchdog; the controller's state validation,
lockstep stepping and state timeout.

The test node stands in for the peer (controller or plant) and publishes what it likes.
Timeouts are shortened through parameter overrides; every wait is bounded.
"""

from __future__ import annotations

from collections.abc import Callable
import math
import time

from node_helpers import (
    all_finite,
    DT_NS,
    NodeGroup,
    record_logger,
    Recorder,
    spin_for,
    spin_sending,
    spin_until,
)
import pytest
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from adaptive_ctrl.controller_node import ControllerNode
from hyst_sim.plant_node import PlantNode

NAN, INF = float('nan'), float('inf')
BAD_COMMANDS = [
    pytest.param([NAN], id='nan'),
    pytest.param([INF], id='inf'),
    pytest.param([-INF], id='-inf'),
    pytest.param([1.0, 2.0], id='two-values'),
    pytest.param([], id='empty'),
]
BAD_COMMAND_VALUES = [p.values[0] for p in BAD_COMMANDS]
WAIT_S = 10.0


def watch_actuator(plant: PlantNode) -> list[float]:
    """Record every input that reaches the plant's hysteresis (wraps the simulator's ``step``)."""
    seen: list[float] = []
    sim = plant.sim
    inner = sim.step

    def step(v: float, t_s: float, dt_s: float) -> float:
        seen.append(v)
        return inner(v, t_s, dt_s)

    sim.step = step  # type: ignore[method-assign]
    return seen


def assert_plant_finite(plant: PlantNode, seen: list[float]) -> None:
    """Assert that the plant state, its u and every hysteresis input so far are finite."""
    assert all_finite(seen), f'non-finite hysteresis input: {seen}'
    assert all_finite(list(plant.sim.state)), plant.sim.state
    assert math.isfinite(plant.sim.u)


# -- plant ---------------------------------------------------------------------------------
def test_plant_lockstep_rejects_bad_commands(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        executor = group.executor
        peer = Recorder(
            ros_context,
            joint_states=True,
            clock=True,
            publish_commands=True,
            name='test_controller',
        )
        plant = PlantNode(context=ros_context)
        assert plant.config.mode == 'lockstep'
        seen = watch_actuator(plant)
        group.add(peer, plant)
        spin_until(executor, lambda: len(peer.states) == 1, WAIT_S, 'the state at t = 0')

        def reject_all(held: float, step: int) -> None:
            for data in BAD_COMMAND_VALUES:
                n = plant.rejected_commands + 1
                peer.send_command(data)
                spin_until(
                    executor,
                    lambda n=n: plant.rejected_commands == n,  # type: ignore[misc]
                    WAIT_S,
                    f'the rejection of {data}',
                )
                assert plant.held_command == held
                assert plant.timeline.steps == step, f'{data} advanced the plant'
                assert_plant_finite(plant, seen)
            spin_for(executor, 0.05)
            assert len(peer.states) == step + 1, 'a rejected command produced a state'

        reject_all(held=0.0, step=0)
        assert seen == []
        peer.send_command([0.7])
        spin_until(executor, lambda: len(peer.states) == 2, WAIT_S, 'the state after 0.7')
        assert plant.held_command == 0.7 and plant.timeline.steps == 1 and seen == [0.7]
        reject_all(held=0.7, step=1)
        assert seen == [0.7]
        peer.send_command([-0.3])
        spin_until(executor, lambda: len(peer.states) == 3, WAIT_S, 'the state after -0.3')
        assert seen == [0.7, -0.3]
        assert plant.rejected_commands == 2 * len(BAD_COMMAND_VALUES)
        assert plant.commands_applied == 2
        assert [s[0] for s in peer.states] == [0, DT_NS, 2 * DT_NS]
        for _, _, pos, vel, eff in peer.states:
            assert all_finite(pos + vel + eff)
        assert_plant_finite(plant, seen)


def spin_sending_for(
    executor: SingleThreadedExecutor,
    send: Callable[[], None],
    duration_s: float,
    period_s: float = 0.01,
) -> None:
    """Spin for ``duration_s``, calling ``send()`` every ``period_s``."""
    end = time.monotonic() + duration_s
    spin_sending(
        executor,
        send,
        lambda: time.monotonic() > end,
        duration_s + 5.0,
        'the end of the sending period',
        period_s,
    )


def test_plant_realtime_rejects_bad_commands_and_watchdog(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        executor = group.executor
        peer = Recorder(
            ros_context, joint_states=True, publish_commands=True, name='test_controller'
        )
        plant = PlantNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('mode', value='realtime'),
                Parameter('command_timeout_s', value=0.05),
            ],
        )
        seen = watch_actuator(plant)
        group.add(peer, plant)

        # No command yet: the plant holds and publishes its initial state, integrating nothing.
        spin_until(executor, lambda: len(peer.states) >= 20, WAIT_S, '20 held states')
        assert seen == [] and plant.timeline.steps == 0
        assert {s[2][0] for s in peer.states} == {plant.config.initial_state[0]}

        # Bad commands: rejected, counted; they neither start the plant nor drive it.
        for data in BAD_COMMAND_VALUES:
            n = plant.rejected_commands + 1
            peer.send_command(data)
            spin_until(
                executor,
                lambda n=n: plant.rejected_commands == n,  # type: ignore[misc]
                WAIT_S,
                f'the rejection of {data}',
            )
            assert plant.held_command == 0.0
        assert seen == [] and plant.timeline.steps == 0
        assert_plant_finite(plant, seen)

        # Valid commands: t = 0, the command drives the plant.
        spin_sending(
            executor,
            lambda: peer.send_command([0.4]),
            lambda: not plant.gate.watchdog_active and 0.4 in seen,
            WAIT_S,
            'the start by valid commands',
        )
        assert plant.gate.trips == 0
        assert plant.held_command == 0.4
        # Bad commands among valid ones: rejected, the valid ones keep driving.
        for data in BAD_COMMAND_VALUES:
            n = plant.rejected_commands + 1
            peer.send_command(data)
            peer.send_command([0.4])
            spin_until(
                executor,
                lambda n=n: plant.rejected_commands == n,  # type: ignore[misc]
                WAIT_S,
                f'the rejection of {data}',
            )
            assert plant.held_command == 0.4
        assert set(seen) <= {0.0, 0.4}
        assert_plant_finite(plant, seen)

        # Commands stop: after command_timeout_s the watchdog commands zero again.
        spin_sending(
            executor,
            lambda: peer.send_command([0.4]),
            lambda: not plant.gate.watchdog_active,
            WAIT_S,
            'valid commands to drive',
        )
        trips = plant.gate.trips
        spin_until(
            executor,
            lambda: plant.gate.trips == trips + 1,
            WAIT_S,
            'the watchdog to trip after the commands stopped',
        )
        assert plant.gate.watchdog_active
        n_seen = len(seen)
        spin_until(executor, lambda: len(seen) >= n_seen + 20, WAIT_S, '20 more ticks')
        assert set(seen[n_seen:]) == {0.0}, 'the watchdog did not command zero'

        # Commands return: released again.
        spin_sending(
            executor,
            lambda: peer.send_command([-0.2]),
            lambda: not plant.gate.watchdog_active and -0.2 in seen,
            WAIT_S,
            'the watchdog release by returning commands',
        )
        assert plant.held_command == -0.2
        assert plant.rejected_commands == 2 * len(BAD_COMMAND_VALUES)
        assert_plant_finite(plant, seen)
        for _, _, pos, vel, eff in peer.states:
            assert all_finite(pos + vel + eff)


def test_plant_realtime_bad_publisher_first_does_not_take_the_arm(ros_context: Context) -> None:
    # A publisher whose commands are all invalid speaks first: it is rejected, chooses no
    # commander, and the controller that commands next is applied (it was foreign for good).
    with NodeGroup(ros_context) as group:
        executor = group.executor
        bad = Recorder(ros_context, publish_commands=True, name='bad_publisher')
        peer = Recorder(
            ros_context, joint_states=True, publish_commands=True, name='test_controller'
        )
        plant = PlantNode(
            context=ros_context, parameter_overrides=[Parameter('mode', value='realtime')]
        )
        seen = watch_actuator(plant)
        group.add(bad, peer, plant)
        spin_until(executor, lambda: len(peer.states) >= 5, WAIT_S, 'held states')
        for n, data in enumerate(BAD_COMMAND_VALUES, start=1):
            bad.send_command(data)
            spin_until(
                executor,
                lambda n=n: plant.rejected_commands == n,  # type: ignore[misc]
                WAIT_S,
                f'the rejection of {data}',
            )
        assert plant.gate.commander_gid is None and plant.gate.foreign == 0
        spin_sending(
            executor,
            lambda: peer.send_command([0.3]),
            lambda: 0.3 in seen and plant.gate.commander_name == '/test_controller',
            WAIT_S,
            'the controller applied and named',
        )
        bad.send_command([0.9])  # valid now, but another publisher's: foreign
        spin_until(executor, lambda: plant.gate.foreign == 1, WAIT_S, 'a foreign command')
        assert 0.9 not in seen and set(seen) <= {0.3}


# -- controller ----------------------------------------------------------------------------
BAD_STATES = [
    pytest.param(['joint1'], [NAN], [0.0], 'non-finite', id='nan-position'),
    pytest.param(['joint1'], [0.1], [INF], 'non-finite', id='inf-velocity'),
    pytest.param(['joint1'], [-INF], [NAN], 'non-finite', id='both-non-finite'),
    pytest.param(['joint2'], [0.1], [0.0], 'not in', id='missing-joint'),
    pytest.param([], [], [], 'not in', id='empty'),
    pytest.param(['joint1'], [0.1, 0.2], [0.0], 'lengths disagree', id='long-position'),
    pytest.param(['joint2', 'joint1'], [0.1], [0.0, 0.0], 'lengths disagree', id='short-position'),
    pytest.param(['joint1'], [0.1], [], 'lengths disagree', id='no-velocity'),
]
BAD_STATE_VALUES = [p.values for p in BAD_STATES]


@pytest.mark.filterwarnings(
    'ignore:overflow encountered:RuntimeWarning', 'ignore:invalid value encountered:RuntimeWarning'
)
def test_controller_ignores_bad_states(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        executor = group.executor
        peer = Recorder(ros_context, commands=True, publish_states=True, name='test_plant')
        ctrl = ControllerNode(context=ros_context)
        assert not ctrl.lockstep
        log = record_logger(ctrl)
        group.add(peer, ctrl)
        peer.send_state(None, ['joint1'], [0.3], [0.1])
        spin_until(executor, lambda: ctrl.latest is not None, WAIT_S, 'the first valid state')
        good = ctrl.latest
        assert good is not None and (good.position, good.velocity) == (0.3, 0.1)
        for i, (names, pos, vel, reason) in enumerate(BAD_STATE_VALUES):
            peer.send_state(None, names, pos, vel)
            spin_until(
                executor,
                lambda i=i: ctrl.rejected_states == i + 1,  # type: ignore[misc]
                WAIT_S,
                f'the rejection of names={names} position={pos} velocity={vel}',
            )
            assert ctrl.latest is good, f'{names}/{pos}/{vel} replaced the valid state'
            last_warning = log.messages('warning')[-1]
            assert 'ignored /joint_states' in last_warning and reason in last_warning, last_warning

        # Other joints, other order: accepted by name; other joints may even be NaN.
        peer.send_state(None, ['wrist', 'joint1', 'elbow'], [NAN, 0.25, 5.0], [1.0, -0.2, INF])
        spin_until(executor, lambda: ctrl.latest is not good, WAIT_S, 'the named joint state')
        assert ctrl.latest is not None
        assert (ctrl.latest.position, ctrl.latest.velocity) == (0.25, -0.2)
        assert ctrl.rejected_states == len(BAD_STATE_VALUES)

        # A finite state far beyond the bounds never reaches the control law (it used to
        # drive it to overflow): rejected and counted; commands stay finite and bounded.
        n_rej = ctrl.rejected_states
        peer.send_state(None, ['joint1'], [1e308], [-1e308])
        spin_until(
            executor,
            lambda: ctrl.rejected_states == n_rej + 1,
            WAIT_S,
            'the rejection of a state at 1e308',
        )
        assert 'state_position_limit_rad' in log.messages('warning')[-1]
        spin_sending_for(executor, lambda: peer.send_state(None, ['joint1'], [0.3], [0.1]), 0.1)
        assert ctrl.diverged_events == 0
        assert ctrl.commands_published > 0
        assert len(peer.commands) > 0
        assert all(len(c) == 1 for c in peer.commands)
        values = [c[0] for c in peer.commands]
        assert all_finite(values), 'a non-finite command was published'
        assert all(abs(v) <= ctrl.config.command_limit for v in values)
        assert any(v != ctrl.config.safe_command for v in values), 'control never ran'


def test_controller_lockstep_bad_state_takes_no_step(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        executor = group.executor
        peer = Recorder(
            ros_context, commands=True, publish_states=True, publish_clock=True, name='test_plant'
        )
        ctrl = ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('time_source', value='lockstep'),
            ],
        )
        group.add(peer, ctrl)
        spin_until(executor, lambda: ctrl.ready, WAIT_S, 'the controller to be ready')
        peer.send_state(0, ['joint1'], [0.5], [0.0], clock=True)
        spin_until(executor, lambda: len(peer.commands) == 1, WAIT_S, 'the command at t = 0')
        for i, (names, pos, vel, _) in enumerate(BAD_STATE_VALUES):
            peer.send_state(DT_NS, names, pos, vel, clock=True)
            spin_until(
                executor,
                lambda i=i: ctrl.rejected_states == i + 1,  # type: ignore[misc]
                WAIT_S,
                f'the rejection of {names}/{pos}/{vel}',
            )
        spin_for(executor, 0.05)
        assert len(peer.commands) == 1, 'a bad state made the controller step'
        peer.send_state(DT_NS, ['joint1'], [0.5], [0.01], clock=True)
        spin_until(executor, lambda: len(peer.commands) == 2, WAIT_S, 'the command at t = dt')
        # The same stamp again (a duplicate): no second step.
        peer.send_state(DT_NS, ['joint1'], [0.5], [0.01], clock=True)
        spin_for(executor, 0.05)
        assert len(peer.commands) == 2
        assert all_finite([c[0] for c in peer.commands])
        assert ctrl.last_step_stamp_ns == DT_NS


def test_controller_state_timeout_and_resume(ros_context: Context) -> None:
    safe = -0.25
    with NodeGroup(ros_context) as group:
        executor = group.executor
        peer = Recorder(ros_context, commands=True, publish_states=True, name='test_plant')
        ctrl = ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('state_timeout_s', value=0.1),
                Parameter('safe_command', value=safe),
            ],
        )
        log = record_logger(ctrl)
        group.add(peer, ctrl)

        def commands() -> list[float]:
            return [c[0] for c in peer.commands]

        def feed() -> None:
            peer.send_state(None, ['joint1'], [0.3], [0.1])

        # No state at all: the safe command, and a warning saying so.
        spin_until(executor, lambda: len(peer.commands) >= 10, WAIT_S, '10 commands')
        assert set(commands()) == {safe}
        assert ctrl.freshness.stale and ctrl.freshness.events == 1
        warnings = log.messages('warning')
        assert any(
            'stale' in w and 'none received' in w and f'safe command {safe}' in w for w in warnings
        ), warnings

        # Fresh state: control runs by itself.
        spin_sending(executor, feed, lambda: not ctrl.freshness.stale, WAIT_S, 'control to resume')
        n = len(peer.commands)
        spin_sending(
            executor,
            feed,
            lambda: len(peer.commands) >= n + 20,
            WAIT_S,
            '20 commands under control',
        )
        assert any(v != safe for v in commands()[n:]), 'no control command after fresh state'
        assert any('control resumed' in m for m in log.messages('info'))

        # The state stops: after state_timeout_s the safe command again, said so.
        n_stop = len(peer.commands)
        events = ctrl.freshness.events
        spin_until(
            executor,
            lambda: ctrl.freshness.events == events + 1,
            WAIT_S,
            'the state timeout after the state stopped',
        )

        def safe_since_stop() -> list[float]:
            after_stop = commands()[n_stop:]
            return after_stop[after_stop.index(safe) :] if safe in after_stop else []

        spin_until(
            executor,
            lambda: len(safe_since_stop()) >= 10,
            WAIT_S,
            '10 commands from the first safe command on',
        )
        assert set(safe_since_stop()) == {safe}, 'control ran on stale state'
        assert any('stale' in w and 's old' in w for w in log.messages('warning'))

        # Fresh state returns: resumed by itself.
        spin_sending(
            executor, feed, lambda: not ctrl.freshness.stale, WAIT_S, 'control to resume again'
        )
        n = len(peer.commands)
        spin_sending(
            executor,
            feed,
            lambda: len(peer.commands) >= n + 20,
            WAIT_S,
            '20 commands under control',
        )
        assert any(v != safe for v in commands()[n:])
        assert ctrl.freshness.events >= 2
        assert all_finite(commands())
        assert ctrl.rejected_states == 0


@pytest.mark.parametrize('age_from', ['stamp', 'receipt'])
def test_controller_realtime_states_held_up_on_the_way(
    ros_context: Context, age_from: str
) -> None:
    """
    A burst of old states after a cut (reliable QoS delivering what a link held up).

    ``state_age_from: stamp`` (the default) judges a state by its header stamp: the burst is
    late, counted, not used, and the safe command holds until fresh state; so is a state
    stamped ahead of the node's clock. ``receipt`` judges by arrival and takes the burst as
    fresh, which is why it is not the default.
    """
    safe = -0.25
    timeout_s = 0.1
    with NodeGroup(ros_context) as group:
        executor = group.executor
        peer = Recorder(ros_context, commands=True, publish_states=True, name='test_plant')
        ctrl = ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('state_timeout_s', value=timeout_s),
                Parameter('safe_command', value=safe),
                Parameter('state_age_from', value=age_from),
            ],
        )
        log = record_logger(ctrl)
        group.add(peer, ctrl)

        def feed() -> None:
            peer.send_state(None, ['joint1'], [0.3], [0.1])

        def commands() -> list[float]:
            return [c[0] for c in peer.commands]

        spin_sending(
            executor,
            feed,
            lambda: not ctrl.freshness.stale and ctrl.latest is not None,
            WAIT_S,
            'control to start',
        )
        # The "cut": no state; the controller goes stale.
        cut_ns = peer.get_clock().now().nanoseconds
        events = ctrl.freshness.events
        spin_until(executor, lambda: ctrl.freshness.events == events + 1, WAIT_S, 'the timeout')
        spin_for(executor, 0.6 - (peer.get_clock().now().nanoseconds - cut_ns) / 1e9)
        # The link returns: the 30 states published during the cut arrive at once, stamped
        # 0.3-0.6 s before now (all older than the timeout).
        n_before = len(peer.commands)
        for k in range(30):
            stamp = cut_ns + k * 10_000_000
            peer.send_state(stamp, ['joint1'], [0.3 + 0.001 * k], [0.1])
        spin_for(executor, 0.1)
        burst_commands = commands()[n_before:]
        assert burst_commands, 'no command published around the burst'
        if age_from == 'receipt':
            assert ctrl.late_states == 0
            assert any(v != safe for v in burst_commands), 'receipt mode took no state'
            return
        # A shallow history (realtime_input_depth): the newest of the burst arrive, the loop
        # drains them every period; never a backlog deeper than the history.
        depth = ctrl.config.realtime_input_depth
        late = ctrl.late_states
        assert depth <= late <= 30, late
        assert ctrl.rejected_states == 0
        assert ctrl.freshness.stale, 'the burst of old states ended the timeout'
        assert set(burst_commands) == {safe}, 'control ran on states held up on the way'
        assert any('late so far' in w and 'old on arrival' in w for w in log.messages('warning'))
        # A state stamped 1 s ahead of the node's clock: not used either.
        ahead = peer.get_clock().now().nanoseconds + 1_000_000_000
        peer.send_state(ahead, ['joint1'], [0.3], [0.1])
        spin_until(
            executor, lambda: ctrl.late_states == late + 1, WAIT_S, 'the state from the future'
        )
        assert ctrl.freshness.stale
        # Fresh state: control resumes by itself.
        n = len(peer.commands)
        spin_sending(executor, feed, lambda: not ctrl.freshness.stale, WAIT_S, 'control to resume')
        spin_sending(executor, feed, lambda: len(peer.commands) >= n + 20, WAIT_S, '20 commands')
        assert any(v != safe for v in commands()[n:])
        assert ctrl.late_states == late + 1
        assert all_finite(commands())


def test_controller_lockstep_resets_when_time_goes_back(ros_context: Context) -> None:
    """A plant restart (state time back to 0) resets the controller: step 0 again, exactly."""
    with NodeGroup(ros_context) as group:
        executor = group.executor
        peer = Recorder(
            ros_context, commands=True, publish_states=True, publish_clock=True, name='test_plant'
        )
        ctrl = ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('time_source', value='lockstep'),
            ],
        )
        log = record_logger(ctrl)
        group.add(peer, ctrl)
        spin_until(executor, lambda: ctrl.ready, WAIT_S, 'the controller to be ready')
        states = [(0.5 - 0.01 * k, 0.02 * k) for k in range(30)]
        for k, (q, dq) in enumerate(states):
            peer.send_state(k * DT_NS, ['joint1'], [q], [dq], clock=True)
            spin_until(
                executor,
                lambda k=k: len(peer.commands) == k + 1,  # type: ignore[misc]
                WAIT_S,
                f'the command of step {k}',
            )
        first_run = [c[0] for c in peer.commands]
        for k, (q, dq) in enumerate(states[:5]):
            peer.send_state(k * DT_NS, ['joint1'], [q], [dq], clock=True)
            spin_until(
                executor,
                lambda k=k: len(peer.commands) == 31 + k,  # type: ignore[misc]
                WAIT_S,
                f'the command of step {k} after the restart',
            )
        second_run = [c[0] for c in peer.commands[30:]]
        assert second_run == first_run[:5], 'the controller did not start over'
        assert any('went back' in w for w in log.messages('warning'))
