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

import math

import numpy as np

from cp_ptp_planner.core.double_s import JERK_PROFILE, JerkProfile
from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.profile_kernels import (double_s_rows, plan_double_s_axes,
                                                 sample_double_s_axes,
                                                 sample_double_s_axes_at, TOO_SHORT)
from cp_ptp_planner.core.profiles import planned_distance
from cp_ptp_planner.core.ptp import _magnitudes, _MODE_CODE, AxesTrajectory, SyncMode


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
        start, goal, jerk_times, phase_times = (np.ascontiguousarray(x, dtype=float) for x
                                                in (start, goal, jerk_times, phase_times))
        n = start.size
        # Fully synchronous: every axis is start + lambda(t) (goal - start), so one profile
        # lambda from 0 to 1 (jerk progress_jerk, 0 when no axis moves) serves all of them.
        self._progress_jerk = 0.0 if progress_jerk is None else float(progress_jerk)
        # The peaks and the kernels' table in one compiled call (a subnormal distance counts
        # as standing still, as does an axis whose ramps are 0 s).
        rows, peaks, progress = np.empty((n, 7)), np.empty((3, n)), np.empty(7)
        jerk = np.asarray(jerk, dtype=float)
        if jerk.shape != (n,) or not (jerk.flags.c_contiguous and jerk.flags.writeable):
            jerk = np.array(np.broadcast_to(jerk, (n,)))     # (the kernel's argument type)
        duration = double_s_rows(sync is SyncMode.FULL, start, goal, jerk_times, phase_times,
                                 jerk, self._progress_jerk, rows, peaks, progress)
        self._init_axes(start, goal, JERK_PROFILE, sync, phase_times, max_velocity,
                        max_acceleration, max_acceleration, joint_names, minimum_duration,
                        duration)
        self.max_jerk = max_jerk
        self.jerk_times = jerk_times
        self.peak_jerk, self.peak_acceleration, self.peak_velocity = peaks
        self.peak_deceleration = self.peak_acceleration
        self._tables = rows, progress

    def _make_profiles(self):
        return [JerkProfile(d, t_j, pt[0], pt[2], j, max_velocity=vm, max_acceleration=am,
                            max_jerk=jm)
                for d, t_j, pt, j, vm, am, jm in zip(
                    planned_distance(self.distance), self.jerk_times, self.phase_times,
                    self.peak_jerk, self.max_velocity, self.max_acceleration, self.max_jerk)]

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
    # Every axis's timing, the synchronisation and the stretch in one compiled call.
    phases = np.empty((n, 4))
    jerk = np.empty(n)
    status, t_opt, lead, lam_jerk, moving = plan_double_s_axes(
        _MODE_CODE[mode], start, goal, vm, am, jm, math.nan, math.nan, phases, jerk)
    target = target_of(t_opt, lambda: (lead, _magnitudes(goal - start)[lead]))
    if target is not None:
        status, t_opt, lead, lam_jerk, moving = plan_double_s_axes(
            _MODE_CODE[mode], start, goal, vm, am, jm, target, math.nan, phases, jerk)
        assert status != TOO_SHORT, 'target_of returns a duration >= the minimum'
    return JerkPTPTrajectory(start, goal, mode, phases[:, 0].copy(), phases[:, 1:].copy(),
                             jerk, vm, am, jm, names, t_opt,
                             lam_jerk if mode is SyncMode.FULL and moving else None)
