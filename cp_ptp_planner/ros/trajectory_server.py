"""Node ``trajectory_server``: plans PTP and CP requests and streams their setpoints.

Thin by design: messages are converted by :mod:`cp_ptp_planner.ros.conversions`, requests
are planned and checked by :class:`cp_ptp_planner.core.planner.Planner`, and the motion
queue with stop / hold / replace is :class:`cp_ptp_planner.core.executor.MotionExecutor`;
the node feeds it clock ticks and publishes what comes out.

Threads and timing:

- The setpoint stream is a plain thread of its own
  (:class:`~cp_ptp_planner.ros.setpoint_stream.StreamThread`): it sleeps to the absolute
  deadline of each grid point ``t0 + k / sampling_rate`` of the node clock, ticks the
  executor and publishes the setpoint, so consecutive stamps are exactly one period apart;
  a late wake-up publishes the sample for its own grid time (never a jump) and the skipped
  periods are counted (``missed_periods`` in the status values). It sleeps on an event
  while nothing moves and is woken by a request. The statuses of its events are published
  by a status thread (:mod:`cp_ptp_planner.ros.status_report`), never from the stream.
- ``joint_states`` arrive on a small node of its own, ``<name>_stream`` (same namespace, no
  parameters), which also owns the ``joint_trajectory`` publisher; both names are resolved
  by the main node (its remaps apply). No executor spins it: the messages wait in the
  subscription's queue (:data:`JOINT_STATES_DEPTH`) and are taken in batches
  (:class:`~cp_ptp_planner.ros.node_main.SubscriptionPoller`) every
  :data:`JOINT_STATES_POLL_PERIOD` and right before a request reads the start state (and
  in ``~/stop`` and ``~/hold``), each one in turn, so the interpreter wakes 25 times a second
  instead of once per message. With a ``~/tcp_pose`` subscriber the thread waits for each
  message instead and publishes its pose at once.
- The request topics (``~/ptp``, ``~/ptp_pose``, ``~/lin``, ``~/circ``, ``~/spline``,
  ``~/lin_path``) live on a small node of their own, ``<name>_requests`` (names resolved by
  the main node), that no executor spins: a thread of its own
  (:class:`~cp_ptp_planner.ros.node_main.SubscriptionDispatcher`) waits on them and plans
  each request itself, without the executor's round trip (2-4 ms under load), at
  ``SCHED_FIFO`` ``request_priority`` (below the stream's) where the process may, so the
  machine's other work does not stretch its planning. The planning services (``~/plan_lin``,
  ``~/move_lin``, ``~/move_ptp_pose``, ``~/go_home``) run in the main node's executor (spin
  it with a ``MultiThreadedExecutor``, as :func:`main` does); one planning lock keeps
  topic requests and these services one at a time. Planning holds no lock of the
  executor, so it never blocks the stream. The executor is guarded by one lock, held only
  to read the start state and to hand a checked plan over.
- ``on_new_request``: ``queue`` plans from ``executor.planned_end()``; ``replace`` plans
  from ``executor.preview_stop(t_begin)`` with ``t_begin = now + replace_margin`` and the
  stream timer applies ``executor.replace`` at ``t_begin`` (when planning took longer than
  the margin, the request is re-planned with a larger margin); ``reject`` refuses requests
  while moving.
- The start of a motion: the end of what is planned; when idle, the last setpoint, unless
  ``joint_states`` that have been still for :data:`RESYNC_SETTLE_TIME` (and arrived that
  long after the last setpoint) differ from it by more than :data:`RESYNC_TOLERANCE` (the
  arm was moved or faulted): then the executor restarts from ``joint_states``. An arm that
  is still converging to its last setpoint (a lag under load) is never resynced to.
  Before the first ``joint_states`` the node rejects requests with a reason
  (``initial_state: wait``, the default) or plans from ``home_position``
  (``initial_state: home``).
- ``~/speed_override`` (std_msgs/Float64, ``[0, 1]``) goes to
  ``executor.set_override`` at the next grid time; it holds across motions and executor
  restarts, and every ``~/status`` carries it (values key ``speed_override``).
"""

import os
import sys
import threading
import time
import traceback

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseArray, PoseStamped
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
import numpy as np
import pinocchio as pin
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Header
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from cp_ptp_planner.core import advance
from cp_ptp_planner.core.blending import SequenceItem
from cp_ptp_planner.core.errors import CollisionError, PlanningError
from cp_ptp_planner.core.executor import (check_override, first_outside_limits, Motion,
                                          MotionExecutor, within_limits)
from cp_ptp_planner.core.planner import load_robot, Planner
from cp_ptp_planner.core.sequence import lin_path_items, plan_lin_path, plan_ptp_points
from cp_ptp_planner.ros import conversions
from cp_ptp_planner.ros.collision_objects import CollisionObjects
from cp_ptp_planner.ros.node_main import (RaisedLog, run_node, SubscriptionDispatcher,
                                          SubscriptionPoller)
from cp_ptp_planner.ros.parameters import declare_parameters, LiveParameters
from cp_ptp_planner.ros.setpoint_ring import MISSED, PUBLISHED
from cp_ptp_planner.ros.setpoint_stream import (
    cpu_latency_refusal, CpuLatencyRequest, MissedPeriods, NO_CPU_LATENCY, producer_batch,
    producer_timing, read_after, realtime_refusal, request_priority_refusal, SetpointGrid,
    start_lead_ns, StreamThread)
from cp_ptp_planner.ros.status_report import event_status, stamp_text_ns, StatusQueue
from cp_ptp_planner.ros.stream_process import StreamProcess, StreamProcessError, WARM_TIME

#: Largest gap (rad) between ``joint_states`` and the last setpoint accepted when idle;
#: beyond it the next motion starts from ``joint_states`` (the arm was moved or faulted).
RESYNC_TOLERANCE = 1e-3
#: ... but only with ``joint_states`` received this long (s) after the last setpoint, so an
#: arm that lags behind its setpoints (or a delayed message) is not mistaken for a move.
RESYNC_SETTLE_TIME = 0.5
#: ``joint_states`` count as still (the arm has come to rest) when consecutive messages
#: differ by at most this (rad); a lagging arm still converging is not resynced to.
RESYNC_STILL_TOLERANCE = 1e-6
#: A given ``start`` of ``~/move_lin`` / ``~/move_ptp_pose`` must match the real start pose
#: within this distance (m) and angle (rad).
START_POSITION_TOLERANCE = 1e-3
START_ORIENTATION_TOLERANCE = 1e-2
#: Replace: attempts with a growing planning margin before giving up.
REPLACE_ATTEMPTS = 4
#: Seconds between two takes of the queued ``joint_states`` while nobody subscribes to
#: ``~/tcp_pose`` (a request takes the newest ones itself before it reads the start state).
JOINT_STATES_POLL_PERIOD = 0.04
#: Depth of the ``joint_states`` subscription's queue: at least two poll periods of
#: messages at 250 Hz, so a late poll loses none of them.
JOINT_STATES_DEPTH = 25
#: Set to ``1`` in the environment: stream from a thread of the server whatever
#: ``stream_process`` says (tests of the fallback, diagnosis).
STREAM_THREAD_ENV = 'CP_PTP_PLANNER_STREAM_THREAD'
#: Least depth of the ``joint_trajectory`` publisher's queue (history).
SETPOINT_QUEUE_DEPTH = 50
#: The ``joint_trajectory`` publisher keeps the setpoints of this long (s), at least
#: :data:`SETPOINT_QUEUE_DEPTH`: a subscriber whose side matches the publisher later than
#: the publisher's side matched it still gets every setpoint (reliable), if late.
SETPOINT_HISTORY = 1.0
#: Longest wait (s) of a motion for the streaming process to match the subscribers this
#: node sees: two of Fast DDS's participant announcement periods (3 s), as a lost first
#: announcement between two processes delays their discovery to the next one.
MATCH_TIMEOUT = 6.0
#: A motion starts this long (s) after the streaming process's publisher last matched a
#: new subscriber at the earliest: the subscriber's side of the match comes later.
MATCH_SETTLE = 0.2
#: A motion from rest is submitted this many times at most for a start a few periods away
#: (each time its first slot was not in the ring before the streaming process could read
#: it), then one horizon ahead.
START_ATTEMPTS = 3
#: A motion from rest whose first slot was written too close to the streaming process's
#: read waits at most this long (s) past that slot's deadline for the process to handle
#: it (published: the start stands; not published: it starts later).
FIRST_SLOT_WAIT = 0.02
#: Advance run: the splice point lies at least this long (s) ahead of the stream, or
#: twice the planning time expected for the blend when that is longer: the last blend's
#: planning time per second of the motion it re-planned (the rest of the running motion
#: from its splice point and the queued request), times that of this one.
ADVANCE_LEAD = 0.3


class _PendingReplace:
    """A checked motion waiting for the stream timer to call ``executor.replace``."""

    def __init__(self, motion, t_begin, on_accept):
        self.motion = motion
        self.t_begin = t_begin
        self.on_accept = on_accept
        self.done = threading.Event()
        self.error = None
        self.tail = None     # advance.RunningTail of the replacement (PTP, LIN and CIRC)


def _joint_state_stamp(msg):
    """``header.stamp`` of a ``joint_states`` message: serialized bytes or a ``JointState``."""
    return conversions.cdr_stamp(msg) if isinstance(msg, bytes) else msg.header.stamp


def _request_stamp(msg):
    """``request_stamp`` of a request: its ``header.stamp`` (a GetPlan's goal's), as text."""
    header = getattr(msg, 'header', None)
    if header is None:
        header = getattr(getattr(msg, 'goal', None), 'header', None)
    return conversions.stamp_text(header.stamp) if header is not None else ''


class _Rejected(Exception):
    """A request refused before planning (busy, no state, bad start); carries the reason."""


#: Depth of the request topics' queues: a burst of requests published at once is
#: answered request by request (each gets its status) instead of being dropped by DDS.
REQUEST_QUEUE_DEPTH = 1000


class TrajectoryServer(Node):
    """The ``trajectory_server`` node (see the module docstring and doc/ros_interface.md).

    :param node_name: node name (default ``trajectory_server``).
    :param kwargs: forwarded to ``rclpy.node.Node`` (``context``, ``parameter_overrides``,
        ``namespace``, ``cli_args``, ...).
    :raises PlanningError: invalid parameters or robot model (:func:`main` logs it).
    """

    def __init__(self, *, node_name='trajectory_server', **kwargs):
        super().__init__(node_name, **kwargs)
        # The stream timer must get the GIL back quickly while another thread plans.
        if sys.getswitchinterval() > 5e-4:
            sys.setswitchinterval(5e-4)
        # A PlanningError here (bad parameter, unknown robot) leaves the constructor with
        # its reason; main() logs it and exits with status 1.
        settings = declare_parameters(self)
        self.robot = load_robot(settings)
        self._fk_robot = load_robot(settings)   # own buffers for ~/tcp_pose
        self.planner = Planner(self.robot, settings)
        self.parameters = LiveParameters(self, settings, validate=self._validate_settings,
                                         on_change=self._on_settings)
        self.joint_names = list(self.robot.joint_names)
        self.base_frame = self.robot.base_frame
        self.period_ns = int(round(1e9 / settings.sampling_rate))
        self.period = self.period_ns * 1e-9

        self._lock = threading.Lock()
        self._executor = None
        self._pending = None
        self._next_id = 1
        self._speed_override = 1.0
        self._joint_state = None
        self._joint_state_reader = conversions.JointStateReader(self.joint_names)
        self._joint_state_time = -1.0
        self._joint_state_moved_time = -1.0
        self._last_setpoint_time = -1.0
        self._last_k = None
        self._last_published_k = None
        self._missed = MissedPeriods()
        self._last_tick_t = 0.0
        self._why = {}
        self._tail = None            # advance.RunningTail of the last motion handed over
        self._advance_rate = 0.0    # planning time of the last blend per second re-planned
        self.published_setpoints = 0
        #: ``header.stamp`` (node clock, ns) of the newest setpoint published, or ``None``.
        self.last_setpoint_stamp_ns = None

        plan_group = MutuallyExclusiveCallbackGroup()
        control_group = MutuallyExclusiveCallbackGroup()
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)

        # The stream node: the names resolved here, so the main node's remaps apply.
        self._stream_node = Node(
            f'{self.get_name()}_stream', namespace=self.get_namespace(),
            context=self.context, use_global_arguments=False,
            start_parameter_services=False, enable_rosout=False,
            cli_args=['--ros-args',
                      '-r', f'joint_trajectory:={self.resolve_topic_name("joint_trajectory")}',
                      '-r', f'joint_states:={self.resolve_topic_name("joint_states")}'])
        self._setpoint_depth = max(SETPOINT_QUEUE_DEPTH,
                                   int(np.ceil(SETPOINT_HISTORY * settings.sampling_rate)))
        self.setpoint_pub = self._stream_node.create_publisher(
            JointTrajectory, 'joint_trajectory', self._setpoint_depth)
        self.planned_trajectory_pub = self.create_publisher(
            JointTrajectory, '~/planned_trajectory', latched)
        self.planned_path_pub = self.create_publisher(Path, '~/planned_path', latched)
        self.markers_pub = self.create_publisher(MarkerArray, '~/markers', 10)
        self.status_pub = self.create_publisher(DiagnosticStatus, '~/status', 100)
        self.tcp_pose_pub = self.create_publisher(PoseStamped, '~/tcp_pose', 10)

        # The request topics: on a node of their own that no executor spins, dispatched by
        # a thread of their own (SubscriptionDispatcher), one request at a time with the
        # planning services (the planning lock). Their names are resolved by this node.
        self._plan_lock = threading.Lock()
        self._request_node = Node(
            f'{self.get_name()}_requests', namespace=self.get_namespace(),
            context=self.context, use_global_arguments=False,
            start_parameter_services=False, enable_rosout=False)
        self._request_subs = []
        for msg_type, topic, callback, kind in (
                (JointTrajectory, '~/ptp', self._on_ptp, 'ptp'),
                (PoseStamped, '~/ptp_pose', self._on_ptp_pose, 'ptp_pose'),
                (PoseStamped, '~/lin', self._on_lin, 'lin'),
                (PoseArray, '~/circ', self._on_circ, 'circ'),
                (Path, '~/spline', self._on_spline, 'spline'),
                (Path, '~/lin_path', self._on_lin_path, 'lin_path')):
            name = self.resolve_topic_name(topic)
            guarded = self._safe(callback, kind, name)
            sub = self._request_node.create_subscription(
                msg_type, name, guarded, REQUEST_QUEUE_DEPTH)
            self._request_subs.append((sub, guarded))
        self.collision_objects = CollisionObjects(self, self.planner, self.base_frame,
                                                  self._status, self.markers_pub, plan_group)
        if not self.planner.prepare_collisions():
            self.get_logger().warning(self.planner.collision_note)
        # Spun by no executor: SubscriptionPoller takes its messages (the callback is
        # what one message does, for whoever hands one over directly). Serialized: a
        # message that repeats the one before but for its stamp is not deserialized.
        self._joint_state_sub = self._stream_node.create_subscription(
            JointState, 'joint_states', self._on_joint_states, JOINT_STATES_DEPTH, raw=True)
        self._tcp_backlog = []      # (stamp, q) taken under the lock, for ~/tcp_pose
        self.create_subscription(
            Float64, '~/speed_override',
            self._safe(self._on_speed_override, 'speed_override',
                       self.resolve_topic_name('~/speed_override')),
            10, callback_group=control_group)
        for srv_type, name, callback, kind, group in (
                (Trigger, '~/stop', self._srv_stop, 'stop', control_group),
                (SetBool, '~/hold', self._srv_hold, 'hold', control_group),
                (GetPlan, '~/plan_lin', self._srv_plan_lin, 'lin', plan_group),
                (GetPlan, '~/move_lin', self._srv_move_lin, 'lin', plan_group),
                (GetPlan, '~/move_ptp_pose', self._srv_move_ptp_pose, 'ptp_pose', plan_group),
                (Trigger, '~/go_home', self._srv_go_home, 'home', plan_group)):
            guarded = self._safe(callback, kind, self.resolve_service_name(name))
            if group is plan_group:
                guarded = self._one_request_at_a_time(guarded)
            self.create_service(srv_type, name, guarded, callback_group=group)

        # The grid of setpoint times: t0 + k * period of the node clock. The stream thread
        # runs only while something moves and sleeps to each grid point's deadline.
        self._clock_handle = self.get_clock().handle
        now_ns = self._clock_ns()
        self._t0_ns = now_ns - self.period_ns // 2
        self.grid = SetpointGrid(self._t0_ns, self.period_ns)
        if settings.initial_state == 'home':
            self._executor = self._new_executor(self.planner.home())
        self._stream_on = False
        self._status_queue = self._stream = self._stream_thread = None
        # Whether the CPU latency request may be made, asked once here (the streaming
        # process runs as this user, with the same rights); whatever streams holds it.
        self._cpu_latency = CpuLatencyRequest(settings.stream_cpu_latency)
        self._cpu_latency.probe()
        self._request_thread = None
        #: The streaming process (``None``: the stream thread publishes itself).
        self.stream_process = None
        self._lead_ns = 0
        self._start_lead_ns = 0
        self._setpoint_topic = self.resolve_topic_name('joint_trajectory')
        self._match_known = None     # ((seen, matched), expected, given up) of the last wait
        self._unmatchable_named = None
        self._collected_k = None
        self._request_codes = {}     # of the requests not yet reported ended
        self._request_ids = {}
        self._next_code = 0
        self._raised = RaisedLog(self.get_logger())     # the threads' errors, 1 s apart
        try:
            self._start_stream_process(settings)
            self._status_queue = StatusQueue(name=f'{self.get_name()}_status',
                                             on_error=self._status_failed)
            # The producer: a horizon ahead, half a period after the streaming process.
            ahead_ns, catch_up_ns = producer_timing(self._lead_ns, self.period_ns)
            self._stream = StreamThread(
                self.grid, self._stream_step, clock_ns=lambda: self._clock_ns() + ahead_ns,
                name=f'{self.get_name()}_setpoints', on_error=self._stream_step_raised,
                catch_up_ns=catch_up_ns, priority=settings.stream_priority,
                batch=producer_batch(self._lead_ns, self.period_ns),
                cpu_latency=self._cpu_latency if self.stream_process is None else None
            ).start()
            self._stream_thread = SubscriptionPoller(
                self._joint_state_sub, self.context, self._poll_joint_states,
                JOINT_STATES_POLL_PERIOD, immediate=self._tcp_pose_wanted,
                name=f'{self.get_name()}_joint_states',
                on_error=self._stream_callback_raised).start()
            self._request_thread = SubscriptionDispatcher(
                self._request_subs, self.context, lock=self._plan_lock,
                name=f'{self.get_name()}_requests', on_error=self._dispatch_raised,
                priority=settings.request_scheduling_priority).start()
            self._warn_realtime_refused()
            self._warn_cpu_latency_refused()
            self.get_logger().info(
                f'ready: {self.robot.name} ({len(self.joint_names)} joints '
                f'{", ".join(self.joint_names)}), base {self.base_frame}, tip '
                f'{self.robot.tip_frame}, {settings.sampling_rate} Hz'
                + (f', streaming process {self.stream_process.pid} '
                   f'({self.stream_process.scheduling}) {self._lead_ns * 1e-6:g} ms ahead, '
                   f'its producer thread ({self._stream_scheduling()})'
                   if self.stream_process is not None
                   else f', streaming from a thread ({self._stream_scheduling()})')
                + self._cpu_latency_words()
                + f', requests planned at {self._request_scheduling()}'
                + f', on_new_request {settings.on_new_request}, '
                + ('waiting for joint_states' if self._executor is None
                   else 'starting at home_position'))
        except BaseException:
            # Ctrl-C while starting: the threads must not outlive the node.
            self._stop_threads()
            raise

    # ----------------------------------------------------------------- state for tests

    @property
    def motion_executor(self):
        """Return the motion executor; ``None`` before the first ``joint_states``.

        A :class:`~cp_ptp_planner.core.executor.MotionExecutor`, replaced by a fresh one
        when the node resyncs to ``joint_states`` while idle. Take :attr:`lock` to use it
        from another thread.
        """
        return self._executor

    @property
    def stream_node(self):
        """The node of the stream thread: ``joint_trajectory`` and ``joint_states``."""
        return self._stream_node

    @property
    def request_node(self):
        """The node of the request topics, taken by the request thread (no executor)."""
        return self._request_node

    @property
    def lock(self):
        """The lock that guards the executor."""
        return self._lock

    @property
    def joint_state(self):
        """Latest ``joint_states`` positions in :attr:`joint_names` order, or ``None``."""
        return self._joint_state

    @property
    def is_idle(self):
        """``True`` when nothing moves, waits in the queue or waits to replace."""
        with self._lock:
            return (self._executor is None or self._executor.is_idle) and \
                self._pending is None

    # ----------------------------------------------------------------- settings

    @property
    def settings(self):
        """The current :class:`~cp_ptp_planner.core.settings.PlannerSettings`."""
        return self.parameters.settings

    def _validate_settings(self, settings):
        settings.check_against_model(self.robot.joint_names, self.robot.lower,
                                     self.robot.upper)

    def _on_settings(self, settings, names):
        self.planner.settings = settings

    # ----------------------------------------------------------------- time

    def _clock_ns(self):
        """Return the node clock in ns (``get_clock().now().nanoseconds``, no Time built)."""
        handle = self._clock_handle
        with handle:
            return handle.get_now().nanoseconds

    def _now(self):
        """Executor seconds (since the grid anchor) of the setpoint being produced now.

        The node clock, plus the horizon when a streaming process publishes the setpoints.
        """
        return (self._clock_ns() + self._lead_ns - self._t0_ns) * 1e-9

    def _grid_after(self, t):
        """First grid time at or after executor time ``t`` (setpoints live on the grid)."""
        k = int(np.ceil(t / self.period - 1e-9))
        return max(k, (self._last_k or 0)) * self.period

    def _request_time(self, from_rest=False):
        """Grid time for a request handled now: not before the executor's time (lock held).

        With a streaming process that is the first grid point not produced yet, one horizon
        ahead of the node clock; a motion from rest (``from_rest``) starts sooner, at the
        first grid time :func:`start_lead_ns` after the node clock that the producer has
        not passed. Every grid point before the returned time that the producer has not
        produced yet is produced first (:meth:`_produce_before`): what the executor does
        at that time never changes a setpoint behind it, and none is skipped.
        """
        ex = self._executor
        if from_rest and self.stream_process is not None:
            now_ns = self._clock_ns() + self._start_lead_ns
            t = (now_ns - self._t0_ns) * 1e-9
            k = int(np.ceil(max(t, ex.time) / self.period - 1e-9))
            if self._last_k is not None:
                k = max(k, self._last_k + 1)
            t = k * self.period
        else:
            t = self._grid_after(max(self._now(), ex.time))
        self._produce_before(t)
        return t

    def _produce_before(self, t, force=False):
        """Produce the grid points before ``t`` the producer has not produced (lock held).

        Streaming process only, while the stream runs: after a wake-up or a GIL stall the
        producer may be behind the node clock plus the horizon; an executor advanced to
        ``t`` by a stop, hold, override or submit would otherwise hand it the state at
        ``t`` for every grid point before (a jump). Grid points already less than a period
        before their deadline are left to the producer, which skips them (counted).
        ``force``: also while the stream sleeps (a motion handed over at rest).
        """
        if self.stream_process is None or not (self._stream_on or force):
            return
        first = self.grid.next_index(self._clock_ns() + self.period_ns)
        if self._last_k is not None:
            first = max(first, self._last_k + 1)
        for k in range(first, self.grid.index_of(t)):
            _, _, events, pending_done = self._produce(k)
            self._after_produce(events, pending_done)

    @staticmethod
    def _stamp_ns(ns):
        """``builtin_interfaces/Time`` of a node-clock time in nanoseconds."""
        msg = conversions.seconds_to_time(0.0)
        msg.sec, msg.nanosec = int(ns // 1_000_000_000), int(ns % 1_000_000_000)
        return msg

    # ----------------------------------------------------------------- state

    def _new_executor(self, q):
        robot = self.robot
        return MotionExecutor(np.asarray(q, dtype=float), robot.max_velocity,
                              robot.max_acceleration, lower=robot.lower, upper=robot.upper,
                              joint_names=self.joint_names, override=self._speed_override,
                              max_jerk=robot.max_jerk)

    def _wake_stream(self):
        """Wake the stream thread if it sleeps (call with the lock held)."""
        if not self._stream_on:
            self._stream_on = True
            if self.stream_process is not None:
                self.stream_process.wake()
            self._stream.wake()

    def _on_joint_states(self, msg):
        """Take one ``joint_states`` message (the subscription's callback).

        No executor spins the stream node; :meth:`_poll_joint_states` takes the queued
        messages in batches. This is the same for one message handed over directly.

        :param msg: its serialized bytes (the raw subscription), or a ``JointState``.
        """
        with self._lock:
            q = self._joint_state_update(msg, self._now())
        if q is not None and self._tcp_pose_wanted():
            self._publish_tcp_pose(_joint_state_stamp(msg), q)

    def _poll_joint_states(self):
        """Take the queued ``joint_states`` and publish their ``~/tcp_pose`` (poll thread)."""
        with self._lock:
            self._take_joint_states()
            backlog, self._tcp_backlog = self._tcp_backlog, []
        for stamp, q in backlog:
            self._publish_tcp_pose(stamp, q)

    def _take_joint_states(self):
        """Take every queued ``joint_states`` message, oldest first (call with the lock held).

        They count as received now (the still test compares consecutive messages, so none
        is skipped). With a ``~/tcp_pose`` subscriber their positions wait in the backlog
        the poll thread publishes, outside the lock.
        """
        messages = self._stream_thread.take_all() if self._stream_thread is not None else ()
        if not messages:
            return
        now = self._now()
        wanted = self._tcp_pose_wanted()
        for msg in messages:
            q = self._joint_state_update(msg, now)
            if q is not None and wanted:
                self._tcp_backlog.append((_joint_state_stamp(msg), q))

    def _joint_state_update(self, msg, now):
        """Record one ``joint_states`` message received at ``now`` (lock held).

        The column order is reused (JointStateReader) and the still test runs on six
        floats, not numpy calls (the same comparison). Serialized bytes that repeat the
        message before but for its stamp (a still arm) are that message again: still, and
        nothing is deserialized (``JointStateReader.positions_cdr``).

        :param msg: serialized bytes, or a ``JointState``.
        :returns: its positions in :attr:`joint_names` order, or ``None`` (ignored: WARN).
        """
        try:
            if isinstance(msg, bytes):
                q, repeated = self._joint_state_reader.positions_cdr(msg)
            else:
                q, repeated = self._joint_state_reader.positions(msg), False
        except PlanningError as err:
            self.get_logger().warning(f'ignoring joint_states: {err}',
                                      throttle_duration_sec=5.0)
            return None
        if repeated and q is self._joint_state:
            # The message before again (accepted, so the executor exists): not moved.
            self._joint_state_time = now
            return q
        previous = self._joint_state
        if previous is None or max(abs(a - b) for a, b in zip(
                q.tolist(), previous.tolist())) > RESYNC_STILL_TOLERANCE:
            self._joint_state_moved_time = now
        self._joint_state = q
        self._joint_state_time = now
        if self._executor is None:
            self._executor = self._new_executor(np.clip(q, self.robot.lower,
                                                        self.robot.upper))
            self.get_logger().info('first joint_states received: ready for requests')
        return q

    def _tcp_pose_wanted(self):
        """Tell whether anybody subscribes to ``~/tcp_pose``."""
        return self.tcp_pose_pub.get_subscription_count() > 0

    def _publish_tcp_pose(self, stamp, q):
        """Publish the TCP pose at ``q`` on ``~/tcp_pose``, stamped ``stamp`` (no lock)."""
        pose = self._fk_robot.fk(q)
        out = PoseStamped(header=Header(stamp=stamp, frame_id=self.base_frame),
                          pose=conversions.se3_to_pose(pose))
        self.tcp_pose_pub.publish(out)

    def _start_state(self, take=True):
        """Where the next request starts, under the lock; ``(q, busy)``.

        :param take: take the queued ``joint_states`` first (else those the poller took,
            at most :data:`JOINT_STATES_POLL_PERIOD` old, decide a resync).
        :raises _Rejected: no state yet.
        """
        if take or self._executor is None:
            self._take_joint_states()
        ex = self._executor
        if ex is None:
            raise _Rejected('no joint_states received yet on '
                            f'{self.resolve_topic_name("joint_states")}; start arm_sim (or '
                            'the robot driver) first, or set initial_state: home')
        if ex.is_idle and self._pending is None:
            js = self._joint_state
            rest = ex.planned_end()
            settled = (self._joint_state_time > self._last_setpoint_time + RESYNC_SETTLE_TIME
                       and self._joint_state_time
                       >= self._joint_state_moved_time + RESYNC_SETTLE_TIME)
            if js is not None and settled and np.max(np.abs(js - rest)) > RESYNC_TOLERANCE:
                held = ex.is_held
                self.get_logger().warning(
                    'joint_states differ from the last setpoint by '
                    f'{np.max(np.abs(js - rest)):.3g} rad: starting from joint_states')
                self._executor = ex = self._new_executor(
                    np.clip(js, self.robot.lower, self.robot.upper))
                if held:
                    ex.hold(self._grid_after(self._now()))
            return ex.planned_end(), False
        return ex.planned_end(), True

    # ----------------------------------------------------------------- status

    def _status(self, level, event, message, values=None):
        values = dict(values or {})
        values = {'event': event, **values, 'speed_override': self._speed_override}
        msg = conversions.status_msg(level, self.get_name(), message, values,
                                     hardware_id=self.robot.name)
        self.status_pub.publish(msg)
        # rclpy wants one severity per logging call site.
        if msg.level == DiagnosticStatus.OK:
            self.get_logger().info(f'{event}: {message}')
        elif msg.level == DiagnosticStatus.WARN:
            self.get_logger().warning(f'{event}: {message}')
        else:
            self.get_logger().error(f'{event}: {message}')

    def _plan_values(self, rid, kind, source, plan=None, stamp=''):
        values = {'request_id': rid, 'request_stamp': stamp, 'motion_type': kind,
                  'source': source}
        if plan is not None:
            for key in ('duration', 'slowdown_factor', 'peak_velocity_fraction',
                        'peak_acceleration_fraction', 'path_length', 'rotation_angle',
                        'max_path_deviation', 'profile', 'sync', 'orientation', 'kind',
                        'points', 'retiming', 'ik_rate', 'peak_tcp_acceleration',
                        'planning_time',
                        'collision_check', 'collision_checks', 'blend_radii', 'blend_reasons',
                        'blend_timing'):
                if key in plan.info:
                    values[key] = plan.info[key]
        return values

    # ----------------------------------------------------------------- requests

    def _new_id(self):
        with self._lock:
            rid = str(self._next_id)
            self._next_id += 1
        return rid

    def _reject(self, rid, kind, source, reason, stamp=''):
        self._status('ERROR', 'rejected', f'request {rid} ({kind} from {source}) rejected: '
                     f'{reason}', {'request_id': rid, 'request_stamp': stamp,
                                   'motion_type': kind, 'source': source, 'reason': reason})

    def _request(self, kind, source, plan_fn, start_check=None, stamp='', items=None):
        """Plan a request completely, check it and hand it to the executor.

        :param kind: motion type.
        :param source: topic or service it came from (for the status).
        :param plan_fn: ``plan_fn(start_q) -> Plan``.
        :param start_check: optional ``start_check(start_q)`` raising ``_Rejected``.
        :param stamp: the request's ``header.stamp`` as text (:func:`conversions.stamp_text`),
            echoed in every status of the request (values key ``request_stamp``).
        :param items: the request as a list of
            :class:`~cp_ptp_planner.core.blending.SequenceItem` (the requests of
            :data:`~cp_ptp_planner.core.advance.ADVANCE_REQUESTS`), or
            ``items(start_q) -> list`` when they depend on the start (a LIN path): queued
            behind a running one of these with ``blend_radius`` > 0, it is blended into it
            when that can be planned in time (the advance run).
        :returns: ``(plan, request_id, None)`` when accepted, ``(None, request_id, reason)``
            when rejected (the rejection is already on ``~/status`` and in the log).
        """
        rid = self._new_id()
        try:
            plan = self._plan_and_submit(kind, source, rid, plan_fn, start_check, stamp,
                                         items)
        except (_Rejected, PlanningError) as err:
            self._reject(rid, kind, source, str(err), stamp)
            if isinstance(err, CollisionError):
                self.collision_objects.show_collision(err)
            return None, rid, str(err)
        self._publish_plan(plan)
        return plan, rid, None

    def _accepted(self, plan, rid, kind, source, how, stamp='', **extra):
        """Publish the ``accepted`` status; called with the lock held, right at hand-over."""
        values = self._plan_values(rid, kind, source, plan, stamp)
        values['on_new_request'] = how
        values.update(extra)
        values['queue_length'] = self._executor.queue_length
        level = 'OK'
        message = (f'request {rid} ({kind} from {source}) accepted: {plan.duration:.3f} s'
                   + {'start': '', 'queue': ', queued after the current motion',
                      'replace': ', replacing the current motion after a controlled stop',
                      'blend': f', blended into request {extra.get("blended_from")}'
                      }[how])
        if values.get('blend_timing'):
            message += f'; {values["blend_timing"]}'
        if 'blend_radius_start' in values:
            message += (f'; blend radius {values["blend_radius_start"]:.4g} m at its start, '
                        f'{values["blend_radius_end"]:.4g} m at its end')
        if values.get('not_blended'):
            message += f' ({values["not_blended"]})'
        if plan.info.get('blend_radii') or plan.info.get('blend_reasons'):
            message += (f'; blend radii [{plan.info.get("blend_radii", "")}] m '
                        f'{plan.info.get("blend_reasons", "")}').rstrip()
        if plan.slowdown_factor > 1.0 + 1e-9:
            level = 'WARN'
            message += (f'; slowed down by a factor {plan.slowdown_factor:.3g} to keep the '
                        'joints within their velocity and acceleration limits')
            if 'retiming' in plan.info:
                message += f' (retiming: {plan.info["retiming"]})'
        self._status(level, 'accepted', message, values)

    def _plan_and_submit(self, kind, source, rid, plan_fn, start_check, stamp='', items=None):
        mode = self.settings.on_new_request
        with self._lock:
            # The queued joint_states are taken once, at the hand-over below: a resync they
            # bring (rare) plans again from there; this start is the executor's own.
            start, busy = self._start_state(take=False)
            current = self._executor.current_request_id
        if busy and mode == 'reject':
            raise _Rejected(f'the robot is busy with request {current} and on_new_request '
                            "is 'reject'; wait for it to finish, call ~/stop, or set "
                            'on_new_request to queue or replace')
        if busy and mode == 'replace':
            return self._replace(kind, source, rid, plan_fn, start_check, stamp, items)
        if not busy and self.stream_process is not None:
            self.stream_process.warm(WARM_TIME)     # on its grid by the hand-over
        for _ in range(3):
            if start_check is not None:
                start_check(start)
            plan = plan_fn(start)
            now_items = items(start) if callable(items) else items
            not_blended = ''
            if busy and self.settings.blend_radius > 0.0:
                if now_items is None:
                    not_blended = (f'not blended: a {advance.describe_request(kind)} from '
                                   f'{source} starts after an exact stop (the advance run '
                                   f'blends {advance.advance_requests_text()})')
                else:
                    blended, not_blended = self._advance_run(rid, kind, source, now_items,
                                                             plan, stamp, start)
                    if blended:
                        return blended
            motion = Motion.from_plan(plan, rid, kind, {**plan.info, 'request_stamp': stamp})
            self._await_stream_subscribers()
            with self._lock:
                now_start, busy = self._start_state()
                if np.max(np.abs(now_start - start)) > 1e-9:
                    start = now_start    # stopped or resynced meanwhile: plan again
                    continue
                ex = self._executor
                first_out = not busy and not ex.is_held
                t_start = self._submit(ex, motion, busy)
                if not busy:
                    # The horizon's slots now (the first one is in the ring already), not
                    # when the stream thread gets the lock and the GIL: the next ones are
                    # due a period from now. The thread is woken after them (it would only
                    # take the GIL meanwhile).
                    self._produce_before(self._grid_after(self._now()), force=True)
                self._wake_stream()
                extra = {'blend_radius_start': 0.0, 'blend_radius_end': 0.0}
                if busy and not_blended:
                    extra['not_blended'] = not_blended
                    self._why_not_blended(not_blended)
                self._tail = None       # this request's, below
                self._accepted(plan, rid, kind, source, 'queue' if busy else 'start', stamp,
                               **extra)
            if first_out:
                self._await_first_setpoint(t_start)
            # What an advance run of the next request needs (its planning waits for this
            # one): after the hand-over, not between the plan and the first setpoint.
            tail = self._running_tail(now_items, plan, start, rid, handed_over=True)
            with self._lock:
                self._tail = tail
            return plan
        raise _Rejected('the start state kept changing while planning (stop or replace '
                        'in progress); send the request again')

    def _submit(self, ex, motion, busy):
        """Hand ``motion`` to the executor (lock held); returns its start time.

        From rest with a streaming process the executor checks the motion first
        (:meth:`MotionExecutor.check`: the submit then does not repeat it), then it starts
        :func:`start_lead_ns` after the node clock, and its first setpoint is written
        into the ring within the attempt
        (:meth:`_first_slot_in_time`). When that slot was not complete before the
        streaming process could read it (a thread preempted between the choice of the
        start and the write, on a loaded machine) and the process did not publish it, the
        attempt is undone (the executor's state before, the slot withdrawn, nothing
        reported) and the motion is submitted at a later start: its first setpoints are
        never lost (the arm, at rest, would see a jump to a point inside the motion). After
        :data:`START_ATTEMPTS` tries it starts one horizon ahead, as while moving.
        """
        from_rest = not busy
        starts = ex.is_idle and not ex.is_held
        exact = from_rest and self.stream_process is not None
        if exact:
            ex.check(motion)    # the executor's re-check before the start is chosen
        for _ in range(START_ATTEMPTS if exact else 1):
            t_start = self._request_time(from_rest=from_rest)
            snapshot = ex.snapshot()
            self._submit_at(ex, motion, t_start, starts)
            if not exact or self._first_slot_in_time(ex, snapshot, t_start):
                break
        else:
            t_start = self._request_time()
            self._submit_at(ex, motion, t_start, starts)
        return t_start

    def _submit_at(self, ex, motion, t_start, starts):
        """Submit ``motion`` at ``t_start``; a motion that starts expects its first setpoint."""
        ex.submit(motion, t_start)
        if starts:
            # The first setpoint is due at t_start: a late first tick counts as missed.
            self._missed.expect(self.grid.index_of(t_start))

    def _stream_marks(self):
        """Return the stream bookkeeping that producing a grid point changes (lock held)."""
        return (self._last_k, self._last_tick_t, self._last_published_k,
                self._last_setpoint_time, self.last_setpoint_stamp_ns,
                self.published_setpoints, self._collected_k, self._missed.snapshot())

    def _restore_stream_marks(self, marks):
        """Return to the bookkeeping of :meth:`_stream_marks` (an attempt undone)."""
        (self._last_k, self._last_tick_t, self._last_published_k, self._last_setpoint_time,
         self.last_setpoint_stamp_ns, self.published_setpoints, self._collected_k,
         missed) = marks
        self._missed.restore(missed)

    def _first_slot_in_time(self, ex, snapshot, t_start):
        """Produce up to a motion's first grid point; tell whether the start stands (lock held).

        ``ex`` holds the motion submitted at ``t_start`` (from rest, streaming process);
        ``snapshot`` is its state before. The motion's first grid point, ``k0``, is produced
        now, unless its deadline passed already. The start stands when slot ``k0`` was
        complete before the earliest time the streaming process reads it
        (:meth:`SetpointGrid.read_from_ns`), checked on the clock after the write, or when
        nothing was to be written (held); when it was not, the process decides: once it handled
        ``k0`` (at most :data:`FIRST_SLOT_WAIT` past its deadline), the start stands if it
        published the slot. Otherwise the slot is withdrawn, the executor and the stream's
        bookkeeping go back to their state before and the events of the attempt are
        dropped: ``False``, the caller submits again at a later start.
        """
        grid = self.grid
        k0 = grid.index_of(t_start)
        marks = self._stream_marks()
        # The grid points before k0 were produced before the submit (_request_time), if the
        # stream ran; at rest they are the rest state, nothing to write.
        in_time = grid.next_index(self._clock_ns()) <= k0
        if in_time:
            publish, _, events, pending_done = self._produce(k0)
            if publish is None or self._first_slot_seen(k0):
                self._after_produce(events, pending_done)
                return True
        ex.restore(snapshot)
        self._restore_stream_marks(marks)
        if in_time:
            self.stream_process.ring.withdraw(k0)
            self._last_k = k0       # the process passed it: never produced again
        return False

    def _first_slot_seen(self, k0):
        """Tell whether the streaming process publishes slot ``k0``, just written (lock held).

        Sure when, on the clock after the write, the process reads it only later
        (:func:`read_after`: before its earliest read, or with ``k0 - 1`` handled before
        ``k0``'s deadline); otherwise wait until the process handled ``k0`` and read its
        verdict. A process that does not handle it within :data:`FIRST_SLOT_WAIT` past its
        deadline (stalled) publishes it or counts it missed when it comes to it, as any
        slot: the start stands.
        """
        grid = self.grid
        process = self.stream_process
        ring = process.ring
        handled = ring.handled      # before the clock: see read_after
        if read_after(grid, k0, handled, self._clock_ns()):
            return True
        process.warm(WARM_TIME)     # stepping its grid (not waiting on its pipe)
        give_up_ns = grid.stamp_ns(k0) + int(FIRST_SLOT_WAIT * 1e9)
        while ring.handled is None or ring.handled < k0:
            if self._clock_ns() > give_up_ns or not process.is_alive():
                return True
            time.sleep(grid.period * 0.1)
        verdict = ring.verdict(k0)
        return verdict is not None and verdict[0] == PUBLISHED

    def _await_first_setpoint(self, t_start):
        """Wait, without the lock, until the streaming process handled a motion's first point.

        A motion from rest, handed over for ``t_start``: what the request thread does next
        (the advance run's tail, the plan's topics: about a millisecond of CPU) then does
        not compete with the first setpoint's publishing and delivery for a core. At most
        :data:`FIRST_SLOT_WAIT` past that grid point's deadline; at once without a
        streaming process.
        """
        process = self.stream_process
        if process is None:
            return
        grid = self.grid
        k0 = grid.index_of(t_start)
        deadline_ns = grid.stamp_ns(k0)
        give_up_ns = deadline_ns + int(FIRST_SLOT_WAIT * 1e9)
        ring = process.ring
        while ring.handled is None or ring.handled < k0:
            now_ns = self._clock_ns()
            if now_ns > give_up_ns or not process.is_alive():
                return
            time.sleep(max(deadline_ns - now_ns, 0) * 1e-9 + 2e-4)

    def _running_tail(self, items, plan, start, rid, handed_over=False):
        """Return what an advance run needs of a request (its last item), or ``None``.

        ``handed_over``: the motion runs already; an unexpected error is logged (the next
        request is then not blended into it) instead of rejecting the request.
        """
        if items is None:
            return None
        try:
            return advance.running_tail(self.planner, items, plan, start, request_id=rid)
        except PlanningError as err:
            # A degenerate path, or several points planned with exact stops (blend_radius
            # was 0): not continued, still executed.
            self.get_logger().info(f'request {rid} cannot be continued by a blend: {err}')
            return None
        except Exception:  # noqa: B902  the motion was accepted: it runs, not blended into
            if not handed_over:
                raise
            self.get_logger().error(f'request {rid}: preparing the blend of a later request '
                                    'into it failed (it runs; a later request starts after '
                                    'an exact stop):\n' + traceback.format_exc())
            return None

    def _why_not_blended(self, reason):
        """Log why a queued request was not blended into the running motion (lock held)."""
        self.get_logger().info(f'advance run: {reason}')

    def _advance_run(self, rid, kind, source, items, plan, stamp, start):
        """Blend a queued request into the running motion (see :mod:`core.advance`).

        :param items: the request's :class:`~cp_ptp_planner.core.blending.SequenceItem` s.
        :param plan: the request planned on its own from ``start`` (the running goal).
        :returns: ``(plan, '')`` when blended (the ``accepted`` status is out), else
            ``(None, reason)``: the request is queued as usual, the running motion stops
            exactly at its goal.
        """
        planner = self.planner
        for attempt in range(2):
            with self._lock:
                ex = self._executor
                tail = self._tail
                current = ex.current_motion
                if current is None or ex.queue_length or self._pending is not None:
                    return None, ('not blended: the running motion is not the last one '
                                  'planned' if current is not None else
                                  'not blended: the running motion finished meanwhile')
                last = current.handovers[-1][1] if current.handovers else current
                if tail is None or tail.request_id != last.request_id:
                    return None, (f'not blended: the running request {last.request_id} '
                                  f'({last.kind}) is not one the advance run continues (it '
                                  f'continues {advance.advance_requests_text()})')
                if not ex.is_running:
                    return None, ('not blended: the running motion is held, stopping or '
                                  'changing speed')
                if np.max(np.abs(ex.planned_end() - start)) > 1e-9:
                    return None, 'not blended: the running motion changed while planning'
                traj = current.trajectory
                t_now = self._now()
                work = advance.SPLICE_BEFORE_SPHERE + plan.duration
                lead = max(ADVANCE_LEAD, 2.0 * self._advance_rate * work)
                tau_earliest = max(ex.motion_time(t_now + lead), tail.tau_begin)
            try:
                requested, radius, reason, _ = advance.blend_radius_for(planner, tail, items,
                                                                        plan)
            except PlanningError as err:
                return None, f'not blended: {err}'
            if radius <= 0.0:
                return None, f'not blended: {reason}' if reason else 'not blended'
            tau_entry = advance.sphere_entry(planner, traj, tail, radius)
            tau_s = advance.choose_splice(traj, tau_earliest, tau_entry)
            if tau_s is None and tau_entry <= tail.tau_begin + 1e-9:
                return None, (f'not blended: request {tail.request_id} enters its '
                              f'{radius:.4g} m sphere where the transition into it ends (its '
                              'path is too short to be continued)')
            if tau_s is None:
                with self._lock:
                    t_entry = ex.time_of(tau_entry) if ex is self._executor else t_now
                late = t_now + lead - (t_entry if t_entry is not None else t_now)
                return None, (f'not blended: request arrived {max(late, 0.0):.2f} s too late '
                              f'(a blend is planned at least {lead:.2f} s before the running '
                              f'motion reaches its {radius:.4g} m sphere)')
            started = self._now()
            try:
                cont = advance.plan_continuation(planner, traj, tail, tau_s, items, plan)
            except PlanningError as err:
                return None, f'not blended: {err}'
            took = self._now() - started
            self._advance_rate = took / work
            if cont.plan is None:
                return None, cont.reason
            info = {**cont.plan.info, 'request_stamp': stamp,
                    'blend_radius_start': cont.radius, 'blend_radius_end': 0.0,
                    'blended_from': tail.request_id}
            motion = Motion.from_plan(cont.plan, rid, kind, info)
            with self._lock:
                if ex is not self._executor or ex.current_motion is None \
                        or ex.current_motion.trajectory is not traj:
                    return None, 'not blended: the running motion changed while planning'
                t_tick = max(self._last_tick_t, ex.time)
                reached = ex.motion_time(t_tick)
                if ex.is_running and reached < tau_s:
                    try:
                        ex.splice(motion, tau_s, cont.handover, t_tick,
                                  info={'blend_radius_end': cont.radius,
                                        'blended_into': rid})
                    except PlanningError as err:
                        return None, f'not blended: {err}'
                    self._wake_stream()
                    self._tail = advance.RunningTail(cont.tail.motion, cont.tail.tau_begin,
                                                     rid)
                    self._accepted(cont.plan, rid, kind, source, 'blend', stamp,
                                   blend_radius_start=cont.radius, blend_radius_end=0.0,
                                   blended_from=tail.request_id)
                    return cont.plan, ''
            if attempt == 0:
                self.get_logger().info(
                    f'request {rid}: planning the blend took {took:.3f} s, the stream passed '
                    'the splice point; planning again with a longer lead')
        return None, (f'not blended: planning the blend took {took:.2f} s, the running '
                      'motion reached its sphere first')

    def _replace(self, kind, source, rid, plan_fn, start_check, stamp='', items=None):
        margin = self.settings.replace_margin
        for attempt in range(REPLACE_ATTEMPTS):
            t_request = self._now()
            t_begin = self._grid_after(t_request + margin)
            with self._lock:
                ex = self._executor
                if ex.is_idle and self._pending is None:
                    start = None
                else:
                    start = ex.preview_stop(t_begin)
            if start is None:
                # The motion ended meanwhile: an ordinary start.
                return self._plan_and_submit(kind, source, rid, plan_fn, start_check, stamp,
                                             items)
            if start_check is not None:
                start_check(start)
            plan = plan_fn(start)
            motion = Motion.from_plan(plan, rid, kind, {**plan.info, 'request_stamp': stamp})
            t_done = self._now()
            with self._lock:
                late = (t_done + self.period >= t_begin or self._last_tick_t >= t_begin
                        or self._pending is not None)
                if not late:
                    self._wake_stream()
                    pending = _PendingReplace(
                        motion, t_begin,
                        lambda plan=plan, used=t_begin - t_request: self._accepted(
                            plan, rid, kind, source, 'replace', stamp, replace_margin=used,
                            blend_radius_start=0.0, blend_radius_end=0.0))
                    pending.tail = self._running_tail(
                        items(start) if callable(items) else items, plan, start, rid)
                    self._pending = pending
            if late:
                margin = max(2.0 * margin, 2.0 * (t_done - t_request) + 2.0 * self.period)
                self.get_logger().info(
                    f'request {rid}: planning took {t_done - t_request:.3f} s, longer than '
                    f'the replace margin; planning again with a margin of {margin:.3f} s')
                continue
            wait = max(t_begin - self._now(), 0.0) + 2.0
            if not pending.done.wait(wait):
                with self._lock:
                    if self._pending is pending:
                        self._pending = None
                raise _Rejected('the setpoint stream did not pick up the replacement in '
                                'time (is the node spinning?)')
            if pending.error is not None:
                raise _Rejected(pending.error)
            return plan
        raise _Rejected(f'planning took longer than the replace margin {attempt + 1} times; '
                        'raise replace_margin')

    def _publish_plan(self, plan):
        """Publish the accepted plan: ``~/planned_trajectory``, ``~/planned_path``, markers.

        Right after the hand-over, while the motion's first setpoints go out, so it must
        cost little: the two latched (transient local) topics get their CDR built with numpy
        and published raw (:func:`conversions.trajectory_to_cdr`, ``path_to_cdr``: well
        under a millisecond at 1 kHz instead of tens of milliseconds of message objects and
        their conversion); they are published whether or not anybody listens, as a late
        subscriber gets the last plan. ``~/markers`` is volatile: built only for a
        subscriber.
        """
        self.planned_trajectory_pub.publish(conversions.trajectory_to_cdr(
            self.joint_names, plan.times, plan.positions, plan.velocities,
            plan.accelerations))
        self.planned_path_pub.publish(conversions.path_to_cdr(
            plan.tcp_positions, plan.tcp_rotations, self.base_frame, stamps=plan.times))
        if self.markers_pub.get_subscription_count() == 0:
            return
        markers = conversions.path_markers(
            plan.tcp_positions, plan.waypoints, plan.circle_center, frame_id=self.base_frame)
        markers.markers += self.collision_objects.markers()   # DELETEALL cleared them
        self.markers_pub.publish(markers)

    def _path_msg(self, plan):
        return conversions.poses_to_path(plan.tcp_positions, plan.tcp_rotations,
                                         self.base_frame, stamps=plan.times)

    # ----------------------------------------------------------------- topic callbacks

    def _safe(self, callback, kind, name):
        """Wrap a request callback: an unexpected error is reported, the node keeps running."""
        def guarded(*args):
            try:
                return callback(*args)
            except Exception as err:  # noqa: B902  nothing may take the node down
                self.get_logger().error(
                    f'internal error while handling a {kind} request:\n'
                    + traceback.format_exc())
                self._reject(self._new_id(), kind, name,
                             f'internal error ({type(err).__name__}: {err}); nothing was '
                             'executed, the node keeps running',
                             _request_stamp(args[0]) if args else '')
                if len(args) == 2:        # a service: answer with the (empty) response
                    return args[1]
                return None
        return guarded

    def _one_request_at_a_time(self, callback):
        """Wrap a planning service: it runs with the planning lock, as a topic request does.

        The request topics are dispatched by a thread of their own
        (:class:`~cp_ptp_planner.ros.node_main.SubscriptionDispatcher`), the planning
        services by the executor: the lock keeps them one at a time, in the order they take
        it, as one mutually exclusive callback group did.
        """
        def serialized(*args):
            with self._plan_lock:
                return callback(*args)
        return serialized

    def _on_ptp(self, msg):
        source = self.resolve_topic_name('~/ptp')
        stamp = _request_stamp(msg)
        try:
            points, times = conversions.joint_trajectory_to_waypoints(msg, self.joint_names)
        except PlanningError as err:
            self._reject(self._new_id(), 'ptp', source, str(err), stamp)
            return
        timed = times is not None and any(t for t in times)
        self._request('ptp', source,
                      lambda q0: plan_ptp_points(self.planner, q0, points, times), stamp=stamp,
                      items=None if timed else [SequenceItem('ptp', p) for p in points])

    def _pose_request(self, msg, kind, topic, fn):
        source = self.resolve_topic_name(topic)
        stamp = _request_stamp(msg)
        try:
            pose = conversions.pose_stamped_to_se3(msg, self.base_frame, f'{kind} goal pose')
        except PlanningError as err:
            self._reject(self._new_id(), kind, source, str(err), stamp)
            return
        self._request(kind, source, lambda q0: fn(q0, pose), stamp=stamp,
                      items=[SequenceItem(kind, pose)] if kind in ('lin', 'ptp_pose') else None)

    def _on_ptp_pose(self, msg):
        self._pose_request(msg, 'ptp_pose', '~/ptp_pose', self.planner.plan_ptp_pose)

    def _on_lin(self, msg):
        self._pose_request(msg, 'lin', '~/lin', self.planner.plan_lin)

    def _on_circ(self, msg):
        source = self.resolve_topic_name('~/circ')
        stamp = _request_stamp(msg)
        try:
            via, goal = conversions.pose_array_to_circ(msg, self.base_frame)
        except PlanningError as err:
            self._reject(self._new_id(), 'circ', source, str(err), stamp)
            return
        self._request('circ', source, lambda q0: self.planner.plan_circ(q0, via, goal),
                      stamp=stamp, items=[SequenceItem('circ', (via, goal))])

    def _on_spline(self, msg):
        source = self.resolve_topic_name('~/spline')
        stamp = _request_stamp(msg)
        try:
            poses = conversions.path_to_poses(msg, self.base_frame)
        except PlanningError as err:
            self._reject(self._new_id(), 'spline', source, str(err), stamp)
            return
        self._request('spline', source, lambda q0: self.planner.plan_spline(q0, poses),
                      stamp=stamp)

    def _on_lin_path(self, msg):
        source = self.resolve_topic_name('~/lin_path')
        stamp = _request_stamp(msg)
        try:
            poses = conversions.path_to_poses(msg, self.base_frame)
        except PlanningError as err:
            self._reject(self._new_id(), 'lin_path', source, str(err), stamp)
            return
        self._request('lin_path', source, lambda q0: plan_lin_path(self.planner, q0, poses),
                      stamp=stamp, items=lambda q0: lin_path_items(self.planner, q0, poses))

    # ----------------------------------------------------------------- services

    def _srv_stop(self, request, response):
        with self._lock:
            self._take_joint_states()
            ex = self._executor
            if ex is None:
                response.success = False
                response.message = 'no joint_states received yet: nothing to stop'
                return response
            current, queued, held = ex.current_request_id, ex.queue_length, ex.is_held
            pending = self._pending
            self._pending = None
            if current is not None:
                self._why[current] = 'by ~/stop'
            t = self._request_time()
            self._wake_stream()
            ex.stop(t)
        if pending is not None:
            pending.error = 'stopped by ~/stop before it started'
            pending.done.set()
        response.success = True
        parts = [f'stopping request {current} along its path' if current is not None
                 else 'not moving']
        if queued:
            parts.append(f'dropped {queued} queued request(s)')
        if held:
            parts.append('still held: new requests wait for ~/hold false')
        response.message = '; '.join(parts)
        return response

    def _srv_hold(self, request, response):
        with self._lock:
            self._take_joint_states()
            ex = self._executor
            if ex is None:
                response.success = False
                response.message = 'no joint_states received yet: nothing to hold'
                return response
            t = self._request_time()
            self._wake_stream()
            current = ex.current_request_id
            if request.data:
                ex.hold(t)
            else:
                if ex.is_held and not ex.is_idle:
                    self._missed.expect(self.grid.index_of(t))
                ex.resume(t)
        response.success = True
        what = f'request {current}' if current is not None else 'the queue (idle)'
        response.message = ('holding ' if request.data else 'resuming ') + what
        return response

    def _on_speed_override(self, msg):
        """Apply ``~/speed_override``; a value outside [0, 1] is refused with a WARN status."""
        try:
            value = check_override(msg.data, self._speed_override)
        except PlanningError as err:
            self._status('WARN', 'speed_override_refused', f'speed override refused: {err}',
                         {'requested': msg.data})
            return
        values = {}
        with self._lock:
            previous, self._speed_override = self._speed_override, value
            values['previous'] = previous
            ex = self._executor
            current = ex.current_request_id if ex is not None else None
            held = ex is not None and ex.is_held
            if ex is not None:
                t = self._request_time()
                self._wake_stream()
                if previous == 0.0 < value and not ex.is_held and not ex.is_idle:
                    self._missed.expect(self.grid.index_of(t))
                ex.set_override(value, t)
                # Node clock (s) where the ramp begins, comparable with setpoint stamps.
                values['stamp'] = stamp_text_ns(self._t0_ns + round(t * 1e9))
        what = ('; held: ~/hold false ramps to it' if held
                else f'; request {current} ramps to it along its path' if current is not None
                else '; the next motion starts at it')
        self._status('OK', 'speed_override', f'speed override {value:g} (was {previous:g})'
                     + what, values)

    def _srv_go_home(self, request, response):
        plan, rid, reason = self._request('home', self.resolve_service_name('~/go_home'),
                                          self.planner.plan_home)
        response.success = plan is not None
        response.message = (f'request {rid}: going home in {plan.duration:.3f} s'
                            if plan is not None else f'request {rid} rejected: {reason}')
        return response

    def _start_pose(self, request, kind):
        """Start pose of a GetPlan request; ``None`` for the current state."""
        if not request.start.header.frame_id:
            return None
        return conversions.pose_stamped_to_se3(request.start, self.base_frame,
                                               f'{kind} start pose')

    def _matching_start(self, start_pose, kind):
        if start_pose is None:
            return None

        def check(q0):
            actual = self.planner.tcp_pose(q0)
            dp = float(np.linalg.norm(actual.translation - start_pose.translation))
            angle = float(np.linalg.norm(pin.log3(actual.rotation.T @ start_pose.rotation)))
            if dp > START_POSITION_TOLERANCE or angle > START_ORIENTATION_TOLERANCE:
                raise _Rejected(
                    f'the {kind} start pose is {dp * 1000:.3g} mm and {angle:.3g} rad away '
                    'from where the motion would start (the current TCP pose, or the end of '
                    'the queued motions); leave start.header.frame_id empty to start there')
        return check

    def _get_plan(self, request, response, kind, service, plan_only):
        source = self.resolve_service_name(service)
        stamp = _request_stamp(request)
        try:
            start_pose = self._start_pose(request, kind)
            goal = conversions.pose_stamped_to_se3(request.goal, self.base_frame,
                                                   f'{kind} goal pose')
        except PlanningError as err:
            self._reject(self._new_id(), kind, source, str(err), stamp)
            response.plan = Path(header=Header(frame_id=self.base_frame))
            return response
        if plan_only:
            rid = self._new_id()
            try:
                with self._lock:
                    start, _ = self._start_state()
                plan = self.planner.plan_lin(start, goal, start_pose=start_pose)
            except (PlanningError, _Rejected) as err:
                self._reject(rid, kind, source, str(err), stamp)
                if isinstance(err, CollisionError):
                    self.collision_objects.show_collision(err)
                response.plan = Path(header=Header(frame_id=self.base_frame))
                return response
            self._status('OK', 'planned', f'request {rid} (lin from {source}) planned, not '
                         f'executed: {plan.duration:.3f} s',
                         self._plan_values(rid, 'lin', source, plan, stamp))
            response.plan = self._path_msg(plan)
            return response
        fn = self.planner.plan_lin if kind == 'lin' else self.planner.plan_ptp_pose
        plan, rid, reason = self._request(kind, source, lambda q0: fn(q0, goal),
                                          self._matching_start(start_pose, kind), stamp)
        if plan is None:
            response.plan = Path(header=Header(frame_id=self.base_frame))
        else:
            response.plan = self._path_msg(plan)
        return response

    def _srv_plan_lin(self, request, response):
        return self._get_plan(request, response, 'lin', '~/plan_lin', True)

    def _srv_move_lin(self, request, response):
        return self._get_plan(request, response, 'lin', '~/move_lin', False)

    def _srv_move_ptp_pose(self, request, response):
        return self._get_plan(request, response, 'ptp_pose', '~/move_ptp_pose', False)

    # ----------------------------------------------------------------- stream

    def _stream_callback_raised(self):
        """Log a ``joint_states`` take (or its ``~/tcp_pose``) that raised; all goes on."""
        self._raised.error('joint_states', 'joint_states: taking the messages or publishing '
                           '~/tcp_pose raised (the stream goes on):\n')

    def _dispatch_raised(self):
        """Log a request topic's take that raised (the request is lost, the node goes on)."""
        self._raised.error('requests', 'taking a request message raised (the requests go '
                           'on):\n')

    def _stream_step_raised(self):
        """Log a stream step that raised; nothing was published for it, the stream goes on."""
        self._raised.error('stream', 'setpoint stream error (no setpoint published):\n')

    def _status_failed(self):
        """Log a status publication that raised (that status is lost, the others go on)."""
        self._raised.error('status', 'publishing a status failed:\n')

    def _stream_scheduling(self):
        """Say the stream thread's scheduling in words (the ready line)."""
        return (f'SCHED_FIFO {self.settings.stream_priority}' if self._stream.realtime
                else 'normal scheduling')

    def _request_scheduling(self):
        """Say the request thread's scheduling in words (the ready line)."""
        thread = self._request_thread
        return (f'SCHED_FIFO {thread.priority}' if thread.realtime
                else 'normal scheduling')

    def _warn_realtime_refused(self):
        """One WARN when a real-time priority was refused (after the threads are up).

        The streaming process's refusal, the stream thread's or the request thread's
        (``request_priority``): the same cause, one line.
        """
        process = self.stream_process
        refused = process.scheduling_refusal() if process is not None else None
        if refused is None and self._stream.realtime_error is not None:
            refused = realtime_refusal(self.settings.stream_priority,
                                       self._stream.realtime_error)
        requests = self._request_thread
        if requests is not None and requests.realtime_error is not None:
            if refused is None:
                refused = request_priority_refusal(requests.priority,
                                                   requests.realtime_error)
            else:
                refused += (f'; requests are planned at normal priority too '
                            f'(request_priority {requests.priority})')
        if refused is not None:
            self.get_logger().warning(refused)
        return refused

    def _cpu_latency_words(self):
        """Say the CPU latency request in the ready line's words ('' when none is held)."""
        request = self._cpu_latency
        return (f', CPU latency request {request.microseconds} us while streaming'
                if request.granted else '')

    def _warn_cpu_latency_refused(self):
        """One WARN when the CPU latency request (``stream_cpu_latency``) was refused."""
        request = self._cpu_latency
        if request.error is None:
            return None
        refused = cpu_latency_refusal(request.microseconds, request.error, request.path)
        self.get_logger().warning(refused)
        return refused

    def _stop_threads(self):
        """End the threads (requests, stream, status, ``joint_states``) and the process."""
        for thread in (self._request_thread, self._stream, self._status_queue,
                       self._stream_thread, self.stream_process):
            if thread is not None:
                thread.stop(timeout=5.0)

    def _start_stream_process(self, settings):
        """Start the streaming process if asked to; on failure, WARN and stream from a thread."""
        if not settings.stream_process:
            return
        if os.environ.get(STREAM_THREAD_ENV, '') == '1':
            self.get_logger().info(f'{STREAM_THREAD_ENV}=1: streaming from a thread')
            return
        if self.get_parameter('use_sim_time').value:
            self.get_logger().warning(
                'stream_process needs the system clock and use_sim_time is true: streaming '
                'from a thread of the server')
            return
        lead_periods = max(1, int(round(settings.stream_horizon / self.period)))
        process = StreamProcess(
            self.grid, self.joint_names, self.resolve_topic_name('joint_trajectory'),
            self._setpoint_depth, f'{self.get_name()}_setpoints', self.get_namespace(),
            slots=max(256, 8 * lead_periods), priority=settings.stream_priority,
            cpu_latency=(self._cpu_latency.microseconds if self._cpu_latency.granted
                         else NO_CPU_LATENCY))
        try:
            process.start()
        except StreamProcessError as err:
            self.get_logger().warning(f'{err}: streaming from a thread of the server instead '
                                      '(set stream_process false to skip the attempt)')
            return
        self.stream_process = process
        self._lead_ns = lead_periods * self.period_ns
        self._start_lead_ns = start_lead_ns(self._lead_ns)
        # The process publishes; the stream node keeps only joint_states. setpoint_pub
        # stands for the process's publisher (get_subscription_count).
        self._stream_node.destroy_publisher(self.setpoint_pub)
        self.setpoint_pub = process

    def _await_stream_subscribers(self):
        """Before a motion starts: the streaming process matched the subscribers we see.

        Two DDS participants discover a new ``joint_trajectory`` subscriber one after the
        other, and the subscriber's side matches the process's publisher after the
        publisher's side: without this wait its first setpoints could come late or, beyond
        the publisher's history, be lost (an arm would see a jump). The motion waits until
        the process's publisher has matched every subscription this node's graph shows that
        can match it and :data:`MATCH_SETTLE` has passed since the last new match, at most
        :data:`MATCH_TIMEOUT` (then a WARN, and the motion starts).

        Cheap when nothing changed (a graph count and a word of the ring). A subscription
        asking for ``transient_local`` durability never matches the volatile publisher: it
        is not waited for (a WARN names it, once per set of subscriptions); nor is a set of
        subscriptions that already made one motion wait the whole :data:`MATCH_TIMEOUT`.
        """
        process = self.stream_process
        if process is None:
            return
        topic = self._setpoint_topic
        seen = self.count_subscribers(topic)
        key = (seen, process.get_subscription_count())
        expected = seen
        if seen > key[1]:
            known = self._match_known
            if known is not None and known[0] == key:
                expected, given_up = known[1], known[2]
                if given_up:
                    return
            else:
                expected = seen - self._unmatchable_subscriptions(topic)
                self._match_known = (key, expected, False)
        if process.wait_matched(expected, MATCH_TIMEOUT, settle=MATCH_SETTLE):
            return
        matched = process.get_subscription_count()
        self._match_known = ((self.count_subscribers(topic), matched), expected, True)
        self.get_logger().warning(
            f'the streaming process matched {matched} of the {expected} subscriptions of '
            f'{topic} within {MATCH_TIMEOUT:g} s: the motion starts anyway, its first '
            'setpoints may not reach the others (check that they can reach this machine: '
            'domain, discovery range, QoS); later motions do not wait for them until the '
            'subscriptions change')

    def _unmatchable_subscriptions(self, topic):
        """Subscriptions of ``topic`` that can never match the setpoint publisher (WARN).

        The publisher is reliable and volatile: a subscription asking for
        ``transient_local`` durability is incompatible (DDS never matches them).
        """
        bad = [info for info in self.get_subscriptions_info_by_topic(topic)
               if info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL]
        names = ', '.join(sorted({f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                                  for i in bad}))
        if bad and (len(bad), names) != self._unmatchable_named:
            self._unmatchable_named = (len(bad), names)     # named once while they stay
            self.get_logger().warning(
                f'{len(bad)} subscription(s) of {topic} ({names}) ask for transient_local '
                'durability; the setpoints are published reliable and volatile, so they '
                'never reach them and no motion waits for them (subscribe with durability '
                'volatile)')
        return len(bad)

    def _request_code(self, rid):
        """Integer code of a request id in the ring (lock held)."""
        code = self._request_codes.get(rid)
        if code is None:
            code = self._next_code
            self._next_code += 1
            self._request_codes[rid] = code
            self._request_ids[code] = rid
        return code

    def _collect_missed(self, upto):
        """Count the setpoints the streaming process was too late for, up to ``upto``.

        Lock held. They go to ``missed_periods`` of their request.
        """
        ring = self.stream_process.ring
        handled = ring.handled
        if handled is None:
            return
        upto = min(upto, handled)
        first = self._collected_k + 1 if self._collected_k is not None else upto
        first = max(first, upto - ring.slots + 1)
        for k in range(first, upto + 1):
            verdict = ring.verdict(k)
            if verdict is not None and verdict[0] == MISSED:
                self._missed.add(self._request_ids.get(verdict[1]), 1)
        if self._collected_k is None or upto > self._collected_k:
            self._collected_k = upto

    def destroy_node(self):
        """Stop the stream and its threads, destroy the stream node, then this node."""
        self._stop_threads()
        self._request_node.destroy_node()
        self._stream_node.destroy_node()
        return super().destroy_node()

    def _accept_replacement(self, pending):
        with self._lock:
            pending.on_accept()

    def _stream_step(self, k, last):
        """Tick the executor at grid point ``k`` and publish its setpoint (stream thread).

        With a streaming process, the grid points ``k`` to ``last`` of the wake-up are
        produced at once when nothing but the motion's progress happens at them
        (:meth:`_produce_run`); otherwise grid point ``k`` alone. The statuses of the
        events go to the status queue: publishing and logging them never delays a setpoint.

        :returns: the newest grid point produced.
        """
        with self._lock:
            if self.stream_process is not None and self._last_k is not None \
                    and k <= self._last_k:
                return k    # produced already, under the lock of a request
            if k < last and self._produce_run(k, last):
                return last
            publish, sp, events, pending_done = self._produce(k)
        if publish is not None and self.stream_process is None:
            self.setpoint_pub.publish(conversions.setpoint_to_msg(
                self.joint_names, self._stamp_ns(self.grid.stamp_ns(publish)),
                sp.q, sp.qd, sp.qdd))
        self._after_produce(events, pending_done)
        return k

    def _produce_run(self, k, last):
        """Produce grid points ``k`` to ``last`` at once, if only the motion progresses there.

        Lock held, streaming process only. The batch of the producer's wake-up: the
        executor's :meth:`~cp_ptp_planner.core.executor.MotionExecutor.tick_run` samples
        them when the current motion runs undisturbed through all of them (no event, no
        end, no hand-over, no stop, hold or override ramp), no replacement begins before
        the last and none of them was published before. The bookkeeping of
        :meth:`_produce` and :meth:`_setpoint_to_publish` is then done once for the batch
        (one limits check of every setpoint, one collection of the process's verdicts,
        the slots written in a row), with the same outcome as producing the grid points one
        after the other: the same slots, counts, marks and executor state.

        :returns: ``True`` when produced, ``False`` when nothing changed (produce them one
            by one).
        """
        ex = self._executor
        process = self.stream_process
        if ex is None or process is None:
            return False
        grid = self.grid
        pending = self._pending
        times = [grid.time(j) for j in range(k, last + 1)]
        if pending is not None and pending.t_begin <= times[-1]:
            return False
        if self._last_published_k is not None and grid.index_of(times[0]) \
                <= self._last_published_k:
            return False
        run = ex.tick_run(times)
        if run is None:
            return False
        setpoints, rid = run
        self._last_k = last
        self._last_tick_t = times[-1]
        robot = self.robot
        missed = self._missed
        if first_outside_limits(setpoints, robot.lower, robot.upper, robot.max_velocity) < 0:
            for j in range(k, last + 1):
                missed.published(j, rid)
            published = [(k, setpoints)]
        else:
            # One or more refused: each setpoint checked on its own, as by _produce.
            published = []
            for j, t, (q, qd, qdd) in zip(range(k, last + 1), times, setpoints):
                if within_limits(q, qd, qdd, robot.lower, robot.upper, robot.max_velocity):
                    missed.published(j, rid)
                    published.append((j, setpoints[j - k:j - k + 1]))
                else:
                    self._refuse(t, q, qd)
        self._collect_missed(last)
        if published:
            newest = published[-1][0] + len(published[-1][1]) - 1
            self._last_published_k = newest
            self._last_setpoint_time = self._now()
            self.last_setpoint_stamp_ns = grid.stamp_ns(newest)
            code = self._request_code(rid)
            for first, rows in published:
                late = process.ring.write_rows(first, rows, code)
                if late:
                    # Written after the process passed their deadlines (a stall here).
                    missed.add(rid, late)
                self.published_setpoints += len(rows)
        return True

    def _after_produce(self, events, pending_done):
        if pending_done is not None:
            pending_done.done.set()
        for event in events:
            self._status_queue.put(lambda e=event: self._report(e))

    def _produce(self, k):
        """Tick the executor at grid point ``k`` (lock held); into the ring with a process.

        :returns: ``(grid point to publish or None, setpoint, events, finished replace)``.
        """
        t = self.grid.time(k)
        pending_done = None
        ex = self._executor
        self._last_k = k
        if ex is None:
            self._sleep_stream()
            return None, None, [], None
        pending = self._pending
        if pending is not None and pending.t_begin <= t:
            self._pending = None
            current = ex.current_request_id
            try:
                ex.replace(pending.motion, pending.t_begin)
                self._tail = pending.tail
                if current is not None:
                    self._why[current] = f'replaced by request {pending.motion.request_id}'
                self._status_queue.put(lambda p=pending: self._accept_replacement(p))
            except PlanningError as err:
                pending.error = (f'the robot state changed while planning (stop or hold): '
                                 f'{err}')
            pending_done = pending
        sp = ex.tick(t)
        self._last_tick_t = t
        events = ex.pop_events()
        publish = self._setpoint_to_publish(sp)
        process = self.stream_process
        if process is not None:
            self._collect_missed(k)
            if publish is not None:
                if not process.ring.write(publish, sp.q, sp.qd, sp.qdd,
                                          self._request_code(sp.request_id)):
                    # Written after the process passed its deadline (a stall here).
                    self._missed.add(sp.request_id, 1)
        if not sp.active and ex.is_idle and self._pending is None:
            self._sleep_stream()
        if publish is not None:
            self.published_setpoints += 1
        return publish, sp, events, pending_done

    def _sleep_stream(self):
        """Let the stream thread sleep while nothing moves (lock held)."""
        if self._stream_on:
            self._stream.sleep()
            if self.stream_process is not None:
                self.stream_process.sleep()
            self._stream_on = False

    @property
    def missed_periods(self):
        """Grid periods the stream skipped while moving (late wake-ups), in total."""
        return self._missed.total

    def _setpoint_to_publish(self, sp):
        """Bookkeeping of the stream under the lock; the grid point to publish or ``None``."""
        if not sp.active:
            self._missed.pause()
            return None
        k = self.grid.index_of(sp.time)
        if self._last_published_k is not None and k <= self._last_published_k:
            return None
        robot = self.robot
        if not within_limits(sp.q, sp.qd, sp.qdd, robot.lower, robot.upper,
                             robot.max_velocity):
            self._refuse(sp.time, sp.q, sp.qd)
            return None
        self._missed.published(k, sp.request_id)
        self._last_published_k = k
        self._last_setpoint_time = self._now()
        self.last_setpoint_stamp_ns = self.grid.stamp_ns(k)
        return k

    def _refuse(self, t, q, qd):
        """Log a setpoint the stream does not publish (outside the limits, NaN)."""
        self.get_logger().error(
            f'refusing to publish a setpoint outside the limits or with NaN at '
            f't = {t:.4f} s: q={q}, qd={qd}', throttle_duration_sec=1.0)

    def _report(self, event):
        """Publish the status of one executor event (status queue thread)."""
        rid = event.request_id
        why = ''
        process = self.stream_process
        k_event = self.grid.index_of(event.time)
        if process is not None:
            # Not before the streaming process has published the event's setpoint.
            process.wait_handled(k_event, timeout=self._lead_ns * 1e-9 + 2.0)
        with self._lock:
            if process is not None:
                self._collect_missed(k_event)
            missed = None
            if event.kind in ('finished', 'stopped', 'dropped'):
                # The request's last setpoint is collected: nothing of it is kept.
                missed = self._missed.pop(rid)
                why = self._why.pop(rid, '')    # (a stop can come too late: finished)
                code = self._request_codes.pop(rid, None)
                if code is not None:
                    del self._request_ids[code]
        level, message, values = event_status(
            event, self._t0_ns + round(event.time * 1e9), why,
            conversions.exact_vector_text)
        if missed is not None:
            values['missed_periods'] = missed
        self._status(level, event.kind, message, values)


def main(args=None):
    """Run the ``trajectory_server`` node with a multi-threaded executor; exit status."""
    return run_node(TrajectoryServer, 'trajectory_server', args,
                    lambda: MultiThreadedExecutor(num_threads=4))


if __name__ == '__main__':
    sys.exit(main())
