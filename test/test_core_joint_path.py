"""CP motions mapped to joint space on a UR5: on the path, within limits, or rejected."""

from hypothesis import given, settings
import hypothesis.strategies as st
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner.core import joint_path as jp
from cp_ptp_planner.core.cartesian import (CartesianLimits, plan_circ, plan_lin, plan_spline,
                                           rotation_vector, TabulatedTiming)
from cp_ptp_planner.core.errors import (BranchFlipError, InfeasibleTimingError,
                                        InvalidInputError, JointLimitError, SingularityError,
                                        UnreachableError)
from cp_ptp_planner.core.joint_path import (check_continuity, time_optimal_progress,
                                            to_joint_trajectory)
from cp_ptp_planner.core.kinematics import RobotModel
from cp_ptp_planner.core.profiles import make_profile

RATE = 250.0
SLOW = CartesianLimits(0.25, 1.0, 0.5, 2.0)
FAST = CartesianLimits(2.0, 10.0, 5.0, 20.0)
BOUND = 1.0 + 1e-9


@pytest.fixture(scope='module')
def robot():
    return RobotModel.load('ur5')


def _moved(pose, dp, rotvec=(0.0, 0.0, 0.0)):
    return pin.SE3(pin.exp3(np.array(rotvec, dtype=float)) @ pose.rotation,
                   pose.translation + np.array(dp, dtype=float))


def _check_limits(jt, robot, v_max=None, a_max=None):
    v_max = robot.max_velocity if v_max is None else v_max
    a_max = robot.max_acceleration if a_max is None else a_max
    assert np.all(jt.positions >= robot.lower) and np.all(jt.positions <= robot.upper)
    assert np.all(np.abs(jt.velocities) <= v_max * BOUND)
    assert np.all(np.abs(jt.accelerations) <= a_max * BOUND)


def _check_velocities_integrate(jt, tol):
    """The reported velocities explain the position steps (trapezoid rule)."""
    dt = np.diff(jt.times)[:, None]
    step = np.diff(jt.positions, axis=0)
    mean = 0.5 * (jt.velocities[1:] + jt.velocities[:-1]) * dt
    assert np.abs(step - mean).max() < tol


def test_lin_on_line_and_slerp(robot):
    q0 = robot.home
    start = robot.fk(q0)
    goal = _moved(start, (-0.1, 0.2, -0.15), (0.3, 0.2, 0.1))
    ct = plan_lin(start, goal, SLOW)
    jt = to_joint_trajectory(ct, robot, q0, RATE)
    assert jt.slowdown_factor == 1.0 and jt.duration == pytest.approx(ct.duration)
    np.testing.assert_allclose(np.diff(jt.times)[:-1], 1.0 / RATE, rtol=1e-9)
    np.testing.assert_allclose(jt.positions[0], q0, atol=1e-9)
    P, R = robot.fk_batch(jt.positions)
    u = (goal.translation - start.translation)
    u /= np.linalg.norm(u)
    rel = P - start.translation
    assert np.abs(rel - np.outer(rel @ u, u)).max() < 1e-5
    np.testing.assert_allclose(P[-1], goal.translation, atol=1e-9)
    rv_goal = rotation_vector(start.rotation.T @ goal.rotation)
    axis = rv_goal / np.linalg.norm(rv_goal)
    phi = ct.rotation_profile.sample(jt.times)[0]
    for Ri, ph in zip(R, phi):
        ideal = start.rotation @ pin.exp3(ph * axis)
        assert np.linalg.norm(rotation_vector(ideal.T @ Ri)) < 1e-5
    assert np.linalg.norm(rotation_vector(goal.rotation.T @ R[-1])) < 1e-9
    assert jt.max_path_deviation < 1e-5 and jt.max_orientation_deviation < 1e-5
    _check_limits(jt, robot)
    _check_velocities_integrate(jt, 1e-5)
    assert np.abs(jt.velocities[[0, -1]]).max() < 1e-9
    # The executor's view: sample() at a knot gives the knot.
    q, qd, qdd = jt.sample(jt.times[10])
    np.testing.assert_allclose(q, jt.positions[10], atol=1e-12)
    assert jt.joint_names == robot.joint_names


def test_circ_and_splines_on_their_paths(robot):
    q0 = robot.home
    start = robot.fk(q0)
    goal = _moved(start, (-0.2, 0.1, 0.0), (0.0, 0.0, 0.4))
    via = start.translation + np.array([-0.1, 0.1, 0.08])
    ct = plan_circ(start, via, goal, SLOW, profile='sine')
    jt = to_joint_trajectory(ct, robot, q0, RATE)
    P, R = robot.fk_batch(jt.positions)
    path = ct.path
    assert np.abs(np.linalg.norm(P - path.center, axis=1) - path.radius).max() < 1e-5
    assert np.abs((P - path.center) @ path.normal).max() < 1e-5
    np.testing.assert_allclose(P[-1], goal.translation, atol=1e-9)
    _check_limits(jt, robot)
    poses = [start, _moved(start, (0.05, 0.1, 0.05), (0.2, 0, 0)),
             _moved(start, (-0.05, 0.2, 0.0), (0.2, 0.2, 0)), _moved(start, (-0.1, 0.1, -0.1))]
    for kind in ('hermite', 'bezier'):
        ct = plan_spline(poses, SLOW, kind=kind, tau=1.2)
        jt = to_joint_trajectory(ct, robot, q0, RATE)
        P, R = robot.fk_batch(jt.positions)
        used = jt.cartesian                # re-timed when the joints needed it
        s = used.path_parameter(jt.times)[0]
        ideal_p = ct.path.positions(s)
        _, ideal_r = used.sample_arrays(jt.times)
        assert np.linalg.norm(P - ideal_p, axis=1).max() < 1e-5
        assert max(np.linalg.norm(rotation_vector(a.T @ b))
                   for a, b in zip(ideal_r, R)) < 1e-5
        np.testing.assert_allclose(P[-1], poses[-1].translation, atol=1e-9)
        _check_limits(jt, robot)


def test_too_fast_lin_is_slowed_within_every_joint_limit(robot):
    q0 = robot.home
    start = robot.fk(q0)
    goal = _moved(start, (-0.1, 0.3, -0.15), (0.3, 0.2, 0.1))
    ct = plan_lin(start, goal, FAST, profile='sine')
    before = to_joint_trajectory(ct, robot, q0, RATE, max_velocity=1e3,
                                 max_acceleration=1e4)
    assert before.slowdown_factor == 1.0
    assert np.abs(before.accelerations).max() > robot.max_acceleration.max()
    jt = to_joint_trajectory(ct, robot, q0, RATE)
    assert jt.slowdown_factor > 1.2
    assert jt.duration == pytest.approx(ct.duration * jt.slowdown_factor)
    _check_limits(jt, robot)
    assert max(jt.velocity_ratio, jt.acceleration_ratio) > 0.95   # not slowed needlessly
    _check_velocities_integrate(jt, 1e-5)
    dt = np.diff(jt.times)[:, None]
    mean_acc = 0.5 * (jt.accelerations[1:] + jt.accelerations[:-1])
    assert np.abs(np.diff(jt.velocities, axis=0) / dt - mean_acc).max() < 1e-2
    P, _ = robot.fk_batch(jt.positions)
    np.testing.assert_allclose(P[-1], goal.translation, atol=1e-9)
    assert jt.max_path_deviation < 1e-5
    uniform = to_joint_trajectory(ct, robot, q0, RATE, retiming='uniform')
    _check_limits(uniform, robot)
    assert uniform.retiming == 'uniform' and jt.retiming.startswith('limits')
    assert jt.duration <= uniform.duration * (1 + 1e-3)


def test_tabulated_timing_constant_acceleration():
    grid = np.linspace(0.0, 1.0, 101)
    a = 2.0                                   # accelerate to the middle, then brake
    x = 2.0 * a * np.minimum(grid, 1.0 - grid)
    timing = TabulatedTiming(grid, x)
    t_half = np.sqrt(2 * 0.5 / a)
    assert timing.duration == pytest.approx(2 * t_half, rel=1e-12)
    lam, lamd, lamdd = timing.sample(np.array([0.0, 0.3 * t_half, t_half + 0.2, 9.0]))
    assert lam[1] == pytest.approx(0.5 * a * (0.3 * t_half) ** 2, rel=1e-9)
    assert lamd[2] == pytest.approx(a * (t_half - 0.2), rel=1e-9)
    np.testing.assert_allclose(lamdd[:3], [a, a, -a])
    assert lam[3] == 1.0 and lamd[3] == 0.0
    with pytest.raises(InvalidInputError):
        TabulatedTiming(grid, np.zeros_like(grid))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 32 - 1), st.floats(0.0, 3.1), st.floats(0.0, 1e-3))
def test_rotation_angles_are_the_norms_of_log3(seed, big, small):
    # The verification's orientation error: the angle of A^T B, against Pinocchio.
    from cp_ptp_planner.core.ik import rotation_angles
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(6, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    A = np.array([pin.exp3(rng.normal(size=3)) for _ in range(6)])
    turns = np.array([big, small, 0.0, np.pi - 1e-3, 1e-12, 2.0])[:, None] * axes
    B = np.array([a @ pin.exp3(t) for a, t in zip(A, turns)])
    expected = [np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(A, B)]
    np.testing.assert_allclose(rotation_angles(A, B), expected, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(rotation_angles(B, A), expected, rtol=1e-9, atol=1e-15)


def test_time_optimal_progress_is_the_trapezoid_on_a_straight_joint_path():
    grid = np.linspace(0.0, 1.0, 801)
    D = np.array([2.0, -1.0])                 # q(lambda) = lambda * D
    dq = np.tile(D, (grid.size, 1))
    v_max, a_max = np.array([1.0, 3.0]), np.array([4.0, 1.0])
    x = time_optimal_progress(grid, dq, np.zeros_like(dq), v_max, a_max)
    timing = TabulatedTiming(grid, x)
    # Joint 0 limits velocity (1 / 2 per unit progress), joint 1 acceleration (1 / 1).
    best = make_profile('trapezoid', 1.0, 0.5, 1.0).duration
    assert timing.duration == pytest.approx(best, rel=5e-3)
    assert np.sqrt(x).max() <= 0.5 * BOUND
    # With a Cartesian bound on the progress rate, that one wins.
    x2 = time_optimal_progress(grid, dq, np.zeros_like(dq), v_max, a_max, rate_max=0.25)
    assert TabulatedTiming(grid, x2).duration == pytest.approx(
        make_profile('trapezoid', 1.0, 0.25, 1.0).duration, rel=5e-3)


def _reference_progress(grid, dq, ddq, v_max, a_max, rate_max=np.inf, accel_max=np.inf,
                        x_start=0.0, dq_end=None, ddq_end=None):
    """Reachability analysis by vertex enumeration: every interval's linear programme
    solved by intersecting each pair of its constraint lines (the planner's former code).

    ``dq_end``, ``ddq_end``: the derivatives an interval's end constraints use (default
    ``dq``, ``ddq``)."""
    big = 1e12
    dq_end = dq if dq_end is None else dq_end
    ddq_end = ddq if ddq_end is None else ddq_end
    n_pts, n = dq.shape
    dlam = np.diff(grid)
    absdq = np.maximum(np.abs(dq), np.abs(dq_end))
    moving = absdq > 1e-12
    ratio = v_max / np.where(moving, absdq, 1.0)
    xv = np.min(np.where(moving, np.minimum(ratio, np.sqrt(big)) ** 2, big), axis=1)
    xv = np.minimum(xv, min(rate_max, np.sqrt(big)) ** 2)
    u_lim = min(accel_max, big)
    ones = np.ones((n_pts, 1))
    A = np.hstack([dq, -dq, ones, -ones])
    B = np.hstack([ddq, -ddq, 0.0 * ones, 0.0 * ones])
    A_e = np.hstack([dq_end, -dq_end, ones, -ones])
    B_e = np.hstack([ddq_end, -ddq_end, 0.0 * ones, 0.0 * ones])
    C = np.hstack([np.broadcast_to(a_max, (n_pts, n)), np.broadcast_to(a_max, (n_pts, n)),
                   u_lim * ones, u_lim * ones])
    d2_all = 2.0 * dlam[:, None]
    A_int = np.hstack([A[:-1], A_e[1:] + d2_all * B_e[1:]])
    B_int = np.hstack([B[:-1], B_e[1:]])
    C_int = np.hstack([C[:-1], C[1:]])
    m = A_int.shape[1] + 4
    iu, ju = np.triu_indices(m, 1)
    hi = np.zeros(n_pts)
    for i in range(n_pts - 2, -1, -1):
        d2 = 2.0 * dlam[i]
        a = np.concatenate([A_int[i], [0.0, 0.0, d2, -d2]])
        b = np.concatenate([B_int[i], [1.0, -1.0, 1.0, -1.0]])
        c = np.concatenate([C_int[i], [xv[i], 0.0, hi[i + 1], 0.0]])
        det = a[iu] * b[ju] - a[ju] * b[iu]
        ok = np.abs(det) > 1e-14
        det = np.where(ok, det, 1.0)
        u = (c[iu] * b[ju] - c[ju] * b[iu]) / det
        x = (a[iu] * c[ju] - a[ju] * c[iu]) / det
        slack = c[:, None] + 1e-9 * (1.0 + np.abs(c[:, None])) \
            - (a[:, None] * u[None, :] + b[:, None] * x[None, :])
        feasible = ok & np.all(slack >= 0.0, axis=0)
        hi[i] = max(float(np.max(x[feasible])), 0.0) if np.any(feasible) else 0.0
    x = np.zeros(n_pts)
    x[0] = max(float(x_start), 0.0)
    for i in range(n_pts - 1):
        d2 = 2.0 * dlam[i]
        a = np.concatenate([A_int[i], [d2]])
        c = np.concatenate([C_int[i] - B_int[i] * x[i], [hi[i + 1] - x[i]]])
        pos, neg = a > 1e-14, a < -1e-14
        u_hi = float(np.min(c[pos] / a[pos])) if np.any(pos) else u_lim
        u_lo = float(np.max(c[neg] / a[neg])) if np.any(neg) else -u_lim
        u_lo = max(u_lo, -x[i] / d2)
        u_i = max(min(u_hi, u_lim), u_lo)
        x[i + 1] = min(max(x[i] + d2 * u_i, 0.0), hi[i + 1])
    x[-1] = 0.0
    return x


@settings(max_examples=40, deadline=None)
@given(st.integers(3, 60), st.integers(1, 6), st.integers(0, 2 ** 32 - 1),
       st.sampled_from(['joints', 'cartesian', 'entered']))
def test_time_optimal_progress_is_the_vertex_enumeration(n_pts, n, seed, case):
    # Against every vertex of every interval's linear programme: the same progress.
    rng = np.random.default_rng(seed)
    grid = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 1.0, n_pts - 2)), [1.0]])
    grid = np.unique(np.round(grid, 4))
    still = rng.uniform(size=n) < 0.2                  # joints that do not move
    dq = np.where(still, 0.0, rng.normal(size=(grid.size, n)) * rng.uniform(0.2, 5.0, n))
    ddq = np.where(still, 0.0, rng.normal(size=(grid.size, n)) * 10.0)
    v_max, a_max = rng.uniform(0.5, 3.0, n), rng.uniform(1.0, 10.0, n)
    kwargs = {}
    if case != 'joints':
        kwargs = {'rate_max': rng.uniform(0.5, 5.0), 'accel_max': rng.uniform(0.5, 20.0)}
    if case == 'entered':
        kwargs['x_start'] = rng.uniform(0.0, 4.0)
    x = time_optimal_progress(grid, dq, ddq, v_max, a_max, **kwargs)
    ref = _reference_progress(grid, dq, ddq, v_max, a_max, **kwargs)
    np.testing.assert_allclose(x, ref, rtol=1e-9, atol=1e-12)
    # Within every limit at both ends of every interval (u constant per interval); a path
    # entered faster than it allows brakes as hard as it must in its first interval.
    first = 1 if case == 'entered' else 0
    u = np.diff(x) / (2.0 * np.diff(grid))
    for end in (0, 1):
        xs = x[first + end:x.size - 1 + end]
        k = slice(first + end, grid.size - 1 + end)
        assert np.all(np.abs(dq[k] * u[first:, None] + ddq[k] * xs[:, None])
                      <= a_max * (1.0 + 1e-9) + 1e-9)
    assert np.all(np.abs(dq[1:]) * np.sqrt(x[1:])[:, None] <= v_max * (1.0 + 1e-9))
    if 'accel_max' in kwargs:
        assert np.all(np.abs(u[first:]) <= kwargs['accel_max'] * (1.0 + 1e-9))
        assert np.all(np.sqrt(x[1:]) <= kwargs['rate_max'] * (1.0 + 1e-9))


@settings(max_examples=30, deadline=None)
@given(st.integers(3, 40), st.integers(1, 6), st.integers(0, 2 ** 32 - 1))
def test_time_optimal_progress_with_one_sided_derivatives(n_pts, n, seed):
    # Derivatives that jump at grid points (a spline's knots): every interval's end
    # constraints use the values from its own side, the vertex enumeration agrees.
    rng = np.random.default_rng(seed)
    grid = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 1.0, n_pts - 2)), [1.0]])
    grid = np.unique(np.round(grid, 4))
    dq = rng.normal(size=(grid.size, n)) * rng.uniform(0.2, 5.0, n)
    ddq = rng.normal(size=(grid.size, n)) * 10.0
    jump = rng.uniform(size=grid.size) < 0.5               # points where they jump
    dq_end = np.where(jump[:, None], dq + rng.normal(size=dq.shape), dq)
    ddq_end = np.where(jump[:, None], ddq + 20.0 * rng.normal(size=ddq.shape), ddq)
    v_max, a_max = rng.uniform(0.5, 3.0, n), rng.uniform(1.0, 10.0, n)
    x = time_optimal_progress(grid, dq, ddq, v_max, a_max, dq_end=dq_end, ddq_end=ddq_end)
    ref = _reference_progress(grid, dq, ddq, v_max, a_max, dq_end=dq_end, ddq_end=ddq_end)
    np.testing.assert_allclose(x, ref, rtol=1e-9, atol=1e-12)
    u = np.diff(x) / (2.0 * np.diff(grid))
    tol = a_max * (1.0 + 1e-9) + 1e-9
    assert np.all(np.abs(dq[:-1] * u[:, None] + ddq[:-1] * x[:-1, None]) <= tol)
    assert np.all(np.abs(dq_end[1:] * u[:, None] + ddq_end[1:] * x[1:, None]) <= tol)
    for d in (dq, dq_end):
        assert np.all(np.abs(d) * np.sqrt(x)[:, None] <= v_max * (1.0 + 1e-9))
    # Without them, the same grid is another (here: a different) programme.
    if np.any(jump[1:-1]):
        plain = time_optimal_progress(grid, dq, ddq, v_max, a_max)
        np.testing.assert_allclose(plain, _reference_progress(grid, dq, ddq, v_max, a_max),
                                   rtol=1e-9, atol=1e-12)
    with pytest.raises(InvalidInputError):
        time_optimal_progress(grid, dq, ddq, v_max, a_max, dq_end=dq_end[1:])


def test_optimal_retiming_puts_the_spline_knots_into_its_grid(robot):
    # A Hermite spline's curvature jumps at its knots, and so do the joint accelerations:
    # the time-optimal progress must see both sides, or the re-timed motion overshoots
    # the acceleration limit there and the final uniform scaling slows all of it.
    start = robot.fk(robot.home)
    points = [start, _moved(start, (0.05, 0.1, 0.05), (0.2, 0.0, 0.0)),
              _moved(start, (-0.05, 0.2, 0.0), (0.2, 0.2, 0.0)),
              _moved(start, (-0.1, 0.1, -0.1))]
    fast = CartesianLimits(2.0, 20.0, 6.0, 60.0)
    ct = plan_spline(points, fast, kind='hermite')
    tracker = jp._Tracker(robot, jp.MIN_SINGULAR_VALUE, jp.IKOptions())
    samples = jp._sample_times(ct.duration, RATE).size
    timed = jp._optimal(ct, tracker, robot.home, samples, robot.max_velocity,
                        robot.max_acceleration)
    grid = timed.timing.grid
    knots = ct.path.knots[1:-1] / ct.path.length
    assert knots.size == 2 and np.all(np.isin(knots, grid))
    times = jp._sample_times(timed.duration, RATE)
    _, _, QDD, _ = jp._track(timed, jp._Tracker(robot, jp.MIN_SINGULAR_VALUE, jp.IKOptions()),
                             times, robot.home)
    # Between grid points a little excess remains (the final scaling removes it).
    assert np.abs(QDD / robot.max_acceleration).max() < 1.01
    optimal = to_joint_trajectory(ct, robot, robot.home, RATE, retiming='optimal')
    _check_limits(optimal, robot)
    assert optimal.duration <= timed.duration * 1.006


def test_optimal_retiming_is_faster_and_within_limits(robot):
    q0 = robot.home
    start = robot.fk(q0)
    goal = _moved(start, (-0.1, 0.3, -0.15), (0.3, 0.2, 0.1))
    ct = plan_lin(start, goal, FAST)
    limits = to_joint_trajectory(ct, robot, q0, RATE)
    optimal = to_joint_trajectory(ct, robot, q0, RATE, retiming='optimal')
    assert optimal.retiming.startswith('optimal')
    assert optimal.duration < 0.9 * limits.duration
    _check_limits(optimal, robot)
    _check_velocities_integrate(optimal, 1e-5)
    P, R = robot.fk_batch(optimal.positions)
    delta = goal.translation - start.translation
    u = delta / np.linalg.norm(delta)
    rel = P - start.translation
    assert np.abs(rel - np.outer(rel @ u, u)).max() < 1e-5
    assert optimal.max_orientation_deviation < 1e-5
    np.testing.assert_allclose(P[-1], goal.translation, atol=1e-9)
    # Orientation on the slerp geodesic, proportional to the distance travelled.
    rv_goal = rotation_vector(start.rotation.T @ goal.rotation)
    frac = (rel @ u) / np.linalg.norm(delta)
    for f, Ri in zip(frac, R):
        assert np.linalg.norm(rotation_vector(start.rotation.T @ Ri) - f * rv_goal) < 1e-5


def test_velocity_limited_lin_lowers_only_the_cruise_speed(robot):
    q0 = robot.home
    start = robot.fk(q0)
    goal = _moved(start, (0.0, 0.35, 0.0))
    ct = plan_lin(start, goal, SLOW)
    v_max = np.full(6, 0.3)
    jt = to_joint_trajectory(ct, robot, q0, RATE, max_velocity=v_max)
    uniform = to_joint_trajectory(ct, robot, q0, RATE, max_velocity=v_max,
                                  retiming='uniform')
    for result in (jt, uniform):
        _check_limits(result, robot, v_max=v_max)
        assert result.slowdown_factor > 1.0
    assert jt.velocity_ratio > 0.99
    assert jt.duration < uniform.duration


def test_zero_and_pure_rotation_motion(robot):
    q0 = robot.home
    start = robot.fk(q0)
    jt = to_joint_trajectory(plan_lin(start, start, SLOW), robot, q0, RATE)
    assert jt.duration == 0.0 and jt.times.shape == (1,)
    np.testing.assert_allclose(jt.positions[0], q0, atol=1e-9)
    assert np.all(jt.velocities == 0.0)
    spin = _moved(start, (0, 0, 0), (0.0, 0.0, 0.8))
    jt = to_joint_trajectory(plan_lin(start, spin, SLOW), robot, q0, RATE)
    P, R = robot.fk_batch(jt.positions)
    assert np.linalg.norm(P - start.translation, axis=1).max() < 1e-5
    assert np.linalg.norm(rotation_vector(spin.rotation.T @ R[-1])) < 1e-9
    _check_limits(jt, robot)


def test_seed_away_from_start_solves_the_start(robot):
    start = robot.fk(robot.home)
    goal = _moved(start, (0.0, 0.1, 0.0))
    seed = robot.home + 0.05
    jt = to_joint_trajectory(plan_lin(start, goal, SLOW), robot, seed, RATE)
    P, _ = robot.fk_batch(jt.positions[:1])
    np.testing.assert_allclose(P[0], start.translation, atol=1e-9)


def test_seed_far_from_start_uses_the_nearest_solution(robot):
    start = robot.fk(robot.home)
    goal = _moved(start, (0.0, 0.1, 0.0))
    seed = robot.home + np.array([0.6, -0.5, 0.5, 0.6, -0.6, 0.7])
    jt = to_joint_trajectory(plan_lin(start, goal, SLOW), robot, seed, RATE)
    P, _ = robot.fk_batch(jt.positions[[0, -1]])
    np.testing.assert_allclose(P[0], start.translation, atol=1e-9)
    np.testing.assert_allclose(P[1], goal.translation, atol=1e-9)
    far = pin.SE3(start.rotation, np.array([1.5, 0.0, 0.4]))
    with pytest.raises(UnreachableError, match='path start'):
        to_joint_trajectory(plan_lin(far, start, SLOW), robot, robot.home, RATE)


def test_unreachable_goal_is_rejected(robot):
    start = robot.fk(robot.home)
    far = pin.SE3(start.rotation, np.array([1.2, 0.1, 0.4]))
    with pytest.raises(UnreachableError, match=r'reachable workspace at t=\d'):
        to_joint_trajectory(plan_lin(start, far, SLOW), robot, robot.home, RATE)


def test_path_through_wrist_singularity_is_rejected(robot):
    q_sing = robot.home.copy()
    q_sing[4] = 0.0            # wrist_2 at 0: wrist_1 and wrist_3 axes aligned
    qa, qb = q_sing.copy(), q_sing.copy()
    qa[4], qb[4] = 0.1, -0.1
    ct = plan_lin(robot.fk(qa), robot.fk(qb), SLOW)
    with pytest.raises(SingularityError, match=r'singular.*t=\d'):
        to_joint_trajectory(ct, robot, qa, RATE)


def test_position_limit_is_rejected_naming_the_joint():
    narrow = RobotModel.load('ur5')
    narrow.lower = narrow.lower.copy()
    narrow.upper = narrow.upper.copy()
    narrow.lower[0], narrow.upper[0] = -0.2, 0.2
    start = narrow.fk(narrow.home)
    goal = _moved(start, (-0.3, 0.3, 0.0))
    with pytest.raises(JointLimitError, match=r'shoulder_pan_joint.*t=\d.*limit'):
        to_joint_trajectory(plan_lin(start, goal, SLOW), narrow, narrow.home, RATE)


def test_branch_flip_detected():
    names = ['a', 'b']
    q = np.array([0.1, 0.2])
    qd = np.array([1.0, 0.0])
    check_continuity(q, q + 0.004, qd, qd, 0.004, 1.0, names)   # explained by qd
    with pytest.raises(BranchFlipError, match=r"t=1.000 s: joint 'b' moves \+6.283"):
        check_continuity(q, q + [0.004, 2 * np.pi], qd, qd, 0.004, 1.0, names)


def test_slowdown_beyond_the_maximum_is_rejected(robot):
    start = robot.fk(robot.home)
    goal = _moved(start, (0.0, 0.3, 0.0))
    ct = plan_lin(start, goal, CartesianLimits(20.0, 200.0, 20.0, 200.0))
    with pytest.raises(InfeasibleTimingError, match='allowed 2x') as info:
        to_joint_trajectory(ct, robot, robot.home, RATE, max_slowdown=2.0)
    assert info.value.minimum_duration > 2.0 * ct.duration


def test_invalid_arguments(robot):
    ct = plan_lin(robot.fk(robot.home), robot.fk(robot.home + 0.05), SLOW)
    with pytest.raises(InvalidInputError, match='rate'):
        to_joint_trajectory(ct, robot, robot.home, 0.0)
    with pytest.raises(InvalidInputError, match='seed_q'):
        to_joint_trajectory(ct, robot, robot.home[:5], RATE)
    with pytest.raises(InvalidInputError, match='max_velocity'):
        to_joint_trajectory(ct, robot, robot.home, RATE, max_velocity=[1.0, -1.0])
    with pytest.raises(InvalidInputError, match='retiming'):
        to_joint_trajectory(ct, robot, robot.home, RATE, retiming='topp')


_d = st.floats(-0.12, 0.12)
_r = st.floats(-0.4, 0.4)


@settings(max_examples=6, deadline=None)
@given(st.tuples(_d, _d, _d), st.tuples(_r, _r, _r), st.sampled_from(['trapezoid', 'sine']))
def test_lin_property_endpoints_path_and_limits(robot, dp, rv, profile):
    start = robot.fk(robot.home)
    goal = _moved(start, dp, rv)
    ct = plan_lin(start, goal, FAST, profile=profile)
    jt = to_joint_trajectory(ct, robot, robot.home, RATE)
    P, R = robot.fk_batch(jt.positions)
    np.testing.assert_allclose(jt.positions[0], robot.home, atol=1e-9)
    np.testing.assert_allclose(P[-1], goal.translation, atol=1e-9)
    assert jt.max_path_deviation < 1e-5 and jt.max_orientation_deviation < 1e-5
    _check_limits(jt, robot)


def test_redundant_panda_lin_on_line_within_limits():
    panda = RobotModel.load('panda')
    q0 = panda.home
    start = panda.fk(q0)
    goal = _moved(start, (0.05, 0.1, -0.05), (0.0, 0.0, 0.4))
    jt = to_joint_trajectory(plan_lin(start, goal, FAST), panda, q0, RATE)
    assert jt.positions.shape[1] == 7 and jt.slowdown_factor > 1.0
    np.testing.assert_allclose(jt.positions[0], q0, atol=1e-9)
    P, _ = panda.fk_batch(jt.positions)
    u = (goal.translation - start.translation)
    u /= np.linalg.norm(u)
    rel = P - start.translation
    assert np.abs(rel - np.outer(rel @ u, u)).max() < 1e-5
    np.testing.assert_allclose(P[-1], goal.translation, atol=1e-9)
    assert jt.max_orientation_deviation < 1e-5
    _check_limits(jt, panda)
    _check_velocities_integrate(jt, 1e-4)


def test_smallest_singular_values_exact_below_threshold_and_bounds_above():
    rng = np.random.default_rng(7)
    J = rng.normal(size=(300, 6, 6))
    J[:20] *= np.linspace(1e-4, 1e-2, 6)        # some nearly singular ones
    J_inv = np.linalg.inv(J)
    exact = np.linalg.svd(J, compute_uv=False)[:, -1]
    np.testing.assert_allclose(jp._smallest_singular_values(J, J_inv), exact, rtol=1e-9)
    threshold = float(np.quantile(exact, 0.3))
    SV = jp._smallest_singular_values(J, J_inv, threshold)
    assert np.all(SV <= exact * (1 + 1e-9))      # a lower bound everywhere
    below = exact < threshold
    np.testing.assert_allclose(SV[below], exact[below], rtol=1e-9)
    assert np.array_equal(SV < threshold, below)  # comparisons up to it are exact
    assert np.any(SV[~below] < exact[~below] * (1 - 1e-3))   # really only a bound there


def test_smallest_singular_values_exact_minimum():
    rng = np.random.default_rng(11)
    J = rng.normal(size=(400, 6, 6))
    J_inv = np.linalg.inv(J)
    exact = np.linalg.svd(J, compute_uv=False)[:, -1]
    threshold = float(exact.min()) * 0.5           # no sample below it
    SV = jp._smallest_singular_values(J, J_inv, threshold, exact_minimum=True)
    assert np.all(SV <= exact * (1 + 1e-9))
    k = int(np.argmin(exact))
    np.testing.assert_allclose(SV[k], exact[k], rtol=1e-9)
    np.testing.assert_allclose(SV.min(), exact.min(), rtol=1e-9)
    # Without it the minimum is only a bound, and most samples stay bounds either way.
    assert jp._smallest_singular_values(J, J_inv, threshold).min() < exact.min() * (1 - 1e-9)
    assert np.count_nonzero(SV < exact * (1 - 1e-9)) > 100


def test_discarded_retiming_passes_give_the_same_result_as_full_ones(robot, monkeypatch):
    # The rounds the re-timing discards skip the Pinocchio verification and the exact
    # singular values far from singularities; the kept pass is the same as before.
    start = robot.fk(robot.home)
    points = [start, _moved(start, (0.05, 0.1, 0.05), (0.2, 0.0, 0.0)),
              _moved(start, (-0.05, 0.2, 0.0), (0.2, 0.2, 0.0)),
              _moved(start, (-0.1, 0.1, -0.1))]
    ct = plan_spline(points, FAST, kind='hermite')
    light = to_joint_trajectory(ct, robot, robot.home, RATE)
    assert light.rounds >= 2 and light.slowdown_factor > 1.0
    monkeypatch.setattr(jp, '_within', lambda v_max, a_max, bound: None)
    full = to_joint_trajectory(ct, robot, robot.home, RATE)
    assert full.rounds == light.rounds
    for name in ('times', 'positions', 'velocities', 'accelerations'):
        assert np.array_equal(getattr(light, name), getattr(full, name))
    assert light.min_singular_value == full.min_singular_value
    _check_limits(light, robot)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), log_threshold=st.floats(-4.0, 0.0))
def test_first_singular_sample_matches_the_exact_singular_values(seed, log_threshold):
    """The batched check finds the first Jacobian below the threshold, exactly as an SVD."""
    rng = np.random.default_rng(seed)
    N = 40
    U = np.linalg.qr(rng.normal(size=(N, 6, 6)))[0]
    V = np.linalg.qr(rng.normal(size=(N, 6, 6)))[0]
    S = np.sort(10.0 ** rng.uniform(-5.0, 0.5, size=(N, 6)), axis=1)[:, ::-1]
    J = U @ (S[:, :, None] * V)
    exact = np.linalg.svd(J, compute_uv=False)[:, -1]
    threshold = 10.0 ** log_threshold
    below = np.flatnonzero(exact < threshold)
    found = jp.first_singular_sample(J, threshold)
    if below.size == 0:
        assert found is None
    else:
        assert found is not None and found[0] == below[0]
        assert found[1] == pytest.approx(exact[below[0]], rel=1e-9, abs=1e-13 / exact[below[0]])
    # A threshold a hair above one sample's exact value catches that one (no slack; the
    # hair: the rounding of sigma_min from the eigenvalues of J^T J, ~eps |J|^2 / sigma).
    k = int(rng.integers(N))
    hair = 1e-9 * exact[k] + 1e-13 / exact[k]
    caught = jp.first_singular_sample(J[k:k + 1], exact[k] + hair)
    assert caught is not None and caught[0] == 0
    assert jp.first_singular_sample(J[k:k + 1], exact[k] - hair) is None


def test_first_singular_sample_counts_an_exactly_singular_jacobian():
    J = np.repeat(np.eye(6)[None], 3, axis=0)
    J[1, 5] = 0.0
    assert jp.first_singular_sample(J, 1e-3) == (1, 0.0)
    assert jp.first_singular_sample(J[:0], 1e-3) is None
    assert jp.first_singular_sample(J[[0, 2]], 1e-3) is None
