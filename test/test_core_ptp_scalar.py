"""The scalar sampling path of PTP trajectories (one float time) equals the array path.

The one-axis functions are compared with the numpy closed forms they replaced
(``ptp_reference``, the code from before the compiled kernels).
"""

from hypothesis import example, given, settings, strategies as st
import numpy as np
from ptp_reference import sample_arrays, sample_double_s
import pytest

from cp_ptp_planner.core import ptp as ptp_module, ptp_jerk
from cp_ptp_planner.core.double_s import sample_double_s_axis
from cp_ptp_planner.core.profiles import MIN_DISTANCE, sample_axis
from cp_ptp_planner.core.ptp import plan_ptp, plan_ptp_sequence

PROFILES = ['trapezoid', 'sine', 'jerk']
SYNCS = ['async', 'sync', 'full']
# math.cos/sin and numpy's may differ in the last bit on some machines: the sine is
# compared to 1e-12, the others bit for bit.
ATOL = {'trapezoid': 0.0, 'sine': 1e-12, 'jerk': 0.0}


def _same(scalar, array, atol):
    for x, y in zip(scalar, array, strict=True):
        assert isinstance(x, np.ndarray) and x.shape == y.shape
        if atol == 0.0:
            np.testing.assert_array_equal(x, y)     # equal values, no tolerance
        else:
            np.testing.assert_allclose(x, y, rtol=0, atol=atol)


def _times(duration, parts, extra):
    """Phase boundaries of every part ``(t0, segment)`` (and their neighbouring floats),
    times before 0 and after the end, and ``extra`` fractions of the duration."""
    t = [-1.0, -1e-9, -0.0, 0.0, 5e-324, duration, duration + 1e-9, duration + 3.0]
    for t0, seg in parts:
        for b in [0.0] + seg.phase_times.ravel().tolist() + [seg.duration]:
            t += [t0 + b, np.nextafter(t0 + b, -np.inf), np.nextafter(t0 + b, np.inf)]
        for t_a, t_v, t_e in seg.phase_times.tolist():      # inside every phase
            t += [t0 + x for x in (0.3 * t_a, 0.6 * t_a + 0.4 * t_v, 0.7 * t_v + 0.3 * t_e)]
        if seg.profile == 'jerk':
            for t_j, t_a, t_e in zip(seg.jerk_times.tolist(), seg.phase_times[:, 0].tolist(),
                                     seg.phase_times[:, 2].tolist()):
                t += [t0 + x for x in (t_j, t_a - t_j, t_e - t_a, t_e - t_a + t_j,
                                       t_e - t_j, 0.5 * t_e)]
    return t + [f * duration for f in extra]


@st.composite
def _motions(draw):
    n = draw(st.integers(1, 6))
    m = draw(st.integers(2, 4))
    profile = draw(st.sampled_from(PROFILES))
    pos = st.floats(-3.0, 3.0)
    points = [draw(st.lists(pos, min_size=n, max_size=n))]
    for _ in range(m - 1):
        row = draw(st.lists(pos, min_size=n, max_size=n))
        # Per axis: a move, standing still, a tiny move (1e-7 .. 1e-3) or a subnormal one.
        kind = draw(st.lists(st.sampled_from(['move', 'still', 'tiny', 'sub']), min_size=n,
                             max_size=n))
        tiny = draw(st.floats(-7.0, -3.0))
        prev = points[-1]
        points.append([g if k == 'move' else p if k == 'still' else
                       p + 10.0 ** tiny if k == 'tiny' else p + 5e-324 if p == 0.0 else p
                       for p, g, k in zip(prev, row, kind)])
    vm = draw(st.lists(st.floats(0.1, 5.0), min_size=n, max_size=n))
    am = draw(st.lists(st.floats(0.1, 10.0), min_size=n, max_size=n))
    kw = {'velocity_scaling': draw(st.sampled_from([1.0, 0.5, 0.13])),
          'acceleration_scaling': draw(st.sampled_from([1.0, 0.7, 0.2]))}
    if profile == 'jerk':
        kw['max_jerk'] = draw(st.lists(st.floats(1.0, 100.0), min_size=n, max_size=n))
    else:
        kw['max_deceleration'] = draw(st.one_of(st.none(), st.lists(
            st.floats(0.1, 10.0), min_size=n, max_size=n)))
        kw['min_ramp_time'] = draw(st.sampled_from([0.0, 0.001, 0.004]))
    kw['min_duration'] = draw(st.one_of(st.none(), st.floats(0.0, 5.0)))
    return points, vm, am, profile, kw


@pytest.mark.parametrize('sync', SYNCS)
@settings(max_examples=60, deadline=None)
@given(motion=_motions(), extra=st.lists(st.floats(-0.1, 1.1), max_size=8))
@example(motion=([[0.0, 0.0], [1.0, 5e-324], [1.0, 1e-7]], [1.0, 2.0], [1.0, 3.0], 'sine',
                 {'min_ramp_time': 0.004}), extra=[0.3])
@example(motion=([[0.0, 0.0], [2.0, 1e-5]], [1.0, 2.0], [1.0, 3.0], 'jerk',
                 {'max_jerk': [5.0, 50.0]}), extra=[0.25, 0.5, 0.75])
def test_scalar_sample_equals_array_sample(sync, motion, extra):
    points, vm, am, profile, kw = motion
    seq = plan_ptp_sequence(points, vm, am, profile, sync, **kw)
    atol = ATOL[profile]
    parts = list(zip(seq.segment_start_times.tolist(), seq.segments))
    for t in _times(seq.duration, parts, extra):
        _same(seq.sample(float(t)), [x[0] for x in seq.sample(np.array([t]))], atol)
    # A segment on its own (the executor samples single PTP motions too), with the jerk.
    seg = seq.segments[-1]
    for t in _times(seg.duration, [(0.0, seg)], extra):
        _same(seg.sample(t), [x[0] for x in seg.sample(np.array([t]))], atol)
        if profile == 'jerk':
            _same(seg.sample_jerk(t), [x[0] for x in seg.sample_jerk(np.array([t]))], atol)


@pytest.mark.parametrize('profile', PROFILES)
def test_scalar_path_is_clamped_to_the_exact_ends(profile):
    kw = {'max_jerk': 20.0} if profile == 'jerk' else {}
    start, goal = [0.1, -0.7, 0.0], [1.3, 0.2, 1e-6]
    traj = plan_ptp(start, goal, 1.0, 2.0, profile, 'async', **kw)
    for t in (-5.0, -0.0, 0.0):
        q, qd, qdd = traj.sample(t)
        np.testing.assert_array_equal(q, start)
        if t < 0.0:
            assert not qd.any() and not qdd.any()
    for t in (traj.duration, traj.duration + 1e-12, 1e9):
        q, qd, qdd = traj.sample(t)
        np.testing.assert_array_equal(q, goal)
        assert not qd.any() and not qdd.any()
    # Each axis reads its goal exactly from its own t_e on.
    t_e = traj.phase_times[:, 2]
    q = traj.sample(float(t_e[2]))[0]
    assert q[2] == goal[2] and q[0] != goal[0]


def test_scalar_path_makes_no_array_call(monkeypatch):
    # A float goes through the one-time kernels: the time-vector kernels are not called.
    trajs = [plan_ptp([0.0, 1.0], [1.0, -1.0], 1.0, 2.0, p, s,
                      **({'max_jerk': 10.0} if p == 'jerk' else {}))
             for p in PROFILES for s in SYNCS]
    seq = plan_ptp_sequence([[0.0], [1.0], [0.5]], 1.0, 2.0)

    def boom(*args, **kwargs):
        raise AssertionError('array path used for a float time')
    monkeypatch.setattr(ptp_module, 'sample_axes', boom)
    monkeypatch.setattr(ptp_jerk, 'sample_double_s_axes', boom)
    monkeypatch.setattr(ptp_module.np, 'searchsorted', boom)
    for traj in trajs:
        for t in (0.3, np.float64(0.3), 1):
            q, qd, qdd = traj.sample(t)
            assert q.shape == qd.shape == qdd.shape == (2,)
    assert seq.sample(1.7)[0].shape == (1,)
    for traj in (trajs[0], trajs[-1]):
        with pytest.raises(AssertionError, match='array path'):
            traj.sample(np.array([0.3]))


def test_scalar_results_are_fresh_arrays():
    traj = plan_ptp([0.0, 0.0], [1.0, 2.0], 1.0, 1.0)
    q, qd, qdd = traj.sample(0.5)
    q += 1.0
    qd[:] = 7.0
    np.testing.assert_array_equal(traj.sample(0.5)[0], q - 1.0)
    assert traj.sample(0.5)[1][0] != 7.0


@pytest.mark.parametrize('sine', [False, True])
@settings(max_examples=60, deadline=None)
@given(dist=st.floats(-5.0, 5.0), ta=st.floats(0.0, 2.0), tv=st.floats(0.0, 2.0),
       td=st.floats(0.0, 2.0), peaks=st.tuples(*[st.floats(0.0, 9.0)] * 3),
       ts=st.lists(st.floats(-1.0, 7.0), min_size=1, max_size=20))
def test_sample_axis_equals_sample_arrays(sine, dist, ta, tv, td, peaks, ts):
    # Arbitrary (not necessarily consistent) phase times: the formulas, not a plan.
    t_a, t_v = ta, ta + tv
    t_e = t_v + td
    sgn = np.sign(dist)
    p = [dist, t_a, t_v, t_e] + [sgn * x for x in peaks]
    ts += [0.0, t_a, t_v, t_e, np.nextafter(t_a, 0.0), np.nextafter(t_v, 9.0)]
    want = sample_arrays('sine' if sine else 'trapezoid', np.array(ts), *p)
    for i, t in enumerate(ts):
        got = sample_axis(sine, t, *p)
        np.testing.assert_allclose(got, [x[i] for x in want], rtol=0,
                                   atol=1e-12 if sine else 0.0)


@settings(max_examples=60, deadline=None)
@given(h=st.floats(-5.0, 5.0), jerk=st.floats(0.0, 50.0), tj=st.floats(0.0, 1.0),
       ta=st.floats(0.0, 1.0), tv=st.floats(0.0, 2.0),
       ts=st.lists(st.floats(-1.0, 6.0), min_size=1, max_size=20))
def test_sample_double_s_axis_equals_sample_double_s(h, jerk, tj, ta, tv, ts):
    t_j, t_a = tj, 2.0 * tj + ta
    t_e = 2.0 * t_a + tv
    J = np.sign(h) * jerk
    ts += [0.0, t_j, t_a - t_j, t_a, t_e - t_a, t_e - t_a + t_j, t_e - t_j, t_e, 0.5 * t_e]
    want = sample_double_s(np.array(ts), h, J, t_j, t_a, t_e, 4)
    for i, t in enumerate(ts):
        np.testing.assert_array_equal(sample_double_s_axis(t, h, J, t_j, t_a, t_e, True),
                                      [x[i] for x in want])
        np.testing.assert_array_equal(sample_double_s_axis(t, h, J, t_j, t_a, t_e),
                                      [x[i] for x in want[:3]])


def test_subnormal_tiny_and_still_axes_at_one_time():
    traj = plan_ptp([0.0, 0.0, 0.0, 1.0], [MIN_DISTANCE / 4, 1e-7, 2.0, 1.0], 1.0, 1.0,
                    'sine', 'sync', min_ramp_time=0.004)
    for t in np.linspace(-0.1, traj.duration + 0.1, 301).tolist():
        got = traj.sample(t)
        assert all(np.isfinite(x).all() for x in got)
        _same(got, [x[0] for x in traj.sample(np.array([t]))], 1e-12)
