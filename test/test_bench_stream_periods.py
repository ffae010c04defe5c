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
                        'a long publish() nor a late wake-up: the slot was not written'), lines
    data = _run(late_publish_at=39, missing=40)
    lines = stream_periods.publish_side(data['trace'], PERIOD)
    assert lines[2].endswith('of a motion: a publish() of 3.080 ms'), lines
