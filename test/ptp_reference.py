"""The sampling formulas as plain numpy / Python, before they were compiled kernels.

Copied from the code the kernels of ``cp_ptp_planner.core.profile_kernels`` replaced (the
array closed forms ``sample_arrays`` and ``sample_double_s``, the one-float functions
``sample_axis`` and ``sample_double_s_axis``), so the tests compare the kernels with an
independent implementation and not with themselves. ``reference_sample`` is the general
(any order of times) path a multi-axis PTP trajectory took: every axis's closed form at
``(N, 1)`` times, the goal exactly from the axis's ``t_e`` on.
"""

import math

import numpy as np


def sample_arrays(kind, t, distance, accel_time, decel_start, duration, velocity,
                  acceleration, deceleration):
    """Evaluate profiles given by their parameters, broadcasting ``t`` against them.

    The low-level closed form behind :meth:`Profile.sample`; multi-axis trajectories call it
    once with ``t`` of shape ``(N, 1)`` and per-axis parameter arrays of shape ``(n,)``.
    ``distance``, ``velocity``, ``acceleration`` and ``deceleration`` are signed (all with
    the sign of the motion); the times are non-negative with
    ``accel_time <= decel_start <= duration``.

    :param kind: ``'trapezoid'`` or ``'sine'``.
    :param t: times in seconds (array).
    :returns: ``(s, v, a)`` arrays of the broadcast shape.
    """
    sine = kind == 'sine'
    t = np.asarray(t, dtype=float)
    t_a = np.asarray(accel_time, dtype=float)
    t_v = np.asarray(decel_start, dtype=float)
    t_e = np.asarray(duration, dtype=float)
    t_d = t_e - t_v
    tc = np.minimum(np.maximum(t, 0.0), t_e)
    u = t_e - tc
    if sine:
        # r = t_a / (2 pi) = 1 / omega, written so that tiny ramps cannot overflow.
        r1 = t_a / (2.0 * math.pi)
        r2 = t_d / (2.0 * math.pi)
        # Only the samples inside a ramp use its phase angle; the others get 0, so a
        # subnormal ramp time cannot overflow (and 0 * inf cannot make NaN).
        x1 = np.where(tc < t_a, tc, 0.0) * (2.0 * math.pi) / np.where(t_a > 0.0, t_a, 1.0)
        x2 = np.where(u < t_d, u, 0.0) * (2.0 * math.pi) / np.where(t_d > 0.0, t_d, 1.0)
        c1, c2 = np.cos(x1), np.cos(x2)
        s1 = acceleration * (0.25 * tc * tc + 0.5 * (c1 - 1.0) * r1 * r1)
        v1 = acceleration * (0.5 * tc - 0.5 * np.sin(x1) * r1)
        a1 = acceleration * (0.5 - 0.5 * c1)
        s3 = distance - deceleration * (0.25 * u * u + 0.5 * (c2 - 1.0) * r2 * r2)
        v3 = deceleration * (0.5 * u - 0.5 * np.sin(x2) * r2)
        a3 = -deceleration * (0.5 - 0.5 * c2)
    else:
        s1 = 0.5 * acceleration * tc * tc
        v1 = acceleration * tc
        a1 = acceleration + 0.0 * tc
        s3 = distance - 0.5 * deceleration * u * u
        v3 = deceleration * u
        a3 = -deceleration + 0.0 * u
    s2 = velocity * (tc - 0.5 * t_a)
    in1 = tc < t_a
    in3 = tc > t_v
    s = np.where(in1, s1, np.where(in3, s3, s2))
    v = np.where(in1, v1, np.where(in3, v3, velocity + 0.0 * tc))
    a = np.where(in1, a1, np.where(in3, a3, 0.0))
    rest = (t < 0.0) | (t >= t_e)
    if np.any(rest):
        s = np.where(t >= t_e, distance + 0.0 * s, np.where(t < 0.0, 0.0, s))
        v = np.where(rest, 0.0, v)
        a = np.where(rest, 0.0, a)
    return s, v, a


def sample_axis(sine, t, distance, t_a, t_v, t_e, velocity, acceleration, deceleration):
    """One axis at one time in plain floats: :func:`sample_arrays` for a scalar ``t``.

    The same formulas, in the same order of operations, and the same clamping (at rest at
    0 before 0 and at ``distance`` from ``t_e`` on), but only the formula of ``t``'s phase
    is evaluated, with :mod:`math` instead of numpy: a stream's producer samples one time
    per tick, where numpy's per-call overhead would dominate. The values equal those of
    :func:`sample_arrays` bit for bit wherever ``math.cos``/``math.sin`` equal numpy's.

    :param sine: ``True`` for the sine-squared profile, ``False`` for the trapezoid.
    :param t: time in seconds (float).
    :param distance: signed distance; ``velocity``, ``acceleration``, ``deceleration`` the
        signed peaks; ``t_a``, ``t_v``, ``t_e`` the phase times (floats).
    :returns: ``(s, v, a)`` as floats.
    """
    if t < 0.0:
        return 0.0, 0.0, 0.0
    if t >= t_e:
        return distance + 0.0, 0.0, 0.0
    tc = min(max(t, 0.0), t_e)     # (as the array path; NaN stays NaN)
    if tc < t_a:
        if sine:
            r1 = t_a / (2.0 * math.pi)
            x1 = tc * (2.0 * math.pi) / t_a
            c1 = math.cos(x1)
            return (acceleration * (0.25 * tc * tc + 0.5 * (c1 - 1.0) * r1 * r1),
                    acceleration * (0.5 * tc - 0.5 * math.sin(x1) * r1),
                    acceleration * (0.5 - 0.5 * c1))
        return 0.5 * acceleration * tc * tc, acceleration * tc, acceleration + 0.0 * tc
    if tc > t_v:
        u = t_e - tc
        if sine:
            t_d = t_e - t_v
            r2 = t_d / (2.0 * math.pi)
            x2 = (u if u < t_d else 0.0) * (2.0 * math.pi) / (t_d if t_d > 0.0 else 1.0)
            c2 = math.cos(x2)
            return (distance - deceleration * (0.25 * u * u + 0.5 * (c2 - 1.0) * r2 * r2),
                    deceleration * (0.5 * u - 0.5 * math.sin(x2) * r2),
                    -deceleration * (0.5 - 0.5 * c2))
        return distance - 0.5 * deceleration * u * u, deceleration * u, -deceleration + 0.0 * u
    return velocity * (tc - 0.5 * t_a), velocity + 0.0 * tc, 0.0


def sample_double_s(t, distance, jerk, jerk_time, accel_time, duration, derivatives=3):
    """Evaluate double-S profiles given by their phase times, broadcasting ``t``.

    Multi-axis trajectories call it with ``t`` of shape ``(N, 1)`` and per-axis parameter
    arrays of shape ``(n,)``. ``distance`` and ``jerk`` are signed (the sign of the motion);
    the peak acceleration is ``jerk * jerk_time`` and the cruise velocity
    ``jerk * jerk_time * (accel_time - jerk_time)``. The deceleration phase is the
    acceleration phase mirrored about ``duration / 2``: ``s(t) = h - s(t_e - t)``, so the end
    is exactly ``distance``.

    :param t: times in seconds.
    :param derivatives: 3 for ``(s, v, a)``, 4 for ``(s, v, a, jerk)``.
    :returns: the arrays of the broadcast shape; at rest (0 or ``distance``, no velocity,
        acceleration or jerk) before 0 and from ``duration`` on.
    """
    t = np.asarray(t, dtype=float)
    h = np.asarray(distance, dtype=float)
    J = np.asarray(jerk, dtype=float)
    t_j = np.asarray(jerk_time, dtype=float)
    t_a = np.asarray(accel_time, dtype=float)
    t_e = np.asarray(duration, dtype=float)
    A = J * t_j
    V = A * (t_a - t_j)
    tc = np.minimum(np.maximum(t, 0.0), t_e)
    back = t_e - tc
    late = back < tc
    tau = np.where(late, back, tc)          # time from the nearer end, in [0, t_e / 2]
    u = t_a - tau                           # time left in the ramp (< 0 in the cruise)
    seg1 = tau < t_j
    seg3 = (u <= t_j) & (u > 0.0)
    cruise = u <= 0.0
    tau2 = tau * tau
    u2 = u * u
    s = np.where(seg1, J * tau2 * tau / 6.0,
                 np.where(seg3, V * (0.5 * t_a - u) + J * u2 * u / 6.0,
                          np.where(cruise, V * (tau - 0.5 * t_a),
                                   A * ((3.0 * tau - 3.0 * t_j) * tau + t_j * t_j) / 6.0)))
    v = np.where(seg1, 0.5 * J * tau2,
                 np.where(seg3, V - 0.5 * J * u2,
                          np.where(cruise, V, A * (tau - 0.5 * t_j))))
    a = np.where(seg1, J * tau, np.where(seg3, J * u, np.where(cruise, 0.0, A)))
    s = np.where(late, h - s, s)
    a = np.where(late, -a, a)
    rest = (t < 0.0) | (t >= t_e)
    s = np.where(t >= t_e, h + 0.0 * s, np.where(t < 0.0, 0.0, s))
    v = np.where(rest, 0.0, v)
    a = np.where(rest, 0.0, a)
    if derivatives == 3:
        return s, v, a
    # The jerk, right-continuous: +J, 0, -J up to the cruise, -J, 0, +J down from it.
    d = t_e - t_a
    jk = np.where(tc < t_j, J, np.where(tc < t_a - t_j, 0.0, np.where(tc < t_a, -J, np.where(
        tc < d, 0.0, np.where(tc < d + t_j, -J, np.where(tc < t_e - t_j, 0.0, J))))))
    jk = np.where(rest, 0.0, jk)
    return s, v, a, jk


def sample_double_s_axis(t, distance, jerk, jerk_time, accel_time, duration,
                         with_jerk=False):
    """One axis at one time in plain floats: :func:`sample_double_s` for a scalar ``t``.

    The same formulas in the same order of operations, and the same clamping, but only
    ``t``'s segment is evaluated and no numpy call is made (a stream's producer samples one
    time per tick); the values equal :func:`sample_double_s`'s bit for bit.

    :param t: time in seconds (float); the other parameters as in :func:`sample_double_s`
        (floats).
    :param with_jerk: also return the jerk.
    :returns: ``(s, v, a)``, or ``(s, v, a, jerk)`` with ``with_jerk``, as floats.
    """
    h, J, t_j, t_a, t_e = distance, jerk, jerk_time, accel_time, duration
    if t < 0.0 or t >= t_e:
        s = 0.0 if t < 0.0 else h + 0.0
        return (s, 0.0, 0.0, 0.0) if with_jerk else (s, 0.0, 0.0)
    A = J * t_j
    V = A * (t_a - t_j)
    tc = min(max(t, 0.0), t_e)     # (as the array path; NaN stays NaN)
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
    if not with_jerk:
        return s, v, a
    # The jerk, right-continuous: +J, 0, -J up to the cruise, -J, 0, +J down from it.
    d = t_e - t_a
    jk = (J if tc < t_j else 0.0 if tc < t_a - t_j else -J if tc < t_a else 0.0 if tc < d
          else -J if tc < d + t_j else 0.0 if tc < t_e - t_j else J)
    return s, v, a, jk


def reference_sample(traj, t, with_jerk=False):
    """Positions, velocities, accelerations (and jerks) of a PTP trajectory at ``t``.

    :param traj: a ``PTPTrajectory`` or ``JerkPTPTrajectory``.
    :param t: ``(N,)`` times, any order.
    :returns: ``(q, qd, qdd)`` (and ``qddd`` for the double-S with ``with_jerk``), each
        ``(N, n)``.
    """
    tt = np.asarray(t, dtype=float).reshape(-1, 1)
    t_a, t_v, t_e = traj.phase_times.T
    sgn = np.sign(traj.distance)
    if traj.profile == 'jerk':
        dist = np.where(np.abs(traj.distance) < 2.2250738585072014e-308,
                        np.copysign(0.0, traj.distance), traj.distance)
        out = sample_double_s(tt, dist, np.sign(dist) * traj.peak_jerk, traj.jerk_times,
                              t_a, t_e, 4 if with_jerk else 3)
    else:
        out = sample_arrays(traj.profile, tt, traj.distance, t_a, t_v, t_e,
                            sgn * traj.peak_velocity, sgn * traj.peak_acceleration,
                            sgn * traj.peak_deceleration)
    q = np.where(tt >= t_e, traj.goal, traj.start + out[0])
    return (q,) + tuple(out[1:])
