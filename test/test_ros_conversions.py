"""Message conversions on hand-built messages, without ``rclpy.init()``."""

import struct

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion
from hypothesis import given, settings, strategies as st
from nav_msgs.msg import Path
import numpy as np
import pinocchio as pin
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker

from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.ros import conversions as cv

NAMES = ['a', 'b', 'c']


def _pose(xyz=(0.1, 0.2, 0.3), xyzw=(0.0, 0.0, 0.0, 1.0)):
    x, y, z = xyz
    qx, qy, qz, qw = xyzw
    return Pose(position=Point(x=x, y=y, z=z),
                orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def _traj(names, points, times=None):
    msg = JointTrajectory(joint_names=list(names))
    for k, positions in enumerate(points):
        point = JointTrajectoryPoint(positions=[float(v) for v in positions])
        if times is not None:
            point.time_from_start = cv.seconds_to_duration(times[k])
        msg.points.append(point)
    return msg


# ---------------------------------------------------------------------------- time

@pytest.mark.parametrize('seconds, sec, nanosec', [
    (0.0, 0, 0), (1.5, 1, 500_000_000), (2.999999999_9, 3, 0), (-0.25, -1, 750_000_000)])
def test_seconds_to_duration_splits_and_carries(seconds, sec, nanosec):
    d = cv.seconds_to_duration(seconds)
    assert (d.sec, d.nanosec) == (sec, nanosec)
    assert cv.duration_to_seconds(d) == pytest.approx(seconds, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(min_value=0.0, max_value=1e6, allow_nan=False))
def test_time_round_trip_within_a_nanosecond(seconds):
    stamp = cv.seconds_to_time(seconds)
    assert 0 <= stamp.nanosec < 1_000_000_000
    assert abs(cv.time_to_seconds(stamp) - seconds) <= 1e-9 + 1e-15 * seconds


def test_bad_times_rejected():
    with pytest.raises(InvalidInputError, match='finite'):
        cv.seconds_to_duration(float('nan'))
    with pytest.raises(InvalidInputError, match='negative'):
        cv.seconds_to_time(-1.0)
    with pytest.raises(InvalidInputError, match='int32'):
        cv.seconds_to_duration(3e9)
    assert cv.time_to_seconds(Time(sec=3, nanosec=250_000_000)) == 3.25
    assert cv.duration_to_seconds(Duration(sec=-2, nanosec=500_000_000)) == -1.5


# ---------------------------------------------------------------------------- poses

def test_pose_to_se3_round_trip():
    rotation = pin.rpy.rpyToMatrix(0.3, -0.7, 2.1)
    se3 = pin.SE3(rotation, np.array([0.4, -0.2, 0.9]))
    pose = cv.se3_to_pose(se3)
    back = cv.pose_to_se3(pose)
    assert np.allclose(back.rotation, rotation, atol=1e-12)
    assert np.allclose(back.translation, [0.4, -0.2, 0.9])
    assert pose.orientation.w >= 0.0


def test_pose_to_se3_quaternion_convention_is_xyzw():
    half = np.sqrt(0.5)
    se3 = cv.pose_to_se3(_pose(xyzw=(0.0, 0.0, half, half)))   # 90 deg about z
    assert np.allclose(se3.rotation @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])


def test_small_quaternion_deviation_is_normalised():
    se3 = cv.pose_to_se3(_pose(xyzw=(0.0, 0.0, 0.0, 1.0005)))
    assert np.allclose(se3.rotation, np.eye(3), atol=1e-12)
    half = np.sqrt(0.5) * (1 - 4e-4)
    se3 = cv.pose_to_se3(_pose(xyzw=(half, 0.0, 0.0, half)))
    assert np.allclose(se3.rotation.T @ se3.rotation, np.eye(3), atol=1e-12)


@pytest.mark.parametrize('pose, match', [
    (_pose(xyzw=(0.0, 0.0, 0.0, 0.0)), 'zero quaternion'),
    (_pose(xyzw=(0.0, 0.0, 0.0, 1.01)), 'normalise it'),
    (_pose(xyzw=(0.5, 0.5, 0.5, 0.4)), 'norm 0.9'),
    (_pose(xyz=(float('nan'), 0.0, 0.0)), 'goal position contains NaN'),
    (_pose(xyzw=(0.0, float('inf'), 0.0, 1.0)), 'goal orientation contains NaN or Inf'),
])
def test_bad_poses_rejected(pose, match):
    with pytest.raises(InvalidInputError, match=match):
        cv.pose_to_se3(pose, 'goal')


def test_check_frame():
    cv.check_frame(Header(frame_id=''), 'base_link')
    cv.check_frame(Header(frame_id='base_link'), 'base_link')
    with pytest.raises(InvalidInputError, match="'tool0'.*'base_link'"):
        cv.check_frame(Header(frame_id='tool0'), 'base_link', 'LIN goal')
    stamped = PoseStamped(header=Header(frame_id='world'), pose=_pose())
    with pytest.raises(InvalidInputError, match="'world'"):
        cv.pose_stamped_to_se3(stamped, 'base_link')


def test_path_to_poses_checks_every_frame_and_pose():
    path = Path(header=Header(frame_id='base_link'))
    for k in range(3):
        path.poses.append(PoseStamped(pose=_pose(xyz=(k * 0.1, 0.0, 0.5))))
    poses = cv.path_to_poses(path, 'base_link')
    assert [p.translation[0] for p in poses] == pytest.approx([0.0, 0.1, 0.2])
    path.poses[1].header.frame_id = 'camera'
    with pytest.raises(InvalidInputError, match="path pose 1 is in frame 'camera'"):
        cv.path_to_poses(path, 'base_link')
    path.poses[1].header.frame_id = ''
    path.poses[2].pose.orientation.w = 0.0
    with pytest.raises(InvalidInputError, match='path pose 2 orientation is the zero'):
        cv.path_to_poses(path, 'base_link')
    with pytest.raises(InvalidInputError, match='no poses'):
        cv.path_to_poses(Path(), 'base_link')


def test_pose_array_to_circ():
    goal = _pose(xyz=(0.3, 0.1, 0.2), xyzw=(1.0, 0.0, 0.0, 0.0))
    via = Pose(position=Point(x=0.2, y=0.2, z=0.2),
               orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=0.0))   # ignored
    via_xyz, goal_se3 = cv.pose_array_to_circ(PoseArray(poses=[via, goal]), 'base')
    assert via_xyz.tolist() == [0.2, 0.2, 0.2]
    assert np.allclose(goal_se3.rotation, np.diag([1.0, -1.0, -1.0]))
    with pytest.raises(InvalidInputError, match='has 1 poses; it needs exactly 2'):
        cv.pose_array_to_circ(PoseArray(poses=[goal]), 'base')
    with pytest.raises(InvalidInputError, match="frame 'map'"):
        cv.pose_array_to_circ(PoseArray(header=Header(frame_id='map'), poses=[via, goal]),
                              'base')


# ---------------------------------------------------------------------------- joints

def test_joint_trajectory_reordered_and_timed():
    msg = _traj(['c', 'a', 'b'], [[3, 1, 2], [30, 10, 20]], times=[0.5, 1.25])
    points, times = cv.joint_trajectory_to_waypoints(msg, NAMES)
    assert points.tolist() == [[1, 2, 3], [10, 20, 30]]
    assert times.tolist() == [0.5, 1.25]


def test_thousands_of_unknown_names_are_counted_not_listed():
    extra = [f'x{i}' for i in range(5000)]
    msg = _traj(NAMES + extra, [[0.0] * (3 + len(extra))])
    with pytest.raises(InvalidInputError) as err:
        cv.joint_trajectory_to_waypoints(msg, NAMES)
    text = str(err.value)
    assert "'x0'" in text and "'x9'" in text and "'x10'" not in text
    assert 'and 4990 more' in text and len(text) < 400


def test_joint_trajectory_all_zero_times_is_none():
    points, times = cv.joint_trajectory_to_waypoints(_traj(NAMES, [[1, 2, 3]]), NAMES)
    assert times is None and points.shape == (1, 3)


@pytest.mark.parametrize('names, points, times, match', [
    (['a', 'b', 'x'], [[1, 2, 3]], None, r"unknown joint\(s\) \['x'\]"),
    (['a', 'b', 'b'], [[1, 2, 3]], None, r"\['b'\] more than once"),
    (['a', 'b'], [[1, 2]], None, r"does not name joint\(s\) \['c'\]"),
    (NAMES, [[1, 2, 3], [1, 2]], None, 'point 1 has 2 positions but 3 joint names'),
    (NAMES, [], None, 'no points'),
    (NAMES, [[1, float('nan'), 3]], None, "point 0 has a non-finite position for joint 'b'"),
    (NAMES, [[1, 2, 3], [1, 2, float('inf')]], None, "joint 'c'"),
    (NAMES, [[1, 2, 3], [4, 5, 6]], [1.0, 1.0], 'point 1 has 1 s after 1 s'),
    (NAMES, [[1, 2, 3], [4, 5, 6]], [2.0, 1.0], 'strictly increasing'),
    (NAMES, [[1, 2, 3], [4, 5, 6]], [-1.0, 1.0], 'negative'),
])
def test_bad_joint_trajectories_rejected(names, points, times, match):
    with pytest.raises(InvalidInputError, match=match):
        cv.joint_trajectory_to_waypoints(_traj(names, points, times), NAMES)


def test_joint_state_to_positions_reorders_and_ignores_extra_joints():
    msg = JointState(name=['finger', 'c', 'a', 'b'], position=[9.0, 3.0, 1.0, 2.0])
    assert cv.joint_state_to_positions(msg, NAMES).tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(InvalidInputError, match=r"does not name joint\(s\) \['b'\]"):
        cv.joint_state_to_positions(JointState(name=['a', 'c'], position=[1.0, 3.0]), NAMES)
    with pytest.raises(InvalidInputError, match='2 positions but 3 names'):
        cv.joint_state_to_positions(JointState(name=NAMES, position=[1.0, 3.0]), NAMES)
    with pytest.raises(InvalidInputError, match="'c' is nan"):
        cv.joint_state_to_positions(
            JointState(name=NAMES, position=[1.0, 2.0, float('nan')]), NAMES)


def _expect_same(reader, msg):
    """The reader gives what joint_state_to_positions gives: the values or the error."""
    try:
        expected = cv.joint_state_to_positions(msg, NAMES)
    except InvalidInputError as err:
        with pytest.raises(InvalidInputError) as got:
            reader.positions(msg)
        assert str(got.value) == str(err)
        return None
    q = reader.positions(msg)
    assert q.tolist() == expected.tolist()
    return q


def test_joint_state_reader_reuses_the_order_and_checks_every_message():
    reader = cv.JointStateReader(NAMES)
    first = JointState(name=['finger', 'c', 'a', 'b'], position=[9.0, 3.0, 1.0, 2.0])
    assert _expect_same(reader, first).tolist() == [1.0, 2.0, 3.0]
    # the same names: the cached order, new values (not the first message's)
    again = JointState(name=['finger', 'c', 'a', 'b'], position=[0.5, -3.0, -1.0, 7.0])
    assert _expect_same(reader, again).tolist() == [-1.0, 7.0, -3.0]
    # every message is checked, also with the names of a good one before
    bad_value = float('nan')
    for position in ([0.0, 3.0, bad_value, 2.0], [0.0, float('inf'), 1.0, 2.0],
                     [0.0, 3.0, 1.0], [0.0, 3.0, 1.0, 2.0, 5.0]):
        _expect_same(reader, JointState(name=['finger', 'c', 'a', 'b'], position=position))
    # a NaN in the ignored extra joint is no error (as before)
    assert _expect_same(reader, JointState(name=['finger', 'c', 'a', 'b'],
                                           position=[bad_value, 3.0, 1.0, 2.0])) is not None
    # other names: worked out again (and checked again)
    assert _expect_same(reader, JointState(name=['b', 'a', 'c'],
                                           position=[2.0, 1.0, 3.0])).tolist() == [1.0, 2.0, 3.0]
    _expect_same(reader, JointState(name=['a', 'c'], position=[1.0, 3.0]))
    _expect_same(reader, JointState(name=['a', 'a', 'b', 'c'], position=[1.0, 1.0, 2.0, 3.0]))
    # finite values whose sum overflows: still accepted
    huge = JointState(name=['b', 'a', 'c'], position=[1e308, 1e308, 1e308])
    assert _expect_same(reader, huge).tolist() == [1e308] * 3
    # the values of a message that went through the middleware (array('d') positions)
    sent = deserialize_message(serialize_message(JointState(
        name=['b', 'a', 'c'], position=[0.25, -0.5, 4.0])), JointState)
    assert _expect_same(reader, sent).tolist() == [-0.5, 0.25, 4.0]


@settings(max_examples=60)
@given(st.lists(st.sampled_from(['a', 'b', 'c', 'd']), min_size=0, max_size=5),
       st.lists(st.sampled_from([0.0, 1.5, -2.0, float('nan'), float('inf'), 1e308]),
                min_size=0, max_size=5),
       st.integers(1, 3))
def test_joint_state_reader_matches_joint_state_to_positions(names, values, repeats):
    reader = cv.JointStateReader(NAMES)
    good = JointState(name=['c', 'b', 'a'], position=[3.0, 2.0, 1.0])
    _expect_same(reader, good)
    for _ in range(repeats):
        _expect_same(reader, JointState(name=names, position=values))
        _expect_same(reader, good)


def _cdr_expect_same(reader, data):
    """``positions_cdr`` of ``data`` against ``joint_state_to_positions`` of its message."""
    msg = deserialize_message(data, JointState)
    try:
        expected = cv.joint_state_to_positions(msg, NAMES)
    except InvalidInputError as err:
        with pytest.raises(InvalidInputError) as got:
            reader.positions_cdr(data)
        assert str(got.value) == str(err)
        return None, None
    q, repeated = reader.positions_cdr(data)
    assert q.tolist() == expected.tolist()
    return q, repeated


_SERIALIZED = {}      # content of a JointState (its stamp aside) -> its bytes


def _stamped(msg, sec, nanosec):
    """``serialize_message`` of ``msg`` with this stamp; the same bytes for the same content.

    rclpy's serializer leaves the CDR alignment padding as it finds it in memory, so two
    serializations of one message may differ there. A publisher that sends the same
    message again with a new stamp only (as ``arm_sim`` at rest does) changes bytes 4-11:
    so the content is serialized once and the stamp written into those bytes.
    """
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    key = repr((list(msg.name), list(msg.position), list(msg.velocity), list(msg.effort),
                msg.header.frame_id))
    data = _SERIALIZED.get(key)
    if data is None:
        data = _SERIALIZED[key] = bytearray(serialize_message(msg))
    struct.pack_into('<iI', data, 4, sec, nanosec)
    return bytes(data)


def test_joint_state_reader_cdr_repeats_only_the_same_message_but_for_its_stamp():
    reader = cv.JointStateReader(NAMES)
    still = JointState(name=['c', 'a', 'b'], position=[3.0, 1.0, 2.0], velocity=[0.0] * 3)
    q, repeated = _cdr_expect_same(reader, _stamped(still, 5, 10))
    assert q.tolist() == [1.0, 2.0, 3.0] and not repeated
    # a new stamp only: the same array again, nothing deserialized
    for sec, nanosec in ((5, 4_000_010), (6, 0), (-1, 999_999_999)):
        again, repeated = reader.positions_cdr(_stamped(still, sec, nanosec))
        assert repeated and again is q
    # any other content is read in full: a position, a velocity, the frame, an effort
    for change in (lambda m: setattr(m, 'position', [3.0, 1.0, 2.5]),
                   lambda m: setattr(m, 'velocity', [0.0, 1e-300, 0.0]),
                   lambda m: setattr(m.header, 'frame_id', 'x'),
                   lambda m: setattr(m, 'effort', [1.0, 2.0, 3.0])):
        other = JointState(name=list(still.name), position=list(still.position),
                           velocity=list(still.velocity))
        change(other)
        got, repeated = _cdr_expect_same(reader, _stamped(other, 5, 10))
        assert not repeated and got is not q
        # the one before is the reference: the still message differs from it again
        got, repeated = _cdr_expect_same(reader, _stamped(still, 5, 10))
        assert not repeated
        q = got
    # the same content with other CDR padding bytes is read in full (and equal)
    data = bytearray(_stamped(still, 7, 0))
    frame_end = 4 + 8 + 4 + 1          # header, stamp, frame_id length, '\0'
    data[frame_end:frame_end + 3] = b'\xaa\xbb\xcc'    # the padding before the names
    got, repeated = reader.positions_cdr(bytes(data))
    assert not repeated and got.tolist() == [1.0, 2.0, 3.0]
    # a message read with positions() in between ends the repeat
    reader.positions(still)
    assert not reader.positions_cdr(_stamped(still, 8, 0))[1]
    assert reader.positions_cdr(_stamped(still, 9, 0))[1]


def test_joint_state_reader_cdr_checks_a_repeat_of_a_rejected_message():
    reader = cv.JointStateReader(NAMES)
    bad = JointState(name=['a', 'b', 'c'], position=[1.0, float('nan'), 3.0])
    for sec in (1, 2, 3):      # rejected every time, with the same reason
        assert _cdr_expect_same(reader, _stamped(bad, sec, 0)) == (None, None)
    with pytest.raises(InvalidInputError, match='cannot deserialize'):
        reader.positions_cdr(b'\x00\x01\x00\x00\x01')
    good = JointState(name=['a', 'b', 'c'], position=[1.0, 2.0, 3.0])
    assert _cdr_expect_same(reader, _stamped(good, 1, 0))[1] is False
    assert reader.positions_cdr(_stamped(good, 2, 0))[1] is True


@settings(max_examples=60)
@given(st.lists(st.tuples(st.sampled_from([(['a', 'b', 'c'], [1.0, 2.0, 3.0]),
                                           (['c', 'b', 'a'], [1.0, 2.0, 3.0]),
                                           (['a', 'b', 'c'], [1.0, 2.0, float('nan')]),
                                           (['a', 'b'], [1.0, 2.0]),
                                           (['a', 'b', 'c'], [1.0, 2.0, 3.5])]),
                          st.integers(0, 2 ** 31 - 1), st.integers(0, 999_999_999)),
                min_size=1, max_size=12))
def test_joint_state_reader_cdr_matches_joint_state_to_positions(sequence):
    reader = cv.JointStateReader(NAMES)
    previous = None
    for (names, values), sec, nanosec in sequence:
        msg = JointState(name=list(names), position=list(values))
        q, repeated = _cdr_expect_same(reader, _stamped(msg, sec, nanosec))
        # a repeat is exactly the same content as the message before, accepted
        assert bool(repeated) == (q is not None and previous == (names, values))
        previous = (names, values) if q is not None else None


@settings(max_examples=40)
@given(st.integers(-2 ** 31, 2 ** 31 - 1), st.integers(0, 2 ** 32 - 1), st.text(max_size=9))
def test_cdr_stamp_reads_the_header_stamp(sec, nanosec, frame):
    for msg in (JointState(), JointTrajectory()):
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.header.frame_id = frame
        stamp = cv.cdr_stamp(serialize_message(msg))
        assert isinstance(stamp, Time) and (stamp.sec, stamp.nanosec) == (sec, nanosec)


def test_setpoint_to_msg():
    msg = cv.setpoint_to_msg(NAMES, 12.5, [1, 2, 3], [0.1, 0.2, 0.3], [0, 0, -1])
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 500_000_000)
    assert list(msg.joint_names) == NAMES and len(msg.points) == 1
    point = msg.points[0]
    assert list(point.positions) == [1, 2, 3]
    assert list(point.velocities) == [0.1, 0.2, 0.3]
    assert list(point.accelerations) == [0, 0, -1]
    assert (point.time_from_start.sec, point.time_from_start.nanosec) == (0, 0)
    stamp = Time(sec=4, nanosec=7)
    assert cv.setpoint_to_msg(NAMES, stamp, [0] * 3, [0] * 3, [0] * 3).header.stamp == stamp


def test_trajectory_to_msg_round_trips_through_waypoints():
    times = np.array([0.0, 0.004, 0.008])
    q = np.arange(9.0).reshape(3, 3)
    msg = cv.trajectory_to_msg(NAMES, times, q, q * 2, q * 3, stamp=1.0, frame_id='base')
    assert msg.header.frame_id == 'base' and msg.header.stamp.sec == 1
    assert [cv.duration_to_seconds(p.time_from_start) for p in msg.points] == \
        pytest.approx(times.tolist())
    assert list(msg.points[2].velocities) == (q[2] * 2).tolist()
    points, _ = cv.joint_trajectory_to_waypoints(msg, ['b', 'c', 'a'])
    assert points[:, 0].tolist() == q[:, 1].tolist()
    bare = cv.trajectory_to_msg(NAMES, times, q)
    assert list(bare.points[0].velocities) == [] and bare.header.stamp.sec == 0
    with pytest.raises(InvalidInputError, match='3 position rows for 2 times'):
        cv.trajectory_to_msg(NAMES, times[:2], q)


def _reference_trajectory(names, times, q, qd, qdd, stamp, frame_id):
    """``trajectory_to_msg`` as it was written first: one point message at a time."""
    points = [JointTrajectoryPoint(
        positions=q[k].tolist(), velocities=[] if qd is None else qd[k].tolist(),
        accelerations=[] if qdd is None else qdd[k].tolist(),
        time_from_start=cv.seconds_to_duration(times[k])) for k in range(len(times))]
    return JointTrajectory(header=Header(stamp=cv.seconds_to_time(stamp), frame_id=frame_id),
                           joint_names=list(names), points=points)


_NAME = st.text(st.characters(codec='utf-8', exclude_characters='\x00'), max_size=9)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 30), st.integers(1, 7), st.integers(0, 3), _NAME,
       st.lists(_NAME, min_size=7, max_size=7), st.floats(0.0, 1e6), st.integers(0, 2**31))
def test_trajectory_to_msg_and_its_cdr_are_the_point_by_point_message(
        n_points, n_joints, filled, frame_id, names, stamp, seed):
    # Alignment in CDR depends on the lengths of the strings before the points and on the
    # joint count: random names, frame ids and shapes; times on and next to whole seconds.
    rng = np.random.default_rng(seed)
    times = np.sort(rng.choice([rng.uniform(0.0, 5.0), 1.0 - 1e-10, 2.0, 0.9999999995],
                               n_points))
    q = rng.normal(size=(n_points, n_joints)) * 10.0 ** rng.integers(-5, 5)
    qd = q * 0.5 if filled & 1 else None
    qdd = -q if filled & 2 else None
    names = names[:n_joints]
    expected = _reference_trajectory(names, times, q, qd, qdd, stamp, frame_id)
    assert cv.trajectory_to_msg(names, times, q, qd, qdd, stamp=stamp,
                                frame_id=frame_id) == expected
    raw = cv.trajectory_to_cdr(names, times, q, qd, qdd, stamp=stamp, frame_id=frame_id)
    assert deserialize_message(raw, JointTrajectory) == expected


def test_the_cdr_forms_refuse_what_the_messages_refuse():
    with pytest.raises(InvalidInputError, match='3 position rows for 2 times'):
        cv.trajectory_to_cdr(NAMES, [0.0, 0.1], np.zeros((3, 3)))
    with pytest.raises(InvalidInputError, match='duration must be finite'):
        cv.trajectory_to_cdr(NAMES, [0.0, float('nan')], np.zeros((2, 3)))
    with pytest.raises(InvalidInputError, match='does not fit into int32 seconds'):
        cv.trajectory_to_msg(NAMES, [0.0, 3e9], np.zeros((2, 3)))
    with pytest.raises(InvalidInputError, match='1 rotations for 2 positions'):
        cv.path_to_cdr(np.zeros((2, 3)), np.zeros((1, 4)) + 1.0, 'base')
    with pytest.raises(InvalidInputError, match='time stamp cannot be negative'):
        cv.path_to_cdr(np.zeros((1, 3)), np.eye(3)[None], 'base', stamps=[-1.0])


def _turns():
    """Rotations of every branch of the quaternion construction: positive trace, and each
    diagonal element the largest (half turns about x, y, z and near them)."""
    rotations = [pin.SE3.Random().rotation for _ in range(200)]
    for axis in np.eye(3):
        for angle in (np.pi, np.pi - 1e-9, 2.5, -2.9):
            for tilt in (np.zeros(3), np.array([0.01, -0.02, 0.03])):
                rotations.append(pin.exp3(angle * axis + tilt))
    return np.stack(rotations + [np.eye(3)])


def test_rotations_to_quaternions_match_pinocchio_and_rotation_to_quaternion():
    rotations = _turns()
    quats = cv.rotations_to_quaternions(rotations)
    for r, q in zip(rotations, quats):
        one = cv.rotation_to_quaternion(r)
        np.testing.assert_allclose(q, [one.x, one.y, one.z, one.w], rtol=0, atol=4e-16)
        assert q[3] >= 0.0
        back = pin.Quaternion(q[3], q[0], q[1], q[2]).toRotationMatrix()
        np.testing.assert_allclose(back, r, atol=1e-14)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 25), _NAME, st.booleans(), st.booleans(), st.integers(0, 2**31))
def test_poses_to_path_and_its_cdr_are_the_pose_by_pose_message(
        n_poses, frame_id, stamped, matrices, seed):
    rng = np.random.default_rng(seed)
    rotations = _turns()[rng.integers(0, 220, n_poses)]
    positions = rng.normal(size=(n_poses, 3))
    stamps = np.sort(rng.uniform(0.0, 3.0, n_poses)) if stamped else None
    quats = cv.rotations_to_quaternions(rotations) * rng.uniform(0.5, 2.0, (n_poses, 1))
    given_rotations = rotations if matrices else quats
    path = cv.poses_to_path(positions, given_rotations, frame_id, stamps=stamps)
    assert path.header.frame_id == frame_id and len(path.poses) == n_poses
    first = cv.seconds_to_time(stamps[0]) if stamped and n_poses else Time()
    assert path.header.stamp == first
    for k, pose in enumerate(path.poses):
        assert pose.header.frame_id == frame_id
        assert pose.header.stamp == (cv.seconds_to_time(stamps[k]) if stamped else Time())
        p, o = pose.pose.position, pose.pose.orientation
        assert [p.x, p.y, p.z] == positions[k].tolist()
        if matrices:
            one = cv.rotation_to_quaternion(rotations[k])
            expected = [one.x, one.y, one.z, one.w]
        else:
            expected = (quats[k] / np.linalg.norm(quats[k])).tolist()
        np.testing.assert_allclose([o.x, o.y, o.z, o.w], expected, rtol=0, atol=4e-16)
    raw = cv.path_to_cdr(positions, given_rotations, frame_id, stamps=stamps)
    assert deserialize_message(raw, Path) == path


def test_positions_to_joint_state():
    msg = cv.positions_to_joint_state(NAMES, 2.0, [1, 2, 3], [0.5, 0, 0])
    assert list(msg.name) == NAMES and list(msg.position) == [1, 2, 3]
    assert list(msg.velocity) == [0.5, 0, 0] and list(msg.effort) == []
    assert msg.header.stamp.sec == 2
    assert cv.joint_state_to_positions(msg, NAMES).tolist() == [1, 2, 3]


# ---------------------------------------------------------------------------- paths, RViz

def test_poses_to_path_from_matrices_and_quaternions():
    positions = np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.5]])
    rotations = np.stack([np.eye(3), pin.rpy.rpyToMatrix(0.0, 0.0, np.pi / 2)])
    path = cv.poses_to_path(positions, rotations, 'base', stamps=[0.0, 0.5])
    assert path.header.frame_id == 'base' and len(path.poses) == 2
    assert path.poses[1].header.stamp.nanosec == 500_000_000
    back = cv.path_to_poses(path, 'base')
    assert np.allclose(back[1].rotation, rotations[1])
    assert np.allclose(back[1].translation, positions[1])
    quats = np.array([[0, 0, 0, 2.0], [0, 0, 1.0, 1.0]])            # normalised on the way
    path = cv.poses_to_path(positions, quats, 'base')
    assert path.poses[1].pose.orientation.z == pytest.approx(np.sqrt(0.5))
    with pytest.raises(InvalidInputError, match='1 rotations for 2 positions'):
        cv.poses_to_path(positions, rotations[:1], 'base')


def test_path_markers():
    positions = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0.1, 0]])
    array = cv.path_markers(positions, positions[[0, 2]], [0.1, 0.1, 0.0], 'base', 'lin')
    kinds = [(m.action, m.type) for m in array.markers]
    assert kinds[0][0] == Marker.DELETEALL
    assert [k[1] for k in kinds[1:]] == [Marker.LINE_STRIP, Marker.SPHERE_LIST, Marker.SPHERE]
    assert len(array.markers[1].points) == 3 and len(array.markers[2].points) == 2
    assert array.markers[3].pose.position.y == 0.1
    assert all(m.header.frame_id == 'base' and m.ns == 'lin' for m in array.markers)
    assert len({m.id for m in array.markers[1:]}) == 3
    assert len(cv.path_markers(positions, None, None, 'base', 'lin').markers) == 2


def test_status_msg():
    msg = cv.status_msg('WARN', 'trajectory_server', 'slowed down',
                        {'request_id': 7, 'factor': 0.123456789, 'q': np.array([1.0, 2.5])})
    assert msg.level == DiagnosticStatus.WARN
    assert cv.status_values(msg) == {'request_id': '7', 'factor': '0.123457',
                                     'q': '[1, 2.5]'}
    assert cv.status_msg(DiagnosticStatus.ERROR, 'n', 'm').level == DiagnosticStatus.ERROR
    assert cv.status_msg('ok', 'n', 'm').level == DiagnosticStatus.OK
    with pytest.raises(InvalidInputError, match="unknown diagnostic level 'FATAL'"):
        cv.status_msg('FATAL', 'n', 'm')


def _counting_deserializer(monkeypatch):
    calls = []
    real = cv.deserialize_message

    def counted(data, msg_type):
        calls.append(msg_type)
        return real(data, msg_type)
    monkeypatch.setattr(cv, 'deserialize_message', counted)
    return calls


def test_joint_state_reader_cdr_reads_a_moving_arm_without_deserializing(monkeypatch):
    reader = cv.JointStateReader(NAMES)
    calls = _counting_deserializer(monkeypatch)
    moving = JointState(name=['c', 'a', 'b', 'finger'], position=[3.0, 1.0, 2.0, 0.0],
                        velocity=[0.1] * 4)
    moving.header.frame_id = 'base'
    q, repeated = _cdr_expect_same(reader, _stamped(moving, 1, 0))
    assert q.tolist() == [1.0, 2.0, 3.0] and not repeated
    seen = len(calls)
    for k in range(1, 6):       # new positions, velocities and stamps: read in place
        moving.position = [3.0 + k, 1.0 - k, 2.0 * k, float('nan')]
        moving.velocity = [0.1 * k] * 4
        got, repeated = reader.positions_cdr(_stamped(moving, 1, k))
        assert got.tolist() == [1.0 - k, 2.0 * k, 3.0 + k] and not repeated
    assert len(calls) == seen         # nothing deserialized by the reader
    # a non-finite planned position, a new frame or new names: deserialized, as before
    for change, error in ((lambda m: setattr(m, 'position', [float('inf'), 1.0, 2.0, 0.0]),
                           'must be finite'),
                          (lambda m: setattr(m.header, 'frame_id', 'world'), None),
                          (lambda m: setattr(m, 'name', ['a', 'c', 'b', 'finger']), None)):
        change(moving)
        before = len(calls)
        got, _ = _cdr_expect_same(reader, _stamped(moving, 2, 0))
        assert len(calls) == before + 1       # the reader deserialized it
        assert (got is None) == (error is not None)
        moving.position = [3.0, 1.0, 2.0, 0.0]
        _cdr_expect_same(reader, _stamped(moving, 3, 0))


@settings(max_examples=80)
@given(st.text(max_size=9), st.permutations(['a', 'b', 'c', 'wrist_extra_joint']),
       st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=4,
                max_size=4), st.lists(st.floats(allow_nan=False, allow_infinity=False),
                                      min_size=4, max_size=4),
       st.sampled_from([0, 4]))
def test_joint_state_reader_cdr_finds_the_positions_of_any_frame_and_names(
        frame, names, first, second, efforts):
    # Frame and name lengths move the positions' offset and its alignment padding.
    reader = cv.JointStateReader(NAMES)
    msg = JointState(name=list(names), position=list(first), effort=[0.5] * efforts)
    msg.header.frame_id = frame
    _cdr_expect_same(reader, _stamped(msg, 1, 0))
    msg.position = list(second)
    q, repeated = _cdr_expect_same(reader, _stamped(msg, 1, 1))
    assert not repeated or list(second) == list(first)
    assert reader._layout is not None


_NAME = st.text(st.characters(blacklist_characters='\x00'), max_size=12)


@settings(max_examples=80)
@given(st.lists(_NAME, unique=True, max_size=8), _NAME,
       st.integers(-2**31, 2**31 - 1), st.integers(0, 999_999_999), st.data())
def test_joint_state_layout_places_the_stamp_positions_and_velocities(
        names, frame, sec, nanosec, data):
    # Frame and name lengths (in UTF-8 bytes) move every later offset and its padding.
    layout = cv.joint_state_layout(names, frame)
    assert layout is not None
    n = len(names)
    assert layout.count == n
    values = st.lists(st.floats(width=64, allow_nan=False), min_size=n, max_size=n)
    q, qd = np.array(data.draw(values)), np.array(data.draw(values))
    written = bytearray(layout.template)
    struct.pack_into('<iI', written, 4, sec, nanosec)
    written[layout.position:layout.position + 8 * n] = q.astype('<f8').tobytes()
    written[layout.velocity:layout.velocity + 8 * n] = qd.astype('<f8').tobytes()
    back = deserialize_message(bytes(written), JointState)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (sec, nanosec)
    assert back.header.frame_id == frame and list(back.name) == names
    assert np.asarray(back.position).tobytes() == q.tobytes()
    assert np.asarray(back.velocity).tobytes() == qd.tobytes() and len(back.effort) == 0
    # the other way: serialize_message puts the values where the layout says
    msg = JointState(name=names, position=q.tolist(), velocity=qd.tolist())
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    data_out = serialize_message(msg)
    assert len(data_out) == len(written) and layout.names_match(data_out)
    assert np.frombuffer(data_out, '<f8', n, layout.position).tobytes() == q.tobytes()
    assert np.frombuffer(data_out, '<f8', n, layout.velocity).tobytes() == qd.tobytes()
    # another frame or other names of the same length do not match
    for other_names, other_frame in ((names, frame + 'x'), (names[:-1] + ['\x01'], frame)):
        if n and other_names != names or other_frame != frame:
            other = JointState(name=other_names, position=q.tolist(), velocity=qd.tolist())
            other.header.frame_id = other_frame
            assert not layout.names_match(serialize_message(other))


def test_joint_state_layout_padding_is_no_part_of_the_match():
    # Writers may leave anything in the alignment padding: a match all the same.
    layout = cv.joint_state_layout(['ab', 'c'], 'f')
    msg = JointState(name=['ab', 'c'], position=[1.0, 2.0])
    msg.header.frame_id = 'f'
    data = bytearray(serialize_message(msg))
    assert layout.names_match(bytes(data))
    mask = np.frombuffer(layout._mask.to_bytes(layout.position - 12, 'little'), np.uint8)
    pads = 12 + np.flatnonzero(mask == 0)
    assert pads.size     # 'f\0' (2 bytes) then the names' count: 2 bytes of padding
    for k in pads:
        data[k] = 0xA5
    assert layout.names_match(bytes(data))
    data[pads[0] - 1] ^= 1      # a byte of the frame's value
    assert not layout.names_match(bytes(data))


@pytest.mark.parametrize('change', ['big endian', 'a value elsewhere', 'longer'])
def test_joint_state_layout_is_none_when_the_serializer_writes_otherwise(monkeypatch, change):
    # The rules are checked against serialize_message: any other bytes give no layout
    # (the callers then build or deserialize the messages).
    real = cv.serialize_message

    def other(msg):
        data = real(msg)
        if change == 'big endian':
            return b'\x00\x00' + data[2:]
        if change == 'a value elsewhere':     # a bit of the last velocity
            return data[:-5] + bytes([data[-5] ^ 1]) + data[-4:]
        return data + bytes(4)
    cv._cached_layout.cache_clear()
    monkeypatch.setattr(cv, 'serialize_message', other)
    try:
        assert cv.joint_state_layout(['j1', 'j2', 'j3']) is None
        monkeypatch.setattr(cv, 'serialize_message', real)
        assert cv.joint_state_layout(['j1', 'j2', 'j3']) is None     # cached per names
        assert cv.joint_state_layout(['j1', 'j2']) is not None
    finally:
        cv._cached_layout.cache_clear()


def test_joint_state_reader_cdr_reads_in_place_whatever_the_padding(monkeypatch):
    # The rmw leaves whatever was in its buffer in the alignment padding: a moving arm's
    # next message with other padding bytes is still read in place, not deserialized.
    reader = cv.JointStateReader(NAMES)
    msg = JointState(name=['c', 'a', 'b'], position=[3.0, 1.0, 2.0], velocity=[0.0] * 3)
    msg.header.frame_id = 'f'
    _cdr_expect_same(reader, _stamped(msg, 1, 0))
    calls = _counting_deserializer(monkeypatch)
    layout = cv.joint_state_layout(msg.name, 'f')
    mask = np.frombuffer(layout._mask.to_bytes(layout.position - 12, 'little'), np.uint8)
    msg.position = [6.0, 4.0, 5.0]
    data = bytearray(_stamped(msg, 1, 4_000_000))
    for k in 12 + np.flatnonzero(mask == 0):
        data[k] ^= 0x5A
    q, repeated = reader.positions_cdr(bytes(data))
    assert q.tolist() == [4.0, 5.0, 6.0] and not repeated and calls == []
