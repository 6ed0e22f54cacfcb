"""
``time_source: ros_timer``: the controller under an external simulator's ``/clock``.

A peer stands in for Gazebo with a joint_state_broadcaster: ``/clock`` at 1 kHz of sim time,
joint states at 250 Hz. The controller steps on a ROS sim-time timer at ``control_period_s``
with the newest state and the true elapsed time; its commands equal, to the last bit, those of
the same compiled kernel stepped offline with the same sampling. The messages go one at a time
(each waited for), so the order of clock and state is the test's, not the network's.
"""

from __future__ import annotations

import math

from node_helpers import NodeGroup, Recorder, spin_until
import numpy as np
import pytest
from rclpy.context import Context
from rclpy.parameter import Parameter

from adaptive_ctrl.controller import Controller
from adaptive_ctrl.controller_node import ControllerNode
from hyst_node_common.paramspec import ConfigError

CLOCK_PERIOD_NS = 1_000_000  # the simulator's /clock: 1 kHz
STATE_EVERY = 4  # joint states at 250 Hz
TICKS = 240
WAIT_S = 20.0


def trajectory(t_s: float) -> tuple[float, float]:
    """Return a smooth made-up joint motion (the simulator's arm): position, velocity."""
    return 0.5 * math.cos(3.0 * t_s), -1.5 * math.sin(3.0 * t_s)


def test_ros_timer_steps_on_the_external_clock_with_the_newest_state(
    ros_context: Context,
) -> None:
    with NodeGroup(ros_context) as group:
        executor = group.executor
        peer = Recorder(
            ros_context,
            commands=True,
            controller_state=True,
            publish_states=True,
            publish_clock=True,
            name='gazebo',
        )
        ctrl = ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('time_source', value='ros_timer'),
            ],
        )
        group.add(peer, ctrl)
        spin_until(executor, lambda: ctrl.ready, WAIT_S, 'the controller to be ready')
        sent: list[tuple[int, float, float]] = []  # (stamp ns, q, dq) of each joint state
        from rosgraph_msgs.msg import Clock

        for k in range(TICKS):
            stamp_ns = k * CLOCK_PERIOD_NS
            if k % STATE_EVERY == 0:
                q, dq = trajectory(stamp_ns / 1e9)
                n = ctrl.states_received
                peer.send_state(stamp_ns, ['joint1'], [q], [dq])
                sent.append((stamp_ns, q, dq))
                spin_until(
                    executor,
                    lambda n=n: ctrl.states_received == n + 1,  # type: ignore[misc]
                    WAIT_S,
                    f'the joint state of t = {stamp_ns / 1e9} s',
                )
            n_rows = len(peer.ctrl.rows)
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(stamp_ns, 1_000_000_000)
            assert peer.clock_pub is not None
            peer.clock_pub.publish(msg)
            if k == 0:
                continue  # the timer's first period ends at t = 1 ms
            spin_until(
                executor,
                lambda n_rows=n_rows: len(peer.ctrl.rows) == n_rows + 1,  # type: ignore[misc]
                WAIT_S,
                f'the control step at t = {stamp_ns / 1e9} s',
            )
        rows = peer.ctrl.rows
        assert len(rows) == TICKS - 1, 'one step per period of the external clock'
        assert ctrl.rejected_states == 0 and ctrl.late_states == 0 and not ctrl.freshness.stale

    # The offline loop: the same kernel, stepped at the controller's own step times with the
    # newest joint state at or before each and the elapsed time since the previous step.
    names = peer.ctrl.names
    t_col, v_col = names.index('time_s'), names.index('v')
    step_ns = [int(round(r[t_col] * 1e9)) for r in rows]
    # The controller's time starts at its first step (t = 1 ms of sim time).
    assert step_ns[0] == 0 and all(b - a == CLOCK_PERIOD_NS for a, b in zip(step_ns, step_ns[1:]))
    offline = Controller(ctrl.config)
    out = np.zeros(len(offline.field_names))
    x = np.zeros(2)
    expected = []
    for i, t_ns in enumerate(step_ns):
        sim_ns = t_ns + CLOCK_PERIOD_NS  # absolute sim time of the step
        stamp, q, dq = max((s for s in sent if s[0] <= sim_ns), key=lambda s: s[0])
        x[0], x[1] = q, dq
        dt_s = ctrl.dt_s if i == 0 else (t_ns - step_ns[i - 1]) / 1e9
        expected.append(offline.step_into(t_ns / 1e9, x, dt_s, out))
    got = [r[v_col] for r in rows]
    assert got == expected, 'the node did not step like the offline loop with this sampling'
    assert [c[0] for c in peer.commands[-len(got) :]] == got


@pytest.mark.parametrize(
    ('use_sim_time', 'source', 'hint'),
    [
        (True, 'realtime', "choose time_source 'ros_timer'"),
        (False, 'lockstep', 'needs use_sim_time'),
    ],
)
def test_time_source_and_use_sim_time_must_agree(
    ros_context: Context, use_sim_time: bool, source: str, hint: str
) -> None:
    with pytest.raises(ConfigError, match=hint):
        ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('use_sim_time', value=use_sim_time),
                Parameter('time_source', value=source),
            ],
        )
