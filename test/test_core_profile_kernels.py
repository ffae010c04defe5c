"""The compiled sampling kernels against the numpy closed forms they replaced.

``ptp_reference`` holds the code from before the kernels (every axis's closed form on
``(N, 1)`` times, the one-float functions); the kernels must give its values at every
phase boundary, either side of it, inside every phase and outside the motion, for
Hypothesis-drawn motions of every profile and sync mode.
"""


import math

from hypothesis import given, settings, strategies as st
import numpy as np
import ptp_reference
from ptp_reference import reference_sample, sample_arrays, sample_double_s
import pytest
from test_core_ptp_scalar import _motions, _times, PROFILES, SYNCS

from cp_ptp_planner.core import profile_kernels
from cp_ptp_planner.core.double_s import make_jerk_profile
from cp_ptp_planner.core.errors import InfeasibleTimingError, InvalidInputError
from cp_ptp_planner.core.profiles import make_profile, planned_distance, sample_axis
from cp_ptp_planner.core.ptp import full_sync_phase_times, plan_ptp, plan_ptp_sequence

KERNELS = ['sample_axis', 'sample_double_s_axis', 'sample_axes', 'sample_axes_at',
           'sample_double_s_axes', 'sample_double_s_axes_at', 'cos_sin', 'time_optimal_axis',
           'stretched_axis', 'min_ramp_axis', 'decel_start', 'full_sync_times', 'plan_axes',
           'axis_rows', 'double_s_time_optimal_axis', 'double_s_stretched_axis',
           'plan_double_s_axes', 'double_s_rows']


def _close(got, want, atol=1e-12):
    for x, y in zip(got, want, strict=True):
        assert x.shape == y.shape
        np.testing.assert_allclose(x, y, rtol=0, atol=atol)


@pytest.mark.parametrize('sync', SYNCS)
@settings(max_examples=60, deadline=None)
@given(motion=_motions(), extra=st.lists(st.floats(-0.1, 1.1), max_size=8),
       seed=st.integers(0, 2 ** 16))
def test_kernels_equal_the_numpy_closed_form_at_every_boundary(sync, motion, extra, seed):
    points, vm, am, profile, kw = motion
    seq = plan_ptp_sequence(points, vm, am, profile, sync, **kw)
    for seg in seq.segments:
        t = np.array(_times(seg.duration, [(0.0, seg)], extra))
        want = reference_sample(seg, t, with_jerk=profile == 'jerk')
        sorted_t = np.sort(t)
        perm = np.random.default_rng(seed).permutation(t.size)
        # Any order of times, and one float at a time.
        _close(seg.sample(t), want[:3])
        _close(seg.sample(t[perm]), [x[perm] for x in want[:3]])
        order = np.argsort(t, kind='stable')
        _close(seg.sample(sorted_t), [x[order] for x in want[:3]])
        one = [seg.sample(float(x)) for x in t]
        _close([np.array(v) for v in zip(*one)], want[:3])
        if profile == 'jerk':
            # The jerk is compared away from its switch times (right-continuous there,
            # where a rounding of t_e - t can pick either side).
            got = seg.sample_jerk(t)
            _close(got[:3], want[:3])
            t_j, (t_a, _, t_e) = seg.jerk_times, seg.phase_times.T
            switches = np.concatenate([t_j, t_a - t_j, t_a, t_e - t_a, t_e - t_a + t_j,
                                       t_e - t_j, t_e])
            away = np.min(np.abs(t[:, None] - switches[None, :]), axis=1) > 1e-9
            np.testing.assert_array_equal(got[3][away], want[3][away])
        # The ends exactly: the start at 0 (an axis with t_e = 0 is at its goal), every
        # axis's goal from its own t_e on.
        q0 = seg.sample(0.0)[0]
        assert np.array_equal(q0, np.where(seg.phase_times[:, 2] > 0.0, seg.start, seg.goal))
        late = t[:, None] >= seg.phase_times[:, 2]
        q = seg.sample(t)[0]
        assert np.array_equal(q[late], np.broadcast_to(seg.goal, q.shape)[late])


@pytest.mark.parametrize('sine', [False, True])
@settings(max_examples=60, deadline=None)
@given(dist=st.floats(-5.0, 5.0), ta=st.floats(0.0, 2.0), tv=st.floats(0.0, 2.0),
       td=st.floats(0.0, 2.0), peaks=st.tuples(*[st.floats(0.0, 9.0)] * 3),
       ts=st.lists(st.floats(-1.0, 7.0), min_size=1, max_size=20))
def test_one_axis_kernel_equals_the_python_float_function(sine, dist, ta, tv, td, peaks, ts):
    # The compiled one-axis formula against the pure-Python one it replaced: the same
    # operations in the same order and the same C library's sin and cos, so the same
    # floats for the trapezoid; the sine to 1e-12.
    t_a, t_v = ta, ta + tv
    t_e = t_v + td
    sgn = np.sign(dist)
    p = [dist, t_a, t_v, t_e] + [sgn * x for x in peaks]
    for t in ts + [0.0, -0.0, t_a, t_v, t_e, np.nextafter(t_a, 0.0), np.nextafter(t_v, 9.0),
                   np.nextafter(t_e, 0.0)]:
        got, want = sample_axis(sine, t, *p), ptp_reference.sample_axis(sine, t, *p)
        if sine:
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        else:
            assert got == want


@settings(max_examples=60, deadline=None)
@given(h=st.floats(-5.0, 5.0), jerk=st.floats(0.0, 50.0), tj=st.floats(0.0, 1.0),
       ta=st.floats(0.0, 1.0), tv=st.floats(0.0, 2.0),
       ts=st.lists(st.floats(-1.0, 6.0), min_size=1, max_size=20))
def test_one_axis_double_s_kernel_equals_the_python_float_function(h, jerk, tj, ta, tv, ts):
    t_j, t_a = tj, 2.0 * tj + ta
    t_e = 2.0 * t_a + tv
    J = np.sign(h) * jerk
    for t in ts + [0.0, t_j, t_a - t_j, t_a, t_e - t_a, t_e - t_a + t_j, t_e - t_j, t_e,
                   0.5 * t_e, np.nextafter(t_e, 0.0), np.nextafter(t_a, 0.0)]:
        assert (profile_kernels.sample_double_s_axis(t, h, J, t_j, t_a, t_e)
                == ptp_reference.sample_double_s_axis(t, h, J, t_j, t_a, t_e, True))


@pytest.mark.parametrize('kind', ['trapezoid', 'sine', 'jerk'])
@settings(max_examples=40, deadline=None)
@given(dist=st.floats(-4.0, 4.0), duration=st.one_of(st.none(), st.floats(1.0, 3.0)))
def test_1d_profile_sampling_keeps_the_shape_of_t_and_the_reference_values(
        kind, dist, duration):
    kw = {'max_jerk': 30.0} if kind == 'jerk' else {}
    prof = make_profile(kind, dist, 1.5, 2.0, **kw)
    if duration is not None:
        prof = make_profile(kind, dist, 1.5, 2.0, duration=prof.duration * duration, **kw)
    t = np.linspace(-0.2, prof.duration + 0.2, 24).reshape(4, 6)
    got = prof.sample(t)
    if kind == 'jerk':
        want = sample_double_s(t, prof.distance, prof.direction * prof.peak_jerk,
                               prof.jerk_time, prof.accel_time, prof.duration)
    else:
        sgn = prof.direction
        want = sample_arrays(kind, t, prof.distance, prof.accel_time, prof.decel_start,
                             prof.duration, sgn * prof.peak_velocity,
                             sgn * prof.peak_acceleration, sgn * prof.peak_deceleration)
    _close(got, want)
    # Floats for a float or a 0-d array, the same values as the arrays.
    for t0 in (float(t[1, 2]), np.array(t[1, 2])):
        one = prof.sample(t0)
        assert all(type(x) is float for x in one)
        np.testing.assert_allclose(one, [x[1, 2] for x in got], rtol=0, atol=1e-12)
    assert prof.sample(0) == prof.sample(0.0)


def test_jerk_profile_samples_the_jerk_too():
    prof = make_jerk_profile(1.0, 1.0, 2.0, 10.0)
    t = np.array([0.01, prof.jerk_time + 0.01, prof.duration - 0.01, prof.duration])
    s, v, a, j = prof.sample_jerk(t)
    np.testing.assert_array_equal(j, [10.0, 0.0, 10.0, 0.0])
    assert s[-1] == 1.0 and v[-1] == 0.0 and a[-1] == 0.0


def test_kernels_are_compiled_once_at_import_and_release_the_gil():
    # Sampling every profile and sync mode, at one time and on arrays, uses the
    # signatures compiled at import: no kernel is compiled again for a new type.
    for profile in PROFILES:
        for sync in SYNCS:
            traj = plan_ptp([0.0, 1.0], [1.0, -1.0], 1.0, 2.0, profile, sync, max_jerk=10.0)
            traj.sample(0.3)
            traj.sample(np.array([0.1, 0.2]))
            traj.sample(np.arange(0.0, 1.0, 0.25)[::2])     # a strided view
            if profile == 'jerk':
                traj.sample_jerk(0.3)
                traj.sample_jerk(np.array([0.1, 0.2]))
    for name in KERNELS:
        k = getattr(profile_kernels, name)
        assert len(k.signatures) == 1, name
        assert k.targetoptions['nogil'] is True


# ------------------------------------------------------------------------------ planning


def _scaled_limits(vm, am, kw):
    vs, acs = kw['velocity_scaling'], kw['acceleration_scaling']
    v = np.array(vm, dtype=float)
    a = np.array(am, dtype=float)
    v, a = (v if vs == 1.0 else v * vs), (a if acs == 1.0 else a * acs)
    d = kw.get('max_deceleration')
    d = a if d is None else (np.array(d, dtype=float) if acs == 1.0
                             else np.array(d, dtype=float) * acs)
    return v, a, d


@pytest.mark.parametrize('sync', SYNCS)
@settings(max_examples=80, deadline=None)
@given(motion=_motions(), factor=st.one_of(st.none(), st.floats(0.5, 3.0)))
def test_planning_kernel_equals_the_python_planner_bit_for_bit(sync, motion, factor):
    # plan_ptp's one kernel call (plan_axes, axis_rows) against the plain-Python planner it
    # replaced (ptp_reference.reference_plan): the same phase times, minimum duration,
    # peaks, signed table and progress row, float for float, for still, tiny and subnormal
    # axes, scalings, deceleration limits, min_ramp_time, min_duration and durations (too
    # short ones raise with the reference's minimum and slowest axis).
    points, vm, am, profile, kw = motion
    if profile == 'jerk':
        profile = 'sine'
        kw = {**{x: kw[x] for x in ('velocity_scaling', 'acceleration_scaling',
                                    'min_duration')}, 'min_ramp_time': 0.001}
        kw['max_deceleration'] = None
    k = 1.0 if profile == 'trapezoid' else 2.0
    v, a, d = _scaled_limits(vm, am, kw)
    tau = kw.get('min_ramp_time', 0.0)
    for start, goal in zip(points[:-1], points[1:]):
        T = None
        if factor is not None:
            opt = ptp_reference.reference_plan(start, goal, v, a, d, k, sync)[1]
            T = opt * factor
        ref = ptp_reference.reference_plan(start, goal, v, a, d, k, sync, T,
                                           kw['min_duration'], tau)
        if T is not None and kw['min_duration'] is not None and T < kw['min_duration']:
            with pytest.raises(InvalidInputError, match='shorter than min_duration'):
                plan_ptp(start, goal, vm, am, profile, sync, duration=T, **kw)
            continue
        if isinstance(ref[0], str):
            with pytest.raises(InfeasibleTimingError, match=f'axis {ref[2]} moves') as err:
                plan_ptp(start, goal, vm, am, profile, sync, duration=T, **kw)
            assert err.value.minimum_duration == ref[1]
            continue
        traj = plan_ptp(start, goal, vm, am, profile, sync, duration=T, **kw)
        phases, t_opt, peaks, signed, progress = ref
        assert np.array_equal(traj.phase_times, phases)
        assert traj.minimum_duration == t_opt
        assert traj.duration == max(phases[:, 2].tolist())
        assert np.array_equal(np.array([traj.peak_velocity, traj.peak_acceleration,
                                        traj.peak_deceleration]), peaks)
        rows, prog = traj._tables
        dist = np.array(goal) - np.array(start)
        want = profile_kernels.axis_table(start, goal, planned_distance(dist), *phases.T,
                                          *signed)
        assert np.array_equal(rows, want)
        assert np.array_equal(np.signbit(rows), np.signbit(want))
        assert np.array_equal(prog, progress)


@settings(max_examples=40, deadline=None)
@given(dist=st.lists(st.one_of(st.floats(-3.0, 3.0), st.just(0.0), st.just(5e-324)),
                     min_size=1, max_size=7),
       vm=st.floats(0.1, 5.0), am=st.floats(0.1, 10.0), dm=st.floats(0.1, 10.0),
       kind=st.sampled_from(['trapezoid', 'sine']), stretch=st.floats(1.0, 4.0),
       tau=st.sampled_from([0.0, 0.001, 0.05]))
def test_full_sync_phase_times_equal_the_python_formulas(dist, vm, am, dm, kind, stretch,
                                                         tau):
    k = 1.0 if kind == 'trapezoid' else 2.0
    want = ptp_reference.full_sync_phase_times(k, dist, vm, am, dm)
    assert full_sync_phase_times(kind, dist, vm, am, dm) == want
    T = want[2] * stretch + 0.01
    assert full_sync_phase_times(kind, dist, vm, am, dm, duration=T, min_ramp_time=tau) == \
        ptp_reference.full_sync_phase_times(k, dist, vm, am, dm, duration=T,
                                            min_ramp_time=tau)


@settings(max_examples=80, deadline=None)
@given(k=st.sampled_from([1.0, 2.0]), s=st.one_of(st.floats(0.0, 10.0), st.just(0.0)),
       v=st.floats(0.05, 5.0), a=st.floats(0.05, 10.0), d=st.floats(0.05, 10.0),
       stretch=st.floats(1.0, 50.0), tau=st.floats(1e-4, 0.1))
def test_one_axis_timing_kernels_equal_the_python_functions(k, s, v, a, d, stretch, tau):
    ref = ptp_reference.time_optimal_axis(k, s, v, a, d)
    assert profile_kernels.time_optimal_axis(k, s, v, a, d) == ref
    T = ref[3] * stretch + 1e-3
    assert profile_kernels.stretched_axis(k, s, T, v, a, d) == \
        ptp_reference.stretched_axis(k, s, T, v, a, d)
    want = tuple(float(x) for x in ptp_reference.min_ramp_timing(k, s, T, v, a, d, tau))
    assert profile_kernels.min_ramp_axis(k, s, T, v, a, d, tau) == want
    _, t_a, t_d = want
    for t_e in (T, T * (1.0 + 2e-16), 1e6 + T):
        assert profile_kernels.decel_start(t_a, t_d, t_e) == \
            ptp_reference.decel_start(t_a, t_d, t_e)


# ----------------------------------------------------------------- the sine ramps' trig


def test_cos_sin_equals_the_c_library_within_a_few_ulps():
    # The anchored angle addition against math.cos / math.sin: every anchor, the midpoints
    # between anchors (the largest offsets) and the floats either side of them, a dense
    # grid over [0, 2 pi] and a little past either end (rounded ramp angles).
    step = 2.0 * np.pi / 256
    anchors = np.arange(257) * step
    x = np.concatenate([anchors, anchors[:-1] + 0.5 * step, np.linspace(0.0, 2 * np.pi, 20001),
                        np.linspace(-1e-3, 0.0, 11), np.linspace(2 * np.pi, 2 * np.pi + 1e-3, 11),
                        np.random.default_rng(5).uniform(0.0, 2 * np.pi, 20000)])
    x = np.concatenate([x, np.nextafter(x, -np.inf), np.nextafter(x, np.inf)])
    worst = 0.0
    for xi in x.tolist():
        c, s = profile_kernels.cos_sin(xi)
        worst = max(worst, abs(c - math.cos(xi)), abs(s - math.sin(xi)))
    assert worst <= 1e-15
    assert profile_kernels.cos_sin(0.0) == (1.0, 0.0)
    assert all(math.isnan(y) for y in profile_kernels.cos_sin(math.nan))


@settings(max_examples=200, deadline=None)
@given(x=st.floats(0.0, 2.0 * math.pi))
def test_cos_sin_property(x):
    c, s = profile_kernels.cos_sin(x)
    assert abs(c - math.cos(x)) <= 1e-15 and abs(s - math.sin(x)) <= 1e-15


@pytest.mark.parametrize('sync', SYNCS)
@settings(max_examples=80, deadline=None)
@given(motion=_motions(), factor=st.one_of(st.none(), st.floats(0.5, 3.0)),
       jerk=st.lists(st.floats(1.0, 300.0), min_size=7, max_size=7))
def test_double_s_planning_kernel_equals_the_python_planner_bit_for_bit(sync, motion, factor,
                                                                        jerk):
    # plan_ptp(profile='jerk')'s kernel calls (plan_double_s_axes, double_s_rows) against
    # the plain-Python planner they replaced (ptp_reference.reference_jerk_plan).
    points, vm, am, _, kw = motion
    kw = {x: kw[x] for x in ('velocity_scaling', 'acceleration_scaling', 'min_duration')}
    n = len(vm)
    kw['max_jerk'] = jerk[:n]
    v, a, _ = _scaled_limits(vm, am, kw)
    acs = kw['acceleration_scaling']
    j = np.array(jerk[:n]) * acs
    for start, goal in zip(points[:-1], points[1:]):
        T = None
        if factor is not None:
            T = ptp_reference.reference_jerk_plan(start, goal, v, a, j, sync)[2] * factor
        ref = ptp_reference.reference_jerk_plan(start, goal, v, a, j, sync, T,
                                                kw['min_duration'])
        if T is not None and kw['min_duration'] is not None and T < kw['min_duration']:
            with pytest.raises(InvalidInputError, match='shorter than min_duration'):
                plan_ptp(start, goal, vm, am, 'jerk', sync, duration=T, **kw)
            continue
        if isinstance(ref[0], str):
            with pytest.raises(InfeasibleTimingError, match=f'axis {ref[2]} moves') as err:
                plan_ptp(start, goal, vm, am, 'jerk', sync, duration=T, **kw)
            assert err.value.minimum_duration == ref[1]
            continue
        traj = plan_ptp(start, goal, vm, am, 'jerk', sync, duration=T, **kw)
        t_js, phases, t_opt, peaks, signed, lam_jerk = ref
        assert np.array_equal(traj.jerk_times, t_js)
        assert np.array_equal(traj.phase_times, phases)
        assert traj.minimum_duration == t_opt
        assert np.array_equal(np.array([traj.peak_jerk, traj.peak_acceleration,
                                        traj.peak_velocity]), peaks)
        assert np.array_equal(traj.peak_deceleration, peaks[1])
        rows, prog = traj._tables
        dist = np.array(goal) - np.array(start)
        want = profile_kernels.double_s_table(start, goal, planned_distance(dist), signed,
                                              t_js, phases[:, 0], phases[:, 2])
        assert np.array_equal(rows, want)
        if sync == 'full':
            want_p = profile_kernels.double_s_table(0.0, 1.0, 1.0, lam_jerk, t_js[0],
                                                    phases[0, 0], phases[0, 2])[0]
        else:
            want_p = np.zeros(7)
        assert np.array_equal(prog, want_p)
