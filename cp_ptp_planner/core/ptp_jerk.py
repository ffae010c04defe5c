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

from cp_ptp_planner.core.double_s import (JERK_PROFILE, JerkProfile, stretched_axis,
                                          time_optimal_axis)
from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.profile_kernels import (double_s_table, sample_double_s_axes,
                                                 sample_double_s_axes_at)
from cp_ptp_planner.core.profiles import planned_distance
from cp_ptp_planner.core.ptp import _magnitudes, AxesTrajectory, SyncMode

# The kernels' progress row where there is no shared progress (not fully synchronous).
_NO_PROGRESS = np.zeros(7)


class JerkPTPTrajectory(AxesTrajectory):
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
        self._init_axes(start, goal, JERK_PROFILE, sync, phase_times, max_velocity,
                        max_acceleration, max_acceleration, joint_names, minimum_duration)
        self.max_jerk = max_jerk
        self._dist = planned_distance(self.distance)
        self.jerk_times = jerk_times
        t_a = phase_times[:, 0]
        moving = (self._dist != 0.0) & (t_a > 0.0)
        self.peak_jerk = np.where(moving, jerk, 0.0)
        self.peak_acceleration = self.peak_jerk * jerk_times
        self.peak_deceleration = self.peak_acceleration
        self.peak_velocity = self.peak_acceleration * (t_a - jerk_times)
        self._signed_jerk = np.sign(self._dist) * self.peak_jerk
        # Fully synchronous: every axis is start + lambda(t) (goal - start), so one profile
        # lambda from 0 to 1 (jerk progress_jerk, 0 when no axis moves) serves all of them.
        self._progress_jerk = 0.0 if progress_jerk is None else float(progress_jerk)

    def _make_profiles(self):
        return [JerkProfile(d, t_j, pt[0], pt[2], j, max_velocity=vm, max_acceleration=am,
                            max_jerk=jm)
                for d, t_j, pt, j, vm, am, jm in zip(
                    self._dist, self.jerk_times, self.phase_times, self.peak_jerk,
                    self.max_velocity, self.max_acceleration, self.max_jerk)]

    def _make_tables(self):
        t_a, _, t_e = self.phase_times.T
        rows = double_s_table(self.start, self.goal, self._dist, self._signed_jerk,
                              self.jerk_times, t_a, t_e)
        if self.sync is not SyncMode.FULL:
            return rows, _NO_PROGRESS
        t_a, _, t_e = self.phase_times[0].tolist()
        return rows, double_s_table(0.0, 1.0, 1.0, self._progress_jerk,
                                    float(self.jerk_times[0]), t_a, t_e)[0]

    def _at(self, t, rows, progress, out):
        sample_double_s_axes_at(self.sync is SyncMode.FULL, t, rows, progress, out)

    def _grid(self, t, rows, progress, out):
        sample_double_s_axes(self.sync is SyncMode.FULL, t, rows, progress, out)

    def sample_jerk(self, t):
        """Like :meth:`sample`, plus the joint jerks (piecewise constant).

        :param t: a float, or an ``(N,)`` array of seconds from the start.
        :returns: ``(q, qd, qdd, qddd)``.
        """
        return self._sample(t, True)


def full_sync_jerk_limits(distances, max_velocity, max_acceleration, max_jerk):
    """Limits of the shared progress ``lambda`` of a straight line (``None`` if none moves).

    Per axis in plain floats (a robot's few axes; the same divisions and minima as on
    arrays, so the same values bit for bit), subnormal distances counting as still.

    :param distances: ``(n,)`` signed distances.
    :returns: ``(v, a, j)`` of ``lambda``: the smallest of ``limit_i / |s_i|`` over the
        moving axes.
    """
    mag = _magnitudes(distances)
    moving = [i for i, m in enumerate(mag) if m > 0.0]
    if not moving:
        return None
    return tuple(min(lim[i] / mag[i] for i in moving)
                 for lim in (np.asarray(x, dtype=float).reshape(-1).tolist()
                             for x in (max_velocity, max_acceleration, max_jerk)))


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
    n = start.size
    if max_jerk is None:
        raise InvalidInputError("profile 'jerk' needs max_jerk (a number or one per joint, "
                                'rad/s^3); e.g. the max_jerk of the robot in '
                                'config/robots.yaml')
    jm = per_axis('max_jerk', max_jerk, n, names) * acceleration_scaling
    if dm is not am and not np.array_equal(dm, am):
        raise InvalidInputError("profile 'jerk' is symmetric: max_deceleration must equal "
                                'max_acceleration (or be left out)')
    dist = goal - start
    mag = _magnitudes(dist)
    limits = list(zip(vm.tolist(), am.tolist(), jm.tolist()))
    if mode is SyncMode.FULL:
        lim = full_sync_jerk_limits(dist, vm, am, jm)
        if lim is None:
            t_j = t_a = t_opt = 0.0
            lam_jerk = 0.0
        else:
            v_lam, t_j, t_a, _, t_opt = time_optimal_axis(1.0, *lim)
            lam_jerk = lim[2]

        def culprit():
            t_each = [time_optimal_axis(s, *x)[4] for s, x in zip(mag, limits)]
            i = t_each.index(max(t_each))
            return i, mag[i]

        target = target_of(t_opt, culprit)
        t_e = t_opt
        if target is not None and target > t_opt:
            t_e = target
            if lim is not None:
                _, t_j, t_a, _ = stretched_axis(1.0, target, *lim, v_lam)
        t_j_all = np.full(n, t_j)
        phases = np.array([[t_a, t_e - t_a, t_e]] * n)
        return JerkPTPTrajectory(start, goal, mode, t_j_all, phases, np.array(mag) * lam_jerk,
                                 vm, am, jm, names, t_opt, lam_jerk if lim is not None else None)

    # Per axis in plain floats: for a robot's few axes much faster than numpy calls.
    optimal = [time_optimal_axis(s, *x) for s, x in zip(mag, limits)]
    t_e = [x[4] for x in optimal]
    t_opt = max(t_e)
    lead = t_e.index(t_opt)
    target = target_of(t_opt, lambda: (lead, mag[lead]))
    if mode is SyncMode.SYNC:
        goal_t = [t_opt if target is None else max(target, t_opt)] * n
    elif target is not None:
        goal_t = [max(x, target) for x in t_e]
    else:
        goal_t = t_e
    rows = []
    for s, x, opt, t_end in zip(mag, limits, optimal, goal_t):
        if t_end > opt[4]:
            _, t_j, t_a, _ = stretched_axis(s, t_end, *x, opt[0])
            rows.append((t_j, t_a, t_end - t_a, t_end))
        else:
            rows.append((opt[1], opt[2], opt[4] - opt[2], opt[4]))
    rows = np.array(rows).reshape(n, 4)
    return JerkPTPTrajectory(start, goal, mode, rows[:, 0].copy(), rows[:, 1:].copy(), jm, vm,
                             am, jm, names, t_opt)
