"""The shared-memory setpoint ring and the streaming process's loop, without ROS."""

from hypothesis import given, strategies as st
import numpy as np
import pytest

from cp_ptp_planner.ros.setpoint_ring import (
    MISSED, PENDING, PUBLISHED, ring_bytes, SetpointRing, SlotConsumer)
from cp_ptp_planner.ros.setpoint_stream import (
    producer_batch, producer_timing, read_after, SetpointGrid, start_lead_ns)

N = 3
PERIOD = 1_000_000


def _ring(slots=16):
    return SetpointRing(bytearray(ring_bytes(N, slots)), N, slots, init=True)


def _q(k):
    return np.array([k, -k, 0.5 * k], dtype=float)


class FakeClock:
    """A clock that only moves when the consumer sleeps (or a test says so)."""

    def __init__(self, ns):
        self.ns = ns
        self.overshoot = 0      # ns the next sleep oversleeps (a late wake-up)

    def __call__(self):
        return self.ns

    def sleep(self, seconds):
        self.ns += int(round(seconds * 1e9)) + self.overshoot
        self.overshoot = 0


def _consumer(ring, clock, grid):
    published = []

    def publish(k, q, qd, qdd):
        published.append((k, q.copy(), qd.copy(), qdd.copy()))
    return SlotConsumer(ring, grid, publish, clock_ns=clock, sleep=clock.sleep), published


def test_ring_size_counts_control_words_and_slots():
    assert ring_bytes(6, 10) == 8 * (10 + 10 * (4 + 18))
    ring = SetpointRing(bytearray(ring_bytes(6, 10)), 6, 10, init=True)
    assert ring.values.shape == (10, 3, 6) and ring.ints.shape == (10, 4)
    assert ring.produced is None and ring.handled is None


def test_a_written_slot_reads_back_with_its_index_and_code():
    ring = _ring()
    assert ring.write(5, _q(5), 2 * _q(5), 3 * _q(5), code=7)
    q, qd, qdd, code = ring.read(5)
    np.testing.assert_array_equal(q, _q(5))
    np.testing.assert_array_equal(qd, 2 * _q(5))
    np.testing.assert_array_equal(qdd, 3 * _q(5))
    assert code == 7 and ring.produced == 5 and ring.verdict(5) == (PENDING, 7)
    # Slot 5 + 16 is the same memory: it does not hold grid point 21 (nor 4).
    assert ring.read(21) is None and ring.read(4) is None


def test_a_torn_slot_is_never_read():
    ring = _ring()
    ring.write(3, _q(3), _q(3), _q(3), 0)
    ring.ints[3, 3] = -1            # the producer is in the middle of writing slot 3
    ring.values[3, 0] = _q(19)
    assert ring.read(3) is None
    ring.write(19, _q(19), _q(19), _q(19), 0)     # complete: grid point 19 in slot 3
    assert ring.read(19)[0][0] == 19 and ring.read(3) is None


def test_overwritten_while_copying_is_rejected(monkeypatch):
    ring = _ring()
    ring.write(2, _q(2), _q(2), _q(2), 0)
    values = ring.values
    original = values.__class__.copy

    class Racing(np.ndarray):
        def copy(self, *args):
            out = original(self, *args)
            ring.ints[2, 3] = 18    # the producer completed grid point 18 meanwhile
            return out
    ring.values = values.view(Racing)
    assert ring.read(2) is None


def test_a_slot_read_into_a_strided_array_fills_it_and_returns_its_rows():
    # The streaming process reads into the arrays inside a message's bytes: rows 8 bytes
    # apart more than the joints take (a count word and padding between them).
    ring = _ring()
    ring.write(5, _q(5), 2 * _q(5), 3 * _q(5), code=7)
    buffer = bytearray(8 * (3 * N + 3) + 4)
    out = np.ndarray((3, N), '<f8', buffer, 4, (8 * N + 8, 8))
    gaps = [np.frombuffer(buffer, '<f8', 1, 4 + 8 * N + (8 * N + 8) * i) for i in range(2)]
    for gap in gaps:
        gap[0] = -123.0
    q, qd, qdd, code = ring.read(5, out)
    assert code == 7 and all(np.shares_memory(a, out) for a in (q, qd, qdd))
    np.testing.assert_array_equal(out, [_q(5), 2 * _q(5), 3 * _q(5)])
    np.testing.assert_array_equal(qdd, 3 * _q(5))
    assert [gap[0] for gap in gaps] == [-123.0, -123.0]     # only the rows are written
    before = out.copy()
    assert ring.read(4, out) is None and ring.read(21, out) is None
    np.testing.assert_array_equal(out, before)               # absent: nothing copied

    class Racing(np.ndarray):
        def __setitem__(self, key, value):
            np.ndarray.__setitem__(self, key, value)
            ring.ints[5, 3] = 21    # the producer completed grid point 21 meanwhile
    assert ring.read(5, out.view(Racing)) is None


def test_a_consumer_with_an_out_array_publishes_its_rows_filled_with_each_slot():
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    out = np.zeros((3, N))
    published = []

    def publish(k, q, qd, qdd):
        assert all(np.shares_memory(a, out) for a in (q, qd, qdd))
        published.append((k, out.copy()))
    consumer = SlotConsumer(ring, grid, publish, clock_ns=clock, sleep=clock.sleep, out=out)
    for k in (11, 12, 14):
        ring.write(k, _q(k), 2 * _q(k), -_q(k), 1)
    consumer.step()
    consumer.step()
    clock.overshoot = 2 * PERIOD    # 15 due, 14 slept through: the stream's last one, late
    assert consumer.step() == 15
    assert [k for k, _ in published] == [11, 12, 14]
    for k, values in published:
        np.testing.assert_array_equal(values, [_q(k), 2 * _q(k), -_q(k)])


def test_consumer_publishes_each_slot_at_its_deadline_with_its_index():
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    for k in range(11, 15):
        ring.write(k, _q(k), _q(k), _q(k), 1)
    consumer, published = _consumer(ring, clock, grid)
    for _ in range(4):
        consumer.step()
    assert [p[0] for p in published] == [11, 12, 13, 14]
    for k, q, _, _ in published:
        np.testing.assert_array_equal(q, _q(k))
        assert ring.verdict(k) == (PUBLISHED, 1)
    assert clock.ns == 14 * PERIOD and ring.handled == 14 and ring.published_count == 4


def test_a_late_consumer_skips_and_counts_the_slots_it_was_late_for():
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    for k in range(11, 16):
        ring.write(k, _q(k), _q(k), _q(k), 1)
    consumer, published = _consumer(ring, clock, grid)
    consumer.step()                     # 11 on time
    clock.ns = 14 * PERIOD + PERIOD // 2     # woke up 2.5 periods late for 12
    assert consumer.step() == 14        # 14 is due (half a period late): no late publishing
    assert [p[0] for p in published] == [11, 14]
    assert ring.verdict(12) == (MISSED, 1) and ring.verdict(13) == (MISSED, 1)
    assert ring.missed_count == 2 and ring.handled == 14
    consumer.step()
    assert [p[0] for p in published] == [11, 14, 15]


def test_three_quarters_of_a_period_late_is_still_published():
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    ring.write(11, _q(11), _q(11), _q(11), 0)
    ring.write(12, _q(12), _q(12), _q(12), 0)
    ring.write(13, _q(13), _q(13), _q(13), 0)     # the stream goes on after 12
    consumer, published = _consumer(ring, clock, grid)
    clock.overshoot = 3 * PERIOD // 4 - 1000
    assert consumer.step() == 11
    clock.ns = 11 * PERIOD + 1
    clock.overshoot = 3 * PERIOD // 4 + 1000
    assert consumer.step() == 13 and ring.verdict(12) == (MISSED, 0)
    assert [p[0] for p in published] == [11, 13]


def test_a_slot_overwritten_before_its_deadline_is_published_as_overwritten():
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    ring.write(11, _q(11), _q(11), _q(11), 1)
    ring.write(12, _q(12), _q(12), _q(12), 1)
    ring.write(12, 2 * _q(12), _q(12), _q(12), 2)      # changed ahead of the consumer
    consumer, published = _consumer(ring, clock, grid)
    consumer.step()
    consumer.step()
    np.testing.assert_array_equal(published[1][1], 2 * _q(12))
    assert ring.verdict(12) == (PUBLISHED, 2)


def test_a_slot_written_after_the_consumer_passed_it_reports_too_late():
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    ring.write(11, _q(11), _q(11), _q(11), 1)
    consumer, published = _consumer(ring, clock, grid)
    consumer.step()
    consumer.step()                     # 12 not produced yet: nothing published
    assert [p[0] for p in published] == [11] and ring.handled == 12
    assert not ring.write(12, _q(12), _q(12), _q(12), 1)    # never published: missed
    assert ring.write(13, _q(13), _q(13), _q(13), 1)


def test_consumer_sleeps_while_the_producer_sleeps_and_everything_is_handled():
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    waits = []

    def idle_wait():
        waits.append(clock.ns)
        if len(waits) == 1:         # woken: the producer produced two setpoints
            ring.awake = True
            ring.write(12, _q(12), _q(12), _q(12), 0)
            ring.write(13, _q(13), _q(13), _q(13), 0)
            ring.awake = False      # ... and sleeps again right away
            return True
        return False                # the parent is gone: end

    published = []
    consumer = SlotConsumer(ring, grid, lambda k, *a: published.append(k), clock_ns=clock,
                            sleep=clock.sleep, idle_wait=idle_wait)
    consumer.run()
    # Idle first (nothing produced), then the two produced slots, then idle and the end.
    assert published == [12, 13] and len(waits) == 2 and ring.handled == 13


@pytest.mark.parametrize('late_by', [0, 1, 5])
def test_every_produced_slot_is_published_or_counted(late_by):
    ring = _ring(slots=8)
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(PERIOD + 1)
    consumer, published = _consumer(ring, clock, grid)
    for k in range(2, 8):                   # a horizon of six periods
        ring.write(k, _q(k), _q(k), _q(k), 0)
    for k in range(2, 40):
        if k == 20 and late_by:
            clock.ns = grid.stamp_ns(20) + late_by * PERIOD    # one stall of the consumer
        handled = consumer.step()
        for j in range(ring.produced + 1, handled + 7):
            assert ring.write(j, _q(j), _q(j), _q(j), 0)
    indices = [p[0] for p in published]
    assert ring.missed_count == late_by and ring.handled == 39 + late_by
    assert len(published) + ring.missed_count == ring.handled - 1
    assert all(b > a for a, b in zip(indices, indices[1:]))


@pytest.mark.parametrize('handled_before', [None, 5])
def test_woken_late_the_consumer_counts_the_slots_produced_before_it_woke(handled_before):
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    if handled_before is not None:
        ring.set_handled(handled_before)
    waits = []

    def idle_wait():
        waits.append(clock.ns)
        if len(waits) == 1:
            # The producer writes 11..14 and wakes the consumer, which gets the CPU only
            # when 13 is due: 11 and 12 passed unseen.
            ring.awake = True
            for k in range(11, 15):
                ring.write(k, _q(k), _q(k), _q(k), 3)
            ring.awake = False
            clock.ns = 13 * PERIOD + 1
            return True
        return False

    published = []
    consumer = SlotConsumer(ring, grid, lambda k, *a: published.append(k), clock_ns=clock,
                            sleep=clock.sleep, idle_wait=idle_wait)
    consumer.run()
    assert published == [13, 14]
    assert ring.verdict(11) == (MISSED, 3) and ring.verdict(12) == (MISSED, 3)
    assert ring.missed_count == 2 and ring.handled == 14


def test_the_matched_count_remembers_when_it_last_changed(monkeypatch):
    import cp_ptp_planner.ros.setpoint_ring as module
    ring = _ring()
    assert ring.matched == 0 and ring.matched_since_ns == 0
    monkeypatch.setattr(module.time, 'monotonic_ns', lambda: 1234)
    ring.matched = 2
    assert ring.matched == 2 and ring.matched_since_ns == 1234
    monkeypatch.setattr(module.time, 'monotonic_ns', lambda: 5678)
    ring.matched = 2                    # the same count again: no change
    assert ring.matched_since_ns == 1234
    ring.matched = 1
    assert ring.matched_since_ns == 5678


@pytest.mark.parametrize('lead_ms, period_us, expected_us', [
    (20, 1000, 1750),       # 1 kHz: the 1.75 ms margin to the first grid time's deadline
    (20, 2000, 1750),       # 500 Hz
    (20, 4000, 1750),       # 250 Hz: less than half a period (was 2.75 ms, to the read)
    (1, 500, 1000),         # a horizon shorter than the margin: never beyond the horizon
    (10, 16000, 1750),      # 62.5 Hz
    (1, 16000, 1000),       # capped by the horizon
])
def test_a_motion_from_rest_starts_a_margin_before_its_deadline_within_the_horizon(
        lead_ms, period_us, expected_us):
    lead = start_lead_ns(lead_ms * 1_000_000)
    assert lead == expected_us * 1000
    # The first grid time at least the lead after the choice: its deadline is the margin
    # or more after it, at most a period more.
    grid = SetpointGrid(0, period_us * 1000)
    now = 123_456_789
    k = grid.next_index(now + lead)
    assert 0 <= grid.stamp_ns(k) - (now + lead) < period_us * 1000


def test_the_start_lead_takes_its_margin():
    assert start_lead_ns(50_000_000, margin=0.012) == 12_000_000
    assert start_lead_ns(50_000_000, margin=0.001) == 1_000_000
    assert start_lead_ns(5_000_000, margin=0.012) == 5_000_000
    assert start_lead_ns(50_000_000, margin=0.0) == 0


@pytest.mark.parametrize('period_ns', [1_000_000, 4_000_000, 3_333_333])
def test_a_slot_is_read_after_now_before_its_earliest_read_or_with_the_point_before_handled(
        period_ns):
    grid = SetpointGrid(987_654, period_ns)
    k = 50
    read_from, deadline = grid.read_from_ns(k), grid.stamp_ns(k)
    # Before the earliest read (a late wake-up for k - 1 reads it from there): whatever
    # the process handled.
    for handled in (None, k - 5, k - 2, k - 1):
        assert read_after(grid, k, handled, read_from - 1)
    # From there to the deadline only with k - 1 handled: the next read is the wake-up for
    # k, at its deadline.
    for now in (read_from, deadline - 1):
        assert read_after(grid, k, k - 1, now)
        for handled in (None, k - 2, k):
            assert not read_after(grid, k, handled, now)
    # At the deadline or later the process may be reading it: never sure.
    for now in (deadline, deadline + period_ns):
        for handled in (None, k - 2, k - 1, k):
            assert not read_after(grid, k, handled, now)


def test_a_consumer_that_handled_the_point_before_reads_a_slot_at_its_deadline():
    # What read_after relies on: after handling k - 1 the consumer sleeps to the deadline of
    # k before it reads slot k, so a slot written until just before it is published.
    grid = SetpointGrid(0, 4_000_000)
    ring = _ring()
    clock = FakeClock(grid.read_from_ns(9))
    reads = []
    read = ring.read

    def recording_read(k, out=None):
        reads.append((k, clock.ns))
        return read(k, out)
    ring.read = recording_read
    published = []
    consumer = SlotConsumer(ring, grid, lambda k, *slot: published.append(k),
                            clock_ns=clock, sleep=clock.sleep)
    assert consumer.step() == 9 and ring.handled == 9 and not published
    clock.ns = grid.stamp_ns(10) - 1
    ring.write(10, _q(10), _q(10), _q(10), 1)
    assert read_after(grid, 10, ring.handled, clock.ns)
    assert consumer.step() == 10
    assert reads[-1] == (10, grid.stamp_ns(10))
    assert published == [10] and ring.verdict(10) == (PUBLISHED, 1)


@pytest.mark.parametrize('period_ns', [1_000_000, 4_000_000, 3_333_333])
def test_a_consumer_reads_no_slot_before_its_read_from_time(period_ns):
    # The consumer handles the grid point due at its wake-up: slot k is read from a quarter
    # period before its deadline on, never earlier.
    grid = SetpointGrid(123_456, period_ns)
    k = 40
    read_from = grid.read_from_ns(k)
    assert read_from == grid.stamp_ns(k) - period_ns // 4
    assert grid.due_index(read_from) == k and grid.due_index(read_from - 1) == k - 1


def test_a_withdrawn_slot_is_absent_and_its_verdict_not_read():
    ring = _ring()
    ring.write(7, np.zeros(3), np.zeros(3), np.zeros(3), 2)
    ring.mark(7, MISSED)
    assert ring.verdict(7) == (MISSED, 2)
    ring.withdraw(7)
    assert ring.read(7) is None and ring.verdict(7) is None
    ring.write(8, np.ones(3), np.zeros(3), np.zeros(3), 1)
    ring.withdraw(8 + ring.slots)       # the same slot, another grid point: left alone
    assert ring.read(8) is not None


def test_a_warm_consumer_steps_its_grid_until_the_warm_time_passes():
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    ring.warm_until_ns = 20 * PERIOD        # a request is being planned
    waits = []

    def idle_wait():
        waits.append(clock.ns)
        return False

    published = []
    consumer = SlotConsumer(ring, grid, lambda k, *a: published.append(k), clock_ns=clock,
                            sleep=clock.sleep, idle_wait=idle_wait)
    for k in range(11, 15):
        assert consumer.step() == k         # on the grid although nothing is produced
        if k == 12:
            ring.write(14, _q(14), _q(14), _q(14), 0)    # the hand-over: 14 is due first
    assert published == [14] and ring.missed_count == 0
    consumer.run()
    # Awake, it stays on its grid until the warm time passed, then waits (and ends).
    assert waits == [20 * PERIOD] and ring.handled == 20


def test_housekeeping_polls_the_match_and_collects_in_the_slack_and_all_when_idle():
    import gc
    from cp_ptp_planner.ros.stream_process import Housekeeping
    calls = []
    work = Housekeeping(0.001, lambda: calls.append('match'), collect=calls.append)
    for k in range(1000):
        work.step(k)
    # 1 kHz: the match every 5 steps, the young generations every 500.
    assert calls.count('match') == 200 and calls.count(1) == 2 and len(calls) == 202
    assert calls.index(1) == 100        # at step 500, after its poll of the match
    calls.clear()
    work.idle()
    assert calls == ['match', 2]
    calls.clear()
    try:
        work.start()
        assert not gc.isenabled() and calls == [2] and gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
        gc.enable()


def test_the_ring_carries_the_consumers_scheduling_and_the_server_puts_it_in_words():
    import errno
    from cp_ptp_planner.ros.stream_process import StreamProcess
    process = StreamProcess(SetpointGrid(0, PERIOD), ['a', 'b', 'c'], '/joint_trajectory', 10,
                            'x_setpoints', priority=50)
    assert process.scheduling == 'normal scheduling' and process.scheduling_refusal() is None
    process.ring = _ring()
    assert process.ring.scheduling == 0 and process.scheduling == 'normal scheduling'
    process.ring.scheduling = 50
    assert process.scheduling == 'SCHED_FIFO 50' and process.scheduling_refusal() is None
    process.ring.scheduling = -errno.EPERM
    assert process.scheduling == 'normal scheduling'
    line = process.scheduling_refusal()
    assert line.startswith('stream_priority 50: SCHED_FIFO refused (Operation not permitted)')
    assert 'ulimit -r' in line and 'at least 50' in line and 'stream_priority 0' in line


def test_set_realtime_asks_only_for_a_priority_and_returns_the_refusal(monkeypatch):
    import os
    from cp_ptp_planner.ros import setpoint_stream
    calls = []

    def refuse(tid, policy, param):
        calls.append((tid, policy, param.sched_priority))
        raise PermissionError(1, 'Operation not permitted')
    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    assert setpoint_stream.set_realtime(0) is None and calls == []
    error = setpoint_stream.set_realtime(49, 1234)
    assert isinstance(error, PermissionError) and calls == [(1234, os.SCHED_FIFO, 49)]
    assert setpoint_stream.realtime_refusal(49, error).startswith(
        'stream_priority 49: SCHED_FIFO refused (Operation not permitted); the setpoint '
        'stream runs at normal priority')
    monkeypatch.setattr(os, 'sched_setscheduler', lambda *a: None)
    assert setpoint_stream.set_realtime(49) is None


@pytest.mark.parametrize('granted', [True, False])
def test_the_stream_thread_tells_whether_it_got_its_priority(monkeypatch, granted):
    import os
    from cp_ptp_planner.ros.setpoint_stream import StreamThread
    asked = []

    def scheduler(tid, policy, param):
        asked.append(param.sched_priority)
        if not granted:
            raise PermissionError(1, 'Operation not permitted')
    monkeypatch.setattr(os, 'sched_setscheduler', scheduler)
    thread = StreamThread(SetpointGrid(0, PERIOD), lambda k, last: k, priority=33).start()
    try:
        assert asked == [33]
        assert thread.realtime is granted
        assert (thread.realtime_error is None) is granted
    finally:
        thread.stop()
    unasked = StreamThread(SetpointGrid(0, PERIOD), lambda k, last: k, priority=0).start()
    try:
        assert asked == [33] and not unasked.realtime and unasked.realtime_error is None
    finally:
        unasked.stop()


def test_the_publish_trace_keeps_its_rows_without_growing_and_saves_them(
        tmp_path, monkeypatch):
    import os
    from cp_ptp_planner.ros.stream_process import PublishTrace, TRACE_ENV
    trace = PublishTrace(str(tmp_path / 't.npy'), rows=3)
    rows = trace.rows
    for k in range(5):
        trace.wake(10 * k - 5, 10 * k)
        trace.record(10 * k, 10 * k + 1, 10 * k + 2)
    assert trace.rows is rows and trace.count == 3
    trace.save()
    np.testing.assert_array_equal(np.load(tmp_path / 't.npy'),
                                  [[0, 1, 2, 0, -5], [10, 11, 12, 10, 5], [20, 21, 22, 20, 15]])
    monkeypatch.delenv(TRACE_ENV, raising=False)
    assert PublishTrace.from_environment() is None
    monkeypatch.setenv(TRACE_ENV, str(tmp_path / 'run'))
    assert PublishTrace.from_environment().path == str(tmp_path / f'run_{os.getpid()}.npy')


def test_the_threads_raised_below_the_loop_are_the_publishers_lock_takers_by_name():
    # Threads named as Fast DDS names its own (prctl PR_SET_NAME, 15 bytes at most).
    import ctypes
    import os
    import threading
    from cp_ptp_planner.ros.stream_process import writer_lock_threads
    libc = ctypes.CDLL('libc.so.6', use_errno=True)
    names = ['dds.ev.0', 'dds.shm.7003', 'dds.shm.13667', 'dds.shm.wdog', 'dds.udp.7003',
             'dds.asyn.0.0', 'dds.evil', 'recorder']
    tids, ready, done = {}, threading.Barrier(len(names) + 1), threading.Event()

    def named(name):
        libc.prctl(15, name.encode())
        tids[name] = threading.get_native_id()
        ready.wait()
        done.wait()
    threads = [threading.Thread(target=named, args=(name,), daemon=True) for name in names]
    for thread in threads:
        thread.start()
    ready.wait()
    try:
        found = sorted(writer_lock_threads())
        by_pid = sorted(writer_lock_threads(os.getpid()))
    finally:
        done.set()
        for thread in threads:
            thread.join()
    assert found == by_pid == sorted((tids[name], name) for name in
                                     ('dds.ev.0', 'dds.shm.7003', 'dds.shm.13667'))


def test_sleep_until_wakes_at_the_deadline_never_before_and_stops_when_interrupted():
    from cp_ptp_planner.ros.setpoint_stream import sleep_until
    clock = FakeClock(1_000)
    short = []

    def early_sleep(seconds):       # every sleep ends a third early (a signal)
        short.append(seconds)
        clock.ns += max(int(seconds * 1e9 * 2 / 3), 1)
    assert sleep_until(10_000, clock, early_sleep)
    assert clock.ns >= 10_000 and len(short) > 1 and short[0] == pytest.approx(9e-6)
    clock.ns = 0
    assert sleep_until(5_000, clock, clock.sleep, max_sleep_ns=2_000) and clock.ns == 5_000
    calls = []

    def stop_after_two():
        calls.append(clock.ns)
        return len(calls) > 2
    clock.ns = 0
    assert not sleep_until(10_000, clock, clock.sleep, interrupted=stop_after_two,
                           max_sleep_ns=3_000)
    assert calls == [0, 3_000, 6_000] and clock.ns == 6_000
    assert sleep_until(0, clock, clock.sleep) and clock.ns == 6_000     # past: no sleep


@given(st.integers(1, 40), st.sampled_from([250_000, 1_000_000, 2_000_000, 4_000_000,
                                            3_333_333]))
def test_the_producer_wakes_half_a_period_after_the_streaming_process(lead_periods, period):
    lead = lead_periods * period
    ahead, catch_up = producer_timing(lead, period)
    t0 = 123_456_789
    grid = SetpointGrid(t0, period)
    k = 1000
    # It steps grid point k when the clock plus `ahead` reaches it.
    wake = grid.stamp_ns(k) - ahead
    if lead_periods >= 2:
        assert (wake - t0) % period == period // 2      # between the process's wake-ups
        assert grid.stamp_ns(k) - wake >= period + period // 2
    else:
        assert ahead == lead and (wake - t0) % period == 0
    # After a late wake-up it goes on with the first grid point due in a period or later
    # (what the server's _produce_before leaves it): the same threshold with or without
    # the offset.
    for now in (wake, wake + 7 * period + 1, wake + 3 * period // 2):
        if catch_up:
            assert grid.next_index(now + ahead - catch_up) == grid.next_index(now + period)
    assert catch_up == (lead - period - period // 2 if lead_periods >= 2 else 0)


@given(st.integers(0, 60), st.sampled_from([250_000, 1_000_000, 2_000_000, 4_000_000,
                                           3_333_333]))
def test_the_producer_batch_keeps_three_quarters_of_the_horizon(lead_periods, period):
    lead = lead_periods * period
    batch = producer_batch(lead, period)
    assert 1 <= batch <= max(1, int(0.004 * 1e9) // period)
    assert batch == 1 or batch <= lead_periods // 4
    ahead, catch_up = producer_timing(lead, period)
    if batch > 1:
        # The first grid point of a wake-up is written batch - 1 periods after the last one
        # would be alone: still at least three quarters of the horizon less half a period
        # before its deadline, and never among those the producer skips as too late.
        first_lead = ahead - (batch - 1) * period
        assert first_lead >= 0.75 * lead - period // 2
        assert first_lead > ahead - catch_up


def test_the_producer_batch_at_the_default_horizon():
    horizon = 20_000_000
    assert [producer_batch(horizon, 1_000_000_000 // rate) for rate in (100, 250, 500, 1000)] \
        == [1, 1, 2, 4]
    assert producer_batch(1_000_000, 1_000_000) == 1 and producer_batch(0, 1_000_000) == 1


def _run_stream_thread(monkeypatch, batch, steps, asleep_at=None):
    """Steps of a producer StreamThread on a clock that moves only when it sleeps.

    :returns: the deadlines slept to, and per step ``(k, the sleeps before it)``; the
        ``last`` each step was called with is checked against the group of ``k``.
    """
    import threading
    from cp_ptp_planner.ros import setpoint_stream
    clock = FakeClock(100 * PERIOD)
    deadlines, stepped, lasts, done = [], [], [], threading.Event()

    def fake_sleep_until(deadline_ns, clock_ns, interrupted=None, **_):
        deadlines.append(deadline_ns)
        clock.ns = max(clock.ns, deadline_ns)
        return not done.is_set()
    monkeypatch.setattr(setpoint_stream, 'sleep_until', fake_sleep_until)

    def step(k, last):
        lasts.append(last)
        stepped.append((k, len(deadlines)))
        clock.ns += PERIOD // 10        # the step takes a tenth of a period
        if k == asleep_at or len(stepped) >= steps:
            if len(stepped) >= steps:
                done.set()
            thread.sleep()
        return k                        # one grid point at a time
    thread = setpoint_stream.StreamThread(SetpointGrid(0, PERIOD), step, clock_ns=clock,
                                          priority=0, catch_up_ns=8 * PERIOD, batch=batch)
    thread.start()
    thread.wake()
    done.wait(5.0)
    thread.stop()
    # Each step is told the last grid point of its group (k itself without a batch).
    assert lasts == [92 + ((k - 92) // batch + 1) * batch - 1 for k, _ in stepped]
    return deadlines, stepped


def test_a_batched_producer_steps_each_grid_point_once_in_groups(monkeypatch):
    deadlines, stepped = _run_stream_thread(monkeypatch, 4, 12)
    ks = [k for k, _ in stepped]
    assert ks == list(range(92, 104))      # from the first not too late: 100 - 8
    # One sleep per group of four, to the deadline of its last grid point, then the four
    # one after the other.
    assert [sleeps for _, sleeps in stepped] == [1] * 4 + [2] * 4 + [3] * 4
    assert deadlines[:3] == [95 * PERIOD, 99 * PERIOD, 103 * PERIOD]
    # One grid point per sleep without a batch.
    deadlines, single = _run_stream_thread(monkeypatch, 1, 3)
    assert [sleeps for _, sleeps in single] == [1, 2, 3]
    assert deadlines[:3] == [k * PERIOD for k, _ in single]


def test_a_batched_producer_stops_the_group_when_a_step_puts_the_stream_to_sleep(
        monkeypatch):
    _, stepped = _run_stream_thread(monkeypatch, 4, 3, asleep_at=93)
    assert [k for k, _ in stepped][:2] == [92, 93]      # 94 and 95 not stepped then
    from cp_ptp_planner.ros.setpoint_stream import StreamThread
    grid = SetpointGrid(0, PERIOD)
    for batch, catch_up in ((2, 0), (4, 3 * PERIOD), (0, PERIOD)):
        with pytest.raises(ValueError, match='batch'):
            StreamThread(grid, lambda k, last: k, priority=0, batch=batch, catch_up_ns=catch_up)


@pytest.mark.parametrize('late_periods', [1, 2, 5])
def test_a_late_wake_up_past_the_last_setpoint_still_publishes_it(late_periods):
    # A motion's last setpoint (11..14, the goal at 14) and the consumer oversleeping
    # past it: 14 is published late with its own index, the ones before it are missed.
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    for k in range(11, 15):
        ring.write(k, _q(k), _q(k), _q(k), 1)
    consumer, published = _consumer(ring, clock, grid)
    assert consumer.step() == 11 and consumer.step() == 12
    clock.ns = (14 + late_periods) * PERIOD + PERIOD // 2
    assert consumer.step() == 14 + late_periods
    assert [p[0] for p in published] == [11, 12, 14]
    np.testing.assert_array_equal(published[-1][1], _q(14))
    assert ring.verdict(13) == (MISSED, 1) and ring.verdict(14) == (PUBLISHED, 1)
    assert ring.missed_count == 1 and ring.published_count == 3
    assert ring.handled == 14 + late_periods
    consumer.step()                     # nothing more: the goal is published once
    assert len(published) == 3 and ring.missed_count == 1


def _block(first, count):
    return np.stack([np.stack([_q(k), 2.0 * _q(k), -_q(k)]) for k in
                     range(first, first + count)])


@given(st.integers(0, 40), st.integers(1, 6), st.one_of(st.none(), st.integers(-2, 50)),
       st.lists(st.integers(0, 5), max_size=3))
def test_rows_written_at_once_leave_the_ring_as_written_one_by_one(first, count, handled,
                                                                   seen):
    # The slots of one batch, written together (or one by one where they wrap around the
    # ring), with the consumer's handled mark and verdicts of slots it passed already.
    block = _block(first, count)
    rings = []
    for together in (True, False):
        ring = _ring(slots=8)
        for k in range(first - 8, first):       # what the slots held before
            ring.write(k, _q(k), _q(k), _q(k), 7)
        if handled is not None:
            ring.set_handled(handled)
        for i in seen:
            if i < count and handled is not None and first + i <= handled:
                ring.mark(first + i - 8, PUBLISHED)      # an older grid point's verdict
        if together:
            late = ring.write_rows(first, block, 3)
        else:
            late = sum(not ring.write(first + i, *block[i], 3) for i in range(count))
        rings.append((late, ring.ints.copy(), ring.values.copy(), ring.produced))
    (late, ints, values, produced), (late_one, ints_one, values_one, produced_one) = rings
    assert late == late_one
    assert late == (0 if handled is None else min(max(handled - first + 1, 0), count))
    np.testing.assert_array_equal(ints, ints_one)
    np.testing.assert_array_equal(values, values_one)
    assert produced == produced_one == first + count - 1
    ring = _ring(slots=8)
    ring.write_rows(first, block, 3)
    for i in range(max(count - 8, 0), count):
        q, qd, qdd, code = ring.read(first + i)
        assert code == 3 and ring.verdict(first + i) == (PENDING, 3)
        np.testing.assert_array_equal(np.stack([q, qd, qdd]), block[i])


def _batched_steps(monkeypatch, returns, count, raise_at=None):
    """Run a producer StreamThread (batches of 4) for ``count`` steps on a fake clock.

    :param returns: ``returns(k, last)``, what each step returns.
    :param raise_at: a grid point whose step raises.
    :returns: ``(calls, last_index, errors)``: each step's ``(k, last)``, the thread's
        newest grid point, and how often ``on_error`` was called.
    """
    import threading
    from cp_ptp_planner.ros import setpoint_stream
    clock = FakeClock(100 * PERIOD)
    done = threading.Event()
    monkeypatch.setattr(setpoint_stream, 'sleep_until',
                        lambda deadline_ns, clock_ns, interrupted=None: (
                            setattr(clock, 'ns', max(clock.ns, deadline_ns)) or not
                            done.is_set()))
    calls, errors = [], []

    def step(k, last):
        calls.append((k, last))
        if len(calls) >= count:
            done.set()
            thread.sleep()
        if k == raise_at:
            raise RuntimeError('a step that raised')
        return returns(k, last)
    thread = setpoint_stream.StreamThread(SetpointGrid(0, PERIOD), step, clock_ns=clock,
                                          priority=0, catch_up_ns=8 * PERIOD, batch=4,
                                          on_error=lambda: errors.append(1))
    thread.start()
    thread.wake()
    done.wait(5.0)
    thread.stop()
    return calls[:count], thread.last_index, len(errors)


def test_a_step_goes_on_after_the_grid_points_it_stepped(monkeypatch):
    # step(k, last) stepping the whole group at once: one call per wake-up; stepping
    # one grid point (or raising), the thread calls it again for the next.
    calls, last_index, errors = _batched_steps(
        monkeypatch, lambda k, last: k if k < 96 else last, 7, raise_at=93)
    assert calls == [(92, 95), (93, 95), (94, 95), (95, 95), (96, 99), (100, 103),
                     (104, 107)]
    assert last_index == 107 and errors == 1


def test_a_step_that_returns_nothing_counts_as_its_own_grid_point(monkeypatch):
    # A step written for one grid point (no return value) is stepped at each one of the
    # group and raises nothing: no on_error at every grid point.
    calls, last_index, errors = _batched_steps(monkeypatch, lambda k, last: None, 6)
    assert calls == [(92, 95), (93, 95), (94, 95), (95, 95), (96, 99), (97, 99)]
    assert last_index == 97 and errors == 0


def test_the_consumer_says_when_it_becomes_active_once_per_wake_up():
    # on_active before the first step after each idle wait (the streaming process holds
    # its CPU latency request from there), idle_wait while nothing moves (it releases it).
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    events = []

    def idle_wait():
        events.append('idle')
        clock.ns += PERIOD // 2             # time passes while it waits
        if events.count('idle') <= 2:       # woken twice, each time for two setpoints
            first = grid.next_index(clock.ns) + 1
            ring.awake = True
            for k in (first, first + 1):
                ring.write(k, _q(k), _q(k), _q(k), 0)
            ring.awake = False
            return True
        return False

    consumer = SlotConsumer(ring, grid, lambda k, *a: events.append(k), clock_ns=clock,
                            sleep=clock.sleep, idle_wait=idle_wait,
                            on_active=lambda: events.append('active'))
    consumer.run()
    assert events == ['idle', 'active', 12, 13, 'idle', 'active', 15, 16, 'idle']


def test_a_consumer_that_starts_warm_is_active_before_its_first_step():
    ring = _ring()
    grid = SetpointGrid(0, PERIOD)
    clock = FakeClock(10 * PERIOD + 1)
    ring.warm_until_ns = 13 * PERIOD
    events = []
    consumer = SlotConsumer(ring, grid, lambda k, *a: None, clock_ns=clock, sleep=clock.sleep,
                            idle_wait=lambda: events.append('idle') and False,
                            on_active=lambda: events.append('active'),
                            after_step=events.append)
    consumer.run()
    assert events == ['active', 11, 12, 13, 'idle']


class _Device:
    """A stand-in for /dev/cpu_dma_latency: a regular file, and who has it open."""

    def __init__(self, path):
        import os
        self.path = str(path)
        open(self.path, 'wb').close()
        self._os = os

    def holders(self):
        """File descriptors of this process open on the file."""
        os = self._os
        out = []
        for fd in os.listdir('/proc/self/fd'):
            try:
                if os.readlink(f'/proc/self/fd/{fd}') == self.path:
                    out.append(int(fd))
            except OSError:
                pass
        return out

    def value(self):
        import struct
        with open(self.path, 'rb') as f:
            data = f.read()
        return struct.unpack('=i', data)[0] if len(data) == 4 else data


@pytest.mark.parametrize('microseconds', [0, 20, 1_000_000])
def test_a_cpu_latency_request_writes_its_value_while_held_and_closes_on_release(
        tmp_path, microseconds):
    from cp_ptp_planner.ros.setpoint_stream import CpuLatencyRequest
    device = _Device(tmp_path / 'cpu_dma_latency')
    request = CpuLatencyRequest(microseconds, device.path)
    assert request.wanted and request.probe() is None and device.holders() == []
    assert request.granted
    assert device.value() == b''            # the probe opened and closed, wrote nothing
    assert request.hold() is None and request.held and len(device.holders()) == 1
    assert device.value() == microseconds   # a 32-bit number of microseconds
    assert request.hold() is None and len(device.holders()) == 1    # held once
    request.release()
    assert not request.held and device.holders() == []
    request.release()                       # idempotent
    assert request.hold() is None and len(device.holders()) == 1    # again at a wake-up
    request.release()


def test_no_cpu_latency_request_touches_nothing(tmp_path):
    from cp_ptp_planner.ros.setpoint_stream import CpuLatencyRequest, NO_CPU_LATENCY
    missing = str(tmp_path / 'no' / 'device')
    request = CpuLatencyRequest(NO_CPU_LATENCY, missing)
    assert not request.wanted and not request.granted
    assert request.probe() is None and request.hold() is None and not request.held
    request.release()


def test_a_refused_cpu_latency_request_is_not_tried_again_and_says_what_would_work(
        tmp_path, monkeypatch):
    import errno
    import os
    from cp_ptp_planner.ros import setpoint_stream
    missing = str(tmp_path / 'no' / 'device')
    request = setpoint_stream.CpuLatencyRequest(0, missing)
    error = request.probe()
    assert isinstance(error, FileNotFoundError) and request.error is error
    assert not request.granted
    opened = []
    monkeypatch.setattr(os, 'open', lambda *a: opened.append(a))
    assert request.hold() is error and not request.held and opened == []
    line = setpoint_stream.cpu_latency_refusal(0, OSError(errno.EACCES, 'Permission denied'))
    assert line.startswith('stream_cpu_latency 0: cannot open /dev/cpu_dma_latency '
                           '(Permission denied); the stream runs without a CPU latency '
                           'request')
    assert 'run it as root' in line and 'MODE="0660"' in line
    assert line.endswith('or set stream_cpu_latency -1 to skip the attempt')


def test_the_device_path_comes_from_the_environment_for_tests(monkeypatch):
    from cp_ptp_planner.ros import setpoint_stream
    monkeypatch.delenv(setpoint_stream.CPU_LATENCY_DEVICE_ENV, raising=False)
    assert setpoint_stream.cpu_latency_device() == '/dev/cpu_dma_latency'
    monkeypatch.setenv(setpoint_stream.CPU_LATENCY_DEVICE_ENV, '/tmp/x')
    assert setpoint_stream.cpu_latency_device() == '/tmp/x'
    assert setpoint_stream.CpuLatencyRequest(0).path == '/tmp/x'


def test_the_stream_thread_holds_the_cpu_latency_request_while_it_moves(tmp_path):
    import threading
    import time
    from cp_ptp_planner.ros.setpoint_stream import CpuLatencyRequest, StreamThread
    device = _Device(tmp_path / 'cpu_dma_latency')
    request = CpuLatencyRequest(0, device.path)
    seen, moving = [], threading.Event()

    def step(k, last):
        seen.append(request.held)
        if len(seen) >= 5:
            thread.sleep()
            moving.set()
        return k
    thread = StreamThread(SetpointGrid(0, PERIOD), step, priority=0, cpu_latency=request)
    thread.start()
    try:
        assert not request.held             # asleep: no request
        thread.wake()
        assert moving.wait(5.0)
        deadline = time.monotonic() + 5.0
        while request.held and time.monotonic() < deadline:
            time.sleep(0.01)
        assert seen == [True] * 5 and not request.held and device.holders() == []
        seen.clear()
        moving.clear()
        thread.wake()                       # the next motion holds it again
        assert moving.wait(5.0) and seen[0]
    finally:
        thread.stop()
    assert not request.held and device.holders() == []
