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
of the same operations in Python (the sine's ``cos``/``sin`` are the C library's, as
Python's :mod:`math` uses).
"""

import math

import numpy as np

from cp_ptp_planner.core.compiled import kernel

__all__ = ['axis_table', 'double_s_table', 'sample_axes', 'sample_axes_at', 'sample_axis',
           'sample_double_s_axes', 'sample_double_s_axes_at', 'sample_double_s_axis']

#: Columns of a trapezoid / sine axis row: start, goal, signed distance, t_a, t_v, t_e,
#: signed peak velocity, acceleration and deceleration.
AXIS_COLUMNS = 9
#: Columns of a double-S axis row: start, goal, signed distance, signed jerk, t_j, t_a, t_e.
DOUBLE_S_COLUMNS = 7

_TWO_PI = 2.0 * math.pi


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
            s1, c1 = math.sin(x1), math.cos(x1)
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
            s2, c2 = math.sin(x2), math.cos(x2)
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


@kernel('void(boolean, float64[::1], int64, float64[:, ::1], float64[:, :, ::1])',
        inline='always')
def _axis_into(sine, t, i, rows, out):
    """Axis ``i`` of ``rows`` at every time of ``t`` into ``out[:, :, i]``."""
    # The row in locals: the loop's stores into out cannot then force it to be re-read.
    q0, q1, dist, t_a, t_v = rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 3], rows[i, 4]
    t_e, vel, acc, dec = rows[i, 5], rows[i, 6], rows[i, 7], rows[i, 8]
    for k in range(t.size):
        tk = t[k]
        s, v, a = sample_axis(sine, tk, dist, t_a, t_v, t_e, vel, acc, dec)
        out[0, k, i] = q1 if tk >= t_e else q0 + s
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
    if line:
        for k in range(t.size):
            _line_into(sine, t[k], k, rows, progress, out)
    else:
        for i in range(rows.shape[0]):
            _axis_into(sine, t, i, rows, out)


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


@kernel('void(boolean, float64[::1], int64, float64[:, ::1], float64[:, :, ::1])',
        inline='always')
def _double_s_axis_into(jerk, t, i, rows, out):
    """Double-S axis ``i`` of ``rows`` at every time of ``t`` into ``out[:, :, i]``."""
    q0, q1, dist, J = rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 3]
    t_j, t_a, t_e = rows[i, 4], rows[i, 5], rows[i, 6]
    for k in range(t.size):
        tk = t[k]
        s, v, a, j = sample_double_s_axis(tk, dist, J, t_j, t_a, t_e)
        out[0, k, i] = q1 if tk >= t_e else q0 + s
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
    if line:
        for k in range(t.size):
            _double_s_line_into(jerk, t[k], k, rows, progress, out)
    else:
        for i in range(rows.shape[0]):
            _double_s_axis_into(jerk, t, i, rows, out)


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
