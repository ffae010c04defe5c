"""Tests of core.ik: the closed-form UR solver against Pinocchio and the numeric solver."""

import math
import pathlib

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner.core import ik as ik_module
from cp_ptp_planner.core.cartesian import CartesianLimits, plan_circ, plan_lin
from cp_ptp_planner.core.errors import InvalidInputError, SingularityError
from cp_ptp_planner.core.ik import batched_log3, IKOptions, nearest_turns
from cp_ptp_planner.core.joint_path import to_joint_trajectory
from cp_ptp_planner.core.kinematics import RobotModel

pytestmark = pytest.mark.timeout(300)

TOL = 1e-6  # m and rad: what a verified solution must meet
SLOW = CartesianLimits(0.25, 1.0, 0.5, 2.0)
_CACHE = {}


def robot(name, **kwargs):
    key = (name, tuple(sorted(kwargs.items())))
    if key not in _CACHE:
        _CACHE[key] = RobotModel.load(name, **kwargs)
    return _CACHE[key]


def random_q(model, count, seed):
    rng = np.random.default_rng(seed)
    return model.lower + rng.random((count, model.n_joints)) * (model.upper - model.lower)


def angle_distance(a, b):
    """Largest joint difference modulo whole turns."""
    return np.abs((np.asarray(a) - np.asarray(b) + math.pi) % (2 * math.pi) - math.pi).max(-1)


def pinocchio_errors(model, Q, P, R):
    """FK errors of configurations ``Q`` (``(N, 6)``) from poses ``(P, R)``, Pinocchio."""
    Pq, Rq = model.fk_batch(Q)
    e_p = np.linalg.norm(Pq - P, axis=1)
    e_r = np.array([np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(R, Rq)])
    return e_p, e_r


# ------------------------------------------------------------------------- shape

@pytest.mark.parametrize('name,expected', [('ur3', True), ('ur5', True), ('ur10', True),
                                           ('z1', True), ('panda', False),
                                           ('xarm7', False)])
def test_closed_form_exists_for_the_ur_shape_only(name, expected):
    assert (robot(name).analytic_ik is not None) == expected


def test_closed_form_needs_all_six_joints():
    model = robot('ur5', joint_names=('shoulder_pan_joint', 'wrist_3_joint'))
    assert model.analytic_ik is None
    assert model.ik(model.fk([0.3, 0.2]), np.zeros(2)).solver == 'numeric'


def test_geometry_is_read_from_the_model():
    # UR5 numbers (m) appear in the axes and points; nothing of them is typed in the code.
    ik = robot('ur5').analytic_ik
    np.testing.assert_allclose(ik.axes[0], [0, 0, 1], atol=1e-9)
    for i in (1, 2, 3):
        assert abs(abs(ik.axes[i] @ ik.axes[1]) - 1.0) < 1e-12
    # Shoulder height d1 = 0.089159, upper arm 0.425, forearm 0.39225.
    assert ik.points[1][2] == pytest.approx(0.089159, abs=1e-9)
    assert ik._n2 == pytest.approx(0.425, abs=1e-9)
    assert ik._n3 == pytest.approx(0.39225, abs=1e-9)
    # The UR10 has other lengths: the same code reads them.
    ur10 = robot('ur10').analytic_ik
    assert ur10._n2 == pytest.approx(0.612, abs=1e-9)
    assert ur10._n3 == pytest.approx(0.5723, abs=1e-9)


@pytest.mark.parametrize('name,kwargs', [('ur5', {}), ('ur5', {'base_frame': 'base'}),
                                         ('ur3', {}), ('z1', {})])
def test_product_of_exponentials_matches_pinocchio(name, kwargs):
    model = robot(name, **kwargs)
    ik = model.analytic_ik
    Q = random_q(model, 50, 3)
    rng = np.random.default_rng(4)
    QD = rng.uniform(-2.0, 2.0, Q.shape)
    P, R = ik.fk(Q)
    P_ref, R_ref = model.fk_batch(Q)
    np.testing.assert_allclose(P, P_ref, atol=1e-12)
    np.testing.assert_allclose(R, R_ref, atol=1e-12)
    p, _, axes, points = ik.chain(Q)
    J = ik.jacobian_from_chain(p, axes, points)
    Jdq = ik.jacobian_rate_times(p, axes, points, QD)
    data = model.model.createData()
    bR = model._bRo   # Pinocchio's world axes -> base axes
    for k in range(len(Q)):
        np.testing.assert_allclose(J[k], model.jacobian(Q[k]), atol=1e-12)
        pin.computeJointJacobiansTimeVariation(model.model, data, Q[k], QD[k])
        dJ = pin.getFrameJacobianTimeVariation(model.model, data, model.tip_frame_id,
                                               pin.LOCAL_WORLD_ALIGNED)
        expected = np.concatenate((bR @ (dJ[:3] @ QD[k]), bR @ (dJ[3:] @ QD[k])))
        np.testing.assert_allclose(Jdq[k], expected, atol=1e-11)


# ------------------------------------------------------------------------- branches

def test_ten_thousand_ur5_poses_every_branch_verified_and_the_true_one_found():
    model = robot('ur5')
    ik = model.analytic_ik
    Q = random_q(model, 10_000, 2024)
    P, R = model.fk_batch(Q)
    C = ik.solve(P, R)                                   # raw, no Newton polish
    assert C.shape == (10_000, 8, 6)
    finite = np.all(np.isfinite(C), axis=2)
    assert finite.sum(axis=1).min() >= 2                 # a reachable pose has branches
    # The configuration the pose came from is one of the branches (modulo whole turns).
    dist = np.where(finite, angle_distance(C, Q[:, None]), np.inf)
    assert dist.min(axis=1).max() < 1e-8
    # Every branch is a solution: Pinocchio's FK of it is the pose.
    rows, branches = np.nonzero(finite)
    e_p, e_r = pinocchio_errors(model, C[rows, branches], P[rows], R[rows])
    assert e_p.max() < 1e-9 and e_r.max() < 1e-9
    # The branches are distinct solutions (no branch counted twice away from singular
    # poses).
    for k in range(0, 10_000, 97):
        sols = C[k][finite[k]]
        if model.manipulability(Q[k]) > 1e-2:
            gaps = [angle_distance(a, b) for i, a in enumerate(sols) for b in sols[i + 1:]]
            assert min(gaps) > 1e-6


def test_numeric_solutions_from_random_seeds_are_analytic_branches():
    # The same set of solutions: whatever the numeric solver converges to from random
    # seeds is one of the closed-form branches, on 10,000 random poses.
    model = robot('ur5')
    ik = model.analytic_ik
    Q = random_q(model, 10_000, 77)
    seeds = random_q(model, 10_000, 78)
    P, R = model.fk_batch(Q)
    C = ik.solve(P, R)
    numeric = IKOptions(analytic=False, max_restarts=0)
    matched = solved = 0
    branches_hit = set()
    for k in range(10_000):
        res = model.ik(pin.SE3(R[k], P[k]), seeds[k], numeric)
        if not res.success:
            continue
        solved += 1
        assert res.solver == 'numeric'
        d = np.where(np.all(np.isfinite(C[k]), axis=1), angle_distance(C[k], res.q), np.inf)
        b = int(np.argmin(d))
        matched += d[b] < 1e-5
        branches_hit.add(b)
    assert solved > 4_000       # about half of the single attempts converge
    assert matched == solved
    assert branches_hit == set(range(8))


# ------------------------------------------------------------------------- RobotModel.ik

@pytest.mark.parametrize('name', ['ur3', 'ur5', 'ur10'])
def test_ik_is_closed_form_verified_and_inside_the_limits(name):
    model = robot(name)
    for q in random_q(model, 200, 5):
        target = model.fk(q)
        res = model.ik(target, model.home)
        assert res.success and res.solver == 'analytic' and res.restarts == 0
        assert model.within_limits(res.q)
        pose = model.fk(res.q)
        assert np.linalg.norm(pose.translation - target.translation) <= TOL
        assert np.linalg.norm(pin.log3(target.rotation.T @ pose.rotation)) <= TOL
        # Nearest the seed: the configuration the pose came from is no nearer.
        true = nearest_turns(q, model.home, model.lower, model.upper, model._revolute)
        assert np.linalg.norm(res.q - model.home) <= np.linalg.norm(true - model.home) + 1e-9


def test_ik_closed_form_is_verified_in_a_base_frame_other_than_the_world():
    # The check compares Pinocchio's tip with the target in the model's world frame: the
    # target given in a rotated base frame is moved there first (else every closed-form
    # answer would fail the check and the numeric solver answer).
    model = robot('ur5', base_frame='base')
    assert not model._base_is_world
    rng = np.random.default_rng(24)
    for q in random_q(model, 100, 25):
        target = model.fk(q)
        for seed in (model.home, np.clip(q + rng.uniform(-0.01, 0.01, 6), model.lower,
                                         model.upper)):
            res = model.ik(target, seed)
            assert res.success and res.solver == 'analytic'
            pose = model.fk(res.q)
            assert np.linalg.norm(pose.translation - target.translation) <= TOL
            assert np.linalg.norm(pin.log3(target.rotation.T @ pose.rotation)) <= TOL
            assert max(res.position_error, res.orientation_error) <= TOL


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
       st.lists(st.floats(-0.3, 0.3), min_size=6, max_size=6))
def test_ik_round_trip_property_ur5(fractions, offset):
    # Round trip from a seed near the solution: the closed form returns that solution.
    model = robot('ur5')
    q = 0.5 * np.array(fractions) * (model.upper - model.lower) * 0.9
    seed = np.clip(q + np.array(offset) * 0.01, model.lower, model.upper)
    res = model.ik(model.fk(q), seed)
    assert res.success and res.solver == 'analytic'
    assert model.within_limits(res.q)
    if model.manipulability(q) > 1e-3:
        np.testing.assert_allclose(res.q, q, atol=1e-6)
    pose = model.fk(res.q)
    target = model.fk(q)
    assert np.linalg.norm(pose.translation - target.translation) <= TOL
    assert np.linalg.norm(pin.log3(target.rotation.T @ pose.rotation)) <= TOL


def test_ik_at_the_wrist_singularity_keeps_the_seed_wrist():
    # wrist_2 at 0: wrist_3 turns about an axis parallel to the three middle joints, so
    # its angle is not fixed by the pose; the closed form keeps the seed's and solves
    # the others for it.
    model = robot('ur5')
    q = model.home.copy()
    q[4] = 0.0
    seed = q.copy()
    seed[5] += 0.3
    res = model.ik(model.fk(q), seed)
    assert res.success and res.solver == 'analytic'
    assert res.q[5] == pytest.approx(seed[5], abs=1e-9)
    assert res.q[4] == pytest.approx(0.0, abs=1e-9)
    assert max(res.position_error, res.orientation_error) <= 1e-12


def test_ik_wrap_choice_stays_inside_narrowed_limits():
    model = RobotModel.load('ur5')
    model.lower = model.lower.copy()
    model.upper = model.upper.copy()
    model.lower[0], model.upper[0] = 0.5, 2.0 * math.pi
    q = model.home.copy()
    q[0] = 1.0
    # Seed near -pi (outside): the copy inside the limits (1.0, not 1 - 2 pi) is chosen.
    seed = q.copy()
    seed[0] = 1.0 - 2 * math.pi + 0.1
    res = model.ik(model.fk(q), seed)
    assert res.success and res.solver == 'analytic'
    assert res.q[0] == pytest.approx(1.0, abs=1e-9)
    # Seed near 1 + 2 pi: that copy is beyond the upper limit; the nearest solution
    # inside the limits is no farther than 1.0 (here another shoulder branch).
    seed[0] = 1.0 + 2 * math.pi - 0.2
    res = model.ik(model.fk(q), seed)
    assert res.solver == 'analytic' and model.within_limits(res.q)
    assert np.linalg.norm(res.q - seed) <= np.linalg.norm(q - seed) + 1e-9
    assert max(res.position_error, res.orientation_error) <= TOL


@pytest.mark.parametrize('name,kwargs', [('ur5', {}), ('ur5', {'base_frame': 'base'}),
                                         ('panda', {})])
def test_tip_errors_are_the_distance_and_angle_of_log6(name, kwargs):
    # The float errors of the closed-form verification are the tip's distance and
    # rotation angle from the target, as Pinocchio's log6 of bMdes^-1 bMtip gives them,
    # from 1e-9 to 3 rad and m (also when the base frame is not the world frame).
    model = robot(name, **kwargs)
    assert model._base_is_world == (not kwargs)
    rng = np.random.default_rng(21)
    for q, scale in zip(random_q(model, 300, 22), np.geomspace(1e-9, 3.0, 300)):
        twist = rng.normal(size=6)
        twist[:3] *= scale / np.linalg.norm(twist[:3])
        twist[3:] *= scale / np.linalg.norm(twist[3:])
        target = model.fk(q) * pin.exp6(pin.Motion(twist))
        _, _, H = ik_module._parse_target(model, target)
        e_p, e_r = ik_module._tip_errors(model, q, H)
        dM = target.actInv(model.fk(q))
        assert e_p == pytest.approx(np.linalg.norm(dM.translation), rel=1e-9, abs=1e-15)
        assert e_r == pytest.approx(np.linalg.norm(pin.log3(dM.rotation)), rel=1e-9,
                                    abs=1e-14)


@settings(max_examples=80, deadline=None)
@given(st.floats(0.0, math.pi), st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
       st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3))
def test_tip_errors_over_every_rotation_angle_property(angle, axis, offset):
    # The angle from 0 to pi (where sin(theta / 2) reaches 1), the offset any direction.
    model = robot('ur5')
    w = np.array(axis)
    if np.linalg.norm(w) < 1e-3:
        w = np.array([0.0, 0.0, 1.0])
    w /= np.linalg.norm(w)
    q = model.home + 0.3
    tip = model.fk(q)
    target = pin.SE3(tip.rotation @ pin.exp3(angle * w), tip.translation + np.array(offset))
    e_p, e_r = ik_module._tip_errors(model, q, target.homogeneous)
    assert e_p == pytest.approx(np.linalg.norm(offset), rel=1e-12, abs=1e-15)
    assert e_r == pytest.approx(angle, rel=1e-9, abs=1e-7 if angle > 3.1 else 1e-14)


def test_verification_applies_each_tolerance_to_its_error():
    # Joint 1 turned by 1e-5 rad moves the tip by ~1e-5 m (r > 0.1 m) and turns it by
    # 1e-5 rad; the last joint (its axis through the tip) turns it only.
    model = robot('ur5')
    q = random_q(model, 1, 23)[0]
    target = model.fk(q)
    world = target.homogeneous
    base_q = q.copy()

    def verified(dq, **tolerances):
        return ik_module._verified(model, base_q + dq, world, IKOptions(**tolerances), 0)

    turn1, turn6 = np.eye(6)[0] * 1e-5, np.eye(6)[5] * 1e-5
    assert verified(turn1, position_tolerance=1e-6, orientation_tolerance=1.0) is None
    assert verified(turn1, position_tolerance=1.0, orientation_tolerance=1e-6) is None
    res = verified(turn1, position_tolerance=1e-3, orientation_tolerance=1e-3)
    assert res.success and res.solver == 'analytic' and 1e-6 < res.position_error < 1e-3
    assert res.orientation_error == pytest.approx(1e-5, rel=1e-6)
    dM = target.actInv(model.fk(base_q + turn1))
    assert res.residual == pytest.approx(np.linalg.norm(pin.log6(dM).vector), rel=1e-9)
    assert verified(turn6, position_tolerance=1e-9, orientation_tolerance=1e-6) is None
    res = verified(turn6, position_tolerance=1e-9, orientation_tolerance=2e-5)
    assert res.position_error < 1e-9
    assert res.orientation_error == pytest.approx(1e-5, rel=1e-6)
    assert verified(np.zeros(6)).orientation_error < 1e-12


def test_ik_falls_back_to_numeric_when_verification_fails(monkeypatch):
    model = RobotModel.load('ur5')
    target = model.fk(random_q(model, 1, 8)[0])
    good = model.ik(target, model.home)
    assert good.solver == 'analytic'
    # A closed form that is off by 1e-3 rad in every joint fails the FK check (both the
    # compiled one-pose kernel and the arrays).
    calls = []

    def off(H, seed, lower, upper, geometry, out):
        calls.append(1)
        out[:] = good.q + 1e-3
        return ik_module.ik_kernels.FOUND
    monkeypatch.setattr(ik_module.ik_kernels, 'ur_nearest', off)
    solve = model.analytic_ik.solve
    monkeypatch.setattr(model.analytic_ik, 'solve', lambda P, R, q6=0.0: solve(P, R, q6) + 1e-3)
    monkeypatch.setattr(model.analytic_ik, 'polish',
                        lambda Q, P, R, steps=3, chain=None: (
                            Q, 0, np.full(Q.shape[:-1], 1e-3), np.full(Q.shape[:-1], 1e-3),
                            None))
    res = model.ik(target, model.home)
    assert calls == [1]
    assert res.success and res.solver == 'numeric'
    pose = model.fk(res.q)
    assert np.linalg.norm(pose.translation - target.translation) <= TOL


def test_ik_options_analytic_flag():
    model = robot('ur5')
    target = model.fk(random_q(model, 1, 9)[0])
    assert model.ik(target, model.home, IKOptions(analytic=False)).solver == 'numeric'
    with pytest.raises(InvalidInputError, match='analytic must be True or False'):
        IKOptions(analytic='yes')


# ------------------------------------------------------------------------- helpers

def test_nearest_turns_formula():
    lower = np.array([-2 * math.pi, -1.0, -2 * math.pi])
    upper = np.array([2 * math.pi, 1.0, 0.0])
    revolute = np.array([True, True, False])
    q = np.array([-0.5, 0.2, -5.0])
    seed = np.array([6.0, 6.0, 3.0])
    out = nearest_turns(q, seed, lower, upper, revolute)
    # Joint 0: -0.5 + 2 pi is nearest 6.0 and inside; joint 1: 0.2 + 2 pi is outside
    # [-1, 1], so 0.2 stays; joint 2 is prismatic: never shifted.
    np.testing.assert_allclose(out, [2 * math.pi - 0.5, 0.2, -5.0])
    # The nearest copy beyond the limit: one turn back (0.4 + 2 pi > 2 pi).
    assert nearest_turns(np.array([0.4, 0.0, 0.0]), seed, lower, upper,
                         revolute)[0] == pytest.approx(0.4)
    # Batched: the same per row.
    np.testing.assert_allclose(nearest_turns(np.stack([q, q]), seed, lower, upper,
                                             revolute)[1], out)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
    lambda v: np.linalg.norm(v) > 1e-3), st.floats(0.0, 3.0))
def test_batched_log3_matches_pinocchio(axis, angle):
    w = np.array(axis) / np.linalg.norm(axis) * angle
    R = pin.exp3(w)
    np.testing.assert_allclose(batched_log3(R[None])[0], pin.log3(R), atol=1e-12)


# ------------------------------------------------------------------------- along paths

@pytest.mark.parametrize('kind', ['lin', 'circ'])
def test_closed_form_tracking_equals_newton_tracking(kind):
    model = robot('ur5')
    start = model.fk(model.home)
    goal = pin.SE3(pin.exp3(np.array([0.2, 0.1, 0.0])) @ start.rotation,
                   start.translation + np.array([-0.1, 0.2, -0.05]))
    if kind == 'lin':
        ct = plan_lin(start, goal, SLOW)
    else:
        ct = plan_circ(start, start.translation + np.array([-0.02, 0.12, 0.04]), goal,
                       SLOW)
    closed = to_joint_trajectory(ct, model, model.home, 250.0)
    newton = to_joint_trajectory(ct, model, model.home, 250.0,
                                 ik_options=IKOptions(analytic=False))
    np.testing.assert_allclose(closed.times, newton.times)
    np.testing.assert_allclose(closed.positions, newton.positions, atol=1e-8)
    np.testing.assert_allclose(closed.velocities, newton.velocities, atol=1e-8)
    np.testing.assert_allclose(closed.accelerations, newton.accelerations, atol=1e-6)
    assert closed.max_path_deviation < 1e-9
    np.testing.assert_allclose(closed.positions[0], model.home, atol=1e-9)


@pytest.mark.parametrize('name,kwargs', [('ur3', {}), ('ur10', {}), ('z1', {}),
                                         ('ur5', {'base_frame': 'base'})])
def test_closed_form_tracking_on_other_arms_and_frames(name, kwargs, monkeypatch):
    model = RobotModel.load(name, **kwargs)
    start = model.fk(model.home)
    goal = pin.SE3(pin.exp3(np.array([0.1, 0.05, 0.0])) @ start.rotation,
                   start.translation + np.array([-0.03, 0.05, -0.02]))
    ct = plan_lin(start, goal, SLOW)
    used = []
    branch = model.analytic_ik.solve_branch
    monkeypatch.setattr(model.analytic_ik, 'solve_branch',
                        lambda *args: used.append(1) or branch(*args))
    closed = to_joint_trajectory(ct, model, model.home, 250.0)
    newton = to_joint_trajectory(ct, model, model.home, 250.0,
                                 ik_options=IKOptions(analytic=False))
    assert used == [1] * closed.rounds       # every IK pass in closed form
    np.testing.assert_allclose(closed.positions, newton.positions, atol=1e-8)
    np.testing.assert_allclose(closed.accelerations, newton.accelerations, atol=1e-6)


def test_closed_form_tracking_is_used_and_falls_back(monkeypatch):
    model = RobotModel.load('ur5')
    start = model.fk(model.home)
    ct = plan_lin(start, pin.SE3(start.rotation, start.translation + [0.0, 0.1, 0.0]), SLOW)
    calls = []
    solve, branch = model.analytic_ik.solve, model.analytic_ik.solve_branch

    def counting_solve(P, R, q6=0.0):
        calls.append(('all', len(P)))
        return solve(P, R, q6)

    def counting_branch(P, R, b, q6=0.0):
        calls.append(('branch', len(P)))
        return branch(P, R, b, q6)
    monkeypatch.setattr(model.analytic_ik, 'solve', counting_solve)
    monkeypatch.setattr(model.analytic_ik, 'solve_branch', counting_branch)
    jt = to_joint_trajectory(ct, model, model.home, 250.0)
    # The followed branch of all samples at once (the first sample's branches are
    # computed in plain floats).
    assert calls == [('branch', jt.times.size)]

    # A closed form whose branch ends half way (NaN): Newton tracking takes over and
    # gives the same trajectory.
    def broken(P, R, b, q6=0.0):
        Q, alt = branch(P, R, b, q6)
        Q[len(P) // 2:] = np.nan
        return Q, alt
    monkeypatch.setattr(model.analytic_ik, 'solve_branch', broken)
    again = to_joint_trajectory(ct, model, model.home, 250.0)
    newton = to_joint_trajectory(ct, model, model.home, 250.0,
                                 ik_options=IKOptions(analytic=False))
    np.testing.assert_allclose(again.positions, jt.positions, atol=1e-8)
    np.testing.assert_array_equal(again.positions, newton.positions)


def test_one_pose_branches_are_the_array_branches():
    model = robot('ur10')
    ik = model.analytic_ik
    Q = random_q(model, 200, 13)
    P, R = model.fk_batch(Q)
    C = ik.solve(P, R)
    for k in range(200):
        one = ik._one.branches(P[k].tolist(), R[k].tolist(), 0.0)
        ok = np.all(np.isfinite(C[k]), axis=1)
        np.testing.assert_array_equal(np.all(np.isfinite(one), axis=1), ok)
        assert angle_distance(one[ok], C[k][ok]).max() < 1e-12


@pytest.mark.parametrize('name', ['ur3', 'ur5'])
def test_one_pose_nearest_is_the_nearest_of_all_branches(name):
    # The pruned branch-by-branch search returns what an exhaustive search of the array
    # solutions (each joint at its nearest copy inside the limits) returns.
    model = robot(name)
    ik = model.analytic_ik
    rng = np.random.default_rng(14)
    lower, upper = model.lower, model.upper
    for q in random_q(model, 150, 15):
        target = model.fk(q)
        for seed in (model.home, np.clip(q + rng.uniform(-0.01, 0.01, 6), lower, upper),
                     random_q(model, 1, int(rng.integers(1000)))[0]):
            got = ik._one.nearest(target.translation.tolist(), target.rotation.tolist(),
                                  seed.tolist(), lower.tolist(), upper.tolist())
            C = nearest_turns(ik.solve(target.translation[None], target.rotation[None],
                                       seed[5])[0], seed, lower, upper, model._revolute)
            inside = np.all((C >= lower) & (C <= upper), axis=1)
            d = np.where(inside, np.sum((C - seed) ** 2, axis=1), np.inf)
            np.testing.assert_allclose(got, C[np.argmin(d)], atol=1e-9)


def test_solve_branch_is_the_branch_of_solve_and_bounds_the_others():
    model = robot('ur5')
    ik = model.analytic_ik
    Q = random_q(model, 300, 12)
    P, R = model.fk_batch(Q)
    C = ik.solve(P, R)
    for b in range(8):
        Qb, alt = ik.solve_branch(P, R, b)
        np.testing.assert_array_equal(Qb, C[:, b])
        # The alternatives are the first joint where each other branch differs.
        for col, (flip, joint) in enumerate(((4, 0), (2, 4), (1, 2))):
            other = C[:, b ^ flip, joint]
            ok = np.isfinite(other)
            assert angle_distance(alt[ok, col, None], other[ok, None]).max() < 1e-12


def test_branch_flip_of_the_closed_form_hands_over_to_newton():
    # Through the wrist singularity the followed branch turns back (wrist_2 mirrors) and
    # another branch becomes nearest: Newton tracking takes over and reports the
    # singularity with its time, as it always did.
    model = robot('ur5')
    qa, qb = model.home.copy(), model.home.copy()
    qa[4], qb[4] = 0.1, -0.1
    ct = plan_lin(model.fk(qa), model.fk(qb), SLOW)
    with pytest.raises(SingularityError, match=r'singular.*t=\d') as closed:
        to_joint_trajectory(ct, model, qa, 250.0)
    with pytest.raises(SingularityError) as newton:
        to_joint_trajectory(ct, model, qa, 250.0, ik_options=IKOptions(analytic=False))
    assert str(closed.value) == str(newton.value)


# ------------------------------------------------------------------ seven joints (Panda)

@pytest.mark.parametrize('name,kwargs,expected', [
    ('panda', {}, True), ('xarm7', {}, False), ('ur5', {}, False), ('z1', {}, False),
    ('panda', {'joint_names': tuple(f'panda_joint{i}' for i in range(1, 7))}, False)])
def test_spherical_shoulder_closed_form_exists_for_the_panda_shape_only(name, kwargs,
                                                                        expected):
    model = robot(name, **kwargs)
    assert (model.spherical_shoulder_ik is not None) is expected


def test_spherical_shoulder_geometry_is_read_from_the_model():
    ik = robot('panda').spherical_shoulder_ik
    # Franka's kinematics: the shoulder point at d1 = 0.333 m above the base, the wrist
    # point (axes 5, 6) at q = 0 at x = a4 - a5 = 0.088 m, z = d1 + d3 + d5 = 1.033 m.
    np.testing.assert_allclose(ik.shoulder, [0.0, 0.0, 0.333], atol=1e-9)
    np.testing.assert_allclose(ik.wrist, [0.0, 0.0, 1.033], atol=1e-9)
    np.testing.assert_allclose(np.abs(ik.axes[:, 2]), [1, 0, 1, 0, 1, 0, 1], atol=1e-9)


def test_ten_thousand_panda_poses_every_branch_verified_and_the_true_one_found():
    model = robot('panda')
    ik = model.spherical_shoulder_ik
    Q = random_q(model, 10_000, 2025)
    P, R = model.fk_batch(Q)
    rows, C, counts = [], [], []
    for k in range(len(Q)):
        found = ik.branches(P[k].tolist(), R[k].tolist(), Q[k, 6])
        counts.append(len(found))
        assert len({b for b, _ in found}) == len(found)
        rows += [k] * len(found)
        C += [q for _, q in found]
    rows, C = np.array(rows), np.array(C)
    assert min(counts) >= 4                  # both wrist and both shoulder solutions
    assert np.all(C[:, 6] == Q[rows, 6])     # the last joint is held
    # The configuration the pose came from is one of the branches.
    dist = angle_distance(C, Q[rows])
    best = np.full(len(Q), np.inf)
    np.minimum.at(best, rows, dist)
    assert best.max() < 1e-8
    # Every branch is a solution: Pinocchio's FK of it is the pose.
    e_p, e_r = pinocchio_errors(model, C, P[rows], R[rows])
    assert e_p.max() < 1e-9 and e_r.max() < 1e-9


def test_numeric_panda_solutions_are_closed_form_branches():
    # The same solution set: whatever the numeric solver converges to from random seeds,
    # with its q7, is one of the closed-form branches at that q7, on 10,000 random poses.
    model = robot('panda')
    ik = model.spherical_shoulder_ik
    Q = random_q(model, 10_000, 91)
    seeds = random_q(model, 10_000, 92)
    P, R = model.fk_batch(Q)
    numeric = IKOptions(analytic=False, max_restarts=0)
    matched = solved = 0
    hit = set()
    for k in range(10_000):
        res = model.ik(pin.SE3(R[k], P[k]), seeds[k], numeric)
        if not res.success:
            continue
        solved += 1
        assert res.solver == 'numeric'
        found = ik.branches(P[k].tolist(), R[k].tolist(), float(res.q[6]), res.q.tolist())
        d = [angle_distance(q, res.q) for _, q in found]
        b = int(np.argmin(d))
        matched += d[b] < 1e-5
        hit.add(found[b][0])
    assert solved > 3_000
    assert matched == solved
    assert hit == set(range(8))


def _brute_nearest(model, target, seed, q7):
    """Nearest branch at q7 inside the limits, from every branch (None: none)."""
    ik = model.spherical_shoulder_ik
    best, best_d = None, math.inf
    for _, q in ik.branches(target.translation.tolist(), target.rotation.tolist(), q7,
                            seed.tolist()):
        q = nearest_turns(np.array(q), seed, model.lower, model.upper, model._revolute)
        if model.within_limits(q) and np.sum((q - seed) ** 2) < best_d:
            best, best_d = q, np.sum((q - seed) ** 2)
    return best


@pytest.mark.parametrize('warm', [False, True])
def test_panda_ik_is_closed_form_verified_and_nearest(warm):
    model = robot('panda')
    rng = np.random.default_rng(13)
    analytic = stepped = 0
    for q in random_q(model, 300, 14):
        seed = (np.clip(q + rng.uniform(-0.01, 0.01, 7), model.lower, model.upper) if warm
                else model.home)
        target = model.fk(q)
        res = model.ik(target, seed)
        assert res.success and model.within_limits(res.q)
        pose = model.fk(res.q)
        assert np.linalg.norm(pose.translation - target.translation) <= TOL
        assert np.linalg.norm(pin.log3(target.rotation.T @ pose.rotation)) <= TOL
        if warm:
            # The solution near the seed (the numeric attempt from the seed answers when
            # holding q7 would move the others far).
            np.testing.assert_allclose(res.q, q, atol=0.15)
        if res.solver != 'analytic':
            continue
        analytic += 1
        assert res.iterations == 0 and res.restarts == 0
        # The last joint is held at the seed's angle when a branch there is inside the
        # limits; the answer is then the nearest such branch.
        expected = _brute_nearest(model, target, seed, seed[6])
        if expected is not None:
            assert res.q[6] == seed[6]
            np.testing.assert_allclose(res.q, expected, atol=1e-9)
        else:
            ik = model.spherical_shoulder_ik
            tried = list(ik.q7_candidates(seed[6], model.lower[6], model.upper[6]))
            assert res.q[6] in tried[1:]
            stepped += 1
    assert analytic > 250
    if not warm:
        assert stepped > 0                        # from home q7 often has to move


def test_panda_ik_without_a_branch_at_the_seed_q7_takes_a_near_numeric_answer_first(
        monkeypatch):
    # Warm seeds whose q7 has no branch inside the limits: the numeric attempt from the
    # seed answers, without stepping q7, when it is nearer than Q7_STEP (every answer at
    # a stepped q7 is at least that far); the answer is the nearer of the attempt and the
    # first verified stepped branch, as when both are computed.
    model = RobotModel.load('panda')
    ik = model.spherical_shoulder_ik
    lower, upper = model.lower.tolist(), model.upper.tolist()
    stepped = []
    candidates = ik.q7_candidates
    kernel = ik_module.ik_kernels.panda_nearest

    def recording(H, seed, lower, upper, geometry, q7, step, tries, start, stop, out):
        if start > 0:
            stepped.append(start)     # a q7 other than the seed's is tried
        return kernel(H, seed, lower, upper, geometry, q7, step, tries, start, stop, out)
    monkeypatch.setattr(ik_module.ik_kernels, 'panda_nearest', recording)
    cases = shortcut = 0
    for generator in (30, 31, 32, 33):
        rng = np.random.default_rng(generator)
        Q = random_q(model, 200, int(rng.integers(1000)))
        S = np.clip(Q + rng.uniform(-0.01, 0.01, Q.shape), model.lower, model.upper)
        for q, seed in zip(Q, S):
            target = model.fk(q)
            P, R = target.translation.tolist(), target.rotation.tolist()
            if ik.nearest(P, R, seed.tolist(), lower, upper, seed[6]) is not None:
                continue
            cases += 1
            del stepped[:]
            res = model.ik(target, seed)
            assert res.success and model.within_limits(res.q)
            attempt = model.ik(target, seed, IKOptions(analytic=False, max_restarts=0))
            held = None
            for q7 in list(candidates(seed[6], model.lower[6], model.upper[6]))[1:]:
                held = ik.nearest(P, R, seed.tolist(), lower, upper, q7)
                if held is not None:
                    break
            d_attempt = np.linalg.norm(attempt.q - seed) if attempt.success else np.inf
            d_held = np.linalg.norm(np.array(held) - seed) if held is not None else np.inf
            assert d_held >= ik.Q7_STEP
            if d_attempt < ik.Q7_STEP:
                shortcut += 1
                assert not stepped and res.solver == 'numeric'
                np.testing.assert_array_equal(res.q, attempt.q)
            else:
                assert stepped
            assert np.linalg.norm(res.q - seed) <= min(d_attempt, d_held) + 1e-9
    assert cases >= 4 and shortcut >= 2, (cases, shortcut)


def test_q7_candidates_step_away_from_the_seed_inside_the_limits():
    ik = robot('panda').spherical_shoulder_ik
    got = list(ik.q7_candidates(0.1, -1.0, 1.0))
    step = ik.Q7_STEP
    assert step == 0.25 and ik.Q7_TRIES == 25
    # 0.1 + 4 steps is beyond the upper limit: the lower side goes on alone.
    assert got == pytest.approx([0.1, 0.35, -0.15, 0.6, -0.4, 0.85, -0.65, -0.9])
    got = list(ik.q7_candidates(0.0, -5.0, 5.0))
    assert got[:9] == pytest.approx([0.0, 0.25, -0.25, 0.5, -0.5, 0.75, -0.75, 1.0, -1.0])
    assert len(got) == 25 and got[-2:] == pytest.approx([3.0, -3.0])
    # Clamped into the limits, then only the side that has room.
    got = list(ik.q7_candidates(5.0, -1.0, 1.0))
    assert got[0] == 1.0 and got[1:3] == pytest.approx([1.0 - step, 1.0 - 2 * step])
    assert list(ik.q7_candidates(0.0, -0.1, 0.1)) == [0.0]


def test_panda_ik_falls_back_to_numeric_when_verification_fails(monkeypatch):
    model = RobotModel.load('panda')
    target = model.fk(random_q(model, 1, 8)[0])
    good = model.ik(target, model.home)
    assert good.solver == 'analytic'
    tried = []

    def off(H, seed, lower, upper, geometry, q7, step, tries, start, stop, out):
        # Every q7 value has a branch, 1e-3 rad off in every joint.
        count = ik_module.ik_kernels.panda_q7_values(q7, lower[6], upper[6], step,
                                                     np.empty(tries))
        if start >= min(stop, count):
            return ik_module.ik_kernels.NONE
        tried.append(start)
        out[:7] = np.clip(good.q + 1e-3, model.lower, model.upper)
        out[7] = 0.0
        return start
    monkeypatch.setattr(ik_module.ik_kernels, 'panda_nearest', off)
    res = model.ik(target, model.home)
    values = model.spherical_shoulder_ik.q7_candidates(model.home[6], model.lower[6],
                                                       model.upper[6])
    assert tried == list(range(len(values))) and len(values) > 10
    assert res.success and res.solver == 'numeric'
    pose = model.fk(res.q)
    assert np.linalg.norm(pose.translation - target.translation) <= TOL
    assert model.ik(target, model.home, IKOptions(analytic=False)).solver == 'numeric'


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.02, 0.98), min_size=7, max_size=7),
       st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7))
def test_panda_ik_round_trip_property(fractions, offset):
    # From a seed near the solution the closed form returns that solution (q7 = the
    # seed's), verified.
    model = robot('panda')
    q = model.lower + np.array(fractions) * (model.upper - model.lower)
    seed = q + np.array(offset) * 0.01
    target = model.fk(q)
    res = model.ik(target, seed)
    assert res.success and model.within_limits(res.q)
    if res.solver == 'analytic':
        assert res.q[6] == seed[6] or not np.all((q > model.lower) & (q < model.upper))
    if model.manipulability(q) > 1e-3:
        np.testing.assert_allclose(res.q, q, atol=0.1)
    pose = model.fk(res.q)
    assert np.linalg.norm(pose.translation - target.translation) <= TOL
    assert np.linalg.norm(pin.log3(target.rotation.T @ pose.rotation)) <= TOL


def test_panda_pose_out_of_reach_is_reported_without_the_closed_form():
    model = robot('panda')
    res = model.ik(pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5])), model.home)
    assert not res.success and res.solver == 'numeric'
    assert 'out of reach' in res.reason


# ---------------------------------------------------------------- one-pose input checks

@pytest.mark.parametrize('name', ['ur5', 'panda'])
def test_ik_seed_checked_on_floats_like_the_array_check(name):
    # The float64 seed is checked on its floats (one sum); what fails there, or any other
    # seed, gets RobotModel's exact check: the same errors and answers either way.
    model = robot(name)
    n = model.n_joints
    q = random_q(model, 1, 31)[0]
    target = model.fk(q)
    seed = np.clip(q + 0.005, model.lower, model.upper)
    ref = model.ik(target, seed)
    assert ref.success and ref.solver == 'analytic'
    for other in (seed.tolist(), seed.astype(np.float32).astype(float),
                  seed.astype('>f8'), np.array(seed, order='F'), seed[None][0]):
        res = model.ik(target, other)
        np.testing.assert_array_equal(res.q, model.ik(target, np.asarray(other, float)).q)
    np.testing.assert_array_equal(model.ik(target, seed.astype('>f8')).q, ref.q)
    for k in range(n):
        for bad in (math.nan, math.inf, -math.inf):
            s = seed.copy()
            s[k] = bad
            with pytest.raises(InvalidInputError, match='seed is not finite for joint'):
                model.ik(target, s)
            with pytest.raises(InvalidInputError, match='seed is not finite for joint'):
                model.ik(target, s.tolist())
    # Finite values whose sum overflows are accepted (the exact check decides).
    huge = np.full(n, 1e308)
    assert not math.isfinite(sum(huge.tolist()))
    with np.errstate(over='ignore'):
        res = model.ik(target, huge)
    assert np.all(np.isfinite(res.q))
    for shape in ((n - 1,), (n + 1,), (1, n), (n, 1)):
        with pytest.raises(InvalidInputError, match=f'seed must have {n} values'):
            model.ik(target, np.zeros(shape))


@pytest.mark.parametrize('kwargs', [{}, {'base_frame': 'base'}])
def test_parse_target_of_an_se3_and_of_its_matrix_agree(kwargs):
    # The SE3's rotation and position are read from its homogeneous matrix: the same
    # floats as from the 4x4 input; both checks (NaN, not a rotation) still apply.
    model = robot('ur5', **kwargs)
    for q in random_q(model, 20, 32):
        pose = model.fk(q)
        a = ik_module._parse_target(model, pose)
        b = ik_module._parse_target(model, pose.homogeneous)
        assert a[2].tolist() == b[2].tolist() == pose.homogeneous.tolist()
        assert a[2].flags.c_contiguous and b[2].flags.c_contiguous
        assert a[0] is pose and np.array_equal(a[1].homogeneous, b[1].homogeneous)
        # A matrix in Fortran order (or a view) gives the same floats.
        c = ik_module._parse_target(model, np.asfortranarray(pose.homogeneous))
        assert c[2].tolist() == a[2].tolist()
    for bad_value in (math.nan, math.inf):
        R = np.eye(3)
        R[1, 2] = bad_value
        with pytest.raises(InvalidInputError, match='NaN or Inf'):
            ik_module._parse_target(model, pin.SE3(R, np.zeros(3)))
        with pytest.raises(InvalidInputError, match='NaN or Inf'):
            ik_module._parse_target(model, pin.SE3(np.eye(3), np.array([0.0, bad_value,
                                                                        0.0])))
    with pytest.raises(InvalidInputError, match='not a rotation'):
        ik_module._parse_target(model, pin.SE3(np.diag([1.0, 1.0, -1.0]), np.zeros(3)))
    with pytest.raises(InvalidInputError, match='not a rotation'):
        ik_module._parse_target(model, pin.SE3(np.diag([1.0, 1.0 + 1e-5, 1.0]),
                                               np.zeros(3)))


def _place_reference(a, s, lo, hi):
    """The copy of ``a`` nearest ``s``; if outside ``[lo, hi]``, the nearest inside of it
    and its neighbours a turn away (None when none is)."""
    x = a + 2 * math.pi * round((s - a) / (2 * math.pi))
    inside = [y for y in (x, x - 2 * math.pi, x + 2 * math.pi) if lo <= y <= hi]
    return min(inside, key=lambda y: abs(y - s)) if inside else None


@settings(max_examples=400, deadline=None)
@given(st.floats(-30.0, 30.0), st.floats(-30.0, 30.0), st.floats(-7.0, 7.0),
       st.sampled_from([0.0, 0.5, math.pi, 2 * math.pi, 4 * math.pi, 6.0]))
def test_place1_is_the_nearest_copy_inside_the_limits_property(a, s, lo, width):
    hi = lo + width
    expected = _place_reference(a, s, lo, hi)
    got = ik_module.ik_kernels.place1(a, s, lo, hi)
    if expected is None:
        assert math.isnan(got)
    else:
        assert lo <= got <= hi
        assert got == pytest.approx(expected, abs=1e-12)
        # A whole number of turns from a; a itself when that is the nearest copy.
        turns = (got - a) / (2 * math.pi)
        assert abs(turns - round(turns)) < 1e-9
        if -math.pi < s - a < math.pi and lo <= a <= hi:
            assert got == a


# ------------------------------------------------------------------ compiled kernels

REFERENCE = pathlib.Path(__file__).with_name('data') / 'ik_one_pose_reference.npz'


@pytest.mark.parametrize('name', ['ur5', 'panda'])
def test_compiled_closed_forms_give_the_answers_of_the_python_ones(name):
    # The reference holds RobotModel.ik's answers of the plain-float Python closed forms
    # (test/data/make_ik_one_pose_reference.py) from home, warm and random seeds: the
    # kernels give the same solver's answer, the same configuration (to the last bit with
    # this math library; 1e-12 rad allows for another), never a farther one.
    data = np.load(REFERENCE)
    model = robot(name)
    H, S = data[f'{name}_poses'], data[f'{name}_seeds']
    Q, analytic = data[f'{name}_q'], data[f'{name}_analytic']
    assert H.shape[0] == 400 and S.shape[1] == 3
    assert analytic.mean() > 0.8
    for k in range(H.shape[0]):
        for j in range(3):
            res = model.ik(H[k], S[k, j])
            assert res.success and (res.solver == 'analytic') == analytic[k, j]
            np.testing.assert_allclose(res.q, Q[k, j], rtol=0, atol=1e-12)
            assert (np.linalg.norm(res.q - S[k, j])
                    <= np.linalg.norm(Q[k, j] - S[k, j]) + 1e-12)


def test_kernels_were_compiled_at_import_and_only_for_their_signature():
    # Each kernel has its one signature compiled (at import, or loaded from the cache);
    # solving on every kind of arm, with every kind of input, compiles nothing more (nor
    # any helper: those are compiled with the kernels that call them, at import).
    module = ik_module.ik_kernels
    kernels = [getattr(module, n) for n in dir(module)
               if hasattr(getattr(module, n), 'overloads')]
    public = {n for n in module.__all__ if hasattr(getattr(module, n), 'overloads')}
    assert len(public) >= 10 and len(kernels) > len(public)
    before = {k.__name__: len(k.overloads) for k in kernels}
    assert {before[n] for n in public} == {1}
    for name in ('ur5', 'panda', 'xarm7'):
        model = robot(name)
        q = random_q(model, 1, 40)[0]
        frozen_pose, frozen_seed = model.fk(q).homogeneous, model.home.copy()
        frozen_pose.setflags(write=False)
        frozen_seed.setflags(write=False)
        expected = model.ik(model.fk(q), model.home).q
        for pose in (model.fk(q), model.fk(q).homogeneous.tolist(),
                     np.asfortranarray(model.fk(q).homogeneous), frozen_pose):
            for seed in (model.home, model.home.tolist(), np.repeat(model.home, 2)[::2],
                         frozen_seed):
                np.testing.assert_array_equal(model.ik(pose, seed).q, expected)
        assert not frozen_seed.flags.writeable and not frozen_pose.flags.writeable
    assert {k.__name__: len(k.overloads) for k in kernels} == before


@pytest.mark.parametrize('name', ['ur5', 'panda', 'xarm7', 'z1'])
def test_bad_targets_and_seeds_are_refused_with_the_reason_on_every_solver(name):
    # The closed-form kernels check the target and the seed themselves (status codes);
    # the messages are those of the Python checks, on every kind of arm and with the
    # closed form switched off.
    model = robot(name)
    target = model.fk(random_q(model, 1, 41)[0])
    n = model.n_joints
    for opts in (None, IKOptions(analytic=False)):
        assert model.ik(target, model.home, opts).success
        bad = model.home.copy()
        bad[n - 1] = math.nan
        last = model.joint_names[-1]
        with pytest.raises(InvalidInputError,
                           match=rf"seed is not finite for joint\(s\) \['{last}'\]"):
            model.ik(target, bad, opts)
        H = target.homogeneous
        for i, j in ((0, 3), (2, 1)):
            H2 = H.copy()
            H2[i, j] = math.inf
            with pytest.raises(InvalidInputError, match='pose contains NaN or Inf'):
                model.ik(H2, model.home, opts)
        mirrored = H.copy()
        mirrored[:3, 2] *= -1.0
        with pytest.raises(InvalidInputError, match='not a rotation matrix'):
            model.ik(mirrored, model.home, opts)
        sheared = H.copy()
        sheared[0, 1] += 1e-5
        with pytest.raises(InvalidInputError, match='normalise the quaternion'):
            model.ik(sheared, model.home, opts)
        with pytest.raises(InvalidInputError, match='4x4 homogeneous matrix'):
            model.ik(H[:3], model.home, opts)
        with pytest.raises(InvalidInputError, match=f'seed must have {n} values'):
            model.ik(target, model.home[:-1], opts)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, math.pi), st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
       st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
       st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), st.floats(0.0, 3.0))
def test_pose_errors_kernel_with_a_base_frame_property(angle, axis, offset, base_axis,
                                                       base_angle):
    # The errors of W D from T: Pinocchio's distance and log3 angle of (W D)^-1 T, for any
    # base placement W (rotation and offset) and any error angle up to pi.
    def unit(v):
        v = np.array(v)
        return v / np.linalg.norm(v) if np.linalg.norm(v) > 1e-3 else np.array([0.0, 0, 1])
    W = pin.SE3(pin.exp3(base_angle * unit(base_axis)), np.array(offset) * 0.3)
    D = pin.SE3(pin.exp3(np.array([0.3, -0.2, 0.5])), np.array([0.4, -0.1, 0.2]))
    T = W * D * pin.SE3(pin.exp3(angle * unit(axis)), np.array(offset))
    e_p, e_r = ik_module.ik_kernels.pose_errors(T.homogeneous, D.homogeneous, W.homogeneous)
    dM = (W * D).actInv(T)
    assert e_p == pytest.approx(np.linalg.norm(dM.translation), rel=1e-12, abs=1e-14)
    assert e_r == pytest.approx(angle, rel=1e-9, abs=1e-7 if angle > 3.1 else 1e-12)


def test_q7_values_are_the_stepping_sequence_of_a_reference():
    # A reference written out: the clamped value, then step apart alternating up and
    # down inside the limits, at most the output's length.
    def reference(q7, lo, hi, step, tries):
        q7 = min(max(q7, lo), hi)
        out, k = [q7], 1
        while len(out) < tries and (q7 + k * step <= hi or q7 - k * step >= lo):
            for x in (q7 + k * step, q7 - k * step):
                if lo <= x <= hi and len(out) < tries:
                    out.append(x)
            k += 1
        return out
    rng = np.random.default_rng(42)
    for _ in range(500):
        lo = rng.uniform(-4, 0)
        hi = lo + rng.uniform(0, 6)
        q7, step, tries = rng.uniform(-5, 5), rng.uniform(0.05, 1.0), int(rng.integers(0, 30))
        out = np.full(tries, np.nan)
        count = ik_module.ik_kernels.panda_q7_values(q7, lo, hi, step, out)
        assert out[:count].tolist() == reference(q7, lo, hi, step, tries)[:count]
        assert count == len(reference(q7, lo, hi, step, tries)) if tries else count == 0


def _dls_reference(Jlog, Jframe, err, q, lower, upper, lam, max_step2):
    """The numeric solver's step as numpy computed it before the kernel."""
    J = Jlog @ Jframe
    A = J @ J.T + lam * np.eye(6)
    dq = J.T @ np.linalg.solve(A, err)
    n2 = dq @ dq
    if n2 > max_step2:
        dq = dq * math.sqrt(max_step2 / n2)
    q_new = q - dq
    return J, q_new, np.minimum(np.maximum(q_new, lower), upper)


@pytest.mark.parametrize('n', [6, 7])
def test_dls_step_kernel_is_the_damped_least_squares_step(n):
    rng = np.random.default_rng(50 + n)
    kinds = {'free': 0, 'clamped': 0, 'scaled': 0, 'pivoted': 0}
    for trial in range(400):
        Jlog = np.eye(6) + 0.1 * rng.normal(size=(6, 6))
        Jframe = rng.normal(size=(6, n))
        err = rng.normal(size=6) * 10.0 ** rng.uniform(-8, 0)
        q = rng.uniform(-1, 1, n)
        lower, upper = q - rng.uniform(0.0, 2.0, n), q + rng.uniform(0.0, 2.0, n)
        lam = 10.0 ** rng.uniform(-10, 0)
        if trial % 10 == 0:
            # Not positive definite (a negative damping no caller uses): the Gaussian
            # elimination fallback gives the same solution.
            # Between the two smallest eigenvalues of J J^T: A is indefinite.
            ev = np.linalg.eigvalsh((Jlog @ Jframe) @ (Jlog @ Jframe).T)
            lam = -0.5 * (ev[0] + ev[1])
            kinds['pivoted'] += 1
        max_step2 = rng.choice([1.0, 1e-4])
        J, q_new, clamped = np.empty((6, n)), np.empty(n), np.empty(n)
        g2 = ik_module.ik_kernels.dls_step(Jlog, Jframe, err, q, lower, upper, lam,
                                           max_step2, J, q_new, clamped)
        J_ref, q_ref, c_ref = _dls_reference(Jlog, Jframe, err, q, lower, upper, lam,
                                             max_step2)
        np.testing.assert_allclose(J, J_ref, rtol=1e-12, atol=1e-14)
        scale = max(1.0, np.abs(q_ref - q).max())
        np.testing.assert_allclose(q_new, q_ref, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(clamped, c_ref, rtol=0, atol=1e-9 * scale)
        assert g2 == pytest.approx(np.sum((clamped - q_new) ** 2), rel=1e-12, abs=1e-300)
        assert np.all(clamped >= lower) and np.all(clamped <= upper)
        kinds['clamped' if g2 > 0 else 'free'] += 1
        # A step scaled down to the largest norm.
        kinds['scaled'] += bool(abs(np.linalg.norm(q_ref - q) - math.sqrt(max_step2))
                                < 1e-9 * math.sqrt(max_step2))
    assert min(kinds.values()) > 5, kinds
    # A singular system (no damping, a zero row): no step.
    Jframe = rng.normal(size=(6, n))
    Jframe[2] = 0.0
    out = np.empty((6, n)), np.empty(n), np.empty(n)
    assert math.isnan(ik_module.ik_kernels.dls_step(np.eye(6), Jframe, np.ones(6), np.zeros(n),
                                                    -np.ones(n), np.ones(n), 0.0, 1.0, *out))
