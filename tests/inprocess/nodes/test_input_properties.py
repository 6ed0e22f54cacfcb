"""
Property-based tests: any JointState and any Float64MultiArray against the live nodes.

Hypothesis draws every field freely (stamps over the whole int32/uint32 range, names, array
lengths, values including NaN, Inf and values near the largest double, layouts) and publishes
them to a lockstep controller or plant running in an rclpy executor on the test's own Context.
After each message: no crash, every output finite and within its configured bound, and the
node's count of rejected inputs equals what an independent oracle of the documented input
domains predicts. Derandomized and bounded, so the tests are deterministic and fast.
"""

from __future__ import annotations

import math
from typing import Any

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
from node_helpers import all_finite, DT_NS, NodeGroup, Recorder, spin_until
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.controller_node import ControllerNode
from hyst_sim.models.backlash import backlash_map
from hyst_sim.plant_node import PlantNode

WAIT_S = 10.0
JOINT = 'joint1'
EXAMPLES = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)

TEXT = st.text(
    alphabet=st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'), max_size=6
)
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
VALUES = st.one_of(
    ANY_FLOAT,
    st.floats(-2.0, 2.0),
    st.sampled_from(
        [0.0, -0.0, 1e6, -1e6, 1.7976931348623157e308, 5e-324, 100.0, 100.00000000000001]
    ),
)
INT32 = st.integers(-(2**31), 2**31 - 1)
UINT32 = st.integers(0, 2**32 - 1)


@st.composite
def joint_states(draw: st.DrawFn) -> JointState:
    """Return a JointState with every field drawn (lengths agree often, not always)."""
    msg = JointState()
    msg.header.stamp.sec = draw(st.one_of(INT32, st.integers(0, 3)))
    msg.header.stamp.nanosec = draw(st.one_of(UINT32, st.sampled_from([0, DT_NS, 999_999_999])))
    msg.header.frame_id = draw(TEXT)
    names = draw(st.lists(st.one_of(st.just(JOINT), TEXT), max_size=4))
    msg.name = names
    n = len(names)
    for field in ('position', 'velocity', 'effort'):
        length = draw(st.one_of(st.just(n), st.integers(0, 5)))
        setattr(msg, field, draw(st.lists(VALUES, min_size=length, max_size=length)))
    return msg


@st.composite
def near_valid_states(draw: st.DrawFn) -> JointState:
    """Return a mostly valid JointState (the joint present, lengths agree, small values)."""
    msg = JointState()
    msg.header.stamp.sec = draw(st.integers(0, 2))
    msg.header.stamp.nanosec = DT_NS * draw(st.integers(0, 999))
    names = draw(st.permutations([JOINT] + draw(st.lists(TEXT, max_size=2))))
    msg.name = names
    for field in ('position', 'velocity', 'effort'):
        setattr(
            msg,
            field,
            draw(
                st.lists(
                    st.one_of(st.floats(-2.0, 2.0), VALUES),
                    min_size=len(names),
                    max_size=len(names),
                )
            ),
        )
    return msg


@st.composite
def commands(draw: st.DrawFn) -> Float64MultiArray:
    """Return a Float64MultiArray with every field drawn (one value often, not always)."""
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=draw(TEXT), size=draw(UINT32), stride=draw(UINT32))
        for _ in range(draw(st.integers(0, 2)))
    ]
    msg.layout.data_offset = draw(UINT32)
    length = draw(st.one_of(st.just(1), st.integers(0, 3)))
    msg.data = draw(
        st.lists(st.one_of(VALUES, st.floats(-50.0, 50.0)), min_size=length, max_size=length)
    )
    return msg


class StateOracle:
    """The documented input domain of the controller's joint state, kept independently."""

    def __init__(self, cfg: ControllerConfig) -> None:
        """Start with no accepted sample."""
        self.cfg = cfg
        self.accepted: float | None = None
        self.candidate: float | None = None

    def accepts(self, msg: JointState) -> tuple[bool, int | None]:
        """Return (accepted, stamp ns) and update the jump reference like the node must."""
        names = list(msg.name)
        if (
            JOINT not in names
            or len(msg.position) != len(names)
            or len(msg.velocity) != len(names)
        ):
            return False, None
        i = names.index(JOINT)
        q, dq = msg.position[i], msg.velocity[i]
        if not (math.isfinite(q) and math.isfinite(dq)):
            return False, None
        sec, nsec = msg.header.stamp.sec, msg.header.stamp.nanosec
        if sec < 0 or nsec >= 1_000_000_000:
            return False, None
        cfg = self.cfg
        if abs(q) > cfg.state_position_limit_rad or abs(dq) > cfg.state_velocity_limit_rad_s:
            return False, None
        jump = cfg.state_max_jump_rad
        if (
            self.accepted is not None
            and abs(q - self.accepted) > jump
            and not (self.candidate is not None and abs(q - self.candidate) <= jump)
        ):
            self.candidate = q
            return False, None
        self.accepted, self.candidate = q, None
        return True, sec * 1_000_000_000 + nsec


def test_controller_survives_any_joint_state(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        peer = Recorder(ros_context, commands=True, publish_states=True, name='test_plant')
        ctrl = ControllerNode(
            context=ros_context,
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
        oracle = StateOracle(ctrl.config)
        expected = {'rejected': 0, 'steps': 0}
        last_stamp: list[int | None] = [None]

        @EXAMPLES
        @given(msg=st.one_of(joint_states(), near_valid_states()))
        def check(msg: JointState) -> None:
            n = ctrl.states_received
            peer.state_pub.publish(msg)
            spin_until(
                group.executor,
                lambda: ctrl.states_received == n + 1,
                WAIT_S,
                'the controller to take the state',
            )
            ok, stamp = oracle.accepts(msg)
            if not ok:
                expected['rejected'] += 1
            elif last_stamp[0] is None or stamp != last_stamp[0]:
                # A new stamp (later, or earlier: time went back, the controller resets).
                expected['steps'] += 1
                last_stamp[0] = stamp
            assert ctrl.rejected_states == expected['rejected']
            assert ctrl.commands_published == expected['steps']

        check()
        spin_until(
            group.executor,
            lambda: len(peer.commands) == ctrl.commands_published,
            WAIT_S,
            'every command',
        )
    values = [c[0] for c in peer.commands]
    assert all(len(c) == 1 for c in peer.commands)
    assert all_finite(values), 'a non-finite command left the controller'
    assert all(abs(v) <= ctrl.config.command_limit for v in values)
    print(
        f'{expected["rejected"]} states rejected, {expected["steps"]} steps, '
        f'{ctrl.resets.resets} resets'
    )


def test_plant_survives_any_command(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        peer = Recorder(
            ros_context,
            joint_states=True,
            clock=True,
            publish_commands=True,
            name='test_controller',
        )
        plant = PlantNode(context=ros_context)
        group.add(peer, plant)
        spin_until(group.executor, lambda: len(peer.states) == 1, WAIT_S, 'the state at t = 0')
        cfg = plant.config
        params = cfg.hysteresis_params()
        expected = {'rejected': 0, 'steps': 0}

        def acceptable(data: Any) -> bool:
            if len(data) != 1 or not math.isfinite(data[0]) or abs(data[0]) > cfg.command_limit:
                return False
            u = backlash_map(params, plant.sim.u, plant.sim.v, float(data[0]))
            return math.isfinite(u) and abs(u) <= cfg.torque_limit_n_m

        @EXAMPLES
        @given(msg=commands())
        def check(msg: Float64MultiArray) -> None:
            n = plant.commands_received
            ok = acceptable(msg.data)
            peer.command_pub.publish(msg)  # type: ignore[union-attr]
            spin_until(
                group.executor,
                lambda: plant.commands_received == n + 1,
                WAIT_S,
                'the plant to take the command',
            )
            if ok:
                expected['steps'] += 1
            else:
                expected['rejected'] += 1
            assert plant.rejected_commands == expected['rejected']
            assert plant.timeline.steps == expected['steps'], 'one step per valid command'
            assert all_finite(list(plant.sim.state)) and math.isfinite(plant.sim.u)

        check()
        spin_until(
            group.executor,
            lambda: len(peer.states) == expected['steps'] + 1,
            WAIT_S,
            'every state',
        )
    assert [s[0] for s in peer.states] == [k * DT_NS for k in range(len(peer.states))]
    for _, names, pos, vel, eff in peer.states:
        assert names == [cfg.joint_name]
        assert all_finite(pos + vel + eff)
        assert abs(eff[0]) <= cfg.torque_limit_n_m
    assert plant.gate.foreign == 0 and plant.gate.stale == 0
    print(f'{expected["rejected"]} commands rejected, {expected["steps"]} applied')
