"""
Lockstep controller: one step per new state stamp, whatever the order of /clock and state.

A scripted peer stands in for the plant and publishes, step by step, the state before its
/clock, the clock before its state, a state twice, and a clock with no state. The controller
takes its sim time from the state stamps (it has no /clock subscription), so /clock must not
matter: it publishes exactly one command per distinct stamp, each equal to what an offline
controller computes from the same states.
"""

from __future__ import annotations

from node_helpers import DT_NS, NodeGroup, Recorder, spin_for, spin_until
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

from adaptive_ctrl.controller import Controller
from adaptive_ctrl.controller_node import ControllerNode
from hyst_lab.offline.params import load_run_config

WAIT_S = 20.0
JOINT = 'joint1'


def state_at(k: int) -> tuple[float, float]:
    """Return a made-up but smooth joint state for step k."""
    return 0.5 - 0.01 * k, -0.2 * k * 1e-1


def test_one_command_per_stamp_in_any_arrival_order(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        executor = group.executor
        peer = Recorder(
            ros_context,
            commands=True,
            publish_states=True,
            publish_clock=True,
            name='scripted_plant',
        )
        ctrl = ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('time_source', value='lockstep'),
            ],
        )
        group.add(peer, ctrl)
        spin_until(
            executor,
            lambda: ctrl.ready and peer.state_pub.get_subscription_count() > 0,
            WAIT_S,
            'discovery',
        )
        # Sim time comes from the state stamps: the controller takes no /clock of its own.
        assert '/clock' not in [s.topic_name for s in ctrl.subscriptions]

        def clock(k: int) -> None:
            peer.clock_pub.publish(Clock(clock=Time(nanoseconds=k * DT_NS).to_msg()))

        def state(k: int) -> None:
            q, dq = state_at(k)
            peer.send_state(k * DT_NS, ['other', JOINT], [9.0, q], [9.0, dq])

        script = [
            lambda: (clock(0), state(0)),  # clock first
            lambda: (state(1), clock(1)),  # state first
            lambda: (state(2), state(2), clock(2)),  # duplicate state
            lambda: (clock(3), clock(3), state(3)),  # duplicate clock
            lambda: (state(4),),  # state without its clock (yet)
            lambda: (clock(4), clock(5), state(5)),  # late clock, then the next step
        ]
        for k, act in enumerate(script):
            act()
            spin_until(
                executor,
                lambda k=k: len(peer.commands) >= k + 1,
                WAIT_S,
                f'the command of step {k}',
            )
        spin_for(executor, 0.3)  # anything extra would arrive now
        got = [c[0] for c in peer.commands]
    assert len(got) == len(script), f'expected one command per stamp, got {got}'
    offline = Controller(load_run_config().controller)
    expected = [
        offline.step(k * DT_NS / 1e9, state_at(k), DT_NS / 1e9).v for k in range(len(script))
    ]
    assert got == expected
