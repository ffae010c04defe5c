"""Hostile ``joint_trajectory`` messages against ``arm_sim`` (its own subscribed topic).

:func:`arm_cases` draws ``trajectory_msgs/JointTrajectory`` messages, each tagged by
construction with what ``arm_sim`` must do with it (its module docstring):

- ``ignored`` (malformed): NaN/Inf in a position or a given velocity, unknown, duplicated
  or missing joint names, no names, length mismatches of positions or velocities, no
  points, several points all at ``time_from_start`` 0, negative, non-increasing or absurd
  (above 600 s, ``nanosec`` outside ``[0, 1e9)``) ``time_from_start``, and huge messages
  (thousands of points with the defect in the last one, thousands of unknown names). One
  WARN on ``~/status`` that names the point / joint / field, ``ignored_messages`` + 1,
  nothing else changes (command, trajectory, last setpoint, fault);
- ``fault`` (well-formed, beyond the guard): a setpoint or a trajectory point beyond a
  position limit (1e-6 rad up to 1e300), a setpoint step, a given velocity, a trajectory
  segment or a first-point jump faster than the velocity limit, a cubic segment that
  overshoots a limit between two points inside it. One ERROR naming the joint and the
  limit, the position held, the next message ignored without a status, ``~/reset``
  clears it;
- ``accepted`` (valid, slow, inside the limits, joint names in any order): setpoints
  (stamped zero, negative, past or future, after a previous setpoint: later, earlier or
  zero-stamped), one up to a position limit, trajectories of 1-6 points with all, some or
  no velocities, from now, a past or a future stamp, one ending exactly at a limit, and
  thousands of points. No status; the command follows the message.

Most messages go straight to the node's subscription callback ``_on_trajectory`` (the
message object its subscriber would deliver) with the publication timer stopped and
``_on_timer`` called by the test, so thousands of examples stay cheap and the state is
exact; a few tens go through the real ``joint_trajectory`` topic with the node spinning.
Between examples the node is reset to home (no fault, no trajectory, no last setpoint).

CI runs :data:`CI_EXAMPLES` examples; ``make fuzz`` (``CP_PTP_FUZZ_EXAMPLES=10000``,
``-m slow``) runs the long version. Both print their figures.
"""

from collections import Counter
import dataclasses
from dataclasses import dataclass, field
import functools
import gc
import math
import os
import random
import threading
import time
import traceback

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from ros_helpers import RosHarness
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from strategies import (draw_examples, names_text, NON_FINITE, reason_problems,
                        skip_unless_selected)
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cp_ptp_planner.ros import conversions
from cp_ptp_planner.ros.arm_sim import (
    ArmSim, InterpolatedTrajectory, MAX_TIME_FROM_START, POSITION_TOLERANCE,
    VELOCITY_ABS_TOLERANCE)

pytestmark = [pytest.mark.ros]

#: Examples of the CI run (part of ``make test``), and the size of its huge messages.
CI_EXAMPLES = 3000
CI_HUGE = (1000, 3000)
#: How long the harness waits for the spinning node (a job run, joint_states published), s.
#: Generous: CI's two loaded cores stretched a wait past 30 s after the direct examples; a
#: node that hangs still fails, at the test's timeout. (On a shared two-core machine at
#: load 4-7 the topic test took 4.6-12 s after the direct examples and 6.7-7.2 s alone,
#: its cases 76-101 ms at the median either way; the direct examples' garbage, collected
#: in one full collection of up to 670 ms during the topic test, is now collected when the
#: ``direct`` fixture ends.)
NODE_WAIT = 90.0
#: Size of the huge messages of the long run (and of the topic cases).
FUZZ_HUGE = (1000, 5000)
#: Examples of the ``make fuzz`` run.
FUZZ_EXAMPLES = int(os.environ.get('CP_PTP_FUZZ_EXAMPLES', '10000'))
PUBLISH_RATE = 100.0
NAMESPACE = '/arm_fuzz'
NS = 10**9
#: Accepted trajectories keep this far from the limits (rad): their cubics stay inside.
MARGIN = 0.5
WARN_PREFIX = 'ignored joint_trajectory: '
FAULT_PREFIX = 'fault, holding position: '


# ----------------------------------------------------------------------------- context

@dataclass(frozen=True)
class ArmContext:
    """What a case is built against: the arm's description and the node clock.

    :ivar names: joint names, arm order.
    :ivar home: ``(n,)`` the command after a reset.
    :ivar period: ``1 / publish_rate``, s.
    :ivar tolerance: ``velocity_tolerance`` (relative).
    :ivar now_ns: node clock when the case is built, ns.
    """

    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    max_velocity: np.ndarray
    home: np.ndarray
    period: float
    tolerance: float
    now_ns: int

    @property
    def limit(self):
        """Fastest speed the velocity guard lets through, rad/s per joint."""
        return self.max_velocity * (1.0 + self.tolerance) + VELOCITY_ABS_TOLERANCE


def seconds(ns):
    """Seconds of ``ns`` split into ``(sec, nanosec)``, added the way arm_sim adds them."""
    sec, nanosec = divmod(int(ns), NS)
    return sec + nanosec * 1e-9


@dataclass
class Draft:
    """A message under construction, in the message's own joint order.

    :ivar positions: one list per point; ``velocities`` likewise (``[]``: none given).
    :ivar times: ``time_from_start`` per point, ns, or ``None`` (all zero).
    :ivar raw: ``{point: (sec, nanosec)}`` overriding ``times`` (malformed durations).
    :ivar stamp: ``header.stamp``, ns since the epoch (may be 0 or negative).
    """

    names: list
    positions: list
    velocities: list
    times: list = None
    raw: dict = field(default_factory=dict)
    stamp: int = 0

    def message(self):
        sec, nanosec = divmod(int(self.stamp), NS)
        msg = JointTrajectory(joint_names=[str(n) for n in self.names])
        msg.header.stamp = Time(sec=sec, nanosec=nanosec)
        points = []
        for k, q in enumerate(self.positions):
            if k in self.raw:
                sec, nanosec = self.raw[k]
            elif self.times is not None:
                sec, nanosec = divmod(int(self.times[k]), NS)
            else:
                sec, nanosec = 0, 0
            points.append(JointTrajectoryPoint(
                positions=[float(v) for v in q],
                velocities=[float(v) for v in self.velocities[k]],
                time_from_start=Duration(sec=sec, nanosec=nanosec)))
        msg.points = points
        return msg


def draft(names, order, q, qd=None, times=None, stamp=0):
    """Draft of arm-order rows ``q`` (``(M, n)``) with the columns in ``order``.

    :param qd: ``(M, n)`` or a list with ``None`` for points without velocities.
    """
    order = list(order)
    rows = [list(np.asarray(p, dtype=float)[order]) for p in q]
    if qd is None:
        vel = [[] for _ in rows]
    else:
        vel = [[] if v is None else list(np.asarray(v, dtype=float)[order]) for v in qd]
    return Draft([names[i] for i in order], rows, vel,
                 None if times is None else [int(t) for t in times], stamp=int(stamp))


@dataclass
class Built:
    """One hostile input and what must come of it.

    :ivar msg: the message.
    :ivar prior: ``[(kind, message)]`` valid messages sent first (``'setpoint'`` or
        ``'trajectory'``), each accepted silently.
    :ivar keywords: alternatives groups the WARN / ERROR reason must each name.
    :ivar fault: ``(joint, violation)`` of a fault case.
    :ivar setpoint: ``(q, qd or None, stamp s or None)`` of an accepted setpoint
        (``None`` stamp: the receive time).
    :ivar trajectory: ``(times, positions, velocities or None, stamp s)`` of an accepted
        trajectory as the node must store it (arm order, current command prepended).
    """

    msg: JointTrajectory
    prior: list = field(default_factory=list)
    keywords: list = field(default_factory=list)
    fault: tuple = None
    setpoint: tuple = None
    trajectory: tuple = None


@dataclass(frozen=True)
class ArmCase:
    """A drawn case: expected outcome, defect label, ``build(ctx) -> Built or None``."""

    expect: str
    defect: str
    build: object


@dataclass(frozen=True)
class Choices:
    """The random choices of one case (the numbers come from ``seed``)."""

    seed: int
    count: int
    k: int
    j: int
    value: float
    name: str
    margin: float
    factor: float
    side: float
    shuffle: bool
    first_at_zero: bool
    velocities: str
    stamp: str
    prior: str
    huge: int


# ----------------------------------------------------------------------------- pieces

def _order(ctx, c, rng):
    n = len(ctx.names)
    return rng.permutation(n) if c.shuffle else np.arange(n)


def _prior(ctx, c, rng, allowed=('none', 'setpoint')):
    """Valid messages before the case: ``(prior list, reference q, prior stamp ns)``."""
    kind = c.prior if c.prior in allowed else 'none'
    n = len(ctx.names)
    if kind == 'setpoint':
        stamp = ctx.now_ns - int(rng.integers(NS // 2, 5 * NS))
        q = ctx.home + rng.uniform(-0.9, 0.9, n) * ctx.max_velocity * ctx.period
        return [('setpoint', draft(ctx.names, range(n), [q], stamp=stamp).message())], q, stamp
    if kind == 'trajectory':
        times, q = _knots(ctx, rng, 3, ctx.home, False)
        times = [t + 3 * NS for t in times]
        msg = draft(ctx.names, range(n), q, times=times).message()
        return [('trajectory', msg)], ctx.home.copy(), None
    return [], ctx.home.copy(), None


def _knots(ctx, rng, count, ref, first_at_zero, huge=False):
    """A slow trajectory from ``ref``: ``(times ns, q (count, n))``, inside ``MARGIN``."""
    n = len(ctx.names)
    dts = rng.integers(NS // 1000, NS // 10, count) if huge else \
        rng.integers(NS // 20, NS, count)
    steps = rng.uniform(-0.8, 0.8, (count, n)) * ctx.max_velocity * (dts[:, None] * 1e-9)
    if first_at_zero:
        dts[0] = 0
        steps[0] = rng.uniform(-0.8, 0.8, n) * ctx.max_velocity * ctx.period
    # clip is 1-Lipschitz: no step grows, and ref is inside the box
    q = np.clip(ref + np.cumsum(steps, axis=0), ctx.lower + MARGIN, ctx.upper - MARGIN)
    return [int(t) for t in np.cumsum(dts)], q


def _knot_velocities(ctx, rng, count, mode):
    """Velocities per point for ``mode`` ``'none'`` / ``'all'`` / ``'some'``."""
    if mode == 'none':
        return None
    speed = np.minimum(0.5, 0.5 * ctx.max_velocity)
    qd = list(rng.uniform(-1.0, 1.0, (count, len(ctx.names))) * speed)
    if mode == 'some' and count > 1:
        gone = rng.choice(count, size=int(rng.integers(1, count)), replace=False)
        for i in gone:
            qd[int(i)] = None
    return qd


def _trajectory_stamp(ctx, c, rng):
    if c.stamp == 'zero':
        return 0
    if c.stamp == 'negative':
        return -int(rng.integers(1, 100 * NS))
    if c.stamp in ('past', 'earlier'):
        return ctx.now_ns - int(rng.integers(NS // 100, 100 * NS))
    return ctx.now_ns + int(rng.integers(3 * NS // 10, 3 * NS))


def _setpoint_start(ctx, c):
    """The common start of a one-point setpoint case: ``(rng, prior, ref, stamp, dt)``."""
    rng = np.random.default_rng(c.seed)
    prior, ref, prior_stamp = _prior(ctx, c, rng)
    stamp, dt, _ = _setpoint_timing(ctx, c, rng, prior_stamp)
    return rng, prior, ref, stamp, dt


def _setpoint_timing(ctx, c, rng, prior_stamp):
    """``(stamp ns, dt_min, dt_max)``: the setpoint's stamp and its reference interval."""
    period = ctx.period
    if prior_stamp is None:      # no previous setpoint: the step must fit into one period
        if c.stamp == 'zero':
            return 0, period, period
        if c.stamp == 'negative':
            return -int(rng.integers(1, 100 * NS)), period, period
        if c.stamp in ('past', 'earlier'):
            return int(rng.choice([rng.integers(1, 1000),
                                   ctx.now_ns - rng.integers(0, 100 * NS)])), period, period
        return ctx.now_ns + int(rng.integers(0, 100 * NS)), period, period
    if c.stamp in ('later', 'future'):
        stamp = prior_stamp + int(rng.integers(NS // 1000, 2 * NS))
        dt = seconds(stamp) - seconds(prior_stamp)
        return stamp, dt, dt
    if c.stamp in ('earlier', 'past'):     # not after the previous one: one period
        return prior_stamp - int(rng.integers(0, NS // 4)), period, period
    # zero or negative: the receive time, at least the gap after the previous stamp
    stamp = 0 if c.stamp == 'zero' else -int(rng.integers(1, 100 * NS))
    return stamp, seconds(ctx.now_ns) - seconds(prior_stamp), math.inf


def _room(ctx, q, j):
    """``(sign, room)``: the direction of joint ``j`` with more room to its limit."""
    up = ctx.upper[j] - 1e-3 - q[j]
    down = q[j] - (ctx.lower[j] + 1e-3)
    return (1.0, up) if up >= down else (-1.0, down)


def _expected_trajectory(ref, times, q, qd, stamp):
    """The knots arm_sim must store: times s, positions, velocities (or ``None``)."""
    t = np.array([seconds(x) for x in times])
    q = np.asarray(q, dtype=float)
    v = None if qd is None or any(x is None for x in qd) else np.asarray(qd, dtype=float)
    if t[0] > 0.0:
        t = np.concatenate([[0.0], t])
        q = np.vstack([ref, q])
        if v is not None:
            v = np.vstack([np.zeros(q.shape[1]), v])
    return t, q, v, seconds(stamp)


def _side(ctx, c, j):
    """``(limit value, 'upper'/'lower', sign outward)`` for ``c.side``."""
    if c.side > 0:
        return ctx.upper[j], 'upper', 1.0
    return ctx.lower[j], 'lower', -1.0


def _base(ctx, c, rng, ref, shape):
    """A valid draft to spoil: a setpoint or a slow trajectory (message order)."""
    n = len(ctx.names)
    order = _order(ctx, c, rng)
    if shape == 'setpoint':
        q = ref + rng.uniform(-0.5, 0.5, n) * ctx.max_velocity * ctx.period
        qd = _knot_velocities(ctx, rng, 1, 'all' if c.velocities != 'none' else 'none')
        return draft(ctx.names, order, [q], qd, stamp=_trajectory_stamp(ctx, c, rng))
    count = max(c.count, 2) if c.first_at_zero else c.count
    times, q = _knots(ctx, rng, count, ref, c.first_at_zero)
    qd = _knot_velocities(ctx, rng, count, c.velocities)
    return draft(ctx.names, order, q, qd, times, _trajectory_stamp(ctx, c, rng))


# ----------------------------------------------------------------------------- ignored

def _ignored(defect, shapes=('setpoint', 'trajectory'), min_points=1):
    """Decorator: a builder of malformed drafts; the wrapped function spoils a base draft."""
    def wrap(spoil):
        @functools.wraps(spoil)
        def build(ctx, c):
            rng = np.random.default_rng(c.seed)
            prior, ref, _ = _prior(ctx, c, rng, ('none', 'setpoint', 'trajectory'))
            shape = shapes[c.seed % len(shapes)]
            d = _base(ctx, dataclasses.replace(c, count=max(c.count, min_points)), rng, ref,
                      shape)
            keywords = spoil(ctx, c, rng, d)
            if keywords is None:
                return None
            return Built(d.message(), prior, keywords)
        BUILDERS[defect] = ('ignored', build)
        return build
    return wrap


BUILDERS = {}


@_ignored('non_finite_position')
def _non_finite_position(ctx, c, rng, d):
    k, col = c.k % len(d.positions), c.j % len(d.names)
    d.positions[k][col] = c.value
    return [(f'point {k}',), (f"'{d.names[col]}'",), ('non-finite position',)]


@_ignored('non_finite_velocity')
def _non_finite_velocity(ctx, c, rng, d):
    k, col = c.k % len(d.positions), c.j % len(d.names)
    if not d.velocities[k]:
        d.velocities[k] = [0.0] * len(d.names)
    d.velocities[k][col] = c.value
    if c.shuffle and k > 0:
        d.velocities[0] = []      # a point before it without velocities (linear)
    return [(f'point {k}',), (f"'{d.names[col]}'",), ('non-finite velocity',)]


@_ignored('unknown_name')
def _unknown_name(ctx, c, rng, d):
    if c.name in ctx.names:
        return None
    d.names[c.j % len(d.names)] = c.name
    return [('unknown',), (c.name,)]


@_ignored('extra_unknown_name')
def _extra_unknown_name(ctx, c, rng, d):
    if c.name in ctx.names:
        return None
    d.names.append(c.name)
    for k in range(len(d.positions)):
        d.positions[k].append(0.0)
        if d.velocities[k]:
            d.velocities[k].append(0.0)
    return [('unknown',), (c.name,)]


@_ignored('duplicate_name')
def _duplicate_name(ctx, c, rng, d):
    col = c.j % len(d.names)
    d.names.append(d.names[col])
    for k in range(len(d.positions)):
        d.positions[k].append(d.positions[k][col])
        if d.velocities[k]:
            d.velocities[k].append(d.velocities[k][col])
    return [('more than once',), (d.names[col],)]


@_ignored('missing_name')
def _missing_name(ctx, c, rng, d):
    col = c.j % len(d.names)
    gone = d.names.pop(col)
    for k in range(len(d.positions)):
        d.positions[k].pop(col)
        if d.velocities[k]:
            d.velocities[k].pop(col)
    return [('does not name',), (gone,)]


@_ignored('no_names')
def _no_names(ctx, c, rng, d):
    d.names = []
    if c.shuffle:
        d.positions = [[] for _ in d.positions]
        d.velocities = [[] for _ in d.positions]
    return [('does not name',), (ctx.names[0],)]


def _wrong_length(c, rows, k):
    """One value too many (``c.shuffle``) or too few in ``rows[k]``."""
    if c.shuffle:
        rows[k].append(0.0)
    else:
        rows[k].pop()


@_ignored('positions_length')
def _positions_length(ctx, c, rng, d):
    k = c.k % len(d.positions)
    _wrong_length(c, d.positions, k)
    return [(f'point {k}',), ('positions',)]


@_ignored('velocities_length')
def _velocities_length(ctx, c, rng, d):
    k = c.k % len(d.positions)
    if not d.velocities[k]:
        d.velocities[k] = [0.0] * len(d.names)
    _wrong_length(c, d.velocities, k)
    return [(f'point {k}',), ('velocities',)]


@_ignored('no_points')
def _no_points(ctx, c, rng, d):
    d.positions, d.velocities, d.times = [], [], None
    return [('no points',)]


@_ignored('all_times_zero', shapes=('trajectory',), min_points=2)
def _all_times_zero(ctx, c, rng, d):
    if len(d.positions) < 2:
        return None
    d.times = None
    return [('time_from_start',), (f'{len(d.positions)} points',)]


@_ignored('negative_time', shapes=('trajectory',))
def _negative_time(ctx, c, rng, d):
    d.times[0] = -int(rng.choice([1, rng.integers(1, NS), rng.integers(NS, 1000 * NS)]))
    return [('point 0',), ('negative',)]


@_ignored('non_increasing_time', shapes=('trajectory',), min_points=2)
def _non_increasing_time(ctx, c, rng, d):
    if len(d.positions) < 2:
        return None
    k = max(c.k % len(d.positions), 1)
    back = 0 if c.shuffle else int(rng.integers(1, 2 * NS))
    d.times[k] = d.times[k - 1] - back
    if all(t == 0 for t in d.times):
        d.times[k] = -1
    return [(f'point {k}',), ('strictly increasing',)]


@_ignored('absurd_time', shapes=('trajectory',))
def _absurd_time(ctx, c, rng, d):
    k = c.k % len(d.positions)
    beyond = int(MAX_TIME_FROM_START * NS) + int(rng.choice(
        [1, rng.integers(1, NS), rng.integers(NS, 2 * 10**9 * NS)]))
    shift = beyond - d.times[k]
    d.times = d.times[:k] + [t + shift for t in d.times[k:]]
    return [(f'point {k}',), ('time_from_start',)]


@_ignored('bad_nanosec', shapes=('trajectory',))
def _bad_nanosec(ctx, c, rng, d):
    timed = [i for i, t in enumerate(d.times) if t > 0]
    k = timed[c.k % len(timed)]
    extra = int(rng.integers(1, 4))      # the same time, spelt with nanosec >= 1e9
    sec, nanosec = divmod(d.times[k], NS)
    d.raw[k] = (sec - extra, nanosec + extra * NS)
    return [(f'point {k}',), ('nanosec',)]


def _huge(ctx, c, rng, velocities):
    """Draft of thousands of slow points (the case's size), arm order, from home."""
    times, q = _knots(ctx, rng, c.huge, ctx.home, False, huge=True)
    qd = _knot_velocities(ctx, rng, c.huge, velocities)
    return draft(ctx.names, _order(ctx, c, rng), q, qd, times), times, q, qd


def _huge_ignored(defect):
    def wrap(spoil):
        def build(ctx, c):
            rng = np.random.default_rng(c.seed)
            d = _huge(ctx, c, rng, 'none')[0]
            keywords = spoil(ctx, c, rng, d)
            return Built(d.message(), [], keywords)
        BUILDERS[defect] = ('ignored', build)
        return build
    return wrap


@_huge_ignored('huge_non_finite_last')
def _huge_non_finite_last(ctx, c, rng, d):
    col = c.j % len(d.names)
    d.positions[-1][col] = c.value
    return [(f'point {len(d.positions) - 1}',), (f"'{d.names[col]}'",)]


@_huge_ignored('huge_non_increasing_last')
def _huge_non_increasing_last(ctx, c, rng, d):
    d.times[-1] = d.times[-2]
    return [(f'point {len(d.positions) - 1}',), ('strictly increasing',)]


@_huge_ignored('huge_unknown_names')
def _huge_unknown_names(ctx, c, rng, d):
    extra = [f'{c.name}_{i}' for i in range(c.huge)]
    d.names = d.names + extra
    d.positions = [p + [0.0] * c.huge for p in d.positions[:3]]
    d.velocities = [[] for _ in d.positions]
    d.times = d.times[:3]
    return [('unknown',), (extra[0],)]


# ----------------------------------------------------------------------------- faults

def _registered(outcome, defect):
    """Decorator: register ``fn`` as the builder of ``defect`` with expected ``outcome``."""
    def wrap(fn):
        BUILDERS[defect] = (outcome, fn)
        return fn
    return wrap


_fault = functools.partial(_registered, 'fault')


@_fault('setpoint_beyond_limit')
def _setpoint_beyond_limit(ctx, c):
    rng, prior, ref, stamp, dt = _setpoint_start(ctx, c)
    n = len(ctx.names)
    j = c.j % n
    q = np.clip(ref + rng.uniform(-0.5, 0.5, n) * ctx.max_velocity * min(dt, 1.0),
                ctx.lower, ctx.upper)
    limit, side, outward = _side(ctx, c, j)
    q[j] = limit + outward * c.margin
    qd = _knot_velocities(ctx, rng, 1, 'all' if c.velocities != 'none' else 'none')
    d = draft(ctx.names, _order(ctx, c, rng), [q], qd, stamp=stamp)
    joint = ctx.names[j]
    return Built(d.message(), prior, [('setpoint',), (joint,), (f'{side} position limit',)],
                 fault=(joint, f'{side} position limit'))


@_fault('setpoint_step_too_fast')
def _setpoint_step_too_fast(ctx, c):
    rng = np.random.default_rng(c.seed)
    prior, ref, prior_stamp = _prior(ctx, c, rng)
    n = len(ctx.names)
    j = c.j % n
    sign, room = _room(ctx, ref, j)
    limit = ctx.limit[j]
    if prior_stamp is not None and c.stamp not in ('earlier', 'past'):
        # against the previous stamp: a step in a stamp difference that is too short
        s = rng.uniform(0.01, min(room / 2.0, 2.0))
        dt_ns = max(NS // 1000, int(s / (c.factor * limit) * NS))
        stamp = prior_stamp + dt_ns
        dt = seconds(stamp) - seconds(prior_stamp)
    else:
        stamp, dt, _ = _setpoint_timing(ctx, c, rng, prior_stamp)
        s = min(c.factor * limit * dt, room / 2.0)
    if s / dt < 1.01 * limit:
        return None
    q = ref + rng.uniform(-0.5, 0.5, n) * ctx.max_velocity * dt
    q[j] = ref[j] + sign * s
    d = draft(ctx.names, _order(ctx, c, rng), [q], stamp=stamp)
    joint = ctx.names[j]
    return Built(d.message(), prior, [('setpoint step',), (joint,), ('velocity limit',)],
                 fault=(joint, 'velocity limit'))


@_fault('setpoint_velocity_too_fast')
def _setpoint_velocity_too_fast(ctx, c):
    rng, prior, ref, stamp, dt = _setpoint_start(ctx, c)
    n = len(ctx.names)
    j = c.j % n
    q = np.clip(ref + rng.uniform(-0.5, 0.5, n) * ctx.max_velocity * min(dt, 1.0),
                ctx.lower, ctx.upper)
    qd = rng.uniform(-0.9, 0.9, n) * ctx.max_velocity
    qd[j] = (1.0 if c.side > 0 else -1.0) * c.factor * ctx.limit[j]
    d = draft(ctx.names, _order(ctx, c, rng), [q], [qd], stamp=stamp)
    joint = ctx.names[j]
    return Built(d.message(), prior, [('setpoint velocity',), (joint,), ('velocity limit',)],
                 fault=(joint, 'velocity limit'))


def _trajectory_parts(ctx, c, rng, ref, count=None, first_at_zero=None, velocities=None):
    count = c.count if count is None else count
    faz = c.first_at_zero if first_at_zero is None else first_at_zero
    if faz:
        count = max(count, 2)
    times, q = _knots(ctx, rng, count, ref, faz)
    qd = _knot_velocities(ctx, rng, count, c.velocities if velocities is None else velocities)
    return times, q, qd, faz


@_fault('trajectory_point_beyond_limit')
def _trajectory_point_beyond_limit(ctx, c):
    rng = np.random.default_rng(c.seed)
    prior, ref, _ = _prior(ctx, c, rng)
    times, q, qd, _ = _trajectory_parts(ctx, c, rng, ref)
    k, j = c.k % len(times), c.j % len(ctx.names)
    limit, side, outward = _side(ctx, c, j)
    q[k, j] = limit + outward * c.margin
    d = draft(ctx.names, _order(ctx, c, rng), q, qd, times, _trajectory_stamp(ctx, c, rng))
    joint = ctx.names[j]
    return Built(d.message(), prior, [(f'trajectory point {k}',), (joint,),
                                      (f'{side} position limit',)],
                 fault=(joint, f'{side} position limit'))


def _speed_violations(ctx, ref, times, q):
    """``[(label, joint index)]`` of the implied-speed checks a trajectory fails, in order.

    The checks of the module docstring: the jump of a first point at 0 s from the command
    (within one period), then every segment (the command prepended when the first point
    is later than 0 s).
    """
    t = np.array([seconds(x) for x in times])
    q = np.asarray(q, dtype=float)
    out = []
    if t[0] > 0.0:
        t, q = np.concatenate([[0.0], t]), np.vstack([ref, q])
    else:
        speed = np.abs(q[0] - ref) / ctx.period
        if np.any(speed > ctx.limit):
            out.append(('point 0', int(np.argmax(speed / ctx.max_velocity))))
    for k in range(1, t.size):
        speed = np.abs(q[k] - q[k - 1]) / (t[k] - t[k - 1])
        if np.any(speed > ctx.limit):
            out.append((f'segment {k - 1}-{k}', int(np.argmax(speed / ctx.max_velocity))))
    return out


@_fault('trajectory_segment_too_fast')
def _trajectory_segment_too_fast(ctx, c):
    rng = np.random.default_rng(c.seed)
    prior, ref, _ = _prior(ctx, c, rng)
    times, q, qd, faz = _trajectory_parts(ctx, c, rng, ref)
    j = c.j % len(ctx.names)
    k = max(c.k % len(times), 1 if faz else 0)
    previous = q[k - 1] if k > 0 else ref
    prev_t = times[k - 1] if k > 0 else 0
    sign, room = _room(ctx, previous, j)
    s = rng.uniform(0.01, min(room / 2.0, 1.0))
    dt_ns = max(NS // 10**6, int(s / (c.factor * ctx.limit[j]) * NS))
    moved = previous.copy()            # only joint j moves in the fast segment
    moved[j] += sign * s
    # the points from k on move along: later segments keep their (slow) steps and times
    shift_t, shift_q = prev_t + dt_ns - times[k], moved - q[k]
    times = times[:k] + [t + shift_t for t in times[k:]]
    q[k:] = np.clip(q[k:] + shift_q, ctx.lower + 1e-3, ctx.upper - 1e-3)
    q[k] = moved
    label = f'segment {k - 1}-{k}' if faz else f'segment {k}-{k + 1}'
    if _speed_violations(ctx, ref, times, q)[:1] != [(label, j)]:
        return None
    d = draft(ctx.names, _order(ctx, c, rng), q, qd, times, _trajectory_stamp(ctx, c, rng))
    joint = ctx.names[j]
    return Built(d.message(), prior, [(label,), (joint,), ('velocity limit',)],
                 fault=(joint, 'velocity limit'))


@_fault('trajectory_velocity_too_fast')
def _trajectory_velocity_too_fast(ctx, c):
    rng = np.random.default_rng(c.seed)
    prior, ref, _ = _prior(ctx, c, rng)
    times, q, qd, _ = _trajectory_parts(ctx, c, rng, ref, velocities='all')
    k, j = c.k % len(times), c.j % len(ctx.names)
    qd[k][j] = (1.0 if c.side > 0 else -1.0) * c.factor * ctx.limit[j]
    d = draft(ctx.names, _order(ctx, c, rng), q, qd, times, _trajectory_stamp(ctx, c, rng))
    joint = ctx.names[j]
    return Built(d.message(), prior, [(f'trajectory point {k} velocity',), (joint,),
                                      ('velocity limit',)],
                 fault=(joint, 'velocity limit'))


@_fault('trajectory_first_point_jump')
def _trajectory_first_point_jump(ctx, c):
    rng = np.random.default_rng(c.seed)
    prior, ref, _ = _prior(ctx, c, rng)
    j = c.j % len(ctx.names)
    sign, room = _room(ctx, ref, j)
    s = min(c.factor * ctx.limit[j] * ctx.period, room / 2.0)
    if s < 1.01 * ctx.limit[j] * ctx.period:
        return None
    start = ref.copy()
    start[j] += sign * s
    if not (np.all(start > ctx.lower + MARGIN) and np.all(start < ctx.upper - MARGIN)):
        return None
    times, q = _knots(ctx, rng, max(c.count, 2), start, True)
    q[0] = start
    qd = _knot_velocities(ctx, rng, len(times), c.velocities)
    d = draft(ctx.names, _order(ctx, c, rng), q, qd, times, _trajectory_stamp(ctx, c, rng))
    joint = ctx.names[j]
    return Built(d.message(), prior, [('trajectory point 0',), ('jump',), (joint,)],
                 fault=(joint, 'velocity limit'))


def hermite_extremes(t, q, v, samples=401):
    """``(min, max)`` per joint of the last segment of a cubic trajectory, sampled."""
    traj = InterpolatedTrajectory(t, q, v)
    qs = np.array([traj.sample(x)[0] for x in np.linspace(t[-2], t[-1], samples)])
    return qs.min(axis=0), qs.max(axis=0)


@_fault('cubic_overshoot')
def _cubic_overshoot(ctx, c):
    """Two points at rest inside the limit, velocities that bend the cubic beyond it."""
    rng = np.random.default_rng(c.seed)
    prior, ref, _ = _prior(ctx, c, rng)
    n = len(ctx.names)
    j = c.j % n
    limit, side, outward = _side(ctx, c, j)
    inside = rng.uniform(1e-3, 0.2)
    a = ref.copy()
    a[j] = limit - outward * inside
    v = rng.uniform(0.3, 0.9) * ctx.max_velocity[j]
    # segment a -> b with b = a, qd_a = 0, qd_b = -outward v: q = a + outward v h (u^2 - u^3),
    # 4/27 v h beyond a at u = 2/3
    h = (inside + 0.01 + rng.uniform(0.0, 0.2)) * 27.0 / (4.0 * v)
    t_a = int(math.ceil(abs(a[j] - ref[j]) / (0.5 * ctx.max_velocity[j]) * NS)) + NS // 100
    times = [t_a, t_a + int(h * NS)]
    qs = [a, a]
    qd = [np.zeros(n), np.zeros(n)]
    qd[1][j] = -outward * v
    if c.first_at_zero:
        times, qs, qd = [0] + times, [ref] + qs, [np.zeros(n)] + qd
    t, kq, kv, _ = _expected_trajectory(ref, times, qs, qd, 0)
    low, high = hermite_extremes(t, kq, kv)
    beyond = high[j] - limit if outward > 0 else limit - low[j]
    assert beyond > 0.005, (beyond, h, v, inside)
    d = draft(ctx.names, _order(ctx, c, rng), qs, qd, times, _trajectory_stamp(ctx, c, rng))
    joint = ctx.names[j]
    return Built(d.message(), prior, [('segment 1-2',), (joint,), (f'{side} position limit',)],
                 fault=(joint, f'{side} position limit'))


@_fault('huge_beyond_limit_last')
def _huge_beyond_limit_last(ctx, c):
    rng = np.random.default_rng(c.seed)
    d = _huge(ctx, c, rng, c.velocities)[0]
    j = c.j % len(ctx.names)
    limit, side, outward = _side(ctx, c, j)
    col = d.names.index(ctx.names[j])
    d.positions[-1][col] = limit + outward * c.margin
    joint = ctx.names[j]
    return Built(d.message(), [], [(f'trajectory point {c.huge - 1}',), (joint,)],
                 fault=(joint, f'{side} position limit'))


# ----------------------------------------------------------------------------- accepted

_accepted = functools.partial(_registered, 'accepted')


@_accepted('setpoint')
def _setpoint(ctx, c):
    rng, prior, ref, stamp, dt = _setpoint_start(ctx, c)
    n = len(ctx.names)
    q = np.clip(ref + rng.uniform(-0.9, 0.9, n) * ctx.max_velocity * dt, ctx.lower, ctx.upper)
    qd = None
    if c.velocities != 'none':
        qd = rng.uniform(-0.9, 0.9, n) * ctx.max_velocity
    d = draft(ctx.names, _order(ctx, c, rng), [q], None if qd is None else [qd], stamp=stamp)
    return Built(d.message(), prior,
                 setpoint=(q, qd, seconds(stamp) if seconds(stamp) > 0.0 else None))


@_accepted('setpoint_to_limit')
def _setpoint_to_limit(ctx, c):
    """After a setpoint, one stamped late enough to reach a joint's limit exactly."""
    rng = np.random.default_rng(c.seed)
    prior, ref, prior_stamp = _prior(ctx, dataclasses.replace(c, prior='setpoint'), rng)
    n = len(ctx.names)
    j = c.j % n
    limit = _side(ctx, c, j)[0]
    stamp = prior_stamp + int(math.ceil(abs(limit - ref[j]) / (0.8 * ctx.max_velocity[j])
                                        * NS))
    q = ref.copy()
    q[j] = limit
    d = draft(ctx.names, _order(ctx, c, rng), [q], stamp=stamp)
    return Built(d.message(), prior, setpoint=(q, None, seconds(stamp)))


@_accepted('trajectory')
def _trajectory(ctx, c):
    rng = np.random.default_rng(c.seed)
    prior, ref, _ = _prior(ctx, c, rng)
    times, q, qd, _ = _trajectory_parts(ctx, c, rng, ref)
    stamp = _trajectory_stamp(ctx, c, rng)
    d = draft(ctx.names, _order(ctx, c, rng), q, qd, times, stamp)
    return Built(d.message(), prior,
                 trajectory=_expected_trajectory(ref, times, q, qd, stamp))


@_accepted('trajectory_to_limit')
def _trajectory_to_limit(ctx, c):
    """One point exactly at a position limit, at rest (no overshoot), half the top speed."""
    rng = np.random.default_rng(c.seed)
    prior, ref, _ = _prior(ctx, c, rng)
    n = len(ctx.names)
    j = c.j % n
    q = ref.copy()
    q[j] = _side(ctx, c, j)[0]
    times = [int(math.ceil(abs(q[j] - ref[j]) / (0.5 * ctx.max_velocity[j]) * NS))]
    qd = None if c.velocities == 'none' else [np.zeros(n)]
    stamp = _trajectory_stamp(ctx, c, rng)
    d = draft(ctx.names, _order(ctx, c, rng), [q], qd, times, stamp)
    return Built(d.message(), prior,
                 trajectory=_expected_trajectory(ref, times, [q], qd, stamp))


@_accepted('huge_trajectory')
def _huge_trajectory(ctx, c):
    rng = np.random.default_rng(c.seed)
    d, times, q, qd = _huge(ctx, c, rng, c.velocities)
    return Built(d.message(), [], trajectory=_expected_trajectory(ctx.home, times, q, qd, 0))


#: Defect kinds per outcome, as :func:`arm_cases` draws them (huge ones are rarer).
HUGE = {'huge_non_finite_last', 'huge_non_increasing_last', 'huge_unknown_names',
        'huge_beyond_limit_last', 'huge_trajectory'}


@st.composite
def arm_cases(draw, defects=None, huge=(1000, 5000)):
    """Draw a hostile ``joint_trajectory`` case for arm_sim, tagged with its outcome.

    :param defects: draw only these defect kinds (default: all, the huge ones rarer).
    :param huge: ``(min, max)`` point / name count of the huge messages.
    """
    choices = Choices(
        seed=draw(st.integers(0, 2**32 - 1)),
        count=draw(st.integers(1, 6)),
        k=draw(st.integers(0, 5)),
        j=draw(st.integers(0, 5)),
        value=draw(st.sampled_from(NON_FINITE)),
        name=draw(names_text()),
        margin=draw(st.one_of(st.floats(1e-6, 1e3), st.just(1e300))),
        factor=draw(st.one_of(st.floats(1.05, 10.0), st.floats(10.0, 1e3),
                              st.floats(1e3, 1e6))),
        side=draw(st.sampled_from((-1.0, 1.0))),
        shuffle=draw(st.booleans()),
        first_at_zero=draw(st.booleans()),
        velocities=draw(st.sampled_from(('none', 'all', 'some'))),
        stamp=draw(st.sampled_from(('zero', 'negative', 'past', 'future', 'later',
                                    'earlier'))),
        prior=draw(st.sampled_from(('none', 'setpoint', 'trajectory'))),
        huge=draw(st.integers(*huge)))
    if defects is None:
        # Hypothesis' choices of a list index are far from uniform here (it repeats and
        # mutates earlier draws: some kinds came up three times less often than others),
        # so the kind comes from all the drawn choices (str seeds are hashed with SHA-512).
        pick = random.Random(repr(choices))
        weights = {'ignored': 9, 'fault': 6, 'accepted': 6}
        outcome = pick.choice([o for o in weights for _ in range(weights[o])])
        kinds = [k for k, (o, _) in sorted(BUILDERS.items()) if o == outcome]
        defect = pick.choice([k for k in kinds if k not in HUGE] * 6
                             + [k for k in kinds if k in HUGE])
    else:
        defect = draw(st.sampled_from(list(defects)))
    expect, build = BUILDERS[defect]
    return ArmCase(expect, defect, functools.partial(build, c=choices))


# ----------------------------------------------------------------------------- the node

@dataclass
class Snapshot:
    """The node's state that an ignored message must not touch."""

    position: np.ndarray
    velocity: np.ndarray
    command: np.ndarray
    command_velocity: object
    trajectory: object
    last_setpoint: object
    fault: object
    ignored: int


class Arm:
    """An ``ArmSim`` in a :class:`RosHarness`, with a synchronous view of its ``~/status``.

    ``status`` lists every DiagnosticStatus the node published (a wrapper around its
    status publisher, which still publishes on the topic); ``in_node(fn)`` runs ``fn`` as
    a callback of the node's executor with the node's ``state_lock`` held (the lock every
    callback and the publication step take; the step runs on its own thread), so the test
    never races the node's publication step and subscription; :meth:`pause` stops the
    publication step (the test then calls ``_on_timer`` itself).
    """

    def __init__(self, ros):
        self.ros = ros
        # The oracle models the limit guards. Near the elbow's +-pi limits the UR5 folds
        # into itself, which the self-collision guard would fault on; that guard has its
        # own tests (test_ros_collision).
        self.node = ros.make_node(ArmSim, 'arm_sim', {'publish_rate': PUBLISH_RATE,
                                                      'check_collisions': False},
                                  namespace=NAMESPACE)
        self.status = []
        self._publisher = self.node.status_pub
        arm = self

        class _Spy:
            def publish(self, msg):
                arm.status.append(msg)
                arm._publisher.publish(msg)
        self.node.status_pub = _Spy()
        self.delivered = 0
        self.escaped = []
        # The publication step takes the queued messages and hands them to _take_messages
        # (the subscription is on the node's intake node, which no executor spins); the
        # test publishes one message at a time, so each call handles one.
        assert self.node.intake_node is not None
        original = self.node._take_messages

        def counted(messages):
            # the state right before and after the messages are handled, and when that
            # ended: with the node's lock held throughout (the publication step's)
            with self.node.state_lock:
                before = self.snapshot()
                try:
                    original(messages)
                except Exception:  # noqa: B902  recorded, then re-raised to the step
                    self.escaped.append(traceback.format_exc())
                    raise
                finally:
                    self.last = (before, self.snapshot(), self.now())
                    self.delivered += len(messages)
        self.node._take_messages = counted
        self.last = None
        # Pausing the publication step: a no-op callback and a period of an hour. The
        # same for the node's thread timer and for an rclpy timer (use_sim_time), where
        # cancelling under a spinning executor races: rclpy raises "timer is canceled"
        # from the executor when it had found the timer ready just before.
        self.paused = False
        self._period_ns = self.node.timer.timer_period_ns
        step = self.node.timer.callback

        def gated():
            if not self.paused:
                step()
        self.node.timer.callback = gated
        self._lock = threading.Lock()
        self._jobs = []
        self._guard = self.node.create_guard_condition(self._run_jobs)
        self.home = np.asarray(self.node.robot.home, dtype=float)
        self.in_node(lambda: None)

    def _run_jobs(self):
        # a guard condition may wake its callback more than once: run what is queued
        with self._lock:
            jobs, self._jobs = self._jobs, []
        for fn, done, result in jobs:
            try:
                with self.node.state_lock:
                    result.append((fn(), None))
            except BaseException as e:  # noqa: B902  handed to the caller
                result.append((None, e))
            finally:
                done.set()

    def in_node(self, fn, timeout=NODE_WAIT):
        """Run ``fn()`` in the node's callback group; its result."""
        done, result = threading.Event(), []
        with self._lock:
            self._jobs.append((fn, done, result))
        self._guard.trigger()
        assert done.wait(timeout), 'the node did not run the job'
        value, error = result[0]
        if error is not None:
            raise error
        return value

    def pause(self, paused):
        """Pause (``True``) or resume the node's publication step, from its own group."""
        def switch():
            self.paused = paused
            timer = self.node.timer
            timer.timer_period_ns = 3600 * NS if paused else self._period_ns
            timer.reset()       # the next call one period from now
        self.in_node(switch)

    def now_ns(self):
        return self.node.get_clock().now().nanoseconds

    def now(self):
        return self.now_ns() * 1e-9

    def context(self):
        node = self.node
        return ArmContext(tuple(node.joint_names), node.lower.copy(), node.upper.copy(),
                          node.max_velocity.copy(), self.home.copy(), 1.0 / node.publish_rate,
                          node.velocity_tolerance, self.now_ns())

    def reset(self):
        """Known state: no fault, at rest at home, no trajectory and no last setpoint."""
        node = self.node
        if node.fault is not None:
            node._on_reset(Trigger.Request(), Trigger.Response())
        node.position = self.home.copy()
        node.velocity = np.zeros(len(self.home))
        node._command = self.home.copy()
        node._command_velocity = None
        node._trajectory = None
        node._last_setpoint = None
        node.ignored_messages = 0

    def snapshot(self):
        node = self.node
        return Snapshot(node.position.copy(), node.velocity.copy(), node._command.copy(),
                        None if node._command_velocity is None
                        else node._command_velocity.copy(),
                        node._trajectory, node._last_setpoint, node.fault,
                        node.ignored_messages)

    def state_problems(self):
        """Position, command, velocity finite and the positions inside the limits."""
        node, problems = self.node, []
        for what, value in (('position', node.position), ('command', node._command),
                            ('velocity', node.velocity)):
            if not np.all(np.isfinite(value)):
                problems.append(f'non-finite {what}: {value}')
        for what, value in (('position', node.position), ('command', node._command)):
            if np.any(value < node.lower - POSITION_TOLERANCE) or \
                    np.any(value > node.upper + POSITION_TOLERANCE):
                problems.append(f'{what} outside the limits: {value}')
        return problems


def _status_reason(msg, prefix, suffix=''):
    text = msg.message
    reason = text[len(prefix):] if text.startswith(prefix) else text
    if suffix and suffix in reason:
        reason = reason[:reason.index(suffix)]
    return reason


# ----------------------------------------------------------------------------- fuzzer

class Fuzzer:
    """Feeds cases to the node (callback or topic), checks each, counts everything.

    :param arm: the :class:`Arm`.
    :param topic: ``None``: call ``_on_trajectory`` and ``_on_timer`` from the test with the
        timer stopped; else a publisher on the node's ``joint_trajectory`` (node spinning).
    """

    def __init__(self, arm, topic=None, states=None, status_topic=None):
        self.arm = arm
        self.topic = topic
        self.states = states
        self.status_topic = status_topic
        self.tried = Counter()
        self.outcomes = Counter()
        self.confusion = Counter()
        self.skipped = Counter()
        self.crashes = 0
        self.in_fault_ignored = 0
        self.resets = 0
        self.statuses = 0

    # -------------------------------------------------------------- delivery

    def _deliver(self, msg, label):
        """Deliver ``msg``; ``(snapshot before, snapshot after, (t0, t1))``.

        ``(t0, t1)``: around the call of ``_on_trajectory``, or through the topic from
        publishing to the end of the handling in the publication step.
        """
        arm = self.arm
        if self.topic is None:
            before, t0 = arm.snapshot(), arm.now()
            try:
                arm.node._on_trajectory(msg)
            except Exception:  # noqa: B902  counted, then the test fails with it
                self.crashes += 1
                raise AssertionError(f'{label}: exception escaped _on_trajectory:\n'
                                     + traceback.format_exc())
            return before, arm.snapshot(), (t0, arm.now())
        count = arm.delivered
        t0 = arm.now()
        self.topic.publish(msg)
        got = arm.ros.wait_for(lambda: arm.delivered > count or arm.escaped, 60.0)
        if arm.escaped:
            self.crashes += 1
        assert not arm.escaped, f'{label}: exception escaped:\n{arm.escaped[0]}'
        assert got, f'{label}: the message never reached the node'
        # received (the time a zero stamp stands for) between publishing and handling
        before, after, t1 = arm.last
        return before, after, (t0, t1)

    def _ticks(self, count=3):
        """Run the publication step: called directly, or wait for the spinning timer."""
        if self.topic is None:
            for _ in range(count):
                self.arm.node._on_timer()
            return
        start = self.states.count
        arrived = self.arm.ros.wait_for(lambda: self.states.count >= start + count, NODE_WAIT)
        assert arrived, 'joint_states stopped'

    def _in(self, fn):
        return fn() if self.topic is None else self.arm.in_node(fn)

    # -------------------------------------------------------------- one case

    def run(self, case):
        arm = self.arm
        self._in(arm.reset)
        ctx = arm.context()
        built = case.build(ctx)
        if built is None:
            self.skipped[case.defect] += 1
            return
        label = f'{case.expect}/{case.defect}'
        self.tried[case.defect] += 1
        for kind, msg in built.prior:
            before = len(arm.status)
            self._deliver(msg, f'{label} (prior {kind})')
            assert len(arm.status) == before and arm.node.fault is None, \
                (label, 'a valid prior message was not accepted', arm.status[before:])
            if kind == 'setpoint':
                self._ticks(1)
        count = len(arm.status)
        before, after, window = self._deliver(built.msg, label)
        new = arm.status[count:]
        if after.fault is not None:
            observed = 'fault'
        elif after.ignored == before.ignored + 1:
            observed = 'ignored'
        else:
            observed = 'accepted'
        self.outcomes[observed] += 1
        self.confusion[(case.expect, observed)] += 1
        assert observed == case.expect, (
            f'{label}: {observed}, statuses {[m.message[:300] for m in new]}, '
            f'fault {after.fault}')
        self.statuses += len(new)
        getattr(self, f'_check_{observed}')(label, built, before, after, new, window)
        self._ticks()
        problems = self._in(arm.state_problems)
        assert not problems, (label, problems)
        if self.status_topic is not None:
            total = len(arm.status)
            assert arm.ros.wait_for(lambda: len(self.status_topic) >= total, 10.0), \
                (label, 'statuses missing on ~/status', len(self.status_topic), total)

    def _check_ignored(self, label, built, before, after, new, window):
        assert len(new) == 1, (label, [m.message for m in new])
        msg = new[0]
        assert msg.level == DiagnosticStatus.WARN, (label, msg)
        assert msg.message.startswith(WARN_PREFIX), (label, msg.message)
        reason = _status_reason(msg, WARN_PREFIX)
        problems = reason_problems(msg.message, reason, built.keywords)
        assert not problems, (label, problems, msg.message[:500])
        assert after.fault is None and after.trajectory is before.trajectory, label
        assert after.last_setpoint is before.last_setpoint, label
        assert np.array_equal(after.command, before.command), label
        assert np.array_equal(after.position, before.position), label
        assert (after.command_velocity is None and before.command_velocity is None) or \
            np.array_equal(after.command_velocity, before.command_velocity), label

    def _check_fault(self, label, built, before, after, new, window):
        arm, node = self.arm, self.arm.node
        assert len(new) == 1, (label, [m.message for m in new])
        msg = new[0]
        assert msg.level == DiagnosticStatus.ERROR, (label, msg)
        joint, violation = built.fault
        values = conversions.status_values(msg)
        assert values.get('joint') == joint and values.get('violation') == violation, \
            (label, values, msg.message)
        assert joint in msg.message and violation in msg.message, (label, msg.message)
        assert msg.message.startswith(FAULT_PREFIX) and '~/reset' in msg.message, label
        reason = _status_reason(msg, FAULT_PREFIX, '; call ~/reset')
        problems = reason_problems(msg.message, reason, built.keywords)
        assert not problems, (label, problems, msg.message)
        assert after.trajectory is None, label
        assert np.array_equal(after.command, before.position), (label, 'position not held')
        held = after.command
        self._ticks()
        assert self._in(lambda: np.array_equal(node.position, held)), (label, 'moved')
        # in fault: the next (valid) message is ignored without a status
        count, ignored = len(arm.status), self._in(lambda: node.ignored_messages)
        follow = draft(node.joint_names, range(len(held)), [held]).message()
        self._deliver(follow, f'{label} (in fault)')
        assert len(arm.status) == count, (label, [m.message for m in arm.status[count:]])
        assert self._in(lambda: (node.ignored_messages, node.fault is not None,
                                 np.array_equal(node._command, held))) == \
            (ignored + 1, True, True), label
        self.in_fault_ignored += 1
        # ~/reset clears it
        if self.topic is None:
            response = node._on_reset(Trigger.Request(), Trigger.Response())
        else:
            response = arm.ros.call_service(None, Trigger, f'{NAMESPACE}/arm_sim/reset',
                                            Trigger.Request())
        assert response.success and 'fault cleared' in response.message, (label, response)
        cleared = arm.status[count:]
        assert len(cleared) == 1 and cleared[0].level == DiagnosticStatus.OK, \
            (label, [m.message for m in cleared])
        assert self._in(lambda: node.fault is None), label
        self.resets += 1
        self.statuses += 1

    def _check_accepted(self, label, built, before, after, new, window):
        node = self.arm.node
        assert not new, (label, [m.message for m in new])
        assert after.fault is None and after.ignored == before.ignored, label
        t0, t1 = window
        if built.setpoint is not None:
            q, qd, stamp = built.setpoint
            assert after.trajectory is None, label
            assert np.array_equal(after.command, q), (label, after.command, q)
            if qd is None:
                assert after.command_velocity is None, label
            else:
                assert np.array_equal(after.command_velocity, qd), label
            ref_q, ref_stamp = after.last_setpoint
            assert np.array_equal(ref_q, q), label
            if stamp is not None:
                assert ref_stamp == stamp, (label, ref_stamp, stamp)
            else:
                assert t0 - 1e-6 <= ref_stamp <= t1 + 1e-6, (label, ref_stamp, t0, t1)
            self._ticks()
            position = self._in(lambda: node.position.copy())
            assert np.array_equal(position, q), (label, position, q)
            return
        times, positions, velocities, stamp = built.trajectory
        assert after.trajectory is not None, label
        start, traj = after.trajectory
        assert np.array_equal(traj.times, times), (label, traj.times, times)
        assert np.array_equal(traj.positions, positions), label
        if velocities is None:
            assert traj.velocities is None, label
        else:
            assert np.array_equal(traj.velocities, velocities), label
        lo, hi = max(stamp, t0), max(stamp, t1)
        assert lo - 1e-6 <= start <= hi + 1e-6, (label, start, lo, hi)
        oracle = InterpolatedTrajectory(times, positions, velocities)
        speed = 2.0 * float(np.max(node.max_velocity))
        if self.topic is None:
            ta = self.arm.now()
            node._on_timer()
            tb = self.arm.now()
            samples = [((ta + tb) / 2.0, tb - ta, node._command.copy())]
        else:
            first = self.states.count

            def stamped_after():
                # States published before the delivery may still be on their way (a
                # backlog); wait for five stamped after it.
                got = [(conversions.time_to_seconds(m.header.stamp), 0.0,
                        np.array(m.position)) for m in self.states.since(first)]
                return [g for g in got if g[0] >= t1]

            self.arm.ros.wait_for(lambda: len(stamped_after()) >= 5, NODE_WAIT)
            samples = stamped_after()
            assert samples, (label, 'no joint_states after the message')
        for t, width, q in samples:
            # float seconds since the epoch resolve ~0.2 us: 1e-5 rad at these speeds
            expected = oracle.sample(t - start)[0]
            slack = speed * width + 1e-5
            assert np.max(np.abs(q - expected)) <= slack, (label, t, q, expected, slack)

    # -------------------------------------------------------------- figures

    def figures(self, started):
        malformed_faults = self.confusion[('ignored', 'fault')]
        return {'inputs tried': sum(self.tried.values()),
                'ignored': self.outcomes['ignored'], 'fault': self.outcomes['fault'],
                'accepted': self.outcomes['accepted'],
                'skipped (a real joint name drawn, or no single defect)':
                    sum(self.skipped.values()),
                'messages ignored while in fault': self.in_fault_ignored,
                'resets': self.resets, 'statuses checked': self.statuses,
                'crashes': self.crashes, 'faults on malformed': malformed_faults,
                'defect kinds': len(self.tried),
                'seconds': round(time.monotonic() - started, 1)}

    def report(self, capsys, title, figures):
        with capsys.disabled():
            print(f'\n{title}: ' + ', '.join(f'{k}: {v}' for k, v in figures.items()))
            for defect, count in sorted(self.tried.items()):
                skipped = f' ({self.skipped[defect]} skipped)' if self.skipped[defect] else ''
                print(f'  {BUILDERS[defect][0]:9s} {defect:32s} {count:6d}{skipped}')


class States:
    """Counts ``joint_states`` and keeps the newest few hundred (for the topic cases)."""

    def __init__(self, ros, topic):
        self.count = 0
        self._lock = threading.Lock()
        self._last = []
        self.subscription = ros.probe.create_subscription(JointState, topic, self._on, 100)

    def _on(self, msg):
        with self._lock:
            self.count += 1
            self._last.append((self.count, msg))
            del self._last[:-300]

    def since(self, count):
        """Messages numbered above ``count`` (still kept)."""
        with self._lock:
            return [m for i, m in self._last if i > count]


# ----------------------------------------------------------------------------- fixtures

@pytest.fixture(scope='module')
def ros():
    with RosHarness() as harness:
        yield harness


@pytest.fixture(scope='module')
def arm(ros):
    return Arm(ros)


@pytest.fixture
def direct(arm):
    """The arm with its publication step paused: the test calls the callbacks itself."""
    arm.pause(True)
    arm.in_node(arm.reset)
    yield arm
    arm.in_node(arm.reset)
    arm.pause(False)
    # Thousands of examples leave their statuses and cyclic garbage (Hypothesis' data,
    # huge messages): dropped and collected now, not in a full collection of several
    # hundred ms in the middle of the next test's waits for the spinning node.
    del arm.status[:]
    arm.last = None
    gc.collect()


def fuzz(arm, examples, capsys, title, huge):
    fuzzer = Fuzzer(arm)
    started = time.monotonic()

    @settings(max_examples=examples, deadline=None, database=None, derandomize=False,
              suppress_health_check=list(HealthCheck))
    @given(arm_cases(huge=huge))
    def one(case):
        fuzzer.run(case)

    one()
    figures = fuzzer.figures(started)
    fuzzer.report(capsys, title, figures)
    assert figures['crashes'] == 0 and figures['faults on malformed'] == 0, figures
    assert figures['inputs tried'] >= 0.9 * examples, figures
    assert set(fuzzer.tried) == set(BUILDERS), set(BUILDERS) - set(fuzzer.tried)
    assert sum(fuzzer.confusion[(o, o)] for o in ('ignored', 'fault', 'accepted')) == \
        figures['inputs tried'], fuzzer.confusion
    assert not arm.escaped and arm.ros._thread.is_alive()
    return figures


@pytest.mark.timeout(240)
def test_hostile_trajectories_ci(direct, capsys):
    fuzz(direct, CI_EXAMPLES, capsys, f'arm_sim fuzz (CI, {CI_EXAMPLES} examples)', CI_HUGE)


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_hostile_trajectories_full(request, direct, capsys):
    skip_unless_selected(request)
    fuzz(direct, FUZZ_EXAMPLES, capsys, f'arm_sim fuzz ({FUZZ_EXAMPLES} examples)',
         FUZZ_HUGE)


@pytest.mark.timeout(240)
def test_hostile_trajectories_through_the_topic(arm, ros, capsys):
    """Tens of cases through the real ``joint_trajectory`` topic, the node spinning."""
    arm.pause(False)
    arm.in_node(arm.reset)
    states = States(ros, f'{NAMESPACE}/joint_states')
    status = ros.record(DiagnosticStatus, f'{NAMESPACE}/arm_sim/status', qos=1000)
    publisher = ros.publisher(JointTrajectory, f'{NAMESPACE}/joint_trajectory', qos=100)
    assert ros.wait_for_subscribers(publisher, timeout=10.0)
    assert ros.wait_for(lambda: status.subscription.get_publisher_count() >= 1, 10.0)
    assert ros.wait_for(lambda: states.count >= 3, 10.0)
    status.clear()
    del arm.status[:]
    fuzzer = Fuzzer(arm, topic=publisher, states=states, status_topic=status)
    started = time.monotonic()
    cases = []
    for defect in sorted(BUILDERS):     # every kind, huge ones once, the others twice
        cases += draw_examples(arm_cases(defects=(defect,)), 1 if defect in HUGE else 2)
    for case in cases:
        fuzzer.run(case)
    figures = fuzzer.figures(started)
    fuzzer.report(capsys, 'arm_sim through the joint_trajectory topic', figures)
    assert figures['inputs tried'] >= 0.9 * len(cases), figures
    assert set(fuzzer.tried) == set(BUILDERS), set(BUILDERS) - set(fuzzer.tried)
    assert not arm.escaped and ros._thread.is_alive()
    arm.in_node(arm.reset)


# ----------------------------------------------------------------------------- regressions

def _point(q, seconds_, qd=None):
    return JointTrajectoryPoint(positions=[float(v) for v in q],
                                velocities=[] if qd is None else [float(v) for v in qd],
                                time_from_start=conversions.seconds_to_duration(seconds_))


@pytest.mark.timeout(60)
def test_found_by_the_fuzzer(direct):
    """The arm_sim defects this suite found, one message each (all fixed in arm_sim)."""
    arm, node = direct, direct.node
    names, home = list(node.joint_names), arm.home

    def ignored(msg, text):
        count = node.ignored_messages
        node._on_trajectory(msg)
        assert node.ignored_messages == count + 1 and node._trajectory is None
        assert node.fault is None and text in arm.status[-1].message, arm.status[-1].message

    # velocities of a later point were not looked at when an earlier point had none:
    # NaN passed, and so did a wrong count
    ignored(JointTrajectory(joint_names=names, points=[
        _point(home + 0.01, 1.0), _point(home + 0.02, 2.0, [math.nan] * 6)]),
        "point 1 has a non-finite velocity for joint 'shoulder_pan_joint'")
    ignored(JointTrajectory(joint_names=names, points=[
        _point(home + 0.01, 1.0), _point(home + 0.02, 2.0, [0.0] * 5)]),
        'point 1 has 5 velocities but 6 joint names')
    # a trajectory of 30 years was followed; so was a nanosec outside [0, 1e9)
    ignored(JointTrajectory(joint_names=names, points=[_point(home + 0.01, 1e9)]),
            'point 0 has time_from_start 1e+09 s')
    msg = JointTrajectory(joint_names=names, points=[_point(home + 0.01, 1.0)])
    msg.points[0].time_from_start = Duration(sec=0, nanosec=1_500_000_000)
    ignored(msg, 'point 0 has time_from_start.nanosec 1500000000')
    # the cubic between two points inside the limits went beyond one, without a fault
    q = home.copy()
    q[2] = 3.0          # elbow_joint, limit pi
    arm.reset()
    node._command, node.position = q.copy(), q.copy()
    up, down = np.zeros(6), np.zeros(6)
    up[2], down[2] = 3.0, -3.0
    msg = JointTrajectory(joint_names=names, points=[_point(q, 0.0, up), _point(q, 1.0, down)])
    node._on_trajectory(msg)
    assert node.fault is not None and arm.status[-1].level == DiagnosticStatus.ERROR
    values = conversions.status_values(arm.status[-1])
    assert values['joint'] == 'elbow_joint' and values['violation'] == 'upper position limit'
    assert float(values['value']) == pytest.approx(3.75)
    assert 'segment 0-1' in arm.status[-1].message
    assert np.array_equal(node._command, q)
