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

The running motion must be a LIN or a CIRC, or the end of a blend whose last motion is one
(a motion continued this way can be continued again); the queued motion a LIN or a CIRC.
Everything else stops exactly, with the reason.
"""

from dataclasses import dataclass, field
import math
import time

import numpy as np

from cp_ptp_planner.core.blending import make_tracker, SequenceItem, time_group
from cp_ptp_planner.core.errors import InvalidInputError, PlanningError
from cp_ptp_planner.core.paths import CirclePath
from cp_ptp_planner.core.planner import ik_options as _ik_options
from cp_ptp_planner.core.sequence import (_build_pieces, _circle_arc_for_chord, _limits,
                                          _radii, _TransitionError, MAX_HALVINGS,
                                          motion_from_plan, sample_parts)

#: Item kinds that can be continued by an advance run and blended into one.
ADVANCE_KINDS = ('lin', 'circ')
#: The splice point lies at least this far (m) before the sphere along the path.
_SPHERE_GAP = 1e-4
#: The splice point lies this long (s of the running motion's own time) before it enters
#: the sphere, or later when the stream is nearer: room to brake for the transition, and
#: a short remainder to re-plan.
SPLICE_BEFORE_SPHERE = 1.0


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


def running_tail(planner, item, plan, q_start, tau_begin=0.0, request_id=''):
    """Return the :class:`RunningTail` of ``item``, planned on its own as ``plan``.

    :param planner: the planner.
    :param item: a :class:`~cp_ptp_planner.core.blending.SequenceItem`.
    :param plan: the item's exact-stop plan from ``q_start``.
    :param q_start: ``(n,)`` where that plan starts.
    :param tau_begin: see :class:`RunningTail`.
    :param request_id: see :class:`RunningTail`.
    """
    return RunningTail(motion_from_plan(planner, 0, item, plan, q_start), float(tau_begin),
                       request_id)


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


def sphere_entry(planner, trajectory, tail, radius):
    """Return the time of ``trajectory`` at which the TCP enters the blend sphere.

    :param planner: the planner (forward kinematics).
    :param trajectory: the trajectory being played.
    :param tail: the :class:`RunningTail` that ends it.
    :param radius: the sphere's radius, m.
    :returns: the first knot time at which the tail's path parameter reaches the sphere
        (the last knot when it never does).
    """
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


def blend_radius_for(planner, tail, item, new_plan):
    """Return ``(requested, radius, reason, new motion)`` for the junction tail -> item.

    The radius is reduced by the rules of a sequence (half of each path; 0 for a reversal
    or a motion that does not move the TCP).
    """
    b = motion_from_plan(planner, 1, item, new_plan, tail.motion.q_end)
    entry = _radii(planner, [tail.motion, b], planner.settings)[0]
    return entry['requested'], entry['radius'], entry['reason'], b


def plan_continuation(planner, trajectory, tail, tau_splice, item, new_plan, ik_options=None):
    """Plan the rest of a running motion from ``tau_splice``, blended into ``item``.

    :param planner: the :class:`~cp_ptp_planner.core.planner.Planner`.
    :param trajectory: the trajectory being played (not changed).
    :param tail: its :class:`RunningTail` (a LIN or a CIRC).
    :param tau_splice: a knot of ``trajectory`` in the tail's own part, before its sphere.
    :param item: the new :class:`~cp_ptp_planner.core.blending.SequenceItem` (LIN or CIRC).
    :param new_plan: ``item`` planned on its own from the tail's goal (its exact-stop plan).
    :param ik_options: IK options (default the planner's).
    :returns: a :class:`Continuation`; ``plan`` is ``None`` (with the reason) when the
        junction is not blended.
    :raises InvalidInputError: a kind that cannot be continued, a splice time outside the
        tail's own part.
    """
    started = time.perf_counter()
    for what, kind in (('running', tail.kind), ('queued', item.kind)):
        if kind not in ADVANCE_KINDS:
            raise InvalidInputError(f'the {what} motion is a {kind}; only LIN and CIRC motions '
                                    'are blended by the advance run')
    if not isinstance(item, SequenceItem):
        raise InvalidInputError('item must be a SequenceItem')
    s = planner.settings
    ik_options = _ik_options(s) if ik_options is None else ik_options
    requested, radius, reason, b = blend_radius_for(planner, tail, item, new_plan)
    result = Continuation(tau_splice=float(tau_splice), requested=requested, reason=reason)
    if radius <= 0.0:
        result.reason = reason or 'exact stop: blend_radius is 0'
        return result
    if tau_splice < tail.tau_begin - 1e-12:
        raise InvalidInputError(f'splice time {tau_splice:.6g} s lies before the running '
                                f"motion's own part (from {tail.tau_begin:.6g} s)")
    q_s, qd_s = (np.asarray(v, dtype=float) for v in trajectory.sample(float(tau_splice))[:2])
    robot = planner.robot
    with planner._lock:
        P = robot.fk_batch(q_s[None])[0][0]
        J = robot.jacobian(q_s)
    a = tail.motion
    s_s = float(path_parameter(a.path, P[None])[0])
    tangent = a.path.derivatives(np.array([s_s]))[1][0]
    speed = float(np.dot(tangent, J[:3] @ qd_s))
    halvings = 0
    while True:
        if s_s >= _cut_parameter(a, radius) - _SPHERE_GAP:
            result.reason = (f'not blended: the splice point lies inside the {radius:.4g} m '
                             'sphere')
            return result
        try:
            with planner._lock:
                tracker = make_tracker(robot, ik_options)
                pieces, (transitions, own) = _build_pieces(planner, [a, b], [radius], 0, q_s,
                                                           tracker, s_first=s_s)
                timed = time_group(pieces, robot, q_s, _limits(planner, s), s.sampling_rate,
                                   ik_options, start_speed=max(speed, 0.0))
        except _TransitionError as err:
            if halvings >= MAX_HALVINGS:
                result.reason = f'not blended: {err.reason} (tried down to {radius:.4g} m)'
                return result
            halvings += 1
            result.reason = (f'reduced from {requested:.4g} m to {radius / 2.0:.4g} m: at '
                             f'{radius:.4g} m {err.reason}')
            radius /= 2.0
            continue
        except PlanningError as err:
            result.reason = f'not blended: no feasible transition ({err})'
            return result
        break
    traj = timed.trajectory
    q0, qd0 = traj.sample(0.0)[:2]
    gap, dgap = float(np.max(np.abs(q0 - q_s))), float(np.max(np.abs(qd0 - qd_s)))
    if gap > 1e-7 or dgap > 1e-4 * max(1.0, float(np.max(np.abs(qd_s)))):
        result.reason = (f'not blended: the re-planned rest does not continue the running '
                         f'motion (gap {gap:.3g} rad, {dgap:.3g} rad/s)')
        return result
    times = timed.piece_times
    window = [float(times[transitions[0]]), float(times[transitions[0] + 1])]
    info = {'items': 2, 'blend_radii': f'{radius:.4g}', 'blend_reasons': result.reason,
            'blend_window': window, 'splice_time': float(tau_splice),
            'splice_speed': speed, 'blend_radius': float(s.blend_radius)}
    try:
        plan = planner._finish('sequence', traj, np.array([P, a.end_point, b.end_point]),
                               None, 1.0, info, started, s, goal=None)
    except PlanningError as err:
        result.reason = f'not blended: the blended rest fails its check ({err})'
        return result
    result.plan = plan
    result.radius = radius
    result.handover = 0.5 * (window[0] + window[1])
    own_start = float(times[own[1]]) if own[1] is not None else window[1]
    result.tail = RunningTail(b, float(tau_splice) + own_start)
    result.info = info
    return result
