"""Tests of core.kinematics: robot loading, limits, FK, Jacobian, IK."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner.core.errors import (
    InvalidInputError, JointLimitError, RobotModelError)
from cp_ptp_planner.core.kinematics import (
    IKOptions, IKResult, load_robot_config, RobotModel, SUPPORTED_ROBOTS)

pytestmark = pytest.mark.timeout(120)

EXPECTED = {
    # name: (planned joints, base frame, tip frame, URDF file name)
    'ur3': (6, 'base_link', 'tool0', 'ur3_robot.urdf'),
    'ur5': (6, 'base_link', 'tool0', 'ur5_robot.urdf'),
    'ur10': (6, 'base_link', 'tool0', 'ur10_robot.urdf'),
    'panda': (7, 'panda_link0', 'panda_hand_tcp', 'panda.urdf'),
    'xarm7': (7, 'link_base', 'link_eef', 'xarm7.urdf'),
    'z1': (6, 'link00', 'gripperStator', 'z1.urdf'),
}

_CACHE = {}


def robot(name, **kwargs):
    key = (name, tuple(sorted(kwargs.items())))
    if key not in _CACHE:
        _CACHE[key] = RobotModel.load(name, **kwargs)
    return _CACHE[key]


def random_configurations(model, count, seed):
    rng = np.random.default_rng(seed)
    return model.lower + rng.random((count, model.n_joints)) * (model.upper - model.lower)


def pose_errors(a, b):
    return (float(np.linalg.norm(a.translation - b.translation)),
            float(np.linalg.norm(pin.log3(a.rotation.T @ b.rotation))))


# ----------------------------------------------------------------------------- loading

@pytest.mark.parametrize('name', sorted(EXPECTED))
def test_load_supported_robot(name):
    n, base, tip, filename = EXPECTED[name]
    model = robot(name)
    assert model.name == name
    assert model.urdf_path.endswith(filename)
    assert (model.n_joints, model.base_frame, model.tip_frame) == (n, base, tip)
    assert len(model.joint_names) == n
    for arr in (model.lower, model.upper, model.max_velocity, model.max_acceleration,
                model.home):
        assert arr.shape == (n,)
    assert np.all(model.lower < model.upper)
    assert np.all(model.max_velocity > 0) and np.all(model.max_acceleration > 0)
    # Home: inside the limits, away from singularities, elbow bent.
    assert model.within_limits(model.home)
    assert model.manipulability(model.home) > 1e-3


def test_supported_robot_list():
    assert set(SUPPORTED_ROBOTS) == set(EXPECTED)


def test_panda_fingers_and_z1_gripper_are_locked():
    panda = robot('panda')
    assert panda.joint_names == [f'panda_joint{i}' for i in range(1, 8)]
    assert set(panda.locked_joints) == {'panda_finger_joint1', 'panda_finger_joint2'}
    assert panda.model.nq == 7
    z1 = robot('z1')
    assert 'jointGripper' not in z1.joint_names
    assert set(z1.locked_joints) == {'jointGripper'}


def test_limits_come_from_urdf_and_yaml():
    ur5 = robot('ur5')
    np.testing.assert_allclose(ur5.lower, [-2 * math.pi] * 2 + [-math.pi] + [-2 * math.pi] * 3,
                               atol=1e-9)
    np.testing.assert_allclose(ur5.max_velocity, [3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
    panda = robot('panda')
    np.testing.assert_allclose(panda.upper[3], -0.0698)
    np.testing.assert_allclose(panda.max_acceleration, [15, 7.5, 10, 12.5, 15, 20, 20])
    config = load_robot_config()
    for name in EXPECTED:
        entry = config['robots'][name]
        model = robot(name)
        assert entry['joints'] == model.joint_names
        np.testing.assert_allclose(model.max_acceleration, entry['max_acceleration'])
        np.testing.assert_allclose(model.max_jerk, entry['max_jerk'])
        np.testing.assert_allclose(model.home, entry['home'])
    # Franka's specification (rad/s^3); the others a 0.1 s ramp to their acceleration.
    np.testing.assert_allclose(panda.max_jerk, [7500, 3750, 5000, 6250, 7500, 10000, 10000])
    np.testing.assert_allclose(ur5.max_jerk, ur5.max_acceleration / 0.1)


def test_ur3_is_not_the_ur5():
    # example_robot_data.load('ur3') returns the UR5 model; ours must be the UR3.
    ur3, ur5 = robot('ur3'), robot('ur5')
    assert 'ur3' in ur3.urdf_path and 'ur5' not in ur3.urdf_path
    zero = np.zeros(6)
    # UR3 DH: a2 = -0.24365, a3 = -0.21325 (UR5: -0.425, -0.39225).
    assert ur3.fk(zero).translation[0] == pytest.approx(0.24365 + 0.21325, abs=1e-9)
    assert ur5.fk(zero).translation[0] == pytest.approx(0.425 + 0.39225, abs=1e-9)


def test_robot_config_file_errors_and_override(tmp_path):
    with pytest.raises(RobotModelError, match='not found'):
        load_robot_config(tmp_path / 'none.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('robots: [unclosed')
    with pytest.raises(RobotModelError, match='cannot read robot config'):
        load_robot_config(bad)
    empty = tmp_path / 'empty.yaml'
    empty.write_text('default_max_acceleration: 2.0\n')
    with pytest.raises(RobotModelError, match='no top-level "robots"'):
        load_robot_config(empty)
    # A custom file: other accelerations and home for the UR5.
    custom = tmp_path / 'robots.yaml'
    custom.write_text(
        'default_max_acceleration: 2.0\nrobots:\n  ur5:\n    base_frame: base_link\n'
        '    tip_frame: wrist_3_link\n    joints: [shoulder_pan_joint, shoulder_lift_joint,'
        ' elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]\n'
        '    max_acceleration: [1, 2, 3, 4, 5, 6]\n    home: [0, -1, 1, -1, -1, 0]\n')
    model = RobotModel.load('ur5', config_path=custom)
    assert model.tip_frame == 'wrist_3_link'
    np.testing.assert_allclose(model.max_acceleration, [1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(model.home, [0, -1, 1, -1, -1, 0])
    # No max_jerk in that file and no default_max_jerk: the built-in default.
    np.testing.assert_allclose(model.max_jerk, 50.0)
    with pytest.raises(RobotModelError, match='unknown robot'):
        RobotModel.load('panda', config_path=custom)


def test_unknown_robot_lists_valid_names():
    with pytest.raises(RobotModelError) as info:
        RobotModel.load('ur42')
    for name in EXPECTED:
        assert name in str(info.value)


def test_bad_urdf_path(tmp_path):
    with pytest.raises(RobotModelError, match='does not exist'):
        RobotModel.from_urdf(tmp_path / 'missing.urdf')
    broken = tmp_path / 'broken.urdf'
    broken.write_text('<robot name="x"><link name="a"></robot')
    with pytest.raises(RobotModelError, match='cannot parse URDF'):
        RobotModel.from_urdf(broken)


def test_unknown_frames_and_joints():
    with pytest.raises(RobotModelError, match="tip frame 'nope'.*tool0"):
        RobotModel.load('ur5', tip_frame='nope')
    with pytest.raises(RobotModelError, match="base frame 'nope'"):
        RobotModel.load('ur5', base_frame='nope')
    with pytest.raises(RobotModelError, match='moves with joint'):
        RobotModel.load('ur5', base_frame='forearm_link')
    with pytest.raises(RobotModelError, match='do not move tip frame'):
        RobotModel.load('panda', joint_names=['panda_joint1', 'panda_finger_joint1'])


def test_from_urdf_defaults():
    ur5 = robot('ur5')
    model = RobotModel.from_urdf(ur5.urdf_path)
    assert (model.base_frame, model.tip_frame) == ('base_link', 'tool0')
    assert model.joint_names == ur5.joint_names
    config = load_robot_config()
    np.testing.assert_allclose(model.max_acceleration, config['default_max_acceleration'])
    np.testing.assert_allclose(model.home, 0.5 * (model.lower + model.upper))
    np.testing.assert_allclose(model.max_jerk, config['default_max_jerk'])
    model = RobotModel.from_urdf(ur5.urdf_path, max_acceleration=[1, 2, 3, 4, 5, 6],
                                 max_jerk=[10, 20, 30, 40, 50, 60])
    np.testing.assert_allclose(model.max_acceleration, [1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(model.max_jerk, [10, 20, 30, 40, 50, 60])
    with pytest.raises(RobotModelError, match='max_jerk must be positive'):
        RobotModel.from_urdf(ur5.urdf_path, max_jerk=0.0)
    with pytest.raises(RobotModelError, match='one value per planned joint'):
        RobotModel.from_urdf(ur5.urdf_path, max_acceleration=[1, 2])
    panda = RobotModel.from_urdf(robot('panda').urdf_path, tip_frame='panda_link8')
    assert panda.joint_names == robot('panda').joint_names


TINY_URDF = '''<robot name="tiny">
  <link name="world"/>
  <link name="base"/>
  <joint name="fix" type="fixed"><parent link="world"/><child link="base"/>
    <origin xyz="0 0 0.5" rpy="0 0 1.5707963267948966"/></joint>
  <link name="l1"/>
  <joint name="turn" type="{kind}"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" velocity="1.5" effort="10"/></joint>
  <link name="l2"/>
  <joint name="slide" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.3" velocity="0.5" effort="10"/></joint>
  <link name="tool"/>
  <joint name="flange" type="fixed"><parent link="l2"/><child link="tool"/>
    <origin xyz="0.05 0 0"/></joint>
</robot>
'''


def test_from_urdf_generic_arm_with_prismatic_joint(tmp_path):
    path = tmp_path / 'tiny.urdf'
    path.write_text(TINY_URDF.format(kind='revolute'))
    model = RobotModel.from_urdf(path, max_acceleration=[2.0, 1.0])
    assert (model.name, model.base_frame, model.tip_frame) == ('tiny', 'base', 'tool')
    assert model.joint_names == ['turn', 'slide']
    np.testing.assert_allclose(model.max_velocity, [1.5, 0.5])
    np.testing.assert_allclose(model.home, [0.0, 0.15])
    # In the base frame (turned and lifted in the world): x = 0.2 + slide + 0.05 at turn 0.
    pose = model.fk(np.array([0.0, 0.1]))
    np.testing.assert_allclose(pose.translation, [0.35, 0.0, 0.1], atol=1e-12)
    pose = model.fk(np.array([math.pi / 2, 0.0]))
    np.testing.assert_allclose(pose.translation, [0.0, 0.25, 0.1], atol=1e-12)
    for q in random_configurations(model, 10, 4):
        target = model.fk(q)
        res = model.ik(target, model.home)
        assert res.success and model.within_limits(res.q)
        np.testing.assert_allclose(res.q, q, atol=1e-6)
    # The slide cannot reach 0.6 m: no solution, the slide stays inside its limit.
    res = model.ik(pin.SE3(np.eye(3), np.array([0.6, 0.0, 0.1])), model.home,
                   IKOptions(max_restarts=2))
    assert not res.success and 'no solution' in res.reason
    assert model.within_limits(res.q)
    assert res.q[1] == pytest.approx(0.3, abs=1e-9)


def test_from_urdf_refuses_continuous_joints(tmp_path):
    path = tmp_path / 'tiny.urdf'
    path.write_text(TINY_URDF.format(kind='continuous'))
    with pytest.raises(RobotModelError, match="joint 'turn'.*continuous"):
        RobotModel.from_urdf(path)


def test_joints_left_out_are_locked_at_home():
    full = robot('ur5')
    five = robot('ur5', joint_names=tuple(full.joint_names[:5]))
    assert five.joint_names == full.joint_names[:5]
    np.testing.assert_allclose(five.locked_joints['wrist_3_joint'], [full.home[5]])
    assert max(pose_errors(five.fk(full.home[:5]), full.fk(full.home))) < 1e-12


# ----------------------------------------------------------------------------- limits

def test_check_limits_names_the_joint():
    ur5 = robot('ur5')
    q = ur5.home.copy()
    q[2] = 3.3
    assert not ur5.within_limits(q)
    assert ur5.within_limits(q, tol=0.2)
    with pytest.raises(JointLimitError, match="'elbow_joint' \\(index 2\\).*upper limit"):
        ur5.check_limits(q)
    with pytest.raises(InvalidInputError, match='must have 6 values'):
        ur5.check_limits(q[:5])
    q[0] = math.nan
    with pytest.raises(InvalidInputError, match='shoulder_pan_joint'):
        ur5.fk(q)


# ----------------------------------------------------------------------------- FK

def test_ur5_zero_configuration_fk():
    # Hand-derived from the UR5 DH parameters (d1 = 0.089159, a2 = -0.425, a3 = -0.39225,
    # d4 = 0.10915, d5 = 0.09465, d6 = 0.0823) and base_link, which is the DH base frame
    # turned by pi about z: x = -(a2 + a3), y = d4 + d6, z = d1 - d5. tool0 at q = 0:
    # its x axis along -x of base_link, y along +z, z (the tool axis) along +y.
    pose = robot('ur5').fk(np.zeros(6))
    np.testing.assert_allclose(pose.translation, [0.81725, 0.19145, 0.089159 - 0.09465],
                               atol=1e-9)
    np.testing.assert_allclose(pose.rotation, [[-1, 0, 0], [0, 0, 1], [0, 1, 0]], atol=1e-9)


def test_ur5_elbow_up_fk():
    # shoulder_lift = -pi/2 points the upper arm up: z = d1 + |a2| + |a3|... the forearm
    # too (elbow 0): the tool flange sits straight above the shoulder.
    q = np.array([0.0, -math.pi / 2, 0.0, 0.0, 0.0, 0.0])
    pose = robot('ur5').fk(q)
    np.testing.assert_allclose(pose.translation,
                               [0.09465, 0.19145, 0.089159 + 0.425 + 0.39225], atol=1e-9)


def test_panda_zero_configuration_fk():
    # Panda at q = 0: flange at z = 0.333 + 0.316 + 0.384 - 0.107 - 0.1034 (pointing down),
    # x = 0.088 (link 7 offset) .
    pose = robot('panda').fk(np.zeros(7))
    np.testing.assert_allclose(pose.translation,
                               [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107 - 0.1034],
                               atol=1e-9)
    np.testing.assert_allclose(pose.rotation[:, 2], [0, 0, -1], atol=1e-9)


def test_base_frame_changes_the_pose():
    # UR 'base' is base_link turned by pi about z (the real robot's base frame).
    q = robot('ur5').home
    a = robot('ur5').fk(q)
    b = robot('ur5', base_frame='base').fk(q)
    turn = pin.SE3(pin.utils.rotate('z', math.pi), np.zeros(3))
    err = pose_errors(turn * a, b)
    assert max(err) < 1e-9


def test_fk_batch_matches_fk():
    for name in ('ur5', 'panda'):
        for kwargs in ({}, {'base_frame': 'base'} if name == 'ur5' else {}):
            model = robot(name, **kwargs)
            Q = random_configurations(model, 5, 3)
            positions, rotations = model.fk_batch(Q)
            for k, q in enumerate(Q):
                pose = model.fk(q)
                np.testing.assert_allclose(positions[k], pose.translation, atol=1e-12)
                np.testing.assert_allclose(rotations[k], pose.rotation, atol=1e-12)
    with pytest.raises(InvalidInputError, match='Q must be'):
        robot('ur5').fk_batch(np.zeros((3, 5)))


def test_fk_batch_shapes_and_fresh_arrays():
    model = robot('ur5')
    positions, rotations = model.fk_batch(np.zeros((0, 6)))
    assert positions.shape == (0, 3) and rotations.shape == (0, 3, 3)
    Q = random_configurations(model, 4, 7)
    p1, r1 = model.fk_batch(Q)
    assert p1.shape == (4, 3) and r1.shape == (4, 3, 3)
    model.fk_batch(Q[::-1])          # a second call must not overwrite the first result
    np.testing.assert_array_equal(p1[0], model.fk(Q[0]).translation)
    np.testing.assert_array_equal(r1[3], model.fk(Q[3]).rotation)


def test_fk_returns_a_copy():
    model = robot('ur5')
    a = model.fk(model.home)
    model.fk(np.zeros(6))
    assert np.linalg.norm(a.translation - model.fk(model.home).translation) == 0.0


# ----------------------------------------------------------------------------- Jacobian

@pytest.mark.parametrize('name,kwargs', [('ur5', {}), ('ur5', {'base_frame': 'base'}),
                                         ('panda', {}), ('z1', {})])
def test_jacobian_matches_finite_differences(name, kwargs):
    model = robot(name, **kwargs)
    h = 1e-6
    for q in random_configurations(model, 3, 7):
        J = model.jacobian(q)
        assert J.shape == (6, model.n_joints)
        pose = model.fk(q)
        for i in range(model.n_joints):
            dq = np.zeros(model.n_joints)
            dq[i] = h
            plus, minus = model.fk(q + dq), model.fk(q - dq)
            linear = (plus.translation - minus.translation) / (2 * h)
            angular = (pin.log3(plus.rotation @ pose.rotation.T)
                       - pin.log3(minus.rotation @ pose.rotation.T)) / (2 * h)
            np.testing.assert_allclose(J[:3, i], linear, atol=1e-6)
            np.testing.assert_allclose(J[3:, i], angular, atol=1e-6)


def test_manipulability():
    ur5 = robot('ur5')
    # Elbow stretched (q3 = 0) is the UR's elbow singularity.
    assert ur5.manipulability(np.zeros(6)) < 1e-9
    J = ur5.jacobian(ur5.home)
    assert ur5.manipulability(ur5.home) == pytest.approx(abs(np.linalg.det(J)), rel=1e-9)
    assert ur5.manipulability(ur5.home) > 0.05


# ----------------------------------------------------------------------------- IK

@pytest.mark.parametrize('name', sorted(EXPECTED))
def test_ik_round_trip_from_home(name):
    model = robot(name)
    for q in random_configurations(model, 25, 11):
        target = model.fk(q)
        res = model.ik(target, model.home)
        assert isinstance(res, IKResult)
        assert res.success, (q, res.reason)
        assert res.reason == 'converged'
        assert model.within_limits(res.q)
        dp, dr = pose_errors(model.fk(res.q), target)
        assert dp <= 1e-6 and dr <= 1e-6
        assert res.residual <= 1e-6


def test_ik_in_a_turned_base_frame():
    model = robot('ur5', base_frame='base')
    for q in random_configurations(model, 5, 5):
        target = model.fk(q)
        res = model.ik(target, model.home)
        assert res.success
        assert max(pose_errors(model.fk(res.q), target)) <= 1e-6


def test_ik_warm_start_is_fast_and_stays_on_branch():
    model = robot('ur5')
    for q in random_configurations(model, 20, 13):
        if model.manipulability(q) < 1e-3:
            continue
        target = model.fk(q)
        seed = np.clip(q + 1e-3, model.lower, model.upper)
        res = model.ik(target, seed)
        assert res.success
        assert res.iterations <= 3
        assert res.restarts == 0
        np.testing.assert_allclose(res.q, q, atol=1e-6)


def test_ik_nearest_seed_for_full_turn_wrist():
    model = robot('ur5')
    q = model.home.copy()
    q[5] = -0.1
    target = model.fk(q)
    seed = q.copy()
    seed[5] = 2 * math.pi - 0.1 - 0.05
    res = model.ik(target, seed)
    assert res.success
    assert res.q[5] == pytest.approx(2 * math.pi - 0.1, abs=1e-6)
    seed[5] = -0.05
    res = model.ik(target, seed)
    assert res.q[5] == pytest.approx(-0.1, abs=1e-6)
    # The shifted copy must stay inside the limits: wrist at 2*pi - 0.1 and seed beyond.
    q[5] = 2 * math.pi - 0.1
    seed = q.copy()
    seed[5] = 2 * math.pi + 1.0  # outside; clamped, nearest copy is q[5] itself
    res = model.ik(model.fk(q), seed)
    assert res.success and model.within_limits(res.q)
    assert res.q[5] == pytest.approx(2 * math.pi - 0.1, abs=1e-6)


def test_ik_out_of_reach():
    model = robot('ur5')
    target = pin.SE3(np.eye(3), np.array([2.0, 0.0, 0.5]))
    res = model.ik(target, model.home)
    assert not res.success
    assert 'out of reach' in res.reason
    assert res.position_error > 0.5
    assert model.within_limits(res.q)


def test_ik_unreachable_inside_the_workspace():
    # With only the base and the last wrist planned, the tip can only turn on a circle:
    # a pose 0.1 m above a reachable one is inside the reach sphere but unreachable.
    model = robot('ur5', joint_names=('shoulder_pan_joint', 'wrist_3_joint'))
    target = model.fk(np.array([0.3, 0.2]))
    target.translation = target.translation + np.array([0.0, 0.0, 0.1])
    res = model.ik(target, np.zeros(2), IKOptions(max_restarts=3))
    assert not res.success
    assert 'no solution' in res.reason
    assert res.position_error == pytest.approx(0.1, abs=1e-3)
    assert res.restarts == 3


def test_ik_respects_joint_limits():
    # z1: joint 2 in [0, 2.97], joint 3 in [-2.88, 0]; a target from a configuration
    # outside them must be solved inside them or reported as failed.
    model = robot('z1')
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = model.lower + rng.random(6) * (model.upper - model.lower)
        q[1] = -0.3
        res = model.ik(model.fk(q), model.home, IKOptions(max_restarts=5))
        assert model.within_limits(res.q)
        if res.success:
            assert max(pose_errors(model.fk(res.q), model.fk(q))) <= 1e-6


def test_ik_is_deterministic():
    model = robot('panda')
    target = model.fk(random_configurations(model, 1, 99)[0])
    a = model.ik(target, model.home)
    b = model.ik(target, model.home)
    assert a.success and np.array_equal(a.q, b.q) and a.iterations == b.iterations


def test_ik_bad_input():
    model = robot('ur5')
    with pytest.raises(InvalidInputError, match='seed must have 6 values'):
        model.ik(model.fk(model.home), np.zeros(5))
    with pytest.raises(InvalidInputError, match='not a rotation'):
        model.ik(pin.SE3(2 * np.eye(3), np.zeros(3)), model.home)
    bad = np.eye(4)
    bad[0, 3] = math.nan
    with pytest.raises(InvalidInputError, match='NaN'):
        model.ik(bad, model.home)
    with pytest.raises(InvalidInputError, match='options must be an IKOptions'):
        model.ik(model.fk(model.home), model.home, options={'max_iterations': 3})
    # A 4x4 matrix works like the SE3.
    res = model.ik(model.fk(model.home).homogeneous, model.home)
    assert res.success and res.iterations == 0


def test_ik_solutions_option_picks_the_nearest():
    # The numeric solver's option; the closed form (UR5 default) always returns the
    # nearest of all its branches, so it is at least as near as the best of four.
    model = robot('ur5')
    nearer = 0
    for q in random_configurations(model, 40, 21):
        target = model.fk(q)
        first = model.ik(target, model.home, IKOptions(analytic=False))
        best = model.ik(target, model.home, IKOptions(solutions=4, analytic=False))
        closed = model.ik(target, model.home)
        assert first.success and best.success and closed.success
        assert (first.solver, best.solver, closed.solver) == ('numeric', 'numeric',
                                                              'analytic')
        assert max(pose_errors(model.fk(best.q), target)) <= 1e-6
        d_first = np.linalg.norm(first.q - model.home)
        d_best = np.linalg.norm(best.q - model.home)
        assert np.linalg.norm(closed.q - model.home) <= d_best + 1e-9
        if first.restarts == 0:
            np.testing.assert_array_equal(first.q, best.q)
        else:
            assert d_best <= d_first + 1e-12
            nearer += d_best < d_first - 1e-6
    assert nearer >= 1


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7))
def test_ik_round_trip_property_panda(fractions):
    model = robot('panda')
    q = 0.5 * (model.lower + model.upper) + 0.5 * np.array(fractions) * (
        model.upper - model.lower)
    target = model.fk(q)
    res = model.ik(target, model.home)
    assert res.success
    assert model.within_limits(res.q)
    assert max(pose_errors(model.fk(res.q), target)) <= 1e-6


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3),
       st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
           lambda v: np.linalg.norm(v) > 0.1))
def test_ik_any_pose_answers_without_raising(position, quaternion):
    # Random poses, many unreachable: either a verified solution or a reason, never an
    # exception, always inside the limits.
    model = robot('ur5')
    quat = pin.Quaternion(*quaternion).normalized()
    target = pin.SE3(quat.matrix(), np.array(position))
    res = model.ik(target, model.home, IKOptions(max_restarts=5))
    assert model.within_limits(res.q)
    if res.success:
        assert max(pose_errors(model.fk(res.q), target)) <= 1e-6
    else:
        assert res.reason and res.reason != 'converged'
        assert res.position_error > 1e-6 or res.orientation_error > 1e-6


@pytest.mark.parametrize('kwargs,match', [
    ({'max_iterations': 0}, 'max_iterations'), ({'max_restarts': -1}, 'max_restarts'),
    ({'tolerance': 0.0}, 'tolerance'), ({'damping': -1.0}, 'damping'),
    ({'position_tolerance': math.nan}, 'position_tolerance'),
    ({'max_iterations': 2.5}, 'integer'), ({'solutions': 0}, 'solutions'),
    ({'stall_iterations': 0}, 'stall_iterations'), ({'error_damping': math.inf}, 'error')])
def test_ik_options_validation(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        IKOptions(**kwargs)


def test_tip_frame_id_is_the_frame_fk_uses():
    # z1 has two frames named after its tip (a joint and a body frame): the public id
    # must be the one whose placement fk reports.
    robot = RobotModel.load('z1')
    assert robot.model.frames[robot.tip_frame_id].name == robot.tip_frame
    q = robot.home
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    base = data.oMf[robot.model.getFrameId(robot.base_frame)]
    expected = base.actInv(data.oMf[robot.tip_frame_id])
    assert np.allclose(robot.fk(q).homogeneous, expected.homogeneous, atol=1e-12)
