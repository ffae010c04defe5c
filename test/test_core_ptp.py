"""Multi-axis PTP: slide numbers, full sync within every axis's limits,, bad input, sequences."""

import math

from hypothesis import example, given, settings, strategies as st
import numpy as np
import pytest

from cp_ptp_planner.core.errors import (InfeasibleTimingError, InvalidInputError,
                                        JointLimitError)
from cp_ptp_planner.core.profiles import make_profile, MIN_DISTANCE
from cp_ptp_planner.core.ptp import (full_sync_phase_times, plan_ptp, plan_ptp_sequence,
                                     SyncMode)

RTOL = 1e-9
KINDS = ['trapezoid', 'sine']
SYNCS = ['async', 'sync', 'full']


def _dense(traj, n=3001):
    t = np.linspace(0.0, traj.duration, n)
    return (t,) + traj.sample(t)


# --------------------------------------------------------------------------- hand-computed


def test_async_and_sync_slide_numbers():
    # Axis 0: s = 1, v = 1, a = 1: triangular, v_lim = 1, t_e = 2.
    # Axis 1: s = -4, v = 1, a = 1: t_a = 1, t_e = 4 / 1 + 1 = 5 (leading axis).
    start, goal = [0.0, 1.0], [1.0, -3.0]
    a = plan_ptp(start, goal, 1.0, 1.0, 'trapezoid', 'async')
    np.testing.assert_allclose(a.phase_times, [[1.0, 1.0, 2.0], [1.0, 4.0, 5.0]])
    assert a.duration == 5.0
    s = plan_ptp(start, goal, 1.0, 1.0, 'trapezoid', 'sync')
    # Slide: v = a t_e / 2 - sqrt(a^2 t_e^2 / 4 - s a) = 2.5 - sqrt(5.25).
    v0 = 2.5 - math.sqrt(5.25)
    assert s.peak_velocity[0] == pytest.approx(v0, rel=1e-12)
    np.testing.assert_allclose(s.phase_times[0], [v0, 5.0 - v0, 5.0])
    np.testing.assert_allclose(s.phase_times[1], [1.0, 4.0, 5.0])
    # Sine: v = a t_e / 4 - sqrt((a^2 t_e^2 - 8 s a) / 16); leading t_e = 4 + 2 = 6.
    ss = plan_ptp(start, goal, 1.0, 1.0, 'sine', 'sync')
    assert ss.duration == pytest.approx(6.0)
    assert ss.peak_velocity[0] == pytest.approx(1.5 - math.sqrt((36 - 8) / 16), rel=1e-12)


def slide_full_sync(distances, max_velocity, max_acceleration, kind):
    """The slide's fully synchronous method: copy the leading axis's t_a, t_v."""
    ps = [make_profile(kind, d, v, a)
          for d, v, a in zip(distances, max_velocity, max_acceleration)]
    lead = max(ps, key=lambda p: p.duration)
    return lead.accel_time, lead.decel_start


def within_limits(t_a, t_v, distances, max_velocity, max_acceleration, kind):
    """Whether shared (t_a, t_v) keep every axis within both limits (symmetric ramps)."""
    k = 2.0 if kind == 'sine' else 1.0
    v = np.abs(distances) / t_v
    return bool(np.all(v <= np.asarray(max_velocity) * (1 + RTOL))
                and np.all(k * v / t_a <= np.asarray(max_acceleration) * (1 + RTOL)))


def test_full_sync_slide_method_breaks_a_limit():
    # Axis 1 leads: s = 4, v = 1, a = 1 -> t_a = 1, t_v = 4, t_e = 5.
    # Axis 0: s = 0.5, a_max = 0.1; slide: v = 0.5 / 4, a = v / t_a = 0.125 > 0.1.
    dist, vm, am = [0.5, 4.0], [1.0, 1.0], [0.1, 1.0]
    t_a, t_v = slide_full_sync(dist, vm, am, 'trapezoid')
    assert (t_a, t_v) == pytest.approx((1.0, 4.0))
    assert not within_limits(t_a, t_v, dist, vm, am, 'trapezoid')
    # Ours, by hand: t_v >= max(0.5 / 1, 4 / 1) = 4, t_a t_v >= max(0.5 / 0.1, 4 / 1) = 5,
    # sqrt(5) < 4 -> t_v = 4, t_a = 5 / 4 = 1.25, t_e = 5.25.
    traj = plan_ptp([0.0, 0.0], dist, vm, am, 'trapezoid', 'full')
    np.testing.assert_allclose(traj.phase_times, [[1.25, 4.0, 5.25]] * 2)
    assert within_limits(1.25, 4.0, dist, vm, am, 'trapezoid')
    t, q, qd, qdd = _dense(traj)
    assert np.all(np.abs(qdd) <= np.array(am) * (1 + RTOL))
    assert np.max(np.abs(qdd[:, 0])) == pytest.approx(0.1)


@pytest.mark.parametrize('kind', KINDS)
def test_full_sync_equals_slide_method_when_that_is_feasible(kind):
    # Lead: s = 4, v = 1, a = 1. Axis 0: s = 1, same limits: the slide's v = s / t_v and
    # a = k v / t_a stay within them, and no shared timing can beat the leading axis's t_e.
    dist, vm, am = [1.0, -4.0], [1.0, 1.0], [1.0, 1.0]
    t_a, t_v = slide_full_sync(dist, vm, am, kind)
    assert within_limits(t_a, t_v, dist, vm, am, kind)
    traj = plan_ptp([0.0, 0.0], dist, vm, am, kind, 'full')
    np.testing.assert_allclose(traj.phase_times, [[t_a, t_v, t_a + t_v]] * 2)
    k = 2.0 if kind == 'sine' else 1.0
    np.testing.assert_allclose(traj.peak_velocity, np.abs(dist) / t_v)
    np.testing.assert_allclose(traj.peak_acceleration, k * np.abs(dist) / t_v / t_a)
    assert traj.duration == pytest.approx({'trapezoid': 5.0, 'sine': 6.0}[kind])


@pytest.mark.filterwarnings('error')
@pytest.mark.parametrize('sync', SYNCS)
@pytest.mark.parametrize('kind', KINDS)
def test_still_axis_is_no_division_by_zero(kind, sync):
    traj = plan_ptp([0.5, 1.0, 0.0], [0.5, -1.0, 1e-300], 1.0, 1.0, kind, sync,
                    min_duration=0.5)
    q, qd, qdd = traj.sample(np.linspace(0.0, traj.duration, 50))
    assert np.all(q[:, 0] == 0.5) and not np.any(qd[:, 0]) and not np.any(qdd[:, 0])
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(qdd))
    assert traj.peak_velocity[0] == 0.0
    assert np.array_equal(traj.sample(traj.duration)[0], [0.5, -1.0, 1e-300])


def test_full_sync_sine_peak_acceleration_is_2v_over_ta():
    # Sine: the slide's a_i = v_i / t_a underestimates the peak by a factor 2.
    dist, vm, am = [1.0, 2.0], [1.0, 1.0], [1.0, 1.0]
    traj = plan_ptp([0.0, 0.0], dist, vm, am, 'sine', 'full')
    t_a, t_v, t_e = traj.phase_times[0]
    _, q, qd, qdd = _dense(traj, 20001)
    v_i = np.abs(dist) / t_v
    np.testing.assert_allclose(np.max(np.abs(qdd), axis=0), 2 * v_i / t_a, rtol=1e-6)
    assert np.max(np.abs(qdd[:, 1])) == pytest.approx(1.0, rel=1e-6)
    # With the slide's a = v / t_a the axis would be driven at twice its limit.
    assert not within_limits(t_a / 2, t_v, dist, vm, am, 'sine')


def _grid_min_te(dist, vm, am, dm, kind, n=400):
    """Brute force: smallest t_e over a grid of shared (t_a, t_d, t_cruise)."""
    k = 2.0 if kind == 'sine' else 1.0
    mag = np.abs(dist)
    own = max(make_profile(kind, d, v, a, max_deceleration=e).duration
              for d, v, a, e in zip(dist, vm, am, dm))
    hi = 4.0 * own
    g = np.linspace(hi / n, hi, n)
    if np.allclose(am, dm):
        t_a = g[:, None]
        t_c = np.concatenate([[0.0], g])[None, :]
        t_d = t_a
    else:
        m = 60
        g = np.linspace(hi / m, hi, m)
        t_a = g[:, None, None]
        t_d = g[None, :, None]
        t_c = np.concatenate([[0.0], g])[None, None, :]
    eff = t_c + 0.5 * (t_a + t_d)
    ok = np.ones(np.broadcast(t_a, t_d, t_c).shape, dtype=bool)
    for s, v, a, e in zip(mag, vm, am, dm):
        vel = s / eff
        ok &= (vel <= v) & (k * vel / t_a <= a) & (k * vel / t_d <= e)
    t_e = np.broadcast_to(t_a + t_c + t_d, ok.shape)
    return float(np.min(t_e[ok])), hi / n


@pytest.mark.parametrize('kind', KINDS)
@pytest.mark.parametrize('seed', range(6))
def test_full_sync_is_optimal_against_grid_search(kind, seed):
    rng = np.random.default_rng(seed)
    n = 3
    dist = rng.uniform(-2.0, 2.0, n)
    vm = rng.uniform(0.2, 3.0, n)
    am = rng.uniform(0.2, 5.0, n)
    dm = am if seed % 2 == 0 else rng.uniform(0.2, 5.0, n)
    t_a, t_v, t_e, _ = full_sync_phase_times(kind, dist, vm, am, dm)
    k = 2.0 if kind == 'sine' else 1.0
    t_d = t_e - t_v
    vel = np.abs(dist) / (t_e - 0.5 * (t_a + t_d))
    assert np.all(vel <= vm * (1 + RTOL))
    assert np.all(k * vel / t_a <= am * (1 + RTOL))
    assert np.all(k * vel / t_d <= dm * (1 + RTOL))
    best, step = _grid_min_te(dist, vm, am, dm, kind)
    assert t_e <= best * (1 + 1e-9)
    # The grid gets within a few steps of the optimum: ours is not far below by accident.
    assert t_e >= best - 6 * step * (3 if seed % 2 else 1)


# --------------------------------------------------------------------------- properties


def _moves(draw_n=st.integers(1, 6)):
    @st.composite
    def strategy(draw):
        n = draw(draw_n)
        pos = st.floats(-3.0, 3.0)
        start = draw(st.lists(pos, min_size=n, max_size=n))
        goal = draw(st.lists(pos, min_size=n, max_size=n))
        # Some axes do not move.
        still = draw(st.lists(st.booleans(), min_size=n, max_size=n))
        goal = [s if z else g for s, g, z in zip(start, goal, still)]
        vm = draw(st.lists(st.floats(0.1, 5.0), min_size=n, max_size=n))
        am = draw(st.lists(st.floats(0.1, 10.0), min_size=n, max_size=n))
        dm = draw(st.one_of(st.none(), st.lists(st.floats(0.1, 10.0), min_size=n,
                                                max_size=n)))
        vs = draw(st.sampled_from([1.0, 0.5, 0.13]))
        acs = draw(st.sampled_from([1.0, 0.7, 0.2]))
        return start, goal, vm, am, dm, vs, acs
    return strategy()


def _at_start(q, start, goal):
    """``q`` is exactly ``start``; an axis of subnormal distance (< 2.2e-308), planned as
    no motion with ``t_e = 0``, may be at its goal already."""
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    return bool(np.all((q == start) | ((np.abs(goal - start) < MIN_DISTANCE) & (q == goal))))


@pytest.mark.parametrize('sync', SYNCS)
@pytest.mark.parametrize('kind', KINDS)
@settings(max_examples=40, deadline=None)
@given(move=_moves())
# Found by CI: a subnormal distance is planned as no motion (t_e = 0), as make_profile does.
@example(move=([0.0], [7.226689056967867e-309], [1.0], [1.0], None, 1.0, 1.0))
@example(move=([0.0, 0.0], [-5e-324, 1.0], [1.0, 2.0], [1.0, 1.0], None, 0.5, 1.0))
def test_ptp_properties(kind, sync, move):
    start, goal, vm, am, dm, vs, acs = move
    traj = plan_ptp(start, goal, vm, am, kind, sync, velocity_scaling=vs,
                    acceleration_scaling=acs, max_deceleration=dm)
    start, goal = np.array(start), np.array(goal)
    vmax = np.array(vm) * vs
    amax = np.maximum(np.array(am), np.array(am if dm is None else dm)) * acs
    # Exact endpoints, zero end velocities.
    q0, qd0, _ = traj.sample(0.0)
    q1, qd1, qdd1 = traj.sample(traj.duration)
    assert _at_start(q0, start, goal) and np.array_equal(q1, goal)
    assert not np.any(qd0) and not np.any(qd1)
    assert np.array_equal(traj.sample(traj.duration + 1.0)[0], goal)
    # Per-axis time-optimal durations.
    own = np.array([make_profile(kind, g - s, v, a * acs,
                                 max_deceleration=None if dm is None else dm[i] * acs).duration
                    for i, (s, g, v, a) in enumerate(zip(start, goal, vmax, am))])
    t_a, t_v, t_e = traj.phase_times.T
    assert np.all(t_a <= t_v) and np.all(t_v <= t_e)
    if sync == 'async':
        np.testing.assert_allclose(t_e, own, rtol=1e-12, atol=0)
    else:
        # Start and stop together.
        assert np.all(t_e == traj.duration)
    if sync == 'sync':
        assert traj.duration == pytest.approx(np.max(own), rel=1e-12)
    if sync == 'full':
        assert np.all(traj.phase_times == traj.phase_times[0])
        assert traj.duration >= np.max(own) * (1 - 1e-12)
    if traj.duration == 0.0:
        assert np.all(np.abs(goal - start) < MIN_DISTANCE)
        return
    t, q, qd, qdd = _dense(traj)
    dt = t[1] - t[0]
    assert np.all(np.abs(qd) <= vmax * (1 + RTOL))
    assert np.all(np.abs(qdd) <= amax * (1 + RTOL))
    assert np.all(traj.peak_velocity <= vmax * (1 + RTOL))
    # Continuity of position and velocity.
    assert np.all(np.abs(np.diff(q, axis=0)) <= vmax * dt * (1 + 1e-6) + 1e-12)
    assert np.all(np.abs(np.diff(qd, axis=0)) <= amax * dt * (1 + 1e-6) + 1e-12)
    # Axes that do not move stay exactly still.
    still = start == goal
    assert np.all(q[:, still] == start[still]) and not np.any(qd[:, still])
    if sync == 'full':
        # Straight line in joint space: q - start = lambda(t) (goal - start).
        d = goal - start
        i = int(np.argmax(np.abs(d)))
        lam = (q[:, i] - start[i]) / d[i]
        np.testing.assert_allclose(q, start + lam[:, None] * d, atol=1e-9)


@pytest.mark.parametrize('sync', SYNCS)
@settings(max_examples=25, deadline=None)
@given(move=_moves(st.integers(1, 4)), extra=st.floats(1.0, 3.0),
       kind=st.sampled_from(KINDS))
def test_duration_and_min_duration_properties(sync, move, extra, kind):
    start, goal, vm, am, dm, vs, acs = move
    kw = {'velocity_scaling': vs, 'acceleration_scaling': acs, 'max_deceleration': dm}
    opt = plan_ptp(start, goal, vm, am, kind, sync, **kw)
    T = opt.duration * extra + 0.01
    traj = plan_ptp(start, goal, vm, am, kind, sync, duration=T, **kw)
    assert traj.duration == pytest.approx(T, rel=1e-12)
    assert np.all(traj.phase_times[:, 2] == pytest.approx(T, rel=1e-12))
    assert traj.minimum_duration == pytest.approx(opt.duration)
    assert np.array_equal(traj.sample(T)[0], np.array(goal, dtype=float))
    _, q, qd, qdd = _dense(traj, 1001)
    vmax = np.array(vm) * vs
    amax = np.maximum(np.array(am), np.array(am if dm is None else dm)) * acs
    assert np.all(np.abs(qd) <= vmax * (1 + RTOL))
    assert np.all(np.abs(qdd) <= amax * (1 + RTOL))
    m = plan_ptp(start, goal, vm, am, kind, sync, min_duration=T, **kw)
    assert m.duration == pytest.approx(T, rel=1e-12)
    assert np.all(m.phase_times[:, 2] >= T * (1 - 1e-12))
    if opt.duration > 0.0:
        with pytest.raises(InfeasibleTimingError) as info:
            plan_ptp(start, goal, vm, am, kind, sync, duration=opt.duration * 0.9, **kw)
        assert info.value.minimum_duration == pytest.approx(opt.duration)


@pytest.mark.parametrize('sync', SYNCS)
@settings(max_examples=20, deadline=None)
@given(move=_moves(), kind=st.sampled_from(KINDS), seed=st.integers(0, 2 ** 16))
@example(move=([0.0], [1.1125369292536007e-308], [1.0], [1.0], None, 1.0, 1.0),
         kind='trapezoid', seed=0)
def test_sorted_fast_path_equals_general_sampling(sync, move, kind, seed):
    # Sorted times take the per-phase fast path, shuffled ones the all-phases formula.
    start, goal, vm, am, dm, vs, acs = move
    traj = plan_ptp(start, goal, vm, am, kind, sync, velocity_scaling=vs, max_deceleration=dm)
    t = np.concatenate([np.linspace(-0.5, traj.duration + 0.5, 400),
                        traj.phase_times.ravel(), [0.0, 0.0, traj.duration]])
    t.sort()
    perm = np.random.default_rng(seed).permutation(t.size)
    fast = traj.sample(t)
    slow = traj.sample(t[perm])
    # Exact ends on the fast path too.
    assert _at_start(fast[0][np.searchsorted(t, 0.0)], start, goal)
    assert np.array_equal(fast[0][-1], np.array(goal, dtype=float))
    for f, g in zip(fast, slow):
        assert f.shape == (t.size, len(start))
        np.testing.assert_allclose(f[perm], g, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- options


def test_velocity_and_acceleration_scaling():
    # s = 4, v = 2, a = 1: t_e = 4 / 2 + 2 = 4. Half velocity: 4 / 1 + 1 = 5.
    assert plan_ptp([0.0], [4.0], 2.0, 1.0).duration == pytest.approx(4.0)
    half_v = plan_ptp([0.0], [4.0], 2.0, 1.0, velocity_scaling=0.5)
    assert half_v.duration == pytest.approx(5.0)
    assert half_v.peak_velocity[0] == pytest.approx(1.0)
    # Quarter acceleration: t_a = 2 / 0.25 = 8 > s / v ... triangular v = sqrt(0.25 * 4) = 1,
    # t_e = 2 * 1 / 0.25 = 8.
    q_a = plan_ptp([0.0], [4.0], 2.0, 1.0, acceleration_scaling=0.25)
    assert q_a.duration == pytest.approx(8.0)
    assert q_a.peak_acceleration[0] == pytest.approx(0.25)
    np.testing.assert_allclose(q_a.max_acceleration, [0.25])


def test_min_duration_async_and_zero_motion():
    tr = plan_ptp([0.0, 0.0], [4.0, 1.0], 2.0, 1.0, 'trapezoid', 'async', min_duration=3.0)
    # Axis 0 takes 4 s (unchanged), axis 1 (2 s) is stretched to 3 s.
    np.testing.assert_allclose(tr.phase_times[:, 2], [4.0, 3.0])
    assert tr.duration == 4.0
    z = plan_ptp([1.0, 2.0], [1.0, 2.0], 1.0, 1.0, 'sine', 'full')
    assert z.duration == 0.0
    q, qd, qdd = z.sample(np.array([0.0, 1.0]))
    np.testing.assert_array_equal(q, [[1.0, 2.0]] * 2)
    assert not np.any(qd) and not np.any(qdd)
    zm = plan_ptp([1.0, 2.0], [1.0, 2.0], 1.0, 1.0, 'sine', 'sync', min_duration=2.0)
    assert zm.duration == 2.0


def test_sample_shapes_profiles_and_enum():
    tr = plan_ptp([0.0, 0.0, 0.0], [1.0, 2.0, -1.0], [1.0, 2.0, 3.0], 2.0, 'sine',
                  SyncMode.SYNC, joint_names=['a', 'b', 'c'])
    assert tr.sync is SyncMode.SYNC
    q, qd, qdd = tr.sample(0.3)
    assert q.shape == qd.shape == qdd.shape == (3,)
    q, qd, qdd = tr.sample(np.linspace(0.0, tr.duration, 7))
    assert q.shape == (7, 3)
    for i, p in enumerate(tr.profiles):
        s, v, a = p.sample(np.linspace(0.0, tr.duration, 7))
        np.testing.assert_allclose(q[:, i], s, atol=1e-15)
        np.testing.assert_allclose(qd[:, i], v)
        assert p.duration == pytest.approx(tr.duration)


def test_per_axis_limits_not_the_strictest_common_one():
    # Axis 1 is ten times faster; with a common (strictest) limit async would take 10 s.
    tr = plan_ptp([0.0, 0.0], [1.0, 10.0], [1.0, 10.0], [1.0, 10.0], 'trapezoid', 'async')
    np.testing.assert_allclose(tr.phase_times[:, 2], [2.0, 2.0])


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize('kwargs, exc, match', [
    ({'start': [0.0, float('nan')]}, InvalidInputError, r"start of joint 'j2' \(axis 1\) is nan"),
    ({'goal': [0.0, float('inf')]}, InvalidInputError, r"goal of joint 'j2' \(axis 1\) is inf"),
    ({'goal': [0.0, 1.0, 2.0]}, InvalidInputError, 'goal has 3 values but there are 2 joints'),
    ({'max_velocity': [1.0, 0.0]}, InvalidInputError,
     r"max_velocity of joint 'j2' \(axis 1\) is 0.0"),
    ({'max_acceleration': [-1.0, 1.0]}, InvalidInputError,
     r"max_acceleration of joint 'j1' \(axis 0\) is -1.0"),
    ({'max_acceleration': [1.0, 1.0, 1.0]}, InvalidInputError,
     'max_acceleration has 3 values but there are 2 joints'),
    ({'velocity_scaling': 0.0}, InvalidInputError, r'velocity_scaling is 0.0; .* \(0, 1\]'),
    ({'acceleration_scaling': 1.5}, InvalidInputError, 'acceleration_scaling is 1.5'),
    ({'sync': 'fully'}, InvalidInputError, "unknown sync mode 'fully'"),
    ({'profile': 'cubic'}, InvalidInputError, "unknown profile 'cubic'"),
    ({'duration': -1.0}, InvalidInputError, 'duration is -1.0'),
    ({'duration': 'soon'}, InvalidInputError, "duration must be a number of seconds, got 'soon'"),
    ({'min_duration': float('inf')}, InvalidInputError,
     r'min_duration is inf; it must be finite and >= 0 s'),
    ({'joint_names': ['x']}, InvalidInputError, 'joint_names has 1 names but there are 2'),
    ({'upper': [3.0, 1.5]}, JointLimitError,
     r"goal of joint 'j2' \(axis 1\) is 2, above its upper limit 1.5"),
    ({'lower': [0.5, -1.0]}, JointLimitError,
     r"start of joint 'j1' \(axis 0\) is 0, below its lower limit 0.5"),
    ({'duration': 1.0}, InfeasibleTimingError, r'needs at least 3 s'),
])
def test_bad_input_names_the_axis(kwargs, exc, match):
    args = {'start': [0.0, 0.0], 'goal': [1.0, 2.0], 'max_velocity': 1.0,
            'max_acceleration': 1.0, 'joint_names': ['j1', 'j2']}
    args.update(kwargs)
    with pytest.raises(exc, match=match):
        plan_ptp(**args)


def test_bad_input_without_names_uses_axis_index():
    with pytest.raises(InvalidInputError, match=r'max_velocity of axis 2 is nan'):
        plan_ptp([0, 0, 0], [1, 1, 1], [1, 1, float('nan')], 1)


# --------------------------------------------------------------------------- sequences


def test_sequence_stops_at_each_point():
    pts = [[0.0, 0.0], [1.0, 2.0], [1.0, 2.0], [-1.0, 0.5]]
    seq = plan_ptp_sequence(pts, [1.0, 2.0], 1.0, 'sine', 'full', durations=[None, 0.5, 6.0],
                            joint_names=['a', 'b'])
    assert len(seq.segments) == 3
    d0 = seq.segments[0].duration
    np.testing.assert_allclose(seq.segment_start_times, [0.0, d0, d0 + 0.5])
    assert seq.duration == pytest.approx(d0 + 0.5 + 6.0)
    for j, t0 in enumerate(seq.segment_start_times):
        q, qd, _ = seq.sample(t0)
        np.testing.assert_array_equal(q, pts[j])
        assert not np.any(qd)
    q, qd, _ = seq.sample(seq.duration)
    np.testing.assert_array_equal(q, pts[-1])
    t = np.linspace(0.0, seq.duration, 2001)
    q, qd, qdd = seq.sample(t)
    assert q.shape == (2001, 2)
    assert np.all(np.abs(qd) <= np.array([1.0, 2.0]) * (1 + RTOL))
    assert np.all(np.abs(np.diff(q, axis=0)) <= 2.0 * (t[1] - t[0]) * (1 + 1e-6))
    # Matches the segments sampled on their own.
    np.testing.assert_allclose(seq.sample(d0 + 0.5 + 2.0)[0], seq.segments[2].sample(2.0)[0])


def test_sequence_errors_name_point_and_segment():
    pts = [[0.0, 0.0], [1.0, 1.0], [3.0, 1.0]]
    with pytest.raises(JointLimitError, match=r"point 2 of joint 'b' \(axis 0\) is 3"):
        plan_ptp_sequence(pts, 1.0, 1.0, upper=[2.0, 2.0], joint_names=['b', 'c'])
    with pytest.raises(InfeasibleTimingError, match=r'segment 1 \(point 1 -> point 2\)') as e:
        plan_ptp_sequence(pts, 1.0, 1.0, durations=[None, 1.0])
    assert e.value.minimum_duration == pytest.approx(3.0)
    with pytest.raises(InvalidInputError, match='durations has 1 entries but 3 points'):
        plan_ptp_sequence(pts, 1.0, 1.0, durations=[1.0])
    with pytest.raises(InvalidInputError, match=r'point 1 of axis 1 is nan'):
        plan_ptp_sequence([[0, 0], [0, float('nan')]], 1.0, 1.0)
    single = plan_ptp_sequence([[0.5, 0.25]], 1.0, 1.0)
    assert single.duration == 0.0
    np.testing.assert_array_equal(single.sample(np.array([0.0, 1.0]))[0], [[0.5, 0.25]] * 2)


@pytest.mark.parametrize('profile', ['trapezoid', 'sine'])
@pytest.mark.parametrize('sync', ['async', 'sync', 'full'])
def test_subnormal_distance_never_samples_nan(profile, sync):
    # A stretched ramp over a subnormal distance has a subnormal ramp time: 2 pi / t_a
    # overflows to inf and 0 * inf made NaN at t = 0 (found by the executor's tests).
    traj = plan_ptp([2.2e-309, 0.0], [0.0, 1.0], 1.0, 1.0, profile=profile, sync=sync)
    t = np.linspace(0.0, traj.duration, 501)
    with np.errstate(over='raise', invalid='raise', divide='raise', under='ignore'):
        for times in (t, t[::-1]):
            q, qd, qdd = traj.sample(times)
            assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
            assert np.all(np.isfinite(qdd))
    np.testing.assert_array_equal(traj.sample(traj.duration)[0], [0.0, 1.0])


# --------------------------------------------------------------------------- short ramps

TAU = 0.004  # one period at 250 Hz


@pytest.mark.parametrize('kind', KINDS)
def test_sync_axis_that_hardly_moves_ramps_for_min_ramp_time(kind):
    # Axis 0 leads (1 rad: triangular, t_e = 2 sqrt(k / 5)); axis 1 moves 1e-4 rad. The
    # lecture's stretch ramps axis 1 at 5 rad/s^2 for microseconds; with min_ramp_time both
    # of its ramps last tau: v = 1e-4 / (t_e - tau), acceleration k v / tau.
    k = 2.0 if kind == 'sine' else 1.0
    lecture = plan_ptp([0.0, 0.0], [1.0, 1e-4], 3.0, 5.0, kind, 'sync')
    assert lecture.phase_times[1, 0] < 1e-4
    assert lecture.peak_acceleration[1] == pytest.approx(5.0)
    traj = plan_ptp([0.0, 0.0], [1.0, 1e-4], 3.0, 5.0, kind, 'sync', min_ramp_time=TAU)
    t_e = 2.0 * math.sqrt(k / 5.0)
    assert traj.duration == pytest.approx(t_e, rel=1e-12)
    np.testing.assert_allclose(traj.phase_times[0], lecture.phase_times[0], rtol=0, atol=0)
    np.testing.assert_allclose(traj.phase_times[1], [TAU, t_e - TAU, t_e], rtol=1e-12)
    v = 1e-4 / (t_e - TAU)
    assert traj.peak_acceleration[1] == pytest.approx(k * v / TAU, rel=1e-12)
    assert traj.peak_deceleration[1] == pytest.approx(k * v / TAU, rel=1e-12)
    q = traj.sample(np.array([t_e]))[0]
    assert np.array_equal(q[0], [1.0, 1e-4])


@pytest.mark.parametrize('kind', KINDS)
def test_full_sync_stretched_to_a_duration_shares_ramps_of_min_ramp_time(kind):
    # A 1e-4 rad straight line stretched to 2.5 s: the shared progress ramps last tau.
    k = 2.0 if kind == 'sine' else 1.0
    traj = plan_ptp([0.0, 0.0], [1e-4, -5e-5], 3.0, [5.0, 1.0], kind, 'full', duration=2.5,
                    min_ramp_time=TAU)
    np.testing.assert_allclose(traj.phase_times, [[TAU, 2.5 - TAU, 2.5]] * 2, rtol=1e-12)
    v = np.array([1e-4, 5e-5]) / (2.5 - TAU)
    np.testing.assert_allclose(traj.peak_acceleration, k * v / TAU, rtol=1e-9)
    t_a, t_v, t_e, _ = full_sync_phase_times(kind, [1e-4, -5e-5], 3.0, [5.0, 1.0],
                                             duration=2.5)
    assert t_a < 1e-4 and t_e == 2.5     # the default: the lecture's microsecond ramps


def test_bad_min_ramp_time_is_refused():
    with pytest.raises(InvalidInputError, match='min_ramp_time is -1'):
        plan_ptp([0.0], [1.0], 1.0, 1.0, min_ramp_time=-1.0)


@st.composite
def _moves_with_tiny_axes(draw):
    start, goal, vm, am, dm, vs, acs = draw(_moves(st.integers(1, 4)))
    # Some axes hardly move (1e-7 .. 1e-3): their stretched ramps are the short ones.
    tiny = draw(st.lists(st.one_of(st.none(), st.floats(-7.0, -3.0)), min_size=len(start),
                         max_size=len(start)))
    goal = [s + 10.0 ** e if e is not None else g for s, g, e in zip(start, goal, tiny)]
    return start, goal, vm, am, dm, vs, acs


@pytest.mark.parametrize('sync', SYNCS)
@settings(max_examples=40, deadline=None)
@given(move=_moves_with_tiny_axes(), extra=st.one_of(st.none(), st.floats(1.0, 20.0)),
       kind=st.sampled_from(KINDS), tau=st.floats(1e-3, 0.02))
@example(move=([0.0, 0.0], [1.0, 1e-4], [3.0, 3.0], [5.0, 5.0], None, 1.0, 1.0),
         extra=None, kind='trapezoid', tau=TAU)
def test_stretched_axes_ramp_for_min_ramp_time_properties(sync, move, extra, kind, tau):
    start, goal, vm, am, dm, vs, acs = move
    kw = {'velocity_scaling': vs, 'acceleration_scaling': acs, 'max_deceleration': dm}
    opt = plan_ptp(start, goal, vm, am, kind, sync, **kw)
    T = None if extra is None else opt.duration * extra + 0.01
    traj = plan_ptp(start, goal, vm, am, kind, sync, duration=T, min_ramp_time=tau, **kw)
    # The end time is unchanged and the ends are exact.
    assert traj.duration == pytest.approx(opt.duration if T is None else T, rel=1e-12)
    assert np.array_equal(traj.sample(traj.duration)[0], np.array(goal, dtype=float))
    vmax = np.array(vm) * vs
    amax = np.array(am) * acs
    dmax = amax if dm is None else np.array(dm) * acs
    assert np.all(traj.peak_velocity <= vmax * (1 + RTOL))
    assert np.all(traj.peak_acceleration <= amax * (1 + RTOL))
    assert np.all(traj.peak_deceleration <= dmax * (1 + RTOL))
    _, q, qd, qdd = _dense(traj, 1001)
    assert np.all(np.abs(qd) <= vmax * (1 + RTOL))
    assert np.all(np.abs(qdd) <= np.maximum(amax, dmax) * (1 + RTOL))
    # Every ramp of a moving axis lasts at least tau or is at least as long as the
    # time-optimal one (of the axis; in full sync, of the shared progress).
    t_a, t_v, t_e = traj.phase_times.T
    if sync == 'full':
        opt_a, opt_d = opt.phase_times[:, 0], opt.phase_times[:, 2] - opt.phase_times[:, 1]
    else:
        own = [make_profile(kind, g - s, v, a, max_deceleration=d)
               for s, g, v, a, d in zip(start, goal, vmax, amax, dmax)]
        opt_a = np.array([p.accel_time for p in own])
        opt_d = np.array([p.decel_time for p in own])
    moving = traj.peak_velocity > 0.0
    slack = 1e-9 + 4 * np.finfo(float).eps * np.max(t_e) / tau
    for ramp, opt_ramp in ((t_a, opt_a), (t_e - t_v, opt_d)):
        ok = (ramp >= tau * (1 - slack)) | (ramp >= opt_ramp * (1 - slack))
        assert np.all(ok | ~moving)


def test_full_sync_short_ramp_with_its_own_deceleration_limit_is_the_1d_rule():
    # Two proportional axes: the shared progress has the limits of axis 0, so the full-sync
    # phase times are those of axis 0's own 1-D profile (acceleration ramp at tau, the
    # deceleration ramp at the full 0.5 rad/s^2).
    traj = plan_ptp([0.0, 0.0], [0.025, 0.0125], 3.0, [5.0, 5.0], 'trapezoid', 'full',
                    duration=2.5, max_deceleration=[0.5, 0.25], min_ramp_time=TAU)
    p = make_profile('trapezoid', 0.025, 3.0, 5.0, max_deceleration=0.5, duration=2.5,
                     min_ramp_time=TAU)
    assert p.accel_time == pytest.approx(TAU) and p.peak_deceleration == pytest.approx(0.5)
    np.testing.assert_allclose(traj.phase_times[0], [p.accel_time, p.decel_start, 2.5],
                               rtol=1e-9)
    np.testing.assert_allclose(traj.peak_deceleration, [0.5, 0.25], rtol=1e-9)


# ------------------------------------------------------- per-axis planning in plain floats


def _array_phase_times(k, mag, goal_t, vm, am, dm):
    """The profile formulas of doc/profiles.md on numpy arrays, all axes at once.

    ``plan_ptp`` evaluates them per axis in Python floats; IEEE arithmetic rounds both the
    same, so the phase times and peaks must be equal bit for bit.
    """
    c = 0.5 * k * (1.0 / am + 1.0 / dm)
    v = np.minimum(vm, np.sqrt(mag / c))
    t_a, t_d = k * v / am, k * v / dm
    t_e = np.where(v > 0.0, mag / np.where(v > 0.0, v, 1.0) + 0.5 * (t_a + t_d), 0.0)
    goal_t = np.maximum(goal_t, 0.0) if goal_t is not None else t_e
    stretch = goal_t > t_e
    disc = np.maximum(goal_t * goal_t - 4.0 * c * mag, 0.0)
    denom = goal_t + np.sqrt(disc)
    vs = np.minimum(np.where(mag > 0.0, 2.0 * mag / np.where(denom > 0.0, denom, 1.0), 0.0),
                    vm)
    sa, sd = k * vs / am, k * vs / dm
    total = sa + sd
    scale = np.where(total > goal_t, goal_t / np.where(total > 0.0, total, 1.0), 1.0)
    t_a = np.where(stretch, sa * scale, t_a)
    t_d = np.where(stretch, sd * scale, t_d)
    t_e = np.where(stretch, goal_t, t_e)
    t_v = np.minimum(np.maximum(t_e - t_d, t_a), t_e)
    t_v = np.where((t_e - t_v < t_d) & (t_v > t_a),
                   np.maximum(np.nextafter(t_v, -np.inf), t_a), t_v)
    return np.column_stack([t_a, t_v, t_e])


@pytest.mark.parametrize('sync', ['async', 'sync'])
@settings(max_examples=60, deadline=None)
@given(move=_moves(), kind=st.sampled_from(KINDS), extra=st.one_of(
    st.none(), st.tuples(st.sampled_from(['duration', 'min_duration']), st.floats(1.0, 4.0))))
def test_float_planning_equals_the_array_formulas(sync, move, kind, extra):
    start, goal, vm, am, dm, vs, acs = move
    kw = {'velocity_scaling': vs, 'acceleration_scaling': acs, 'max_deceleration': dm}
    traj = plan_ptp(start, goal, vm, am, kind, sync, **kw)
    if extra is not None:
        traj = plan_ptp(start, goal, vm, am, kind, sync,
                        **{extra[0]: traj.duration * extra[1] + 0.01}, **kw)
    k = 1.0 if kind == 'trapezoid' else 2.0
    d = np.array(goal, dtype=float) - np.array(start, dtype=float)
    mag = np.where(np.abs(d) < MIN_DISTANCE, 0.0, np.abs(d))
    v_l = np.array(vm) * vs
    a_l = np.array(am) * acs
    d_l = a_l if dm is None else np.array(dm) * acs
    opt = _array_phase_times(k, mag, None, v_l, a_l, d_l)[:, 2]
    t_opt = opt.max()
    if extra is None:
        goal_t = np.full(mag.size, t_opt) if sync == 'sync' else None
    else:
        T = t_opt * extra[1] + 0.01       # longer than t_opt: stretches the other axes
        goal_t = (np.full(mag.size, T) if extra[0] == 'duration' or sync == 'sync'
                  else np.maximum(opt, T))
    ref = _array_phase_times(k, mag, goal_t, v_l, a_l, d_l)
    assert np.array_equal(traj.phase_times, ref)
    assert traj.minimum_duration == t_opt
    t_a, t_v, t_e = ref.T
    t_d = t_e - t_v
    moving = (mag > 0.0) & (t_a > 0.0) & (t_d > 0.0)
    vel = np.where(moving, mag / np.where(moving, t_e - 0.5 * (t_a + t_d), 1.0), 0.0)
    assert np.array_equal(traj.peak_velocity, vel)
    assert np.array_equal(traj.peak_acceleration,
                          np.where(moving, k * vel / np.where(moving, t_a, 1.0), 0.0))
    assert np.array_equal(traj.peak_deceleration,
                          np.where(moving, k * vel / np.where(moving, t_d, 1.0), 0.0))


def _switch_times(traj):
    """Every axis's phase boundaries (and, for the double-S, its jerk switches)."""
    t_a, t_v, t_e = traj.phase_times.T
    times = [t_a, t_v, t_e]
    if traj.profile == 'jerk':
        t_j = traj.jerk_times
        times += [t_j, t_a - t_j, t_v + t_j, t_e - t_j]
    return np.concatenate(times)


@pytest.mark.parametrize('sync', SYNCS)
@settings(max_examples=30, deadline=None)
@given(move=_moves(), kind=st.sampled_from(KINDS + ['jerk']), seed=st.integers(0, 2 ** 16),
       jerk=st.floats(5.0, 500.0), stretch=st.one_of(st.none(), st.floats(1.0, 3.0)))
def test_sampling_paths_agree_at_and_beside_every_switch(sync, move, kind, seed, jerk, stretch):
    # The sorted fast path (a 1 kHz grid, as a stream samples it, plus every phase boundary
    # and the floats on either side of it), the general closed form (the same times
    # shuffled) and the one-float path must give the same values: a sample that lands in
    # the wrong phase, or a phase formula that drifts from the closed form, shows at a
    # switch first.
    start, goal, vm, am, dm, vs, acs = move
    kw = {'velocity_scaling': vs, 'acceleration_scaling': acs}
    if kind == 'jerk':
        kw['max_jerk'] = jerk
    else:
        kw['max_deceleration'] = dm
    traj = plan_ptp(start, goal, vm, am, kind, sync, **kw)
    if stretch is not None:
        traj = plan_ptp(start, goal, vm, am, kind, sync,
                        duration=max(traj.duration, 1e-3) * stretch, **kw)
    sw = _switch_times(traj)
    beside = np.concatenate([sw, np.nextafter(sw, -np.inf), np.nextafter(sw, np.inf)])
    t = np.sort(np.concatenate([np.arange(-0.01, traj.duration + 0.01, 1e-3), beside,
                                [0.0, traj.duration]]))
    perm = np.random.default_rng(seed).permutation(t.size)
    fast = traj.sample(t)
    slow = traj.sample(t[perm])
    scale = 1.0 + float(np.max(np.abs(np.concatenate([start, goal]))))
    limits = (scale, 1.0 + max(vm), 1.0 + max(am + ([] if dm is None else dm)))
    # The double-S's cubics in u = t - t_k round like the duration squared.
    grow = (1.0 + traj.duration) ** 2 if kind == 'jerk' else 1.0
    for f, g, lim in zip(fast, slow, limits):
        assert f.shape == (t.size, len(start))
        np.testing.assert_allclose(f[perm], g, rtol=0, atol=1e-12 * lim * grow)
    for k in range(0, beside.size, max(1, beside.size // 24)):
        x = float(beside[k])
        one = traj.sample(x)
        ref = traj.sample(np.full(16, x))    # 16 equal times: the sorted path at x
        for f, g, lim in zip(one, ref, limits):
            np.testing.assert_allclose(f, g[0], rtol=0, atol=1e-12 * lim * grow)
