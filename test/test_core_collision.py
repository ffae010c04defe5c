"""Collision checking: self-collisions, obstacles, padding, the dense check between samples."""

import logging
import math

from hypothesis import given, settings as hsettings, strategies as st
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner import demo
from cp_ptp_planner.core.collision import (
    CollisionScene, find_objects_file, load_obstacles, Obstacle, obstacles_from_data)
from cp_ptp_planner.core.errors import CollisionError, InvalidInputError, RobotModelError
from cp_ptp_planner.core.kinematics import RobotModel
from cp_ptp_planner.core.planner import Planner
from cp_ptp_planner.core.sequence import plan_lin_path
from cp_ptp_planner.core.settings import PlannerSettings

# The UR5 with its elbow folded back (2.9 rad) and the arm upright: the wrist lies on the
# upper arm. The Panda leaning back with its elbow folded: the hand reaches its shoulder.
UR5_FOLDED = [0.0, -1.5708, 2.9, 0.0, 0.0, 0.0]
PANDA_FOLDED = [0.0, -1.76, 0.0, -3.0, 0.0, 0.1, 0.0]


@pytest.fixture(scope='module')
def ur5():
    return RobotModel.load('ur5')


@pytest.fixture(scope='module')
def panda():
    return RobotModel.load('panda')


@pytest.fixture
def planner(ur5):
    return Planner(ur5, PlannerSettings())


def with_settings(planner, **flat):
    planner.settings = planner.settings.with_changes(
        {k.replace('__', '.'): v for k, v in flat.items()})
    return planner


def at(xyz, rotation=None):
    return pin.SE3(np.eye(3) if rotation is None else rotation, np.asarray(xyz, dtype=float))


def shifted(pose, dxyz):
    return pin.SE3(pose.rotation.copy(), pose.translation + np.asarray(dxyz, dtype=float))


# ----------------------------------------------------------------- the robots' geometry


@pytest.mark.parametrize('name, folded, pair', [
    ('ur5', UR5_FOLDED, ('upper_arm_link', 'wrist_1_link')),
    ('panda', PANDA_FOLDED, ('panda_link1', 'panda_hand'))])
def test_known_self_collisions_are_found_and_home_is_free(name, folded, pair, request):
    robot = request.getfixturevalue(name)
    assert robot.has_collision_geometry
    assert robot.collisions(robot.home) == []
    assert robot.distance(robot.home) > 0.005
    found = robot.collisions(folded)
    assert pair in found
    assert len(found) == len(set(found))          # a link of several shapes named once
    assert robot.distance(folded) < 0.0


def test_srdf_disabled_pairs_are_never_checked(ur5):
    scene = ur5.collision_scene()
    checked = {scene.names_of(k) for k in range(scene.self_pairs)}
    # Neighbours the SRDF disables: the upper arm and the forearm always touch at the elbow.
    assert ('upper_arm_link', 'forearm_link') not in checked
    assert ('wrist_1_link', 'wrist_2_link') not in checked
    assert ('base_link', 'forearm_link') in checked
    # Without the SRDF the same URDF checks every pair of links on different joints.
    bare = RobotModel.from_urdf(ur5.urdf_path, tip_frame='tool0', base_frame='base_link')
    assert bare.srdf_path is None
    bare_scene = bare.collision_scene()
    assert bare_scene.self_pairs == 8 * 7 // 2 - 1   # 8 shapes; wrist_3 and ee_link share
    srdf = RobotModel.from_urdf(ur5.urdf_path, tip_frame='tool0', base_frame='base_link',
                                srdf_path=ur5.srdf_path)
    assert srdf.collision_scene().self_pairs == scene.self_pairs == 17


def test_from_urdf_refuses_a_missing_srdf(ur5, tmp_path):
    with pytest.raises(RobotModelError, match='SRDF file'):
        RobotModel.from_urdf(ur5.urdf_path, srdf_path=tmp_path / 'none.srdf')


_TWO_LINKS = '''<robot name="bare">
  <link name="base"/><link name="a"/><link name="b"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" velocity="1" effort="1"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" velocity="1" effort="1"/></joint>
</robot>
'''


def test_a_robot_without_collision_geometry_says_so_once_and_plans(tmp_path, caplog):
    path = tmp_path / 'bare.urdf'
    path.write_text(_TWO_LINKS)
    robot = RobotModel.from_urdf(path)
    assert not robot.has_collision_geometry
    assert 'no <collision> elements' in robot.collision_geometry.note
    assert robot.collisions([0.0, 0.0]) == [] and robot.distance([0.0, 0.0]) == math.inf
    planner = Planner(robot, PlannerSettings(robot='', urdf_path=str(path)))
    with caplog.at_level(logging.WARNING):
        for goal in ([0.5, 0.5], [0.0, 0.0]):
            plan = planner.plan_ptp_joints(robot.home, [goal])
            assert plan.info['collision_check'] == 'no collision geometry'
    said = [r for r in caplog.records if 'no collision geometry' in r.getMessage()]
    assert len(said) == 1 and 'not checked for collisions' in planner.collision_note
    with pytest.raises(InvalidInputError, match='no collision geometry'):
        robot.collision_scene()


# ----------------------------------------------------------------- obstacles


@pytest.mark.parametrize('args, words', [
    (('', 'box', (1, 1, 1)), 'non-empty name'),
    (('a', 'cone', (1,)), "unknown shape 'cone'"),
    (('a', 'box', (1, 1)), 'needs 3 size'),
    (('a', 'cylinder', (1,)), 'needs 2 size'),
    (('a', 'sphere', (0.0,)), 'radius = 0.0 must be a positive'),
    (('a', 'box', (1, float('nan'), 1)), 'y = nan'),
    (('a', 'sphere', 'big'), 'size must be numbers'),
])
def test_bad_obstacles_are_refused_with_the_reason(args, words):
    with pytest.raises(InvalidInputError, match=words):
        Obstacle(*args)


def test_obstacle_pose_must_be_a_finite_rotation():
    with pytest.raises(InvalidInputError, match='pinocchio.SE3'):
        Obstacle('a', 'sphere', 0.1, np.eye(4))
    bad = pin.SE3.Identity()
    bad.rotation = np.diag([1.0, 1.0, -1.0])
    with pytest.raises(InvalidInputError, match='not a rotation'):
        Obstacle('a', 'sphere', 0.1, bad)


def test_padding_grows_each_shape_as_documented():
    box = Obstacle('b', 'box', (0.2, 0.4, 0.6)).geometry(0.01)
    np.testing.assert_allclose(box.halfSide, [0.11, 0.21, 0.31])
    assert Obstacle('s', 'sphere', 0.1).geometry(0.01).radius == pytest.approx(0.11)
    cyl = Obstacle('c', 'cylinder', (0.1, 0.5)).geometry(0.01)
    assert cyl.radius == pytest.approx(0.11) and cyl.halfLength == pytest.approx(0.26)
    assert Obstacle('b', 'box', (0.2, 0.4, 0.6)).bounding_radius(0.01) == pytest.approx(
        math.sqrt(0.11 ** 2 + 0.21 ** 2 + 0.31 ** 2))


def test_the_distance_to_an_obstacle_shrinks_by_the_padding(ur5):
    tcp = ur5.fk(ur5.home).translation
    sphere = Obstacle('ball', 'sphere', 0.05, at(tcp + [0.0, 0.0, -0.25]))
    free = ur5.collision_scene([sphere], 0.0).distance(ur5.home, 'obstacles')
    padded = ur5.collision_scene([sphere], 0.02).distance(ur5.home, 'obstacles')
    assert 0.05 < free < 0.25
    assert padded == pytest.approx(free - 0.02, abs=1e-6)
    touching = ur5.collisions(ur5.home, [sphere], padding=free + 0.01)
    assert touching and all(b == 'ball' for _, b in touching)
    assert ur5.collisions(ur5.home, [sphere], padding=free - 0.01) == []


def test_objects_file_round_trip_and_errors(tmp_path):
    table = Obstacle('table', 'box', (1.0, 0.5, 0.05),
                     pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.3])), np.array([0.3, 0.0, -0.1])))
    data = {'obstacles': [table.to_data(), {'name': 'ball', 'shape': 'sphere', 'size': 0.1}]}
    back = obstacles_from_data(data)
    assert [o.name for o in back] == ['table', 'ball']
    assert back[0].pose.isApprox(table.pose, 1e-12) and back[0].size == table.size
    assert back[1].pose.isIdentity() and back[1].size == (0.1,)
    for entries, words in (
            ([{'name': 'a', 'shape': 'box', 'size': [1, 1, 1], 'colour': 'red'}],
             'unknown key'),
            ([{'name': 'a', 'shape': 'sphere', 'size': 1}] * 2, 'used twice'),
            ([{'name': 'a', 'shape': 'sphere', 'size': 1, 'orientation': [0, 0, 0, 2]}],
             'not a unit quaternion'),
            ([{'name': 'a', 'shape': 'sphere', 'size': 1, 'position': [0, 0]}],
             'position needs 3'),
            ('table', 'expected a list')):
        with pytest.raises(InvalidInputError, match=words):
            obstacles_from_data(entries, 'cell.yaml')
    with pytest.raises(InvalidInputError, match='not found'):
        find_objects_file(tmp_path / 'missing.yaml')
    shipped = load_obstacles(find_objects_file('ur5_obstacles.yaml'))
    assert [o.name for o in shipped] == ['table', 'wall']


# ----------------------------------------------------------------- plans against obstacles


def test_lin_through_a_box_is_rejected_with_the_link_the_box_and_the_time(planner, ur5):
    start = ur5.fk(ur5.home)
    goal = shifted(start, [0.0, -0.4, 0.0])
    free = planner.plan_lin(ur5.home, goal)
    assert free.info['collision_check'] == '0 obstacle(s)'
    box = Obstacle('crate', 'box', (0.1, 0.1, 0.1), at(start.translation + [0, -0.2, 0]))
    planner.set_obstacles([box])
    with pytest.raises(CollisionError) as info:
        planner.plan_lin(ur5.home, goal)
    err = info.value
    assert err.pair[1] == 'crate' and err.pair[0] in ur5.collision_scene().names
    assert 0.0 < err.time < free.duration and err.penetration > 0.0
    assert str(err).startswith(f'lin: at t = {err.time:.3g} s link ')
    assert "would touch obstacle 'crate'" in str(err) and 'padding of 10 mm' in str(err)
    assert ('crate' in dict(planner.collisions(err.q)).values())
    # Disabled (a live setting): planned as before.
    with_settings(planner, collision__enabled=False)
    assert planner.plan_lin(ur5.home, goal).info['collision_check'] == 'disabled'


def test_ptp_sweeping_through_a_sphere_is_rejected(planner, ur5):
    goal = ur5.home + np.array([1.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    plan = planner.plan_ptp_joints(ur5.home, [goal])
    middle = plan.tcp_positions[len(plan.times) // 2]
    planner.set_obstacles([Obstacle('ball', 'sphere', 0.04, at(middle))])
    # Both ends are free: only the sweep touches the ball.
    assert planner.collisions(ur5.home) == [] and planner.collisions(goal) == []
    with pytest.raises(CollisionError, match=r"^ptp: at t = .* would touch obstacle 'ball'"):
        planner.plan_ptp_joints(ur5.home, [goal])


def _clearance_box(planner, ur5, plan, clearance):
    """A wide box under the plan whose top face is ``clearance`` below the robot."""
    probe = Obstacle('floor', 'box', (3.0, 3.0, 0.1), at([0.0, 0.0, -1.0]))
    scene = ur5.collision_scene([probe], 0.0)
    gap = min(scene.distance(q, 'obstacles') for q in plan.positions)
    return Obstacle('floor', 'box', (3.0, 3.0, 0.1), at([0.0, 0.0, -1.0 + gap - clearance]))


def test_a_motion_2_cm_over_a_box_needs_a_padding_below_2_cm(planner, ur5):
    start = ur5.fk(ur5.home)
    goal = shifted(start, [0.1, -0.3, -0.1])
    plan = planner.plan_lin(ur5.home, goal)
    box = _clearance_box(planner, ur5, plan, 0.02)
    assert ur5.collision_scene([box], 0.0).distance(ur5.home, 'obstacles') >= 0.02 - 1e-9
    planner.set_obstacles([box])
    with_settings(planner, collision__padding=0.01)
    assert planner.plan_lin(ur5.home, goal).duration == pytest.approx(plan.duration)
    with_settings(planner, collision__padding=0.03)
    with pytest.raises(CollisionError, match=r"obstacle 'floor' .*padding of 30 mm"):
        planner.plan_lin(ur5.home, goal)


def test_the_start_already_in_collision_says_so(planner, ur5):
    tcp = ur5.fk(ur5.home).translation
    planner.set_obstacles([Obstacle('post', 'cylinder', (0.05, 0.3), at(tcp))])
    with pytest.raises(CollisionError, match='start configuration is already in collision'):
        planner.plan_home(ur5.home)


def test_a_thin_plate_between_two_samples_is_found_at_full_speed(ur5):
    """10 Hz samples at full joint speed are ~30 cm apart at the flange: the dense check
    finds a 5 mm plate crossed between two samples that no sample touches."""
    planner = Planner(ur5, PlannerSettings().with_changes(
        {'sampling_rate': 10, 'collision.padding': 0.0}))
    goal = ur5.home + np.array([2.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    plan = planner.plan_ptp_joints(ur5.home, [goal])
    speed = np.abs(plan.velocities[:, 0])
    k = int(np.argmax(speed[:-1] + speed[1:]))
    assert speed[k] == pytest.approx(ur5.max_velocity[0], rel=1e-6)   # full speed
    a, b = plan.tcp_positions[k], plan.tcp_positions[k + 1]
    chord = (b - a) / np.linalg.norm(b - a)
    # The plate's thin axis (its local x) along the chord, centred half-way.
    x = chord
    z = np.array([0.0, 0.0, 1.0])
    y = np.cross(z, x)
    plate = Obstacle('plate', 'box', (0.005, 0.08, 0.08),
                     at((a + b) / 2.0, np.column_stack([x, y, np.cross(x, y)])))
    scene = ur5.collision_scene([plate], 0.0)
    assert all(scene.distance(q, 'obstacles') > 0.0 for q in plan.positions)
    planner.set_obstacles([plate])
    # Checked only at the samples (a step of 1 m), the plate is missed ...
    with_settings(planner, collision__max_step=1.0)
    assert planner.plan_ptp_joints(ur5.home, [goal]).duration == pytest.approx(plan.duration)
    # ... with the default 5 mm step it is not.
    with_settings(planner, collision__max_step=0.005)
    with pytest.raises(CollisionError, match="obstacle 'plate'") as info:
        planner.plan_ptp_joints(ur5.home, [goal])
    assert plan.times[k] < info.value.time < plan.times[k + 1]


def test_no_robot_point_moves_more_than_max_step_between_checks(ur5):
    """The bound from the joint speeds and link extents holds for the shapes' points."""
    planner = Planner(ur5, PlannerSettings().with_changes({'sampling_rate': 20}))
    goal = ur5.home + np.array([1.5, -0.8, 1.0, 1.2, -1.0, 2.0])
    plan = planner.plan_ptp_joints(ur5.home, [goal])
    scene = ur5.collision_scene()
    max_step = 0.01
    extra = scene.check_times(plan.times, plan.positions, plan.velocities,
                              ur5.max_acceleration, max_step)
    times = np.sort(np.concatenate([plan.times, extra]))
    assert extra.size > 5 * plan.times.size          # the samples alone are far apart
    Q = plan.sample(times)[0]
    # Points of every shape: its origin and the corners of its local bounding box.
    model, data = ur5.model, ur5.model.createData()
    geom, gdata = scene.geometry_model, scene.geometry_model.createData()
    points = []
    for q in Q:
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, geom, gdata)
        row = []
        for g in range(scene.n_robot):
            shape = geom.geometryObjects[g].geometry
            shape.computeLocalAABB()
            lo, hi = shape.aabb_local.min_, shape.aabb_local.max_
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                for z in (lo[2], hi[2])])
            M = gdata.oMg[g]
            row.append(corners @ M.rotation.T + M.translation)
        points.append(np.vstack(row))
    steps = np.linalg.norm(np.diff(np.array(points), axis=0), axis=2)
    assert steps.max() <= max_step * (1 + 1e-9)
    # ... and the bound is not absurdly loose (fewer than 20x the checks needed).
    assert steps.max() > max_step / 20


@hsettings(max_examples=20, deadline=None)
@given(data=st.data())
def test_accepted_plans_are_free_at_ten_times_the_density(ur5, data):
    planner = Planner(ur5, PlannerSettings().with_changes({'collision.padding': 0.0}))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31), label='seed'))
    tcp = ur5.fk(ur5.home).translation
    obstacles = []
    for i in range(data.draw(st.integers(1, 4), label='obstacles')):
        shape = data.draw(st.sampled_from(['box', 'sphere', 'cylinder']))
        size = {'box': rng.uniform(0.02, 0.3, 3), 'sphere': rng.uniform(0.02, 0.15, 1),
                'cylinder': rng.uniform(0.02, 0.15, 2)}[shape]
        pose = pin.SE3(pin.exp3(rng.normal(size=3)), tcp + rng.uniform(-0.5, 0.5, 3))
        obstacles.append(Obstacle(f'o{i}', shape, size, pose))
    planner.set_obstacles(obstacles)
    if data.draw(st.booleans(), label='lin'):
        goal = shifted(ur5.fk(ur5.home), rng.uniform(-0.25, 0.25, 3))
        plan_fn = lambda: planner.plan_lin(ur5.home, goal)  # noqa: E731
    else:
        goal_q = np.clip(ur5.home + rng.uniform(-1.5, 1.5, 6), ur5.lower, ur5.upper)
        plan_fn = lambda: planner.plan_ptp_joints(ur5.home, [goal_q])  # noqa: E731
    try:
        plan = plan_fn()
    except CollisionError as err:
        # A rejection names a real contact at the configuration it reports.
        assert err.pair in planner.collisions(err.q) or planner.distance(err.q) <= 1e-9
        return
    except InvalidInputError:
        raise
    except Exception:  # noqa: B902  unreachable LIN goals etc. are not this test's subject
        return
    checks = plan.info['collision_checks']
    times = np.linspace(0.0, plan.duration, 10 * checks)
    scene = CollisionScene(ur5, obstacles, 0.0)
    for q in plan.sample(times)[0]:
        assert not scene.in_collision(q)


def test_the_ur5_cell_file_does_not_stop_the_demo_program(ur5):
    planner = Planner(ur5, PlannerSettings().with_changes(
        {'collision.objects_file': 'ur5_obstacles.yaml'}))
    assert [o.name for o in planner.obstacles] == ['table', 'wall']
    q = ur5.home
    for step in demo.build_program(ur5):
        with_settings(planner, **step.params)
        target = step.target
        plan = {'go_home': lambda: planner.plan_home(q),
                'ptp': lambda: planner.plan_ptp_joints(q, [target]),
                'ptp_pose': lambda: planner.plan_ptp_pose(q, target),
                'lin': lambda: planner.plan_lin(q, target),
                'move_lin': lambda: planner.plan_lin(q, target),
                'circ': lambda: planner.plan_circ(q, *target),
                'spline': lambda: planner.plan_spline(q, target),
                'lin_path': lambda: plan_lin_path(planner, q, target)}[step.kind]()
        assert plan.info['collision_check'] == '2 obstacle(s)', step.label
        q = plan.goal
    # The cell is close enough to matter: a LIN down through the table is refused.
    down = shifted(ur5.fk(ur5.home), [0.0, 0.0, -0.45])
    with pytest.raises(CollisionError, match="obstacle 'table'"):
        planner.plan_lin(ur5.home, down)


def test_collision_settings_validate_like_the_other_parameters():
    s = PlannerSettings()
    assert (s.collision.enabled, s.collision.padding, s.collision.max_step,
            s.collision.objects_file) == (True, 0.01, 0.005, '')
    assert s.with_changes({'collision.enabled': False}).collision.enabled is False
    for name, value, words in (('collision.enabled', 'false', 'true or false'),
                               ('collision.enabled', 1, 'true or false'),
                               ('collision.padding', -0.01, 'out of range'),
                               ('collision.max_step', 0.0, r'allowed: \(0, 1\] m')):
        with pytest.raises(InvalidInputError, match=words):
            s.with_changes({name: value})
    assert s.to_flat()['collision.enabled'] is True


# ----------------------------------------------------------------- distance certificates

def _random_motion(ur5, rng, rate):
    planner = Planner(ur5, PlannerSettings().with_changes({'sampling_rate': rate,
                                                           'collision.enabled': False}))
    goal = np.clip(ur5.home + rng.uniform(-1.5, 1.5, 6), ur5.lower, ur5.upper)
    return planner.plan_ptp_joints(ur5.home, [goal])


@hsettings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31), rate=st.sampled_from([20, 250]))
def test_no_pair_comes_closer_than_its_approach_bound(ur5, seed, rate):
    """The bound a certificate relies on, against the exact distances along a motion."""
    rng = np.random.default_rng(seed)
    plan = _random_motion(ur5, rng, rate)
    tcp = ur5.fk(ur5.home).translation
    scene = CollisionScene(ur5, [Obstacle('ball', 'sphere', [0.05],
                                          at(tcp + rng.uniform(-0.4, 0.4, 3)))], 0.0)
    bounds = np.cumsum(scene.approach_bounds(plan.times, plan.velocities,
                                             ur5.max_acceleration), axis=0)
    assert bounds.shape == (plan.times.size - 1, len(scene.geometry_model.collisionPairs))
    # Between the samples too: 4 configurations per interval from the trajectory itself.
    fine = np.linspace(0.0, plan.duration, 4 * plan.times.size)
    k = np.clip(np.searchsorted(plan.times, fine, side='right') - 1, 0, plan.times.size - 2)
    d0 = scene.pair_distances(plan.positions[0])
    for t, kk in zip(fine, k):
        d = scene.pair_distances(plan.sample(t)[0])
        # Shrunk by no more than the bound up to the end of the interval holding t.
        assert np.all(d0 - d <= bounds[kk] + 1e-9)


def test_joints_that_move_both_shapes_do_not_count(ur5):
    """Forearm against the tool flange: the shoulder and the elbow move both rigidly."""
    scene = CollisionScene(ur5, [], 0.0)
    names = [scene.names_of(k) for k in range(len(scene.geometry_model.collisionPairs))]
    pair = names.index(('forearm_link', 'ee_link'))
    levers = scene._pair_levers[pair]
    assert np.all(levers[:3] == 0.0) and np.all(levers[3:] > 0.0)
    base = names.index(('base_link', 'ee_link'))     # the base moves with no joint
    assert np.all(scene._pair_levers[base] > 0.0)
    # A shoulder and elbow motion leaves that pair's distance as it was.
    q = np.array(ur5.home, dtype=float)
    d = scene.pair_distances(q)[pair]
    moved = scene.pair_distances(q + [0.7, -0.4, 0.5, 0, 0, 0])
    assert moved[pair] == pytest.approx(d, abs=1e-9)
    assert moved[base] != pytest.approx(scene.pair_distances(q)[base], abs=1e-3)


def test_certificates_cover_a_free_motion_with_a_few_distances(ur5):
    planner = Planner(ur5, PlannerSettings().with_changes({'sampling_rate': 1000}))
    tcp = ur5.fk(ur5.home)
    plan = planner.plan_lin(ur5.home, shifted(tcp, [0.0, 0.1, 0.0]))
    assert plan.info['collision_checks'] < plan.times.size / 20


@hsettings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31), rate=st.sampled_from([50, 250, 1000]))
def test_accepted_plans_are_free_at_and_between_every_sample(ur5, seed, rate):
    """With certificates as without: every sample and 5 points between each pair are free."""
    rng = np.random.default_rng(seed)
    tcp = ur5.fk(ur5.home).translation
    obstacles = [Obstacle(f'o{i}', 'sphere', [rng.uniform(0.03, 0.12)],
                          at(tcp + rng.uniform(-0.45, 0.45, 3))) for i in range(3)]
    planner = Planner(ur5, PlannerSettings().with_changes({'sampling_rate': rate,
                                                           'collision.padding': 0.0}))
    planner.set_obstacles(obstacles)
    goal_q = np.clip(ur5.home + rng.uniform(-1.2, 1.2, 6), ur5.lower, ur5.upper)
    try:
        plan = planner.plan_ptp_joints(ur5.home, [goal_q])
    except CollisionError as err:
        assert err.pair in planner.collisions(err.q) or planner.distance(err.q) <= 1e-9
        # The contact it names is the first one: the motion before it is free (a start
        # in contact is reported at t = 0).
        scene = CollisionScene(ur5, obstacles, 0.0)
        if err.time == 0.0:
            assert scene.in_collision(ur5.home)
            return
        unchecked = Planner(ur5, planner.settings.with_changes({'collision.enabled': False}))
        motion = unchecked.plan_ptp_joints(ur5.home, [goal_q])
        for q in motion.sample(np.linspace(0.0, err.time, 50, endpoint=False))[0]:
            assert not scene.in_collision(q)
        return
    scene = CollisionScene(ur5, obstacles, 0.0)
    times = np.linspace(0.0, plan.duration, 6 * plan.times.size)
    for q in plan.sample(np.concatenate([plan.times, times]))[0]:
        assert not scene.in_collision(q)
