"""Fly-by blending of sequences: geometry of the transitions, limits, paths, fall-backs."""

import math

from hypothesis import assume, given, settings as hsettings, strategies as st
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner.core.blending import (bezier_derivatives, CartesianTransitionPiece,
                                          JointTransitionPiece, transition_control_points)
from cp_ptp_planner.core.errors import InvalidInputError, PlanningError
from cp_ptp_planner.core.executor import Motion, MotionExecutor
from cp_ptp_planner.core.paths import CirclePath
from cp_ptp_planner.core.planner import load_robot, Planner, SequenceItem
from cp_ptp_planner.core.sequence import ChainedTrajectory
from cp_ptp_planner.core.settings import PlannerSettings

RTOL = 1.0 + 1e-9
#: Largest distance of the TCP from the original path outside the spheres, m.
PATH_TOL = 1e-6
#: Largest step of ``qd`` over a time step ``dt`` between the samples of an exact-stop LIN
#: or CIRC, in units of ``max_acceleration * dt``. Its samples (at the sampling rate) are
#: within the limits; between them the trajectory is the cubic Hermite of positions and
#: velocities, whose second derivative is linear in each interval. At the start of an
#: interval of length ``h`` it is ``6 (q1 - q0) / h^2 - (4 v0 + 2 v1) / h``; for a motion
#: with ``|qdd| <= a`` that is at most ``5/3 a``, reached when the acceleration reverses at
#: 2/3 of the interval (``a`` before, ``-a`` after), and likewise at the end. A 1 kHz
#: resampling of a 250 Hz CIRC whose elbow starts braking near its limit steps ``qd`` by
#: 1.098 times ``a dt`` (``test_an_exact_stop_circ_keeps_the_limits_at_its_samples``).
CUBIC_STEP = 5.0 / 3.0

UR5_HOME = np.array([0.0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0])


@pytest.fixture(scope='module')
def ur5():
    return load_robot(PlannerSettings())


@pytest.fixture(scope='module')
def panda():
    return load_robot(PlannerSettings.from_flat({'robot': 'panda'}))


def planner_for(robot, **flat):
    # Fully synchronised PTPs move on the straight joint-space line (so do blended ones):
    # the exact stops follow the same path, which the path checks compare against.
    base = {'robot': robot.name} if robot.name != 'ur5' else {}
    base['ptp.sync'] = 'full'
    return Planner(robot, PlannerSettings.from_flat(dict(base, **flat)))


def start_of(robot):
    return UR5_HOME.copy() if robot.n_joints == 6 else np.array(robot.home, dtype=float)


def moved(pose, offset, rotation=None):
    R = pose.rotation if rotation is None else pose.rotation @ rotation
    return pin.SE3(R, pose.translation + np.asarray(offset, dtype=float))


# ----------------------------------------------------------------- checks


def _segment_distance(p, a, b):
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-300), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def _arc_distance(p, path):
    local = path.frame.T @ (p - path.center)
    phi = math.atan2(local[1], local[0]) % (2.0 * math.pi)
    if phi <= path.angle + 1e-12:
        radial = math.hypot(local[0], local[1]) - path.radius
        return math.hypot(radial, local[2])
    return min(np.linalg.norm(p - path.start), np.linalg.norm(p - path.goal))


def reference_geometry(planner, q0, items):
    """Each item's own path: ('cart', distance function) or ('joint', qa, qb)."""
    out, q = [], np.asarray(q0, dtype=float)
    for it in items:
        if it.kind in ('ptp', 'ptp_pose'):
            plan = (planner.plan_ptp_joints(q, np.asarray(it.target)[None])
                    if it.kind == 'ptp' else planner.plan_ptp_pose(q, it.target))
            out.append(('joint', q.copy(), plan.goal.copy()))
        else:
            start = planner.tcp_pose(q).translation
            if it.kind == 'lin':
                goal = it.target.translation
                plan = planner.plan_lin(q, it.target)
                out.append(('cart', lambda p, a=start, b=goal: _segment_distance(p, a, b)))
            else:
                via, goal = it.target
                plan = planner.plan_circ(q, via, goal)
                path = CirclePath(start, via, goal.translation)
                out.append(('cart', lambda p, c=path: _arc_distance(p, c)))
        q = plan.goal.copy()
    return out


def exact_stop_cp_parts(items, plan):
    """The LIN and CIRC items that stop at both ends: ``(their own trajectory, window)``.

    Such an item is the plan of that motion on its own (its samples at the sampling rate),
    one part of the sequence's :class:`ChainedTrajectory`, starting at its window.
    """
    blends = plan.info['blends']
    radii = [0.0] + [b['radius'] for b in blends] + [0.0]
    chain = plan.trajectory
    parts = list(zip(chain.parts, chain.offsets)) if isinstance(chain, ChainedTrajectory) \
        else [(chain, 0.0)]
    out = []
    for k, it in enumerate(items):
        if it.kind not in ('lin', 'circ') or radii[k] > 0.0 or radii[k + 1] > 0.0:
            continue
        t0, t1 = plan.info['item_windows'][k]
        if t1 <= t0:
            continue
        part = [p for p, offset in parts if abs(offset - t0) <= 1e-9
                and abs(p.duration - (t1 - t0)) <= 1e-9]
        assert len(part) == 1, (k, t0, t1)
        out.append((part[0], (t0, t1)))
    return out


def check_sequence(planner, q0, items, plan):
    """Every property of a blended sequence; returns the exact-stop duration."""
    robot = planner.robot
    vmax, amax = robot.max_velocity, robot.max_acceleration
    assert plan.kind == 'sequence'
    assert np.all(np.diff(plan.times) > 0.0)
    # Limits at every sample and on a 1 kHz resampling; q and qd continuous there.
    t = np.append(np.arange(0.0, plan.duration, 1e-3), plan.duration)
    for q, qd, qdd in (plan.sample(t), (plan.positions, plan.velocities,
                                        plan.accelerations)):
        assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
        assert np.all(np.abs(qd) <= vmax * RTOL)
        assert np.all(np.abs(qdd) <= amax * RTOL)
    q, qd, qdd = plan.sample(t)
    dt = np.diff(t)[:, None]
    assert np.all(np.abs(np.diff(q, axis=0)) <= vmax * dt * RTOL + 1e-12)
    # qd continuous: no step beyond what the acceleration limit allows. Blended runs and
    # PTPs are exact at any time; an exact-stop LIN or CIRC is its own plan, within the
    # limits at its samples and cubic between them (see CUBIC_STEP).
    step = np.abs(np.diff(qd, axis=0))
    cubic = np.zeros(t.size - 1, dtype=bool)
    for knots, (t0, t1) in exact_stop_cp_parts(items, plan):
        assert np.all(np.abs(np.diff(knots.velocities, axis=0))
                      <= amax * np.diff(knots.times)[:, None] * RTOL + 1e-12)
        cubic |= (t[:-1] < t1) & (t[1:] > t0)
    assert np.all(step[~cubic] <= amax * dt[~cubic] * RTOL + 1e-12)
    assert np.all(step[cubic] <= CUBIC_STEP * amax * dt[cubic] * RTOL + 1e-12)
    # Rest at both ends, the exact goal.
    np.testing.assert_allclose(plan.positions[0], q0, atol=1e-9)
    assert np.max(np.abs(plan.velocities[[0, -1]])) <= 1e-9
    last = items[-1]
    if last.kind == 'ptp':
        np.testing.assert_allclose(plan.positions[-1], last.target, atol=1e-9)
    elif last.kind != 'ptp_pose':
        goal = last.target if last.kind == 'lin' else last.target[1]
        end = planner.tcp_pose(plan.positions[-1])
        assert np.linalg.norm(pin.log6(end.actInv(goal)).vector) <= 1e-6
    # Inside each sphere during its transition, never stopping; on a path outside.
    P = plan.tcp_positions
    blends = plan.info['blends']
    assert len(blends) == len(items) - 1
    outside = np.ones(plan.times.size, dtype=bool)
    for k, b in enumerate(blends):
        assert 0.0 <= b['radius'] <= b['requested']
        if b['radius'] < b['requested'] * (1.0 - 1e-6):
            assert b['reason'], b       # every real reduction is explained
        if b['radius'] == 0.0:
            continue
        t0, t1 = b['window']
        assert 0.0 < t0 < t1 < plan.duration
        inside = (plan.times >= t0) & (plan.times <= t1)
        outside &= ~inside
        dist = np.linalg.norm(P[inside] - np.array(b['center']), axis=1)
        if 'ptp' in items[k].kind and 'ptp' in items[k + 1].kind:
            assert dist.min() <= b['radius'] * RTOL
        else:
            assert dist.max() <= b['radius'] * RTOL + 1e-9
        speed = np.linalg.norm(plan.velocities[inside], axis=1)
        assert speed.min() > 1e-6
    # A PTP moves on a joint-space line: through the configurations where its own path
    # starts and ends in this plan (a stop, or a sphere), and to its target at a stop.
    geometry = reference_geometry(planner, q0, items)
    for k, g in enumerate(geometry):
        if g[0] == 'joint':
            t0, t1 = plan.info['item_windows'][k]
            assert 0.0 <= t0 <= t1 <= plan.duration
            a, b = plan.sample(t0)[0], plan.sample(t1)[0]
            if k == len(items) - 1 or blends[k]['radius'] == 0.0:
                if items[k].kind == 'ptp':
                    np.testing.assert_allclose(b, items[k].target, atol=1e-9)
            geometry[k] = ('joint', a, b)
    for i in np.flatnonzero(outside):
        best = math.inf
        for g in geometry:
            if g[0] == 'cart':
                best = min(best, g[1](P[i]))
            else:
                best = min(best, _segment_distance(plan.positions[i], g[1], g[2]))
        assert best <= PATH_TOL, (i, plan.times[i], best)
    return plan.info['exact_stop_duration']


def plan_and_check(planner, q0, items):
    plan = planner.plan_sequence(q0, items)
    stopping = check_sequence(planner, q0, items, plan)
    exact = planner.plan_sequence(q0, [SequenceItem(i.kind, i.target, 0.0) for i in items])
    assert exact.duration == pytest.approx(stopping, rel=1e-6)
    if any(b['radius'] > 0.0 for b in plan.info['blends']):
        assert plan.duration < exact.duration
    else:
        assert plan.duration == pytest.approx(exact.duration, rel=1e-9)
    return plan


# ----------------------------------------------------------------- formulas


def test_transition_control_points_meet_both_tangents_with_zero_curvature():
    p0, t0 = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    p5, t5 = np.array([0.1, 0.1, 0.0]), np.array([0.0, 1.0, 0.0])
    D = 0.14
    ctrl = transition_control_points(p0, t0, p5, t5, D)
    np.testing.assert_allclose(ctrl[1], [D / 5, 0, 0])
    np.testing.assert_allclose(ctrl[2], [2 * D / 5, 0, 0])
    np.testing.assert_allclose(ctrl[3], [0.1, 0.1 - 2 * D / 5, 0])
    P, dP, ddP = bezier_derivatives(ctrl, np.array([0.0, 1.0]))
    np.testing.assert_allclose(P, [p0, p5], atol=1e-15)
    np.testing.assert_allclose(dP / D, [t0, t5], atol=1e-12)
    np.testing.assert_allclose(ddP, 0.0, atol=1e-12)


def test_bezier_derivatives_match_finite_differences():
    rng = np.random.default_rng(3)
    ctrl = rng.normal(size=(6, 3))
    u = np.linspace(0.05, 0.95, 7)
    h = 1e-4
    P, dP, ddP = bezier_derivatives(ctrl, u)
    Pp, Pm = bezier_derivatives(ctrl, u + h)[0], bezier_derivatives(ctrl, u - h)[0]
    np.testing.assert_allclose(dP, (Pp - Pm) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(ddP, (Pp - 2 * P + Pm) / h ** 2, atol=1e-5)
    # Bernstein basis with its binomial factors: a quintic through its end points.
    np.testing.assert_allclose(bezier_derivatives(ctrl, np.array([0.5]))[0][0],
                               (ctrl[0] + 5 * ctrl[1] + 10 * ctrl[2] + 10 * ctrl[3]
                                + 5 * ctrl[4] + ctrl[5]) / 32)


def test_cartesian_transition_meets_the_orientation_rates_at_both_ends():
    Ra = pin.utils.rpyToMatrix(0.1, 0.2, 0.3)
    Rb = pin.utils.rpyToMatrix(0.3, -0.1, 0.6)
    wa, wb = np.array([0.5, 0.0, 0.2]), np.array([-0.1, 0.4, 0.3])
    piece = CartesianTransitionPiece(
        (np.zeros(3), Ra, np.array([1.0, 0, 0]), wa),
        (np.array([0.05, 0.05, 0.0]), Rb, np.array([0, 1.0, 0]), wb), 0.07, 0)
    P, R, dP, w, ddP, dw = piece.state(np.array([0.0, piece.span]))
    np.testing.assert_allclose(R[0], Ra, atol=1e-12)
    np.testing.assert_allclose(R[1], Rb, atol=1e-12)
    np.testing.assert_allclose(w, [wa, wb], atol=1e-9)
    # w is the derivative of R along sigma: R' = [w]x R.
    s, h = 0.03, 1e-6
    Rs = piece.state(np.array([s - h, s, s + h]))[1]
    W = (Rs[2] - Rs[0]) / (2 * h) @ Rs[1].T
    np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], piece.state(np.array([s]))[3][0],
                               atol=1e-6)


def test_joint_transition_meets_both_joint_rates():
    qa, qb = np.zeros(3), np.array([0.2, 0.1, -0.1])
    dqa, dqb = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.6, -0.8])
    piece = JointTransitionPiece(qa, dqa, qb, dqb, 0)
    q, dq, ddq = piece.joint(np.array([0.0, piece.span]))
    np.testing.assert_allclose(q, [qa, qb], atol=1e-15)
    np.testing.assert_allclose(dq, [dqa, dqb], atol=1e-12)


def test_chained_trajectory_joins_parts_in_time(ur5):
    planner = planner_for(ur5)
    a = planner.plan_ptp_joints(UR5_HOME, (UR5_HOME + 0.1)[None])
    b = planner.plan_ptp_joints(a.goal, UR5_HOME[None])
    chain = ChainedTrajectory([a.trajectory, b.trajectory])
    assert chain.duration == pytest.approx(a.duration + b.duration)
    q, _, _ = chain.sample(np.array([0.0, a.duration, a.duration + b.duration]))
    np.testing.assert_allclose(q, [UR5_HOME, UR5_HOME + 0.1, UR5_HOME], atol=1e-12)
    np.testing.assert_allclose(chain.sample(a.duration + 0.5 * b.duration)[0],
                               b.sample(0.5 * b.duration)[0])


# ----------------------------------------------------------------- API and reports


def test_items_and_radii_are_validated():
    with pytest.raises(InvalidInputError, match='kind'):
        SequenceItem('spline', None)
    with pytest.raises(InvalidInputError, match=r'outside \[0, 1\]'):
        SequenceItem('lin', pin.SE3.Identity(), blend_radius=-0.1)
    with pytest.raises(InvalidInputError, match='number'):
        SequenceItem('lin', pin.SE3.Identity(), blend_radius='big')
    assert SequenceItem('lin', None, 0.05).blend_radius == 0.05
    assert PlannerSettings.from_flat({'blend_radius': 0.05}).blend_radius == 0.05
    with pytest.raises(InvalidInputError, match='blend_radius'):
        PlannerSettings.from_flat({'blend_radius': 1.5})


def test_an_item_infeasible_on_its_own_raises_naming_it(ur5):
    planner = planner_for(ur5, blend_radius=0.05)
    p0 = planner.tcp_pose(UR5_HOME)
    items = [SequenceItem('lin', moved(p0, [0.1, 0, 0])),
             SequenceItem('lin', moved(p0, [3.0, 0, 0]))]
    with pytest.raises(PlanningError, match=r'sequence item 1 \(lin\)'):
        planner.plan_sequence(UR5_HOME, items)
    with pytest.raises(InvalidInputError, match='at least one'):
        planner.plan_sequence(UR5_HOME, [])


def test_lin_rectangle_blended_faster_than_stopping_and_default_radius_used(ur5):
    planner = planner_for(ur5, blend_radius=0.03)
    p0 = planner.tcp_pose(UR5_HOME)
    items = [SequenceItem('lin', moved(p0, [0.15, 0, 0])),
             SequenceItem('lin', moved(p0, [0.15, 0.15, 0])),
             SequenceItem('lin', moved(p0, [0.0, 0.15, 0]), blend_radius=0.01),
             SequenceItem('lin', p0)]
    plan = plan_and_check(planner, UR5_HOME, items)
    assert [b['radius'] for b in plan.info['blends']] == [0.03, 0.03, 0.01]
    assert all(b['reason'] == '' for b in plan.info['blends'])


def test_a_junction_that_cannot_be_timed_stops_alone(ur5, monkeypatch):
    # The timing of any run that contains the transition of junction 1 fails (as a
    # transition too fast for the joints would): only that junction stops.
    from cp_ptp_planner.core import sequence
    from cp_ptp_planner.core.blending import CartesianTransitionPiece
    from cp_ptp_planner.core.errors import InfeasibleTimingError
    real = sequence.time_group

    def failing_at_junction_1(pieces, *args, **kwargs):
        if any(isinstance(p, CartesianTransitionPiece) and p.index == 1 for p in pieces):
            raise InfeasibleTimingError('no timing through junction 1 (test)')
        return real(pieces, *args, **kwargs)

    monkeypatch.setattr(sequence, 'time_group', failing_at_junction_1)
    planner = planner_for(ur5, blend_radius=0.03)
    p0 = planner.tcp_pose(UR5_HOME)
    items = [SequenceItem('lin', moved(p0, [0.15, 0, 0])),
             SequenceItem('lin', moved(p0, [0.15, 0.15, 0])),
             SequenceItem('lin', moved(p0, [0.0, 0.15, 0])),
             SequenceItem('lin', p0)]
    plan = plan_and_check(planner, UR5_HOME, items)
    blends = plan.info['blends']
    assert [b['radius'] for b in blends] == [0.03, 0.0, 0.03]
    assert 'exact stop: no feasible transition' in blends[1]['reason']
    assert 'junction 1 (test)' in blends[1]['reason']
    assert blends[0]['reason'] == '' and blends[2]['reason'] == ''


def test_radius_is_reduced_to_half_of_the_shorter_path_with_a_reason(ur5):
    planner = planner_for(ur5)
    p0 = planner.tcp_pose(UR5_HOME)
    items = [SequenceItem('lin', moved(p0, [0.2, 0, 0]), blend_radius=0.5),
             SequenceItem('lin', moved(p0, [0.2, 0.06, 0]))]
    plan = plan_and_check(planner, UR5_HOME, items)
    b = plan.info['blends'][0]
    assert b['radius'] == pytest.approx(0.03)
    assert 'reduced' in b['reason'] and 'half' in b['reason'] and 'item 1' in b['reason']


def test_reversal_is_an_exact_stop_with_the_reason(ur5):
    planner = planner_for(ur5, blend_radius=0.05)
    p0 = planner.tcp_pose(UR5_HOME)
    items = [SequenceItem('lin', moved(p0, [0.2, 0, 0])), SequenceItem('lin', p0)]
    plan = plan_and_check(planner, UR5_HOME, items)
    b = plan.info['blends'][0]
    assert b['radius'] == 0.0 and 'turns back' in b['reason']


@pytest.mark.parametrize('kinds', ['lin-circ', 'circ-lin', 'circ-circ', 'ptp-ptp',
                                   'ptp-lin', 'lin-ptp'])
def test_every_combination_blends_within_the_limits(ur5, kinds):
    planner = planner_for(ur5, blend_radius=0.04)
    q = UR5_HOME
    p0 = planner.tcp_pose(q)
    first, second = kinds.split('-')
    corner = moved(p0, [0.15, 0.0, 0.0])
    end = moved(p0, [0.15, 0.15, 0.05])

    def item(kind, start, goal, bend):
        if kind == 'lin':
            return SequenceItem('lin', goal)
        if kind == 'circ':
            mid = 0.5 * (start.translation + goal.translation) + bend
            return SequenceItem('circ', (mid, goal))
        return SequenceItem('ptp', planner.plan_ptp_pose(q, goal).goal)

    items = [item(first, p0, corner, np.array([0.0, -0.03, 0.0])),
             item(second, corner, end, np.array([0.03, 0.0, 0.0]))]
    plan = plan_and_check(planner, q, items)
    assert plan.info['blends'][0]['radius'] == pytest.approx(0.04), plan.info['blends']


# ----------------------------------------------------------------- random chains


def _offsets(draw, low, high):
    v = np.array([draw(st.floats(low, high)) for _ in range(3)])
    assume(np.linalg.norm(v) >= 0.04)
    return v


def _random_chain(draw, planner, q0):
    """2-4 items of random kinds round the start pose, each with a random radius."""
    home = planner.tcp_pose(q0)
    pose = home
    items = []
    for _ in range(draw(st.integers(2, 4))):
        kind = draw(st.sampled_from(['lin', 'lin', 'circ', 'ptp', 'ptp_pose']))
        target = home.translation + _offsets(draw, -0.12, 0.12)
        turn = pin.utils.rpyToMatrix(0.0, 0.0, draw(st.floats(-0.6, 0.6)))
        goal = pin.SE3(home.rotation @ turn, target)
        radius = draw(st.one_of(st.just(0.0), st.floats(0.005, 0.1)))
        if kind == 'circ':
            chord = goal.translation - pose.translation
            assume(np.linalg.norm(chord) > 0.04)
            side = np.cross(chord, [0.0, 0.0, 1.0])
            assume(np.linalg.norm(side) > 1e-3)
            bend = draw(st.sampled_from([-0.3, 0.3])) * np.linalg.norm(chord)
            via = 0.5 * (pose.translation + goal.translation) + bend * side / np.linalg.norm(side)
            items.append(SequenceItem('circ', (via, goal), radius))
        else:   # a 'ptp' holds its pose until _resolve_ptp turns it into joints
            items.append(SequenceItem(kind, goal, radius))
        pose = goal
    return items


def _resolve_ptp(planner, q0, items):
    """Turn 'ptp' items that hold a pose into joint targets (IK from the previous goal)."""
    out, q = [], q0
    for it in items:
        if it.kind == 'ptp' and isinstance(it.target, pin.SE3):
            it = SequenceItem('ptp', planner.plan_ptp_pose(q, it.target).goal,
                              it.blend_radius)
        plan = {'ptp': lambda: planner.plan_ptp_joints(q, np.asarray(it.target)[None]),
                'ptp_pose': lambda: planner.plan_ptp_pose(q, it.target),
                'lin': lambda: planner.plan_lin(q, it.target),
                'circ': lambda: planner.plan_circ(q, *it.target)}[it.kind]()
        out.append(it)
        q = plan.goal
    return out


def _random_chain_case(planner, data):
    q0 = start_of(planner.robot)
    items = _random_chain(data.draw, planner, q0)
    try:
        items = _resolve_ptp(planner, q0, items)
    except PlanningError:
        assume(False)
    plan_and_check(planner, q0, items)


@hsettings(max_examples=12, deadline=None)
@given(st.data())
def test_random_chains_on_the_ur5_blend_within_every_limit(ur5, data):
    _random_chain_case(planner_for(ur5), data)


@hsettings(max_examples=8, deadline=None)
@given(st.data())
def test_random_chains_on_the_panda_blend_within_every_limit(panda, data):
    _random_chain_case(planner_for(panda), data)


# ----------------------------------------------------------------- found by Hypothesis
# Chains the random-chain tests above found, as plain tests with their items.


def _dense_within_limits(robot, plan, window):
    """The exact motion at 0.1 ms steps in ``window`` stays within the joint limits."""
    t = np.arange(window[0], window[1], 1e-4)
    q, qd, qdd = plan.sample(t)
    assert np.all(np.abs(qd) <= robot.max_velocity * RTOL)
    assert np.all(np.abs(qdd) <= robot.max_acceleration * RTOL)
    assert np.all(np.abs(np.diff(q, axis=0)) <= robot.max_velocity * 1e-4 * RTOL + 1e-12)


def test_a_sharp_ptp_to_lin_transition_stays_within_the_acceleration_limit(ur5):
    # PTP, PTP (r 0.01), LIN: the elbow's acceleration along the short joint-space
    # transition peaked between the timing's grid points (and between the 1 kHz knots) at
    # 1.008 times its limit.
    planner = planner_for(ur5)
    q0 = start_of(ur5)
    home = planner.tcp_pose(q0)

    def goal(offset, turn):
        return moved(home, offset, pin.utils.rpyToMatrix(0.0, 0.0, turn))

    items = [SequenceItem('ptp', goal([0.1199, -0.1070, 0.0], 0.0), 0.0),
             SequenceItem('ptp', goal([0.0664, -0.1110, -0.09375], 0.0664), 0.01),
             SequenceItem('lin', goal([0.00195, 0.0, -0.0977], 0.375), 0.0)]
    items = _resolve_ptp(planner, q0, items)
    plan = plan_and_check(planner, q0, items)
    b = plan.info['blends'][1]
    assert b['radius'] == pytest.approx(0.01)
    _dense_within_limits(ur5, plan, b['window'])


def test_a_circ_to_ptp_transition_of_a_redundant_arm_starts_where_the_circ_ends(panda):
    # LIN, LIN (r 0.082), CIRC (r 0.083), PTP: the joint-space transition into the PTP was
    # built from an inverse kinematics of the CIRC seeded at the start of the blended run;
    # the Panda's null space put it elsewhere: panda_joint1 jumped by 0.0145 rad.
    planner = planner_for(panda)
    q0 = start_of(panda)
    home = planner.tcp_pose(q0)

    def goal(offset, turn):
        return moved(home, offset, pin.utils.rpyToMatrix(0.0, 0.0, turn))

    g2 = goal([-0.06291682556132555, 0.0, 0.0], 0.0)
    g3 = goal([0.0569334292093035, 0.0, 0.0], -0.5999999999999999)
    chord = g3.translation - g2.translation
    side = np.cross(chord, [0.0, 0.0, 1.0])
    via = (0.5 * (g2.translation + g3.translation)
           + 0.3 * np.linalg.norm(chord) * side / np.linalg.norm(side))
    items = [SequenceItem('lin', goal([0.0, 0.0, 0.11261375291869158], 0.0), 0.0),
             SequenceItem('lin', g2, 0.08222299138271154),
             SequenceItem('circ', (via, g3), 0.08250189947812829),
             SequenceItem('ptp', goal([-0.09542052807805552, 0.0, 0.0], 0.0), 0.0)]
    items = _resolve_ptp(planner, q0, items)
    plan = plan_and_check(planner, q0, items)
    b = plan.info['blends'][2]
    assert b['radius'] > 0.0
    _dense_within_limits(panda, plan, [b['window'][0] - 0.05, b['window'][1]])


def test_a_lin_lin_ptp_corner_of_a_redundant_arm_has_no_jump(panda):
    # The same defect in a plain program: LIN, PTP, LIN, LIN, PTP (r 0.03 each); the
    # transition into the last PTP started 0.068 rad off in panda_joint1.
    planner = planner_for(panda, blend_radius=0.03)
    q0 = start_of(panda)
    p0 = planner.tcp_pose(q0)
    items = [SequenceItem('lin', moved(p0, [0.15, 0.0, 0.0])),
             SequenceItem('ptp_pose', moved(p0, [0.15, 0.15, 0.05])),
             SequenceItem('lin', moved(p0, [0.0, 0.15, 0.05])),
             SequenceItem('lin', moved(p0, [0.0, 0.0, 0.05])),
             SequenceItem('ptp_pose', p0)]
    plan = plan_and_check(planner, q0, items)
    b = plan.info['blends'][3]
    assert b['radius'] > 0.0
    _dense_within_limits(panda, plan, [b['window'][0] - 0.05, b['window'][1]])


def test_an_exact_stop_circ_keeps_the_limits_at_its_samples(ur5):
    # CIRC (exact stop), LIN back: at 0.648-0.652 s the CIRC starts braking and the
    # elbow's acceleration jumps from 1.07 to 4.98 rad/s^2 (limit 5) between two samples.
    # The cubic between those 250 Hz samples steps qd by 1.098 times what the limit allows
    # over 1 ms (the 1 % the chain checks allowed once failed here); at its samples the
    # motion is within the limit, as promised.
    planner = planner_for(ur5)
    q0 = start_of(ur5)
    home = planner.tcp_pose(q0)
    goal = moved(home, [0.09932104024155908, -0.005724702727499267, 0.08730869786330037],
                 pin.utils.rpyToMatrix(0.0, 0.0, 0.24188227927424732))
    chord = goal.translation - home.translation
    side = np.cross(chord, [0.0, 0.0, 1.0])
    via = (0.5 * (home.translation + goal.translation)
           + 0.3 * np.linalg.norm(chord) * side / np.linalg.norm(side))
    items = [SequenceItem('circ', (via, goal), 0.0), SequenceItem('lin', home, 0.0)]
    plan = plan_and_check(planner, q0, items)
    (circ, window), (lin, _) = exact_stop_cp_parts(items, plan)
    assert window[0] == 0.0 and circ.times[1] == pytest.approx(1.0 / 250.0)
    amax = ur5.max_acceleration
    at_samples = np.abs(np.diff(circ.velocities, axis=0)) / (amax * np.diff(circ.times)[:, None])
    assert 0.99 < at_samples.max() <= RTOL
    t = np.arange(0.0, window[1], 1e-3)
    qd = plan.sample(t)[1]
    between = np.abs(np.diff(qd, axis=0)) / (amax * 1e-3)
    assert 1.09 < between.max() < CUBIC_STEP
    i, j = np.unravel_index(np.argmax(between), between.shape)
    assert ur5.joint_names[j] == 'elbow_joint' and 0.648 <= t[i] < 0.652


# ----------------------------------------------------------------- known failures of others
# Three cases that made MoveIt's Pilz sequence planner fail (translated into the arms'
# workspaces): each is blended within the limits or falls back with a reason.


def _hairpin(planner, robot, radius):
    """LIN along +y for 0.5 m, then back and up 0.1 m (a 169 degree turn)."""
    q0 = start_of(robot)
    R = planner.tcp_pose(q0).rotation
    base = np.array([0.4, -0.25, 0.35]) if robot.n_joints == 6 else np.array([0.45, -0.25, 0.4])
    a = pin.SE3(R, base)
    b = pin.SE3(R, base + [0.0, 0.5, 0.0])
    c = pin.SE3(R, base + [0.0, 0.0, 0.1])
    return q0, [SequenceItem('ptp_pose', a, 0.0), SequenceItem('lin', b, radius),
                SequenceItem('lin', c)]


@pytest.mark.parametrize('name, radius', [('ur5', 0.02), ('ur5', 0.045), ('ur5', 0.07),
                                          ('panda', 0.045)])
def test_hairpin_at_a_tenth_of_the_speed_blends_within_the_limits(ur5, panda, name, radius):
    robot = {'ur5': ur5, 'panda': panda}[name]
    planner = planner_for(robot, **{'cartesian.max_velocity': 0.025,
                                    'cartesian.max_acceleration': 0.1,
                                    'ptp.velocity_scaling': 0.1,
                                    'ptp.acceleration_scaling': 0.1})
    q0, items = _hairpin(planner, robot, radius)
    plan = plan_and_check(planner, q0, items)
    b = plan.info['blends'][1]
    assert b['radius'] == pytest.approx(radius) or b['reason']


def test_ptp_goals_two_decimetres_apart_with_a_radius_just_below_half(ur5):
    planner = planner_for(ur5, blend_radius=0.099)
    q0 = UR5_HOME
    p0 = planner.tcp_pose(q0)
    corners = [[0.2, 0.0, 0.0], [0.2, 0.2, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.0]]
    items = [SequenceItem('ptp_pose', moved(p0, c)) for c in corners]
    plan = plan_and_check(planner, q0, items)
    assert np.all(np.diff(plan.times) > 0.0)
    assert len(np.unique(plan.times)) == plan.times.size
    assert any(b['radius'] > 0.0 for b in plan.info['blends'])


@pytest.mark.parametrize('name', ['ur5', 'panda'])
def test_orientation_change_inside_the_sphere_keeps_the_joint_limits(ur5, panda, name):
    robot = {'ur5': ur5, 'panda': panda}[name]
    planner = planner_for(robot, blend_radius=0.05)
    q0 = start_of(robot)
    p0 = planner.tcp_pose(q0)
    turn = pin.utils.rpyToMatrix(0.0, 0.0, 1.5)
    items = [SequenceItem('lin', moved(p0, [0.1, 0.0, 0.0])),
             SequenceItem('lin', moved(p0, [0.1, 0.1, 0.0], turn))]
    plan = plan_and_check(planner, q0, items)
    assert plan.info['blends'][0]['radius'] == pytest.approx(0.05)
    assert plan.peak_velocity_fraction <= RTOL


def test_a_stop_inside_a_transition_brakes_along_the_blended_path(ur5):
    planner = planner_for(ur5, blend_radius=0.03)
    q0 = UR5_HOME
    p0 = planner.tcp_pose(q0)
    items = [SequenceItem('lin', moved(p0, c)) for c in ([0.12, 0, 0], [0.12, 0.12, 0])]
    plan = planner.plan_sequence(q0, items)
    t0, t1 = plan.info['blends'][0]['window']
    ex = MotionExecutor(q0, ur5.max_velocity, ur5.max_acceleration, lower=ur5.lower,
                        upper=ur5.upper, joint_names=ur5.joint_names)
    ex.submit(Motion(plan.trajectory, '1', 'sequence', {}), 0.0)
    q, qd, t = [], [], 0.0
    while t < 0.5 * (t0 + t1):
        t += 0.004
        sp = ex.tick(t)
    ex.stop(t)
    while not ex.is_idle:
        t += 0.004
        sp = ex.tick(t)
        q.append(sp.q)
        qd.append(sp.qd)
    assert [e.kind for e in ex.pop_events()] == ['started', 'stopped']
    q, qd = np.array(q), np.array(qd)
    assert np.all(np.abs(qd) <= ur5.max_velocity * RTOL) and np.max(np.abs(qd[-1])) == 0.0
    # Every setpoint of the stop lies on the blended path (densely sampled): the stop did
    # not leave the path or cut the corner; it ends short of the goal.
    dense = planner.robot.fk_batch(plan.sample(np.arange(0.0, plan.duration, 2e-4))[0])[0]
    tcp = planner.robot.fk_batch(q)[0]
    gap = np.min(np.linalg.norm(tcp[:, None, :] - dense[None, :, :], axis=2), axis=1)
    assert gap.max() <= 1e-4
    assert np.linalg.norm(tcp[-1] - dense[-1]) > 0.01
