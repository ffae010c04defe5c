"""Conversions between ROS messages and the core's numpy arrays and ``pinocchio.SE3``.

Free functions named after what they convert (in the spirit of ``rosidl_runtime_py`` and
``sensor_msgs_py``). A message is validated and turned into numpy / ``pin.SE3`` once, at
the edge; everything after that is pure code. Bad input raises
:class:`~cp_ptp_planner.core.errors.InvalidInputError` with a message that says what is
wrong and what would be accepted.

None of these functions needs ``rclpy.init()``.
"""

from collections import Counter
import functools
import math
import struct

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from nav_msgs.msg import Path
import numpy as np
import pinocchio as pin
from rclpy.serialization import deserialize_message, serialize_message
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
        self._last_cdr = None       # bytes of the last message read by positions_cdr
        self._last_q = None         # ... and its positions
        # joint_state_layout of the last message deserialized (checked on its bytes): a
        # message that matches it names the same joints and has its positions there
        self._layout = None

    def positions(self, msg):
        """Return the planned joints' positions of ``msg``, ``(n,)``, in planner order.

        :raises InvalidInputError: as :func:`joint_state_to_positions`.
        """
        self._last_cdr = None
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

    def positions_cdr(self, data):
        """:meth:`positions` of a serialized ``JointState``; ``(q, repeated)``.

        A still arm (``arm_sim`` at rest) sends the same message again and again with only
        its stamp new. When ``data`` equals the bytes of the message this reader read just
        before, but for the stamp (bytes 4-11, right after the 4-byte CDR header), it is the
        same content: the positions of that message are returned as they are (the same
        array, not to be changed) with ``repeated`` ``True``, and nothing is deserialized.
        A moving arm's message has the bytes of the one before up to its positions (the
        same frame and joint names): its positions are read from their place in the bytes
        (:func:`joint_state_layout` of the names and frame of the last message
        deserialized), ``repeated`` ``False``: about 5 us instead of 0.1-0.2 ms for
        ``deserialize_message`` at 250 Hz while the arm moves. Any other message (another
        length, frame or names; a message read with :meth:`positions` in between; the one
        before was rejected; a planned position not finite, for its error) is deserialized
        and read in full, ``repeated`` ``False``. The repeat is of the bytes, padding too:
        ``arm_sim`` writes its messages from a template, but rclpy's ``serialize_message``
        leaves the alignment padding as it finds it in memory, so the same message
        serialized twice may differ there; it then takes the moving arm's way (the same
        positions, ``repeated`` ``False``).

        :param data: the serialized message (with its encapsulation header), as a raw
            subscription takes it.
        :returns: ``(q (n,), repeated)``.
        :raises InvalidInputError: as :meth:`positions` (bytes that are no ``JointState``
            too).
        """
        last = self._last_cdr
        if last is not None and len(data) == len(last) and data[:4] == last[:4]:
            if data[12:] == last[12:]:
                return self._last_q, True
            layout = self._layout
            if layout is not None and layout.names_match(data):
                # A moving arm: the same header, frame and names, new positions. They are
                # read where the layout has them; a non-finite one goes the long way, for
                # its error.
                q = np.frombuffer(data, '<f8', layout.count, layout.position)[self._order]
                if math.isfinite(sum(q.tolist())):
                    self._last_cdr, self._last_q = bytes(data), q
                    return q, False
        try:
            msg = deserialize_message(data, JointState)
        except Exception as err:  # noqa: B902  rclpy raises a plain exception for bad bytes
            self._last_cdr = self._layout = None
            raise InvalidInputError(f'joint state: cannot deserialize the message ({err})') \
                from err
        try:
            q = self.positions(msg)
        except InvalidInputError:
            self._layout = None
            raise
        self._last_cdr, self._last_q = bytes(data), q
        layout = joint_state_layout(msg.name, msg.header.frame_id)
        # (used once the bytes read match it and have the message's positions where it
        # says; the velocities and efforts after them may be of any count)
        self._layout = layout if layout is not None and layout.names_match(data) and \
            data[layout.position:layout.position + 8 * layout.count] == \
            np.asarray(msg.position, dtype='<f8').tobytes() else None
        return q, False


class JointStateLayout:
    """Where the fields of a serialized ``sensor_msgs/JointState`` are, for given names.

    Made by :func:`joint_state_layout`. Classic CDR, little endian (what the rmw of the
    wheels writes): after the 4-byte encapsulation header the stamp (bytes 4-11), the
    frame, the names, then ``n`` positions and ``n`` velocities as float64 at fixed offsets
    (aligned to 8 from the end of the header), an empty effort, and padding to the size
    the rmw gives the buffer.

    :ivar template: the message's bytes with a zero stamp, zero positions and velocities.
    :ivar position: offset of the first position in the bytes.
    :ivar velocity: offset of the first velocity.
    :ivar count: ``n``, the number of names (positions, velocities).
    """

    __slots__ = ('template', 'position', 'velocity', 'count', '_prefix', '_mask')

    def __init__(self, template, position, velocity, count, mask):
        self.template = template
        self.position = position
        self.velocity = velocity
        self.count = count
        # bytes 12 to the positions (frame, names, the positions' count) that count: the
        # alignment padding is no part of the value (writers may leave anything there)
        self._mask = int.from_bytes(mask[12:position], 'little')
        self._prefix = int.from_bytes(template[12:position], 'little') & self._mask

    def names_match(self, data):
        """Tell whether serialized ``data`` has this frame, these names and ``n`` positions.

        Then its positions are ``n`` float64 at :attr:`position` (CDR places each field by
        its offset from the encapsulation header): any little-endian ``JointState`` with
        the same bytes from the end of the stamp to its positions, padding aside.
        """
        return (len(data) >= self.position + 8 * self.count and data[:2] == b'\x00\x01'
                and int.from_bytes(data[12:self.position], 'little') & self._mask
                == self._prefix)


@functools.lru_cache(maxsize=32)
def _cached_layout(joint_names, frame_id):
    n = len(joint_names)
    parts, mask = [], []
    # offsets from the end of the header: of the data, and of the buffer's bound (the
    # rmw sizes the buffer as if every sequence of doubles were aligned to 8, also an
    # empty one, which the data is not; what is past the data is padding)
    size = bound = 0

    def put(data, aligned=1):
        nonlocal size, bound
        pad = -size % aligned
        parts.extend((bytes(pad), data))
        mask.extend((bytes(pad), b'\xff' * len(data)))
        size += pad + len(data)
        bound += -bound % aligned + len(data)
        return 4 + size - len(data)

    def doubles(count):         # a sequence of float64: its count, the values aligned to 8
        nonlocal bound
        put(struct.pack('<I', count), 4)
        if count:
            return put(bytes(8 * count), 8)
        bound += -bound % 8
        return 4 + size

    def string(text):
        encoded = text.encode() + b'\x00'
        put(struct.pack('<I', len(encoded)), 4)
        put(encoded)

    put(bytes(8), 4)                                    # header.stamp
    string(frame_id)
    put(struct.pack('<I', n), 4)
    for name in joint_names:
        string(name)
    position = doubles(n)
    velocity = doubles(n)
    doubles(0)                                          # effort
    parts.append(bytes(bound - size))
    mask.append(bytes(bound - size))
    template = bytearray(b'\x00\x01\x00\x00' + b''.join(parts))
    full_mask = b'\xff' * 4 + b''.join(mask)
    # The check: the rules above give serialize_message's bytes (padding aside) for
    # distinct values, with every value where the offsets say.
    probe = 1.0 + np.arange(n) / 7.0 + 1.0 / 3.0
    msg = JointState(name=list(joint_names), position=probe.tolist(),
                     velocity=(-probe).tolist())
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_798_000_000, 123_456_789
    expected = serialize_message(msg)
    struct.pack_into('<iI', template, 4, 1_798_000_000, 123_456_789)
    template[position:position + 8 * n] = probe.astype('<f8').tobytes()
    template[velocity:velocity + 8 * n] = (-probe).astype('<f8').tobytes()
    bits = int.from_bytes(full_mask, 'little')
    if len(expected) != len(template) or \
            int.from_bytes(expected, 'little') & bits != int.from_bytes(template, 'little'):
        return None
    template[4:12] = bytes(8)
    template[position:position + 8 * n] = bytes(8 * n)
    template[velocity:velocity + 8 * n] = bytes(8 * n)
    return JointStateLayout(bytes(template), position, velocity, n, full_mask)


def joint_state_layout(joint_names, frame_id=''):
    """Return the layout of a serialized ``JointState`` naming ``joint_names``, or ``None``.

    The one place that knows where a ``JointState``'s values are in its bytes: the
    ``joint_states`` writer of ``arm_sim`` fills :attr:`JointStateLayout.template` (stamp,
    positions, velocities written in place) and :class:`JointStateReader` reads a moving
    arm's positions there. The offsets follow from the CDR rules (every field aligned to
    its size, counted from the end of the 4-byte encapsulation header); they are checked
    once per names and frame against ``serialize_message`` of a message with distinct
    values (the same bytes, alignment padding aside, every value where the offsets say).
    ``None`` when that check fails (a serializer that writes otherwise, e.g. big endian):
    then the caller builds or deserializes messages instead.

    :param joint_names: the names, in the message's order.
    :param frame_id: ``header.frame_id``.
    :returns: a :class:`JointStateLayout` (shared, not to be changed), or ``None``.
    """
    return _cached_layout(tuple(str(name) for name in joint_names), str(frame_id))


def cdr_stamp(data):
    """Return the ``header.stamp`` of a serialized message that begins with a ``Header``.

    :param data: the CDR bytes (with the 4-byte encapsulation header), e.g. of a
        ``JointState`` or a ``JointTrajectory``.
    :returns: ``builtin_interfaces/Time``.
    """
    sec, nanosec = struct.unpack_from('<iI' if data[1] == 1 else '>iI', data, 4)
    return Time(sec=sec, nanosec=nanosec)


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


def _durations(times, what='duration'):
    """``(sec, nanosec)`` int64 arrays of float seconds, exactly as :func:`_split_seconds`."""
    times = np.asarray(times, dtype=float)
    if not np.all(np.isfinite(times)):
        raise InvalidInputError(f'{what} must be finite, got {times[~np.isfinite(times)][0]}')
    sec = np.floor(times)
    nanosec = np.rint((times - sec) * 1e9).astype(np.int64)
    sec = sec.astype(np.int64)
    carry = nanosec >= 1_000_000_000
    sec[carry] += 1
    nanosec[carry] -= 1_000_000_000
    if times.size and not (sec.min() >= -2**31 and sec.max() < 2**31):
        raise InvalidInputError(f'{what} of {times[np.argmax(np.abs(times))]} s does not fit '
                                'into int32 seconds')
    return sec, nanosec


def _trajectory_arrays(times, positions, velocities, accelerations):
    times = np.asarray(times, dtype=float).reshape(-1)
    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    if positions.shape[0] != times.size:
        raise InvalidInputError(f'{positions.shape[0]} position rows for {times.size} times')
    rows = [positions]
    for values in (velocities, accelerations):
        rows.append(None if values is None else np.atleast_2d(np.asarray(values, dtype=float)))
    return times, rows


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
    times, (positions, velocities, accelerations) = _trajectory_arrays(
        times, positions, velocities, accelerations)
    sec, nanosec = _durations(times)
    columns = [a.tolist() if a is not None else None
               for a in (positions, velocities, accelerations)]
    points = []
    for k, (s, ns) in enumerate(zip(sec.tolist(), nanosec.tolist())):
        point = JointTrajectoryPoint()
        point.positions = columns[0][k]
        if columns[1] is not None:
            point.velocities = columns[1][k]
        if columns[2] is not None:
            point.accelerations = columns[2][k]
        duration = point.time_from_start
        duration.sec, duration.nanosec = s, ns
        points.append(point)
    return JointTrajectory(header=Header(stamp=_as_time(stamp), frame_id=frame_id),
                           joint_names=list(joint_names), points=points)


def trajectory_to_cdr(joint_names, times, positions, velocities=None, accelerations=None,
                      stamp=None, frame_id=''):
    """Serialize what :func:`trajectory_to_msg` builds (same arguments), with numpy.

    ``Publisher.publish`` takes these bytes as they are (rclpy's raw publishing): a plan of
    1,300 points at 1 kHz costs well under a millisecond instead of the tens of
    milliseconds of building the message objects and converting them in ``publish()``.
    ``rclpy.serialization.deserialize_message`` gives the message of
    :func:`trajectory_to_msg` back, field for field.

    :returns: ``bytes``: CDR, little endian, with its encapsulation header.
    """
    times, arrays = _trajectory_arrays(times, positions, velocities, accelerations)
    sec, nanosec = _durations(times)
    head = _CdrWriter()
    head.time(_as_time(stamp))
    head.string(frame_id)
    head.u32(len(joint_names))
    for name in joint_names:
        head.string(name)
    head.u32(times.size)
    fields = [('f8seq', a.shape[1] if a is not None else 0, a) for a in arrays]
    fields += [('f8seq', 0, None), ('time', 2, np.stack([sec, nanosec], axis=1))]
    return _cdr_records(head, times.size, fields)


class _CdrWriter:
    """Classic CDR (little endian) of the fields before a run of records: header, names."""

    def __init__(self):
        self.parts = [b'\x00\x01\x00\x00']     # encapsulation: CDR, little endian
        self.offset = 0                         # alignment counts from after it

    def _align(self, size):
        pad = -self.offset % size
        if pad:
            self.parts.append(bytes(pad))
            self.offset += pad

    def u32(self, value):
        self._align(4)
        self.parts.append(struct.pack('<I', value))
        self.offset += 4

    def time(self, stamp):
        self._align(4)
        self.parts.append(struct.pack('<iI', stamp.sec, stamp.nanosec))
        self.offset += 8

    def string(self, text):
        data = text.encode() + b'\x00'
        self.u32(len(data))
        self.parts.append(data)
        self.offset += len(data)


class SetpointCdrReader:
    """Read a one-point setpoint straight from the CDR bytes of a ``JointTrajectory``.

    A setpoint stream (the server's ``joint_trajectory``) names the same joints in the same
    order in every message: the bytes of that ``joint_names`` sequence are compared as one
    block, and the positions (and velocities) are read as float64 arrays from the bytes,
    so no message object is built and nothing is done per element in Python. Anything else
    (other names or order, several points, a ``time_from_start`` other than zero, counts
    that differ from the joint count, big-endian or truncated data) gives ``None``: the
    caller deserializes the message and handles it in full. The values are not checked
    here (NaN / Inf, limits): the caller does that.

    :param joint_names: the joints, in the order the arrays are returned.
    """

    def __init__(self, joint_names):
        self.joint_names = list(joint_names)
        self._n = len(self.joint_names)
        # The sequence from a 4-aligned offset (its bytes are the same wherever it starts)
        # and a mask of the bytes that count: the padding before each name's length is
        # no part of the value (writers leave whatever was in their buffer there).
        parts, mask, size = [struct.pack('<I', self._n)], [b'\xff' * 4], 4
        for name in self.joint_names:
            encoded = name.encode() + b'\x00'
            pad = -size % 4
            parts += [bytes(pad), struct.pack('<I', len(encoded)), encoded]
            mask += [bytes(pad), b'\xff' * (4 + len(encoded))]
            size += pad + 4 + len(encoded)
        data = b''.join(parts)
        self._names_size = len(data)
        self._names_mask = int.from_bytes(b''.join(mask), 'little')
        self._names = int.from_bytes(data, 'little')

    def read(self, data):
        """Return ``(stamp seconds, q (n,), qd (n,) or None)``, or ``None``.

        :param data: the serialized message (with its encapsulation header), as a raw
            subscription takes it.
        :returns: the stamp as :func:`time_to_seconds` gives it and read-only arrays in
            :attr:`joint_names` order; ``None`` when the message is not a one-point
            setpoint with these names in this order (read it in full then).
        """
        try:
            return self._read(data)
        except (struct.error, ValueError):
            return None

    def _read(self, data):
        if data[:2] != b'\x00\x01':          # not CDR little endian
            return None
        n = self._n
        sec, nanosec, frame_len = struct.unpack_from('<iII', data, 4)
        # offsets p are into data; CDR aligns relative to the end of the 4-byte header
        p = 16 + frame_len
        p += -p % 4
        size = self._names_size
        if int.from_bytes(data[p:p + size], 'little') & self._names_mask != self._names:
            return None
        p += size
        p += -p % 4
        points, count = struct.unpack_from('<II', data, p)
        if points != 1 or count != n:
            return None
        p += 8
        p += -(p - 4) % 8
        q = np.frombuffer(data, '<f8', n, p)
        p += 8 * n
        p += -p % 4
        count, = struct.unpack_from('<I', data, p)
        p += 4
        qd = None
        if count == n:
            p += -(p - 4) % 8
            qd = np.frombuffer(data, '<f8', n, p)
            p += 8 * n
        elif count != 0:
            return None
        for _ in range(2):                     # accelerations, effort: not read
            p += -p % 4
            count, = struct.unpack_from('<I', data, p)
            p += 4
            if count:
                p += -(p - 4) % 8 + 8 * count
        p += -p % 4
        t_sec, t_nanosec = struct.unpack_from('<iI', data, p)
        if t_sec or t_nanosec or p + 8 > len(data):
            return None
        return sec + nanosec * 1e-9, q, qd


def _record_layout(start, fields):
    """Offsets (relative to ``start``) and size of one record of ``fields`` at ``start``."""
    offset, offsets = start, []
    for kind, n, _ in fields:
        if kind == 'f8seq':
            offset += -offset % 4
            count_at = offset
            offset += 4
            if n:
                offset += -offset % 8
            offsets.append((count_at, offset))
            offset += 8 * n
        elif kind == 'time':          # int32 sec, uint32 nanosec
            offset += -offset % 4
            offsets.append((offset, offset))
            offset += 8
        elif kind == 'string':        # the same string in every record
            offset += -offset % 4
            offsets.append((offset, offset + 4))
            offset += 4 + len(n)
        else:                         # 'f8': n doubles
            offset += -offset % 8
            offsets.append((offset, offset))
            offset += 8 * n
    return [(a - start, b - start) for a, b in offsets], offset - start


def _fill_records(block, layout, fields, rows):
    """Write the rows ``rows`` of every field into ``block`` (records x bytes)."""
    for (count_at, at), (kind, n, values) in zip(layout, fields):
        if kind == 'f8seq':
            block[:, count_at:count_at + 4] = np.frombuffer(struct.pack('<I', n), np.uint8)
            if n:
                block[:, at:at + 8 * n] = np.ascontiguousarray(
                    values[rows], dtype='<f8').view(np.uint8).reshape(-1, 8 * n)
        elif kind == 'time':
            pair = np.empty((len(values[rows]), 2), dtype='<i4')
            pair[:, 0] = values[rows, 0]
            pair.view('<u4')[:, 1] = values[rows, 1]
            block[:, at:at + 8] = pair.view(np.uint8).reshape(-1, 8)
        elif kind == 'string':
            block[:, count_at:at] = np.frombuffer(struct.pack('<I', len(n)), np.uint8)
            block[:, at:at + len(n)] = np.frombuffer(n, np.uint8)
        else:
            block[:, at:at + 8 * n] = np.ascontiguousarray(
                values[rows], dtype='<f8').view(np.uint8).reshape(-1, 8 * n)


def _cdr_records(head, count, fields):
    """``head``'s bytes, then ``count`` records of ``fields`` (each row of its values)."""
    start = head.offset
    first, size0 = _record_layout(start, fields)
    second, size1 = _record_layout(start + size0, fields)
    third, size2 = _record_layout(start + size0 + size1, fields)
    # From the second record on the alignment repeats (each record ends where it began,
    # modulo 8), so they share one layout and are written as the columns of one block.
    assert (second, size1) == (third, size2), 'CDR records without a fixed stride'
    body = np.zeros(size0 + size1 * max(count - 1, 0) if count else 0, dtype=np.uint8)
    if count:
        _fill_records(body[:size0].reshape(1, size0), first, fields, slice(0, 1))
    if count > 1:
        _fill_records(body[size0:].reshape(count - 1, size1), second, fields,
                      slice(1, count))
    return b''.join(head.parts) + body.tobytes()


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

def rotations_to_quaternions(rotations):
    """Convert ``(N, 3, 3)`` rotations to unit quaternions ``(N, 4)`` ``(x, y, z, w)``, ``w >= 0``.

    Vectorised: the same construction as Eigen's (and so ``pinocchio.Quaternion``'s), from
    the trace when it is positive, else from the largest diagonal element.
    """
    m = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
    quat = np.empty((m.shape[0], 4))
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    pos = trace > 0.0
    if np.any(pos):
        mp = m[pos]
        t = np.sqrt(trace[pos] + 1.0)
        h = 0.5 / t
        quat[pos] = np.stack([(mp[:, 2, 1] - mp[:, 1, 2]) * h, (mp[:, 0, 2] - mp[:, 2, 0]) * h,
                              (mp[:, 1, 0] - mp[:, 0, 1]) * h, 0.5 * t], axis=1)
    rest = np.nonzero(~pos)[0]
    if rest.size:
        d = m[rest][:, [0, 1, 2], [0, 1, 2]]
        i = np.where(d[:, 1] > d[:, 0], 1, 0)
        i = np.where(d[:, 2] > d[np.arange(rest.size), i], 2, i)
        j, n = (i + 1) % 3, (i + 2) % 3
        r, mr = np.arange(rest.size), m[rest]
        t = np.sqrt(mr[r, i, i] - mr[r, j, j] - mr[r, n, n] + 1.0)
        h = 0.5 / t
        q = np.empty((rest.size, 4))
        q[r, i] = 0.5 * t
        q[:, 3] = (mr[r, n, j] - mr[r, j, n]) * h
        q[r, j] = (mr[r, j, i] + mr[r, i, j]) * h
        q[r, n] = (mr[r, n, i] + mr[r, i, n]) * h
        quat[rest] = q
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return np.where(quat[:, 3:4] < 0.0, -quat, quat)


def _path_arrays(positions, rotations, stamps):
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    rotations = np.asarray(rotations, dtype=float)
    if rotations.shape[0] != positions.shape[0]:
        raise InvalidInputError(f'{rotations.shape[0]} rotations for {positions.shape[0]} '
                                'positions')
    if rotations.shape[1:] == (3, 3):
        quats = rotations_to_quaternions(rotations)
    else:
        quats = rotations.reshape(-1, 4) / np.linalg.norm(rotations.reshape(-1, 4), axis=1,
                                                          keepdims=True)
    if stamps is None:
        sec = nanosec = np.zeros(positions.shape[0], dtype=np.int64)
        first = Time()
    else:
        stamps = list(stamps)
        if stamps and not isinstance(stamps[0], (int, float, np.number)):
            stamps = [_as_time(stamp) for stamp in stamps]
            sec = np.array([s.sec for s in stamps], dtype=np.int64)
            nanosec = np.array([s.nanosec for s in stamps], dtype=np.int64)
        else:
            seconds = np.asarray(stamps, dtype=float)
            if np.any(seconds < 0.0):
                raise InvalidInputError('a time stamp cannot be negative, got '
                                        f'{seconds[seconds < 0.0][0]} s')
            sec, nanosec = _durations(seconds, 'time stamp')
        if len(sec) != positions.shape[0]:
            raise InvalidInputError(f'{len(sec)} stamps for {positions.shape[0]} poses')
        first = Time(sec=int(sec[0]), nanosec=int(nanosec[0])) if len(sec) else Time()
    return positions, quats, sec, nanosec, first


def poses_to_path(positions, rotations, frame_id, stamps=None):
    """Build a ``nav_msgs/Path`` from sampled TCP poses.

    :param positions: ``(N, 3)`` metres.
    :param rotations: ``(N, 3, 3)`` rotation matrices or ``(N, 4)`` quaternions
        ``(x, y, z, w)``.
    :param frame_id: frame of the path and of every pose.
    :param stamps: ``(N,)`` seconds (or ``Time`` messages), or ``None`` (zero stamps).
    :returns: ``nav_msgs.msg.Path``.
    """
    positions, quats, sec, nanosec, first = _path_arrays(positions, rotations, stamps)
    path = Path(header=Header(frame_id=frame_id, stamp=first))
    poses = path.poses
    for p, q, s, ns in zip(positions.tolist(), quats.tolist(), sec.tolist(), nanosec.tolist()):
        pose = PoseStamped()
        header = pose.header
        header.frame_id = frame_id
        header.stamp.sec, header.stamp.nanosec = s, ns
        point, orientation = pose.pose.position, pose.pose.orientation
        point.x, point.y, point.z = p
        orientation.x, orientation.y, orientation.z, orientation.w = q
        poses.append(pose)
    return path


def path_to_cdr(positions, rotations, frame_id, stamps=None):
    """Serialize what :func:`poses_to_path` builds (same arguments), with numpy.

    For ``Publisher.publish`` (raw): see :func:`trajectory_to_cdr`.

    :returns: ``bytes``: CDR, little endian, with its encapsulation header.
    """
    positions, quats, sec, nanosec, first = _path_arrays(positions, rotations, stamps)
    head = _CdrWriter()
    head.time(first)
    head.string(frame_id)
    head.u32(positions.shape[0])
    frame = frame_id.encode() + b'\x00'
    fields = [('time', 2, np.stack([sec, nanosec], axis=1)), ('string', frame, None),
              ('f8', 7, np.concatenate([positions, quats], axis=1))]
    return _cdr_records(head, positions.shape[0], fields)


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
