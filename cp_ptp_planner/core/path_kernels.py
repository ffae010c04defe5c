"""Compiled kernels of a Cartesian plan: spline sampling and the IK pass of a UR-shaped arm.

Every function here loops over the samples of a path in machine code (numba, see
:mod:`cp_ptp_planner.core.compiled`: compiled at import, cached on disk, the GIL released).
They replace numpy code whose arrays had inner dimensions of 3 and 6, where numpy's
per-call overhead (about 1 us a call, some 150 calls an IK pass) and its short inner loops
cost more than the arithmetic. The formulas are those the numpy code evaluated, operation
for operation where the order matters; the callers in :mod:`cp_ptp_planner.core.ik` and
:mod:`cp_ptp_planner.core.joint_path` keep every check (inputs, results, NaN handling) in
Python, and the kernels report failures as values (NaN, a status), never by raising.

- :func:`ur_branches`: the closed form of :class:`~cp_ptp_planner.core.ik.AnalyticIK` for
  chosen branches of every pose (its ``solve`` and ``solve_branch``).
- :func:`poe_chain`: the product-of-exponentials chain (tip pose, current joint axes and
  points) of every configuration.
- :func:`jacobians`, :func:`jacobian_rate_times`: the tip Jacobians and ``Jdot qd`` from a
  chain.
- :func:`path_rates`: the exact rates of a pass, ``qd = J^-1 [v; w]`` and
  ``qdd = J^-1 ([a; alpha] - Jdot qd)``, with the inverses (LU with partial pivoting, as
  LAPACK's ``getrf``/``getri`` that ``numpy.linalg.inv`` calls) and two lower bounds of
  the smallest singular value per sample.
- :func:`spline_parameters`, :func:`arc_lengths`, :func:`row_searchsorted`,
  :func:`spline_derivatives`: a cubic spline's arc-length inversion (table bracket,
  Hermite start, safeguarded Newton), its points, unit tangents and curvature vectors
  (:class:`~cp_ptp_planner.core.paths.HermiteSplinePath`,
  :class:`~cp_ptp_planner.core.paths.BezierSplinePath`).
- :func:`spline_rotations`, :func:`exp3_rows`, :func:`right_jacobian_rows`: the
  orientation along a spline (rotation, angular velocity per metre and its derivative)
  and the batched SO(3) exponential and right Jacobian
  (:mod:`cp_ptp_planner.core.cartesian`).

Where each one is used and what was measured: ``doc/planning_speed.md``, "Compiled
kernels".

The geometry arrays come from :class:`~cp_ptp_planner.core.ik.AnalyticIK`: ``axes``,
``points`` ``(6, 3)``, ``K``, ``K2`` ``(6, 3, 3)`` (``[w_i]x`` and its square), ``home``
``(12,)`` (the tip rotation at ``q = 0`` row by row, then its translation) and ``consts``
(the closed form's constants, laid out as :data:`CONSTS`).
"""

import math

import numpy as np

from cp_ptp_planner.core.compiled import kernel

__all__ = ['CONSTS', 'jacobian_rate_times', 'jacobians', 'path_rates', 'poe_chain',
           'ur_branches']

#: Layout of the closed form's ``consts`` array: ``name: (start, length)``.
CONSTS = {
    'c56_tip': (0, 3),      # crossing point of axes 5 and 6 in tip coordinates
    'w6_tip': (3, 3),       # axis 6 in tip coordinates
    'e1': (6, 3),           # plane of the parallel joints: basis vectors
    'e2': (9, 3),
    'l2': (12, 2),          # the links between axes 2-3 and 3-4 in that plane
    'l3': (14, 2),
    'w1_cross_w2': (16, 3),
    'd4': (19, 1),          # offset of the wrist point along the parallel axes
    'w1_dot_w2': (20, 1),
    'a5': (21, 1),          # w2 . R5 w6 = a5 cos q5 + b5 sin q5 + k5
    'b5': (22, 1),
    'k5': (23, 1),
    'n2': (24, 1),          # link lengths |l2|, |l3| and the angle between them
    'n3': (25, 1),
    'phi23': (26, 1),
    'sign3': (27, 1),       # joints 3, 4 turn about +w2 times these
    'sign4': (28, 1),
}
CONSTS_SIZE = 29

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_SINGULAR_Q6 = 1e-12        # |vp| |mp| below this: q6 undefined (wrist singularity)
_ACOS_SLACK = 1e-9          # |cos| up to 1 + this is clipped to 1, beyond it: no solution


@kernel('float64(float64)', error_model='numpy')
def _wrap(angle):
    """Angle into ``[-pi, pi)`` (numpy's ``(a + pi) % 2 pi - pi``)."""
    return (angle + _PI) % _TWO_PI - _PI


@kernel('float64(float64, float64)', error_model='numpy')
def _acos_ratio(value, radius):
    """``acos(value / radius)``, clipped within the slack, NaN beyond it."""
    c = value / radius
    if not abs(c) <= 1.0 + _ACOS_SLACK:
        return math.nan
    return math.acos(min(max(c, -1.0), 1.0))


@kernel('void(float64[:, :, ::1], float64[:, :, ::1], int64, float64[::1], float64, float64, '
        'float64[::1])')
def _turn(K, K2, i, x, sin, cm, out):
    """``out = x + sin K_i x + cm K_i^2 x`` (Rodrigues about axis ``i`` through 0)."""
    for r in range(3):
        kx = K[i, r, 0] * x[0] + K[i, r, 1] * x[1] + K[i, r, 2] * x[2]
        k2x = K2[i, r, 0] * x[0] + K2[i, r, 1] * x[1] + K2[i, r, 2] * x[2]
        out[r] = x[r] + sin * kx + cm * k2x


@kernel('void(float64[:, :, ::1], float64[:, :, ::1], int64, float64[:, ::1], float64[::1], '
        'float64, float64, float64[::1])')
def _turn_about(K, K2, i, points, x, sin, cm, out):
    """Rodrigues about axis ``i`` through ``points[i]``: ``c + Rot (x - c)``."""
    d0, d1, d2 = x[0] - points[i, 0], x[1] - points[i, 1], x[2] - points[i, 2]
    for r in range(3):
        kx = K[i, r, 0] * d0 + K[i, r, 1] * d1 + K[i, r, 2] * d2
        k2x = K2[i, r, 0] * d0 + K2[i, r, 1] * d1 + K2[i, r, 2] * d2
        out[r] = (x[r] - points[i, r] + sin * kx + cm * k2x) + points[i, r]


@kernel('void(float64[:, ::1], float64[:, ::1], float64[:, ::1], float64[::1], '
        'float64[:, ::1], float64[:, ::1], float64[:, :, ::1], float64[:, :, ::1], '
        'float64[::1], float64[::1], float64[:, :, ::1], float64[:, :, ::1])',
        error_model='numpy')
def ur_branches(P, R, signs, hint, axes, points, K, K2, home, consts, out, alt):
    """Closed-form IK of the branches ``signs`` of every pose ``(P[k], R[k])``.

    The equations of :class:`~cp_ptp_planner.core.ik.AnalyticIK` (wrist point, ``q1``,
    ``q5``, ``q6``, the planar arm), evaluated per pose and branch.

    :param P: ``(N, 3)`` tip positions, base frame.
    :param R: ``(N, 9)`` tip rotations, row by row.
    :param signs: ``(B, 3)`` the ``+-acos`` choices of shoulder, wrist and elbow (+1, -1).
    :param hint: ``(N,)`` ``q6`` where it is undefined (wrist singularity).
    :param out: ``(N, B, 6)`` filled with the angles in ``[-pi, pi)``, NaN where the pose
        lacks the branch.
    :param alt: ``(N, B, 3)`` filled with the other choices' ``q1``, ``q5``, ``q3``.
    """
    N, B = P.shape[0], signs.shape[0]
    c56 = consts[0:3]
    w6t = consts[3:6]
    e1 = consts[6:9]
    e2 = consts[9:12]
    l20, l21, l30, l31 = consts[12], consts[13], consts[14], consts[15]
    w12x = consts[16:19]
    d4, w12 = consts[19], consts[20]
    a5, b5, k5 = consts[21], consts[22], consts[23]
    n2, n3, phi23 = consts[24], consts[25], consts[26]
    sign3, sign4 = consts[27], consts[28]
    w1, w2, w6 = axes[0], axes[1], axes[5]
    c0, c1 = points[0], points[1]
    base5 = math.atan2(b5, a5)
    radius5 = math.hypot(a5, b5)
    base3 = -phi23
    radius3 = 2.0 * n2 * n3
    x = np.empty(3)
    n = np.empty(3)
    m = np.empty(3)
    v = np.empty(3)
    tmp = np.empty(3)
    g = np.empty(3)
    p4 = np.empty(3)
    RT = np.empty(9)
    tT = np.empty(3)
    for k in range(N):
        Rk = R[k]
        # 1. The crossing point of axes 5 and 6, from the point of axis 1.
        for r in range(3):
            x[r] = (Rk[3 * r] * c56[0] + Rk[3 * r + 1] * c56[1] + Rk[3 * r + 2] * c56[2]
                    + P[k, r]) - c0[r]
        # 2. q1: n(q1) . x = d4 with n(q1) = Rot(w1, q1) w2.
        ux = x[0] * w1[0] + x[1] * w1[1] + x[2] * w1[2]
        A = x[0] * w2[0] + x[1] * w2[1] + x[2] * w2[2] - w12 * ux
        Bq = x[0] * w12x[0] + x[1] * w12x[1] + x[2] * w12x[2]
        base1 = math.atan2(Bq, A)
        half1 = _acos_ratio(d4 - w12 * ux, math.hypot(A, Bq))
        # The target's axis 6 (for q5), and the flange pose R_T = R RM^T, t_T = P - R_T pM.
        z0 = Rk[0] * w6t[0] + Rk[1] * w6t[1] + Rk[2] * w6t[2]
        z1 = Rk[3] * w6t[0] + Rk[4] * w6t[1] + Rk[5] * w6t[2]
        z2 = Rk[6] * w6t[0] + Rk[7] * w6t[1] + Rk[8] * w6t[2]
        for r in range(3):
            for col in range(3):
                RT[3 * r + col] = (Rk[3 * r] * home[3 * col] + Rk[3 * r + 1] * home[3 * col + 1]
                                   + Rk[3 * r + 2] * home[3 * col + 2])
        for r in range(3):
            tT[r] = P[k, r] - (RT[3 * r] * home[9] + RT[3 * r + 1] * home[10]
                               + RT[3 * r + 2] * home[11])
        for b in range(B):
            s1, s5, s3 = signs[b, 0], signs[b, 1], signs[b, 2]
            q1 = base1 + s1 * half1
            q1_alt = base1 - s1 * half1
            sin1, cm1 = math.sin(q1), 1.0 - math.cos(q1)
            _turn(K, K2, 0, w2, sin1, cm1, n)
            # 3. q5: n . z = a5 cos q5 + b5 sin q5 + k5.
            half5 = _acos_ratio(n[0] * z0 + n[1] * z1 + n[2] * z2 - k5, radius5)
            q5 = base5 + s5 * half5
            q5_alt = base5 - s5 * half5
            # 4. q6 turns v = RM R^T n into m = Rot(w5, -q5) w2 about w6.
            for col in range(3):
                tmp[col] = Rk[col] * n[0] + Rk[3 + col] * n[1] + Rk[6 + col] * n[2]
            for r in range(3):
                v[r] = home[3 * r] * tmp[0] + home[3 * r + 1] * tmp[1] + home[3 * r + 2] * tmp[2]
            sin5, cm5 = -math.sin(q5), 1.0 - math.cos(q5)
            _turn(K, K2, 4, w2, sin5, cm5, m)
            vw = v[0] * w6[0] + v[1] * w6[1] + v[2] * w6[2]
            mw = m[0] * w6[0] + m[1] * w6[1] + m[2] * w6[2]
            vp0, vp1, vp2 = v[0] - vw * w6[0], v[1] - vw * w6[1], v[2] - vw * w6[2]
            mp0, mp1, mp2 = m[0] - mw * w6[0], m[1] - mw * w6[1], m[2] - mw * w6[2]
            cr0 = v[1] * m[2] - v[2] * m[1]
            cr1 = v[2] * m[0] - v[0] * m[2]
            cr2 = v[0] * m[1] - v[1] * m[0]
            q6 = math.atan2(cr0 * w6[0] + cr1 * w6[1] + cr2 * w6[2],
                            v[0] * m[0] + v[1] * m[1] + v[2] * m[2] - vw * mw)
            if (math.sqrt((vp0 * vp0 + vp1 * vp1 + vp2 * vp2)
                          * (mp0 * mp0 + mp1 * mp1 + mp2 * mp2)) < _SINGULAR_Q6):
                q6 = hint[k]
            # 5. G = T1^-1 T M^-1 T6^-1 T5^-1 = T2 T3 T4, applied to e1 and to c4 only.
            sin6, cm6 = -math.sin(q6), 1.0 - math.cos(q6)
            _turn(K, K2, 4, e1, sin5, cm5, tmp)
            _turn(K, K2, 5, tmp, sin6, cm6, g)
            _turn_about(K, K2, 4, points, points[3], sin5, cm5, tmp)
            _turn_about(K, K2, 5, points, tmp, sin6, cm6, p4)
            for r in range(3):
                tmp[r] = RT[3 * r] * g[0] + RT[3 * r + 1] * g[1] + RT[3 * r + 2] * g[2]
            _turn(K, K2, 0, tmp, -sin1, cm1, g)
            for r in range(3):
                tmp[r] = (RT[3 * r] * p4[0] + RT[3 * r + 1] * p4[1] + RT[3 * r + 2] * p4[2]
                          + tT[r])
            _turn_about(K, K2, 0, points, tmp, -sin1, cm1, p4)
            q234 = math.atan2(g[0] * e2[0] + g[1] * e2[1] + g[2] * e2[2],
                              g[0] * e1[0] + g[1] * e1[1] + g[2] * e1[2])
            d0, d1, d2 = p4[0] - c1[0], p4[1] - c1[1], p4[2] - c1[2]
            D0 = d0 * e1[0] + d1 * e1[1] + d2 * e1[2]
            D1 = d0 * e2[0] + d1 * e2[1] + d2 * e2[2]
            half3 = _acos_ratio(D0 * D0 + D1 * D1 - n2 ** 2 - n3 ** 2, radius3)
            th3 = base3 + s3 * half3
            th3_alt = base3 - s3 * half3
            cos3, sin3 = math.cos(th3), math.sin(th3)
            u0 = l20 + cos3 * l30 - sin3 * l31
            u1 = l21 + sin3 * l30 + cos3 * l31
            th2 = math.atan2(u0 * D1 - u1 * D0, u0 * D0 + u1 * D1)
            th4 = q234 - th2 - th3
            out[k, b, 0] = _wrap(q1)
            out[k, b, 1] = _wrap(th2)
            out[k, b, 2] = _wrap(sign3 * th3)
            out[k, b, 3] = _wrap(sign4 * th4)
            out[k, b, 4] = _wrap(q5)
            out[k, b, 5] = _wrap(q6)
            alt[k, b, 0] = _wrap(q1_alt)
            alt[k, b, 1] = _wrap(q5_alt)
            alt[k, b, 2] = _wrap(sign3 * th3_alt)


@kernel('void(float64[:, ::1], float64[:, ::1], float64[:, ::1], float64[:, :, ::1], '
        'float64[:, :, ::1], float64[::1], float64[:, ::1], float64[:, ::1], float64[:, ::1], '
        'float64[:, ::1])')
def poe_chain(Q, axes, points, K, K2, home, p, Rt, ax, pt):
    """Product-of-exponentials chain of every configuration ``Q[k]``.

    ``R_<i+1 = R_<i + sin q_i R_<i K_i + (1 - cos q_i) R_<i K_i^2`` and
    ``t_<i+1 = c_i' - R_<i+1 c_i`` with ``c_i' = R_<i c_i + t_<i``, the point of axis ``i``
    now.

    :param Q: ``(N, 6)`` configurations.
    :param p: ``(N, 3)`` filled with the tip positions.
    :param Rt: ``(N, 9)`` filled with the tip rotations, row by row.
    :param ax: ``(N, 18)`` filled with the current joint axes (joint by joint).
    :param pt: ``(N, 18)`` filled with a point on each.
    """
    R = np.empty(9)
    Rn = np.empty(9)
    t = np.empty(3)
    for k in range(Q.shape[0]):
        s, cm = math.sin(Q[k, 0]), 1.0 - math.cos(Q[k, 0])
        for e in range(9):
            eye = 1.0 if e % 4 == 0 else 0.0
            R[e] = (eye + s * K[0, e // 3, e % 3]) + cm * K2[0, e // 3, e % 3]
        for r in range(3):
            t[r] = points[0, r] - (R[3 * r] * points[0, 0] + R[3 * r + 1] * points[0, 1]
                                   + R[3 * r + 2] * points[0, 2])
            ax[k, r] = axes[0, r]
            pt[k, r] = points[0, r]
        for i in range(1, 6):
            s, cm = math.sin(Q[k, i]), 1.0 - math.cos(Q[k, i])
            for r in range(3):
                ax[k, 3 * i + r] = (R[3 * r] * axes[i, 0] + R[3 * r + 1] * axes[i, 1]
                                    + R[3 * r + 2] * axes[i, 2])
                pt[k, 3 * i + r] = (R[3 * r] * points[i, 0] + R[3 * r + 1] * points[i, 1]
                                    + R[3 * r + 2] * points[i, 2]) + t[r]
            for r in range(3):
                for col in range(3):
                    rk = (R[3 * r] * K[i, 0, col] + R[3 * r + 1] * K[i, 1, col]
                          + R[3 * r + 2] * K[i, 2, col])
                    rk2 = (R[3 * r] * K2[i, 0, col] + R[3 * r + 1] * K2[i, 1, col]
                           + R[3 * r + 2] * K2[i, 2, col])
                    Rn[3 * r + col] = (R[3 * r + col] + s * rk) + cm * rk2
            R[:] = Rn
            for r in range(3):
                t[r] = pt[k, 3 * i + r] - (R[3 * r] * points[i, 0] + R[3 * r + 1] * points[i, 1]
                                           + R[3 * r + 2] * points[i, 2])
        for r in range(3):
            p[k, r] = (R[3 * r] * home[9] + R[3 * r + 1] * home[10]
                       + R[3 * r + 2] * home[11]) + t[r]
            for col in range(3):
                Rt[k, 3 * r + col] = (R[3 * r] * home[col] + R[3 * r + 1] * home[3 + col]
                                      + R[3 * r + 2] * home[6 + col])


@kernel('void(float64[::1], float64[::1], float64[::1], float64[::1])')
def _jacobian_one(p, ax, pt, J):
    """``J`` (36, row-major 6 x 6): the tip Jacobian of one chain (linear rows first)."""
    for i in range(6):
        a0, a1, a2 = ax[3 * i], ax[3 * i + 1], ax[3 * i + 2]
        d0, d1, d2 = p[0] - pt[3 * i], p[1] - pt[3 * i + 1], p[2] - pt[3 * i + 2]
        J[i] = a1 * d2 - a2 * d1
        J[6 + i] = a2 * d0 - a0 * d2
        J[12 + i] = a0 * d1 - a1 * d0
        J[18 + i] = a0
        J[24 + i] = a1
        J[30 + i] = a2


@kernel('void(float64[:, ::1], float64[:, ::1], float64[:, ::1], float64[:, ::1])')
def jacobians(p, ax, pt, J):
    """``LOCAL_WORLD_ALIGNED`` tip Jacobians (base axes) of chains from :func:`poe_chain`.

    :param p: ``(N, 3)`` tip positions.
    :param ax: ``(N, 18)`` current joint axes.
    :param pt: ``(N, 18)`` points on them.
    :param J: ``(N, 36)`` filled row-major: rows 0-2 ``w_i x (p - c_i)``, rows 3-5 ``w_i``.
    """
    for k in range(p.shape[0]):
        _jacobian_one(p[k], ax[k], pt[k], J[k])


#: Scratch floats :func:`_rate_one` needs.
RATE_WORK = 36


@kernel('void(float64[::1], float64[::1], float64[::1], float64[::1], float64[::1], '
        'float64[::1])')
def _rate_one(p, ax, pt, qd, out, work):
    """``out`` (6,): ``Jdot qd`` of one chain (the formulas of :func:`jacobian_rate_times`).

    ``work``: at least :data:`RATE_WORK` scratch floats.
    """
    o0 = o1 = o2 = 0.0      # angular velocity of link i-1
    m0 = m1 = m2 = 0.0      # sum_j<i (w_j qd_j x c_j)
    for i in range(6):
        a0, a1, a2 = ax[3 * i], ax[3 * i + 1], ax[3 * i + 2]
        c0, c1, c2 = pt[3 * i], pt[3 * i + 1], pt[3 * i + 2]
        w0, w1, w2 = a0 * qd[i], a1 * qd[i], a2 * qd[i]
        # omega_<i, and the velocity of the point on axis i (moving with link i-1):
        # omega_<i x c_i - sum_j<i m_j.
        work[6 * i], work[6 * i + 1], work[6 * i + 2] = o0, o1, o2
        work[6 * i + 3] = (o1 * c2 - o2 * c1) - m0
        work[6 * i + 4] = (o2 * c0 - o0 * c2) - m1
        work[6 * i + 5] = (o0 * c1 - o1 * c0) - m2
        m0 += w1 * c2 - w2 * c1
        m1 += w2 * c0 - w0 * c2
        m2 += w0 * c1 - w1 * c0
        o0 += w0
        o1 += w1
        o2 += w2
    # The tip's velocity: omega x p - sum_j m_j.
    pd0 = (o1 * p[2] - o2 * p[1]) - m0
    pd1 = (o2 * p[0] - o0 * p[2]) - m1
    pd2 = (o0 * p[1] - o1 * p[0]) - m2
    for r in range(6):
        out[r] = 0.0
    for i in range(6):
        a0, a1, a2 = ax[3 * i], ax[3 * i + 1], ax[3 * i + 2]
        e0, e1, e2 = p[0] - pt[3 * i], p[1] - pt[3 * i + 1], p[2] - pt[3 * i + 2]
        b0, b1, b2 = work[6 * i], work[6 * i + 1], work[6 * i + 2]
        d0 = b1 * a2 - b2 * a1          # w_dot_i = omega_<i x w_i
        d1 = b2 * a0 - b0 * a2
        d2 = b0 * a1 - b1 * a0
        f0 = pd0 - work[6 * i + 3]
        f1 = pd1 - work[6 * i + 4]
        f2 = pd2 - work[6 * i + 5]
        y0, y1, y2 = d1 * e2 - d2 * e1, d2 * e0 - d0 * e2, d0 * e1 - d1 * e0
        z0, z1, z2 = a1 * f2 - a2 * f1, a2 * f0 - a0 * f2, a0 * f1 - a1 * f0
        q = qd[i]
        out[0] += (y0 + z0) * q
        out[1] += (y1 + z1) * q
        out[2] += (y2 + z2) * q
        out[3] += d0 * q
        out[4] += d1 * q
        out[5] += d2 * q


@kernel('void(float64[:, ::1], float64[:, ::1], float64[:, ::1], float64[:, ::1], '
        'float64[:, ::1])')
def jacobian_rate_times(p, ax, pt, qd, out):
    """``Jdot qd`` of every chain: the velocity-product part of the tip's acceleration.

    Per joint ``i`` (``omega_<i`` the angular velocity of link ``i - 1``): ``w_dot_i =
    omega_<i x w_i``, the velocity of the point ``c_i`` moving with link ``i - 1``, and
    ``Jdot_i = [w_dot_i x (p - c_i) + w_i x (p_dot - c_dot_i); w_dot_i]``.

    :param qd: ``(N, 6)`` joint velocities.
    :param out: ``(N, 6)`` filled with ``Jdot qd``, linear then angular.
    """
    work = np.empty(RATE_WORK)
    for k in range(p.shape[0]):
        _rate_one(p[k], ax[k], pt[k], qd[k], out[k], work)


#: Scratch floats :func:`_invert` needs (the 6 x 12 augmented matrix).
INVERT_WORK = 72


@kernel('boolean(float64[::1], float64[::1], float64[::1])', error_model='numpy')
def _invert(J, out, work):
    """``out`` = ``J^-1`` (6 x 6 row-major) by Gauss-Jordan elimination with partial pivoting.

    :param work: at least :data:`INVERT_WORK` scratch floats.
    :returns: False when a pivot is exactly zero (singular: ``numpy.linalg.inv`` raises
        there), True otherwise.
    """
    for i in range(6):
        for col in range(6):
            work[12 * i + col] = J[6 * i + col]
            work[12 * i + 6 + col] = 1.0 if col == i else 0.0
    for j in range(6):
        piv = j
        big = abs(work[12 * j + j])
        for i in range(j + 1, 6):
            if abs(work[12 * i + j]) > big:
                big = abs(work[12 * i + j])
                piv = i
        if not big > 0.0:
            return False
        if piv != j:
            for col in range(12):
                work[12 * j + col], work[12 * piv + col] = work[12 * piv + col], work[12 * j + col]
        inv_p = 1.0 / work[12 * j + j]
        for col in range(12):
            work[12 * j + col] *= inv_p
        for i in range(6):
            if i == j:
                continue
            f = work[12 * i + j]
            if f != 0.0:
                for col in range(12):
                    work[12 * i + col] -= f * work[12 * j + col]
    for i in range(6):
        for col in range(6):
            out[6 * i + col] = work[12 * i + 6 + col]
    return True


@kernel('int64(float64[:, ::1], float64[:, ::1], float64[:, ::1], float64[:, ::1], '
        'float64[:, ::1], float64[:, ::1], float64[:, ::1], float64[:, ::1], float64[:, ::1], '
        'float64[:, ::1])', error_model='numpy')
def path_rates(p, ax, pt, twist, accel, J, J_inv, QD, QDD, bounds):
    """Jacobians, their inverses, exact rates and singular-value bounds of every sample.

    ``qd = J^-1 [v; w]``, ``qdd = J^-1 ([a; alpha] - Jdot qd)``; ``bounds[k, 0] =
    1 / |J^-1|_F`` and ``bounds[k, 1] = |M^2|_F^(-1/4)`` with ``M = J^-T J^-1``, both at
    most the smallest singular value of ``J`` (see
    :func:`cp_ptp_planner.core.joint_path._smallest_singular_values`).

    :param p: ``(N, 3)``, ``ax``, ``pt`` ``(N, 18)``: the chains (:func:`poe_chain`).
    :param twist: ``(N, 6)`` ``[v; w]`` of the tip, base frame.
    :param accel: ``(N, 6)`` ``[a; alpha]``.
    :param J: ``(N, 36)`` filled with the Jacobians (row-major).
    :param J_inv: ``(N, 36)`` filled with their inverses.
    :param QD: ``(N, 6)`` filled with the joint velocities.
    :param QDD: ``(N, 6)`` filled with the joint accelerations.
    :param bounds: ``(N, 2)`` filled with the two bounds.
    :returns: ``-1``, or the first sample whose Jacobian is exactly singular (the outputs
        from there on are not filled).
    """
    rate = np.empty(6)
    rhs = np.empty(6)
    M = np.empty(36)
    work = np.empty(max(RATE_WORK, INVERT_WORK))
    for k in range(p.shape[0]):
        Jk, Ik = J[k], J_inv[k]
        _jacobian_one(p[k], ax[k], pt[k], Jk)
        if not _invert(Jk, Ik, work):
            return k
        for i in range(6):
            s = 0.0
            for j in range(6):
                s += Ik[6 * i + j] * twist[k, j]
            QD[k, i] = s
        _rate_one(p[k], ax[k], pt[k], QD[k], rate, work)
        for j in range(6):
            rhs[j] = accel[k, j] - rate[j]
        for i in range(6):
            s = 0.0
            for j in range(6):
                s += Ik[6 * i + j] * rhs[j]
            QDD[k, i] = s
        f = 0.0
        for e in range(36):
            f += Ik[e] * Ik[e]
        bounds[k, 0] = 1.0 / math.sqrt(f)
        # M = J^-T J^-1 and M^2 are symmetric: the upper triangles, off-diagonal twice.
        for i in range(6):
            for j in range(i, 6):
                s = 0.0
                for r in range(6):
                    s += Ik[6 * r + i] * Ik[6 * r + j]
                M[6 * i + j] = s
                M[6 * j + i] = s
        f = 0.0
        for i in range(6):
            for j in range(i, 6):
                s = 0.0
                for r in range(6):
                    s += M[6 * i + r] * M[6 * r + j]
                f += s * s if i == j else 2.0 * s * s
        bounds[k, 1] = f ** -0.125
    return -1


# ------------------------------------------------------------------ spline arc length

@kernel('float64(float64, float64, float64)')
def _clip(x, low, high):
    """``np.minimum(np.maximum(x, low), high)`` (NaN stays NaN)."""
    if x != x:
        return x
    return low if x < low else (high if x > high else x)


@kernel('int64(float64[:, ::1], int64, float64)')
def _row_search(table, row, value):
    """``searchsorted(table[row], value, 'right') - 1``; -1 below the row's start or NaN."""
    if not table[row, 0] <= value:
        return -1
    lo, hi = 0, table.shape[1]      # table[row, lo] <= value; hi: first entry known above
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if table[row, mid] <= value:
            lo = mid
        else:
            hi = mid
    return lo


@kernel('void(float64[:, ::1], int64[::1], float64[::1], int64[::1])')
def row_searchsorted(table, rows, values, out):
    """``out[i] = searchsorted(table[rows[i]], values[i], 'right') - 1`` (-1: below or NaN)."""
    for i in range(values.size):
        out[i] = _row_search(table, rows[i], values[i])


@kernel('float64(float64[:, ::1], int64, float64)')
def _quartic(e, k, x):
    """``sum_i e[k, i] x^i`` (Horner)."""
    y = e[k, 4] * x + e[k, 3]
    y = y * x + e[k, 2]
    y = y * x + e[k, 1]
    return y * x + e[k, 0]


@kernel('float64(float64)')
def _root_of_positive(y):
    """``sqrt(max(y, 0))`` (NaN stays NaN)."""
    return math.sqrt(y) if not y < 0.0 else 0.0


@kernel('float64(int64, float64, float64[:, ::1], float64[::1], float64[:, ::1], '
        'float64[::1], float64[::1])', error_model='numpy')
def _arc_one(k, u, speed_sq, u_table, s_table, nodes, weights):
    """Arc length from the start of segment ``k`` to ``u``: the table, then Gauss-Legendre.

    The table's entry at the sub-interval holding ``u``, plus the quadrature of ``|p'|``
    (from the quartic ``|p'|^2``) from the sub-interval's start to ``u``.
    """
    last = u_table.size - 2
    j = 0 if u != u else min(max(int(u * (last + 1)), 0), last)
    u0 = u_table[j]
    half = 0.5 * (u - u0)
    mid = u0 + half
    acc = 0.0
    for i in range(nodes.size):
        acc += _root_of_positive(_quartic(speed_sq, k, mid + half * nodes[i])) * weights[i]
    return s_table[k, j] + acc * half


@kernel('void(int64[::1], float64[::1], float64[:, ::1], float64[::1], float64[:, ::1], '
        'float64[::1], float64[::1], float64[::1])')
def arc_lengths(seg, u, speed_sq, u_table, s_table, nodes, weights, out):
    """``out[i]``: arc length from the start of segment ``seg[i]`` to ``u[i]``."""
    for i in range(u.size):
        out[i] = _arc_one(seg[i], u[i], speed_sq, u_table, s_table, nodes, weights)


@kernel('int64(float64[::1], float64[::1], float64[::1], float64[:, ::1], float64[::1], '
        'float64[:, ::1], float64[:, ::1], float64[::1], float64[::1], float64, int64, '
        'int64[::1], float64[::1])', error_model='numpy')
def spline_parameters(s, knots, seg_lengths, s_table, u_table, speed_table, speed_sq, nodes,
                      weights, length, iterations, seg, u):
    """Segment and parameter ``u`` of the arc lengths ``s`` (already clamped to the path).

    The segment by the knots, the bracket in the segment's arc-length table, a start from
    the cubic Hermite interpolant of ``u(s)`` on the bracket (the table's arc lengths and
    the slopes ``du/ds = 1 / |p'|`` at its ends), then up to ``iterations`` safeguarded
    Newton steps on ``S_k(u) - s`` (``dS/du = |p'(u)|``, a step leaving the bracket
    replaced by bisection), all samples together until every one is within ``1e-14``
    times the path length (the iteration of the numpy code this replaced).

    :param seg: ``(N,)`` filled with the segment indices.
    :param u: ``(N,)`` filled with the parameters.
    :returns: the number of arc-length evaluations of every sample (Newton rounds).
    """
    N = s.size
    K = seg_lengths.size
    S = u_table.size - 1
    local = np.empty(N)
    lo = np.empty(N)
    hi = np.empty(N)
    f = np.empty(N)
    for n in range(N):
        x = s[n]
        if x != x:
            k = K - 1               # numpy's searchsorted puts NaN after everything
        else:
            k = min(max(_row_search(knots.reshape(1, knots.size), 0, x), 0), K - 1)
        seg[n] = k
        loc = _clip(x - knots[k], 0.0, seg_lengths[k])
        local[n] = loc
        j = min(max(_row_search(s_table, k, loc), 0), S - 1)
        a, b = u_table[j], u_table[j + 1]
        s_lo, s_hi = s_table[k, j], s_table[k, j + 1]
        span = s_hi - s_lo if s_hi > s_lo else 1.0
        t = _clip((loc - s_lo) / span, 0.0, 1.0)
        # Normalised slopes dU/dt; a bracket with a zero speed at an end: linear start.
        width = b - a
        v_lo = speed_table[k, j] * width
        v_hi = speed_table[k, j + 1] * width
        fine = v_lo > 0.0 and v_hi > 0.0 and s_hi > s_lo
        m0 = span / v_lo if fine else 1.0
        m1 = span / v_hi if fine else 1.0
        t2 = t * t
        shape = (t2 * (3.0 - 2.0 * t) + m0 * (t2 * t - 2.0 * t2 + t) + m1 * (t2 * t - t2))
        u[n] = a + width * _clip(shape, 0.0, 1.0)
        lo[n], hi[n] = a, b
    tol = 1e-14 * max(length, 1e-300)
    evaluations = 0
    for _ in range(iterations):
        evaluations += 1
        done = True
        for n in range(N):
            f[n] = _arc_one(seg[n], u[n], speed_sq, u_table, s_table, nodes, weights) - local[n]
            if not abs(f[n]) <= tol:
                done = False
        if done:
            break
        for n in range(N):
            fn, un = f[n], u[n]
            if fn < 0.0:
                lo[n] = un
            if fn > 0.0:
                hi[n] = un
            speed = _root_of_positive(_quartic(speed_sq, seg[n], un))
            step = fn / speed if speed > 0.0 else 0.0
            new = un - step
            u[n] = 0.5 * (lo[n] + hi[n]) if (new < lo[n] or new > hi[n]) else new
    # The path's end is u = 1 of its last segment (no Newton rounding there).
    for n in range(N):
        if s[n] >= length:
            u[n] = 1.0
    return evaluations


@kernel('void(int64[::1], float64[::1], float64[:, :, ::1], float64[:, ::1], '
        'float64[:, :, ::1], boolean, float64[:, ::1], float64[:, ::1], float64[:, ::1])')
def spline_derivatives(seg, u, coeffs, waypoints, control, bezier, p, tangent, curvature):
    """Point, unit tangent ``dp/ds = p'/|p'|`` and ``d2p/ds2 = p''_perp / |p'|^2`` per sample.

    The point from the power basis ``c0 + c1 u + c2 u^2 + c3 u^3`` (at ``u >= 1`` the
    segment's end point exactly) or, with ``bezier``, from the Bernstein basis of the
    ``control`` points; the derivatives from the power basis.

    :param coeffs: ``(K, 4, 3)`` power-basis coefficients of the segments.
    :param waypoints: ``(K + 1, 3)`` the points the segments join.
    :param control: ``(K, 4, 3)`` Bezier control points (read only with ``bezier``).
    """
    d1 = np.empty(3)
    d2 = np.empty(3)
    for n in range(u.size):
        k, x = seg[n], u[n]
        c = coeffs[k]
        if bezier:
            y = 1.0 - x
            b0, b1, b2, b3 = y ** 3, 3.0 * x * y * y, 3.0 * x * x * y, x ** 3
            for r in range(3):
                p[n, r] = (b0 * control[k, 0, r] + b1 * control[k, 1, r]
                           + b2 * control[k, 2, r] + b3 * control[k, 3, r])
        elif x >= 1.0:
            for r in range(3):
                p[n, r] = waypoints[k + 1, r]
        else:
            for r in range(3):
                p[n, r] = c[0, r] + x * (c[1, r] + x * (c[2, r] + x * c[3, r]))
        speed2 = 0.0
        for r in range(3):
            d1[r] = c[1, r] + x * (2.0 * c[2, r] + 3.0 * x * c[3, r])
            d2[r] = 2.0 * c[2, r] + 6.0 * x * c[3, r]
            speed2 += d1[r] * d1[r]
        speed = math.sqrt(speed2)
        proj = 0.0
        for r in range(3):
            tangent[n, r] = d1[r] / speed
            proj += d2[r] * tangent[n, r]
        for r in range(3):
            curvature[n, r] = (d2[r] - proj * tangent[n, r]) / speed ** 2


# ------------------------------------------------------------------ orientation along a spline

@kernel('void(float64, float64, float64, float64, float64, float64, float64[::1])')
def _identity_skew_outer(a, b, c, x, y, z, out):
    """``out`` (9, row-major) ``= a I - b [v]_x + c v v^T`` for ``v = (x, y, z)``."""
    cx, cy, cz = c * x, c * y, c * z
    bx, by, bz = b * x, b * y, b * z
    out[0] = a + cx * x
    out[4] = a + cy * y
    out[8] = a + cz * z
    out[1] = cx * y + bz
    out[3] = cx * y - bz
    out[2] = cx * z - by
    out[6] = cx * z + by
    out[5] = cy * z + bx
    out[7] = cy * z - bx


@kernel('void(float64, float64, float64, float64[::1])')
def _exp3_one(x, y, z, out):
    """``out`` (9): Rodrigues' ``exp([w]_x)`` of ``w = (x, y, z)`` (identity below 1e-12)."""
    theta = math.sqrt(x * x + y * y + z * z)
    if theta < 1e-12:
        _identity_skew_outer(1.0, -0.0, 0.0, x, y, z, out)
        return
    s, c = math.sin(theta), 1.0 - math.cos(theta)
    _identity_skew_outer(1.0 - c, -s, c, x / theta, y / theta, z / theta, out)


@kernel('void(float64, float64, float64, float64[::1])')
def _right_jacobian_one(x, y, z, out):
    """``out`` (9): the right Jacobian of SO(3), ``I - c1 [r]_x + c2 [r]_x^2``, at ``r``.

    ``c1 = (1 - cos t) / t^2``, ``c2 = (t - sin t) / t^3`` (their series below 1e-6) and
    ``[r]_x^2 = r r^T - t^2 I``.
    """
    theta2 = x * x + y * y + z * z
    theta = math.sqrt(theta2)
    if theta < 1e-6:
        c1 = 0.5 - theta2 / 24.0
        c2 = 1.0 / 6.0 - theta2 / 120.0
    else:
        c1 = (1.0 - math.cos(theta)) / (theta * theta)
        c2 = (theta - math.sin(theta)) / theta ** 3
    _identity_skew_outer(1.0 - c2 * theta2, c1, c2, x, y, z, out)


@kernel('void(float64[:, ::1], float64[:, ::1])')
def exp3_rows(omega, out):
    """``out[i]`` (9, row-major): ``exp([omega_i]_x)`` of every row of ``omega`` (N, 3)."""
    for i in range(omega.shape[0]):
        _exp3_one(omega[i, 0], omega[i, 1], omega[i, 2], out[i])


@kernel('void(float64[:, ::1], float64[:, ::1])')
def right_jacobian_rows(r, out):
    """``out[i]`` (9, row-major): the right Jacobian of SO(3) at every row of ``r`` (N, 3)."""
    for i in range(r.shape[0]):
        _right_jacobian_one(r[i, 0], r[i, 1], r[i, 2], out[i])


@kernel('void(int64[::1], float64[::1], float64[:, :, ::1], float64[:, :, ::1], float64[::1], '
        'float64, float64[:, ::1], float64[:, ::1], float64[:, ::1])')
def spline_rotations(seg, sigma, coeffs, keys, lengths, h, R, w_s, dw_s):
    """Rotation, angular velocity per metre and its derivative along a spline's segments.

    On segment ``k`` (key rotation ``K_k``, length ``L_k``) ``R = K_k exp(r(sigma))`` with
    the cubic ``r(sigma) = c1 sigma + c2 sigma^2 + c3 sigma^3``; ``w_s = R Jr(r) r' / L_k``
    and ``dw_s/ds = R (dJr[r'] r' + Jr(r) r'') / L_k^2``, the directional derivative
    ``dJr[r']`` by a central difference of step ``h``.

    :param seg: ``(N,)`` segment of each sample; ``sigma`` ``(N,)`` its fraction.
    :param coeffs: ``(K, 4, 3)`` the cubics' coefficients (``c0`` unused).
    :param keys: ``(K + 1, 3, 3)`` key rotations.
    :param lengths: ``(K,)`` segment lengths.
    :param R: ``(N, 9)`` filled with the rotations (row-major); ``w_s``, ``dw_s`` ``(N, 3)``.
    """
    E = np.empty(9)
    J = np.empty(9)
    Jp = np.empty(9)
    Jm = np.empty(9)
    r = np.empty(3)
    dr = np.empty(3)
    ddr = np.empty(3)
    body = np.empty(3)
    dbody = np.empty(3)
    for n in range(sigma.size):
        k, u = seg[n], sigma[n]
        for i in range(3):
            c1, c2, c3 = coeffs[k, 1, i], coeffs[k, 2, i], coeffs[k, 3, i]
            r[i] = u * (c1 + u * (c2 + u * c3))
            dr[i] = c1 + u * (2.0 * c2 + 3.0 * u * c3)
            ddr[i] = 2.0 * c2 + 6.0 * u * c3
        _exp3_one(r[0], r[1], r[2], E)
        for i in range(3):
            for j in range(3):
                R[n, 3 * i + j] = (keys[k, i, 0] * E[j] + keys[k, i, 1] * E[3 + j]
                                   + keys[k, i, 2] * E[6 + j])
        _right_jacobian_one(r[0], r[1], r[2], J)
        _right_jacobian_one(r[0] + h * dr[0], r[1] + h * dr[1], r[2] + h * dr[2], Jp)
        _right_jacobian_one(r[0] - h * dr[0], r[1] - h * dr[1], r[2] - h * dr[2], Jm)
        for i in range(3):
            body[i] = J[3 * i] * dr[0] + J[3 * i + 1] * dr[1] + J[3 * i + 2] * dr[2]
            d = 0.0
            for j in range(3):
                d += (Jp[3 * i + j] - Jm[3 * i + j]) / (2.0 * h) * dr[j]
            dbody[i] = d + (J[3 * i] * ddr[0] + J[3 * i + 1] * ddr[1] + J[3 * i + 2] * ddr[2])
        L = lengths[k]
        for i in range(3):
            w_s[n, i] = (R[n, 3 * i] * body[0] + R[n, 3 * i + 1] * body[1]
                         + R[n, 3 * i + 2] * body[2]) / L
            dw_s[n, i] = (R[n, 3 * i] * dbody[0] + R[n, 3 * i + 1] * dbody[1]
                          + R[n, 3 * i + 2] * dbody[2]) / (L * L)
