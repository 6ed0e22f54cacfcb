"""hyst_node_common.cdr against rclpy's own serialization (both directions, fuzzed)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from hyst_node_common.cdr import (
    ArrayPrefix,
    decode_joint_state,
    encode_float64_multi_array,
    encode_joint_state,
    JointStatePrefix,
)

names = st.text(st.characters(codec='utf-8', exclude_characters='\x00'), max_size=12)
finite = st.floats(allow_nan=False, allow_infinity=False)
anyfloat = st.floats(allow_nan=True, allow_infinity=True)
stamps = st.integers(0, 2**31 * 10**9 - 1)


def same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@settings(max_examples=200, deadline=None)
@given(names, stamps, anyfloat, anyfloat, anyfloat)
def test_one_joint_prefix_is_read_by_rclpy(
    joint: str, stamp_ns: int, q: float, dq: float, u: float
) -> None:
    data = JointStatePrefix(joint).encode(stamp_ns, q, dq, u)
    assert data == encode_joint_state(stamp_ns, '', [joint], [q], [dq], [u])
    msg = deserialize_message(data, JointState)
    assert list(msg.name) == [joint]
    assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp_ns
    for got, want in zip((msg.position[0], msg.velocity[0], msg.effort[0]), (q, dq, u)):
        assert same(got, want)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(names, max_size=4),
    names,
    stamps,
    st.lists(finite, max_size=5),
    st.lists(finite, max_size=5),
    st.lists(finite, max_size=5),
)
def test_joint_state_both_ways(
    joints: list[str],
    frame: str,
    stamp_ns: int,
    position: list[float],
    velocity: list[float],
    effort: list[float],
) -> None:
    msg = JointState(name=joints, position=position, velocity=velocity, effort=effort)
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    fields = decode_joint_state(serialize_message(msg))
    assert fields is not None
    assert (fields.sec, fields.nanosec) == divmod(stamp_ns, 10**9)
    assert fields.names == joints
    assert list(fields.position) == position and list(fields.velocity) == velocity
    assert list(fields.effort) == effort
    back = deserialize_message(
        encode_joint_state(stamp_ns, frame, joints, position, velocity, effort), JointState
    )
    assert back.header.frame_id == frame and list(back.name) == joints
    assert list(back.position) == position and list(back.effort) == effort


def test_what_cannot_be_decoded_is_none() -> None:
    good = serialize_message(JointState(name=['joint1'], position=[1.0], velocity=[2.0]))
    assert decode_joint_state(good) is not None
    assert decode_joint_state(good[:-5]) is None  # truncated
    assert decode_joint_state(b'\x00\x00' + good[2:]) is None  # big-endian encapsulation
    assert decode_joint_state(b'') is None


@settings(max_examples=100, deadline=None)
@given(st.lists(anyfloat, min_size=1, max_size=30), names)
def test_float64_multi_array_layouts(values: list[float], label: str) -> None:
    plain = deserialize_message(encode_float64_multi_array(values), Float64MultiArray)
    assert len(plain.layout.dim) == 0
    assert all(same(a, b) for a, b in zip(plain.data, values)) and len(plain.data) == len(values)
    if label:
        data = ArrayPrefix(len(values), label).encode(values)
        msg = deserialize_message(data, Float64MultiArray)
        dim = msg.layout.dim[0]
        assert (dim.label, dim.size, dim.stride) == (label, len(values), len(values))
        assert all(same(a, b) for a, b in zip(msg.data, values))
        ref = Float64MultiArray(data=values)
        ref.layout.dim = [MultiArrayDimension(label=label, size=len(values), stride=len(values))]
        assert len(serialize_message(ref)) == len(data)
