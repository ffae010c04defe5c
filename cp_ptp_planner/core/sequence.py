"""Plan a sequence of motions with fly-by blending at the junctions (``Planner.plan_sequence``).

The steps:

1. Every item is planned on its own from where the previous one ends (an exact-stop plan);
   an item that is infeasible on its own raises, naming the item.
2. Each junction gets its radius: the item's ``blend_radius`` (or the settings' one),
   reduced to half of the TCP path length of each adjacent motion (so consecutive spheres
   never overlap); 0 (exact stop) when a motion does not move its TCP or the direction
   reverses at the junction.
3. Maximal runs of motions joined by a radius > 0 are built into pieces and timed as one
   motion (:mod:`cp_ptp_planner.core.blending`). A transition that leaves its sphere or a
   joint limit halves its radius (three times at most, then exact stop); a run that cannot
   be timed within the limits stops at the junctions that cannot be timed on their own
   (each timed as a pair; all of the run's when every pair can), a run that would not be
   faster than stopping falls back to exact stops. Every reduction and fall-back is kept
   with its reason.
4. The runs and the single motions are joined in time into one checked plan.
"""

import bisect
import dataclasses
import math
import time

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core.blending import (CartesianMotionPiece, CartesianTransitionPiece,
                                          JointLinePiece, JointTransitionPiece,
                                          make_tracker, REVERSAL_ANGLE, SequenceItem,
                                          time_group, track_cartesian)
from cp_ptp_planner.core.errors import InvalidInputError, PlanningError
from cp_ptp_planner.core.paths import CirclePath, LinePath

#: A motion whose TCP moves less than this (m) is not blended.
MIN_BLEND_LENGTH = 1e-4
#: Halvings of a radius whose transition leaves the sphere or a joint limit.
MAX_HALVINGS = 3
#: Transitions are checked at this many points (sphere, joint limits).
_CHECK_POINTS = 101
#: The profile whose shape the time-optimal timing of a blended run has along its path
#: (the largest acceleration or deceleration the limits allow, the speed capped by them).
BLENDED_PROFILE = 'trapezoid'


class _TransitionError(Exception):
    def __init__(self, junction, reason):
        super().__init__(reason)
        self.junction = junction
        self.reason = reason


class _Motion:
    """One item planned on its own, with the geometry a blend needs."""

    def __init__(self, index, item, plan, q_start):
        self.index = index
        self.item = item
        self.plan = plan
        self.q_start = np.asarray(q_start, dtype=float)
        self.q_end = np.asarray(plan.goal, dtype=float)
        self.joint = item.kind in ('ptp', 'ptp_pose')
        P = plan.tcp_positions
        self.tcp_length = float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1)))
        self.start_point = P[0].copy()
        self.end_point = P[-1].copy()
        self.moves = plan.duration > 0.0

    @property
    def param_length(self):
        return self.line_length if self.joint else self.path.length


def timing_note(settings, motions):
    """Return what a status says about the timing of a blended run, or ``''``.

    A blended run is timed time-optimally along its path (:data:`BLENDED_PROFILE` shape),
    not with ``ptp.profile`` / ``cartesian.profile``: when the configured profile of a
    kind taking part is another one, the text names it.

    :param settings: the :class:`~cp_ptp_planner.core.settings.PlannerSettings`.
    :param motions: the motions of the run (``joint`` True for a PTP).
    """
    names = []
    if any(m.joint for m in motions) and settings.ptp.profile != BLENDED_PROFILE:
        names.append(f'ptp.profile {settings.ptp.profile}')
    if any(not m.joint for m in motions) and settings.cartesian.profile != BLENDED_PROFILE:
        names.append(f'cartesian.profile {settings.cartesian.profile}')
    if not names:
        return ''
    return (f'the blended motion is timed time-optimally along its path (a {BLENDED_PROFILE} '
            f'shape under the joint and Cartesian limits), not with {" and ".join(names)}; '
            'that profile applies to motions that stop exactly (blend_radius 0)')


def _check_items(items, n):
    items = list(items)
    if not items:
        raise InvalidInputError('a sequence needs at least one item')
    for i, it in enumerate(items):
        if not isinstance(it, SequenceItem):
            raise InvalidInputError(f'sequence item {i} must be a SequenceItem, got '
                                    f'{type(it).__name__}')
    return items


def _plan_item(planner, i, item, q):
    """Plan one item from ``q`` on its own; errors name the item."""
    try:
        if item.kind == 'ptp':
            plan = planner.plan_ptp_joints(q, np.asarray(item.target, dtype=float)[None, :])
        elif item.kind == 'ptp_pose':
            plan = planner.plan_ptp_pose(q, item.target)
        elif item.kind == 'lin':
            plan = planner.plan_lin(q, item.target)
        else:
            try:
                via, goal = item.target
            except (TypeError, ValueError):
                raise InvalidInputError('a circ target is (via (3,), goal pinocchio.SE3)') \
                    from None
            plan = planner.plan_circ(q, via, goal)
    except PlanningError as err:
        raise _renamed(err, f'sequence item {i} ({item.kind}): {err}') from err
    return motion_from_plan(planner, i, item, plan, q)


def motion_from_plan(planner, i, item, plan, q):
    """Return the geometry a blend needs of ``item`` planned on its own from ``q``.

    :param planner: the planner.
    :param i: the item's index (named in the reasons).
    :param item: the :class:`~cp_ptp_planner.core.blending.SequenceItem`.
    :param plan: its exact-stop plan from ``q``.
    :param q: ``(n,)`` its start configuration.
    """
    m = _Motion(i, item, plan, q)
    if m.joint:
        m.qa, m.qb = m.q_start, m.q_end
        m.line_length = float(np.linalg.norm(m.qb - m.qa))
    else:
        start = planner.tcp_pose(q)
        goal = item.target if item.kind == 'lin' else item.target[1]
        if item.kind == 'lin':
            m.path = LinePath(start.translation, goal.translation)
        else:
            m.path = CirclePath(start.translation, np.asarray(item.target[0], float).reshape(3)
                                if not isinstance(item.target[0], pin.SE3)
                                else item.target[0].translation, goal.translation)
        m.R0, m.R1 = start.rotation.copy(), goal.rotation.copy()
        m.goal_pose = goal
        if m.path.length <= MIN_BLEND_LENGTH:
            m.moves = False     # a pure rotation: no TCP path to blend
    return m


def _renamed(err, message):
    try:
        new = type(err)(message)
    except TypeError:
        new = PlanningError(message)
    if hasattr(err, 'minimum_duration'):
        new.minimum_duration = err.minimum_duration
    return new


def _direction(planner, m, at_end):
    """Return the unit TCP direction of motion ``m`` at its end (``at_end``) or start."""
    if not m.joint:
        s = m.path.length if at_end else 0.0
        return m.path.derivatives(np.array([s]))[1][0]
    q = m.qb if at_end else m.qa
    with planner._lock:
        J = planner.robot.jacobian(q)
    d = J[:3] @ ((m.qb - m.qa) / m.line_length)
    norm = np.linalg.norm(d)
    return d / norm if norm > 0.0 else d


def _radii(planner, motions, s):
    """Return the requested and used radius per junction, with every reduction's reason."""
    blends = []
    for j in range(len(motions) - 1):
        a, b = motions[j], motions[j + 1]
        requested = a.item.blend_radius
        requested = float(s.blend_radius if requested is None else requested)
        entry = {'requested': requested, 'radius': 0.0, 'reason': '',
                 'center': a.end_point.tolist(), 'window': [0.0, 0.0]}
        blends.append(entry)
        if requested <= 0.0:
            continue
        for m in (a, b):
            if not m.moves or m.tcp_length <= MIN_BLEND_LENGTH:
                entry['reason'] = (f'exact stop: item {m.index} ({m.item.kind}) does not move '
                                   'the TCP, so there is no path to blend')
                break
        if entry['reason']:
            continue
        r = min(requested, 0.5 * a.tcp_length, 0.5 * b.tcp_length)
        if r < requested * (1.0 - 1e-6):     # not for the rounding of a path length
            short = a if 0.5 * a.tcp_length <= 0.5 * b.tcp_length else b
            entry['reason'] = (f'reduced from {requested:.4g} m to {r:.4g} m: at most half of '
                               f'the {short.tcp_length:.4g} m path of item {short.index}')
        t_in, t_out = _direction(planner, a, True), _direction(planner, b, False)
        turn = math.acos(float(np.clip(np.dot(t_in, t_out), -1.0, 1.0)))
        if a.joint and b.joint:
            e_in = (a.qb - a.qa) / a.line_length
            e_out = (b.qb - b.qa) / b.line_length
            turn = max(turn, math.acos(float(np.clip(np.dot(e_in, e_out), -1.0, 1.0))))
        if turn > REVERSAL_ANGLE:
            entry['reason'] = (f'exact stop: item {b.index} turns back along item {a.index} '
                               f'({math.degrees(turn):.1f} deg), a reversal cannot be blended')
            continue
        entry['radius'] = r
    return blends


def _circle_arc_for_chord(path, r, junction):
    if r >= 2.0 * path.radius * (1.0 - 1e-9):
        raise _TransitionError(junction, f'the sphere is wider than the {path.radius:.4g} m '
                                         'circle')
    return 2.0 * path.radius * math.asin(r / (2.0 * path.radius))


def _joint_cut(planner, m, r, at_end, junction):
    """Line parameter where the TCP of a PTP is at distance ``r`` from its end or start."""
    corner = m.end_point if at_end else m.start_point
    L = m.line_length
    e = (m.qb - m.qa) / L
    sig = np.linspace(L, 0.0, 201) if at_end else np.linspace(0.0, L, 201)
    P = planner.robot.fk_batch(m.qa + sig[:, None] * e)[0]
    dist = np.linalg.norm(P - corner, axis=1)
    out = np.flatnonzero(dist >= r)
    if not out.size:
        raise _TransitionError(junction, f'the TCP of item {m.index} stays inside the sphere')
    k = int(out[0])
    lo, hi = sig[k - 1], sig[k]         # inside at lo, outside at hi
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        d = np.linalg.norm(planner.robot.fk_batch((m.qa + mid * e)[None])[0][0] - corner)
        if d >= r:
            hi = mid
        else:
            lo = mid
    return float(hi)


def _cuts(planner, group, radii, first, s_first=0.0, head=None):
    """Start and end parameter of each motion of a group (cut at the spheres).

    ``s_first``: where the first motion is entered (a motion continued from a point on
    its path; 0: its start). ``head``: a piece that replaces the first motion up to its
    cut (its end parameter is then not computed here).
    """
    s_in = [float(s_first)] + [0.0] * (len(group) - 1)
    s_out = [m.param_length for m in group]
    if head is not None:
        s_out[0] = math.inf
    for k, r in enumerate(radii):
        a, b = group[k], group[k + 1]
        j = first + k
        if k == 0 and head is not None:
            pass
        elif a.joint:
            s_out[k] = _joint_cut(planner, a, r, True, j)
        elif isinstance(a.path, CirclePath):
            s_out[k] = a.path.length - _circle_arc_for_chord(a.path, r, j)
        else:
            s_out[k] = a.path.length - r
        if b.joint:
            s_in[k + 1] = _joint_cut(planner, b, r, False, j)
        elif isinstance(b.path, CirclePath):
            s_in[k + 1] = _circle_arc_for_chord(b.path, r, j)
        else:
            s_in[k + 1] = r
    for k, m in enumerate(group):
        if s_in[k] > s_out[k] + 1e-12:
            raise _TransitionError(first + max(k - 1, 0),
                                   f'the spheres at both ends of item {m.index} overlap')
        if (0 < k < len(group) - 1 and not m.joint and group[k - 1].joint
                and not group[k + 1].joint and s_in[k] > s_out[k] - 1e-9):
            # A CP motion entered from joint space needs a part of its own for the
            # Cartesian transition that follows to start from.
            raise _TransitionError(first + k - 1, f'the spheres at both ends of item '
                                                  f'{m.index} leave no path between them')
    return s_in, s_out


def _cartesian_piece(m, s0, s1):
    return CartesianMotionPiece(m.path, m.R0, m.R1, s0, s1, m.index)


def _build_pieces(planner, group, radii, first, q_start, tracker, s_first=0.0, head=None):
    """Motion pieces between their cuts and the transitions (the first from ``s_first``).

    ``head``: a joint-space piece (``cartesian`` False, ``joint(sigma)``) played instead
    of the first motion up to where it enters the first sphere (the rest of a running
    joint-space motion, see :mod:`cp_ptp_planner.core.advance`).

    :returns: ``(pieces, (transition indices, own piece index of each motion or None))``.
    """
    robot = planner.robot
    s_in, s_out = _cuts(planner, group, radii, first, s_first, head)
    pieces, transitions, own = [], [], []
    q_here = np.asarray(q_start, dtype=float)   # configuration where the last piece ends
    dq_here = None
    # The configuration at the end of pieces[:n_known] (where a run of Cartesian pieces
    # starts, tracked through when a joint-space transition follows it).
    q_known, n_known = q_here, 0
    for k, m in enumerate(group):
        if k == 0 and head is not None:
            motion = head
        elif m.joint:
            qa = q_here if k == 0 else m.qa
            motion = JointLinePiece(qa, m.qb, s_in[k], s_out[k], m.index)
            start_q, start_dq = motion.joint(np.array([0.0]))[:2]
        else:
            motion = _cartesian_piece(m, s_in[k], s_out[k])
            if k > 0 and group[k - 1].joint:
                # Joint position and rate where this CP motion enters the sphere, tracked
                # from its start configuration.
                lead_in = _cartesian_piece(m, 0.0, s_in[k])
                sig = np.linspace(0.0, s_in[k], 21)
                Q, dQ = track_cartesian(tracker, lead_in, sig, m.q_start)[:2]
                start_q, start_dq = Q[-1:], dQ[-1:]
            else:
                start_q = start_dq = None
        if k > 0:
            a, r = group[k - 1], radii[k - 1]
            j = first + k - 1
            corner = a.end_point
            prev = pieces[-1]
            if prev.cartesian and motion.cartesian:
                Pa, Ra, ta, wa = prev.state(np.array([prev.span]))[:4]
                Pb, Rb, tb, wb = motion.state(np.array([0.0]))[:4]
                D = max(float(np.linalg.norm(Pb[0] - Pa[0])), r)
                trans = CartesianTransitionPiece((Pa[0], Ra[0], ta[0], wa[0]),
                                                 (Pb[0], Rb[0], tb[0], wb[0]), D, j)
                if np.max(np.linalg.norm(trans.ctrl - corner, axis=1)) > r * (1.0 + 1e-9):
                    raise _TransitionError(j, 'the transition would leave the sphere')
            else:
                if prev.cartesian:
                    qa_, dqa_ = q_here, dq_here
                else:
                    qa_, dqa_ = prev.joint(np.array([prev.span]))[:2]
                    qa_, dqa_ = qa_[0], dqa_[0]
                trans = JointTransitionPiece(qa_, dqa_, start_q[0], start_dq[0], j)
                qs = trans.joint(np.linspace(0.0, trans.span, _CHECK_POINTS))[0]
                if np.any(qs < robot.lower) or np.any(qs > robot.upper):
                    raise _TransitionError(j, 'the joint-space transition would cross a joint '
                                              'limit')
                if prev.cartesian or motion.cartesian:
                    P = robot.fk_batch(qs)[0]
                    if np.max(np.linalg.norm(P - corner, axis=1)) > r * (1.0 + 1e-9):
                        raise _TransitionError(j, 'the joint-space transition would leave '
                                                  'the sphere')
            transitions.append(len(pieces))
            pieces.append(trans)
            if not trans.cartesian:
                q_known, n_known = start_q[0] if motion.cartesian else None, len(pieces)
        own.append(len(pieces) if motion.span > 1e-9 else None)
        if motion.span > 1e-9:
            pieces.append(motion)
        if motion.cartesian:
            # Where this piece ends (needed by a following joint-space transition).
            if k < len(group) - 1 and group[k + 1].joint:
                # Tracked on from the last known configuration through every Cartesian
                # piece since (as the timing's path is): seeded anywhere else, the IK of
                # a redundant arm may land elsewhere in its null space (a jump in q).
                chain = pieces[n_known:] if n_known < len(pieces) else [motion]
                q_here, dq_here = _track_through(tracker, chain, q_known)
                q_known, n_known = q_here, len(pieces)
        else:
            q_here = motion.joint(np.array([motion.span]))[0][0]
            q_known, n_known = q_here, len(pieces)
    return pieces, (transitions, own)


def _track_through(tracker, chain, q):
    """Track Cartesian pieces one after the other from ``q``; the end ``(q, dq/dsigma)``."""
    dq = None
    for p in chain:
        sig = np.linspace(0.0, p.span, max(int(p.span / 0.002), 20) + 1)
        Q, dQ = track_cartesian(tracker, p, sig, q)[:2]
        q, dq = Q[-1], dQ[-1]
    return q, dq


def _limits(planner, s):
    c = s.cartesian
    return {'v': planner.robot.max_velocity, 'a': planner.robot.max_acceleration,
            'v_scale': s.ptp.velocity_scaling, 'a_scale': s.ptp.acceleration_scaling,
            'v_cart': c.max_velocity, 'a_cart': c.max_acceleration,
            'w_cart': c.max_angular_velocity, 'alpha_cart': c.max_angular_acceleration}


class ChainedTrajectory:
    """Joint trajectories one after the other (each from rest to rest).

    :param parts: trajectories with ``duration`` and ``sample(t)``.
    """

    def __init__(self, parts):
        self.parts = list(parts)
        durations = np.array([float(p.duration) for p in self.parts])
        self.offsets = np.concatenate([[0.0], np.cumsum(durations)])
        self.duration = float(self.offsets[-1])
        self._offsets = self.offsets.tolist()
        # The times the parts are given at (500 Hz for a part that has none), so that a
        # check of the whole samples each part where it is cheapest.
        times = []
        for offset, part in zip(self.offsets, self.parts):
            own = getattr(part, 'times', None)
            if own is None:
                own = np.linspace(0.0, part.duration, max(int(part.duration / 2e-3), 1) + 1)
            own = np.asarray(own, dtype=float)
            times.append(offset + (own[1:] if times else own))
        self.times = np.concatenate(times)

    def sample(self, t):
        """``(q, qd, qdd)`` at ``t`` (float or ``(N,)``), clamped to ``[0, duration]``."""
        if np.ndim(t) == 0:
            return self._sample_one(float(t))
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        k = np.clip(np.searchsorted(self.offsets, tt, side='right') - 1, 0,
                    len(self.parts) - 1)
        return sample_parts(tt, k, self.parts, self.offsets)

    def _sample_one(self, t):
        """:meth:`sample` at one time (a stream's tick): the part's own one-time sample.

        The part and its local time are found as for an array (the last part starting at
        or before ``t``); the part is then asked for the float, not for an array of one
        (its own fast path, if it has one: the array machinery cost ten times the sample).
        """
        offsets = self._offsets
        tt = min(max(t, 0.0), self.duration)
        i = min(max(bisect.bisect_right(offsets, tt) - 1, 0), len(self.parts) - 1)
        q, qd, qdd = self.parts[i].sample(tt - offsets[i])
        return (np.array(q, dtype=float), np.array(qd, dtype=float),
                np.array(qdd, dtype=float))

    def sample_each(self, times):
        """Sample at each of ``times``, bit for bit as :meth:`sample` at each float does.

        When they all fall in one part: that part's own ``sample_each`` at the local times
        of the one-time path (the producer's batch,
        :meth:`~cp_ptp_planner.core.executor.MotionExecutor.tick_run`).

        :param times: an increasing list of seconds from the start.
        :returns: ``(3, N, n)``, or ``None`` when they span parts or the part has no
            ``sample_each`` (sample each time then).
        """
        offsets, last = self._offsets, len(self.parts) - 1
        tt = [min(max(float(t), 0.0), self.duration) for t in times]
        i = min(max(bisect.bisect_right(offsets, tt[0]) - 1, 0), last)
        if min(max(bisect.bisect_right(offsets, tt[-1]) - 1, 0), last) != i:
            return None
        each = getattr(self.parts[i], 'sample_each', None)
        if each is None:
            return None
        return each([t - offsets[i] for t in tt])


def sample_parts(tt, which, parts, offsets):
    """Sample a trajectory made of parts: row ``j`` from ``parts[which[j]]``.

    :param tt: ``(N,)`` times of the whole trajectory.
    :param which: ``(N,)`` index of the part each time falls in.
    :param parts: trajectories with ``sample(t)``; part ``i`` starts at ``offsets[i]``.
    :param offsets: the whole trajectory's time at each part's time 0.
    :returns: ``(q, qd, qdd)``, each ``(N, n)``.
    """
    out = None
    for i, part in enumerate(parts):
        rows = np.flatnonzero(which == i)
        if not rows.size:
            continue
        q, qd, qdd = (np.atleast_2d(a) for a in part.sample(tt[rows] - offsets[i]))
        if out is None:
            out = [np.empty((tt.size, q.shape[1])) for _ in range(3)]
        out[0][rows], out[1][rows], out[2][rows] = q, qd, qdd
    return tuple(out)


def _failing_junctions(planner, motions, blends, i, j, ik_options, s):
    """Time each junction ``i .. j - 1`` of a run that failed as a pair of its own.

    :returns: ``{junction: reason}`` of the pairs that cannot be timed (empty: each pair
        can, so the failure lies in the run as a whole).
    """
    failing = {}
    for k in range(i, j):
        a, b = motions[k], motions[k + 1]
        try:
            with planner._lock:
                tracker = make_tracker(planner.robot, ik_options)
                pieces, _ = _build_pieces(planner, [a, b], [blends[k]['radius']], k,
                                          a.q_start, tracker)
                time_group(pieces, planner.robot, a.q_start, _limits(planner, s),
                           s.sampling_rate, ik_options)
        except _TransitionError as err:
            failing[k] = err.reason
        except PlanningError as err:
            failing[k] = str(err)
    return failing


def plan_sequence(planner, q0, items, ik_options):
    """Plan ``items`` from ``q0`` as one motion, blended at the junctions.

    See :meth:`cp_ptp_planner.core.planner.Planner.plan_sequence`.

    :param planner: the :class:`~cp_ptp_planner.core.planner.Planner`.
    :param q0: ``(n,)`` start configuration.
    :param items: list of :class:`~cp_ptp_planner.core.blending.SequenceItem`.
    :param ik_options: the :class:`~cp_ptp_planner.core.kinematics.IKOptions` to use.
    :returns: a checked plan of kind ``'sequence'``.
    """
    started = time.perf_counter()
    s = planner.settings
    q0 = planner._start(q0)
    items = _check_items(items, len(planner.joint_names))
    motions = []
    q = q0
    for i, item in enumerate(items):
        m = _plan_item(planner, i, item, q)
        motions.append(m)
        q = m.q_end
    blends = _radii(planner, motions, s)
    stop_duration = float(sum(m.plan.duration for m in motions))
    halvings = [0] * len(blends)
    parts, q_cur, i = [], q0, 0
    n_items = len(motions)
    while i < n_items:
        j = i
        while j < n_items - 1 and blends[j]['radius'] > 0.0:
            j += 1
        if j == i:
            m = motions[i]
            if np.max(np.abs(m.q_start - q_cur)) > 1e-9:
                m = motions[i] = _plan_item(planner, i, m.item, q_cur)
            parts.append((m.plan.trajectory, None, i))
            q_cur = m.q_end
            i += 1
            continue
        group = motions[i:j + 1]
        radii = [blends[k]['radius'] for k in range(i, j)]
        try:
            with planner._lock:
                tracker = make_tracker(planner.robot, ik_options)
                pieces, transitions = _build_pieces(planner, group, radii, i, q_cur, tracker)
                timed = time_group(pieces, planner.robot, q_cur, _limits(planner, s),
                                   s.sampling_rate, ik_options)
        except _TransitionError as err:
            e = blends[err.junction]
            if halvings[err.junction] < MAX_HALVINGS:
                halvings[err.junction] += 1
                old = e['radius']
                e['radius'] = old / 2.0
                e['reason'] = (f'reduced from {e["requested"]:.4g} m to {e["radius"]:.4g} m: '
                               f'at {old:.4g} m {err.reason}')
            else:
                tried = e['radius']
                e['radius'] = 0.0
                e['reason'] = f'exact stop: {err.reason} (tried down to {tried:.4g} m)'
            continue
        except PlanningError as err:
            # Find the junctions that fail on their own: only they stop.
            failing = _failing_junctions(planner, motions, blends, i, j, ik_options, s) \
                if j - i > 1 else {i: str(err)}
            if not failing:
                failing = {k: str(err) for k in range(i, j)}
            for k, why in failing.items():
                blends[k]['radius'] = 0.0
                blends[k]['reason'] = f'exact stop: no feasible transition ({why})'
            continue
        stopping = sum(m.plan.duration for m in group)
        if timed.trajectory.duration >= stopping:
            for k in range(i, j):
                blends[k]['radius'] = 0.0
                blends[k]['reason'] = (
                    f'exact stop: the blended motion ({timed.trajectory.duration:.3f} s) would '
                    f'not be faster than stopping ({stopping:.3f} s)')
            continue
        parts.append((timed.trajectory, (timed, transitions), i))
        q_cur = timed.trajectory.sample(timed.trajectory.duration)[0]
        i = j + 1
    # Join in time; the windows of the transitions in sequence time.
    offset = 0.0
    item_windows = [[0.0, 0.0] for _ in motions]
    for traj, extra, first in parts:
        if extra is not None:
            timed, (transitions, own) = extra
            times = timed.piece_times
            for k, idx in enumerate(transitions):
                blends[first + k]['window'] = [offset + float(times[idx]),
                                               offset + float(times[idx + 1])]
            for k, idx in enumerate(own):
                if idx is not None:
                    item_windows[first + k] = [offset + float(times[idx]),
                                               offset + float(times[idx + 1])]
        else:
            item_windows[first] = [offset, offset + float(traj.duration)]
        offset += float(traj.duration)
    trajectory = ChainedTrajectory([p[0] for p in parts if p[0].duration > 0.0]) \
        if any(p[0].duration > 0.0 for p in parts) else motions[-1].plan.trajectory
    last = motions[-1]
    waypoints = [motions[0].start_point] + [m.end_point for m in motions]
    info = {'items': n_items, 'blends': blends, 'item_windows': item_windows,
            'blend_radii': ', '.join(f'{b["radius"]:.4g}' for b in blends),
            'blend_reasons': '; '.join(f'junction {k + 1}: {b["reason"]}'
                                       for k, b in enumerate(blends) if b['reason']),
            'exact_stop_duration': stop_duration,
            'blend_radius': float(s.blend_radius)}
    blended = [m for k, m in enumerate(motions)
               if (k < len(blends) and blends[k]['radius'] > 0.0)
               or (k > 0 and blends[k - 1]['radius'] > 0.0)]
    note = timing_note(s, blended) if blended else ''
    if note:
        info['blend_timing'] = note
    goal = last.q_end if last.joint else None
    plan = planner._finish('sequence', trajectory, np.array(waypoints), None, 1.0, info,
                           started, s, goal=goal)
    plan = dataclasses.replace(plan, motions=tuple(motions))
    if not last.joint:
        end = pin.SE3(plan.tcp_rotations[-1], plan.tcp_positions[-1])
        err = pin.log6(end.actInv(last.goal_pose)).vector
        if np.linalg.norm(err) > 1e-6:
            raise PlanningError(f'sequence: the motion ends {np.linalg.norm(err):.3g} away '
                                'from the goal pose of the last item (internal error)')
    return plan


def plan_ptp_points(planner, q0, points, times=None):
    """PTP through joint points, blended at the intermediate ones when ``blend_radius > 0``.

    With ``blend_radius`` 0, a single point, or any point with an arrival time, this is
    ``planner.plan_ptp_joints`` (an exact stop at every point; with times, the status value
    ``blend_reasons`` says why it was not blended).

    :param planner: the :class:`~cp_ptp_planner.core.planner.Planner`.
    :param q0: ``(n,)`` start configuration.
    :param points: ``(M, n)`` joint positions.
    :param times: ``None`` or ``M`` arrival times (0: as fast as possible).
    :returns: a checked plan (kind ``'ptp'`` or ``'sequence'``).
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    timed = times is not None and any(t for t in times)
    if planner.settings.blend_radius <= 0.0 or points.shape[0] < 2 or timed:
        plan = planner.plan_ptp_joints(q0, points, times)
        if timed and planner.settings.blend_radius > 0.0 and points.shape[0] > 1:
            plan.info['blend_reasons'] = ('not blended: points with a time_from_start are '
                                          'exact stops at their arrival times')
        return plan
    return planner.plan_sequence(q0, [SequenceItem('ptp', p) for p in points])


def plan_lin_path(planner, q0, poses):
    """LIN through each pose in turn, blended at the corners by ``blend_radius``.

    A first pose equal to the start pose (position and orientation) is dropped.

    :param planner: the :class:`~cp_ptp_planner.core.planner.Planner`.
    :param q0: ``(n,)`` start configuration.
    :param poses: list of ``pinocchio.SE3``.
    :returns: a checked plan of kind ``'sequence'``.
    :raises InvalidInputError: no pose to move to.
    """
    return planner.plan_sequence(q0, lin_path_items(planner, q0, poses))


def lin_path_items(planner, q0, poses):
    """Return the LIN items of a LIN path from ``q0`` (see :func:`plan_lin_path`).

    :param planner: the :class:`~cp_ptp_planner.core.planner.Planner`.
    :param q0: ``(n,)`` start configuration.
    :param poses: list of ``pinocchio.SE3``; a first pose equal to the start pose is
        dropped.
    :returns: a list of :class:`~cp_ptp_planner.core.blending.SequenceItem`.
    :raises InvalidInputError: no pose to move to.
    """
    poses = list(poses)
    if poses:
        start = planner.tcp_pose(q0)
        first = poses[0]
        if (np.linalg.norm(first.translation - start.translation) <= 1e-9
                and np.linalg.norm(pin.log3(start.rotation.T @ first.rotation)) <= 1e-9):
            poses = poses[1:]
    if not poses:
        raise InvalidInputError('lin_path has no pose to move to; send at least one pose '
                                'other than the current one')
    return [SequenceItem('lin', p) for p in poses]
