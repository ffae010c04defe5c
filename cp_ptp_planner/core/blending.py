"""Fly-by blending: consecutive motions joined into one motion that does not stop between.

Around the junction of two motions (the TCP where the first one ends) lies a sphere of
radius ``r``. The geometry of each motion is cut where its TCP enters or leaves the sphere
and the two cut points are joined by a transition:

- **LIN/CIRC to LIN/CIRC** (Cartesian transition): the position is a quintic Bezier curve
  ``P0 .. P5`` between the cut points with ``P1 = P0 + t0 D/5``, ``P2 = P0 + 2 t0 D/5``,
  ``P3 = P5 - 2 t1 D/5``, ``P4 = P5 - t1 D/5`` (``t0``, ``t1`` the unit tangents of the
  motions at the cut points, ``D`` the parameter length of the transition). Its
  derivative with respect to the parameter is ``t0`` and ``t1`` at the ends (the path is
  tangent continuous and so is the TCP velocity) and its second derivative is zero there.
  All control points lie inside the sphere (``D <= 2 r``), so the whole transition does
  (a Bezier curve lies in the convex hull of its control points). The orientation is a
  cubic Hermite curve ``R = R_a exp(r(u))`` in the tangent space of the first cut
  orientation that meets the angular rates of both motions at the cut points.
- **any transition with a PTP** (joint-space transition): a quintic Bezier in joint space
  between the joint positions at the cut points, built the same way from the joint
  derivatives there. When a LIN or CIRC takes part, the TCP of the transition is checked to
  stay inside the sphere (otherwise the radius is halved, up to three times).

The pieces (the motions between their cut points and the transitions) form one joint path
``q(sigma)`` whose derivative ``dq/dsigma`` is continuous. It is timed as a whole by the
time-optimal path parametrisation of :func:`~cp_ptp_planner.core.joint_path.
time_optimal_progress` under the joint velocity and acceleration limits (scaled by the PTP
scalings on the joint-space pieces) and, on the Cartesian pieces, the path speed and
acceleration limits and the angular speed and acceleration limits. The result is evaluated
exactly at any time (:class:`BlendedTrajectory`): on the Cartesian pieces every sample is an
exact inverse kinematics solution of the path pose (Newton from the prediction of the
nearest grid point), on the joint-space pieces the path is analytic. It is checked at
1 kHz (or the sampling rate, when higher) against every limit, and on the joint-space
pieces also at :data:`INTERVAL_CHECK_POINTS` points inside every interval of the timing's
grid (a short transition's acceleration may peak between the knots); a discretisation
excess is removed by a uniform time scaling of the whole group (exact: velocities ``/ k``,
accelerations ``/ k^2``). The timing plans for :data:`TIMING_MARGIN` of the limits, so that
one pass normally suffices.
"""

from dataclasses import dataclass, field
import math
import threading

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core.cartesian import (_exp3_batch, _right_jacobian_batch,
                                           _right_jacobian_inverse, rotation_vector,
                                           TabulatedTiming)
from cp_ptp_planner.core.errors import (InfeasibleTimingError, InvalidInputError,
                                        JointLimitError, SingularityError, UnreachableError)
from cp_ptp_planner.core.joint_path import _Tracker, time_optimal_progress
from cp_ptp_planner.core.trajectory import sample_times

#: Item kinds of a sequence.
SEQUENCE_KINDS = ('ptp', 'ptp_pose', 'lin', 'circ')
#: A junction whose direction turns by more than this (rad) is a reversal: exact stop.
REVERSAL_ANGLE = math.radians(175.0)
#: Rate of the knots of a blended trajectory, at least (Hz).
KNOT_RATE = 1000.0
#: Grid spacing of the timing along Cartesian pieces (m) and joint pieces (rad).
CARTESIAN_GRID_STEP = 0.002
JOINT_GRID_STEP = 0.01
#: Fraction of the limits the time-optimal timing plans for (the rest absorbs the
#: discretisation between its grid points).
TIMING_MARGIN = 0.998
#: Most grid points of one piece and of a whole group.
MAX_PIECE_POINTS = 400
MAX_GROUP_POINTS = 4000
_LIMIT_BOUND = 1.0 + 1e-9
_SCALE_ROUNDS = 8
#: Points inside each grid interval of a joint-space piece where the limits are checked too
#: (between the knots the exact motion of a sharply curved transition may exceed them).
INTERVAL_CHECK_POINTS = 8
#: Limit of a constraint column that does not constrain (velocity-only or acceleration-only).
_UNLIMITED = 1e9


@dataclass(frozen=True)
class SequenceItem:
    """One motion of a sequence planned by ``Planner.plan_sequence``.

    :param kind: ``'ptp'`` (``target``: ``(n,)`` joint positions), ``'ptp_pose'``
        (``target``: ``pinocchio.SE3``, reached by PTP), ``'lin'`` (``target``:
        ``pinocchio.SE3``) or ``'circ'`` (``target``: ``(via (3,), goal pinocchio.SE3)``).
    :param target: see ``kind``.
    :param blend_radius: radius (m) of the fly-by at the end of this motion (the junction
        with the next one); ``None``: the settings' ``blend_radius``; ``0``: exact stop.
        The last item always stops at its goal.
    :raises InvalidInputError: an unknown kind or a radius outside ``[0, 1]`` m.
    """

    kind: str
    target: object
    blend_radius: object = None

    def __post_init__(self):
        if self.kind not in SEQUENCE_KINDS:
            raise InvalidInputError(f'unknown sequence item kind {self.kind!r}; use one of '
                                    f'{", ".join(SEQUENCE_KINDS)}')
        if self.blend_radius is not None:
            try:
                r = float(self.blend_radius)
            except (TypeError, ValueError):
                raise InvalidInputError(
                    f'blend_radius must be a number of metres, got {self.blend_radius!r}') \
                    from None
            if not (math.isfinite(r) and 0.0 <= r <= 1.0):
                raise InvalidInputError(
                    f'blend_radius {self.blend_radius!r} m is outside [0, 1] m; use 0 for an '
                    'exact stop')
            object.__setattr__(self, 'blend_radius', r)


# --------------------------------------------------------------------- Bezier helpers

def _bernstein(ctrl, u):
    """Bezier curve of the control points ``ctrl`` (``(m + 1, d)``) at ``u`` (``(N,)``)."""
    m = ctrl.shape[0] - 1
    basis = np.stack([math.comb(m, i) * u ** i * (1.0 - u) ** (m - i) for i in range(m + 1)],
                     axis=1)
    return basis @ ctrl


def bezier_derivatives(ctrl, u):
    """Point, first and second derivative (in ``u``) of a Bezier curve.

    :param ctrl: ``(m + 1, d)`` control points, ``m >= 2``.
    :param u: ``(N,)`` parameters in ``[0, 1]``.
    :returns: three ``(N, d)`` arrays.
    """
    ctrl = np.asarray(ctrl, dtype=float)
    m = ctrl.shape[0] - 1
    d1 = m * np.diff(ctrl, axis=0)
    d2 = (m - 1) * np.diff(d1, axis=0)
    return _bernstein(ctrl, u), _bernstein(d1, u), _bernstein(d2, u)


def transition_control_points(p0, t0, p5, t5, length):
    """Control points of the quintic transition from ``p0`` (tangent ``t0``) to ``p5``.

    With ``u = sigma / length`` the curve has ``dB/dsigma = t0`` at ``p0``, ``t5`` at
    ``p5`` and zero second derivative at both ends.

    :param p0: start point (any dimension).
    :param t0: derivative at the start, per unit of ``sigma``.
    :param p5: end point.
    :param t5: derivative at the end.
    :param length: parameter length ``D`` of the transition (> 0).
    :returns: ``(6, d)`` control points.
    """
    p0, t0, p5, t5 = (np.asarray(a, dtype=float) for a in (p0, t0, p5, t5))
    h = length / 5.0
    return np.stack([p0, p0 + h * t0, p0 + 2.0 * h * t0, p5 - 2.0 * h * t5, p5 - h * t5, p5])


# --------------------------------------------------------------------- pieces

class CartesianMotionPiece:
    """Part ``[s0, s1]`` (arc length) of a LIN or CIRC path with its slerp orientation.

    The orientation turns about one axis proportionally to the arc length,
    ``R(s) = R_0 exp(s / L log(R_0^T R_1))``, so its rate per metre is constant.
    """

    cartesian = True

    def __init__(self, path, R0, R1, s0, s1, index):
        self.path = path
        self.R0 = np.asarray(R0, dtype=float)
        self.rate_body = rotation_vector(self.R0.T @ np.asarray(R1)) / path.length
        self.rate_world = self.R0 @ self.rate_body
        self.s0 = float(s0)
        self.span = float(s1 - s0)
        self.index = index

    def state(self, sig):
        """``(P, R, dP, w, ddP, dw)`` at ``sig`` (derivatives per metre, base frame)."""
        s = self.s0 + np.clip(np.atleast_1d(sig), 0.0, self.span)
        P, T, K = self.path.derivatives(s)
        R = self.R0 @ _exp3_batch(s[:, None] * self.rate_body)
        w = np.broadcast_to(self.rate_world, P.shape).copy()
        return P, R, T, w, K, np.zeros_like(P)


class CartesianTransitionPiece:
    """The Cartesian transition inside a sphere (quintic Bezier, Hermite orientation)."""

    cartesian = True

    def __init__(self, a, b, length, index):
        """Join state ``a`` to state ``b``; each ``(P, R, dP, w)`` of a motion at its cut."""
        Pa, Ra, ta, wa = a
        Pb, Rb, tb, wb = b
        self.span = float(length)
        self.index = index
        self.ctrl = transition_control_points(Pa, ta, Pb, tb, self.span)
        self.Ra = np.asarray(Ra, dtype=float)
        chord = rotation_vector(self.Ra.T @ np.asarray(Rb))
        m0 = self.span * (self.Ra.T @ wa)
        m1 = self.span * (_right_jacobian_inverse(chord) @ (np.asarray(Rb).T @ wb))
        self.rot_coeffs = np.stack([np.zeros(3), m0, 3.0 * chord - 2.0 * m0 - m1,
                                    -2.0 * chord + m0 + m1])

    def _rotation(self, sig):
        u = np.clip(np.atleast_1d(sig) / self.span, 0.0, 1.0)[:, None]
        c = self.rot_coeffs
        r = u * (c[1] + u * (c[2] + u * c[3]))
        dr = c[1] + u * (2.0 * c[2] + 3.0 * u * c[3])
        R = self.Ra @ _exp3_batch(r)
        body = np.einsum('nij,nj->ni', _right_jacobian_batch(r), dr) / self.span
        return R, np.einsum('nij,nj->ni', R, body)

    def state(self, sig):
        """``(P, R, dP, w, ddP, dw)`` at ``sig`` (derivatives per unit of ``sigma``)."""
        sig = np.clip(np.atleast_1d(np.asarray(sig, dtype=float)), 0.0, self.span)
        P, dP, ddP = bezier_derivatives(self.ctrl, sig / self.span)
        R, w = self._rotation(sig)
        h = 1e-6 * self.span
        lo, hi = np.clip(sig - h, 0.0, self.span), np.clip(sig + h, 0.0, self.span)
        dw = (self._rotation(hi)[1] - self._rotation(lo)[1]) / (hi - lo)[:, None]
        return P, R, dP / self.span, w, ddP / self.span ** 2, dw


class JointLinePiece:
    """Part ``[s0, s1]`` of the straight joint-space line of a PTP (``sigma`` in rad)."""

    cartesian = False

    def __init__(self, qa, qb, s0, s1, index):
        self.qa = np.asarray(qa, dtype=float)
        self.qb = np.asarray(qb, dtype=float)
        self.length = float(np.linalg.norm(self.qb - self.qa))
        self.direction = (self.qb - self.qa) / self.length
        self.s0 = float(s0)
        self.span = float(s1 - s0)
        self.index = index

    def joint(self, sig):
        """``(q, dq, ddq)`` at ``sig`` (the goal exactly at the end of the line)."""
        s = self.s0 + np.clip(np.atleast_1d(sig), 0.0, self.span)
        q = self.qa + s[:, None] * self.direction
        q[s >= self.length] = self.qb
        dq = np.broadcast_to(self.direction, q.shape).copy()
        return q, dq, np.zeros_like(q)


class JointTransitionPiece:
    """A joint-space transition: quintic Bezier between two joint states."""

    cartesian = False

    def __init__(self, qa, dqa, qb, dqb, index):
        qa, dqa, qb, dqb = (np.asarray(a, dtype=float) for a in (qa, dqa, qb, dqb))
        speed = 0.5 * (np.linalg.norm(dqa) + np.linalg.norm(dqb))
        self.span = float(np.linalg.norm(qb - qa) / speed)
        self.ctrl = transition_control_points(qa, dqa, qb, dqb, self.span)
        self.index = index

    def joint(self, sig):
        """``(q, dq, ddq)`` at ``sig``."""
        sig = np.clip(np.atleast_1d(np.asarray(sig, dtype=float)), 0.0, self.span)
        q, dq, ddq = bezier_derivatives(self.ctrl, sig / self.span)
        return q, dq / self.span, ddq / self.span ** 2


# --------------------------------------------------------------------- tracking

def track_cartesian(tracker, piece, sig, q_guess, dq_guess=None, ddq_guess=None,
                    guesses=None):
    """Exact IK of a Cartesian piece at increasing ``sig``, continuing from ``q_guess``.

    Each point is solved by Newton from the second-order prediction of the previous one
    (or from ``guesses[k]`` when given); a point that does not converge is approached in
    halved steps from the previous one.

    :returns: ``(Q, dQ, ddQ, SV)``: positions, derivatives per unit of ``sigma``, smallest
        singular values.
    :raises UnreachableError: a pose that cannot be followed on the branch.
    :raises SingularityError: a Jacobian too close to singular.
    """
    sig = np.atleast_1d(np.asarray(sig, dtype=float))
    P, R, dP, w, ddP, dw = piece.state(sig)
    n = tracker.n
    N = sig.size
    Q, dQ, ddQ, SV = np.empty((N, n)), np.empty((N, n)), np.empty((N, n)), np.empty(N)
    q = np.asarray(q_guess, dtype=float)
    dq = np.zeros(n) if dq_guess is None else np.asarray(dq_guess, dtype=float)
    ddq = np.zeros(n) if ddq_guess is None else np.asarray(ddq_guess, dtype=float)
    last = None
    max_it = max(tracker.opts.max_iterations, 10)
    for k in range(N):
        if guesses is not None:
            guess = guesses[k]
        else:
            h = 0.0 if last is None else sig[k] - last
            guess = q + dq * h + 0.5 * ddq * h * h
        qk, ok, _, dp, dr, J = tracker.solve(guess, P[k], R[k], max_it)
        if not ok and last is not None:
            for depth in range(1, 6):
                steps = np.linspace(last, sig[k], 2 ** depth + 1)[1:]
                Ps, Rs = piece.state(steps)[:2]
                qs, ok = q, True
                for j in range(steps.size):
                    qs, ok, _, dp, dr, J = tracker.solve(qs, Ps[j], Rs[j], max_it)
                    if not ok:
                        break
                if ok:
                    qk = qs
                    break
        if not ok:
            raise UnreachableError(
                f'the transition pose at ({P[k][0]:.4f}, {P[k][1]:.4f}, {P[k][2]:.4f}) m '
                f'cannot be followed by the inverse kinematics (remaining error {dp:.2e} m, '
                f'{dr:.2e} rad)')
        dqk, ddqk, sv = _rates(tracker, qk, J, np.concatenate([dP[k], w[k]]),
                               np.concatenate([ddP[k], dw[k]]), guesses is None)
        if sv < tracker.min_sv:
            raise SingularityError(
                f'the transition passes too close to a singularity at ({P[k][0]:.4f}, '
                f'{P[k][1]:.4f}, {P[k][2]:.4f}) m (smallest singular value {sv:.2e})')
        Q[k], dQ[k], ddQ[k], SV[k] = qk, dqk, ddqk, sv
        q, dq, ddq, last = qk, dqk, ddqk, sig[k]
    return Q, dQ, ddQ, SV


def _rates(tracker, q, J, twist, accel, singular_values):
    """Joint rates of a twist and acceleration at ``q`` (``J`` at ``q``).

    As the tracker's own, with the singular values only when asked (the grid checks them;
    the samples between grid points lie on the same branch, close to a checked point).
    """
    if singular_values:
        return tracker.rates(q, J, twist, accel)
    qd = tracker._step(J, twist)
    pin.computeJointJacobiansTimeVariation(tracker.model, tracker.data, q, qd)
    Jdot = pin.getFrameJacobianTimeVariation(tracker.model, tracker.data, tracker.fid,
                                             pin.LOCAL_WORLD_ALIGNED)
    if not tracker.base_is_world:
        Jdot = np.vstack((tracker.bRo @ Jdot[:3], tracker.bRo @ Jdot[3:]))
    return qd, tracker._step(J, accel - Jdot @ qd), math.inf


def make_tracker(robot, ik_options, min_singular_value=1e-3):
    """Return a warm-started Newton IK tracker on the robot's model (own data buffers)."""
    return _Tracker(robot, float(min_singular_value), ik_options)


# --------------------------------------------------------------------- timing

@dataclass
class TimedGroup:
    """A blended group of pieces, timed and sampled.

    :ivar trajectory: the :class:`BlendedTrajectory` (checked at :data:`KNOT_RATE`).
    :ivar piece_times: ``(K + 1,)`` time at which each piece starts (and the end).
    :ivar scale: the uniform time scaling applied after the time-optimal timing (>= 1).
    :ivar tcp_speed: ``(N,)`` TCP speed at the knots (Cartesian pieces; NaN on joint ones).
    """

    trajectory: object
    piece_times: np.ndarray
    scale: float = 1.0
    piece_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))


def _grid_size(piece):
    if getattr(piece, 'grid_size', None):
        return int(min(max(piece.grid_size, 12), MAX_PIECE_POINTS))
    if piece.cartesian:
        P, R, dP, w = piece.state(np.array([0.0, piece.span]))[:4]
        angle = float(np.linalg.norm(w[0])) * piece.span
        n = max(piece.span / CARTESIAN_GRID_STEP, angle / JOINT_GRID_STEP)
        floor = 40 if isinstance(piece, CartesianTransitionPiece) else 12
    else:
        n = piece.span * np.linalg.norm(piece.joint(np.array([0.0]))[1][0]) / JOINT_GRID_STEP
        floor = 40 if isinstance(piece, JointTransitionPiece) else 12
    return int(min(max(math.ceil(n), floor), MAX_PIECE_POINTS))


class _GroupPath:
    """The concatenated pieces: evaluation at global ``sigma`` (grid and samples)."""

    def __init__(self, pieces, tracker, q_start, limits):
        self.pieces = pieces
        self.tracker = tracker
        self.limits = limits
        spans = np.array([p.span for p in pieces])
        self.offsets = np.concatenate([[0.0], np.cumsum(spans)])
        self.total = float(self.offsets[-1])
        sizes = [_grid_size(p) for p in pieces]
        while sum(sizes) > MAX_GROUP_POINTS:
            sizes = [max(12, s // 2) for s in sizes]
        grid, owner = [], []
        for k, (p, m) in enumerate(zip(pieces, sizes)):
            local = np.linspace(0.0, p.span, m + 1)
            if k < len(pieces) - 1:
                local = local[:-1]
            grid.append(self.offsets[k] + local)
            owner.append(np.full(local.size, k))
        self.grid = np.concatenate(grid)
        self.owner = np.concatenate(owner)
        n = tracker.n
        N = self.grid.size
        self.Q, self.dQ, self.ddQ = np.empty((N, n)), np.empty((N, n)), np.empty((N, n))
        # Per sigma: |dP|, d|dP|, |w|, 0, then w and dw (0 on joint pieces).
        self.cart_v = np.zeros((N, 5))
        self.cart_a = np.zeros((N, 5))
        q, dq, ddq = np.asarray(q_start, dtype=float), None, None
        for k, p in enumerate(pieces):
            rows = np.flatnonzero(self.owner == k)
            local = self.grid[rows] - self.offsets[k]
            if p.cartesian:
                Q, dQ, ddQ, _ = track_cartesian(tracker, p, local, q, dq, ddq)
                self.cart_v[rows], self.cart_a[rows] = _cartesian_rates(p, local)
            else:
                Q, dQ, ddQ = p.joint(local)
            self.Q[rows], self.dQ[rows], self.ddQ[rows] = Q, dQ, ddQ
            q, dq, ddq = Q[-1], dQ[-1], ddQ[-1]
            if k < len(pieces) - 1:     # continue to the end of the piece (next start)
                h = p.span - local[-1]
                q, dq = q + dq * h + 0.5 * ddq * h * h, dq + ddq * h
        # The angular acceleration is bounded per axis of a frame aligned with the main
        # rotation axes of the path (its norm within the limit: the per-axis shares have
        # squares summing to 1, the larger share on the axis that turns most).
        W = self.cart_v[:, 2:5]
        frame = np.linalg.svd(W, full_matrices=True)[2].T if np.any(W) else np.eye(3)
        peak = np.max(np.abs(W @ frame), axis=0) if np.any(W) else np.ones(3)
        share = peak ** 2 + 0.05 * float(np.sum(peak ** 2)) + 1e-300
        self.alpha_share = np.sqrt(share / np.sum(share))
        self.cart_v[:, 2:5] = W @ frame
        self.cart_a[:, 2:5] = self.cart_a[:, 2:5] @ frame

    def limit_rows(self, owner):
        """Per-point joint velocity and acceleration limits and Cartesian ones."""
        lim = self.limits
        cart = np.array([self.pieces[k].cartesian for k in owner])
        n = self.tracker.n
        vmax = np.where(cart[:, None], lim['v'], lim['v'] * lim['v_scale'])
        amax = np.where(cart[:, None], lim['a'], lim['a'] * lim['a_scale'])
        # Cartesian columns: path speed and acceleration; angular speed (its norm, exact);
        # angular acceleration per axis of the path's rotation frame (see __init__).
        big = _UNLIMITED
        alpha = lim['alpha_cart'] * self.alpha_share
        vc = np.broadcast_to([lim['v_cart'], lim['w_cart'], big, big, big], (owner.size, 5))
        ac = np.broadcast_to([lim['a_cart'], big, *alpha], (owner.size, 5))
        assert vmax.shape[1] == n
        return np.hstack([vmax, vc]), np.hstack([amax, ac])

    def sample(self, lam, lamd, lamdd):
        """Joint states at global progress ``lam`` in ``[0, 1]`` (time derivatives given).

        :returns: ``(q, qd, qdd, owner, tangential (N, 2), angular (N, 2))``: the
            Cartesian columns are speed and acceleration along the path and the angular
            speed and acceleration norm (0 on joint pieces).
        """
        sig = np.clip(lam, 0.0, 1.0) * self.total
        sd, sdd = lamd * self.total, lamdd * self.total
        owner = np.clip(np.searchsorted(self.offsets, sig, side='right') - 1, 0,
                        len(self.pieces) - 1)
        n = self.tracker.n
        N = sig.size
        q, dq, ddq = np.empty((N, n)), np.empty((N, n)), np.empty((N, n))
        tang = np.zeros((N, 2))
        ang = np.zeros((N, 2))
        for k, p in enumerate(self.pieces):
            rows = np.flatnonzero(owner == k)
            if not rows.size:
                continue
            local = sig[rows] - self.offsets[k]
            if p.cartesian:
                # Newton from the nearest grid point below: the grid fixes the branch.
                g = np.clip(np.searchsorted(self.grid, sig[rows], side='right') - 1, 0,
                            self.grid.size - 1)
                h = (sig[rows] - self.grid[g])[:, None]
                guesses = self.Q[g] + self.dQ[g] * h + 0.5 * self.ddQ[g] * h * h
                Qs, dQs, ddQs, _ = track_cartesian(self.tracker, p, local, guesses[0],
                                                   guesses=guesses)
                P, R, dP, w, ddP, dw = p.state(local)
                speed = np.linalg.norm(dP, axis=1)
                tang[rows, 0] = speed * sd[rows]
                tang[rows, 1] = (np.einsum('ij,ij->i', dP, ddP) / speed * sd[rows] ** 2
                                 + speed * sdd[rows])
                ang[rows, 0] = np.linalg.norm(w, axis=1) * sd[rows]
                ang[rows, 1] = np.linalg.norm(dw * (sd[rows] ** 2)[:, None]
                                              + w * sdd[rows][:, None], axis=1)
            else:
                Qs, dQs, ddQs = p.joint(local)
            q[rows] = Qs
            dq[rows] = dQs * sd[rows][:, None]
            ddq[rows] = ddQs * (sd[rows] ** 2)[:, None] + dQs * sdd[rows][:, None]
        return q, dq, ddq, owner, tang, ang


def _cartesian_rates(piece, local):
    """Columns ``(dc, ddc)`` of the Cartesian constraints, as joint-like rates."""
    P, R, dP, w, ddP, dw = piece.state(local)
    speed = np.linalg.norm(dP, axis=1)
    dspeed = np.einsum('ij,ij->i', dP, ddP) / np.where(speed > 0.0, speed, 1.0)
    rate = np.linalg.norm(w, axis=1)
    zero = np.zeros_like(speed)
    return (np.column_stack([speed, rate, w]),
            np.column_stack([dspeed, zero, dw]))


def time_group(pieces, robot, q_start, limits, rate, ik_options, start_speed=0.0):
    """Time a chain of pieces as one motion to rest, within every limit.

    :param pieces: the motion and transition pieces, ``dq/dsigma`` continuous between them.
    :param robot: the :class:`~cp_ptp_planner.core.kinematics.RobotModel`.
    :param q_start: ``(n,)`` configuration at the start of the first piece.
    :param limits: dict with ``v``, ``a`` (joint limits, ``(n,)``), ``v_scale``,
        ``a_scale`` (PTP scalings, on joint pieces), ``v_cart``, ``a_cart``, ``w_cart``,
        ``alpha_cart`` (Cartesian limits, on Cartesian pieces).
    :param rate: the sampling rate (Hz); the knots are at ``max(rate, KNOT_RATE)``.
    :param ik_options: :class:`~cp_ptp_planner.core.kinematics.IKOptions`.
    :param start_speed: ``d sigma / dt`` at the start (the speed along the first piece of
        a path entered in motion: m/s on a Cartesian piece); 0 starts from rest. With a
        start speed the excess of a round is removed by planning the next round for a
        smaller fraction of the limits (a uniform time scaling would change the start
        speed), the start speed kept.
    :returns: a :class:`TimedGroup`.
    :raises PlanningError: unreachable, singular, outside the position limits, or no
        timing within the limits.
    """
    tracker = make_tracker(robot, ik_options)
    path = _GroupPath(pieces, tracker, q_start, limits)
    _check_positions(robot, path.Q, 'the blended path')
    L = path.total
    lam_grid = path.grid / L
    lam_grid[-1] = 1.0
    vrow, arow = path.limit_rows(path.owner)
    dq = np.hstack([path.dQ, path.cart_v]) * L
    ddq = np.hstack([path.ddQ, path.cart_a]) * L * L
    # A small margin below the limits: the constraints hold exactly on the grid only, so
    # the samples between grid points may pass them by a few 1e-4 (then a second round).
    x_start = (float(start_speed) / L) ** 2
    x = time_optimal_progress(lam_grid, dq, ddq, vrow * TIMING_MARGIN,
                              arow * TIMING_MARGIN ** 2, x_start=x_start)
    knot_rate = max(float(rate), KNOT_RATE)
    n = robot.n_joints
    scale = 1.0
    for _ in range(_SCALE_ROUNDS):
        if x_start > 0.0 and scale > 1.0:
            margin = TIMING_MARGIN / scale
            x = time_optimal_progress(lam_grid, dq, ddq, vrow * margin, arow * margin ** 2,
                                      x_start=x_start)
            timing = TabulatedTiming(lam_grid, x)
        elif x_start > 0.0:
            timing = TabulatedTiming(lam_grid, x)
        else:
            timing = TabulatedTiming(lam_grid, x / (scale * scale))
        times = sample_times(timing.duration, knot_rate)
        lam, lamd, lamdd = timing.sample(times)
        q, qd, qdd, owner, tang, ang = path.sample(lam, lamd, lamdd)
        row_need = _row_need(path, owner, qd, qdd, tang, ang, limits, n)
        worst = int(np.argmax(row_need))
        need = float(row_need[worst])
        # The knots can miss a peak between them: on the joint-space pieces (analytic, no
        # inverse kinematics) the exact motion is checked inside every grid interval too.
        lam_in, need_in = _interval_need(path, timing, limits, n)
        if need_in > need:
            worst_lam, need = lam_in, need_in
        else:
            worst_lam = lam[worst]
        if need <= _LIMIT_BOUND:
            break
        if x_start > 0.0 and worst_lam <= lam_grid[1]:
            # The excess lies where the start speed is kept: planning for smaller
            # fractions of the limits would only brake harder there.
            raise InfeasibleTimingError(
                f'the motion is too fast where it is taken over to brake for what follows '
                f'(that needs {need:.3g}x the limits); a splice point earlier on it would do')
        scale *= need * (1.0 + 1e-3)
    else:
        raise InfeasibleTimingError(
            f'the blended motion stays {need:.3g}x beyond the limits after re-timing')
    _check_positions(robot, q, 'the blended motion')
    qd[-1] = 0.0
    qdd[-1] = 0.0
    traj = BlendedTrajectory(path, timing, times, q, qd, qdd)
    starts = np.interp(path.offsets / L, lam, times)
    starts[0], starts[-1] = 0.0, times[-1]
    return TimedGroup(traj, starts, scale, owner)


def _row_need(path, owner, qd, qdd, tang, ang, limits, n):
    """Return per sample the factor it needs on its limits (velocity, sqrt of acceleration)."""
    vr, ar = path.limit_rows(owner)
    ratios = np.hstack([np.abs(qd), tang[:, :1], ang[:, :1]]) / vr[:, :n + 2]
    aratios = np.hstack([np.abs(qdd) / ar[:, :n], np.abs(tang[:, 1:]) / ar[:, n:n + 1],
                         ang[:, 1:] / limits['alpha_cart']])
    return np.maximum(ratios.max(axis=1), np.sqrt(aratios.max(axis=1)))


def _interval_need(path, timing, limits, n):
    """Return the largest excess of the exact motion inside the grid intervals of joint pieces.

    Between two grid points the progress acceleration is constant and ``x = lambda_dot^2``
    linear in ``lambda``, while the path's derivatives vary (on a short, sharply curved
    transition by much of the limit within one interval): the constraints the timing
    imposes at both ends of an interval do not bound its inside, and neither do the knots,
    which may fall either side of a peak. Joint-space pieces are evaluated exactly at
    :data:`INTERVAL_CHECK_POINTS` points inside each of their intervals (Cartesian pieces
    would need the inverse kinematics at each: they are checked at the knots).

    :returns: ``(lambda, need)`` of the worst point (``(0, 0)`` without joint pieces).
    """
    grid, owner = timing.grid, path.owner
    joint = ~np.array([p.cartesian for p in path.pieces])[owner[:-1]]
    rows = np.flatnonzero(joint)
    if not rows.size:
        return 0.0, 0.0
    frac = np.arange(1, INTERVAL_CHECK_POINTS + 1) / (INTERVAL_CHECK_POINTS + 1)
    g0 = grid[rows][:, None]
    lam = (g0 + frac[None, :] * np.diff(grid)[rows][:, None]).ravel()
    u = np.repeat(timing.accel[rows], frac.size)
    x0 = np.repeat(timing.rate[rows] ** 2, frac.size)
    lamd = np.sqrt(np.maximum(x0 + 2.0 * u * (lam - np.repeat(grid[rows], frac.size)), 0.0))
    sig = lam * path.total
    own = np.clip(np.searchsorted(path.offsets, sig, side='right') - 1, 0,
                  len(path.pieces) - 1)
    keep = ~np.array([p.cartesian for p in path.pieces])[own]
    if not np.any(keep):
        return 0.0, 0.0
    lam, lamd, u = lam[keep], lamd[keep], u[keep]
    q, qd, qdd, own, tang, ang = path.sample(lam, lamd, u)
    need = _row_need(path, own, qd, qdd, tang, ang, limits, n)
    k = int(np.argmax(need))
    return float(lam[k]), float(need[k])


class BlendedTrajectory:
    """A timed blended path; follows the joint-trajectory protocol, exact at every ``t``.

    ``sample(t)`` evaluates the timing and the path at ``t`` itself (inverse kinematics on
    the Cartesian pieces, from the prediction of the nearest grid point), so a resampling
    at any rate gives exact poses and the exact joint rates. The checked samples (``times``,
    ``positions``, ``velocities``, ``accelerations`` at :data:`KNOT_RATE`) are kept and
    returned as they are when asked for at their times (a stream at a divisor of the knot
    rate costs no inverse kinematics). Thread-safe (one IK buffer, guarded).
    """

    def __init__(self, path, timing, times, positions, velocities, accelerations):
        self._path = path
        self._timing = timing
        self._lock = threading.Lock()
        self.duration = float(timing.duration)
        self.times = np.asarray(times, dtype=float)
        self.positions = np.asarray(positions, dtype=float)
        self.velocities = np.asarray(velocities, dtype=float)
        self.accelerations = np.asarray(accelerations, dtype=float)

    def sample(self, t):
        """``(q, qd, qdd)`` at ``t`` (float or ``(N,)``), clamped to ``[0, duration]``."""
        scalar = np.ndim(t) == 0
        if scalar:
            one = self._known_one(float(t))
            if one is not None:
                return one
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        k = np.clip(np.searchsorted(self.times, tt), 0, self.times.size - 1)
        k = np.where((k > 0) & (np.abs(self.times[k - 1] - tt) < np.abs(self.times[k] - tt)),
                     k - 1, k)
        known = np.abs(self.times[k] - tt) <= 1e-9 * max(self.duration, 1.0)
        q = self.positions[k].copy()
        qd = self.velocities[k].copy()
        qdd = self.accelerations[k].copy()
        rest = np.flatnonzero(~known)
        if rest.size:
            lam, lamd, lamdd = self._timing.sample(tt[rest])
            with self._lock:
                q[rest], qd[rest], qdd[rest] = self._path.sample(lam, lamd, lamdd)[:3]
        end = tt >= self.duration
        qd[end] = 0.0
        qdd[end] = 0.0
        if scalar:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def _known_one(self, t):
        """:meth:`sample` at one time that is a checked sample's (a stream's tick), or ``None``.

        The nearest sample and the same tolerance as for an array; a time between the
        samples (``None``) goes through the array path (inverse kinematics at that time).
        """
        times = self.times
        tt = min(max(t, 0.0), self.duration)
        k = min(int(np.searchsorted(times, tt)), times.size - 1)
        if k > 0 and abs(float(times[k - 1]) - tt) < abs(float(times[k]) - tt):
            k -= 1
        if not abs(float(times[k]) - tt) <= 1e-9 * max(self.duration, 1.0):
            return None
        if tt >= self.duration:
            zeros = np.zeros(self.positions.shape[1])
            return self.positions[k].copy(), zeros, zeros.copy()
        return self.positions[k].copy(), self.velocities[k].copy(), \
            self.accelerations[k].copy()


def _check_positions(robot, Q, what):
    lo, up = robot.lower - 1e-9, robot.upper + 1e-9
    bad = np.argwhere((Q < lo) | (Q > up))
    if bad.size:
        k, j = bad[0]
        raise JointLimitError(
            f'{what} takes joint {robot.joint_names[j]} to {Q[k, j]:.4f} rad, outside its '
            f'limits [{robot.lower[j]:.4f}, {robot.upper[j]:.4f}]')
