"""The streaming process's setpoints as CDR bytes written in place, and the process itself."""

import os
import struct
import time

from builtin_interfaces.msg import Time
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import RosHarness
from trajectory_msgs.msg import JointTrajectory

from cp_ptp_planner.ros.conversions import setpoint_to_msg
from cp_ptp_planner.ros.setpoint_ring import ring_bytes, SetpointRing, SlotConsumer
from cp_ptp_planner.ros.setpoint_stream import SetpointGrid
from cp_ptp_planner.ros.stream_process import (
    PublishTrace, setpoint_publisher, SetpointCdrWriter, StreamProcess)

# Joint names: any length (the padding after each depends on it), non-ASCII (UTF-8 bytes
# are counted, not characters), no NUL (a CDR string ends at one).
_NAME = st.text(st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'),
                max_size=12)
# Values at the edges of float64: signed zeros, subnormals, the largest, infinities, NaN.
_VALUE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 5e-324, -5e-324, 2.2250738585072009e-308, 1.7976931348623157e308,
                     -1.7976931348623157e308, float('inf'), float('-inf')]))
_SEC = st.one_of(st.sampled_from([0, 1, 2**31 - 1]), st.integers(0, 2**31 - 1))
_NANOSEC = st.one_of(st.sampled_from([0, 1, 999_999_999]), st.integers(0, 999_999_999))


@st.composite
def _setpoints(draw, n):
    values = draw(st.lists(_VALUE, min_size=3 * n, max_size=3 * n))
    return np.array(values, dtype=float).reshape(3, n), draw(_SEC), draw(_NANOSEC)


@st.composite
def _streams(draw):
    n = draw(st.integers(1, 9))
    names = draw(st.lists(_NAME, min_size=n, max_size=n))
    frame_id = draw(st.one_of(st.just(''), _NAME))
    return names, frame_id, draw(st.lists(_setpoints(n), min_size=1, max_size=3))


def _padding(names, frame_id, size):
    """Which bytes of a one-point setpoint's CDR are alignment padding (a reference).

    Walked field by field as the CDR rules lay them out; the bytes after the last field
    (the serializer leaves a few) count as padding too.
    """
    mask = np.zeros(size, dtype=bool)
    p = 4

    def field(nbytes, alignment):
        nonlocal p
        start = p + -(p - 4) % alignment
        mask[p:start] = True
        p = start + nbytes
    field(4, 4)                                 # stamp.sec
    field(4, 4)                                 # stamp.nanosec
    field(4, 4)                                 # the frame's length
    field(len(frame_id.encode()) + 1, 1)        # its bytes and NUL
    field(4, 4)                                 # the joint count
    for name in names:
        field(4, 4)
        field(len(name.encode()) + 1, 1)
    field(4, 4)                                 # the point count
    for _ in range(3):
        field(4, 4)                             # the array's count
        for _ in names:
            field(8, 8)
    field(4, 4)                                 # the effort count (no effort)
    field(4, 4)                                 # time_from_start.sec
    field(4, 4)                                 # time_from_start.nanosec
    assert 0 <= size - p < 8
    mask[p:] = True
    return mask


def _assert_same_bytes_but_padding(data, expected, names, frame_id):
    """Byte for byte equal but for the padding, which the writer leaves zero."""
    assert len(data) == len(expected)
    mask = _padding(names, frame_id, len(data))
    got, want = np.frombuffer(data, np.uint8), np.frombuffer(expected, np.uint8)
    np.testing.assert_array_equal(got[~mask], want[~mask])
    assert not got[mask].any()


def _bits(values):
    """The float64 bit patterns (NaN and -0.0 compared exactly)."""
    return np.asarray(values, dtype='<f8').view('<i8')


def _assert_same_setpoint(msg, names, frame_id, values, sec, nanosec):
    assert msg.header.stamp.sec == sec and msg.header.stamp.nanosec == nanosec
    assert msg.header.frame_id == frame_id and list(msg.joint_names) == names
    assert len(msg.points) == 1
    point = msg.points[0]
    for got, want in zip((point.positions, point.velocities, point.accelerations), values):
        np.testing.assert_array_equal(_bits(got), _bits(want))
    assert len(point.effort) == 0
    assert point.time_from_start.sec == 0 and point.time_from_start.nanosec == 0


@settings(max_examples=150, deadline=None)
@given(_streams())
def test_the_bytes_written_are_those_of_the_setpoint_message(stream):
    # One writer, several setpoints in turn (the bytes are reused): each is, but for the
    # padding (zero), what serialize_message makes of the message the stream used to
    # build, and reads back as that message.
    names, frame_id, setpoints = stream
    writer = SetpointCdrWriter(names, frame_id)
    for values, sec, nanosec in setpoints:
        data = writer.write(sec * 1_000_000_000 + nanosec, *values)
        expected = serialize_message(setpoint_to_msg(
            names, Time(sec=sec, nanosec=nanosec), *values, frame_id=frame_id))
        assert isinstance(data, bytes)
        _assert_same_bytes_but_padding(data, expected, names, frame_id)
        _assert_same_setpoint(deserialize_message(data, JointTrajectory), names, frame_id,
                              values, sec, nanosec)


@settings(max_examples=60, deadline=None)
@given(_streams())
def test_the_arrays_in_place_are_the_fields_of_the_message(stream):
    # The streaming process fills writer.values (a view into the bytes) and takes data():
    # every row lands in its own field, whatever the padding before it.
    names, frame_id, setpoints = stream
    writer = SetpointCdrWriter(names, frame_id)
    assert writer.values.shape == (3, len(names))
    np.testing.assert_array_equal(writer.padding,
                                  _padding(names, frame_id, len(writer.padding)))
    for values, sec, nanosec in setpoints:
        writer.values[...] = values
        data = writer.data(sec * 1_000_000_000 + nanosec)
        _assert_same_setpoint(deserialize_message(data, JointTrajectory), names, frame_id,
                              values, sec, nanosec)


def test_a_layout_other_than_the_writers_is_refused_in_words(monkeypatch):
    import rclpy.serialization
    with pytest.raises(ValueError, match='without joints'):
        SetpointCdrWriter([])
    real = rclpy.serialization.serialize_message

    def big_endian(msg):
        data = bytearray(real(msg))
        data[1] = 0
        return bytes(data)
    monkeypatch.setattr(rclpy.serialization, 'serialize_message', big_endian)
    with pytest.raises(ValueError, match='not little-endian CDR .encapsulation 0000'):
        SetpointCdrWriter(['a', 'b'])
    calls = []

    def padded_otherwise(msg):
        # The template as the wheels make it, then a middleware that pads the arrays'
        # counts with 8 bytes more: the check message no longer matches what was written.
        calls.append(msg)
        data = real(msg)
        if len(calls) == 1:
            return data
        return data[:-20] + bytes(8) + data[-20:]
    monkeypatch.setattr(rclpy.serialization, 'serialize_message', padded_otherwise)
    with pytest.raises(ValueError, match='not laid out as expected'):
        SetpointCdrWriter(['a', 'b'])

    def longer(msg):
        return real(msg) + bytes(8)     # a template with more than the fields and a tail
    monkeypatch.setattr(rclpy.serialization, 'serialize_message', longer)
    with pytest.raises(ValueError, match='has 140 bytes; its CDR layout accounts for 128'):
        SetpointCdrWriter(['a', 'b'])

    def names_moved(msg):
        # The template as the wheels make it, a check message whose names' bytes differ
        # (outside any padding) from what the writer wrote: refused by the byte comparison.
        data = bytearray(real(msg))
        if msg.header.stamp.sec:
            data[28] ^= 0xff
        return bytes(data)
    monkeypatch.setattr(rclpy.serialization, 'serialize_message', names_moved)
    with pytest.raises(ValueError, match='the first difference at byte 28'):
        SetpointCdrWriter(['a', 'b'])


class _Publisher:
    """Keeps what is published, serialized (a message object is refilled and reused)."""

    def __init__(self):
        self.sent = []
        self.kinds = []

    def publish(self, msg):
        self.kinds.append(type(msg))
        self.sent.append(msg if isinstance(msg, bytes) else serialize_message(msg))


@pytest.mark.parametrize('refused', [False, True])
def test_the_consumer_publishes_the_ring_as_bytes_or_after_a_refusal_as_messages(
        monkeypatch, tmp_path, refused):
    from cp_ptp_planner.ros import stream_process
    names, period = ['j1', 'joint_two', 'ü3'], 1_000_000
    if refused:
        def refuse(*args):
            raise ValueError('the serialized message is not little-endian CDR')
        monkeypatch.setattr(stream_process, 'SetpointCdrWriter', refuse)
    grid = SetpointGrid(1_700_000_000_999_000_000, period)
    ring = SetpointRing(bytearray(ring_bytes(3, 16)), 3, 16, init=True)
    publisher, warnings = _Publisher(), []
    trace = PublishTrace(str(tmp_path / 't.npy'), rows=10)
    publish, out = setpoint_publisher(publisher, names, grid, trace, warnings.append)
    assert (out is None) is refused
    assert warnings == ([] if not refused else [
        'the serialized message is not little-endian CDR: the setpoints are published as '
        'messages (slower: each one is converted and serialized at its deadline)'])
    clock = [grid.stamp_ns(3) - 10]

    def sleep(seconds):
        clock[0] += int(round(seconds * 1e9))
    consumer = SlotConsumer(ring, grid, publish, clock_ns=lambda: clock[0], sleep=sleep,
                            out=out)
    values = {k: np.array([[k, -0.0, 1e300], [5e-324, -k, 0.5], [2.0 * k, np.inf, -1.0]])
              for k in (3, 4, 6)}
    for k, v in values.items():
        ring.write(k, *v, code=1)
    for _ in range(3):
        consumer.step()             # 3, 4, 5 (nothing produced: nothing published)
    clock[0] += int(1.5 * period)   # a late wake-up: 6 is the stream's last setpoint
    consumer.step()
    assert publisher.kinds == [JointTrajectory if refused else bytes] * 3
    for data, k in zip(publisher.sent, (3, 4, 6)):
        sec, nanosec = divmod(grid.stamp_ns(k), 1_000_000_000)
        _assert_same_setpoint(deserialize_message(data, JointTrajectory), names, '',
                              values[k], sec, nanosec)
        if not refused:
            _assert_same_bytes_but_padding(data, serialize_message(setpoint_to_msg(
                names, Time(sec=sec, nanosec=nanosec), *values[k])), names, '')
    assert ring.published_count == 3 and ring.missed_count == 0
    np.testing.assert_array_equal(trace.rows[:3, 0], [grid.stamp_ns(k) for k in (3, 4, 6)])
    assert np.all(trace.rows[:3, 2] >= trace.rows[:3, 1])


@pytest.fixture
def ros():
    with RosHarness() as harness:
        yield harness


@pytest.mark.timeout(120)
def test_the_streaming_process_publishes_each_slot_as_its_message(ros):
    # The process end to end: what a subscriber receives is the message of each slot.
    names = ['shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
             'wrist_2_joint', 'wrist_3_joint']
    period = 4_000_000
    grid = SetpointGrid(time.time_ns() // period * period, period)
    topic = f'/stream_bytes_{os.getpid()}/joint_trajectory'
    recorder = ros.record(JointTrajectory, topic)
    process = StreamProcess(grid, names, topic, 100, 'bytes_setpoints', slots=256,
                            priority=0).start()
    try:
        assert process.wait_matched(1, 30.0, settle=0.5)
        k0 = grid.next_index(time.time_ns() + 200_000_000)
        count = 25
        expected = {}
        for k in range(k0, k0 + count):
            i = k - k0
            values = np.array([np.linspace(-1.0, 1.0, 6) * i, np.full(6, -0.0) + 1e-3 * i,
                               np.arange(6) * 1e5 - i])
            process.ring.write(k, *values, code=1)
            expected[grid.stamp_ns(k)] = values
        process.wake()
        assert process.wait_handled(k0 + count - 1, 30.0)
        process.sleep()
        assert recorder.wait_for_count(process.ring.published_count, 30.0)
        received = {msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec: msg
                    for msg in recorder.messages}
        # On a loaded machine a wake-up may be late (its slot missed, never published late).
        assert process.ring.published_count + process.ring.missed_count == count
        assert process.ring.published_count >= count // 2 and len(received) == len(recorder)
        assert set(received) <= set(expected)
        for ns, msg in received.items():
            sec, nanosec = divmod(ns, 1_000_000_000)
            _assert_same_setpoint(msg, names, '', expected[ns], sec, nanosec)
    finally:
        process.stop()
    assert not process.is_alive()


def test_the_stamp_goes_where_cdr_stamp_reads_it():
    from cp_ptp_planner.ros.conversions import cdr_stamp
    writer = SetpointCdrWriter(['a'])
    data = writer.write(2_147_483_647_999_999_999, [1.0], [2.0], [3.0])
    assert cdr_stamp(data) == Time(sec=2**31 - 1, nanosec=999_999_999)
    assert struct.unpack_from('<iI', data, 4) == (2**31 - 1, 999_999_999)
    with pytest.raises(struct.error):
        writer.data(2**31 * 1_000_000_000)      # past int32 seconds: refused, as a message is
