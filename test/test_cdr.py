"""The bytes the nodes publish and take (JointState, the commands, Clock, DiagnosticArray),
read back by rclpy's own deserializer (the rmw's) and by an independent one (rosbags).

They are not compared with rclpy's serialize_message byte for byte: that leaves the padding
uninitialised and sizes the buffer by an estimate, so its tail holds a few stray bytes.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from piezo_ros.core.cdr import (JointStateDecoder, JointStateEncoder, clock, decode_float64,
                                decode_float64_multi_array, decode_joint_state,
                                diagnostic_array, float64_multi_array)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
NAMES = st.lists(st.text(st.characters(codec='utf-8', exclude_characters='\x00'), max_size=9),
                 max_size=5)
FLOATS = st.floats(allow_nan=False, width=64)


def message(names, frame_id, t_ns, arrays) -> JointState:
    msg = JointState(name=list(names))
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    msg.position, msg.velocity, msg.effort = (a.tolist() for a in arrays)
    return msg


@settings(max_examples=300, deadline=None)
@given(names=NAMES, frame_id=st.text(st.characters(codec='utf-8', exclude_characters='\x00'),
                                     max_size=7),
       t_ns=st.integers(0, 2**31 * 1_000_000_000 - 1), data=st.data())
def test_encoder_reads_back_through_the_rmw(names, frame_id, t_ns, data):
    # each field empty or one value per joint, as the stage fills them; every alignment case
    arrays = [np.array(data.draw(st.sampled_from([[], data.draw(
        st.lists(FLOATS, min_size=len(names), max_size=len(names)))]))) for _ in range(3)]
    encoder = JointStateEncoder(names, frame_id)
    encoder.encode(12345, *(np.full(len(a), 7.0) for a in arrays))  # the layout, reused
    raw = encoder.encode(t_ns, *arrays)
    expected = message(names, frame_id, t_ns, arrays)
    assert deserialize_message(raw, JointState) == expected
    stamp, decoded_names, decoded = decode_joint_state(raw)
    assert stamp == t_ns and decoded_names == list(names)
    for a, b in zip(arrays, decoded):
        np.testing.assert_array_equal(a, b)


def test_another_library_reads_the_bytes():
    """rosbags decodes the stage's bytes, and checks that no more than padding is left."""
    names = ['x', 'y', 'theta_z']
    arrays = [np.array([1e-6, -2.5e-6, 3.0]), np.array([0.1, 0.2, 0.3]), np.array([80.0, 0, 1])]
    raw = JointStateEncoder(names).encode(1_700_000_000_123_456_789, *arrays)
    msg = TYPESTORE.deserialize_cdr(raw, 'sensor_msgs/msg/JointState')
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert msg.name == names
    for a, b in zip(arrays, (msg.position, msg.velocity, msg.effort)):
        np.testing.assert_array_equal(a, b)


@settings(max_examples=200, deadline=None)
@given(stream=st.lists(st.tuples(st.sampled_from([('a', 'b'), ('c', 'd'), ('a', 'bc')]),
                                 st.sampled_from(['', 'f']),
                                 st.sampled_from([(2, 0, 0), (0, 0, 2), (2, 2, 2), (0, 0, 0)]),
                                 st.integers(0, 2**31 * 1_000_000_000 - 1), FLOATS),
                       min_size=1, max_size=12))
def test_a_stream_decoder_reads_every_layout_that_comes(stream):
    """The decoder reuses the last message's layout: messages that share its length but
    not its names, frame or array sizes must still decode as sent (and as the rmw reads
    the bytes)."""
    decoder = JointStateDecoder()
    for names, frame_id, sizes, t_ns, value in stream:
        arrays = [np.full(n, value) + np.arange(n) for n in sizes]
        raw = JointStateEncoder(names, frame_id).encode(t_ns, *arrays)
        stamp, decoded_names, decoded = decoder(raw)
        assert deserialize_message(raw, JointState) == message(names, frame_id, t_ns, arrays)
        assert stamp == t_ns and decoded_names == list(names)
        for a, b in zip(arrays, decoded):
            np.testing.assert_array_equal(a, b)


@settings(max_examples=200, deadline=None)
@given(values=st.lists(FLOATS, max_size=6), t_ns=st.integers(0, 2**31 * 1_000_000_000 - 1))
def test_the_command_and_clock_bytes_read_back_through_the_rmw_and_rosbags(values, t_ns):
    raw = float64_multi_array(np.array(values))
    msg = deserialize_message(raw, Float64MultiArray)
    assert msg.data.tolist() == values and not msg.layout.dim and msg.layout.data_offset == 0
    assert TYPESTORE.deserialize_cdr(raw, 'std_msgs/msg/Float64MultiArray').data.tolist() == \
        values
    stamp = deserialize_message(clock(t_ns), Clock).clock
    assert stamp.sec * 1_000_000_000 + stamp.nanosec == t_ns
    other = TYPESTORE.deserialize_cdr(clock(t_ns), 'rosgraph_msgs/msg/Clock').clock
    assert (other.sec, other.nanosec) == (stamp.sec, stamp.nanosec)


def test_a_cut_message_after_a_whole_one_is_refused_not_misread():
    """With the last layout kept, a message cut short anywhere still raises (the controller
    counts it as undecodable) instead of yielding what the buffer happens to hold."""
    import struct

    whole = JointStateEncoder(['a', 'b']).encode(5, np.ones(2), np.ones(2), np.ones(2))
    for cut in range(len(whole)):
        decoder = JointStateDecoder()
        decoder(whole)
        with pytest.raises((struct.error, ValueError, IndexError)):
            decoder(whole[:cut])


LABELS = st.text(st.characters(codec='utf-8', exclude_characters='\x00'), max_size=6)


@settings(max_examples=200, deadline=None)
@given(values=st.lists(FLOATS, max_size=5), value=FLOATS, offset=st.integers(0, 2**32 - 1),
       dims=st.lists(st.tuples(LABELS, st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1)),
                     max_size=3), little=st.booleans())
def test_the_stage_reads_commands_as_rmw_and_rosbags_write_them(
        values, value, offset, dims, little):
    """Any layout (read past), either byte order: rosbags writes big-endian too."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64, MultiArrayDimension, MultiArrayLayout

    layout = MultiArrayLayout(dim=[MultiArrayDimension(label=lb, size=n, stride=k)
                                   for lb, n, k in dims], data_offset=offset)
    raw = serialize_message(Float64MultiArray(layout=layout, data=values))
    assert decode_float64_multi_array(raw).tolist() == values
    assert decode_float64(serialize_message(Float64(data=value))) == value
    t = TYPESTORE.types
    other = t['std_msgs/msg/Float64MultiArray'](layout=t['std_msgs/msg/MultiArrayLayout'](
        dim=[t['std_msgs/msg/MultiArrayDimension'](label=lb, size=n, stride=k)
             for lb, n, k in dims], data_offset=offset), data=np.array(values, float))
    raw = TYPESTORE.serialize_cdr(other, 'std_msgs/msg/Float64MultiArray', little_endian=little)
    assert decode_float64_multi_array(bytes(raw)).tolist() == values  # bytes, as rclpy gives
    raw = TYPESTORE.serialize_cdr(t['std_msgs/msg/Float64'](data=value), 'std_msgs/msg/Float64',
                                  little_endian=little)
    assert decode_float64(bytes(raw)) == value


TEXT = st.text(st.characters(codec='utf-8', exclude_characters='\x00'), max_size=9)


@settings(max_examples=300, deadline=None)
@given(t_ns=st.integers(0, 2**31 * 1_000_000_000 - 1), level=st.integers(0, 3),
       texts=st.tuples(TEXT, TEXT, TEXT),
       values=st.dictionaries(TEXT, st.one_of(TEXT, st.integers(), FLOATS), max_size=6))
def test_the_diagnostics_bytes_read_back_through_the_rmw_and_rosbags(
        t_ns, level, texts, values):
    """Every string length (so every padding), empty fields and non-ASCII text."""
    name, message_text, hardware_id = texts
    raw = diagnostic_array(t_ns, level, name, message_text, hardware_id, values)
    expected = DiagnosticArray(status=[DiagnosticStatus(
        level=bytes([level]), name=name, message=message_text, hardware_id=hardware_id,
        values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])])
    expected.header.stamp.sec, expected.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    assert deserialize_message(raw, DiagnosticArray) == expected
    other = TYPESTORE.deserialize_cdr(raw, 'diagnostic_msgs/msg/DiagnosticArray')
    assert (other.header.stamp.sec, other.header.stamp.nanosec) == divmod(t_ns, 1_000_000_000)
    (status,) = other.status
    assert (status.level, status.name, status.message, status.hardware_id) == (level, *texts)
    assert {kv.key: kv.value for kv in status.values} == {k: str(v) for k, v in values.items()}
