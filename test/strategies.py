"""Hypothesis strategies for hostile messages, and the in-process rig they are fired at.

Every strategy draws a :class:`Case`: which input it goes to (a topic or a service of
``trajectory_server``), which defect it carries, and a ``build(ctx)`` that makes the message
for the current state ``ctx`` (a :class:`Context`: the planned end configuration and its
TCP pose, so a collinear CIRC or a too-early arrival is relative to where the motion would
really start). Each case carries exactly one defect, so the reason the server must give is
known: ``build`` returns ``(message, keywords)`` where every keyword group (a tuple of
alternatives) must appear in the rejection text, e.g. ``('point 3',)`` and the joint name.

The :class:`Rig` runs ``trajectory_server`` and ``arm_sim`` in one :class:`RosHarness`,
records ``~/status``, the setpoint stream and the arm's ``~/status``, and checks the
aggregated invariants (:func:`stream_violations`, :func:`reason_problems`).
"""

import contextlib
from dataclasses import dataclass
import math
import re
import string

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion
from hypothesis import given, HealthCheck, settings, strategies as st
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
import numpy as np
import pinocchio as pin
from rig import InProcessRig
from ros_helpers import RosHarness
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cp_ptp_planner.ros import conversions

NS = '/trajectory_server'
#: Inputs of the server that take requests (topics and GetPlan services).
REQUEST_KINDS = ('ptp', 'ptp_pose', 'lin', 'circ', 'spline', 'plan_lin', 'move_lin',
                 'move_ptp_pose')
NON_FINITE = (math.nan, math.inf, -math.inf)
#: Names and frames: printable, no quotes or backslashes (they appear verbatim in reasons).
_NAME_ALPHABET = string.ascii_letters + string.digits + '_/-. '


@dataclass(frozen=True)
class Context:
    """Where the next request would start: robot description plus the planned end.

    :ivar names: planned joint names, planner order.
    :ivar lower: ``(n,)`` lower position limits.
    :ivar upper: ``(n,)`` upper position limits.
    :ivar base_frame: the server's base frame.
    :ivar q_start: ``(n,)`` configuration the next motion starts from.
    :ivar start_pose: ``pin.SE3`` TCP pose at ``q_start``.
    """

    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    base_frame: str
    q_start: np.ndarray
    start_pose: object


@dataclass(frozen=True)
class Case:
    """One hostile input.

    :ivar kind: the input: one of :data:`REQUEST_KINDS` or ``'joint_states'``.
    :ivar defect: short label of the defect (for the figures).
    :ivar build: ``build(ctx) -> (message, keywords)``; ``keywords`` is a list of tuples,
        one alternative of each must appear in the rejection reason.
    :ivar expect: ``'rejected'`` (one rejected status) or ``'ignored'`` (no status, the
        node's state unchanged; used for ``joint_states``).
    """

    kind: str
    defect: str
    build: object
    expect: str = 'rejected'


# ----------------------------------------------------------------------------- pieces

def names_text():
    """Joint or frame names that are not the robot's (never empty)."""
    return st.text(_NAME_ALPHABET, min_size=1, max_size=24).filter(lambda s: s.strip() != '')


def unit_quaternions():
    """Random unit quaternions as ``(x, y, z, w)`` arrays."""
    comp = st.floats(-1.0, 1.0, allow_nan=False)
    return st.tuples(comp, comp, comp, comp).map(_normalised)


def _normalised(xyzw):
    v = np.array(xyzw, dtype=float)
    n = np.linalg.norm(v)
    return np.array([0.0, 0.0, 0.0, 1.0]) if n < 0.1 else v / n


def offsets(low, high):
    """3-vectors with a norm in ``[low, high]`` (random direction)."""
    comp = st.floats(-1.0, 1.0, allow_nan=False)
    return st.tuples(st.tuples(comp, comp, comp), st.floats(low, high)).map(_scaled)


def _scaled(args):
    d, length = args
    d = np.array(d, dtype=float)
    n = np.linalg.norm(d)
    d = np.array([1.0, 0.0, 0.0]) if n < 0.1 else d / n
    return d * length


def pose_msg(position, xyzw):
    """``geometry_msgs/Pose`` from a position and an ``(x, y, z, w)`` quaternion."""
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in xyzw)
    return Pose(position=Point(x=x, y=y, z=z),
                orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def se3_xyzw(se3):
    """``(position, (x, y, z, w))`` of a ``pin.SE3``."""
    q = pin.Quaternion(se3.rotation)
    return np.array(se3.translation), np.array(q.coeffs())


@dataclass(frozen=True)
class PoseDefect:
    """A defect of one pose: ``apply(position, xyzw, what)`` -> ``(pos, xyzw, keywords)``."""

    label: str
    field: str
    index: int
    value: float

    def apply(self, position, xyzw, what):
        position, xyzw = np.array(position, float), np.array(xyzw, float)
        if self.label == 'nan_position':
            position[self.index] = self.value
            return position, xyzw, [(f'{what} position',), ('NaN or Inf',)]
        if self.label == 'nan_orientation':
            xyzw[self.index] = self.value
            return position, xyzw, [(f'{what} orientation',), ('NaN or Inf',)]
        if self.label == 'zero_quaternion':
            return position, np.zeros(4), [(f'{what} orientation',), ('zero quaternion',)]
        # unnormalised: scaled by value, far enough from 1 to be refused
        return position, xyzw * self.value, [(f'{what} orientation',), ('norm',)]


def pose_defects():
    """Draw a defect of a pose's numbers: NaN/Inf anywhere, zero or unnormalised quaternion."""
    return st.one_of(
        st.builds(PoseDefect, st.just('nan_position'), st.just('position'),
                  st.integers(0, 2), st.sampled_from(NON_FINITE)),
        st.builds(PoseDefect, st.just('nan_orientation'), st.just('orientation'),
                  st.integers(0, 3), st.sampled_from(NON_FINITE)),
        st.builds(PoseDefect, st.just('zero_quaternion'), st.just('orientation'),
                  st.just(0), st.just(0.0)),
        st.builds(PoseDefect, st.just('unnormalised'), st.just('orientation'), st.just(0),
                  st.one_of(st.floats(1e-3, 0.99), st.floats(1.01, 1e6))))


def _stamped(pose, frame):
    return PoseStamped(header=Header(frame_id=frame), pose=pose)


# ----------------------------------------------------------------------------- ~/ptp

def _ptp_message(ctx, positions, names=None, times=None):
    names = list(ctx.names) if names is None else list(names)
    msg = JointTrajectory(joint_names=names)
    for k, p in enumerate(positions):
        point = JointTrajectoryPoint(positions=[float(v) for v in p])
        if times is not None:
            point.time_from_start = conversions.seconds_to_duration(times[k]) \
                if times[k] >= 0 else _negative_duration(times[k])
        msg.points.append(point)
    return msg


def _negative_duration(seconds):
    sec = math.floor(seconds)
    return Duration(sec=int(sec), nanosec=min(int(round((seconds - sec) * 1e9)), 999999999))


def _targets(ctx, rng, count):
    """``count`` valid targets near the start, inside the limits."""
    lo, up = np.asarray(ctx.lower), np.asarray(ctx.upper)
    q = ctx.q_start + rng.uniform(-0.5, 0.5, size=(count, len(ctx.names)))
    return np.clip(q, lo + 0.01, up - 0.01)


@st.composite
def hostile_ptp(draw):
    """Draw a ``~/ptp`` JointTrajectory with one defect."""
    defect = draw(st.sampled_from([
        'non_finite', 'unknown_name', 'duplicate_name', 'missing_name', 'length_mismatch',
        'no_points', 'no_names', 'out_of_limit', 'negative_time', 'non_increasing_time',
        'too_early', 'huge_non_finite_last', 'huge_out_of_limit_last', 'many_unknown']))
    seed = draw(st.integers(0, 2**32 - 1))
    count = draw(st.integers(1, 5))
    k = draw(st.integers(0, count - 1))
    j = draw(st.integers(0, 5))
    value = draw(st.sampled_from(NON_FINITE))
    name = draw(names_text())
    margin = draw(st.one_of(st.floats(1e-6, 1e3), st.just(1e300)))
    side = draw(st.sampled_from((-1.0, 1.0)))
    shuffle = draw(st.booleans())
    huge = draw(st.integers(1000, 20000))

    def build(ctx):
        rng = np.random.default_rng(seed)
        n = len(ctx.names)
        jj = j % n
        names = list(ctx.names)
        order = rng.permutation(n) if shuffle else np.arange(n)
        pts = _targets(ctx, rng, count)
        msg_names = [names[i] for i in order]
        rows = [list(p[order]) for p in pts]
        if defect == 'non_finite':
            rows[k][jj] = value
            return _ptp_message(ctx, rows, msg_names), [(f'point {k}',),
                                                        (f"'{msg_names[jj]}'",)]
        if defect == 'unknown_name':
            if name in names:
                return None
            msg_names[jj] = name
            return _ptp_message(ctx, rows, msg_names), [('unknown',), (name,)]
        if defect == 'duplicate_name':
            msg_names.append(msg_names[jj])
            rows = [r + [r[jj]] for r in rows]
            return _ptp_message(ctx, rows, msg_names), [('more than once',),
                                                        (msg_names[jj],)]
        if defect == 'missing_name':
            gone = msg_names.pop(jj)
            rows = [r[:jj] + r[jj + 1:] for r in rows]
            return _ptp_message(ctx, rows, msg_names), [('does not name',), (gone,)]
        if defect == 'length_mismatch':
            rows[k] = rows[k] + [0.0] if shuffle else rows[k][:-1]
            return _ptp_message(ctx, rows, msg_names), [(f'point {k}',), ('positions',)]
        if defect == 'no_points':
            return _ptp_message(ctx, [], msg_names), [('no points',)]
        if defect == 'no_names':
            return _ptp_message(ctx, rows, []), [('does not name',), (names[0],)]
        if defect == 'out_of_limit':
            limit = ctx.upper[jj] if side > 0 else ctx.lower[jj]
            pts[k, jj] = limit + side * margin
            rows = [list(p[order]) for p in pts]
            return _ptp_message(ctx, rows, msg_names), [
                (f'point {k}',), (names[jj],), ('limits',)]
        if defect == 'negative_time':
            times = [-margin if margin < 1e9 else -1e9] + [1.0 + i for i in range(1, count)]
            return _ptp_message(ctx, rows, msg_names, times), [('point 0',), ('negative',)]
        if defect == 'non_increasing_time':
            if count < 2:
                return None
            kk = max(k, 1)
            times = [1.0 + i for i in range(count)]
            times[kk] = times[kk - 1] - (0.0 if shuffle else min(margin, 0.5))
            return _ptp_message(ctx, rows, msg_names, times), [
                (f'point {kk}',), ('strictly increasing',)]
        if defect == 'too_early':
            # every point at least 0.2 rad from the previous one, arriving within 1 ms each
            pts = np.array([ctx.q_start] * count)
            sign = 1.0 if ctx.q_start[jj] < 0 else -1.0
            for i in range(count):
                pts[i, jj] = ctx.q_start[jj] + (0.2 + 0.1 * i) * sign
            rows = [list(p[order]) for p in pts]
            times = [1e-3 * (i + 1) for i in range(count)]
            return _ptp_message(ctx, rows, msg_names, times), [('too early',),
                                                               ('at the earliest',)]
        if defect in ('huge_non_finite_last', 'huge_out_of_limit_last'):
            pts = _targets(ctx, rng, huge)
            if defect == 'huge_non_finite_last':
                pts[-1, jj] = value
                keys = [(f'point {huge - 1}',), (f"'{names[jj]}'",)]
            else:
                pts[-1, jj] = ctx.upper[jj] + 1.0
                keys = [(f'point {huge - 1}',), (names[jj],), ('limits',)]
            return _ptp_message(ctx, pts), keys
        # many_unknown: thousands of names, one position each
        extra = [f'{name}_{i}' for i in range(huge)]
        rows = [list(p) + [0.0] * huge for p in pts]
        return _ptp_message(ctx, rows, names + extra), [('unknown',), (extra[0],)]

    return Case('ptp', defect, build)


# ----------------------------------------------------------------------------- poses

@st.composite
def hostile_pose_request(draw, kind):
    """Draw a ``~/ptp_pose`` / ``~/lin`` PoseStamped with one defect."""
    # an unreachable LIN goal costs a full path sampling: keep it a small share
    defect = draw(st.sampled_from(['numbers'] * 4 + ['frame'] * 2 + ['unreachable']
                                  * (2 if kind == 'ptp_pose' else 1)))
    pd = draw(pose_defects())
    frame = draw(names_text())
    offset = draw(offsets(0.02, 0.1))
    far = draw(offsets(1.6, 3.0))   # from the base: beyond the UR5's 1.24 m reach
    xyzw = draw(unit_quaternions())
    what = f'{kind} goal pose'

    def build(ctx):
        position = ctx.start_pose.translation + offset
        if defect == 'numbers':
            p, q, keys = pd.apply(position, xyzw, what)
            return _stamped(pose_msg(p, q), ''), keys
        if defect == 'frame':
            if frame == ctx.base_frame:
                return None
            return _stamped(pose_msg(position, xyzw), frame), [(f"'{frame}'",), ('frame',)]
        return (_stamped(pose_msg(far, xyzw), ctx.base_frame),
                [('reach', 'jumps', 'singular', 'workspace')])

    label = pd.label if defect == 'numbers' else defect
    return Case(kind, label, build)


@st.composite
def hostile_circ(draw):
    """Draw a ``~/circ`` PoseArray with one defect."""
    defect = draw(st.sampled_from(['count', 'via_non_finite', 'goal_numbers', 'frame',
                                   'collinear', 'coincident']))
    count = draw(st.sampled_from([0, 1, 3, 4, 7]))
    pd = draw(pose_defects())
    frame = draw(names_text())
    d = draw(offsets(0.03, 0.1))
    side = draw(offsets(0.02, 0.05))
    lam = draw(st.floats(0.1, 0.9))
    which = draw(st.integers(0, 2))
    value = draw(st.sampled_from(NON_FINITE))
    c = draw(st.integers(0, 2))

    def build(ctx):
        p0, xyzw = se3_xyzw(ctx.start_pose)
        goal = p0 + d
        via = p0 + 0.5 * d + np.cross(d, side) / max(np.linalg.norm(d), 1e-9)
        msg = PoseArray(header=Header(frame_id=''))
        if defect == 'count':
            msg.poses = [pose_msg(p0 + d * (i + 1) / (count + 1), xyzw) for i in range(count)]
            return msg, [('exactly 2',), (f'has {count} poses',)]
        if defect == 'via_non_finite':
            via[c] = value
            msg.poses = [pose_msg(via, xyzw), pose_msg(goal, xyzw)]
            return msg, [('CIRC via point',), ('NaN or Inf',)]
        if defect == 'goal_numbers':
            p, q, keys = pd.apply(goal, xyzw, 'CIRC goal pose')
            msg.poses = [pose_msg(via, xyzw), pose_msg(p, q)]
            return msg, keys
        if defect == 'frame':
            if frame == ctx.base_frame:
                return None
            msg.header.frame_id = frame
            msg.poses = [pose_msg(via, xyzw), pose_msg(goal, xyzw)]
            return msg, [(f"'{frame}'",), ('frame',)]
        if defect == 'collinear':
            via = p0 + lam * d
            msg.poses = [pose_msg(via, xyzw), pose_msg(goal, xyzw)]
            return msg, [('collinear',)]
        if which == 0:       # via on the start
            msg.poses = [pose_msg(p0, xyzw), pose_msg(goal, xyzw)]
        elif which == 1:     # via on the goal
            msg.poses = [pose_msg(goal, xyzw), pose_msg(goal, xyzw)]
        else:                # goal on the start
            msg.poses = [pose_msg(via, xyzw), pose_msg(p0, xyzw)]
        return msg, [('coincide',)]

    label = pd.label if defect == 'goal_numbers' else defect
    return Case('circ', label, build)


@st.composite
def hostile_spline(draw):
    """Draw a ``~/spline`` nav_msgs/Path with one defect."""
    defect = draw(st.sampled_from(['empty', 'path_frame', 'pose_frame', 'pose_numbers',
                                   'duplicate', 'huge_non_finite_last']))
    count = draw(st.integers(2, 6))
    k = draw(st.integers(0, count - 1))
    pd = draw(pose_defects())
    frame = draw(names_text())
    steps = draw(st.lists(offsets(0.02, 0.05), min_size=6, max_size=6))
    huge = draw(st.integers(1000, 5000))
    xyzw = draw(unit_quaternions())

    def build(ctx):
        p0, _ = se3_xyzw(ctx.start_pose)
        positions = list(p0 + np.cumsum(steps[:count], axis=0))
        path = Path(header=Header(frame_id=ctx.base_frame))
        if defect == 'empty':
            return path, [('no poses',)]
        if defect == 'huge_non_finite_last':
            rng = np.random.default_rng(huge)
            pts = p0 + np.cumsum(rng.uniform(-0.01, 0.01, (huge, 3)), axis=0)
            path.poses = [_stamped(pose_msg(p, xyzw), '') for p in pts]
            path.poses[-1].pose.position.z = math.nan
            return path, [(f'path pose {huge - 1}',), ('NaN or Inf',)]
        poses = [_stamped(pose_msg(p, xyzw), '') for p in positions]
        path.poses = poses
        if defect == 'path_frame' or defect == 'pose_frame':
            if frame == ctx.base_frame:
                return None
            if defect == 'path_frame':
                path.header.frame_id = frame
                return path, [(f"'{frame}'",), ('frame',)]
            poses[k].header.frame_id = frame
            return path, [(f'path pose {k}',), (f"'{frame}'",)]
        if defect == 'pose_numbers':
            p, q, keys = pd.apply(positions[k], xyzw, f'path pose {k}')
            poses[k] = _stamped(pose_msg(p, q), '')
            path.poses = poses
            return path, keys
        kk = min(k, count - 2)
        poses[kk + 1] = _stamped(pose_msg(positions[kk], xyzw), '')
        path.poses = poses
        return path, [('coincide',)]

    label = pd.label if defect == 'pose_numbers' else defect
    return Case('spline', label, build)


# ----------------------------------------------------------------------------- services

@st.composite
def hostile_get_plan(draw, kind):
    """Draw a ``~/plan_lin``, ``~/move_lin`` or ``~/move_ptp_pose`` request, one defect."""
    choices = ['goal_numbers'] * 3 + ['goal_frame', 'start_frame', 'unreachable']
    choices += ['start_numbers'] * 2
    if kind != 'plan_lin':
        choices += ['start_mismatch'] * 2
    defect = draw(st.sampled_from(choices))
    pd = draw(pose_defects())
    frame = draw(names_text())
    offset = draw(offsets(0.02, 0.08))
    away = draw(offsets(0.01, 0.3))
    far = draw(offsets(1.6, 3.0))   # from the base: beyond the UR5's 1.24 m reach
    motion = 'ptp_pose' if kind == 'move_ptp_pose' else 'lin'

    def build(ctx):
        p0, xyzw = se3_xyzw(ctx.start_pose)
        req = GetPlan.Request()
        req.goal = _stamped(pose_msg(p0 + offset, xyzw), '')
        if defect == 'goal_numbers':
            p, q, keys = pd.apply(p0 + offset, xyzw, f'{motion} goal pose')
            req.goal = _stamped(pose_msg(p, q), ctx.base_frame)
            return req, keys
        if defect in ('goal_frame', 'start_frame'):
            if frame == ctx.base_frame:
                return None
            target = req.goal if defect == 'goal_frame' else req.start
            if defect == 'start_frame':
                req.start = _stamped(pose_msg(p0, xyzw), frame)
            else:
                target.header.frame_id = frame
            return req, [(f"'{frame}'",), ('frame',),
                         (f'{motion} {defect.split("_")[0]} pose',)]
        if defect == 'start_numbers':
            p, q, keys = pd.apply(p0, xyzw, f'{motion} start pose')
            req.start = _stamped(pose_msg(p, q), ctx.base_frame)
            return req, keys
        if defect == 'start_mismatch':
            req.start = _stamped(pose_msg(p0 + away, xyzw), ctx.base_frame)
            return req, [('start pose',), ('away',)]
        req.goal = _stamped(pose_msg(far, xyzw), '')
        return req, [('reach', 'jumps', 'singular', 'workspace')]

    label = pd.label if defect.endswith('numbers') else defect
    return Case(kind, label, build)


# ----------------------------------------------------------------------------- joint_states

@st.composite
def hostile_joint_states(draw):
    """Draw a ``joint_states`` message the server must ignore (keeping its state)."""
    defect = draw(st.sampled_from(['non_finite', 'length_mismatch', 'missing_name',
                                   'duplicate_name']))
    j = draw(st.integers(0, 5))
    value = draw(st.sampled_from(NON_FINITE))

    def build(ctx):
        names = list(ctx.names)
        jj = j % len(names)
        positions = [MARKER] * len(names)
        if defect == 'non_finite':
            positions[jj] = value
        elif defect == 'length_mismatch':
            positions.pop(jj)
        elif defect == 'missing_name':
            names.pop(jj)
            positions.pop(jj)
        else:
            names.append(names[jj])
            positions.append(MARKER)
        return JointState(name=names, position=positions), []

    return Case('joint_states', defect, build, expect='ignored')


#: Position value of hostile joint_states; a state containing it was wrongly accepted.
MARKER = 0.123456789


def hostile_cases():
    """Every hostile input of the server, one strategy."""
    return st.one_of(
        hostile_ptp(), hostile_pose_request('ptp_pose'), hostile_pose_request('lin'),
        hostile_circ(), hostile_spline(), hostile_get_plan('plan_lin'),
        hostile_get_plan('move_lin'), hostile_get_plan('move_ptp_pose'),
        hostile_joint_states())


# ----------------------------------------------------------------------------- checks

_TRACEBACK = re.compile(r'Traceback|File "|<class |^\s*\w*(Error|Exception)\s*(\(|$)')


def draw_examples(strategy, count):
    """``count`` examples of a strategy, reproducibly (outside of ``@given``)."""
    out = []

    @settings(max_examples=count * 3, database=None, deadline=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(strategy)
    def collect(case):
        if len(out) < count:
            out.append(case)
    collect()
    return out


def has_keyword(text, keyword):
    """``keyword`` in ``text``; a keyword ending in a digit must not continue with one."""
    pattern = re.escape(keyword) + (r'(?!\d)' if keyword[-1:].isdigit() else '')
    return re.search(pattern, text) is not None


def reason_problems(message, reason, keywords):
    """Why a rejection text is not one a person can act on (empty list: it is).

    :param message: the status ``message``.
    :param reason: the status value ``reason``.
    :param keywords: list of alternatives tuples that must each appear.
    :returns: list of problems in words.
    """
    problems = []
    if not reason or len(reason.strip()) < 15:
        problems.append(f'reason too short: {reason!r}')
    if reason and reason not in message:
        problems.append('the status message does not contain the reason')
    if _TRACEBACK.search(reason or ''):
        problems.append(f'reason looks like a traceback or an exception repr: {reason!r}')
    if 'internal error' in (reason or ''):
        problems.append(f'an internal error, not a reason about the input: {reason!r}')
    for group in keywords:
        if not any(has_keyword(reason or '', kw) for kw in group):
            problems.append(f'reason does not name any of {group}: {reason!r}')
    return problems


def skip_unless_selected(request):
    """Skip a ``slow`` test unless the run selected slow tests (``-m slow``)."""
    import pytest
    if 'slow' not in (request.config.getoption('markexpr') or ''):
        pytest.skip('long version: run it with make fuzz / make soak (-m slow)')


# ----------------------------------------------------------------------------- the rig

class Rig(InProcessRig):
    """The in-process rig (:class:`rig.InProcessRig`) with direct access to the server.

    The fuzz suite hands most messages straight to the server's callbacks
    (:meth:`deliver`) and plans each case from the server's own planned end
    (:meth:`context`): both need the node object.
    """

    def __init__(self, ros, server_params=None, record_stream=True):
        params = {'robot': 'ur5', **(server_params or {})}
        super().__init__(ros, params, record_stream)
        self._callbacks = None
        self.check_alone()

    @property
    def executor(self):
        """Return the server's MotionExecutor."""
        return self.server.motion_executor

    @property
    def lock(self):
        """Return the lock guarding the server's executor."""
        return self.server.lock

    @property
    def joint_state(self):
        """Return the server's latest ``joint_states`` positions."""
        return self.server.joint_state

    def context(self):
        """Return the :class:`Context` of the next request (planned end, its TCP pose)."""
        with self.lock:
            q = np.array(self.executor.planned_end(), dtype=float)
        return Context(tuple(self.names), np.array(self.robot.lower),
                       np.array(self.robot.upper), self.server.base_frame, q,
                       self.robot.fk(q))

    def deliver(self, case_kind, msg):
        """Hand a message to the callback the server's threads would call for it.

        The callbacks are taken from the server's own subscriptions and services (with
        whatever wrapping the node registered), so this is what a subscriber or a service
        call delivers, minus the transport.

        :returns: the service response, or ``None`` for a topic.
        """
        if self._callbacks is None:
            s = self.server
            subs = (list(s.subscriptions) + list(s.stream_node.subscriptions)
                    + list(s.request_node.subscriptions))
            self._callbacks = {sub.topic_name: sub.callback for sub in subs}
            self._callbacks.update({srv.service_name: srv.callback for srv in s.services})
        name = 'joint_states' if case_kind == 'joint_states' else f'{NS}/{case_kind}'
        if not name.startswith('/'):
            name = '/' + name
        callback = self._callbacks[name]
        if case_kind in ('plan_lin', 'move_lin', 'move_ptp_pose'):
            return callback(msg, GetPlan.Response())
        callback(msg)
        return None


def make_rig(server_params=None, record_stream=True):
    """Return a context manager giving a :class:`Rig`; everything closes at the end."""
    @contextlib.contextmanager
    def managed():
        with RosHarness() as ros:
            rig = Rig(ros, server_params, record_stream)
            try:
                yield rig
            finally:
                rig.client.close()
    return managed()
