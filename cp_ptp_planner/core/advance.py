"""Advance run: blend a queued motion into the motion that is already running.

A controller's advance run plans the next motion while the current one runs, so that the
two can be blended at their junction. Here the running motion is a joint trajectory being
streamed (by :class:`~cp_ptp_planner.core.executor.MotionExecutor`); the part already
streamed must not change. So the blend re-plans only the remainder:

1. A *splice point* is chosen on the running trajectory, ahead of the stream and before
   the TCP enters the blend sphere at the goal (:func:`sphere_entry`). It is one of the
   trajectory's own knots, so its state is the exact checked sample.
2. From the state there (position ``q_s``, velocity ``qd_s``, the path parameter ``s_s``
   found from the TCP position) the rest of the running LIN or CIRC (from ``s_s`` on), the
   transition and the new motion are built into one blended path
   (:mod:`cp_ptp_planner.core.sequence`) and timed as one motion that starts at the speed
   along the path the running motion has at the splice point
   (:func:`~cp_ptp_planner.core.blending.time_group` with ``start_speed``) and ends at
   rest at the new goal (:func:`plan_continuation`).
3. The executor continues the running motion with that remainder from the splice point on
   (:meth:`~cp_ptp_planner.core.executor.MotionExecutor.splice`), which checks that ``q``
   and ``qd`` match there; the trajectory it plays is a :class:`SplicedTrajectory`.

A running **PTP** (or the end of a blend whose last motion is one) is continued the same
way, except that its rest up to the sphere is not re-built from its geometry: the running
trajectory itself is the first piece (:class:`RunningJointPiece`, path parameter = its own
time, so it starts at speed 1 exactly in the running state), cut where its TCP enters the
sphere (:func:`sphere_entry`, found on the running trajectory: a PTP whose axes are only
synchronised in time is no straight line in joint space). A queued PTP (joint or pose
goal) is a straight joint-space line from the running goal, as in a sequence. The
transitions are those of a sequence: joint space when a PTP takes part (the TCP checked to
stay inside the sphere when a LIN or CIRC does), Cartesian between LIN and CIRC.

The running and the queued motion may each be a PTP, a LIN or a CIRC (:data:`ADVANCE_KINDS`;
a motion continued this way can be continued again), or several of them (a LIN path, a
multi-point PTP: :data:`ADVANCE_REQUESTS`). A queued request of several motions is blended
at its first junction: :func:`plan_continuation` builds one continuation through every
item, with the blends of the request's own plan (``Planner.plan_sequence``) at its own
junctions. A running one is continued at its last goal: its :class:`RunningTail` is its
last item, from where the trajectory is on it after its last blend
(:func:`running_tail`). Everything else stops exactly, with the reason.
"""

import copy
from dataclasses import dataclass, field
import math
import time

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core.blending import make_tracker, SequenceItem, time_group
from cp_ptp_planner.core.errors import InvalidInputError, PlanningError
from cp_ptp_planner.core.paths import CirclePath
from cp_ptp_planner.core.planner import ik_options as _ik_options
from cp_ptp_planner.core.sequence import (_build_pieces, _circle_arc_for_chord, _limits,
                                          _radii, _TransitionError, ChainedTrajectory,
                                          MAX_HALVINGS, motion_from_plan, sample_parts,
                                          timing_note)

#: Item kinds that can be continued by an advance run and blended into one.
ADVANCE_KINDS = ('ptp', 'ptp_pose', 'lin', 'circ')
#: The requests (by motion type) the advance run blends into the running motion and
#: continues with the next one, when they come from their topics: how a status names
#: them. Every text on what the advance run takes is made from this table.
ADVANCE_REQUESTS = {'ptp': 'PTP without a time_from_start (one or several points)',
                    'ptp_pose': 'PTP to a pose', 'lin': 'LIN', 'circ': 'CIRC',
                    'lin_path': 'LIN path'}
#: How a status names a request the advance run does not take (by motion type; a LIN or
#: a PTP to a pose from a service is named as from its topic).
OTHER_REQUESTS = {'ptp': 'PTP with a time_from_start', 'spline': 'spline',
                  'home': 'go-home PTP', 'lin': 'LIN', 'ptp_pose': 'PTP to a pose'}
#: Joint-space kinds among them.
_JOINT_KINDS = ('ptp', 'ptp_pose')
#: Grid of the timing along the rest of a running PTP: at least one point per this many
#: seconds of its own time (its ramps) and per this joint distance (rad).
_RUNNING_GRID_TIME = 0.01
_RUNNING_GRID_STEP = 0.01
#: The splice point lies at least this far (m) before the sphere along the path.
_SPHERE_GAP = 1e-4
#: The splice point lies this long (s of the running motion's own time) before it enters
#: the sphere, or later when the stream is nearer: room to brake for the transition, and
#: a short remainder to re-plan.
SPLICE_BEFORE_SPHERE = 1.0


def advance_requests_text():
    """Return the requests the advance run takes, as a status text names them."""
    names = list(ADVANCE_REQUESTS.values())
    return f'{", ".join(names[:-1])} and {names[-1]} requests from their topics'


def describe_request(kind):
    """Name a request the advance run does not take, for a status text.

    :param kind: its motion type (``'spline'``, ``'ptp'``, ``'home'``, ...).
    """
    return OTHER_REQUESTS.get(kind, ADVANCE_REQUESTS.get(kind, kind))


class TimeShifted:
    """The part of a trajectory from ``t0`` on, with its time starting at 0.

    :param trajectory: ``duration``, ``sample(t)``, optional ``times``.
    :param t0: where the part starts, seconds.
    """

    def __init__(self, trajectory, t0):
        self.trajectory = trajectory
        self.t0 = float(t0)
        self.duration = max(float(trajectory.duration) - self.t0, 0.0)
        times = getattr(trajectory, 'times', None)
        if times is not None:
            times = np.asarray(times, dtype=float)
            times = times[times > self.t0 + 1e-12] - self.t0
            self.times = np.concatenate([[0.0], times])
        else:
            self.times = None

    def sample(self, t):
        """``(q, qd, qdd)`` at ``t`` (float or ``(N,)``), clamped to ``[0, duration]``.

        The end (to 1e-12 s: the rounding of a chain's offsets) is the trajectory's end
        exactly, its goal at rest.
        """
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        tt = np.where(tt >= self.duration - 1e-12, float(self.trajectory.duration),
                      self.t0 + tt)
        return self.trajectory.sample(float(tt) if np.ndim(t) == 0 else tt)

    def sample_each(self, times):
        """Sample at each of ``times``, bit for bit as :meth:`sample` at each float does.

        The trajectory's own ``sample_each`` at the times :meth:`sample` would ask it for
        (the same clamp and shift, element by element), for the producer's batch
        (:meth:`~cp_ptp_planner.core.executor.MotionExecutor.tick_run`).

        :param times: an increasing list (or 1-D array) of seconds from this part's start.
        :returns: ``(3, N, n)``, or ``None`` when the trajectory has no ``sample_each`` or
            its own returns ``None`` (sample each time then).
        """
        each = getattr(self.trajectory, 'sample_each', None)
        if each is None:
            return None
        tt = np.clip(np.asarray(times, dtype=float), 0.0, self.duration)
        tt = np.where(tt >= self.duration - 1e-12, float(self.trajectory.duration),
                      self.t0 + tt)
        return each(tt)


class SplicedTrajectory:
    """A trajectory followed up to ``tau_splice``, then another one (the re-planned rest).

    :param head: the trajectory played first (``duration``, ``sample``, optional ``times``).
    :param tau_splice: the time of ``head`` where ``tail`` takes over, seconds.
    :param tail: the trajectory from there (its time 0 is ``tau_splice``); it must start
        in the state ``head`` has at ``tau_splice``.
    """

    def __init__(self, head, tau_splice, tail):
        self.head = head
        self.tail = tail
        self.tau_splice = float(tau_splice)
        self.duration = self.tau_splice + float(tail.duration)
        head_times = getattr(head, 'times', None)
        tail_times = getattr(tail, 'times', None)
        if head_times is not None and tail_times is not None:
            head_times = np.asarray(head_times, dtype=float)
            self.times = np.concatenate([head_times[head_times < self.tau_splice],
                                         self.tau_splice + np.asarray(tail_times, float)])
        else:
            self.times = None

    def sample(self, t):
        """``(q, qd, qdd)`` at ``t`` (float or ``(N,)``): ``head`` before the splice."""
        scalar = np.ndim(t) == 0
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        out = sample_parts(tt, (tt >= self.tau_splice).astype(int), (self.head, self.tail),
                           (0.0, self.tau_splice))
        if scalar:
            return out[0][0], out[1][0], out[2][0]
        return out


class RunningJointPiece:
    """The rest of a running joint-space trajectory as a piece of a blend.

    The path parameter is the trajectory's own time from ``tau0``, scaled by the joint
    speed ``c = |qd_traj(tau1)|`` at the end: ``q(sigma) = q_traj(tau0 + sigma / c)``,
    ``dq/dsigma = qd_traj / c`` (a unit vector at the end, as on the straight line of a
    PTP in a sequence, so the transition that follows is shaped the same way),
    ``d2q/dsigma2 = qdd_traj / c^2``. Played at ``d sigma / dt = c``
    (:attr:`start_speed`) it is exactly the running motion; the timing of the blend may
    play it at another speed along the same joint path.

    :param trajectory: the running trajectory (``sample(t)``).
    :param tau0: its time where the piece starts (the splice point).
    :param tau1: its time where the piece ends (the sphere entry), ``> tau0``.
    :param index: the item index (named in the reasons).
    """

    cartesian = False

    def __init__(self, trajectory, tau0, tau1, index=0):
        self.trajectory = trajectory
        self.tau0 = float(tau0)
        self.index = index
        speed = float(np.linalg.norm(trajectory.sample(float(tau1))[1]))
        self.start_speed = speed if speed > 1e-9 else 1.0
        self.span = float(tau1 - tau0) * self.start_speed
        t = np.linspace(self.tau0, float(tau1), 51)
        q = np.atleast_2d(trajectory.sample(t)[0])
        distance = float(np.sum(np.linalg.norm(np.diff(q, axis=0), axis=1)))
        self.grid_size = int(math.ceil(max((tau1 - tau0) / _RUNNING_GRID_TIME,
                                           distance / _RUNNING_GRID_STEP)))

    def joint(self, sig):
        """``(q, dq, ddq)`` at ``sig`` (derivatives per unit of ``sigma``)."""
        c = self.start_speed
        sig = np.clip(np.atleast_1d(np.asarray(sig, dtype=float)), 0.0, self.span)
        q, qd, qdd = (np.atleast_2d(a) for a in self.trajectory.sample(self.tau0 + sig / c))
        return q.copy(), qd / c, qdd / (c * c)


class _Hold:
    """At rest at ``q`` for ``duration`` seconds (knots at both ends)."""

    def __init__(self, q, duration):
        self.q = np.asarray(q, dtype=float)
        self.duration = float(duration)
        self.times = np.array([0.0, self.duration])

    def sample(self, t):
        """``(q, 0, 0)`` at ``t`` (float or ``(N,)``)."""
        if np.ndim(t) == 0:
            return self.q.copy(), np.zeros_like(self.q), np.zeros_like(self.q)
        n = np.asarray(t).size
        q = np.repeat(self.q[None], n, axis=0)
        return q, np.zeros_like(q), np.zeros_like(q)


@dataclass
class RunningTail:
    """The last motion of what is being played, as far as an advance run needs it.

    :param motion: its geometry (from
        :func:`~cp_ptp_planner.core.sequence.motion_from_plan`).
    :param tau_begin: the time of the played trajectory where this motion's own part
        begins (after the transition into it; 0 for a motion played on its own).
    :param request_id: the request it belongs to.
    """

    motion: object
    tau_begin: float = 0.0
    request_id: str = ''

    @property
    def kind(self):
        """Return the item's kind, e.g. ``'lin'`` or ``'circ'``."""
        return self.motion.item.kind

    @property
    def joint(self):
        """Return whether the motion is a PTP (joint-space path)."""
        return self.kind in _JOINT_KINDS


def running_tail(planner, item, plan, q_start, tau_begin=0.0, request_id=''):
    """Return the :class:`RunningTail` of a request: its last item, as the plan plays it.

    :param planner: the planner.
    :param item: a :class:`~cp_ptp_planner.core.blending.SequenceItem`, or a list of them
        (a LIN path, a multi-point PTP).
    :param plan: the item's exact-stop plan from ``q_start``; for several items their
        plan from ``Planner.plan_sequence`` (with its ``motions``).
    :param q_start: ``(n,)`` where that plan starts.
    :param tau_begin: see :class:`RunningTail` (one item; for several it is where the
        plan's last item begins after its last blend, ``info['item_windows']``).
    :param request_id: see :class:`RunningTail`.
    :raises InvalidInputError: several items and a plan that is not their sequence.
    """
    items = [item] if isinstance(item, SequenceItem) else list(item)
    if len(items) == 1:
        return RunningTail(motion_from_plan(planner, 0, items[0], plan, q_start),
                           float(tau_begin), request_id)
    motions = getattr(plan, 'motions', ())
    if len(motions) != len(items) or 'item_windows' not in plan.info:
        raise InvalidInputError(f'{len(items)} items need their plan from plan_sequence '
                                f'(planned with exact stops: {plan.kind})')
    return RunningTail(motions[-1], float(plan.info['item_windows'][-1][0]), request_id)


def path_parameter(path, points):
    """Return the arc length on a LIN or CIRC path of points that lie on it.

    :param path: a :class:`~cp_ptp_planner.core.paths.LinePath` or ``CirclePath``.
    :param points: ``(N, 3)`` positions.
    :returns: ``(N,)`` arc lengths from the path's start, clamped to ``[0, length]``.
    """
    P = np.atleast_2d(np.asarray(points, dtype=float))
    if isinstance(path, CirclePath):
        local = (P - path.center) @ path.frame
        angle = np.mod(np.arctan2(local[:, 1], local[:, 0]), 2.0 * math.pi)
        s = angle * path.radius
    else:
        start, end = path.derivatives(np.array([0.0, path.length]))[0]
        direction = (end - start) / path.length
        s = (P - start) @ direction
    return np.clip(s, 0.0, path.length)


def _cut_parameter(m, radius):
    """Arc length where the motion ``m`` enters the sphere of ``radius`` at its end."""
    if isinstance(m.path, CirclePath):
        return m.path.length - _circle_arc_for_chord(m.path, radius, 0)
    return m.path.length - radius


def _knots(trajectory):
    times = getattr(trajectory, 'times', None)
    if times is None:
        times = np.linspace(0.0, trajectory.duration,
                            max(int(trajectory.duration / 1e-3), 1) + 1)
    return np.asarray(times, dtype=float)


def _tail_knots(planner, trajectory, tail):
    """Knot times of the tail's own part and the path parameter there."""
    times = _knots(trajectory)
    times = times[times >= tail.tau_begin - 1e-12]
    q = np.atleast_2d(trajectory.sample(times)[0])
    with planner._lock:
        P = planner.robot.fk_batch(q)[0]
    return times, path_parameter(tail.motion.path, P)


def _joint_sphere_entry(planner, trajectory, tail, radius):
    """Return the time of a running PTP where its TCP is last at ``radius`` from its goal.

    Scanned backwards from the end over the knots of the tail's own part, then bisected
    to 1e-9 s; the tail's start when the TCP never leaves the sphere.
    """
    times = _knots(trajectory)
    times = times[times >= tail.tau_begin - 1e-12]
    if times.size < 2:
        times = np.array([tail.tau_begin, trajectory.duration], dtype=float)
    corner = tail.motion.end_point

    def dist(t):
        q = np.atleast_2d(trajectory.sample(np.atleast_1d(t))[0])
        with planner._lock:
            P = planner.robot.fk_batch(q)[0]
        return np.linalg.norm(P - corner, axis=1)

    d = dist(times)
    out = np.flatnonzero(d >= radius)
    if not out.size:
        return float(times[0])
    k = int(out[-1])
    if k == times.size - 1:
        return float(times[-1])
    lo, hi = float(times[k]), float(times[k + 1])      # outside at lo, inside at hi
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        if dist(mid)[0] >= radius:
            lo = mid
        else:
            hi = mid
    return hi


def sphere_entry(planner, trajectory, tail, radius):
    """Return the time of ``trajectory`` at which the TCP enters the blend sphere.

    :param planner: the planner (forward kinematics).
    :param trajectory: the trajectory being played.
    :param tail: the :class:`RunningTail` that ends it.
    :param radius: the sphere's radius, m.
    :returns: a LIN or CIRC: the first knot time at which the tail's path parameter
        reaches the sphere (the last knot when it never does); a PTP: the time (to 1e-9 s,
        just inside) after which its TCP stays inside the sphere (the tail's start when it
        never leaves the sphere).
    """
    if tail.joint:
        return _joint_sphere_entry(planner, trajectory, tail, radius)
    times, s = _tail_knots(planner, trajectory, tail)
    cut = _cut_parameter(tail.motion, radius) - _SPHERE_GAP
    inside = np.flatnonzero(s >= cut)
    return float(times[inside[0]] if inside.size else times[-1])


def splice_time(trajectory, tau_earliest, tau_latest):
    """Return the first knot of ``trajectory`` at or after ``tau_earliest``, or ``None``.

    :param trajectory: the trajectory being played.
    :param tau_earliest: the earliest admissible splice time (ahead of the stream).
    :param tau_latest: the sphere entry (:func:`sphere_entry`): the splice lies before it;
        ``None`` when the first knot at or after ``tau_earliest`` does not.
    """
    times = _knots(trajectory)
    k = int(np.searchsorted(times, tau_earliest - 1e-12))
    if k >= times.size or times[k] >= tau_latest:
        return None
    return float(times[k])


def choose_splice(trajectory, tau_earliest, tau_entry):
    """Return the splice time for a blend: :data:`SPLICE_BEFORE_SPHERE` before the sphere.

    :param trajectory: the trajectory being played.
    :param tau_earliest: the earliest admissible time (ahead of the stream, in the running
        motion's own part).
    :param tau_entry: the time it enters the sphere (:func:`sphere_entry`).
    :returns: a knot time in ``[tau_earliest, tau_entry)``, the later of ``tau_earliest``
        and ``tau_entry - SPLICE_BEFORE_SPHERE``; ``None`` when there is none (too late).
    """
    return splice_time(trajectory, max(tau_earliest, tau_entry - SPLICE_BEFORE_SPHERE),
                       tau_entry)


@dataclass
class Continuation:
    """The re-planned remainder of a running motion, blended into a new one.

    :ivar plan: the checked plan of the remainder (kind ``'sequence'``; starts in motion
        at the splice point, ends at rest at the new goal); ``None`` when not blended.
    :ivar tau_splice: the time of the running trajectory where ``plan`` takes over.
    :ivar radius: the radius used, m (0: not blended).
    :ivar requested: the radius asked for, m.
    :ivar reason: why the radius was reduced or the motion not blended ('' otherwise).
    :ivar handover: time of ``plan`` at the middle of the transition (where the new
        request takes over from the running one).
    :ivar tail: the new request's :class:`RunningTail` (``tau_begin`` in the time of the
        spliced trajectory).
    """

    plan: object = None
    tau_splice: float = 0.0
    radius: float = 0.0
    requested: float = 0.0
    reason: str = ''
    handover: float = 0.0
    tail: RunningTail = None
    info: dict = field(default_factory=dict)


def _queued_motions(planner, tail, items, new_plan):
    """Return the geometry of the queued items from the running goal (indices 1, 2, ...)."""
    if len(items) == 1:
        return [motion_from_plan(planner, 1, items[0], new_plan, tail.motion.q_end)]
    motions = getattr(new_plan, 'motions', ())
    if len(motions) != len(items) or 'blends' not in new_plan.info:
        raise InvalidInputError(f'{len(items)} queued items need their plan from '
                                f'plan_sequence (got a {new_plan.kind} plan)')
    out = []
    for k, m in enumerate(motions):
        m = copy.copy(m)
        m.index = k + 1
        out.append(m)
    return out


def _items(items):
    items = [items] if isinstance(items, SequenceItem) else list(items)
    if not items:
        raise InvalidInputError('a continuation needs at least one queued item')
    for it in items:
        if not isinstance(it, SequenceItem) or it.kind not in ADVANCE_KINDS:
            raise InvalidInputError(
                f'each queued item must be a SequenceItem of kind {", ".join(ADVANCE_KINDS)} '
                f'(a PTP, LIN or CIRC), got {getattr(it, "kind", type(it).__name__)!r}')
    return items


def blend_radius_for(planner, tail, item, new_plan):
    """Return ``(requested, radius, reason, new motion)`` for the junction tail -> item.

    The radius is reduced by the rules of a sequence (half of each path; 0 for a reversal
    or a motion that does not move the TCP).

    :param item: the queued :class:`~cp_ptp_planner.core.blending.SequenceItem`, or a
        list of them (the junction is the one into the first; the new motion returned is
        the first's).
    :param new_plan: the queued request planned on its own from the tail's goal (several
        items: by ``Planner.plan_sequence``).
    """
    b = _queued_motions(planner, tail, _items(item), new_plan)
    entry = _radii(planner, [tail.motion, b[0]], planner.settings)[0]
    return entry['requested'], entry['radius'], entry['reason'], b[0]


def _rest_on_grid(head, q_stop, rest, t_from, rate):
    """Return ``head`` followed by ``rest`` from its stop at ``t_from``, on the grid.

    Each motion of ``rest`` that starts at rest (the parts of a sequence with exact
    stops) starts at a multiple of ``1 / rate`` of the whole, after less than one period
    at rest: its own checked samples (every period from its start) are samples of the
    whole, at its sampling rate. Between them a LIN or CIRC is an interpolation of them
    (cubic in position), not its exact timing.

    :param head: the continuation up to the stop (ends at rest at ``q_stop``).
    :param rest: the plan of the rest (a ``ChainedTrajectory`` of parts from rest to
        rest, or one trajectory), played from its time ``t_from`` (a part's start).
    :returns: ``(whole, shifted)``: the ``ChainedTrajectory``, and a function that maps a
        window ``[t0, t1]`` of ``rest`` (in one of its parts) to the whole's time.
    """
    if isinstance(rest, ChainedTrajectory):
        own = [(float(o), p) for o, p in zip(rest.offsets[:-1], rest.parts)
               if o >= t_from - 1e-9]
    else:
        own = []
    if not own or abs(own[0][0] - t_from) > 1e-9:
        own = [(t_from, TimeShifted(rest, t_from))]      # (no parts to start on the grid)
    parts, end = [head], float(head.duration)
    for k, (_, part) in enumerate(own):
        begin = math.ceil(end * rate - 1e-6) / rate
        if begin - end > 1e-9:
            parts.append(_Hold(q_stop if k == 0 else part.sample(0.0)[0], begin - end))
            end = begin
        parts.append(part)
        end += float(part.duration)
    whole = ChainedTrajectory(parts)
    # Where each part of the rest starts in the whole.
    starts = [float(whole.offsets[i]) for i, p in enumerate(whole.parts)
              if i > 0 and not isinstance(p, _Hold)]
    own_times = np.array([o for o, _ in own])

    def shifted(window):
        k = max(int(np.searchsorted(own_times, float(window[0]) + 1e-9, side='right')) - 1, 0)
        return [float(w) - own_times[k] + starts[k] for w in window]

    return whole, shifted


def plan_continuation(planner, trajectory, tail, tau_splice, items, new_plan,
                      ik_options=None):
    """Plan the rest of a running motion from ``tau_splice``, blended into ``items``.

    One continuation through every item: the rest of the running motion, the transition
    into the first queued item, then the queued items with the blends of their own plan
    (``new_plan.info['blends']``; a junction that stops there stops here too), ending at
    rest at the last goal.

    :param planner: the :class:`~cp_ptp_planner.core.planner.Planner`.
    :param trajectory: the trajectory being played (not changed).
    :param tail: its :class:`RunningTail` (a PTP, LIN or CIRC).
    :param tau_splice: a knot of ``trajectory`` in the tail's own part, before its sphere.
    :param items: the queued :class:`~cp_ptp_planner.core.blending.SequenceItem` (PTP
        with a joint or a pose goal, LIN or CIRC), or a list of them (a LIN path, a
        multi-point PTP).
    :param new_plan: the queued request planned on its own from the tail's goal: one
        item's exact-stop plan, or the items' plan from ``Planner.plan_sequence``.
    :param ik_options: IK options (default the planner's).
    :returns: a :class:`Continuation`; ``plan`` is ``None`` (with the reason) when the
        junction is not blended.
    :raises InvalidInputError: an item not a ``SequenceItem`` of :data:`ADVANCE_KINDS`,
        several items without their sequence plan, a splice time outside the tail's own
        part.
    """
    started = time.perf_counter()
    items = _items(items)
    s = planner.settings
    ik_options = _ik_options(s) if ik_options is None else ik_options
    queued = _queued_motions(planner, tail, items, new_plan)
    entry = _radii(planner, [tail.motion, queued[0]], s)[0]
    requested, radius, reason = entry['requested'], entry['radius'], entry['reason']
    result = Continuation(tau_splice=float(tau_splice), requested=requested, reason=reason)
    if radius <= 0.0:
        result.reason = reason or 'exact stop: blend_radius is 0'
        return result
    if tau_splice < tail.tau_begin - 1e-12:
        raise InvalidInputError(f'splice time {tau_splice:.6g} s lies before the running '
                                f"motion's own part (from {tail.tau_begin:.6g} s)")
    # The queued request's own junctions: the run goes on through those it blends.
    own_blends = [dict(b) for b in new_plan.info.get('blends', [])] if len(items) > 1 else []
    inner = [b['radius'] for b in own_blends]
    n_group = next((k for k, r in enumerate(inner) if r <= 0.0), len(inner)) + 1
    q_s, qd_s = (np.asarray(v, dtype=float) for v in trajectory.sample(float(tau_splice))[:2])
    robot = planner.robot
    with planner._lock:
        P = robot.fk_batch(q_s[None])[0][0]
        J = robot.jacobian(q_s)
    a = tail.motion
    if tail.joint:
        s_s, speed = 0.0, 1.0      # the running trajectory itself (RunningJointPiece)
    else:
        s_s = float(path_parameter(a.path, P[None])[0])
        tangent = a.path.derivatives(np.array([s_s]))[1][0]
        speed = float(np.dot(tangent, J[:3] @ qd_s))
    group = [a] + queued[:n_group]
    halvings = [0] * n_group
    inner_reasons = {}
    while True:
        head = None
        if tail.joint:
            tau_cut = sphere_entry(planner, trajectory, tail, radius)
            inside = tau_cut <= float(tau_splice) + 1e-6
            if not inside:
                head = RunningJointPiece(trajectory, tau_splice, tau_cut, a.index)
                speed = head.start_speed
        else:
            inside = s_s >= _cut_parameter(a, radius) - _SPHERE_GAP
        if inside:
            result.reason = (f'not blended: the splice point lies inside the {radius:.4g} m '
                             'sphere')
            return result
        radii = [radius] + inner[:n_group - 1]
        try:
            with planner._lock:
                tracker = make_tracker(robot, ik_options)
                pieces, (transitions, own) = _build_pieces(planner, group, radii, 0, q_s,
                                                           tracker, s_first=s_s, head=head)
                timed = time_group(pieces, robot, q_s, _limits(planner, s), s.sampling_rate,
                                   ik_options, start_speed=max(speed, 0.0))
        except _TransitionError as err:
            j = err.junction
            if halvings[j] >= MAX_HALVINGS:
                if j == 0:
                    result.reason = f'not blended: {err.reason} (tried down to {radius:.4g} m)'
                else:
                    result.reason = (f'not blended: at junction {j + 1} of the continuation '
                                     f'{err.reason} (tried down to {inner[j - 1]:.4g} m)')
                return result
            halvings[j] += 1
            if j == 0:
                result.reason = (f'reduced from {requested:.4g} m to {radius / 2.0:.4g} m: at '
                                 f'{radius:.4g} m {err.reason}')
                radius /= 2.0
            else:
                old = inner[j - 1]
                inner[j - 1] = old / 2.0
                inner_reasons[j - 1] = (f'reduced from {own_blends[j - 1]["requested"]:.4g} m '
                                        f'to {old / 2.0:.4g} m: at {old:.4g} m {err.reason}')
            continue
        except PlanningError as err:
            result.reason = f'not blended: no feasible transition ({err})'
            return result
        break
    traj = timed.trajectory
    times = timed.piece_times
    last = queued[-1]
    if n_group < len(queued):
        # The queued request stops exactly after item n_group - 1: the rest is its own plan
        # from that stop on (planned again from the continuation's end when that differs).
        q_end = traj.sample(traj.duration)[0]
        t_stop = float(new_plan.info['item_windows'][n_group - 1][1])
        q_stop, qd_stop = new_plan.trajectory.sample(t_stop)[:2]
        if np.max(np.abs(q_stop - q_end)) <= 1e-9 and np.max(np.abs(qd_stop)) <= 1e-12:
            rest, first_rest, t_from = new_plan.trajectory, 0, t_stop
            rest_info = new_plan.info
        else:
            try:
                rest_plan = planner.plan_sequence(q_end, items[n_group:])
            except PlanningError as err:
                result.reason = f'not blended: the rest after its first stop fails ({err})'
                return result
            rest, first_rest, t_from = rest_plan.trajectory, n_group, 0.0
            rest_info = rest_plan.info
            last = copy.copy(rest_plan.motions[-1])
            own_blends[n_group:] = [dict(b) for b in rest_info['blends']]
        whole, shifted = _rest_on_grid(traj, q_end, rest, t_from, s.sampling_rate)
        # Windows of the rest in the continuation's time (its junction k is the queued
        # request's junction k - 1).
        rest_items = [shifted(w) for w in rest_info['item_windows'][n_group - first_rest:]]
        rest_windows = [shifted(w) if b['radius'] > 0.0 else [rest_items[k][1]] * 2
                        for k, (w, b) in enumerate(zip(
                            [b['window'] for b in rest_info['blends']][n_group - first_rest:],
                            rest_info['blends'][n_group - first_rest:]))]
    else:
        whole = traj
        rest_items, rest_windows = [], []
    item_windows = []
    for k, idx in enumerate(own):
        if idx is not None:
            item_windows.append([float(times[idx]), float(times[idx + 1])])
        else:
            at = float(times[transitions[k - 1] + 1]) if k > 0 else 0.0
            item_windows.append([at, at])
    item_windows += rest_items
    last_begin = item_windows[-1][0]
    stopping = float(trajectory.duration) + float(new_plan.duration)
    blended = float(tau_splice) + whole.duration
    if blended >= stopping:
        result.reason = (f'not blended: the blended motion ({blended:.3f} s) would not be '
                         f'faster than stopping ({stopping:.3f} s)')
        return result
    q0, qd0 = whole.sample(0.0)[:2]
    gap, dgap = float(np.max(np.abs(q0 - q_s))), float(np.max(np.abs(qd0 - qd_s)))
    if gap > 1e-7 or dgap > 1e-4 * max(1.0, float(np.max(np.abs(qd_s)))):
        result.reason = (f'not blended: the re-planned rest does not continue the running '
                         f'motion (gap {gap:.3g} rad, {dgap:.3g} rad/s)')
        return result
    window = [float(times[transitions[0]]), float(times[transitions[0] + 1])]
    used = [radius] + inner[:n_group - 1] + [b['radius'] for b in own_blends[n_group - 1:]]
    windows = [[float(times[i]), float(times[i + 1])] for i in transitions]
    if n_group < len(queued):
        windows.append([item_windows[n_group][1]] * 2)       # the first stop
        windows += rest_windows
    centers = [a.end_point] + [m.end_point for m in queued[:-1]]
    if len(items) == 1:
        reasons = result.reason
    else:
        # The queued request's own junctions keep its own numbering of items in the text.
        texts = [result.reason] + [inner_reasons.get(k, b['reason'])
                                   for k, b in enumerate(own_blends)]
        reasons = '; '.join(f'junction {k + 1}' + (f' (junction {k} of the request)' if k
                                                   else '') + f': {t}'
                            for k, t in enumerate(texts) if t)
    blends = [{'requested': requested if k == 0 else own_blends[k - 1]['requested'],
               'radius': used[k], 'reason': texts_k, 'center': np.asarray(c).tolist(),
               'window': w}
              for k, (c, w, texts_k) in enumerate(zip(
                  centers, windows, [result.reason] + [inner_reasons.get(k, b['reason'])
                                                       for k, b in enumerate(own_blends)]))]
    info = {'items': len(items) + 1, 'blend_radii': ', '.join(f'{r:.4g}' for r in used),
            'blend_reasons': reasons, 'blend_window': window, 'blends': blends,
            'item_windows': item_windows,
            'splice_time': float(tau_splice), 'splice_speed': speed,
            'blend_radius': float(s.blend_radius)}
    note = timing_note(s, group)
    if note:
        info['blend_timing'] = note
    waypoints = np.array([P, a.end_point] + [m.end_point for m in queued])
    try:
        plan = planner._finish('sequence', whole, waypoints, None, 1.0, info, started, s,
                               goal=last.q_end if last.joint else None)
    except PlanningError as err:
        result.reason = f'not blended: the blended rest fails its check ({err})'
        return result
    if not last.joint:
        end = planner.tcp_pose(plan.goal)
        err = float(np.linalg.norm(pin.log6(end.actInv(last.goal_pose)).vector))
        if err > 1e-6:
            result.reason = (f'not blended: the blended rest ends {err:.3g} away from the '
                             'goal pose (internal error)')
            return result
    result.plan = plan
    result.radius = radius
    result.handover = 0.5 * (window[0] + window[1])
    result.tail = RunningTail(last, float(tau_splice) + last_begin)
    result.info = info
    return result
