"""Obstacles through ~/collision_objects, the markers of a rejection, arm_sim's guard."""

from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.srv import GetPlan
import numpy as np
import pinocchio as pin
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rig import inprocess_rig, LATCHED, NS, values_of
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from cp_ptp_planner.core.collision import Obstacle
from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.ros import conversions
from cp_ptp_planner.ros.collision_objects import (
    apply_marker_array, marker_name, marker_to_obstacle, obstacle_to_marker)

pytestmark = [pytest.mark.timeout(120)]

# Elbow folded back with the arm upright: the wrist lies on the upper arm.
UR5_FOLDED = [0.0, -1.5708, 2.9, 0.0, 0.0, 0.0]


@pytest.fixture(scope='module')
def rig():
    # In this process: the tests look at the server's scene and the arm's fault directly.
    with inprocess_rig({'ptp.velocity_scaling': 0.5, 'ptp.acceleration_scaling': 0.5}) as rig:
        ros = rig.ros
        rig.objects = ros.publisher(MarkerArray, f'{NS}/collision_objects', qos=LATCHED)
        assert ros.wait_for_subscribers(rig.objects, timeout=10.0)
        rig.markers = ros.record(MarkerArray, f'{NS}/markers')
        yield rig


@pytest.fixture
def clean(rig):
    rig.clean(before_home=lambda: scene_update(rig, [Marker(action=Marker.DELETEALL)]))
    rig.markers.clear()
    return rig


def scene_update(rig, markers):
    """Publish a MarkerArray on ~/collision_objects; return the server's status about it."""
    count = len(rig.status.messages)
    rig.objects.publish(MarkerArray(markers=markers))

    def answer():
        for msg in rig.status.messages[count:]:
            if values_of(msg).get('event') == 'collision_objects':
                return msg
        return None
    msg = rig.ros.wait_for(answer, 20.0)
    assert msg is not None, [m.message for m in rig.status.messages]
    return msg


def cube(ns, position, size=(0.1, 0.1, 0.1), frame=''):
    marker = Marker(ns=ns, id=0, type=Marker.CUBE, action=Marker.ADD)
    marker.header.frame_id = frame
    marker.pose = conversions.se3_to_pose(pin.SE3(np.eye(3), np.asarray(position, float)))
    marker.scale.x, marker.scale.y, marker.scale.z = size
    return marker


@pytest.mark.ros
def test_a_published_box_rejects_a_lin_through_it_and_delete_accepts_it(clean):
    rig = clean
    start = rig.tcp(rig.robot.home)
    goal = pin.SE3(start.rotation, start.translation + np.array([0.0, -0.3, 0.0]))
    box = cube('crate', start.translation + [0.0, -0.15, 0.0])
    status = scene_update(rig, [box])
    assert status.level == DiagnosticStatus.OK and 'obstacle(s)' in status.message
    assert values_of(status)['names'] == 'crate'
    result = rig.lin(goal)
    assert result.level == DiagnosticStatus.ERROR, result.message
    assert values_of(result)['event'] == 'rejected'
    assert "would touch obstacle 'crate'" in result.message and 'lin: at t = ' in result.message
    # ~/markers: the colliding configuration (ns collision) and the box (ns obstacles).
    shown = rig.markers.wait_for_message(
        lambda m: any(x.ns == 'collision' for x in m.markers), 10.0)
    assert shown is not None
    obstacles = [x for x in shown.markers if x.ns == 'obstacles']
    assert [x.text for x in obstacles] == ['crate'] and obstacles[0].type == Marker.CUBE
    # The padding is drawn as checked: 0.1 m + 2 x 0.01 m.
    assert obstacles[0].scale.x == pytest.approx(0.12)
    label = [x for x in shown.markers if x.ns == 'collision' and x.type == Marker.TEXT_VIEW_FACING]
    assert label and 'crate' in label[0].text
    status = scene_update(rig, [Marker(ns='crate', id=0, action=Marker.DELETE)])
    assert status.level == DiagnosticStatus.OK and values_of(status)['obstacles'] == '0'
    result = rig.lin(goal)
    assert result.level == DiagnosticStatus.OK, result.message
    rig.wait_event(values_of(result)['request_id'], 'finished')


def set_enabled(rig, value):
    request = SetParameters.Request(parameters=[ParameterMsg(
        name='collision.enabled',
        value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value))])
    return rig.call(SetParameters, 'set_parameters', request).results[0]


@pytest.mark.ros
def test_collision_enabled_is_a_live_bool_parameter(clean):
    rig = clean
    start = rig.tcp(rig.robot.home)
    goal = pin.SE3(start.rotation, start.translation + np.array([0.0, -0.3, 0.0]))
    scene_update(rig, [cube('crate', start.translation + [0.0, -0.15, 0.0])])
    request = GetPlan.Request(goal=rig.pose_msg(goal))
    try:
        assert rig.call(GetPlan, 'plan_lin', request).plan.poses == []
        assert set_enabled(rig, False).successful
        assert rig.server.settings.collision.enabled is False
        planned = rig.call(GetPlan, 'plan_lin', request)
        assert len(planned.plan.poses) > 100
        refused = rig.call(SetParameters, 'set_parameters', SetParameters.Request(
            parameters=[ParameterMsg(name='collision.enabled', value=ParameterValue(
                type=ParameterType.PARAMETER_STRING, string_value='yes'))])).results[0]
        assert not refused.successful
    finally:
        assert set_enabled(rig, True).successful
    assert rig.call(GetPlan, 'plan_lin', request).plan.poses == []


@pytest.mark.ros
@pytest.mark.parametrize('make, words', [
    (lambda m: setattr(m, 'type', Marker.ARROW), 'only CUBE (1), SPHERE (2) and CYLINDER'),
    (lambda m: setattr(m.scale, 'y', float('nan')), 'must be positive finite'),
    (lambda m: setattr(m.scale, 'z', 0.0), 'must be positive finite'),
    (lambda m: setattr(m.header, 'frame_id', 'world'), "frame 'world'"),
])
def test_a_bad_marker_is_refused_with_a_warning_and_the_scene_unchanged(clean, make, words):
    rig = clean
    kept = scene_update(rig, [cube('post', [-0.5, -0.5, 0.3])])
    assert kept.level == DiagnosticStatus.OK
    bad = cube('bad', [-0.5, 0.5, 0.3])
    make(bad)
    status = scene_update(rig, [cube('other', [0.5, -0.6, 0.3]), bad])
    assert status.level == DiagnosticStatus.WARN
    assert "marker ns 'bad' id 0" in status.message and words in status.message
    assert sorted(rig.server.collision_objects.scene) == ['post']
    assert [o.name for o in rig.server.planner.obstacles] == ['post']


@pytest.mark.ros
def test_arm_sim_faults_on_a_setpoint_in_self_collision(clean):
    rig = clean
    pub = rig.ros.publisher(JointTrajectory, 'joint_trajectory')
    assert rig.ros.wait_for_subscribers(pub, timeout=10.0)
    rig.arm_status.clear()
    # Positions within the limits but folded into itself (far away: also a velocity
    # violation, which the self-collision check precedes).
    pub.publish(JointTrajectory(joint_names=rig.names, points=[
        JointTrajectoryPoint(positions=[float(v) for v in UR5_FOLDED])]))
    fault = rig.arm_status.wait_for_message(lambda m: m.level == DiagnosticStatus.ERROR, 10.0)
    assert fault is not None
    assert 'self-collision' in fault.message and "'upper_arm_link'" in fault.message
    assert values_of(fault)['violation'] == 'self-collision'
    assert rig.arm.fault is not None
    np.testing.assert_allclose(rig.arm.position, rig.robot.home, atol=1e-9)
    response = rig.ros.call_service(None, Trigger, '/arm_sim/reset', Trigger.Request())
    assert response.success and rig.arm.fault is None


# ----------------------------------------------------------------- conversion, no rclpy.init


def _marker(kind, scale, ns='n', marker_id=0, frame='base_link'):
    marker = Marker(ns=ns, id=marker_id, type=kind, action=Marker.ADD)
    marker.header.frame_id = frame
    marker.pose = conversions.se3_to_pose(
        pin.SE3(pin.exp3(np.array([0.1, -0.2, 0.3])), np.array([0.4, -0.1, 0.2])))
    marker.scale.x, marker.scale.y, marker.scale.z = scale
    return marker


def test_markers_become_obstacles_with_sizes_from_their_scale():
    box = marker_to_obstacle(_marker(Marker.CUBE, (0.1, 0.2, 0.3)), 'base_link')
    assert (box.name, box.shape, box.size) == ('n', 'box', (0.1, 0.2, 0.3))
    assert box.pose.translation.tolist() == pytest.approx([0.4, -0.1, 0.2])
    ball = marker_to_obstacle(_marker(Marker.SPHERE, (0.2, 0.2, 0.2), 'b', 3), 'base_link')
    assert (ball.name, ball.shape, ball.size) == ('b/3', 'sphere', (0.1,))
    can = marker_to_obstacle(_marker(Marker.CYLINDER, (0.2, 0.2, 0.5), '', 0, ''), 'x')
    assert (can.name, can.shape, can.size) == ('obstacle', 'cylinder', (0.1, 0.5))
    assert marker_name('', 4) == 'obstacle/4' and marker_name('t', 0) == 't'
    for marker, words in ((_marker(Marker.SPHERE, (0.2, 0.2, 0.3)), 'equal scale x, y, z'),
                          (_marker(Marker.CYLINDER, (0.2, 0.3, 0.3)), 'equal scale x and y'),
                          (_marker(Marker.CUBE, (0.2, -0.1, 0.3)), 'positive finite'),
                          (_marker(Marker.LINE_STRIP, (0.2, 0.2, 0.2)), 'only CUBE'),
                          (_marker(Marker.CUBE, (0.1, 0.1, 0.1), frame='tool0'),
                           "frame 'tool0'")):
        with pytest.raises(InvalidInputError, match=words):
            marker_to_obstacle(marker, 'base_link')


@pytest.mark.parametrize('obstacle', [
    Obstacle('box', 'box', (0.1, 0.2, 0.3), pin.SE3(pin.exp3(np.array([0.3, 0.0, 0.1])),
                                                    np.array([0.1, 0.2, 0.3]))),
    Obstacle('ball', 'sphere', 0.07), Obstacle('can', 'cylinder', (0.05, 0.4))])
def test_obstacle_markers_convert_back_to_the_same_obstacle(obstacle):
    marker = obstacle_to_marker(obstacle, 'base_link', 0, ns=obstacle.name)
    back = marker_to_obstacle(marker, 'base_link')
    assert back.shape == obstacle.shape and back.name == obstacle.name
    np.testing.assert_allclose(back.size, obstacle.size, rtol=1e-12)
    assert back.pose.isApprox(obstacle.pose, 1e-9)
    grown = obstacle_to_marker(obstacle, 'base_link', 0, padding=0.01)
    assert grown.scale.z == pytest.approx(marker.scale.z + 0.02)


def test_add_replaces_delete_removes_deleteall_clears_and_a_bad_one_changes_nothing():
    scene = apply_marker_array({}, MarkerArray(markers=[
        _marker(Marker.CUBE, (0.1, 0.1, 0.1), 'a'), _marker(Marker.CUBE, (0.1, 0.1, 0.1), 'b')]),
        'base_link')
    assert sorted(scene) == ['a', 'b']
    bigger = apply_marker_array(scene, MarkerArray(markers=[
        _marker(Marker.CUBE, (0.5, 0.5, 0.5), 'a')]), 'base_link')
    assert bigger['a'].size == (0.5, 0.5, 0.5) and scene['a'].size == (0.1, 0.1, 0.1)
    fewer = apply_marker_array(bigger, MarkerArray(markers=[
        Marker(ns='a', id=0, action=Marker.DELETE)]), 'base_link')
    assert sorted(fewer) == ['b']
    assert apply_marker_array(fewer, MarkerArray(markers=[
        Marker(action=Marker.DELETEALL), _marker(Marker.SPHERE, (0.1, 0.1, 0.1), 'c')]),
        'base_link').keys() == {'c'}
    with pytest.raises(InvalidInputError, match="marker ns 'd' id 0"):
        apply_marker_array(fewer, MarkerArray(markers=[
            Marker(action=Marker.DELETEALL), _marker(Marker.ARROW, (0.1, 0.1, 0.1), 'd')]),
            'base_link')
    assert sorted(fewer) == ['b']
