"""bench/stream_periods.py: a long period is split into its publish() and delivery parts."""

import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / 'bench'))
import stream_periods  # noqa: E402

PERIOD = 1_000_000      # 1 kHz, ns
T0 = 1_700_000_000_000_000_000


def _run(late_publish_at=None, late_delivery_at=None, missing=None, n=50):
    """A saved run of one motion: publish() 0.1 ms after each grid time, delivery 0.2 ms."""
    stamps = [T0 + k * PERIOD for k in range(n) if k != missing]
    rows, setpoints = [], []
    for stamp in stamps:
        k = (stamp - T0) // PERIOD
        begin = stamp + 20_000
        end = begin + 80_000 + (3_000_000 if k == late_publish_at else 0)
        rows.append((stamp, begin, end))
        received = end + 200_000 + (2_000_000 if k == late_delivery_at else 0)
        # (monotonic s, DDS receive s, stamp as float): the window is on the monotonic time.
        setpoints.append((k * 1e-3, received * 1e-9, float(stamp)))
    return {'trace': np.array(rows, dtype=np.int64), 'setpoints': np.array(setpoints),
            'stamps': np.array(stamps, dtype=np.int64),
            'windows': np.array([[1.0, -1.0, 1.0]]), 'rate': 1000.0}


def test_a_long_publish_is_the_process_part_of_the_period():
    lines = stream_periods.recorder_side(_run(late_publish_at=20), PERIOD, top=2)
    assert lines[0].startswith('  received, LIN: 49 periods')
    # The period into grid point 20 is 3 ms longer, the next one 3 ms shorter: all of it
    # publish(), none delivery.
    assert sorted(lines[1:]) == ['    3.000 ms: publish() +3.000, delivery +0.000',
                                 '    3.000 ms: publish() -3.000, delivery +0.000'], lines


def test_a_late_delivery_is_the_delivery_part_of_the_period():
    lines = stream_periods.recorder_side(_run(late_delivery_at=30), PERIOD, top=2)
    assert sorted(lines[1:]) == ['    2.000 ms: publish() +0.000, delivery +2.000',
                                 '    2.000 ms: publish() +0.000, delivery -2.000'], lines


def test_the_process_side_counts_long_calls_and_names_a_skip_without_either():
    data = _run(late_publish_at=10, missing=40)
    lines = stream_periods.publish_side(data['trace'], PERIOD)
    assert 'over 0.5 ms 1, over 1 ms 1 of 49' in lines[1], lines
    assert lines[2] == ('  skipped 1 grid point(s) after grid point 39 of a motion: neither '
                        'a long publish() nor a wake-up over 1.25 periods late: the slot was '
                        'not written, or the wake-up was 0.75-1.25 periods late (a trace '
                        'without wake-up times)'), lines
    data = _run(late_publish_at=39, missing=40)
    lines = stream_periods.publish_side(data['trace'], PERIOD)
    assert lines[2].endswith('of a motion: a publish() of 3.080 ms'), lines


def _traced(steps):
    """5-column trace rows of grid points 0 to 49; ``steps``: ``{k: (slept to, woke, took)}``.

    A step not given slept to its own grid point, woke 20 us after it and published in
    80 us; a grid point without a row is skipped.
    """
    rows = []
    for k in range(50):
        if k in steps and steps[k] is None:
            continue
        slept_to, woke, took = steps.get(k, (k, k + 0.02, 0.08))
        begin = T0 + int(round((woke + 0.01) * PERIOD))
        rows.append((T0 + k * PERIOD, begin, begin + int(round(took * PERIOD)),
                     T0 + int(round(woke * PERIOD)), T0 + slept_to * PERIOD))
    return np.array(rows, dtype=np.int64)


def test_wake_up_times_tell_a_slept_through_grid_point_from_an_unwritten_slot():
    def skip_line(steps):
        lines = stream_periods.publish_side(_traced(steps), PERIOD)
        [line] = [line for line in lines if 'skipped' in line]
        return line.split('of a motion: ')[1]
    # The step for 40 woke 0.8 period late and went on with 41, published 0.2 period
    # early: publish times alone would make that an unwritten slot.
    assert skip_line({40: None, 41: (40, 40.8, 0.08)}) == 'a wake-up 0.800 ms late'
    # 40 had a step of its own, on time, which found nothing to publish.
    assert skip_line({40: None}) == 'the slot was not written when the process read it'
    # 39's publish() took 3 ms: the step after it began at once, slept through 40 and 41.
    assert skip_line({39: (39, 39.02, 3.0), 40: None, 41: None, 42: (40, 42.04, 0.08)}) == \
        'the step before ended 2.030 ms after the first of them (its publish() took 3.000 ms)'


def test_a_motion_sent_when_the_last_one_ended_is_no_skip_inside_a_motion():
    # Two motions, the second sent when the first ended: its first setpoint two grid
    # points after the first's last. By their spans (started .. finished, up to the grid
    # point after the end) the gap lies between motions; a grid point missing inside the
    # second one is still a skip.
    data = _run(missing=20, n=40)
    stamps = data['trace'][:, 0]
    first_end = T0 + 19 * PERIOD - PERIOD // 3          # ends between grid points 18 and 19
    spans = np.array([[T0, first_end + PERIOD - 1], [T0 + 21 * PERIOD, T0 + 39 * PERIOD]])
    inside = stream_periods.inside_motions(stamps, spans)
    assert not inside[19] and inside[:19].all() and inside[20:].all()
    assert not any('skipped' in line
                   for line in stream_periods.publish_side(data['trace'], PERIOD, spans))
    without_spans = stream_periods.publish_side(data['trace'], PERIOD)
    assert sum('skipped' in line for line in without_spans) == 1
    data = _run(missing=30, n=40)
    lines = stream_periods.publish_side(data['trace'], PERIOD, spans)
    assert [line for line in lines if 'skipped' in line] == [
        '  skipped 1 grid point(s) after grid point 8 of a motion: neither a long publish() '
        'nor a wake-up over 1.25 periods late: the slot was not written, or the wake-up was '
        '0.75-1.25 periods late (a trace without wake-up times)'], lines


def test_a_step_is_inside_a_motion_only_within_one_span():
    stamps = np.array([T0 + k * PERIOD for k in range(6)])
    met = np.array([[T0, T0 + 2 * PERIOD + PERIOD // 2], [T0 + 3 * PERIOD, T0 + 5 * PERIOD]])
    assert stream_periods.inside_motions(stamps, met).tolist() == \
        [True, True, False, True, True]
    assert stream_periods.inside_motions(stamps, np.zeros((0, 2), np.int64)).tolist() == \
        [False] * 5


def _status(event, rid, stamp_ns):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    stamp = f'{stamp_ns // 1_000_000_000}.{stamp_ns % 1_000_000_000:09d}'
    return DiagnosticStatus(values=[KeyValue(key='event', value=event),
                                    KeyValue(key='request_id', value=rid),
                                    KeyValue(key='stamp', value=stamp)])


def test_the_benchmark_takes_the_motions_spans_from_the_status_stamps():
    import stream
    end = T0 + 10 * PERIOD + 123_456              # a motion's end lies between grid points
    statuses = [_status('started', '1', T0), _status('finished', '1', end),
                # queued behind it: starts where it ended, one motion for the stream
                _status('started', '2', end), _status('finished', '2', T0 + 20 * PERIOD),
                _status('started', '3', T0 + 22 * PERIOD),
                _status('stopped', '3', T0 + 30 * PERIOD),
                _status('started', '4', T0 + 40 * PERIOD)]         # still moving: no span
    spans = stream._motion_spans(statuses, PERIOD)
    # Each end reaches to just under a period after it: the setpoint at rest is the next
    # grid point.
    assert spans.tolist() == [[T0, T0 + 21 * PERIOD - 1], [T0 + 22 * PERIOD, T0 + 31 * PERIOD - 1]]


def test_bench_stream_reads_traces_of_five_columns():
    # bench/stream.py's own stats of a saved trace: per setpoint the delivery (DDS receive
    # minus the return of publish()), and the process's skips inside the motion.
    import stream
    rows = _traced({40: None})
    setpoints = [(0.0, (int(end) + 200_000) * 1e-9, int(stamp)) for stamp, _, end, _, _ in rows]
    delivery = stream._delivery_stats(rows, setpoints)
    assert delivery['missed'] == 0 and delivery['periods'] == 49
    np.testing.assert_allclose(delivery['jitter'], 200e-6, atol=1e-6)   # s near 1.7e9
    spans = np.array([[T0, T0 + 49 * PERIOD]])
    stats = stream._trace_stats(rows, 1000.0, spans)
    assert stats['missed'] == 1 and stats['periods'] == 49


def test_the_skips_are_counted_per_cause_in_grid_points():
    import stream
    rows = _traced({10: None, 11: (10, 10.9, 0.08),                    # late wake-up: 1
                    20: None, 21: None,                                # not written: 2
                    29: (29, 29.02, 2.5), 30: None, 31: None, 32: (30, 32.0, 0.08)})
    spans = np.array([[T0, T0 + 49 * PERIOD]])
    counts = stream_periods.skip_counts(rows, PERIOD,
                                        *stream_periods.trace_steps(rows, PERIOD, spans))
    assert counts == {'late wake-up': 1, 'late step': 2, 'not written': 2}
    assert stream._trace_stats(rows, 1000.0, np.array([[T0, T0 + 49 * PERIOD]]))['causes'] \
        == counts
    assert stream._skip_words('two readers', counts) == (
        'two readers 5 (1 slept through after a late wake-up, 2 after a step that ended '
        'late, 2 not written when read)')
    assert stream_periods.skip_counts(
        rows[:, :3], PERIOD, *stream_periods.trace_steps(rows, PERIOD)) is None
