"""Advance run: a queued PTP/LIN/CIRC blended into the running motion, without ROS."""

import math

from hypothesis import event, given, settings as hsettings, strategies as st
import numpy as np
import pinocchio as pin
import pytest
from test_core_blending import _resolve_ptp, planner_for, start_of

from cp_ptp_planner.core import advance
from cp_ptp_planner.core.errors import InvalidInputError, PlanningError
from cp_ptp_planner.core.executor import Motion, MotionExecutor
from cp_ptp_planner.core.joint_path import time_optimal_progress
from cp_ptp_planner.core.paths import CirclePath, LinePath
from cp_ptp_planner.core.planner import load_robot, Planner, SequenceItem
from cp_ptp_planner.core.settings import PlannerSettings

RTOL = 1.0 + 1e-9
DT = 2e-3      # the stream's period in the executor tests (500 Hz)
UR5_HOME = np.array([0.0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0])
RADIUS = 0.05


@pytest.fixture(scope='module')
def planner():
    robot = load_robot(PlannerSettings())
    return Planner(robot, PlannerSettings.from_flat({'blend_radius': RADIUS}))


def moved(pose, offset):
    return pin.SE3(pose.rotation, pose.translation + np.asarray(offset, dtype=float))


class Program:
    """LIN 1 (+x) running from UR5 home, LIN 2 (+y) queued behind it, and a splice."""

    def __init__(self, planner, fraction=0.3, second=(0.2, 0.2, 0.0)):
        self.planner = planner
        self.q0 = UR5_HOME.copy()
        start = planner.tcp_pose(self.q0)
        self.g1 = moved(start, (0.2, 0.0, 0.0))
        self.g2 = moved(start, second)
        self.item1, self.item2 = SequenceItem('lin', self.g1), SequenceItem('lin', self.g2)
        self.plan1 = planner.plan_lin(self.q0, self.g1)
        self.plan2 = planner.plan_lin(self.plan1.goal, self.g2)
        self.tail = advance.running_tail(planner, self.item1, self.plan1, self.q0)
        traj = self.plan1.trajectory
        self.entry = advance.sphere_entry(planner, traj, self.tail, RADIUS)
        self.tau_splice = advance.splice_time(traj, fraction * traj.duration, self.entry)
        self.cont = advance.plan_continuation(planner, traj, self.tail, self.tau_splice,
                                              self.item2, self.plan2)


@pytest.fixture(scope='module')
def program(planner):
    return Program(planner)


def test_time_optimal_progress_starts_at_the_given_speed():
    # A straight unit path, |dq/dlambda| = 1, limits 1: from x = 0.25 the forward pass
    # accelerates at the limit (x grows by 2 dlambda a per interval) up to the speed limit.
    grid = np.linspace(0.0, 1.0, 101)
    dq, ddq = np.ones((101, 1)), np.zeros((101, 1))
    x = time_optimal_progress(grid, dq, ddq, np.array([1.0]), np.array([1.0]),
                              x_start=0.25)
    assert x[0] == 0.25
    assert x[1] == pytest.approx(0.25 + 2.0 * 0.01 * 1.0, rel=1e-9)
    assert x[-1] == 0.0 and np.all(x <= 1.0 + 1e-12)
    # From rest as before.
    assert time_optimal_progress(grid, dq, ddq, np.array([1.0]), np.array([1.0]))[0] == 0.0


@given(st.floats(0.0, 1.0))
@hsettings(max_examples=30, deadline=None)
def test_path_parameter_inverts_the_paths(u):
    line = LinePath(np.array([0.1, 0.2, 0.3]), np.array([0.4, -0.2, 0.3]))
    circle = CirclePath(np.array([0.5, 0.0, 0.5]), np.array([0.4, 0.1, 0.5]),
                        np.array([0.3, 0.0, 0.5]))
    for path in (line, circle):
        s = u * path.length
        P = path.derivatives(np.array([s]))[0]
        assert advance.path_parameter(path, P)[0] == pytest.approx(s, abs=1e-9)


def test_continuation_blends_from_the_running_state(program, planner):
    cont = program.cont
    assert cont.plan is not None, cont.reason
    assert cont.radius == RADIUS and cont.requested == RADIUS and cont.reason == ''
    traj1, rest = program.plan1.trajectory, cont.plan.trajectory
    spliced = advance.SplicedTrajectory(traj1, cont.tau_splice, rest)
    # Unchanged before the splice, the same state at it.
    t_before = traj1.times[traj1.times < cont.tau_splice]
    np.testing.assert_array_equal(spliced.sample(t_before)[0], traj1.sample(t_before)[0])
    for a, b in zip(traj1.sample(cont.tau_splice)[:2], rest.sample(0.0)[:2]):
        np.testing.assert_allclose(a, b, atol=1e-9)
    robot = planner.robot
    t = np.append(np.arange(0.0, spliced.duration, 1e-3), spliced.duration)
    q, qd, qdd = spliced.sample(t)
    assert np.all(np.abs(qd) <= robot.max_velocity * RTOL)
    assert np.all(np.abs(qdd) <= robot.max_acceleration * RTOL)
    dt = np.diff(t)[:, None]
    assert np.all(np.abs(np.diff(qd, axis=0)) <= 1.01 * robot.max_acceleration * dt + 1e-9)
    # The TCP: on LIN 1 up to the sphere, inside it during the transition (moving), on
    # LIN 2 after; the goal of LIN 2 at rest; faster than stopping at the corner.
    P = robot.fk_batch(q)[0]
    corner = program.g1.translation
    start = planner.tcp_pose(program.q0).translation
    w0, w1 = (cont.tau_splice + v for v in cont.info['blend_window'])
    first, inside, second = t < w0, (t >= w0) & (t <= w1), t > w1
    off1 = np.linalg.norm(np.cross(P[first] - start, corner - start), axis=1) / \
        np.linalg.norm(corner - start)
    off2 = np.linalg.norm(np.cross(P[second] - corner, program.g2.translation - corner),
                          axis=1) / np.linalg.norm(program.g2.translation - corner)
    assert off1.max() <= 1e-6 and off2.max() <= 1e-6
    assert np.linalg.norm(P[inside] - corner, axis=1).max() <= RADIUS * RTOL
    assert np.linalg.norm(qd[inside], axis=1).min() > 1e-3
    end = planner.tcp_pose(q[-1])
    assert np.linalg.norm(pin.log6(end.actInv(program.g2)).vector) <= 1e-6
    assert np.max(np.abs(qd[-1])) == 0.0
    assert spliced.duration < program.plan1.duration + program.plan2.duration
    # The new request's own part: after the transition, on LIN 2.
    assert cont.tail.tau_begin == pytest.approx(w1, abs=1e-9)
    assert w0 < cont.tau_splice + cont.handover < w1


def test_too_late_and_unsupported_kinds(program, planner):
    traj = program.plan1.trajectory
    # After the sphere entry no splice time is left.
    assert advance.splice_time(traj, program.entry + 1e-3, program.entry) is None
    q_entry = traj.sample(program.entry)[0]
    d = np.linalg.norm(planner.robot.fk_batch(q_entry[None])[0][0] - program.g1.translation)
    assert d <= RADIUS + 1e-4 and d >= RADIUS - 0.01
    with pytest.raises(InvalidInputError, match='must be a SequenceItem'):
        advance.plan_continuation(planner, traj, program.tail, program.tau_splice,
                                  ('ptp', program.plan2.goal), program.plan2)


def test_a_reversal_is_not_blended(planner):
    prog = Program(planner, second=(0.0, 0.0, 0.0))
    assert prog.cont.plan is None and prog.cont.radius == 0.0
    assert 'reversal' in prog.cont.reason


# ----------------------------------------------------------------- the executor


def executor_for(planner):
    r = planner.robot
    return MotionExecutor(UR5_HOME, r.max_velocity, r.max_acceleration, lower=r.lower,
                          upper=r.upper)


def stream(ex, t, until):
    out = []
    while t <= until + 1e-12:
        out.append(ex.tick(t))
        t += DT
    return out, t


def run_spliced(program, planner, actions=()):
    """Play LIN 1, splice LIN 2 in, apply ``actions`` [(time, fn(ex, t))], to the end."""
    ex = executor_for(planner)
    ex.submit(Motion(program.plan1.trajectory, '1', 'lin'), 0.0)
    cont = program.cont
    sps, t = stream(ex, 0.0, 0.5 * cont.tau_splice)
    ex.splice(Motion(cont.plan.trajectory, '2', 'lin'), cont.tau_splice, cont.handover, t)
    for when, fn in actions:
        more, t = stream(ex, t, when)
        sps += more
        fn(ex, t)
    while not ex.is_idle or (sps and sps[-1].active):
        sps.append(ex.tick(t))
        t += DT
        assert t < 60.0
    return sps, ex


def check_stream(sps, robot):
    q = np.array([s.q for s in sps if s.active])
    qd = np.array([s.qd for s in sps if s.active])
    qdd = np.array([s.qdd for s in sps if s.active])
    assert np.all(np.abs(qd) <= robot.max_velocity * RTOL)
    assert np.all(np.abs(qdd) <= robot.max_acceleration * (1.0 + 1e-3))
    # No jump: each step within what the limits allow in one period.
    assert np.all(np.abs(np.diff(q, axis=0)) <= robot.max_velocity * DT * RTOL)
    assert np.all(np.abs(np.diff(qd, axis=0)) <= 1.01 * robot.max_acceleration * DT + 1e-9)
    return q


def kinds(events):
    return [(e.kind, e.request_id) for e in events]


def test_executor_splice_streams_one_continuous_motion(program, planner):
    sps, ex = run_spliced(program, planner)
    q = check_stream(sps, planner.robot)
    np.testing.assert_allclose(q[-1], program.cont.plan.goal, atol=1e-9)
    events = ex.pop_events()
    assert kinds(events) == [('started', '1'), ('finished', '1'), ('started', '2'),
                             ('finished', '2')]
    assert events[1].info['blended'] and events[1].time == events[2].time
    assert events[1].time == pytest.approx(program.cont.tau_splice + program.cont.handover)
    ids = [s.request_id for s in sps if s.active]
    switch = ids.index('2')
    assert set(ids[:switch]) == {'1'} and set(ids[switch:]) == {'2'}
    assert sps[-1].qd.tolist() == [0.0] * 6


def test_a_stop_brakes_along_the_blended_path_and_drops_the_next_request(program, planner):
    cont = program.cont
    # Just after the splice, on the re-planned rest of LIN 1: it comes to rest on LIN 1.
    t_stop = cont.tau_splice + 0.02
    spliced = advance.SplicedTrajectory(program.plan1.trajectory, cont.tau_splice,
                                        cont.plan.trajectory)
    sps, ex = run_spliced(program, planner, [(t_stop, lambda e, t: e.stop(t))])
    q = check_stream(sps, planner.robot)
    assert kinds(ex.pop_events()) == [('started', '1'), ('stopped', '1'), ('dropped', '2')]
    # Every setpoint lies on the spliced trajectory's path (the nearest fine sample).
    fine = spliced.sample(np.linspace(0.0, spliced.duration, 40001))[0]
    for row in q[::10]:
        assert np.min(np.max(np.abs(fine - row), axis=1)) <= 1e-3


def test_a_stop_in_the_transition_stops_the_request_that_took_over(program, planner):
    cont = program.cont
    t_stop = cont.tau_splice + cont.handover - 0.01     # the braking passes the handover
    sps, ex = run_spliced(program, planner, [(t_stop, lambda e, t: e.stop(t))])
    check_stream(sps, planner.robot)
    assert kinds(ex.pop_events()) == [('started', '1'), ('finished', '1'), ('started', '2'),
                                      ('stopped', '2')]


def test_hold_and_resume_across_the_handover(program, planner):
    cont = program.cont
    t_hold = cont.tau_splice + cont.handover - 0.05
    sps, ex = run_spliced(program, planner, [(t_hold, lambda e, t: e.hold(t)),
                                             (t_hold + 1.0, lambda e, t: e.resume(t))])
    q = check_stream(sps, planner.robot)
    np.testing.assert_allclose(q[-1], cont.plan.goal, atol=1e-9)
    assert [k for k in kinds(ex.pop_events()) if k[0] in ('started', 'finished')] == [
        ('started', '1'), ('finished', '1'), ('started', '2'), ('finished', '2')]


def test_splice_at_half_speed_override(program, planner):
    ex = executor_for(planner)
    ex.set_override(0.5, 0.0)
    ex.submit(Motion(program.plan1.trajectory, '1', 'lin'), 0.0)
    cont = program.cont
    sps, t = stream(ex, 0.0, 0.5 * cont.tau_splice)
    ex.splice(Motion(cont.plan.trajectory, '2', 'lin'), cont.tau_splice, cont.handover, t)
    while not ex.is_idle:
        sps.append(ex.tick(t))
        t += DT
    sps.append(ex.tick(t))
    q = check_stream(sps, planner.robot)
    np.testing.assert_allclose(q[-1], cont.plan.goal, atol=1e-9)
    assert t == pytest.approx(2.0 * (cont.tau_splice + cont.plan.duration), abs=3 * DT)


def test_splice_refuses_what_would_jump(program, planner):
    cont = program.cont
    rest = Motion(cont.plan.trajectory, '2', 'lin')
    ex = executor_for(planner)
    with pytest.raises(InvalidInputError, match='nothing runs'):
        ex.splice(rest, cont.tau_splice, cont.handover, 0.0)
    ex.submit(Motion(program.plan1.trajectory, '1', 'lin'), 0.0)
    ex.tick(cont.tau_splice)
    # Not ahead of the stream any more.
    with pytest.raises(InvalidInputError, match='ahead of the stream'):
        ex.splice(rest, cont.tau_splice, cont.handover, cont.tau_splice)
    # A different state at the splice point.
    ex = executor_for(planner)
    ex.submit(Motion(program.plan1.trajectory, '1', 'lin'), 0.0)
    knots = program.plan1.trajectory.times
    other = float(knots[np.searchsorted(knots, cont.tau_splice) + 20])
    with pytest.raises(InvalidInputError, match='does not continue'):
        ex.splice(rest, other, cont.handover, 0.0)
    # Queued motions: the splice would skip them.
    ex.submit(Motion(program.plan2.trajectory, '3', 'lin'), 0.0)
    with pytest.raises(InvalidInputError, match='queued'):
        ex.splice(rest, cont.tau_splice, cont.handover, 0.0)
    assert ex.queue_length == 1 and ex.current_request_id == '1'


def test_a_continued_motion_can_be_continued_again(program, planner):
    # LIN 3 (-x) blended into the rest of LIN 2, itself blended into LIN 1.
    cont = program.cont
    spliced = advance.SplicedTrajectory(program.plan1.trajectory, cont.tau_splice,
                                        cont.plan.trajectory)
    tail = cont.tail
    goal3 = moved(program.g2, (-0.2, 0.0, 0.0))
    item3 = SequenceItem('lin', goal3)
    plan3 = planner.plan_lin(cont.plan.goal, goal3)
    entry = advance.sphere_entry(planner, spliced, tail, RADIUS)
    tau = advance.splice_time(spliced, tail.tau_begin + 0.05, entry)
    cont3 = advance.plan_continuation(planner, spliced, tail, tau, item3, plan3)
    assert cont3.plan is not None and cont3.radius == RADIUS, cont3.reason
    again = advance.SplicedTrajectory(spliced, tau, cont3.plan.trajectory)
    t = np.append(np.arange(0.0, again.duration, 1e-3), again.duration)
    q, qd, qdd = again.sample(t)
    robot = planner.robot
    assert np.all(np.abs(qd) <= robot.max_velocity * RTOL)
    assert np.all(np.abs(qdd) <= robot.max_acceleration * RTOL)
    assert np.all(np.abs(np.diff(qd, axis=0)) <= 1.01 * robot.max_acceleration * 1e-3 + 1e-9)
    end = planner.tcp_pose(q[-1])
    assert np.linalg.norm(pin.log6(end.actInv(goal3)).vector) <= 1e-6
    assert math.isclose(again.duration, tau + cont3.plan.duration)
    # In the executor: LIN 1 plays, LIN 2 is spliced in, then LIN 3 after LIN 2's handover
    # (not before it: that would skip request 2).
    ex = executor_for(planner)
    ex.submit(Motion(program.plan1.trajectory, '1', 'lin'), 0.0)
    ex.splice(Motion(cont.plan.trajectory, '2', 'lin'), cont.tau_splice, cont.handover, 0.0)
    early = cont.tau_splice + 0.5 * cont.handover
    with pytest.raises(InvalidInputError, match="request '2' takes over only"):
        ex.splice(Motion(cont3.plan.trajectory, '3', 'lin'), early, 0.1, 0.0)
    ex.splice(Motion(cont3.plan.trajectory, '3', 'lin'), tau, cont3.handover, 0.0)
    sps, t = stream(ex, 0.0, again.duration + 4 * DT)
    q = check_stream(sps, robot)
    assert np.linalg.norm(pin.log6(planner.tcp_pose(q[-1]).actInv(goal3)).vector) <= 1e-6
    events = ex.pop_events()
    assert kinds(events) == [('started', '1'), ('finished', '1'), ('started', '2'),
                             ('finished', '2'), ('started', '3'), ('finished', '3')]


def test_the_splice_is_chosen_before_the_sphere(program):
    traj = program.plan1.trajectory
    entry = program.entry
    early = advance.choose_splice(traj, 0.0, entry)
    assert early == pytest.approx(max(entry - advance.SPLICE_BEFORE_SPHERE, 0.0), abs=2e-3)
    assert early in traj.times
    late = advance.choose_splice(traj, entry - 0.05, entry)
    assert entry - 0.05 <= late < entry
    assert advance.choose_splice(traj, entry, entry) is None


# ----------------------------------------------------------------- PTP in the advance run

UR5_PTP_GOAL = UR5_HOME + np.array([0.4, 0.3, -0.3, 0.2, 0.1, 0.2])


def plan_item(planner, item, q):
    """Plan ``item`` on its own from ``q`` (as the server does for a request)."""
    if item.kind == 'ptp':
        return planner.plan_ptp_joints(q, np.asarray(item.target)[None])
    if item.kind == 'ptp_pose':
        return planner.plan_ptp_pose(q, item.target)
    return planner.plan_lin(q, item.target)


def continue_with(planner, q0, item1, item2, fraction, radius=RADIUS):
    """Item 1 running from ``q0``, item 2 queued: the continuation from ``fraction``."""
    plan1 = plan_item(planner, item1, q0)
    plan2 = plan_item(planner, item2, plan1.goal)
    tail = advance.running_tail(planner, item1, plan1, q0)
    traj = plan1.trajectory
    entry = advance.sphere_entry(planner, traj, tail, radius)
    tau = advance.choose_splice(traj, fraction * entry, entry)
    if tau is None:
        return plan1, plan2, tail, tau, None
    cont = advance.plan_continuation(planner, traj, tail, tau, item2, plan2)
    return plan1, plan2, tail, tau, cont


def check_continuation(planner, q0, item1, item2, plan1, plan2, tau, cont, radius=RADIUS):
    """The spliced motion: unchanged before, continuous, within limits, blended, at goal."""
    robot = planner.robot
    traj1 = plan1.trajectory
    spliced = advance.SplicedTrajectory(traj1, tau, cont.plan.trajectory)
    before = np.linspace(0.0, tau, 50, endpoint=False)
    np.testing.assert_array_equal(spliced.sample(before)[0], traj1.sample(before)[0])
    for a, b in zip(traj1.sample(tau)[:2], cont.plan.trajectory.sample(0.0)[:2]):
        np.testing.assert_allclose(a, b, atol=1e-9)
    t = np.append(np.arange(0.0, spliced.duration, 1e-3), spliced.duration)
    assert np.all(np.diff(t) > 0.0)
    q, qd, qdd = spliced.sample(t)
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
    assert np.all(np.abs(qd) <= robot.max_velocity * RTOL)
    assert np.all(np.abs(qdd) <= robot.max_acceleration * RTOL)
    # No jump in qd on the 1 kHz resampling (q and qd continuous).
    assert np.all(np.abs(np.diff(qd, axis=0)) <= 1.01 * robot.max_acceleration * 1e-3 + 1e-9)
    assert np.all(np.abs(np.diff(q, axis=0)) <= robot.max_velocity * 1e-3 * RTOL)
    P = robot.fk_batch(q)[0]
    corner = plan1.tcp_positions[-1]
    w0, w1 = (tau + v for v in cont.info['blend_window'])
    inside = (t >= w0) & (t <= w1)
    assert np.count_nonzero(inside) > 2
    # Never at rest in the blend.
    assert np.linalg.norm(qd[inside], axis=1).min() > 1e-3
    dist = np.linalg.norm(P[inside] - corner, axis=1)
    if 'lin' in (item1.kind, item2.kind):
        assert dist.max() <= cont.radius * RTOL
    else:       # PTP-PTP: a joint-space transition passing within r of the corner
        assert dist.min() <= cont.radius * RTOL
    # A LIN stays on its line outside the sphere.
    for item, plan, part in ((item1, plan1, t < w0), (item2, plan2, t > w1)):
        if item.kind == 'lin':
            a, b = plan.tcp_positions[0], plan.tcp_positions[-1]
            off = np.linalg.norm(np.cross(P[part] - a, b - a), axis=1) / np.linalg.norm(b - a)
            assert off.max() <= 1e-6
    # The goal at rest, exactly; faster than stopping at the corner.
    if item2.kind == 'lin':
        end = planner.tcp_pose(q[-1])
        assert np.linalg.norm(pin.log6(end.actInv(item2.target)).vector) <= 1e-6
    else:
        np.testing.assert_allclose(q[-1], plan2.goal, atol=1e-9)
    assert np.max(np.abs(qd[-1])) == 0.0
    assert spliced.duration < plan1.duration + plan2.duration
    return spliced


def ptp_programs(planner, kinds_, offset, joint_step, radius=None):
    """Items 1 and 2 of ``kinds_`` from UR5 home: goals moved by ``offset`` / ``joint_step``."""
    start = planner.tcp_pose(UR5_HOME)
    q1 = UR5_HOME + joint_step
    if kinds_[0] == 'ptp':
        item1 = SequenceItem('ptp', q1, radius)
        corner = planner.tcp_pose(q1)
    else:
        corner = moved(start, offset)
        item1 = SequenceItem('lin', corner, radius)
    if kinds_[1] == 'ptp':
        base = q1 if kinds_[0] == 'ptp' else UR5_HOME
        item2 = SequenceItem('ptp', base + np.roll(joint_step, 2))
    elif kinds_[1] == 'ptp_pose':
        item2 = SequenceItem('ptp_pose', moved(corner, np.roll(offset, 1)))
    else:
        item2 = SequenceItem('lin', moved(corner, np.roll(offset, 1)))
    return item1, item2


@pytest.mark.parametrize('kinds_', [('ptp', 'ptp'), ('ptp', 'lin'), ('lin', 'ptp'),
                                    ('lin', 'ptp_pose'), ('ptp', 'ptp_pose')])
def test_a_ptp_is_blended_by_the_advance_run(planner, kinds_):
    item1, item2 = ptp_programs(planner, kinds_, np.array([0.15, 0.0, 0.05]),
                                np.array([0.4, 0.3, -0.3, 0.2, 0.1, 0.2]))
    plan1, plan2, tail, tau, cont = continue_with(planner, UR5_HOME, item1, item2, 0.2)
    assert cont.plan is not None, cont.reason
    assert cont.radius == RADIUS and cont.reason == ''
    spliced = check_continuation(planner, UR5_HOME, item1, item2, plan1, plan2, tau, cont)
    assert cont.tail.kind == item2.kind
    assert w_handover_inside(cont)
    if kinds_[0] == 'ptp':
        # The sphere entry of a running PTP: its TCP at r from the goal's, inside after it.
        q_entry = plan1.trajectory.sample(advance.sphere_entry(planner, plan1.trajectory,
                                                               tail, RADIUS))[0]
        d = np.linalg.norm(planner.robot.fk_batch(q_entry[None])[0][0]
                           - plan1.tcp_positions[-1])
        assert RADIUS - 1e-6 <= d <= RADIUS
    assert spliced.duration == pytest.approx(tau + cont.plan.duration)


def w_handover_inside(cont):
    w0, w1 = cont.info['blend_window']
    return w0 < cont.handover < w1


@given(kinds_=st.sampled_from([('ptp', 'ptp'), ('ptp', 'lin'), ('lin', 'ptp')]),
       offset=st.lists(st.floats(-0.15, 0.15), min_size=3, max_size=3),
       step=st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6),
       radius=st.floats(0.005, 0.1), fraction=st.floats(0.0, 0.9))
@hsettings(max_examples=12, deadline=None)
def test_random_ptp_junctions_in_the_advance_run(planner, kinds_, offset, step, radius,
                                                 fraction):
    offset, step = np.array(offset), np.array(step)
    if np.linalg.norm(offset) < 0.05 or np.linalg.norm(step) < 0.2:
        return
    item1, item2 = ptp_programs(planner, kinds_, offset, step, radius)
    try:
        plan1, plan2, tail, tau, cont = continue_with(planner, UR5_HOME, item1, item2,
                                                      fraction, radius)
    except PlanningError:
        return      # a goal out of reach on its own: nothing to blend
    if tau is None:
        return      # no knot before the sphere (a very short first motion)
    if cont.plan is None:
        assert cont.reason.startswith(('not blended', 'exact stop')), cont.reason
        assert cont.radius == 0.0
        return
    assert 0.0 < cont.radius <= radius and cont.requested == radius
    check_continuation(planner, UR5_HOME, item1, item2, plan1, plan2, tau, cont)


def test_a_ptp_continuation_in_the_executor_and_continued_again(planner):
    # LIN 1 running, PTP 2 spliced in, then LIN 3 spliced into the rest of PTP 2 (the
    # running trajectory itself is the first piece of that second blend).
    item1, item2 = ptp_programs(planner, ('lin', 'ptp'), np.array([0.15, 0.0, 0.05]),
                                np.array([0.4, 0.3, -0.3, 0.2, 0.1, 0.2]))
    plan1, plan2, tail, tau, cont = continue_with(planner, UR5_HOME, item1, item2, 0.2)
    assert cont.plan is not None, cont.reason
    spliced = advance.SplicedTrajectory(plan1.trajectory, tau, cont.plan.trajectory)
    tail2 = cont.tail
    assert tail2.joint and tail2.tau_begin > tau
    goal3 = moved(planner.tcp_pose(plan2.goal), (0.0, 0.0, 0.12))
    item3 = SequenceItem('lin', goal3)
    plan3 = planner.plan_lin(plan2.goal, goal3)
    entry = advance.sphere_entry(planner, spliced, tail2, RADIUS)
    tau3 = advance.choose_splice(spliced, tail2.tau_begin + 0.02, entry)
    cont3 = advance.plan_continuation(planner, spliced, tail2, tau3, item3, plan3)
    assert cont3.plan is not None and cont3.radius == RADIUS, cont3.reason
    robot = planner.robot
    ex = executor_for(planner)
    ex.submit(Motion(plan1.trajectory, '1', 'lin'), 0.0)
    ex.splice(Motion(cont.plan.trajectory, '2', 'ptp'), tau, cont.handover, 0.0)
    ex.splice(Motion(cont3.plan.trajectory, '3', 'lin'), tau3, cont3.handover, 0.0)
    whole = tau3 + cont3.plan.duration
    sps, _ = stream(ex, 0.0, whole + 4 * DT)
    q = check_stream(sps, robot)
    assert np.linalg.norm(pin.log6(planner.tcp_pose(q[-1]).actInv(goal3)).vector) <= 1e-6
    assert kinds(ex.pop_events()) == [('started', '1'), ('finished', '1'), ('started', '2'),
                                      ('finished', '2'), ('started', '3'), ('finished', '3')]
    assert whole < plan1.duration + plan2.duration + plan3.duration


def test_a_running_ptp_with_the_splice_inside_its_sphere_is_not_blended(planner):
    item1, item2 = ptp_programs(planner, ('ptp', 'ptp'), np.zeros(3),
                                np.array([0.4, 0.3, -0.3, 0.2, 0.1, 0.2]))
    plan1 = plan_item(planner, item1, UR5_HOME)
    plan2 = plan_item(planner, item2, plan1.goal)
    tail = advance.running_tail(planner, item1, plan1, UR5_HOME)
    traj = plan1.trajectory
    entry = advance.sphere_entry(planner, traj, tail, RADIUS)
    cont = advance.plan_continuation(planner, traj, tail, entry + 0.01, item2, plan2)
    assert cont.plan is None and 'inside the 0.05 m sphere' in cont.reason


def test_a_ptp_taken_over_while_braking_too_hard_is_not_blended(planner):
    # Late in the first PTP it brakes at the limit of joint 1; the transition would need
    # more: not blended (at once, not after re-timings that get ever slower).
    item1, item2 = ptp_programs(planner, ('ptp', 'ptp'), np.zeros(3),
                                np.array([0.463, 0.04, 0.274, 0.029, 0.112, -0.466]))
    plan1, plan2, tail, tau, cont = continue_with(planner, UR5_HOME, item1, item2, 0.8)
    assert cont.plan is None and cont.radius == 0.0
    assert 'too fast where it is taken over' in cont.reason, cont.reason
    # Taken over earlier (while it accelerates) the same junction is blended.
    plan1, plan2, tail, tau, cont = continue_with(planner, UR5_HOME, item1, item2, 0.1)
    assert cont.plan is not None, cont.reason
    check_continuation(planner, UR5_HOME, item1, item2, plan1, plan2, tau, cont)


# ----------------------------------------------------------- multi-item requests

def _segment_distance(P, a, b):
    """Distance of points ``P`` from the line through ``a`` and ``b``."""
    d = (b - a) / np.linalg.norm(b - a)
    rel = P - a
    return np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)


def plan_items(planner, items, q):
    """A request of several items planned on its own (as the server does)."""
    return planner.plan_sequence(q, items)


def check_multi(planner, traj1, tail, tau, cont, items, plan2, radius):
    """A continuation through several queued items: every guarantee of a blend.

    ``traj1``: the running trajectory; ``tail``: its last item; ``items``/``plan2``: the
    queued request and its own plan.
    """
    robot = planner.robot
    plan = cont.plan
    assert np.all(np.diff(plan.times) > 0.0)
    spliced = advance.SplicedTrajectory(traj1, tau, plan.trajectory)
    if spliced.times is not None:       # (a running PTP has no knots of its own)
        assert np.all(np.diff(spliced.times) > 0.0)
    before = np.linspace(0.0, tau, 50, endpoint=False)
    np.testing.assert_array_equal(spliced.sample(before)[0], traj1.sample(before)[0])
    for x, y in zip(traj1.sample(tau)[:2], plan.trajectory.sample(0.0)[:2]):
        np.testing.assert_allclose(x, y, atol=1e-9)
    # 1 kHz from the start and from the splice point on (the continuation's knots: its
    # interpolation between them may exceed a saturated acceleration limit by a fraction
    # of a percent, see doc/blending.md).
    t = np.concatenate([np.arange(0.0, tau, 1e-3),
                        tau + np.arange(0.0, plan.duration, 1e-3), [spliced.duration]])
    t = t[np.concatenate([[True], np.diff(t) > 1e-9])]
    q, qd, qdd = spliced.sample(t)
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
    assert np.all(np.abs(qd) <= robot.max_velocity * RTOL)
    assert np.all(np.abs(qdd) <= robot.max_acceleration * RTOL)
    dt = np.diff(t)[:, None]
    assert np.all(np.abs(np.diff(qd, axis=0)) <= 1.01 * robot.max_acceleration * dt + 1e-9)
    assert np.all(np.abs(np.diff(q, axis=0)) <= robot.max_velocity * dt * RTOL + 1e-12)
    P = robot.fk_batch(q)[0]
    blends = cont.info['blends']
    windows = cont.info['item_windows']
    kinds_ = [tail.kind] + [it.kind for it in items]
    assert len(blends) == len(items) and len(windows) == len(items) + 1
    assert cont.info['blend_radii'] == ', '.join(f'{b["radius"]:.4g}' for b in blends)
    assert blends[0]['radius'] == cont.radius > 0.0
    assert all(b['radius'] <= radius * RTOL for b in blends)
    ends = [np.asarray(b['center']) for b in blends] + [plan.tcp_positions[-1]]
    starts = [tail.motion.start_point] + ends[:-1]
    for k, b in enumerate(blends):
        w0, w1 = (tau + v for v in b['window'])
        inside = (t >= w0) & (t <= w1)
        if b['radius'] == 0.0:      # asked for (radius 0), or an exact stop with why
            assert b['requested'] == 0.0 or b['reason'].startswith('exact stop'), b
            continue
        assert np.count_nonzero(inside) > 2
        # Never at rest in a blend.
        assert np.linalg.norm(qd[inside], axis=1).min() > 1e-3
        dist = np.linalg.norm(P[inside] - b['center'], axis=1)
        if set(kinds_[k:k + 2]) & {'lin', 'circ'}:
            assert dist.max() <= b['radius'] * RTOL
        else:
            assert dist.min() <= b['radius'] * RTOL
    # Each LIN on its line and each CIRC on its circle outside the spheres (the running
    # one after the splice).
    paths = [getattr(m, 'path', None) for m in [tail.motion, *getattr(plan2, 'motions', [])]]
    for k, kind in enumerate(kinds_):
        w0, w1 = (tau + v for v in windows[k])
        part = (t >= w0) & (t <= w1)
        if not np.any(part):
            continue
        if kind == 'lin':
            assert _segment_distance(P[part], starts[k], ends[k]).max() <= 1e-6
        elif kind == 'circ' and k < len(paths):
            c = paths[k]
            local = (P[part] - c.center) @ c.frame
            assert np.abs(np.hypot(local[:, 0], local[:, 1]) - c.radius).max() <= 1e-6
            assert np.abs(local[:, 2]).max() <= 1e-6
    last = items[-1]
    if last.kind in ('lin', 'circ', 'ptp_pose'):
        end = planner.tcp_pose(q[-1])
        goal = last.target[1] if last.kind == 'circ' else last.target
        assert np.linalg.norm(pin.log6(end.actInv(goal)).vector) <= 1e-6
    else:
        np.testing.assert_allclose(q[-1], last.target, atol=1e-9)
    # At rest (a blended run's time-optimal timing ends at path speed 0, to rounding).
    assert np.max(np.abs(qd[-1])) <= 1e-12
    assert spliced.duration < traj1.duration + plan2.duration
    # The request's last item continues it (its own part after its last blend).
    assert cont.tail.kind == last.kind
    assert cont.tail.tau_begin == pytest.approx(tau + windows[-1][0], abs=1e-9)
    return spliced


def lin_corners(planner, q, offsets):
    start = planner.tcp_pose(q)
    return [SequenceItem('lin', moved(start, o)) for o in offsets]


def continue_program(planner, program, offsets, radii):
    """Queue a LIN path through ``offsets`` behind the program's LIN 1 and continue it.

    :param radii: the ``blend_radii`` the path's own plan must report.
    :returns: ``(items, plan2, cont)``: the items, their own plan and the continuation.
    """
    items = lin_corners(planner, program.plan1.goal, offsets)
    plan2 = plan_items(planner, items, program.plan1.goal)
    assert plan2.info['blend_radii'] == radii
    cont = advance.plan_continuation(planner, program.plan1.trajectory, program.tail,
                                     program.tau_splice, items, plan2)
    assert cont.plan is not None, cont.reason
    return items, plan2, cont


def test_a_lin_path_queued_behind_a_lin_blends_at_its_first_junction(program, planner):
    # LIN 1 running; a LIN path of three corners queued: one continuation through them,
    # blended at the running goal and at the path's own corners, then a LIN continues it
    # at its last junction.
    items, plan2, cont = continue_program(
        planner, program, [(0.0, 0.15, 0.0), (0.0, 0.15, -0.1), (-0.2, 0.15, -0.1)],
        '0.05, 0.05')
    traj = program.plan1.trajectory
    assert cont.info['blend_radii'] == '0.05, 0.05, 0.05' and cont.reason == ''
    spliced = check_multi(planner, traj, program.tail, program.tau_splice, cont, items,
                          plan2, RADIUS)
    # 0.12 m: half of it is more than RADIUS (at 0.1 m the radius would be exactly half
    # the path, and the last bit of the IK start's FK decided whether it is reduced).
    goal4 = moved(items[-1].target, (0.0, 0.0, 0.12))
    item4 = SequenceItem('lin', goal4)
    plan4 = planner.plan_lin(cont.plan.goal, goal4)
    entry = advance.sphere_entry(planner, spliced, cont.tail, RADIUS)
    tau4 = advance.choose_splice(spliced, cont.tail.tau_begin, entry)
    assert tau4 is not None and tau4 >= cont.tail.tau_begin
    cont4 = advance.plan_continuation(planner, spliced, cont.tail, tau4, item4, plan4)
    assert cont4.plan is not None and cont4.radius == RADIUS, cont4.reason
    check_multi(planner, spliced, cont.tail, tau4, cont4, [item4], plan4, RADIUS)


def test_a_lin_queued_behind_a_running_lin_path_blends_at_its_last_goal(planner):
    items = lin_corners(planner, UR5_HOME, [(0.15, 0.0, 0.0), (0.15, 0.15, 0.0),
                                            (0.15, 0.15, -0.2)])
    plan1 = plan_items(planner, items, UR5_HOME)
    tail = advance.running_tail(planner, items, plan1, UR5_HOME, request_id='1')
    assert tail.kind == 'lin' and tail.request_id == '1'
    assert tail.tau_begin == plan1.info['item_windows'][-1][0] > 0.0
    np.testing.assert_allclose(tail.motion.end_point, items[-1].target.translation, atol=1e-9)
    # The running path's last item only: not its first (the splice lies in the last).
    traj = plan1.trajectory
    entry = advance.sphere_entry(planner, traj, tail, RADIUS)
    assert advance.sphere_entry(planner, traj, tail, RADIUS) > tail.tau_begin
    tau = advance.choose_splice(traj, tail.tau_begin, entry)
    assert tail.tau_begin <= tau < entry
    with pytest.raises(InvalidInputError, match="before the running motion's own part"):
        advance.plan_continuation(planner, traj, tail, 0.5 * tail.tau_begin,
                                  SequenceItem('lin', moved(items[-1].target, (0.1, 0, 0))),
                                  planner.plan_lin(plan1.goal,
                                                   moved(items[-1].target, (0.1, 0, 0))))
    queued = lin_corners(planner, plan1.goal, [(-0.1, 0.0, 0.0), (-0.1, -0.1, 0.0)])
    plan2 = plan_items(planner, queued, plan1.goal)
    cont = advance.plan_continuation(planner, traj, tail, tau, queued, plan2)
    assert cont.plan is not None, cont.reason
    check_multi(planner, traj, tail, tau, cont, queued, plan2, RADIUS)
    # A running multi-item plan without its items' geometry cannot be continued.
    with pytest.raises(InvalidInputError, match='need their plan from plan_sequence'):
        advance.running_tail(planner, items, planner.plan_lin(UR5_HOME, items[0].target),
                             UR5_HOME)


def test_a_multi_point_ptp_queued_behind_a_ptp(planner):
    item1 = SequenceItem('ptp', UR5_PTP_GOAL)
    plan1 = plan_item(planner, item1, UR5_HOME)
    tail = advance.running_tail(planner, item1, plan1, UR5_HOME)
    steps = [np.array([-0.3, 0.2, 0.2, -0.1, 0.3, 0.0]),
             np.array([-0.2, -0.3, 0.1, 0.2, -0.1, 0.3])]
    points = [UR5_PTP_GOAL + steps[0], UR5_PTP_GOAL + steps[0] + steps[1]]
    items = [SequenceItem('ptp', p) for p in points]
    plan2 = plan_items(planner, items, plan1.goal)
    traj = plan1.trajectory
    entry = advance.sphere_entry(planner, traj, tail, RADIUS)
    tau = advance.choose_splice(traj, 0.2 * entry, entry)
    cont = advance.plan_continuation(planner, traj, tail, tau, items, plan2)
    assert cont.plan is not None, cont.reason
    assert [b['radius'] for b in cont.info['blends']] == [RADIUS, RADIUS]
    check_multi(planner, traj, tail, tau, cont, items, plan2, RADIUS)
    assert cont.tail.joint


def test_an_exact_stop_inside_the_queued_path_is_kept(program, planner):
    # The queued path turns back at its first corner: that junction stops (as in its own
    # plan), the rest after the stop is its own plan, and the status says which junction.
    items, plan2, cont = continue_program(
        planner, program, [(0.0, 0.15, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -0.1)], '0, 0.05')
    traj = program.plan1.trajectory
    assert cont.info['blend_radii'] == '0.05, 0, 0.05'
    assert cont.info['blend_reasons'].startswith('junction 2 (junction 1 of the request): '
                                                 'exact stop: item 1 turns back')
    spliced = check_multi(planner, traj, program.tail, program.tau_splice, cont, items,
                          plan2, RADIUS)
    # At rest at the stop, exactly at the corner.
    t_stop = program.tau_splice + cont.info['blends'][1]['window'][0]
    q, qd = spliced.sample(t_stop)[:2]
    assert np.max(np.abs(qd)) <= 1e-9
    np.testing.assert_allclose(planner.tcp_pose(q).translation,
                               items[0].target.translation, atol=1e-6)
    # At rest there until the next sampling period; from there on the request's own plan
    # from its stop on.
    t_begin = program.tau_splice + cont.info['item_windows'][2][0]
    rate = planner.settings.sampling_rate
    assert 0.0 <= t_begin - t_stop < 1.0 / rate
    assert (t_begin - program.tau_splice) * rate == pytest.approx(
        round((t_begin - program.tau_splice) * rate), abs=1e-6)
    held = spliced.sample(np.linspace(t_stop, t_begin, 5))
    np.testing.assert_allclose(held[0], np.repeat(q[None], 5, axis=0), atol=1e-12)
    assert np.max(np.abs(held[1])) <= 1e-9
    t_own = plan2.info['item_windows'][0][1]
    tt = np.linspace(0.0, plan2.duration - t_own, 20)
    for mine, theirs in zip(spliced.sample(t_begin + tt), plan2.trajectory.sample(t_own + tt)):
        np.testing.assert_allclose(mine, theirs, atol=1e-9)


def test_a_blended_motion_names_the_profile_it_does_not_use(program):
    robot = program.planner.robot
    jerk = Planner(robot, PlannerSettings.from_flat({'blend_radius': RADIUS,
                                                     'cartesian.profile': 'sine'}))
    cont = advance.plan_continuation(jerk, program.plan1.trajectory, program.tail,
                                     program.tau_splice, program.item2, program.plan2)
    assert cont.plan is not None, cont.reason
    note = cont.plan.info['blend_timing']
    assert 'not with cartesian.profile sine' in note and 'ptp.profile' not in note
    seq = jerk.plan_sequence(UR5_HOME, [program.item1, program.item2])
    assert 'cartesian.profile sine' in seq.info['blend_timing']
    # The configured trapezoid is the shape the timing has: nothing to say.
    assert 'blend_timing' not in program.cont.plan.info
    stop = Planner(robot, PlannerSettings.from_flat({'blend_radius': 0.0,
                                                     'cartesian.profile': 'sine'}))
    assert 'blend_timing' not in stop.plan_sequence(UR5_HOME, [program.item1,
                                                               program.item2]).info


@given(run_kinds=st.lists(st.sampled_from(['ptp', 'lin']), min_size=1, max_size=2),
       queued_kinds=st.lists(st.sampled_from(['ptp', 'lin']), min_size=2, max_size=3),
       data=st.data(), radius=st.floats(0.01, 0.08), fraction=st.floats(0.0, 0.9))
@hsettings(max_examples=20, deadline=None)
def test_random_multi_item_chains_in_the_advance_run(planner, run_kinds, queued_kinds, data,
                                                     radius, fraction):
    step = st.lists(st.floats(-0.4, 0.4), min_size=6, max_size=6)
    off = st.lists(st.floats(-0.12, 0.12), min_size=3, max_size=3)

    def chain(q, kinds_):
        items = []
        for kind in kinds_:
            if kind == 'ptp':
                s = np.array(data.draw(step))
                if np.linalg.norm(s) < 0.2:
                    s = s + 0.2
                items.append(SequenceItem('ptp', q + s, radius))
            else:
                o = np.array(data.draw(off))
                if np.linalg.norm(o) < 0.05:
                    o = o + 0.05
                items.append(SequenceItem('lin', moved(planner.tcp_pose(q), o), radius))
            q = planner.plan_sequence(q, items[-1:]).goal
        return items

    s = PlannerSettings.from_flat({'blend_radius': radius})
    local = Planner(planner.robot, s)
    try:
        run = chain(UR5_HOME, run_kinds)
        plan1 = local.plan_sequence(UR5_HOME, run)
        queued = chain(plan1.goal, queued_kinds)
        plan2 = local.plan_sequence(plan1.goal, queued)
    except PlanningError:
        event('an item out of reach')
        return      # an item out of reach on its own: nothing to blend
    run_item = run if len(run) > 1 else run[0]
    tail = advance.running_tail(local, run_item, plan1 if len(run) > 1 else
                                plan1.motions[0].plan, UR5_HOME)
    traj = plan1.trajectory if len(run) > 1 else plan1.motions[0].plan.trajectory
    entry = advance.sphere_entry(local, traj, tail, radius)
    tau = advance.choose_splice(traj, tail.tau_begin + fraction * (entry - tail.tau_begin),
                                entry)
    if tau is None:
        event('no splice point')
        return
    cont = advance.plan_continuation(local, traj, tail, tau, queued, plan2)
    event('blended' if cont.plan is not None else 'not blended')
    if cont.plan is None:
        assert cont.reason.startswith(('not blended', 'exact stop')), cont.reason
        assert cont.radius == 0.0
        return
    check_multi(local, traj, tail, tau, cont, queued, plan2, radius)


def _chain(home, pose, spec):
    """Items as the blending tests' random chains make them, from their draws.

    :param spec: ``(kind, offset from home, yaw, radius, bend of a CIRC)`` per item.
    """
    items = []
    for kind, offset, yaw, radius, bend in spec:
        goal = pin.SE3(home.rotation @ pin.utils.rpyToMatrix(0.0, 0.0, yaw),
                       home.translation + np.asarray(offset))
        if kind == 'circ':
            chord = goal.translation - pose.translation
            side = np.cross(chord, [0.0, 0.0, 1.0])
            via = (0.5 * (pose.translation + goal.translation)
                   + bend * np.linalg.norm(chord) * side / np.linalg.norm(side))
            items.append(SequenceItem('circ', (via, goal), radius))
        else:
            items.append(SequenceItem(kind, goal, radius))
        pose = goal
    return items


def test_the_rest_after_an_exact_stop_is_played_at_its_own_checked_samples(planner):
    # A case the random chains found (UR5): a LIN and a PTP to a pose running, a CIRC, an
    # exact stop and a CIRC queued. After the stop the continuation plays the queued
    # request's own plan, whose LIN/CIRC parts are given at its sampling rate (cubic
    # between those samples, which may exceed a saturated acceleration limit by a few
    # percent): the rest starts on the continuation's grid, so that every sample of the
    # continuation there is one of the rest's own checked samples.
    local = planner_for(planner.robot)
    q0 = start_of(local.robot)
    home = local.tcp_pose(q0)
    run = _resolve_ptp(local, q0, _chain(home, home, [
        ('lin', [-0.044193040360228114, 0.10873816543381956, 0.06285531359547528], -0.4,
         0.0, None),
        ('ptp_pose', [0.11750241399936912, 0.08264119803651385, 1e-09], 0.0, 0.05, None)]))
    plan1 = local.plan_sequence(q0, run)
    pose = local.tcp_pose(plan1.goal)
    queued = _resolve_ptp(local, plan1.goal, _chain(pose, pose, [
        ('circ', [-0.10783281406732288, -0.05781274783781694, 0.0], -0.056177052363150404,
         0.0, -0.3),
        ('circ', [0.0, 0.1086814645535431, 0.1157017904098307], 0.16485500372734618,
         0.05193221627014502, 0.3)]))
    assert [it.kind for it in queued] == ['circ', 'circ'] and queued[0].blend_radius == 0.0
    plan2 = local.plan_sequence(plan1.goal, queued)
    tail, traj = advance.running_tail(local, run, plan1, q0), plan1.trajectory
    entry = advance.sphere_entry(local, traj, tail, 0.05)
    tau = advance.choose_splice(traj, tail.tau_begin + 0.6 * (entry - tail.tau_begin), entry)
    cont = advance.plan_continuation(local, traj, tail, tau, queued, plan2)
    assert cont.plan is not None, cont.reason
    plan = cont.plan
    rate = local.settings.sampling_rate
    stop, begin = cont.info['item_windows'][1][1], cont.info['item_windows'][2][0]
    assert begin == pytest.approx(math.ceil(stop * rate - 1e-6) / rate, abs=1e-12)
    assert begin - stop < 1.0 / rate
    # At rest from the stop until the rest begins.
    held = (plan.times >= stop) & (plan.times <= begin)
    assert np.max(np.abs(plan.velocities[held])) <= 1e-12
    # Every sample after the stop is one of the queued plan's own samples of its last item.
    own = plan2.trajectory.parts[-1]
    after = plan.times >= begin
    k = np.round((plan.times[after] - begin) * rate).astype(int)
    np.testing.assert_allclose((plan.times[after] - begin), own.times[k], atol=1e-9)
    for mine, theirs in zip((plan.positions, plan.velocities, plan.accelerations),
                            (own.positions, own.velocities, own.accelerations)):
        np.testing.assert_allclose(mine[after], theirs[k], atol=1e-9)
    # The whole continuation, at its samples and 1 kHz over its blended part (exact at any
    # time), within the limits; the splice continues the running motion.
    robot = local.robot
    for x, y in zip(traj.sample(tau)[:2], plan.trajectory.sample(0.0)[:2]):
        np.testing.assert_allclose(x, y, atol=1e-9)
    assert np.all(np.abs(plan.velocities) <= robot.max_velocity * RTOL)
    assert np.all(np.abs(plan.accelerations) <= robot.max_acceleration * RTOL)
    t = np.arange(0.0, stop, 1e-3)
    qd = plan.trajectory.sample(t)[1]
    assert np.all(np.abs(np.diff(qd, axis=0)) <= 1.01 * robot.max_acceleration * 1e-3 + 1e-9)
    np.testing.assert_allclose(plan.positions[-1], plan2.positions[-1], atol=1e-9)
