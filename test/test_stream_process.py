"""The streaming process's setpoints as CDR bytes written in place, and the process itself."""

import os
import struct
import time

from builtin_interfaces.msg import Time
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import RosHarness, wait_for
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
        def refuse(*args, **kwargs):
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
                            out=out, on_wake=trace.wake)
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
    # Each row has its step's wake-up and the grid point it slept to: 6 was published by
    # the step that slept to 6 (5 had a step of its own, which published nothing), and
    # that step woke half a period late (the clock moved 1.5 periods from 5's deadline).
    np.testing.assert_array_equal(trace.rows[:3, 4], [grid.stamp_ns(k) for k in (3, 4, 6)])
    np.testing.assert_array_equal(trace.rows[:3, 3] - trace.rows[:3, 4],
                                  [0, 0, period // 2])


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


def test_housekeeping_keeps_the_lock_takers_priority_when_readers_change_and_at_a_low_rate():
    from cp_ptp_planner.ros.stream_process import Housekeeping, THREAD_POLL
    calls, matched = [], [0]

    def refresh_matched():
        calls.append('match')
        return matched[0]
    work = Housekeeping(0.001, refresh_matched, collect=calls.append,
                        refresh_threads=lambda: calls.append('threads'))
    every = int(round(THREAD_POLL / 0.001))

    def threads_at(steps):
        """The steps after which the threads were looked at."""
        out = []
        for _ in range(steps):
            before = calls.count('threads')
            work.step(0)
            if calls.count('threads') > before:
                out.append(work._steps)
        return out
    # The first poll of the match (step 5) counts as a change; then every THREAD_POLL,
    # between two collections of the young generations (every 500 steps).
    assert threads_at(3 * every) == [5, 750, 1750, 2750] and every == 1000
    assert calls.count('match') == 3 * every // 5 and calls.count(1) == 3 * every // 500
    # A reader comes: at the next poll of the match; it goes: again.
    matched[0] = 1
    assert threads_at(5) == [3 * every + 5]
    assert threads_at(every // 2 - 10) == []
    matched[0] = 0
    # ... a change seen at a step that collects (3.5 s: the young generations) is looked
    # at the step after.
    assert threads_at(5) == [] and work._steps == 3 * every + every // 2
    assert threads_at(1) == [3 * every + every // 2 + 1]
    assert calls[-3:] == ['match', 1, 'threads']
    calls.clear()
    work.idle()
    assert calls == ['match', 'threads', 2]
    calls.clear()
    Housekeeping(0.001, refresh_matched, collect=calls.append).idle()
    assert calls == ['match', 2]     # no priorities to keep (normal scheduling)


def _named_thread(name, rename=None):
    """A thread of this process named ``name`` (then ``rename``) until its event is set."""
    import ctypes
    import threading
    libc = ctypes.CDLL('libc.so.6', use_errno=True)
    named, stop, renamed = threading.Event(), threading.Event(), threading.Event()
    box = {}

    def run():
        box['tid'] = threading.get_native_id()
        libc.prctl(15, name.encode(), 0, 0, 0)      # PR_SET_NAME
        named.set()
        if rename is not None:
            renamed.wait(10.0)
            libc.prctl(15, rename.encode(), 0, 0, 0)
            named.set()
        stop.wait(30.0)
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    assert named.wait(10.0)
    named.clear()
    return box['tid'], thread, stop, (renamed, named)


def test_the_lock_takers_that_start_later_are_set_once_each():
    # This process's threads, a few of them named as the middleware names the threads that
    # take the publisher's lock; a recording stand-in for sched_setscheduler.
    from cp_ptp_planner.ros.stream_process import WriterLockPriority, writer_lock_threads
    asked = []

    def set_priority(priority, tid):
        asked.append((priority, tid))
        return None if tid != refused_tid else PermissionError(1, 'Operation not permitted')
    refused_tid = None
    present = {tid for tid, _ in writer_lock_threads()}    # DDS threads of this process
    keeper = WriterLockPriority(29, set_priority=set_priority)
    assert keeper.refresh() == len(present)
    assert sorted(asked) == sorted((29, tid) for tid in present)
    asked.clear()
    assert keeper.refresh() == 0 and asked == []      # nothing new: nothing asked again
    shm, shm_thread, shm_stop, _ = _named_thread('dds.shm.64000')
    ev, ev_thread, ev_stop, _ = _named_thread('dds.ev.7')
    others = [_named_thread(name) for name in ('dds.shm.wdog', 'dds.udp.64001', 'worker')]
    late, late_thread, late_stop, (renamed, named) = _named_thread('python3', 'dds.shm.64002')
    try:
        assert keeper.refresh() == 2 and sorted(asked) == sorted([(29, shm), (29, ev)])
        assert keeper.threads[shm] == 'dds.shm.64000' and keeper.threads[ev] == 'dds.ev.7'
        asked.clear()
        # A thread names itself after it starts: seen first under the process's name, at
        # as many refreshes as it takes, and set at the first one after it named itself.
        for _ in range(3):
            assert keeper.refresh() == 0 and asked == []
        renamed.set()
        assert named.wait(10.0)
        refused_tid = late
        assert keeper.refresh() == 0 and asked == [(29, late)]
        assert str(keeper.refused[late]) == '[Errno 1] Operation not permitted'
        asked.clear()
        assert keeper.refresh() == 0 and asked == []      # refused once: not asked again
        # A thread that ended is forgotten (the kernel may give its id to a new one).
        shm_stop.set()
        shm_thread.join(10.0)
        # (join returns a little before the kernel's thread is gone)
        assert wait_for(lambda: str(shm) not in os.listdir('/proc/self/task'), 10.0)
        keeper.refresh()
        assert shm not in keeper.threads and ev in keeper.threads and asked == []
        # ... and so is one whose priority was refused.
        late_stop.set()
        late_thread.join(10.0)
        assert wait_for(lambda: str(late) not in os.listdir('/proc/self/task'), 10.0)
        assert keeper.refresh() == 0 and late not in keeper.refused and asked == []
    finally:
        for _, thread, stop, _ in [(shm, shm_thread, shm_stop, None),
                                   (ev, ev_thread, ev_stop, None),
                                   (late, late_thread, late_stop, None)] + others:
            stop.set()
            thread.join(10.0)


_SUBSCRIBER = '''
import sys, time, rclpy
from trajectory_msgs.msg import JointTrajectory
rclpy.init()
node = rclpy.create_node('late_reader')
node.create_subscription(JointTrajectory, sys.argv[1], lambda msg: None, 10)
while True:
    rclpy.spin_once(node, timeout_sec=0.1)
'''


def _scheduling(tid):
    """``(policy, priority)`` of a thread, ``None`` when it is gone."""
    try:
        return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority
    except OSError:
        return None


#: Run in the streaming process through ``sitecustomize``: once the file in its argument
#: exists, a new thread starts and names itself as a shared-memory receive thread of Fast
#: DDS does.
_LATE_THREAD = '''
import ctypes, os, threading, time


def _receive():
    ctypes.CDLL('libc.so.6').prctl(15, b'dds.shm.64123', 0, 0, 0)     # PR_SET_NAME
    threading.Event().wait()


def _start_when(path):
    while not os.path.exists(path):
        time.sleep(0.02)
    threading.Thread(target=_receive, daemon=True).start()


threading.Thread(target=_start_when, args=(%r,), daemon=True).start()
'''


@pytest.mark.timeout(120)
def test_middleware_threads_that_start_after_a_late_reader_get_the_lock_priority(
        monkeypatch, tmp_path):
    # The streaming process at SCHED_FIFO 30: the threads that take its publisher's lock
    # at 29, those there at its start and those that start later, when a reader joins.
    import subprocess
    import sys
    from cp_ptp_planner.ros.stream_process import writer_lock_threads
    period = 4_000_000
    grid = SetpointGrid(time.time_ns() // period * period, period)
    topic = f'/stream_late_{os.getpid()}/joint_trajectory'
    # Fast DDS of these wheels starts no receive thread for a late reader (one per port it
    # listens on, opened with the participant); another version or transport setup may.
    # A thread that the process starts when told stands in for one.
    trigger = tmp_path / 'name_it'
    site = tmp_path / 'site'
    site.mkdir()
    (site / 'sitecustomize.py').write_text(_LATE_THREAD % str(trigger))
    with monkeypatch.context() as env:
        env.setenv('PYTHONPATH', os.pathsep.join(
            [str(site)] + [p for p in [os.environ.get('PYTHONPATH')] if p]))
        process = StreamProcess(grid, ['a', 'b'], topic, 100, 'late_setpoints', slots=64,
                                priority=30).start()
    reader = None
    try:
        refusal = process.scheduling_refusal()
        if refusal is not None:
            pytest.skip(f'this process may not use SCHED_FIFO: {refusal}')
        pid = process.pid
        at_start = dict(writer_lock_threads(pid))
        assert at_start and all(_scheduling(tid) == (os.SCHED_FIFO, 29)
                                for tid in at_start), at_start
        assert 'dds.shm.64123' not in at_start.values()
        reader = subprocess.Popen([sys.executable, '-c', _SUBSCRIBER, topic],
                                  stdin=subprocess.DEVNULL, env=os.environ)
        assert process.wait_matched(1, 30.0)
        trigger.touch()

        def all_set():
            lock_takers = dict(writer_lock_threads(pid))
            return 'dds.shm.64123' in lock_takers.values() and all(
                _scheduling(tid) in ((os.SCHED_FIFO, 29), None) for tid in lock_takers)
        assert wait_for(all_set, 10.0), {
            name: _scheduling(tid) for tid, name in writer_lock_threads(pid)}
        assert set(at_start) <= set(dict(writer_lock_threads(pid)))
        # The other middleware threads (discovery, the watchdog) stay at normal scheduling.
        lock_takers = dict(writer_lock_threads(pid))
        for tid in os.listdir(f'/proc/{pid}/task'):
            with open(f'/proc/{pid}/task/{tid}/comm') as f:
                name = f.read().strip()
            if name.startswith('dds.') and int(tid) not in lock_takers:
                assert _scheduling(int(tid)) in ((os.SCHED_OTHER, 0), None), name
    finally:
        if reader is not None:
            reader.kill()
            reader.wait(10.0)
        process.stop()
    assert not process.is_alive()


@pytest.mark.timeout(60)
def test_a_refused_layout_is_one_warning_and_a_real_subscriber_gets_the_same_messages(
        ros, monkeypatch, capfd):
    # A real publisher (a node of its own, as the streaming process has) and a real
    # subscriber: the writer checks its bytes against a serializer that pads the arrays'
    # counts otherwise (the template as the wheels make it, every later message 8 bytes
    # longer), refuses, and the setpoints go out as messages, converted and serialized by
    # rclpy: received field for field, and byte for byte what serialize_message makes of
    # the message the stream would build.
    from rclpy.node import Node
    monkeypatch.setenv('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
    names = ['shoulder_pan_joint', 'ellbogen_ü', 'j3']
    period = 2_000_000
    grid = SetpointGrid(1_700_000_000_001_000_000, period)
    topic = f'/stream_fallback_{os.getpid()}/joint_trajectory'
    recorder = ros.record(JointTrajectory, topic)
    node = ros.add_node(Node('fallback_setpoints', context=ros.context,
                             use_global_arguments=False, start_parameter_services=False))
    publisher = node.create_publisher(JointTrajectory, topic, 100)
    assert ros.wait_for_subscribers(publisher, 1, 30.0)
    calls = []

    def padded_otherwise(msg):
        calls.append(msg)
        data = serialize_message(msg)
        return data if len(calls) == 1 else data[:-20] + bytes(8) + data[-20:]
    capfd.readouterr()
    publish, out = setpoint_publisher(publisher, names, grid, warn=node.get_logger().warning,
                                      serialize=padded_otherwise)
    assert out is None and len(calls) == 2      # the template and the check, then refused
    k0, count = 5, 20
    sent = {}
    for k in range(k0, k0 + count):
        i = k - k0
        values = np.array([[0.1 * i, -0.0, 1e300], [5e-324, -i, 0.5], [2.0 * i, np.inf, -1.0]])
        publish(k, *values)
        sent[grid.stamp_ns(k)] = values
    assert recorder.wait_for_count(count, 30.0)
    assert len(calls) == 2      # the messages were not serialized in Python
    received = {msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec: msg
                for msg in recorder.messages}
    assert sorted(received) == sorted(sent) and len(recorder.messages) == count
    for ns, msg in received.items():
        sec, nanosec = divmod(ns, 1_000_000_000)
        _assert_same_setpoint(msg, names, '', sent[ns], sec, nanosec)
        got = np.frombuffer(serialize_message(msg), np.uint8)
        want = np.frombuffer(serialize_message(setpoint_to_msg(
            names, Time(sec=sec, nanosec=nanosec), *sent[ns])), np.uint8)
        assert len(got) == len(want)
        fields = ~_padding(names, '', len(got))     # (the serializer leaves the padding)
        np.testing.assert_array_equal(got[fields], want[fields])
    err = []

    def logged():
        err.append(capfd.readouterr().err)
        return 'published as messages' in ''.join(err)
    assert wait_for(logged, 10.0), err
    lines = [line for line in ''.join(err).splitlines() if 'published as messages' in line]
    assert len(lines) == 1, lines
    assert '[WARN]' in lines[0] and '[fallback_setpoints]' in lines[0], lines[0]
    assert ('the serialized setpoint is not laid out as expected (196 bytes, 188 written, '
            'the first difference at byte 188): the setpoints are published as messages') \
        in lines[0], lines[0]
    assert 'slower: each one is converted and serialized at its deadline' in lines[0]
