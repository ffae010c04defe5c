"""The one test rig for trajectory_server + arm_sim: requests, recorders, waits, checks.

:func:`process_rig` starts both nodes as processes (:func:`cp_ptp_planner.testing.running_nodes`,
the way a user runs them) and drives them through one
:class:`~cp_ptp_planner.client.MotionClient`; the test process only sends and records, so a
loaded test process no longer starves the nodes' timers. :func:`inprocess_rig` runs the same
nodes in this process (:class:`ros_helpers.RosHarness`) for the few tests that need the node
object itself (monkeypatching the planner, handing messages to callbacks directly); it
exposes ``rig.server``, ``rig.arm`` and ``rig.ros`` besides the common API.

Every request helper returns a :class:`Status` (``level``, ``message`` and the values, which
it also reads like a dict); :meth:`Rig.wait_event` takes ``(request_id, event)`` and fails
the test with the statuses seen when the event does not come.
"""

from collections.abc import Mapping
import contextlib
import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped
from nav_msgs.msg import Path
import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import Recorder, RosHarness, stamp_ns, wait_for
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cp_ptp_planner.client import MotionClient
from cp_ptp_planner.core.planner import load_robot, Planner
from cp_ptp_planner.core.settings import PlannerSettings
from cp_ptp_planner.ros import conversions
from cp_ptp_planner.testing import NodeFailed, running_nodes

NS = '/trajectory_server'
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
#: Events that end a request.
END_EVENTS = ('finished', 'stopped', 'dropped', 'rejected')


class Status(Mapping):
    """One ``~/status`` message: ``level``, ``message`` and its values (read as a dict).

    :param msg: ``diagnostic_msgs/DiagnosticStatus``.
    """

    def __init__(self, msg):
        self.msg = msg
        self.level = msg.level
        self.message = msg.message
        self.values = conversions.status_values(msg)

    def __getitem__(self, key):
        return self.values[key]

    def __iter__(self):
        return iter(self.values)

    def __len__(self):
        return len(self.values)

    def __repr__(self):
        return f'Status({self.values.get("event")!r}, {self.message!r})'


def values_of(status):
    """Status values of a :class:`Status` or a ``DiagnosticStatus`` message."""
    if isinstance(status, Status):
        return status.values
    return conversions.status_values(status)


class _StreamRecorder(Recorder):
    """A :class:`Recorder` of the setpoints that tells the rig when it is cleared."""

    def __init__(self, rig, *args):
        self._rig = rig
        super().__init__(*args)

    def clear(self):
        """Forget the setpoints so far; the motions ended so far are delivered."""
        self._rig._forget_ends()
        super().clear()


class Latest:
    """Keeps only the newest message of a topic, and a count (for high-rate topics)."""

    def __init__(self, node, msg_type, topic):
        self.last = None
        self.count = 0
        self.subscription = node.create_subscription(msg_type, topic, self._callback, 10)

    def _callback(self, msg):
        self.last = msg
        self.count += 1


class Rig:
    """Common API of both rigs (see the module docstring).

    :param client: the :class:`MotionClient` (its node owns the recorders).
    :param server_params: the server's parameters (``robot`` included).
    :param record_stream: keep every setpoint in :attr:`setpoints` (off for long runs).
    :param arm: an arm publishes ``joint_states`` (wait for them).
    """

    def __init__(self, client, server_params, record_stream=True, arm=True):
        self.client = client
        self.node = client.node
        self.server_params = dict(server_params)
        settings = PlannerSettings.from_flat(self.server_params)
        self.robot = load_robot(settings)
        self.names = list(self.robot.joint_names)
        self.period_ns = int(round(1e9 / settings.sampling_rate))
        self.period = self.period_ns * 1e-9
        reliable = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)
        self.status = Recorder(self.node, DiagnosticStatus, f'{NS}/status', reliable)
        self.setpoints = _StreamRecorder(self, self.node, JointTrajectory, 'joint_trajectory',
                                         reliable) if record_stream else None
        self.arm_status = Recorder(self.node, DiagnosticStatus, '/arm_sim/status',
                                   QoSProfile(depth=1000))
        self.states = Latest(self.node, JointState, 'joint_states')
        self._lock = threading.Lock()
        self._open = set()
        self._ends = {}
        self._last_end_stamp = None
        self.node.create_subscription(DiagnosticStatus, f'{NS}/status', self._track, reliable)
        self.pubs = {}
        if arm:
            assert wait_for(lambda: self.states.last is not None, 30.0), 'no joint_states'
        assert wait_for(lambda: self.status.subscription.get_publisher_count() > 0, 30.0)

    # --------------------------------------------------------------- bookkeeping

    def _track(self, msg):
        """Follow every request's life from the statuses (never cleared)."""
        v = conversions.status_values(msg)
        rid, event = v.get('request_id', ''), v.get('event', '')
        with self._lock:
            if event == 'accepted':
                self._open.add(rid)
            elif event in END_EVENTS and rid:
                self._open.discard(rid)
                self._ends[rid] = v
                if event in ('finished', 'stopped') and 'stamp' in v:
                    sec, nanosec = conversions.stamp_from_text(v['stamp'])
                    self._last_end_stamp = sec * 1_000_000_000 + nanosec

    def _forget_ends(self):
        with self._lock:
            self._last_end_stamp = None

    def open_requests(self):
        """How many accepted requests have not ended yet (running or queued)."""
        with self._lock:
            return len(self._open)

    def is_idle(self):
        """Tell whether every accepted request has ended (finished, stopped or dropped)."""
        with self._lock:
            return not self._open

    def wait_idle(self, timeout=60.0):
        """Wait until every accepted request has ended; ``True`` on success."""
        return bool(wait_for(self.is_idle, timeout, interval=0.02))

    def record(self, msg_type, topic, qos=1000):
        """Start recording ``topic`` (depth or ``QoSProfile``); a :class:`Recorder`."""
        if isinstance(qos, int):
            qos = QoSProfile(depth=qos)
        return Recorder(self.node, msg_type, topic, qos)

    @staticmethod
    def wait_for(predicate, timeout, interval=0.01):
        """Poll ``predicate()``; see :func:`ros_helpers.wait_for`."""
        return wait_for(predicate, timeout, interval)

    @property
    def settings(self):
        """Return the server's start ``PlannerSettings`` (live changes not included)."""
        return PlannerSettings.from_flat(self.server_params)

    @property
    def planner(self):
        """A core ``Planner`` with the server's start settings, in this process."""
        if getattr(self, '_planner', None) is None:
            self._planner = Planner(self.robot, self.settings)
        return self._planner

    def alive(self):
        """Tell whether both nodes still run."""
        try:
            self.graph.check_alive()
        except NodeFailed:
            return False
        return True

    def server_rss_kib(self):
        """Resident set size of the server process, KiB."""
        return rss_kib(self.graph.server.process.pid)

    def check_alone(self, settle=2.0):
        """Fail loudly when another process shares the ROS domain (foreign arm states).

        conftest picks ``ROS_DOMAIN_ID = 1 + pid % 100``: two runs at once on one machine
        can meet; their arms and servers would then talk to each other.
        """
        node = self.node
        wait_for(lambda: node.count_publishers('/joint_states') >= 1, 10.0)
        wait_for(lambda: node.count_publishers('/joint_states') > 1, settle)
        names = node.get_node_names()
        publishers = node.count_publishers('/joint_states')
        assert publishers == 1 and names.count('arm_sim') == 1, (
            f'ROS domain {self.client.context.get_domain_id()} is shared with another '
            f'process: {publishers} joint_states publishers, nodes {names}')

    # --------------------------------------------------------------- statuses

    def events(self, rid=None, event=None):
        """:class:`Status` of request ``rid`` (any when ``None``), optionally one event."""
        out = []
        for msg in self.status.messages:
            s = Status(msg)
            if (rid is None or s.get('request_id') == str(rid)) and \
                    (event is None or s.get('event') == event):
                out.append(s)
        return out

    def wait_event(self, rid, event, timeout=30.0):
        """Wait for ``event`` of request ``rid`` (any request when ``None``).

        :returns: the first such :class:`Status`.
        """
        found = wait_for(lambda: self.events(rid, event), timeout, interval=0.02)
        assert found, (f'no {event!r} status for request {rid} within {timeout} s; seen: '
                       + '; '.join(m.message for m in self.status.messages[-20:]))
        return found[0]

    def requests(self, start=0):
        """Accepted/rejected :class:`Status` of the status messages from index ``start``."""
        return [s for s in (Status(m) for m in self.status.messages[start:])
                if s.get('event') in ('accepted', 'rejected')]

    def arm_faults(self):
        """ERROR statuses of ``arm_sim`` (an arm in fault reports one)."""
        return [m.message for m in self.arm_status.messages
                if m.level == DiagnosticStatus.ERROR]

    # --------------------------------------------------------------- requests

    def pub(self, msg_type, topic):
        """Return a (cached) publisher on ``NS/topic``, matched to the server."""
        if topic not in self.pubs:
            p = self.node.create_publisher(msg_type, f'{NS}/{topic}', QoSProfile(
                depth=1000, reliability=ReliabilityPolicy.RELIABLE))
            assert wait_for(lambda: p.get_subscription_count() > 0, 10.0), topic
            self.pubs[topic] = p
        return self.pubs[topic]

    def send(self, msg_type, topic, msg, timeout=60.0):
        """Publish a request on a real topic; its accepted/rejected :class:`Status`.

        The request is stamped uniquely and matched by its ``request_stamp``.
        """
        stamp = self.client.new_stamp()
        msg.header.stamp = stamp
        text = conversions.stamp_text(stamp)
        self.pub(msg_type, topic).publish(msg)

        def answered():
            for s in self.requests():
                if s.get('request_stamp') == text:
                    return s
            return None
        found = wait_for(answered, timeout, interval=0.005)
        assert found is not None, f'no status for the request on {topic}'
        return found

    def ptp(self, *points, times=None, names=None):
        """Send a ``~/ptp`` through ``points``; its :class:`Status`."""
        msg = JointTrajectory(joint_names=list(names or self.names))
        for k, p in enumerate(points):
            point = JointTrajectoryPoint(positions=[float(v) for v in p])
            if times is not None:
                point.time_from_start = conversions.seconds_to_duration(times[k])
            msg.points.append(point)
        return self.send(JointTrajectory, 'ptp', msg)

    def pose_msg(self, pose, frame=''):
        """``PoseStamped`` of a ``pinocchio.SE3``."""
        msg = PoseStamped(pose=conversions.se3_to_pose(pose))
        msg.header.frame_id = frame
        return msg

    def pose_goal(self, topic, pose):
        """Send a pose goal on ``topic`` (``lin``, ``ptp_pose``); its :class:`Status`."""
        return self.send(PoseStamped, topic, self.pose_msg(pose))

    def lin(self, pose, frame=''):
        """Send a ``~/lin`` to ``pose``; its :class:`Status`."""
        return self.send(PoseStamped, 'lin', self.pose_msg(pose, frame))

    def circ(self, via, goal):
        """Send a ``~/circ`` through ``via`` to ``goal``; its :class:`Status`."""
        x, y, z = (float(v) for v in via)
        msg = PoseArray(poses=[Pose(position=Point(x=x, y=y, z=z)),
                               conversions.se3_to_pose(goal)])
        msg.poses[0].orientation.w = 1.0
        return self.send(PoseArray, 'circ', msg)

    def spline(self, poses):
        """Send a ``~/spline`` through ``poses``; its :class:`Status`."""
        return self.send(Path, 'spline', Path(poses=[self.pose_msg(p) for p in poses]))

    def call(self, srv_type, name, request, timeout=30.0):
        """Call a server service through ROS; the response."""
        return self.client.call_service(srv_type, name, request, timeout)

    def stop(self):
        """``~/stop`` through ROS."""
        return self.call(Trigger, 'stop', Trigger.Request())

    def hold(self, data):
        """``~/hold`` through ROS."""
        return self.call(SetBool, 'hold', SetBool.Request(data=bool(data)))

    def set_params(self, **values):
        """Set server parameters (``a__b`` for ``a.b``); the results (refusals included)."""
        return self.client.set_parameters(
            {k.replace('__', '.'): v for k, v in values.items()}, check=False)

    def param(self, name):
        """Return the server's current value of parameter ``name``."""
        return self.client.get_parameters([name])[name]

    def set_mode(self, mode):
        """Set ``on_new_request``."""
        assert self.set_params(on_new_request=mode)[0].successful

    def reset(self):
        """Back to a quiet, idle, not held state with the ``queue`` mode."""
        self.hold(False)
        self.stop()
        assert self.wait_idle()
        self.set_mode('queue')

    def clean(self, home=True, before_home=None, **params):
        """Start a test: resumed, stopped, idle, ``params`` set, at home, fresh recorders.

        :param home: go home (``~/go_home``) when not there.
        :param before_home: optional callable run once idle, before going home.
        :param params: parameters to set (``a__b`` for ``a.b``).
        :returns: the rig.
        """
        self.hold(False)
        self.stop()
        assert self.wait_idle(20.0)
        if params:
            results = self.set_params(**params)
            assert all(r.successful for r in results), [r.reason for r in results]
        if before_home is not None:
            before_home()
        if home and np.max(np.abs(self.q() - self.robot.home)) > 1e-9:
            assert self.call(Trigger, 'go_home', Trigger.Request()).success
            self.wait_at(self.robot.home, tol=1e-9)
        wait_still(self)
        self.status.clear()
        self.setpoints.clear()
        return self

    # --------------------------------------------------------------- state

    def q(self):
        """Latest ``joint_states`` positions (planner order)."""
        return conversions.joint_state_to_positions(self.states.last, self.names)

    def tcp(self, q):
        """Forward kinematics of ``q`` (the server's model)."""
        return self.robot.fk(q)

    def fresh_q(self, age=0.25, timeout=20.0):
        """Joint states as the arm publishes them now (stamped within ``age`` s)."""
        def fresh():
            last = self.states.last
            return last is not None and time.time_ns() - stamp_ns(last) < age * 1e9
        assert wait_for(fresh, timeout), 'joint_states lag behind the arm'
        return self.q().copy()

    def wait_at(self, q_goal, timeout=20.0, tol=1e-6):
        """Wait until ``joint_states`` are within ``tol`` of ``q_goal``."""
        ok = wait_for(lambda: self.states.last is not None
                      and np.max(np.abs(self.q() - q_goal)) <= tol, timeout)
        assert ok, (self.q(), q_goal)

    def last_end_stamp_ns(self):
        """Stamp (ns) of the newest ``finished`` / ``stopped`` status, or ``None``."""
        with self._lock:
            return self._last_end_stamp

    def wait_delivered(self, timeout=20.0):
        """Wait until the setpoint recorder has the last setpoint of the newest ended motion.

        The last setpoint of a motion carries the stamp of its ``finished`` / ``stopped``
        status (both are the same grid time). Motions that ended before the recorder was
        last cleared do not count.
        """
        with self._lock:
            stamp = self._last_end_stamp
        if stamp is None or self.setpoints is None:
            return
        # The status stamp is written to the microsecond.
        assert self.setpoints.wait_for_stamp(stamp - 1000, timeout), \
            'the recorder never got the last setpoint'


def rss_kib(pid='self'):
    """Resident set size of a process, KiB (``/proc/<pid>/status``)."""
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    return 0


def wait_quiet(rig, quiet=0.2, timeout=10.0):
    """Wait until no setpoint arrived for ``quiet`` s and the last one of a motion is in.

    :returns: ``True`` on success.
    """
    def still():
        times = rig.setpoints.receive_times
        return times.size == 0 or time.monotonic() - times[-1] > quiet
    if not wait_for(still, timeout, interval=0.02):
        return False
    stamp = rig.last_end_stamp_ns()
    return stamp is None or bool(rig.setpoints.wait_for_stamp(stamp - 1000, timeout))


def stream_violations(msgs, robot, names, tol=1e-6):
    """Setpoints that carry NaN, leave the limits or jump; empty list when all are fine.

    :param msgs: ``JointTrajectory`` setpoint messages in arrival order.
    :param robot: the server's ``RobotModel``.
    :param names: expected joint names.
    :returns: list of problems in words (at most 10).
    """
    problems = []
    if not msgs:
        return problems
    if any(list(m.joint_names) != list(names) or len(m.points) != 1 for m in msgs):
        problems.append('a setpoint with other joint names or not exactly one point')
    q = np.array([m.points[0].positions for m in msgs], dtype=float)
    qd = np.array([m.points[0].velocities for m in msgs], dtype=float)
    qdd = np.array([m.points[0].accelerations for m in msgs], dtype=float)
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs],
                      dtype=np.int64)
    for what, arr in (('position', q), ('velocity', qd), ('acceleration', qdd)):
        if not np.all(np.isfinite(arr)):
            problems.append(f'non-finite {what} in {int(np.sum(~np.isfinite(arr)))} values')
    bad = np.argwhere((q < robot.lower - 1e-9) | (q > robot.upper + 1e-9))
    if bad.size:
        problems.append(f'position outside the limits at setpoint {bad[0].tolist()}')
    bad = np.argwhere(np.abs(qd) > robot.max_velocity * (1 + tol))
    if bad.size:
        problems.append(f'velocity beyond the limit at setpoint {bad[0].tolist()}: '
                        f'{qd[tuple(bad[0])]}')
    bad = np.argwhere(np.abs(qdd) > robot.max_acceleration * (1 + tol))
    if bad.size:
        problems.append(f'acceleration beyond the limit at setpoint {bad[0].tolist()}: '
                        f'{qdd[tuple(bad[0])]}')
    if q.shape[0] > 1:
        dt = np.diff(stamps) * 1e-9
        if np.any(dt <= 0):
            problems.append('setpoint stamps not strictly increasing')
        else:
            step = np.abs(np.diff(q, axis=0))
            bad = np.argwhere(step > dt[:, None] * robot.max_velocity * (1 + 1e-4) + 1e-9)
            if bad.size:
                problems.append(f'a jump between setpoints {bad[0].tolist()}: '
                                f'{step[tuple(bad[0])]:.4g} rad')
    return problems


class StreamChecker:
    """Checks every setpoint as it arrives, keeping only counts and the rest setpoints.

    For long runs: memory stays flat. ``problems`` lists the first violations (NaN, limits,
    jumps), ``rest`` the ``(q, max |qd|)`` of the slow setpoints (``max |qd| <= slow``,
    the few around each start and end of a motion) in order.

    :param rig: the :class:`Rig` (its robot, joint names and node).
    :param slow: rad/s.
    """

    def __init__(self, rig, slow=0.05):
        self.slow = slow
        self.rig = rig
        self.robot = rig.robot
        self.names = list(rig.names)
        self.count = 0
        self.problems = []
        self.rest = []
        self._previous = None
        #: ``header.stamp`` (ns) of the newest setpoint checked, or ``None``.
        self.last_stamp_ns = None
        self.subscription = rig.node.create_subscription(
            JointTrajectory, 'joint_trajectory', self._on_setpoint,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def _on_setpoint(self, msg):
        self.count += 1
        try:
            point = msg.points[0]
            q = np.array(point.positions, dtype=float)
            qd = np.array(point.velocities, dtype=float)
            qdd = np.array(point.accelerations, dtype=float)
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            self.last_stamp_ns = stamp_ns(msg)
        except (IndexError, ValueError) as err:
            self._problem(f'malformed setpoint: {err}')
            return
        robot = self.robot
        if list(msg.joint_names) != self.names or len(msg.points) != 1:
            self._problem('a setpoint with other joint names or not exactly one point')
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
                and np.all(np.isfinite(qdd))):
            self._problem(f'non-finite setpoint at {stamp:.4f}')
            return
        if np.any(q < robot.lower - 1e-9) or np.any(q > robot.upper + 1e-9):
            self._problem(f'position outside the limits at {stamp:.4f}: {q}')
        if np.any(np.abs(qd) > robot.max_velocity * (1 + 1e-6)):
            self._problem(f'velocity beyond the limit at {stamp:.4f}: {qd}')
        if np.any(np.abs(qdd) > robot.max_acceleration * (1 + 1e-6)):
            self._problem(f'acceleration beyond the limit at {stamp:.4f}: {qdd}')
        if self._previous is not None:
            q0, t0 = self._previous
            dt = stamp - t0
            if dt <= 0:
                self._problem(f'stamps not increasing at {stamp:.4f}')
            elif np.any(np.abs(q - q0) > dt * robot.max_velocity * (1 + 1e-4) + 1e-9):
                self._problem(f'a jump at {stamp:.4f}: {np.abs(q - q0).max():.4g} rad')
        self._previous = (q, stamp)
        if np.max(np.abs(qd)) <= self.slow:
            self.rest.append((q, float(np.max(np.abs(qd)))))

    def wait_caught_up(self, timeout=30.0):
        """Wait until this checker has the last setpoint of the newest ended motion.

        A new motion started meanwhile would push the unread end of the last one out of
        the publisher's history (KEEP_LAST) before it is read.
        """
        stamp = self.rig.last_end_stamp_ns()
        return stamp is None or wait_for(
            lambda: self.last_stamp_ns is not None and self.last_stamp_ns >= stamp - 1000,
            timeout)

    def _problem(self, text):
        if len(self.problems) < 10:
            self.problems.append(text)


def wait_still(rig, quiet=0.3, timeout=10.0):
    """Wait until no setpoint arrived for ``quiet`` seconds (a hold or stop at rest)."""
    state = {'count': -1, 'since': None}

    def still():
        count = len(rig.setpoints)
        now = time.monotonic()
        if count != state['count']:
            state.update(count=count, since=now)
            return False
        return now - state['since'] >= quiet
    assert wait_for(still, timeout, interval=0.02)
    rig.wait_delivered()


def at_rest(rig, seconds=0.3):
    """Wait for the stream to go quiet, then joint states stay put for ``seconds``."""
    wait_still(rig)
    time.sleep(0.05)   # the arm applies the last setpoint
    q1 = rig.fresh_q()
    time.sleep(seconds)
    np.testing.assert_allclose(rig.fresh_q(), q1, atol=1e-12)
    return q1


def check_stream(rig, goal):
    """Check the setpoints since the last clear: grid stamps, continuity, limits, exact end.

    :returns: the number of skipped periods seen.
    """
    rig.wait_delivered()
    msgs = rig.setpoints.messages
    assert len(msgs) >= 3
    period_ns = rig.period_ns
    stamps = np.array([stamp_ns(m) for m in msgs], dtype=np.int64)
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


@contextlib.contextmanager
def process_rig(server_params=None, robot='ur5', arm_params=None, record_stream=True,
                arm=True):
    """Both nodes as processes and a :class:`Rig` driving them (a context manager).

    ``rig.graph`` is the :class:`~cp_ptp_planner.testing.NodeGraph` (the processes and
    their output); ``arm=False`` starts the server alone.
    """
    params = {'robot': robot, **(server_params or {})}
    with running_nodes(robot=robot, parameters=params, arm=arm,
                       arm_parameters=arm_params) as graph:
        with MotionClient(timeout=30.0) as client:
            rig = Rig(client, params, record_stream, arm)
            rig.graph = graph
            yield rig
            graph.check_alive()


class InProcessRig(Rig):
    """Both nodes in this process (:class:`RosHarness`), for tests that need the nodes.

    The server streams from a thread of its own (``stream_process: false``) unless
    ``server_params`` say otherwise: here one GIL serves the test, the arm and the server,
    and the streaming process (the default) is covered by the :func:`process_rig` tests,
    where every node has a process of its own as in use.

    :ivar ros: the harness; :ivar server: the ``TrajectoryServer``; :ivar arm: the ``ArmSim``.
    """

    def __init__(self, ros, server_params, record_stream=True, arm_params=None):
        from cp_ptp_planner.ros.arm_sim import ArmSim
        from cp_ptp_planner.ros.trajectory_server import TrajectoryServer
        server_params = {'stream_process': False, **server_params}
        self.ros = ros
        self.server = ros.make_node(TrajectoryServer, 'trajectory_server', server_params)
        self.arm = ros.make_node(ArmSim, 'arm_sim',
                                 {'robot': server_params['robot'], **(arm_params or {})})
        assert ros.wait_for(lambda: self.server.motion_executor is not None, 30.0)
        assert ros.wait_for(lambda: self.server.setpoint_pub.get_subscription_count() > 0,
                            30.0)
        client = MotionClient(node_name='rig_client', timeout=30.0)
        try:
            super().__init__(client, server_params, record_stream)
        except BaseException:
            client.close()
            raise

    def alive(self):
        """Tell whether the harness's executor thread still spins."""
        return self.ros._thread.is_alive()

    def server_rss_kib(self):
        """Resident set size of this process (the server runs in it), KiB."""
        return rss_kib()

    @property
    def settings(self):
        """The server's current settings."""
        return self.server.settings

    def arm_faults(self):
        """ERROR statuses of ``arm_sim`` plus its current fault."""
        faults = super().arm_faults()
        if self.arm.fault is not None:
            faults.append(self.arm.fault)
        return faults


@contextlib.contextmanager
def inprocess_rig(server_params=None, robot='ur5', arm_params=None, record_stream=True):
    """Both nodes in this process and an :class:`InProcessRig` (a context manager)."""
    params = {'robot': robot, **(server_params or {})}
    with RosHarness() as ros:
        rig = InProcessRig(ros, params, record_stream, arm_params)
        try:
            yield rig
        finally:
            rig.client.close()
