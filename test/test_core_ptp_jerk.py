"""PTP on the jerk-limited double-S profile in the three sync modes."""

from hypothesis import given, settings, strategies as st
import numpy as np
from ptp_reference import reference_sample
import pytest

from cp_ptp_planner.core.errors import InfeasibleTimingError, InvalidInputError
from cp_ptp_planner.core.planner import sample_times
from cp_ptp_planner.core.profiles import make_profile, planned_distance
from cp_ptp_planner.core.ptp import plan_ptp, plan_ptp_sequence

RTOL = 1e-9
START = np.array([0.0, 0.5, -1.0, 2.0, 0.0, 1.0])
GOAL = np.array([1.5, -0.5, 2.0, 2.0, 0.3, -2.5])
VMAX = np.array([2.0, 1.0, 3.0, 1.0, 0.5, 2.5])
AMAX = np.array([5.0, 3.0, 8.0, 2.0, 4.0, 6.0])
JMAX = np.array([50.0, 10.0, 80.0, 20.0, 5.0, 100.0])


def _check_limits(traj, vmax, amax, jmax, n=5001):
    t = np.linspace(0.0, traj.duration, n)
    q, qd, qdd, qddd = traj.sample_jerk(t)
    # An axis whose move is below the smallest distance the profiles plan (e.g. 5e-324
    # rad) stands still, and its start and goal differ by less than the smallest normal
    # double: it may sit at either from t = 0 (in async mode its own profile takes no time;
    # a move of only such axes takes no time at all and is its goal).
    standing = planned_distance(traj.goal - traj.start) == 0.0
    np.testing.assert_array_equal(q[0][~standing], traj.start[~standing])
    assert np.all((q[0] == traj.start) | (q[0] == traj.goal)), (q[0], traj.start)
    np.testing.assert_array_equal(q[-1], traj.goal)
    if traj.duration == 0:
        assert np.all(standing)
    np.testing.assert_array_equal(qd[[0, -1]], 0.0)
    np.testing.assert_array_equal(qdd[[0, -1]], 0.0)
    assert np.all(np.abs(qd) <= vmax * (1 + RTOL))
    assert np.all(np.abs(qdd) <= amax * (1 + RTOL))
    assert np.all(np.abs(qddd) <= jmax * (1 + RTOL))
    # The sampled acceleration changes no faster than the jerk limit (finite differences).
    dt = t[1] - t[0]
    assert np.all(np.abs(np.diff(qdd, axis=0)) <= jmax * dt * (1 + 1e-6) + 1e-12)
    # sample() and sample_jerk() agree.
    for x, y in zip(traj.sample(t), (q, qd, qdd)):
        np.testing.assert_array_equal(x, y)
    return t, q


def test_async_axes_are_their_own_time_optimal_profiles():
    traj = plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', 'async', max_jerk=JMAX)
    for i in range(6):
        p = make_profile('jerk', GOAL[i] - START[i], VMAX[i], AMAX[i], max_jerk=JMAX[i])
        assert traj.phase_times[i, 2] == pytest.approx(p.duration, rel=1e-15)
        t = np.linspace(0.0, p.duration, 301)
        q = traj.sample(t)[0][:, i]
        np.testing.assert_allclose(q, START[i] + p.sample(t)[0], rtol=0, atol=1e-14)
    assert traj.duration == np.max(traj.phase_times[:, 2])
    assert traj.phase_times[3, 2] == 0.0       # the axis that does not move
    _check_limits(traj, VMAX, AMAX, JMAX)


def test_sync_all_axes_end_together():
    asyn = plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', 'async', max_jerk=JMAX)
    traj = plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', 'sync', max_jerk=JMAX)
    assert traj.duration == asyn.duration
    np.testing.assert_array_equal(traj.phase_times[:, 2], traj.duration)
    _, q = _check_limits(traj, VMAX, AMAX, JMAX)
    # Every moving axis is still moving just before the end.
    q_before = traj.sample(traj.duration * (1 - 1e-3))[0]
    moving = GOAL != START
    assert np.all(q_before[moving] != GOAL[moving])


def test_full_is_a_straight_line_within_every_limit():
    traj = plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', 'full', max_jerk=JMAX)
    t, q = _check_limits(traj, VMAX, AMAX, JMAX)
    d = GOAL - START
    moving = d != 0.0
    lam = (q[:, moving] - START[moving]) / d[moving]
    np.testing.assert_allclose(lam, lam[:, :1] + 0.0 * lam, rtol=0, atol=1e-14)
    assert np.all(q[:, ~moving] == START[~moving])
    # lambda is the time-optimal double-S under min_i limit_i / |s_i|: for each of v, a, j
    # some axis reaches its limit if the lambda limit of that kind is what binds.
    lam_prof = make_profile('jerk', 1.0, np.min(VMAX[moving] / abs(d[moving])),
                            np.min(AMAX[moving] / abs(d[moving])),
                            max_jerk=np.min(JMAX[moving] / abs(d[moving])))
    assert traj.duration == pytest.approx(lam_prof.duration, rel=1e-15)
    assert traj.duration >= plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', 'sync',
                                     max_jerk=JMAX).duration
    assert np.max(traj.peak_jerk / JMAX) == pytest.approx(1.0, rel=1e-12)


def test_full_with_one_moving_axis_equals_async():
    goal = START.copy()
    goal[2] += 1.3
    for sync in ('async', 'sync', 'full'):
        traj = plan_ptp(START, goal, VMAX, AMAX, 'jerk', sync, max_jerk=JMAX)
        assert traj.duration == pytest.approx(
            make_profile('jerk', 1.3, VMAX[2], AMAX[2], max_jerk=JMAX[2]).duration, rel=1e-14)


@pytest.mark.parametrize('sync', ['async', 'sync', 'full'])
def test_duration_stretches_and_too_short_raises(sync):
    fastest = plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', sync, max_jerk=JMAX)
    traj = plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', sync, max_jerk=JMAX,
                    duration=fastest.duration * 1.7)
    assert traj.duration == fastest.duration * 1.7
    assert traj.minimum_duration == fastest.duration
    _check_limits(traj, VMAX, AMAX, JMAX)
    if sync != 'async':
        np.testing.assert_array_equal(traj.phase_times[:, 2], traj.duration)
    slow = plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', sync, max_jerk=JMAX,
                    min_duration=fastest.duration * 2.0)
    assert slow.duration == fastest.duration * 2.0
    with pytest.raises(InfeasibleTimingError, match='too short') as err:
        plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', sync, max_jerk=JMAX,
                 duration=fastest.duration * 0.9)
    assert err.value.minimum_duration == fastest.duration


def test_scalings_apply_to_the_jerk():
    traj = plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', 'sync', max_jerk=JMAX,
                    velocity_scaling=0.5, acceleration_scaling=0.25)
    _check_limits(traj, 0.5 * VMAX, 0.25 * AMAX, 0.25 * JMAX)
    np.testing.assert_array_equal(traj.max_jerk, 0.25 * JMAX)


@pytest.mark.parametrize('sync', ['async', 'sync', 'full'])
def test_goal_equal_to_start_up_to_rounding(sync):
    goal = START + np.array([1e-14, 0.0, -1e-14, 1e-6, 0.0, 0.0])
    traj = plan_ptp(START, goal, VMAX, AMAX, 'jerk', sync, max_jerk=JMAX)
    assert 0.0 < traj.duration < 0.1
    _check_limits(traj, VMAX, AMAX, JMAX)
    still = plan_ptp(START, START, VMAX, AMAX, 'jerk', sync, max_jerk=JMAX)
    assert still.duration == 0.0
    q, qd, qdd = still.sample(np.array([0.0, 1.0]))
    np.testing.assert_array_equal(q, [START, START])
    assert not np.any(qd) and not np.any(qdd)


def test_millimetre_scale_inputs_per_axis():
    start, goal = np.zeros(2), np.array([900.0, -450.0])
    traj = plan_ptp(start, goal, 2000.0, 18000.0, 'jerk', 'sync', max_jerk=190000.0)
    assert traj.duration == pytest.approx(
        make_profile('jerk', 900.0, 2000.0, 18000.0, max_jerk=190000.0).duration, rel=1e-15)
    assert traj.duration > 0.0
    _check_limits(traj, 2000.0, 18000.0, 190000.0)


@pytest.mark.parametrize('kwargs, match', [
    ({}, 'needs max_jerk'),
    ({'max_jerk': [1.0, 2.0]}, 'max_jerk has 2 values'),
    ({'max_jerk': -1.0}, "max_jerk of joint 'j0' .* is -1.0"),
    ({'max_jerk': 1.0, 'max_deceleration': 1.0}, 'symmetric'),
])
def test_bad_jerk_input_raises(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', 'sync',
                 joint_names=[f'j{i}' for i in range(6)], **kwargs)


def test_sequence_with_the_jerk_profile():
    pts = np.array([START, GOAL, START])
    seq = plan_ptp_sequence(pts, VMAX, AMAX, 'jerk', 'full', max_jerk=JMAX)
    single = plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', 'full', max_jerk=JMAX)
    assert seq.duration == pytest.approx(2.0 * single.duration, rel=1e-14)
    q = seq.sample(np.array([0.0, single.duration, seq.duration]))[0]
    np.testing.assert_allclose(q, pts, atol=1e-14)


_axes = st.integers(1, 7)


def _draw_move(data, n):
    """Draw a random ``n``-axis move: start, goal, velocity, acceleration and jerk limits."""
    vec = st.lists(st.floats(-3.0, 3.0), min_size=n, max_size=n).map(np.array)
    lim = st.lists(st.floats(0.1, 100.0), min_size=n, max_size=n).map(np.array)
    start, goal = data.draw(vec), data.draw(vec)
    return start, goal, data.draw(lim), data.draw(lim), data.draw(lim) * 10.0


@settings(max_examples=120, deadline=None)
@given(data=st.data(), n=_axes, sync=st.sampled_from(['async', 'sync', 'full']),
       stretch=st.one_of(st.none(), st.floats(1.0, 5.0)))
def test_random_moves_keep_every_limit(data, n, sync, stretch):
    start, goal, vmax, amax, jmax = _draw_move(data, n)
    fastest = plan_ptp(start, goal, vmax, amax, 'jerk', sync, max_jerk=jmax)
    if sync == 'sync':
        assert fastest.duration == plan_ptp(start, goal, vmax, amax, 'jerk', 'async',
                                            max_jerk=jmax).duration
    traj = fastest
    if stretch is not None:
        traj = plan_ptp(start, goal, vmax, amax, 'jerk', sync, max_jerk=jmax,
                        duration=fastest.duration * stretch)
        assert traj.duration == fastest.duration * stretch
    _check_limits(traj, vmax, amax, jmax, n=2001)
    if sync == 'full':
        assert traj.duration >= fastest.duration
        d = goal - start
        q = traj.sample(np.linspace(0.0, traj.duration, 101))[0]
        dev = (q - start)[:, None, :] * d[None, :, None] - (q - start)[:, :, None] * d
        assert np.max(np.abs(dev)) <= 1e-12 * max(1.0, float(np.max(np.abs(d)))) ** 2


@pytest.mark.parametrize('sync', ['async', 'sync', 'full'])
def test_min_ramp_time_is_checked_and_ignored(sync):
    # The double-S starts and ends every ramp at zero acceleration, so min_ramp_time (the
    # planner's sampling period) changes nothing; a bad value is still refused.
    kw = {'max_jerk': JMAX, 'duration': 4.0}
    plain = plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', sync, **kw)
    floored = plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', sync, min_ramp_time=0.004, **kw)
    t = np.linspace(0.0, 4.0, 1001)
    for x, y in zip(plain.sample_jerk(t), floored.sample_jerk(t)):
        np.testing.assert_array_equal(x, y)
    p = make_profile('jerk', 1e-4, 3.0, 5.0, max_jerk=50.0, duration=2.5)
    q = make_profile('jerk', 1e-4, 3.0, 5.0, max_jerk=50.0, duration=2.5, min_ramp_time=0.004)
    assert (q.jerk_time, q.accel_time, q.duration) == (p.jerk_time, p.accel_time, p.duration)
    with pytest.raises(InvalidInputError, match='min_ramp_time is -1'):
        plan_ptp(START, GOAL, VMAX, AMAX, 'jerk', sync, max_jerk=JMAX, min_ramp_time=-1.0)
    with pytest.raises(InvalidInputError, match='min_ramp_time is -1'):
        make_profile('jerk', 1.0, 1.0, 1.0, max_jerk=1.0, min_ramp_time=-1.0)


@pytest.mark.parametrize('jerk', [50.0, 7500.0])
def test_stretched_axis_that_hardly_moves_carries_no_step_in_the_setpoints(jerk):
    # The case min_ramp_time exists for: axis 1 moves 1e-4 rad in a synchronised PTP. The
    # trapezoid's first setpoint carries the full 5 rad/s^2 (a ramp of microseconds); the
    # double-S's first and last carry 0, and a ramp shorter than the period reaches at
    # most max_jerk * period / 2, as every ramp of length t_a reaches at most j t_a / 2.
    tau = 0.004
    trapezoid = plan_ptp([0.0, 0.0], [1.0, 1e-4], 3.0, 5.0, 'trapezoid', 'sync')
    assert trapezoid.sample(0.0)[2][1] == pytest.approx(5.0)
    traj = plan_ptp([0.0, 0.0], [1.0, 1e-4], 3.0, 5.0, 'jerk', 'sync', max_jerk=jerk,
                    min_ramp_time=tau)
    t = sample_times(traj.duration, 1.0 / tau)
    qdd = traj.sample(t)[2][:, 1]
    assert qdd[0] == 0.0 and qdd[-1] == 0.0
    assert np.abs(qdd).max() <= jerk * tau / 2
    assert traj.jerk_times[1] * 2 < tau       # the ramp is indeed shorter than a period


@settings(max_examples=80, deadline=None)
@given(data=st.data(), n=_axes, sync=st.sampled_from(['async', 'sync', 'full']),
       stretch=st.one_of(st.none(), st.floats(1.0, 5.0)))
def test_sorted_fast_path_equals_the_closed_form(data, n, sync, stretch):
    # The time-vector kernel (its per-axis table cached on the trajectory) against the
    # one-time kernel, at random sorted times that include every switch time, before the
    # start and after the end; and both against the numpy closed form they replaced.
    start, goal, vmax, amax, jmax = _draw_move(data, n)
    traj = plan_ptp(start, goal, vmax, amax, 'jerk', sync, max_jerk=jmax)
    if stretch is not None:
        traj = plan_ptp(start, goal, vmax, amax, 'jerk', sync, max_jerk=jmax,
                        duration=max(traj.duration, 1e-3) * stretch)
    t_a, _, t_e = traj.phase_times.T
    t_j = traj.jerk_times
    switches = np.concatenate([t_j, t_a - t_j, t_a, t_e - t_a, t_e - t_a + t_j, t_e - t_j, t_e])
    rng = np.random.default_rng(data.draw(st.integers(0, 2 ** 32 - 1)))
    t = np.sort(np.concatenate([switches, rng.uniform(-0.1, traj.duration + 0.1, 200)]))
    fast = traj.sample_jerk(t)
    for _ in range(2):                     # the second call uses the cached pieces
        again = traj.sample_jerk(t)
        for x, y in zip(fast, again):
            assert np.array_equal(x, y)
    slow = np.array([np.concatenate(traj.sample_jerk(float(x))) for x in t])
    ref = reference_sample(traj, t, with_jerk=True)
    scale = 1.0 + np.max(np.abs(np.concatenate([start, goal])))
    for k, (x, limits) in enumerate(zip(fast, (None, vmax, amax, jmax))):
        y = slow[:, k * n:(k + 1) * n]
        # Rounding of u = t - t_k times the jerk grows with the duration.
        tol = (1e-12 * (scale if limits is None else 1.0 + np.max(limits))
               * (1.0 + traj.duration) ** 2)
        z = ref[k]
        if k == 3:                         # the jerk: equal away from the switch times
            away = np.min(np.abs(t[:, None] - switches[None, :]), axis=1) > 1e-9
            assert np.array_equal(x[away], y[away])
            assert np.array_equal(x[away], z[away])
        else:
            assert np.max(np.abs(x - y)) <= tol
            assert np.max(np.abs(x - z)) <= tol
