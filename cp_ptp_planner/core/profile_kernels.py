"""Compiled sampling of the 1-D profiles and of multi-axis PTP motions.

The trapezoid, sine-squared and double-S profiles are closed forms: at a time ``t`` each
axis is in one phase, and that phase's formula gives its position, velocity and
acceleration. Written in Python, that is a handful of float operations behind a large
per-call cost (numpy call overhead per axis and phase for the arrays, interpreter work
per axis for one float). Here they are :func:`~cp_ptp_planner.core.compiled.kernel` s:

- :func:`sample_axis` (trapezoid, sine-squared) and :func:`sample_double_s_axis`
  (double-S): one axis at one time, the phase's formula only;
- :func:`sample_axes_at` and :func:`sample_double_s_axes_at`: every axis of a motion at
  one time (a stream's tick), into a preallocated ``(3 or 4, 1, n)`` block;
- :func:`sample_axes` and :func:`sample_double_s_axes`: every axis over a whole time
  vector (sorted or not), into a preallocated ``(3 or 4, N, n)`` block.

The multi-axis kernels call the one-axis ones, so one implementation serves the tick,
the arrays and the 1-D profile objects. A motion is a table with one row per axis (built
once per trajectory, :func:`axis_table` and :func:`double_s_table`); in a fully
synchronous motion (``line``) every axis is ``start + lambda(t) s`` and the shared
progress ``lambda`` (a row of the same layout from 0 to 1) is evaluated once per time.
An axis reads its goal exactly from its own ``t_e`` on. All kernels are compiled at
import (explicit signatures) and release the GIL; IEEE semantics, so the values are those
of the same operations in Python. The sine ramps' cosine and sine are :func:`cos_sin`
(a table of the C library's values at 257 anchor angles and short Taylor series of the
offset: within 2.2e-16 of ``math.cos``/``math.sin``, a third of their time).

The planning is compiled too: :func:`plan_axes` (trapezoid, sine) and
:func:`plan_double_s_axes` (double-S) time every axis of a checked request, synchronise
and stretch them in one call, :func:`axis_rows` and :func:`double_s_rows` fill the
sampling table and the peaks; the one-axis timing kernels (:func:`time_optimal_axis`,
:func:`stretched_axis`, :func:`min_ramp_axis`, :func:`decel_start`,
:func:`double_s_time_optimal_axis`, :func:`double_s_stretched_axis`) are the public
one-axis functions of :mod:`~cp_ptp_planner.core.profiles` and
:mod:`~cp_ptp_planner.core.double_s`. They never raise: a too short duration is a status,
and ``plan_ptp`` raises its message.
"""

import math
import sys

import numpy as np

from cp_ptp_planner.core.compiled import helper, kernel

__all__ = ['axis_rows', 'axis_table', 'cos_sin', 'decel_start', 'double_s_rows',
           'double_s_stretched_axis', 'double_s_table', 'double_s_time_optimal_axis',
           'full_sync_times', 'min_ramp_axis', 'plan_axes', 'plan_double_s_axes',
           'sample_axes', 'sample_axes_at', 'sample_axis', 'sample_double_s_axes',
           'sample_double_s_axes_at', 'sample_double_s_axis', 'stretched_axis',
           'time_optimal_axis']

#: Columns of a trapezoid / sine axis row: start, goal, signed distance, t_a, t_v, t_e,
#: signed peak velocity, acceleration and deceleration.
AXIS_COLUMNS = 9
#: Columns of a double-S axis row: start, goal, signed distance, signed jerk, t_j, t_a, t_e.
DOUBLE_S_COLUMNS = 7

_TWO_PI = 2.0 * math.pi

#: The sine ramps' cosine and sine: from the nearest of ``_ANCHORS`` evenly spaced angles
#: in ``[0, 2 pi]`` (their cosines and sines from the C library, once at import) and short
#: Taylor series of the offset (at most ``pi / _ANCHORS``), by the angle-addition formulas.
_ANCHORS = 256
_ANCHOR_STEP = _TWO_PI / _ANCHORS
_ANCHOR_ANGLES = np.array([m * _ANCHOR_STEP for m in range(_ANCHORS + 1)])
_ANCHOR_COS = np.array([math.cos(x) for x in _ANCHOR_ANGLES])
_ANCHOR_SIN = np.array([math.sin(x) for x in _ANCHOR_ANGLES])
_ANCHOR_SCALE = _ANCHORS / _TWO_PI


@kernel('UniTuple(float64, 2)(float64)', inline='always')
def cos_sin(x):
    """``(cos(x), sin(x))`` of a ramp angle ``x`` in ``[0, 2 pi]`` (compiled).

    One table read and two short polynomials instead of two C library calls (together
    about 15 ns; this about 5.5 ns): with ``a`` the nearest of the 257 anchor angles
    ``m 2 pi / 256`` and ``d = x - a`` (``|d| <= pi / 256``; exact, as ``x`` and ``a`` are
    close), ``cos(x) = cos(a) cos(d) - sin(a) sin(d)`` and ``sin(x) = sin(a) cos(d) +
    cos(a) sin(d)``, with the Taylor series of ``cos(d)`` to ``d^8`` and ``sin(d)`` to
    ``d^7`` (truncation below 1e-20 for ``|d| <= pi / 128``). The anchors' values are the C
    library's, so the result is within a few ulps (absolute) of ``math.cos(x)`` and
    ``math.sin(x)`` (the tests: 1e-15; measured 2.2e-16). Outside ``[0, 2 pi]`` the nearest
    end's anchor is used, so the series stays that accurate to ``pi / 128`` past either
    end; a NaN gives NaNs.
    """
    y = x * _ANCHOR_SCALE + 0.5
    if not y > 0.0:                 # (a NaN too: d is then NaN)
        y = 0.0
    elif y > _ANCHORS:
        y = float(_ANCHORS)
    m = int(y)
    d = x - _ANCHOR_ANGLES[m]
    d2 = d * d
    cd = 1.0 + d2 * (-1.0 / 2.0 + d2 * (1.0 / 24.0 + d2 * (-1.0 / 720.0 + d2 * (
        1.0 / 40320.0))))
    sd = d * (1.0 + d2 * (-1.0 / 6.0 + d2 * (1.0 / 120.0 + d2 * (-1.0 / 5040.0))))
    ca, sa = _ANCHOR_COS[m], _ANCHOR_SIN[m]
    return ca * cd - sa * sd, sa * cd + ca * sd


@kernel('UniTuple(float64, 3)(boolean, float64, float64, float64, float64, float64, '
        'float64, float64, float64)', inline='always')
def sample_axis(sine, t, distance, t_a, t_v, t_e, velocity, acceleration, deceleration):
    """One trapezoid or sine-squared axis at time ``t``, clamped (compiled).

    :param sine: ``True`` for the sine-squared profile, ``False`` for the trapezoid.
    :param t: time in seconds.
    :param distance: signed distance; ``velocity``, ``acceleration``, ``deceleration`` the
        signed peaks; ``t_a``, ``t_v``, ``t_e`` the phase times (``t_a <= t_v <= t_e``).
    :returns: ``(s, v, a)``: at rest at 0 before 0 and at ``distance`` from ``t_e`` on;
        inside, the acceleration is right-continuous (``a(0) = acceleration``).
    """
    if t < 0.0:
        return 0.0, 0.0, 0.0
    if t >= t_e:
        return distance + 0.0, 0.0, 0.0
    tc = t      # in [0, t_e) (a NaN passes neither test and stays NaN)
    if tc < t_a:
        if sine:
            # r1 = t_a / (2 pi) = 1 / omega; (tc 2 pi) / t_a, not tc (2 pi / t_a): a
            # subnormal ramp time must not overflow.
            r1 = t_a / _TWO_PI
            x1 = tc * _TWO_PI / t_a
            c1, s1 = cos_sin(x1)
            return (acceleration * (0.25 * tc * tc + 0.5 * (c1 - 1.0) * r1 * r1),
                    acceleration * (0.5 * tc - 0.5 * s1 * r1),
                    acceleration * (0.5 - 0.5 * c1))
        return 0.5 * acceleration * tc * tc, acceleration * tc, acceleration + 0.0 * tc
    if tc > t_v:
        u = t_e - tc
        if sine:
            t_d = t_e - t_v
            r2 = t_d / _TWO_PI
            x2 = (u if u < t_d else 0.0) * _TWO_PI / (t_d if t_d > 0.0 else 1.0)
            c2, s2 = cos_sin(x2)
            return (distance - deceleration * (0.25 * u * u + 0.5 * (c2 - 1.0) * r2 * r2),
                    deceleration * (0.5 * u - 0.5 * s2 * r2),
                    -deceleration * (0.5 - 0.5 * c2))
        return distance - 0.5 * deceleration * u * u, deceleration * u, -deceleration + 0.0 * u
    return velocity * (tc - 0.5 * t_a), velocity + 0.0 * tc, 0.0


@kernel('UniTuple(float64, 4)(float64, float64, float64, float64, float64, float64)',
        inline='always')
def sample_double_s_axis(t, distance, jerk, jerk_time, accel_time, duration):
    """One double-S axis at time ``t``, clamped (compiled).

    The deceleration phase is the acceleration phase mirrored about ``duration / 2``:
    ``s(t) = h - s(t_e - t)``, so the end is exactly ``distance``.

    :param t: time in seconds.
    :param distance: signed distance ``h``; ``jerk`` the signed jerk ``J``; ``jerk_time``
        ``t_j``, ``accel_time`` ``t_a``, ``duration`` ``t_e`` (peak acceleration
        ``J t_j``, cruise velocity ``J t_j (t_a - t_j)``).
    :returns: ``(s, v, a, jerk)``: at rest (0 or ``distance``) before 0 and from
        ``duration`` on; the jerk right-continuous (+J, 0, -J up to the cruise, -J, 0, +J
        down from it).
    """
    h, J, t_j, t_a, t_e = distance, jerk, jerk_time, accel_time, duration
    if t < 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if t >= t_e:
        return h + 0.0, 0.0, 0.0, 0.0
    A = J * t_j
    V = A * (t_a - t_j)
    tc = t
    back = t_e - tc
    late = back < tc
    tau = back if late else tc      # time from the nearer end, in [0, t_e / 2]
    u = t_a - tau                   # time left in the ramp (< 0 in the cruise)
    if tau < t_j:
        tau2 = tau * tau
        s, v, a = J * tau2 * tau / 6.0, 0.5 * J * tau2, J * tau
    elif u <= t_j and u > 0.0:
        u2 = u * u
        s, v, a = V * (0.5 * t_a - u) + J * u2 * u / 6.0, V - 0.5 * J * u2, J * u
    elif u <= 0.0:
        s, v, a = V * (tau - 0.5 * t_a), V, 0.0
    else:
        s = A * ((3.0 * tau - 3.0 * t_j) * tau + t_j * t_j) / 6.0
        v, a = A * (tau - 0.5 * t_j), A
    if late:
        s, a = h - s, -a
    d = t_e - t_a
    if tc < t_j:
        jk = J
    elif tc < t_a - t_j:
        jk = 0.0
    elif tc < t_a:
        jk = -J
    elif tc < d:
        jk = 0.0
    elif tc < d + t_j:
        jk = -J
    elif tc < t_e - t_j:
        jk = 0.0
    else:
        jk = J
    return s, v, a, jk


@kernel('void(boolean, float64, int64, float64[:, ::1], float64[::1], float64[:, :, ::1])',
        inline='always')
def _line_into(sine, t, k, rows, p, out):
    """Every axis of a straight line ``start + lambda(t) s`` at ``t`` into ``out[:, k]``."""
    lam, lam_v, lam_a = sample_axis(sine, t, p[2], p[3], p[4], p[5], p[6], p[7], p[8])
    for i in range(rows.shape[0]):
        dist = rows[i, 2]
        out[0, k, i] = rows[i, 1] if t >= rows[i, 5] else rows[i, 0] + dist * lam
        out[1, k, i] = dist * lam_v
        out[2, k, i] = dist * lam_a


@kernel('void(boolean, float64, int64, float64[:, ::1], float64[:, :, ::1])',
        inline='always')
def _axes_into(sine, t, k, rows, out):
    """Every axis of ``rows`` (each on its own profile) at ``t`` into ``out[:, k]``."""
    for i in range(rows.shape[0]):
        s, v, a = sample_axis(sine, t, rows[i, 2], rows[i, 3], rows[i, 4], rows[i, 5],
                              rows[i, 6], rows[i, 7], rows[i, 8])
        out[0, k, i] = rows[i, 1] if t >= rows[i, 5] else rows[i, 0] + s
        out[1, k, i] = v
        out[2, k, i] = a


@kernel('void(boolean, boolean, float64[::1], float64[:, ::1], float64[::1], '
        'float64[:, :, ::1])')
def sample_axes(sine, line, t, rows, progress, out):
    """Every trapezoid / sine axis at every time of ``t`` into ``out`` ``(3, N, n)``.

    :param sine: ``True`` for the sine-squared profile.
    :param line: fully synchronous: every axis is ``start + lambda(t) s`` with the
        progress row ``progress`` (evaluated once per time for all axes).
    :param t: ``(N,)`` times in any order (one for a stream's tick).
    :param rows: ``(n, 9)`` axis table (:func:`axis_table`).
    :param progress: ``(9,)`` progress row (distance 1), used when ``line``.
    :param out: ``(3, N, n)``: positions, velocities, accelerations.
    """
    # Time-major (every axis at one time, then the next time): each output row is written
    # once, in order; axis-major passes over the whole block once per axis (1.1-1.6x
    # slower on the bench's 4 s motions).
    if line:
        for k in range(t.size):
            _line_into(sine, t[k], k, rows, progress, out)
    else:
        for k in range(t.size):
            _axes_into(sine, t[k], k, rows, out)


@kernel('void(boolean, boolean, float64, float64[:, ::1], float64[::1], float64[:, ::1])')
def sample_axes_at(sine, line, t, rows, progress, out):
    """Every trapezoid / sine axis at one time ``t`` (a stream's tick) into ``out`` ``(3, n)``.

    The arguments as for :func:`sample_axes`, with a float ``t``; the same formulas
    (:func:`sample_axis`), so the same values as :func:`sample_axes` at that time.
    """
    if line:
        p = progress
        lam, lam_v, lam_a = sample_axis(sine, t, p[2], p[3], p[4], p[5], p[6], p[7], p[8])
    for i in range(rows.shape[0]):
        r = rows[i]
        if line:
            s, v, a = r[2] * lam, r[2] * lam_v, r[2] * lam_a
        else:
            s, v, a = sample_axis(sine, t, r[2], r[3], r[4], r[5], r[6], r[7], r[8])
        out[0, i] = r[1] if t >= r[5] else r[0] + s
        out[1, i] = v
        out[2, i] = a


@kernel('void(boolean, float64, int64, float64[:, ::1], float64[::1], float64[:, :, ::1])',
        inline='always')
def _double_s_line_into(jerk, t, k, rows, p, out):
    """Every double-S axis of a straight line at ``t`` into ``out[:, k]`` (with the jerk)."""
    lam, lam_v, lam_a, lam_j = sample_double_s_axis(t, p[2], p[3], p[4], p[5], p[6])
    for i in range(rows.shape[0]):
        dist = rows[i, 2]
        out[0, k, i] = rows[i, 1] if t >= rows[i, 6] else rows[i, 0] + dist * lam
        out[1, k, i] = dist * lam_v
        out[2, k, i] = dist * lam_a
        if jerk:
            out[3, k, i] = dist * lam_j


@kernel('void(boolean, float64, int64, float64[:, ::1], float64[:, :, ::1])',
        inline='always')
def _double_s_axes_into(jerk, t, k, rows, out):
    """Every double-S axis of ``rows`` (each on its own profile) at ``t`` into ``out[:, k]``."""
    for i in range(rows.shape[0]):
        s, v, a, j = sample_double_s_axis(t, rows[i, 2], rows[i, 3], rows[i, 4], rows[i, 5],
                                          rows[i, 6])
        out[0, k, i] = rows[i, 1] if t >= rows[i, 6] else rows[i, 0] + s
        out[1, k, i] = v
        out[2, k, i] = a
        if jerk:
            out[3, k, i] = j


@kernel('void(boolean, float64[::1], float64[:, ::1], float64[::1], float64[:, :, ::1])')
def sample_double_s_axes(line, t, rows, progress, out):
    """Every double-S axis at every time of ``t`` into ``out`` ``(3 or 4, N, n)``.

    :param line: fully synchronous: every axis is ``start + lambda(t) s`` with the
        progress row ``progress`` (evaluated once per time for all axes).
    :param t: ``(N,)`` times in any order (one for a stream's tick).
    :param rows: ``(n, 7)`` axis table (:func:`double_s_table`).
    :param progress: ``(7,)`` progress row (distance 1), used when ``line``.
    :param out: ``(3, N, n)`` positions, velocities, accelerations, or ``(4, N, n)`` with
        the jerks.
    """
    jerk = out.shape[0] > 3
    if line:        # (time-major, as sample_axes)
        for k in range(t.size):
            _double_s_line_into(jerk, t[k], k, rows, progress, out)
    else:
        for k in range(t.size):
            _double_s_axes_into(jerk, t[k], k, rows, out)


@kernel('void(boolean, float64, float64[:, ::1], float64[::1], float64[:, ::1])')
def sample_double_s_axes_at(line, t, rows, progress, out):
    """Every double-S axis at one time ``t`` (a stream's tick) into ``out`` ``(3 or 4, n)``.

    The arguments as for :func:`sample_double_s_axes`, with a float ``t``; the same formulas
    (:func:`sample_double_s_axis`), so the same values as :func:`sample_double_s_axes`.
    """
    jerk = out.shape[0] > 3
    if line:
        p = progress
        lam, lam_v, lam_a, lam_j = sample_double_s_axis(t, p[2], p[3], p[4], p[5], p[6])
    for i in range(rows.shape[0]):
        r = rows[i]
        if line:
            s, v, a, j = r[2] * lam, r[2] * lam_v, r[2] * lam_a, r[2] * lam_j
        else:
            s, v, a, j = sample_double_s_axis(t, r[2], r[3], r[4], r[5], r[6])
        out[0, i] = r[1] if t >= r[6] else r[0] + s
        out[1, i] = v
        out[2, i] = a
        if jerk:
            out[3, i] = j


def axis_table(start, goal, distance, t_a, t_v, t_e, velocity, acceleration, deceleration):
    """Build the ``(n, 9)`` row table of trapezoid / sine axes for the kernels.

    :param start: ``(n,)`` (or a number) positions at ``s = 0``; ``goal`` the positions
        from ``t_e`` on; ``distance`` signed; the phase times; the signed peaks.
    :returns: a C-contiguous ``(n, 9)`` float array.
    """
    cols = (start, goal, distance, t_a, t_v, t_e, velocity, acceleration, deceleration)
    return np.ascontiguousarray(np.column_stack(np.broadcast_arrays(
        *(np.asarray(x, dtype=float).reshape(-1) for x in cols))))


def double_s_table(start, goal, distance, jerk, jerk_time, accel_time, duration):
    """Build the ``(n, 7)`` row table of double-S axes for the kernels.

    :returns: a C-contiguous ``(n, 7)`` float array.
    """
    cols = (start, goal, distance, jerk, jerk_time, accel_time, duration)
    return np.ascontiguousarray(np.column_stack(np.broadcast_arrays(
        *(np.asarray(x, dtype=float).reshape(-1) for x in cols))))


# --------------------------------------------------------------------------- planning
# The per-axis timing of trapezoid and sine-squared motions (the formulas of
# :mod:`cp_ptp_planner.core.profiles` and :mod:`cp_ptp_planner.core.ptp`), compiled: the
# same operations in the same order as the vectorised numpy functions there, IEEE
# arithmetic (``sqrt``, ``min``, ``max`` and ``nextafter`` round as numpy's do), so the
# same floats bit for bit. ``error_model='numpy'``: a division by zero gives inf (as numpy)
# instead of raising (every such division here is guarded as in the numpy code anyway).

#: Distances below the smallest normal float (2.2e-308) are planned as no motion: their
#: ramp times and accelerations would be computed from subnormals with no digits left.
MIN_DISTANCE = sys.float_info.min
#: Synchronisation modes of :func:`plan_axes` (``SyncMode`` in ``ptp``).
MODE_ASYNC, MODE_SYNC, MODE_FULL = 0, 1, 2
#: :func:`plan_axes` status: planned; the requested duration is shorter than the minimum.
PLANNED, TOO_SHORT = 0, 1
_DURATION_RTOL = 1e-9


@kernel('UniTuple(float64, 4)(float64, float64, float64, float64, float64)',
        inline='always', error_model='numpy')
def time_optimal_axis(k, distance, max_velocity, max_acceleration, max_deceleration):
    """Time-optimal ``(v, t_a, t_d, t_e)`` of one trapezoid / sine axis (compiled).

    :func:`cp_ptp_planner.core.profiles.time_optimal_timing` for one axis, the same
    operations in the same order (so the same floats).

    :param k: shape factor (1 trapezoid, 2 sine); ``distance`` the magnitude >= 0.
    """
    c = 0.5 * k * (1.0 / max_acceleration + 1.0 / max_deceleration)
    v = min(max_velocity, math.sqrt(distance / c))
    t_a = k * v / max_acceleration
    t_d = k * v / max_deceleration
    t_e = distance / v + 0.5 * (t_a + t_d) if v > 0.0 else 0.0
    return v, t_a, t_d, t_e


@kernel('UniTuple(float64, 3)(float64, float64, float64, float64, float64, float64)',
        inline='always', error_model='numpy')
def stretched_axis(k, distance, duration, max_velocity, max_acceleration, max_deceleration):
    """``(v, t_a, t_d)`` of one axis stretched to ``duration`` (compiled).

    :func:`cp_ptp_planner.core.profiles.stretched_timing` for one axis (the same floats):
    full ramp accelerations, the smaller root of ``c v^2 - T v + s = 0``.
    """
    c = 0.5 * k * (1.0 / max_acceleration + 1.0 / max_deceleration)
    disc = max(duration * duration - 4.0 * c * distance, 0.0)
    denom = duration + math.sqrt(disc)
    v = 2.0 * distance / (denom if denom > 0.0 else 1.0) if distance > 0.0 else 0.0
    v = min(v, max_velocity)
    t_a = k * v / max_acceleration
    t_d = k * v / max_deceleration
    # Rounding: keep t_a + t_d <= duration.
    total = t_a + t_d
    if total > duration:
        scale = duration / total
        return v, t_a * scale, t_d * scale
    return v, t_a, t_d


@helper
def _smaller_root(s, quad, lin, real):
    """Smaller root of ``quad v^2 - lin v + s = 0`` (``min_ramp_timing``'s, one value)."""
    disc = lin * lin - 4.0 * quad * s
    denom = lin + math.sqrt(max(disc, 0.0))
    root = 2.0 * s / (denom if denom > 0.0 else 1.0)
    return root if (disc >= 0.0 or real) and lin > 0.0 else math.inf


@kernel('UniTuple(float64, 3)(float64, float64, float64, float64, float64, float64, '
        'float64)', inline='always', error_model='numpy')
def min_ramp_axis(k, distance, duration, max_velocity, max_acceleration, max_deceleration,
                  min_ramp_time):
    """``(v, t_a, t_d)`` of one axis stretched with ramps of at least ``min_ramp_time``.

    :func:`cp_ptp_planner.core.profiles.min_ramp_timing` for one axis (compiled; the same
    operations in the same order, so the same floats).
    """
    s, T, a, d, v_max = distance, duration, max_acceleration, max_deceleration, max_velocity
    W = max(min(T, 2.0 * (T - s / v_max)), 0.0)
    floor_a = min(min_ramp_time, W * d / (a + d))
    floor_d = min(min_ramp_time, W * a / (a + d))
    brk_a, brk_d = a * floor_a / k, d * floor_d / k
    low, high = min(brk_a, brk_d), max(brk_a, brk_d)
    v1 = _smaller_root(s, 0.0, T - 0.5 * (floor_a + floor_d), False)
    a_first = brk_a <= brk_d
    v2 = _smaller_root(s, 0.5 * k / (a if a_first else d),
                       T - 0.5 * (floor_d if a_first else floor_a), False)
    v3 = _smaller_root(s, 0.5 * k * (1.0 / a + 1.0 / d), T, True)
    v = v1 if v1 <= low else (v2 if v2 <= high else v3)
    if not s > 0.0:
        return 0.0, 0.0, 0.0
    v = min(v, v_max)
    t_a = max(k * v / a, floor_a)
    t_d = max(k * v / d, floor_d)
    total = t_a + t_d
    scale = T / (total if total > 0.0 else 1.0) if total > T else 1.0
    return v, t_a * scale, t_d * scale


@kernel('float64(float64, float64, float64)', inline='always')
def decel_start(t_a, t_d, t_e):
    """Deceleration start ``t_v = t_e - t_d`` of one axis, safe against rounding (compiled).

    Kept in ``[t_a, t_e]``, and one ulp earlier when the rounding of a long ``t_e`` would
    shorten the ramp below ``t_d`` (raising its deceleration).
    """
    t_v = min(max(t_e - t_d, t_a), t_e)
    if t_e - t_v < t_d and t_v > t_a:
        t_v = max(np.nextafter(t_v, -np.inf), t_a)
    return t_v


@kernel('UniTuple(float64, 4)(float64, float64[::1], float64[::1], float64[::1], '
        'float64[::1], float64, float64)', error_model='numpy')
def full_sync_times(k, magnitudes, max_velocity, max_acceleration, max_deceleration,
                    duration, min_ramp_time):
    """Shared ``(t_a, t_v, t_e, t_e_min)`` of a fully synchronous motion (compiled).

    The formulas of :func:`cp_ptp_planner.core.ptp.full_sync_phase_times` (which calls
    this); ``magnitudes`` ``|s_i|`` (subnormals as 0), ``duration`` NaN for none.
    """
    n = magnitudes.size
    has_duration = duration == duration
    moving = False
    for i in range(n):
        moving = moving or magnitudes[i] != 0.0
    if not moving:
        t = duration if has_duration else 0.0
        return 0.0, t, t, 0.0
    t_vel = magnitudes[0] / max_velocity[0]
    p_a = magnitudes[0] / max_acceleration[0]
    p_d = magnitudes[0] / max_deceleration[0]
    for i in range(1, n):
        t_vel = max(t_vel, magnitudes[i] / max_velocity[i])
        p_a = max(p_a, magnitudes[i] / max_acceleration[i])
        p_d = max(p_d, magnitudes[i] / max_deceleration[i])
    p_a, p_d = k * p_a, k * p_d
    q = 0.5 * (p_a + p_d)
    d_eff = max(t_vel, math.sqrt(q))
    t_min = d_eff + q / d_eff
    t_e = t_min
    if has_duration and duration > t_min and min_ramp_time > 0.0:
        t_e = duration
        _, t_a, t_d = min_ramp_axis(k, 1.0, t_e, 1.0 / t_vel, k / p_a, k / p_d, min_ramp_time)
        return t_a, min(max(t_e - t_d, t_a), t_e), t_e, t_min
    if has_duration and duration > t_min:
        t_e = duration
        d_eff = max(0.5 * (t_e + math.sqrt(max(t_e * t_e - 4.0 * q, 0.0))), t_vel)
    t_a, t_d = p_a / d_eff, p_d / d_eff
    return t_a, min(max(t_e - t_d, t_a), t_e), t_e, t_min


@kernel('Tuple((int64, float64, int64))(float64, int64, float64[::1], float64[::1], '
        'float64[::1], float64[::1], float64[::1], float64, float64, float64, '
        'float64[:, ::1])', error_model='numpy')
def plan_axes(k, mode, start, goal, max_velocity, max_acceleration, max_deceleration,
              duration, min_duration, min_ramp_time, phases):
    """Phase times of every trapezoid / sine axis of a checked PTP request (compiled).

    ``plan_ptp``'s planning after its checks, in one call: the per-axis time-optimal
    profiles, the synchronisation, the requested ``duration`` (exact) or ``min_duration``
    (NaN: none) and the stretch (ramps of at least ``min_ramp_time`` when > 0).

    :param k: shape factor; ``mode`` one of ``MODE_ASYNC``, ``MODE_SYNC``, ``MODE_FULL``.
    :param phases: ``(n, 3)`` output: ``t_a``, ``t_v``, ``t_e`` per axis.
    :returns: ``(status, t_opt, lead)``: ``PLANNED`` or ``TOO_SHORT`` (``duration`` below
        the minimum ``t_opt``; ``phases`` not filled), the time-optimal duration of the
        mode, and the axis whose own time-optimal motion is the slowest (first of equals).
    """
    n = start.size
    mag = np.empty(n)
    t_each = np.empty(n)
    lead = 0
    for i in range(n):
        m = abs(goal[i] - start[i])
        mag[i] = m if m >= MIN_DISTANCE else 0.0
        t_each[i] = time_optimal_axis(k, mag[i], max_velocity[i], max_acceleration[i],
                                      max_deceleration[i])[3]
        if t_each[i] > t_each[lead]:
            lead = i
    if mode == MODE_FULL:
        t_a, t_v, t_e, t_opt = full_sync_times(k, mag, max_velocity, max_acceleration,
                                               max_deceleration, math.nan, 0.0)
    else:
        t_opt = t_each[lead]
    target = math.nan
    if duration == duration:
        if duration < t_opt * (1.0 - _DURATION_RTOL):
            return TOO_SHORT, t_opt, lead
        target = max(duration, t_opt)
    elif min_duration == min_duration and min_duration > t_opt:
        target = min_duration
    if mode == MODE_FULL:
        if target > t_e:
            t_a, t_v, t_e, _ = full_sync_times(k, mag, max_velocity, max_acceleration,
                                               max_deceleration, target, min_ramp_time)
        for i in range(n):
            phases[i, 0], phases[i, 1], phases[i, 2] = t_a, t_v, t_e
        return PLANNED, t_opt, lead
    for i in range(n):
        s, vm, am, dm = mag[i], max_velocity[i], max_acceleration[i], max_deceleration[i]
        if mode == MODE_SYNC:
            goal_t = t_opt if target != target else max(target, t_opt)
        elif duration == duration:
            goal_t = target
        elif min_duration == min_duration:
            goal_t = max(t_each[i], min_duration)
        else:
            goal_t = t_each[i]
        if goal_t > t_each[i]:
            if min_ramp_time > 0.0:
                _, t_a, t_d = min_ramp_axis(k, s, goal_t, vm, am, dm, min_ramp_time)
            else:
                _, t_a, t_d = stretched_axis(k, s, goal_t, vm, am, dm)
        else:
            _, t_a, t_d, _ = time_optimal_axis(k, s, vm, am, dm)
        phases[i, 0] = t_a
        phases[i, 1] = decel_start(t_a, t_d, goal_t)
        phases[i, 2] = goal_t
    return PLANNED, t_opt, lead


@helper
def _peaks(k, distance, t_a, t_v, t_e):
    """``(v, a, d)`` magnitudes of one axis from its phase times (0 when it stands still)."""
    t_d = t_e - t_v
    if distance > 0.0 and t_a > 0.0 and t_d > 0.0:
        vel = distance / (t_e - 0.5 * (t_a + t_d))
        return vel, k * vel / t_a, k * vel / t_d
    return 0.0, 0.0, 0.0


@kernel('float64(boolean, float64, float64[::1], float64[::1], float64[:, ::1], '
        'float64[:, ::1], float64[:, ::1], float64[::1])', error_model='numpy')
def axis_rows(full, k, start, goal, phases, rows, peaks, progress):
    """Fill the sampling table of a planned trapezoid / sine motion from its phase times.

    :param full: fully synchronous: ``progress`` gets the shared progress row (distance
        1, the phase times of axis 0), else zeros.
    :param phases: ``(n, 3)`` ``t_a``, ``t_v``, ``t_e`` per axis.
    :param rows: ``(n, 9)`` output, the table of :func:`axis_table` (the distance with
        subnormals as signed zeros, the signed peaks).
    :param peaks: ``(3, n)`` output: peak velocity, acceleration, deceleration magnitudes
        (0 for an axis that stands still: no or a subnormal distance, ramps of 0 s).
    :param progress: ``(9,)`` output.
    :returns: the duration, the largest ``t_e`` (0 without axes).
    """
    duration = 0.0
    for i in range(start.size):
        d = goal[i] - start[i]
        m = abs(d)
        t_a, t_v, t_e = phases[i, 0], phases[i, 1], phases[i, 2]
        v, a, dc = _peaks(k, m if m >= MIN_DISTANCE else 0.0, t_a, t_v, t_e)
        sgn = 1.0 if d > 0.0 else (-1.0 if d < 0.0 else 0.0)
        rows[i, 0], rows[i, 1] = start[i], goal[i]
        rows[i, 2] = d if m >= MIN_DISTANCE else math.copysign(0.0, d)
        rows[i, 3], rows[i, 4], rows[i, 5] = t_a, t_v, t_e
        rows[i, 6], rows[i, 7], rows[i, 8] = sgn * v, sgn * a, sgn * dc
        peaks[0, i], peaks[1, i], peaks[2, i] = v, a, dc
        duration = max(duration, t_e)
    progress[:] = 0.0
    if full and start.size:
        t_a, t_v, t_e = phases[0, 0], phases[0, 1], phases[0, 2]
        v, a, dc = _peaks(k, 1.0, t_a, t_v, t_e)
        progress[1], progress[2] = 1.0, 1.0
        progress[3], progress[4], progress[5] = t_a, t_v, t_e
        progress[6], progress[7], progress[8] = v, a, dc
    return duration


# ---------------------------------------------------------------- double-S planning
# The per-axis timing of :mod:`cp_ptp_planner.core.double_s` and ``ptp_jerk``'s planner,
# compiled the same way (the same operations in the same order; ``np.cbrt``, ``sqrt``,
# ``asin`` and ``sin`` are the C library's, as Python's :mod:`math` uses).

_SQRT3 = math.sqrt(3.0)


@helper
def _ramp_times(v, a, j):
    """``(t_j, t_a)`` of the fastest ramp from rest to ``v`` (``double_s.ramp_times``)."""
    t_j = min(math.sqrt(v / j), a / j)
    if t_j * t_j * j >= v:
        return t_j, 2.0 * t_j
    return t_j, t_j + v / (j * (t_j if t_j > 0.0 else 1.0))


@kernel('UniTuple(float64, 5)(float64, float64, float64, float64)', inline='always',
        error_model='numpy')
def double_s_time_optimal_axis(distance, max_velocity, max_acceleration, max_jerk):
    """Time-optimal ``(v, t_j, t_a, t_v, t_e)`` of one double-S axis (compiled).

    :func:`cp_ptp_planner.core.double_s.time_optimal_timing` for one axis (the same
    floats); ``distance`` the magnitude >= 0.
    """
    h, a, j = distance, max_acceleration, max_jerk
    r = a / j
    if h >= 2.0 * a * r * r:
        v = 2.0 * h / (r + math.sqrt(r * r + 4.0 * h / a))
    else:
        c = np.cbrt(0.5 * h)
        v = c * c * np.cbrt(j)
    v = min(max_velocity, v)
    t_j, t_a = _ramp_times(v, a, j)
    t_v = max(h / v - t_a, 0.0) if v > 0.0 and v >= max_velocity else 0.0
    return v, t_j, t_a, t_v, 2.0 * t_a + t_v


@kernel('UniTuple(float64, 4)(float64, float64, float64, float64, float64, float64)',
        inline='always', error_model='numpy')
def double_s_stretched_axis(distance, duration, max_velocity, max_acceleration, max_jerk,
                            optimal_velocity):
    """``(v, t_j, t_a, t_v)`` of one double-S axis stretched to ``duration`` (compiled).

    :func:`cp_ptp_planner.core.double_s.stretched_timing` for one axis (the same floats);
    ``optimal_velocity`` the axis's time-optimal cruise velocity.
    """
    h, T, a, j = distance, duration, max_acceleration, max_jerk
    v = 0.0
    if h > 0.0:
        r = a / j
        v_c = a * r
        if optimal_velocity > v_c and T <= h / v_c + 2.0 * r:
            b = T - r
            v = 2.0 * h / (b + math.sqrt(max(b * b - 4.0 * h / a, 0.0)))
        else:
            eps = 54.0 * h / (j * T * T * T)
            phi = 2.0 * math.asin(math.sqrt(min(0.5 * eps, 1.0))) / 3.0
            half = math.sin(0.5 * phi)
            w = (T * math.sqrt(j) / 6.0) * (2.0 * half * half + _SQRT3 * math.sin(phi))
            v = w * w
        v = min(v, optimal_velocity)
        if not math.isfinite(v):
            v = 0.0
    t_j, t_a = _ramp_times(v, a, j)
    t_a_cap = min(t_a, 0.5 * T)
    return v, min(t_j, 0.5 * t_a_cap), t_a_cap, max(T - 2.0 * t_a_cap, 0.0)


@kernel('Tuple((int64, float64, int64, float64, boolean))(int64, float64[::1], float64[::1], '
        'float64[::1], float64[::1], float64[::1], float64, float64, float64[:, ::1], '
        'float64[::1])', error_model='numpy')
def plan_double_s_axes(mode, start, goal, max_velocity, max_acceleration, max_jerk,
                       duration, min_duration, phases, jerk):
    """Time every double-S axis of a checked PTP request (compiled; ``ptp_jerk``).

    :param mode: ``MODE_ASYNC``, ``MODE_SYNC`` or ``MODE_FULL``; ``duration`` and
        ``min_duration`` NaN for none.
    :param phases: ``(n, 4)`` output: ``t_j``, ``t_a``, ``t_v``, ``t_e`` per axis.
    :param jerk: ``(n,)`` output: each axis's jerk magnitude before the still axes are
        zeroed (``max_jerk`` unless fully synchronous: ``|s_i|`` times the progress jerk).
    :returns: ``(status, t_opt, lead, progress jerk, any axis moves)`` (``TOO_SHORT``:
        ``duration`` below ``t_opt``, the outputs not filled; ``lead`` the axis whose own
        time-optimal motion is the slowest).
    """
    n = start.size
    mag = np.empty(n)
    t_each = np.empty(n)
    v_opt = np.empty(n)
    lead = 0
    for i in range(n):
        m = abs(goal[i] - start[i])
        mag[i] = m if m >= MIN_DISTANCE else 0.0
        opt = double_s_time_optimal_axis(mag[i], max_velocity[i], max_acceleration[i],
                                         max_jerk[i])
        v_opt[i], t_each[i] = opt[0], opt[4]
        if t_each[i] > t_each[lead]:
            lead = i
    if mode == MODE_FULL:
        # The progress lambda's limits: the smallest limit_i / |s_i| over the moving axes.
        moving = False
        lv = la = lj = 0.0
        for i in range(n):
            if mag[i] > 0.0:
                x, y, z = (max_velocity[i] / mag[i], max_acceleration[i] / mag[i],
                           max_jerk[i] / mag[i])
                if moving:
                    lv, la, lj = min(lv, x), min(la, y), min(lj, z)
                else:
                    lv, la, lj, moving = x, y, z, True
        t_j = t_a = t_opt = lam_jerk = v_lam = 0.0
        if moving:
            v_lam, t_j, t_a, _, t_opt = double_s_time_optimal_axis(1.0, lv, la, lj)
            lam_jerk = lj
    else:
        t_opt = t_each[lead]
    target = math.nan
    if duration == duration:
        if duration < t_opt * (1.0 - _DURATION_RTOL):
            return TOO_SHORT, t_opt, lead, 0.0, False
        target = max(duration, t_opt)
    elif min_duration == min_duration and min_duration > t_opt:
        target = min_duration
    if mode == MODE_FULL:
        t_e = t_opt
        if target > t_opt:
            t_e = target
            if moving:
                _, t_j, t_a, _ = double_s_stretched_axis(1.0, target, lv, la, lj, v_lam)
        for i in range(n):
            phases[i, 0], phases[i, 1], phases[i, 2], phases[i, 3] = t_j, t_a, t_e - t_a, t_e
            jerk[i] = mag[i] * lam_jerk
        return PLANNED, t_opt, lead, lam_jerk, moving
    for i in range(n):
        if mode == MODE_SYNC:
            goal_t = t_opt if target != target else max(target, t_opt)
        elif target == target:
            goal_t = max(t_each[i], target)
        else:
            goal_t = t_each[i]
        if goal_t > t_each[i]:
            _, t_j, t_a, _ = double_s_stretched_axis(mag[i], goal_t, max_velocity[i],
                                                     max_acceleration[i], max_jerk[i],
                                                     v_opt[i])
            t_e = goal_t
        else:
            _, t_j, t_a, _, t_e = double_s_time_optimal_axis(
                mag[i], max_velocity[i], max_acceleration[i], max_jerk[i])
        phases[i, 0], phases[i, 1], phases[i, 2], phases[i, 3] = t_j, t_a, t_e - t_a, t_e
        jerk[i] = max_jerk[i]
    return PLANNED, t_opt, lead, 0.0, True


@kernel('float64(boolean, float64[::1], float64[::1], float64[::1], float64[:, ::1], '
        'float64[::1], float64, float64[:, ::1], float64[:, ::1], float64[::1])',
        error_model='numpy')
def double_s_rows(full, start, goal, jerk_times, phases, jerk, progress_jerk, rows, peaks,
                  progress):
    """Fill the sampling table of a planned double-S motion from its times (compiled).

    :param jerk_times: ``(n,)`` ``t_j``; ``phases`` ``(n, 3)`` ``t_a``, ``t_v``, ``t_e``;
        ``jerk`` ``(n,)`` jerk magnitudes; ``progress_jerk`` the progress's (``full``).
    :param rows: ``(n, 7)`` output, the table of :func:`double_s_table` (the distance with
        subnormals as signed zeros, the signed jerk).
    :param peaks: ``(3, n)`` output: peak jerk (0 for a still axis), acceleration
        ``J t_j`` and velocity ``J t_j (t_a - t_j)`` magnitudes.
    :param progress: ``(7,)`` output: the progress row when ``full`` (distance 1, the times
        of axis 0), else zeros.
    :returns: the duration, the largest ``t_e`` (0 without axes).
    """
    duration = 0.0
    for i in range(start.size):
        d = goal[i] - start[i]
        dist = d if abs(d) >= MIN_DISTANCE else math.copysign(0.0, d)
        t_a, t_e, t_j = phases[i, 0], phases[i, 2], jerk_times[i]
        pj = jerk[i] if dist != 0.0 and t_a > 0.0 else 0.0
        pa = pj * t_j
        peaks[0, i], peaks[1, i], peaks[2, i] = pj, pa, pa * (t_a - t_j)
        sgn = 1.0 if dist > 0.0 else (-1.0 if dist < 0.0 else 0.0)
        rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 3] = start[i], goal[i], dist, sgn * pj
        rows[i, 4], rows[i, 5], rows[i, 6] = t_j, t_a, t_e
        duration = max(duration, t_e)
    progress[:] = 0.0
    if full and start.size:
        progress[1], progress[2], progress[3] = 1.0, 1.0, progress_jerk
        progress[4], progress[5], progress[6] = jerk_times[0], phases[0, 0], phases[0, 2]
    return duration
