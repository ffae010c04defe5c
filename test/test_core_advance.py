"""Advance run: a queued LIN/CIRC blended into the running motion, without ROS."""

import math

from hypothesis import given, settings as hsettings, strategies as st
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner.core import advance
from cp_ptp_planner.core.errors import InvalidInputError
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
    with pytest.raises(InvalidInputError, match='only LIN and CIRC'):
        advance.plan_continuation(planner, traj, program.tail, program.tau_splice,
                                  SequenceItem('ptp', program.plan2.goal), program.plan2)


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
