"""The compiled sampling kernels against the numpy closed forms they replaced.

``ptp_reference`` holds the code from before the kernels (every axis's closed form on
``(N, 1)`` times, the one-float functions); the kernels must give its values at every
phase boundary, either side of it, inside every phase and outside the motion, for
Hypothesis-drawn motions of every profile and sync mode.
"""


from hypothesis import given, settings, strategies as st
import numpy as np
import ptp_reference
from ptp_reference import reference_sample, sample_arrays, sample_double_s
import pytest
from test_core_ptp_scalar import _motions, _times, PROFILES, SYNCS

from cp_ptp_planner.core import profile_kernels
from cp_ptp_planner.core.double_s import make_jerk_profile
from cp_ptp_planner.core.profiles import make_profile, sample_axis
from cp_ptp_planner.core.ptp import plan_ptp, plan_ptp_sequence

KERNELS = ['sample_axis', 'sample_double_s_axis', 'sample_axes', 'sample_axes_at',
           'sample_double_s_axes', 'sample_double_s_axes_at']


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
