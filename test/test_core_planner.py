"""The planning facade: every motion type planned, checked and reported; bad input refused."""

from dataclasses import replace

from hypothesis import given, settings as hsettings, strategies as st
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner.core.errors import (
    DegenerateGeometryError, InfeasibleTimingError, InvalidInputError, JointLimitError,
    PlanningError, SingularityError, UnreachableError)
from cp_ptp_planner.core.kinematics import IKOptions
from cp_ptp_planner.core.planner import (
    cartesian_limits, ik_options, load_robot, MAX_DURATION, Planner, sample_times)
from cp_ptp_planner.core.ptp import plan_ptp
from cp_ptp_planner.core.settings import IkSettings, PlannerSettings
from cp_ptp_planner.core.trajectory import SampledJointTrajectory

RTOL = 1 + 1e-6


@pytest.fixture(scope='module')
def ur5():
    return load_robot(PlannerSettings())


@pytest.fixture
def planner(ur5):
    return Planner(ur5, PlannerSettings())


def with_settings(planner, **flat):
    planner.settings = planner.settings.with_changes(flat)
    return planner


def assert_within_limits(plan, robot):
    assert np.all(np.isfinite(plan.positions))
    assert np.all(plan.positions >= robot.lower - 1e-9)
    assert np.all(plan.positions <= robot.upper + 1e-9)
    assert np.all(np.abs(plan.velocities) <= robot.max_velocity * RTOL)
    assert np.all(np.abs(plan.accelerations) <= robot.max_acceleration * RTOL)
    dt = np.diff(plan.times)
    if dt.size:
        assert np.all(np.abs(np.diff(plan.positions, axis=0))
                      <= dt[:, None] * robot.max_velocity * RTOL + 1e-12)


def assert_sampled_at_rate(plan, rate):
    t = plan.times
    assert t[0] == 0.0 and t[-1] == pytest.approx(plan.duration, abs=1e-12)
    if t.size > 2:
        np.testing.assert_allclose(np.diff(t)[:-1], 1.0 / rate, rtol=1e-9)
        assert 0 < t[-1] - t[-2] <= 1.0 / rate + 1e-12
    q, qd, qdd = plan.sample(t)
    np.testing.assert_allclose(q, plan.positions, atol=1e-12)


# ----------------------------------------------------------------- helpers


def test_sample_times_cover_the_duration_at_the_rate():
    np.testing.assert_allclose(sample_times(0.01, 250), [0, 0.004, 0.008, 0.01])
    np.testing.assert_allclose(sample_times(0.008, 250), [0, 0.004, 0.008])
    assert sample_times(0.0, 250).tolist() == [0.0]
    assert sample_times(1.0, 500).size == 501


def test_ik_options_and_cartesian_limits_carry_every_setting():
    s = PlannerSettings().with_changes({'ik.max_iterations': 7, 'ik.max_restarts': 2,
                                        'ik.max_step': 0.5, 'cartesian.max_velocity': 0.1})
    opts = ik_options(s)
    assert isinstance(opts, IKOptions)
    assert (opts.max_iterations, opts.max_restarts, opts.max_step) == (7, 2, 0.5)
    # Every ik.* setting is an IKOptions field with the same default, except `solutions`:
    # the node compares 4 IK solutions so that a PTP to a pose stays on the nearest branch.
    default = IKOptions()
    for name in IkSettings.__dataclass_fields__:
        expected = 4 if name == 'solutions' else getattr(default, name)
        assert getattr(ik_options(PlannerSettings()), name) == expected, name
    changed = PlannerSettings().with_changes({'ik.error_damping': 0.5,
                                              'ik.stall_iterations': 9, 'ik.solutions': 2})
    opts = ik_options(changed)
    assert (opts.error_damping, opts.stall_iterations, opts.solutions) == (0.5, 9, 2)
    assert cartesian_limits(s).max_velocity == 0.1


def test_load_robot_applies_the_overrides():
    robot = load_robot(PlannerSettings())
    assert robot.joint_names[0] == 'shoulder_pan_joint' and len(robot.joint_names) == 6
    home = (0.1, -1.0, 1.0, -1.0, -1.0, 0.2)
    robot = load_robot(PlannerSettings(home_position=home,
                                       joint_max_acceleration=(1, 2, 3, 4, 5, 6)))
    np.testing.assert_allclose(robot.home, home)
    np.testing.assert_allclose(robot.max_acceleration, [1, 2, 3, 4, 5, 6])
    # Per-joint lists follow joint_names when it is given (here reversed).
    names = tuple(reversed(robot.joint_names))
    robot2 = load_robot(PlannerSettings(joint_names=names, home_position=tuple(reversed(home))))
    np.testing.assert_allclose(robot2.home, home)
    panda = load_robot(PlannerSettings(robot='panda'))
    assert len(panda.joint_names) == 7


def test_load_robot_refuses_values_that_do_not_fit():
    with pytest.raises(InvalidInputError, match='home_position has 3 values but the robot '
                                                'has 6'):
        load_robot(PlannerSettings(home_position=(0.0, 0.0, 0.0)))
    with pytest.raises(InvalidInputError, match=r'elbow_joint is outside its limits'):
        load_robot(PlannerSettings(home_position=(0.0, 0.0, 4.0, 0.0, 0.0, 0.0)))


def test_planner_refuses_settings_that_do_not_fit_the_robot(planner):
    with pytest.raises(InvalidInputError, match='home_position has 2 values'):
        planner.settings = PlannerSettings(home_position=(0.0, 0.0))
    assert planner.settings == PlannerSettings()


# ----------------------------------------------------------------- PTP


def test_ptp_through_points_stops_at_each_and_ends_exactly(planner, ur5):
    q0 = ur5.home
    pts = np.array([q0 + 0.3, q0 - 0.2, q0 + [0.5, 0, 0, 0, 0, -0.4]])
    plan = planner.plan_ptp_joints(q0, pts)
    assert plan.kind == 'ptp'
    assert_within_limits(plan, ur5)
    assert_sampled_at_rate(plan, 250)
    np.testing.assert_array_equal(plan.positions[-1], pts[-1])
    np.testing.assert_array_equal(plan.positions[0], q0)
    # Each segment is the time-optimal synchronised PTP; the robot is at rest at each point.
    t, previous = 0.0, q0
    for p in pts:
        seg = plan_ptp(previous, p, ur5.max_velocity, ur5.max_acceleration, 'trapezoid',
                       'sync')
        t += seg.duration
        q, qd, _ = plan.sample(t)
        np.testing.assert_allclose(q, p, atol=1e-12)
        np.testing.assert_allclose(qd, 0.0, atol=1e-12)
        previous = p
    assert plan.duration == pytest.approx(t)
    assert plan.info['motion_type'] == 'ptp' and plan.info['points'] == 3
    assert plan.info['duration'] == pytest.approx(plan.duration)
    assert plan.peak_acceleration_fraction == pytest.approx(1.0)
    assert 0 < plan.peak_velocity_fraction <= 1.0
    assert plan.slowdown_factor == 1.0
    assert plan.waypoints.shape == (4, 3)
    np.testing.assert_allclose(plan.waypoints[-1], ur5.fk(pts[-1]).translation)
    np.testing.assert_allclose(plan.tcp_positions[-1], ur5.fk(pts[-1]).translation)


def test_arrival_times_are_met_when_feasible(planner, ur5):
    q0 = ur5.home
    pts = np.array([q0 + 0.3, q0 - 0.2, q0])
    plan = planner.plan_ptp_joints(q0, pts, times=[2.0, 0.0, 7.5])
    fastest_second = plan_ptp(pts[0], pts[1], ur5.max_velocity, ur5.max_acceleration,
                              'trapezoid', 'sync').duration
    # Point 0 at 2.0 s, point 1 as fast as possible after it, point 2 at 7.5 s.
    np.testing.assert_allclose(plan.sample(2.0)[0], pts[0], atol=1e-12)
    assert np.max(np.abs(plan.sample(2.0 - 0.05)[1])) > 0  # still moving just before
    np.testing.assert_allclose(plan.sample(2.0 + fastest_second)[0], pts[1], atol=1e-12)
    assert plan.duration == pytest.approx(7.5)
    assert_within_limits(plan, ur5)


def test_a_repeated_point_with_a_time_is_a_dwell(planner, ur5):
    q0 = ur5.home
    goal = q0 + 0.1
    plan = planner.plan_ptp_joints(q0, [q0, goal], times=[1.0, 2.0])
    assert plan.duration == pytest.approx(2.0)
    q, qd, _ = plan.sample(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_array_equal(q, np.tile(q0, (3, 1)))
    np.testing.assert_array_equal(qd, 0.0)
    np.testing.assert_allclose(plan.goal, goal, atol=1e-12)
    assert np.max(np.abs(plan.sample(1.5)[1])) > 0


def test_too_early_arrival_names_the_earliest_feasible_time(planner, ur5):
    q0 = ur5.home
    pts = np.array([q0 + 0.3, q0 - 0.5])
    first = plan_ptp(q0, pts[0], ur5.max_velocity, ur5.max_acceleration, 'trapezoid',
                     'sync').duration
    second = plan_ptp(pts[0], pts[1], ur5.max_velocity, ur5.max_acceleration, 'trapezoid',
                      'sync').duration
    with pytest.raises(InfeasibleTimingError, match=r'point 1: arrival at 0\.5 s is too '
                                                    r'early') as err:
        planner.plan_ptp_joints(q0, pts, times=[0.0, 0.5])
    assert err.value.minimum_duration == pytest.approx(first + second)
    assert f'{first + second:.6g} s at the earliest' in str(err.value)
    # Exactly the minimum is feasible.
    plan = planner.plan_ptp_joints(q0, pts, times=[0.0, first + second])
    assert plan.duration == pytest.approx(first + second)


def test_scalings_profile_and_sync_change_the_plan(planner, ur5):
    q0 = ur5.home
    goal = q0 + np.array([0.8, 0.1, -0.3, 0, 0, 0.2])
    base = planner.plan_ptp_joints(q0, goal[None])
    with_settings(planner, **{'ptp.velocity_scaling': 0.25,
                              'ptp.acceleration_scaling': 0.25})
    slow = planner.plan_ptp_joints(q0, goal[None])
    assert slow.duration > base.duration * 1.9
    assert slow.peak_velocity_fraction <= 0.25 * RTOL
    assert slow.peak_acceleration_fraction <= 0.25 * RTOL
    assert slow.info['velocity_scaling'] == 0.25
    with_settings(planner, **{'ptp.velocity_scaling': 1.0, 'ptp.acceleration_scaling': 1.0,
                              'ptp.sync': 'async'})
    asynchronous = planner.plan_ptp_joints(q0, goal[None])
    # Async: the small axes finish early; the duration is that of the longest axis.
    assert asynchronous.duration == pytest.approx(base.duration)
    q_mid = asynchronous.sample(0.5 * asynchronous.duration)[0]
    assert q_mid[3] == pytest.approx(goal[3])
    with_settings(planner, **{'ptp.sync': 'sync', 'ptp.profile': 'sine'})
    sine = planner.plan_ptp_joints(q0, goal[None])
    assert sine.duration > base.duration and sine.info['profile'] == 'sine'
    assert_within_limits(sine, ur5)


def test_jerk_profile_uses_the_robots_jerk_limits(planner, ur5):
    q0 = ur5.home
    goal = q0 + np.array([0.8, 0.1, -0.3, 0, 0, 0.2])
    np.testing.assert_allclose(ur5.max_jerk, 50.0)     # config/robots.yaml
    for sync in ('async', 'sync', 'full'):
        with_settings(planner, **{'ptp.profile': 'jerk', 'ptp.sync': sync})
        plan = planner.plan_ptp_joints(q0, goal[None])
        assert plan.info['profile'] == 'jerk'
        direct = plan_ptp(q0, goal, ur5.max_velocity, ur5.max_acceleration, 'jerk', sync,
                          max_jerk=ur5.max_jerk)
        assert plan.duration == pytest.approx(direct.duration, rel=1e-12)
        assert_within_limits(plan, ur5)
        # Setpoint accelerations change by at most max_jerk per sampling period.
        dqdd = np.abs(np.diff(plan.accelerations, axis=0)) / np.diff(plan.times)[:, None]
        assert np.all(dqdd <= ur5.max_jerk * RTOL)
        np.testing.assert_array_equal(plan.accelerations[[0, -1]], 0.0)
    trapezoid = with_settings(planner, **{'ptp.profile': 'trapezoid'}).plan_ptp_joints(
        q0, goal[None])
    assert trapezoid.duration < plan.duration


def test_jerk_limits_come_from_the_settings():
    robot = load_robot(PlannerSettings(joint_max_jerk=(10, 20, 30, 40, 50, 60)))
    np.testing.assert_allclose(robot.max_jerk, [10, 20, 30, 40, 50, 60])
    s = PlannerSettings().with_changes({'cartesian.max_jerk': 3.0,
                                        'cartesian.max_angular_jerk': 7.0})
    assert (cartesian_limits(s).max_jerk, cartesian_limits(s).max_angular_jerk) == (3.0, 7.0)


def test_lin_with_the_jerk_profile(planner, ur5):
    q0 = ur5.home
    start = ur5.fk(q0)
    goal = pin.SE3(start.rotation, start.translation + np.array([0.1, -0.05, 0.08]))
    trapezoid = planner.plan_lin(q0, goal)
    plan = with_settings(planner, **{'cartesian.profile': 'jerk'}).plan_lin(q0, goal)
    assert plan.info['profile'] == 'jerk' and plan.duration > trapezoid.duration
    assert_within_limits(plan, ur5)
    assert ur5.fk(plan.goal).isApprox(goal, 1e-5)
    assert np.max(_line_distance(plan.tcp_positions, start.translation,
                                 goal.translation)) < 1e-4


def test_zero_length_ptp_is_a_valid_plan_of_zero_duration(planner, ur5):
    q0 = ur5.home
    plan = planner.plan_ptp_joints(q0, q0[None])
    assert plan.duration == 0.0 and plan.times.tolist() == [0.0]
    np.testing.assert_array_equal(plan.goal, q0)
    np.testing.assert_array_equal(plan.velocities, 0.0)
    q, qd, qdd = plan.sample(0.3)
    np.testing.assert_array_equal(q, q0)


@pytest.mark.parametrize('points, words', [
    (np.zeros((1, 5)), r'points must be an \(M, 6\) array'),
    (np.zeros((0, 6)), r'points must be an \(M, 6\) array'),
    (np.array([[0, 0, 0, 0, np.nan, 0.0]]), r'point 0: joint wrist_2_joint is nan'),
    (np.array([[0, 0, 3.5, 0, 0, 0.0]]),
     r'point 0: joint elbow_joint target 3\.5 rad is outside its limits'),
    ('abc', r'points must be an \(M, n\) array'),
])
def test_bad_ptp_points_are_refused_with_the_reason(planner, ur5, points, words):
    with pytest.raises((InvalidInputError, JointLimitError), match=words):
        planner.plan_ptp_joints(ur5.home, points)


@pytest.mark.parametrize('times, words', [
    ([1.0, 2.0], r'2 times given for 1 points'),
    ([-1.0], r'point 0: time_from_start -1 s must be finite and between 0 and 600 s'),
    ([np.inf], r'must be finite'),
])
def test_bad_times_are_refused(planner, ur5, times, words):
    with pytest.raises(InvalidInputError, match=words):
        planner.plan_ptp_joints(ur5.home, (ur5.home + 0.1)[None], times=times)


def test_bad_start_is_refused(planner, ur5):
    with pytest.raises(InvalidInputError, match='start configuration has 5 values'):
        planner.plan_ptp_joints(np.zeros(5), ur5.home[None])
    bad = ur5.home.copy()
    bad[2] = 3.5
    with pytest.raises(JointLimitError, match='start configuration has joint elbow_joint at '
                                              '3.5 rad, outside its limits'):
        planner.plan_home(bad)


def test_ptp_pose_goes_to_the_ik_solution_nearest_the_start(planner, ur5):
    q0 = ur5.home
    q_target = q0 + np.array([0.2, -0.1, 0.15, 0.1, -0.2, 0.3])
    pose = ur5.fk(q_target)
    plan = planner.plan_ptp_pose(q0, pose)
    assert plan.kind == 'ptp_pose'
    np.testing.assert_allclose(plan.goal, q_target, atol=1e-5)
    assert ur5.fk(plan.goal).isApprox(pose, 1e-6)
    assert_within_limits(plan, ur5)


def test_unreachable_pose_is_refused_with_the_ik_reason(planner, ur5):
    pose = pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5]))
    with pytest.raises(UnreachableError, match=r'goal pose at \(3, 0, 0\.5\) m cannot be '
                                               r'reached: pose out of reach'):
        planner.plan_ptp_pose(ur5.home, pose)


def test_home_uses_home_position_else_the_model(planner, ur5):
    start = ur5.home + 0.2
    np.testing.assert_allclose(planner.plan_home(start).goal, ur5.home)
    home = (0.5, -1.2, 1.0, -1.0, -1.5, 0.1)
    with_settings(planner, home_position=home)
    plan = planner.plan_home(start)
    np.testing.assert_allclose(plan.goal, home)
    assert plan.kind == 'home'


def test_check_trajectory_catches_limit_violations_and_jumps(planner, ur5):
    n = 6
    t = np.array([0.0, 1.0])
    q = np.vstack([ur5.home, ur5.home])
    fast = np.zeros((2, n))
    fast[0, 1] = 2 * ur5.max_velocity[1]
    with pytest.raises(PlanningError, match=r'joint shoulder_lift_joint velocity 6\.3 rad/s at '
                                            r't = 0 s exceeds its limit 3\.15 rad/s'):
        planner.check_trajectory('test', SampledJointTrajectory(t, q, fast, np.zeros((2, n))))
    jump = q.copy()
    jump[1, 0] += 5.0
    with pytest.raises(PlanningError, match=r'shoulder_pan_joint (velocity|jumps)'):
        planner.check_trajectory('test', SampledJointTrajectory(t, jump, np.zeros((2, n)),
                                                                np.zeros((2, n))))
    out = q.copy()
    out[:, 2] = 3.3
    with pytest.raises(JointLimitError, match=r'elbow_joint position 3\.3 rad at t = 0 s is '
                                              r'beyond its upper limit 3\.14159 rad'):
        planner.check_trajectory('test', SampledJointTrajectory(t, out, np.zeros((2, n)),
                                                                np.zeros((2, n))))
    acc = np.zeros((2, n))
    acc[1, 4] = -100.0
    with pytest.raises(PlanningError, match=r'wrist_2_joint acceleration -5\.2 rad/s\^2 at '
                                            r't = 0\.052 s exceeds its limit 5 rad/s\^2'):
        planner.check_trajectory('test', SampledJointTrajectory(t, q, np.zeros((2, n)), acc))
    ok = planner.check_trajectory('test', SampledJointTrajectory(t, q, np.zeros((2, n)),
                                                                 np.zeros((2, n))))
    assert ok.duration == 1.0 and ok.times.size == 251


@hsettings(max_examples=15, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
       st.sampled_from(['trapezoid', 'sine']), st.sampled_from(['async', 'sync', 'full']))
def test_random_ptp_plans_respect_every_limit(ur5, offset, profile, sync):
    planner = Planner(ur5, PlannerSettings().with_changes({'ptp.profile': profile,
                                                           'ptp.sync': sync}))
    goal = np.clip(ur5.home + np.array(offset), ur5.lower, ur5.upper)
    plan = planner.plan_ptp_joints(ur5.home, goal[None])
    assert_within_limits(plan, ur5)
    np.testing.assert_allclose(plan.goal, goal, atol=1e-12)
    np.testing.assert_allclose(plan.velocities[-1], 0.0, atol=1e-9)


# ----------------------------------------------------------------- CP


def _line_distance(points, a, b):
    d = (b - a) / np.linalg.norm(b - a)
    rel = points - a
    return np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)


def test_lin_follows_the_line_and_reaches_the_pose(planner, ur5):
    q0 = ur5.home
    start = ur5.fk(q0)
    goal = pin.SE3(start.rotation, start.translation + np.array([0.1, -0.05, 0.08]))
    plan = planner.plan_lin(q0, goal)
    assert plan.kind == 'lin' and plan.duration > 0
    assert_within_limits(plan, ur5)
    assert_sampled_at_rate(plan, 250)
    np.testing.assert_allclose(plan.positions[0], q0, atol=1e-6)
    assert ur5.fk(plan.goal).isApprox(goal, 1e-5)
    assert np.max(_line_distance(plan.tcp_positions, start.translation,
                                 goal.translation)) < 1e-4
    speed = np.linalg.norm(np.diff(plan.tcp_positions, axis=0), axis=1) / np.diff(plan.times)
    assert np.max(speed) <= 0.25 * 1.01
    assert plan.info['path_length'] == pytest.approx(np.linalg.norm([0.1, -0.05, 0.08]))
    assert plan.info['orientation'] == 'slerp'
    assert plan.slowdown_factor >= 1.0


def _too_fast_lin(planner, robot):
    """Allow 10 m/s and 100 m/s^2; a 0.22 m LIN from home: ``(q0, start, goal)``."""
    with_settings(planner, **{'cartesian.max_velocity': 10.0,
                              'cartesian.max_acceleration': 100.0})
    q0 = robot.home
    start = robot.fk(q0)
    return q0, start, pin.SE3(start.rotation, start.translation + np.array([0.0, 0.2, -0.1]))


def test_lin_too_fast_for_the_joints_is_slowed_down_not_refused(planner, ur5):
    q0, _, goal = _too_fast_lin(planner, ur5)
    plan = planner.plan_lin(q0, goal)
    assert plan.slowdown_factor > 1.0
    assert plan.info['slowdown_factor'] == plan.slowdown_factor
    assert_within_limits(plan, ur5)
    assert max(plan.peak_velocity_fraction, plan.peak_acceleration_fraction) > 0.5
    assert plan.info['retiming'] == 'limits'


def test_cartesian_retiming_parameter_chooses_the_slow_down(planner, ur5):
    # The same too-fast LIN as above, slowed by each re-timing the parameter offers: all
    # stay on the line and in the limits with a joint at its limit; 'optimal' is the
    # shortest.
    q0, start, goal = _too_fast_lin(planner, ur5)
    plans = {}
    for retiming in ('limits', 'uniform', 'optimal'):
        plan = with_settings(planner, **{'cartesian.retiming': retiming}).plan_lin(q0, goal)
        assert plan.info['retiming'].split('+')[0] == retiming
        assert plan.slowdown_factor > 1.0
        assert_within_limits(plan, ur5)
        assert max(plan.peak_velocity_fraction, plan.peak_acceleration_fraction) > 0.9
        assert np.max(_line_distance(plan.tcp_positions, start.translation,
                                     goal.translation)) < 1e-5
        assert ur5.fk(plan.positions[-1]).isApprox(goal, 1e-6)
        plans[retiming] = plan
    assert plans['optimal'].duration <= min(plans['limits'].duration,
                                            plans['uniform'].duration) * (1 + 1e-6)


def test_zero_length_lin_finishes_at_once(planner, ur5):
    q0 = ur5.home
    plan = planner.plan_lin(q0, ur5.fk(q0))
    assert plan.duration == 0.0
    np.testing.assert_allclose(plan.goal, q0)


def test_lin_with_a_start_pose_plans_from_its_ik_solution(planner, ur5):
    q0 = ur5.home
    q1 = q0 + np.array([0.1, -0.1, 0.1, 0, 0, 0])
    start = ur5.fk(q1)
    goal = pin.SE3(start.rotation, start.translation + np.array([0.0, 0.0, 0.05]))
    plan = planner.plan_lin(q0, goal, start_pose=start)
    np.testing.assert_allclose(plan.positions[0], q1, atol=1e-5)
    np.testing.assert_allclose(plan.tcp_positions[0], start.translation, atol=1e-6)


def test_lin_to_an_unreachable_pose_is_refused(planner, ur5):
    start = ur5.fk(ur5.home)
    goal = pin.SE3(start.rotation, np.array([2.0, 0.0, 0.3]))
    with pytest.raises(UnreachableError, match='reach'):
        planner.plan_lin(ur5.home, goal)


def test_circ_stays_on_the_circle(planner, ur5):
    q0 = ur5.home
    start = ur5.fk(q0)
    p0 = start.translation
    via = p0 + np.array([0.05, 0.05, 0.0])
    goal = pin.SE3(start.rotation, p0 + np.array([0.1, 0.0, 0.0]))
    plan = planner.plan_circ(q0, via, goal)
    assert plan.kind == 'circ'
    assert_within_limits(plan, ur5)
    center = plan.circle_center
    np.testing.assert_allclose(center, p0 + [0.05, 0.0, 0.0], atol=1e-9)
    radius = np.linalg.norm(plan.tcp_positions - center, axis=1)
    assert np.max(np.abs(radius - 0.05)) < 1e-4
    assert ur5.fk(plan.goal).isApprox(goal, 1e-5)
    assert plan.waypoints.shape[0] == 3


def test_collinear_circ_is_refused(planner, ur5):
    start = ur5.fk(ur5.home)
    p0 = start.translation
    goal = pin.SE3(start.rotation, p0 + [0.1, 0, 0])
    with pytest.raises(DegenerateGeometryError):
        planner.plan_circ(ur5.home, p0 + [0.05, 0, 0], goal)


def test_spline_passes_through_its_points(planner, ur5):
    q0 = ur5.home
    start = ur5.fk(q0)
    p0 = start.translation
    offsets = [np.array([0.05, 0.03, 0.0]), np.array([0.1, 0.0, 0.02]),
               np.array([0.15, -0.03, 0.0])]
    poses = [pin.SE3(start.rotation, p0 + o) for o in offsets]
    for kind in ('hermite', 'bezier'):
        with_settings(planner, **{'spline.kind': kind})
        plan = planner.plan_spline(q0, poses)
        assert plan.kind == 'spline' and plan.info['kind'] == kind
        assert_within_limits(plan, ur5)
        for o in offsets:
            assert np.min(np.linalg.norm(plan.tcp_positions - (p0 + o), axis=1)) < 0.003
        assert ur5.fk(plan.goal).isApprox(poses[-1], 1e-5)
    # A path that repeats the current pose first is accepted.
    plan = planner.plan_spline(q0, [start] + poses)
    assert ur5.fk(plan.goal).isApprox(poses[-1], 1e-5)
    assert planner.plan_spline(q0, [start]).duration == 0.0


def test_spline_with_duplicate_points_is_refused(planner, ur5):
    start = ur5.fk(ur5.home)
    p = pin.SE3(start.rotation, start.translation + [0.05, 0, 0])
    with pytest.raises(DegenerateGeometryError):
        planner.plan_spline(ur5.home, [p, p])


def test_cp_pose_must_be_finite(planner, ur5):
    with pytest.raises(InvalidInputError, match='goal pose must be a pinocchio.SE3'):
        planner.plan_lin(ur5.home, np.eye(4))
    with pytest.raises(InvalidInputError, match='via point must be 3 finite numbers'):
        planner.plan_circ(ur5.home, [0.1, np.nan, 0.2], ur5.fk(ur5.home))


def test_absurd_arrival_time_is_rejected_before_sampling(planner):
    goal = planner.robot.home + 0.3
    with pytest.raises(InvalidInputError, match=r'point 0: time_from_start 1e\+09 s must be '
                                                r'finite and between 0 and 600 s'):
        planner.plan_ptp_joints(planner.robot.home, goal[None, :], times=[1e9])
    # The longest accepted arrival still plans (and is sampled at the rate).
    plan = planner.plan_ptp_joints(planner.robot.home, goal[None, :], times=[MAX_DURATION])
    assert plan.duration == pytest.approx(MAX_DURATION)


def test_far_cp_goals_are_unreachable_before_any_sampling(planner):
    start = planner.robot.fk(planner.robot.home)
    for distance in (10.0, 1e8):
        goal = pin.SE3(start.rotation, start.translation + np.array([distance, 0.0, 0.0]))
        with pytest.raises(UnreachableError, match=r'lin: point 1 at .* m beyond the reach'):
            planner.plan_lin(planner.robot.home, goal)
        with pytest.raises(UnreachableError, match=r'circ: point 2 .* beyond the reach'):
            planner.plan_circ(planner.robot.home, start.translation + [0.05, 0.05, 0.0], goal)
    # Within reach but too long for the speed limit: a clear duration error.
    slow = with_settings(planner, **{'cartesian.max_velocity': 1e-4})
    goal = pin.SE3(start.rotation, start.translation + np.array([0.1, 0.0, 0.0]))
    with pytest.raises(InfeasibleTimingError, match=r'longer than the 600 s'):
        slow.plan_lin(slow.robot.home, goal)


@pytest.mark.parametrize('radius', [0.05, 0.1])
def test_cp_plans_report_the_peak_tcp_acceleration_with_the_centripetal_part(planner, ur5,
                                                                             radius):
    # cartesian.max_acceleration bounds the path (tangential) acceleration; on a circle
    # the TCP also accelerates by v^2 / r towards the centre. The plan reports the total,
    # checked here against finite differences of the FK of its joint samples.
    q0 = ur5.home
    start = ur5.fk(q0)
    via = start.translation + np.array([radius, radius, 0.0])
    goal = pin.SE3(start.rotation, start.translation + np.array([2.0 * radius, 0.0, 0.0]))
    plan = planner.plan_circ(q0, via, goal)
    v_max = planner.settings.cartesian.max_velocity
    peak = plan.info['peak_tcp_acceleration']
    dt = plan.times[1] - plan.times[0]
    fd = np.diff(plan.tcp_positions, 2, axis=0) / dt ** 2
    assert peak == pytest.approx(np.max(np.linalg.norm(fd, axis=1)), rel=0.02)
    assert peak >= v_max ** 2 / radius * (1 - 1e-6)
    if v_max ** 2 / radius > planner.settings.cartesian.max_acceleration:
        assert peak > planner.settings.cartesian.max_acceleration
    lin = planner.plan_lin(q0, pin.SE3(start.rotation, start.translation + [0.0, 0.1, 0.0]))
    assert lin.info['peak_tcp_acceleration'] == pytest.approx(
        planner.settings.cartesian.max_acceleration, rel=1e-6)


# ----------------------------------------------------------------- short ramps


def test_lin_to_a_goal_typed_to_7_digits_reports_the_exact_goals_peaks(planner, ur5):
    # The home orientation typed as (-0.7071068, 0.7071068, 0, 0) is 4e-8 rad away from the
    # real one: far below the IK orientation tolerance, so it is not planned as a rotation
    # (stretched to the translation's 0.9 s it would ramp at 2 rad/s^2 for 20 ns, and the
    # first setpoint would carry it: 76 % of wrist_1's limit instead of 46 %).
    q0 = ur5.home
    start = ur5.fk(q0)
    typed = pin.SE3(pin.Quaternion(np.array([-0.7071068, 0.7071068, 0.0, 0.0])).normalized()
                    .matrix(), np.array([0.45, 0.2, 0.3]))
    exact = pin.SE3(start.rotation, np.array([0.45, 0.2, 0.3]))
    assert 0.0 < np.linalg.norm(pin.log3(start.rotation.T @ typed.rotation)) < 1e-7
    a, b = planner.plan_lin(q0, typed), planner.plan_lin(q0, exact)
    assert a.info['rotation_angle'] == 0.0
    assert a.duration == pytest.approx(b.duration, rel=1e-12)
    for key in ('peak_acceleration_fraction', 'peak_velocity_fraction',
                'peak_tcp_acceleration'):
        assert a.info[key] == pytest.approx(b.info[key], abs=1e-3)
    np.testing.assert_allclose(np.max(np.abs(a.accelerations), axis=0),
                               np.max(np.abs(b.accelerations), axis=0), atol=1e-3)
    assert a.peak_acceleration_fraction < 0.5


def _ptp_with_a_still_axis(ur5, arrival, profile):
    """``(goal, times)``: a 2.5 s PTP from home in which wrist_3 moves only 1e-4 rad."""
    goal = ur5.home.copy()
    goal[-1] += 1e-4
    if arrival:                 # a 1 rad move asked to arrive at 2.5 s (time_from_start)
        goal[0] += 1.0
        return goal, [2.5]
    # shoulder_pan leads. Trapezoid: s / v + v / a = 2.5 s at v = 3.15 rad/s, a = 5 rad/s^2.
    # The sine does not reach v there: s = a t_e^2 / 8 (pure sine, 2.5 s).
    v, a = ur5.max_velocity[0], ur5.max_acceleration[0]
    goal[0] += (2.5 - v / a) * v if profile == 'trapezoid' else a * 2.5 ** 2 / 8.0
    return goal, None


@pytest.mark.parametrize('profile', ['trapezoid', 'sine'])
@pytest.mark.parametrize('arrival', [False, True])
def test_sync_ptp_axis_that_hardly_moves_ramps_for_a_period(planner, ur5, profile, arrival):
    with_settings(planner, **{'ptp.profile': profile, 'ptp.sync': 'sync'})
    goal, times = _ptp_with_a_still_axis(ur5, arrival, profile)
    plan = planner.plan_ptp_joints(ur5.home, goal[None, :], times=times)
    period = 1.0 / planner.settings.sampling_rate
    assert plan.duration == pytest.approx(2.5, rel=1e-9)
    (seg,) = plan.trajectory.segments
    t_a, t_v, t_e = seg.phase_times[-1]
    assert t_a >= period * (1 - 1e-9) and t_e - t_v >= period * (1 - 1e-9)
    amax = ur5.max_acceleration[-1]
    assert np.max(np.abs(plan.accelerations[:, -1])) < 0.01 * amax
    # The lecture's stretch (no minimum ramp) puts the full limit into the first setpoint.
    lecture = plan_ptp(ur5.home, goal, ur5.max_velocity, ur5.max_acceleration, profile,
                       'sync', duration=2.5)
    assert lecture.phase_times[-1, 0] < 1e-4
    assert lecture.peak_acceleration[-1] == pytest.approx(amax)
    assert_within_limits(plan, ur5)


def test_rotation_below_the_ik_tolerance_follows_the_setting(planner, ur5):
    # 5e-6 rad of rotation on a LIN: planned with the default IK tolerance (1e-6 rad), not
    # planned once the tolerance is 1e-5 rad; either way the ramps last a period.
    q0 = ur5.home
    start = ur5.fk(q0)
    goal = pin.SE3(start.rotation @ pin.exp3(np.array([0.0, 0.0, 5e-6])),
                   start.translation + np.array([0.0, 0.1, 0.0]))
    planned = planner.plan_lin(q0, goal)
    assert planned.info['rotation_angle'] == pytest.approx(5e-6, rel=1e-6)
    rot = planned.trajectory.cartesian.rotation_profile
    assert rot.accel_time >= 1.0 / 250 * (1 - 1e-9)
    with_settings(planner, **{'ik.orientation_tolerance': 1e-5})
    assert planner.plan_lin(q0, goal).info['rotation_angle'] == 0.0


# ----------------------------------------------------------------- IK below the stream rate

def test_ik_stride_puts_a_knot_on_every_mth_sample():
    from cp_ptp_planner.core.planner import IK_RATE, ik_stride
    assert IK_RATE == 250
    assert [ik_stride(r) for r in (1, 250, 400, 499, 500, 750, 999, 1000)] == \
        [1, 1, 1, 1, 2, 3, 3, 4]


def _lin_goal(robot, offset=(0.0, 0.1, 0.0)):
    tcp = robot.fk(robot.home)
    return pin.SE3(tcp.rotation, tcp.translation + np.asarray(offset))


@pytest.mark.parametrize('rate', [500, 1000])
@pytest.mark.parametrize('kind', ['lin', 'circ'])
def test_fast_stream_solves_ik_at_the_knots_and_checks_every_sample(ur5, rate, kind):
    """IK at rate / m, quintic between: every streamed sample on the path within 1e-6."""
    from cp_ptp_planner.core.planner import InterpolatedJointPath
    planner = Planner(ur5, PlannerSettings().with_changes({'sampling_rate': rate}))
    if kind == 'lin':
        plan = planner.plan_lin(ur5.home, _lin_goal(ur5, (0.05, 0.1, -0.05)))
    else:
        tcp = ur5.fk(ur5.home).translation
        plan = planner.plan_circ(ur5.home, tcp + [0.05, 0.05, 0.0],
                                 _lin_goal(ur5, (0.1, 0.0, 0.0)))
    jt = plan.trajectory
    assert isinstance(jt, InterpolatedJointPath)
    assert jt.stride == rate // 250 and plan.info['ik_rate'] == pytest.approx(250.0)
    assert jt.times.size < plan.times.size / (jt.stride - 0.5)
    assert_sampled_at_rate(plan, rate)
    assert_within_limits(plan, ur5)
    # Independently of the planner: Pinocchio's FK of every sample against the path.
    P, R = ur5.fk_batch(plan.positions)
    Pc, Rc = jt.cartesian.sample_arrays(plan.times)
    assert np.linalg.norm(P - Pc, axis=1).max() <= 1e-6
    angles = [np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(Rc, R)]
    assert max(angles) <= 1e-6
    np.testing.assert_allclose(plan.tcp_positions, P, atol=1e-9)
    deviation = np.linalg.norm(P - Pc, axis=1).max()
    assert plan.info['max_path_deviation'] == pytest.approx(deviation, rel=1e-3, abs=1e-12)
    assert jt.max_path_deviation == plan.info['max_path_deviation']
    # The knots are the IK solutions (every m-th sample) with their exact rates ...
    np.testing.assert_allclose(plan.positions[::jt.stride][:jt.times.size - 1],
                               jt.positions[:-1], atol=1e-12)
    # ... and every sample is near what IK at every sample gives (the joint-space
    # difference lies mostly along the direction where the TCP hardly moves; the
    # accelerations differ where the Cartesian profile's acceleration jumps: the
    # interpolant is smooth there, and within the limits, as checked above).
    full = Planner(ur5, planner.settings)
    import cp_ptp_planner.core.planner as planner_module
    try:
        planner_module.IK_RATE = 10_000
        exact = full.plan_lin(ur5.home, _lin_goal(ur5, (0.05, 0.1, -0.05))) if kind == 'lin' \
            else full.plan_circ(ur5.home, ur5.fk(ur5.home).translation + [0.05, 0.05, 0.0],
                                _lin_goal(ur5, (0.1, 0.0, 0.0)))
    finally:
        planner_module.IK_RATE = 250
    assert exact.info['ik_rate'] == rate and exact.times.size == plan.times.size
    np.testing.assert_allclose(plan.positions, exact.positions, rtol=0, atol=2e-6)
    np.testing.assert_allclose(plan.velocities, exact.velocities, rtol=0, atol=2e-3)
    # The executor's setpoints (one time at a time) are the checked samples.
    for k in range(0, plan.times.size, 7):
        q, qd, qdd = jt.sample(float(plan.times[k]))
        np.testing.assert_allclose(q, plan.positions[k], atol=1e-12)
        np.testing.assert_allclose(qd, plan.velocities[k], atol=1e-9)


def test_knots_too_far_apart_fall_back_to_ik_at_every_sample(ur5, monkeypatch):
    """When the interpolant leaves the path by more than the tolerance, nothing of it is used."""
    import cp_ptp_planner.core.planner as planner_module
    planner = Planner(ur5, PlannerSettings().with_changes({'sampling_rate': 1000}))
    monkeypatch.setattr(planner_module, 'IK_RATE', 5)     # knots 0.2 s apart
    goal = _lin_goal(ur5, (0.05, 0.1, -0.05))
    calls = []
    original = planner_module.to_joint_trajectory

    def spy(ct, robot, seed_q, rate, **kwargs):
        calls.append(rate)
        return original(ct, robot, seed_q, rate, **kwargs)
    monkeypatch.setattr(planner_module, 'to_joint_trajectory', spy)
    plan = planner.plan_lin(ur5.home, goal)
    assert calls == [5.0, 1000]            # the knots' pass, then IK at every sample
    jt = plan.trajectory
    assert type(jt).__name__ == 'JointPathResult' and plan.info['ik_rate'] == 1000
    np.testing.assert_array_equal(jt.times, plan.times)
    P = ur5.fk_batch(plan.positions)[0]
    assert np.linalg.norm(P - jt.cartesian.sample_arrays(plan.times)[0], axis=1).max() <= 1e-6


def test_an_interpolant_beyond_a_joint_limit_falls_back(ur5, monkeypatch):
    """A sample between the knots above a velocity limit: IK at every sample instead."""
    import cp_ptp_planner.core.planner as planner_module
    planner = Planner(ur5, PlannerSettings().with_changes({'sampling_rate': 1000}))
    goal = _lin_goal(ur5, (0.05, 0.1, -0.05))
    reference = planner.plan_lin(ur5.home, goal)
    assert reference.info['ik_rate'] == 250
    # Limit one joint's speed a hair above its peak at the knots: the interpolant exceeds
    # it between two knots (where the Cartesian profile stops accelerating).
    knots = reference.trajectory
    j = int(np.argmax(np.abs(knots.velocities).max(axis=0) / ur5.max_velocity))
    between = np.abs(reference.velocities[:, j]).max()
    at_knots = np.abs(knots.velocities[:, j]).max()
    assert between > at_knots * (1 + 1e-6)
    seen = []
    original = planner_module.Planner._interpolate

    def spy(self, jt, stride, s):
        out = original(self, jt, stride, s)
        seen.append(out is not None)
        return out
    monkeypatch.setattr(planner_module.Planner, '_interpolate', spy)
    limits = ur5.max_velocity.copy()
    limits[j] = at_knots * (1 + 1e-9)
    monkeypatch.setattr(ur5, 'max_velocity', limits)
    plan = planner.plan_lin(ur5.home, goal)
    assert seen == [False] and plan.info['ik_rate'] == 1000
    assert np.abs(plan.velocities[:, j]).max() <= limits[j] * (1 + 1e-6)
    assert_within_limits(plan, ur5)


def _smallest_sv(robot, Q):
    return np.linalg.svd(np.array([robot.jacobian(q) for q in Q]), compute_uv=False)[:, -1]


def test_a_singular_value_dip_between_knots_is_not_streamed(ur5, monkeypatch):
    """The singularity threshold holds at every streamed sample, not only at the knots.

    This LIN (a wrist rotation) has its smallest Jacobian singular value at a sample
    between two knots; with the threshold between that value and the knots' smallest, the
    knots pass but that sample does not: no interpolated plan, and the IK at every sample
    reports the singularity (as it does at 250 Hz and below).
    """
    import cp_ptp_planner.core.planner as planner_module
    planner = Planner(ur5, PlannerSettings().with_changes({'sampling_rate': 1000}))
    tcp = ur5.fk(ur5.home)
    goal = pin.SE3(tcp.rotation @ pin.exp3(np.array([-0.7, 0.226, 0.564])),
                   tcp.translation + [-0.138, 0.009, -0.012])
    reference = planner.plan_lin(ur5.home, goal)
    knots = reference.trajectory
    assert reference.info['ik_rate'] == 250
    sv, at_knots = _smallest_sv(ur5, reference.positions), _smallest_sv(ur5, knots.positions)
    k = int(np.argmin(sv))
    assert k % knots.stride != 0 and sv[k] < at_knots.min() - 1e-9
    threshold = 0.5 * (sv[k] + at_knots.min())
    calls = []
    original = planner_module.to_joint_trajectory

    def strict(ct, robot, seed_q, rate, **kwargs):
        calls.append(rate)
        return original(ct, robot, seed_q, rate, min_singular_value=threshold, **kwargs)
    monkeypatch.setattr(planner_module, 'to_joint_trajectory', strict)
    with pytest.raises(SingularityError) as err:
        planner.plan_lin(ur5.home, goal)
    assert calls == [250.0, 1000]       # the knots passed; the full-rate pass reported it
    message = str(err.value)
    assert f't={reference.times[k]:.3f} s' in message and 'singular value' in message
    assert 'move the path away' in message


def test_a_singularity_threshold_below_every_sample_keeps_the_interpolated_plan(
        ur5, monkeypatch):
    """Just below the smallest value of all samples: the same interpolated plan."""
    import functools
    import cp_ptp_planner.core.planner as planner_module
    planner = Planner(ur5, PlannerSettings().with_changes({'sampling_rate': 1000}))
    tcp = ur5.fk(ur5.home)
    goal = pin.SE3(tcp.rotation @ pin.exp3(np.array([-0.7, 0.226, 0.564])),
                   tcp.translation + [-0.138, 0.009, -0.012])
    reference = planner.plan_lin(ur5.home, goal)
    threshold = _smallest_sv(ur5, reference.positions).min() * (1 - 1e-6)
    monkeypatch.setattr(planner_module, 'to_joint_trajectory',
                        functools.partial(planner_module.to_joint_trajectory,
                                          min_singular_value=threshold))
    plan = planner.plan_lin(ur5.home, goal)
    assert plan.info['ik_rate'] == 250 and plan.trajectory.singularity_threshold == threshold
    np.testing.assert_array_equal(plan.positions, reference.positions)


def _lin_at_250(planner):
    planner = with_settings(planner, sampling_rate=250.0)
    q0 = np.asarray(planner.robot.home, dtype=float)
    start = planner.robot.fk(q0)
    goal = pin.SE3(start.rotation, start.translation + np.array([0.0, 0.1, 0.0]))
    return planner, q0, planner.plan_lin(q0, goal)


def test_cp_check_reuses_the_ik_pass_fk_of_the_same_samples(planner):
    planner, q0, plan = _lin_at_250(planner)
    jt = plan.trajectory
    cartesian, times, Q, P, R, state = jt.sample_poses
    assert cartesian is jt.cartesian
    np.testing.assert_array_equal(times, plan.times)
    np.testing.assert_array_equal(Q, plan.positions)
    # The plan's TCP poses are Pinocchio's FK of its samples (the IK pass's verification).
    P_ref, R_ref = planner.robot.fk_batch(plan.positions)
    np.testing.assert_allclose(plan.tcp_positions, P_ref, atol=1e-12)
    np.testing.assert_allclose(plan.tcp_rotations, R_ref, atol=1e-12)
    assert plan.tcp_positions is P
    for ours, ref in zip(state, cartesian.sample_state(times)):
        np.testing.assert_array_equal(ours, ref)
    assert plan.info['peak_tcp_acceleration'] == pytest.approx(
        float(np.max(np.linalg.norm(state[4], axis=1))), rel=1e-12)


def _finish(planner, jt):
    return planner._finish('lin', jt, np.zeros((2, 3)), None, 1.0, {}, 0.0, planner.settings,
                           goal=None, cartesian=jt.cartesian)


def test_cp_check_runs_on_the_reused_poses(planner):
    # A TCP off the path in the reused FK is reported: the check uses them, it is not skipped.
    planner, q0, plan = _lin_at_250(planner)
    jt = plan.trajectory
    cartesian, times, Q, P, R, state = jt.sample_poses
    off = P.copy()
    off[40] += np.array([0.0, 0.0, 2e-3])
    with pytest.raises(UnreachableError, match='leaves the planned path by 2 mm'):
        _finish(planner, replace(jt, sample_poses=(cartesian, times, Q, off, R, state)))
    # Poses of other samples (other times, other positions, another Cartesian trajectory)
    # are not taken: the FK is computed again and the plan is right.
    for kept in ((cartesian, times + 1e-3, Q, off, R, state),
                 (cartesian.time_scaled(1.0), times, Q, off, R, state)):
        again = _finish(planner, replace(jt, sample_poses=kept))
        np.testing.assert_allclose(again.tcp_positions, P, atol=1e-12)
    moved = replace(jt, positions=jt.positions + 1e-12,
                    sample_poses=(cartesian, times, Q, off, R, state))
    np.testing.assert_allclose(_finish(planner, moved).tcp_positions, P, atol=1e-9)


def test_cp_check_without_closed_form_computes_the_fk():
    # Newton tracking (the Panda) keeps no poses: the planner's check computes the FK.
    settings = PlannerSettings().with_changes({'robot': 'panda', 'sampling_rate': 250.0})
    panda = Planner(load_robot(settings), settings)
    assert panda.robot.analytic_ik is None
    planner, q0, plan = _lin_at_250(panda)
    assert plan.trajectory.sample_poses is None
    np.testing.assert_allclose(plan.tcp_positions, planner.robot.fk_batch(plan.positions)[0],
                               atol=1e-12)
