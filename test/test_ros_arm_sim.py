"""arm_sim node, as a process where the test counts its states, else in-process.

Tests whose assertions depend on how many ``joint_states`` arrive in a while run arm_sim as a
process of its own (``process_arm``): in the test process its timer waits for the GIL of the
test's own threads and may tick a few times a second on a loaded machine. The tests that read
the node's attributes (fault, ignored messages, parameters) run it in-process (``Arm``).
Both demonstrate the fixtures of ``ros_helpers``.
"""

import contextlib
import itertools
import math
import os
import signal
import subprocess
import sys
import time

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.timer import Timer
from ros_helpers import assert_same_joint_states, BytesRecorder, RosHarness, SteppedClock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cp_ptp_planner.core.kinematics import RobotModel
from cp_ptp_planner.core.ptp import plan_ptp
from cp_ptp_planner.ros import conversions
from cp_ptp_planner.ros.arm_sim import ArmSim, InterpolatedTrajectory
from cp_ptp_planner.ros.node_main import ThreadTimer
from cp_ptp_planner.testing import running_nodes

pytestmark = pytest.mark.ros

_COUNTER = itertools.count()


@pytest.fixture
def ros():
    with RosHarness() as harness:
        yield harness


@pytest.fixture
def process_arm(ros):
    """Return ``make(params)``: an :class:`Arm` on an arm_sim process of its own."""
    with contextlib.ExitStack() as stack:
        def make(params=None):
            namespace = f'/arm_test_{next(_COUNTER)}'
            stack.enter_context(running_nodes(arm_parameters=params, server=False,
                                              namespace=namespace))
            return Arm(ros, params, namespace=namespace)
        yield make


@pytest.fixture(scope='module')
def ur5():
    return RobotModel.load('ur5')


class Arm:
    """An arm_sim node in its own namespace with recorders and a setpoint publisher.

    In the test process (``node`` is the :class:`ArmSim`), or, with ``namespace`` given, the
    arm_sim process already running there (``node`` is ``None``).
    """

    def __init__(self, ros, params=None, namespace=None):
        self.ros = ros
        params = params or {}
        if namespace is None:
            self.ns = f'/arm_test_{next(_COUNTER)}'
            self.node = ros.make_node(ArmSim, 'arm_sim', params, namespace=self.ns)
            self.names = list(self.node.joint_names)
        else:
            self.ns, self.node = namespace, None
            self.names = list(RobotModel.load(params.get('robot', 'ur5')).joint_names)
        self.states = ros.record(JointState, f'{self.ns}/joint_states')
        self.status = ros.record(DiagnosticStatus, f'{self.ns}/arm_sim/status')
        self.pub = ros.publisher(JointTrajectory, f'{self.ns}/joint_trajectory')
        assert ros.wait_for_subscribers(self.pub, timeout=10.0)
        assert self.states.wait_for_count(2, timeout=10.0)

    def now(self):
        # the node clock is the system clock (ROS time without use_sim_time)
        return time.time()

    def position(self):
        return np.array(self.states.last.position)

    def send(self, q, stamp, qd=None, names=None):
        names = names or self.names
        msg = JointTrajectory(joint_names=list(names))
        msg.header.stamp = conversions.seconds_to_time(stamp)
        point = JointTrajectoryPoint(positions=[float(v) for v in q])
        if qd is not None:
            point.velocities = [float(v) for v in qd]
        msg.points.append(point)
        self.pub.publish(msg)

    def wait_position(self, q, timeout=10.0, atol=1e-9):
        return self.states.wait_for_message(
            lambda m: np.allclose(m.position, q, atol=atol, rtol=0.0), timeout)

    def reset(self):
        return self.ros.call_service(None, Trigger, f'{self.ns}/arm_sim/reset',
                                     Trigger.Request())


class _Echo(Node):
    """Tiny node for the harness self-test: a parameter, a topic echo, a service."""

    def __init__(self, *, node_name='echo', **kwargs):
        super().__init__(node_name, **kwargs)
        self.gain = self.declare_parameter('gain', 1.0).value
        self.calls = 0
        self.pub = self.create_publisher(Float64, 'out', 10)
        self.create_subscription(Float64, 'in', self._on_in, 10)
        self.create_service(Trigger, '~/count', self._on_count)

    def _on_in(self, msg):
        self.pub.publish(Float64(data=msg.data * self.gain))

    def _on_count(self, request, response):
        self.calls += 1
        response.success = True
        response.message = str(self.calls)
        return response


@pytest.mark.timeout(60)
def test_harness_nodes_topics_services_and_teardown():
    with RosHarness() as ros:
        echo = ros.make_node(_Echo, 'echo', {'gain': 3.0})
        assert echo.gain == 3.0
        out = ros.record(Float64, 'out')
        pub = ros.publisher(Float64, 'in')
        assert ros.wait_for_subscribers(pub, timeout=10.0)
        assert ros.wait_for(lambda: out.subscription.get_publisher_count() >= 1, 10.0)
        for value in (1.0, 2.0):
            pub.publish(Float64(data=value))
        assert out.wait_for_count(2, timeout=10.0)
        assert [m.data for m in out.messages] == [3.0, 6.0]
        assert len(out.receive_times) == 2
        first = ros.call_service(None, Trigger, '/echo/count', Trigger.Request())
        second = ros.call_service(None, Trigger, '/echo/count', Trigger.Request())
        assert (first.message, second.message) == ('1', '2')
        with pytest.raises(TimeoutError, match='/nobody/here'):
            ros.call_service(None, Trigger, '/nobody/here', Trigger.Request(), timeout=0.5)
        context = ros.context
        assert context.ok()
    assert not context.ok()
    assert ros.nodes == []


# ---------------------------------------------------------------------------- interpolation

def test_interpolated_trajectory_linear_and_cubic():
    times = np.array([0.0, 1.0, 3.0])
    q = np.array([[0.0, 1.0], [1.0, 1.0], [0.0, 3.0]])
    linear = InterpolatedTrajectory(times, q)
    assert linear.sample(0.5)[0].tolist() == [0.5, 1.0]
    assert linear.sample(2.0)[0].tolist() == [0.5, 2.0]
    assert linear.sample(2.0)[1].tolist() == [-0.5, 1.0]
    assert linear.sample(-1.0)[0].tolist() == [0.0, 1.0]
    assert linear.sample(9.0)[0].tolist() == [0.0, 3.0] and not linear.sample(9.0)[1].any()
    v = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.0]])
    cubic = InterpolatedTrajectory(times, q, v)
    for t in (0.0, 1.0, 3.0):
        k = list(times).index(t)
        assert np.allclose(cubic.sample(t)[0], q[k]) and np.allclose(cubic.sample(t)[1], v[k])
    # Hermite on [0, 1]: p(u) = -2u^3 + 3u^2 + 0.5 (u^3 - u^2)
    assert cubic.sample(0.5)[0][0] == pytest.approx(-0.25 + 0.75 + 0.5 * (0.125 - 0.25))


# ---------------------------------------------------------------------------- the node

@pytest.mark.timeout(90)
def test_follows_setpoints_in_any_joint_order(process_arm, ur5):
    arm = process_arm({'publish_rate': 200})
    home = np.asarray(ur5.home)
    assert arm.names == list(ur5.joint_names)
    assert np.allclose(arm.position(), home) and list(arm.states.last.name) == arm.names
    t0 = arm.now()
    order = [5, 3, 1, 0, 2, 4]
    names = [arm.names[i] for i in order]
    for k in range(1, 11):
        q = home + 0.002 * k * np.arange(1, 7)
        qd = np.full(6, 0.3)
        arm.send(q[order], t0 + 0.01 * k, qd=qd[order], names=names)
    goal = home + 0.02 * np.arange(1, 7)
    msg = arm.wait_position(goal)
    assert msg is not None, arm.position() - goal
    assert np.allclose(msg.velocity, 0.3)
    assert len(arm.status) == 0             # no fault, no warning


@pytest.mark.timeout(90)
def test_interpolates_a_multi_point_trajectory_from_its_stamp(process_arm, ur5):
    arm = process_arm({'publish_rate': 100})
    home = np.asarray(ur5.home)
    start = arm.now() + 0.3
    a, b = home + 0.2, home - 0.1
    msg = JointTrajectory(joint_names=arm.names[::-1])
    msg.header.stamp = conversions.seconds_to_time(start)
    for q, t in ((a, 0.5), (b, 1.0)):
        msg.points.append(JointTrajectoryPoint(positions=q[::-1].tolist(),
                                               time_from_start=Duration(
                                                   sec=int(t), nanosec=int(t % 1 * 1e9))))
    arm.pub.publish(msg)
    assert arm.wait_position(b, timeout=10.0) is not None
    expected = InterpolatedTrajectory([0.0, 0.5, 1.0], np.vstack([home, a, b]))
    checked = 0
    for m in arm.states.messages:
        t = conversions.time_to_seconds(m.header.stamp) - start
        if -0.5 < t < 1.5:
            # float seconds since the epoch resolve ~0.2 us: 1e-6 rad at these speeds
            assert np.allclose(m.position, expected.sample(t)[0], atol=1e-6), t
            checked += 1
    assert checked > 20     # before, during and after the motion (about 200 at 100 Hz)
    before = [m for m in arm.states.messages
              if conversions.time_to_seconds(m.header.stamp) < start]
    assert before and all(np.allclose(m.position, home) for m in before)


@pytest.mark.timeout(90)
def test_first_order_lag(process_arm, ur5):
    tc = 0.1
    arm = process_arm({'publish_rate': 100, 'tracking_time_constant': tc})
    home = np.asarray(ur5.home)
    target = home.copy()
    target[2] += 0.01
    arm.send(target, arm.now())
    assert arm.wait_position(target, timeout=10.0, atol=1e-4) is not None
    msgs = [m for m in arm.states.messages if abs(m.position[2] - home[2]) > 1e-12]
    assert len(msgs) >= 5                   # about 46 at 100 Hz until within 1e-4
    err = np.array([target[2] - m.position[2] for m in msgs])
    first = msgs[0].header.stamp
    stamps = np.array([(m.header.stamp.sec - first.sec)
                       + (m.header.stamp.nanosec - first.nanosec) * 1e-9 for m in msgs])
    # Lags, does not jump: the first step covers exp(-dt/T) of the way for the dt since the
    # command, and a timer of this loaded process may tick up to 0.3 s late (CI: once > 50 ms).
    assert 0.01 * math.exp(-0.3 / tc) < err[0] < 0.01
    # exact first-order discretisation: e_k+1 = e_k exp(-dt / T), velocity = e / T
    assert np.allclose(err[1:], err[:-1] * np.exp(-np.diff(stamps) / tc), rtol=1e-6,
                       atol=1e-12)
    assert np.allclose([m.velocity[2] for m in msgs], err / tc, rtol=1e-9)


@pytest.mark.timeout(90)
def test_fault_on_a_position_limit_holds_until_reset(ros, ur5):
    arm = Arm(ros, {'publish_rate': 100.0})
    home = np.asarray(ur5.home)
    bad = home.copy()
    bad[2] = ur5.upper[2] + 0.001          # elbow_joint, limit pi
    step = home.copy()
    step[0] += 0.001
    response = arm.reset()
    assert response.success and 'not in fault' in response.message
    arm.send(bad, arm.now())
    status = arm.status.wait_for_message(lambda m: m.level == DiagnosticStatus.ERROR, 10.0)
    assert status is not None
    values = conversions.status_values(status)
    assert values['joint'] == 'elbow_joint' and values['limit'] == '3.14159'
    assert float(values['value']) == pytest.approx(bad[2], abs=1e-5)
    assert 'elbow_joint' in status.message and 'upper position limit' in status.message
    assert arm.node.fault is not None
    arm.send(step, arm.now() + 0.004)                         # ignored while in fault
    assert ros.wait_for(lambda: arm.node.ignored_messages >= 1, 10.0)
    arm.states.clear()
    assert arm.states.wait_for_count(5, 10.0)
    assert all(np.allclose(m.position, home) for m in arm.states.messages)
    response = arm.reset()
    assert response.success and 'fault cleared' in response.message
    assert arm.status.wait_for_message(lambda m: m.level == DiagnosticStatus.OK, 10.0)
    arm.send(step, arm.now())
    assert arm.wait_position(step) is not None


@pytest.mark.timeout(90)
def test_fault_on_a_step_faster_than_the_velocity_limit(process_arm, ur5):
    arm = process_arm({'publish_rate': 100})
    home = np.asarray(ur5.home)
    t0 = arm.now()
    ok = home.copy()
    ok[4] += 3.0 * 0.01                  # 3 rad/s over 10 ms: below 3.2 rad/s
    arm.send(ok, t0)
    assert arm.wait_position(ok) is not None
    fast = ok.copy()
    fast[4] += 3.4 * 0.01               # 3.4 rad/s over the 10 ms between the stamps
    arm.send(fast, t0 + 0.01)
    status = arm.status.wait_for_message(lambda m: m.level == DiagnosticStatus.ERROR, 10.0)
    assert status is not None
    values = conversions.status_values(status)
    assert values['joint'] == 'wrist_2_joint' and values['violation'] == 'velocity limit'
    assert float(values['value']) == pytest.approx(3.4, rel=1e-4)
    assert float(values['limit']) == pytest.approx(3.2)
    arm.states.clear()
    assert arm.states.wait_for_count(3, 10.0)
    assert np.allclose(arm.position(), ok)


@pytest.mark.timeout(90)
def test_fault_on_a_too_fast_trajectory_segment_and_bad_messages_are_only_warned(ros, ur5):
    arm = Arm(ros, {'publish_rate': 100.0})
    home = np.asarray(ur5.home)
    unknown = JointTrajectory(joint_names=arm.names[:5] + ['gripper'])
    unknown.points.append(JointTrajectoryPoint(positions=home.tolist()))
    arm.pub.publish(unknown)
    warn = arm.status.wait_for_message(lambda m: m.level == DiagnosticStatus.WARN, 10.0)
    assert warn is not None and 'gripper' in warn.message
    assert arm.node.fault is None
    msg = JointTrajectory(joint_names=arm.names)
    far = home.copy()
    far[0] += 1.0
    msg.points.append(JointTrajectoryPoint(positions=far.tolist(),
                                           time_from_start=Duration(sec=0, nanosec=200_000_000)))
    arm.pub.publish(msg)                 # 1 rad in 0.2 s = 5 rad/s > 3.15 rad/s
    error = arm.status.wait_for_message(lambda m: m.level == DiagnosticStatus.ERROR, 10.0)
    assert error is not None and 'segment 0-1' in error.message
    assert conversions.status_values(error)['joint'] == 'shoulder_pan_joint'


@pytest.mark.timeout(120)
def test_panda_works(process_arm):
    panda = RobotModel.load('panda')
    arm = process_arm({'robot': 'panda', 'publish_rate': 100})
    assert arm.names == list(panda.joint_names) and len(arm.names) == 7
    assert np.allclose(arm.position(), panda.home)
    q = np.asarray(panda.home) + 0.01
    arm.send(q, arm.now())
    assert arm.wait_position(q) is not None
    below = q.copy()
    below[5] = panda.lower[5] - 0.01
    arm.send(below, arm.now())
    error = arm.status.wait_for_message(lambda m: m.level == DiagnosticStatus.ERROR, 10.0)
    assert error is not None and 'panda_joint6' in error.message and 'lower' in error.message


@pytest.mark.timeout(90)
def test_initial_positions_and_bad_parameters(ros, ur5):
    q0 = [0.1, -1.0, 1.0, -1.0, -1.5, 0.2]
    arm = Arm(ros, {'initial_positions': q0, 'publish_rate': 50.0})
    assert np.allclose(arm.position(), q0)
    stamps = [conversions.time_to_seconds(m.header.stamp) for m in arm.states.messages]
    assert arm.node.publish_rate == 50.0 and len(stamps) >= 2
    refused = arm.node.set_parameters([Parameter('tracking_time_constant', value=-1.0)])
    assert not refused[0].successful and arm.node.tracking_time_constant == 0.0
    taken = arm.node.set_parameters([Parameter('tracking_time_constant', value=0.2)])
    assert taken[0].successful and arm.node.tracking_time_constant == 0.2
    read_only = arm.node.set_parameters([Parameter('publish_rate', value=10.0)])
    assert not read_only[0].successful and arm.node.publish_rate == 50.0
    with pytest.raises(ValueError, match='initial_positions has 2 values'):
        ros.make_node(ArmSim, 'bad_arm', {'initial_positions': [0.0, 0.0]},
                      namespace='/bad_arm')


def test_joint_states_from_a_thread_timer_and_an_rclpy_timer_with_sim_time(ros):
    # The system clock: a thread sleeping to deadlines publishes (an idle node's executor
    # never wakes for it); each message keeps its own stamp and values although the node
    # refills one JointState. With use_sim_time, an rclpy timer on the node's ROS clock.
    arm = Arm(ros, {'publish_rate': 100.0})
    assert isinstance(arm.node.timer, ThreadTimer) and arm.node.timer.is_alive()
    assert arm.states.wait_for_count(3, timeout=30.0)
    stamps = [conversions.time_to_seconds(m.header.stamp) for m in arm.states.messages]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    thread_timer = arm.node.timer
    ros.destroy_node(arm.node)
    assert not thread_timer.is_alive()
    sim = ros.make_node(ArmSim, 'sim_arm', {'use_sim_time': True, 'publish_rate': 100.0},
                        namespace='/sim_arm')
    assert isinstance(sim.timer, Timer)
    assert sim.timer.timer_period_ns == 10_000_000


@pytest.mark.timeout(120)
def test_main_runs_as_a_process_and_exits_cleanly_on_sigint(ros):
    ns = f'/arm_proc_{os.getpid()}'
    states = ros.record(JointState, f'{ns}/joint_states')
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'cp_ptp_planner.ros.arm_sim', '--ros-args',
         '-r', f'__ns:={ns}', '-p', 'robot:=panda', '-p', 'publish_rate:=50.0'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert states.wait_for_count(3, timeout=60.0)
        assert len(states.last.name) == 7 and states.last.name[0] == 'panda_joint1'
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30.0)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out


@pytest.mark.timeout(90)
def test_follows_a_planned_trajectory_message_with_velocities(ros, ur5):
    # arm_sim in a process of its own: its 100 Hz timer does not wait for this process.
    ns = f'/arm_test_{next(_COUNTER)}'
    with running_nodes(arm_parameters={'publish_rate': 100}, server=False, namespace=ns):
        states = ros.record(JointState, f'{ns}/joint_states')
        status = ros.record(DiagnosticStatus, f'{ns}/arm_sim/status')
        pub = ros.publisher(JointTrajectory, f'{ns}/joint_trajectory')
        assert ros.wait_for_subscribers(pub, timeout=10.0)
        assert states.wait_for_count(2, timeout=10.0)
        home = np.asarray(ur5.home)
        traj = plan_ptp(home, home + 0.3, ur5.max_velocity, ur5.max_acceleration)
        t = np.linspace(0.0, traj.duration, int(traj.duration * 100) + 1)
        q, qd, qdd = traj.sample(t)
        # Starts 1 s ahead: a stamp already past would be followed from its arrival.
        start = time.time() + 1.0
        pub.publish(conversions.trajectory_to_msg(list(ur5.joint_names), t, q, qd, qdd,
                                                  stamp=start))
        assert states.wait_for_message(lambda m: np.allclose(
            m.position, home + 0.3, atol=1e-9, rtol=0.0), 10.0) is not None
        faults = [m.message for m in status.messages if m.level == DiagnosticStatus.ERROR]
    checked = 0
    for m in states.messages:
        tm = conversions.time_to_seconds(m.header.stamp) - start
        if 0.0 <= tm <= traj.duration:
            ref_q, ref_qd, _ = traj.sample(tm)
            # cubic Hermite through 10 ms knots of a trapezoid: within a h^2/8 of it
            assert np.allclose(m.position, ref_q, atol=1e-4), tm
            assert np.allclose(m.velocity, ref_qd, atol=0.05), tm
            checked += 1
    assert checked >= 10      # (how many depends on the load: the timer may run late)
    assert not faults, faults


def test_a_still_arm_sends_the_same_messages_as_the_full_step(ros, ur5, monkeypatch):
    # At rest the step sends the message serialised at the start of the rest with the stamp
    # written into its bytes. The same steps (same clock, same commands) with the full step
    # every time must give the same messages, every float bit for bit: through rest, a new
    # setpoint, a lag (still only once the arm sits at its command), given velocities, a
    # trajectory.
    node = ros.make_node(ArmSim, 'still_arm', {'publish_rate': 250.0},
                         namespace=f'/arm_test_{next(_COUNTER)}')
    node.timer.cancel()
    home = np.asarray(ur5.home)
    t0 = 1_798_000_000 * 10**9 + 123_456_789

    def run():
        clock, recorder = SteppedClock(t0), BytesRecorder()
        with node.state_lock:
            monkeypatch.setattr(node, 'get_clock', lambda: clock)
            monkeypatch.setattr(node, 'joint_state_pub', recorder)
            node.position, node.velocity = home.copy(), np.zeros(6)
            node._command, node._command_velocity = home.copy(), None
            node._trajectory = node._last_setpoint = node._t_state = None
            node.tracking_time_constant = 0.0
            rests = []
            for k in range(160):
                # 4 ms steps with jitter (a dt that changes), one a whole period late
                clock.nanoseconds = t0 + k * 4_000_000 + (k * 7919 % 500_000) \
                    + (4_000_000 if k >= 80 else 0)
                t = clock.nanoseconds * 1e-9
                if k == 10:
                    node._accept_setpoint(home + 0.001, None, t)
                elif k == 25:
                    # a lag an ulp short of its command: stuck there (a third of an ulp
                    # a step rounds away) until the late step's larger dt takes it onto
                    # the command (0.55 ulp)
                    node.tracking_time_constant = 0.01
                    node._command = home + 0.001
                    node.position = np.nextafter(node._command, -np.inf)
                elif k == 90:
                    node.tracking_time_constant = 0.0
                    node._accept_setpoint(home + 0.002, np.full(6, 0.01), t)
                elif k == 100:
                    node.tracking_time_constant = 0.02     # only the time constant
                elif k == 105:
                    node.tracking_time_constant = 0.0
                elif k == 110:
                    node._command_velocity = np.full(6, 0.02)   # only the velocity
                elif k == 115:
                    node._accept_trajectory(np.array([home + 0.002, home + 0.003]), None,
                                            np.array([0.0, 0.05]), t)
                node._publication_step()
                rests.append(node._at_rest is not None)
            return recorder.sent, rests

    fast, rests = run()
    with monkeypatch.context() as patch:
        patch.setattr(ArmSim, '_publish_at_rest', lambda self, stamp_ns: False)
        full, _ = run()
    assert len(fast) == len(full) == 160
    # Field for field (stamp, names, every float bit for bit): CDR's alignment padding is
    # not part of a message and the middleware leaves it as it finds the buffer.
    assert_same_joint_states(fast, full)
    # The fast path did run: at rest from the first step, after a setpoint, at the command
    # with given velocities (also with a lag), after the trajectory's end; never while the
    # lag converges (or sticks an ulp away), the trajectory runs or right after a change.
    assert all(rests[:10]) and all(rests[12:25]) and not any(rests[25:80])
    assert all(rests[82:90])
    assert all(rests[92:100]) and not rests[100] and all(rests[101:105])
    assert not rests[105] and all(rests[106:110]) and not rests[110] and all(rests[111:115])
    assert not any(rests[115:125]) and all(rests[130:])
    last = deserialize_message(fast[-1], JointState)
    assert last.header.stamp.sec == (t0 + 159 * 4_000_000 + 159 * 7919 % 500_000
                                     + 4_000_000) // 10**9
    np.testing.assert_array_equal(last.position, home + 0.003)
    assert list(last.name) == list(ur5.joint_names)


# ---------------------------------------------------------------------------- intake

class _Intake:
    """An in-process arm_sim with its publication step stopped and a setpoint publisher.

    Without ``use_sim_time`` the ``joint_trajectory`` messages wait in the queue of the
    node's intake node until a publication step takes them: the test runs the steps
    (``step()``), so it knows which messages one step took. ``taken`` lists
    ``(step, received seconds, data)`` of every message handed to ``_take_messages``.
    """

    def __init__(self, ros, params=None):
        self.ros = ros
        self.ns = f'/arm_test_{next(_COUNTER)}'
        self.node = ros.make_node(ArmSim, 'arm_sim', params or {}, namespace=self.ns)
        self.node.timer.cancel()
        assert self.node.intake_node is not None
        self.names = list(self.node.joint_names)
        self.status = ros.record(DiagnosticStatus, f'{self.ns}/arm_sim/status')
        depth = self.node.trajectory_sub.qos_profile.depth
        self.pub = ros.publisher(JointTrajectory, f'{self.ns}/joint_trajectory', depth)
        # a second subscriber on the topic tells when the messages have arrived
        self.echo = ros.record(JointTrajectory, f'{self.ns}/joint_trajectory', depth)
        assert ros.wait_for_subscribers(self.pub, count=2, timeout=10.0)
        self.steps = 0
        self.taken = []
        original = self.node._take_messages

        def take(messages):
            self.taken.extend((self.steps, received, data) for data, received in messages)
            original(messages)
        self.node._take_messages = take

    def publish(self, messages):
        """Publish ``messages`` and wait until the echo has them all."""
        count = len(self.echo)
        for msg in messages:
            self.pub.publish(msg)
        assert self.echo.wait_for_count(count + len(messages), timeout=20.0)

    def step(self):
        """Run one publication step (with the node's lock, as its thread does)."""
        self.steps += 1
        self.node._on_timer()

    def setpoint(self, q, stamp):
        msg = JointTrajectory(joint_names=self.names)
        msg.header.stamp = conversions.seconds_to_time(stamp)
        msg.points.append(JointTrajectoryPoint(positions=[float(v) for v in q]))
        return msg


def test_intake_depth_holds_a_second_at_the_highest_stream_rate():
    from cp_ptp_planner.ros.arm_sim import INTAKE_MAX_RATE, intake_depth
    from cp_ptp_planner.core.settings import SPECS
    assert INTAKE_MAX_RATE == SPECS['sampling_rate'].maximum
    assert intake_depth(250) == 1000 and intake_depth(10000) == 1000
    assert intake_depth(1) == 2000 and intake_depth(2) == 1000 and intake_depth(1.5) == 1334


@pytest.mark.timeout(90)
def test_a_step_takes_the_queued_messages_in_order(ros, ur5):
    # Setpoints 1 ms apart, as a 1 kHz stream sends them, named in another order than the
    # node's (the full reading) and in the node's (read from the bytes): one step takes all
    # of them, oldest first, and the arm ends at the last.
    intake = _Intake(ros, {'publish_rate': 250})
    node, home = intake.node, np.asarray(ur5.home)
    t0 = intake.node._now()
    order = [2, 0, 1, 5, 4, 3]
    messages, targets = [], []
    for k in range(1, 9):
        q = home + 1e-4 * k * np.arange(1, 7)
        msg = intake.setpoint(q, t0 + 1e-3 * k)
        if k % 2:
            msg.joint_names = [intake.names[i] for i in order]
            msg.points[0].positions = [float(q[i]) for i in order]
        messages.append(msg)
        targets.append(q)
    intake.publish(messages)
    intake.step()
    assert [s for s, _, _ in intake.taken] == [1] * 8
    got = [deserialize_message(d, JointTrajectory).header.stamp for _, _, d in intake.taken]
    assert [conversions.time_to_seconds(s) for s in got] == \
        [conversions.time_to_seconds(m.header.stamp) for m in messages]
    assert np.array_equal(node.position, targets[-1]) and node.fault is None
    ref_q, ref_stamp = node._last_setpoint
    assert np.array_equal(ref_q, targets[-1])
    assert ref_stamp == conversions.time_to_seconds(messages[-1].header.stamp)
    assert len(intake.status) == 0
    # the DDS reception times, in order, between publishing and the step
    received = [r for _, r, _ in intake.taken]
    assert received == sorted(received) and t0 - 1.0 < received[0] <= node._now()
    intake.step()
    assert len(intake.taken) == 8            # nothing more was queued


@pytest.mark.timeout(90)
def test_one_point_setpoints_are_read_from_their_bytes(ros, ur5):
    # The stream's setpoints (the node's joint order, one point, time_from_start 0) skip
    # the deserialization; other forms and non-finite values are read in full, with the
    # same outcome as a message handed to the callback.
    intake = _Intake(ros, {'publish_rate': 250})
    node, home = intake.node, np.asarray(ur5.home)
    reader = node._setpoint_reader
    read = []
    original = reader.read

    def spy(data):
        read.append(original(data))
        return read[-1]
    reader.read = spy
    t0 = node._now()
    fast = intake.setpoint(home + 0.001, t0 + 0.001)
    fast.points[0].velocities = [0.1] * 6
    nan = intake.setpoint(home + 0.002, t0 + 0.002)
    nan.points[0].positions[3] = math.nan
    intake.publish([fast, nan])
    intake.step()
    assert read[0] is not None and read[1] is not None     # both of the fast form
    assert np.array_equal(node._command, home + 0.001)
    np.testing.assert_array_equal(node._command_velocity, np.full(6, 0.1))
    assert node.ignored_messages == 1
    assert intake.status.wait_for_count(1, 10.0)
    assert 'wrist_1_joint' in intake.status.last.message and 'non-finite' in \
        intake.status.last.message
    slow = intake.setpoint(home + 0.002, t0 + 0.003)
    slow.joint_names = slow.joint_names[::-1]
    slow.points[0].positions = (home + 0.002)[::-1].tolist()
    intake.publish([slow])
    intake.step()
    assert read[2] is None and np.array_equal(node._command, home + 0.002)


@pytest.mark.timeout(90)
def test_a_trajectory_starts_at_its_reception_not_at_the_step(ros, ur5):
    # A zero-stamped trajectory starts when it was received (DDS reception time), not
    # when the publication step takes it later: the step samples it that far in.
    intake = _Intake(ros, {'publish_rate': 250})
    node, home = intake.node, np.asarray(ur5.home)
    goal = home.copy()
    goal[0] += 0.4
    msg = JointTrajectory(joint_names=intake.names)
    msg.points.append(JointTrajectoryPoint(positions=goal.tolist(),
                                           time_from_start=Duration(sec=2)))
    t_pub = node._now()
    intake.publish([msg])
    t_arrived = node._now()
    late = t_arrived + 0.3
    assert ros.wait_for(lambda: node._now() > late, 10.0)   # the step comes late
    intake.step()
    (_, received, _), = intake.taken
    assert t_pub <= received <= t_arrived
    start, trajectory = node._trajectory
    assert start == received
    # the command the step gave: the trajectory sampled at the step's time since reception
    stamp = conversions.time_to_seconds(node._joint_state.header.stamp)
    expected, _ = trajectory.sample(stamp - received)
    np.testing.assert_allclose(node._command, expected, rtol=0.0, atol=1e-6)
    # linear at 0.2 rad/s, more than 0.3 s in (from the step's time it would be at home)
    assert node._command[0] - home[0] > 0.2 * 0.3


@pytest.mark.timeout(90)
def test_a_fault_from_the_second_of_two_messages_in_one_step(ros, ur5):
    # The first setpoint is accepted, the second is beyond a limit: the fault holds the
    # position the arm had; a third message of the same step is ignored (in fault).
    intake = _Intake(ros, {'publish_rate': 250})
    node, home = intake.node, np.asarray(ur5.home)
    t0 = node._now()
    ok, bad, after = home.copy(), home.copy(), home.copy()
    ok[1] += 0.001
    bad[2] = ur5.upper[2] + 0.001
    after[1] += 0.002
    intake.publish([intake.setpoint(q, t0 + 0.001 * (k + 1))
                    for k, q in enumerate((ok, bad, after))])
    intake.step()
    assert [s for s, _, _ in intake.taken] == [1, 1, 1]
    assert node.fault is not None and 'elbow_joint' in node.fault
    assert 'upper position limit' in node.fault
    assert node.ignored_messages == 1
    np.testing.assert_array_equal(node.position, home)      # held where it was
    np.testing.assert_array_equal(node._command, home)
    assert intake.status.wait_for_count(1, 10.0)
    assert intake.status.last.level == DiagnosticStatus.ERROR
    assert conversions.status_values(intake.status.last)['joint'] == 'elbow_joint'


@pytest.mark.timeout(120)
def test_no_message_lost_from_a_second_of_a_1khz_stream(ros, ur5):
    # A second of setpoints at 1 kHz published in a burst while no step runs: the default
    # depth (250 Hz) keeps them all, and one step takes every one, in order.
    intake = _Intake(ros)
    node, home = intake.node, np.asarray(ur5.home)
    assert node.publish_rate == 250 and intake.node.trajectory_sub.qos_profile.depth == 1000
    t0 = node._now()
    ramp = 1e-4 * np.arange(1, 1001)       # 0.1 rad/s on joint 0
    messages = []
    for k, r in enumerate(ramp):
        q = home.copy()
        q[0] += r
        messages.append(intake.setpoint(q, t0 + 1e-3 * (k + 1)))
    intake.publish(messages)
    intake.step()
    assert len(intake.taken) == 1000 and {s for s, _, _ in intake.taken} == {1}
    stamps = [deserialize_message(d, JointTrajectory).header.stamp for _, _, d in intake.taken]
    assert [s.sec * 10**9 + s.nanosec for s in stamps] == \
        [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in messages]
    assert node.fault is None and len(intake.status) == 0
    assert node.position[0] == home[0] + ramp[-1]


_NAMES = ['shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
          'wrist_2_joint', 'wrist_3_joint']
_FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=80, deadline=None)
@given(frame=st.text(max_size=7), sec=st.integers(-2**31, 2**31 - 1),
       nanosec=st.integers(0, 999_999_999), q=st.lists(_FLOATS, min_size=6, max_size=6),
       qd=st.none() | st.lists(_FLOATS, min_size=6, max_size=6),
       extra=st.tuples(st.integers(0, 7), st.integers(0, 7)),
       change=st.sampled_from([None, 'order', 'name', 'points', 'count', 'velocities',
                               'time', 'nanosec', 'truncate']))
def test_the_setpoint_reader_reads_exactly_the_fast_form(frame, sec, nanosec, q, qd, extra,
                                                         change):
    # The stream's form (these names in this order, one point, time_from_start 0, n
    # positions, none or n velocities; any accelerations / effort and frame) is read from
    # the bytes, values as deserialisation gives them (NaN included: the caller checks);
    # every other message gives None (then it is deserialised and handled in full).
    reader = conversions.SetpointCdrReader(_NAMES)
    msg = JointTrajectory(joint_names=list(_NAMES))
    msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame, sec, nanosec
    point = JointTrajectoryPoint(positions=q, velocities=qd or [],
                                 accelerations=[0.5] * extra[0], effort=[0.25] * extra[1])
    msg.points.append(point)
    if change == 'order':
        msg.joint_names = _NAMES[1:] + _NAMES[:1]
    elif change == 'name':
        msg.joint_names[3] = 'wrist_1_joinT'
    elif change == 'points':
        msg.points.append(point)
    elif change == 'count':
        point.positions = q[:5]
    elif change == 'velocities':
        point.velocities = [0.0] * (7 if qd else 5)
    elif change == 'time':
        point.time_from_start = Duration(sec=1)
    elif change == 'nanosec':
        point.time_from_start = Duration(nanosec=1)
    data = serialize_message(msg)
    if change == 'truncate':
        data = data[:190]     # inside the positions (the message ends past 230 bytes)
    got = reader.read(data)
    if change is not None:
        assert got is None
        return
    back = deserialize_message(data, JointTrajectory)
    stamp, positions, velocities = got
    assert stamp == conversions.time_to_seconds(back.header.stamp)
    np.testing.assert_array_equal(positions, np.asarray(back.points[0].positions))
    if qd is None:
        assert velocities is None
    else:
        np.testing.assert_array_equal(velocities, np.asarray(back.points[0].velocities))
