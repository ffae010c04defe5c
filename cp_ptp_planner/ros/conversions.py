"""Conversions between ROS messages and the core's numpy arrays and ``pinocchio.SE3``.

Free functions named after what they convert (in the spirit of ``rosidl_runtime_py`` and
``sensor_msgs_py``). A message is validated and turned into numpy / ``pin.SE3`` once, at
the edge; everything after that is pure code. Bad input raises
:class:`~cp_ptp_planner.core.errors.InvalidInputError` with a message that says what is
wrong and what would be accepted.

None of these functions needs ``rclpy.init()``.
"""

from collections import Counter
import math

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from nav_msgs.msg import Path
import numpy as np
import pinocchio as pin
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.ros.status_report import stamp_text_ns

#: Largest accepted ``| |q| - 1 |`` of a quaternion; smaller deviations are normalised.
QUATERNION_NORM_TOLERANCE = 1e-3

_LEVELS = {
    'OK': DiagnosticStatus.OK,
    'WARN': DiagnosticStatus.WARN,
    'ERROR': DiagnosticStatus.ERROR,
    'STALE': DiagnosticStatus.STALE,
}


# ---------------------------------------------------------------------------- time

def stamp_text(stamp):
    """Write a ``builtin_interfaces/Time`` exactly, as ``'<sec>.<nanosec, 9 digits>'``.

    The trajectory server echoes each request's ``header.stamp`` in this form in every
    status of that request (values key ``request_stamp``), so a script can match the
    statuses to the requests it stamped; :func:`stamp_from_text` reads it back.

    :param stamp: ``builtin_interfaces.msg.Time``.
    :returns: e.g. ``'1734512345.000000042'``.
    """
    return stamp_text_ns(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec))


def stamp_from_text(text):
    """Read a :func:`stamp_text` string back into ``(sec, nanosec)``.

    :param text: e.g. ``'1734512345.000000042'``.
    :returns: ``(sec, nanosec)`` integers.
    :raises InvalidInputError: not of that form.
    """
    sec, dot, nanosec = str(text).partition('.')
    if not (dot and sec.lstrip('-').isdigit() and nanosec.isdigit() and len(nanosec) == 9):
        raise InvalidInputError(f"'{text}' is not a stamp written as '<sec>.<9-digit nanosec>'")
    return int(sec), int(nanosec)


def time_to_seconds(stamp):
    """Convert a ``builtin_interfaces/Time`` to seconds.

    :param stamp: ``builtin_interfaces.msg.Time``.
    :returns: float seconds.
    """
    return stamp.sec + stamp.nanosec * 1e-9


def duration_to_seconds(duration):
    """Convert a ``builtin_interfaces/Duration`` to seconds.

    :param duration: ``builtin_interfaces.msg.Duration``.
    :returns: float seconds (negative when ``sec`` is negative).
    """
    return duration.sec + duration.nanosec * 1e-9


def _split_seconds(seconds, what):
    seconds = float(seconds)
    if not math.isfinite(seconds):
        raise InvalidInputError(f'{what} must be finite, got {seconds}')
    sec = math.floor(seconds)
    nanosec = int(round((seconds - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    if not -2**31 <= sec < 2**31:
        raise InvalidInputError(f'{what} of {seconds} s does not fit into int32 seconds')
    return int(sec), nanosec


def seconds_to_duration(seconds):
    """Convert seconds to a ``builtin_interfaces/Duration`` (``nanosec`` in [0, 1e9)).

    :param seconds: float seconds; negative values give a negative ``sec``.
    :returns: ``builtin_interfaces.msg.Duration``.
    :raises InvalidInputError: for NaN, Inf or values outside the int32 range.
    """
    sec, nanosec = _split_seconds(seconds, 'duration')
    return Duration(sec=sec, nanosec=nanosec)


def seconds_to_time(seconds):
    """Convert seconds to a ``builtin_interfaces/Time``.

    :param seconds: float seconds since the clock's epoch, >= 0.
    :returns: ``builtin_interfaces.msg.Time``.
    :raises InvalidInputError: for NaN, Inf or negative values.
    """
    if float(seconds) < 0.0:
        raise InvalidInputError(f'a time stamp cannot be negative, got {seconds} s')
    sec, nanosec = _split_seconds(seconds, 'time stamp')
    return Time(sec=sec, nanosec=nanosec)


def _as_time(stamp):
    """Accept a ``Time`` message, an ``rclpy.time.Time``-like object or float seconds."""
    if stamp is None:
        return Time()
    if isinstance(stamp, Time):
        return stamp
    if hasattr(stamp, 'to_msg'):
        return stamp.to_msg()
    return seconds_to_time(stamp)


# ---------------------------------------------------------------------------- poses

def _finite_vector(values, what):
    array = np.asarray(values, dtype=float)
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise InvalidInputError(f'{what} contains NaN or Inf (component {int(bad[0])}: '
                                f'{array[bad[0]]}); send finite numbers')
    return array


def quaternion_to_rotation(quaternion, what='orientation'):
    """Convert a ``geometry_msgs/Quaternion`` to a rotation matrix, checking its norm.

    :param quaternion: ``geometry_msgs.msg.Quaternion``.
    :param what: name used in error messages.
    :returns: ``(3, 3)`` rotation matrix.
    :raises InvalidInputError: NaN/Inf, zero quaternion, or a norm off 1 by more than
        :data:`QUATERNION_NORM_TOLERANCE`.
    """
    xyzw = _finite_vector([quaternion.x, quaternion.y, quaternion.z, quaternion.w], what)
    norm = float(np.linalg.norm(xyzw))
    if norm < 1e-12:
        raise InvalidInputError(
            f'{what} is the zero quaternion (x, y, z, w all 0), which is no rotation; '
            'the identity is x=0, y=0, z=0, w=1')
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InvalidInputError(
            f'{what} quaternion has norm {norm:.6g}, not 1 (tolerance '
            f'{QUATERNION_NORM_TOLERANCE:g}); normalise it before sending')
    x, y, z, w = xyzw / norm
    return pin.Quaternion(w, x, y, z).toRotationMatrix()


def pose_to_se3(pose, what='pose'):
    """Convert a ``geometry_msgs/Pose`` to ``pin.SE3``.

    The quaternion must be unit length within :data:`QUATERNION_NORM_TOLERANCE`; it is
    then normalised.

    :param pose: ``geometry_msgs.msg.Pose``.
    :param what: name used in error messages (e.g. ``'goal pose'``, ``'pose 3'``).
    :returns: ``pin.SE3``.
    :raises InvalidInputError: NaN/Inf, zero or unnormalised quaternion.
    """
    p = pose.position
    translation = _finite_vector([p.x, p.y, p.z], f'{what} position')
    rotation = quaternion_to_rotation(pose.orientation, f'{what} orientation')
    return pin.SE3(rotation, translation)


def rotation_to_quaternion(rotation):
    """Convert a ``(3, 3)`` rotation matrix to a ``geometry_msgs/Quaternion``.

    :param rotation: ``(3, 3)`` rotation matrix.
    :returns: ``geometry_msgs.msg.Quaternion`` (unit length, ``w >= 0``).
    """
    quat = pin.Quaternion(np.asarray(rotation, dtype=float))
    quat.normalize()
    x, y, z, w = quat.coeffs()
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    return Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def se3_to_pose(se3):
    """Convert a ``pin.SE3`` to a ``geometry_msgs/Pose``.

    :param se3: ``pin.SE3``.
    :returns: ``geometry_msgs.msg.Pose``.
    """
    x, y, z = (float(v) for v in se3.translation)
    return Pose(position=Point(x=x, y=y, z=z), orientation=rotation_to_quaternion(se3.rotation))


def check_frame(header, base_frame, what='pose'):
    """Check that a message is expressed in the base frame (there is no tf here).

    :param header: ``std_msgs.msg.Header``.
    :param base_frame: the planner's base frame name.
    :param what: name used in the error message.
    :raises InvalidInputError: when ``header.frame_id`` is neither empty nor ``base_frame``.
    """
    frame = header.frame_id
    if frame not in ('', base_frame):
        raise InvalidInputError(
            f"{what} is in frame '{frame}', but only the base frame '{base_frame}' (or an "
            'empty frame_id, meaning the base frame) is accepted: there is no tf here')


def pose_stamped_to_se3(msg, base_frame, what='pose'):
    """Check the frame of a ``geometry_msgs/PoseStamped`` and convert its pose.

    :param msg: ``geometry_msgs.msg.PoseStamped``.
    :param base_frame: the planner's base frame name.
    :param what: name used in error messages.
    :returns: ``pin.SE3``.
    :raises InvalidInputError: wrong frame or bad pose.
    """
    check_frame(msg.header, base_frame, what)
    return pose_to_se3(msg.pose, what)


def path_to_poses(path, base_frame):
    """Convert a ``nav_msgs/Path`` to a list of ``pin.SE3`` (frames checked).

    :param path: ``nav_msgs.msg.Path``; the path's frame and every pose's frame must be
        empty or ``base_frame``.
    :param base_frame: the planner's base frame name.
    :returns: ``list[pin.SE3]``.
    :raises InvalidInputError: empty path, wrong frame, bad pose (named by index).
    """
    check_frame(path.header, base_frame, 'path')
    if not path.poses:
        raise InvalidInputError('path has no poses; send at least two')
    poses = []
    for k, stamped in enumerate(path.poses):
        check_frame(stamped.header, base_frame, f'path pose {k}')
        poses.append(pose_to_se3(stamped.pose, f'path pose {k}'))
    return poses


def pose_array_to_circ(msg, base_frame):
    """Convert a ``geometry_msgs/PoseArray`` CIRC request to ``(via, goal)``.

    :param msg: ``geometry_msgs.msg.PoseArray`` with exactly two poses: ``poses[0]`` the
        via point (position only; its orientation is ignored), ``poses[1]`` the goal.
    :param base_frame: the planner's base frame name.
    :returns: ``(via (3,), goal pin.SE3)``.
    :raises InvalidInputError: wrong frame, wrong pose count, bad values.
    """
    check_frame(msg.header, base_frame, 'CIRC request')
    if len(msg.poses) != 2:
        raise InvalidInputError(
            f'CIRC request has {len(msg.poses)} poses; it needs exactly 2: poses[0] the via '
            'point (position only), poses[1] the goal pose')
    p = msg.poses[0].position
    via = _finite_vector([p.x, p.y, p.z], 'CIRC via point')
    goal = pose_to_se3(msg.poses[1], 'CIRC goal pose')
    return via, goal


# ---------------------------------------------------------------------------- joints

def _name_order(names, joint_names, what):
    """Column of each planned joint in ``names``; reject duplicates and missing names."""
    names = list(names)
    duplicates = sorted(n for n, count in Counter(names).items() if count > 1)
    if duplicates:
        raise InvalidInputError(f'{what} names joint(s) {duplicates} more than once; '
                                'name every joint exactly once')
    index = {n: k for k, n in enumerate(names)}
    missing = [n for n in joint_names if n not in index]
    if missing:
        raise InvalidInputError(f'{what} does not name joint(s) {missing}; expected all of '
                                f'{list(joint_names)} (in any order)')
    return np.array([index[n] for n in joint_names], dtype=int)


#: Unknown joint names listed in a rejection at most (the rest are counted).
MAX_LISTED_NAMES = 10


def point_values(values, k, names, field):
    """One field of point ``k`` of a JointTrajectory: one finite value per joint name.

    :param values: the point's ``positions`` / ``velocities`` / ... sequence.
    :param k: the point's index (for the message).
    :param names: the message's ``joint_names``.
    :param field: ``'position'``, ``'velocity'``, ... (singular, for the message).
    :returns: ``(len(names),)`` float array in the message's joint order.
    :raises InvalidInputError: wrong count or a NaN / Inf, naming the point and joint.
    """
    plural = {'velocity': 'velocities', 'acceleration': 'accelerations'}.get(
        field, f'{field}s')
    if len(values) != len(names):
        raise InvalidInputError(
            f'joint trajectory point {k} has {len(values)} {plural} but {len(names)} joint '
            f'names; give one {field} per named joint')
    v = np.asarray(values, dtype=float)
    bad = np.flatnonzero(~np.isfinite(v))
    if bad.size:
        raise InvalidInputError(
            f'joint trajectory point {k} has a non-finite {field} for joint '
            f"'{names[bad[0]]}' ({v[bad[0]]}); send finite numbers")
    return v


def joint_trajectory_to_waypoints(msg, joint_names):
    """Convert a ``trajectory_msgs/JointTrajectory`` to waypoints in the planner's order.

    :param msg: ``trajectory_msgs.msg.JointTrajectory``; ``joint_names`` in any order,
        every planned joint exactly once, no other joint.
    :param joint_names: the planned joints, in the planner's order.
    :returns: ``(points (M, n), times (M,) or None)``: positions reordered to
        ``joint_names``; ``times`` the ``time_from_start`` in seconds, ``None`` when all
        are zero (meaning "as fast as the limits allow").
    :raises InvalidInputError: unknown/duplicate/missing names, no points, a point whose
        position count differs from the name count, NaN/Inf, negative or non-increasing
        ``time_from_start``.
    """
    joint_names = list(joint_names)
    names = list(msg.joint_names)
    known = set(joint_names)
    unknown = [n for n in names if n not in known]
    if unknown:
        listed = unknown if len(unknown) <= MAX_LISTED_NAMES else (
            f'{unknown[:MAX_LISTED_NAMES]} and {len(unknown) - MAX_LISTED_NAMES} more')
        raise InvalidInputError(f'joint trajectory names unknown joint(s) {listed}; the '
                                f'planned joints are {joint_names}')
    order = _name_order(names, joint_names, 'joint trajectory')
    if not msg.points:
        raise InvalidInputError('joint trajectory has no points; send at least one')
    points = np.empty((len(msg.points), len(joint_names)))
    times = np.empty(len(msg.points))
    for k, point in enumerate(msg.points):
        points[k] = point_values(point.positions, k, names, 'position')[order]
        times[k] = duration_to_seconds(point.time_from_start)
    if np.all(times == 0.0):
        return points, None
    if times[0] < 0.0:
        raise InvalidInputError(f'joint trajectory point 0 has a negative time_from_start '
                                f'({times[0]:.6g} s)')
    for k in range(1, times.size):
        if times[k] <= times[k - 1]:
            raise InvalidInputError(
                f'joint trajectory time_from_start must be strictly increasing (or all '
                f'zero): point {k} has {times[k]:.6g} s after {times[k - 1]:.6g} s at '
                f'point {k - 1}')
    return points, times


def joint_state_to_positions(msg, joint_names):
    """Extract the planned joints' positions from a ``sensor_msgs/JointState``.

    Extra joints (e.g. gripper fingers) are ignored; names may be in any order.

    :param msg: ``sensor_msgs.msg.JointState``.
    :param joint_names: the planned joints, in the planner's order.
    :returns: ``(n,)`` positions in the order of ``joint_names``.
    :raises InvalidInputError: missing or duplicate names, length mismatch, NaN/Inf.
    """
    names = list(msg.name)
    if len(msg.position) != len(names):
        raise InvalidInputError(f'joint state has {len(msg.position)} positions but '
                                f'{len(names)} names; give one position per name')
    order = _name_order(names, joint_names, 'joint state')
    positions = np.asarray(msg.position, dtype=float)[order]
    bad = np.flatnonzero(~np.isfinite(positions))
    if bad.size:
        raise InvalidInputError(f"joint state position of '{list(joint_names)[bad[0]]}' is "
                                f'{positions[bad[0]]}; positions must be finite')
    return positions


class JointStateReader:
    """:func:`joint_state_to_positions` for a stream of messages that name the joints alike.

    A ``joint_states`` publisher names the same joints in the same order in every message:
    the column order is worked out (and checked) once and reused while ``msg.name`` stays
    the same list. Every message is still checked: one position per name and every planned
    position finite; a message that fails, or names the joints otherwise, goes through
    :func:`joint_state_to_positions` (the same result, the same errors).

    :param joint_names: the planned joints, in the planner's order.
    """

    def __init__(self, joint_names):
        self.joint_names = list(joint_names)
        self._names = None
        self._order = None

    def positions(self, msg):
        """Return the planned joints' positions of ``msg``, ``(n,)``, in planner order.

        :raises InvalidInputError: as :func:`joint_state_to_positions`.
        """
        names, position = msg.name, msg.position
        if self._order is not None and len(position) == len(names) and names == self._names:
            q = np.asarray(position, dtype=float)[self._order]
            # sum: finite unless a value is NaN/Inf (or the sum overflows: checked below)
            if math.isfinite(sum(q.tolist())):
                return q
        q = joint_state_to_positions(msg, self.joint_names)
        self._names = list(names)
        self._order = _name_order(self._names, self.joint_names, 'joint state')
        return q


def _point(positions, velocities, accelerations, seconds):
    return JointTrajectoryPoint(
        positions=np.asarray(positions, dtype=float).tolist(),
        velocities=np.asarray(velocities, dtype=float).tolist() if velocities is not None
        else [],
        accelerations=np.asarray(accelerations, dtype=float).tolist()
        if accelerations is not None else [],
        time_from_start=seconds_to_duration(seconds))


def setpoint_to_msg(joint_names, stamp, q, qd, qdd, frame_id=''):
    """Build the one-point ``JointTrajectory`` of one setpoint of the stream.

    :param joint_names: joint names, in the order of ``q``.
    :param stamp: the sample's time: ``builtin_interfaces/Time``, ``rclpy.time.Time`` or
        float seconds.
    :param q: ``(n,)`` positions.
    :param qd: ``(n,)`` velocities.
    :param qdd: ``(n,)`` accelerations.
    :param frame_id: header frame.
    :returns: ``trajectory_msgs.msg.JointTrajectory`` with one point at
        ``time_from_start`` 0 and ``header.stamp`` = ``stamp``.
    """
    return JointTrajectory(header=Header(stamp=_as_time(stamp), frame_id=frame_id),
                           joint_names=list(joint_names),
                           points=[_point(q, qd, qdd, 0.0)])


def trajectory_to_msg(joint_names, times, positions, velocities=None, accelerations=None,
                      stamp=None, frame_id=''):
    """Build a multi-point ``JointTrajectory`` (e.g. ``~/planned_trajectory``).

    :param joint_names: joint names, in the column order of the arrays.
    :param times: ``(N,)`` seconds from the start, increasing.
    :param positions: ``(N, n)``.
    :param velocities: ``(N, n)`` or ``None``.
    :param accelerations: ``(N, n)`` or ``None``.
    :param stamp: start time (``None``: zero, meaning "start now" to a controller).
    :param frame_id: header frame.
    :returns: ``trajectory_msgs.msg.JointTrajectory``.
    """
    times = np.asarray(times, dtype=float)
    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    velocities = None if velocities is None else np.atleast_2d(velocities)
    accelerations = None if accelerations is None else np.atleast_2d(accelerations)
    if positions.shape[0] != times.size:
        raise InvalidInputError(f'{positions.shape[0]} position rows for {times.size} times')
    points = [_point(positions[k],
                     None if velocities is None else velocities[k],
                     None if accelerations is None else accelerations[k],
                     times[k]) for k in range(times.size)]
    return JointTrajectory(header=Header(stamp=_as_time(stamp), frame_id=frame_id),
                           joint_names=list(joint_names), points=points)


def positions_to_joint_state(joint_names, stamp, positions, velocities=None, efforts=None):
    """Build a ``sensor_msgs/JointState``.

    :param joint_names: joint names, in the order of the arrays.
    :param stamp: ``builtin_interfaces/Time``, ``rclpy.time.Time`` or float seconds.
    :param positions: ``(n,)``.
    :param velocities: ``(n,)`` or ``None`` (left empty).
    :param efforts: ``(n,)`` or ``None`` (left empty).
    :returns: ``sensor_msgs.msg.JointState``.
    """
    msg = JointState(header=Header(stamp=_as_time(stamp)), name=list(joint_names))
    msg.position = np.asarray(positions, dtype=float).tolist()
    if velocities is not None:
        msg.velocity = np.asarray(velocities, dtype=float).tolist()
    if efforts is not None:
        msg.effort = np.asarray(efforts, dtype=float).tolist()
    return msg


# ---------------------------------------------------------------------------- paths, RViz

def poses_to_path(positions, rotations, frame_id, stamps=None):
    """Build a ``nav_msgs/Path`` from sampled TCP poses.

    :param positions: ``(N, 3)`` metres.
    :param rotations: ``(N, 3, 3)`` rotation matrices or ``(N, 4)`` quaternions
        ``(x, y, z, w)``.
    :param frame_id: frame of the path and of every pose.
    :param stamps: ``(N,)`` seconds (or ``Time`` messages), or ``None`` (zero stamps).
    :returns: ``nav_msgs.msg.Path``.
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    rotations = np.asarray(rotations, dtype=float)
    if rotations.shape[0] != positions.shape[0]:
        raise InvalidInputError(f'{rotations.shape[0]} rotations for {positions.shape[0]} '
                                'positions')
    path = Path(header=Header(frame_id=frame_id))
    if stamps is not None:
        stamps = list(stamps)
        if stamps:
            path.header.stamp = _as_time(stamps[0])
    for k in range(positions.shape[0]):
        if rotations.shape[1:] == (3, 3):
            orientation = rotation_to_quaternion(rotations[k])
        else:
            x, y, z, w = rotations[k] / np.linalg.norm(rotations[k])
            orientation = Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))
        px, py, pz = (float(v) for v in positions[k])
        pose = Pose(position=Point(x=px, y=py, z=pz), orientation=orientation)
        header = Header(frame_id=frame_id,
                        stamp=_as_time(stamps[k]) if stamps is not None else Time())
        path.poses.append(PoseStamped(header=header, pose=pose))
    return path


def _points(array):
    return [Point(x=float(x), y=float(y), z=float(z))
            for x, y, z in np.asarray(array, dtype=float).reshape(-1, 3)]


def path_markers(positions, waypoints=None, center=None, frame_id='', ns='cp_ptp_planner',
                 stamp=None, line_width=0.005, point_size=0.02):
    """Build RViz markers for a TCP path.

    The array starts with a ``DELETEALL`` marker (clearing the previous request), then a
    ``LINE_STRIP`` of the path (id 0), a ``SPHERE_LIST`` of the waypoints (id 1, if any)
    and a ``SPHERE`` at the circle centre (id 2, if given).

    :param positions: ``(N, 3)`` TCP positions along the path.
    :param waypoints: ``(M, 3)`` or ``None``.
    :param center: ``(3,)`` circle centre or ``None``.
    :param frame_id: frame of every marker.
    :param ns: marker namespace.
    :param stamp: header stamp (``None``: zero, "latest" to RViz).
    :param line_width: metres.
    :param point_size: sphere diameter, metres.
    :returns: ``visualization_msgs.msg.MarkerArray``.
    """
    header = Header(frame_id=frame_id, stamp=_as_time(stamp))
    markers = [Marker(header=header, ns=ns, action=Marker.DELETEALL)]
    path = Marker(header=header, ns=ns, id=0, type=Marker.LINE_STRIP, action=Marker.ADD)
    path.pose.orientation.w = 1.0
    path.scale.x = float(line_width)
    path.color = ColorRGBA(r=0.1, g=0.5, b=1.0, a=1.0)
    path.points = _points(positions)
    markers.append(path)
    if waypoints is not None and np.size(waypoints):
        spheres = Marker(header=header, ns=ns, id=1, type=Marker.SPHERE_LIST,
                         action=Marker.ADD)
        spheres.pose.orientation.w = 1.0
        spheres.scale.x = spheres.scale.y = spheres.scale.z = float(point_size)
        spheres.color = ColorRGBA(r=1.0, g=0.6, b=0.0, a=1.0)
        spheres.points = _points(waypoints)
        markers.append(spheres)
    if center is not None:
        sphere = Marker(header=header, ns=ns, id=2, type=Marker.SPHERE, action=Marker.ADD)
        cx, cy, cz = (float(v) for v in np.asarray(center, dtype=float).reshape(3))
        sphere.pose.position = Point(x=cx, y=cy, z=cz)
        sphere.pose.orientation.w = 1.0
        sphere.scale.x = sphere.scale.y = sphere.scale.z = float(point_size)
        sphere.color = ColorRGBA(r=0.9, g=0.1, b=0.1, a=1.0)
        markers.append(sphere)
    return MarkerArray(markers=markers)


# ---------------------------------------------------------------------------- diagnostics

def _format_value(value):
    if isinstance(value, (float, np.floating)):
        return f'{float(value):.6g}'
    if isinstance(value, np.ndarray):
        return '[' + ', '.join(_format_value(v) for v in value.ravel()) + ']'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_format_value(v) for v in value) + ']'
    return str(value)


def exact_vector_text(values):
    """Write numbers as ``'[a, b, ...]'`` with every digit (``float(text)`` round trips).

    :param values: a sequence of numbers.
    :returns: the text.
    """
    return '[' + ', '.join(repr(float(v)) for v in np.ravel(values)) + ']'


def status_msg(level, name, message, values=None, hardware_id=''):
    """Build a ``diagnostic_msgs/DiagnosticStatus``.

    :param level: ``'OK'``, ``'WARN'``, ``'ERROR'`` (or ``'STALE'``), or one of the
        ``DiagnosticStatus`` byte constants.
    :param name: status name (e.g. the node name).
    :param message: the reason in words.
    :param values: ``{key: value}``; values are stringified (floats to 6 significant
        digits, arrays as ``[a, b, ...]``).
    :param hardware_id: optional hardware id.
    :returns: ``diagnostic_msgs.msg.DiagnosticStatus``.
    :raises InvalidInputError: unknown level.
    """
    if isinstance(level, str):
        if level.upper() not in _LEVELS:
            raise InvalidInputError(f"unknown diagnostic level '{level}'; use one of "
                                    f'{sorted(_LEVELS)}')
        level = _LEVELS[level.upper()]
    elif level not in _LEVELS.values():
        raise InvalidInputError(f'unknown diagnostic level {level!r}')
    return DiagnosticStatus(
        level=level, name=str(name), message=str(message), hardware_id=str(hardware_id),
        values=[KeyValue(key=str(k), value=_format_value(v))
                for k, v in (values or {}).items()])


def status_values(msg):
    """Turn the ``values`` of a ``DiagnosticStatus`` back into a ``{key: str}`` dict.

    :param msg: ``diagnostic_msgs.msg.DiagnosticStatus``.
    :returns: dict.
    """
    return {kv.key: kv.value for kv in msg.values}
