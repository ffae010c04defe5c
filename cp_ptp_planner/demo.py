"""The showcase behind ``make demo``: both nodes in one process, driven through ROS.

``trajectory_server`` and ``arm_sim`` run in one ``MultiThreadedExecutor``; a
:class:`~cp_ptp_planner.client.MotionClient` (in a context of its own) uses them the way a
script would: it sends each request on ``trajectory_server/ptp``, ``.../ptp_pose``,
``.../lin``, ``.../circ``, ``.../spline``, ``.../go_home`` or ``.../move_lin``, changes
parameters through the parameter service (``ros2 param set``), and waits for each motion's
statuses; the demo also records ``.../planned_trajectory``, ``joint_trajectory`` and
``joint_states`` on the client's node to measure every motion.

The program (every pose is derived from the robot's home pose, so it works for the UR5 and
the Panda): PTP in the three sync modes with both profiles, a PTP whose speed override
(``.../speed_override``) goes to 0.5, 0 and back to 1 while it moves, PTP to a pose, PTP against
LIN between the same poses, a CIRC over 240 degrees, a Hermite spline, a Bezier spline with
``tau`` 1 and 1.3, a fast LIN with a large reorientation that the server slows down
for the joint limits, and a blended program (``~/lin_path`` round a rectangle with
``blend_radius`` 3 cm; plotted against the same program with exact stops, the blend
spheres drawn). One progress line per motion, then a summary table; the plots go to
``--out``. The exit status is 1 if any motion failed, 0 otherwise.

Usage::

    python -m cp_ptp_planner.demo [--robot ur5|panda] [--out out] [--short]
                                  [--summary-json FILE]
"""

import argparse
from dataclasses import dataclass, field
import json
import math
import os
import sys
import threading
import time

import numpy as np
import pinocchio as pin
import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.logging import LoggingSeverity
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from cp_ptp_planner import plotting
from cp_ptp_planner.client import MotionClient
from cp_ptp_planner.core.errors import PlanningError
from cp_ptp_planner.core.kinematics import RobotModel
from cp_ptp_planner.core.paths import BezierSplinePath, CirclePath, HermiteSplinePath
from cp_ptp_planner.ros.conversions import joint_state_to_positions, status_values
from cp_ptp_planner.ros.node_main import freeze_start_up_heap, SpinThread

#: Seconds to wait for a request to be accepted and for interfaces to appear.
ACCEPT_TIMEOUT = 30.0
#: Extra seconds (beyond the planned duration) to wait for a motion to finish.
FINISH_MARGIN = 30.0
#: After ``finished``: the setpoint stream counts as ended after this long without one, s.
QUIET_TIME = 0.15
QUIET_TIMEOUT = 3.0
#: The arm counts as arrived when every joint is this close to the goal, rad.
ARRIVAL_TOLERANCE = 1e-4
ARRIVAL_TIMEOUT = 5.0
#: Samples of the reference path of CIRC and splines (chord error below 0.1 um).
REFERENCE_SAMPLES = 4000
#: A peak above ``1 + LIMIT_TOLERANCE`` times a limit counts as a failure.
LIMIT_TOLERANCE = 1e-6
#: How long the override step stands still at override 0 before it continues, s.
OVERRIDE_PAUSE = 0.6
#: Radius of the fly-by spheres of the blended program, m.
BLEND_RADIUS = 0.03

SERVER = 'trajectory_server'


# ----------------------------------------------------------------------------- program


@dataclass
class Step:
    """One motion of the showcase program.

    :param label: name in the progress line and the summary table.
    :param kind: ``'ptp'`` (joint goal), ``'ptp_pose'``, ``'lin'``, ``'circ'``,
        ``'spline'`` (topics) or ``'go_home'``, ``'move_lin'`` (services).
    :param target: joint goal ``(n,)``, a ``pin.SE3``, ``(via (3,), pin.SE3)`` for CIRC or
        a list of ``pin.SE3`` for a spline.
    :param params: parameters to set on the server before the motion.
    :param tag: key under which the result is kept for the plots.
    :param expect_slowdown: the motion is meant to be slowed down for the joint limits.
    :param overrides: ``((progress, override), ...)`` for a ``'ptp'`` step: each speed
        override is sent when the motion has covered ``progress`` of its joint-space line
        (after an override 0, once it stood still for :data:`OVERRIDE_PAUSE`); the
        override is back at 1 when the step ends.
    """

    label: str
    kind: str
    target: object = None
    params: dict = field(default_factory=dict)
    tag: str = None
    expect_slowdown: bool = False
    overrides: tuple = ()


def _rz(angle):
    return pin.exp3(np.array([0.0, 0.0, angle]))


def _offset(pose, dx, dy, dz, rotation=None):
    """Pose translated in the base frame (and optionally rotated about the base z axis)."""
    rot = pose.rotation if rotation is None else rotation @ pose.rotation
    return pin.SE3(rot.copy(), pose.translation + np.array([dx, dy, dz]))


def _about_base_z(pose, angle, dz=0.0):
    """Pose turned about the base z axis by ``angle`` (rad), then raised by ``dz`` (m)."""
    rot = _rz(angle)
    return pin.SE3(rot @ pose.rotation, rot @ pose.translation + np.array([0.0, 0.0, dz]))


def joint_goal(robot):
    """Pick a joint goal away from home with a different distance for every joint.

    :param robot: the robot model.
    :returns: ``(n,)`` configuration inside the limits.
    """
    steps = np.array([0.9, 0.35, -0.5, 0.45, 0.7, -0.6, 0.8, -0.4])
    n = len(robot.joint_names)
    d = np.resize(steps, n)
    goal = robot.home + d
    margin = 0.05
    return np.clip(goal, robot.lower + margin, robot.upper - margin)


def circle_points(start, radius=0.08, arc_degrees=240.0):
    """Via and goal of a horizontal CIRC from ``start`` over ``arc_degrees``.

    :param start: start pose; the circle lies in the horizontal plane through it, its
        centre ``radius`` in +x from the start.
    :param radius: m.
    :param arc_degrees: the arc from start to goal, > 180 to show a long arc.
    :returns: ``(via (3,), goal pin.SE3, centre (3,))``.
    """
    center = start.translation + np.array([radius, 0.0, 0.0])
    phi0 = math.pi
    phi_via = phi0 + math.radians(arc_degrees) / 2.0
    phi_goal = phi0 + math.radians(arc_degrees)

    def point(phi):
        return center + radius * np.array([math.cos(phi), math.sin(phi), 0.0])

    goal = pin.SE3(start.rotation.copy(), point(phi_goal))
    return point(phi_via), goal, center


def build_program(robot, short=False):
    """Build the showcase program for ``robot``, every pose derived from its home pose.

    :param robot: the robot model (``home``, ``fk``).
    :param short: the reduced program of the test suite (one PTP profile, fewer returns).
    :returns: list of :class:`Step`.
    """
    home_pose = robot.fk(robot.home)
    goal_q = joint_goal(robot)
    steps = [Step('go_home (service)', 'go_home', params={
        'ptp.profile': 'trapezoid', 'ptp.sync': 'sync'})]
    profiles = ('trapezoid',) if short else ('trapezoid', 'sine')
    for profile in profiles:
        for sync in ('async', 'sync', 'full'):
            steps.append(Step(f'PTP {sync} {profile}', 'ptp', goal_q,
                              params={'ptp.profile': profile, 'ptp.sync': sync},
                              tag=f'sync:{profile}:{sync}'))
            steps.append(Step('go_home (service)', 'go_home',
                              params={'ptp.profile': 'trapezoid', 'ptp.sync': 'sync'}))
    steps += [Step('PTP, override 0.5 / 0 / 1', 'ptp', goal_q,
                   params={'ptp.sync': 'full', 'ptp.velocity_scaling': 0.2}, tag='override',
                   overrides=((0.15, 0.5), (0.45, 0.0), (0.0, 1.0))),
              Step('go_home (service)', 'go_home',
                   params={'ptp.sync': 'sync', 'ptp.velocity_scaling': 1.0})]
    # P1 and P2: the home pose turned about the base z axis by -/+0.5 rad (what the first
    # joint does), 8 cm apart in height: a PTP between them swings around the base, a LIN
    # cuts straight across.
    p1 = _about_base_z(home_pose, -0.5, -0.04)
    p2 = _about_base_z(home_pose, 0.5, 0.04)
    steps += [
        Step('PTP to pose P1', 'ptp_pose', p1, tag='p1'),
        Step('PTP full P1 -> P2 (pose)', 'ptp_pose', p2, params={'ptp.sync': 'full'},
             tag='ptp_p1_p2'),
        Step('LIN back to P1 (service)', 'move_lin', p1, params={'ptp.sync': 'sync'}),
        Step('LIN P1 -> P2', 'lin', p2, tag='lin_p1_p2'),
    ]
    via, circ_goal, _ = circle_points(p2)
    steps.append(Step('CIRC 240 deg', 'circ', (via, circ_goal), tag='circ'))
    s0 = circ_goal
    # A horizontal zigzag (as in the lecture's tau figure).
    spline_points = [_offset(s0, 0.06, -0.06, 0.0), _offset(s0, 0.0, -0.12, 0.0),
                     _offset(s0, 0.06, -0.18, 0.0), _offset(s0, 0.0, -0.24, 0.0)]
    steps.append(Step('Hermite spline', 'spline', spline_points,
                      params={'spline.kind': 'hermite'}, tag='hermite'))
    for tau in (1.0, 1.3):
        steps.append(Step('LIN to spline start (service)', 'move_lin', s0))
        steps.append(Step(f'Bezier spline tau {tau:g}', 'spline', spline_points,
                          params={'spline.kind': 'bezier', 'spline.tau': tau},
                          tag=f'bezier:{tau:g}'))
    last = spline_points[-1]
    fast = _offset(last, -0.06, 0.08, 0.0, _rz(math.pi / 2))
    steps.append(Step('fast LIN, 90 deg turn', 'lin', fast, params={
        'cartesian.max_velocity': 2.0, 'cartesian.max_acceleration': 20.0,
        'cartesian.max_angular_velocity': 10.0, 'cartesian.max_angular_acceleration': 100.0},
        tag='slowed', expect_slowdown=True))
    steps.append(Step('go_home (service)', 'go_home', params={
        'cartesian.max_velocity': 0.25, 'cartesian.max_acceleration': 1.0,
        'cartesian.max_angular_velocity': 1.0, 'cartesian.max_angular_acceleration': 2.0}))
    # A blended program: LIN round a rectangle in the plane of the home pose, flying by
    # the corners (spheres of BLEND_RADIUS), back to the start corner.
    steps.append(Step(f'LIN path, blended {100 * BLEND_RADIUS:g} cm', 'lin_path',
                      blended_program(home_pose), params={'blend_radius': BLEND_RADIUS},
                      tag='blended'))
    steps.append(Step('go_home (service)', 'go_home', params={'blend_radius': 0.0}))
    return steps


def blended_program(home_pose):
    """Return the corners of the demo's blended LIN program (a rectangle from home).

    :param home_pose: the robot's home TCP pose.
    :returns: list of ``pin.SE3`` (the last one back at the start).
    """
    corners = ((0.0, -0.16, 0.0), (0.0, -0.16, -0.1), (0.0, 0.0, -0.1), (0.0, 0.0, 0.0))
    return [_offset(home_pose, *c) for c in corners]


# ----------------------------------------------------------------------------- measures


def polyline_distance(points, polyline):
    """Distance of every point to a polyline (the nearest of its segments).

    :param points: ``(M, 3)``.
    :param polyline: ``(K, 3)``, ``K >= 1``.
    :returns: ``(M,)`` distances, m.
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    line = np.atleast_2d(np.asarray(polyline, dtype=float))
    if len(line) == 1:
        return np.linalg.norm(points - line[0], axis=1)
    a, b = line[:-1], line[1:]
    ab = b - a
    length2 = np.maximum(np.einsum('ij,ij->i', ab, ab), 1e-300)
    best = np.full(len(points), np.inf)
    chunk = max(1, 200000 // len(a))
    for i in range(0, len(points), chunk):
        p = points[i:i + chunk, None, :]
        u = np.clip(np.einsum('mkj,kj->mk', p - a[None], ab) / length2, 0.0, 1.0)
        nearest = a[None] + u[..., None] * ab[None]
        best[i:i + chunk] = np.min(np.linalg.norm(p - nearest, axis=2), axis=1)
    return best


@dataclass
class MotionResult:
    """What the demo measured for one motion.

    :param label: the step's label.
    :param kind: the step's kind.
    :param ok: the motion was accepted and finished, within the limits.
    :param message: the failure reason, or the server's final status message.
    :param duration: planned duration from the status values, s.
    :param measured_duration: time between the first and last setpoint received, s.
    :param peak_velocity: largest ``|qd| / max_velocity`` of the streamed setpoints.
    :param peak_acceleration: largest ``|qdd| / max_acceleration`` of the setpoints.
    :param path_deviation: largest distance of the commanded TCP (FK of the streamed
        setpoints) from the motion's ideal path (:func:`reference_path`), m.
    :param goal_error: largest joint distance of the arm (``joint_states``) from the goal
        after the motion, rad.
    :param slowdown: slow-down factor from the status values (1: not slowed).
    :param setpoints: number of ``joint_trajectory`` setpoints received.
    :param missed_periods: sampling periods the server's stream skipped (a late timer).
    :param longest_gap: longest time between two consecutive setpoint stamps, s.
    :param stream_peak_velocity: peak of the streamed setpoints alone (the table shows the
        larger of it and the peak of ``planned_trajectory``).
    :param stream_peak_acceleration: likewise for the accelerations.
    :param values: the status values of the ``finished`` event.
    :param stream_times: ``(N,)`` stamps of the setpoints received, s (node clock).
    :param stream_velocities: ``(N, n)`` their velocities, in the robot's joint order.
    :param override_changes: ``[(stamp, override), ...]`` of the speed overrides the server
        accepted during the step (the stamp where its ramp began, s).
    """

    label: str
    kind: str
    ok: bool = False
    message: str = ''
    duration: float = math.nan
    measured_duration: float = math.nan
    peak_velocity: float = math.nan
    peak_acceleration: float = math.nan
    path_deviation: float = math.nan
    goal_error: float = math.nan
    slowdown: float = math.nan
    setpoints: int = 0
    missed_periods: int = 0
    longest_gap: float = 0.0
    stream_peak_velocity: float = math.nan
    stream_peak_acceleration: float = math.nan
    values: dict = field(default_factory=dict)
    planned: object = None
    planned_tcp: object = None
    stream_times: object = None
    stream_velocities: object = None
    override_changes: list = field(default_factory=list)

    def summary(self):
        """Return the JSON-friendly part (no arrays).

        :returns: dict.
        """
        return {'label': self.label, 'kind': self.kind, 'ok': self.ok,
                'message': self.message, 'duration': self.duration,
                'measured_duration': self.measured_duration,
                'peak_velocity_fraction': self.peak_velocity,
                'peak_acceleration_fraction': self.peak_acceleration,
                'path_deviation': self.path_deviation, 'goal_error': self.goal_error,
                'slowdown_factor': self.slowdown,
                'setpoints': self.setpoints, 'missed_periods': self.missed_periods,
                'longest_gap': self.longest_gap,
                'stream_peak_velocity_fraction': self.stream_peak_velocity,
                'stream_peak_acceleration_fraction': self.stream_peak_acceleration}


def _fmt(value, spec):
    return '-' if value is None or not math.isfinite(value) else format(value, spec)


def summary_table(results):
    """Format the summary table.

    :param results: list of :class:`MotionResult`.
    :returns: list of lines.
    """
    width = max([len('motion')] + [len(r.label) for r in results])
    head = (f'{"#":>2}  {"motion":<{width}}  {"result":<6}  {"duration":>8}  '
            f'{"peak vel":>8}  {"peak acc":>8}  {"path dev":>8}  {"slow-down":>9}')
    units = (f'{"":>2}  {"":<{width}}  {"":<6}  {"s":>8}  {"of limit":>8}  {"of limit":>8}  '
             f'{"mm":>8}  {"factor":>9}')
    lines = [head, units, '-' * len(head)]
    for i, r in enumerate(results, start=1):
        lines.append(
            f'{i:>2}  {r.label:<{width}}  {"ok" if r.ok else "FAILED":<6}  '
            f'{_fmt(r.duration, "8.3f")}  {_fmt(100 * r.peak_velocity, "7.1f")}%  '
            f'{_fmt(100 * r.peak_acceleration, "7.1f")}%  '
            f'{_fmt(1000 * r.path_deviation, "8.4f")}  {_fmt(r.slowdown, "9.3f")}')
    lines += ['-' * len(head),
              'peak vel/acc: largest |qd|, |qdd| over the joints as a fraction of their limit '
              '(planned_trajectory and the setpoint stream)',
              'path dev: largest distance of the commanded TCP from the ideal path: the line, '
              'circle or spline for CP; for PTP the straight line between its end poses',
              'slow-down: factor by which a CP motion was stretched to keep the joints within '
              'their limits (status values)']
    return lines


def trajectory_samples(msg, joint_names=None):
    """Turn a multi-point ``JointTrajectory`` into plotting samples.

    :param msg: ``trajectory_msgs/JointTrajectory`` with ``time_from_start`` increasing.
    :param joint_names: column order of the result (default: the message's).
    :returns: a :class:`~cp_ptp_planner.plotting.JointSamples`.
    """
    n = len(msg.joint_names)
    order = (list(range(n)) if joint_names is None
             else [list(msg.joint_names).index(j) for j in joint_names])
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                      for p in msg.points])

    def column(name):
        rows = [getattr(p, name) for p in msg.points]
        if all(len(r) == n for r in rows):
            return np.array(rows, dtype=float).reshape(len(rows), n)[:, order]
        return np.zeros((len(rows), len(order)))
    return plotting.JointSamples(times, column('positions'), column('velocities'),
                                 column('accelerations'))


# ----------------------------------------------------------------------------- ROS client


class _Inbox:
    """Thread-safe list of received messages with their arrival index."""

    def __init__(self):
        self.lock = threading.Condition()
        self.items = []

    def add(self, msg):
        with self.lock:
            self.items.append((time.monotonic(), msg))
            self.lock.notify_all()

    def count(self):
        with self.lock:
            return len(self.items)

    def since(self, index):
        with self.lock:
            return [m for _, m in self.items[index:]]

    def wait(self, predicate, start, timeout):
        """Wait for a message after ``start`` with ``predicate(msg)``; return it or None."""
        deadline = time.monotonic() + timeout
        with self.lock:
            while True:
                for _, msg in self.items[start:]:
                    if predicate(msg):
                        return msg
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return None
                self.lock.wait(min(remaining, 0.1))


def record_topics(client):
    """Record what the demo measures, on the client's node.

    :param client: the :class:`~cp_ptp_planner.client.MotionClient`.
    :returns: ``{name: _Inbox}`` for ``planned_trajectory``, ``setpoints`` and
        ``joint_states``.
    """
    node = client.node
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    inbox = {name: _Inbox() for name in ('planned_trajectory', 'setpoints', 'joint_states')}
    node.create_subscription(JointTrajectory, f'{SERVER}/planned_trajectory',
                             inbox['planned_trajectory'].add, latched)
    node.create_subscription(JointTrajectory, 'joint_trajectory', inbox['setpoints'].add,
                             1000)
    node.create_subscription(JointState, 'joint_states', inbox['joint_states'].add, 1000)
    return inbox


def send_request(client, step):
    """Send one step's request (topic or service) through the client.

    :param client: the :class:`~cp_ptp_planner.client.MotionClient`.
    :param step: the :class:`Step`.
    :returns: its :class:`~cp_ptp_planner.client.MotionHandle`.
    """
    if step.kind == 'ptp':
        return client.ptp(step.target)
    if step.kind == 'ptp_pose':
        return client.ptp_pose(step.target)
    if step.kind == 'lin':
        return client.lin(step.target)
    if step.kind == 'circ':
        via, goal = step.target
        return client.circ(via, goal)
    if step.kind == 'spline':
        return client.spline(step.target)
    if step.kind == 'lin_path':
        return client.lin_path(step.target)
    if step.kind == 'go_home':
        return client.home()
    if step.kind == 'move_lin':
        return client.move_lin(step.target)[0]
    raise ValueError(f'unknown step kind {step.kind!r}')


def _float(values, *keys):
    for key in keys:
        if key in values:
            try:
                return float(values[key])
            except ValueError:
                pass
    return math.nan


def run_step(client, inbox, robot, step, log):
    """Execute one step through ROS and measure it.

    :param client: the :class:`~cp_ptp_planner.client.MotionClient`.
    :param inbox: the recorders of :func:`record_topics`.
    :param robot: the robot model (limits, FK).
    :param step: the :class:`Step`.
    :param log: callable taking a progress string.
    :returns: a :class:`MotionResult`.
    """
    result = MotionResult(step.label, step.kind)
    try:
        if step.params:
            client.set_parameters(step.params)
        marks = {name: box.count() for name, box in inbox.items()}
        status_mark = client.status_count
        motion = send_request(client, step)
        accepted = motion.accepted(ACCEPT_TIMEOUT)
        planned = _float(accepted, 'duration')
        timeout = (planned if math.isfinite(planned) else 10.0) * 3.0 + FINISH_MARGIN
        if step.overrides:
            drive_overrides(client, inbox, robot, step, marks, motion, timeout)
        done = motion.wait(timeout)
        values = done.values
        result.values = values
        result.message = done.message
        result.duration = _float(values, 'duration')
        result.slowdown = _float(values, 'slowdown_factor', 'slowdown')
        missed = _float(values, 'missed_periods')
        result.missed_periods = int(missed) if math.isfinite(missed) else 0
        result.override_changes = [
            (float(v['stamp']), float(v['speed_override']))
            for v in (status_values(m) for m in client.statuses_since(status_mark))
            if v.get('event') == 'speed_override' and 'stamp' in v]
        _wait_quiet(inbox['setpoints'], QUIET_TIME, QUIET_TIMEOUT)
        _measure(inbox, robot, step, result, marks)
        bad = []
        if result.peak_velocity > 1.0 + LIMIT_TOLERANCE:
            bad.append(f'peak velocity {100 * result.peak_velocity:.2f} % of the limit')
        if result.peak_acceleration > 1.0 + LIMIT_TOLERANCE:
            bad.append(f'peak acceleration {100 * result.peak_acceleration:.2f} % of the limit')
        if not result.goal_error <= ARRIVAL_TOLERANCE:
            bad.append(f'the arm did not arrive at the goal (joint_states off by '
                       f'{result.goal_error:.3g} rad)')
        if step.expect_slowdown and not result.slowdown > 1.0:
            bad.append(f'expected a slow-down, got factor {result.slowdown:g}')
        result.ok = not bad
        if bad:
            result.message = '; '.join(bad)
    except Exception as e:  # noqa: B902  every failure becomes a FAILED row
        result.ok = False
        result.message = f'{type(e).__name__}: {e}'
    log(result)
    return result


def drive_overrides(client, inbox, robot, step, marks, motion, timeout):
    """Send a step's speed overrides on ``.../speed_override`` as its motion progresses.

    Progress is the newest setpoint's share of the way from the first setpoint to the joint
    goal (the step is a fully synchronised PTP: a straight line in joint space). After an
    override 0 it waits until the stream went quiet (standing still), then
    :data:`OVERRIDE_PAUSE`. Whatever happens, the override is 1 again at the end.

    :param client: the :class:`~cp_ptp_planner.client.MotionClient`.
    :param inbox: the recorders of :func:`record_topics`.
    :param robot: the robot model (joint order).
    :param step: the :class:`Step` (``target``: the joint goal; ``overrides``).
    :param marks: message counts of the inboxes when the request was sent.
    :param motion: the request's handle (its end ends the program early).
    :param timeout: seconds for the whole program.
    """
    names = list(robot.joint_names)
    goal = np.asarray(step.target, dtype=float)
    deadline = time.monotonic() + timeout
    ended = motion.done

    def progress():
        setpoints = [sp for sp in inbox['setpoints'].since(marks['setpoints']) if sp.points]
        if not setpoints:
            return 0.0
        order = _robot_order(setpoints[0].joint_names, names)
        q0 = np.array(setpoints[0].points[0].positions)[order]
        q = np.array(setpoints[-1].points[0].positions)[order]
        d = goal - q0
        return float((q - q0) @ d / (d @ d)) if d @ d > 0.0 else 1.0

    last = 1.0
    try:
        for fraction, value in step.overrides:
            while progress() < fraction and not ended() and time.monotonic() < deadline:
                time.sleep(0.01)
            if ended() or time.monotonic() >= deadline:
                return
            client.set_speed_override(value)
            last = value
            if value == 0.0:
                _wait_quiet(inbox['setpoints'], QUIET_TIME, QUIET_TIMEOUT)
                time.sleep(OVERRIDE_PAUSE)
    finally:
        if last != 1.0:
            client.set_speed_override(1.0)


def _wait_quiet(inbox, quiet, timeout):
    """Wait until ``inbox`` received nothing for ``quiet`` seconds (the stream ended)."""
    deadline = time.monotonic() + timeout
    count = inbox.count()
    last_change = time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(0.02)
        now_count = inbox.count()
        if now_count != count:
            count, last_change = now_count, time.monotonic()
        elif time.monotonic() - last_change >= quiet:
            return


def reference_path(step, start, goal):
    """Sample the ideal TCP path of a step densely, to measure deviations against.

    PTP motions (``ptp``, ``ptp_pose``, ``go_home``) have no Cartesian path: their
    reference is the straight line between the end poses, so the deviation says how far
    the PTP's TCP strays from it (the lecture's "Comparison CP & PTP").

    :param step: the :class:`Step`.
    :param start: ``(3,)`` TCP position at the start of the motion.
    :param goal: ``(3,)`` TCP position at its end.
    :returns: ``(K, 3)`` polyline, m.
    """
    start = np.asarray(start, dtype=float)
    if step.kind == 'circ':
        via, goal_pose = step.target
        path = CirclePath(start, np.asarray(via, dtype=float), goal_pose.translation)
    elif step.kind == 'lin_path':
        return np.array([start] + [p.translation for p in step.target])
    elif step.kind == 'spline':
        points = [start] + [p.translation for p in step.target]
        if step.params.get('spline.kind') == 'bezier':
            path = BezierSplinePath(points, tau=float(step.params.get('spline.tau', 1.0)))
        else:
            path = HermiteSplinePath(points)
    else:
        return np.array([start, np.asarray(goal, dtype=float)])
    return path.positions(np.linspace(0.0, path.length, REFERENCE_SAMPLES))


def _robot_order(msg_names, names):
    return [list(msg_names).index(j) for j in names]


def _measure(inbox, robot, step, result, marks):
    """Fill the measured values of ``result`` from what arrived since ``marks``."""
    names = list(robot.joint_names)
    setpoints = [sp for sp in inbox['setpoints'].since(marks['setpoints']) if sp.points]
    q_cmd = np.zeros((0, len(names)))
    result.stream_peak_velocity = result.stream_peak_acceleration = 0.0
    result.measured_duration = 0.0
    if setpoints:
        order = _robot_order(setpoints[0].joint_names, names)
        q_cmd = np.array([[sp.points[0].positions[i] for i in order] for sp in setpoints])
        qd = np.array([[sp.points[0].velocities[i] for i in order] for sp in setpoints])
        qdd = np.array([[sp.points[0].accelerations[i] for i in order] for sp in setpoints])
        result.stream_peak_velocity = float(np.max(np.abs(qd) / robot.max_velocity))
        result.stream_peak_acceleration = float(np.max(np.abs(qdd) / robot.max_acceleration))
        stamps = [sp.header.stamp.sec + 1e-9 * sp.header.stamp.nanosec for sp in setpoints]
        result.measured_duration = float(stamps[-1] - stamps[0])
        result.stream_times, result.stream_velocities = np.array(stamps), qd
        result.setpoints = len(setpoints)
        result.longest_gap = float(np.max(np.diff(stamps))) if len(stamps) > 1 else 0.0
    peaks_v, peaks_a = [result.stream_peak_velocity], [result.stream_peak_acceleration]
    inbox['planned_trajectory'].wait(lambda m: True, marks['planned_trajectory'],
                                     ARRIVAL_TIMEOUT)
    trajectories = inbox['planned_trajectory'].since(marks['planned_trajectory'])
    if trajectories:
        result.planned = trajectory_samples(trajectories[-1], names)
        peaks_v.append(float(np.max(np.abs(result.planned.velocities) / robot.max_velocity)))
        peaks_a.append(float(np.max(np.abs(result.planned.accelerations)
                                    / robot.max_acceleration)))
    result.peak_velocity = max(peaks_v)
    result.peak_acceleration = max(peaks_a)
    if result.planned is not None and len(result.planned.times):
        result.planned_tcp = robot.fk_batch(result.planned.positions)[0]
        ends = result.planned_tcp[[0, -1]]
        if len(q_cmd):
            commanded = robot.fk_batch(q_cmd)[0]
            reference = reference_path(step, ends[0], ends[1])
            result.path_deviation = float(np.max(polyline_distance(commanded, reference)))
        else:
            result.path_deviation = 0.0
        goal = result.planned.positions[-1]
        state = _wait_arrival(inbox, names, goal, marks['joint_states'])
        if state is not None:
            result.goal_error = float(np.max(np.abs(state - goal)))


def _wait_arrival(inbox, names, goal, mark, timeout=ARRIVAL_TIMEOUT):
    """Wait for a ``joint_states`` at ``goal`` (within ``ARRIVAL_TOLERANCE``); return the last."""
    deadline = time.monotonic() + timeout
    q = None
    while True:
        states = inbox['joint_states'].since(mark)
        if states:
            q = joint_state_to_positions(states[-1], names)
            if np.max(np.abs(q - goal)) <= ARRIVAL_TOLERANCE:
                return q
        if time.monotonic() >= deadline:
            return q
        time.sleep(0.02)


def progress_line(index, total, result):
    """One progress line for a finished (or failed) motion.

    :returns: a string.
    """
    head = f'[{index:>2}/{total}] {result.label:<30}'
    if not result.ok:
        return f'{head} FAILED: {result.message}'
    text = (f'{head} ok  {result.duration:6.3f} s, peak joint velocity '
            f'{100 * result.peak_velocity:5.1f} % of the limit')
    if math.isfinite(result.slowdown) and result.slowdown > 1.0 + 1e-9:
        text += f', slowed down x{result.slowdown:.2f} for the joint limits'
    if result.missed_periods:
        text += (f' (stream: {result.missed_periods} periods skipped, longest gap '
                 f'{1000 * result.longest_gap:.0f} ms)')
    return text


# ----------------------------------------------------------------------------- plots


def write_plots(robot, results, out_dir, steps):
    """Write the demo's figures from the recorded planned trajectories.

    :param robot: the robot model.
    :param results: ``{tag: MotionResult}`` of the tagged steps that finished.
    :param out_dir: output directory.
    :param steps: ``{tag: Step}``.
    :returns: list of written PNG paths.
    """
    written = []
    names = list(robot.joint_names)
    for profile in ('trapezoid', 'sine'):
        modes = {sync: results.get(f'sync:{profile}:{sync}') for sync in
                 ('async', 'sync', 'full')}
        if all(r is not None and r.planned is not None for r in modes.values()):
            written.append(plotting.plot_sync_modes(
                {f'{sync}': r.planned for sync, r in modes.items()},
                os.path.join(out_dir, f'sync_modes_{profile}.png'), joint_names=names,
                title=f'PTP types of synchronisation ({profile} profile, {robot.name})'))
    ptp, lin = results.get('ptp_p1_p2'), results.get('lin_p1_p2')
    if ptp is not None and lin is not None and ptp.planned is not None \
            and lin.planned is not None:
        written.append(plotting.plot_ptp_vs_cp(
            ptp.planned, lin.planned, os.path.join(out_dir, 'ptp_vs_lin.png'),
            ptp_tcp=ptp.planned_tcp, cp_tcp=lin.planned_tcp, joint_names=names,
            title=f'PTP and LIN between the same poses P1 -> P2 ({robot.name})'))
    paths = []
    for tag, label in (('circ', 'CIRC (240 deg)'), ('hermite', 'Hermite spline'),
                       ('bezier:1', 'Bezier spline, tau 1')):
        r = results.get(tag)
        if r is None or r.planned is None:
            continue
        tcp = r.planned_tcp
        points, center = _programmed_points(steps[tag], tcp[0])
        paths.append(plotting.TcpPath(label, tcp, points, center))
    if paths:
        written.append(plotting.plot_tcp_paths(paths, os.path.join(out_dir, 'cp_paths.png')))
    over = results.get('override')
    if over is not None and over.stream_times is not None and len(over.stream_times) > 1:
        t0 = over.stream_times[0]
        written.append(plotting.plot_speed_override(
            over.stream_times - t0, over.stream_velocities,
            [(stamp - t0, value) for stamp, value in over.override_changes],
            os.path.join(out_dir, 'speed_override.png'), planned=over.planned,
            joint_names=names,
            title=f'PTP with a live speed override: joint velocity over time ({robot.name})'))
    blended = results.get('blended')
    if blended is not None and blended.planned is not None:
        written.append(plot_blended_program(robot, blended, steps['blended'],
                                            os.path.join(out_dir, 'blended_path.png')))
    b1, b13 = results.get('bezier:1'), results.get('bezier:1.3')
    if b1 is not None and b13 is not None and b1.planned is not None \
            and b13.planned is not None:
        tcp1 = b1.planned_tcp
        points, _ = _programmed_points(steps['bezier:1'], tcp1[0])
        written.append(plotting.plot_bezier_tau(
            {1.0: tcp1, 1.3: b13.planned_tcp}, points,
            os.path.join(out_dir, 'bezier_tau.png'),
            title=f'Bezier spline through the same points: tau 1 and 1.3 ({robot.name})'))
    return written


def plot_blended_program(robot, result, step, path):
    """Plot the blended program's TCP path (as planned by the server) against exact stops.

    The blend spheres and the exact-stop run come from the same program planned in this
    process (``blend_radius`` of the step, and 0) from where the server's plan starts.

    :param robot: the robot model.
    :param result: the step's :class:`MotionResult` (``planned``, ``planned_tcp``).
    :param step: the :class:`Step` (``target``: the poses, ``params``: the radius).
    :param path: PNG file to write.
    :returns: ``path``.
    """
    from types import SimpleNamespace

    from cp_ptp_planner.core.planner import Planner
    from cp_ptp_planner.core.sequence import plan_lin_path
    from cp_ptp_planner.core.settings import PlannerSettings

    q0 = np.asarray(result.planned.positions[0], dtype=float)
    plans = {}
    for radius in (float(step.params['blend_radius']), 0.0):
        settings = PlannerSettings.from_flat({'robot': robot.name, 'blend_radius': radius})
        plans[radius] = plan_lin_path(Planner(robot, settings), q0, step.target)
    blends = plans[float(step.params['blend_radius'])].info['blends']
    times = np.asarray(result.planned.times, dtype=float)
    ran = SimpleNamespace(tcp_positions=result.planned_tcp, times=times,
                          duration=float(times[-1]), info={'blends': blends})
    return plotting.plot_blended_path(
        ran, plans[0.0], path,
        title=f'blended LIN program ({robot.name}, r = {step.params["blend_radius"]:g} m): '
              f'{ran.duration:.2f} s against {plans[0.0].duration:.2f} s with exact stops')


def _programmed_points(step, start):
    if step.kind == 'circ':
        via, goal = step.target
        points = np.array([start, via, goal.translation])
        return points, CirclePath(start, via, goal.translation).center
    return np.vstack([start] + [p.translation for p in step.target]), None


# ----------------------------------------------------------------------------- main


def build_parser():
    """Build the argument parser of the demo.

    :returns: an ``argparse.ArgumentParser``.
    """
    parser = argparse.ArgumentParser(
        prog='cp-ptp-demo', description='Run trajectory_server and arm_sim in one process '
        'and drive them through ROS with a showcase program; print a summary, write plots.')
    parser.add_argument('--robot', default='ur5', help='robot name (default ur5; or panda)')
    parser.add_argument('--out', default='out', help='directory for the plots (default out)')
    parser.add_argument('--short', action='store_true',
                        help='reduced program (one PTP profile), as in the test suite')
    parser.add_argument('--summary-json', metavar='FILE',
                        help='also write the summary as JSON')
    parser.add_argument('--no-plots', action='store_true', help='skip the plots')
    parser.add_argument('--tracking-time-constant', type=float, default=0.005,
                        metavar='SECONDS',
                        help='first-order lag of the simulated arm (0: ideal tracking); '
                             'default 0.005 s')
    parser.add_argument('--verbose', action='store_true',
                        help="show the nodes' info and warning log lines")
    return parser


def _start_nodes(context, robot_name, tracking_time_constant):
    from cp_ptp_planner.ros.arm_sim import ArmSim
    from cp_ptp_planner.ros.trajectory_server import TrajectoryServer
    server = TrajectoryServer(node_name=SERVER, context=context, use_global_arguments=False,
                              parameter_overrides=[Parameter('robot', value=robot_name)])
    sim = ArmSim(node_name='arm_sim', context=context, use_global_arguments=False,
                 parameter_overrides=[
                     Parameter('robot', value=robot_name),
                     Parameter('tracking_time_constant', value=float(tracking_time_constant))])
    return server, sim


def run(args, out=sys.stdout):
    """Run the demo.

    Once both nodes are built, what start-up made is left out of later garbage collections
    (:func:`~cp_ptp_planner.ros.node_main.freeze_start_up_heap`, as ``run_node`` does for a
    node of its own), so that a full collection does not stall the stream mid-motion.

    :param args: parsed arguments.
    :param out: stream for the progress lines and the table.
    :returns: exit status (0: every motion finished within the limits).
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

    robot = RobotModel.load(args.robot)
    steps = build_program(robot, short=args.short)
    context = Context()
    rclpy.init(args=[], context=context)
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    nodes = []
    spinner = client = None
    results = []
    started = time.monotonic()
    try:
        nodes.extend(_start_nodes(context, args.robot, args.tracking_time_constant))
        # As run_node does: later garbage collections leave what start-up made alone.
        freeze_start_up_heap()
        if not args.verbose:
            for node in nodes:
                node.get_logger().set_level(LoggingSeverity.ERROR)
        for node in nodes:
            executor.add_node(node)
        spinner = SpinThread(executor, context, name='demo-executor').start()
        client = MotionClient(node_name='demo_client', timeout=ACCEPT_TIMEOUT)
        inbox = record_topics(client)
        client.joint_state()        # the arm publishes
        print(f'cp_ptp_planner demo on {robot.name} ({len(robot.joint_names)} joints), '
              f'{len(steps)} motions{" (short program)" if args.short else ""}', file=out)
        for i, step in enumerate(steps, start=1):
            r = run_step(client, inbox, robot, step,
                         lambda res, i=i: print(progress_line(i, len(steps), res), file=out,
                                                flush=True))
            results.append(r)
    finally:
        if client is not None:
            client.close()
        if spinner is not None:
            spinner.stop()
        else:
            executor.shutdown(timeout_sec=5.0)
        for node in nodes:
            try:
                executor.remove_node(node)
            except Exception:  # noqa: B902  never added, or the executor is gone
                pass
            node.destroy_node()
        context.try_shutdown()
    elapsed = time.monotonic() - started
    print('', file=out)
    for line in summary_table(results):
        print(line, file=out)
    failed = [r for r in results if not r.ok]
    print(f'{len(results) - len(failed)}/{len(results)} motions finished within the limits '
          f'in {elapsed:.1f} s', file=out)
    written = []
    if not args.no_plots:
        tagged = {s.tag: r for s, r in zip(steps, results) if s.tag and r.ok}
        written = write_plots(robot, tagged, args.out, {s.tag: s for s in steps if s.tag})
        for path in written:
            print(f'plot: {path}', file=out)
    if args.summary_json:
        with open(args.summary_json, 'w', encoding='utf-8') as f:
            json.dump({'robot': robot.name, 'motions': [r.summary() for r in results],
                       'plots': written, 'elapsed': elapsed}, f, indent=1)
    return exit_status(results)


def exit_status(results):
    """Exit status of the demo: 0 when every motion finished within the limits, else 1.

    :param results: list of :class:`MotionResult` (empty: nothing ran, a failure).
    :returns: 0 or 1.
    """
    return 0 if results and all(r.ok for r in results) else 1


def main(argv=None):
    """Entry point of ``cp-ptp-demo`` / ``python -m cp_ptp_planner.demo``.

    :param argv: arguments without the program name.
    :returns: exit status.
    """
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except KeyboardInterrupt:
        return 130
    except (PlanningError, TimeoutError, OSError) as e:
        print(f'cp-ptp-demo: error: {e}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
