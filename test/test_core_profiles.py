"""1-D profiles against the lecture's closed forms, doc/errata.md, and random properties."""

import math

from hypothesis import example, given, settings, strategies as st
import numpy as np
import pytest

from cp_ptp_planner.core.errors import InfeasibleTimingError, InvalidInputError
from cp_ptp_planner.core.profiles import (checked_seconds, make_profile, MIN_DISTANCE, Profile,
                                          shape_factor, stretched_axis, stretched_timing,
                                          time_optimal_axis, time_optimal_timing)

RTOL = 1e-9


def _cumtrapz(y, t):
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


# --------------------------------------------------------------------------- trapezoid


def test_trapezoid_slide_parameters_and_table():
    # s_e = 10, v_max = 2, a_max = 1: t_a = 2, t_e = 10 / 2 + 2 = 7, t_v = 5 (by hand).
    p = make_profile('trapezoid', 10.0, 2.0, 1.0)
    assert (p.accel_time, p.decel_start, p.duration) == pytest.approx((2.0, 5.0, 7.0))
    assert p.decel_time == pytest.approx(2.0)
    assert p.peak_velocity == pytest.approx(2.0) and p.peak_acceleration == pytest.approx(1.0)
    v_max, a_max, t_a, t_e = 2.0, 1.0, 2.0, 7.0
    t1 = np.array([0.0, 0.5, 1.5])
    s, v, a = p.sample(t1)
    np.testing.assert_allclose(s, 0.5 * a_max * t1 ** 2)
    np.testing.assert_allclose(v, a_max * t1)
    np.testing.assert_allclose(a, a_max)
    t2 = np.array([2.0, 3.3, 4.9])
    s, v, a = p.sample(t2)
    np.testing.assert_allclose(s, v_max * t2 - 0.5 * v_max ** 2 / a_max)
    np.testing.assert_allclose(v, v_max)
    np.testing.assert_allclose(a, 0.0)
    t3 = np.array([5.5, 6.2, 6.99])
    s, v, a = p.sample(t3)
    np.testing.assert_allclose(s, v_max * (t_e - t_a) - 0.5 * a_max * (t_e - t3) ** 2)
    np.testing.assert_allclose(v, v_max - a_max * (t3 - 5.0))
    np.testing.assert_allclose(a, -a_max)
    # s_e = v t_a + v (t_e - 2 t_a) (the slide's integration of velocities).
    assert p.sample(t_e)[0] == pytest.approx(v_max * t_a + v_max * (t_e - 2 * t_a))


def test_trapezoid_triangular_case():
    # s_e = 1 < v^2 / a = 4: v_lim = sqrt(a s_e) = 1, t_a = 1, t_e = 2.
    p = make_profile('trapezoid', 1.0, 2.0, 1.0)
    assert p.peak_velocity == pytest.approx(math.sqrt(1.0 * 1.0))
    assert (p.accel_time, p.decel_start, p.duration) == pytest.approx((1.0, 1.0, 2.0))
    assert p.cruise_time == pytest.approx(0.0)
    # The untreated slide formula t_e = s/v + v/a = 2.5 with v = v_max overshoots 1.
    assert p.duration < 1.0 / 2.0 + 2.0 / 1.0
    t = np.linspace(0.0, p.duration, 2001)
    s, v, a = p.sample(t)
    assert np.max(np.abs(v)) <= 1.0 * (1 + RTOL)
    assert s[-1] == 1.0 and np.all(np.diff(s) >= -1e-15)


def test_negative_and_zero_distance():
    p = make_profile('trapezoid', -10.0, 2.0, 1.0)
    q = make_profile('trapezoid', 10.0, 2.0, 1.0)
    t = np.linspace(-1.0, 8.0, 91)
    for x, y in zip(p.sample(t), q.sample(t)):
        np.testing.assert_allclose(x, -y)
    assert p.direction == -1.0 and p.peak_velocity == pytest.approx(2.0)
    for kind in ('trapezoid', 'sine'):
        z = make_profile(kind, 0.0, 2.0, 1.0)
        assert z.duration == 0.0 and z.peak_velocity == 0.0 and z.direction == 0.0
        assert z.sample(0.3) == (0.0, 0.0, 0.0)
        zs = make_profile(kind, 0.0, 2.0, 1.0, duration=3.0)
        assert zs.duration == 3.0
        s, v, a = zs.sample(np.linspace(0.0, 3.0, 7))
        assert not np.any(s) and not np.any(v) and not np.any(a)


def test_sample_types_and_clamping():
    p = make_profile('sine', 3.0, 1.0, 2.0)
    s, v, a = p.sample(0.25)
    assert all(isinstance(x, float) for x in (s, v, a))
    t = np.linspace(-1.0, p.duration + 1.0, 12).reshape(3, 4)
    s, v, a = p.sample(t)
    assert s.shape == v.shape == a.shape == (3, 4)
    assert p.sample(-5.0) == (0.0, 0.0, 0.0)
    assert p.sample(p.duration + 5.0) == (3.0, 0.0, 0.0)
    # Trapezoid: right-continuous accelerations, at rest from t_e on.
    q = make_profile('trapezoid', 3.0, 1.0, 2.0)
    assert q.sample(0.0)[2] == 2.0 and q.sample(-1e-9)[2] == 0.0
    assert q.sample(q.duration) == (3.0, 0.0, 0.0)


# --------------------------------------------------------------------------- sine


def slide_sine_s(t, a_max, t_a):
    """The sine ramp position as printed on the slide (8 pi instead of 8 pi^2)."""
    return a_max * (0.25 * t ** 2 + t_a ** 2 / (8 * math.pi) * (np.cos(2 * math.pi * t / t_a) - 1))


def corrected_sine_s(t, a_max, t_a):
    """The sine ramp position with 8 pi^2 (doc/errata.md, "Sine profile position")."""
    return a_max * (0.25 * t ** 2 + t_a ** 2 / (8 * math.pi ** 2)
                    * (np.cos(2 * math.pi * t / t_a) - 1))


def _integrates_sine_acceleration(s_func, a_max=1.5, t_a=2.0):
    """Whether ``s_func`` is the double integral of a_max sin^2(pi t / t_a) on [0, t_a]."""
    t = np.linspace(0.0, t_a, 20001)
    acc = a_max * np.sin(math.pi * t / t_a) ** 2
    s_num = _cumtrapz(_cumtrapz(acc, t), t)
    return np.allclose(s_func(t, a_max, t_a), s_num, atol=1e-6, rtol=0)


def test_sine_position_against_double_integral():
    assert _integrates_sine_acceleration(corrected_sine_s)
    # The check discriminates: the slide's version fails it and goes negative early.
    assert not _integrates_sine_acceleration(slide_sine_s)
    assert slide_sine_s(0.3, 1.5, 2.0) < 0.0
    # The product samples the corrected formula.
    p = make_profile('sine', 10.0, 1.5, 1.5)  # t_a = 2 v / a = 2
    assert p.accel_time == pytest.approx(2.0)
    t = np.linspace(0.0, 2.0, 101)
    s = p.sample(t)[0]
    np.testing.assert_allclose(s, corrected_sine_s(t, 1.5, 2.0), atol=1e-12)
    assert _integrates_sine_acceleration(
        lambda tt, a_max, t_a: make_profile('sine', 100.0, a_max * t_a / 2, a_max).sample(tt)[0])
    assert np.all(s >= 0.0)


def test_sine_profile_slide_equations():
    a_max, v_max, s_e = 1.0, 2.0, 10.0
    p = make_profile('sine', s_e, v_max, a_max)
    t_a = 2 * v_max / a_max                      # ramp time: 4
    t_e = s_e / v_max + t_a                      # duration: 9
    t_v = t_e - t_a
    assert (p.accel_time, p.decel_start, p.duration) == pytest.approx((t_a, t_v, t_e))
    assert (t_a, t_v, t_e) == (4.0, 5.0, 9.0)
    t = np.linspace(0.0, t_a, 9)[:-1]
    s, v, a = p.sample(t)
    np.testing.assert_allclose(a, a_max * np.sin(math.pi * t / t_a) ** 2, atol=1e-15)  # 10.1
    np.testing.assert_allclose(
        v, a_max * (0.5 * t - t_a / (4 * math.pi) * np.sin(2 * math.pi * t / t_a)),
        atol=1e-15)                                                                  # 10.2
    # ramp distance: s(t_a) = a t_a^2 / 4 = v^2 / a = 4.
    assert p.sample(t_a)[0] == pytest.approx(0.25 * a_max * t_a ** 2) == v_max ** 2 / a_max
    t = np.array([4.0, 4.5, 5.0])
    np.testing.assert_allclose(p.sample(t)[0], v_max * (t - 0.5 * t_a))             # 10.6
    t = np.linspace(t_v, t_e, 9)
    s, v, _ = p.sample(t)
    w = 2 * math.pi / t_a
    np.testing.assert_allclose(
        v, v_max - a_max * (0.5 * (t - t_v) - np.sin(w * (t - t_v)) / (2 * w)), atol=1e-12)
    s107 = a_max / 2 * (t_e * (t + t_a) - (t ** 2 + t_e ** 2 + 2 * t_a ** 2) / 2
                        + t_a ** 2 / (4 * math.pi ** 2) * (1 - np.cos(w * (t - t_v))))
    np.testing.assert_allclose(s, s107, atol=1e-12)                                  # 10.7


def test_sine_pure_sine_case():
    # s_e = 2 < 2 v^2 / a = 8: v_lim = sqrt(a s_e / 2) = 1, t_a = 2 v / a = 2, t_e = 4.
    p = make_profile('sine', 2.0, 2.0, 1.0)
    assert p.peak_velocity == pytest.approx(math.sqrt(1.0 * 2.0 / 2))
    assert (p.accel_time, p.decel_start, p.duration) == pytest.approx((2.0, 2.0, 4.0))
    assert p.peak_acceleration == pytest.approx(1.0)
    t = np.linspace(0.0, p.duration, 4001)
    s, v, a = p.sample(t)
    assert np.max(np.abs(a)) <= 1.0 * (1 + RTOL)
    # The trapezoid's v_lim = sqrt(a s_e) applied to the sine profile would need
    # peak acceleration 2 v / t_a with t_a = s_e / v: 2 * 2 / 2 ... > a_max.
    v_wrong = math.sqrt(1.0 * 2.0)
    assert 2 * v_wrong / (2.0 / v_wrong) > 1.0 * (1 + 1e-3)


# --------------------------------------------------------------------------- stretching


@pytest.mark.parametrize('kind', ['trapezoid', 'sine'])
def test_stretch_matches_slide_sync_quadratic(kind):
    a, s_e, t_e = 1.0, 10.0, 12.0
    p = make_profile(kind, s_e, 5.0, a, duration=t_e)
    if kind == 'trapezoid':
        v = a * t_e / 2 - math.sqrt(a ** 2 * t_e ** 2 / 4 - s_e * a)
        v_big = a * t_e / 2 + math.sqrt(a ** 2 * t_e ** 2 / 4 - s_e * a)
    else:
        v = a * t_e / 4 - math.sqrt((a ** 2 * t_e ** 2 - 8 * s_e * a) / 16)
        v_big = a * t_e / 4 + math.sqrt((a ** 2 * t_e ** 2 - 8 * s_e * a) / 16)
    assert p.peak_velocity == pytest.approx(v, rel=1e-12)
    assert p.duration == t_e
    assert p.peak_acceleration == pytest.approx(a)
    assert p.accel_time == pytest.approx(shape_factor(kind) * v / a)
    assert p.sample(t_e)[0] == s_e
    # The larger root would make 2 t_a > t_e (the reason for the smaller one).
    assert 2 * shape_factor(kind) * v_big / a > t_e


@pytest.mark.parametrize('kind', ['trapezoid', 'sine'])
def test_stretch_at_the_minimum_stays_real(kind):
    # Triangular case: at T = t_opt the discriminant is 0 (or -eps by rounding).
    p0 = make_profile(kind, 0.3, 10.0, 3.0)
    for T in (p0.duration, p0.duration * (1 + 1e-13), p0.duration * (1 - 1e-13)):
        p = make_profile(kind, 0.3, 10.0, 3.0, duration=T)
        assert math.isfinite(p.peak_velocity)
        assert p.peak_velocity == pytest.approx(p0.peak_velocity, rel=1e-6)
        assert p.sample(p.duration)[0] == 0.3


def test_stretch_too_short_raises_with_minimum():
    p = make_profile('trapezoid', 10.0, 2.0, 1.0)
    with pytest.raises(InfeasibleTimingError, match=r'at least 7 s') as info:
        make_profile('trapezoid', 10.0, 2.0, 1.0, duration=6.0)
    assert info.value.minimum_duration == pytest.approx(p.duration)


def test_separate_deceleration_limit():
    # a = 2, d = 0.5, v = 2: t_a = 1, t_d = 4, ramps cover 1 + 4 = 5, cruise 5 / 2 = 2.5 s.
    p = make_profile('trapezoid', 10.0, 2.0, 2.0, max_deceleration=0.5)
    assert p.accel_time == pytest.approx(1.0)
    assert p.decel_time == pytest.approx(4.0)
    assert p.duration == pytest.approx(7.5)
    assert (p.peak_acceleration, p.peak_deceleration) == pytest.approx((2.0, 0.5))
    s, v, a = p.sample(np.array([0.5, 2.0, 5.0]))
    np.testing.assert_allclose(a, [2.0, 0.0, -0.5])
    # Sine, triangular: s = v^2 (1/a + 1/d) -> v = sqrt(1 / (0.5 + 2)) for s = 1.
    q = make_profile('sine', 1.0, 5.0, 2.0, max_deceleration=0.5)
    assert q.peak_velocity == pytest.approx(math.sqrt(1.0 / 2.5))
    assert q.peak_deceleration == pytest.approx(0.5)
    assert q.peak_acceleration == pytest.approx(2.0)


def test_from_phase_times():
    p = Profile.from_phase_times('trapezoid', -6.0, 1.0, 3.0, 4.0)
    # v = 6 / (4 - 1) = 2, a = 2.
    assert p.peak_velocity == pytest.approx(2.0) and p.peak_acceleration == pytest.approx(2.0)
    assert p.sample(4.0)[0] == -6.0
    with pytest.raises(InvalidInputError, match='t_a <= t_v'):
        Profile.from_phase_times('trapezoid', 1.0, 2.0, 1.0, 4.0)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize('args, kwargs, match', [
    (('trapezoid', float('nan'), 1.0, 1.0), {}, 'distance is nan'),
    (('trapezoid', 1.0, 0.0, 1.0), {}, 'max_velocity is 0.0'),
    (('sine', 1.0, 1.0, -2.0), {}, 'max_acceleration is -2.0'),
    (('sine', 1.0, 1.0, float('inf')), {}, 'max_acceleration is inf'),
    (('sine', 1.0, 1.0, 1.0), {'max_deceleration': 0.0}, 'max_deceleration is 0.0'),
    (('cubic', 1.0, 1.0, 1.0), {}, "unknown profile 'cubic'"),
    (('sine', 1.0, 1.0, 1.0), {'duration': float('nan')}, 'duration is nan'),
])
def test_bad_input_raises(args, kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        make_profile(*args, **kwargs)


# --------------------------------------------------------------------------- properties


@settings(max_examples=150, deadline=None)
@given(kind=st.sampled_from(['trapezoid', 'sine']),
       distance=st.floats(-50.0, 50.0),
       v_max=st.floats(0.05, 10.0), a_max=st.floats(0.05, 20.0),
       d_ratio=st.one_of(st.none(), st.floats(0.1, 10.0)),
       stretch=st.one_of(st.none(), st.floats(1.0, 5.0)))
# Found by CI: subnormal distances (ramps of 1e-162 s, accelerations 1.7x the limit).
@example(kind='trapezoid', distance=5e-324, v_max=1.0, a_max=1.0, d_ratio=None, stretch=1.625)
@example(kind='trapezoid', distance=5e-324, v_max=1.0, a_max=0.5, d_ratio=None, stretch=None)
@example(kind='trapezoid', distance=-5e-324, v_max=1.0, a_max=1.5, d_ratio=None,
         stretch=None)
@example(kind='sine', distance=2e-308, v_max=1.0, a_max=1.0, d_ratio=2.0, stretch=None)
def test_profile_properties(kind, distance, v_max, a_max, d_ratio, stretch):
    d_max = None if d_ratio is None else a_max * d_ratio
    opt = make_profile(kind, distance, v_max, a_max, max_deceleration=d_max)
    duration = None if stretch is None else opt.duration * stretch
    p = make_profile(kind, distance, v_max, a_max, max_deceleration=d_max, duration=duration)
    if duration is not None:
        assert p.duration == pytest.approx(duration, rel=1e-12)
    assert 0.0 <= p.accel_time <= p.decel_start <= p.duration
    s, v, a = p.sample(0.0)
    assert s == 0.0 and v == 0.0
    # The planned distance: the given one, or 0 for a subnormal one (no motion).
    assert p.distance == (0.0 if abs(distance) < MIN_DISTANCE else distance)
    s, v, a = p.sample(p.duration)
    assert s == p.distance and v == 0.0
    d_lim = a_max if d_max is None else d_max
    assert p.peak_velocity <= v_max * (1 + RTOL)
    assert p.peak_acceleration <= a_max * (1 + RTOL)
    assert p.peak_deceleration <= d_lim * (1 + RTOL)
    if p.duration == 0.0:
        assert p.distance == 0.0
        return
    n = 4001
    t = np.linspace(0.0, p.duration, n)
    dt = t[1] - t[0]
    s, v, a = p.sample(t)
    assert np.all(np.abs(v) <= v_max * (1 + RTOL))
    assert np.all(np.abs(a) <= max(a_max, d_lim) * (1 + RTOL))
    assert np.all(np.sign(v) * np.sign(distance) >= 0)
    # Continuity of s and v: increments bounded by the limits (Lipschitz).
    assert np.all(np.abs(np.diff(s)) <= v_max * dt * (1 + 1e-6) + 1e-12)
    assert np.all(np.abs(np.diff(v)) <= max(a_max, d_lim) * dt * (1 + 1e-6) + 1e-12)
    # v is the derivative of s and a of v (trapezoid rule: error <= a_max dt^2 per kink).
    tol = 2 * max(a_max, d_lim) * dt ** 2 + 1e-9 * abs(distance)
    assert np.max(np.abs(_cumtrapz(v, t) - s)) <= tol
    assert np.max(np.abs(_cumtrapz(a, t) - v)) <= 4 * max(a_max, d_lim) * dt + 1e-12
    if stretch is None:
        # Time-optimal: some limit is reached (velocity, or both ramps at full acceleration).
        assert (p.peak_velocity == pytest.approx(v_max)
                or p.peak_acceleration == pytest.approx(a_max))
        assert p.peak_acceleration == pytest.approx(a_max)
        assert p.peak_deceleration == pytest.approx(d_lim)


# --------------------------------------------------------------------------- short ramps

TAU = 0.004  # one period at 250 Hz


@pytest.mark.parametrize('kind', ['trapezoid', 'sine'])
def test_short_stretched_ramps_last_min_ramp_time_with_lower_acceleration(kind):
    # s = 1e-4 stretched to 2.5 s: the full-acceleration ramps would last k v / a = 8 us
    # (trapezoid). Both ramps at 4 ms: s = v (T - tau), so v = 1e-4 / 2.496, and the ramp
    # acceleration is k v / tau (v / tau for the trapezoid, 2 v / tau for the sine).
    k = shape_factor(kind)
    lecture = make_profile(kind, 1e-4, 3.0, 5.0, duration=2.5)
    assert lecture.accel_time == pytest.approx(k * 4.00001e-5 / 5.0, rel=1e-5)
    p = make_profile(kind, 1e-4, 3.0, 5.0, duration=2.5, min_ramp_time=TAU)
    v = 1e-4 / (2.5 - TAU)
    assert p.duration == 2.5
    assert (p.accel_time, p.decel_time) == pytest.approx((TAU, TAU), rel=1e-12)
    assert p.peak_velocity == pytest.approx(v, rel=1e-12)
    assert p.peak_acceleration == pytest.approx(k * v / TAU, rel=1e-12)
    assert p.peak_deceleration == pytest.approx(k * v / TAU, rel=1e-12)
    t = np.linspace(0.0, 2.5, 20001)
    s, vel, a = p.sample(t)
    assert np.max(np.abs(a)) == pytest.approx(k * v / TAU, rel=1e-6)
    assert np.max(vel) == pytest.approx(v, rel=1e-12)
    assert p.sample(2.5)[0] == 1e-4 and p.sample(TAU)[0] == pytest.approx(v * TAU / 2)


def test_one_short_ramp_at_its_floor_the_other_at_full_deceleration():
    # a = 5, d = 0.5, s = 0.025 in T = 2.5: the lecture's ramps would be v / a = 2 ms and
    # v / d = 20 ms. The acceleration ramp lasts tau, the deceleration keeps d:
    # s = v (T - tau / 2) - v^2 / (2 d), the smaller root.
    s_e, T, a, d = 0.025, 2.5, 5.0, 0.5
    lecture = make_profile('trapezoid', s_e, 3.0, a, max_deceleration=d, duration=T)
    assert lecture.accel_time < TAU < lecture.decel_time
    p = make_profile('trapezoid', s_e, 3.0, a, max_deceleration=d, duration=T,
                     min_ramp_time=TAU)
    b, c = T - TAU / 2, 1.0 / (2.0 * d)
    v = (b - math.sqrt(b * b - 4.0 * c * s_e)) / (2.0 * c)
    assert p.peak_velocity == pytest.approx(v, rel=1e-9)
    assert p.accel_time == pytest.approx(TAU, rel=1e-12)
    assert p.decel_time == pytest.approx(v / d, rel=1e-9)
    assert p.peak_acceleration == pytest.approx(v / TAU, rel=1e-9) and v / TAU < a
    assert p.peak_deceleration == pytest.approx(d, rel=1e-9)
    assert p.duration == T and p.sample(T)[0] == s_e


@pytest.mark.parametrize('kind', ['trapezoid', 'sine'])
def test_long_enough_ramps_keep_the_lecture_rule(kind):
    # The slide's case (ramps of seconds): min_ramp_time changes nothing.
    lecture = make_profile(kind, 10.0, 5.0, 1.0, duration=12.0)
    p = make_profile(kind, 10.0, 5.0, 1.0, duration=12.0, min_ramp_time=TAU)
    assert p.peak_velocity == pytest.approx(lecture.peak_velocity, rel=1e-12)
    assert p.accel_time == pytest.approx(lecture.accel_time, rel=1e-12)
    assert p.peak_acceleration == pytest.approx(1.0, rel=1e-12)


def test_default_keeps_full_accelerations_and_time_optimal_is_unchanged():
    # The library default (0) is the lecture's rule however short the ramps.
    p = make_profile('trapezoid', 1e-4, 3.0, 5.0, duration=2.5)
    assert p.peak_acceleration == pytest.approx(5.0) and p.accel_time < 1e-5
    # A time-optimal profile (no duration, or the minimum itself) is never changed.
    opt = make_profile('sine', 1e-6, 3.0, 5.0)
    for duration in (None, opt.duration):
        q = make_profile('sine', 1e-6, 3.0, 5.0, duration=duration, min_ramp_time=TAU)
        assert (q.accel_time, q.peak_acceleration) == (opt.accel_time, opt.peak_acceleration)


@pytest.mark.parametrize('kind', ['trapezoid', 'sine'])
def test_motion_shorter_than_two_ramps_ramps_as_long_as_it_can(kind):
    # s = 1e-6 (time-optimal: two ramps of sqrt(k s / a) < 1 ms) stretched to 5 ms < 2 tau:
    # no room for two 4 ms ramps; both last T / 2 (triangular), v = 2 s / T, a = 4 k s / T^2.
    k = shape_factor(kind)
    opt = make_profile(kind, 1e-6, 3.0, 5.0)
    assert 2 * opt.accel_time < 0.005 < 2 * TAU
    p = make_profile(kind, 1e-6, 3.0, 5.0, duration=0.005, min_ramp_time=TAU)
    assert (p.accel_time, p.decel_time) == pytest.approx((0.0025, 0.0025), rel=1e-12)
    assert p.peak_velocity == pytest.approx(2e-6 / 0.005, rel=1e-12)
    assert p.peak_acceleration == pytest.approx(4 * k * 1e-6 / 0.005 ** 2, rel=1e-12)
    assert p.accel_time > opt.accel_time


@pytest.mark.parametrize('value, match', [
    (-1e-3, 'min_ramp_time is -0.001'), (float('nan'), 'min_ramp_time is nan'),
    ('x', 'min_ramp_time must be a number')])
def test_bad_min_ramp_time_raises(value, match):
    with pytest.raises(InvalidInputError, match=match):
        make_profile('trapezoid', 1.0, 1.0, 1.0, duration=5.0, min_ramp_time=value)


def _distance_covered(k, v, T, a, d, floor_a, floor_d):
    """``v (T - (t_a + t_d) / 2)`` with the ramp rule ``t_x = max(k v / x, floor_x)``."""
    return v * (T - 0.5 * (np.maximum(k * v / a, floor_a) + np.maximum(k * v / d, floor_d)))


@settings(max_examples=200, deadline=None)
@given(kind=st.sampled_from(['trapezoid', 'sine']),
       distance=st.one_of(st.floats(-2.0, 2.0), st.floats(-1e-3, 1e-3)),
       v_max=st.floats(0.01, 10.0), a_max=st.floats(0.05, 20.0),
       d_ratio=st.one_of(st.none(), st.floats(0.1, 10.0)),
       stretch=st.floats(1.0, 1000.0), tau=st.floats(1e-4, 0.05))
# Found while writing: t_v = T - t_d rounded at T = 4800 s made the deceleration 1 + 2e-9.
@example(kind='trapezoid', distance=1.0, v_max=0.03125, a_max=1.0, d_ratio=None,
         stretch=150.0, tau=1e-4)
@example(kind='trapezoid', distance=1e-4, v_max=3.0, a_max=5.0, d_ratio=None,
         stretch=1000.0, tau=0.004)
@example(kind='sine', distance=-0.025, v_max=3.0, a_max=5.0, d_ratio=0.1, stretch=20.0,
         tau=0.004)
def test_stretched_profile_ramp_properties(kind, distance, v_max, a_max, d_ratio, stretch,
                                           tau):
    k = shape_factor(kind)
    d_max = a_max if d_ratio is None else a_max * d_ratio
    opt = make_profile(kind, distance, v_max, a_max, max_deceleration=d_max)
    T = opt.duration * stretch
    # A ramp is stored as t_e - t_v: an absolute rounding of a few eps * T.
    ramp_tol = 1e-9 + 4 * np.finfo(float).eps * T / min(tau, max(opt.accel_time, 1e-300))
    lecture = make_profile(kind, distance, v_max, a_max, max_deceleration=d_max, duration=T)
    p = make_profile(kind, distance, v_max, a_max, max_deceleration=d_max, duration=T,
                     min_ramp_time=tau)
    # The end time is unchanged, the ends are exact, every limit holds.
    assert p.duration == pytest.approx(T, rel=1e-12)
    assert p.sample(0.0)[:2] == (0.0, 0.0)
    assert p.sample(p.duration)[:2] == (p.distance, 0.0)
    assert p.peak_velocity <= v_max * (1 + RTOL)
    assert p.peak_acceleration <= a_max * (1 + RTOL)
    assert p.peak_deceleration <= d_max * (1 + RTOL)
    if p.distance == 0.0:
        return
    assert 0.0 < p.accel_time <= p.decel_start < p.duration
    # Every ramp lasts at least min_ramp_time, or is at least as long as the time-optimal
    # one (a motion too short to hold two such ramps).
    for ramp, opt_ramp in ((p.accel_time, opt.accel_time), (p.decel_time, opt.decel_time)):
        assert ramp >= tau * (1 - RTOL) or ramp >= opt_ramp * (1 - ramp_tol)
    # The exact floors: min(tau, the share of the ramp time the duration leaves).
    room = min(T, 2.0 * (T - abs(distance) / v_max))
    floor_a = min(tau, room * d_max / (a_max + d_max))
    floor_d = min(tau, room * a_max / (a_max + d_max))
    assert p.accel_time >= floor_a * (1 - ramp_tol) and p.decel_time >= floor_d * (1 - ramp_tol)
    # A ramp is either at its full acceleration or exactly at its floor.
    assert (p.peak_acceleration == pytest.approx(a_max, rel=ramp_tol)
            or p.accel_time == pytest.approx(floor_a, rel=ramp_tol))
    assert (p.peak_deceleration == pytest.approx(d_max, rel=ramp_tol)
            or p.decel_time == pytest.approx(floor_d, rel=ramp_tol))
    # The lecture's rule is kept while its own ramps are long enough.
    if lecture.accel_time >= tau and lecture.decel_time >= tau:
        assert p.peak_velocity == pytest.approx(lecture.peak_velocity, rel=ramp_tol)
        assert p.accel_time == pytest.approx(lecture.accel_time, rel=ramp_tol)
    # Lower velocity: it is the smallest velocity that covers the distance in T.
    s_abs = abs(p.distance)
    lower = np.linspace(0.0, p.peak_velocity, 201)[:-1] * (1 - 1e-6)
    covered = _distance_covered(k, lower, T, a_max, d_max, floor_a, floor_d)
    assert np.all(covered < s_abs)
    assert _distance_covered(k, p.peak_velocity, T, a_max, d_max, floor_a, floor_d) \
        == pytest.approx(s_abs, rel=1e-9)
    # Dense samples: within the limits, s and v continuous.
    t = np.linspace(0.0, p.duration, 4001)
    dt = t[1] - t[0]
    s, v, a = p.sample(t)
    assert np.all(np.abs(v) <= v_max * (1 + RTOL))
    assert np.all(np.abs(a) <= max(a_max, d_max) * (1 + RTOL))
    assert np.all(np.abs(np.diff(s)) <= v_max * dt * (1 + 1e-6) + 1e-15)
    assert np.all(np.abs(np.diff(v)) <= max(a_max, d_max) * dt * (1 + 1e-6) + 1e-15)


@pytest.mark.parametrize('value, match', [
    ('x', "limit must be a number of seconds, got 'x'"),
    (None, 'limit must be a number of seconds, got None'),
    (-0.5, r'limit is -0.5; it must be finite and >= 0 s, or 0$'),
    (float('nan'), r'limit is nan; it must be finite and >= 0 s, or 0$'),
])
def test_checked_seconds_rejects_with_one_message(value, match):
    with pytest.raises(InvalidInputError, match=match):
        checked_seconds(value, 'limit', ', or 0')


def test_checked_seconds_returns_float():
    assert checked_seconds('0.25', 'limit') == 0.25
    assert checked_seconds(0, 'limit') == 0.0


@settings(max_examples=200, deadline=None)
@given(kind=st.sampled_from(['trapezoid', 'sine']),
       s=st.one_of(st.just(0.0), st.floats(1e-9, 30.0)), v=st.floats(0.05, 20.0),
       a=st.floats(0.05, 50.0), d=st.floats(0.05, 50.0), stretch=st.floats(1.0, 20.0))
def test_one_axis_float_timing_equals_the_vectorised_one(kind, s, v, a, d, stretch):
    # plan_ptp's per-axis float functions round exactly as the numpy ones.
    k = shape_factor(kind)
    ref = [float(x) for x in time_optimal_timing(k, s, v, a, d)]
    assert list(time_optimal_axis(k, s, v, a, d)) == ref
    T = ref[3] * stretch + 1e-3
    assert list(stretched_axis(k, s, T, v, a, d)) == [
        float(x) for x in stretched_timing(k, s, T, v, a, d)]
