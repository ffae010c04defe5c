"""One-dimensional motion profiles: trapezoid (square-wave acceleration) and sine-squared.

Both profiles move a path parameter ``s`` from 0 to ``distance`` (signed) with zero velocity
at both ends, in three phases (lecture notation):

- ``0 <= t < t_a``: acceleration (``t_a = accel_time``);
- ``t_a <= t <= t_v``: constant velocity (``t_v = decel_start``; empty in the time-optimal
  triangular / pure-sine case where the maximum velocity is never reached);
- ``t_v < t <= t_e``: deceleration (``t_e = duration``, ``decel_time = t_e - t_v``).

Trapezoid: ``a = +-a_max`` in the ramps, ``t_a = v / a_max``. Sine-squared:
``a(t) = a_max sin^2(pi t / t_a)``, ``t_a = 2 v / a_max`` and
``s(t) = a_max (t^2 / 4 + t_a^2 / (8 pi^2) (cos(2 pi t / t_a) - 1))`` (``8 pi^2``, not the
lecture's ``8 pi``: doc/errata.md, "Sine profile position"). In both, a ramp to
velocity ``v`` covers ``v t_a / 2``, so the two profiles share one set of timing formulas
with a shape factor ``k`` (1 for the trapezoid, 2 for the sine): ``t_a = k v / a_max``,
``t_d = k v / d_max`` (``d_max`` the deceleration limit, ``a_max`` by default) and, with
``c = k (1 / a_max + 1 / d_max) / 2``:

- time-optimal: ``v = v_max`` if ``|s_e| >= c v_max^2``, else ``v = sqrt(|s_e| / c)``
  (``sqrt(a s_e)`` for the trapezoid, ``sqrt(a s_e / 2)`` for the sine);
  ``t_e = |s_e| / v + (t_a + t_d) / 2``;
- stretched to a duration ``T`` (synchronous PTP): the smaller root of
  ``c v^2 - T v + |s_e| = 0``, i.e. ``v = 2 |s_e| / (T + sqrt(T^2 - 4 c |s_e|))``, which is the
  slide's ``a t_e / 2 - sqrt(a^2 t_e^2 / 4 - s_e a)`` (trapezoid) and
  ``a t_e / 4 - sqrt((a^2 t_e^2 - 8 s_e a) / 16)`` (sine) for symmetric limits. The ramps
  keep the full acceleration; only the cruise velocity drops. With ``min_ramp_time`` (the
  planners pass their sampling period) a stretched ramp that would be shorter than that
  gets a lower acceleration instead and lasts ``min_ramp_time`` (:func:`min_ramp_timing`).

Peak values (``peak_velocity``, ``peak_acceleration``, ``peak_deceleration``) are magnitudes
(>= 0); ``direction`` is the sign of ``distance`` and ``sample`` returns signed values.
Sampling is clamped: before 0 the axis rests at 0, from ``t_e`` on it rests at ``distance``
(velocity and acceleration 0 there; inside, accelerations are right-continuous, so a
trapezoid has ``a(0) = +a_max``). The sampling formulas are compiled kernels
(:mod:`cp_ptp_planner.core.profile_kernels`; :func:`sample_axis` is the one-axis kernel).
"""

import math

import numpy as np

from cp_ptp_planner.core.errors import InfeasibleTimingError, InvalidInputError
# The one-axis timing is compiled (the multi-axis planner's kernel inlines it); these names
# are its public API here.
from cp_ptp_planner.core.profile_kernels import (axis_table, decel_start,  # noqa: F401
                                                 MIN_DISTANCE, min_ramp_axis, sample_axes,
                                                 sample_axis, stretched_axis,
                                                 time_optimal_axis)

PROFILE_KINDS = ('trapezoid', 'sine')

# Shape factor k: t_a = k * v / a_max.
_SHAPE = {'trapezoid': 1.0, 'sine': 2.0}

# Relative slack accepted when a requested duration is (numerically) the minimum.
_DURATION_RTOL = 1e-9


def checked_seconds(value, name, hint=''):
    """Return ``value`` (anything ``float()`` takes) as seconds: finite and >= 0.

    :param name: the argument's name for the error.
    :param hint: appended to the error of a NaN, Inf or negative value, e.g. what 0 means.
    :raises InvalidInputError: not a number, NaN, Inf or negative.
    """
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f'{name} must be a number of seconds, got {value!r}') from None
    if not math.isfinite(seconds) or seconds < 0.0:
        raise InvalidInputError(f'{name} is {seconds}; it must be finite and >= 0 s{hint}')
    return seconds


def checked_duration(duration, t_opt, what, limits):
    """Validate a requested profile duration against the time-optimal one.

    :param duration: the requested duration (anything ``float()`` takes).
    :param t_opt: the time-optimal duration, s.
    :param what: the profile in words for the error, e.g. ``'a sine profile over 0.5'``.
    :param limits: its limits in words, e.g. ``'max_velocity 1, max_acceleration 2'``.
    :returns: the duration, s (at least ``t_opt`` up to rounding).
    :raises InvalidInputError: not a finite number >= 0.
    :raises InfeasibleTimingError: shorter than ``t_opt`` (``minimum_duration`` set).
    """
    T = checked_seconds(duration, 'duration')
    if T < t_opt * (1.0 - _DURATION_RTOL):
        raise InfeasibleTimingError(
            f'{what} cannot take only {T:g} s with {limits}: it needs at least {t_opt:.6g} s; '
            f'ask for a duration >= {t_opt:.6g} s', minimum_duration=t_opt)
    return T


def planned_distance(distance):
    """``distance`` (float or array) with subnormal entries replaced by a signed zero."""
    d = np.asarray(distance, dtype=float)
    return np.where(np.abs(d) < MIN_DISTANCE, np.copysign(0.0, d), d)


def shape_factor(kind):
    """Return ``k`` with ``t_a = k v / a_max``: 1 for the trapezoid, 2 for the sine profile.

    :param kind: ``'trapezoid'`` or ``'sine'``.
    :returns: the shape factor as a float.
    :raises InvalidInputError: for an unknown kind.
    """
    try:
        return _SHAPE[kind]
    except (KeyError, TypeError):
        raise InvalidInputError(
            f'unknown profile {kind!r}; use one of {", ".join(PROFILE_KINDS)}') from None


def check_positive(name, value):
    """Return ``value`` as a float, or raise naming ``name`` unless it is finite and > 0.

    :raises InvalidInputError: not a number, not finite, or not positive.
    """
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(value) or value <= 0.0:
        raise InvalidInputError(f'{name} is {value}; it must be positive and finite')
    return value


class Profile:
    """A closed-form 1-D profile from 0 to ``distance``; build it with :func:`make_profile`.

    Attributes (read-only): ``kind``, ``distance`` (signed), ``direction`` (-1, 0 or 1),
    ``duration`` (t_e), ``accel_time`` (t_a), ``decel_start`` (t_v), ``decel_time``
    (t_e - t_v), ``peak_velocity``, ``peak_acceleration``, ``peak_deceleration``
    (magnitudes actually reached), ``max_velocity``, ``max_acceleration``,
    ``max_deceleration`` (the limits it was planned with, ``None`` when built from phase
    times), ``minimum_duration`` (the time-optimal duration under those limits).
    """

    __slots__ = ('kind', 'distance', 'direction', 'duration', 'accel_time', 'decel_start',
                 'decel_time', 'peak_velocity', 'peak_acceleration', 'peak_deceleration',
                 'max_velocity', 'max_acceleration', 'max_deceleration', 'minimum_duration')

    def __init__(self, kind, distance, accel_time, decel_start, duration, *,
                 max_velocity=None, max_acceleration=None, max_deceleration=None,
                 minimum_duration=None):
        """Build from phase times; the peak values follow from the distance.

        With ``t_d = duration - decel_start``: ``v = |distance| / (t_e - (t_a + t_d) / 2)``,
        peak acceleration ``k v / t_a`` and peak deceleration ``k v / t_d``. Prefer
        :func:`make_profile` (from limits) or :meth:`from_phase_times` (checked).
        """
        k = shape_factor(kind)
        self.kind = kind
        self.distance = float(distance)
        self.direction = float(np.sign(self.distance))
        self.duration = float(duration)
        self.accel_time = float(accel_time)
        self.decel_start = float(decel_start)
        self.decel_time = self.duration - self.decel_start
        mag = abs(self.distance)
        if mag == 0.0 or self.accel_time <= 0.0 or self.decel_time <= 0.0:
            # (A distance so small that its ramps underflow to 0 s counts as still.)
            v = a = d = 0.0
        else:
            v = mag / (self.duration - 0.5 * (self.accel_time + self.decel_time))
            a = k * v / self.accel_time
            d = k * v / self.decel_time
        self.peak_velocity = v
        self.peak_acceleration = a
        self.peak_deceleration = d
        self.max_velocity = max_velocity
        self.max_acceleration = max_acceleration
        self.max_deceleration = max_deceleration
        self.minimum_duration = (self.duration if minimum_duration is None
                                 else float(minimum_duration))

    @classmethod
    def from_phase_times(cls, kind, distance, accel_time, decel_start, duration):
        """Build a profile with given phase times (fully synchronous PTP uses this).

        :param kind: ``'trapezoid'`` or ``'sine'``.
        :param distance: signed distance.
        :param accel_time: t_a > 0 (any value >= 0 for a zero distance).
        :param decel_start: t_v with ``t_a <= t_v < t_e``.
        :param duration: t_e.
        :returns: the :class:`Profile`; its peak values follow from the times.
        :raises InvalidInputError: for NaN or inconsistent times.
        """
        shape_factor(kind)
        vals = [float(x) for x in (distance, accel_time, decel_start, duration)]
        if not all(math.isfinite(x) for x in vals):
            raise InvalidInputError(f'phase times and distance must be finite, got {vals}')
        distance, t_a, t_v, t_e = vals
        if distance != 0.0 and not 0.0 < t_a <= t_v < t_e:
            raise InvalidInputError(
                f'phase times must satisfy 0 < t_a <= t_v < t_e, got t_a={t_a}, t_v={t_v}, '
                f't_e={t_e}')
        if distance == 0.0 and not 0.0 <= t_a <= t_v <= t_e:
            raise InvalidInputError(
                f'phase times must satisfy 0 <= t_a <= t_v <= t_e, got t_a={t_a}, t_v={t_v}, '
                f't_e={t_e}')
        return cls(kind, distance, t_a, t_v, t_e)

    @property
    def cruise_time(self):
        """Duration of the constant-velocity phase, ``t_v - t_a`` (0 when triangular)."""
        return self.decel_start - self.accel_time

    def sample(self, t):
        """Position, velocity and acceleration at ``t`` (float or array), clamped.

        :param t: seconds from the start of the profile.
        :returns: ``(s, v, a)``: floats for a float ``t``, arrays of ``t``'s shape otherwise.
        """
        sgn = self.direction
        if isinstance(t, (float, int)):
            return sample_axis(self.kind == 'sine', float(t), self.distance, self.accel_time,
                               self.decel_start, self.duration, sgn * self.peak_velocity,
                               sgn * self.peak_acceleration, sgn * self.peak_deceleration)
        tt = np.asarray(t, dtype=float)
        rows = axis_table(0.0, self.distance, self.distance, self.accel_time,
                          self.decel_start, self.duration, sgn * self.peak_velocity,
                          sgn * self.peak_acceleration, sgn * self.peak_deceleration)
        out = np.empty((3, tt.size, 1))
        sample_axes(self.kind == 'sine', False, np.ascontiguousarray(tt.reshape(-1)), rows,
                    rows[0], out)
        if tt.ndim == 0:
            return tuple(float(x) for x in out[:, 0, 0])
        return tuple(x.reshape(tt.shape) for x in out)

    def __repr__(self):
        return (f'Profile({self.kind!r}, distance={self.distance:g}, t_a={self.accel_time:g},'
                f' t_v={self.decel_start:g}, t_e={self.duration:g}, '
                f'v={self.peak_velocity:g})')


def time_optimal_timing(k, distance, max_velocity, max_acceleration, max_deceleration):
    """Velocity and phase durations of the time-optimal profile (works on numpy arrays).

    :param k: shape factor (see :func:`shape_factor`).
    :param distance: distance magnitude(s) >= 0.
    :returns: ``(v, t_a, t_d, t_e)``.
    """
    c = 0.5 * k * (1.0 / max_acceleration + 1.0 / max_deceleration)
    v = np.minimum(max_velocity, np.sqrt(distance / c))
    safe_v = np.where(v > 0.0, v, 1.0)
    t_a = k * v / max_acceleration
    t_d = k * v / max_deceleration
    t_e = np.where(v > 0.0, distance / safe_v + 0.5 * (t_a + t_d), 0.0)
    return v, t_a, t_d, t_e


def stretched_timing(k, distance, duration, max_velocity, max_acceleration,
                     max_deceleration):
    """Velocity and phases of the profile stretched to ``duration`` (numpy arrays too).

    The caller guarantees ``duration`` >= the time-optimal duration (up to rounding).
    Keeps the ramps at full acceleration and lowers the cruise velocity: the smaller root
    of ``c v^2 - T v + s = 0`` (the discriminant is clamped at 0, so the root is
    real at the time-optimal duration itself).

    :returns: ``(v, t_a, t_d)``; the cruise phase is ``duration - t_a - t_d``.
    """
    c = 0.5 * k * (1.0 / max_acceleration + 1.0 / max_deceleration)
    disc = np.maximum(duration * duration - 4.0 * c * distance, 0.0)
    denom = duration + np.sqrt(disc)
    v = np.where(distance > 0.0, 2.0 * distance / np.where(denom > 0.0, denom, 1.0), 0.0)
    v = np.minimum(v, max_velocity)
    t_a = k * v / max_acceleration
    t_d = k * v / max_deceleration
    # Rounding: keep t_a + t_d <= duration (the unused branch may divide by ~0).
    total = t_a + t_d
    with np.errstate(over='ignore', divide='ignore', invalid='ignore'):
        scale = np.where(total > duration, duration / total, 1.0)
    return v, t_a * scale, t_d * scale


def min_ramp_timing(k, distance, duration, max_velocity, max_acceleration,
                    max_deceleration, min_ramp_time):
    """Stretched timing whose ramps last at least ``min_ramp_time`` (numpy arrays too).

    The lecture's stretch (:func:`stretched_timing`) keeps the full ramp accelerations and
    lowers the velocity, so a short distance stretched to a long duration ramps for
    microseconds: a controller that holds each setpoint for a sampling period would apply
    that full acceleration for the whole period. Here a ramp lasts
    ``t_x(v) = max(k v / x_max, floor_x)`` (``x`` the acceleration or the deceleration):
    the full acceleration while that ramp lasts at least ``floor_x``, else the lower
    acceleration ``k v / floor_x`` (``v / floor_x`` for the trapezoid, ``2 v / floor_x``
    for the sine, whose peak is ``2 v / t_a``). The velocity is the smallest root of
    ``v (T - (t_a(v) + t_d(v)) / 2) = s``; with both ramps at their floor that is
    ``v = s / (T - (floor_a + floor_d) / 2)``, with one at its floor a quadratic like the
    lecture's, with neither the lecture's own root. So the duration is ``T`` exactly and
    the velocity and both accelerations stay within their limits.

    ``floor_x = min(min_ramp_time, sigma_x W)``: ``W = min(T, 2 (T - s / v_max))`` is the
    longest total ramp time the duration leaves, ``sigma_a = d_max / (a_max + d_max)`` and
    ``sigma_d = a_max / (a_max + d_max)`` share it like the time-optimal profile does, so
    a motion shorter than two ramps still gets ramps as long as it can hold (and never
    shorter than the time-optimal ones).

    :param k: shape factor (see :func:`shape_factor`).
    :param distance: distance magnitude(s) >= 0.
    :param duration: ``T`` >= the time-optimal duration (up to rounding).
    :param min_ramp_time: the shortest wanted ramp, s (> 0; e.g. the sampling period).
    :returns: ``(v, t_a, t_d)``; the cruise phase is ``duration - t_a - t_d``.
    """
    s = np.asarray(distance, dtype=float)
    T = np.asarray(duration, dtype=float)
    a = np.asarray(max_acceleration, dtype=float)
    d = np.asarray(max_deceleration, dtype=float)
    v_max = np.asarray(max_velocity, dtype=float)
    W = np.maximum(np.minimum(T, 2.0 * (T - s / v_max)), 0.0)
    floor_a = np.minimum(min_ramp_time, W * d / (a + d))
    floor_d = np.minimum(min_ramp_time, W * a / (a + d))
    # The ramp time t_x(v) leaves its floor at v = x_max floor_x / k (breakpoints).
    brk_a, brk_d = a * floor_a / k, d * floor_d / k
    low, high = np.minimum(brk_a, brk_d), np.maximum(brk_a, brk_d)

    def smaller_root(quad, lin, real=False):
        # Smaller root of quad v^2 - lin v + s = 0, cancellation free (quad = 0 gives
        # s / lin); inf when there is none, unless real: the discriminant is then clamped
        # at 0 (the lecture's root at the time-optimal duration itself).
        disc = lin * lin - 4.0 * quad * s
        denom = lin + np.sqrt(np.maximum(disc, 0.0))
        root = 2.0 * s / np.where(denom > 0.0, denom, 1.0)
        return np.where(((disc >= 0.0) | real) & (lin > 0.0), root, np.inf)

    # Both ramps at their floor: linear in v.
    v1 = smaller_root(0.0, T - 0.5 * (floor_a + floor_d))
    # The ramp with the lower breakpoint at full acceleration, the other at its floor.
    a_first = brk_a <= brk_d
    v2 = smaller_root(0.5 * k / np.where(a_first, a, d),
                      T - 0.5 * np.where(a_first, floor_d, floor_a))
    # Both at full acceleration: the lecture's quadratic.
    v3 = smaller_root(0.5 * k * (1.0 / a + 1.0 / d), T, real=True)
    v = np.where(v1 <= low, v1, np.where(v2 <= high, v2, v3))
    v = np.where(s > 0.0, np.minimum(v, v_max), 0.0)
    t_a = np.where(s > 0.0, np.maximum(k * v / a, floor_a), 0.0)
    t_d = np.where(s > 0.0, np.maximum(k * v / d, floor_d), 0.0)
    # Rounding: keep t_a + t_d <= duration.
    total = t_a + t_d
    scale = np.where(total > T, T / np.where(total > 0.0, total, 1.0), 1.0)
    return v, t_a * scale, t_d * scale


def check_min_ramp_time(value):
    """Return ``value`` as a float after checking it is a finite number >= 0 (seconds).

    :raises InvalidInputError: NaN, Inf, negative or not a number.
    """
    return checked_seconds(value, 'min_ramp_time',
                           ' (e.g. the sampling period, or 0 for no minimum)')


def make_profile(kind, distance, max_velocity, max_acceleration, *, max_deceleration=None,
                 duration=None, min_ramp_time=0.0, max_jerk=None):
    """Plan a 1-D profile over ``distance`` within the limits.

    :param kind: ``'trapezoid'`` (square-wave acceleration), ``'sine'`` (sine-squared) or
        ``'jerk'`` (the jerk-limited double-S of :mod:`cp_ptp_planner.core.double_s`).
    :param distance: signed distance (m or rad); negative gives negative s, v, a.
    :param max_velocity: velocity limit > 0.
    :param max_acceleration: acceleration limit > 0 (used while speeding up).
    :param max_deceleration: deceleration limit > 0 while slowing down; default
        ``max_acceleration``.
    :param duration: ``None`` for the time-optimal profile; a time ``T`` to stretch the
        profile to exactly ``T`` (lower cruise velocity, same ramp accelerations).
    :param min_ramp_time: shortest ramp of a stretched profile, s (>= 0; planners pass
        their sampling period). A stretched ramp that would be shorter gets a lower
        acceleration and lasts this long (see :func:`min_ramp_timing`); 0 keeps the full
        accelerations however short the ramps. The time-optimal profile is never changed.
        ``'jerk'`` checks it and ignores it: its ramps start and end at zero acceleration
        (see doc/jerk_profile.md).
    :param max_jerk: jerk limit > 0, needed by (and only used by) ``'jerk'``.
    :returns: a :class:`Profile` (a ``JerkProfile`` for ``'jerk'``).
    :raises InvalidInputError: for an unknown kind, NaN/Inf or non-positive limits.
    :raises InfeasibleTimingError: if ``duration`` is shorter than the time-optimal
        duration (``minimum_duration`` set on the error).
    """
    if kind == 'jerk':
        from cp_ptp_planner.core.double_s import make_jerk_profile
        check_min_ramp_time(min_ramp_time)
        if max_deceleration is not None and max_deceleration != max_acceleration:
            raise InvalidInputError("the 'jerk' profile is symmetric: leave max_deceleration "
                                    'out or make it equal to max_acceleration')
        return make_jerk_profile(distance, max_velocity, max_acceleration, max_jerk, duration)
    k = shape_factor(kind)
    try:
        dist = float(distance)
    except (TypeError, ValueError):
        raise InvalidInputError(f'distance must be a number, got {distance!r}') from None
    if not math.isfinite(dist):
        raise InvalidInputError(f'distance is {dist}; it must be finite')
    tau = check_min_ramp_time(min_ramp_time)
    v_max = check_positive('max_velocity', max_velocity)
    a_max = check_positive('max_acceleration', max_acceleration)
    d_max = a_max if max_deceleration is None else check_positive(
        'max_deceleration', max_deceleration)
    dist = float(planned_distance(dist))
    mag = abs(dist)
    v, t_a, t_d, t_opt = time_optimal_axis(k, mag, v_max, a_max, d_max)
    limits = {'max_velocity': v_max, 'max_acceleration': a_max, 'max_deceleration': d_max,
              'minimum_duration': t_opt}
    if duration is None:
        return Profile(kind, dist, t_a, decel_start(t_a, t_d, t_opt), t_opt, **limits)
    T = checked_duration(duration, t_opt, f'a {kind} profile over {dist:g}',
                         f'max_velocity {v_max:g}, max_acceleration {a_max:g}, '
                         f'max_deceleration {d_max:g}')
    if mag == 0.0:
        return Profile(kind, dist, 0.0, T, T, **limits)
    T = max(T, t_opt)
    if T == t_opt:
        return Profile(kind, dist, t_a, decel_start(t_a, t_d, t_opt), t_opt, **limits)
    if tau > 0.0:
        v, t_a, t_d = min_ramp_axis(k, mag, T, v_max, a_max, d_max, tau)
    else:
        v, t_a, t_d = stretched_axis(k, mag, T, v_max, a_max, d_max)
    return Profile(kind, dist, t_a, decel_start(t_a, t_d, T), T, **limits)
