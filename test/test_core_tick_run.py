"""The producer's batch (``MotionExecutor.tick_run``) equals tick after tick, bit for bit."""

import contextlib
import dataclasses
from unittest import mock

from hypothesis import given, settings, strategies as st
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner.core.advance import TimeShifted
from cp_ptp_planner.core.executor import first_outside_limits, Motion, MotionExecutor, \
    within_limits
from cp_ptp_planner.core.kinematics import RobotModel
from cp_ptp_planner.core.planner import Planner
from cp_ptp_planner.core.ptp import plan_ptp, plan_ptp_sequence
from cp_ptp_planner.core.sequence import ChainedTrajectory
from cp_ptp_planner.core.settings import PlannerSettings
from cp_ptp_planner.core.trajectory import QuinticSampling, SampledJointTrajectory

PERIOD = 1e-3
VMAX = np.array([1.0, 1.5, 2.0])
AMAX = np.array([3.0, 4.0, 5.0])
JMAX = np.array([30.0, 40.0, 50.0])
LOWER = np.full(3, -4.0)
UPPER = np.full(3, 4.0)


def _state(ex):
    return (ex._time, ex._play, tuple(ex._queue), tuple(ex._events), ex._final, ex._held,
            ex._override, ex._q.tobytes())


def _same_state(a, b):
    sa, sb = _state(a), _state(b)
    assert sa[0] == sb[0]
    assert sa[1] is sb[1]
    assert all(x is y for x, y in zip(sa[2], sb[2])) and len(sa[2]) == len(sb[2])
    assert sa[3] == sb[3]
    assert sa[4] is sb[4] or (sa[4][1] == sb[4][1]
                              and np.array_equal(sa[4][0], sb[4][0]))
    assert sa[5:] == sb[5:]


def _compare(ex, k, count, period=PERIOD):
    """Tick ``count`` grid points from ``k`` both ways; return whether the batch was taken."""
    times = [j * period for j in range(k, k + count)]
    one = ex.snapshot()
    ticks, events = [], []
    for t in times:
        ticks.append(one.tick(t))
        events.append(one.pop_events())
    time, play, events_before = ex._time, ex._play, list(ex._events)
    run = ex.tick_run(times)
    if run is None:
        # Nothing changed: the caller ticks one time after the other.
        assert ex._time == time and ex._play is play and ex._events == events_before
        ex.restore(one)
        return False
    setpoints, rid = run
    assert setpoints.shape == (count, 3, ex.n_joints)
    for sp, ev, row in zip(ticks, events, setpoints):
        assert ev == [] and sp.active and sp.request_id == rid
        for a, b in zip((sp.q, sp.qd, sp.qdd), row):
            assert a.tobytes() == b.tobytes()      # bit for bit, -0.0 included
    assert ex.pop_events() == one.pop_events() == []
    _same_state(ex, one)
    return True


def _ptp(start, goal, profile, sync, vscale=1.0, via=False):
    jerk = JMAX if profile == 'jerk' else None
    if via:
        # A PTP sequence through the middle (the planner's kind of PTP trajectory).
        return plan_ptp_sequence([start, 0.5 * (start + goal) + 0.2, goal], VMAX, AMAX,
                                 profile=profile, sync=sync, velocity_scaling=vscale,
                                 max_jerk=jerk)
    return plan_ptp(start, goal, VMAX, AMAX, profile=profile, sync=sync,
                    velocity_scaling=vscale, max_jerk=jerk)


def _play(ex, ops, k_end, period=PERIOD):
    """Tick ``ex`` on the grid up to ``k_end``, doing ``ops`` ((k, what, value)) on the way."""
    ops = sorted(ops)
    for k in range(k_end):
        while ops and ops[0][0] <= k:
            _, what, value = ops.pop(0)
            t = k * period
            if what == 'override':
                ex.set_override(value, t)
            elif what == 'hold':
                ex.hold(t)
            elif what == 'resume':
                ex.resume(t)
            elif what == 'stop':
                ex.stop(t)
        ex.tick(k * period)
        ex.pop_events()


goals = st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3).map(np.array)
ops = st.lists(st.tuples(st.floats(0.0, 1.0),
                         st.sampled_from(['override', 'hold', 'resume', 'stop']),
                         st.sampled_from([0.0, 0.3, 0.7, 1.0])), max_size=3)


@settings(max_examples=100, deadline=None)
@given(goals, goals, st.sampled_from(['trapezoid', 'sine', 'jerk']),
       st.sampled_from(['async', 'sync', 'full']), st.booleans(), st.booleans(), ops,
       st.one_of(st.just(1.0), st.floats(0.0, 1.2)), st.integers(-4, 2), st.integers(1, 6),
       st.booleans())
def test_a_batch_of_ptp_ticks_equals_the_ticks_one_by_one(g1, g2, profile, sync, via,
                                                          queued, changes, where, near,
                                                          count, pending):
    # ``where``: the batch's place in the motions (1: the first one's end), ``near``
    # grid points from there.
    start = np.zeros(3)
    ex = MotionExecutor(start, VMAX, AMAX, lower=LOWER, upper=UPPER)
    first = _ptp(start, g1, profile, sync, via=via)
    ex.submit(Motion(first, '1', 'ptp'), 0.0)
    if queued:
        ex.submit(Motion(_ptp(g1, g2, profile, sync, 0.5), '2', 'ptp'), 0.0)
    k = max(int(where * first.duration / PERIOD) + near, 0)
    _play(ex, [(int(f * k), what, value) for f, what, value in changes], k)
    if not pending:
        ex.pop_events()
    _compare(ex, k, count)


def test_the_batch_is_taken_while_cruising_and_refused_at_every_change():
    start = np.zeros(3)
    ex = MotionExecutor(start, VMAX, AMAX, lower=LOWER, upper=UPPER)
    first = _ptp(start, np.array([1.0, -0.5, 0.8]), 'trapezoid', 'sync')
    ex.submit(Motion(first, '1', 'ptp'), 0.0)
    ex.submit(Motion(_ptp(first.goal, start, 'trapezoid', 'sync'), '2', 'ptp'), 0.0)
    # The 'started' event waits: the first ticks go one by one.
    assert not _compare(ex, 0, 4)
    ex.pop_events()
    assert _compare(ex, 4, 4)
    k_end = int(np.ceil(first.duration / PERIOD))
    _play(ex, [], k_end - 2)
    assert not _compare(ex, k_end - 2, 4), 'the end of the motion falls in the batch'
    _play(ex, [], k_end + 10)
    assert _compare(ex, k_end + 10, 4)
    ex.set_override(0.5, (k_end + 14) * PERIOD)
    assert not _compare(ex, k_end + 14, 4), 'an override ramp'
    _play(ex, [], k_end + 600)
    assert ex._play.mode == 'run' and ex._play.rate == 0.5
    assert _compare(ex, k_end + 600, 4), 'at the override, after its ramp'
    ex.hold((k_end + 604) * PERIOD)
    assert not _compare(ex, k_end + 604, 4)


def test_a_batch_stops_before_a_request_blended_into_the_motion():
    start = np.zeros(3)
    ex = MotionExecutor(start, VMAX, AMAX, lower=LOWER, upper=UPPER)
    ptp = _ptp(start, np.array([1.2, 0.6, -0.9]), 'sine', 'sync')
    ex.submit(Motion(ptp, '1', 'ptp'), 0.0)
    ex.tick(0.0)
    ex.pop_events()
    # The same trajectory's rest as the "re-planned" one: request 2 takes over at 0.6 s.
    tau_splice = 0.4
    ex.splice(Motion(TimeShifted(ptp, tau_splice), '2', 'ptp'), tau_splice, 0.2, 0.001)
    play = ex._play
    t_h = play.time_at(play.motion.handovers[0][0])
    assert t_h == pytest.approx(0.6)
    k_h = int(np.ceil(t_h / PERIOD - 1e-9))
    while k_h * PERIOD < t_h:
        k_h += 1            # the first tick at or after the hand-over
    firsts = range(k_h - 7, k_h + 5, 3)
    taken = [_compare(ex, k, 3) for k in firsts]
    assert taken == [not k <= k_h <= k + 2 for k in firsts]
    assert taken.count(False) == 1
    assert ex.current_request_id == '2'


@pytest.fixture(scope='module', params=[250, 1000])
def ur5_lin(request):
    """A UR5 LIN planned at 250 Hz or 1 kHz, and the rate.

    At 250 Hz the IK is solved at every sample (cubic Hermite between them); at 1 kHz at
    250 Hz, quintic between (an InterpolatedJointPath).
    """
    robot = RobotModel.load('ur5')
    planner = Planner(robot, dataclasses.replace(PlannerSettings(),
                                                 sampling_rate=request.param))
    q0 = np.asarray(robot.home, dtype=float)
    tcp = robot.fk(q0)
    goal = pin.SE3(tcp.rotation, tcp.translation + np.array([0.0, 0.1, 0.1]))
    plan = planner.plan_lin(q0, goal)
    quintic = isinstance(plan.trajectory, QuinticSampling)
    assert quintic == (request.param == 1000)
    assert isinstance(plan.trajectory, SampledJointTrajectory)
    return robot, plan, request.param


@contextlib.contextmanager
def _count_sample_each(trajectory):
    """Count the calls of the trajectory's ``sample_each`` (a list of batch sizes)."""
    calls = []
    own = type(trajectory).sample_each

    def spy(self, times):
        calls.append(len(times))
        return own(self, times)

    with mock.patch.object(type(trajectory), 'sample_each', spy):
        yield calls


def _lin_executor(robot, plan, override):
    ex = MotionExecutor(plan.positions[0], robot.max_velocity, robot.max_acceleration,
                        lower=robot.lower, upper=robot.upper, override=override)
    ex.submit(Motion.from_plan(plan, '1', 'lin'), 0.0)
    return ex


@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 1.1), st.integers(2, 6), st.sampled_from([1.0, 0.6]))
def test_a_batch_of_lin_ticks_equals_the_ticks_one_by_one(ur5_lin, where, count, override):
    # ``where``: the batch's place in the motion (1: its end), on the plan's own grid.
    robot, plan, rate = ur5_lin
    period = 1.0 / rate
    ex = _lin_executor(robot, plan, override)
    k = int(where * plan.duration / override / period)
    _play(ex, [], k, period)
    with _count_sample_each(plan.trajectory) as calls:
        taken = _compare(ex, k, count, period)
    assert calls == ([count] if taken else [])


@pytest.mark.parametrize('override', [1.0, 0.6])
def test_a_lin_batch_while_cruising_is_one_sample_each_call(ur5_lin, override):
    robot, plan, rate = ur5_lin
    period = 1.0 / rate
    ex = _lin_executor(robot, plan, override)
    k = int(0.4 * plan.duration / override / period)
    _play(ex, [], k, period)
    with _count_sample_each(plan.trajectory) as calls:
        assert _compare(ex, k, 5, period)
        assert _compare(ex, k + 5, 1, period)
    assert calls == [5, 1]


def test_the_wrappers_sample_each_time_at_once_as_one_by_one(ur5_lin):
    """A LIN shifted in time (an advance's rest) and chained with a PTP (a sequence)."""
    robot, plan, rate = ur5_lin
    lin = plan.trajectory
    ptp = plan_ptp(plan.goal, plan.positions[0], robot.max_velocity,
                   robot.max_acceleration)
    shifted = TimeShifted(lin, 0.3 * lin.duration)
    chain = ChainedTrajectory([lin, ptp])
    grid = [0.2 * lin.duration + j / rate for j in range(6)]
    cases = [(shifted, grid), (shifted, [shifted.duration - 2e-3, shifted.duration, 1e3]),
             (chain, grid), (chain, [lin.duration + 0.1 + j / rate for j in range(4)]),
             (chain, [-1.0, 0.0, 1 / rate])]
    for trajectory, times in cases:
        block = trajectory.sample_each(times)
        assert block.shape == (3, len(times), robot.n_joints)
        for j, t in enumerate(times):
            for a, b in zip(trajectory.sample(float(t)), block[:, j]):
                assert np.asarray(a).tobytes() == b.tobytes()
    across = [lin.duration - 1 / rate, lin.duration + 1 / rate]
    assert chain.sample_each(across) is None, 'a batch across two parts: one by one'


@given(st.integers(1, 5), st.integers(-1, 4), st.integers(0, 2),
       st.sampled_from([np.nan, np.inf, 10.0]))
def test_first_outside_limits_finds_the_first_setpoint_within_limits_refuses(
        rows, bad, field, value):
    rng = np.random.default_rng(rows)
    setpoints = np.ascontiguousarray(rng.uniform(-0.9, 0.9, (rows, 3, 3)))
    if 0 <= bad < rows:
        setpoints[bad, field, 1] = value
        if field == 2 and value == 10.0:
            bad = -1            # a large acceleration is no reason to refuse
    expected = bad if 0 <= bad < rows else -1
    ones = np.ones(3)
    assert first_outside_limits(setpoints, -ones, ones, ones) == expected
    assert [within_limits(*row, -ones, ones, ones) for row in setpoints] == \
        [j != expected for j in range(rows)]
    assert first_outside_limits(setpoints, -ones[:2], ones[:2], ones[:2]) == 0


@given(st.booleans(), st.sampled_from(['trapezoid', 'sine', 'jerk']),
       st.sampled_from(['async', 'sync', 'full']),
       st.lists(st.floats(-0.5, 3.5), min_size=1, max_size=6))
def test_a_ptp_samples_each_time_at_once_as_one_by_one(via, profile, sync, times):
    trajectory = _ptp(np.zeros(3), np.array([1.0, -0.7, 0.4]), profile, sync, via=via)
    times = sorted(times)
    block = trajectory.sample_each(times)
    if block is None:
        # A sequence asked across its segments: sampled one by one by the executor.
        starts = trajectory.segment_start_times
        assert np.searchsorted(starts, times[0], 'right') != \
            np.searchsorted(starts, times[-1], 'right')
        return
    assert block.shape == (3, len(times), 3)
    for j, t in enumerate(times):
        for a, b in zip(trajectory.sample(float(t)), block[:, j]):
            assert np.asarray(a).tobytes() == b.tobytes()
