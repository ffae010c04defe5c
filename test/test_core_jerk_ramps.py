"""Jerk-limited stop, hold, resume and override ramps on motions of the jerk profile."""

from hypothesis import given, settings, strategies as st
import numpy as np
import pinocchio as pin
import pytest
from test_core_executor import AMAX, VMAX

from cp_ptp_planner.core.executor import (_JerkWarp, compute_jerk_warp, is_jerk_limited,
                                          Motion, MotionExecutor)
from cp_ptp_planner.core.planner import load_robot, Planner
from cp_ptp_planner.core.ptp import plan_ptp
from cp_ptp_planner.core.settings import PlannerSettings

JMAX = AMAX / 0.1
#: The motions leave the ramps room: planned at half the acceleration and jerk limits.
SCALE = 0.5
Q0 = np.zeros(6)
Q1 = np.array([3.0, -1.5, 0.75, 2.0, 0.0, -1.0])
RATE = 1000.0


def _play(ex, t_end, actions, rate=RATE):
    """Tick at ``rate`` from 0 to ``t_end``; ``actions`` = [(time, f(ex, t))]."""
    actions = sorted(actions, key=lambda a: a[0])
    sps = []
    for t in np.arange(int(round(t_end * rate)) + 1) / rate:
        while actions and actions[0][0] <= t:
            actions.pop(0)[1](ex, t)
        sps.append(ex.tick(t))
    return sps


def _check(sps, vmax, amax, jmax, rate=RATE):
    """Velocity, acceleration and the finite-difference jerk of the setpoints at every tick.

    :returns: the largest jerk over its limit (for the tests that show it can fail).
    """
    qd = np.array([s.qd for s in sps])
    qdd = np.array([s.qdd for s in sps])
    assert np.all(np.abs(qd) <= vmax * (1 + 1e-9))
    assert np.all(np.abs(qdd) <= amax * (1 + 1e-9))
    return float(np.max(np.abs(np.diff(qdd, axis=0)) * rate / jmax))


_ACTIONS = st.lists(st.tuples(st.sampled_from(['override', 'hold', 'resume', 'stop']),
                              st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
                    min_size=1, max_size=4)


def _actions(drawn, horizon):
    out = []
    for kind, when, value in drawn:
        if kind == 'override':
            out.append((when * horizon, lambda ex, t, v=value: ex.set_override(v, t)))
        else:
            out.append((when * horizon, lambda ex, t, k=kind: getattr(ex, k)(t)))
    return out


def _finish(ex, sps, t):
    """Resume, override 1 and tick until the motion ended; the last setpoint at rest."""
    ex.resume(t)
    ex.set_override(1.0, t)
    k = 0
    while not ex.is_idle and k < 20000:
        k += 1
        sps.append(ex.tick(t + k / RATE))
    sps.append(ex.tick(t + (k + 1) / RATE))
    assert ex.is_idle
    assert np.all(sps[-1].qd == 0.0) and np.all(sps[-1].qdd == 0.0)
    return sps


@settings(max_examples=25, deadline=None)
@given(drawn=_ACTIONS, sync=st.sampled_from(['async', 'sync', 'full']))
def test_jerk_ptp_ramps_keep_velocity_acceleration_and_jerk(drawn, sync):
    traj = plan_ptp(Q0, Q1, VMAX, AMAX, 'jerk', sync, max_jerk=JMAX,
                    acceleration_scaling=SCALE)
    ex = MotionExecutor(Q0, VMAX, AMAX, max_jerk=JMAX)
    ex.submit(Motion(traj, 'a', 'ptp'), 0.0)
    horizon = 1.5 * traj.duration
    sps = _finish(ex, _play(ex, horizon, _actions(drawn, horizon)), horizon)
    assert _check(sps, VMAX, AMAX, JMAX) <= 1.0 + 1e-6
    q = np.array([s.q for s in sps])
    if sync == 'full':
        # On the straight joint line, never backwards along it.
        u = (q - Q0) @ (Q1 - Q0) / ((Q1 - Q0) @ (Q1 - Q0))
        assert np.max(np.abs(q - Q0 - np.outer(u, Q1 - Q0))) <= 1e-9
        assert np.all(np.diff(u) >= -1e-12)
    kinds = [e.kind for e in ex.pop_events()]
    assert kinds[0] == 'started' and kinds.count('finished') + kinds.count('stopped') == 1


@pytest.mark.parametrize('sync', ['async', 'sync', 'full'])
def test_a_stop_at_full_speed_comes_to_rest_within_the_jerk_limit(sync):
    traj = plan_ptp(Q0, Q1, VMAX, AMAX, 'jerk', sync, max_jerk=JMAX, acceleration_scaling=SCALE)
    for t_stop in np.round(np.linspace(0.05, 0.95, 10) * traj.duration * RATE) / RATE:
        ex = MotionExecutor(Q0, VMAX, AMAX, max_jerk=JMAX)
        ex.submit(Motion(traj, 'a', 'ptp'), 0.0)
        end = ex.preview_stop(t_stop)
        sps = _play(ex, traj.duration + 1.0, [(t_stop, lambda e, t: e.stop(t))])
        assert _check(sps, VMAX, AMAX, JMAX) <= 1.0 + 1e-6
        events = ex.pop_events()
        assert events[-1].kind == 'stopped'
        assert np.array_equal(events[-1].info['position'], end)
        assert np.all(sps[-1].qd == 0.0)


def test_a_stop_that_no_jerk_limited_ramp_allows_ramps_as_without_one():
    # Planned at the full limits, an asynchronous PTP always has some joint at its jerk or
    # acceleration limit: no ramp can begin without adding to it. A stop still stops (with
    # the acceleration-limited ramp, so the jerk is then not bounded).
    traj = plan_ptp(Q0, Q1, VMAX, AMAX, 'jerk', 'async', max_jerk=JMAX)
    t_stop = round(0.3 * traj.duration * RATE) / RATE
    assert compute_jerk_warp(traj, t_stop, 1.0, 0.0, 0.0, AMAX, JMAX) is None
    out = []
    for jerk in (JMAX, None):
        ex = MotionExecutor(Q0, VMAX, AMAX, max_jerk=jerk)
        ex.submit(Motion(traj, 'a', 'ptp'), 0.0)
        out.append(_play(ex, traj.duration + 1.0, [(t_stop, lambda e, t: e.stop(t))]))
        assert ex.pop_events()[-1].kind == 'stopped'
    for a, b in zip(*out):
        assert np.array_equal(a.q, b.q) and np.array_equal(a.qdd, b.qdd)


def test_without_a_jerk_limit_the_same_ramp_steps_the_acceleration():
    # What the jerk-limited ramp is for: the ramp of bounded r' alone breaks the jerk limit
    # (the check above can fail).
    traj = plan_ptp(Q0, Q1, VMAX, AMAX, 'jerk', 'full', max_jerk=JMAX)
    t_stop = 0.5 * traj.duration
    ex = MotionExecutor(Q0, VMAX, AMAX)
    ex.submit(Motion(traj, 'a', 'ptp'), 0.0)
    sps = _play(ex, traj.duration + 1.0, [(t_stop, lambda e, t: e.stop(t))])
    assert _check(sps, VMAX, AMAX, JMAX) > 2.0


@pytest.mark.parametrize('sync', ['async', 'full'])
def test_other_motions_ramp_exactly_as_without_a_jerk_limit(sync):
    traj = plan_ptp(Q0, Q1, VMAX, AMAX, 'trapezoid', sync)
    assert not is_jerk_limited(traj)
    out = []
    for jerk in (None, JMAX):
        ex = MotionExecutor(Q0, VMAX, AMAX, max_jerk=jerk)
        ex.submit(Motion(traj, 'a'), 0.0)
        out.append(_play(ex, traj.duration + 2.0, [
            (0.3, lambda e, t: e.set_override(0.4, t)), (0.8, lambda e, t: e.hold(t)),
            (1.2, lambda e, t: e.resume(t)), (1.5, lambda e, t: e.stop(t))]))
    for a, b in zip(*out):
        assert np.array_equal(a.q, b.q) and np.array_equal(a.qd, b.qd)
        assert np.array_equal(a.qdd, b.qdd)


def test_the_warp_formulas_are_consistent():
    # tau' = r and r' = rdot along a warp (finite differences), at its knots and between.
    traj = plan_ptp(Q0, Q1, VMAX, AMAX, 'jerk', 'sync', max_jerk=JMAX,
                    acceleration_scaling=SCALE)
    warp = compute_jerk_warp(traj, 0.4, 1.0, 0.0, 0.3, AMAX, JMAX)
    assert isinstance(warp, _JerkWarp) and warp.r[-1] == 0.3 and warp.rdot[-1] == 0.0
    s = np.linspace(0.0, warp.length, 2001)
    tau, r, rd = (np.array(x) for x in zip(*(warp.at(x) for x in s)))
    g = warp.grid(s[:-1])
    np.testing.assert_allclose(np.column_stack(g), np.column_stack([tau, r, rd])[:-1],
                               atol=1e-12)
    h = s[1] - s[0]
    tol = h * h * np.max(np.abs(warp.rddot)) + 1e-12      # of the trapezoid rule
    np.testing.assert_allclose(np.diff(tau) / h, 0.5 * (r[1:] + r[:-1]), rtol=0, atol=tol)
    # r' is linear between knots: the trapezoid rule is exact on intervals without one.
    smooth = np.searchsorted(warp.t, s[:-1], side='right') == np.searchsorted(
        warp.t, s[1:], side='left')
    np.testing.assert_allclose((np.diff(r) / h)[smooth], (0.5 * (rd[1:] + rd[:-1]))[smooth],
                               rtol=0, atol=1e-9)
    assert np.max(np.abs(np.diff(rd))) <= np.max(np.abs(warp.rddot)) * h * (1 + 1e-9)
    assert tau[0] == 0.4 and r[0] == 1.0 and rd[0] == 0.0


def test_a_new_ramp_starts_from_the_current_rate_of_change():
    # An override change in the middle of a ramp: r' continuous (no step in qdd).
    traj = plan_ptp(Q0, Q1, VMAX, AMAX, 'jerk', 'full', max_jerk=JMAX,
                    acceleration_scaling=SCALE)
    ex = MotionExecutor(Q0, VMAX, AMAX, max_jerk=JMAX)
    ex.submit(Motion(traj, 'a', 'ptp'), 0.0)
    ex.set_override(0.2, 0.3)
    sps = _play(ex, 3.0 * traj.duration, [(0.3 + k * 0.011, lambda e, t, v=v: e.set_override(
        v, t)) for k, v in enumerate([0.9, 0.1, 0.6, 0.0, 1.0])])
    assert _check(sps, VMAX, AMAX, JMAX) <= 1.0 + 1e-6
    assert [e.kind for e in ex.pop_events()] == ['started', 'finished']


@pytest.fixture(scope='module')
def jerk_lin():
    settings_ = PlannerSettings().with_changes({'cartesian.profile': 'jerk'})
    robot = load_robot(settings_)
    planner = Planner(robot, settings_)
    start = robot.fk(robot.home)
    goal = pin.SE3(start.rotation, start.translation + np.array([-0.1, 0.2, -0.1]))
    return robot, planner.plan_lin(robot.home, goal), start, goal


@settings(max_examples=10, deadline=None)
@given(drawn=_ACTIONS)
def test_jerk_lin_ramps_keep_the_limits_and_the_line(jerk_lin, drawn):
    robot, plan, start, goal = jerk_lin
    traj = plan.trajectory
    assert is_jerk_limited(traj)
    ex = MotionExecutor(robot.home, robot.max_velocity, robot.max_acceleration,
                        lower=robot.lower, upper=robot.upper, max_jerk=robot.max_jerk)
    ex.submit(Motion(traj, 'lin', 'lin'), 0.0)
    horizon = 1.5 * plan.duration
    sps = _finish(ex, _play(ex, horizon, _actions(drawn, horizon)), horizon)
    # The ramps add no jerk beyond the limit, or beyond the motion's own where that is
    # higher (a CP motion's joint jerk follows from its Cartesian jerk).
    own = np.max(np.abs(np.diff(traj.accelerations, axis=0)) / np.diff(traj.times)[:, None],
                 axis=0)
    limit = np.maximum(robot.max_jerk, own)
    assert _check(sps, robot.max_velocity, robot.max_acceleration, limit) <= 1.0 + 1e-6
    p = robot.fk_batch(np.array([s.q for s in sps]))[0]
    d = goal.translation - start.translation
    u = (p - start.translation) @ d / (d @ d)
    assert np.max(np.linalg.norm(p - start.translation - np.outer(u, d), axis=1)) < 1e-6
    assert np.all(np.diff(u) >= -1e-9)
