"""
The lean executor's own pieces: the fast command decoder and the publisher-GID take.

The decoder must give exactly what rclpy's deserialize_message gives for every
std_msgs/Float64MultiArray it accepts (and decline the rest); a message taken with its GID
carries the GID that the publisher's endpoint info names.
"""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
from node_helpers import NodeGroup, Recorder, spin_until
from rclpy.context import Context
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from hyst_node_common.lean_executor import decode_float64_multi_array, gid_bytes
from hyst_node_common.topics import COMMAND_TOPIC

FLOATS = st.floats(allow_nan=True, allow_infinity=True)


def same(a: float, b: float) -> bool:
    """Return True for equal floats, NaN equal to NaN."""
    return a == b or (math.isnan(a) and math.isnan(b))


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(
    data=st.lists(FLOATS, max_size=6),
    offset=st.integers(0, 2**32 - 1),
    dims=st.lists(st.tuples(st.text(max_size=4), st.integers(0, 2**32 - 1)), max_size=2),
)
def test_decoder_equals_deserialize(
    data: list[float], offset: int, dims: list[tuple[str, int]]
) -> None:
    msg = Float64MultiArray(data=data)
    msg.layout.data_offset = offset
    msg.layout.dim = [MultiArrayDimension(label=label, size=n, stride=n) for label, n in dims]
    cdr = serialize_message(msg)
    fast = decode_float64_multi_array(cdr)
    if dims:
        assert fast is None  # the general path decodes layouts with dimensions
        return
    assert fast is not None
    ref = deserialize_message(cdr, Float64MultiArray)
    assert fast.layout.data_offset == ref.layout.data_offset and not fast.layout.dim
    assert len(fast.data) == len(ref.data)
    assert all(same(a, b) for a, b in zip(fast.data, ref.data))


def test_publisher_gid_reaches_the_plant(ros_context: Context) -> None:
    from hyst_sim.plant_node import PlantNode

    with NodeGroup(ros_context) as group:
        peer = Recorder(ros_context, joint_states=True, publish_commands=True, name='commander')
        plant = PlantNode(context=ros_context)
        group.add(peer, plant)
        spin_until(group.executor, lambda: len(peer.states) == 1, 10.0, 'the state at t = 0')
        peer.send_command([0.5])
        spin_until(group.executor, lambda: plant.timeline.steps == 1, 10.0, 'one step')
        endpoints = plant.get_publishers_info_by_topic(COMMAND_TOPIC)
        mine = [gid_bytes(e.endpoint_gid) for e in endpoints if e.node_name == 'commander']
        assert plant.gate.commander_gid is not None and [plant.gate.commander_gid] == mine
