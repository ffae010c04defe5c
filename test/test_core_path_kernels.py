"""The compiled kernels of a CP plan: spline sampling and the IK pass (``core/path_kernels.py``).

Three kinds of checks: the trajectories are those of the numpy code the kernels replaced
(a golden file written by ``test/data/make_path_kernels_golden.py`` from that code), each
kernel against an independent formula (numpy's inverse, SVD, a round trip through the
Jacobian), and the handling of what a kernel cannot raise about (singular Jacobians,
unreachable branches, read-only inputs).
"""

import importlib
import math
import pathlib
import sys
import threading

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from cp_ptp_planner.core import path_kernels
from cp_ptp_planner.core.joint_path import to_joint_trajectory
from cp_ptp_planner.core.kinematics import RobotModel

DATA = pathlib.Path(__file__).resolve().parent / 'data'
sys.path.insert(0, str(DATA))
golden_cases = importlib.import_module('make_path_kernels_golden')


@pytest.fixture(scope='module')
def robot():
    return RobotModel.load('ur5')


@pytest.fixture(scope='module')
def golden():
    return np.load(DATA / 'path_kernels_golden.npz')


@pytest.fixture(scope='module')
def trajectories(robot):
    return golden_cases.cases(robot)


CASES = [f'{mode}-{kind}' for mode in ('moderate', 'limits', 'optimal')
         for kind in ('LIN', 'CIRC', 'spline-hermite', 'spline-bezier')]


@pytest.mark.parametrize('name', CASES)
def test_trajectories_are_those_of_the_numpy_code(golden, trajectories, name):
    jt = trajectories[name]
    duration, samples, min_sv, slowdown = golden[f'{name}/scalars']
    assert jt.times.size == samples
    assert jt.duration == pytest.approx(duration, rel=1e-12)
    assert jt.slowdown_factor == pytest.approx(slowdown, rel=1e-12)
    assert jt.min_singular_value == pytest.approx(min_sv, rel=1e-12)
    every = golden_cases.EVERY
    np.testing.assert_allclose(jt.positions[::every], golden[f'{name}/positions'],
                               rtol=0, atol=1e-10)
    np.testing.assert_allclose(jt.velocities[::every], golden[f'{name}/velocities'],
                               rtol=0, atol=1e-10)
    # The spline orientation's central difference amplifies last-bit changes (~1e-10).
    np.testing.assert_allclose(jt.accelerations[::every], golden[f'{name}/accelerations'],
                               rtol=0, atol=1e-8)


def test_closed_form_branches_are_those_of_the_numpy_code(robot, golden):
    ik = robot.analytic_ik
    P, R = golden['solve/P'], golden['solve/R']
    C = ik.solve(P, R, 0.3)
    ref = golden['solve/branches']
    assert C.shape == (P.shape[0], 8, 6)
    np.testing.assert_array_equal(np.isnan(C), np.isnan(ref))
    # Raw (unpolished) branches: near-singular poses amplify last-bit differences.
    np.testing.assert_allclose(C, ref, rtol=0, atol=1e-11)
    Qb, alt = ik.solve_branch(P, R, 5, 0.3)
    np.testing.assert_allclose(Qb, golden['solve_branch5/Q'], rtol=0, atol=1e-11)
    np.testing.assert_allclose(alt, golden['solve_branch5/alt'], rtol=0, atol=1e-11)
    np.testing.assert_array_equal(Qb, C[:, 5])


def test_closed_form_takes_read_only_and_strided_inputs(robot, golden):
    ik = robot.analytic_ik
    P = np.asfortranarray(golden['solve/P'][:7])
    R = golden['solve/R'][:7].copy()
    R.setflags(write=False)
    expected = golden['solve/branches'][:7]
    np.testing.assert_allclose(ik.solve(P, R, 0.3), expected, rtol=0, atol=1e-11)
    one = ik.solve(P[:1], R[:1], np.float64(0.3))     # a (1,) hint broadcast: read-only
    np.testing.assert_allclose(one, expected[:1], rtol=0, atol=1e-11)


def test_an_unreachable_pose_has_no_branch(robot):
    ik = robot.analytic_ik
    # Too far for the planar arm: q1 and q5 exist, the elbow does not.
    far = ik.solve(np.array([[5.0, 0.0, 0.3]]), np.eye(3)[None])
    assert np.all(np.isnan(far[..., 1:4])) and np.all(np.isfinite(far[..., [0, 4]]))
    # The wrist point on axis 1 (inside the cylinder the shoulder offset sweeps): no q1.
    inside = ik.solve((np.array([0.0, 0.0, 0.3]) - ik._c56_tip)[None], np.eye(3)[None])
    assert np.all(np.isnan(inside))


def _random_states(robot, seed, n):
    rng = np.random.default_rng(seed)
    Q = rng.uniform(robot.lower, robot.upper, (n, 6))
    QD = rng.uniform(-2.0, 2.0, (n, 6))
    QDD = rng.uniform(-5.0, 5.0, (n, 6))
    return Q, QD, QDD


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31 - 1))
def test_path_rates_invert_the_jacobian_and_its_rate(robot, seed):
    ik = robot.analytic_ik
    Q, QD, QDD = _random_states(robot, seed, 16)
    p, _, axes, points = ik.chain(Q)
    J_ref = ik.jacobian_from_chain(p, axes, points)
    twist = np.einsum('nij,nj->ni', J_ref, QD)
    accel = np.einsum('nij,nj->ni', J_ref, QDD) + ik.jacobian_rate_times(p, axes, points, QD)
    rates = ik.path_rates(p, axes, points, twist, accel)
    assert rates is not None
    J, J_inv, qd, qdd, bounds = rates
    np.testing.assert_array_equal(J, J_ref)
    sv = np.linalg.svd(J, compute_uv=False)
    well = sv[:, -1] > 1e-2           # a round trip is only as exact as J's condition
    np.testing.assert_allclose(J_inv[well], np.linalg.inv(J[well]), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(qd[well], QD[well], rtol=0, atol=1e-8)
    np.testing.assert_allclose(qdd[well], QDD[well], rtol=0, atol=1e-7)
    frobenius = 1.0 / np.sqrt(np.sum(np.linalg.inv(J) ** 2, axis=(1, 2)))
    np.testing.assert_allclose(bounds[:, 0], frobenius, rtol=1e-9)
    # |M^2|_F^(-1/4) = (sum sigma_i^-8)^(-1/8), between sigma_min / 6^(1/8) and sigma_min.
    np.testing.assert_allclose(bounds[:, 1], np.sum(sv ** -8.0, axis=1) ** -0.125, rtol=1e-9)
    assert np.all(bounds[:, 1] <= sv[:, -1] * (1.0 + 1e-12))
    assert np.all(bounds[:, 1] >= sv[:, -1] * 6.0 ** -0.125 * (1.0 - 1e-12))
    assert np.all(bounds[:, 0] <= bounds[:, 1] * (1.0 + 1e-12))


def test_path_rates_report_an_exactly_singular_jacobian(robot):
    ik = robot.analytic_ik
    Q, QD, _ = _random_states(robot, 3, 5)
    p, _, axes, points = ik.chain(Q)
    axes = axes.copy()
    points = points.copy()
    # A zero axis at sample 3: a zero Jacobian column, an exactly zero pivot.
    axes[3, 2] = 0.0
    twist = np.ones((5, 6))
    assert ik.path_rates(p, axes, points, twist, twist) is None
    assert ik.path_rates(p[:3], axes[:3], points[:3], twist[:3], twist[:3]) is not None


def test_the_pass_gives_up_on_a_singular_jacobian(robot, monkeypatch):
    ct = golden_cases.motions(robot, golden_cases.MODERATE)['LIN']
    expected = to_joint_trajectory(ct, robot, robot.home, 250.0)
    calls = []

    def singular(*args):
        calls.append(1)
        return None
    monkeypatch.setattr(robot.analytic_ik, 'path_rates', singular)
    # The Newton tracking answers instead: the same trajectory to its tolerance.
    jt = to_joint_trajectory(ct, robot, robot.home, 250.0)
    assert calls
    np.testing.assert_allclose(jt.positions, expected.positions, rtol=0, atol=1e-9)


def test_invert_matches_numpy_and_detects_zero_pivots():
    rng = np.random.default_rng(11)
    out = np.empty(36)
    work = np.empty(path_kernels.INVERT_WORK)
    for _ in range(50):
        A = rng.normal(size=(6, 6))
        assert path_kernels._invert(A.ravel().copy(), out, work)
        np.testing.assert_allclose(out.reshape(6, 6), np.linalg.inv(A), rtol=1e-9, atol=1e-10)
    A = rng.normal(size=(6, 6))
    A[:, 4] = 0.0
    assert not path_kernels._invert(A.ravel().copy(), out, work)
    # Equal rows leave an exactly zero pivot only when the arithmetic cancels exactly:
    # rows of small integers do.
    A = np.round(A * 4.0)
    A[5] = A[2]
    assert not path_kernels._invert(A.ravel().copy(), out, work)


def test_jacobian_rate_matches_a_finite_difference(robot):
    ik = robot.analytic_ik
    Q, QD, _ = _random_states(robot, 5, 8)
    h = 1e-6
    Jp = ik.jacobian(Q + h * QD)
    Jm = ik.jacobian(Q - h * QD)
    p, _, axes, points = ik.chain(Q)
    expected = np.einsum('nij,nj->ni', (Jp - Jm) / (2.0 * h), QD)
    np.testing.assert_allclose(ik.jacobian_rate_times(p, axes, points, QD), expected,
                               rtol=0, atol=1e-7)


def test_chain_matches_pinocchio(robot):
    Q, _, _ = _random_states(robot, 9, 40)
    p, R = robot.analytic_ik.fk(Q)
    p_ref, R_ref = robot.fk_batch(Q)
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(R, R_ref, rtol=0, atol=1e-12)
    # Any leading shape.
    p2, R2 = robot.analytic_ik.fk(Q.reshape(4, 10, 6))
    np.testing.assert_array_equal(p2.reshape(40, 3), p)
    np.testing.assert_array_equal(R2.reshape(40, 3, 3), R)


def test_kernels_are_compiled_at_import_and_release_the_gil():
    for name in ('ur_branches', 'poe_chain', 'jacobians', 'jacobian_rate_times',
                 'path_rates', 'spline_parameters', 'spline_derivatives', 'arc_lengths',
                 'row_searchsorted'):
        fn = getattr(path_kernels, name)
        assert len(fn.signatures) == 1, name
        assert fn.targetoptions['nogil'] is True, name


def test_plans_in_threads_give_the_same_trajectory(robot):
    ct = golden_cases.motions(robot, golden_cases.MODERATE)['spline-hermite']
    expected = to_joint_trajectory(ct, robot, robot.home, 250.0).positions
    results = [None] * 3

    def plan(i):
        results[i] = to_joint_trajectory(ct, robot, robot.home, 250.0).positions
    threads = [threading.Thread(target=plan, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    for r in results:
        np.testing.assert_array_equal(r, expected)


def test_wrap_is_numpys_remainder():
    for a in np.linspace(-10.0, 10.0, 81).tolist() + [math.pi, -math.pi, 3 * math.pi]:
        assert path_kernels._wrap(a) == (a + math.pi) % (2.0 * math.pi) - math.pi


def _splines():
    from cp_ptp_planner.core.paths import BezierSplinePath, HermiteSplinePath
    points = np.array([[0.0, 0.0, 0.0], [0.05, 0.1, 0.05], [-0.05, 0.2, 0.0],
                       [-0.1, 0.1, -0.1]])
    return HermiteSplinePath(points), BezierSplinePath(points, tau=1.2)


@pytest.mark.parametrize('which', [0, 1])
def test_spline_points_are_the_polynomials_at_the_inverted_parameters(which):
    from cp_ptp_planner.core.paths import bezier_point
    spline = _splines()[which]
    s = np.linspace(0.0, spline.length, 301)
    seg, u = spline.parameter_at(s)
    p, tangent, curvature = spline.derivatives(s)
    if spline.kind == 'bezier':
        expected = np.array([bezier_point(spline.control_points[k], x) for k, x in zip(seg, u)])
    else:
        c = spline._coeffs[seg]
        x = u[:, None]
        expected = c[:, 0] + x * (c[:, 1] + x * (c[:, 2] + x * c[:, 3]))
    np.testing.assert_allclose(p, expected, rtol=0, atol=1e-15)
    # The ends are the spline's first and last points exactly.
    np.testing.assert_array_equal(p[0], spline.waypoints[0])
    if spline.kind == 'hermite':
        np.testing.assert_array_equal(p[-1], spline.waypoints[-1])
    # Tangent and curvature from the power basis: p'/|p'| and p''_perp / |p'|^2.
    d1 = np.stack([spline.parameter_derivative(k, x, 1)[0] for k, x in zip(seg, u)])
    d2 = np.stack([spline.parameter_derivative(k, x, 2)[0] for k, x in zip(seg, u)])
    speed = np.linalg.norm(d1, axis=1)[:, None]
    np.testing.assert_allclose(tangent, d1 / speed, rtol=0, atol=1e-15)
    perp = d2 - np.sum(d2 * tangent, axis=1)[:, None] * tangent
    np.testing.assert_allclose(curvature, perp / speed ** 2, rtol=1e-12, atol=1e-12)


def test_spline_inversion_of_nan_and_out_of_range_lengths():
    spline = _splines()[0]
    seg, u = spline.parameter_at(np.array([np.nan, -1.0, 0.0, spline.length, 9.0]))
    assert seg[0] == spline.knots.size - 2 and math.isnan(u[0])
    np.testing.assert_array_equal(seg[1:], [0, 0, spline.knots.size - 2,
                                            spline.knots.size - 2])
    np.testing.assert_array_equal(u[1:], [0.0, 0.0, 1.0, 1.0])
