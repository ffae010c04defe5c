"""The compiled-kernel helper: compiled at import, GIL released, errors without a signature."""

import math
import threading

import numpy as np
import pytest

from cp_ptp_planner.core.compiled import helper, kernel


@kernel('float64(float64[:], float64)')
def _weighted_sum(values, weight):
    total = 0.0
    for v in values:
        total += weight * math.sin(v)
    return total


@helper
def _squared_sine(v):
    return math.sin(v) * math.sin(v)


@kernel('float64(float64[:])')
def _mean_squared_sine(values):
    total = 0.0
    for v in values:
        total += _squared_sine(v)
    return total / len(values)


def test_a_helper_is_compiled_into_the_kernel_that_calls_it():
    values = np.linspace(-2.0, 2.0, 41)
    expected = sum(math.sin(v) ** 2 for v in values) / len(values)
    assert _mean_squared_sine(values) == pytest.approx(expected, rel=1e-14)
    assert _squared_sine.targetoptions['nogil'] is True


def test_a_kernel_is_compiled_when_defined():
    # One signature compiled at decoration: no compilation is left for the first call.
    assert len(_weighted_sum.signatures) == 1
    assert _weighted_sum.targetoptions['nogil'] is True
    assert _weighted_sum._cache.__class__.__name__ != 'NullCache'


def test_a_kernel_gives_the_python_values():
    values = np.linspace(-3.0, 3.0, 101)
    expected = 0.0
    for v in values:
        expected += 0.5 * math.sin(v)
    assert _weighted_sum(values, 0.5) == pytest.approx(expected, rel=1e-15, abs=1e-15)


def test_a_kernel_runs_in_threads():
    values = np.linspace(0.0, 1.0, 1000)
    results = []
    threads = [threading.Thread(target=lambda: results.append(_weighted_sum(values, 1.0)))
               for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == [results[0]] * 4


def test_a_kernel_without_signature_is_refused():
    with pytest.raises(TypeError, match='signature'):
        kernel('')
