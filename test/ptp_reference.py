"""The sampling formulas as plain numpy / Python, before they were compiled kernels.

Copied from the code the kernels of ``cp_ptp_planner.core.profile_kernels`` replaced (the
array closed forms ``sample_arrays`` and ``sample_double_s``, the one-float functions
``sample_axis`` and ``sample_double_s_axis``), so the tests compare the kernels with an
independent implementation and not with themselves. ``reference_sample`` is the general
(any order of times) path a multi-axis PTP trajectory took: every axis's closed form at
``(N, 1)`` times, the goal exactly from the axis's ``t_e`` on. ``reference_plan`` is the
trapezoid / sine planning of ``plan_ptp`` in plain Python floats, before it became one
kernel call.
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


# ------------------------------------------------------------------ planning (before kernels)
# The per-axis planning of trapezoid and sine-squared motions in plain Python floats, as
# ``plan_ptp`` and ``PTPTrajectory`` did it before the planning became one kernel call
# (``profile_kernels.plan_axes`` and ``axis_rows``); copied from that code.

_RTOL = 1e-9
_MIN_DISTANCE = 2.2250738585072014e-308


def time_optimal_axis(k, distance, max_velocity, max_acceleration, max_deceleration):
    """One axis's time-optimal ``(v, t_a, t_d, t_e)`` in plain floats."""
    c = 0.5 * k * (1.0 / max_acceleration + 1.0 / max_deceleration)
    v = min(max_velocity, math.sqrt(distance / c))
    t_a = k * v / max_acceleration
    t_d = k * v / max_deceleration
    t_e = distance / v + 0.5 * (t_a + t_d) if v > 0.0 else 0.0
    return v, t_a, t_d, t_e


def stretched_axis(k, distance, duration, max_velocity, max_acceleration, max_deceleration):
    """One axis stretched to ``duration``, full ramp accelerations: ``(v, t_a, t_d)``."""
    c = 0.5 * k * (1.0 / max_acceleration + 1.0 / max_deceleration)
    disc = max(duration * duration - 4.0 * c * distance, 0.0)
    denom = duration + math.sqrt(disc)
    v = 2.0 * distance / (denom if denom > 0.0 else 1.0) if distance > 0.0 else 0.0
    v = min(v, max_velocity)
    t_a = k * v / max_acceleration
    t_d = k * v / max_deceleration
    total = t_a + t_d
    if total > duration:
        scale = duration / total
        return v, t_a * scale, t_d * scale
    return v, t_a, t_d


def min_ramp_timing(k, distance, duration, max_velocity, max_acceleration,
                    max_deceleration, min_ramp_time):
    """Stretched timing with ramps of at least ``min_ramp_time`` (numpy arrays)."""
    s = np.asarray(distance, dtype=float)
    T = np.asarray(duration, dtype=float)
    a = np.asarray(max_acceleration, dtype=float)
    d = np.asarray(max_deceleration, dtype=float)
    v_max = np.asarray(max_velocity, dtype=float)
    W = np.maximum(np.minimum(T, 2.0 * (T - s / v_max)), 0.0)
    floor_a = np.minimum(min_ramp_time, W * d / (a + d))
    floor_d = np.minimum(min_ramp_time, W * a / (a + d))
    brk_a, brk_d = a * floor_a / k, d * floor_d / k
    low, high = np.minimum(brk_a, brk_d), np.maximum(brk_a, brk_d)

    def smaller_root(quad, lin, real=False):
        disc = lin * lin - 4.0 * quad * s
        denom = lin + np.sqrt(np.maximum(disc, 0.0))
        root = 2.0 * s / np.where(denom > 0.0, denom, 1.0)
        return np.where(((disc >= 0.0) | real) & (lin > 0.0), root, np.inf)

    v1 = smaller_root(0.0, T - 0.5 * (floor_a + floor_d))
    a_first = brk_a <= brk_d
    v2 = smaller_root(0.5 * k / np.where(a_first, a, d),
                      T - 0.5 * np.where(a_first, floor_d, floor_a))
    v3 = smaller_root(0.5 * k * (1.0 / a + 1.0 / d), T, real=True)
    v = np.where(v1 <= low, v1, np.where(v2 <= high, v2, v3))
    v = np.where(s > 0.0, np.minimum(v, v_max), 0.0)
    t_a = np.where(s > 0.0, np.maximum(k * v / a, floor_a), 0.0)
    t_d = np.where(s > 0.0, np.maximum(k * v / d, floor_d), 0.0)
    total = t_a + t_d
    scale = np.where(total > T, T / np.where(total > 0.0, total, 1.0), 1.0)
    return v, t_a * scale, t_d * scale


def decel_start(t_a, t_d, t_e):
    """``t_v = t_e - t_d`` in ``[t_a, t_e]``, one ulp earlier against rounding."""
    t_v = min(max(t_e - t_d, t_a), t_e)
    if t_e - t_v < t_d and t_v > t_a:
        t_v = max(math.nextafter(t_v, -math.inf), t_a)
    return t_v


def _magnitudes(distance):
    return [x if x >= _MIN_DISTANCE else 0.0 for x in np.abs(distance).tolist()]


def full_sync_phase_times(k, distances, max_velocity, max_acceleration, max_deceleration,
                          duration=None, min_ramp_time=0.0):
    """Shared ``(t_a, t_v, t_e, t_e_min)`` of a fully synchronous motion."""
    mag = _magnitudes(distances)
    if not any(mag):
        t = 0.0 if duration is None else float(duration)
        return 0.0, t, t, 0.0
    n = len(mag)
    vm, am, dm = (np.broadcast_to(np.asarray(x, dtype=float), (n,)).tolist()
                  for x in (max_velocity, max_acceleration, max_deceleration))
    t_vel = max(map(float.__truediv__, mag, vm))
    p_a = k * max(map(float.__truediv__, mag, am))
    p_d = k * max(map(float.__truediv__, mag, dm))
    q = 0.5 * (p_a + p_d)
    d_eff = max(t_vel, math.sqrt(q))
    t_min = d_eff + q / d_eff
    t_e = t_min
    if duration is not None and duration > t_min and min_ramp_time > 0.0:
        t_e = float(duration)
        _, t_a, t_d = (float(x) for x in min_ramp_timing(k, 1.0, t_e, 1.0 / t_vel, k / p_a,
                                                         k / p_d, min_ramp_time))
        t_v = min(max(t_e - t_d, t_a), t_e)
        return t_a, t_v, t_e, t_min
    if duration is not None and duration > t_min:
        t_e = float(duration)
        d_eff = max(0.5 * (t_e + math.sqrt(max(t_e * t_e - 4.0 * q, 0.0))), t_vel)
    t_a, t_d = p_a / d_eff, p_d / d_eff
    t_v = min(max(t_e - t_d, t_a), t_e)
    return t_a, t_v, t_e, t_min


def _peaks(k, distance, t_a, t_v, t_e):
    t_d = t_e - t_v
    if distance > 0.0 and t_a > 0.0 and t_d > 0.0:
        vel = distance / (t_e - 0.5 * (t_a + t_d))
        return vel, k * vel / t_a, k * vel / t_d
    return 0.0, 0.0, 0.0


def reference_plan(start, goal, vm, am, dm, k, sync, T=None, T_min=None, tau=0.0):
    """Plan a checked request as ``plan_ptp`` did before its kernel: the phase times.

    :param vm: ``(n,)`` scaled limits (also ``am``, ``dm``); ``sync`` a string.
    :returns: ``(phases (n, 3), t_opt, peaks (3, n), signed peaks (3, n), progress row
        (9,))``, or ``('too short', t_opt, lead)`` when ``T`` is below the minimum.
    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    vm, am, dm = (np.asarray(x, dtype=float) for x in (vm, am, dm))
    n = start.size
    mag = _magnitudes(goal - start)
    limits = list(zip(vm.tolist(), am.tolist(), dm.tolist()))
    optimal = [time_optimal_axis(k, s, *lim) for s, lim in zip(mag, limits)]
    t_each = [x[3] for x in optimal]
    lead = t_each.index(max(t_each))

    def target_of(t_opt):
        if T is not None:
            if T < t_opt * (1.0 - _RTOL):
                return 'too short'
            return max(T, t_opt)
        if T_min is not None and T_min > t_opt:
            return T_min
        return None

    if sync == 'full':
        t_a, t_v, t_e, t_opt = full_sync_phase_times(k, goal - start, vm, am, dm)
        target = target_of(t_opt)
        if target == 'too short':
            return target, t_opt, lead
        if target is not None and target > t_e:
            t_a, t_v, t_e, _ = full_sync_phase_times(k, goal - start, vm, am, dm,
                                                     duration=target, min_ramp_time=tau)
        phases = np.array([[t_a, t_v, t_e]] * n)
    else:
        t_opt = max(t_each)
        target = target_of(t_opt)
        if target == 'too short':
            return target, t_opt, lead
        if sync == 'sync':
            goal_t = [t_opt if target is None else max(target, t_opt)] * n
        elif T is not None:
            goal_t = [target] * n
        elif T_min is not None:
            goal_t = [max(x, T_min) for x in t_each]
        else:
            goal_t = t_each
        stretch = [i for i in range(n) if goal_t[i] > t_each[i]]
        ramps = [(x[1], x[2]) for x in optimal]
        if stretch and tau > 0.0:
            idx = np.array(stretch)
            _, ts_a, ts_d = min_ramp_timing(k, np.array(mag)[idx], np.array(goal_t)[idx],
                                            vm[idx], am[idx], dm[idx], tau)
            for i, x, y in zip(stretch, ts_a.tolist(), ts_d.tolist()):
                ramps[i] = (x, y)
        else:
            for i in stretch:
                ramps[i] = stretched_axis(k, mag[i], goal_t[i], *limits[i])[1:]
        phases = np.array([(t_a, decel_start(t_a, t_d, t_end), t_end)
                           for (t_a, t_d), t_end in zip(ramps, goal_t)]).reshape(n, 3)
    peaks = np.array([_peaks(k, s, *pt) for s, pt in zip(mag, phases.tolist())]
                     ).reshape(-1, 3).T
    signed = np.sign(goal - start) * peaks
    progress = np.zeros(9)
    if sync == 'full':
        t_a, t_v, t_e = phases[0].tolist()
        progress = np.array([0.0, 1.0, 1.0, t_a, t_v, t_e, *_peaks(k, 1.0, t_a, t_v, t_e)])
    return phases, t_opt, peaks, signed, progress


# The double-S planning in plain Python floats (``double_s.time_optimal_axis``,
# ``stretched_axis`` and ``ptp_jerk.plan_jerk_axes`` before their kernels).

_SQRT3 = math.sqrt(3.0)


def _ramp_times_axis(v, a, j):
    t_j = min(math.sqrt(v / j), a / j)
    if t_j * t_j * j >= v:
        return t_j, 2.0 * t_j
    return t_j, t_j + v / (j * (t_j if t_j > 0.0 else 1.0))


def double_s_time_optimal_axis(distance, max_velocity, max_acceleration, max_jerk):
    """One double-S axis's time-optimal ``(v, t_j, t_a, t_v, t_e)``."""
    h, a, j = distance, max_acceleration, max_jerk
    r = a / j
    if h >= 2.0 * a * r * r:
        v = 2.0 * h / (r + math.sqrt(r * r + 4.0 * h / a))
    else:
        c = math.cbrt(0.5 * h)
        v = c * c * math.cbrt(j)
    v = min(max_velocity, v)
    t_j, t_a = _ramp_times_axis(v, a, j)
    t_v = max(h / v - t_a, 0.0) if v > 0.0 and v >= max_velocity else 0.0
    return v, t_j, t_a, t_v, 2.0 * t_a + t_v


def double_s_stretched_axis(distance, duration, max_velocity, max_acceleration, max_jerk,
                            optimal_velocity):
    """One double-S axis stretched to ``duration``: ``(v, t_j, t_a, t_v)``."""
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
    t_j, t_a = _ramp_times_axis(v, a, j)
    t_a_cap = min(t_a, 0.5 * T)
    return v, min(t_j, 0.5 * t_a_cap), t_a_cap, max(T - 2.0 * t_a_cap, 0.0)


def reference_jerk_plan(start, goal, vm, am, jm, sync, T=None, T_min=None):
    """Plan a checked double-S request as ``plan_jerk_axes`` did before its kernel.

    :returns: ``(jerk_times (n,), phases (n, 3), t_opt, peaks (3, n): jerk, acceleration,
        velocity, signed jerk (n,), progress jerk)`` or ``('too short', t_opt, lead)``.
    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    n = start.size
    mag = _magnitudes(goal - start)
    limits = list(zip(*(np.asarray(x, dtype=float).tolist() for x in (vm, am, jm))))
    optimal = [double_s_time_optimal_axis(s, *x) for s, x in zip(mag, limits)]
    t_each = [x[4] for x in optimal]
    lead = t_each.index(max(t_each))

    def target_of(t_opt):
        if T is not None:
            if T < t_opt * (1.0 - _RTOL):
                return 'too short'
            return max(T, t_opt)
        if T_min is not None and T_min > t_opt:
            return T_min
        return None

    lam_jerk = 0.0
    if sync == 'full':
        moving = [i for i, m in enumerate(mag) if m > 0.0]
        lim = None if not moving else tuple(
            min(x[i] / mag[i] for i in moving)
            for x in (np.asarray(y, dtype=float).tolist() for y in (vm, am, jm)))
        if lim is None:
            t_j = t_a = t_opt = 0.0
        else:
            v_lam, t_j, t_a, _, t_opt = double_s_time_optimal_axis(1.0, *lim)
            lam_jerk = lim[2]
        target = target_of(t_opt)
        if target == 'too short':
            return target, t_opt, lead
        t_e = t_opt
        if target is not None and target > t_opt:
            t_e = target
            if lim is not None:
                _, t_j, t_a, _ = double_s_stretched_axis(1.0, target, *lim, v_lam)
        t_js = np.full(n, t_j)
        phases = np.array([[t_a, t_e - t_a, t_e]] * n)
        jerk = np.array(mag) * lam_jerk
    else:
        t_opt = max(t_each)
        target = target_of(t_opt)
        if target == 'too short':
            return target, t_opt, lead
        if sync == 'sync':
            goal_t = [t_opt if target is None else max(target, t_opt)] * n
        elif target is not None:
            goal_t = [max(x, target) for x in t_each]
        else:
            goal_t = t_each
        rows = []
        for s, x, opt, t_end in zip(mag, limits, optimal, goal_t):
            if t_end > opt[4]:
                _, t_j, t_a, _ = double_s_stretched_axis(s, t_end, *x, opt[0])
                rows.append((t_j, t_a, t_end - t_a, t_end))
            else:
                rows.append((opt[1], opt[2], opt[4] - opt[2], opt[4]))
        rows = np.array(rows).reshape(n, 4)
        t_js, phases = rows[:, 0].copy(), rows[:, 1:].copy()
        jerk = np.asarray(jm, dtype=float)
    d = goal - start
    dist = np.where(np.abs(d) < _MIN_DISTANCE, np.copysign(0.0, d), d)
    t_a = phases[:, 0]
    peak_jerk = np.where((dist != 0.0) & (t_a > 0.0), jerk, 0.0)
    peak_acc = peak_jerk * t_js
    peaks = np.array([peak_jerk, peak_acc, peak_acc * (t_a - t_js)])
    return t_js, phases, t_opt, peaks, np.sign(dist) * peak_jerk, lam_jerk
