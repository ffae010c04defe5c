"""Node ``arm_sim``: a simulated arm that follows ``joint_trajectory`` and guards its limits.

Interface (all names relative, so namespaces and remapping work):

- sub ``joint_trajectory`` (trajectory_msgs/JointTrajectory, ``joint_names`` in any order,
  every joint of the arm named once):

  - one point with ``time_from_start`` 0: a **setpoint**, followed from the next
    publication step (the setpoint stream of ``trajectory_server``);
  - otherwise a **trajectory**, interpolated over ``time_from_start`` from its
    ``header.stamp`` (zero or in the past: from now) the way ros2_control's
    joint_trajectory_controller does: cubic Hermite when every point has velocities, else
    linear; when the first point has ``time_from_start > 0`` the motion starts from the
    current command. A new message replaces the trajectory being followed.
  - ignored with a WARN (no fault, nothing changes): unknown, duplicated or missing joint
    names, no points, a length mismatch, NaN/Inf in any position or given velocity, a
    ``time_from_start`` that is negative, not strictly increasing (or all zero with more
    than one point), above :data:`MAX_TIME_FROM_START` or with ``nanosec`` outside
    ``[0, 1e9)``.
- pub ``joint_states`` (sensor_msgs/JointState: ``name``, ``position``, ``velocity``) at
  ``publish_rate``, from a thread sleeping to absolute deadlines
  (:class:`~cp_ptp_planner.ros.node_main.ThreadTimer`; with ``use_sim_time``, an rclpy
  timer on the node's ROS clock). Every callback and the publication step hold
  ``state_lock``;
- the ``joint_trajectory`` subscription (without ``use_sim_time``) is on a second node,
  ``<name>_intake``, that no executor spins: the messages wait in its queue
  (:func:`intake_depth`) and each publication step first takes them all, oldest first,
  and handles each as its callback would, a message counting as received at its DDS
  reception time (so a setpoint is applied at the next step, and a trajectory starts at
  its reception however late it is taken); with ``use_sim_time`` it is the node's own
  and its executor calls :meth:`ArmSim._on_trajectory` per message;
- pub ``~/status`` (diagnostic_msgs/DiagnosticStatus): ERROR on a fault (which joint,
  value, limit), OK on a reset, WARN for a malformed message (ignored, no fault);
- srv ``~/reset`` (std_srvs/Trigger): clear a fault.

Tracking: ideal (``tracking_time_constant`` 0: the arm is where it is commanded), or a
first-order lag ``dq/dt = (q_cmd - q) / T``, integrated exactly between publications.

Guard: a setpoint (or a trajectory point, or the cubic between two trajectory points with
velocities) beyond a position limit, a step implying more than the velocity limit, or (with
``check_collisions``, the default) a setpoint or trajectory point in self-collision puts
the arm in a **fault**: it holds its position, reports on
``~/status`` and ignores every ``joint_trajectory`` message until ``~/reset``. The implied
velocity of a setpoint is ``|q - q_prev| / (stamp - stamp_prev)`` against the previous
accepted setpoint (a zero stamp counts as the receive time; when there is no previous
setpoint, or the stamps do not increase, the step must fit into one publication period
``1 / publish_rate``); a trajectory's is ``|q_k+1 - q_k| / (t_k+1 - t_k)`` per segment, and
given velocities are checked too. The tolerance is ``velocity_tolerance`` (relative, default
2 %, for stamp rounding and timer jitter) plus 1e-6 rad/s.

The setpoints a publication step takes are checked together (:func:`setpoint_checks`, one
compiled kernel for the run), with a self-collision distance certificate kept from step to
step instead of a collision check per setpoint; the first flagged setpoint goes through the
one-by-one path, so faults, their messages and what is accepted or ignored are as if each
message were handled alone (``doc/collisions.md``).
"""

import functools
import math
import struct
import sys
import threading

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from cp_ptp_planner.core.compiled import kernel
from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.kinematics import RobotModel
from cp_ptp_planner.core.planner import MAX_DURATION
from cp_ptp_planner.core.settings import ARM_SIM_SPECS
from cp_ptp_planner.core.trajectory import SampledJointTrajectory
from cp_ptp_planner.ros import conversions
from cp_ptp_planner.ros.node_main import run_node, ThreadTimer
from cp_ptp_planner.ros.parameters import declare_arm_sim_parameters, LiveParameters

#: Absolute slack of the velocity guard, rad/s.
VELOCITY_ABS_TOLERANCE = 1e-6
#: Slack of the position guard, rad.
POSITION_TOLERANCE = 1e-9
#: Longest ``time_from_start`` of a trajectory point, seconds (the planner's longest plan).
MAX_TIME_FROM_START = MAX_DURATION
#: Highest ``joint_trajectory`` rate the queue is sized for, Hz (the server's highest
#: ``sampling_rate``).
INTAKE_MAX_RATE = 1000
#: Least time the queue of ``joint_trajectory`` holds at :data:`INTAKE_MAX_RATE`, s: the
#: longest pause of the publication step (a loaded machine) that loses no message.
INTAKE_QUEUE_TIME = 1.0
#: A self-collision certificate that covered fewer setpoints than this is near contact:
#: the next :data:`_PLAIN_CHECKS` setpoints get the plain collision check instead.
_SHORT_CERTIFICATE = 4
_PLAIN_CHECKS = 16


def intake_depth(publish_rate):
    """Depth of the ``joint_trajectory`` queue for a publication step at ``publish_rate``.

    The publication step takes the queued messages: the queue holds every message that
    arrives at :data:`INTAKE_MAX_RATE` in :data:`INTAKE_QUEUE_TIME`, or in two periods
    of the step when that is longer, so a step that is late by up to that loses none
    (1000 messages at the default 250 Hz).

    :param publish_rate: Hz, > 0.
    :returns: the depth, an integer.
    """
    return int(math.ceil(INTAKE_MAX_RATE * max(INTAKE_QUEUE_TIME, 2.0 / publish_rate)))


def _locked(method):
    """Run ``method`` with the node's ``state_lock`` held (callbacks and the timer thread)."""
    @functools.wraps(method)
    def run(self, *args, **kwargs):
        with self.state_lock:
            return method(self, *args, **kwargs)
    return run


#: No self-collision certificate (levers, configuration, margins) for setpoint_checks.
_NO_CERTIFICATE = (np.zeros((0, 0)), np.zeros(0), np.zeros(0))


@kernel('UniTuple(int64, 2)(float64[:, ::1], float64[:, ::1], boolean[::1], float64[::1], '
        'float64[::1], float64, float64, float64[::1], float64[::1], float64[::1], '
        'float64[:, ::1], float64[::1], float64[::1])', error_model='numpy')
def setpoint_checks(qs, qds, given, stamps, previous_q, previous_stamp, period, lower, upper,
                    velocity_limit, levers, q_ref, margins):
    """Check setpoints in order: how many pass the guards, how many a certificate covers.

    The guards of one setpoint ``k``, with the comparisons of ``ArmSim._accept_setpoint``:
    every position finite and inside ``[lower, upper]`` (the limits with their
    tolerance), every given velocity finite and ``|qd| <= velocity_limit``, and the step
    ``|q_k - q_k-1| / dt <= velocity_limit`` with ``dt`` the stamp difference when the
    stamps increase, else ``period`` (``q_-1``, ``stamp_-1``: ``previous_q``,
    ``previous_stamp``).

    The certificate (``levers`` ``(pairs, n)``, its configuration ``q_ref`` and ``margins``
    ``(pairs,)``; an empty ``q_ref`` for none) covers a setpoint when
    ``sum_j levers[p, j] |q_j - q_ref_j| < margins[p]`` for every pair ``p``: then it is
    free of self-collision.

    :param qs: ``(m, n)`` positions.
    :param qds: ``(m, n)`` velocities where ``given`` (anything of ``(m, *)`` otherwise).
    :param given: ``(m,)``, the setpoints that give velocities.
    :param stamps: ``(m,)`` seconds.
    :returns: ``(passed, covered)``: the index of the first setpoint that fails a guard
        (``m`` when none does), and how many of the setpoints before it, from the first
        on, the certificate covers without a gap.
    """
    m, n = qs.shape
    passed = m
    for k in range(m):
        before = previous_q if k == 0 else qs[k - 1]
        t_before = previous_stamp if k == 0 else stamps[k - 1]
        dt = stamps[k] - t_before if stamps[k] > t_before else period
        bad = False
        for j in range(n):
            q = qs[k, j]
            if not np.isfinite(q) or q < lower[j] or q > upper[j] or \
                    abs((q - before[j]) / dt) > velocity_limit[j]:
                bad = True
            elif given[k] and not (np.isfinite(qds[k, j])
                                   and abs(qds[k, j]) <= velocity_limit[j]):
                bad = True
        if bad:
            passed = k
            break
    covered = 0
    if q_ref.size == n:
        for k in range(passed):
            for p in range(levers.shape[0]):
                shrink = 0.0
                for j in range(n):
                    shrink += levers[p, j] * abs(qs[k, j] - q_ref[j])
                if not shrink < margins[p]:
                    return passed, covered
            covered += 1
    return passed, covered


class InterpolatedTrajectory:
    """A joint trajectory given at knots, interpolated like joint_trajectory_controller.

    :param times: ``(M,)`` strictly increasing, seconds from the trajectory's start.
    :param positions: ``(M, n)``.
    :param velocities: ``(M, n)`` (cubic Hermite) or ``None`` (linear).
    """

    def __init__(self, times, positions, velocities=None):
        self.times = np.asarray(times, dtype=float)
        self.positions = np.asarray(positions, dtype=float)
        self.velocities = None if velocities is None else np.asarray(velocities, dtype=float)
        # The cubic Hermite is the core's (accelerations unused here).
        self._hermite = None if velocities is None else SampledJointTrajectory(
            self.times, self.positions, self.velocities, np.zeros_like(self.positions))

    @property
    def duration(self):
        """Time of the last knot, seconds."""
        return float(self.times[-1])

    def sample(self, t):
        """Position and velocity at ``t`` seconds (clamped to the knots, at rest outside).

        :returns: ``(q (n,), qd (n,))``.
        """
        times, p = self.times, self.positions
        if t <= times[0] or times.size == 1:
            return p[0].copy(), np.zeros(p.shape[1])
        if t >= times[-1]:
            return p[-1].copy(), np.zeros(p.shape[1])
        if self._hermite is not None:
            q, qd, _ = self._hermite.sample(t - times[0])
            return q, qd
        k = int(np.searchsorted(times, t, side='right')) - 1
        h = times[k + 1] - times[k]
        u = (t - times[k]) / h
        return p[k] + (p[k + 1] - p[k]) * u, (p[k + 1] - p[k]) / h


class _Fault(Exception):
    """A limit violation: the arm goes into a fault."""

    def __init__(self, message, values):
        super().__init__(message)
        self.values = values


class ArmSim(Node):
    """Simulated arm: follows ``joint_trajectory``, publishes ``joint_states``, guards limits.

    :param node_name: node name.
    :param kwargs: forwarded to ``rclpy.node.Node`` (``context``, ``namespace``,
        ``parameter_overrides``, ...).
    :raises PlanningError: unknown robot, bad ``joint_names`` or ``initial_positions``.
    """

    def __init__(self, *, node_name='arm_sim', **kwargs):
        super().__init__(node_name, **kwargs)
        settings = declare_arm_sim_parameters(self)
        names = list(settings.joint_names) or None
        if settings.urdf_path:
            self.robot = RobotModel.from_urdf(settings.urdf_path, joint_names=names)
        else:
            self.robot = RobotModel.load(settings.robot, joint_names=names)
        self.joint_names = list(self.robot.joint_names)
        self.lower = np.asarray(self.robot.lower, dtype=float)
        self.upper = np.asarray(self.robot.upper, dtype=float)
        self.max_velocity = np.asarray(self.robot.max_velocity, dtype=float)
        self._lower_limit = self.lower - POSITION_TOLERANCE    # what the guard compares to
        self._upper_limit = self.upper + POSITION_TOLERANCE
        self._velocity_limit = (None, None)     # (velocity_tolerance, the limit it gives)
        n = len(self.joint_names)
        initial = np.asarray(settings.initial_positions or self.robot.home, dtype=float)
        if initial.shape != (n,):
            raise InvalidInputError(
                f'initial_positions has {initial.size} values for the {n} joints '
                f'{self.joint_names}')
        outside = np.flatnonzero((initial < self.lower) | (initial > self.upper))
        if outside.size:
            i = int(outside[0])
            raise InvalidInputError(
                f'initial_positions: {self.joint_names[i]} = {initial[i]:.6g} rad is outside '
                f'[{self.lower[i]:.6g}, {self.upper[i]:.6g}] rad')
        self.publish_rate = float(settings.publish_rate)
        # Held by every callback and the publication step: the step runs on its own thread.
        self.state_lock = threading.RLock()
        self.tracking_time_constant = settings.tracking_time_constant
        self.velocity_tolerance = settings.velocity_tolerance
        self.parameters = LiveParameters(self, settings, on_change=self._on_parameters,
                                         specs=ARM_SIM_SPECS)
        self.check_collisions = bool(settings.check_collisions)
        self._collision_scene = None
        self._certificate = None                # see _first_self_collision
        self._certified = 0
        self._plain_checks = 0
        if self.check_collisions:
            if self.robot.has_collision_geometry:
                self._collision_scene = self.robot.collision_scene()
            else:
                self.get_logger().warning(
                    f'check_collisions: {self.robot.name} has no collision geometry '
                    f'({self.robot.collision_geometry.note}); self-collisions are not '
                    'guarded')

        self.position = initial.copy()          # the arm's state
        self.velocity = np.zeros(n)
        self._command = initial.copy()          # commanded position (setpoint / sample)
        self._command_velocity = None           # None: not given, use finite differences
        self._last_setpoint = None              # (q, stamp seconds) of the last command
        self._trajectory = None                 # (start time, InterpolatedTrajectory)
        self._t_state = None
        self.fault = None                       # message of the active fault, or None
        self.ignored_messages = 0

        self.joint_state_pub = self.create_publisher(JointState, 'joint_states', 10)
        self._joint_state = conversions.positions_to_joint_state(
            self.joint_names, 0.0, self.position, self.velocity)
        self._at_rest = None                    # see _publish_at_rest
        self._state_bytes = self._joint_state_template()
        self.status_pub = self.create_publisher(DiagnosticStatus, '~/status', 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._setpoint_reader = conversions.SetpointCdrReader(self.joint_names)
        #: The node of ``joint_trajectory`` (``<name>_intake``) that no executor spins, or
        #: ``None`` (``use_sim_time``: the subscription is this node's).
        self.intake_node = None
        depth = intake_depth(self.publish_rate)
        if self.get_parameter('use_sim_time').value:
            # ROS time may stand still or jump: an rclpy timer on the node's clock, and
            # the messages in callbacks of the node's executor.
            self.trajectory_sub = self.create_subscription(
                JointTrajectory, 'joint_trajectory', self._on_trajectory, depth, raw=True)
            self.timer = self.create_timer(1.0 / self.publish_rate, self._on_timer)
        else:
            # The messages wait in the queue of a subscription no executor spins and the
            # publication step takes them (no wake-up per message); the name resolved
            # here, so the node's remaps apply.
            self.intake_node = Node(
                f'{self.get_name()}_intake', namespace=self.get_namespace(),
                context=self.context, use_global_arguments=False,
                start_parameter_services=False, enable_rosout=False,
                cli_args=['--ros-args', '-r', 'joint_trajectory:='
                          f'{self.resolve_topic_name("joint_trajectory")}'])
            self.trajectory_sub = self.intake_node.create_subscription(
                JointTrajectory, 'joint_trajectory', self._on_trajectory, depth, raw=True)
            # The system clock: a thread sleeping to absolute deadlines costs a fraction
            # of an rclpy timer's executor wake-ups. It holds state_lock for each step.
            self.timer = ThreadTimer(1.0 / self.publish_rate, self._publication_step,
                                     self.context, lock=self.state_lock,
                                     logger=self.get_logger(),
                                     name=f'{self.get_name()}_joint_states')
        self.get_logger().info(
            f'{getattr(self.robot, "name", settings.robot)} with {n} joints, joint_states at '
            f'{self.publish_rate:g} Hz, tracking '
            + ('ideal' if self.tracking_time_constant == 0.0
               else f'with a {self.tracking_time_constant:g} s lag'))

    # ------------------------------------------------------------------ parameters

    @_locked
    def _on_parameters(self, settings, names):
        self.tracking_time_constant = settings.tracking_time_constant
        self.velocity_tolerance = settings.velocity_tolerance

    # ------------------------------------------------------------------ helpers

    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _report(self, level, message, values=None):
        self.status_pub.publish(conversions.status_msg(
            level, self.get_name(), message, values or {},
            hardware_id=str(getattr(self.robot, 'name', ''))))
        # rclpy's logger wants one severity per call site: one line per level.
        if level == 'ERROR':
            self.get_logger().error(message)
        elif level == 'WARN':
            self.get_logger().warning(message)
        else:
            self.get_logger().info(message)

    def _check_positions(self, positions, what):
        if np.ndim(positions) == 1 and not (
                (positions < self._lower_limit) | (positions > self._upper_limit)).any():
            return      # a setpoint inside the limits (the same comparisons as below)
        for k, q in enumerate(np.atleast_2d(positions)):
            for bound, name, bad in ((self.lower, 'lower', q < self._lower_limit),
                                     (self.upper, 'upper', q > self._upper_limit)):
                if bad.any():
                    i = int(np.flatnonzero(bad)[0])
                    where = what if np.ndim(positions) == 1 else f'{what} point {k}'
                    raise _Fault(
                        f'{where}: {self.joint_names[i]} = {q[i]:.6g} rad is beyond its {name} '
                        f'position limit {bound[i]:.6g} rad',
                        {'joint': self.joint_names[i], 'value': q[i], 'limit': bound[i],
                         'violation': f'{name} position limit'})

    def _check_self_collision(self, positions, what):
        if self._collision_scene is None:
            return
        if np.ndim(positions) == 1 and not self._collision_scene.in_collision(positions):
            return      # a setpoint clear of itself (the same test as below)
        for k, q in enumerate(np.atleast_2d(positions)):
            if self._collision_scene.in_collision(q):
                pairs = self._collision_scene.collisions(q)
                a, b = pairs[0] if pairs else ('?', '?')
                where = what if np.ndim(positions) == 1 else f'{what} point {k}'
                raise _Fault(
                    f"{where}: links '{a}' and '{b}' would collide (self-collision)",
                    {'pair': f'{a}, {b}', 'violation': 'self-collision'})

    def _velocity_limits(self):
        """Return the velocity guard's limits, rad/s, for the current ``velocity_tolerance``."""
        tolerance = self.velocity_tolerance
        if self._velocity_limit[0] != tolerance:     # computed once per tolerance
            self._velocity_limit = (tolerance, self.max_velocity * (1.0 + tolerance)
                                    + VELOCITY_ABS_TOLERANCE)
        return self._velocity_limit[1]

    def _check_velocity(self, velocity, what, dt=None):
        bad = np.abs(velocity) > self._velocity_limits()
        if bad.any():
            i = int(np.argmax(np.abs(velocity) / self.max_velocity))
            over = f' over {dt:.6g} s' if dt is not None else ''
            raise _Fault(
                f'{what}: {self.joint_names[i]} would move at {abs(velocity[i]):.6g} rad/s'
                f'{over}, beyond its velocity limit {self.max_velocity[i]:.6g} rad/s',
                {'joint': self.joint_names[i], 'value': abs(velocity[i]),
                 'limit': self.max_velocity[i], 'violation': 'velocity limit'})

    def _velocities(self, msg):
        """Velocities of every point in the arm's joint order, or ``None`` if any lacks them.

        Every point that gives velocities is checked (count and NaN/Inf), also when another
        point gives none and the trajectory is interpolated linearly.
        """
        names = list(msg.joint_names)
        order = [names.index(n) for n in self.joint_names]
        rows = []
        for k, point in enumerate(msg.points):
            if len(point.velocities) == 0:
                continue
            rows.append(conversions.point_values(point.velocities, k, names,
                                                 'velocity')[order])
        return np.array(rows) if len(rows) == len(msg.points) else None

    @staticmethod
    def _check_times(msg):
        """Refuse ``time_from_start`` values no trajectory has (``InvalidInputError``)."""
        for k, point in enumerate(msg.points):
            d = point.time_from_start
            if d.nanosec >= 1_000_000_000:
                raise InvalidInputError(
                    f'joint trajectory point {k} has time_from_start.nanosec {d.nanosec}, '
                    'outside [0, 1e9)')
            if d.sec + d.nanosec * 1e-9 > MAX_TIME_FROM_START:
                raise InvalidInputError(
                    f'joint trajectory point {k} has time_from_start '
                    f'{d.sec + d.nanosec * 1e-9:.6g} s, more than the '
                    f'{MAX_TIME_FROM_START:g} s arm_sim follows')

    def _enter_fault(self, fault):
        self.fault = str(fault)
        self._trajectory = None
        self._command = self.position.copy()
        self._command_velocity = None
        values = dict(fault.values)
        values['position'] = self.position
        self._report('ERROR', f'fault, holding position: {fault}; call ~/reset to clear',
                     values)

    # ------------------------------------------------------------------ callbacks

    @_locked
    def _on_trajectory(self, msg):
        """Handle one ``joint_trajectory`` message received now (callback, hand-over).

        The subscription's callback with ``use_sim_time`` (serialized messages, read like
        the queued ones by :meth:`_take_trajectory`).

        :param msg: a ``JointTrajectory``, or its serialized bytes.
        """
        if isinstance(msg, bytes):
            self._take_trajectory(msg, self._now())
        else:
            self._handle_trajectory(msg, self._now())

    def _take_queued(self):
        """Handle every queued ``joint_trajectory`` message, oldest first (lock held).

        Each counts as received at its DDS reception time (the system clock, as the node
        clock without ``use_sim_time``), or now when the middleware gives none.
        """
        sub = self.trajectory_sub
        messages = []
        with sub.handle:
            take = sub.handle.take_message
            while True:
                taken = take(sub.msg_type, True)
                if taken is None:
                    break
                data, info = taken
                received = info.get('received_timestamp', 0)
                messages.append((data, received * 1e-9 if received > 0 else self._now()))
        if messages:
            self._take_messages(messages)

    def _take_messages(self, messages):
        """Handle serialized ``joint_trajectory`` messages, oldest first (lock held).

        Each run of consecutive setpoints of the stream's form is checked together
        (:meth:`_accept_setpoints`); the first of a run that any check flags, and every
        other message, is handled alone as :meth:`_take_trajectory` handles it (each
        message read once), so a fault names the same setpoint with the same message, the
        setpoints before it are accepted and those after it ignored (counted).

        :param messages: list of ``(data, received seconds)``.
        """
        k, count = 0, len(messages)
        # each read once, up front (reading changes nothing); None: not a setpoint
        read = self._setpoint_reader.read
        setpoints = [read(data) for data, _ in messages] if self.fault is None else None
        while k < count:
            if self.fault is not None:
                for data, received in messages[k:]:
                    self._take_trajectory(data, received)       # ignored, counted
                return
            end = k
            while end < count and setpoints[end] is not None:
                end += 1
            accepted = self._accept_setpoints(
                setpoints[k:end], [received for _, received in messages[k:end]]) \
                if end > k else 0
            k += accepted
            if k < count:
                self._take_read(*messages[k], setpoints[k])
                k += 1

    def _take_trajectory(self, data, received):
        """Handle one serialized ``joint_trajectory`` message received at ``received`` (s).

        A one-point setpoint naming the joints in the node's order is read from its bytes
        (:class:`~cp_ptp_planner.ros.conversions.SetpointCdrReader`) and goes to the
        setpoint's checks directly; anything else (or non-finite values, for the WARN
        that names them) is deserialized and handled in full, the same way.
        """
        self._take_read(data, received,
                        None if self.fault is not None else self._setpoint_reader.read(data))

    def _take_read(self, data, received, setpoint):
        """Handle one ``joint_trajectory`` message with what its reading gave (see above).

        :param setpoint: what the setpoint reader read from ``data``, or ``None`` (not a
            setpoint, or in fault): deserialized and handled in full.
        """
        if setpoint is None:
            self._handle_trajectory(deserialize_message(data, JointTrajectory), received)
            return
        stamp, q, qd = setpoint
        if not (np.isfinite(q).all() and (qd is None or np.isfinite(qd).all())):
            self._handle_trajectory(deserialize_message(data, JointTrajectory), received)
            return
        try:
            self._accept_setpoint(q, qd, stamp if stamp > 0.0 else received)
        except _Fault as fault:
            self._enter_fault(fault)

    def _handle_trajectory(self, msg, now):
        """Handle one ``JointTrajectory`` received at ``now`` (s; lock held)."""
        if self.fault is not None:
            self.ignored_messages += 1
            self.get_logger().warning(f'in fault, ignoring joint_trajectory: {self.fault}',
                                      throttle_duration_sec=2.0)
            return
        try:
            points, times = conversions.joint_trajectory_to_waypoints(msg, self.joint_names)
            velocities = self._velocities(msg)
            self._check_times(msg)
        except InvalidInputError as e:
            self.ignored_messages += 1
            self._report('WARN', f'ignored joint_trajectory: {e}')
            return
        stamp = conversions.time_to_seconds(msg.header.stamp)
        try:
            if points.shape[0] == 1 and times is None:
                self._accept_setpoint(points[0], None if velocities is None else velocities[0],
                                      stamp if stamp > 0.0 else now)
            elif times is None:
                self.ignored_messages += 1
                self._report('WARN', 'ignored joint_trajectory: a trajectory of '
                             f'{points.shape[0]} points needs increasing time_from_start')
            else:
                self._accept_trajectory(points, velocities, times,
                                        stamp if stamp > now else now)
        except _Fault as fault:
            self._enter_fault(fault)

    def _accept_setpoints(self, setpoints, received):
        """Check and accept the longest leading run of ``setpoints`` that passes every guard.

        The checks of :meth:`_accept_setpoint` (finite values, position limits, given
        velocities, the step against the previous setpoint, self-collision) with the same
        comparisons, all the setpoints in one call of :func:`setpoint_checks`, so a
        setpoint accepted here is one :meth:`_accept_setpoint` accepts. The state becomes
        that of the last one accepted. The first flagged setpoint is left to the caller
        (one by one: the fault, or the WARN of a non-finite value).

        :param setpoints: ``(stamp seconds, q (n,), qd (n,) or None)`` as
            :class:`~cp_ptp_planner.ros.conversions.SetpointCdrReader` reads them.
        :param received: the reception time of each, seconds (for a zero stamp).
        :returns: how many were accepted (a leading count).
        """
        qs = np.array([q for _, q, _ in setpoints], dtype=float)
        given = np.array([qd is not None for _, _, qd in setpoints])
        # (the positions stand in for velocities not given: never compared)
        qds = np.array([q if qd is None else qd for _, q, qd in setpoints],
                       dtype=float) if given.any() else qs
        stamps = np.array([stamp if stamp > 0.0 else r
                           for (stamp, _, _), r in zip(setpoints, received)])
        # The step of the first against the last accepted setpoint (the command when there
        # is none: an infinite stamp, so the step must fit into one period).
        reference = self._last_setpoint
        previous_q, previous_stamp = (reference if reference is not None
                                      else (self._command, math.inf))
        limits = (1.0 / self.publish_rate, self._lower_limit, self._upper_limit,
                  self._velocity_limits())

        def checks(i, certificate):
            # rows from i on, the one before (or the reference) as their previous
            q_before, t_before = (previous_q, previous_stamp) if i == 0 else \
                (qs[i - 1], stamps[i - 1])
            return setpoint_checks(qs[i:], qds[i:], given[i:], stamps[i:], q_before,
                                   float(t_before), *limits, *certificate)

        scene = self._collision_scene
        accepted, covered = checks(0, self._certificate_arrays())
        if scene is not None and covered < accepted:
            accepted = self._first_self_collision(qs, covered, accepted, checks)
        if accepted:
            _, _, qd = setpoints[accepted - 1]
            self._trajectory = None
            self._command = qs[accepted - 1].copy()
            self._command_velocity = None if qd is None else np.array(qd, dtype=float)
            self._last_setpoint = (self._command.copy(), float(stamps[accepted - 1]))
        return accepted

    def _certificate_arrays(self):
        """Return the self-collision certificate as :func:`setpoint_checks` takes it."""
        if self._collision_scene is None or self._certificate is None:
            return _NO_CERTIFICATE
        q_ref, margins, levers = self._certificate
        return levers, q_ref, margins

    def _first_self_collision(self, qs, i, count, checks):
        """Index of the first of ``qs[i:count]`` in self-collision, or ``count``.

        A distance certificate (:meth:`CollisionScene.certificate
        <cp_ptp_planner.core.collision.CollisionScene.certificate>`), kept from step to
        step, proves the setpoints near the configuration where it was computed free
        (:func:`setpoint_checks` counts them); a setpoint it does not cover gets a new one
        (its distances also prove it free), or, within the certificate's reserve of
        contact, the collision check of :meth:`_check_self_collision`, which decides.
        Where certificates cover fewer than :data:`_SHORT_CERTIFICATE` setpoints (near
        contact, distances cost more than the checks they save), the next
        :data:`_PLAIN_CHECKS` setpoints get the plain check.

        :param qs: ``(m, n)`` setpoints; those before ``i`` are covered.
        :param i: the first not covered by the current certificate.
        :param count: how many passed the other checks.
        :param checks: ``checks(i, certificate arrays)`` of :meth:`_accept_setpoints`.
        """
        scene = self._collision_scene
        self._certified += i
        while i < count:
            if self._plain_checks > 0:
                if scene.in_collision(qs[i]):
                    return i
                self._plain_checks -= 1
                i += 1
                continue
            if self._certificate is not None and self._certified < _SHORT_CERTIFICATE:
                self._certificate = None
                self._plain_checks = _PLAIN_CHECKS
                continue
            self._certificate = scene.certificate(qs[i])
            self._certified = 1
            if self._certificate is None:
                if scene.in_collision(qs[i]):
                    return i
                self._plain_checks = _PLAIN_CHECKS
                i += 1
                continue
            i += 1
            if i < count:
                _, covered = checks(i, self._certificate_arrays())
                covered = min(covered, count - i)
                self._certified += covered
                i += covered
        return count

    def _accept_setpoint(self, q, qd, stamp):
        self._check_positions(q, 'setpoint')
        self._check_self_collision(q, 'setpoint')
        if qd is not None:
            self._check_velocity(qd, 'setpoint velocity')
        reference = self._last_setpoint
        if reference is not None and stamp > reference[1]:
            ref_q, dt = reference[0], stamp - reference[1]
        else:
            ref_q = reference[0] if reference is not None else self._command
            dt = 1.0 / self.publish_rate
        self._check_velocity((q - ref_q) / dt, 'setpoint step', dt)
        self._trajectory = None
        self._command = np.array(q, dtype=float)
        self._command_velocity = None if qd is None else np.array(qd, dtype=float)
        self._last_setpoint = (self._command.copy(), stamp)

    def _accept_trajectory(self, points, velocities, times, start):
        self._check_positions(points, 'trajectory')
        self._check_self_collision(points, 'trajectory')
        if velocities is not None:
            for k, v in enumerate(velocities):
                self._check_velocity(v, f'trajectory point {k} velocity')
        if times[0] > 0.0:
            # Like joint_trajectory_controller: start from the current command at rest.
            times = np.concatenate([[0.0], times])
            points = np.vstack([self._command, points])
            if velocities is not None:
                velocities = np.vstack([np.zeros(len(self.joint_names)), velocities])
        else:
            self._check_velocity((points[0] - self._command) * self.publish_rate,
                                 'trajectory point 0 (a jump from the current command)',
                                 1.0 / self.publish_rate)
        for k in range(1, times.size):
            dt = times[k] - times[k - 1]
            self._check_velocity((points[k] - points[k - 1]) / dt,
                                 f'trajectory segment {k - 1}-{k}', dt)
        if velocities is not None:
            self._check_cubic(times, points, velocities)
        self._trajectory = (start, InterpolatedTrajectory(times, points, velocities))

    def _check_cubic(self, times, points, velocities):
        """Fault when a cubic Hermite segment leaves the position limits between its points.

        Velocities at the points let the cubic overshoot them (e.g. two points at the same
        position with velocities of opposite sign): the extrema of each segment, where
        ``dq/du = 0`` for ``u`` in ``(0, 1)``, are checked like the points.
        """
        h = np.diff(times)[:, None]
        p0, p1 = points[:-1], points[1:]
        m0, m1 = velocities[:-1] * h, velocities[1:] * h
        # q(u) = a u^3 + b u^2 + m0 u + p0, u in [0, 1]
        a = 2.0 * p0 + m0 - 2.0 * p1 + m1
        b = -3.0 * p0 - 2.0 * m0 + 3.0 * p1 - m1
        low, high = np.minimum(p0, p1), np.maximum(p0, p1)
        with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
            disc = 4.0 * b * b - 12.0 * a * m0
            sq = np.sqrt(np.maximum(disc, 0.0))
            quadratic = a != 0.0
            roots = (np.where(quadratic, (-2.0 * b + sq) / (6.0 * a), -m0 / (2.0 * b)),
                     np.where(quadratic, (-2.0 * b - sq) / (6.0 * a), -m0 / (2.0 * b)))
            for u in roots:
                inside = np.isfinite(u) & (u > 0.0) & (u < 1.0) & (~quadratic | (disc >= 0.0))
                u = np.where(inside, u, 0.0)
                q = ((a * u + b) * u + m0) * u + p0
                low = np.where(inside, np.minimum(low, q), low)
                high = np.where(inside, np.maximum(high, q), high)
        for extreme, bound, name, bad in (
                (high, self.upper, 'upper', high > self.upper + POSITION_TOLERANCE),
                (low, self.lower, 'lower', low < self.lower - POSITION_TOLERANCE)):
            if bad.any():
                k, i = (int(v) for v in np.argwhere(bad)[0])
                raise _Fault(
                    f'trajectory segment {k}-{k + 1}: {self.joint_names[i]} would reach '
                    f'{extreme[k, i]:.6g} rad between the points (the cubic through their '
                    f'velocities), beyond its {name} position limit {bound[i]:.6g} rad',
                    {'joint': self.joint_names[i], 'value': extreme[k, i], 'limit': bound[i],
                     'violation': f'{name} position limit'})

    @_locked
    def _on_reset(self, request, response):
        if self.fault is None:
            response.success = True
            response.message = 'not in fault; nothing to reset'
            return response
        cleared = self.fault
        self.fault = None
        self._last_setpoint = None
        self._command = self.position.copy()
        self._command_velocity = None
        self._report('OK', f'fault cleared by ~/reset (was: {cleared}); following '
                     'joint_trajectory again', {'ignored_messages': self.ignored_messages})
        self.ignored_messages = 0
        response.success = True
        response.message = f'fault cleared: {cleared}'
        return response

    def _on_timer(self):
        """One publication step with ``state_lock`` held (the rclpy timer, tests)."""
        with self.state_lock:
            self._publication_step()

    def _publication_step(self):
        """Take the queued messages, advance the arm to now, publish ``joint_states``.

        Call with ``state_lock`` held.
        """
        if self.intake_node is not None:
            self._take_queued()
        # The node clock's time in ns (what get_clock().now().nanoseconds gives, sim time
        # included, without building a Time).
        stamp_ns = self.get_clock().handle.get_now().nanoseconds
        if self._publish_at_rest(stamp_ns):
            return
        now = stamp_ns * 1e-9
        # Integer nanoseconds: float seconds since the epoch only resolve ~0.2 us.
        dt = 1.0 / self.publish_rate if self._t_state is None else \
            max(stamp_ns - self._t_state, 0) * 1e-9
        self._t_state = stamp_ns
        if self._trajectory is not None:
            start, trajectory = self._trajectory
            q, qd = trajectory.sample(now - start)
            self._command, self._command_velocity = q, qd
            self._last_setpoint = (q.copy(), now)
            if now - start >= trajectory.duration:
                self._trajectory = None
        previous, previous_velocity = self.position, self.velocity
        tc = self.tracking_time_constant
        if tc <= 0.0:
            self.position = self._command.copy()
            if self._command_velocity is not None:
                self.velocity = self._command_velocity.copy()
            elif dt > 0.0:
                self.velocity = (self.position - previous) / dt
        else:
            alpha = 1.0 - math.exp(-dt / tc)
            self.position = previous + (self._command - previous) * alpha
            self.velocity = (self._command - self.position) / tc
        # One message, refilled: publish() serialises it, so later changes do not reach
        # a message already sent (a new JointState per tick costs half the tick). With
        # the serialized template (see _joint_state_template) the values are written
        # into its bytes instead and the bytes are sent (no message conversion).
        msg = self._joint_state
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        if self._state_bytes is not None:
            template, position, velocity = self._state_bytes
            struct.pack_into('<iI', template, 4, sec, nanosec)
            position[:] = self.position
            velocity[:] = self.velocity
            data = bytes(template)
        else:
            msg.position = self.position.tolist()
            msg.velocity = self.velocity.tolist()
            data = None
        self._at_rest = None
        # (== and all: np.array_equal of these same-shape arrays, at half its cost)
        if self._trajectory is None and (self.position == previous).all() \
                and (self.velocity == previous_velocity).all() \
                and (tc <= 0.0 or (self.position == self._command).all()):
            # Two steps alike that no dt changes: at rest until the state is replaced.
            data = serialize_message(msg) if data is None else data
            if data[:2] == b'\x00\x01':      # little-endian CDR: the stamp at bytes 4-11
                self._at_rest = ((self._command, self._command_velocity, self.position,
                                  self.velocity, tc), bytearray(data))
                self.joint_state_pub.publish(data)
                return
        self.joint_state_pub.publish(msg if data is None else data)

    def _joint_state_template(self):
        """Return the serialized ``joint_states`` message, for values written into its bytes.

        The names never change, so the message's layout is fixed
        (:func:`~cp_ptp_planner.ros.conversions.joint_state_layout`): the stamp at bytes
        4-11, the positions and the velocities ``n`` little-endian doubles each at fixed
        offsets.

        :returns: ``(bytearray, positions view, velocities view)`` (float64 views into the
            bytes), or ``None`` when the layout is not known (then each step fills the
            message and publishes it).
        """
        layout = conversions.joint_state_layout(self.joint_names)
        if layout is None:
            return None
        template = bytearray(layout.template)
        return (template, np.frombuffer(template, '<f8', layout.count, layout.position),
                np.frombuffer(template, '<f8', layout.count, layout.velocity))

    def _publish_at_rest(self, stamp_ns):
        """Publish the message of a still arm with ``stamp_ns``; ``False`` when not at rest.

        At rest (no trajectory, the last two steps gave the same positions and velocities,
        and with a tracking lag the arm at its command, so the step's ``dt`` changes
        nothing) a step would refill the message with the same values: then the message
        serialised at the start of the rest is sent again with the stamp written into its
        bytes (a few microseconds instead of the whole step). Any new command, trajectory,
        state or ``tracking_time_constant`` (each assigns a new object or value, compared
        by identity) ends the rest.
        """
        rest = self._at_rest
        if rest is None or self._trajectory is not None:
            return False
        key, data = rest
        if not (key[0] is self._command and key[1] is self._command_velocity
                and key[2] is self.position and key[3] is self.velocity
                and key[4] == self.tracking_time_constant):
            self._at_rest = None
            return False
        self._t_state = stamp_ns
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        struct.pack_into('<iI', data, 4, sec, nanosec)
        self.joint_state_pub.publish(bytes(data))
        return True

    def destroy_node(self):
        """Stop the publication thread (if any), destroy the intake node, then the node."""
        if isinstance(self.timer, ThreadTimer):
            self.timer.destroy()
        if self.intake_node is not None:
            with self.state_lock:
                self.intake_node.destroy_node()
        return super().destroy_node()


def main(args=None):
    """Run the ``arm_sim`` node until Ctrl-C or shutdown; exit status."""
    return run_node(ArmSim, 'arm_sim', args)


if __name__ == '__main__':
    sys.exit(main())
