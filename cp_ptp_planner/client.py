"""Drive a running ``trajectory_server`` from a Python script, one call per motion.

A script reads like the robot program it is::

    from cp_ptp_planner.client import MotionClient, MotionRejected, MotionStopped

    with MotionClient() as robot:                   # its own rclpy context and spin thread
        robot.ptp([0.5, -1.2, 1.2, -1.57, -1.57, 0.0]).wait(timeout=30)
        robot.lin(pose).wait()                      # pinocchio.SE3, Pose or PoseStamped
        robot.circ(via, goal).wait()
        motion = robot.lin(far_pose)
        robot.stop()
        motion.wait()                               # raises MotionStopped

Each request goes out on the server's topic with a ``header.stamp`` unique to this client;
the server echoes that stamp in every status of the request (values key
``request_stamp``), so the client matches statuses to requests exactly, also with several
clients on one server. :meth:`MotionHandle.accepted` waits for the server's answer,
:meth:`MotionHandle.wait` for the end of the motion. The client needs no launch file and
no ROS installation beyond rclpy; it never touches ``rclpy.init()``'s global context, so a
script or test may also run nodes of its own.
"""

import collections
from dataclasses import dataclass, field
import os
import random
import re
import threading
import time
import traceback

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Pose, PoseArray, PoseStamped
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
import numpy as np
import pinocchio as pin
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cp_ptp_planner.ros import conversions
from cp_ptp_planner.ros.node_main import shutdown_context, SpinThread

#: Events after which a request is answered (planned and accepted, or refused).
ANSWER_EVENTS = ('accepted', 'rejected', 'planned')
#: Events after which a request is over.
END_EVENTS = ('finished', 'stopped', 'dropped', 'rejected', 'planned')
#: Requests of other clients (statuses whose stamp is not one of ours) remembered by id, so
#: that a status arriving before its request's first one can still be matched.
UNCLAIMED_KEEP = 1000


class MotionRejected(RuntimeError):
    """The server refused a request; ``str()`` is the server's reason.

    :ivar request_id: the server's id of the request.
    :ivar values: the ``rejected`` status values.
    """

    def __init__(self, reason, request_id='', values=None):
        super().__init__(reason)
        self.request_id = request_id
        self.values = dict(values or {})


class MotionStopped(RuntimeError):
    """A motion ended before its goal (``~/stop``, a replacement, dropped from the queue).

    :ivar request_id: the server's id of the request.
    :ivar event: ``'stopped'`` or ``'dropped'``.
    :ivar values: the status values (``progress``: the fraction of the motion done;
        ``position``: where it stopped).
    """

    def __init__(self, message, request_id='', event='stopped', values=None):
        super().__init__(message)
        self.request_id = request_id
        self.event = event
        self.values = dict(values or {})

    @property
    def position(self):
        """Joint positions where the motion stopped (``(n,)``), or ``None`` if dropped."""
        return _vector(self.values.get('position'))


class ParameterRefused(ValueError):
    """The server refused a parameter change; the message has the server's reasons."""


@dataclass(frozen=True)
class MotionResult:
    """How a request ended.

    :ivar request_id: the server's id of the request.
    :ivar status: the last event: ``'finished'`` (or ``'planned'`` for a plan-only call).
    :ivar duration: the planned duration (s) from the ``accepted`` status.
    :ivar values: the ``accepted`` status values updated with the final one's.
    :ivar message: the final status message in words.
    """

    request_id: str
    status: str
    duration: float
    values: dict = field(default_factory=dict)
    message: str = ''

    @property
    def position(self):
        """Joint positions at the end of the motion (``(n,)``), or ``None`` (plan only)."""
        return _vector(self.values.get('position'))


def _vector(text):
    """Read a ``'[a, b, ...]'`` status value as an array (``None`` when absent)."""
    if not text:
        return None
    return np.array([float(v) for v in str(text).strip('[]').split(',') if v.strip()])


def _stamp_ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _float(text, default=float('nan')):
    try:
        return float(text)
    except (TypeError, ValueError):
        return default


class MotionHandle:
    """One request sent to the server: wait for its answer or its end.

    Made by the :class:`MotionClient` calls; all its methods are thread-safe.
    """

    def __init__(self, client, kind, request_stamp):
        self._client = client
        self.kind = kind
        #: The ``header.stamp`` this request went out with, as ``'<sec>.<nanosec>'``.
        self.request_stamp = request_stamp
        self._request_id = None
        self._events = []

    @property
    def request_id(self):
        """The server's id of the request (``None`` until the server answered)."""
        return self._request_id

    @property
    def events(self):
        """``[(event, values, message), ...]`` received for this request so far."""
        with self._client._changed:
            return list(self._events)

    def _add(self, event, values, message):
        self._events.append((event, values, message))

    def _find(self, events):
        for event, values, message in self._events:
            if event in events:
                return event, values, message
        return None

    def _wait(self, events, timeout, what):
        changed = self._client._changed
        deadline = time.monotonic() + timeout
        with changed:
            while True:
                found = self._find(events)
                if found is not None:
                    return found
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    seen = [e for e, _, _ in self._events] or 'none'
                    raise TimeoutError(
                        f'{self.kind} request (stamp {self.request_stamp}, id '
                        f'{self._request_id or "not yet known"}): no {what} from '
                        f'{self._client.server_name} within {timeout:g} s (statuses seen: '
                        f'{seen}); is the server running, in this ROS_DOMAIN_ID?')
                changed.wait(min(remaining, 0.1))

    def _raise_rejected(self, values, message):
        raise MotionRejected(values.get('reason', message), self._request_id or '', values)

    def accepted(self, timeout=30.0):
        """Wait for the server's answer to this request.

        :param timeout: seconds.
        :returns: the ``accepted`` (or ``planned``) status values, a ``{key: str}`` dict.
        :raises MotionRejected: the server refused it (``str()`` is the reason).
        :raises TimeoutError: no answer within ``timeout``.
        """
        event, values, message = self._wait(ANSWER_EVENTS, timeout,
                                            'accepted/rejected status')
        if event == 'rejected':
            self._raise_rejected(values, message)
        return values

    def done(self):
        """Tell whether the request is over (finished, stopped, dropped or rejected)."""
        with self._client._changed:
            return self._find(END_EVENTS) is not None

    def wait(self, timeout=60.0):
        """Wait until the motion has ended.

        :param timeout: seconds, from now.
        :returns: a :class:`MotionResult` with ``status`` ``'finished'``.
        :raises MotionRejected: the server refused the request.
        :raises MotionStopped: it was stopped, replaced or dropped before its goal.
        :raises TimeoutError: it did not end within ``timeout``.
        """
        event, values, message = self._wait(END_EVENTS, timeout, 'finished/stopped status')
        if event == 'rejected':
            self._raise_rejected(values, message)
        with self._client._changed:
            answer = self._find(ANSWER_EVENTS)
        accepted = dict(answer[1]) if answer else {}
        if event in ('stopped', 'dropped'):
            raise MotionStopped(message, self._request_id or '', event, {**accepted, **values})
        merged = {**accepted, **values}
        return MotionResult(self._request_id or '', event,
                            _float(accepted.get('duration', values.get('duration'))),
                            merged, message)


class MotionClient:
    """A client of one ``trajectory_server``, in an rclpy context of its own.

    :param namespace: the nodes' namespace (``''``: the root, as ``ros2 run`` starts them).
    :param server: the server's node name.
    :param node_name: this client's node name.
    :param domain_id: ROS domain (``None``: ``ROS_DOMAIN_ID`` of the environment).
    :param timeout: seconds to wait for the server at start and for topics to connect.
    :param keep_statuses: how many of the newest ``~/status`` messages :attr:`statuses`
        keeps (each :class:`MotionHandle` keeps its own request's statuses regardless).
    :raises TimeoutError: no server publishes its status within ``timeout``.
    """

    def __init__(self, namespace='', *, server='trajectory_server', node_name='motion_client',
                 domain_id=None, timeout=30.0, keep_statuses=10000):
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        namespace = '/' + namespace.strip('/') if namespace.strip('/') else ''
        self.namespace = namespace
        self.server_name = f'{namespace}/{server}'
        self.timeout = float(timeout)
        if domain_id is None:
            domain_id = int(os.environ.get('ROS_DOMAIN_ID', '0'))
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self._changed = threading.Condition()
        self._statuses = collections.deque(maxlen=int(keep_statuses))
        self._status_count = 0
        # Requests still running, by stamp and by the server's id; a request is forgotten
        # here at its end (its handle keeps its statuses), so a client that runs for days
        # holds only what is in flight, the newest statuses and UNCLAIMED_KEEP others.
        self._by_stamp = {}
        self._by_id = {}
        self._unclaimed = collections.OrderedDict()
        self._joint_state = None
        self._tcp_pose = None
        self._tcp_sub = None
        self._publishers = {}
        self._services = {}
        self._last_stamp_ns = 0
        #: Nanoseconds 0..999 of every stamp: this client's own, so two clients never
        #: send the same stamp even in the same microsecond.
        self._token = random.SystemRandom().randrange(1000)
        self._joint_names = None
        try:
            self.node = Node(node_name, namespace=namespace or '/', context=self.context,
                             use_global_arguments=False, start_parameter_services=False,
                             enable_rosout=False)
            reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
            self._status_sub = self.node.create_subscription(
                DiagnosticStatus, f'{self.server_name}/status', self._on_status, reliable)
            self.node.create_subscription(JointState, f'{namespace}/joint_states',
                                          self._on_joint_states, 10)
            self._executor = SingleThreadedExecutor(context=self.context)
            self._executor.add_node(self.node)
            # An error in a callback, or an entity destroyed from another thread while the
            # executor waits on it, is logged and spinning goes on: without the thread no
            # response or status would arrive and every later call would time out.
            self._spin = SpinThread(self._executor, self.context, name='motion-client',
                                    on_error=self._spin_failed).start()
            self._wait_for(lambda: self.node.count_publishers(f'{self.server_name}/status') > 0,
                           timeout, f'{self.server_name} (no node publishes '
                           f'{self.server_name}/status); is trajectory_server running in '
                           f'ROS_DOMAIN_ID {domain_id}?')
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ life cycle

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _spin_failed(self):
        """Log what ended a spin of the client's executor (inside ``except``); it goes on."""
        self.node.get_logger().error(
            'motion client: a callback or wait of its executor raised; it goes on spinning\n'
            + traceback.format_exc())

    def close(self):
        """Stop spinning, destroy the node and shut the client's context down."""
        spin = getattr(self, '_spin', None)
        if spin is not None:
            spin.stop(timeout=5.0)
            self._spin = None
        node = getattr(self, 'node', None)
        if node is not None:
            node.destroy_node()
            self.node = None
        # A Ctrl-C in a script that also called rclpy.init() shuts this context down from
        # rclpy's signal thread, maybe while this does the same (see shutdown_context).
        shutdown_context(self.context)

    # ------------------------------------------------------------------ callbacks

    def _on_status(self, msg):
        values = conversions.status_values(msg)
        event = values.get('event', '')
        rid = values.get('request_id', '')
        stamp = values.get('request_stamp', '')
        with self._changed:
            self._statuses.append(msg)
            self._status_count += 1
            handle = self._by_id.get(rid) if rid else None
            if handle is None and stamp in self._by_stamp:
                handle = self._by_stamp[stamp]
                if rid:
                    self._claim(handle, rid)
            if handle is not None:
                handle._add(event, values, msg.message)
                if event in END_EVENTS:
                    self._forget(handle)
            elif rid:
                self._unclaimed.setdefault(rid, []).append((event, values, msg.message))
                self._unclaimed.move_to_end(rid)
                while len(self._unclaimed) > UNCLAIMED_KEEP:
                    self._unclaimed.popitem(last=False)
            self._changed.notify_all()

    def _claim(self, handle, rid):
        """Tie ``handle`` to the server's request id (lock held); replay earlier statuses."""
        handle._request_id = rid
        self._by_id[rid] = handle
        for event in self._unclaimed.pop(rid, ()):
            handle._add(*event)

    def _forget(self, handle):
        """Drop an ended request from the lookup tables (lock held); its handle keeps all."""
        self._by_stamp.pop(handle.request_stamp, None)
        if handle.request_id is not None:
            self._by_id.pop(handle.request_id, None)

    def _on_joint_states(self, msg):
        with self._changed:
            self._joint_state = msg
            self._changed.notify_all()

    def _on_tcp_pose(self, msg):
        with self._changed:
            self._tcp_pose = msg
            self._changed.notify_all()

    # ------------------------------------------------------------------ helpers

    def _wait_for(self, predicate, timeout, what):
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                value = predicate()
                if value:
                    return value
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f'waited {timeout:g} s for {what}')
                self._changed.wait(min(remaining, 0.05))

    def new_stamp(self):
        """Make a ``builtin_interfaces/Time`` that no other request of this client carries.

        For scripts that publish requests themselves and match ``request_stamp``.
        """
        with self._changed:
            now_us = time.time_ns() // 1000
            micros = max(now_us, self._last_stamp_ns // 1000 + 1)
            self._last_stamp_ns = micros * 1000 + self._token
            ns = self._last_stamp_ns
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def _publisher(self, msg_type, topic):
        name = f'{self.server_name}/{topic}'
        pub = self._publishers.get(name)
        if pub is None:
            pub = self.node.create_publisher(
                msg_type, name, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
            self._publishers[name] = pub
        self._wait_for(lambda: pub.get_subscription_count() > 0, self.timeout,
                       f'{self.server_name} to subscribe to {name}')
        return pub

    def _send(self, kind, msg_type, topic, msg):
        stamp = self.new_stamp()
        msg.header.stamp = stamp
        handle = MotionHandle(self, kind, conversions.stamp_text(stamp))
        pub = self._publisher(msg_type, topic)
        with self._changed:
            self._by_stamp[handle.request_stamp] = handle
        pub.publish(msg)
        return handle

    def call_service(self, srv_type, service, request, timeout=None):
        """Call a service of the server (``service`` relative to it) or any (absolute name).

        :param srv_type: the service type, e.g. ``std_srvs.srv.Trigger``.
        :param service: ``'stop'`` (the server's ``~/stop``) or ``'/arm_sim/reset'``.
        :param request: the request message.
        :param timeout: seconds for the service to appear and to answer.
        :returns: the response.
        :raises TimeoutError: no such service, or no answer.
        """
        timeout = self.timeout if timeout is None else timeout
        name = service if service.startswith('/') else f'{self.server_name}/{service}'
        client = self._services.get(name)
        if client is None:
            client = self._services[name] = self.node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f'service {name} did not appear within {timeout:g} s; is '
                               'trajectory_server running?')
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            raise TimeoutError(f'service {name} did not answer within {timeout:g} s')
        return future.result()

    def _pose_stamped(self, pose, what):
        if isinstance(pose, PoseStamped):
            out = PoseStamped()
            out.header.frame_id = pose.header.frame_id
            out.pose = pose.pose
            return out
        if isinstance(pose, Pose):
            return PoseStamped(pose=pose)
        if isinstance(pose, pin.SE3):
            return PoseStamped(pose=conversions.se3_to_pose(pose))
        raise TypeError(f'{what}: expected a pinocchio.SE3, geometry_msgs Pose or PoseStamped, '
                        f'got {type(pose).__name__}')

    # ------------------------------------------------------------------ state

    @property
    def statuses(self):
        """The newest ``~/status`` messages (up to ``keep_statuses``), oldest first."""
        with self._changed:
            return list(self._statuses)

    @property
    def status_count(self):
        """How many ``~/status`` messages arrived since the client started.

        A mark for :meth:`statuses_since`: ``mark = client.status_count``, act, then
        ``client.statuses_since(mark)``.
        """
        with self._changed:
            return self._status_count

    def statuses_since(self, count):
        """Return the statuses after the ``count``-th one (those still kept), oldest first."""
        with self._changed:
            return self._statuses_after(count)

    def _statuses_after(self, count):
        kept = len(self._statuses)
        first = self._status_count - kept             # number of the oldest kept, minus 1
        return list(self._statuses)[max(0, count - first):]

    @property
    def joint_names(self):
        """The planned joints, in the server's order.

        From the server's ``joint_names`` parameter, or (when that is empty: the model's
        joints) from ``joint_states``.
        """
        if self._joint_names is None:
            names = self.get_parameters(['joint_names']).get('joint_names') or []
            if not names:
                names = list(self.joint_state().name)
            self._joint_names = list(names)
        return list(self._joint_names)

    @property
    def base_frame(self):
        """The server's base frame (the ``frame_id`` of its ``~/tcp_pose``)."""
        self.tcp_pose()
        with self._changed:
            return self._tcp_pose.header.frame_id

    def joint_state(self, timeout=None):
        """Return the newest ``joint_states`` message (waits for the first one)."""
        timeout = self.timeout if timeout is None else timeout
        return self._wait_for(lambda: self._joint_state, timeout,
                              f'joint_states on {self.namespace}/joint_states')

    def joint_positions(self, timeout=None):
        """Return the newest joint positions, ``(n,)`` in :attr:`joint_names` order."""
        msg = self.joint_state(timeout)
        names = self._joint_names or list(msg.name)
        return conversions.joint_state_to_positions(msg, names)

    def wait_at(self, q, tolerance=1e-6, timeout=None):
        """Wait until ``joint_states`` are within ``tolerance`` (rad) of ``q``.

        A motion's ``finished`` status comes with its last setpoint; the arm's
        ``joint_states`` follow a moment later.

        :returns: the joint positions, ``(n,)``.
        :raises TimeoutError: the arm did not get there within ``timeout`` s.
        """
        q = np.asarray(q, dtype=float)
        timeout = self.timeout if timeout is None else timeout
        names = self.joint_names

        found = []

        def there():
            msg = self._joint_state
            if msg is not None:
                now = conversions.joint_state_to_positions(msg, names)
                if np.max(np.abs(now - q)) <= tolerance:
                    found.append(now)
            return bool(found)
        try:
            self._wait_for(there, timeout, f'the arm to reach {np.round(q, 6).tolist()}')
        except TimeoutError as err:
            where = np.round(self.joint_positions(), 6).tolist()
            raise TimeoutError(f'{err}; it is at {where}') from None
        return found[0]

    def tcp_pose(self, timeout=None):
        """Return the TCP pose of the newest ``joint_states`` (the server's ``~/tcp_pose``).

        The server computes it for each ``joint_states`` message (stamped alike); this
        waits for the one of the newest ``joint_states`` this client has seen, or a later.

        :returns: ``pinocchio.SE3`` in the base frame.
        """
        timeout = self.timeout if timeout is None else timeout
        with self._changed:
            if self._tcp_sub is None:
                self._tcp_sub = self.node.create_subscription(
                    PoseStamped, f'{self.server_name}/tcp_pose', self._on_tcp_pose, 10)
            state = self._joint_state
        since = _stamp_ns(state.header.stamp) if state is not None else 0

        def fresh():
            msg = self._tcp_pose
            return msg if msg is not None and _stamp_ns(msg.header.stamp) >= since else None
        msg = self._wait_for(fresh, timeout, f'{self.server_name}/tcp_pose')
        return conversions.pose_to_se3(msg.pose)

    # ------------------------------------------------------------------ motions

    def ptp(self, *points, times=None, names=None):
        """PTP through each point in turn (``~/ptp``), stopping at each.

        :param points: one or more joint vectors (a ``(k, n)`` array counts as ``k`` points).
        :param times: optional arrival time (s from the start) of each point.
        :param names: joint names of the vectors (default :attr:`joint_names`).
        :returns: a :class:`MotionHandle`.
        """
        if len(points) == 1:
            rows = np.atleast_2d(np.asarray(points[0], dtype=float))
        else:
            rows = np.array([np.asarray(p, dtype=float) for p in points])
        msg = JointTrajectory(joint_names=list(names or self.joint_names))
        for k, row in enumerate(rows):
            point = JointTrajectoryPoint(positions=[float(v) for v in row])
            if times is not None:
                point.time_from_start = conversions.seconds_to_duration(times[k])
            msg.points.append(point)
        return self._send('ptp', JointTrajectory, 'ptp', msg)

    def ptp_pose(self, pose):
        """PTP to the IK solution nearest the current configuration (``~/ptp_pose``)."""
        return self._send('ptp_pose', PoseStamped, 'ptp_pose',
                          self._pose_stamped(pose, 'ptp_pose goal'))

    def lin(self, pose):
        """Linear motion to ``pose`` (``~/lin``).

        :param pose: ``pinocchio.SE3`` in the base frame, or a geometry_msgs Pose /
            PoseStamped (its ``frame_id`` kept, its stamp replaced by the client's).
        :returns: a :class:`MotionHandle`.
        """
        return self._send('lin', PoseStamped, 'lin', self._pose_stamped(pose, 'lin goal'))

    def circ(self, via, goal):
        """Circular motion through ``via`` (a point, ``(3,)``) to ``goal`` (``~/circ``)."""
        via_pose = Pose()
        via = np.asarray(via.translation if isinstance(via, pin.SE3) else via, dtype=float)
        via_pose.position.x, via_pose.position.y, via_pose.position.z = (float(v) for v in via)
        via_pose.orientation.w = 1.0
        msg = PoseArray(poses=[via_pose, self._pose_stamped(goal, 'circ goal').pose])
        return self._send('circ', PoseArray, 'circ', msg)

    def spline(self, poses):
        """Spline through ``poses`` (``~/spline``; kind from parameter ``spline.kind``)."""
        msg = Path(poses=[self._pose_stamped(p, f'spline pose {k}')
                          for k, p in enumerate(poses)])
        return self._send('spline', Path, 'spline', msg)

    def lin_path(self, poses):
        """LIN through ``poses`` in turn (``~/lin_path``; blended by ``blend_radius``)."""
        msg = Path(poses=[self._pose_stamped(p, f'lin_path pose {k}')
                          for k, p in enumerate(poses)])
        return self._send('lin_path', Path, 'lin_path', msg)

    def home(self):
        """PTP to ``home_position`` (``~/go_home``); returns a :class:`MotionHandle`."""
        handle = MotionHandle(self, 'home', '')
        response = self.call_service(Trigger, 'go_home', Trigger.Request())
        found = re.match(r'request (\d+)', response.message)
        if found is None:
            raise RuntimeError(f'unexpected ~/go_home answer: {response.message!r}')
        with self._changed:
            self._claim(handle, found.group(1))
            self._changed.notify_all()
        return handle

    def _get_plan(self, service, kind, goal, start):
        request = GetPlan.Request(goal=self._pose_stamped(goal, f'{service} goal'))
        if start is not None:
            request.start = self._pose_stamped(start, f'{service} start')
            if not request.start.header.frame_id:
                request.start.header.frame_id = self.base_frame
        stamp = self.new_stamp()
        request.goal.header.stamp = stamp
        handle = MotionHandle(self, kind, conversions.stamp_text(stamp))
        with self._changed:
            self._by_stamp[handle.request_stamp] = handle
        return handle, self.call_service(GetPlan, service, request)

    def move_lin(self, goal, start=None):
        """Plan and execute a LIN through the ``~/move_lin`` service.

        :param goal: goal pose.
        :param start: start pose (``None``: where the motion would start anyway).
        :returns: ``(handle, path)``: a :class:`MotionHandle` and the planned TCP path
            (``nav_msgs/Path``, empty when refused: the handle then raises
            :class:`MotionRejected`).
        """
        handle, response = self._get_plan('move_lin', 'lin', goal, start)
        return handle, response.plan

    def move_ptp_pose(self, goal, start=None):
        """Plan and execute a PTP to a pose through ``~/move_ptp_pose``; see :meth:`move_lin`."""
        handle, response = self._get_plan('move_ptp_pose', 'ptp_pose', goal, start)
        return handle, response.plan

    def plan_lin(self, goal, start=None):
        """Plan a LIN without moving (``~/plan_lin``).

        :param goal: goal pose.
        :param start: start pose in the base frame (``None``: where the next motion would
            start); it must match that start within a millimetre.
        :returns: ``(path, values)``: the TCP path (``nav_msgs/Path``, empty when infeasible)
            and the ``planned`` status values.
        :raises MotionRejected: the plan is infeasible (``str()`` is the reason).
        """
        handle, response = self._get_plan('plan_lin', 'lin', goal, start)
        return response.plan, handle.accepted(self.timeout)

    def stop(self):
        """Stop along the path and drop the queue (``~/stop``); the server's answer."""
        return self.call_service(Trigger, 'stop', Trigger.Request()).message

    def hold(self, hold=True):
        """Hold (``True``) or resume (``False``) along the path (``~/hold``)."""
        return self.call_service(SetBool, 'hold', SetBool.Request(data=bool(hold))).message

    def resume(self):
        """Resume after :meth:`hold`."""
        return self.hold(False)

    def set_speed_override(self, value, timeout=None):
        """Play the motion and the queue at ``value`` of their speed (``~/speed_override``).

        Waits for the server's answer (the next ``speed_override`` or
        ``speed_override_refused`` status; the topic carries no id, so two clients changing
        the override at the same moment may read each other's answer).

        :param value: a fraction in [0, 1]; 0 stands still on the path.
        :returns: the override now in force.
        :raises ValueError: the server refused the value (the reason in words).
        """
        timeout = self.timeout if timeout is None else timeout
        with self._changed:
            start = self._status_count
        pub = self._publisher(Float64, 'speed_override')
        pub.publish(Float64(data=float(value)))

        def answer():
            for msg in self._statuses_after(start):
                event = conversions.status_values(msg).get('event')
                if event in ('speed_override', 'speed_override_refused'):
                    return msg
            return None
        msg = self._wait_for(answer, timeout, f'the answer of {self.server_name} to a speed '
                             'override')
        values = conversions.status_values(msg)
        if values.get('event') == 'speed_override_refused':
            raise ValueError(msg.message)
        return float(values['speed_override'])

    # ------------------------------------------------------------------ parameters

    def get_parameters(self, names):
        """Read server parameters; ``{name: value}`` (``None`` for an unset one)."""
        response = self.call_service(GetParameters, 'get_parameters',
                                     GetParameters.Request(names=list(names)))
        return {name: Parameter.from_parameter_msg(ParameterMsg(name=name, value=value)).value
                for name, value in zip(names, response.values)}

    def set_parameters(self, values, check=True):
        """Change server parameters at once, like ``ros2 param set`` does one by one.

        A whole number for a double parameter is sent as a double.

        :param values: ``{name: value}``.
        :param check: raise when the server refuses one.
        :returns: the ``rcl_interfaces/SetParametersResult`` of each, in order.
        :raises ParameterRefused: with ``check``, the server refused one or more (the
            reasons in words); refused changes are not applied.
        """
        names = list(values)
        described = self.call_service(DescribeParameters, 'describe_parameters',
                                      DescribeParameters.Request(names=names)).descriptors
        types = {d.name: d.type for d in described}
        params = []
        for name in names:
            value = values[name]
            if hasattr(value, 'tolist'):
                value = value.tolist()
            if types.get(name) == ParameterType.PARAMETER_DOUBLE and \
                    isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if types.get(name) == ParameterType.PARAMETER_DOUBLE_ARRAY:
                value = [float(v) for v in value]
            params.append(Parameter(name, value=value).to_parameter_msg())
        results = self.call_service(SetParameters, 'set_parameters',
                                    SetParameters.Request(parameters=params)).results
        refused = [f'{name}: {result.reason}' for name, result in zip(names, results)
                   if not result.successful]
        if refused and check:
            raise ParameterRefused('; '.join(refused))
        return list(results)
