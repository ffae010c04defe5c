"""The pure motion executor: queue, stop / hold / resume along the path, setpoints."""

import functools

from hypothesis import example, given, settings, strategies as st
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner.core.cartesian import CartesianLimits, plan_lin
from cp_ptp_planner.core.errors import InvalidInputError, JointLimitError
from cp_ptp_planner.core.executor import compute_warp, Motion, MotionExecutor, within_limits
from cp_ptp_planner.core.joint_path import to_joint_trajectory
from cp_ptp_planner.core.kinematics import RobotModel
from cp_ptp_planner.core.ptp import plan_ptp
from cp_ptp_planner.core.trajectory import SampledJointTrajectory

VMAX = np.array([3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
AMAX = np.array([8.0, 8.0, 8.0, 12.0, 12.0, 12.0])
LOWER = np.full(6, -2 * np.pi)
UPPER = np.full(6, 2 * np.pi)
RATE = 500.0


def _executor(q0, **kwargs):
    return MotionExecutor(q0, VMAX, AMAX, lower=LOWER, upper=UPPER, **kwargs)


def _run(ex, t0, t_end, rate=RATE, actions=()):
    """Tick from t0 to t_end; ``actions`` = [(time, callable(t))] run before that tick."""
    actions = sorted(actions, key=lambda a: a[0])
    setpoints = []
    for t in t0 + np.arange(int(round((t_end - t0) * rate)) + 1) / rate:
        while actions and actions[0][0] <= t:
            actions.pop(0)[1](t)
        setpoints.append(ex.tick(t))
    return setpoints


def _stack(setpoints, active_only=True):
    sps = [s for s in setpoints if s.active or not active_only]
    return (np.array([s.time for s in sps]), np.array([s.q for s in sps]),
            np.array([s.qd for s in sps]), np.array([s.qdd for s in sps]))


def _assert_within_limits(setpoints):
    t, q, qd, qdd = _stack(setpoints, active_only=False)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(qdd))
    # no jump: consecutive setpoints at most the velocity limit apart
    dt = np.diff(t)
    same = dt <= 0.0
    assert np.all(np.diff(q, axis=0)[same] == 0.0)
    step = np.abs(np.diff(q, axis=0)[~same]) / dt[~same][:, None]
    assert np.all(step <= VMAX * (1 + 1e-6)), np.max(step / VMAX)
    assert np.all(q >= LOWER) and np.all(q <= UPPER)
    assert np.all(np.abs(qd) <= VMAX * (1 + 1e-9)), np.max(np.abs(qd) / VMAX)
    assert np.all(np.abs(qdd) <= AMAX * (1 + 1e-9)), np.max(np.abs(qdd) / AMAX)


# A curved joint path q = f(s) (CP-like: the motion must stay on it), f_0(s) = s.
def _f(s):
    s = np.asarray(s, dtype=float)
    return np.stack([s, 0.5 * np.sin(2 * s), 0.3 * s ** 2, 0.2 * np.cos(3 * s) - 0.2,
                     -0.4 * s, 0.1 * s ** 3], axis=-1)


def _df(s):
    return np.stack([np.ones_like(s), np.cos(2 * s), 0.6 * s, -0.6 * np.sin(3 * s),
                     np.full_like(s, -0.4), 0.3 * s ** 2], axis=-1)


def _ddf(s):
    return np.stack([np.zeros_like(s), -2 * np.sin(2 * s), np.full_like(s, 0.6),
                     -1.8 * np.cos(3 * s), np.zeros_like(s), 0.6 * s], axis=-1)


def _cp_like(s_end=1.2, duration=2.0, step=0.004, q_offset=None):
    """A sampled CP-like motion along f with a minimum-jerk timing, within the limits."""
    t = np.linspace(0.0, duration, int(round(duration / step)) + 1)
    u = t / duration
    s = s_end * (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5)
    sd = s_end * (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / duration
    sdd = s_end * (60 * u - 180 * u ** 2 + 120 * u ** 3) / duration ** 2
    q = _f(s) + (0.0 if q_offset is None else q_offset)
    qd = _df(s) * sd[:, None]
    qdd = _ddf(s) * sd[:, None] ** 2 + _df(s) * sdd[:, None]
    return SampledJointTrajectory(t, q, qd, qdd)


def _distance_from_f(q):
    """Largest deviation of positions ``q`` (N, 6) from the path f (f_0(s) = s)."""
    return float(np.max(np.abs(q - _f(q[:, 0]))))


def _kinds(events):
    return [e.kind for e in events]


# ---------------------------------------------------------------------------- playback

def test_plays_a_ptp_exactly_and_ends_with_the_exact_goal():
    q0, q1 = np.zeros(6), np.array([1.0, -0.5, 0.3, 2.0, 0.0, -1.0])
    traj = plan_ptp(q0, q1, VMAX, AMAX, profile='sine', sync='sync')
    ex = _executor(q0)
    ex.submit(Motion(traj, '7', 'ptp', {'sync': 'sync'}), 10.0)
    assert ex.current_request_id == '7' and not ex.is_idle
    sps = _run(ex, 10.0, 10.0 + traj.duration + 0.1)
    t, q, qd, qdd = _stack(sps)
    inside = t < 10.0 + traj.duration
    ref = traj.sample(t[inside] - 10.0)
    assert np.allclose(q[inside], ref[0], atol=1e-12)
    assert np.allclose(qd[inside], ref[1], atol=1e-12)
    assert np.allclose(qdd[inside], ref[2], atol=1e-12)
    final = [s for s in sps if s.active][-1]
    assert np.array_equal(final.q, traj.sample(traj.duration)[0])
    assert np.array_equal(final.q, q1) or np.allclose(final.q, q1, atol=1e-12)
    assert not final.qd.any() and not final.qdd.any() and final.request_id == '7'
    assert not sps[-1].active and sps[-1].request_id is None
    events = ex.pop_events()
    assert _kinds(events) == ['started', 'finished']
    assert events[0].time == 10.0 and events[0].info['sync'] == 'sync'
    assert events[1].time == pytest.approx(10.0 + traj.duration, abs=1e-12)
    assert events[0].info['kind'] == 'ptp'
    assert ex.is_idle and ex.pop_events() == []
    assert np.allclose(ex.planned_end(), q1, atol=1e-12)


def test_queue_starts_each_motion_exactly_where_and_when_the_previous_ends():
    q0 = np.zeros(6)
    a = plan_ptp(q0, np.full(6, 0.5), VMAX, AMAX)
    ex = _executor(q0)
    ex.submit(Motion(a, 'a'), 0.0)
    b = plan_ptp(ex.planned_end(), np.full(6, -0.5), VMAX, AMAX, sync='full')
    ex.submit(Motion(b, 'b'), 0.1)
    assert ex.queue_length == 1
    assert np.allclose(ex.planned_end(), -0.5)
    sps = _run(ex, 0.0, a.duration + b.duration + 0.05)
    events = ex.pop_events()
    assert [(e.kind, e.request_id) for e in events] == [
        ('started', 'a'), ('finished', 'a'), ('started', 'b'), ('finished', 'b')]
    assert events[1].time == events[2].time == pytest.approx(a.duration)
    assert events[3].time == pytest.approx(a.duration + b.duration)
    t, q, _, _ = _stack(sps)
    in_b = (t > a.duration) & (t < a.duration + b.duration)
    assert np.allclose(q[in_b], b.sample(t[in_b] - a.duration)[0], atol=1e-12)
    assert {s.request_id for s in sps if s.active} == {'a', 'b'}
    _assert_within_limits(sps)


def test_submit_rejects_a_motion_that_does_not_start_at_the_planned_end():
    ex = _executor(np.zeros(6))
    wrong = plan_ptp(np.array([0, 0, 0.01, 0, 0, 0]), np.ones(6), VMAX, AMAX)
    with pytest.raises(InvalidInputError, match=r'starts 0.01 rad away.*joint 2'):
        ex.submit(Motion(wrong, 'x'), 0.0)
    assert ex.is_idle and ex.pop_events() == []
    moving = SampledJointTrajectory([0.0, 1.0], np.zeros((2, 6)), np.full((2, 6), 0.1),
                                    np.zeros((2, 6)))
    with pytest.raises(InvalidInputError, match='does not start at rest: joint 0 moves'):
        ex.submit(Motion(moving, 'y'), 0.0)


def test_restore_undoes_a_submit_and_a_later_start_plays_the_same_motion_later():
    ex = _executor(np.zeros(6))
    a = plan_ptp(np.zeros(6), np.full(6, 0.5), VMAX, AMAX)
    _run(ex, 0.0, 0.1)
    before = ex.snapshot()
    ex.submit(Motion(a, 'a'), 0.2)
    assert not ex.is_idle and ex.time == 0.2
    ex.restore(before)
    assert ex.is_idle and ex.time == pytest.approx(0.1) and ex.pop_events() == []
    ex.submit(Motion(a, 'a'), 0.3)       # submitted again, for a later start
    sps = _run(ex, 0.3, 0.3 + a.duration)
    events = ex.pop_events()
    assert [e.kind for e in events] == ['started', 'finished']
    assert events[0].time == pytest.approx(0.3)
    t, q, _, _ = _stack(sps)
    np.testing.assert_allclose(q, a.sample(t - 0.3)[0], atol=1e-12)
    _assert_within_limits(sps)
    # The snapshot is the state then, whatever happened to the executor since.
    ex.restore(before)
    assert ex.is_idle and ex.time == pytest.approx(0.1) and ex.queue_length == 0
    q_rest = ex.tick(0.2).q
    np.testing.assert_array_equal(q_rest, np.zeros(6))
    with pytest.raises(InvalidInputError, match='takes a snapshot'):
        ex.restore({'time': 0.0})


def test_a_snapshot_keeps_the_queue_and_the_hold():
    ex = _executor(np.zeros(6))
    a = plan_ptp(np.zeros(6), np.full(6, 0.3), VMAX, AMAX)
    b = plan_ptp(np.full(6, 0.3), np.zeros(6), VMAX, AMAX)
    ex.submit(Motion(a, 'a'), 0.0)
    ex.submit(Motion(b, 'b'), 0.0)
    ex.hold(0.05)
    before = ex.snapshot()
    ex.stop(0.06)                       # drops the queue
    ex.tick(2.0)
    ex.restore(before)
    assert ex.queue_length == 1 and ex.is_held and ex.current_request_id == 'a'


def test_a_motion_checked_first_is_not_checked_again_by_its_submit(monkeypatch):
    ex = _executor(np.zeros(6))
    a = Motion(plan_ptp(np.zeros(6), np.full(6, 0.3), VMAX, AMAX), 'a')
    samples = []
    real = ex._samples
    monkeypatch.setattr(ex, '_samples', lambda motion: samples.append(motion) or real(motion))
    ex.check(a)
    snapshot = ex.snapshot()
    ex.submit(a, 0.0)
    assert samples == [a]               # the submit took the check that passed
    ex.restore(snapshot)
    ex.submit(a, 0.004)                 # an attempt undone and made again: still checked
    assert samples == [a]
    ex.tick(0.004)
    ex.tick(10.0)
    b = Motion(plan_ptp(np.full(6, 0.3), np.zeros(6), VMAX, AMAX), 'b')
    ex.submit(b, 10.0)                  # another motion: checked
    assert samples == [a, b]
    ex.tick(20.0)
    a_again = Motion(a.trajectory, 'a2')
    ex.check(a_again)                   # another Motion object
    assert samples == [a, b, a_again]


def _knot_motion(q0, goal, rid, samples=True):
    """A PTP resampled at 250 Hz knots, with (or without) its samples given."""
    ptp = plan_ptp(q0, goal, VMAX, AMAX)
    times = np.linspace(0.0, ptp.duration, int(ptp.duration * 250) + 2)
    q, qd, qdd = ptp.sample(times)
    traj = SampledJointTrajectory(times, q, qd, qdd)
    return Motion(traj, rid, samples=(times, q, qd, qdd) if samples else None)


def test_a_motion_with_its_samples_is_checked_on_them_without_sampling_it_again(monkeypatch):
    ex = _executor(np.zeros(6))
    motion = _knot_motion(np.zeros(6), np.full(6, 0.3), 'a')
    calls = []
    real = motion.trajectory.sample
    monkeypatch.setattr(type(motion.trajectory), 'sample',
                        lambda self, t: calls.append(np.ndim(t)) or real(t))
    ex.check(motion)
    assert calls and all(n == 0 for n in calls)     # the two ends, one time each
    # The same check: a sample beyond a limit in the given arrays is refused.
    times, q, qd, qdd = motion.samples
    fast = qd.copy()
    fast[len(times) // 2, 2] = VMAX[2] * 1.01
    bad = Motion(motion.trajectory, 'bad', samples=(times, q, fast, qdd))
    with pytest.raises(JointLimitError, match='bad.*velocity reaches 3.18'):
        ex.check(bad)
    far = q.copy()
    far[len(times) // 2, 4] = 7.0
    with pytest.raises(JointLimitError, match='would reach 7 rad'):
        ex.check(Motion(motion.trajectory, 'far', samples=(times, far, qd, qdd)))
    nan = qdd.copy()
    nan[3, 0] = np.nan
    with pytest.raises(InvalidInputError, match='non-finite acceleration'):
        ex.check(Motion(motion.trajectory, 'nan', samples=(times, q, qd, nan)))


@pytest.mark.parametrize('which', ['other_times', 'first_differs', 'last_differs',
                                   'wrong_shape'])
def test_samples_that_are_not_the_trajectorys_own_are_not_used(which):
    ex = _executor(np.zeros(6))
    motion = _knot_motion(np.zeros(6), np.full(6, 0.3), 'a')
    times, q, qd, qdd = (np.array(a) for a in motion.samples)
    if which == 'other_times':
        times = times * 0.5
    elif which == 'first_differs':
        q[0, 1] += 1e-8
    elif which == 'last_differs':
        qd[-1, 3] += 1e-8
    else:
        q = q[:, :5]
    # Harmless values where the trajectory is fine: the check must sample the trajectory.
    given = Motion(motion.trajectory, 'a', samples=(times, q, qd, qdd))
    own = ex._samples(Motion(motion.trajectory, 'a'))
    used = ex._samples(given)
    assert all(np.array_equal(a, b) for a, b in zip(used, own))
    # A trajectory beyond a limit is refused although its samples (of other times) are not.
    fast = plan_ptp(np.zeros(6), np.array([5.0, 0, 0, 0, 0, 0]), VMAX * 2, AMAX)
    t_f = np.linspace(0.0, fast.duration, int(fast.duration * 250) + 2)
    q_f, qd_f, qdd_f = fast.sample(t_f)
    fast = SampledJointTrajectory(t_f, q_f, qd_f, qdd_f)
    calm = (t_f * 0.999, q_f, qd_f * 0.4, qdd_f * 0.4)
    with pytest.raises(JointLimitError, match='velocity reaches 6.3'):
        ex.check(Motion(fast, 'fast', samples=calm))


@functools.lru_cache(maxsize=1)
def _ur5_planner():
    """A UR5 planner at 250 Hz: ``(robot, planner, home, TCP pose at home)``."""
    from cp_ptp_planner.core.planner import Planner
    from cp_ptp_planner.core.settings import PlannerSettings
    robot = RobotModel.load('ur5')
    planner = Planner(robot, PlannerSettings().with_changes({'robot': 'ur5',
                                                             'sampling_rate': 250}))
    q0 = np.asarray(robot.home, dtype=float)
    return robot, planner, q0, robot.fk(q0)


def test_a_plans_motion_carries_its_samples():
    robot, planner, q0, start = _ur5_planner()
    plan = planner.plan_lin(q0, pin.SE3(start.rotation, start.translation + [0, 0.1, 0]))
    motion = Motion.from_plan(plan, '7')
    assert motion.request_id == '7' and motion.kind == 'lin' and motion.info == plan.info
    assert motion.samples[0] is plan.times and motion.samples[1] is plan.positions
    ex = MotionExecutor(q0, robot.max_velocity, robot.max_acceleration, lower=robot.lower,
                        upper=robot.upper)
    used = ex._samples(motion)
    assert used[1] is plan.positions        # taken, not sampled again
    again = ex._samples(Motion(plan.trajectory, '7'))
    assert all(np.array_equal(a, b) for a, b in zip(used, again))
    ex.submit(motion, 0.0)
    assert ex.current_request_id == '7'


def test_check_refuses_what_submit_refuses_and_remembers_no_failure():
    names = ['j1', 'j2', 'j3', 'j4', 'j5', 'j6']
    ex = MotionExecutor(np.zeros(6), VMAX, AMAX, lower=LOWER, upper=UPPER, joint_names=names)
    far = Motion(plan_ptp(np.zeros(6), np.array([0, 0, 0, 0, 7.0, 0]), VMAX, AMAX), 'far')
    for call in (ex.check, lambda m: ex.submit(m, 0.0), ex.check):
        with pytest.raises(JointLimitError, match=r'j5 would reach 7 rad'):
            call(far)
    away = Motion(plan_ptp(np.full(6, 0.1), np.zeros(6), VMAX, AMAX), 'away')
    with pytest.raises(InvalidInputError, match='starts 0.1 rad away from where'):
        ex.check(away)
    assert ex.is_idle and ex.queue_length == 0


def test_submit_rejects_motions_beyond_the_limits():
    names = ['j1', 'j2', 'j3', 'j4', 'j5', 'j6']
    ex = MotionExecutor(np.zeros(6), VMAX, AMAX, lower=LOWER, upper=UPPER, joint_names=names)
    far = plan_ptp(np.zeros(6), np.array([0, 0, 0, 0, 7.0, 0]), VMAX, AMAX)
    with pytest.raises(JointLimitError, match=r'j5 would reach 7 rad, beyond its upper limit 6.2'):
        ex.submit(Motion(far, 'far'), 0.0)
    fast = plan_ptp(np.zeros(6), np.array([5.0, 0, 0, 0, 0, 0]), VMAX * 2, AMAX)
    with pytest.raises(JointLimitError, match='j1 velocity reaches 6.3 rad/s, beyond its limit 3'):
        ex.submit(Motion(fast, 'fast'), 0.0)
    with pytest.raises(JointLimitError, match='initial position: j2'):
        MotionExecutor([0, -7, 0, 0, 0, 0], VMAX, AMAX, lower=LOWER, upper=UPPER,
                       joint_names=names)
    with pytest.raises(InvalidInputError, match='max_acceleration of j3 is 0'):
        MotionExecutor(np.zeros(6), VMAX, [1, 1, 0, 1, 1, 1], joint_names=names)
    assert ex.is_idle


def test_zero_duration_motion_finishes_at_once():
    q0 = np.full(6, 0.2)
    ex = _executor(q0)
    ex.tick(3.0)
    ex.submit(Motion(plan_ptp(q0, q0, VMAX, AMAX), 'z', 'ptp'), 3.5)
    events = ex.pop_events()
    assert [(e.kind, e.time) for e in events] == [('started', 3.5), ('finished', 3.5)]
    assert ex.is_idle
    sp = ex.tick(3.504)
    assert sp.active and np.allclose(sp.q, q0) and sp.request_id == 'z'
    assert not ex.tick(3.508).active


def test_idle_setpoints_are_inactive_and_at_rest():
    q0 = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    ex = _executor(q0)
    sp = ex.tick(1.0)
    assert not sp.active and np.array_equal(sp.q, q0) and not sp.qd.any()
    ex.stop(1.1)
    ex.resume(1.2)
    assert ex.pop_events() == [] and ex.is_idle


# ---------------------------------------------------------------------------- stop

# Subnormal joint values included: a subnormal distance is planned as no motion.
_JOINT = st.floats(-1.5, 1.5)


@settings(max_examples=25, deadline=None)
@given(start=st.lists(_JOINT, min_size=6, max_size=6),
       goal=st.lists(_JOINT, min_size=6, max_size=6),
       profile=st.sampled_from(['trapezoid', 'sine']),
       sync=st.sampled_from(['async', 'sync', 'full']),
       when=st.floats(0.0, 1.0))
def test_stop_of_a_ptp_stays_within_limits_and_ends_where_previewed(start, goal, profile,
                                                                    sync, when):
    start, goal = np.array(start), np.array(goal)
    traj = plan_ptp(start, goal, VMAX, AMAX, profile=profile, sync=sync)
    ex = _executor(start)
    ex.submit(Motion(traj, 'p', 'ptp'), 0.0)
    t_stop = round(when * traj.duration * RATE) / RATE
    previews = []
    sps = _run(ex, 0.0, traj.duration + 0.1, actions=[
        (t_stop, lambda t: previews.append(ex.preview_stop(t))),
        (t_stop, lambda t: ex.stop(t))])
    _assert_within_limits(sps)
    final = [s for s in sps if s.active][-1]
    assert np.array_equal(final.q, previews[0])
    assert not final.qd.any()
    events = ex.pop_events()
    assert _kinds(events)[0] == 'started' and _kinds(events)[1] in ('stopped', 'finished')
    assert np.array_equal(events[1].info['position'], final.q)
    assert 0.0 <= events[1].info['progress'] <= 1.0
    assert events[1].time >= min(t_stop, traj.duration)
    if sync == 'full':
        # Fully synchronous PTP moves on the straight joint-space line: the stop stays on it.
        _, q, _, _ = _stack(sps)
        d = goal - start
        if np.linalg.norm(d) > 1e-9:
            u = (q - start) @ d / (d @ d)
            assert np.max(np.abs(q - start - np.outer(u, d))) < 1e-9
            assert np.all(np.diff(u) >= -1e-12) and np.all(u <= 1 + 1e-12)
    assert ex.is_idle and np.array_equal(ex.planned_end(), final.q)


def test_stop_brakes_with_the_largest_admissible_deceleration():
    """At cruise (q'' = 0) the ramp is r' = -0.98 min_j(amax_j / |q'_j|): stop time 1/d."""
    start, goal = np.zeros(6), np.array([6.0, 3.0, -1.5, 0.5, 0.0, 2.0])
    traj = plan_ptp(start, goal, VMAX, AMAX, sync='full')
    t_stop = 0.8
    _, qd, qdd = traj.sample(t_stop)
    assert not qdd.any()   # cruising
    d = 0.98 * np.min(AMAX[qd != 0] / np.abs(qd[qd != 0]))
    ex = _executor(start)
    ex.submit(Motion(traj, 's'), 0.0)
    ex.tick(t_stop)
    ex.stop(t_stop)
    sps = _run(ex, t_stop, t_stop + 2.0 / d, rate=2000.0)
    events = ex.pop_events()
    assert _kinds(events) == ['started', 'stopped']
    assert events[1].time - t_stop == pytest.approx(1.0 / d, rel=1e-3)
    assert events[1].info['requested_time'] == t_stop
    _, _, _, qdd_sp = _stack(sps)
    assert np.max(np.abs(qdd_sp) / AMAX) == pytest.approx(0.98, abs=1e-3)
    _assert_within_limits(sps)


@settings(max_examples=20, deadline=None)
@given(when=st.floats(0.0, 1.0), rate=st.sampled_from([250.0, 1000.0]))
def test_stop_of_a_cp_motion_stays_on_its_path(when, rate):
    traj = _cp_like()
    ex = _executor(_f(0.0))
    ex.submit(Motion(traj, 'cp', 'lin'), 0.0)
    t_stop = when * traj.duration
    sps = _run(ex, 0.0, traj.duration + 0.1, rate=rate, actions=[(t_stop, ex.stop)])
    _assert_within_limits(sps)
    _, q, _, _ = _stack(sps)
    assert _distance_from_f(q) < 1e-7
    assert np.all(np.diff(q[:, 0]) >= -1e-12)          # never goes back along the path
    assert _kinds(ex.pop_events())[1] in ('stopped', 'finished')


def test_stop_and_hold_of_a_ur5_lin_keep_the_tcp_on_the_line():
    robot = RobotModel.load('ur5')
    start = robot.fk(robot.home)
    goal = pin.SE3(start.rotation, start.translation + np.array([-0.1, 0.2, -0.1]))
    jt = to_joint_trajectory(plan_lin(start, goal, CartesianLimits(0.5, 2.0, 1.0, 2.0)),
                             robot, robot.home, 250.0)
    d = goal.translation - start.translation
    for action in ('stop', 'hold'):
        ex = MotionExecutor(robot.home, robot.max_velocity, robot.max_acceleration,
                            lower=robot.lower, upper=robot.upper)
        ex.submit(Motion(jt, action, 'lin'), 0.0)
        actions = [(0.4 * jt.duration, getattr(ex, action))]
        if action == 'hold':
            actions.append((jt.duration, ex.resume))
        sps = _run(ex, 0.0, 2.0 * jt.duration + 1.0, rate=1000.0, actions=actions)
        _, q, qd, qdd = _stack(sps)
        assert np.all(np.abs(qd) <= robot.max_velocity * (1 + 1e-9))
        assert np.all(np.abs(qdd) <= robot.max_acceleration * (1 + 1e-9))
        p = np.array([robot.fk(qi).translation for qi in q])
        u = (p - start.translation) @ d / (d @ d)
        assert np.max(np.linalg.norm(p - start.translation - np.outer(u, d), axis=1)) < 1e-7
        assert np.all(np.diff(u) >= -1e-9)
        kinds = _kinds(ex.pop_events())
        if action == 'stop':
            assert kinds == ['started', 'stopped'] and 0.4 < u[-1] < 0.9
        else:
            assert kinds == ['started', 'held', 'resumed', 'finished']
            assert u[-1] == pytest.approx(1.0, abs=1e-9)


def test_stop_drops_the_queue_and_later_motions_start_from_the_stop():
    q0 = np.zeros(6)
    a = plan_ptp(q0, np.ones(6), VMAX, AMAX, sync='sync')
    ex = _executor(q0)
    ex.submit(Motion(a, 'a'), 0.0)
    ex.submit(Motion(plan_ptp(np.ones(6), q0, VMAX, AMAX), 'b'), 0.0)
    ex.tick(0.3)
    ex.stop(0.3)
    assert ex.queue_length == 0
    rest = ex.planned_end()
    assert np.all(rest > 0.0) and np.all(rest < 1.0)
    events = ex.pop_events()
    assert [(e.kind, e.request_id, e.time) for e in events] == [
        ('started', 'a', 0.0), ('dropped', 'b', 0.3)]
    c = plan_ptp(rest, q0, VMAX, AMAX)
    ex.submit(Motion(c, 'c'), 0.31)
    sps = _run(ex, 0.31, 3.0)
    events = ex.pop_events()
    assert [(e.kind, e.request_id) for e in events] == [
        ('stopped', 'a'), ('started', 'c'), ('finished', 'c')]
    assert events[1].time == pytest.approx(events[0].time)
    assert np.allclose([s for s in sps if s.active][-1].q, q0, atol=1e-12)
    _assert_within_limits(sps)


# ---------------------------------------------------------------------------- hold

@settings(max_examples=15, deadline=None)
@given(when=st.floats(0.0, 1.0), pause=st.floats(0.0, 0.5), early=st.booleans())
def test_hold_then_resume_reaches_the_goal_on_the_path(when, pause, early):
    traj = _cp_like()
    ex = _executor(_f(0.0))
    ex.submit(Motion(traj, 'cp', 'circ'), 0.0)
    t_hold = round(when * traj.duration * RATE) / RATE      # on the tick grid
    # early: resume while still braking (mid-ramp); else after standing still a while.
    t_resume = t_hold + (0.05 if early else 0.6 + pause)
    sps = _run(ex, 0.0, traj.duration + 2.5,
               actions=[(t_hold, ex.hold), (t_resume, ex.resume)])
    _assert_within_limits(sps)
    t, q, _, _ = _stack(sps)
    assert _distance_from_f(q) < 1e-7
    assert np.all(np.diff(q[:, 0]) >= -1e-12)
    final = [s for s in sps if s.active][-1]
    assert np.allclose(final.q, traj.sample(traj.duration)[0], atol=1e-12)
    kinds = _kinds(ex.pop_events())
    assert kinds[0] == 'started' and kinds.count('finished') == 1
    assert kinds.count('held') == kinds.count('resumed') == 1
    assert kinds.index('held') < kinds.index('resumed')
    if t_hold < traj.duration:
        assert kinds[-1] == 'finished'      # a hold before the end delays the finish
    assert not ex.is_held and ex.is_idle


@functools.lru_cache(maxsize=1)
def _ur5_spline():
    """The UR5 spline of the ROS hold tests, planned at 250 Hz: ``(robot, trajectory)``."""
    robot, planner, q0, start = _ur5_planner()
    poses = [pin.SE3(start.rotation, start.translation + np.array(d))
             for d in ([0.05, 0.04, 0.0], [0.1, 0.0, 0.04], [0.13, 0.06, 0.06])]
    return robot, planner.plan_spline(q0, poses).trajectory


@settings(max_examples=20, deadline=None)
@given(fraction=st.floats(0.05, 0.9), wait=st.floats(0.0, 0.3),
       late=st.lists(st.floats(0.0, 0.004), min_size=4, max_size=4))
# Found by a random search: the elbow reached 1.0295 times its limit at 0.75 of the motion
# (a finite difference of qd over one period), when the ramps bounded q'' x + qd r' with
# the accelerations the spline interpolates between its samples, not with the slope of
# the velocities it gives there. The ROS hold test failed once on such a case.
@example(fraction=0.7512330388728657, wait=0.06884139886720511,
         late=[0.0012910700373172373, 0.0020529285310290006, 0.00325946036505009,
               0.0030617630673123656])
def test_two_holds_on_a_ur5_spline_keep_the_setpoints_within_the_limits(fraction, wait, late):
    # Hold and resume twice at times off the tick grid, as a user's requests arrive.
    robot, traj = _ur5_spline()
    q0 = traj.sample(0.0)[0]
    ex = MotionExecutor(q0, robot.max_velocity, robot.max_acceleration, lower=robot.lower,
                        upper=robot.upper)
    ex.submit(Motion(traj, 'spline', 'spline'), 0.0)
    actions, t = [], 0.0
    for k in range(2):      # each call at its own time, before the tick that follows it
        t += fraction * traj.duration / 2 + late[2 * k]
        actions.append((t, lambda _, when=t: ex.hold(when)))
        t += wait + late[2 * k + 1]
        actions.append((t, lambda _, when=t: ex.resume(when)))
    rate = 250.0
    _, q, qd, qdd = _stack(_run(ex, 0.0, t + traj.duration + 1.0, rate=rate,
                                actions=actions))
    assert np.all(np.abs(qd) <= robot.max_velocity * (1 + 1e-9))
    assert np.all(np.abs(qdd) <= robot.max_acceleration * (1 + 1e-9))
    # What a controller differentiating the setpoints sees (the ROS test's check).
    implied = np.abs(np.diff(qd, axis=0)) * rate / robot.max_acceleration
    assert implied.max() <= 1.0, np.unravel_index(implied.argmax(), implied.shape)
    np.testing.assert_allclose(q[-1], traj.sample(traj.duration)[0], atol=1e-12)
    assert _kinds(ex.pop_events()) == ['started', 'held', 'resumed', 'held', 'resumed',
                                       'finished']


def test_hold_stands_still_inactive_and_queued_motions_wait():
    q0 = np.zeros(6)
    a = plan_ptp(q0, np.ones(6), VMAX, AMAX)
    ex = _executor(q0)
    ex.submit(Motion(a, 'a'), 0.0)
    ex.tick(0.2)
    ex.hold(0.2)
    assert ex.is_held
    sps = _run(ex, 0.2, 2.0)
    still = [s for s in sps if not s.active]
    assert len(still) > 500
    assert all(np.array_equal(s.q, still[0].q) and s.request_id == 'a' for s in still)
    assert np.all(still[0].q < 1.0)
    assert not ex.is_idle and ex.current_request_id == 'a'
    b = plan_ptp(np.ones(6), q0, VMAX, AMAX)
    ex.submit(Motion(b, 'b'), 2.0)     # queued behind the held motion
    assert ex.queue_length == 1
    ex.resume(2.5)
    sps += _run(ex, 2.5, 2.5 + a.duration + b.duration + 1.0)
    events = ex.pop_events()
    assert [(e.kind, e.request_id) for e in events] == [
        ('started', 'a'), ('held', 'a'), ('resumed', 'a'), ('finished', 'a'),
        ('started', 'b'), ('finished', 'b')]
    assert events[1].time == 0.2 and events[2].time == 2.5
    assert np.allclose([s for s in sps if s.active][-1].q, q0, atol=1e-12)
    _assert_within_limits(sps)


def test_hold_while_idle_delays_a_new_motion_until_resume():
    q0 = np.zeros(6)
    ex = _executor(q0)
    ex.hold(1.0)
    a = plan_ptp(q0, np.full(6, 0.3), VMAX, AMAX)
    ex.submit(Motion(a, 'a'), 1.5)
    assert not ex.tick(2.0).active and ex.current_request_id is None
    ex.resume(3.0)
    events = ex.pop_events()
    assert [(e.kind, e.time) for e in events] == [('held', 1.0), ('resumed', 3.0),
                                                  ('started', 3.0)]


def test_stop_while_held_ends_the_motion_where_it_stands():
    q0 = np.zeros(6)
    ex = _executor(q0)
    ex.submit(Motion(plan_ptp(q0, np.ones(6), VMAX, AMAX), 'a'), 0.0)
    ex.hold(0.3)
    _run(ex, 0.3, 1.5)
    standing = ex.tick(1.5).q
    ex.stop(1.6)
    events = ex.pop_events()
    assert [(e.kind, e.time) for e in events][-1] == ('stopped', 1.6)
    assert np.array_equal(ex.planned_end(), standing)
    assert ex.is_idle and ex.is_held     # stop does not change the hold state


# ---------------------------------------------------------------------------- replace

def test_replace_stops_then_runs_the_new_motion_from_the_preview():
    q0 = np.zeros(6)
    a = plan_ptp(q0, np.full(6, 1.5), VMAX, AMAX, sync='sync')
    ex = _executor(q0)
    ex.submit(Motion(a, 'a', 'ptp'), 0.0)
    ex.submit(Motion(plan_ptp(np.full(6, 1.5), q0, VMAX, AMAX), 'queued'), 0.0)
    sps = _run(ex, 0.0, 0.4)
    t_begin = 0.402
    rest = ex.preview_stop(t_begin)
    assert np.all(rest > sps[-1].q) and np.all(rest < 1.5)
    goal = np.array([0.2, -0.3, 0.4, 0.0, 0.1, 0.0])
    b = plan_ptp(rest, goal, VMAX, AMAX)
    bad = plan_ptp(rest + 0.01, goal, VMAX, AMAX)
    with pytest.raises(InvalidInputError, match='starts 0.01 rad away'):
        ex.replace(Motion(bad, 'bad'), t_begin)
    assert ex.queue_length == 1 and ex.current_request_id == 'a'   # nothing changed
    with pytest.raises(InvalidInputError, match='before the last tick'):
        ex.replace(Motion(b, 'b'), 0.3)
    ex.replace(Motion(b, 'b', 'ptp'), t_begin)
    sps += _run(ex, t_begin, 5.0)
    events = ex.pop_events()
    assert [(e.kind, e.request_id) for e in events] == [
        ('started', 'a'), ('dropped', 'queued'), ('stopped', 'a'), ('started', 'b'),
        ('finished', 'b')]
    assert events[1].time == t_begin and events[1].info['reason'] == 'replace'
    assert np.array_equal(events[2].info['position'], rest)
    assert events[3].time == events[2].time
    assert np.allclose([s for s in sps if s.active][-1].q, goal, atol=1e-12)
    _assert_within_limits(sps)


def test_replace_when_idle_starts_at_once():
    q0 = np.full(6, 0.1)
    ex = _executor(q0)
    ex.tick(1.0)
    assert np.array_equal(ex.preview_stop(1.0), q0)
    ex.replace(Motion(plan_ptp(q0, np.zeros(6), VMAX, AMAX), 'r'), 1.0)
    assert [(e.kind, e.time) for e in ex.pop_events()] == [('started', 1.0)]


def test_preview_stop_does_not_change_the_executor():
    traj = _cp_like()
    ex = _executor(_f(0.0))
    ex.submit(Motion(traj, 'cp'), 0.0)
    ex.tick(0.5)
    ex.pop_events()
    first = ex.preview_stop(0.6)
    assert np.array_equal(first, ex.preview_stop(0.6))
    assert ex.pop_events() == [] and ex.time == 0.5
    sp = ex.tick(0.7)
    assert np.allclose(sp.q, traj.sample(0.7)[0], atol=1e-12)
    assert not np.allclose(first, ex.preview_stop(0.9))


# ---------------------------------------------------------------------------- the ramp

def test_compute_warp_resume_reaches_full_speed_within_the_limits():
    traj = _cp_like()
    warp = compute_warp(traj, 0.8, 0.0, True, AMAX)
    assert warp.r[0] == 0.0 and warp.r[-1] == 1.0 and not warp.reached_end
    assert np.all(np.diff(warp.r) >= 0.0) and np.all(np.diff(warp.tau) > 0.0)
    s = np.linspace(0.0, warp.length, 400)
    acc = []
    for si in s:
        tau, r, rdot = warp.at(si)
        _, qd, qdd = traj.sample(tau)
        acc.append(np.abs(qdd * r * r + qd * rdot) / AMAX)
    assert np.max(acc) <= 1.0 and np.max(acc) > 0.9
    # Near its end the motion is slow: a stop there is nearly instantaneous.
    stop = compute_warp(traj, 1.99, 1.0, False, AMAX)
    assert not stop.reached_end and stop.length < 1e-3 and stop.r[-1] == 0.0


def test_a_motion_braking_at_its_limit_is_not_braked_harder():
    """Synchronised trapezoid: every joint brakes at its limit, so r stays 1 to the end."""
    traj = plan_ptp(np.zeros(6), np.full(6, 2.0), VMAX, AMAX, sync='full')
    t_brake = traj.duration - 0.1
    assert np.allclose(np.abs(traj.sample(t_brake)[2]), AMAX[0])
    stop = compute_warp(traj, t_brake, 1.0, False, AMAX)
    assert stop.reached_end and stop.tau[-1] == traj.duration
    assert np.allclose(stop.r, 1.0) and stop.length == pytest.approx(0.1)


def test_replace_while_held_stops_at_once_and_the_new_motion_waits_for_resume():
    q0 = np.zeros(6)
    ex = _executor(q0)
    ex.submit(Motion(plan_ptp(q0, np.ones(6), VMAX, AMAX), 'a'), 0.0)
    ex.hold(0.2)
    _run(ex, 0.2, 1.5)
    standing = ex.preview_stop(1.5)
    assert np.array_equal(standing, ex.tick(1.5).q)
    b = plan_ptp(standing, q0, VMAX, AMAX)
    ex.replace(Motion(b, 'b'), 1.5)
    final = ex.tick(1.6)            # the stopped motion's final setpoint, once
    assert final.active and final.request_id == 'a' and np.array_equal(final.q, standing)
    assert not ex.tick(1.7).active and ex.current_request_id is None
    ex.resume(2.0)
    sps = _run(ex, 2.0, 2.0 + b.duration + 0.1)
    events = [(e.kind, e.request_id, e.time) for e in ex.pop_events()]
    assert events[-4:] == [('stopped', 'a', 1.5), ('resumed', None, 2.0),
                           ('started', 'b', 2.0), ('finished', 'b', 2.0 + b.duration)]
    assert np.allclose([s for s in sps if s.active][-1].q, q0, atol=1e-12)


def test_rounding_beyond_a_position_limit_is_clamped_a_real_violation_rejected():
    upper = UPPER.copy()
    upper[1] = 1.0
    ex = MotionExecutor(np.zeros(6), VMAX, AMAX, lower=LOWER, upper=upper)
    goal = np.zeros(6)
    goal[1] = 1.0 + 5e-7                         # planner rounding: accepted, clamped
    traj = plan_ptp(np.zeros(6), goal, VMAX, AMAX)
    ex.submit(Motion(traj, 'edge'), 0.0)
    sps = _run(ex, 0.0, traj.duration + 0.05)
    q = _stack(sps, active_only=False)[1]
    assert np.max(q[:, 1]) == 1.0 and sps[-1].q[1] == 1.0
    assert np.array_equal(ex.planned_end(), sps[-1].q)
    beyond = plan_ptp(ex.planned_end(), np.full(6, 0.0) + [0, 1.0 + 1e-5, 0, 0, 0, 0],
                      VMAX, AMAX)
    with pytest.raises(JointLimitError, match='joint 1 would reach 1.00001 rad'):
        ex.submit(Motion(beyond, 'beyond'), 1.0)


_OPS = st.lists(st.tuples(st.sampled_from(['submit', 'stop', 'hold', 'resume', 'replace']),
                          st.floats(0.0, 0.6),
                          st.lists(_JOINT, min_size=6, max_size=6)),
                min_size=1, max_size=6)


@settings(max_examples=15, deadline=None)
@given(ops=_OPS, sync=st.sampled_from(['async', 'full']))
def test_random_request_sequences_keep_every_invariant(ops, sync):
    """Any mix of submit / stop / hold / resume / replace: limits, no jump, sane events."""
    ex = _executor(np.zeros(6))
    t, sps, ids = 0.0, [], iter(range(100))
    for op, wait, goal in ops:
        sps += _run(ex, t, t + wait)
        t = round((t + wait) * RATE) / RATE + 1.0 / RATE
        if op == 'submit':
            ex.submit(Motion(plan_ptp(ex.planned_end(), np.array(goal), VMAX, AMAX,
                                      sync=sync), str(next(ids))), t)
        elif op == 'replace':
            rest = ex.preview_stop(t)
            ex.replace(Motion(plan_ptp(rest, np.array(goal), VMAX, AMAX, sync=sync),
                              str(next(ids))), t)
        else:
            getattr(ex, op)(t)
    ex.resume(t)
    sps += _run(ex, t, t + 6.0)
    _assert_within_limits(sps)
    assert ex.is_idle and not sps[-1].active
    assert np.array_equal(sps[-1].q, ex.planned_end())
    events = ex.pop_events()
    assert [e.time for e in events] == sorted(e.time for e in events)
    started = [e.request_id for e in events if e.kind == 'started']
    ended = [e.request_id for e in events if e.kind in ('finished', 'stopped')]
    assert started == ended                 # every started motion ended, in order


_SPECIAL = st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e308, -1e308, float('nan'),
                            float('inf'), -float('inf')])
_VALUE = st.one_of(st.floats(-4.0, 4.0), _SPECIAL)


@settings(max_examples=300)
@given(st.lists(st.tuples(_VALUE, _VALUE, _VALUE), min_size=1, max_size=7),
       st.sampled_from([0.0, 1e-9, 2e-9, 1e-6]))
def test_within_limits_is_the_guard_written_as_numpy(values, edge):
    # The publish guard against the same tests written out with numpy, with values drawn
    # onto and just past the bounds (positions within 1e-9 rad, velocities within 1e-6).
    n = len(values)
    lower, upper = -np.linspace(1.0, 3.0, n), np.linspace(1.5, 2.5, n)
    vmax = np.linspace(0.5, 3.0, n)
    q, qd, qdd = (np.array(column, dtype=float) for column in zip(*values))
    q[::2] = np.where(np.isfinite(q[::2]) & (q[::2] > 0.0), upper[::2] + edge, q[::2])
    qd[1::2] = np.where(np.isfinite(qd[1::2]), vmax[1::2] * (1 + edge), qd[1::2])
    with np.errstate(invalid='ignore'):
        expected = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
                        and np.all(np.isfinite(qdd)) and np.all(q >= lower - 1e-9)
                        and np.all(q <= upper + 1e-9)
                        and np.all(np.abs(qd) <= vmax * (1 + 1e-6)))
    assert within_limits(q, qd, qdd, lower, upper, vmax) is expected


def test_within_limits_refuses_each_kind_of_bad_setpoint():
    lower, upper, vmax = np.full(3, -1.0), np.full(3, 1.0), np.full(3, 2.0)
    good = (np.array([0.5, -1.0 - 0.5e-9, 1.0]), np.array([2.0 * (1 + 0.9e-6), -1.0, 0.0]),
            np.zeros(3))
    assert within_limits(*good, lower, upper, vmax)
    for which, index, value in ((0, 1, -1.0 - 2e-9), (0, 2, 1.0 + 2e-9), (0, 0, np.nan),
                                (1, 0, 2.0 * (1 + 2e-6)), (1, 1, -2.0 * (1 + 2e-6)),
                                (1, 2, np.nan), (2, 0, np.inf), (2, 1, np.nan)):
        bad = [a.copy() for a in good]
        bad[which][index] = value
        assert not within_limits(*bad, lower, upper, vmax), (which, index, value)
    # a row of another view (every other element): the same answer
    wide = np.zeros((3, 2))
    wide[:, 0] = good[0]
    assert within_limits(wide[:, 0], good[1], good[2], lower, upper, vmax)
    assert not within_limits(good[0][:2], good[1], good[2], lower, upper, vmax)
