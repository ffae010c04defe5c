"""trajectory_server and arm_sim as processes: every request type, the stream, errors.

The tests that need the node object itself (a broken planner, a raising callback) are in
``test_ros_server_node.py``.
"""

import math

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Pose, PoseArray, PoseStamped
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
import numpy as np
import pinocchio as pin
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rig import at_rest, check_stream, LATCHED, NS, process_rig, values_of, wait_still
from ros_helpers import stamp_ns
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import MarkerArray

from cp_ptp_planner.ros import conversions

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]


def stamp_ns_of(text):
    """A status's ``stamp`` value in integer nanoseconds."""
    sec, nanosec = conversions.stamp_from_text(text)
    return sec * 1_000_000_000 + nanosec


@pytest.fixture(scope='module')
def rig():
    with process_rig({'ptp.velocity_scaling': 0.5, 'ptp.acceleration_scaling': 0.5}) as rig:
        yield rig


@pytest.fixture
def clean(rig):
    """Start each test at rest, not held, default modes, fresh recorders."""
    return rig.clean(on_new_request='queue', ptp__velocity_scaling=0.5,
                     ptp__acceleration_scaling=0.5, cartesian__max_velocity=0.25,
                     cartesian__max_acceleration=1.0, cartesian__retiming='limits',
                     replace_margin=0.1)


# ----------------------------------------------------------------- motion types


def test_ptp_through_points_end_to_end_with_a_clean_stream(clean):
    rig = clean
    q0 = rig.q()
    planned = rig.record(JointTrajectory, f'{NS}/planned_trajectory', qos=LATCHED)
    pts = [q0 + [0.3, -0.2, 0.2, 0.0, 0.1, 0.0], q0 + [0.1, 0.0, -0.1, 0.2, 0.0, 0.3]]
    result = rig.ptp(*pts)
    v = values_of(result)
    assert result.level == DiagnosticStatus.OK, result.message
    assert v['event'] == 'accepted' and v['motion_type'] == 'ptp'
    rid = v['request_id']
    finished = rig.wait_event(rid, 'finished')
    rig.wait_at(pts[-1])
    check_stream(rig, pts[-1])
    # accepted, started, finished: one message each, in that order.
    events = [values_of(m)['event'] for m in rig.events(rid)]
    assert events == ['accepted', 'started', 'finished']
    duration = float(v['duration'])
    traj = planned.wait_for_message(
        lambda m: abs(conversions.duration_to_seconds(m.points[-1].time_from_start)
                      - duration) < 1e-6, 10.0)
    assert traj is not None
    # Every setpoint is the planned sample for its stamp, counted from the start stamp.
    period = rig.period
    start = float(values_of(rig.events(rid, 'started')[0])['stamp'])
    stamps = np.array([conversions.time_to_seconds(m.header.stamp)
                       for m in rig.setpoints.messages])
    index = np.rint((stamps - start) / period).astype(int)
    np.testing.assert_allclose(stamps - start, index * period, atol=2e-6)
    n = len(traj.points)
    # The last setpoint (the goal) comes with the first tick after the end (later if late).
    assert index[0] >= 0 and index[-1] >= n - 1 and np.all(index[:-1] < n - 1)
    for msg, j in zip(rig.setpoints.messages, np.minimum(index, n - 1)):
        np.testing.assert_allclose(msg.points[0].positions, traj.points[j].positions,
                                   atol=1e-9)
        np.testing.assert_allclose(msg.points[0].velocities, traj.points[j].velocities,
                                   atol=1e-9)
    # Missed periods: the grid points from the start to the goal without a setpoint.
    assert int(values_of(finished)['missed_periods']) == index[-1] + 1 - len(index)


def test_ptp_with_arrival_times_and_planned_topics(clean):
    rig = clean
    q0 = rig.q()
    planned = rig.record(JointTrajectory, f'{NS}/planned_trajectory', qos=LATCHED)
    path = rig.record(Path, f'{NS}/planned_path', qos=LATCHED)
    markers = rig.record(MarkerArray, f'{NS}/markers')
    assert rig.wait_for(lambda: markers.subscription.get_publisher_count() >= 1, 10.0)
    goal = q0 + [0.2, 0.0, 0.0, 0.0, 0.0, -0.2]
    result = rig.ptp(goal, times=[1.5])
    v = values_of(result)
    assert float(v['duration']) == pytest.approx(1.5, abs=1e-6)
    rid = v['request_id']
    # Transient local: the previous request's trajectory may come first; wait for ours.
    traj = planned.wait_for_message(
        lambda m: abs(conversions.duration_to_seconds(m.points[-1].time_from_start) - 1.5)
        < 1e-6, 10.0)
    assert traj is not None
    t = np.array([conversions.duration_to_seconds(p.time_from_start) for p in traj.points])
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(1.5, abs=1e-6)
    np.testing.assert_allclose(np.diff(t)[:-1], rig.period, atol=1e-9)
    np.testing.assert_allclose(traj.points[-1].positions, goal, atol=1e-12)
    assert list(traj.joint_names) == rig.names
    p = path.wait_for_message(lambda m: len(m.poses) == len(traj.points), 10.0)
    assert p is not None and p.header.frame_id == rig.robot.base_frame
    end = rig.tcp(goal).translation
    last = p.poses[-1].pose.position
    np.testing.assert_allclose([last.x, last.y, last.z], end, atol=1e-9)
    m = markers.wait_for_message(lambda m: len(m.markers) >= 2, 10.0)
    assert m is not None
    rig.wait_event(rid, 'finished')
    rig.wait_at(goal)


def test_a_late_subscriber_gets_the_last_plan_on_the_latched_topics(clean):
    # Published raw (numpy-built CDR) whether or not anybody listens: a subscriber that
    # joins after the motion still gets the whole plan from the transient local history.
    rig = clean
    goal = rig.q() + [-0.15, 0.1, 0.0, 0.2, 0.0, 0.1]
    v = values_of(rig.ptp(goal, times=[1.25]))
    rig.wait_event(v['request_id'], 'finished')
    rig.wait_at(goal)
    planned = rig.record(JointTrajectory, f'{NS}/planned_trajectory', qos=LATCHED)
    path = rig.record(Path, f'{NS}/planned_path', qos=LATCHED)
    traj = planned.wait_for_message(lambda m: True, 10.0)
    assert traj is not None and list(traj.joint_names) == rig.names
    t = np.array([conversions.duration_to_seconds(p.time_from_start) for p in traj.points])
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.25, abs=1e-6)
    np.testing.assert_allclose(np.diff(t)[:-1], rig.period, atol=1e-9)
    np.testing.assert_allclose(traj.points[-1].positions, goal, atol=1e-12)
    assert list(traj.points[-1].velocities) == [0.0] * len(goal)
    assert all(len(p.accelerations) == len(goal) and not p.effort for p in traj.points)
    p = path.wait_for_message(lambda m: True, 10.0)
    assert p is not None and len(p.poses) == len(traj.points)
    assert p.header.frame_id == rig.robot.base_frame
    stamps = [conversions.time_to_seconds(pose.header.stamp) for pose in p.poses]
    np.testing.assert_allclose(stamps, t, atol=1e-9)
    for k in (0, len(t) // 2, len(t) - 1):
        tcp = rig.tcp(np.array(traj.points[k].positions))
        position, orientation = p.poses[k].pose.position, p.poses[k].pose.orientation
        np.testing.assert_allclose([position.x, position.y, position.z], tcp.translation,
                                   atol=1e-9)
        quat = pin.Quaternion(orientation.w, orientation.x, orientation.y, orientation.z)
        np.testing.assert_allclose(quat.toRotationMatrix(), tcp.rotation, atol=1e-9)
    # The two recorders stay: the rig's node is spun by the client's executor thread, and
    # destroying a subscription from this thread while that executor waits on it can end
    # the thread (every later service call of the module then timed out).


def test_too_early_arrival_time_is_rejected_with_the_minimum(clean):
    rig = clean
    q0 = rig.q()
    result = rig.ptp(q0 + [1.0, 0, 0, 0, 0, 0], times=[0.05])
    assert result.level == DiagnosticStatus.ERROR
    assert 'too early' in result.message and 'at the earliest' in result.message
    assert rig.is_idle()
    np.testing.assert_array_equal(rig.q(), q0)


def test_ptp_pose_lin_circ_spline_end_to_end(clean):
    rig = clean
    q0 = rig.q()
    start = rig.tcp(q0)
    # PTP to a pose.
    target = rig.tcp(q0 + [0.2, -0.1, 0.1, 0.1, 0.0, 0.2])
    result = rig.send(PoseStamped, 'ptp_pose', rig.pose_msg(target, rig.robot.base_frame))
    assert result.level == DiagnosticStatus.OK, result.message
    rig.wait_event(values_of(result)['request_id'], 'finished')
    assert rig.wait_for(lambda: rig.tcp(rig.q()).isApprox(target, 1e-6), 10.0)
    # LIN back to the start pose.
    result = rig.lin(start)
    assert values_of(result)['motion_type'] == 'lin', result.message
    rig.status.clear()
    rig.wait_event(values_of(result)['request_id'], 'finished')
    assert rig.wait_for(lambda: rig.tcp(rig.q()).isApprox(start, 1e-5), 10.0)
    # CIRC through a via point.
    p0 = rig.tcp(rig.q()).translation
    via = p0 + [0.05, 0.05, 0.0]
    goal = pin.SE3(start.rotation, p0 + [0.1, 0.0, 0.0])
    msg = PoseArray(poses=[Pose(position=conversions.se3_to_pose(pin.SE3(np.eye(3), via))
                                .position), conversions.se3_to_pose(goal)])
    rig.wait_delivered()            # a loaded recorder may still be taking the LIN's
    rig.setpoints.clear()
    result = rig.send(PoseArray, 'circ', msg)
    assert result.level == DiagnosticStatus.OK, result.message
    rid = values_of(result)['request_id']
    rig.wait_event(rid, 'finished')
    assert rig.wait_for(lambda: rig.tcp(rig.q()).isApprox(goal, 1e-5), 10.0)
    rig.wait_delivered()
    # The CIRC's own setpoints: its grid times from its start to its end (statuses' stamps).
    first, last = (stamp_ns_of(rig.wait_event(rid, event)['stamp'])
                   for event in ('started', 'finished'))
    circ = [m for m in rig.setpoints.messages if first <= stamp_ns(m) <= last + 1000]
    assert len(circ) > 10
    center = p0 + [0.05, 0.0, 0.0]
    tcp = rig.robot.fk_batch(np.array([m.points[0].positions for m in circ]))[0]
    assert np.max(np.abs(np.linalg.norm(tcp - center, axis=1) - 0.05)) < 2e-4
    # Spline through three points.
    p1 = rig.tcp(rig.q()).translation
    path = Path()
    for offset in ([-0.03, 0.04, 0.0], [-0.06, 0.0, 0.03], [-0.1, -0.02, 0.0]):
        ps = PoseStamped(pose=conversions.se3_to_pose(pin.SE3(start.rotation, p1 + offset)))
        path.poses.append(ps)
    result = rig.send(Path, 'spline', path)
    v = values_of(result)
    assert v['event'] == 'accepted' and v['kind'] == 'hermite', result.message
    # Slowed down for the joint limits: accepted with a WARN that says so.
    if float(v['slowdown_factor']) > 1.0:
        assert result.level == DiagnosticStatus.WARN and 'slowed down' in result.message
    else:
        assert result.level == DiagnosticStatus.OK
    rig.wait_event(values_of(result)['request_id'], 'finished')
    end = pin.SE3(start.rotation, p1 + [-0.1, -0.02, 0.0])
    assert rig.wait_for(lambda: rig.tcp(rig.q()).isApprox(end, 1e-5), 10.0)


def test_tcp_pose_follows_joint_states(clean):
    rig = clean
    tcp = rig.record(PoseStamped, f'{NS}/tcp_pose')
    msg = tcp.wait_for_message(lambda m: True, 10.0)
    assert msg is not None and msg.header.frame_id == rig.robot.base_frame
    pose = conversions.pose_to_se3(tcp.last.pose)
    assert pose.isApprox(rig.tcp(rig.q()), 1e-6)


def test_tcp_pose_of_each_joint_states_message_with_its_stamp(clean):
    """One ``~/tcp_pose`` per ``joint_states`` message, stamped like it, its FK.

    A still arm repeats its message with a new stamp only; the server reads such a repeat
    from its bytes without deserializing it, and each still gets its own pose.
    """
    rig = clean
    states = rig.record(JointState, 'joint_states')
    tcp = rig.record(PoseStamped, f'{NS}/tcp_pose')
    assert tcp.wait_for_count(300, 30.0)
    poses = tcp.messages[50:]       # once the server waits on each message
    stamps = [stamp_ns(m) for m in poses]
    assert all(b > a for a, b in zip(stamps, stamps[1:])), 'tcp_pose stamps not increasing'
    assert states.wait_for_stamp(stamps[-1], 10.0)
    by_stamp = {stamp_ns(m): m for m in states.messages}
    window = [t for t in by_stamp if stamps[0] <= t <= stamps[-1]]
    assert set(stamps) <= set(window), 'a tcp_pose stamp that no joint_states message had'
    # every message of the window got its pose (a loaded server may drop a few: its queue)
    assert len(stamps) >= 0.9 * len(window), (len(stamps), len(window))
    for pose in poses[::25]:
        q = conversions.joint_state_to_positions(by_stamp[stamp_ns(pose)], rig.names)
        assert pose.header.frame_id == rig.robot.base_frame
        assert conversions.pose_to_se3(pose.pose).isApprox(rig.tcp(q), 1e-9)


def test_zero_length_motion_finishes_at_once(clean):
    rig = clean
    q0 = rig.q()
    result = rig.ptp(q0)
    v = values_of(result)
    assert result.level == DiagnosticStatus.OK and float(v['duration']) == 0.0
    rig.wait_event(v['request_id'], 'finished', timeout=5.0)
    result = rig.lin(rig.tcp(q0))
    assert float(values_of(result)['duration']) == 0.0
    rig.wait_event(values_of(result)['request_id'], 'finished', timeout=5.0)
    np.testing.assert_allclose(rig.q(), q0, atol=1e-9)


# ----------------------------------------------------------------- bad input


def _bad_requests(rig, q0):
    start = rig.tcp(q0)
    p = start.translation
    bad_quat = conversions.se3_to_pose(start)
    bad_quat.orientation.w = 3.0
    zero_quat = conversions.se3_to_pose(start)
    zero_quat.orientation.x = zero_quat.orientation.y = 0.0
    zero_quat.orientation.z = zero_quat.orientation.w = 0.0
    nan_pose = conversions.se3_to_pose(start)
    nan_pose.position.x = math.nan
    line = PoseArray(poses=[conversions.se3_to_pose(pin.SE3(start.rotation, p + [0.05, 0, 0])),
                            conversions.se3_to_pose(pin.SE3(start.rotation, p + [0.1, 0, 0]))])
    same = PoseStamped(pose=conversions.se3_to_pose(pin.SE3(start.rotation, p + [0.05, 0, 0])))
    far = conversions.se3_to_pose(pin.SE3(start.rotation, np.array([3.0, 0.0, 0.2])))
    wrong_frame = PoseStamped(pose=conversions.se3_to_pose(start))
    wrong_frame.header.frame_id = 'world'
    names = rig.names
    return [
        (JointTrajectory, 'ptp', JointTrajectory(joint_names=names, points=[
            JointTrajectoryPoint(positions=[math.nan] + list(q0[1:]))]), 'non-finite'),
        (JointTrajectory, 'ptp', JointTrajectory(joint_names=names[:-1] + ['elbow'], points=[
            JointTrajectoryPoint(positions=list(q0))]), 'unknown joint'),
        (JointTrajectory, 'ptp', JointTrajectory(joint_names=names, points=[
            JointTrajectoryPoint(positions=list(q0[:-1]))]), 'positions but'),
        (JointTrajectory, 'ptp', JointTrajectory(joint_names=names[:-1], points=[
            JointTrajectoryPoint(positions=list(q0[:-1]))]), 'does not name'),
        (JointTrajectory, 'ptp', JointTrajectory(joint_names=names[:1] + names, points=[
            JointTrajectoryPoint(positions=[0.0] + list(q0))]), 'more than once'),
        (JointTrajectory, 'ptp', JointTrajectory(joint_names=names, points=[]), 'no points'),
        (JointTrajectory, 'ptp', JointTrajectory(joint_names=names, points=[
            JointTrajectoryPoint(positions=list(q0[:2]) + [4.0] + list(q0[3:]))]),
         'outside its limits'),
        (PoseStamped, 'lin', PoseStamped(pose=bad_quat), 'norm'),
        (PoseStamped, 'ptp_pose', PoseStamped(pose=zero_quat), 'zero quaternion'),
        (PoseStamped, 'lin', PoseStamped(pose=nan_pose), 'NaN'),
        (PoseStamped, 'lin', wrong_frame, "frame 'world'"),
        (PoseStamped, 'ptp_pose', PoseStamped(pose=far), 'reach'),
        (PoseArray, 'circ', line, 'collinear'),
        (PoseArray, 'circ', PoseArray(poses=[line.poses[0]]), 'exactly 2'),
        (Path, 'spline', Path(poses=[same, same]), 'coincide'),
        (Path, 'spline', Path(), 'no poses'),
    ]


def test_bad_requests_rejected_with_reason_robot_and_queue_untouched(clean):
    rig = clean
    q0 = rig.q()
    # A slow first motion (about 4.4 s) so that every rejection happens while it runs.
    assert rig.set_params(ptp__velocity_scaling=0.1)[0].successful
    goal1 = q0 + [1.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    first = values_of(rig.ptp(goal1))['request_id']
    queued = rig.ptp(q0)
    second = values_of(queued)['request_id']
    assert values_of(queued)['queue_length'] == '1'
    assert rig.events(first, 'accepted') and not rig.events(first, 'finished')
    for msg_type, topic, msg, words in _bad_requests(rig, q0):
        result = rig.send(msg_type, topic, msg)
        v = values_of(result)
        assert result.level == DiagnosticStatus.ERROR, (topic, words, result.message)
        assert v['event'] == 'rejected' and words in result.message, (words, result.message)
        assert v['reason'] and 'rejected' in result.message
        # Nothing already planned is touched: no stop, no drop.
        assert not rig.events(first, 'stopped') and not rig.events(second, 'dropped'), \
            result.message
    # Nothing was lost: both motions run to their goals, the stream never jumped.
    assert not rig.events(first, 'stopped') and not rig.events(second, 'dropped')
    rig.wait_event(first, 'finished', timeout=30.0)
    rig.wait_event(second, 'finished', timeout=30.0)
    rig.wait_at(q0)
    check_stream(rig, q0)


# ----------------------------------------------------------------- request modes


def test_queue_replace_and_reject(clean):
    rig = clean
    q0 = rig.q()
    # Slow motions (a takes about 6.7 s): each later request must find one still running,
    # even when this loaded process sees joint_states and answers requests seconds late
    # (seen in CI: the replace request found a 2.7 s motion already finished).
    assert rig.set_params(ptp__velocity_scaling=0.04)[0].successful
    a = q0 + [0.8, 0.0, 0.0, 0.0, 0.0, 0.0]
    b = q0 + [0.0, 0.0, 0.0, 0.0, 0.0, 0.5]
    # queue: b starts where a ends.
    ra = values_of(rig.ptp(a))['request_id']
    result = rig.ptp(b)
    rb = values_of(result)['request_id']
    assert values_of(result)['on_new_request'] == 'queue'
    rig.wait_event(rb, 'finished', timeout=30.0)
    rig.wait_at(b)
    started_b = float(values_of(rig.events(rb, 'started')[0])['stamp'])
    finished_a = float(values_of(rig.events(ra, 'finished')[0])['stamp'])
    assert started_b == pytest.approx(finished_a, abs=2e-6)
    # reject: refused while moving, the current motion continues.
    assert rig.set_params(on_new_request='reject')[0].successful
    rc = values_of(rig.ptp(q0))['request_id']
    result = rig.ptp(a)
    assert result.level == DiagnosticStatus.ERROR
    assert f'busy with request {rc}' in result.message and "'reject'" in result.message
    rig.wait_event(rc, 'finished', timeout=30.0)
    rig.wait_at(q0)
    # replace: controlled stop of the current motion, then the new one. The margin is far
    # too short for planning: the server re-plans with a larger one.
    assert rig.set_params(on_new_request='replace', replace_margin=1e-4)[0].successful
    rd = values_of(rig.ptp(a))['request_id']
    rig.wait_event(rd, 'started')
    rig.wait_for(lambda: np.max(np.abs(rig.q() - q0)) > 0.05, 10.0)
    rig.setpoints.clear()
    result = rig.ptp(b)
    re_ = values_of(result)['request_id']
    assert values_of(result)['on_new_request'] == 'replace', result.message
    # Without the retry the stop would begin at the next grid point, within one period.
    assert float(values_of(result)['replace_margin']) > rig.period + 1e-4
    stopped = rig.wait_event(rd, 'stopped')
    assert f'replaced by request {re_}' in stopped.message
    assert float(values_of(stopped)['progress']) < 1.0
    rig.wait_event(re_, 'finished', timeout=30.0)
    rig.wait_at(b)
    check_stream(rig, b)
    assert rig.set_params(replace_margin=0.1)[0].successful


# ----------------------------------------------------------------- stop and hold


def _mid_motion(rig, rid, q_from, fraction=0.2):
    rig.wait_event(rid, 'started')
    # The motion of 1 rad at velocity_scaling 0.04 (set by the caller) takes about 8 s:
    # the stop or hold still finds it moving when joint_states and the service call reach
    # this loaded test process seconds late (seen in CI: about 2 s).
    assert rig.wait_for(lambda: np.max(np.abs(rig.q() - q_from)) > fraction, 10.0)


def test_stop_mid_ptp_and_mid_lin(clean):
    rig = clean
    q0 = rig.q()
    assert rig.set_params(ptp__velocity_scaling=0.04)[0].successful
    goal = q0 + [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    rid = values_of(rig.ptp(goal))['request_id']
    queued = values_of(rig.ptp(q0))['request_id']
    _mid_motion(rig, rid, q0)
    response = rig.call(Trigger, 'stop', Trigger.Request())
    assert response.success and f'stopping request {rid}' in response.message
    assert 'dropped 1 queued' in response.message
    stopped = rig.wait_event(rid, 'stopped')
    assert stopped.level == DiagnosticStatus.WARN and 'by ~/stop' in stopped.message
    assert rig.events(queued, 'dropped')
    assert rig.wait_idle(5.0)
    q_stop = at_rest(rig)
    # Stopped on the PTP path: only the first joint moved, short of the goal.
    np.testing.assert_allclose(q_stop[1:], q0[1:], atol=1e-9)
    assert q0[0] < q_stop[0] < goal[0]
    # LIN: the stop stays on the line.
    start = rig.tcp(q_stop)
    target = pin.SE3(start.rotation, start.translation + [0.0, 0.25, 0.0])
    assert rig.set_params(cartesian__max_velocity=0.05)[0].successful
    rid = values_of(rig.lin(target))['request_id']
    rig.wait_event(rid, 'started')
    assert rig.wait_for(
        lambda: np.linalg.norm(rig.tcp(rig.q()).translation - start.translation) > 0.03, 10.0)
    assert rig.call(Trigger, 'stop', Trigger.Request()).success
    rig.wait_event(rid, 'stopped')
    assert rig.wait_idle(5.0)
    p = rig.tcp(at_rest(rig)).translation
    rel = p - start.translation
    assert 0.03 < rel[1] < 0.25
    assert abs(rel[0]) < 1e-4 and abs(rel[2]) < 1e-4
    assert rig.set_params(cartesian__max_velocity=0.25)[0].successful


def test_hold_and_resume_mid_ptp_and_mid_lin(clean):
    rig = clean
    q0 = rig.q()
    assert rig.set_params(ptp__velocity_scaling=0.04)[0].successful
    goal = q0 + [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    rid = values_of(rig.ptp(goal))['request_id']
    _mid_motion(rig, rid, q0)
    response = rig.call(SetBool, 'hold', SetBool.Request(data=True))
    assert response.success and f'holding request {rid}' in response.message
    rig.wait_event(None, 'held')
    wait_still(rig)
    q_held = at_rest(rig)
    assert q0[5] < q_held[5] < goal[5]
    response = rig.call(SetBool, 'hold', SetBool.Request(data=False))
    assert response.success and 'resuming' in response.message
    rig.wait_event(None, 'resumed')
    rig.wait_event(rid, 'finished', timeout=30.0)
    rig.wait_at(goal)
    # LIN held on its line, then completed (slow: about 5 s).
    assert rig.set_params(cartesian__max_velocity=0.03)[0].successful
    start = rig.tcp(goal)
    target = pin.SE3(start.rotation, start.translation + [0.0, 0.0, 0.15])
    rig.setpoints.clear()
    rid = values_of(rig.lin(target))['request_id']
    rig.wait_event(rid, 'started')
    assert rig.wait_for(
        lambda: np.linalg.norm(rig.tcp(rig.q()).translation - start.translation) > 0.02, 10.0)
    assert rig.call(SetBool, 'hold', SetBool.Request(data=True)).success
    wait_still(rig)
    rel = rig.tcp(at_rest(rig)).translation - start.translation
    assert np.linalg.norm(rel[:2]) < 1e-4 and 0.02 < rel[2] < 0.15
    assert rig.call(SetBool, 'hold', SetBool.Request(data=False)).success
    rig.wait_event(rid, 'finished', timeout=30.0)
    assert rig.wait_for(lambda: rig.tcp(rig.q()).isApprox(target, 1e-5), 10.0)
    tcp = rig.robot.fk_batch(np.array([m.points[0].positions
                                       for m in rig.setpoints.messages]))[0]
    assert np.max(np.linalg.norm((tcp - start.translation)[:, :2], axis=1)) < 1e-4


# ----------------------------------------------------------------- parameters, services


def test_live_parameter_changes_and_a_refused_one(clean):
    rig = clean
    q0 = rig.q()
    goal = q0 + [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]
    d_half = float(values_of(rig.ptp(goal))['duration'])
    rig.wait_at(goal)
    results = rig.set_params(ptp__velocity_scaling=1.0, ptp__acceleration_scaling=1.0)
    assert all(r.successful for r in results)
    d_full = float(values_of(rig.ptp(q0))['duration'])
    # Triangular profile: the duration scales with 1/sqrt(acceleration scaling).
    assert d_half / d_full == pytest.approx(math.sqrt(2.0), rel=1e-6)
    rig.wait_at(q0)
    results = rig.set_params(ptp__velocity_scaling=0.0)
    assert not results[0].successful and '(0, 1]' in results[0].reason
    assert rig.param('ptp.velocity_scaling') == 1.0
    results = rig.set_params(ptp__sync='sideways')
    assert not results[0].successful and "'async', 'sync', 'full'" in results[0].reason
    response = rig.call(SetParameters, 'set_parameters', SetParameters.Request(parameters=[
        ParameterMsg(name='robot', value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value='panda'))]))
    assert not response.results[0].successful
    assert rig.param('robot') == 'ur5'


def test_cartesian_retiming_is_a_live_parameter(clean):
    # A LIN too fast for the joints, planned (not moved) under each re-timing: the planned
    # status names the one used; 'optimal' is the shortest; a bad mode is refused.
    rig = clean
    start = rig.tcp(rig.q())
    goal = pin.SE3(start.rotation, start.translation + [0.0, 0.2, -0.1])
    results = rig.set_params(cartesian__max_velocity=10.0, cartesian__max_acceleration=100.0)
    assert all(r.successful for r in results)
    durations = {}
    for retiming in ('limits', 'uniform', 'optimal'):
        assert rig.set_params(cartesian__retiming=retiming)[0].successful
        assert rig.param('cartesian.retiming') == retiming
        rig.status.clear()
        poses = rig.call(GetPlan, 'plan_lin', GetPlan.Request(goal=rig.pose_msg(goal))).plan.poses
        assert len(poses) > 10
        v = values_of(rig.wait_event(None, 'planned'))
        assert v['retiming'].split('+')[0] == retiming and float(v['slowdown_factor']) > 1.0
        assert float(v['peak_tcp_acceleration']) > 0.0
        durations[retiming] = float(v['duration'])
    assert durations['optimal'] < min(durations['limits'], durations['uniform'])
    results = rig.set_params(cartesian__retiming='fastest')
    assert not results[0].successful
    assert "'limits', 'uniform', 'optimal'" in results[0].reason
    assert rig.param('cartesian.retiming') == 'optimal'
    assert not rig.events(event='started')


def test_plan_lin_plans_without_moving(clean):
    rig = clean
    q0 = rig.q()
    start = rig.tcp(q0)
    goal = pin.SE3(start.rotation, start.translation + [0.05, 0.05, -0.05])
    request = GetPlan.Request(goal=rig.pose_msg(goal))
    response = rig.call(GetPlan, 'plan_lin', request)
    poses = response.plan.poses
    assert len(poses) > 10 and response.plan.header.frame_id == rig.robot.base_frame
    stamps = np.array([conversions.time_to_seconds(p.header.stamp) for p in poses])
    assert stamps[0] == 0.0 and np.all(np.diff(stamps) > 0)
    first, last = poses[0].pose.position, poses[-1].pose.position
    np.testing.assert_allclose([first.x, first.y, first.z], start.translation, atol=1e-6)
    np.testing.assert_allclose([last.x, last.y, last.z], goal.translation, atol=1e-6)
    assert rig.is_idle()
    at_rest(rig, 0.2)
    assert not rig.events(event='started')
    # From a given start pose.
    other = pin.SE3(start.rotation, start.translation + [0.0, -0.05, 0.0])
    request = GetPlan.Request(start=rig.pose_msg(other, rig.robot.base_frame),
                              goal=rig.pose_msg(goal))
    poses = rig.call(GetPlan, 'plan_lin', request).plan.poses
    first = poses[0].pose.position
    np.testing.assert_allclose([first.x, first.y, first.z], other.translation, atol=1e-6)
    # Infeasible: empty plan, reason on ~/status.
    far = pin.SE3(start.rotation, np.array([2.5, 0.0, 0.3]))
    response = rig.call(GetPlan, 'plan_lin', GetPlan.Request(goal=rig.pose_msg(far)))
    assert len(response.plan.poses) == 0
    rejected = rig.wait_event(None, 'rejected')
    assert rejected.level == DiagnosticStatus.ERROR and 'reach' in rejected.message


def test_move_lin_move_ptp_pose_and_go_home_services(clean):
    rig = clean
    q0 = rig.q()
    start = rig.tcp(q0)
    goal = pin.SE3(start.rotation, start.translation + [0.0, 0.05, 0.05])
    response = rig.call(GetPlan, 'move_lin', GetPlan.Request(goal=rig.pose_msg(goal)))
    assert len(response.plan.poses) > 10
    last = response.plan.poses[-1].pose.position
    np.testing.assert_allclose([last.x, last.y, last.z], goal.translation, atol=1e-6)
    rid = values_of(rig.events(event='accepted')[-1])['request_id']
    rig.wait_event(rid, 'finished')
    assert rig.wait_for(lambda: rig.tcp(rig.q()).isApprox(goal, 1e-5), 10.0)
    # A start that is not where the robot is: refused with the distance.
    wrong = pin.SE3(start.rotation, start.translation + [0.1, 0.0, 0.0])
    response = rig.call(GetPlan, 'move_lin', GetPlan.Request(
        start=rig.pose_msg(wrong, rig.robot.base_frame), goal=rig.pose_msg(start)))
    assert len(response.plan.poses) == 0
    assert 'mm' in rig.wait_event(None, 'rejected').message
    target = rig.tcp(q0 + [0.1, 0.1, -0.1, 0.0, 0.1, 0.0])
    response = rig.call(GetPlan, 'move_ptp_pose', GetPlan.Request(goal=rig.pose_msg(target)))
    assert len(response.plan.poses) > 2
    rid = values_of(rig.events(event='accepted')[-1])['request_id']
    rig.wait_event(rid, 'finished')
    assert rig.wait_for(lambda: rig.tcp(rig.q()).isApprox(target, 1e-6), 10.0)
    response = rig.call(Trigger, 'go_home', Trigger.Request())
    assert response.success and 'going home' in response.message
    rig.wait_at(rig.robot.home)
    # Already home: a zero-length motion, accepted and finished at once.
    response = rig.call(Trigger, 'go_home', Trigger.Request())
    assert response.success and 'in 0.000 s' in response.message


def test_hold_and_stop_report_when_idle(clean):
    rig = clean
    response = rig.call(Trigger, 'stop', Trigger.Request())
    assert response.success and response.message == 'not moving'
    response = rig.call(SetBool, 'hold', SetBool.Request(data=True))
    assert response.success and 'idle' in response.message
    # Held while idle: a new request waits until resume.
    q0 = rig.q()
    goal = q0 + [0.2, 0, 0, 0, 0, 0]
    rid = values_of(rig.ptp(goal))['request_id']
    at_rest(rig, 0.3)
    assert not rig.events(rid, 'started')
    # A stop drops the waiting request; the hold stays.
    response = rig.call(Trigger, 'stop', Trigger.Request())
    assert response.message == ('not moving; dropped 1 queued request(s); still held: new '
                                'requests wait for ~/hold false')
    rig.wait_event(rid, 'dropped')
    rid = values_of(rig.ptp(goal))['request_id']
    at_rest(rig, 0.3)
    assert not rig.events(rid, 'started')
    assert rig.call(SetBool, 'hold', SetBool.Request(data=False)).success
    rig.wait_event(rid, 'finished')
    rig.wait_at(goal)


def test_the_client_keeps_spinning_after_a_callback_raised(clean):
    # The rig's node is the client's: an exception in one of its callbacks is logged and
    # its executor thread goes on, so responses and statuses still arrive afterwards.
    rig = clean
    calls = []

    def raising(msg):
        calls.append(msg)
        raise RuntimeError('a callback that fails (on purpose)')
    topic = f'{NS}/client_spin_probe'
    # Both stay to the module's end (destroyed here they would race the executor's wait).
    rig.node.create_subscription(JointTrajectory, topic, raising, 10)
    pub = rig.node.create_publisher(JointTrajectory, topic, 10)
    for _ in range(3):
        pub.publish(JointTrajectory())
    assert rig.wait_for(lambda: len(calls) >= 3, 10.0)
    assert rig.client._spin.is_alive()
    response = rig.call(Trigger, 'stop', Trigger.Request(), timeout=10.0)
    assert response.success and response.message == 'not moving'
