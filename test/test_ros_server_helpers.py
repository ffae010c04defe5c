"""Shared rig for the trajectory_server integration tests (no tests here)."""

import time

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
import numpy as np
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import stamp_ns
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cp_ptp_planner.ros import conversions
from cp_ptp_planner.ros.arm_sim import ArmSim
from cp_ptp_planner.ros.trajectory_server import TrajectoryServer

NS = '/trajectory_server'
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)


def values_of(msg):
    return conversions.status_values(msg)


class Rig:
    """Both nodes, recorders and request helpers."""

    def __init__(self, ros, server_params=None, robot='ur5', arm=True, arm_params=None):
        self.ros = ros
        params = {'robot': robot}
        params.update(server_params or {})
        self.status = ros.record(DiagnosticStatus, f'{NS}/status')
        self.setpoints = ros.record(JointTrajectory, 'joint_trajectory')
        self.states = ros.record(JointState, 'joint_states')
        self.server = ros.make_node(TrajectoryServer, 'trajectory_server', params)
        self.robot = self.server.robot
        self.names = list(self.server.joint_names)
        self.arm = ros.make_node(ArmSim, 'arm_sim', {'robot': robot, **(arm_params or {})}) \
            if arm else None
        self.pubs = {}
        if arm:
            assert ros.wait_for(lambda: self.server.motion_executor is not None, 20.0)
            assert ros.wait_for_subscribers(self.server.setpoint_pub, timeout=20.0)
            # The server got joint_states; the test's own recorder may get them later.
            assert ros.wait_for(lambda: self.states.last is not None, 20.0)

    def pub(self, msg_type, topic):
        if topic not in self.pubs:
            p = self.ros.publisher(msg_type, f'{NS}/{topic}')
            assert self.ros.wait_for_subscribers(p, timeout=10.0)
            self.pubs[topic] = p
        return self.pubs[topic]

    def q(self):
        msg = self.states.last
        return conversions.joint_state_to_positions(msg, self.names)

    def events(self, rid=None, event=None):
        out = []
        for msg in self.status.messages:
            v = values_of(msg)
            if (rid is None or v.get('request_id') == str(rid)) and \
                    (event is None or v.get('event') == event):
                out.append(msg)
        return out

    def wait_event(self, event, rid=None, timeout=20.0):
        msg = self.status.wait_for_message(
            lambda m: values_of(m).get('event') == event and
            (rid is None or values_of(m).get('request_id') == str(rid)), timeout)
        assert msg is not None, (event, rid, [m.message for m in self.status.messages])
        return msg

    def last_request(self, event='accepted', timeout=20.0):
        """Wait for the next accepted-or-rejected status after the current count."""
        count = len(self.status.messages)

        def find():
            for msg in self.status.messages[count:]:
                if values_of(msg).get('event') in ('accepted', 'rejected'):
                    return msg
            return None
        msg = self.ros.wait_for(find, timeout)
        assert msg is not None, [m.message for m in self.status.messages]
        return msg

    def send(self, msg_type, topic, msg):
        count = len(self.status.messages)
        self.pub(msg_type, topic).publish(msg)

        def find():
            for m in self.status.messages[count:]:
                if values_of(m).get('event') in ('accepted', 'rejected'):
                    return m
            return None
        result = self.ros.wait_for(find, 30.0)
        assert result is not None, [m.message for m in self.status.messages]
        return result

    def ptp(self, *points, times=None, names=None):
        names = names or self.names
        msg = JointTrajectory(joint_names=list(names))
        for k, p in enumerate(points):
            point = JointTrajectoryPoint(positions=[float(v) for v in p])
            if times is not None:
                point.time_from_start = conversions.seconds_to_duration(times[k])
            msg.points.append(point)
        return self.send(JointTrajectory, 'ptp', msg)

    def pose_msg(self, pose, frame=''):
        msg = PoseStamped(pose=conversions.se3_to_pose(pose))
        msg.header.frame_id = frame
        return msg

    def lin(self, pose, frame=''):
        return self.send(PoseStamped, 'lin', self.pose_msg(pose, frame))

    def wait_at(self, q_goal, timeout=20.0, tol=1e-6):
        ok = self.ros.wait_for(
            lambda: self.states.last is not None
            and np.max(np.abs(self.q() - q_goal)) <= tol, timeout)
        assert ok, (self.q(), q_goal)

    def call(self, srv_type, name, request):
        return self.ros.call_service(None, srv_type, f'{NS}/{name}', request, timeout=30.0)

    def set_params(self, **values):
        params = []
        for name, value in values.items():
            name = name.replace('__', '.')
            if isinstance(value, float):
                v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
            else:
                v = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
            params.append(ParameterMsg(name=name, value=v))
        return self.call(SetParameters, 'set_parameters',
                         SetParameters.Request(parameters=params)).results

    def tcp(self, q):
        return self.robot.fk(q)


def wait_still(rig, quiet=0.2, timeout=10.0):
    """Wait until no setpoint arrived for ``quiet`` seconds (a hold or stop at rest)."""
    state = {'count': -1, 'since': None}

    def still():
        count = len(rig.setpoints)
        now = time.monotonic()
        if count != state['count']:
            state.update(count=count, since=now)
            return False
        return now - state['since'] >= quiet
    assert rig.ros.wait_for(still, timeout, interval=0.02)
    if len(rig.setpoints):     # recorded since the last clear: wait for the newest too
        wait_delivered(rig)


def fresh_q(rig, age=0.25, timeout=20.0):
    """Joint states as the arm publishes them now, not a backlog of older ones.

    The recorder in this loaded test process can lag seconds behind the arm: wait until its
    newest message was stamped less than ``age`` seconds ago.
    """
    def fresh():
        last = rig.states.last
        return last is not None and \
            rig.server.get_clock().now().nanoseconds - stamp_ns(last) < age * 1e9
    assert rig.ros.wait_for(fresh, timeout), 'joint_states lag behind the arm'
    return rig.q().copy()


def at_rest(rig, seconds=0.3):
    """Wait for the stream to go quiet, then joint states stay put for ``seconds``."""
    wait_still(rig)
    rig.ros.wait_for(lambda: False, 0.05)   # the arm applies the last setpoint
    q1 = fresh_q(rig)
    rig.ros.wait_for(lambda: False, seconds)
    np.testing.assert_allclose(fresh_q(rig), q1, atol=1e-12)
    return q1


def wait_delivered(rig, timeout=20.0):
    """Wait until the setpoint recorder has the newest setpoint the server published."""
    stamp = rig.server.last_setpoint_stamp_ns
    assert stamp is None or rig.setpoints.wait_for_stamp(stamp, timeout), \
        'the recorder never got the newest setpoint'


def check_stream(rig, goal):
    """The setpoints since the last clear: grid stamps, continuous, within limits, exact end.

    :returns: the number of skipped periods seen.
    """
    wait_delivered(rig)
    msgs = rig.setpoints.messages
    assert len(msgs) >= 3
    period_ns = rig.server.period_ns
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs],
                      dtype=np.int64)
    steps = np.diff(stamps)
    assert np.all(steps > 0)
    assert np.all(steps % period_ns == 0), np.unique(steps)
    periods = steps // period_ns
    q = np.array([m.points[0].positions for m in msgs])
    qd = np.array([m.points[0].velocities for m in msgs])
    qdd = np.array([m.points[0].accelerations for m in msgs])
    assert all(len(m.points) == 1 and list(m.joint_names) == rig.names for m in msgs)
    robot = rig.robot
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(qdd))
    assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
    assert np.all(np.abs(qd) <= robot.max_velocity * (1 + 1e-6))
    assert np.all(np.abs(qdd) <= robot.max_acceleration * (1 + 1e-6))
    dt = steps * 1e-9
    assert np.all(np.abs(np.diff(q, axis=0)) <= dt[:, None] * robot.max_velocity * 1.0001)
    np.testing.assert_allclose(q[-1], goal, atol=1e-9)
    np.testing.assert_array_equal(qd[-1], 0.0)
    return int(np.sum(periods - 1))
