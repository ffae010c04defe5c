"""bench/stream_cost.py: the streaming process's CPU per setpoint, measured end to end."""

import os
import pathlib
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / 'bench'))
import stream_cost  # noqa: E402


def test_the_publish_percentiles_are_of_end_minus_begin_in_microseconds():
    rows = np.array([[0, 1_000, 1_000 + 1_000 * d] for d in range(1, 101)], dtype=np.int64)
    p50, p90, p99 = stream_cost.percentiles_us(rows)
    assert p50 == pytest.approx(50.5) and p90 == pytest.approx(90.1)
    assert p99 == pytest.approx(99.01)


def test_the_cpu_of_a_process_counts_its_threads_and_its_main_thread_apart():
    loop0, total0 = stream_cost.cpu_ns(os.getpid())
    sum(i * i for i in range(300_000))      # some CPU on the main thread
    loop1, total1 = stream_cost.cpu_ns(os.getpid())
    assert 0 < loop0 <= total0 and loop1 > loop0 and total1 - total0 >= loop1 - loop0


@pytest.mark.timeout(120)
def test_a_short_run_streams_to_its_reader_and_reports_the_cost_per_setpoint():
    result = stream_cost.run(seconds=2.0, rate=250, readers=1, priority=0)
    assert result['published'] + result['missed'] >= 200     # 1 s counted at 250 Hz
    assert 0 < result['loop_us'] <= result['process_us']
    p50, p90, p99 = result['publish_us']
    assert 0 < p50 <= p90 <= p99
