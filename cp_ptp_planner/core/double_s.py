"""Jerk-limited rest-to-rest motion: the seven-segment double-S profile.

The double-S (trapezoidal acceleration) profile moves ``s`` from 0 to ``h`` with zero
velocity and acceleration at both ends, within a velocity limit ``v_max``, an acceleration
limit ``a_max`` and a jerk limit ``j_max`` (Biagiotti and Melchiorri, *Trajectory Planning
for Automatic Machines and Robots*, section 3.4). Its acceleration phase of length ``t_a``
has three segments: jerk ``+j`` for ``t_j``, constant acceleration ``a_lim = j t_j`` for
``t_a - 2 t_j``, jerk ``-j`` for ``t_j``; then the velocity ``v_lim`` is held for ``t_v``, and
the deceleration phase is the acceleration phase mirrored in time. So ``t_e = 2 t_a + t_v``,
``v_lim = a_lim (t_a - t_j)`` and ``h = v_lim (t_a + t_v)``.

Everything follows from the cruise velocity ``v``: the fastest ramp from rest to ``v`` under
``a_max`` and ``j_max`` has

- ``t_j = sqrt(v / j_max)``, ``t_a = 2 t_j`` if ``v < a_max^2 / j_max`` (``a_max`` not
  reached: the acceleration is a triangle of height ``sqrt(v j_max)``);
- ``t_j = a_max / j_max``, ``t_a = t_j + v / a_max`` otherwise,

and the motion takes ``t_e(v) = h / v + t_a(v)`` with the cruise ``t_v = h / v - t_a(v) >= 0``.
``t_e`` falls strictly as ``v`` grows on the feasible range (``v t_a(v) <= h``), so:

- the time-optimal profile cruises at ``v* = min(v_max, v_h)``, with ``v_h`` the velocity
  whose two ramps alone cover ``h``: ``v_h = (h / 2)^(2/3) j^(1/3)`` (acceleration limit not
  reached, ``h < 2 a^3 / j^2``) or ``v_h = 2 h / (a / j + sqrt(a^2 / j^2 + 4 h / a))``;
- a longer duration ``T`` is met by the unique ``v <= v*`` with ``t_e(v) = T`` (ramps at
  the full jerk, lower cruise velocity): ``v^2 / a - (T - a / j) v + h = 0`` (smaller root)
  while the acceleration limit is still reached, and otherwise the cubic in ``w = sqrt(v)``
  ``2 w^3 / sqrt(j) - T w^2 + h = 0``, solved in closed (trigonometric) form.

Known values (by hand from the cases above): ``h = 1, v = a = j = 1`` gives
``t_e = 4 (1 / 2)^(1/3) = 3.174802 s``; ``h = 10, v = 2, a = 3, j = 10`` gives
``t_j = 0.3``, ``t_a = 0.966667``, ``t_e = 5.966667 s``.

Distances below the smallest normal float are planned as no motion (see
:func:`cp_ptp_planner.core.profiles.planned_distance`); the closed forms use cube roots and
square roots of ``h``, so distances down to 1e-300 keep their relative precision.
"""

import math

import numpy as np

from cp_ptp_planner.core.errors import InvalidInputError
# The one-axis timing is compiled (the multi-axis planner's kernel inlines it): these names
# are its public API here, the vectorised functions' one-axis forms (the same floats).
from cp_ptp_planner.core.profile_kernels import (  # noqa: F401
    double_s_stretched_axis as stretched_axis, double_s_table,
    double_s_time_optimal_axis as time_optimal_axis, sample_double_s_axes,
    sample_double_s_axis as double_s_axis)
from cp_ptp_planner.core.profiles import check_positive, checked_duration, planned_distance

#: The name of this profile in ``make_profile`` and ``plan_ptp``.
JERK_PROFILE = 'jerk'

_SQRT3 = math.sqrt(3.0)


def ramp_times(velocity, max_acceleration, max_jerk):
    """Jerk time and ramp time of the fastest ramp from rest to ``velocity`` (arrays too).

    :param velocity: cruise velocity magnitude(s) >= 0.
    :param max_acceleration: acceleration limit(s) > 0.
    :param max_jerk: jerk limit(s) > 0.
    :returns: ``(t_j, t_a)``: ``t_a = 2 t_j`` while the acceleration limit is not reached.
    """
    v = np.asarray(velocity, dtype=float)
    t_j = np.minimum(np.sqrt(v / max_jerk), max_acceleration / max_jerk)
    # t_a = t_j + v / a_lim with a_lim = j t_j; for the triangle (t_j = sqrt(v / j)) this is
    # exactly 2 t_j, written so that a zero velocity gives 0 and not 0 / 0.
    tri = t_j * t_j * max_jerk >= v
    safe = np.where(t_j > 0.0, t_j, 1.0)
    t_a = np.where(tri, 2.0 * t_j, t_j + v / (max_jerk * safe))
    return t_j, t_a


def _libm(function, x):
    """Apply ``function`` of :mod:`math` to ``x`` (float or array) element by element.

    For ``math.cbrt``, ``math.asin`` and ``math.sin``: the C library's, as the compiled
    per-axis kernels of :mod:`~cp_ptp_planner.core.profile_kernels` call them, so these
    array functions give the same floats as those. numpy's own ``cbrt`` and ``arcsin``
    (numpy 2.4.6 here) differ from them in the last bit for some arguments: ``cbrt(2.0)``
    1.2599210498948732 against 1.2599210498948734, ``arcsin`` at about 8 % of the values
    in [0, 1] of an array (not of a single float).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 0:
        return function(float(x))
    return np.fromiter(map(function, x.ravel()), float, x.size).reshape(x.shape)


def peak_velocity(distance, max_velocity, max_acceleration, max_jerk):
    """Cruise velocity of the time-optimal profile, ``min(v_max, v_h)`` (arrays too).

    :param distance: distance magnitude(s) >= 0.
    :returns: the velocity (0 for a zero distance).
    """
    h = np.asarray(distance, dtype=float)
    a, j = max_acceleration, max_jerk
    r = a / j
    # Acceleration limit reached: v^2 / a + (a / j) v - h = 0, the positive root (stable).
    v_acc = 2.0 * h / (r + np.sqrt(r * r + 4.0 * h / a))
    # Not reached: 2 v^(3/2) / sqrt(j) = h, i.e. v = (h / 2)^(2/3) j^(1/3).
    c = _libm(math.cbrt, 0.5 * h)
    v_tri = c * c * _libm(math.cbrt, j)
    v_h = np.where(h >= 2.0 * a * r * r, v_acc, v_tri)
    return np.minimum(max_velocity, v_h)


def time_optimal_timing(distance, max_velocity, max_acceleration, max_jerk):
    """Phase times of the time-optimal double-S (works on numpy arrays).

    :param distance: distance magnitude(s) >= 0.
    :returns: ``(v, t_j, t_a, t_v, t_e)``: cruise velocity, jerk time, ramp time, cruise
        time and duration (all 0 for a zero distance).
    """
    h = np.asarray(distance, dtype=float)
    v = peak_velocity(h, max_velocity, max_acceleration, max_jerk)
    t_j, t_a = ramp_times(v, max_acceleration, max_jerk)
    moving = v > 0.0
    safe_v = np.where(moving, v, 1.0)
    # The cruise exists only when the velocity limit is what stops the ramps.
    t_v = np.where(moving & (v >= max_velocity), np.maximum(h / safe_v - t_a, 0.0), 0.0)
    t_e = 2.0 * t_a + t_v
    return v, t_j, t_a, t_v, t_e


def stretched_velocity(distance, duration, max_velocity, max_acceleration, max_jerk,
                       optimal_velocity=None):
    """Cruise velocity of the double-S that takes exactly ``duration`` (arrays too).

    The caller guarantees ``duration`` >= the time-optimal duration (up to rounding); the
    result is then the unique ``v <= v*`` with ``h / v + t_a(v) = duration``.

    :param distance: distance magnitude(s) >= 0.
    :param duration: the duration(s) ``T`` > 0.
    :param optimal_velocity: :func:`peak_velocity` of the same arguments when the caller
        has it (else computed here).
    :returns: the velocity (0 for a zero distance).
    """
    h = np.asarray(distance, dtype=float)
    T = np.asarray(duration, dtype=float)
    a, j = max_acceleration, max_jerk
    v_opt = (peak_velocity(h, max_velocity, a, j) if optimal_velocity is None
             else optimal_velocity)
    r = a / j
    v_c = a * r                                    # acceleration limit first reached here
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        t_c = h / v_c + 2.0 * r                    # duration when cruising at v_c
        # Acceleration limit reached: v^2 / a - B v + h = 0, smaller root (stable form).
        b = T - r
        disc = np.maximum(b * b - 4.0 * h / a, 0.0)
        v_acc = 2.0 * h / (b + np.sqrt(disc))
        # Not reached: w^3 - p w^2 + q = 0 with w = sqrt(v), p = T sqrt(j) / 2 and
        # q = h sqrt(j) / 2. With cos(theta) = 1 - eps, eps = 27 q / (2 p^3) = 54 h / (j T^3),
        # the smaller positive root is w = p / 3 (1 + 2 cos(theta / 3 - 2 pi / 3))
        # = p / 3 (2 sin^2(phi / 2) + sqrt(3) sin(phi)), phi = theta / 3, which keeps its
        # relative precision when the motion is stretched far (phi -> 0).
        eps = 54.0 * h / (j * T * T * T)
        theta = 2.0 * _libm(math.asin, np.sqrt(np.minimum(0.5 * eps, 1.0)))
        phi = theta / 3.0
        half = _libm(math.sin, 0.5 * phi)
        w = (T * np.sqrt(j) / 6.0) * (2.0 * half * half + _SQRT3 * _libm(math.sin, phi))
        v_tri = w * w
    v = np.where((v_opt > v_c) & (T <= t_c), v_acc, v_tri)
    v = np.where(h > 0.0, np.minimum(v, v_opt), 0.0)
    return np.where(np.isfinite(v), v, 0.0)


def stretched_timing(distance, duration, max_velocity, max_acceleration, max_jerk,
                     optimal_velocity=None):
    """Phase times of the double-S stretched to ``duration`` (numpy arrays too).

    ``optimal_velocity``: as for :func:`stretched_velocity`.

    :returns: ``(v, t_j, t_a, t_v)`` with ``2 t_a + t_v = duration`` (``t_a`` capped at
        half the duration against rounding).
    """
    T = np.asarray(duration, dtype=float)
    v = stretched_velocity(distance, T, max_velocity, max_acceleration, max_jerk,
                           optimal_velocity)
    t_j, t_a = ramp_times(v, max_acceleration, max_jerk)
    t_a_cap = np.minimum(t_a, 0.5 * T)
    t_j = np.minimum(t_j, 0.5 * t_a_cap)
    t_v = np.maximum(T - 2.0 * t_a_cap, 0.0)
    return v, t_j, t_a_cap, t_v


def sample_double_s_axis(t, distance, jerk, jerk_time, accel_time, duration,
                         with_jerk=False):
    """One double-S axis at one time, clamped: the compiled one-axis formula.

    :func:`cp_ptp_planner.core.profile_kernels.sample_double_s_axis`, which the
    multi-axis kernels evaluate for every axis and time (the same values).

    :param t: time in seconds (float).
    :param distance: signed distance; ``jerk`` signed; ``jerk_time`` ``t_j``,
        ``accel_time`` ``t_a``, ``duration`` ``t_e`` (peak acceleration ``jerk * t_j``,
        cruise velocity ``jerk * t_j * (t_a - t_j)``).
    :param with_jerk: also return the jerk.
    :returns: ``(s, v, a)``, or ``(s, v, a, jerk)`` with ``with_jerk``, as floats; at rest
        (0 or ``distance``, no velocity, acceleration or jerk) before 0 and from
        ``duration`` on.
    """
    out = double_s_axis(float(t), distance, jerk, jerk_time, accel_time, duration)
    return out if with_jerk else out[:3]


class JerkProfile:
    """A double-S profile from 0 to ``distance``; build it with :func:`make_jerk_profile`.

    The same protocol as :class:`cp_ptp_planner.core.profiles.Profile`; attributes
    (read-only): ``kind`` (``'jerk'``), ``distance`` (signed), ``direction`` (-1, 0 or 1),
    ``duration`` (t_e), ``accel_time`` (t_a), ``decel_start`` (t_e - t_a), ``decel_time``
    (t_a), ``jerk_time`` (t_j, each of the four jerk segments), ``cruise_time``,
    ``peak_velocity``, ``peak_acceleration``, ``peak_deceleration``, ``peak_jerk``
    (magnitudes reached), ``max_velocity``, ``max_acceleration``, ``max_deceleration``,
    ``max_jerk`` (the limits), ``minimum_duration`` (the time-optimal duration).
    """

    __slots__ = ('kind', 'distance', 'direction', 'duration', 'accel_time', 'decel_start',
                 'decel_time', 'jerk_time', 'peak_velocity', 'peak_acceleration',
                 'peak_deceleration', 'peak_jerk', 'max_velocity', 'max_acceleration',
                 'max_deceleration', 'max_jerk', 'minimum_duration')

    def __init__(self, distance, jerk_time, accel_time, duration, jerk, *, max_velocity=None,
                 max_acceleration=None, max_jerk=None, minimum_duration=None):
        """Build from phase times and the jerk magnitude (``make_jerk_profile`` does this)."""
        self.kind = JERK_PROFILE
        self.distance = float(distance)
        self.direction = float(np.sign(self.distance))
        self.duration = float(duration)
        moving = self.distance != 0.0 and accel_time > 0.0
        self.jerk_time = float(jerk_time) if moving else 0.0
        self.accel_time = float(accel_time) if moving else 0.0
        self.decel_start = self.duration - self.accel_time
        self.decel_time = self.accel_time
        self.peak_jerk = float(jerk) if moving else 0.0
        self.peak_acceleration = self.peak_jerk * self.jerk_time
        self.peak_deceleration = self.peak_acceleration
        self.peak_velocity = self.peak_acceleration * (self.accel_time - self.jerk_time)
        self.max_velocity = max_velocity
        self.max_acceleration = max_acceleration
        self.max_deceleration = max_acceleration
        self.max_jerk = max_jerk
        self.minimum_duration = (self.duration if minimum_duration is None
                                 else float(minimum_duration))

    @property
    def cruise_time(self):
        """Duration of the constant-velocity phase, ``t_e - 2 t_a`` (0 without cruise)."""
        return self.decel_start - self.accel_time

    def _sample(self, t, derivatives):
        jerk = self.direction * self.peak_jerk
        if isinstance(t, (float, int)):
            out = double_s_axis(float(t), self.distance, jerk, self.jerk_time,
                                self.accel_time, self.duration)
            return out[:derivatives]
        tt = np.asarray(t, dtype=float)
        rows = double_s_table(0.0, self.distance, self.distance, jerk, self.jerk_time,
                              self.accel_time, self.duration)
        out = np.empty((derivatives, tt.size, 1))
        sample_double_s_axes(False, np.ascontiguousarray(tt.reshape(-1)), rows, rows[0], out)
        if tt.ndim == 0:
            return tuple(float(x) for x in out[:, 0, 0])
        return tuple(x.reshape(tt.shape) for x in out)

    def sample(self, t):
        """Position, velocity and acceleration at ``t`` (float or array), clamped.

        :param t: seconds from the start of the profile.
        :returns: ``(s, v, a)``: floats for a float ``t``, arrays of ``t``'s shape otherwise.
        """
        return self._sample(t, 3)

    def sample_jerk(self, t):
        """Position, velocity, acceleration and jerk at ``t`` (float or array), clamped.

        The jerk is piecewise constant (``+-peak_jerk`` or 0), right-continuous (at a switch
        it is the jerk of the segment that starts there).

        :param t: seconds from the start of the profile.
        :returns: ``(s, v, a, j)``.
        """
        return self._sample(t, 4)

    def __repr__(self):
        return (f'JerkProfile(distance={self.distance:g}, t_j={self.jerk_time:g}, '
                f't_a={self.accel_time:g}, t_e={self.duration:g}, '
                f'v={self.peak_velocity:g})')


def make_jerk_profile(distance, max_velocity, max_acceleration, max_jerk, duration=None):
    """Plan a double-S profile over ``distance`` within the limits.

    :param distance: signed distance (m or rad); negative gives negative s, v, a.
    :param max_velocity: velocity limit > 0.
    :param max_acceleration: acceleration (and deceleration) limit > 0.
    :param max_jerk: jerk limit > 0.
    :param duration: ``None`` for the time-optimal profile; a time ``T`` to stretch it to
        exactly ``T`` (lower cruise velocity, ramps at the full jerk).
    :returns: a :class:`JerkProfile`.
    :raises InvalidInputError: NaN/Inf or non-positive limits, a missing ``max_jerk``.
    :raises InfeasibleTimingError: ``duration`` shorter than the time-optimal duration
        (``minimum_duration`` set on the error).
    """
    try:
        dist = float(distance)
    except (TypeError, ValueError):
        raise InvalidInputError(f'distance must be a number, got {distance!r}') from None
    if not math.isfinite(dist):
        raise InvalidInputError(f'distance is {dist}; it must be finite')
    if max_jerk is None:
        raise InvalidInputError("the 'jerk' profile needs max_jerk (a jerk limit > 0, "
                                'e.g. max_jerk=50.0 in rad/s^3 or m/s^3)')
    v_max = check_positive('max_velocity', max_velocity)
    a_max = check_positive('max_acceleration', max_acceleration)
    j_max = check_positive('max_jerk', max_jerk)
    dist = float(planned_distance(dist))
    mag = abs(dist)
    _, t_j, t_a, _, t_opt = (float(x) for x in time_optimal_timing(mag, v_max, a_max, j_max))
    limits = {'max_velocity': v_max, 'max_acceleration': a_max, 'max_jerk': j_max,
              'minimum_duration': t_opt}
    if duration is None:
        return JerkProfile(dist, t_j, t_a, t_opt, j_max, **limits)
    T = checked_duration(duration, t_opt, f'a jerk-limited profile over {dist:g}',
                         f'max_velocity {v_max:g}, max_acceleration {a_max:g}, '
                         f'max_jerk {j_max:g}')
    if mag == 0.0:
        return JerkProfile(dist, 0.0, 0.0, T, 0.0, **limits)
    if T <= t_opt:
        return JerkProfile(dist, t_j, t_a, t_opt, j_max, **limits)
    _, t_j, t_a, _ = (float(x) for x in stretched_timing(mag, T, v_max, a_max, j_max))
    return JerkProfile(dist, t_j, t_a, T, j_max, **limits)
