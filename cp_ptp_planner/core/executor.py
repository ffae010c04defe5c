"""The pure motion executor: a queue of motions, stop / hold / resume, a setpoint per tick.

The ROS node only feeds it clock ticks and requests; everything about *which setpoint at
time t* lives here, without rclpy::

    ex = MotionExecutor(robot.home, robot.max_velocity, robot.max_acceleration,
                        lower=robot.lower, upper=robot.upper)
    ex.submit(Motion(plan_ptp(ex.planned_end(), goal, vmax, amax), request_id='1'), t)
    while True:
        sp = ex.tick(now())          # Setpoint(time, q, qd, qdd, active, request_id)
        if sp.active:
            publish(sp)
        for event in ex.pop_events():
            report(event)             # 'started', 'finished', 'stopped', 'dropped', ...

Time warp
---------
A motion is a joint trajectory ``q(tau)`` (anything with ``duration`` and
``sample(tau) -> (q, q', q'')``). The executor plays it in its own time ``tau`` that
advances at the rate ``r = dtau/dt``. While a motion runs undisturbed, ``r`` is the speed
override (1 by default, so the setpoint is the trajectory itself). A speed override change,
a stop or a hold changes only ``r`` (to the new override, to 0 for a stop or hold, back to
the override on a resume), so the setpoint stays **on the motion's joint path**, and a CP
motion on its Cartesian path:

- ``q = q(tau)``, ``qd = q'(tau) r``, ``qdd = q''(tau) r^2 + q'(tau) r'``.

With ``x = r^2`` as a function of ``tau``, a constant ``r'`` over a step makes ``x`` linear
in ``tau`` (``dx/dtau = 2 r'``), so the acceleration ``q'' x + q' r'`` is linear in ``r'``
at both ends of a ``tau`` step. A ramp from one rate to another is integrated on a fixed
``tau`` grid (``warp_step``): at each step ``|r'|`` is the largest value that keeps every
joint within ``margin * max_acceleration`` at both ends of the step (``0.9999 *`` the limit
when the margin cannot be met, e.g. while the motion itself accelerates or brakes near its
limit; if that fails too, ``r' = 0`` for the step, and the motion's own deceleration stops
it). Velocities stay within the limits because ``0 <= r <= 1``; positions stay on the
planned (checked) path. A ramp is computed once, when it begins, so
:meth:`MotionExecutor.preview_stop` and the actual stop agree exactly.

Motions of the jerk profile (:func:`is_jerk_limited`) ramp with bounded ``r''`` too when
the executor has jerk limits: an S-curve in ``r`` that starts from the current ``r'``, so
``qdd`` is continuous and its jerk ``q''' r^3 + 3 q'' r r' + q' r''`` stays within the
limits (:func:`compute_jerk_warp`; a stop that no such ramp can bring to rest before the
motion's end falls back to the ramp above).

A limitation of any path-preserving stop: while some joint brakes at its own limit (an
asynchronous PTP whose fast axes are already decelerating), ``r`` cannot drop faster than
that joint allows, so the other joints keep moving until it is done.

Hold keeps the motion's ``tau`` at standstill; resume continues it, so it reaches the
original goal on the original path. A stop ends the motion where it comes to rest and drops
the queue.

Speed override
--------------
:meth:`MotionExecutor.set_override` sets the fraction of the planned speed, in ``[0, 1]``,
at which the current motion and everything queued play; it holds across motions (a motion
that starts later starts at it, which needs no ramp: every motion starts at rest). An
override of 0 brings the motion to a standstill on its path, and queued motions wait, until
a later override above 0 continues it. Hold, resume and stop work at any override; a resume
ramps back to the override, not to full speed.
"""

from collections import deque
import copy
from dataclasses import dataclass, field, replace as dc_replace
import math
import numbers

import numpy as np

from cp_ptp_planner.core.compiled import kernel
from cp_ptp_planner.core.errors import InvalidInputError, JointLimitError

#: Event kinds reported by :meth:`MotionExecutor.pop_events`.
EVENT_KINDS = ('started', 'finished', 'stopped', 'dropped', 'held', 'resumed')

_D_CAP = 1e6   # 1/s^2: "infinite" |r'| when no joint moves along the path
#: Largest velocity difference at a splice, relative to the largest joint speed there
#: (at least 1 rad/s).
SPLICE_VELOCITY_TOLERANCE = 1e-4
#: ``Motion.samples`` are used by the check only when their first and last positions
#: (rad) and velocities (rad/s) agree with the trajectory's own samples within this.
SAMPLES_TOLERANCE = 1e-9


@kernel('boolean(float64[:], float64[:], float64[:], float64[:], float64[:], float64[:])')
def within_limits(q, qd, qdd, lower, upper, max_velocity):
    """Tell whether a setpoint may be published: finite, inside the position limits.

    The publish guard of the stream (the planner checked every sample already and the
    executor clamps positions to the limits; this is the last line of defence): no NaN or
    Inf, positions inside ``[lower, upper]`` (1e-9 rad slack), velocities within
    ``max_velocity`` (relative 1e-6). A NaN fails every comparison and an infinite position
    or velocity fails its bound, so only the accelerations need a finiteness test of their
    own. Compiled: it runs for every setpoint the stream produces (about 1 us, against
    16-40 us for the same tests as numpy calls on six joints); arrays of different lengths
    give ``False``.
    """
    n = q.size
    if qd.size != n or qdd.size != n or lower.size != n or upper.size != n \
            or max_velocity.size != n:
        return False
    for i in range(n):
        if not (q[i] >= lower[i] - 1e-9 and q[i] <= upper[i] + 1e-9
                and abs(qd[i]) <= max_velocity[i] * (1 + 1e-6) and math.isfinite(qdd[i])):
            return False
    return True


@kernel('int64(float64[:, :, ::1], float64[:], float64[:], float64[:])')
def first_outside_limits(setpoints, lower, upper, max_velocity):
    """Return the first of a batch of setpoints that :func:`within_limits` refuses.

    The same tests as :func:`within_limits`, one setpoint after the other, in one call for
    the producer's batch of grid points.

    :param setpoints: ``(N, 3, n)``: ``q``, ``qd``, ``qdd`` of each setpoint.
    :returns: the index of the first setpoint that may not be published, ``-1`` when every
        one may; ``0`` when the arrays do not fit together (as :func:`within_limits`).
    """
    rows, three, n = setpoints.shape
    if three != 3 or lower.size != n or upper.size != n or max_velocity.size != n:
        return 0
    for j in range(rows):
        for i in range(n):
            q = setpoints[j, 0, i]
            if not (q >= lower[i] - 1e-9 and q <= upper[i] + 1e-9
                    and abs(setpoints[j, 1, i]) <= max_velocity[i] * (1 + 1e-6)
                    and math.isfinite(setpoints[j, 2, i])):
                return j
    return -1


def check_override(value, current=None):
    """Check a speed override: a number from 0 to 1, the fraction of the planned speed.

    :param value: the override asked for.
    :param current: the override in force, named in the message (``None``: not named).
    :returns: the override as a ``float`` (``-0.0`` as ``0.0``).
    :raises InvalidInputError: not a real number, NaN, infinite, negative or above 1; the
        message names the value.
    """
    keep = '' if current is None else f'; the override stays at {current:g}'
    if not isinstance(value, numbers.Real):
        raise InvalidInputError(
            f'speed override {value!r} is not a number; give a fraction of the planned '
            f'speed from 0 to 1 (0 stands still on the path, 1 is the planned speed){keep}')
    v = float(value)
    if not (math.isfinite(v) and 0.0 <= v <= 1.0):
        raise InvalidInputError(
            f'speed override {v!r} is outside [0, 1]; give a fraction of the planned speed '
            f'from 0 to 1 (0 stands still on the path, 1 is the planned speed){keep}')
    return v + 0.0


@dataclass
class Motion:
    """A motion to execute: a joint trajectory and the request it belongs to.

    :param trajectory: an object with ``duration`` (s) and ``sample(t) -> (q, qd, qdd)``
        (float ``t`` gives ``(n,)`` arrays, an ``(N,)`` array gives ``(N, n)``); it must
        start at rest where the previous motion ends and end at rest.
    :param request_id: the request's id, carried by setpoints and events.
    :param kind: motion type for reports (``'ptp'``, ``'lin'``, ``'circ'``, ...).
    :param info: free key/values copied into this motion's events.
    :param handovers: see :meth:`MotionExecutor.splice` (empty for a motion of its own).
    :param begins_at: see :meth:`MotionExecutor.splice` (0 for a motion of its own).
    :param samples: ``None``, or ``(times, q, qd, qdd)``: the trajectory sampled at its
        own knot times (``trajectory.times``), e.g. the arrays of the planner's
        :class:`~cp_ptp_planner.core.planner.Plan` (:meth:`from_plan`). The executor's
        check of the motion then checks these arrays instead of sampling the trajectory
        again at the same times (the same numbers), after it compared the first and the
        last of them with the trajectory's own samples there; given for other times, or
        not matching, they are not used (the trajectory is sampled as without them).
    """

    trajectory: object
    request_id: str = ''
    kind: str = ''
    info: dict = field(default_factory=dict)
    #: ``((tau, Motion), ...)``: where later requests blended into this trajectory take
    #: over (set by :meth:`MotionExecutor.splice`; their ``trajectory`` is not played).
    handovers: tuple = ()
    #: The trajectory's own time where this request's part begins (after a handover).
    begins_at: float = 0.0
    #: ``(times, q, qd, qdd)`` of the trajectory at its knot times, or ``None``.
    samples: tuple = None

    @classmethod
    def from_plan(cls, plan, request_id='', kind='', info=None):
        """Return the motion of a planner's :class:`~cp_ptp_planner.core.planner.Plan`.

        Its samples (``plan.times``, ``positions``, ``velocities``, ``accelerations``:
        the trajectory sampled at the sampling rate, checked by the planner) go with it,
        so the executor's check does not sample the trajectory again where they are its
        own knot times.

        :param plan: the plan.
        :param request_id: the request's id.
        :param kind: motion type (default ``plan.kind``).
        :param info: key/values of the motion's events (default ``plan.info``).
        """
        return cls(plan.trajectory, request_id, kind or plan.kind,
                   dict(plan.info if info is None else info),
                   samples=(plan.times, plan.positions, plan.velocities,
                            plan.accelerations))

    @property
    def duration(self):
        """Duration of the trajectory, seconds."""
        return float(self.trajectory.duration)

    @property
    def start(self):
        """First position, ``(n,)``."""
        return np.asarray(self.trajectory.sample(0.0)[0], dtype=float)

    @property
    def goal(self):
        """Final position, ``(n,)``."""
        return np.asarray(self.trajectory.sample(self.duration)[0], dtype=float)


@dataclass(frozen=True)
class Setpoint:
    """The commanded state at one tick.

    :param time: the tick's time, seconds.
    :param q: ``(n,)`` positions.
    :param qd: ``(n,)`` velocities.
    :param qdd: ``(n,)`` accelerations.
    :param active: ``True`` while a motion (or a stop / hold ramp) runs and at the first
        tick after it came to rest (that setpoint is the exact final position with zero
        velocity); ``False`` when idle or standing still in a hold: nothing to publish.
    :param request_id: id of the motion this setpoint belongs to, ``None`` when idle.
    """

    time: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    active: bool
    request_id: object = None


@dataclass(frozen=True)
class ExecutorEvent:
    """Something that happened to a motion or to the executor.

    :param kind: one of :data:`EVENT_KINDS`.
    :param request_id: the motion's request id (for ``'held'`` / ``'resumed'``: the
        current motion's, ``None`` when idle).
    :param time: when it happened, seconds (a motion's start or end time, not the time of
        the tick that noticed it).
    :param info: details: ``kind`` (motion type), ``duration``, ``position``,
        ``progress`` (fraction of the motion's own time done), ``reason``, ...
    """

    kind: str
    request_id: object
    time: float
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class _Warp:
    """A precomputed time warp on a motion: ``tau(t)`` and ``r(t)``, ``t`` from the start.

    Between knots ``r' = rdot[k]`` is constant: ``r = r_k + r' s``,
    ``tau = tau_k + r_k s + r' s^2 / 2``.
    """

    t: np.ndarray
    tau: np.ndarray
    r: np.ndarray
    rdot: np.ndarray
    reached_end: bool     # the motion's own end was reached before r hit its target
    target: float = 0.0   # the rate the ramp heads for

    @property
    def length(self):
        return float(self.t[-1])

    def at(self, s):
        """``(tau, r, rdot)`` at ``s`` seconds after the warp began (clamped)."""
        if s >= self.t[-1]:
            return float(self.tau[-1]), float(self.r[-1]), 0.0
        k = max(int(np.searchsorted(self.t, s, side='right')) - 1, 0)
        ds = s - self.t[k]
        rd = self.rdot[k]
        return (float(self.tau[k] + self.r[k] * ds + 0.5 * rd * ds * ds),
                float(self.r[k] + rd * ds), float(rd))


@dataclass(frozen=True)
class _Play:
    """How the current motion is being played (immutable: replaced on every change).

    ``mode``: ``'run'`` (``tau = tau0 + rate (t - t0)``, ``rate > 0``), ``'warp'`` (``warp``
    from ``t0``; then ``after``: ``'run'`` at the ramp's target rate, ``'still'`` held or at
    override 0, ``'end'`` stopped) or ``'still'`` (standing at ``tau0``).
    """

    motion: Motion
    mode: str
    t0: float
    tau0: float = 0.0
    warp: _Warp = None
    after: str = ''
    stop_requested: float = math.nan
    rate: float = 1.0

    def end_time(self):
        """Time of this play's next transition (``inf`` when standing still)."""
        if self.mode == 'run':
            return self.t0 + (self.motion.duration - self.tau0) / self.rate
        if self.mode == 'warp':
            return self.t0 + self.warp.length
        return math.inf

    def state(self, t):
        """``(tau, r, rdot)`` at time ``t``."""
        if self.mode == 'run':
            return (min(self.tau0 + self.rate * max(t - self.t0, 0.0), self.motion.duration),
                    self.rate, 0.0)
        if self.mode == 'warp':
            return self.warp.at(max(t - self.t0, 0.0))
        return self.tau0, 0.0, 0.0

    def time_at(self, tau):
        """Time at which this play reaches the motion's own time ``tau`` (``inf``: not)."""
        if self.mode == 'run':
            return self.t0 + (tau - self.tau0) / self.rate
        if self.mode == 'warp':
            w = self.warp
            if tau <= w.tau[0]:
                return self.t0
            if tau > w.tau[-1]:
                return math.inf
            k = min(max(int(np.searchsorted(w.tau, tau, side='right')) - 1, 0), w.t.size - 2)
            r, rd, d = float(w.r[k]), float(w.rdot[k]), tau - float(w.tau[k])
            if abs(rd) > 1e-12:
                disc = max(r * r + 2.0 * rd * d, 0.0)
                s = (math.sqrt(disc) - r) / rd
            else:
                s = d / r if r > 0.0 else 0.0
            return self.t0 + float(w.t[k]) + min(max(s, 0.0), float(w.t[k + 1] - w.t[k]))
        return self.t0 if tau <= self.tau0 else math.inf

    @property
    def decelerating(self):
        """``True`` while ramping to a standstill (a stop, a hold or override 0)."""
        return self.mode == 'warp' and self.after in ('still', 'end')

    @property
    def heading_for(self):
        """The rate this play runs at, or ramps to."""
        if self.mode == 'run':
            return self.rate
        if self.mode == 'warp':
            return self.warp.target
        return 0.0


def _largest_rate(constraints, limits):
    """Largest ``d >= 0`` meeting every ``|c_j + e_j d| <= limit_j``; try each limit in turn.

    Plain Python on short lists: this runs once per step of a ramp, for a handful of
    joints, where numpy's per-call overhead would dominate.

    :param constraints: ``[(c, e), ...]``, each a list over the joints.
    :param limits: ``[limit, ...]``, each a list over the joints, tried in order.
    :returns: ``d`` (``_D_CAP`` when nothing bounds it), 0 when no limit can be met.
    """
    for limit in limits:
        lower, upper = 0.0, _D_CAP
        feasible = True
        for c, e in constraints:
            for cj, ej, aj in zip(c, e, limit):
                if ej > 0.0:
                    lo, up = (-aj - cj) / ej, (aj - cj) / ej
                elif ej < 0.0:
                    lo, up = (aj - cj) / ej, (-aj - cj) / ej
                else:
                    if abs(cj) > aj:
                        feasible = False
                        break
                    continue
                if lo > lower:
                    lower = lo
                if up < upper:
                    upper = up
            if not feasible:
                break
        if feasible and upper >= lower:
            return upper
    return 0.0


def compute_warp(trajectory, tau_begin, r_begin, target, max_acceleration, margin=0.98,
                 warp_step=5e-4):
    """Integrate a ramp of the rate ``r`` from ``r_begin`` to ``target`` on a trajectory.

    A stop ramps to 0, a resume to the speed override, an override change to the new value.

    :param trajectory: the motion (``duration``, ``sample``).
    :param tau_begin: the motion's own time where the warp begins, seconds.
    :param r_begin: the rate there, in ``[0, 1]``.
    :param target: the rate to reach, in ``[0, 1]`` (``True`` / ``False`` read as 1 / 0).
    :param max_acceleration: ``(n,)`` joint acceleration limits, rad/s^2.
    :param margin: fraction of the limit aimed at (for the discretisation).
    :param warp_step: step of the ``tau`` grid, seconds.
    :returns: a ``_Warp`` with times from 0; it ends early (``reached_end``) when the
        motion reaches its own end first.
    """
    duration = float(trajectory.duration)
    amax = np.asarray(max_acceleration, dtype=float)
    # The margin first; then just below the limit (the ends of a step at the limit could
    # let a curved q''(tau) exceed it in between); else r' = 0 (the motion's own values).
    limits = ((margin * amax).tolist(), (max(margin, 1.0 - 1e-4) * amax).tolist())
    target = float(np.clip(float(target), 0.0, 1.0))
    tau, r = float(tau_begin), float(np.clip(r_begin, 0.0, 1.0))
    accelerate = target > r
    sigma = 1.0 if accelerate else -1.0
    x = r * r
    x_target = target * target
    ts, taus, rs, rdots = [0.0], [tau], [r], []
    t = 0.0
    reached_end = False
    chunk_taus = np.empty(0)
    chunk_qd = chunk_qdd = None
    k_chunk = 0

    def derivatives(index):
        nonlocal chunk_taus, chunk_qd, chunk_qdd, k_chunk
        if index >= k_chunk + chunk_taus.size - 1 or index < k_chunk:
            k_chunk = index
            chunk_taus = np.minimum(tau_begin + warp_step * np.arange(index, index + 257),
                                    duration)
            _, chunk_qd, chunk_qdd = trajectory.sample(chunk_taus)
            chunk_qd = np.atleast_2d(chunk_qd).tolist()
            chunk_qdd = np.atleast_2d(chunk_qdd).tolist()
        j = index - k_chunk
        return (chunk_qd[j], chunk_qdd[j], chunk_qd[j + 1], chunk_qdd[j + 1],
                float(chunk_taus[j + 1]))

    def crossed(x_next):
        return x_next >= x_target if accelerate else x_next <= x_target

    index = 0
    while r != target:
        if tau >= duration:
            reached_end = True
            break
        qd_a, qdd_a, qd_b, qdd_b, tau_b = derivatives(index)
        h = tau_b - tau
        if h <= 0.0:
            reached_end = True
            break
        e_a = [sigma * v for v in qd_a]
        # The acceleration q'' x + qd r' at both ends of the step, with two values of q'':
        # the trajectory's own at each end, and the slope of its qd over the step. The
        # slope is what the velocities it gives differentiate to; between the knots of a
        # sampled trajectory that is not the accelerations it interpolates (see
        # SampledJointTrajectory).
        chord = [(v - u) / h for u, v in zip(qd_a, qd_b)]
        curvatures = ((qdd_a, qdd_b), (chord, chord))
        starts = [([a * x for a in at_a], e_a) for at_a, _ in curvatures]
        constraints = starts + [
            ([a * x for a in at_b], [sigma * (2.0 * a * h + v) for a, v in zip(at_b, qd_b)])
            for _, at_b in curvatures]
        d = _largest_rate(constraints, limits)
        x_next = x + 2.0 * sigma * d * h
        if crossed(x_next):
            # r reaches its target inside this step: check the end of the ramp (x = target).
            e_b = [sigma * v for v in qd_b]
            end = starts + [([a * x_target for a in at], e) for pair in curvatures
                            for at, e in zip(pair, (e_a, e_b))]
            d = min(d, _largest_rate(end, limits))
            x_next = x + 2.0 * sigma * d * h
        if d > 0.0 and crossed(x_next):
            h_part = (x_target - x) / (2.0 * sigma * d)
            dt = 2.0 * h_part / (r + target) if r + target > 0.0 else 0.0
            t += dt
            ts.append(t)
            taus.append(tau + h_part)
            rs.append(target)
            rdots.append(sigma * d)
            x, r = x_target, target
            break
        r_next = math.sqrt(max(x_next, 0.0))
        if r + r_next <= 0.0:
            # At rest with no admissible ramp: cannot happen with a feasible trajectory.
            raise InvalidInputError(
                f'cannot resume the motion at t={tau:.6g} s of its own time: no rate '
                'ramp keeps the joints within their acceleration limits')
        dt = 2.0 * h / (r + r_next)
        t += dt
        tau, r, x = tau_b, r_next, x_next
        ts.append(t)
        taus.append(tau)
        rs.append(r)
        rdots.append(sigma * d)
        index += 1
    if not rdots:
        rdots.append(0.0)
    return _Warp(np.array(ts), np.array(taus), np.array(rs), np.array(rdots), reached_end,
                 target)


# ------------------------------------------------------------- jerk-limited ramps

#: Step of the grid (in the executor's time) on which a jerk-limited ramp is checked, s.
JERK_CHECK_STEP = 2.5e-4
_JERK_ATTEMPTS = 120
#: Shares of the largest |r'| and |r''| the path allows that a ramp tries, in turn.
_JERK_SHARES = ((0.5, 0.5), (1.0, 1.0), (0.5, 1.0), (0.5, 0.25), (0.5, 0.12), (0.25, 0.06),
                (0.1, 0.03))


def is_jerk_limited(trajectory):
    """Tell whether a motion was planned with the jerk profile (its acceleration is continuous).

    A PTP of profile ``'jerk'``, a CP motion whose Cartesian profile is ``'jerk'``, or a
    sequence of such motions from rest to rest.
    """
    if getattr(trajectory, 'profile', None) == 'jerk':
        return True
    for name in ('segments', 'parts'):       # PTPSequence, ChainedTrajectory: rest to rest
        pieces = getattr(trajectory, name, None)
        if isinstance(pieces, (list, tuple)) and pieces:
            return all(is_jerk_limited(piece) for piece in pieces)
    return getattr(getattr(trajectory, 'cartesian', None), 'profile_kind', None) == 'jerk'


@dataclass(frozen=True)
class _JerkWarp:
    """A jerk-limited time warp: ``r'' = rddot[k]`` constant between knots.

    ``r = r_k + r'_k s + r''_k s^2 / 2``, ``tau = tau_k + r_k s + r'_k s^2 / 2 +
    r''_k s^3 / 6``; same members as :class:`_Warp` (``rdot`` is ``r'`` at the knots).
    """

    t: np.ndarray
    tau: np.ndarray
    r: np.ndarray
    rdot: np.ndarray
    rddot: np.ndarray
    reached_end: bool
    target: float = 0.0

    @property
    def length(self):
        return float(self.t[-1])

    def at(self, s):
        """``(tau, r, rdot)`` at ``s`` seconds after the warp began (clamped)."""
        if s >= self.t[-1]:
            return float(self.tau[-1]), float(self.r[-1]), float(self.rdot[-1])
        k = max(int(np.searchsorted(self.t, s, side='right')) - 1, 0)
        ds = s - self.t[k]
        r, rd, rdd = self.r[k], self.rdot[k], self.rddot[k]
        return (float(self.tau[k] + ds * (r + ds * (0.5 * rd + ds * rdd / 6.0))),
                float(r + ds * (rd + 0.5 * rdd * ds)), float(rd + rdd * ds))

    def grid(self, s):
        """``(tau, r, rdot)`` arrays at the sorted times ``s`` (within the warp)."""
        k = np.clip(np.searchsorted(self.t, s, side='right') - 1, 0, self.t.size - 1)
        ds = s - self.t[k]
        r, rd = self.r[k], self.rdot[k]
        rdd = np.append(self.rddot, 0.0)[k]
        return (self.tau[k] + ds * (r + ds * (0.5 * rd + ds * rdd / 6.0)),
                r + ds * (rd + 0.5 * rdd * ds), rd + rdd * ds)


def _s_curve(r0, rd0, target, delta, rho, delay):
    """Return the segments ``[(length, r''), ...]`` of an S-curve of ``r`` to ``target``.

    From ``(r0, rd0)`` to rest at ``target``: a wait of ``delay`` (only from ``rd0 = 0``), a
    brake of ``r'`` to 0 if ``rd0 != 0`` (at ``rho``, faster if ``r`` would otherwise leave
    ``[0, 1]``), then ``r'' = +-rho`` up to ``|r'| = delta``, a cruise, and ``r'' = -+rho``
    to rest. Also returns ``r`` after the brake.
    """
    segments = []
    r = r0
    if rd0 != 0.0:
        room = (1.0 - r0) if rd0 > 0.0 else r0
        rho_b = max(rho, rd0 * rd0 / (2.0 * room)) if room > 0.0 else math.inf
        if math.isinf(rho_b):
            rho_b = 1e12
        t_b = abs(rd0) / rho_b
        segments.append((t_b, -math.copysign(rho_b, rd0)))
        r = min(max(r0 + 0.5 * rd0 * t_b, 0.0), 1.0)
    elif delay > 0.0:
        segments.append((delay, 0.0))
    span = target - r
    if span != 0.0:
        sign = math.copysign(1.0, span)
        if abs(span) >= delta * delta / rho:
            t1, tc = delta / rho, (abs(span) - delta * delta / rho) / delta
        else:
            t1, tc = math.sqrt(abs(span) / rho), 0.0
        segments += [(t1, sign * rho), (tc, 0.0), (t1, -sign * rho)]
    return [(length, rdd) for length, rdd in segments if length > 0.0], r


def _integrate_s_curve(segments, tau0, r0, rd0, target, duration):
    """Knots of the S-curve; cut where ``tau`` reaches ``duration``."""
    ts, taus, rs, rds, rdds = [0.0], [tau0], [r0], [rd0], []
    t, tau, r, rd = 0.0, tau0, r0, rd0
    reached_end = tau0 >= duration
    for k, (length, rdd) in enumerate(segments):
        if reached_end:
            break

        def tau_at(s):
            return tau + s * (r + s * (0.5 * rd + s * rdd / 6.0))

        s_end = length
        if tau_at(length) >= duration:
            lo, hi = 0.0, length         # tau grows with s (r >= 0): bisect the crossing
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if tau_at(mid) < duration else (lo, mid)
            s_end, reached_end = hi, True
        tau_n = min(tau_at(s_end), duration)
        r_n = min(max(r + s_end * (rd + 0.5 * rdd * s_end), 0.0), 1.0)
        rd_n = rd + rdd * s_end
        if k == len(segments) - 1 and not reached_end:
            r_n, rd_n = target, 0.0      # exactly at rest at the target
        t += s_end
        ts.append(t)
        taus.append(tau_n)
        rs.append(r_n)
        rds.append(rd_n)
        rdds.append(rdd)
        tau, r, rd = tau_n, r_n, rd_n
    if not rdds:
        rdds.append(0.0)
    return _JerkWarp(np.array(ts), np.array(taus), np.array(rs), np.array(rds),
                     np.array(rdds), reached_end, target)


def _first_violation(warp, trajectory, max_acceleration, jerk_limit, step):
    """First time of ``warp`` where the published acceleration or jerk leaves its limit.

    The published ``qdd = q'' r^2 + q' r'`` on a grid of ``step`` (and the warp's end) is
    compared with ``max_acceleration``, its finite differences with ``jerk_limit``.

    :returns: the time in the warp, or ``None`` when within the limits everywhere.
    """
    length = warp.length
    if length <= 0.0:
        return None
    s = np.arange(0.0, length, step)
    s = np.append(s[s < length - 1e-3 * step], length)
    tau, r, rd = warp.grid(s)
    _, qd, qdd = trajectory.sample(np.minimum(tau, float(trajectory.duration)))
    qd, qdd = np.atleast_2d(qd), np.atleast_2d(qdd)
    acc = qdd * (r * r)[:, None] + qd * rd[:, None]
    bad = np.any(np.abs(acc) > max_acceleration * (1.0 + 1e-9) + 1e-12, axis=1)
    jerk = np.diff(acc, axis=0) / np.diff(s)[:, None]
    bad[1:] |= np.any(np.abs(jerk) > jerk_limit, axis=1)
    if not bad.any():
        return None
    return float(s[int(np.argmax(bad))])


def compute_jerk_warp(trajectory, tau_begin, r_begin, rdot_begin, target, max_acceleration,
                      max_jerk, margin=0.98, step=JERK_CHECK_STEP):
    """Ramp the rate ``r`` with bounded ``r'`` and ``r''``: an S-curve in time.

    With ``d = r'`` and ``e = r''``, the published jerk is ``q''' r^3 + 3 q'' r d + q' e``.
    The S-curve starts at the current ``(r, r')`` (``r'`` continuous, so the published
    acceleration is continuous), first brakes ``r'`` to 0 when it is not, then runs
    ``e = +-rho``, ``|d| <= delta``, ``e = -+rho`` to rest at ``target``, after an optional
    wait at the current rate. The bounds are shares (``_JERK_SHARES``) of what the path's
    largest ``|q'|`` allows each term alone: ``delta = min a_max / |q'|``, ``rho = min
    j_max / |q'|`` over the rest of the motion. Every candidate is checked on a grid of
    ``step`` seconds: published acceleration within ``max_acceleration``, its
    finite-difference jerk within ``margin * max_jerk`` (or within the motion's own largest
    jerk, if that is higher, e.g. a CP motion whose joint jerk follows from its Cartesian
    one). The beginnings tried are now, then (from ``r' = 0``) the start of every stretch
    where no joint's own jerk or acceleration is near its limit (while it is, no ramp can
    begin without adding to it). A ramp to 0 (a stop or hold) must come to rest before the
    motion's own end.

    :returns: a :class:`_JerkWarp` with times from 0, or ``None`` when no candidate passes
        in ``_JERK_ATTEMPTS`` tries (the caller then uses :func:`compute_warp`).
    """
    duration = float(trajectory.duration)
    amax = np.asarray(max_acceleration, dtype=float)
    jmax = np.asarray(max_jerk, dtype=float)
    target = float(np.clip(float(target), 0.0, 1.0))
    r0 = float(np.clip(r_begin, 0.0, 1.0))
    rd0 = float(rdot_begin)
    tau0 = float(tau_begin)
    if tau0 >= duration or (r0 == target and rd0 == 0.0):
        return _integrate_s_curve([], tau0, r0, 0.0 if tau0 >= duration else rd0, target,
                                  duration)
    taus = np.append(np.arange(tau0, duration, 2e-3), duration)
    _, qd, qdd = trajectory.sample(taus)
    qd, qdd = np.atleast_2d(qd), np.atleast_2d(qdd)
    speed = np.max(np.abs(qd), axis=0)
    own_jerk = np.max(np.abs(np.diff(qdd, axis=0)) / np.diff(taus)[:, None], axis=0) \
        if taus.size > 1 else np.zeros_like(jmax)
    jerk_limit = np.maximum(margin * jmax, own_jerk * (1.0 + 1e-6))
    moving = speed > 1e-12
    delta = float(np.min(amax[moving] / speed[moving])) if moving.any() else _D_CAP
    rho = float(np.min(jmax[moving] / speed[moving])) if moving.any() else _D_CAP
    # Where to begin: now, else (from r' = 0) at the start of each stretch where every
    # joint's own jerk at the current rate (the motion's jerk times r^3) leaves half of its
    # limit free: while a joint's own jerk (or acceleration) is at its limit, no ramp can
    # begin without adding to it.
    delays = [0.0]
    if rd0 == 0.0 and r0 > 0.0 and taus.size > 2:
        own = np.abs(np.diff(qdd, axis=0)) / np.diff(taus)[:, None] * r0 ** 3
        # ... and no joint near its acceleration limit in the direction the ramp adds to.
        sigma = 1.0 if target > r0 else -1.0
        pushed = (sigma * qd * qdd > 0.0) & (np.abs(qdd) * r0 * r0 > 0.9 * amax)
        calm = np.all(own <= 0.9 * jmax, axis=1) & ~np.any(pushed[:-1] | pushed[1:], axis=1)
        begins = np.flatnonzero(calm & ~np.concatenate([[True], calm[:-1]]))
        delays += [float(taus[i] - tau0) / r0 for i in begins]
    warp = None
    checks = 0
    for delay in delays:
        for d_share, r_share in _JERK_SHARES:
            segments, _ = _s_curve(r0, rd0, target, d_share * delta, r_share * rho, delay)
            warp = _integrate_s_curve(segments, tau0, r0, rd0, target, duration)
            if ((target > 0.0 or not warp.reached_end)
                    and _first_violation(warp, trajectory, amax, jerk_limit, step) is None):
                return warp
            checks += 1
            if checks >= _JERK_ATTEMPTS:
                break
        if checks >= _JERK_ATTEMPTS:
            break
    return None


class MotionExecutor:
    """Queue of motions played one after the other, with stop, hold and resume.

    :param initial_q: ``(n,)`` position at standstill.
    :param max_velocity: ``(n,)`` rad/s (for checking submitted motions).
    :param max_acceleration: ``(n,)`` rad/s^2 (for checks and the stop / resume ramps).
    :param lower: ``(n,)`` lower position limits or ``None``.
    :param upper: ``(n,)`` upper position limits or ``None``.
    :param joint_names: names used in error messages (default ``joint 0`` ...).
    :param start_tolerance: largest accepted gap (rad) between a motion's start and the end
        of what is planned, and largest start / end velocity (rad/s).
    :param margin: fraction of the acceleration limit the stop / resume ramps aim at.
    :param warp_step: step of the ramps' integration grid in the motion's own time, s.
    :param override: the initial speed override, in ``[0, 1]`` (see :meth:`set_override`).
    :param max_jerk: ``(n,)`` rad/s^3, or ``None``: with it, the stop / hold / resume /
        override ramps of a motion planned with the jerk profile (:func:`is_jerk_limited`)
        are jerk-limited S-curves (:func:`compute_jerk_warp`); other motions, and every
        motion without it, ramp as before.
    :raises InvalidInputError: bad shapes, NaN, non-positive limits, a bad override.
    :raises JointLimitError: ``initial_q`` outside the position limits.
    """

    def __init__(self, initial_q, max_velocity, max_acceleration, *, lower=None, upper=None,
                 joint_names=None, start_tolerance=1e-6, margin=0.98, warp_step=5e-4,
                 override=1.0, max_jerk=None):
        q = np.asarray(initial_q, dtype=float).reshape(-1)
        n = q.size
        self._names = list(joint_names) if joint_names is not None else \
            [f'joint {i}' for i in range(n)]

        def vector(name, value, positive):
            v = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy() \
                if np.ndim(value) == 0 else np.asarray(value, dtype=float).reshape(-1)
            if v.size != n:
                raise InvalidInputError(f'{name} has {v.size} values for {n} joints')
            if not np.all(np.isfinite(v)):
                raise InvalidInputError(f'{name} contains NaN or Inf: {v.tolist()}')
            if positive and np.any(v <= 0.0):
                i = int(np.flatnonzero(v <= 0.0)[0])
                raise InvalidInputError(f'{name} of {self._names[i]} is {v[i]}; it must '
                                        'be positive')
            return v

        if len(self._names) != n:
            raise InvalidInputError(f'{len(self._names)} joint names for {n} joints')
        self.initial_q = vector('initial_q', q, False)
        self.max_velocity = vector('max_velocity', max_velocity, True)
        self.max_acceleration = vector('max_acceleration', max_acceleration, True)
        self.max_jerk = None if max_jerk is None else vector('max_jerk', max_jerk, True)
        self.lower = None if lower is None else vector('lower', lower, False)
        self.upper = None if upper is None else vector('upper', upper, False)
        self.start_tolerance = float(start_tolerance)
        self.margin = float(margin)
        self.warp_step = float(warp_step)
        if not 0.0 < self.margin <= 1.0:
            raise InvalidInputError(f'margin is {margin}; it must be in (0, 1]')
        if not self.warp_step > 0.0:
            raise InvalidInputError(f'warp_step is {warp_step}; it must be positive')
        self._check_positions(self.initial_q[None, :], np.zeros(1), 'initial position')
        self._q = self.initial_q.copy()     # where the arm rests when idle
        self._checked = None                # (motion, start) of the last check passed
        self._time = -math.inf              # latest time the state was advanced to
        self._play = None
        self._queue = deque()
        self._held = False
        self._final = None                  # (q, request_id) of the last motion's end
        self._events = []
        self._warp_cache = {}
        self._override = check_override(override)

    # ------------------------------------------------------------------ properties

    @property
    def n_joints(self):
        """Number of joints."""
        return self._q.size

    @property
    def is_held(self):
        """``True`` between :meth:`hold` and :meth:`resume`."""
        return self._held

    @property
    def is_idle(self):
        """``True`` when no motion runs or waits (a held, unfinished motion is not idle)."""
        return self._play is None and not self._queue

    @property
    def current_request_id(self):
        """Request id of the motion being played (also while held), or ``None``."""
        return self._play.motion.request_id if self._play is not None else None

    @property
    def current_motion(self):
        """The :class:`Motion` being played (also while held), or ``None``."""
        return self._play.motion if self._play is not None else None

    @property
    def is_running(self):
        """``True`` while a motion plays at a steady rate: not held, stopping or ramping."""
        return self._play is not None and self._play.mode == 'run' and not self._held

    def motion_time(self, t):
        """Return the current motion's own time at ``t`` as it plays now (``None``: idle).

        :param t: a time, seconds (not before :attr:`time`: a prediction, the state is not
            advanced; events up to then are not taken into account).
        """
        if self._play is None:
            return None
        return float(self._play.state(max(t, self._time))[0])

    def time_of(self, tau):
        """When the current motion reaches its own time ``tau`` as it plays now.

        :returns: seconds (in the past for a ``tau`` already played; ``inf`` when it is
            not reached without a resume or a higher override; ``None`` when idle).
        """
        if self._play is None:
            return None
        return float(self._play.time_at(float(tau)))

    @property
    def override(self):
        """The speed override, in ``[0, 1]``: the fraction of the planned speed played."""
        return self._override

    @property
    def queue_length(self):
        """Number of motions waiting behind the current one."""
        return len(self._queue)

    @property
    def time(self):
        """Latest time the executor was advanced to (by a tick or a request), seconds."""
        return self._time

    # ------------------------------------------------------------------ checks

    def _check_positions(self, q, times, what):
        for bound, name, bad in ((self.lower, 'lower', lambda a, b: a < b - 1e-6),
                                 (self.upper, 'upper', lambda a, b: a > b + 1e-6)):
            if bound is None:
                continue
            mask = bad(q, bound[None, :])
            if mask.any():
                k, i = (int(v[0]) for v in np.nonzero(mask))
                extreme = np.min(q[:, i]) if name == 'lower' else np.max(q[:, i])
                raise JointLimitError(
                    f'{what}: {self._names[i]} would reach {extreme:.6g} rad, beyond its '
                    f'{name} limit {bound[i]:.6g} rad (from t={times[k]:.4g} s on)')

    def _check_motion(self, motion, start_q):
        start_q = np.asarray(start_q, dtype=float)
        checked = self._checked
        if checked is not None and checked[0] is motion and np.array_equal(checked[1], start_q):
            return      # passed already, the same motion from the same position
        duration = motion.duration
        if not math.isfinite(duration) or duration < 0.0:
            raise InvalidInputError(f'motion {motion.request_id!r} has duration {duration}; '
                                    'it must be finite and >= 0')
        q0, qd0, _ = (np.asarray(a, dtype=float) for a in motion.trajectory.sample(0.0))
        if q0.shape != (self.n_joints,):
            raise InvalidInputError(f'motion {motion.request_id!r} has {q0.size} joints, the '
                                    f'executor {self.n_joints}')
        gap = q0 - start_q
        tol = self.start_tolerance
        if not np.all(np.abs(gap) <= tol):
            i = int(np.argmax(np.abs(gap)))
            raise InvalidInputError(
                f'motion {motion.request_id!r} starts {abs(gap[i]):.3g} rad away from where '
                f'the previous one ends ({self._names[i]}: {q0[i]:.6g} instead of '
                f'{start_q[i]:.6g} rad); plan it from planned_end() / preview_stop()')
        times, q, qd, qdd = self._samples(motion)
        self._check_samples(motion, times, q, qd, qdd)
        if np.any(np.abs(qd0) > tol):
            i = int(np.argmax(np.abs(qd0)))
            raise InvalidInputError(
                f'motion {motion.request_id!r} does not start at rest: {self._names[i]} '
                f'moves at {qd0[i]:.3g} rad/s there')
        self._check_end(motion, qd)
        self._checked = (motion, start_q.copy())

    def _samples(self, motion):
        """Return the samples the check looks at: the trajectory at its knot times.

        ``motion.samples`` when they are the trajectory at exactly those times (compared
        with its own samples at the first and the last), instead of sampling it again.
        """
        duration = motion.duration
        trajectory = motion.trajectory
        times = getattr(trajectory, 'times', None)
        if times is not None and np.size(times) >= 1:
            times = np.asarray(times, dtype=float) - float(np.asarray(times)[0])
        else:
            times = np.linspace(0.0, duration, max(int(duration / 2e-3), 1) + 1)
        given = self._given_samples(motion, times)
        if given is not None:
            return given
        q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=float))
                      for a in trajectory.sample(times))
        return times, q, qd, qdd

    def _given_samples(self, motion, times):
        """``motion.samples`` as ``(times, q, qd, qdd)`` if they sample it at ``times``."""
        samples = motion.samples
        if samples is None or len(samples) != 4:
            return None
        given_times = np.asarray(samples[0], dtype=float)
        if given_times.shape != times.shape or not np.array_equal(given_times, times):
            return None
        q, qd, qdd = (np.asarray(a, dtype=float) for a in samples[1:])
        shape = (times.size, self.n_joints)
        if q.shape != shape or qd.shape != shape or qdd.shape != shape:
            return None
        # The arrays must be the trajectory's: its own samples at both ends agree with them.
        trajectory = motion.trajectory
        for row in (0, -1):
            q_t, qd_t, _ = trajectory.sample(float(times[row]))
            if not (np.max(np.abs(np.asarray(q_t, dtype=float) - q[row])) <= SAMPLES_TOLERANCE
                    and np.max(np.abs(np.asarray(qd_t, dtype=float) - qd[row]))
                    <= SAMPLES_TOLERANCE):
                return None
        return times, q, qd, qdd

    def _check_samples(self, motion, times, q, qd, qdd):
        for name, values in (('position', q), ('velocity', qd), ('acceleration', qdd)):
            if not np.all(np.isfinite(values)):
                k = int(np.flatnonzero(~np.all(np.isfinite(values), axis=1))[0])
                raise InvalidInputError(f'motion {motion.request_id!r} has a non-finite '
                                        f'{name} at t={times[k]:.4g} s')
        for v, limit, name, unit in ((qd, self.max_velocity, 'velocity', 'rad/s'),
                                     (qdd, self.max_acceleration, 'acceleration', 'rad/s^2')):
            mask = np.abs(v) > limit * (1.0 + 1e-3) + 1e-9
            if mask.any():
                k, i = (int(a[0]) for a in np.nonzero(mask))
                peak = v[np.argmax(np.abs(v[:, i])), i]
                raise JointLimitError(
                    f'motion {motion.request_id!r}: {self._names[i]} {name} reaches '
                    f'{peak:.6g} {unit}, beyond its limit {limit[i]:.6g} {unit} (from '
                    f't={times[k]:.4g} s on); plan it within the limits')
        self._check_positions(q, times, f'motion {motion.request_id!r}')

    def _check_end(self, motion, qd):
        if np.any(np.abs(qd[-1]) > self.start_tolerance):
            i = int(np.argmax(np.abs(qd[-1])))
            raise InvalidInputError(
                f'motion {motion.request_id!r} does not end at rest: {self._names[i]} '
                f'moves at {qd[-1][i]:.3g} rad/s there')

    # ------------------------------------------------------------------ internals

    def _emit(self, kind, motion, time, **info):
        details = {}
        if motion is not None:
            details.update(motion.info)
            details['kind'] = motion.kind
        details.update(info)
        self._events.append(ExecutorEvent(kind, motion.request_id if motion is not None
                                          else None, float(time), details))

    def _may_start(self):
        """Tell whether a queued motion may start: no hold, an override above 0."""
        return bool(self._queue) and not self._held and self._override > 0.0

    def _start(self, motion, t):
        # A motion starts at rest, so it can start at any rate.
        self._play = _Play(motion, 'run', t, 0.0, rate=self._override)
        self._final = None
        self._emit('started', motion, t, duration=motion.duration)

    def _clip(self, q):
        """Clamp positions to the limits.

        The submit check lets samples exceed them by up to 1e-6 rad (rounding in a
        planner); the setpoints never do.
        """
        q = np.asarray(q, dtype=float)
        if self.lower is not None:
            q = np.maximum(q, self.lower)
        if self.upper is not None:
            q = np.minimum(q, self.upper)
        return q

    def _end(self, motion, t, tau, kind, **info):
        q = self._clip(motion.trajectory.sample(tau)[0])
        self._play = None
        self._q = q
        self._final = (q, motion.request_id)
        start = motion.begins_at
        own = motion.duration - start
        progress = (tau - start) / own if own > 0.0 else 1.0
        self._emit(kind, motion, t, position=q, progress=min(max(progress, 0.0), 1.0), **info)
        for _, later in motion.handovers:
            self._emit('dropped', later, t, reason='stop')

    def _advance(self, t):
        """Move the state to time ``t``, handling every transition on the way."""
        t = max(t, self._time)
        self._time = t
        while True:
            play = self._play
            if play is None:
                if self._may_start():
                    self._start(self._queue.popleft(), t)
                    continue
                return
            end = play.end_time()
            motion = play.motion
            if motion.handovers:
                tau_h, later = motion.handovers[0]
                t_h = max(play.time_at(tau_h), play.t0)
                if t_h <= min(t, end):
                    self._hand_over(play, t_h, tau_h, later)
                    continue
            if end > t:
                return
            if play.mode == 'run':
                self._end(motion, end, motion.duration, 'finished')
            elif play.warp.reached_end:
                self._end(motion, end, motion.duration, 'finished')
            elif play.after == 'run':
                self._play = _Play(motion, 'run', end, float(play.warp.tau[-1]),
                                   rate=float(play.warp.r[-1]))
            elif play.after == 'still':
                self._play = _Play(motion, 'still', end, float(play.warp.tau[-1]))
                self._final = (self._clip(motion.trajectory.sample(self._play.tau0)[0]),
                               motion.request_id)
            else:
                self._end(motion, end, float(play.warp.tau[-1]), 'stopped',
                          requested_time=play.stop_requested)
            if self._play is None:
                # A motion ended at `end`: the next one starts exactly there.
                if self._may_start():
                    self._start(self._queue.popleft(), end)
                    continue
                return

    def _hand_over(self, play, t_h, tau_h, later):
        """Hand the current motion over to the request blended into it, at its time ``tau_h``."""
        motion = play.motion
        q = self._clip(motion.trajectory.sample(tau_h)[0])
        self._emit('finished', motion, t_h, position=q, blended=True, progress=1.0,
                   duration=tau_h - motion.begins_at)
        successor = Motion(motion.trajectory, later.request_id, later.kind, later.info,
                           motion.handovers[1:], tau_h)
        self._play = dc_replace(play, motion=successor)
        self._emit('started', successor, t_h, duration=motion.duration - tau_h,
                   blended=True)

    def _warp(self, motion, tau, r, rdot, target):
        # preview_stop() and replace() at the same time compute the same ramp: reuse it.
        # The cache holds the trajectory itself, so its id cannot be reused meanwhile.
        key = (id(motion.trajectory), tau, r, rdot, target)
        cached = self._warp_cache.get(key)
        if cached is not None and cached[0] is motion.trajectory:
            return cached[1]
        warp = None
        if self.max_jerk is not None and is_jerk_limited(motion.trajectory):
            warp = compute_jerk_warp(motion.trajectory, tau, r, rdot, target,
                                     self.max_acceleration, self.max_jerk, self.margin)
        if warp is None:
            warp = compute_warp(motion.trajectory, tau, r, target, self.max_acceleration,
                                self.margin, self.warp_step)
        if len(self._warp_cache) >= 8:
            self._warp_cache.clear()
        self._warp_cache[key] = (motion.trajectory, warp)
        return warp

    def _begin_ramp(self, t, target, after, stop_requested=math.nan):
        play = self._play
        tau, r, rdot = play.state(t)
        warp = self._warp(play.motion, tau, r, rdot, target)
        self._play = _Play(play.motion, 'warp', t, tau, warp, after, stop_requested)
        self._advance(t)   # a zero-length ramp ends at once

    def _ramp_to_override(self, t):
        """Ramp the current motion (not held, not stopping) to the speed override."""
        play = self._play
        if play is None or play.heading_for == self._override:
            return
        if self._override > 0.0:
            self._begin_ramp(t, self._override, 'run')
        else:
            self._begin_ramp(t, 0.0, 'still')

    def _drop_queue(self, t, reason):
        while self._queue:
            self._emit('dropped', self._queue.popleft(), t, reason=reason)

    def _stop(self, t, reason):
        self._drop_queue(t, reason)
        play = self._play
        if play is None:
            return
        if play.mode == 'still':
            self._end(play.motion, t, play.tau0, 'stopped', requested_time=t)
        elif play.decelerating:
            if play.after != 'end':
                self._play = dc_replace(play, after='end', stop_requested=t)
        else:
            self._begin_ramp(t, 0.0, 'end', stop_requested=t)

    def _clone(self):
        clone = copy.copy(self)
        clone._queue = deque(self._queue)
        clone._events = list(self._events)
        return clone

    def _adopt(self, other):
        self.__dict__.update(other.__dict__)

    # ------------------------------------------------------------------ public API

    def planned_end(self):
        """Where the next submitted motion must start: the end of what is planned.

        :returns: ``(n,)`` positions (the last queued motion's goal, the current motion's
            goal, the position a stop in progress ends at, or the resting position).
        """
        if self._queue:
            return self._clip(self._queue[-1].goal)
        play = self._play
        if play is None:
            return self._q.copy()
        if play.mode == 'warp' and play.after == 'end':
            return self._clip(play.motion.trajectory.sample(float(play.warp.tau[-1]))[0])
        return self._clip(play.motion.goal)

    def check(self, motion):
        """Check ``motion`` as :meth:`submit` would now, from :meth:`planned_end`.

        A later :meth:`submit` (or :meth:`replace`) of the same motion object from the same
        position does not repeat the check: a caller that chooses the start time at the
        last moment (a motion from rest, its first setpoint a few ms away) checks first.

        :raises InvalidInputError: as :meth:`submit`.
        :raises JointLimitError: as :meth:`submit`.
        """
        self._check_motion(motion, self.planned_end())

    def submit(self, motion, t_now):
        """Queue a motion; it starts at ``t_now`` when idle, else after the queue.

        :param motion: a :class:`Motion` starting at rest at :meth:`planned_end`.
        :param t_now: current time, seconds.
        :raises InvalidInputError: the motion does not start at rest at
            :meth:`planned_end` (the message gives the gap), has NaN, or wrong size.
        :raises JointLimitError: a sample outside the position, velocity or acceleration
            limits.
        """
        self._advance(t_now)
        self._check_motion(motion, self.planned_end())
        self._queue.append(motion)
        self._advance(self._time)

    def splice(self, motion, tau_splice, handover, t_now, info=None):
        """Continue the current motion from its own time ``tau_splice`` with ``motion``.

        The advance run of a blend (:mod:`cp_ptp_planner.core.advance`): ``motion``'s
        trajectory is the re-planned rest of the current motion blended into the next
        request; it replaces the current trajectory from ``tau_splice`` on (what was
        played before is unchanged). The current request is reported ``'finished'`` and
        ``motion``'s request ``'started'`` where ``motion``'s own time reaches
        ``handover`` (the middle of the transition); stop, hold, replace and the speed
        override act on the spliced trajectory (a stop drops the request not yet started).

        :param motion: a :class:`Motion` whose trajectory starts in the state the current
            trajectory has at ``tau_splice`` (``q`` and ``qd``) and ends at rest.
        :param tau_splice: the current motion's own time where ``motion`` takes over; it
            must lie ahead of the stream (after the motion's time at ``t_now``).
        :param handover: ``motion``'s time where its request takes over, seconds.
        :param t_now: current time, seconds.
        :param info: key/values added to the events of the request ``motion`` follows (the
            current one, or the last one blended into it), e.g. the radius at its end.
        :raises InvalidInputError: nothing runs, the motion is held, stopping or ramping,
            motions are queued, ``tau_splice`` is not ahead of the stream, or the state of
            ``motion`` at its start differs from the current trajectory's there; nothing
            changes then.
        :raises JointLimitError: ``motion`` outside the limits; nothing changes then.
        """
        self._advance(t_now)
        play = self._play
        if play is None or play.mode != 'run' or self._held or self._queue:
            state = ('nothing runs' if play is None else 'motions are queued' if self._queue
                     else 'the motion is held' if self._held
                     else 'the motion is stopping or changing speed')
            raise InvalidInputError(f'cannot splice motion {motion.request_id!r}: {state}; '
                                    'queue it with submit()')
        current = play.motion
        tau_now = play.state(self._time)[0]
        if not tau_now < tau_splice < current.duration:
            raise InvalidInputError(
                f'cannot splice motion {motion.request_id!r} at t={tau_splice:.6g} s of the '
                f'current motion: it must lie ahead of the stream (now at {tau_now:.6g} s) '
                f'and before its end ({current.duration:.6g} s)')
        if current.handovers and current.handovers[-1][0] >= tau_splice:
            raise InvalidInputError(
                f'cannot splice motion {motion.request_id!r} at t={tau_splice:.6g} s: request '
                f'{current.handovers[-1][1].request_id!r} takes over only at '
                f't={current.handovers[-1][0]:.6g} s; splice after it')
        head = current.trajectory
        q_h, qd_h, _ = (np.asarray(a, dtype=float) for a in head.sample(float(tau_splice)))
        q_t, qd_t, _ = (np.asarray(a, dtype=float) for a in motion.trajectory.sample(0.0))
        if q_t.shape != (self.n_joints,):
            raise InvalidInputError(f'motion {motion.request_id!r} has {q_t.size} joints, the '
                                    f'executor {self.n_joints}')
        for what, gap, tol, unit in (
                ('position', q_t - q_h, self.start_tolerance, 'rad'),
                ('velocity', qd_t - qd_h,
                 SPLICE_VELOCITY_TOLERANCE * max(1.0, float(np.max(np.abs(qd_h)))), 'rad/s')):
            if not np.all(np.abs(gap) <= tol):
                i = int(np.argmax(np.abs(gap)))
                raise InvalidInputError(
                    f'motion {motion.request_id!r} does not continue the current motion at '
                    f't={tau_splice:.6g} s: {self._names[i]} {what} differs by '
                    f'{abs(gap[i]):.3g} {unit}; plan it from that state')
        samples = self._samples(motion)
        self._check_samples(motion, *samples)
        self._check_end(motion, samples[2])
        # Imported here: advance imports the planner, the executor stays free of it.
        from cp_ptp_planner.core.advance import SplicedTrajectory
        spliced = SplicedTrajectory(head, tau_splice, motion.trajectory)
        later = dc_replace(motion, handovers=())
        kept = current.handovers
        if kept:
            # The request that ends where the new one is blended in: the last handed over.
            tau_last, last = kept[-1]
            kept = kept[:-1] + ((tau_last, dc_replace(last, info={**last.info,
                                                                  **(info or {})})),)
            current_info = current.info
        else:
            current_info = {**current.info, **(info or {})}
        new = dc_replace(current, trajectory=spliced, info=current_info,
                         handovers=kept + ((float(tau_splice) + float(handover), later),))
        self._play = dc_replace(play, motion=new)
        self._advance(self._time)

    def snapshot(self):
        """Return the executor's state, for :meth:`restore` (cheap: nothing is copied deep).

        A caller that submitted a motion and found it cannot use the start time it chose
        (the stream passed it meanwhile) restores the state from before the submit and
        submits again at a later time.
        """
        return self._clone()

    def restore(self, snapshot):
        """Return to a state from :meth:`snapshot` (time, motion, queue, hold, events).

        :raises InvalidInputError: ``snapshot`` is not a snapshot of an executor.
        """
        if not isinstance(snapshot, MotionExecutor):
            raise InvalidInputError(f'restore() takes a snapshot() of an executor, not '
                                    f'{type(snapshot).__name__}')
        self._adopt(snapshot._clone())

    def preview_stop(self, t_begin):
        """Where a controlled stop begun at ``t_begin`` would come to rest.

        :param t_begin: time the stop would begin, seconds (clamped to :attr:`time`).
        :returns: ``(n,)`` positions; exactly where :meth:`replace` / :meth:`stop` at the
            same time ends.
        """
        clone = self._clone()
        clone._advance(t_begin)
        clone._stop(clone._time, 'replace')
        return clone.planned_end()

    def replace(self, motion, t_begin):
        """Stop under control from ``t_begin``, drop the queue, then run ``motion``.

        While held, the stop is immediate (the arm stands still) and ``motion`` waits for
        :meth:`resume`.

        :param motion: a :class:`Motion` starting at rest at ``preview_stop(t_begin)``.
        :param t_begin: time the stop begins, seconds, not before the last tick.
        :raises InvalidInputError: ``t_begin`` before the last tick, or ``motion`` does
            not start at the stop position; nothing changes then.
        :raises JointLimitError: ``motion`` outside the limits; nothing changes then.
        """
        if t_begin < self._time:
            raise InvalidInputError(
                f'replace at t={t_begin:.6f} s is before the last tick at '
                f't={self._time:.6f} s; give the current time')
        clone = self._clone()
        clone._advance(t_begin)
        clone._stop(t_begin, 'replace')
        clone._check_motion(motion, clone.planned_end())
        clone._queue.append(motion)
        clone._advance(t_begin)
        self._adopt(clone)

    def stop(self, t_now):
        """Stop under control along the current path; drop the queued motions.

        The current motion is reported ``'stopped'`` when it is at rest (``'finished'``
        if it reaches its goal while braking). The hold state is not changed.

        :param t_now: current time, seconds.
        """
        self._advance(t_now)
        self._stop(self._time, 'stop')

    def hold(self, t_now):
        """Decelerate along the current path and wait there; queued motions wait too.

        :param t_now: current time, seconds.
        """
        self._advance(t_now)
        if self._held:
            return
        self._held = True
        play = self._play
        motion = play.motion if play is not None else None
        self._emit('held', motion, self._time)
        if play is not None and play.mode in ('run', 'warp') and not play.decelerating:
            self._begin_ramp(self._time, 0.0, 'still')

    def resume(self, t_now):
        """Continue after :meth:`hold`: ramp the held motion back to the speed override.

        A stop in progress is not undone. Does nothing when not held.

        :param t_now: current time, seconds.
        """
        self._advance(t_now)
        if not self._held:
            return
        self._held = False
        play = self._play
        motion = play.motion if play is not None else None
        self._emit('resumed', motion, self._time)
        if play is None:
            self._advance(self._time)
        elif play.mode == 'still' or (play.mode == 'warp' and play.after == 'still'):
            self._ramp_to_override(self._time)

    def set_override(self, value, t_now):
        """Play the current motion and everything queued at ``value`` times planned speed.

        The rate ramps from its current value to ``value`` as fast as the joint
        acceleration limits allow, along the planned path. The override holds across
        motions. While held, or during a stop, it is only recorded: a resume ramps to it,
        and motions started later start at it. 0 stands still on the path (queued motions
        wait); a later value above 0 continues from there.

        :param value: fraction of the planned speed, from 0 to 1.
        :param t_now: current time, seconds.
        :raises InvalidInputError: ``value`` is not a number, NaN, infinite, negative or
            above 1; the override is unchanged then.
        """
        value = check_override(value, self._override)
        self._advance(t_now)
        self._override = value
        if self._held:
            return
        play = self._play
        if play is None:
            self._advance(self._time)     # queued motions waiting for override > 0 start
        elif not (play.mode == 'warp' and play.after == 'end'):
            self._ramp_to_override(self._time)

    def tick(self, t_now):
        """Advance to ``t_now`` and return the setpoint there.

        :param t_now: current time, seconds (earlier than the last call: treated as the
            last call's time).
        :returns: a :class:`Setpoint`.
        """
        self._advance(t_now)
        t = self._time
        play = self._play
        if play is None or play.mode == 'still':
            if self._final is not None:
                q, rid = self._final
                self._final = None
                return Setpoint(t, q.copy(), np.zeros(self.n_joints),
                                np.zeros(self.n_joints), True, rid)
            if play is None:
                return Setpoint(t, self._q.copy(), np.zeros(self.n_joints),
                                np.zeros(self.n_joints), False, None)
        tau, r, rdot = play.state(t)
        q, qd, qdd = (np.asarray(a, dtype=float) for a in play.motion.trajectory.sample(tau))
        q = self._clip(q)
        if play.mode == 'still':
            return Setpoint(t, q, np.zeros(self.n_joints), np.zeros(self.n_joints), False,
                            play.motion.request_id)
        return Setpoint(t, q, qd * r, qdd * (r * r) + qd * rdot, True,
                        play.motion.request_id)

    def tick_run(self, times):
        """Tick at each of ``times`` if all of them fall inside the current motion's run.

        The batch of a producer: when the current motion plays at a constant rate (the
        ``'run'`` of a motion that no stop, hold or override ramp changes) from before the
        first time to after the last, with no request handed over up to the last time and no
        event waiting for :meth:`pop_events`, nothing happens at these times but the
        motion's progress. The setpoints are then those of :meth:`tick` at each time, in
        turn, bit for bit (sampled by the trajectory's ``sample_each(taus)`` where it has
        one: ``(3, N, n)`` equal to its one-time ``sample`` at each, or ``None``; else by
        the one-time ``sample`` at each; the clamp to the limits and the scaling by the
        rate done once for all of them), and the executor's
        time is the last one, as after those ticks. Otherwise nothing changes and ``None``
        is returned: the caller ticks one time after the other.

        :param times: a list of increasing times, seconds, none before the last tick.
        :returns: ``None``, or ``(setpoints, request_id)``: ``setpoints`` ``(N, 3, n)``,
            ``q``, ``qd`` and ``qdd`` of the ``N`` setpoints (every one active), and their
            request's id.
        """
        play = self._play
        if play is None or play.mode != 'run' or self._events or self._final is not None \
                or not times or times[0] < self._time:
            return None
        t_last = times[-1]
        if not play.end_time() > t_last:
            return None
        motion = play.motion
        if motion.handovers and max(play.time_at(motion.handovers[0][0]), play.t0) <= t_last:
            return None
        state = play.state
        taus = [state(t)[0] for t in times]     # the tau of tick() at each time
        trajectory = motion.trajectory
        each = getattr(trajectory, 'sample_each', None)
        block = each(taus) if each is not None else None
        if block is not None:
            out = np.ascontiguousarray(block.transpose(1, 0, 2))
        else:
            out = np.empty((len(times), 3, self.n_joints))
            sample = trajectory.sample
            for j, tau in enumerate(taus):
                out[j] = sample(tau)
        self._time = t_last
        q, qd, qdd = out[:, 0], out[:, 1], out[:, 2]
        if self.lower is not None:
            np.maximum(q, self.lower, out=q)
        if self.upper is not None:
            np.minimum(q, self.upper, out=q)
        r = play.rate
        # tick(): qd r and qdd r^2 + qd r' (r' = 0), from the trajectory's qd.
        qdd *= r * r
        qdd += qd * 0.0
        qd *= r
        return out, motion.request_id

    def pop_events(self):
        """Return the events since the last call (oldest first) and forget them.

        :returns: ``list[ExecutorEvent]``.
        """
        events, self._events = self._events, []
        return events
