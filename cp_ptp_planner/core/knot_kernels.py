"""Compiled sampling of knot trajectories: cubic and quintic Hermite between the knots.

A CP motion mapped to joint space is a table of knots (``times`` with the joints' ``q``,
``qd`` and ``qdd``) and an interpolation between them:

- cubic Hermite positions (from the knots' positions and velocities), their derivative
  as the velocity, accelerations linear between the knots'
  (:class:`~cp_ptp_planner.core.trajectory.SampledJointTrajectory`);
- one quintic polynomial per interval, evaluated by Horner's rule with its first two
  derivatives (:class:`~cp_ptp_planner.core.trajectory.QuinticSampling`).

Each has two kernels built on one helper: ``*_at`` samples one time (the stream's tick),
``*_each`` a vector of times (an array ``sample``, the producer's batch of grid points).
Both run the helper's operations in the same order on the same floats, so a time gives
the same bits whichever kernel samples it: a batch is a row of ticks, bit for bit.

Times are absolute (the knot table's own clock) and clamped to the first and last knot.
The quintic kernels take an ``end_from`` time: from there on (after the clamp) a sample is
the ``ends`` rows exactly (the last knot: a motion rests where it ends, not at a sum of
rounded coefficients). The cubic ones have no such rule (the Hermite basis at the end of
an interval is exactly 0 and 1, so the position there is the knot's anyway). A table of
one knot is a standstill at it.

The kernels do not check their arguments (numba does not check the indices either): the
callers in :mod:`~cp_ptp_planner.core.trajectory` pass the arrays their checks built.
"""

from cp_ptp_planner.core.compiled import helper, kernel

__all__ = ['hermite_at', 'hermite_each', 'quintic_at', 'quintic_each']


@helper
def _interval(times, tt):
    """Return the knot interval of ``tt``: the last knot at or before it, at most the last but one.

    The index ``numpy.searchsorted(times, tt, side='right') - 1`` clamped to
    ``[0, N - 2]``, found by bisection.
    """
    lo, hi = 0, times.size
    while lo < hi:
        mid = (lo + hi) // 2
        if times[mid] <= tt:
            lo = mid + 1
        else:
            hi = mid
    return min(max(lo - 1, 0), times.size - 2)


@helper
def _quintic_into(times, coef, ends, end_from, t, k, out):
    """Write the quintic interpolation at ``t`` into ``out[:, k]`` (see :func:`quintic_each`)."""
    tt = min(max(t, times[0]), times[-1])
    n = out.shape[2]
    if tt >= end_from or times.size < 2:
        for i in range(n):
            out[0, k, i] = ends[0, i]
            out[1, k, i] = ends[1, i]
            out[2, k, i] = ends[2, i]
        return
    j = _interval(times, tt)
    h = times[j + 1] - times[j]
    u = (tt - times[j]) / h
    hh = h * h
    for i in range(n):
        c5 = coef[j, 5, i]
        c4 = coef[j, 4, i]
        c3 = coef[j, 3, i]
        c2 = coef[j, 2, i]
        c1 = coef[j, 1, i]
        q = (((c5 * u + c4) * u + c3) * u + c2) * u
        qd = (((5.0 * c5) * u + 4.0 * c4) * u + 3.0 * c3) * u + 2.0 * c2
        qdd = ((20.0 * c5) * u + 12.0 * c4) * u + 6.0 * c3
        out[0, k, i] = (q + c1) * u + coef[j, 0, i]
        out[1, k, i] = (qd * u + c1) / h
        out[2, k, i] = (qdd * u + 2.0 * c2) / hh


_QUINTIC_ARGS = 'float64[::1], float64[:, :, ::1], float64[:, ::1], float64'


@kernel(f'void({_QUINTIC_ARGS}, float64, float64[:, :, ::1])', error_model='numpy')
def quintic_at(times, coef, ends, end_from, t, out):
    """Write the quintic interpolation at one time ``t`` into ``out`` ``(3, 1, n)``.

    The arguments as for :func:`quintic_each`, with a float ``t``.
    """
    _quintic_into(times, coef, ends, end_from, t, 0, out)


@kernel(f'void({_QUINTIC_ARGS}, float64[::1], float64[:, :, ::1])', error_model='numpy')
def quintic_each(times, coef, ends, end_from, t, out):
    """Write the quintic interpolation at every time of ``t`` into ``out`` ``(3, M, n)``.

    :param times: ``(N,)`` strictly increasing knot times.
    :param coef: ``(N - 1, 6, n)`` coefficients in ``u = (t - t_k) / h`` per interval
        (:func:`~cp_ptp_planner.core.trajectory.quintic_coefficients`); ``(0, 6, n)`` for
        one knot (then every sample is ``ends``).
    :param ends: ``(3, n)``: ``q``, ``qd``, ``qdd`` given from ``end_from`` on.
    :param end_from: a time (``times[-1]``: the last knot exactly from there; ``inf``:
        the polynomials everywhere).
    :param t: ``(M,)`` absolute times in any order, clamped to the knots.
    :param out: ``(3, M, n)``: positions, velocities, accelerations.
    """
    for k in range(t.size):
        _quintic_into(times, coef, ends, end_from, t[k], k, out)


@helper
def _hermite_into(times, positions, velocities, accelerations, t, k, out):
    """Write the cubic Hermite interpolation at ``t`` into ``out[:, k]`` (:func:`hermite_each`)."""
    n = out.shape[2]
    if times.size == 1:
        for i in range(n):
            out[0, k, i] = positions[0, i]
            out[1, k, i] = velocities[0, i]
            out[2, k, i] = accelerations[0, i]
        return
    tt = min(max(t, times[0]), times[times.size - 1])
    j = _interval(times, tt)
    t0 = times[j]
    h = times[j + 1] - t0
    u = (tt - t0) / h
    u2 = u * u
    u3 = u2 * u
    b0 = 2.0 * u3 - 3.0 * u2 + 1.0          # the Hermite basis and its derivative
    b1 = u3 - 2.0 * u2 + u
    b2 = -2.0 * u3 + 3.0 * u2
    b3 = u3 - u2
    d0 = 6.0 * u2 - 6.0 * u
    d1 = 3.0 * u2 - 4.0 * u + 1.0
    d2 = -6.0 * u2 + 6.0 * u
    d3 = 3.0 * u2 - 2.0 * u
    for i in range(n):
        p0 = positions[j, i]
        p1 = positions[j + 1, i]
        m0 = velocities[j, i] * h
        m1 = velocities[j + 1, i] * h
        a0 = accelerations[j, i]
        out[0, k, i] = b0 * p0 + b1 * m0 + b2 * p1 + b3 * m1
        out[1, k, i] = (d0 * p0 + d1 * m0 + d2 * p1 + d3 * m1) / h
        out[2, k, i] = a0 + (accelerations[j + 1, i] - a0) * u


_HERMITE_ARGS = 'float64[::1], float64[:, ::1], float64[:, ::1], float64[:, ::1]'


@kernel(f'void({_HERMITE_ARGS}, float64, float64[:, :, ::1])', error_model='numpy')
def hermite_at(times, positions, velocities, accelerations, t, out):
    """Write the cubic Hermite interpolation at one time ``t`` into ``out`` ``(3, 1, n)``.

    The arguments as for :func:`hermite_each`, with a float ``t``.
    """
    _hermite_into(times, positions, velocities, accelerations, t, 0, out)


@kernel(f'void({_HERMITE_ARGS}, float64[::1], float64[:, :, ::1])', error_model='numpy')
def hermite_each(times, positions, velocities, accelerations, t, out):
    """Write the cubic Hermite interpolation at every time of ``t`` into ``out`` ``(3, M, n)``.

    :param times: ``(N,)`` strictly increasing knot times (one knot: a standstill).
    :param positions: ``(N, n)``.
    :param velocities: ``(N, n)``.
    :param accelerations: ``(N, n)``.
    :param t: ``(M,)`` absolute times in any order, clamped to the knots (at the last
        one: the last interval's polynomials at its end, which give that knot's position).
    :param out: ``(3, M, n)``: positions, velocities, accelerations.
    """
    for k in range(t.size):
        _hermite_into(times, positions, velocities, accelerations, t[k], k, out)
