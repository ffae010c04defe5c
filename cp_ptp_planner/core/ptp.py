"""Multi-axis point-to-point (PTP) motion in joint space.

Every axis ``i`` moves its distance ``s_i = goal_i - start_i`` on a 1-D profile of
:mod:`cp_ptp_planner.core.profiles` (trapezoid or sine-squared), within its own limits
(``max_velocity[i]``, ``max_acceleration[i]``, optionally ``max_deceleration[i]``, each
multiplied by the scaling factors). Three synchronisation modes (``sync``):

- ``'async'``: every axis on its own time-optimal profile; the motion ends with the slowest.
- ``'sync'``: the leading (slowest) axis sets ``t_e``; every other axis is stretched to end
  with it (same ramp accelerations, lower cruise velocity: the smaller root of the slides'
  quadratic).
- ``'full'``: all axes share ``t_a``, ``t_v`` and ``t_e``, so ``q(t) = start + lambda(t) (goal -
  start)`` is a straight line in joint space. The slide copies the leading axis's
  ``t_a`` and ``t_v``, which can push an axis with a low acceleration limit past it. Here the
  shared times are the time-optimal 1-D profile of ``lambda`` from 0 to 1 with the limits
  ``v_lambda = min_i vmax_i / |s_i|``, ``a_lambda = min_i amax_i / |s_i|`` (and the same for the
  deceleration), i.e. ``t_v >= max_i |s_i| / vmax_i`` and ``t_a t_v >= k max_i |s_i| / amax_i``
  (``k = 2`` for the sine, whose peak acceleration is ``2 v / t_a``) with the smallest
  ``t_e = t_a + t_v``: ``t_v = max(max_i |s_i| / vmax_i, sqrt(P))``, ``t_a = P / t_v`` with
  ``P = k max_i |s_i| / amax_i`` (symmetric limits). Every axis stays within both of its
  limits and the motion is the fastest straight line.

A requested exact ``duration`` (or a ``min_duration``) stretches the axes: in ``sync`` and
``full`` the common ``t_e``; in ``async`` every axis whose own time-optimal duration is
shorter is stretched to it (so ``duration`` makes all axes end together). A ``duration``
shorter than the limits allow raises :class:`InfeasibleTimingError` with
``minimum_duration``. A stretched axis keeps its full ramp acceleration only while its ramps
last at least ``min_ramp_time`` (the planner passes its sampling period); a shorter ramp
(an axis that hardly moves in a long motion) lasts ``min_ramp_time`` with a lower
acceleration, so no setpoint carries an acceleration that lasts microseconds.

Axes with zero distance stay still (their ``t_a`` is 0 and ``t_v = t_e``, or the shared times
in ``full``). A subnormal distance (below 2.2e-308) is planned as zero: the axis does not
move, and reads its goal from its ``t_e`` on at the latest (``t_e = 0`` when asynchronous).
"""

from bisect import bisect_right
from enum import Enum
import math

import numpy as np

from cp_ptp_planner.core.double_s import JERK_PROFILE
from cp_ptp_planner.core.errors import (InfeasibleTimingError, InvalidInputError,
                                        JointLimitError)
from cp_ptp_planner.core.profile_kernels import (axis_rows, full_sync_times, MODE_ASYNC,
                                                 MODE_FULL, MODE_SYNC, plan_axes,
                                                 sample_axes, sample_axes_at, TOO_SHORT)
from cp_ptp_planner.core.profiles import (check_min_ramp_time, checked_seconds, MIN_DISTANCE,
                                          Profile, shape_factor)

_DURATION_RTOL = 1e-9


class SyncMode(str, Enum):
    """Synchronisation of the axes of a PTP motion (the values are the accepted strings)."""

    ASYNC = 'async'
    SYNC = 'sync'
    FULL = 'full'


# The planning kernel's code of each mode.
_MODE_CODE = {SyncMode.ASYNC: MODE_ASYNC, SyncMode.SYNC: MODE_SYNC, SyncMode.FULL: MODE_FULL}


def _sync_mode(sync):
    try:
        return SyncMode(sync.value if isinstance(sync, SyncMode) else sync)
    except (ValueError, TypeError):
        raise InvalidInputError(
            f'unknown sync mode {sync!r}; use one of: async, sync, full') from None


def axis_label(i, joint_names=None):
    """Name axis ``i`` for a message: ``"joint 'elbow' (axis 2)"`` or ``'axis 2'``."""
    if joint_names is not None:
        return f"joint '{joint_names[i]}' (axis {i})"
    return f'axis {i}'


def _positions(name, values, n, joint_names):
    try:
        q = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f'{name} must be a list of numbers, got {values!r}') from None
    if q.ndim != 1:
        raise InvalidInputError(f'{name} must be a 1-D list of joint positions, got shape '
                                f'{q.shape}')
    if n is not None and q.size != n:
        raise InvalidInputError(f'{name} has {q.size} values but there are {n} joints')
    if math.isfinite(q.dot(q)):     # one call: finite means every value is
        return q
    for i in np.flatnonzero(~np.isfinite(q)):
        raise InvalidInputError(f'{name} of {axis_label(i, joint_names)} is {q[i]}; '
                                f'positions must be finite')
    return q


def _per_axis(name, value, n, joint_names, allow_none=False):
    """Broadcast a scalar or per-axis limit to ``(n,)`` and check it is positive, finite."""
    if value is None and allow_none:
        return None
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f'{name} must be a number or one number per joint, got '
                                f'{value!r}') from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.shape != (n,):
        raise InvalidInputError(f'{name} has {arr.size} values but there are {n} joints '
                                f'(give one per joint or a single number)')
    if arr.size and math.isfinite(arr.dot(arr)) and min(arr.tolist()) > 0.0:  # usual case
        return arr
    for i in np.flatnonzero(~(np.isfinite(arr) & (arr > 0.0))):
        raise InvalidInputError(f'{name} of {axis_label(i, joint_names)} is {arr[i]}; it '
                                f'must be positive and finite')
    return arr


def _scaling(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f'{name} must be a number in (0, 1], got {value!r}') from None
    if not (0.0 < value <= 1.0):
        raise InvalidInputError(f'{name} is {value}; it must be in (0, 1]')
    return value


def _scaled(limits, scaling):
    """``limits * scaling`` (a new array; the limits themselves when the scaling is 1)."""
    return limits if scaling == 1.0 else limits * scaling


def _time(name, value):
    return None if value is None else checked_seconds(value, name)


def _joint_names(joint_names, n):
    if joint_names is None:
        return None
    names = [str(x) for x in joint_names]
    if len(names) != n:
        raise InvalidInputError(f'joint_names has {len(names)} names but there are {n} '
                                f'joints')
    return names


def check_position_limits(q, lower, upper, joint_names=None, what='goal'):
    """Raise :class:`JointLimitError` if ``q`` leaves ``[lower, upper]`` on any axis.

    :param q: ``(n,)`` positions.
    :param lower: ``(n,)`` lower limits or ``None``.
    :param upper: ``(n,)`` upper limits or ``None``.
    :param joint_names: names for the message.
    :param what: what ``q`` is, for the message (``'start'``, ``'goal'``, ``'point 3'``).
    :raises JointLimitError: naming the joint, the value and the limit.
    """
    if lower is not None:
        for i in np.flatnonzero(q < lower):
            raise JointLimitError(
                f'{what} of {axis_label(i, joint_names)} is {q[i]:.6g}, below its lower limit '
                f'{lower[i]:.6g}; choose a position in [{lower[i]:.6g}, {upper[i]:.6g}]'
                if upper is not None else
                f'{what} of {axis_label(i, joint_names)} is {q[i]:.6g}, below its lower limit '
                f'{lower[i]:.6g}')
    if upper is not None:
        for i in np.flatnonzero(q > upper):
            raise JointLimitError(
                f'{what} of {axis_label(i, joint_names)} is {q[i]:.6g}, above its upper limit '
                f'{upper[i]:.6g}; choose a position in [{lower[i]:.6g}, {upper[i]:.6g}]'
                if lower is not None else
                f'{what} of {axis_label(i, joint_names)} is {q[i]:.6g}, above its upper limit '
                f'{upper[i]:.6g}')


def _limit_arrays(lower, upper, n, joint_names):
    lo = None if lower is None else np.array(lower, dtype=float)
    up = None if upper is None else np.array(upper, dtype=float)
    for name, arr in (('lower', lo), ('upper', up)):
        if arr is not None and arr.shape != (n,):
            raise InvalidInputError(f'{name} has {arr.size} values but there are {n} joints')
        if arr is not None:
            for i in np.flatnonzero(np.isnan(arr)):
                raise InvalidInputError(f'{name} limit of {axis_label(i, joint_names)} is NaN')
    if lo is not None and up is not None:
        for i in np.flatnonzero(lo > up):
            raise InvalidInputError(f'{axis_label(i, joint_names)} has lower limit {lo[i]} '
                                    f'above its upper limit {up[i]}')
    return lo, up


def full_sync_phase_times(kind, distances, max_velocity, max_acceleration,
                          max_deceleration=None, duration=None, min_ramp_time=0.0):
    """Shared ``(t_a, t_v, t_e)`` of a fully synchronous motion.

    The shortest shared times within every axis's limits (the lecture's recipe can break
    them; doc/errata.md, "Fully synchronous PTP").

    With shared ramp times ``t_a``, ``t_d`` and the effective time
    ``D = t_e - (t_a + t_d) / 2`` (``= t_v`` for symmetric limits), axis ``i`` moves with
    ``v_i = |s_i| / D``, peak acceleration ``k v_i / t_a`` and deceleration ``k v_i / t_d``.
    Within all limits iff ``D >= T_v = max_i |s_i| / vmax_i``, ``t_a D >= P_a =
    k max_i |s_i| / amax_i`` and ``t_d D >= P_d = k max_i |s_i| / dmax_i``. For a given ``D``
    the ramps are shortest at equality, so ``t_e(D) = D + (P_a + P_d) / (2 D)``, which
    grows for ``D >= sqrt((P_a + P_d) / 2)`` (below that ``t_v < t_a``). Hence the optimum
    ``D = max(T_v, sqrt((P_a + P_d) / 2))``. A longer ``duration`` ``T`` takes the larger
    root of ``D^2 - T D + (P_a + P_d) / 2 = 0`` (full ramp accelerations, lower velocity).
    This is the 1-D stretch of the common progress ``lambda`` from 0 to 1 with the limits
    ``1 / T_v``, ``k / P_a`` and ``k / P_d``; with ``min_ramp_time`` > 0 its ramps last at
    least that long (:func:`~cp_ptp_planner.core.profiles.min_ramp_timing`).

    :param kind: ``'trapezoid'`` or ``'sine'``.
    :param distances: ``(n,)`` signed distances.
    :param max_velocity: ``(n,)`` limits (already scaled).
    :param max_acceleration: ``(n,)`` limits.
    :param max_deceleration: ``(n,)`` limits or ``None`` (= ``max_acceleration``).
    :param duration: ``None`` (time-optimal) or a ``t_e`` >= the time-optimal one.
    :param min_ramp_time: shortest shared ramp when stretched to ``duration``, s.
    :returns: ``(t_a, t_v, t_e, t_e_min)`` as floats; if no axis moves, ``t_a = 0``,
        ``t_v = t_e = duration`` (or 0) and ``t_e_min = 0``.
    """
    k = shape_factor(kind)
    mag = np.array(_magnitudes(distances))
    n = mag.size
    dec = max_acceleration if max_deceleration is None else max_deceleration
    return full_sync_times(k, mag, *(np.array(_floats(x, n)) for x in
                                     (max_velocity, max_acceleration, dec)),
                           math.nan if duration is None else float(duration),
                           float(min_ramp_time))


class AxesTrajectory:
    """What every multi-axis PTP trajectory shares: one 1-D profile per axis.

    The trapezoid and sine-squared :class:`PTPTrajectory` and the double-S
    :class:`~cp_ptp_planner.core.ptp_jerk.JerkPTPTrajectory` are built on it. It holds the
    common attributes and the sampling. Sampling is compiled
    (:mod:`cp_ptp_planner.core.profile_kernels`): one kernel call evaluates every axis at
    one float time (a stream's tick) or over a whole time vector (sorted or not), each
    sample with the formula of its phase, from a per-axis table built with the
    trajectory (by a kernel, with the peaks). In ``'full'`` synchronisation every axis is
    ``start + lambda(t) (goal - start)``, and the shared progress ``lambda`` is evaluated
    once per time for all axes.
    A subclass supplies:

    - ``_tables``: ``(rows, progress)``, the kernels' per-axis table and the progress row
      (used in ``'full'`` synchronisation), set in its constructor with the duration
      passed to ``_init_axes``;
    - ``_at(t, rows, progress, out)`` and ``_grid(t, rows, progress, out)``: the profile's
      one-time and time-vector kernels, filling ``out`` ``(3 or 4, N, n)``;
    - ``_make_profiles()``: the per-axis 1-D profile objects.
    """

    def _init_axes(self, start, goal, kind, sync, phase_times, max_velocity,
                   max_acceleration, max_deceleration, joint_names, minimum_duration,
                   duration):
        self.start = start
        self.goal = goal
        self.profile = kind
        self.sync = sync
        self.joint_names = joint_names
        self.max_velocity = max_velocity
        self.max_acceleration = max_acceleration
        self.max_deceleration = max_deceleration
        self.phase_times = phase_times
        self.distance = goal - start
        self.duration = duration          # the largest t_e (0 without axes)
        self.minimum_duration = (self.duration if minimum_duration is None
                                 else float(minimum_duration))
        self._profiles = None

    @property
    def n_joints(self):
        """Number of axes."""
        return self.start.size

    @property
    def profiles(self):
        """Per-axis 1-D profile objects (built lazily)."""
        if self._profiles is None:
            self._profiles = self._make_profiles()
        return self._profiles

    def _sample(self, t, with_jerk):
        rows, progress = self._tables
        if isinstance(t, (float, int)):      # (numpy's float64 is a float)
            # One time (a stream's tick): one kernel call, no other numpy work.
            out = np.empty((4 if with_jerk else 3, rows.shape[0]))
            self._at(float(t), rows, progress, out)
            return tuple(out)
        scalar = np.ndim(t) == 0
        tt = np.ascontiguousarray(t, dtype=float).reshape(-1)
        out = np.empty((4 if with_jerk else 3, tt.size, rows.shape[0]))
        self._grid(tt, rows, progress, out)
        return tuple(out[:, 0]) if scalar else tuple(out)

    def sample(self, t):
        """Joint positions, velocities and accelerations at ``t``, clamped to the motion.

        :param t: a float, or an ``(N,)`` array of seconds from the start.
        :returns: ``(q, qd, qdd)``: ``(n,)`` arrays for a float ``t``, ``(N, n)`` otherwise.
        """
        return self._sample(t, False)

    def sample_each(self, times):
        """Sample at each of ``times``, bit for bit as :meth:`sample` at each float does.

        One kernel call over all of them (the time-vector kernel evaluates the formulas of
        the one-time kernel); the producer's batch of grid points
        (:meth:`~cp_ptp_planner.core.executor.MotionExecutor.tick_run`).

        :param times: a list of seconds from the start.
        :returns: ``(3, N, n)``: positions, velocities, accelerations.
        """
        rows, progress = self._tables
        out = np.empty((3, len(times), rows.shape[0]))
        self._grid(np.array(times, dtype=float), rows, progress, out)
        return out

    def __repr__(self):
        return (f'{type(self).__name__}({self.profile!r}, {self.sync.value!r}, '
                f'n_joints={self.n_joints}, duration={self.duration:.6g})')


class PTPTrajectory(AxesTrajectory):
    """A planned multi-axis PTP motion; follows the joint-trajectory protocol.

    Attributes: ``start``, ``goal`` (``(n,)``), ``joint_names`` (list or ``None``),
    ``profile`` (kind), ``sync`` (:class:`SyncMode`), ``duration`` (s), ``minimum_duration``
    (the time-optimal duration of this mode without ``duration``/``min_duration``),
    ``phase_times`` (``(n, 3)``: ``t_a``, ``t_v``, ``t_e`` per axis), ``max_velocity``,
    ``max_acceleration``, ``max_deceleration`` (the scaled per-axis limits it respects),
    ``peak_velocity``, ``peak_acceleration`` (``(n,)`` magnitudes actually reached),
    ``profiles`` (list of per-axis :class:`~cp_ptp_planner.core.profiles.Profile`).
    """

    def __init__(self, start, goal, kind, sync, phase_times, max_velocity, max_acceleration,
                 max_deceleration, joint_names=None, minimum_duration=None):
        start, goal, phase_times = (np.ascontiguousarray(x, dtype=float)
                                    for x in (start, goal, phase_times))
        self._k = k = shape_factor(kind)
        # The peaks and the kernels' table in one compiled call (a subnormal distance, or
        # one so small that its ramps underflow to 0 s, counts as standing still).
        n = start.size
        rows, peaks, progress = np.empty((n, 9)), np.empty((3, n)), np.empty(9)
        duration = axis_rows(sync is SyncMode.FULL, k, start, goal, phase_times, rows, peaks,
                             progress)
        self._init_axes(start, goal, kind, sync, phase_times, max_velocity, max_acceleration,
                        max_deceleration, joint_names, minimum_duration, duration)
        self.peak_velocity, self.peak_acceleration, self.peak_deceleration = peaks
        self._tables = rows, progress

    def _at(self, t, rows, progress, out):
        sample_axes_at(self._k == 2.0, self.sync is SyncMode.FULL, t, rows, progress, out)

    def _grid(self, t, rows, progress, out):
        sample_axes(self._k == 2.0, self.sync is SyncMode.FULL, t, rows, progress, out)

    def _make_profiles(self):
        return [Profile(self.profile, d, *pt) for d, pt in zip(self.distance, self.phase_times)]


def plan_ptp(start, goal, max_velocity, max_acceleration, profile='trapezoid', sync='async',
             *, velocity_scaling=1.0, acceleration_scaling=1.0, duration=None,
             min_duration=None, lower=None, upper=None, joint_names=None,
             max_deceleration=None, min_ramp_time=0.0, max_jerk=None):
    """Plan a PTP motion from ``start`` to ``goal`` (zero velocity at both ends).

    :param start: ``(n,)`` joint positions (rad or m).
    :param goal: ``(n,)`` joint positions.
    :param max_velocity: a number or ``(n,)`` per-axis velocity limits (> 0).
    :param max_acceleration: a number or ``(n,)`` per-axis acceleration limits (> 0).
    :param profile: ``'trapezoid'``, ``'sine'`` or ``'jerk'`` (the jerk-limited double-S of
        :mod:`cp_ptp_planner.core.ptp_jerk`; needs ``max_jerk``).
    :param sync: ``'async'``, ``'sync'``, ``'full'`` (or a :class:`SyncMode`).
    :param velocity_scaling: factor in (0, 1] applied to ``max_velocity``.
    :param acceleration_scaling: factor in (0, 1] applied to the acceleration and
        deceleration limits.
    :param duration: exact total duration (s): the motion is stretched to it;
        :class:`InfeasibleTimingError` (with ``minimum_duration``) if it is too short.
    :param min_duration: the motion takes at least this long (stretched if faster).
    :param lower: ``(n,)`` lower position limits; start and goal must be inside.
    :param upper: ``(n,)`` upper position limits.
    :param joint_names: names used in error messages.
    :param max_deceleration: a number or ``(n,)`` deceleration limits; default
        ``max_acceleration``.
    :param min_ramp_time: shortest ramp of a stretched axis, s (the planner passes its
        sampling period): an axis stretched to a longer duration (``sync``, ``duration``,
        ``min_duration``) whose full-acceleration ramps would be shorter ramps this long
        with a lower acceleration instead; 0 keeps the full accelerations. Time-optimal
        axes are not changed. Profile ``'jerk'`` checks it and ignores it (its ramps start
        and end at zero acceleration; see doc/jerk_profile.md).
    :param max_jerk: a number or ``(n,)`` jerk limits (profile ``'jerk'`` only), scaled by
        ``acceleration_scaling``.
    :returns: a :class:`PTPTrajectory` (a ``JerkPTPTrajectory`` for profile ``'jerk'``).
    :raises InvalidInputError: NaN/Inf, length mismatch, non-positive limit, bad scaling,
        unknown profile or sync mode (naming the axis).
    :raises JointLimitError: start or goal outside ``[lower, upper]``.
    :raises InfeasibleTimingError: ``duration`` shorter than the limits allow.
    """
    kind = profile
    k = 1.0 if kind == JERK_PROFILE else shape_factor(kind)
    mode = _sync_mode(sync)
    try:
        n = int(np.size(start)) if np.ndim(start) == 1 else None
    except (TypeError, ValueError):
        n = None
    names = _joint_names(joint_names, n) if n else None
    start = _positions('start', start, None, names)
    n = start.size
    if n == 0:
        raise InvalidInputError('start is empty; give one position per joint')
    goal = _positions('goal', goal, n, names)
    vs = _scaling('velocity_scaling', velocity_scaling)
    acs = _scaling('acceleration_scaling', acceleration_scaling)
    vm = _scaled(_per_axis('max_velocity', max_velocity, n, names), vs)
    am = _scaled(_per_axis('max_acceleration', max_acceleration, n, names), acs)
    dm = _per_axis('max_deceleration', max_deceleration, n, names, allow_none=True)
    dm = am if dm is None else _scaled(dm, acs)
    T = _time('duration', duration)
    T_min = _time('min_duration', min_duration)
    tau = check_min_ramp_time(min_ramp_time)
    if lower is not None or upper is not None:
        lo, up = _limit_arrays(lower, upper, n, names)
        check_position_limits(start, lo, up, names, 'start')
        check_position_limits(goal, lo, up, names, 'goal')
    if kind == JERK_PROFILE:
        from cp_ptp_planner.core.ptp_jerk import plan_jerk_axes
        return plan_jerk_axes(start, goal, mode, vm, am, dm, max_jerk, acs,
                              lambda t_opt, culprit: _target(T, T_min, t_opt, culprit, names),
                              names, _per_axis)

    if T is not None and T_min is not None and T < T_min:
        raise InvalidInputError(f'duration {T:.6g} s is shorter than min_duration '
                                f'{T_min:.6g} s; give one of them or make them agree')
    # Every axis's timing, the synchronisation and the stretch in one compiled call.
    phases = np.empty((n, 3))
    status, t_opt, lead = plan_axes(k, _MODE_CODE[mode], start, goal, vm, am, dm,
                                    math.nan if T is None else T,
                                    math.nan if T_min is None else T_min, tau, phases)
    if status == TOO_SHORT:
        _target(T, T_min, t_opt, lambda: (lead, _magnitudes(goal - start)[lead]), names)
    return PTPTrajectory(start, goal, kind, mode, phases, vm, am, dm, names, t_opt)


def _floats(values, n):
    """Return a number or ``(n,)`` values as a list of ``n`` Python floats."""
    return np.broadcast_to(np.asarray(values, dtype=float), (n,)).tolist()


def _magnitudes(distance):
    """``|distance|`` per axis as a list of floats, subnormals as 0 (``planned_distance``)."""
    return [x if x >= MIN_DISTANCE else 0.0 for x in np.abs(distance).tolist()]


def _target(T, T_min, t_opt, culprit, names):
    """Return the duration to stretch to (``None``: time-optimal); check a requested ``T``."""
    if T is not None:
        if T_min is not None and T < T_min:
            raise InvalidInputError(f'duration {T:.6g} s is shorter than min_duration '
                                    f'{T_min:.6g} s; give one of them or make them agree')
        if T < t_opt * (1.0 - _DURATION_RTOL):
            i, s = culprit()
            raise InfeasibleTimingError(
                f'a duration of {T:.6g} s is too short: the motion needs at least {t_opt:.6g} s '
                f'within the velocity and acceleration limits ({axis_label(i, names)} moves '
                f'{s:.6g}); ask for a duration >= {t_opt:.6g} s or raise the limits or '
                f'scalings', minimum_duration=t_opt)
        return max(T, t_opt)
    if T_min is not None and T_min > t_opt:
        return T_min
    return None


class PTPSequence:
    """PTP through several points, stopping at each; follows the joint-trajectory protocol.

    Attributes: ``points`` (``(M, n)``), ``segments`` (list of :class:`PTPTrajectory`,
    ``M - 1`` of them), ``segment_start_times`` (``(M - 1,)``), ``duration``, ``start``,
    ``goal``, ``joint_names``.
    """

    def __init__(self, points, segments, joint_names=None):
        self.points = points
        self.segments = segments
        self.joint_names = joint_names
        durations = np.array([seg.duration for seg in segments], dtype=float)
        self.segment_start_times = np.concatenate([[0.0], np.cumsum(durations)[:-1]]) \
            if segments else np.zeros(0)
        self.duration = float(np.sum(durations)) if segments else 0.0
        self._starts = self.segment_start_times.tolist()    # for bisect (scalar path)

    @property
    def start(self):
        """First point, ``(n,)``."""
        return self.points[0]

    @property
    def goal(self):
        """Last point, ``(n,)``."""
        return self.points[-1]

    @property
    def n_joints(self):
        """Number of axes."""
        return self.points.shape[1]

    def sample_each(self, times):
        """Sample at each of ``times``, bit for bit as :meth:`sample` at each float does.

        When they all fall in one segment: that segment's :meth:`AxesTrajectory.sample_each`
        at the same local times as the one-time path's.

        :param times: an increasing list of seconds from the start.
        :returns: ``(3, N, n)``, or ``None`` when they span segments (sample each then).
        """
        if not self.segments:
            return None
        starts, last = self._starts, len(self.segments) - 1
        j = min(max(bisect_right(starts, times[0]) - 1, 0), last)
        if min(max(bisect_right(starts, times[-1]) - 1, 0), last) != j:
            return None
        t0 = starts[j]
        return self.segments[j].sample_each([t - t0 for t in times])

    def sample(self, t):
        """Positions, velocities, accelerations at ``t`` (float or ``(N,)``), clamped.

        :returns: ``(q, qd, qdd)``: ``(n,)`` arrays for a float ``t``, ``(N, n)`` otherwise.
        """
        if self.segments and isinstance(t, (float, int)):
            # One time (a stream's tick): its segment by bisection, then the segment's
            # scalar path; the same segment and local time as the array path's.
            t = float(t)
            j = min(max(bisect_right(self._starts, t) - 1, 0), len(self.segments) - 1)
            return self.segments[j].sample(t - self._starts[j])
        scalar = np.ndim(t) == 0
        tt = np.asarray(t, dtype=float).reshape(-1)
        n = self.n_joints
        if not self.segments:
            q = np.tile(self.points[0], (tt.size, 1))
            z = np.zeros((tt.size, n))
            return (q[0], z[0], z[0].copy()) if scalar else (q, z, z.copy())
        idx = np.clip(np.searchsorted(self.segment_start_times, tt, side='right') - 1,
                      0, len(self.segments) - 1)
        q = np.empty((tt.size, n))
        qd = np.empty((tt.size, n))
        qdd = np.empty((tt.size, n))
        for j in np.unique(idx):
            mask = idx == j
            seg = self.segments[j]
            q[mask], qd[mask], qdd[mask] = seg.sample(tt[mask] - self.segment_start_times[j])
        if scalar:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def __repr__(self):
        return (f'PTPSequence(points={len(self.points)}, n_joints={self.n_joints}, '
                f'duration={self.duration:.6g})')


def plan_ptp_sequence(points, max_velocity, max_acceleration, profile='trapezoid',
                      sync='async', *, durations=None, velocity_scaling=1.0,
                      acceleration_scaling=1.0, min_duration=None, lower=None, upper=None,
                      joint_names=None, max_deceleration=None, min_ramp_time=0.0,
                      max_jerk=None):
    """Plan PTP motions through ``points`` in turn, stopping at each.

    :param points: ``(M, n)`` joint positions, the first row the start (``M >= 1``).
    :param max_velocity: as in :func:`plan_ptp` (also the other limit/scaling arguments).
    :param durations: ``None``, or ``M - 1`` segment durations (s), each a number (exact,
        stretched; too short raises with the segment and its minimum) or ``None``
        (time-optimal).
    :param min_duration: minimum duration of every segment.
    :param min_ramp_time: shortest ramp of a stretched axis (see :func:`plan_ptp`).
    :returns: a :class:`PTPSequence`.
    :raises InvalidInputError: bad shapes or values (naming the point and axis).
    :raises JointLimitError: a point outside the position limits (naming point and joint).
    :raises InfeasibleTimingError: a segment duration too short (``minimum_duration`` is
        that segment's minimum).
    """
    try:
        pts = np.array(points, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError('points must be an (M, n) array of joint positions') from None
    if pts.ndim != 2 or pts.shape[0] < 1 or pts.shape[1] < 1:
        raise InvalidInputError(f'points must be an (M, n) array with M >= 1 points of n >= 1 '
                                f'joints, got shape {pts.shape}')
    m, n = pts.shape
    names = _joint_names(joint_names, n)
    for r, c in zip(*np.nonzero(~np.isfinite(pts))):
        raise InvalidInputError(f'point {r} of {axis_label(c, names)} is {pts[r, c]}; '
                                f'positions must be finite')
    if durations is not None:
        durations = list(durations)
        if len(durations) != m - 1:
            raise InvalidInputError(f'durations has {len(durations)} entries but {m} points '
                                    f'make {m - 1} segments')
    else:
        durations = [None] * (m - 1)
    if lower is not None or upper is not None:
        lo, up = _limit_arrays(lower, upper, n, names)
        for r in range(m):
            check_position_limits(pts[r], lo, up, names, f'point {r}')
    # Validate shared arguments once, with axis names.
    _sync_mode(sync)
    if profile != JERK_PROFILE:
        shape_factor(profile)
    _per_axis('max_velocity', max_velocity, n, names)
    segments = []
    for j in range(m - 1):
        try:
            seg = plan_ptp(pts[j], pts[j + 1], max_velocity, max_acceleration, profile, sync,
                           velocity_scaling=velocity_scaling,
                           acceleration_scaling=acceleration_scaling,
                           duration=durations[j], min_duration=min_duration,
                           joint_names=names, max_deceleration=max_deceleration,
                           min_ramp_time=min_ramp_time, max_jerk=max_jerk)
        except InfeasibleTimingError as err:
            raise InfeasibleTimingError(f'segment {j} (point {j} -> point {j + 1}): {err}',
                                        minimum_duration=err.minimum_duration) from None
        except InvalidInputError as err:
            raise InvalidInputError(f'segment {j} (point {j} -> point {j + 1}): {err}') \
                from None
        segments.append(seg)
    return PTPSequence(pts, segments, names)
