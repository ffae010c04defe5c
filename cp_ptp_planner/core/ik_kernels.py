"""Compiled kernels of the one-pose closed-form IK (UR shape and Panda shape).

One call of :func:`ur_nearest` or :func:`panda_nearest` does the whole closed form of a
pose: the checks of the target (finite, a rotation) and of the seed (finite), every
branch, each joint moved by whole turns to its copy nearest the seed inside the limits,
and the branch nearest the seed. They replace the plain-float Python of the same
equations, whose per-operation interpreter cost was most of a solve; the Pinocchio
forward kinematics that verifies each answer stays outside (:mod:`cp_ptp_planner.core.ik`
calls it, then :func:`pose_errors`).

The geometry of an arm (axes, points and the constants derived from them) comes in one
float array packed by :mod:`cp_ptp_planner.core.ik` (``_OnePose`` for the UR shape,
:class:`~cp_ptp_planner.core.ik.SphericalShoulderIK` for the Panda's); the offsets below
name its entries. Kernels return status codes, never raise: ``FOUND`` (or, for the Panda,
the index of the last joint's angle that has a branch), ``NONE`` (no branch inside the
limits), ``POSE_NOT_FINITE``, ``POSE_NOT_ROTATION``, ``SEED_NOT_FINITE``; the caller
raises the person-readable error.

The arithmetic is that of the Python it replaces, operation for operation (IEEE, no
``fastmath``): the answers are the same to the last bit or two of the math library's
functions.

Only the functions named in ``__all__`` are kernels of their own (a signature, compiled
at import, a cache entry); the steps they share (``_helper``:
:func:`cp_ptp_planner.core.compiled.helper`) are compiled into them.
Loading a kernel from the cache costs tens of milliseconds at every import, so the
helpers having entries of their own would about double this module's import time.
"""

import math

import numpy as np

from cp_ptp_planner.core.compiled import helper as _helper, kernel

__all__ = ['FOUND', 'NONE', 'POSE_NOT_FINITE', 'POSE_NOT_ROTATION', 'SEED_NOT_FINITE',
           'UR_GEOMETRY_SIZE', 'PANDA_GEOMETRY_SIZE', 'angle', 'input_status',
           'panda_branches', 'panda_nearest', 'panda_q7_values', 'place1', 'pose_errors',
           'pose_status', 'ur_branches', 'ur_nearest']

FOUND = 0
NONE = -1
POSE_NOT_FINITE = -2
POSE_NOT_ROTATION = -3
SEED_NOT_FINITE = -4

PI = math.pi
TWO_PI = 2.0 * math.pi
NAN = math.nan
INF = math.inf

# UR geometry: offsets into the packed array (see ik._OnePose).
UR_C56, UR_W6T, UR_W1, UR_W2, UR_W6, UR_C1 = 0, 3, 6, 9, 12, 15
UR_K12, UR_W1XW2, UR_N0P, UR_KW1 = 18, 19, 22, 25
UR_D4, UR_PHI5, UR_R5, UR_K5, UR_W5XW2, UR_K25W5 = 28, 29, 30, 31, 32, 35
UR_RM, UR_N2N3SQ, UR_INV2N2N3, UR_L2, UR_L3, UR_S3, UR_S4 = 38, 47, 48, 49, 51, 53, 54
UR_F, UR_B, UR_H, UR_E1, UR_E2, UR_K12C, UR_PHI23 = 55, 64, 73, 76, 85, 94, 96
UR_GEOMETRY_SIZE = 97

# Panda geometry: offsets (see ik.SphericalShoulderIK).
PA_W0, PA_W1, PA_W2, PA_W4, PA_W5 = 0, 3, 6, 9, 12
PA_S, PA_T, PA_A, PA_B, PA_C, PA_H, PA_C7 = 15, 18, 21, 30, 39, 48, 51
PA_DU2, PA_UV2, PA_INV2UV, PA_THETA0, PA_C4T = 54, 55, 56, 57, 58
PA_WRIST, PA_SHOULDER, PA_E3, PA_TURN_W3, PA_TURN_E3, PA_TURN_S = 61, 73, 85, 88, 97, 106
PANDA_GEOMETRY_SIZE = 115


# ------------------------------------------------------------------ shared

@kernel('int64(float64[:, ::1])')
def pose_status(H):
    """Check a 4x4 target: ``FOUND`` (0) when its rotation is one, else a status code.

    The squared norm of ``R^T R - I`` at most 1e-12 and ``det R > 0``; NaN/Inf fail.
    """
    a0, a1, a2, x = H[0, 0], H[0, 1], H[0, 2], H[0, 3]
    b0, b1, b2, y = H[1, 0], H[1, 1], H[1, 2], H[1, 3]
    c0, c1, c2, z = H[2, 0], H[2, 1], H[2, 2], H[2, 3]
    g00 = a0 * a0 + b0 * b0 + c0 * c0 - 1.0
    g11 = a1 * a1 + b1 * b1 + c1 * c1 - 1.0
    g22 = a2 * a2 + b2 * b2 + c2 * c2 - 1.0
    g01 = a0 * a1 + b0 * b1 + c0 * c1
    g02 = a0 * a2 + b0 * b2 + c0 * c2
    g12 = a1 * a2 + b1 * b2 + c1 * c2
    d2 = g00 * g00 + g11 * g11 + g22 * g22 + 2.0 * (g01 * g01 + g02 * g02 + g12 * g12)
    if not math.isfinite(x * x + y * y + z * z) or not math.isfinite(d2):
        return POSE_NOT_FINITE
    det = (a0 * (b1 * c2 - b2 * c1) - a1 * (b0 * c2 - b2 * c0)
           + a2 * (b0 * c1 - b1 * c0))
    if d2 > 1e-12 or det < 0.0:
        return POSE_NOT_ROTATION
    return FOUND


@kernel('int64(float64[:, ::1], float64[::1])')
def input_status(H, seed):
    """Check a seed (every value finite), then the target (:func:`pose_status`)."""
    for i in range(seed.shape[0]):
        if not math.isfinite(seed[i]):
            return SEED_NOT_FINITE
    return pose_status(H)


@kernel('float64(float64, float64, float64, float64)')
def place1(a, s, lo, hi):
    """Copy of angle ``a`` nearest ``s`` inside ``[lo, hi]`` (whole turns), NaN if none."""
    d = s - a
    # The copy nearest s: a itself when within half a turn.
    y = a if -PI < d < PI else a + TWO_PI * round(d / TWO_PI)
    if lo <= y <= hi:
        return y
    y = y - TWO_PI if y > hi else y + TWO_PI      # a turn back in
    return y if lo <= y <= hi else NAN


@_helper
def _acos_clamped(c):
    """``acos(c)``, ``c`` within 1e-9 beyond ``[-1, 1]`` clamped; NaN when farther."""
    if c > 1.0:
        if c > 1.0 + 1e-9:
            return NAN
        c = 1.0
    elif c < -1.0:
        if c < -1.0 - 1e-9:
            return NAN
        c = -1.0
    return math.acos(c)


@_helper
def _gap(a, s):
    """Distance of angle ``a`` from ``s`` modulo whole turns."""
    return abs((a - s + PI) % TWO_PI - PI)


@kernel('UniTuple(float64, 2)(float64[:, ::1], float64[:, ::1], float64[:, ::1])')
def pose_errors(T, D, W):
    """Position (m) and orientation (rad) error of the tip pose ``T`` from ``W D``.

    ``T``: the tip in the model's world frame (Pinocchio's FK); ``D``: the target in the
    base frame; ``W``: the base frame in the world frame (the identity when they are the
    same). The position error is the distance of the tip from the target position, the
    orientation error the rotation angle ``theta = 2 asin(|R_tip - R_des|_F / sqrt(8))``
    (``|R_1 - R_2|_F^2 = 8 sin^2(theta / 2)`` for rotations; exact to rounding at small
    angles, where the trace formula keeps half the digits).
    """
    h2 = 0.0
    for i in range(3):
        for j in range(3):
            r = T[i, j] - (W[i, 0] * D[0, j] + W[i, 1] * D[1, j] + W[i, 2] * D[2, j])
            h2 += r * r
    x = T[0, 3] - (W[0, 0] * D[0, 3] + W[0, 1] * D[1, 3] + W[0, 2] * D[2, 3] + W[0, 3])
    y = T[1, 3] - (W[1, 0] * D[0, 3] + W[1, 1] * D[1, 3] + W[1, 2] * D[2, 3] + W[1, 3])
    z = T[2, 3] - (W[2, 0] * D[0, 3] + W[2, 1] * D[1, 3] + W[2, 2] * D[2, 3] + W[2, 3])
    h2 *= 0.125                                 # sin^2(theta / 2)
    angle_error = 2.0 * math.asin(math.sqrt(h2)) if h2 < 1.0 else PI
    return math.sqrt(x * x + y * y + z * z), angle_error


# ------------------------------------------------------------------ UR shape

@_helper
def _ur_shoulder(H, g):
    """``(atan2 base, acos half-angle)`` of q1; the half-angle NaN when unreachable."""
    x0 = (H[0, 0] * g[UR_C56] + H[0, 1] * g[UR_C56 + 1] + H[0, 2] * g[UR_C56 + 2]
          + H[0, 3] - g[UR_C1])
    x1 = (H[1, 0] * g[UR_C56] + H[1, 1] * g[UR_C56 + 1] + H[1, 2] * g[UR_C56 + 2]
          + H[1, 3] - g[UR_C1 + 1])
    x2 = (H[2, 0] * g[UR_C56] + H[2, 1] * g[UR_C56 + 1] + H[2, 2] * g[UR_C56 + 2]
          + H[2, 3] - g[UR_C1 + 2])
    k = g[UR_K12]
    ux = g[UR_W1] * x0 + g[UR_W1 + 1] * x1 + g[UR_W1 + 2] * x2
    A = g[UR_W2] * x0 + g[UR_W2 + 1] * x1 + g[UR_W2 + 2] * x2 - k * ux
    B = g[UR_W1XW2] * x0 + g[UR_W1XW2 + 1] * x1 + g[UR_W1XW2 + 2] * x2
    r = math.hypot(A, B)
    if r == 0.0:
        return NAN, NAN
    return math.atan2(B, A), _acos_clamped((g[UR_D4] - k * ux) / r)


@_helper
def _ur_wrist(H, g, q1):
    """``(n0, n1, n2, half)`` of q5 for shoulder angle ``q1`` (base: ``g[UR_PHI5]``)."""
    co, si = math.cos(q1), math.sin(q1)
    n0 = co * g[UR_N0P] + si * g[UR_W1XW2] + g[UR_KW1]
    n1 = co * g[UR_N0P + 1] + si * g[UR_W1XW2 + 1] + g[UR_KW1 + 1]
    n2 = co * g[UR_N0P + 2] + si * g[UR_W1XW2 + 2] + g[UR_KW1 + 2]
    t0, t1, t2 = g[UR_W6T], g[UR_W6T + 1], g[UR_W6T + 2]
    c = (n0 * (H[0, 0] * t0 + H[0, 1] * t1 + H[0, 2] * t2)
         + n1 * (H[1, 0] * t0 + H[1, 1] * t1 + H[1, 2] * t2)
         + n2 * (H[2, 0] * t0 + H[2, 1] * t1 + H[2, 2] * t2) - g[UR_K5]) / g[UR_R5]
    return n0, n1, n2, _acos_clamped(c)


@_helper
def _ur_arm(H, g, q1, n0, n1, n2, q5, q6_hint):
    """``(q6, q234, D0, D1, elbow half)`` for ``q1, q5``; the half NaN when none.

    The elbow's base angle is ``-g[UR_PHI23]``.
    """
    r00, r01, r02 = H[0, 0], H[0, 1], H[0, 2]
    r10, r11, r12 = H[1, 0], H[1, 1], H[1, 2]
    r20, r21, r22 = H[2, 0], H[2, 1], H[2, 2]
    # v = RM R^T n, m = Rot(w5, -q5) w2.
    t0 = r00 * n0 + r10 * n1 + r20 * n2
    t1 = r01 * n0 + r11 * n1 + r21 * n2
    t2 = r02 * n0 + r12 * n1 + r22 * n2
    v0 = g[UR_RM] * t0 + g[UR_RM + 1] * t1 + g[UR_RM + 2] * t2
    v1 = g[UR_RM + 3] * t0 + g[UR_RM + 4] * t1 + g[UR_RM + 5] * t2
    v2 = g[UR_RM + 6] * t0 + g[UR_RM + 7] * t1 + g[UR_RM + 8] * t2
    c5, s5 = math.cos(q5), math.sin(q5)
    e5 = 1.0 - c5
    u0 = c5 * g[UR_W2] - s5 * g[UR_W5XW2] + e5 * g[UR_K25W5]
    u1 = c5 * g[UR_W2 + 1] - s5 * g[UR_W5XW2 + 1] + e5 * g[UR_K25W5 + 1]
    u2 = c5 * g[UR_W2 + 2] - s5 * g[UR_W5XW2 + 2] + e5 * g[UR_K25W5 + 2]
    a0, a1, a2 = g[UR_W6], g[UR_W6 + 1], g[UR_W6 + 2]
    vw = v0 * a0 + v1 * a1 + v2 * a2
    mw = u0 * a0 + u1 * a1 + u2 * a2
    vv = v0 * v0 + v1 * v1 + v2 * v2 - vw * vw
    mm = u0 * u0 + u1 * u1 + u2 * u2 - mw * mw
    if vv * mm < 1e-24 or vv < 0.0:    # sqrt(vv mm) < 1e-12 (vv, mm >= 0 but rounding)
        q6 = q6_hint
    else:
        q6 = math.atan2((v1 * u2 - v2 * u1) * a0 + (v2 * u0 - v0 * u2) * a1
                        + (v0 * u1 - v1 * u0) * a2,
                        v0 * u0 + v1 * u1 + v2 * u2 - vw * mw)
    # G x = T1^-1 T M^-1 T6^-1 T5^-1 x for the vector e1 and the point c4: in tip
    # coordinates before the q6 turn F0 + c5 F1 - s5 F2 and B0 + c5 B1 - s5 B2.
    F, B = UR_F, UR_B
    g0 = g[F] + c5 * g[F + 3] - s5 * g[F + 6]
    g1 = g[F + 1] + c5 * g[F + 4] - s5 * g[F + 7]
    g2 = g[F + 2] + c5 * g[F + 5] - s5 * g[F + 8]
    p0 = g[B] + c5 * g[B + 3] - s5 * g[B + 6]
    p1 = g[B + 1] + c5 * g[B + 4] - s5 * g[B + 7]
    p2 = g[B + 2] + c5 * g[B + 5] - s5 * g[B + 8]
    # Both turned by -q6 about w6 (tip coordinates).
    w0, w1, w2 = g[UR_W6T], g[UR_W6T + 1], g[UR_W6T + 2]
    co, si = math.cos(q6), -math.sin(q6)
    ec = 1.0 - co
    dg = (w0 * g0 + w1 * g1 + w2 * g2) * ec
    dp = (w0 * p0 + w1 * p1 + w2 * p2) * ec
    g0, g1, g2 = (g0 * co + (w1 * g2 - w2 * g1) * si + w0 * dg,
                  g1 * co + (w2 * g0 - w0 * g2) * si + w1 * dg,
                  g2 * co + (w0 * g1 - w1 * g0) * si + w2 * dg)
    p0, p1, p2 = (p0 * co + (w1 * p2 - w2 * p1) * si + w0 * dp,
                  p1 * co + (w2 * p0 - w0 * p2) * si + w1 * dp,
                  p2 * co + (w0 * p1 - w1 * p0) * si + w2 * dp)
    p0 += g[UR_H]
    p1 += g[UR_H + 1]
    p2 += g[UR_H + 2]
    # Projected on e1, e2 turned by +q1 about axis 1, through R^T.
    co, si = math.cos(q1), math.sin(q1)
    E = UR_E1
    e10 = g[E] + co * g[E + 3] + si * g[E + 6]
    e11 = g[E + 1] + co * g[E + 4] + si * g[E + 7]
    e12 = g[E + 2] + co * g[E + 5] + si * g[E + 8]
    E = UR_E2
    e20 = g[E] + co * g[E + 3] + si * g[E + 6]
    e21 = g[E + 1] + co * g[E + 4] + si * g[E + 7]
    e22 = g[E + 2] + co * g[E + 5] + si * g[E + 8]
    a0 = r00 * e10 + r10 * e11 + r20 * e12
    a1 = r01 * e10 + r11 * e11 + r21 * e12
    a2 = r02 * e10 + r12 * e11 + r22 * e12
    b0 = r00 * e20 + r10 * e21 + r20 * e22
    b1 = r01 * e20 + r11 * e21 + r21 * e22
    b2 = r02 * e20 + r12 * e21 + r22 * e22
    q234 = math.atan2(b0 * g0 + b1 * g1 + b2 * g2, a0 * g0 + a1 * g1 + a2 * g2)
    o0, o1, o2 = H[0, 3] - g[UR_C1], H[1, 3] - g[UR_C1 + 1], H[2, 3] - g[UR_C1 + 2]
    D0 = (a0 * p0 + a1 * p1 + a2 * p2 + e10 * o0 + e11 * o1 + e12 * o2 + g[UR_K12C])
    D1 = (b0 * p0 + b1 * p1 + b2 * p2 + e20 * o0 + e21 * o1 + e22 * o2 + g[UR_K12C + 1])
    c = (D0 * D0 + D1 * D1 - g[UR_N2N3SQ]) * g[UR_INV2N2N3]
    return q6, q234, D0, D1, _acos_clamped(c)


@_helper
def _ur_finish(g, q234, D0, D1, th3):
    """``(q2, q3, q4)`` of the elbow angle ``th3``."""
    l20, l21 = g[UR_L2], g[UR_L2 + 1]
    l30, l31 = g[UR_L3], g[UR_L3 + 1]
    c3, s3 = math.cos(th3), math.sin(th3)
    u0 = l20 + c3 * l30 - s3 * l31
    u1 = l21 + s3 * l30 + c3 * l31
    th2 = math.atan2(u0 * D1 - u1 * D0, u0 * D0 + u1 * D1)
    return th2, g[UR_S3] * th3, g[UR_S4] * (q234 - th2 - th3)


@kernel('void(float64[:, ::1], float64, float64[::1], float64[:, ::1])')
def ur_branches(H, q6_hint, g, out):
    """Every branch of the pose ``H`` (base frame) into ``out`` ``(8, 6)``, NaN: none.

    Branch ``b``: bit 2 the shoulder, bit 1 the wrist, bit 0 the elbow (bit set: the
    ``-acos`` solution); angles unwrapped; ``q6_hint`` is ``q6`` at the wrist
    singularity. The pose is not checked.
    """
    out[:] = NAN
    b1, h1 = _ur_shoulder(H, g)
    if math.isnan(h1):
        return
    for i1 in range(2):
        q1 = b1 + h1 if i1 == 0 else b1 - h1
        n0, n1, n2, h5 = _ur_wrist(H, g, q1)
        if math.isnan(h5):
            continue
        b5 = g[UR_PHI5]
        for i5 in range(2):
            q5 = b5 + h5 if i5 == 0 else b5 - h5
            q6, q234, D0, D1, h3 = _ur_arm(H, g, q1, n0, n1, n2, q5, q6_hint)
            if math.isnan(h3):
                continue
            b3 = -g[UR_PHI23]
            for i3 in range(2):
                th3 = b3 + h3 if i3 == 0 else b3 - h3
                q2, q3, q4 = _ur_finish(g, q234, D0, D1, th3)
                row = 4 * i1 + 2 * i5 + i3
                out[row, 0] = q1
                out[row, 1] = q2
                out[row, 2] = q3
                out[row, 3] = q4
                out[row, 4] = q5
                out[row, 5] = q6


@kernel('int64(float64[:, ::1], float64[::1], float64[::1], float64[::1], float64[::1], '
        'float64[::1])')
def ur_nearest(H, seed, lower, upper, g, out):
    """Find the branch of ``H`` nearest ``seed`` inside the limits, into ``out`` (6).

    Checks the seed and the pose first (:func:`input_status`). Every branch is computed;
    each joint is placed at its copy nearest the seed inside its limits (a branch with a
    joint that has none is out), and the nearest branch (sum of squared joint
    differences) wins. The search goes through the shoulder, wrist and elbow choices
    nearer the seed first, so of equally near branches the one made of the nearer
    choices is kept. ``q6`` at the wrist singularity is the seed's.

    :returns: ``FOUND``, ``NONE`` or an input status code.
    """
    status = input_status(H, seed)
    if status != FOUND:
        return status
    b1, h1 = _ur_shoulder(H, g)
    if math.isnan(h1):
        return NONE
    t0, t1, t2, t3, t4, t5 = seed[0], seed[1], seed[2], seed[3], seed[4], seed[5]
    s3 = g[UR_S3] * t2
    qa, qb = b1 + h1, b1 - h1
    near1 = _gap(qa, t0) <= _gap(qb, t0)
    best_d = INF
    for i1 in range(2):
        q1 = qa if (i1 == 0) == near1 else qb
        n0, n1, n2, h5 = _ur_wrist(H, g, q1)
        if math.isnan(h5):
            continue
        b5 = g[UR_PHI5]
        pa, pb = b5 + h5, b5 - h5
        near5 = _gap(pa, t4) <= _gap(pb, t4)
        for i5 in range(2):
            q5 = pa if (i5 == 0) == near5 else pb
            q6, q234, D0, D1, h3 = _ur_arm(H, g, q1, n0, n1, n2, q5, t5)
            if math.isnan(h3):
                continue
            b3 = -g[UR_PHI23]
            ea, eb = b3 + h3, b3 - h3
            near3 = _gap(ea, s3) <= _gap(eb, s3)
            for i3 in range(2):
                th3 = ea if (i3 == 0) == near3 else eb
                q2, q3, q4 = _ur_finish(g, q234, D0, D1, th3)
                y0 = place1(q1, t0, lower[0], upper[0])
                y1 = place1(q2, t1, lower[1], upper[1])
                y2 = place1(q3, t2, lower[2], upper[2])
                y3 = place1(q4, t3, lower[3], upper[3])
                y4 = place1(q5, t4, lower[4], upper[4])
                y5 = place1(q6, t5, lower[5], upper[5])
                d0, d1, d2 = y0 - t0, y1 - t1, y2 - t2
                d3, d4, d5 = y3 - t3, y4 - t4, y5 - t5
                d = d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3 + d4 * d4 + d5 * d5
                if d < best_d:                  # False for NaN: a joint without a copy
                    best_d = d
                    out[0], out[1], out[2] = y0, y1, y2
                    out[3], out[4], out[5] = y3, y4, y5
    return FOUND if best_d < INF else NONE


# ------------------------------------------------------------------ Panda shape

@kernel('float64(float64, float64, float64, float64, float64, float64, float64, float64, '
        'float64, float64)')
def angle(w0, w1, w2, a0, a1, a2, b0, b1, b2, hint):
    """Angle turning ``a`` into ``b`` about the unit ``w`` (Paden-Kahan subproblem 1).

    ``hint`` where it is undefined (``a`` or ``b`` along ``w``).
    """
    wa = w0 * a0 + w1 * a1 + w2 * a2
    wb = w0 * b0 + w1 * b1 + w2 * b2
    aa = a0 * a0 + a1 * a1 + a2 * a2 - wa * wa
    bb = b0 * b0 + b1 * b1 + b2 * b2 - wb * wb
    if aa * bb < 1e-24 or aa < 0.0:
        return hint
    return math.atan2(w0 * (a1 * b2 - a2 * b1) + w1 * (a2 * b0 - a0 * b2)
                      + w2 * (a0 * b1 - a1 * b0),
                      a0 * b0 + a1 * b1 + a2 * b2 - wa * wb)


@_helper
def _two_axes(g, o, x0, x1, x2, y0, y1, y2, hint_a, hint_b):
    """Paden-Kahan subproblem 2: ``Rot(wa, ta) Rot(wb, tb) x = y``, axes through one point.

    The axes' constants at ``g[o:o + 12]``: ``wa, wb, k = wa . wb, 1 / (1 - k^2),
    wa x wb, 1 / |wa x wb|^2``. The intermediate vector ``z = Rot(wb, tb) x =
    Rot(wa, -ta) y`` keeps ``x``'s component along ``wb`` and ``y``'s along ``wa``:
    ``z = alpha wa + beta wb +- gamma (wa x wb)``.

    :returns: ``(ta, tb, ta', tb', ok)`` (``+gamma`` first); ``ok`` 0.0 when there is none.
    """
    a0, a1, a2 = g[o], g[o + 1], g[o + 2]
    b0, b1, b2 = g[o + 3], g[o + 4], g[o + 5]
    k, inv = g[o + 6], g[o + 7]
    c0, c1, c2 = g[o + 8], g[o + 9], g[o + 10]
    ya = y0 * a0 + y1 * a1 + y2 * a2
    xb = x0 * b0 + x1 * b1 + x2 * b2
    alpha = (ya - k * xb) * inv
    beta = (xb - k * ya) * inv
    g2 = (x0 * x0 + x1 * x1 + x2 * x2 - alpha * alpha - beta * beta
          - 2.0 * alpha * beta * k) * g[o + 11]
    if g2 < 0.0:
        # |x| = |y| by construction: a tiny negative value is rounding (or a singular
        # pose where both solutions meet).
        if g2 < -1e-9 * (x0 * x0 + x1 * x1 + x2 * x2 + 1e-300):
            return NAN, NAN, NAN, NAN, 0.0
        g2 = 0.0
    gamma = math.sqrt(g2)
    m0 = alpha * a0 + beta * b0
    m1 = alpha * a1 + beta * b1
    m2 = alpha * a2 + beta * b2
    # Subproblem 1 twice: z . wb = x . wb and z . wa = y . wa, |z| = |x|, so
    # tb = atan2(wb . (x X z), x . z - xb^2), ta = atan2(wa . (z X y), z . y - ya^2)
    # with the triple products as z . (wb X x) and z . (y X wa).
    xx = x0 * x0 + x1 * x1 + x2 * x2
    nx = xx - xb * xb                   # |x| and |z| normal to wb, squared
    nz = xx - ya * ya                   # |z| normal to wa
    ny = y0 * y0 + y1 * y1 + y2 * y2 - ya * ya
    free_b = nx * nx < 1e-24 or nx < 0.0
    free_a = nz * ny < 1e-24 or nz < 0.0
    p0, p1, p2 = b1 * x2 - b2 * x1, b2 * x0 - b0 * x2, b0 * x1 - b1 * x0
    r0, r1, r2 = y1 * a2 - y2 * a1, y2 * a0 - y0 * a2, y0 * a1 - y1 * a0
    xb2, ya2 = xb * xb, ya * ya
    z0, z1, z2 = m0 + gamma * c0, m1 + gamma * c1, m2 + gamma * c2
    tb = hint_b if free_b else math.atan2(z0 * p0 + z1 * p1 + z2 * p2,
                                          x0 * z0 + x1 * z1 + x2 * z2 - xb2)
    ta = hint_a if free_a else math.atan2(z0 * r0 + z1 * r1 + z2 * r2,
                                          z0 * y0 + z1 * y1 + z2 * y2 - ya2)
    ng = -gamma
    z0, z1, z2 = m0 + ng * c0, m1 + ng * c1, m2 + ng * c2
    tb2 = hint_b if free_b else math.atan2(z0 * p0 + z1 * p1 + z2 * p2,
                                           x0 * z0 + x1 * z1 + x2 * z2 - xb2)
    ta2 = hint_a if free_a else math.atan2(z0 * r0 + z1 * r1 + z2 * r2,
                                           z0 * y0 + z1 * y1 + z2 * y2 - ya2)
    return ta, tb, ta2, tb2, 1.0


@_helper
def _panda_elbow(H, g, q7, e):
    """Fill ``e`` (14): ``G`` (9, rows), ``G^-1 s - t`` (3), ``q4``, ``q4'`` (NaN: none).

    ``G = T M^-1 exp(-[S7] q7)``, ``G x = RG x + gG``; ``q4`` from the distance of the
    wrist point from the shoulder.
    """
    co, si = math.cos(q7), math.sin(q7)
    ec = 1.0 - co
    A, B, C = PA_A, PA_B, PA_C
    k00 = g[A] - si * g[B] + ec * g[C]
    k01 = g[A + 1] - si * g[B + 1] + ec * g[C + 1]
    k02 = g[A + 2] - si * g[B + 2] + ec * g[C + 2]
    k10 = g[A + 3] - si * g[B + 3] + ec * g[C + 3]
    k11 = g[A + 4] - si * g[B + 4] + ec * g[C + 4]
    k12 = g[A + 5] - si * g[B + 5] + ec * g[C + 5]
    k20 = g[A + 6] - si * g[B + 6] + ec * g[C + 6]
    k21 = g[A + 7] - si * g[B + 7] + ec * g[C + 7]
    k22 = g[A + 8] - si * g[B + 8] + ec * g[C + 8]
    c0, c1, c2 = g[PA_C7], g[PA_C7 + 1], g[PA_C7 + 2]
    h0 = g[PA_H] - (k00 * c0 + k01 * c1 + k02 * c2)
    h1 = g[PA_H + 1] - (k10 * c0 + k11 * c1 + k12 * c2)
    h2 = g[PA_H + 2] - (k20 * c0 + k21 * c1 + k22 * c2)
    r00, r01, r02 = H[0, 0], H[0, 1], H[0, 2]
    r10, r11, r12 = H[1, 0], H[1, 1], H[1, 2]
    r20, r21, r22 = H[2, 0], H[2, 1], H[2, 2]
    a00 = r00 * k00 + r01 * k10 + r02 * k20
    a01 = r00 * k01 + r01 * k11 + r02 * k21
    a02 = r00 * k02 + r01 * k12 + r02 * k22
    a10 = r10 * k00 + r11 * k10 + r12 * k20
    a11 = r10 * k01 + r11 * k11 + r12 * k21
    a12 = r10 * k02 + r11 * k12 + r12 * k22
    a20 = r20 * k00 + r21 * k10 + r22 * k20
    a21 = r20 * k01 + r21 * k11 + r22 * k21
    a22 = r20 * k02 + r21 * k12 + r22 * k22
    g0 = r00 * h0 + r01 * h1 + r02 * h2 + H[0, 3]
    g1 = r10 * h0 + r11 * h1 + r12 * h2 + H[1, 3]
    g2 = r20 * h0 + r21 * h1 + r22 * h2 + H[2, 3]
    e[0], e[1], e[2] = a00, a01, a02
    e[3], e[4], e[5] = a10, a11, a12
    e[6], e[7], e[8] = a20, a21, a22
    t0, t1, t2 = g[PA_T], g[PA_T + 1], g[PA_T + 2]
    s0, s1, s2 = g[PA_S], g[PA_S + 1], g[PA_S + 2]
    x0 = a00 * t0 + a01 * t1 + a02 * t2 + g0 - s0
    x1 = a10 * t0 + a11 * t1 + a12 * t2 + g1 - s1
    x2 = a20 * t0 + a21 * t1 + a22 * t2 + g2 - s2
    half = _acos_clamped(
        (g[PA_UV2] - (x0 * x0 + x1 * x1 + x2 * x2 - g[PA_DU2])) * g[PA_INV2UV])
    # G^-1 s - t: the shoulder point in the wrist's view, relative to t.
    d0, d1, d2 = s0 - g0, s1 - g1, s2 - g2
    e[9] = a00 * d0 + a10 * d1 + a20 * d2 - t0
    e[10] = a01 * d0 + a11 * d1 + a21 * d2 - t1
    e[11] = a02 * d0 + a12 * d1 + a22 * d2 - t2
    e[12] = g[PA_THETA0] - half
    e[13] = g[PA_THETA0] + half


@_helper
def _panda_wrists(g, e, q4, hint5, hint6):
    """``q5, q6``: Rot5 Rot6 (G^-1 s - t) = exp(-[S4] q4) s - t; as :func:`_two_axes`."""
    c4, s4 = math.cos(q4), -math.sin(q4)
    o = PA_TURN_S
    y0 = g[o] + c4 * g[o + 3] + s4 * g[o + 6] + g[PA_C4T]
    y1 = g[o + 1] + c4 * g[o + 4] + s4 * g[o + 7] + g[PA_C4T + 1]
    y2 = g[o + 2] + c4 * g[o + 5] + s4 * g[o + 8] + g[PA_C4T + 2]
    return _two_axes(g, PA_WRIST, e[9], e[10], e[11], y0, y1, y2, hint5, hint6)


@_helper
def _panda_turn456(g, o, c4, s4, c5, s5, c6, s6):
    """Turn the constant vector at ``g[o:o + 9]`` about axes 4, 5 and 6.

    The vector is given by its parts along and about ``w4``; the angles by their
    ``(cos, -sin)``.
    """
    p0, p1, p2 = g[PA_W4], g[PA_W4 + 1], g[PA_W4 + 2]
    n0, n1, n2 = g[PA_W5], g[PA_W5 + 1], g[PA_W5 + 2]
    x0 = g[o] + c4 * g[o + 3] + s4 * g[o + 6]
    x1 = g[o + 1] + c4 * g[o + 4] + s4 * g[o + 7]
    x2 = g[o + 2] + c4 * g[o + 5] + s4 * g[o + 8]
    d = (p0 * x0 + p1 * x1 + p2 * x2) * (1.0 - c5)
    x0, x1, x2 = (x0 * c5 + (p1 * x2 - p2 * x1) * s5 + p0 * d,
                  x1 * c5 + (p2 * x0 - p0 * x2) * s5 + p1 * d,
                  x2 * c5 + (p0 * x1 - p1 * x0) * s5 + p2 * d)
    d = (n0 * x0 + n1 * x1 + n2 * x2) * (1.0 - c6)
    return (x0 * c6 + (n1 * x2 - n2 * x1) * s6 + n0 * d,
            x1 * c6 + (n2 * x0 - n0 * x2) * s6 + n1 * d,
            x2 * c6 + (n0 * x1 - n1 * x0) * s6 + n2 * d)


@_helper
def _panda_shoulders(g, e, q4, q5, q6, hint1, hint2, s):
    """Step 3 into ``s`` (8): ``(q1, q2, q1', q2', ok, f)``.

    The shoulder's rotation of ``w3`` gives ``q1, q2`` (``ok`` 0.0: none); its image
    ``f`` of ``e3`` gives ``q3`` (:func:`_panda_q3`).
    """
    c4, s4 = math.cos(q4), -math.sin(q4)
    c5, s5 = math.cos(q5), -math.sin(q5)
    c6, s6 = math.cos(q6), -math.sin(q6)
    va0, va1, va2 = _panda_turn456(g, PA_TURN_W3, c4, s4, c5, s5, c6, s6)
    vb0, vb1, vb2 = _panda_turn456(g, PA_TURN_E3, c4, s4, c5, s5, c6, s6)
    v0 = e[0] * va0 + e[1] * va1 + e[2] * va2
    v1 = e[3] * va0 + e[4] * va1 + e[5] * va2
    v2 = e[6] * va0 + e[7] * va1 + e[8] * va2
    s[5] = e[0] * vb0 + e[1] * vb1 + e[2] * vb2
    s[6] = e[3] * vb0 + e[4] * vb1 + e[5] * vb2
    s[7] = e[6] * vb0 + e[7] * vb1 + e[8] * vb2
    s[0], s[1], s[2], s[3], s[4] = _two_axes(g, PA_SHOULDER, g[PA_W2], g[PA_W2 + 1],
                                             g[PA_W2 + 2], v0, v1, v2, hint1, hint2)


@_helper
def _panda_q3(g, s, q1, q2, hint3):
    """``q3``: ``Rot3 e3 = Rot2(-q2) Rot1(-q1) f`` (``f`` at ``s[5:8]``)."""
    co, si = math.cos(q1), -math.sin(q1)
    a0, a1, a2 = g[PA_W0], g[PA_W0 + 1], g[PA_W0 + 2]
    x0, x1, x2 = s[5], s[6], s[7]
    d = (a0 * x0 + a1 * x1 + a2 * x2) * (1.0 - co)
    x0, x1, x2 = (x0 * co + (a1 * x2 - a2 * x1) * si + a0 * d,
                  x1 * co + (a2 * x0 - a0 * x2) * si + a1 * d,
                  x2 * co + (a0 * x1 - a1 * x0) * si + a2 * d)
    co, si = math.cos(q2), -math.sin(q2)
    a0, a1, a2 = g[PA_W1], g[PA_W1 + 1], g[PA_W1 + 2]
    d = (a0 * x0 + a1 * x1 + a2 * x2) * (1.0 - co)
    x0, x1, x2 = (x0 * co + (a1 * x2 - a2 * x1) * si + a0 * d,
                  x1 * co + (a2 * x0 - a0 * x2) * si + a1 * d,
                  x2 * co + (a0 * x1 - a1 * x0) * si + a2 * d)
    return angle(g[PA_W2], g[PA_W2 + 1], g[PA_W2 + 2], g[PA_E3], g[PA_E3 + 1], g[PA_E3 + 2],
                 x0, x1, x2, hint3)


@kernel('int64(float64, float64, float64, float64, float64[::1])')
def panda_q7_values(q7, lower7, upper7, step, out):
    """Values of the last joint to try, into ``out`` (at most its length); their count.

    ``q7`` clamped into the limits first, then ``step`` apart alternating up and down,
    inside the limits.
    """
    tries = out.shape[0]
    if tries == 0:
        return 0
    q7 = min(max(q7, lower7), upper7)
    out[0] = q7
    tried, k = 1, 1
    while tried < tries and (q7 + k * step <= upper7 or q7 - k * step >= lower7):
        for side in range(2):
            x = q7 + k * step if side == 0 else q7 - k * step
            if lower7 <= x <= upper7 and tried < tries:
                out[tried] = x
                tried += 1
        k += 1
    return tried


@kernel('int64(float64[:, ::1], float64[::1], float64, float64[::1], float64[:, ::1], '
        'int64[::1])')
def panda_branches(H, g, q7, hint, out, index):
    """Every branch of ``H`` with the last joint at ``q7`` into ``out`` (8, 7); the count.

    ``index[i]`` is row ``i``'s branch: bit 2 the elbow (``q4``), bit 1 the wrist
    (``q5, q6``), bit 0 the shoulder (``q1, q2``), bit set: the second solution. A joint
    the pose leaves undefined (singular) takes ``hint``'s angle. The pose is not checked.
    """
    e = np.empty(14)
    s = np.empty(8)
    _panda_elbow(H, g, q7, e)
    if math.isnan(e[12]):
        return 0
    count = 0
    for i4 in range(2):
        q4 = e[12 + i4]
        w = _panda_wrists(g, e, q4, hint[4], hint[5])
        if w[4] == 0.0:
            continue
        for i56 in range(2):
            q5, q6 = (w[0], w[1]) if i56 == 0 else (w[2], w[3])
            _panda_shoulders(g, e, q4, q5, q6, hint[0], hint[1], s)
            if s[4] == 0.0:
                continue
            for i12 in range(2):
                q1, q2 = (s[0], s[1]) if i12 == 0 else (s[2], s[3])
                out[count, 0] = q1
                out[count, 1] = q2
                out[count, 2] = _panda_q3(g, s, q1, q2, hint[2])
                out[count, 3] = q4
                out[count, 4] = q5
                out[count, 5] = q6
                out[count, 6] = q7
                index[count] = 4 * i4 + 2 * i56 + i12
                count += 1
    return count


@_helper
def _panda_nearest_at(H, seed, lower, upper, g, q7, out):
    """Find the branch at ``q7`` nearest ``seed`` inside the limits, into ``out``.

    Returns its squared distance from the seed's first six joints (``inf``: none).

    A branch-and-bound search over the solution tree (elbow, then wrist, then shoulder),
    nearer solutions first: each joint is placed at its copy nearest the seed inside its
    limits as soon as it is known (and the placed angle is the one turned further), and
    a subtree is skipped when a joint has no copy inside its limits or the joints placed
    so far are already farther from the seed than the best branch found.
    """
    e = np.empty(14)
    s = np.empty(8)
    _panda_elbow(H, g, q7, e)
    if math.isnan(e[12]):
        return INF
    t0, t1, t2, t3, t4, t5 = seed[0], seed[1], seed[2], seed[3], seed[4], seed[5]
    best_d = INF
    a4 = place1(e[12], t3, lower[3], upper[3])
    b4 = place1(e[13], t3, lower[3], upper[3])
    da4, db4 = (a4 - t3) ** 2, (b4 - t3) ** 2
    for i4 in range(2):
        # Nearer first (a NaN one, without a copy inside the limits, is skipped).
        first = not db4 < da4
        q4, d4 = (a4, da4) if (i4 == 0) == first else (b4, db4)
        if math.isnan(q4):
            continue
        if d4 >= best_d:
            break
        w = _panda_wrists(g, e, q4, t4, t5)
        if w[4] == 0.0:
            continue
        a5 = place1(w[0], t4, lower[4], upper[4])
        a6 = place1(w[1], t5, lower[5], upper[5])
        b5 = place1(w[2], t4, lower[4], upper[4])
        b6 = place1(w[3], t5, lower[5], upper[5])
        da6 = d4 + (a5 - t4) ** 2 + (a6 - t5) ** 2
        db6 = d4 + (b5 - t4) ** 2 + (b6 - t5) ** 2
        for i56 in range(2):
            first = not db6 < da6 or math.isnan(db6)
            q5, q6, d6 = (a5, a6, da6) if (i56 == 0) == first else (b5, b6, db6)
            if math.isnan(d6):
                continue
            if d6 >= best_d:
                break
            _panda_shoulders(g, e, q4, q5, q6, t0, t1, s)
            if s[4] == 0.0:
                continue
            a1 = place1(s[0], t0, lower[0], upper[0])
            a2 = place1(s[1], t1, lower[1], upper[1])
            b1 = place1(s[2], t0, lower[0], upper[0])
            b2 = place1(s[3], t1, lower[1], upper[1])
            da2 = d6 + (a1 - t0) ** 2 + (a2 - t1) ** 2
            db2 = d6 + (b1 - t0) ** 2 + (b2 - t1) ** 2
            for i12 in range(2):
                first = not db2 < da2 or math.isnan(db2)
                q1, q2, d2 = (a1, a2, da2) if (i12 == 0) == first else (b1, b2, db2)
                if math.isnan(d2):
                    continue
                if d2 >= best_d:
                    break
                q3 = place1(_panda_q3(g, s, q1, q2, t2), t2, lower[2], upper[2])
                d = d2 + (q3 - t2) ** 2
                if d < best_d:                  # False for NaN: no copy of q3
                    best_d = d
                    out[0], out[1], out[2], out[3] = q1, q2, q3, q4
                    out[4], out[5], out[6] = q5, q6, q7
    return best_d


@kernel('int64(float64[:, ::1], float64[::1], float64[::1], float64[::1], float64[::1], '
        'float64, float64, int64, int64, int64, float64[::1])')
def panda_nearest(H, seed, lower, upper, g, q7, step, tries, start, stop, out):
    """Find the first of the last joint's values ``start .. stop - 1`` with a branch.

    Of that value's branches inside the limits, the one nearest ``seed`` goes into
    ``out[:7]``, its largest joint difference from the seed into ``out[7]``.

    The values are those of :func:`panda_q7_values` from ``q7`` (``tries`` of them,
    ``step`` apart); value 0 is ``q7`` clamped into the limits. The seed and the pose are
    checked first (:func:`input_status`).

    :returns: the index of the value (``>= 0``), ``NONE`` or an input status code.
    """
    status = input_status(H, seed)
    if status != FOUND:
        return status
    values = np.empty(max(tries, 1))
    count = panda_q7_values(q7, lower[6], upper[6], step, values[:tries])
    for i in range(start, min(stop, count)):
        if _panda_nearest_at(H, seed, lower, upper, g, values[i], out) < INF:
            far = 0.0
            for j in range(7):
                far = max(far, abs(out[j] - seed[j]))
            out[7] = far
            return i
    return NONE


# ------------------------------------------------------------------ numeric solver

@kernel('float64(float64[:, ::1], float64[:, ::1], float64[::1], float64[::1], float64[::1], '
        'float64[::1], float64, float64, float64[:, ::1], float64[::1], float64[::1])')
def dls_step(Jlog, Jframe, err, q, lower, upper, lam, max_step2, J, q_new, clamped):
    """One damped least-squares step of the numeric solver, the joint limits applied.

    ``J = Jlog Jframe`` (into ``J``, 6 x n), ``dq = J^T (J J^T + lam I)^-1 err`` (the
    6x6 system by Cholesky; Gaussian elimination with partial pivoting if rounding makes a
    pivot non-positive), scaled down to the norm ``sqrt(max_step2)`` when longer;
    ``q_new = q - dq`` and ``clamped`` it clamped into ``[lower, upper]``.

    :returns: ``|clamped - q_new|^2`` (0.0: no joint crossed a limit); NaN when the
        system is singular (no step).
    """
    n = q.shape[0]
    for i in range(6):
        for j in range(n):
            s = 0.0
            for k in range(6):
                s += Jlog[i, k] * Jframe[k, j]
            J[i, j] = s
    A = np.empty((6, 6))
    for i in range(6):
        for j in range(i + 1):
            s = 0.0
            for k in range(n):
                s += J[i, k] * J[j, k]
            A[i, j] = s
            A[j, i] = s
        A[i, i] += lam
    x = np.empty(6)
    L = np.zeros((6, 6))
    spd = True
    for i in range(6):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    spd = False
                    break
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
        if not spd:
            break
    if spd:
        for i in range(6):                     # L y = err
            s = err[i]
            for k in range(i):
                s -= L[i, k] * x[k]
            x[i] = s / L[i, i]
        for i in range(5, -1, -1):             # L^T x = y
            s = x[i]
            for k in range(i + 1, 6):
                s -= L[k, i] * x[k]
            x[i] = s / L[i, i]
    else:
        M = A.copy()
        b = err.copy()
        for c in range(6):
            p = c
            for r in range(c + 1, 6):
                if abs(M[r, c]) > abs(M[p, c]):
                    p = r
            if M[p, c] == 0.0:
                return NAN
            if p != c:
                for k in range(6):
                    M[c, k], M[p, k] = M[p, k], M[c, k]
                b[c], b[p] = b[p], b[c]
            for r in range(c + 1, 6):
                f = M[r, c] / M[c, c]
                for k in range(c, 6):
                    M[r, k] -= f * M[c, k]
                b[r] -= f * b[c]
        for i in range(5, -1, -1):
            s = b[i]
            for k in range(i + 1, 6):
                s -= M[i, k] * x[k]
            x[i] = s / M[i, i]
    n2 = 0.0
    dq = np.empty(n)
    for j in range(n):
        s = 0.0
        for i in range(6):
            s += J[i, j] * x[i]
        dq[j] = s
        n2 += s * s
    scale = math.sqrt(max_step2 / n2) if n2 > max_step2 else 1.0
    g2 = 0.0
    for j in range(n):
        v = q[j] - dq[j] * scale
        q_new[j] = v
        c = min(max(v, lower[j]), upper[j])
        clamped[j] = c
        g2 += (c - v) * (c - v)
    return g2
