"""Multi-axis PTP with the jerk-limited double-S profile (``plan_ptp(..., profile='jerk')``).

Every axis ``i`` moves ``s_i = goal_i - start_i`` on a double-S of
:mod:`cp_ptp_planner.core.double_s` within its own ``max_velocity[i]``,
``max_acceleration[i]`` and ``max_jerk[i]`` (the accelerations and jerks times the
acceleration scaling, the velocities times the velocity scaling). The sync modes are those
of the other profiles:

- ``'async'``: every axis on its own time-optimal double-S;
- ``'sync'``: every axis stretched to the slowest axis's duration (ramps at the full jerk,
  lower cruise velocity);
- ``'full'``: one shared profile ``lambda(t)`` from 0 to 1, ``q = start + lambda (goal -
  start)``, a straight line in joint space. Axis ``i`` then has velocity ``|s_i| lambda'``,
  acceleration ``|s_i| lambda''`` and jerk ``|s_i| lambda'''``, so it keeps its limits iff
  ``lambda`` keeps ``v_max_i / |s_i|``, ``a_max_i / |s_i|`` and ``j_max_i / |s_i|``: the
  time-optimal ``lambda`` is the double-S under the smallest of each over the moving axes,
  and no straight line is faster.

A requested ``duration`` or ``min_duration`` stretches the motion as for the other
profiles; the jerk profile is symmetric, so a ``max_deceleration`` different from the
acceleration limit is refused.
"""

import numpy as np

from cp_ptp_planner.core.double_s import (double_s_pieces, JERK_PROFILE, JerkProfile,
                                          sample_double_s, sample_pieces, stretched_timing,
                                          time_optimal_timing)
from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.profiles import planned_distance

# From this many sorted samples on, sample() takes the per-piece fast path.
_SORTED_MIN = 16


class JerkPTPTrajectory:
    """A planned multi-axis PTP motion on double-S profiles; the joint-trajectory protocol.

    Attributes as :class:`cp_ptp_planner.core.ptp.PTPTrajectory` (``start``, ``goal``,
    ``distance``, ``joint_names``, ``profile`` = ``'jerk'``, ``sync``, ``duration``,
    ``minimum_duration``, ``phase_times`` ``(n, 3)`` of ``t_a``, ``t_v``, ``t_e`` per axis,
    ``max_velocity``, ``max_acceleration``, ``max_deceleration``, ``peak_velocity``,
    ``peak_acceleration``, ``peak_deceleration``, ``profiles``) plus ``max_jerk``,
    ``jerk_times`` (``(n,)`` ``t_j`` per axis) and ``peak_jerk`` (``(n,)`` magnitudes).
    """

    def __init__(self, start, goal, sync, jerk_times, phase_times, jerk, max_velocity,
                 max_acceleration, max_jerk, joint_names=None, minimum_duration=None,
                 progress_jerk=None):
        self.start = start
        self.goal = goal
        self.profile = JERK_PROFILE
        self.sync = sync
        self.joint_names = joint_names
        self.max_velocity = max_velocity
        self.max_acceleration = max_acceleration
        self.max_deceleration = max_acceleration
        self.max_jerk = max_jerk
        self.distance = goal - start
        self._dist = planned_distance(self.distance)
        self.jerk_times = jerk_times
        self.phase_times = phase_times
        t_a, _, t_e = phase_times.T
        self.duration = float(np.max(t_e)) if t_e.size else 0.0
        self.minimum_duration = (self.duration if minimum_duration is None
                                 else float(minimum_duration))
        moving = (self._dist != 0.0) & (t_a > 0.0)
        self.peak_jerk = np.where(moving, jerk, 0.0)
        self.peak_acceleration = self.peak_jerk * jerk_times
        self.peak_deceleration = self.peak_acceleration
        self.peak_velocity = self.peak_acceleration * (t_a - jerk_times)
        self._signed_jerk = np.sign(self._dist) * self.peak_jerk
        # Fully synchronous: every axis is start + lambda(t) (goal - start), so one profile
        # lambda from 0 to 1 (jerk progress_jerk) is sampled for all of them.
        self._progress_jerk = progress_jerk
        self._profiles = None
        self._pieces = None       # per-piece coefficients, built by the first sorted sample

    @property
    def n_joints(self):
        """Number of axes."""
        return self.start.size

    @property
    def profiles(self):
        """Per-axis :class:`~cp_ptp_planner.core.double_s.JerkProfile` objects (lazily)."""
        if self._profiles is None:
            self._profiles = [
                JerkProfile(d, t_j, pt[0], pt[2], j, max_velocity=vm, max_acceleration=am,
                            max_jerk=jm)
                for d, t_j, pt, j, vm, am, jm in zip(
                    self._dist, self.jerk_times, self.phase_times, self.peak_jerk,
                    self.max_velocity, self.max_acceleration, self.max_jerk)]
        return self._profiles

    def _sample(self, t, derivatives):
        scalar = np.ndim(t) == 0
        t_a, _, t_e = self.phase_times.T
        tt = np.asarray(t, dtype=float).reshape(-1)
        if tt.size >= _SORTED_MIN and np.all(tt[1:] >= tt[:-1]):
            if self._progress_jerk is not None:
                return self._sample_line(tt, derivatives == 4)
            if self._pieces is None:
                self._pieces = double_s_pieces(self.start, self._dist, self._signed_jerk,
                                               self.jerk_times, t_a, t_e, end=self.goal)
            return sample_pieces(self._pieces, tt, with_jerk=derivatives == 4)
        tt = tt.reshape(-1, 1)
        out = sample_double_s(tt, self._dist, self._signed_jerk, self.jerk_times, t_a, t_e,
                              derivatives)
        q = np.where(tt >= t_e, self.goal, self.start + out[0])
        out = (q,) + tuple(out[1:])
        if scalar:
            return tuple(x[0] for x in out)
        return out

    def _sample_line(self, t, with_jerk):
        """Sorted samples of a fully synchronous motion: ``q = start + lambda(t) s``."""
        t_a, _, t_e = self.phase_times[0]
        if self._pieces is None:
            self._pieces = double_s_pieces(0.0, 1.0, self._progress_jerk, self.jerk_times[0],
                                           t_a, t_e)
        lam = sample_pieces(self._pieces, t, with_jerk=with_jerk)
        out = []
        for x in lam:                    # (N, 1) times (n,), straight into the result
            y = np.empty((t.size, self._dist.size))
            np.multiply(x, self._dist, out=y)
            out.append(y)
        out[0] += self.start
        out[0][np.searchsorted(t, t_e):] = self.goal    # the goal exactly, not start + 1 * s
        return tuple(out)

    def sample(self, t):
        """Joint positions, velocities and accelerations at ``t``, clamped to the motion.

        :param t: a float, or an ``(N,)`` array of seconds from the start.
        :returns: ``(q, qd, qdd)``: ``(n,)`` arrays for a float ``t``, ``(N, n)`` otherwise.
        """
        return self._sample(t, 3)

    def sample_jerk(self, t):
        """Like :meth:`sample`, plus the joint jerks (piecewise constant).

        :param t: a float, or an ``(N,)`` array of seconds from the start.
        :returns: ``(q, qd, qdd, qddd)``.
        """
        return self._sample(t, 4)

    def __repr__(self):
        return (f'JerkPTPTrajectory({self.sync.value!r}, n_joints={self.n_joints}, '
                f'duration={self.duration:.6g})')


def full_sync_jerk_limits(distances, max_velocity, max_acceleration, max_jerk):
    """Limits of the shared progress ``lambda`` of a straight line (``None`` if none moves).

    :param distances: ``(n,)`` signed distances.
    :returns: ``(v, a, j)`` of ``lambda``: the smallest of ``limit_i / |s_i|`` over the
        moving axes.
    """
    mag = np.abs(planned_distance(distances))
    moving = mag > 0.0
    if not np.any(moving):
        return None
    m = mag[moving]
    return (float(np.min(max_velocity[moving] / m)), float(np.min(max_acceleration[moving] / m)),
            float(np.min(max_jerk[moving] / m)))


def plan_jerk_axes(start, goal, mode, vm, am, dm, max_jerk, acceleration_scaling, target_of,
                   names, per_axis):
    """Plan the axes of a checked PTP request on double-S profiles (``plan_ptp`` calls it).

    :param start: ``(n,)`` checked start.
    :param goal: ``(n,)`` checked goal.
    :param mode: the :class:`~cp_ptp_planner.core.ptp.SyncMode`.
    :param vm: ``(n,)`` scaled velocity limits.
    :param am: ``(n,)`` scaled acceleration limits.
    :param dm: ``(n,)`` scaled deceleration limits (must equal ``am``).
    :param max_jerk: the unscaled jerk limit(s), a number or ``(n,)``.
    :param acceleration_scaling: factor applied to the jerk limits too.
    :param target_of: ``target_of(t_opt, culprit)`` returns the duration to stretch to (or
        ``None``) and raises when a requested duration is too short.
    :param names: joint names for messages, or ``None``.
    :param per_axis: the checker of per-axis limits of ``plan_ptp``.
    :returns: a :class:`JerkPTPTrajectory`.
    :raises InvalidInputError: no or a bad ``max_jerk``; a deceleration limit unlike the
        acceleration limit.
    """
    from cp_ptp_planner.core.ptp import SyncMode
    n = start.size
    if max_jerk is None:
        raise InvalidInputError("profile 'jerk' needs max_jerk (a number or one per joint, "
                                'rad/s^3); e.g. the max_jerk of the robot in '
                                'config/robots.yaml')
    jm = per_axis('max_jerk', max_jerk, n, names) * acceleration_scaling
    if not np.array_equal(dm, am):
        raise InvalidInputError("profile 'jerk' is symmetric: max_deceleration must equal "
                                'max_acceleration (or be left out)')
    dist = planned_distance(goal - start)
    mag = np.abs(dist)
    if mode is SyncMode.FULL:
        lim = full_sync_jerk_limits(dist, vm, am, jm)
        if lim is None:
            t_j = t_a = t_opt = 0.0
            lam_jerk = 0.0
        else:
            _, t_j, t_a, _, t_opt = (float(x) for x in time_optimal_timing(1.0, *lim))
            lam_jerk = lim[2]

        def culprit():
            t_each = time_optimal_timing(mag, vm, am, jm)[4]
            i = int(np.argmax(t_each))
            return i, float(mag[i])

        target = target_of(t_opt, culprit)
        t_e = t_opt
        if target is not None and target > t_opt:
            t_e = target
            if lim is not None:
                _, t_j, t_a, _ = (float(x) for x in stretched_timing(1.0, target, *lim))
        t_j_all = np.full(n, t_j)
        phases = np.tile([t_a, t_e - t_a, t_e], (n, 1))
        return JerkPTPTrajectory(start, goal, mode, t_j_all, phases, mag * lam_jerk, vm, am,
                                 jm, names, t_opt, lam_jerk if lim is not None else None)

    v_opt, t_j, t_a, _, t_e = time_optimal_timing(mag, vm, am, jm)
    t_opt = float(np.max(t_e))
    lead = int(np.argmax(t_e))
    target = target_of(t_opt, lambda: (lead, float(mag[lead])))
    if mode is SyncMode.SYNC:
        goal_t = np.full(n, t_opt if target is None else max(target, t_opt))
    elif target is not None:
        goal_t = np.maximum(t_e, target)
    else:
        goal_t = t_e
    stretch = goal_t > t_e
    if np.any(stretch):
        _, ts_j, ts_a, _ = stretched_timing(mag, np.where(stretch, goal_t, 1.0), vm, am, jm,
                                            v_opt)
        t_j = np.where(stretch, ts_j, t_j)
        t_a = np.where(stretch, ts_a, t_a)
        t_e = np.where(stretch, goal_t, t_e)
    phases = np.column_stack([t_a, t_e - t_a, t_e])
    return JerkPTPTrajectory(start, goal, mode, t_j, phases, jm, vm, am, jm, names, t_opt)
