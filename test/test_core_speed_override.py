"""The executor's live speed override: a ramped time warp on the planned path."""

from hypothesis import given, settings, strategies as st
import numpy as np
import pinocchio as pin
import pytest
from test_core_executor import (
    _assert_within_limits, _cp_like, _distance_from_f, _executor, _f, _kinds, _run, _stack,
    AMAX, RATE, VMAX)

from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.executor import check_override, compute_warp, Motion, MotionExecutor
from cp_ptp_planner.core.planner import load_robot, Planner
from cp_ptp_planner.core.ptp import plan_ptp
from cp_ptp_planner.core.settings import PlannerSettings

Q0 = np.zeros(6)
Q1 = np.array([3.0, -1.5, 0.75, 2.0, 0.0, -1.0])


def _cruising_ptp():
    """A fully synchronised trapezoid PTP: every joint cruises on one straight joint line."""
    return plan_ptp(Q0, Q1, VMAX, AMAX, sync='full')


def _final(setpoints):
    return [s for s in setpoints if s.active][-1]


# ---------------------------------------------------------------------------- the value

@pytest.mark.parametrize('value, shown', [
    (float('nan'), 'nan'), (float('inf'), 'inf'), (float('-inf'), '-inf'), (-0.1, '-0.1'),
    (1.5, '1.5'), (1.0000001, '1.0000001'), ('0.5', "'0.5'"), (None, 'None')])
def test_a_bad_override_is_refused_naming_it_and_nothing_changes(value, shown):
    traj = _cruising_ptp()
    ex, twin = _executor(Q0), _executor(Q0)
    for e in (ex, twin):
        e.submit(Motion(traj, 'a'), 0.0)
        e.set_override(0.6, 0.1)
    ex.tick(0.2)
    with pytest.raises(InvalidInputError, match=rf'speed override {shown} .*from 0 to 1.*'
                       r'the override stays at 0\.6'):
        ex.set_override(value, 0.2)
    assert ex.override == 0.6
    # The refused value changed nothing: the setpoints are those of the twin.
    a, b = _run(ex, 0.2, 1.0), _run(twin, 0.2, 1.0)
    assert all(np.array_equal(x.q, y.q) and np.array_equal(x.qd, y.qd) for x, y in zip(a, b))
    with pytest.raises(InvalidInputError, match=f'speed override {shown} '):
        MotionExecutor(Q0, VMAX, AMAX, override=value)


def test_check_override_accepts_the_closed_unit_interval():
    assert check_override(0) == 0.0 and check_override(1) == 1.0
    assert check_override(np.float32(0.25)) == 0.25
    assert str(check_override(-0.0)) == '0.0'
    with pytest.raises(InvalidInputError, match='^speed override -1e-12 is outside'):
        check_override(-1e-12)


# ---------------------------------------------------------------------------- warp formulas

def test_a_constant_override_plays_the_plan_in_slow_motion():
    """At a constant rate r: q(t) = q(r t), qd = r q'(r t), qdd = r^2 q''(r t)."""
    traj = plan_ptp(Q0, Q1, VMAX, AMAX, profile='sine', sync='sync')
    ex = _executor(Q0, override=0.4)
    assert ex.override == 0.4
    ex.submit(Motion(traj, 'slow'), 1.0)
    sps = _run(ex, 1.0, 1.0 + traj.duration / 0.4 + 0.1)
    t, q, qd, qdd = _stack(sps)
    inside = t < 1.0 + traj.duration / 0.4
    tau = 0.4 * (t[inside] - 1.0)
    ref = traj.sample(tau)
    np.testing.assert_allclose(q[inside], ref[0], atol=1e-12)
    np.testing.assert_allclose(qd[inside], 0.4 * ref[1], atol=1e-12)
    np.testing.assert_allclose(qdd[inside], 0.16 * ref[2], atol=1e-12)
    events = ex.pop_events()
    assert _kinds(events) == ['started', 'finished']
    assert events[1].time == pytest.approx(1.0 + traj.duration / 0.4, abs=1e-12)
    assert np.array_equal(_final(sps).q, traj.sample(traj.duration)[0])
    _assert_within_limits(sps)


def test_published_velocity_and_acceleration_are_the_derivatives_of_the_setpoints():
    """qd = q' r and qdd = q'' r^2 + q' r', checked against finite differences in time."""
    traj = plan_ptp(Q0, Q1, VMAX, AMAX, profile='sine', sync='sync')
    ex = _executor(Q0)
    ex.submit(Motion(traj, 'a'), 0.0)
    rate = 10000.0
    # Ramps while the motion itself accelerates (0.2), cruises (0.5) and brakes (1.1).
    sps = _run(ex, 0.0, 2.9, rate=rate, actions=[
        (0.2, lambda t: ex.set_override(0.3, t)), (0.5, lambda t: ex.set_override(0.9, t)),
        (1.1, lambda t: ex.set_override(0.5, t))])
    assert _kinds(ex.pop_events()) == ['started', 'finished']
    t, q, qd, qdd = _stack(sps)
    t, q, qd, qdd = t[:-1], q[:-1], qd[:-1], qdd[:-1]   # the last is the final rest point
    h = 1.0 / rate
    # Central differences, away from the ticks where the acceleration jumps: where a ramp
    # begins or ends, and where r' changes between steps of a ramp.
    fd_v = (q[2:] - q[:-2]) / (2 * h)
    fd_a = (qd[2:] - qd[:-2]) / (2 * h)
    smooth = np.max(np.abs(np.diff(qdd, axis=0)), axis=1) < 1e-2
    smooth = smooth[1:] & smooth[:-1]
    assert smooth.mean() > 0.9
    assert np.max(np.abs(fd_v - qd[1:-1])[smooth]) < 1e-6 * np.max(VMAX)
    assert np.max(np.abs(fd_v - qd[1:-1])) < 5e-4 * np.max(VMAX)   # at the jumps too
    assert np.max(np.abs(fd_a - qdd[1:-1])[smooth]) < 1e-3 * np.max(AMAX)
    _assert_within_limits(sps)


def test_a_ramp_at_cruise_takes_the_largest_admissible_rate_change():
    """At cruise (q'' = 0) |r'| = 0.98 min_j(amax_j / |q'_j|): a ramp 1 -> 0.5 takes 0.5 / d."""
    traj = _cruising_ptp()
    t_change = 0.7
    _, qd, qdd = traj.sample(t_change)
    assert not qdd.any()
    d = 0.98 * np.min(AMAX[qd != 0] / np.abs(qd[qd != 0]))
    warp = compute_warp(traj, t_change, 1.0, 0.5, AMAX)
    assert warp.r[-1] == 0.5 and warp.target == 0.5 and not warp.reached_end
    assert warp.length == pytest.approx(0.5 / d, rel=1e-3)
    assert np.all(np.diff(warp.r) <= 0.0)
    # tau advances by the mean rate: the integral of r over the ramp.
    assert warp.tau[-1] - t_change == pytest.approx(0.75 * warp.length, rel=1e-3)
    ex = _executor(Q0)
    ex.submit(Motion(traj, 'a'), 0.0)
    sps = _run(ex, 0.0, traj.duration / 0.5 + 1.0, rate=2000.0,
               actions=[(t_change, lambda t: ex.set_override(0.5, t))])
    t, q, qd_sp, qdd_sp = _stack(sps)
    ramp = (t > t_change + 0.01) & (t < t_change + 0.5 / d - 0.01)
    assert np.max(np.abs(qdd_sp[ramp]) / AMAX) == pytest.approx(0.98, abs=1e-3)
    # At half speed until the motion's own braking begins (tau = t_brake).
    taus = np.arange(t_change, traj.duration, 1e-4)
    t_brake = taus[np.argmax(np.any(traj.sample(taus)[2] != 0.0, axis=1))]
    t_end_ramp = t_change + warp.length
    after = (t > t_end_ramp + 0.01) & (t < t_end_ramp + (t_brake - warp.tau[-1]) / 0.5 - 0.01)
    assert after.sum() > 200
    qd_plan = traj.sample(0.7)[1]    # cruise velocity
    np.testing.assert_allclose(qd_sp[after], np.tile(0.5 * qd_plan, (after.sum(), 1)),
                               atol=1e-12)
    _assert_within_limits(sps)


def test_compute_warp_reaches_any_target_from_any_rate_within_the_limits():
    traj = _cp_like()
    for tau0, r0, target in ((0.5, 0.2, 0.7), (0.9, 0.8, 0.3), (1.0, 0.0, 0.45),
                             (0.3, 0.6, 0.6), (1.2, 1.0, 0.0)):
        warp = compute_warp(traj, tau0, r0, target, AMAX)
        assert warp.r[0] == r0 and warp.r[-1] == target and not warp.reached_end
        assert np.all(np.diff(warp.r) * np.sign(target - r0) >= 0.0)
        assert np.all(np.diff(warp.tau) >= 0.0)
        s = np.linspace(0.0, warp.length, 300)
        for si in s:
            tau, r, rdot = warp.at(si)
            _, qd, qdd = traj.sample(tau)
            assert np.all(np.abs(qdd * r * r + qd * rdot) <= AMAX * (1 + 1e-9))
            assert min(r0, target) - 1e-12 <= r <= max(r0, target) + 1e-12
    assert compute_warp(traj, 0.3, 0.6, 0.6, AMAX).length == 0.0


# ---------------------------------------------------------------------------- behaviour

def test_override_zero_stands_still_on_the_path_and_a_later_value_continues():
    traj = _cp_like()
    ex = _executor(_f(0.0))
    ex.submit(Motion(traj, 'cp', 'lin'), 0.0)
    b = plan_ptp(traj.sample(traj.duration)[0], _f(0.0), VMAX, AMAX)
    ex.submit(Motion(b, 'b'), 0.0)
    sps = _run(ex, 0.0, 1.5, actions=[(0.6, lambda t: ex.set_override(0.0, t))])
    still = [s for s in sps if not s.active]
    assert len(still) > 200 and all(np.array_equal(s.q, still[0].q) for s in still)
    assert not ex.is_idle and ex.current_request_id == 'cp' and not ex.is_held
    # The last active setpoint before standing still is at rest, exactly there.
    last = [s for s in sps if s.active][-1]
    assert np.array_equal(last.q, still[0].q) and not last.qd.any() and not last.qdd.any()
    sps += _run(ex, 1.5, 12.0, actions=[(1.5, lambda t: ex.set_override(0.7, t))])
    _assert_within_limits(sps)
    t, q, _, _ = _stack(sps)
    in_cp = np.array([s.request_id == 'cp' for s in sps if s.active])
    assert _distance_from_f(q[in_cp]) < 1e-7 and np.all(np.diff(q[in_cp, 0]) >= -1e-12)
    events = ex.pop_events()
    assert [(e.kind, e.request_id) for e in events] == [
        ('started', 'cp'), ('finished', 'cp'), ('started', 'b'), ('finished', 'b')]
    assert np.array_equal(_final(sps).q, b.sample(b.duration)[0])


def test_a_queued_motion_waits_at_override_zero_and_starts_at_the_next_value():
    ex = _executor(Q0, override=0.0)
    a = plan_ptp(Q0, np.full(6, 0.4), VMAX, AMAX)
    ex.submit(Motion(a, 'a'), 1.0)
    assert not ex.tick(2.0).active and ex.current_request_id is None and not ex.is_idle
    ex.set_override(0.25, 3.0)
    sps = _run(ex, 3.0, 3.0 + a.duration / 0.25 + 0.1)
    events = ex.pop_events()
    assert [(e.kind, e.time) for e in events] == [
        ('started', 3.0), ('finished', pytest.approx(3.0 + a.duration / 0.25, abs=1e-12))]
    assert np.array_equal(_final(sps).q, a.sample(a.duration)[0])


def test_the_override_holds_across_motions():
    a = plan_ptp(Q0, np.full(6, 0.5), VMAX, AMAX)
    ex = _executor(Q0)
    ex.submit(Motion(a, 'a'), 0.0)
    ex.set_override(0.5, 0.1)
    _run(ex, 0.1, 4.0)
    assert ex.is_idle and ex.override == 0.5
    b = plan_ptp(ex.planned_end(), Q0, VMAX, AMAX, profile='sine')
    ex.submit(Motion(b, 'b'), 5.0)
    sps = _run(ex, 5.0, 5.0 + b.duration / 0.5 + 0.1)
    t, q, qd, _ = _stack(sps)
    inside = t < 5.0 + b.duration / 0.5
    np.testing.assert_allclose(qd[inside], 0.5 * b.sample(0.5 * (t[inside] - 5.0))[1],
                               atol=1e-12)
    assert _kinds(ex.pop_events())[-2:] == ['started', 'finished']


def test_hold_and_resume_return_to_the_override_not_to_full_speed():
    traj = _cruising_ptp()
    ex = _executor(Q0)
    ex.submit(Motion(traj, 'a'), 0.0)
    sps = _run(ex, 0.0, 2.0, rate=2000.0, actions=[
        (0.3, lambda t: ex.set_override(0.3, t)), (0.8, ex.hold), (1.5, ex.resume)])
    sps += _run(ex, 2.0, 8.0)
    t, q, qd, _ = _stack(sps)
    u = (q - Q0) @ (Q1 - Q0) / ((Q1 - Q0) @ (Q1 - Q0))
    cruise = traj.sample(0.7)[1]
    # Well after the resume ramp (0.3 of the cruise speed takes < 0.1 s) and before braking.
    late = (t > 1.7) & (t < 1.9)
    assert late.sum() > 100 and np.all(u[late] < 0.9)
    np.testing.assert_allclose(qd[late], np.tile(0.3 * cruise, (late.sum(), 1)), atol=1e-12)
    assert _kinds(ex.pop_events()) == ['started', 'held', 'resumed', 'finished']
    assert ex.override == 0.3
    _assert_within_limits(sps)


def test_an_override_set_while_held_is_what_the_resume_ramps_to():
    traj = _cruising_ptp()
    ex = _executor(Q0)
    ex.submit(Motion(traj, 'a'), 0.0)
    sps = _run(ex, 0.0, 5.0, rate=2000.0, actions=[
        (0.3, ex.hold), (0.8, lambda t: ex.set_override(0.2, t)), (1.0, ex.resume)])
    t, q, qd, _ = _stack(sps)
    late = (t > 1.3) & (t < 1.5)
    np.testing.assert_allclose(qd[late], np.tile(0.2 * traj.sample(0.7)[1],
                                                 (late.sum(), 1)), atol=1e-12)
    _assert_within_limits(sps)


def test_a_stop_at_override_0_3_brakes_within_the_limits_where_previewed():
    traj = _cruising_ptp()
    ex = _executor(Q0)
    ex.submit(Motion(traj, 'a'), 0.0)
    previews = []
    sps = _run(ex, 0.0, 4.0, rate=2000.0, actions=[
        (0.2, lambda t: ex.set_override(0.3, t)),
        (0.9, lambda t: previews.append(ex.preview_stop(t))), (0.9, ex.stop),
        (1.0, lambda t: ex.set_override(1.0, t))])   # recorded; the stop goes on
    _assert_within_limits(sps)
    assert np.array_equal(_final(sps).q, previews[0])
    events = ex.pop_events()
    assert _kinds(events) == ['started', 'stopped'] and events[1].info['progress'] < 0.5
    assert ex.override == 1.0
    # A motion planned from the stop starts at the override recorded during the stop.
    c = plan_ptp(ex.planned_end(), Q0, VMAX, AMAX)
    ex.submit(Motion(c, 'c'), 5.0)
    _, _, qd, _ = _stack(_run(ex, 5.0, 5.0 + 0.5 * c.duration))
    np.testing.assert_allclose(qd[1:], c.sample(np.arange(1, len(qd)) / RATE)[1], atol=1e-12)


def test_replace_at_an_override_stops_where_previewed():
    traj = _cruising_ptp()
    ex = _executor(Q0, override=0.6)
    ex.submit(Motion(traj, 'a'), 0.0)
    _run(ex, 0.0, 0.9)
    rest = ex.preview_stop(0.9)
    b = plan_ptp(rest, Q0, VMAX, AMAX)
    ex.replace(Motion(b, 'b'), 0.9)
    sps = _run(ex, 0.9, 0.9 + 2.0 + b.duration / 0.6)
    events = ex.pop_events()
    assert [(e.kind, e.request_id) for e in events] == [
        ('started', 'a'), ('stopped', 'a'), ('started', 'b'), ('finished', 'b')]
    assert np.array_equal(events[1].info['position'], rest)
    assert events[3].time - events[2].time == pytest.approx(b.duration / 0.6, abs=1e-12)
    _assert_within_limits(sps)


# ---------------------------------------------------------------------------- properties

_OVERRIDES = st.lists(st.tuples(st.floats(0.0, 1.0), st.one_of(
    st.floats(0.0, 1.0), st.sampled_from([0.0, 1.0]), st.sampled_from(['hold', 'resume']))),
    min_size=1, max_size=8)


@settings(max_examples=20, deadline=None)
@given(changes=_OVERRIDES, rate=st.sampled_from([250.0, 1000.0]))
def test_random_override_sequences_keep_the_limits_the_path_and_the_goal(changes, rate):
    """Overrides (and holds) at random times on a curved joint path, on a fine tick grid."""
    traj = _cp_like()
    ex = _executor(_f(0.0))
    ex.submit(Motion(traj, 'cp', 'circ'), 0.0)
    horizon = 3.0
    actions = []
    for when, what in changes:
        if isinstance(what, str):
            actions.append((when * horizon, getattr(ex, what)))
        else:
            actions.append((when * horizon, lambda t, v=what: ex.set_override(v, t)))
    sps = _run(ex, 0.0, horizon, rate=rate, actions=actions)
    ex.resume(horizon)
    ex.set_override(1.0, horizon)
    sps += _run(ex, horizon, horizon + 4.0, rate=rate)
    _assert_within_limits(sps)
    t, q, _, _ = _stack(sps)
    assert _distance_from_f(q) < 1e-7
    assert np.all(np.diff(q[:, 0]) >= -1e-12)          # never goes back along the path
    assert np.array_equal(_final(sps).q, traj.sample(traj.duration)[0])
    kinds = _kinds(ex.pop_events())
    assert kinds[0] == 'started' and kinds.count('finished') == 1 and 'stopped' not in kinds
    assert kinds.count('held') == kinds.count('resumed') and ex.is_idle


def plan_ur5_lin(changes=None):
    """A UR5 LIN of 0.24 m from home: ``(robot, plan, start pose, goal pose)``."""
    settings_ = PlannerSettings().with_changes(changes or {})
    robot = load_robot(settings_)
    planner = Planner(robot, settings_)
    start = robot.fk(robot.home)
    goal = pin.SE3(start.rotation, start.translation + np.array([-0.1, 0.2, -0.1]))
    return robot, planner.plan_lin(robot.home, goal), start, goal


@pytest.fixture(scope='module')
def ur5_lin():
    return plan_ur5_lin()


@settings(max_examples=10, deadline=None)
@given(changes=st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
                        min_size=1, max_size=5))
def test_a_ur5_lin_under_random_overrides_keeps_the_tcp_on_the_line(ur5_lin, changes):
    robot, plan, start, goal = ur5_lin
    ex = MotionExecutor(robot.home, robot.max_velocity, robot.max_acceleration,
                        lower=robot.lower, upper=robot.upper)
    ex.submit(Motion(plan.trajectory, 'lin', 'lin'), 0.0)
    horizon = 2.0 * plan.duration
    actions = [(w * horizon, lambda t, v=v: ex.set_override(v, t)) for w, v in changes]
    sps = _run(ex, 0.0, horizon, rate=1000.0, actions=actions)
    ex.set_override(1.0, horizon)
    sps += _run(ex, horizon, horizon + plan.duration + 1.0, rate=1000.0)
    _, q, qd, qdd = _stack(sps)
    assert np.all(np.abs(qd) <= robot.max_velocity * (1 + 1e-9))
    assert np.all(np.abs(qdd) <= robot.max_acceleration * (1 + 1e-9))
    p = robot.fk_batch(q)[0]
    d = goal.translation - start.translation
    u = (p - start.translation) @ d / (d @ d)
    assert np.max(np.linalg.norm(p - start.translation - np.outer(u, d), axis=1)) < 1e-6
    assert np.all(np.diff(u) >= -1e-9)
    assert np.array_equal(_final(sps).q, plan.goal)
    assert robot.fk(_final(sps).q).isApprox(goal, 1e-9)
    assert _kinds(ex.pop_events()) == ['started', 'finished']


_OPS = st.lists(st.tuples(
    st.sampled_from(['submit', 'stop', 'hold', 'resume', 'replace', 'override', 'override']),
    st.floats(0.0, 0.6), st.lists(st.floats(-1.5, 1.5), min_size=6, max_size=6),
    st.one_of(st.floats(0.0, 1.0), st.sampled_from([0.0, 1.0]))), min_size=1, max_size=8)


@settings(max_examples=20, deadline=None)
@given(ops=_OPS, sync=st.sampled_from(['async', 'full']))
def test_random_requests_with_overrides_keep_every_invariant(ops, sync):
    """Any mix of requests and overrides on PTPs: limits, no jump, every motion ends."""
    ex = _executor(Q0)
    t, sps, ids = 0.0, [], iter(range(100))
    for op, wait, goal, value in ops:
        sps += _run(ex, t, t + wait)
        t = round((t + wait) * RATE) / RATE + 1.0 / RATE
        if op == 'submit':
            ex.submit(Motion(plan_ptp(ex.planned_end(), np.array(goal), VMAX, AMAX,
                                      sync=sync), str(next(ids))), t)
        elif op == 'replace':
            rest = ex.preview_stop(t)
            ex.replace(Motion(plan_ptp(rest, np.array(goal), VMAX, AMAX, sync=sync),
                              str(next(ids))), t)
        elif op == 'override':
            ex.set_override(value, t)
            assert ex.override == value
        else:
            getattr(ex, op)(t)
    ex.resume(t)
    ex.set_override(1.0, t)
    sps += _run(ex, t, t + 8.0)
    _assert_within_limits(sps)
    assert ex.is_idle and not sps[-1].active
    assert np.array_equal(sps[-1].q, ex.planned_end())
    events = ex.pop_events()
    assert [e.time for e in events] == sorted(e.time for e in events)
    started = [e.request_id for e in events if e.kind == 'started']
    ended = [e.request_id for e in events if e.kind in ('finished', 'stopped')]
    assert started == ended
