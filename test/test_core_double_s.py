"""The jerk-limited double-S profile: closed forms, every case, limits, optimality."""

import math

from hypothesis import example, given, settings, strategies as st
import numpy as np
import pytest
from scipy.optimize import linprog

from cp_ptp_planner.core.double_s import (JerkProfile, make_jerk_profile, stretched_axis,
                                          stretched_timing, stretched_velocity,
                                          time_optimal_axis, time_optimal_timing)
from cp_ptp_planner.core.errors import InfeasibleTimingError, InvalidInputError
from cp_ptp_planner.core.profiles import make_profile, MIN_DISTANCE

RTOL = 1e-9


def jerk(distance, v, a, j, duration=None):
    return make_profile('jerk', distance, v, a, max_jerk=j, duration=duration)


# --------------------------------------------------------------------------- closed forms


def test_known_values():
    # h = v = a = j = 1: neither limit reached, t_j = (h / (2 j))^(1/3), t_e = 4 t_j.
    p = jerk(1.0, 1.0, 1.0, 1.0)
    assert p.duration == pytest.approx(3.174802, abs=5e-7)
    assert p.duration == pytest.approx(4.0 * 0.5 ** (1.0 / 3.0), rel=1e-15)
    # h = 10, v = 2, a = 3, j = 10: both reached, t_j = a / j, t_a = t_j + v / a.
    p = jerk(10.0, 2.0, 3.0, 10.0)
    assert p.duration == pytest.approx(5.966667, abs=5e-7)
    assert p.jerk_time == pytest.approx(0.3, rel=1e-15)
    assert p.accel_time == pytest.approx(0.3 + 2.0 / 3.0, rel=1e-15)
    assert p.cruise_time == pytest.approx(10.0 / 2.0 - (0.3 + 2.0 / 3.0), rel=1e-14)
    assert (p.peak_velocity, p.peak_acceleration, p.peak_jerk) == pytest.approx((2, 3, 10))


@pytest.mark.parametrize('h, v, a, j, t_j, t_a, t_v, v_lim, a_lim', [
    # velocity and acceleration limits reached (v j >= a^2, h >= v t_a)
    (10.0, 2.0, 3.0, 10.0, 0.3, 0.3 + 2.0 / 3.0, 5.0 - (0.3 + 2.0 / 3.0), 2.0, 3.0),
    # velocity limit reached, acceleration limit not (v j < a^2): t_j = sqrt(v / j)
    (10.0, 1.0, 10.0, 1.0, 1.0, 2.0, 8.0, 1.0, 1.0),
    # acceleration limit reached, velocity limit not: t_a = (a^2/j + sqrt(a^4/j^2 + 4ha)) / 2a
    (1.0, 10.0, 1.0, 10.0, 0.1, (0.1 + math.sqrt(0.01 + 4.0)) / 2.0, 0.0,
     (0.1 + math.sqrt(0.01 + 4.0)) / 2.0 - 0.1, 1.0),
    # neither: t_j = (h / (2 j))^(1/3), a_lim = j t_j, v_lim = j t_j^2
    (2.0, 10.0, 10.0, 4.0, 0.25 ** (1.0 / 3.0), 2.0 * 0.25 ** (1.0 / 3.0), 0.0,
     4.0 * 0.25 ** (2.0 / 3.0), 4.0 * 0.25 ** (1.0 / 3.0)),
])
def test_every_case_against_the_textbook_formulas(h, v, a, j, t_j, t_a, t_v, v_lim, a_lim):
    p = jerk(h, v, a, j)
    assert p.jerk_time == pytest.approx(t_j, rel=1e-12)
    assert p.accel_time == pytest.approx(t_a, rel=1e-12)
    assert p.cruise_time == pytest.approx(t_v, rel=1e-12, abs=1e-12)
    assert p.duration == pytest.approx(2.0 * t_a + t_v, rel=1e-12)
    assert p.peak_velocity == pytest.approx(v_lim, rel=1e-12)
    assert p.peak_acceleration == pytest.approx(a_lim, rel=1e-12)
    # The distance is covered: h = v_lim (t_a + t_v).
    assert v_lim * (t_a + t_v) == pytest.approx(h, rel=1e-12)


def test_segment_formulas_by_hand():
    # h = 10, v = 2, a = 3, j = 10: t_j = 0.3, t_a = 29 / 30, t_e = 179 / 30.
    p = jerk(10.0, 2.0, 3.0, 10.0)
    t_e = 179.0 / 30.0
    assert p.duration == pytest.approx(t_e, rel=1e-15)
    # jerk phase: s = j t^3 / 6, v = j t^2 / 2, a = j t
    assert p.sample_jerk(0.15) == pytest.approx((10 * 0.15 ** 3 / 6, 5 * 0.15 ** 2, 1.5, 10))
    # constant acceleration: v = a (t - t_j / 2), s = a (3 t^2 - 3 t_j t + t_j^2) / 6
    assert p.sample_jerk(0.5) == pytest.approx(
        (3.0 * (3 * 0.25 - 3 * 0.3 * 0.5 + 0.09) / 6.0, 3.0 * (0.5 - 0.15), 3.0, 0.0))
    # jerk -j up to the cruise: v = v_lim - j (t_a - t)^2 / 2
    t = 29.0 / 30.0 - 0.1
    assert p.sample_jerk(t)[1:] == pytest.approx((2.0 - 5.0 * 0.01, 1.0, -10.0))
    # cruise: s = v_lim (t - t_a / 2)
    assert p.sample_jerk(3.0) == pytest.approx((2.0 * (3.0 - 29.0 / 60.0), 2.0, 0.0, 0.0))
    # deceleration mirrored: s = h - j u^3 / 6, v = j u^2 / 2, a = -j u, u = t_e - t; the
    # acceleration climbs back to 0, so the jerk of the last segment is +j
    assert p.sample_jerk(t_e - 0.15) == pytest.approx(
        (10.0 - 10 * 0.15 ** 3 / 6, 5 * 0.15 ** 2, -1.5, 10.0))
    assert p.sample_jerk(t_e - 0.5)[1:] == pytest.approx((3.0 * (0.5 - 0.15), -3.0, 0.0))


def test_derivatives_are_consistent_in_every_segment():
    # Central differences of s, v and a give v, a and the jerk everywhere inside a segment.
    for args in ((10.0, 2.0, 3.0, 10.0), (1.0, 1.0, 1.0, 1.0), (-3.0, 1.0, 10.0, 1.0)):
        p = jerk(*args)
        t = np.linspace(0.0, p.duration, 1001)[1:-1]
        d = 1e-6
        s0, v0, a0, j0 = p.sample_jerk(t)
        sp, vp, ap, _ = p.sample_jerk(t + d)
        sm, vm, am, _ = p.sample_jerk(t - d)
        same = (p.sample_jerk(t + d)[3] == j0) & (p.sample_jerk(t - d)[3] == j0)
        np.testing.assert_allclose((sp - sm) / (2 * d), v0, atol=1e-7)
        # (Away from the jerk switches, where a has a kink.)
        np.testing.assert_allclose(((vp - vm) / (2 * d))[same], a0[same], atol=1e-7)
        np.testing.assert_allclose(((ap - am) / (2 * d))[same], j0[same], atol=1e-6)
        assert np.count_nonzero(same) > 990


def test_millimetre_scale_inputs():
    # h = 900, v = 2000, a = 18000, j = 190000 gave a negative duration in another library.
    p = jerk(900.0, 2000.0, 18000.0, 190000.0)
    t_j = 18000.0 / 190000.0
    t_a = t_j + 2000.0 / 18000.0
    assert p.duration > 0.0 and p.cruise_time > 0.0
    assert p.duration == pytest.approx(2.0 * t_a + 900.0 / 2000.0 - t_a, rel=1e-14)
    _check_profile(p, 900.0, 2000.0, 18000.0, 190000.0)


@pytest.mark.parametrize('h', [1e-6, -1e-6, 1e-10, 1e-14, -1e-14, 1e-300, MIN_DISTANCE])
def test_tiny_distances(h):
    p = jerk(h, 1.0, 1.0, 1.0)
    # Neither limit reached: t_e = 4 (|h| / 2)^(1/3), full relative precision.
    assert p.duration == pytest.approx(4.0 * (abs(h) / 2.0) ** (1.0 / 3.0), rel=1e-14)
    assert p.sample(p.duration)[0] == h and p.sample(0.0)[0] == 0.0
    _check_profile(p, h, 1.0, 1.0, 1.0)


@pytest.mark.parametrize('h', [0.0, -0.0, 5e-324, -MIN_DISTANCE / 2.0])
def test_zero_and_subnormal_distances_do_not_move(h):
    p = jerk(h, 1.0, 2.0, 3.0)
    assert p.duration == 0.0 and p.peak_velocity == 0.0 and p.peak_jerk == 0.0
    s, v, a, j = p.sample_jerk(np.array([-1.0, 0.0, 1.0]))
    assert np.all(np.abs(s) <= abs(h)) and not np.any(v) and not np.any(a) and not np.any(j)
    stretched = jerk(h, 1.0, 2.0, 3.0, duration=2.0)
    assert stretched.duration == 2.0 and stretched.sample(1.0) == (0.0, 0.0, 0.0)


def test_negative_distance_mirrors():
    p, m = jerk(4.0, 1.5, 2.0, 7.0), jerk(-4.0, 1.5, 2.0, 7.0)
    assert m.direction == -1.0 and m.duration == p.duration
    t = np.linspace(-0.5, p.duration + 0.5, 777)
    for x, y in zip(p.sample_jerk(t), m.sample_jerk(t)):
        np.testing.assert_array_equal(y, -x)


def test_sample_types_and_clamping():
    p = jerk(2.0, 1.0, 2.0, 5.0)
    assert all(isinstance(x, float) for x in p.sample(0.3))
    s, v, a = p.sample(np.array([[-1.0, 0.0], [p.duration, 99.0]]))
    assert s.shape == (2, 2)
    np.testing.assert_array_equal(s, [[0.0, 0.0], [2.0, 2.0]])
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(a, 0.0)
    assert isinstance(p, JerkProfile) and p.kind == 'jerk'
    assert p.decel_start == p.duration - p.accel_time and p.decel_time == p.accel_time
    assert (p.max_velocity, p.max_acceleration, p.max_jerk) == (1.0, 2.0, 5.0)


# --------------------------------------------------------------------------- stretching


@pytest.mark.parametrize('args', [(10.0, 2.0, 3.0, 10.0), (1.0, 1.0, 1.0, 1.0),
                                  (1.0, 10.0, 1.0, 10.0), (10.0, 1.0, 10.0, 1.0)])
@pytest.mark.parametrize('factor', [1.0, 1.0 + 1e-9, 1.001, 1.2, 2.0, 10.0, 1e4])
def test_stretch_to_a_duration(args, factor):
    p = jerk(*args)
    q = jerk(*args, duration=p.duration * factor)
    assert q.duration == p.duration * factor
    assert q.minimum_duration == p.duration
    assert q.peak_velocity <= p.peak_velocity * (1 + RTOL)
    # The cruise velocity solves t_e(v) = h / v + t_a(v) = T.
    assert abs(args[0]) / q.peak_velocity + q.accel_time == pytest.approx(q.duration, rel=1e-9)
    _check_profile(q, *args)


def test_stretch_branches_match_the_duration_equation():
    # Both branches of the inverse of t_e(v): with and without the acceleration limit.
    h, v, a, j = 10.0, 3.0, 2.0, 4.0
    for T in np.geomspace(jerk(h, v, a, j).duration, 1e3, 60):
        vel = float(stretched_velocity(h, T, v, a, j))
        t_j = min(math.sqrt(vel / j), a / j)
        assert h / vel + t_j + vel / (j * t_j) == pytest.approx(T, rel=1e-12)


def test_stretch_too_short_raises_with_minimum():
    p = jerk(10.0, 2.0, 3.0, 10.0)
    with pytest.raises(InfeasibleTimingError, match=r'at least 5\.96667 s') as err:
        jerk(10.0, 2.0, 3.0, 10.0, duration=5.9)
    assert err.value.minimum_duration == p.duration
    # Rounding below the minimum is accepted as the minimum.
    assert jerk(10.0, 2.0, 3.0, 10.0, duration=p.duration * (1 - 1e-12)).duration == p.duration


@pytest.mark.parametrize('kwargs, match', [
    ({'max_jerk': None}, 'needs max_jerk'),
    ({'max_jerk': 0.0}, 'max_jerk is 0.0'),
    ({'max_jerk': math.nan}, 'max_jerk is nan'),
    ({'max_jerk': 1.0, 'max_deceleration': 2.0}, 'symmetric'),
    ({'max_jerk': 1.0, 'duration': -1.0}, 'duration is -1.0'),
    ({'max_jerk': 1.0, 'duration': 'x'}, 'duration must be a number'),
])
def test_bad_input_raises(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        make_profile('jerk', 1.0, 1.0, 1.0, **kwargs)


def test_bad_distance_and_limits_raise():
    with pytest.raises(InvalidInputError, match='distance is inf'):
        make_jerk_profile(math.inf, 1.0, 1.0, 1.0)
    with pytest.raises(InvalidInputError, match='max_acceleration is -1.0'):
        make_jerk_profile(1.0, 1.0, -1.0, 1.0)


# --------------------------------------------------------------------------- properties


def _check_profile(p, h, v_max, a_max, j_max, n=4001):
    """Endpoints, limits of v, a and the sampled jerk, continuity of s, v, a."""
    t = np.linspace(0.0, p.duration, n)
    s, v, a, j = p.sample_jerk(t)
    assert s[0] == 0.0 and s[-1] == float(np.where(abs(h) < MIN_DISTANCE, 0.0, h))
    assert v[0] == 0.0 and v[-1] == 0.0 and a[0] == 0.0 and a[-1] == 0.0
    assert np.max(np.abs(v)) <= v_max * (1 + RTOL)
    assert np.max(np.abs(a)) <= a_max * (1 + RTOL)
    assert np.max(np.abs(j)) <= j_max * (1 + RTOL)
    # v, a and s stay on the right side: no overshoot past the goal, no reversal.
    assert np.all(np.sign(h) * v >= 0.0)
    assert np.all(np.abs(s) <= abs(h) * (1 + 1e-12))
    if p.duration == 0.0:
        return
    dt = p.duration / (n - 1)
    # Continuity: no step larger than the next derivative's bound allows (plus rounding).
    scale = abs(h) * 1e-12
    assert np.max(np.abs(np.diff(s))) <= v_max * dt * (1 + 1e-6) + scale
    assert np.max(np.abs(np.diff(v))) <= a_max * dt * (1 + 1e-6) + scale / p.duration
    assert np.max(np.abs(np.diff(a))) <= j_max * dt * (1 + 1e-6) + scale / p.duration ** 2
    # Continuity at the segment joins themselves (left and right limits agree).
    joins = np.array([p.jerk_time, p.accel_time - p.jerk_time, p.accel_time, p.decel_start,
                      p.decel_start + p.jerk_time, p.duration - p.jerk_time])
    eps = p.duration * 1e-10
    left, right = p.sample(joins - eps), p.sample(joins + eps)
    for lo, hi, bound in zip(left, right, (v_max, a_max, j_max)):
        assert np.max(np.abs(hi - lo)) <= 2 * eps * bound * (1 + 1e-6) + scale


_limit = st.floats(1e-2, 1e3)


@settings(max_examples=300, deadline=None)
@given(h=st.one_of(st.floats(-1e3, 1e3), st.floats(-1e-5, 1e-5)), v=_limit, a=_limit,
       j=st.floats(1e-1, 1e5), stretch=st.one_of(st.none(), st.floats(1.0, 50.0)))
@example(h=1e-6, v=1.0, a=1.0, j=1.0, stretch=None)
@example(h=900.0, v=2000.0, a=18000.0, j=190000.0, stretch=None)
@example(h=1e-14, v=2.0, a=3.0, j=10.0, stretch=3.0)
def test_profile_properties(h, v, a, j, stretch):
    p = jerk(h, v, a, j)
    _check_profile(p, h, v, a, j)
    if stretch is not None and p.duration > 0.0:
        q = jerk(h, v, a, j, duration=p.duration * stretch)
        assert q.duration == p.duration * stretch
        _check_profile(q, h, v, a, j)
    # Time-optimal: at least one limit is reached (the jerk always, in the ramps), and
    # the cruise velocity is the velocity limit or the ramps alone cover the distance.
    if p.duration > 0.0:
        assert p.peak_jerk == j
        assert (p.peak_velocity == pytest.approx(v, rel=1e-12)
                or p.cruise_time == 0.0)


# --------------------------------------------------------------------------- optimality


def _max_distance(T, v, a, j, n=150):
    """Largest rest-to-rest distance in time ``T``: a linear programme over the jerk.

    Independent of the closed forms: piecewise-constant jerk on ``n`` steps, exact
    integration, velocity and acceleration limits at the steps, rest at both ends.
    """
    dt = T / n
    # State after each step as a linear map of the jerks: a_k, v_k, s_k.
    A = np.zeros((n + 1, n))
    V = np.zeros((n + 1, n))
    S = np.zeros((n + 1, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = 1.0
        A[k + 1] = A[k] + e * dt
        V[k + 1] = V[k] + A[k] * dt + e * dt * dt / 2.0
        S[k + 1] = S[k] + V[k] * dt + A[k] * dt * dt / 2.0 + e * dt ** 3 / 6.0
    res = linprog(-S[n], A_ub=np.vstack([A, -A, V, -V]),
                  b_ub=np.concatenate([np.full(2 * (n + 1), a), np.full(2 * (n + 1), v)]),
                  A_eq=np.vstack([A[n], V[n]]), b_eq=[0.0, 0.0], bounds=[(-j, j)] * n,
                  method='highs')
    assert res.status == 0
    return -res.fun


@settings(max_examples=4, deadline=None)
@given(h=st.floats(0.05, 20.0), v=st.floats(0.2, 5.0), a=st.floats(0.2, 10.0),
       j=st.floats(0.5, 100.0))
@example(h=10.0, v=2.0, a=3.0, j=10.0)       # velocity and acceleration limits reached
@example(h=1.0, v=1.0, a=1.0, j=1.0)         # neither
@example(h=1.0, v=10.0, a=1.0, j=10.0)       # acceleration only
@example(h=10.0, v=1.0, a=10.0, j=1.0)       # velocity only
@example(h=3.0, v=1.0, a=2.0, j=50.0)        # short jerk ramps
def test_optimal_against_bisection_on_the_duration(h, v, a, j):
    n = 120
    t_e = jerk(h, v, a, j).duration
    lo, hi = 0.9 * t_e, 1.1 * t_e
    # Nothing 10 % faster exists, and 10 % slower is feasible.
    assert _max_distance(lo, v, a, j, n) < h <= _max_distance(hi, v, a, j, n)
    for _ in range(9):
        mid = 0.5 * (lo + hi)
        if _max_distance(mid, v, a, j, n) >= h:
            hi = mid
        else:
            lo = mid
    # The grid restricts the jerk switching times to multiples of t_e / n, so the bisection
    # may be slower than the true optimum by a few grid steps, but never faster.
    assert t_e <= hi * (1 + 1e-9)
    assert hi <= t_e * (1 + 4.0 / n)


def test_time_optimal_timing_vectorised():
    h = np.array([0.0, 1.0, 10.0, 900.0])
    v, t_j, t_a, t_v, t_e = time_optimal_timing(h, np.array([1.0, 1.0, 2.0, 2000.0]),
                                                np.array([1.0, 1.0, 3.0, 18000.0]),
                                                np.array([1.0, 1.0, 10.0, 190000.0]))
    assert t_e[0] == 0.0 and v[0] == 0.0
    np.testing.assert_allclose(t_e[1:], [jerk(1, 1, 1, 1).duration, jerk(10, 2, 3, 10).duration,
                                         jerk(900, 2000, 18000, 190000).duration], rtol=1e-15)
    np.testing.assert_allclose(t_e, 2 * t_a + t_v, rtol=1e-15)


@settings(max_examples=200, deadline=None)
@given(h=st.one_of(st.just(0.0), st.floats(1e-9, 30.0)), v=st.floats(0.05, 20.0),
       a=st.floats(0.05, 50.0), j=st.floats(0.5, 5000.0), stretch=st.floats(1.0, 20.0))
def test_one_axis_float_timing_equals_the_vectorised_one(h, v, a, j, stretch):
    # The PTP planner's per-axis float functions round exactly as the numpy ones.
    ref = [float(x) for x in time_optimal_timing(h, v, a, j)]
    assert list(time_optimal_axis(h, v, a, j)) == ref
    T = ref[4] * stretch + 1e-3
    ref2 = [float(x) for x in stretched_timing(h, T, v, a, j, ref[0])]
    assert list(stretched_axis(h, T, v, a, j, ref[0])) == ref2
    assert list(stretched_axis(h, T, v, a, j, ref[0])) == [
        float(x) for x in stretched_timing(h, T, v, a, j)]
