"""Geometric TCP paths parametrised by arc length: line, circular arc, cubic splines.

Every path maps the arc length ``s`` (metres, ``0 <= s <= length``) to a position and
offers its first and second derivatives with respect to ``s``, vectorised over ``s``:

- :class:`LinePath`: a straight segment, exact;
- :class:`CirclePath`: the arc through start, via and goal (centre from the perpendicular
  bisectors, auxiliary frame ``XYZ_Z`` as in the lecture), exact, arcs above 180 degrees
  included;
- :class:`HermiteSplinePath`: piecewise cubic Hermite through the points with given or
  estimated tangents (lecture's "piecewise interpolation");
- :class:`BezierSplinePath`: a chain of cubic Bezier segments through the points, tangent
  continuous, evaluated with the Bernstein basis (both differ from the lecture, see
  doc/errata.md, "Bernstein basis" and "Supporting points of Bezier splines").

Splines are polynomials in a segment parameter ``u`` in ``[0, 1]`` per segment; their
arc length is computed by Gauss-Legendre quadrature (8 nodes on each of 64 sub-intervals
per segment) and inverted by a safeguarded Newton iteration (bisection bracket from the
lookup table, started from its cubic Hermite interpolant), so ``s`` is metres along the
curve.  The arc length and its inverse are accurate to about 1e-10 of the segment length
(see ``test/test_core_paths.py``).
"""

from math import comb

import numpy as np

from cp_ptp_planner.core import path_kernels
from cp_ptp_planner.core.errors import DegenerateGeometryError, InvalidInputError

#: A line shorter than this (rounding noise) has length 0, metres.
ZERO_LENGTH = 1e-12
#: Distance under which two points count as coincident, metres.
COINCIDENT_TOLERANCE = 1e-9
#: ``|sin|`` of the angle at the start under which three CIRC points count as collinear.
COLLINEAR_TOLERANCE = 1e-7

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)
_SUBINTERVALS = 64
_NEWTON_ITERATIONS = 8


def _as_points(points, name, minimum):
    arr = np.asarray(points, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InvalidInputError(f'{name} must be an (N, 3) array of positions, '
                                f'got shape {arr.shape}')
    if arr.shape[0] < minimum:
        raise InvalidInputError(f'{name} needs at least {minimum} points, got {arr.shape[0]}')
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise InvalidInputError(f'{name}: point {bad} contains NaN or Inf')
    return arr


def _as_point(p, name):
    arr = np.asarray(p, dtype=float)
    if arr.shape != (3,):
        raise InvalidInputError(f'{name} must be a 3-vector (x, y, z), got shape {arr.shape}')
    return _as_points(arr[None], name, 1)[0]


def bernstein(i, n, t):
    """Bernstein basis polynomial ``B_i^n(t) = C(n, i) t^i (1 - t)^(n - i)`` (eq. 10.9).

    The lecture's cubic version drops ``t^i``; this is the correct one (doc/errata.md).

    :param i: index, ``0 <= i <= n``.
    :param n: degree.
    :param t: float or array in ``[0, 1]``.
    :returns: the basis value(s), same shape as ``t``.
    """
    t = np.asarray(t, dtype=float)
    return comb(n, i) * t ** i * (1.0 - t) ** (n - i)


def bezier_point(control, t):
    """Evaluate a Bezier curve with the Bernstein basis, ``sum_i B_i^n(t) P_i`` (eq. 10.8).

    For a cubic this is ``P0 (1-t)^3 + 3 P1 (1-t)^2 t + 3 P2 (1-t) t^2 + P3 t^3``, the
    correct form of the lecture's, which misses the factor 3 of ``P2`` (doc/errata.md).

    :param control: ``(n + 1, d)`` control points.
    :param t: ``(N,)`` parameters in ``[0, 1]`` (or a float).
    :returns: ``(N, d)`` points (``(d,)`` for a float ``t``).
    """
    control = np.asarray(control, dtype=float)
    n = control.shape[0] - 1
    tt = np.atleast_1d(np.asarray(t, dtype=float))
    basis = np.stack([bernstein(i, n, tt) for i in range(n + 1)], axis=1)
    out = basis @ control
    return out[0] if np.ndim(t) == 0 else out


class Path:
    """Base class: a curve in R^3 parametrised by its arc length ``s`` in metres.

    Subclasses set ``length``, ``waypoints`` and ``knots`` (arc length at each waypoint
    that the orientation is interpolated between) and implement :meth:`derivatives`.
    """

    kind = 'path'
    length = 0.0
    waypoints = np.zeros((0, 3))
    knots = np.zeros(0)

    def _clip(self, s):
        return _clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)

    def positions(self, s):
        """Positions at arc lengths ``s`` (clamped to ``[0, length]``).

        :param s: float or ``(N,)`` array, metres.
        :returns: ``(N, 3)`` array (``(3,)`` for a float).
        """
        p = self.derivatives(s)[0]
        return p[0] if np.ndim(s) == 0 else p

    def derivatives(self, s):
        """Position, unit tangent ``dp/ds`` and curvature vector ``d2p/ds2`` at ``s``.

        :param s: float or ``(N,)`` array, metres, clamped to ``[0, length]``.
        :returns: three ``(N, 3)`` arrays.
        """
        raise NotImplementedError

    def end_positions(self):
        """Positions at the start and the end of the path, worked out once per path.

        :returns: ``(start (3,), end (3,))`` (read-only copies shared by all callers).
        """
        ends = self.__dict__.get('_ends')
        if ends is None:
            ends = (np.array(self.positions(0.0)), np.array(self.positions(self.length)))
            for p in ends:
                p.flags.writeable = False
            self._ends = ends
        return ends

    def segment_at(self, s):
        """Segment index and arc-length fraction within it, for orientation interpolation.

        :param s: ``(N,)`` arc lengths.
        :returns: ``(index (N,) int, fraction (N,) in [0, 1])``; segment ``k`` runs from
            ``waypoints[k]`` to ``waypoints[k + 1]`` of the orientation key poses.
        """
        s = self._clip(s)
        knots = self.knots
        if knots.size < 2 or self.length <= 0.0:
            return np.zeros(s.size, dtype=int), np.zeros(s.size)
        k = _clip(np.searchsorted(knots, s, side='right') - 1, 0, knots.size - 2)
        span = knots[k + 1] - knots[k]
        frac = np.where(span > 0.0, (s - knots[k]) / np.where(span > 0.0, span, 1.0), 1.0)
        return k, _clip(frac, 0.0, 1.0)


class LinePath(Path):
    """Straight segment from ``start`` to ``goal``: ``p(s) = p_start + s u``.

    A zero-length line (start == goal, or closer than ``zero_length``) is allowed: it is
    the zero or pure-rotation motion, and stays at ``start``.

    :param start: ``(3,)`` start position, metres.
    :param goal: ``(3,)`` goal position, metres.
    :param zero_length: a line shorter than this has length 0 (m; default ``ZERO_LENGTH``,
        rounding noise; the planner passes its IK position tolerance).
    """

    kind = 'line'

    def __init__(self, start, goal, zero_length=ZERO_LENGTH):
        self.start = _as_point(start, 'line start')
        self.goal = _as_point(goal, 'line goal')
        delta = self.goal - self.start
        self.length = float(np.linalg.norm(delta))
        if self.length < zero_length:
            self.length = 0.0
        self.direction = delta / self.length if self.length > 0.0 else np.zeros(3)
        self.waypoints = np.stack([self.start, self.goal])
        self.knots = np.array([0.0, self.length])

    def derivatives(self, s):
        """See :meth:`Path.derivatives` (exact)."""
        s = self._clip(s)
        p = self.start + s[:, None] * self.direction
        d1 = np.broadcast_to(self.direction, p.shape).copy()
        return p, d1, np.zeros_like(p)


class CirclePath(Path):
    """Circular arc from ``start`` through ``via`` to ``goal``.

    The centre ``M`` is the intersection of the perpendicular bisectors of the chords (the
    circumcentre of the triangle).  The auxiliary frame ``XYZ_Z`` has its origin in ``M``,
    ``X_Z`` towards the start, ``Z_Z`` the plane normal oriented so that the motion is a
    positive rotation about it, and ``Y_Z = Z_Z x X_Z``.  With ``phi = s / r`` the position
    is ``M + R_Z (r cos(phi), r sin(phi), 0)``.  The arc angle ``angle`` lies in
    ``(0, 2 pi)``: arcs above 180 degrees are fine.

    :param start: ``(3,)`` start position.
    :param via: ``(3,)`` intermediate point that the arc passes.
    :param goal: ``(3,)`` goal position.
    :raises DegenerateGeometryError: two points coincide or the three are collinear.
    """

    kind = 'circle'

    def __init__(self, start, via, goal):
        p0 = _as_point(start, 'circle start')
        ph = _as_point(via, 'circle via point')
        p1 = _as_point(goal, 'circle goal')
        for (na, a), (nb, b) in (((('start', p0), ('via point', ph))),
                                 ((('via point', ph), ('goal', p1))),
                                 ((('start', p0), ('goal', p1)))):
            if np.linalg.norm(a - b) < COINCIDENT_TOLERANCE:
                raise DegenerateGeometryError(
                    f'CIRC: the {na} {a.tolist()} and the {nb} {b.tolist()} coincide; '
                    'a circle needs three distinct points (use LIN for a straight motion)')
        a = ph - p0
        b = p1 - p0
        n = np.cross(a, b)
        n_norm = np.linalg.norm(n)
        if n_norm < COLLINEAR_TOLERANCE * np.linalg.norm(a) * np.linalg.norm(b):
            raise DegenerateGeometryError(
                f'CIRC: start {p0.tolist()}, via point {ph.tolist()} and goal {p1.tolist()} '
                'are collinear, so they define no circle; move the via point off the line '
                '(or use LIN)')
        # Intersection of the perpendicular bisectors of p0-ph and p0-p1 in their plane.
        center = p0 + (np.dot(a, a) * np.cross(b, n) + np.dot(b, b) * np.cross(n, a)) \
            / (2.0 * n_norm ** 2)
        self.start, self.via, self.goal = p0, ph, p1
        self.center = center
        self.radius = float(np.linalg.norm(p0 - center))
        x_axis = (p0 - center) / self.radius
        z_axis = n / n_norm
        y_axis = np.cross(z_axis, x_axis)
        #: Rotation of the auxiliary frame XYZ_Z in the base frame (columns X_Z, Y_Z, Z_Z).
        self.frame = np.column_stack([x_axis, y_axis, z_axis])
        self.normal = z_axis

        def angle_of(p):
            local = self.frame.T @ (p - center)
            return float(np.mod(np.arctan2(local[1], local[0]), 2.0 * np.pi))

        self.angle = angle_of(p1)
        self.via_angle = angle_of(ph)
        self.length = self.radius * self.angle
        self.waypoints = np.stack([p0, ph, p1])
        self.knots = np.array([0.0, self.length])

    def derivatives(self, s):
        """See :meth:`Path.derivatives` (exact)."""
        phi = self._clip(s) / self.radius
        c, sn = np.cos(phi)[:, None], np.sin(phi)[:, None]
        x, y = self.frame[:, 0], self.frame[:, 1]
        p = self.center + self.radius * (c * x + sn * y)
        d1 = -sn * x + c * y
        d2 = -(c * x + sn * y) / self.radius
        return p, d1, d2


class _CubicSplinePath(Path):
    """Chain of cubic polynomial segments, ``u`` in ``[0, 1]`` each, with arc length.

    Subclasses provide ``self._coeffs``: ``(K, 4, 3)`` power-basis coefficients
    ``p_k(u) = c0 + c1 u + c2 u^2 + c3 u^3`` (the Bezier subclass evaluates positions with
    the Bernstein basis and keeps these only for derivatives and quadrature).
    """

    def _setup_arc_length(self):
        k_count = self._coeffs.shape[0]
        edges = np.linspace(0.0, 1.0, _SUBINTERVALS + 1)
        # Gauss-Legendre on every sub-interval of every segment.
        half = 0.5 * (edges[1:] - edges[:-1])
        mid = 0.5 * (edges[1:] + edges[:-1])
        nodes = mid[:, None] + half[:, None] * _GL_NODES[None, :]          # (S, 8)
        seg = np.repeat(np.arange(k_count), nodes.size)
        speed = self._speed(seg, np.tile(nodes.ravel(), k_count))
        sub = (speed.reshape(k_count, _SUBINTERVALS, -1) * _GL_WEIGHTS).sum(axis=2) * half
        table = np.concatenate([np.zeros((k_count, 1)), np.cumsum(sub, axis=1)], axis=1)
        self._u_table = edges
        self._s_table = table                                            # (K, S + 1)
        self.segment_lengths = table[:, -1].copy()
        self.knots = np.concatenate([[0.0], np.cumsum(self.segment_lengths)])
        self.length = float(self.knots[-1])
        self._speed_sq = _speed_squared_coefficients(self._coeffs)       # (K, 5)
        # |p'| at the table's edges: the slopes du/ds = 1 / |p'| of parameter_at's start.
        self._speed_table = np.ascontiguousarray(np.sqrt(np.maximum(
            _quartic(self._speed_sq, np.broadcast_to(edges, (k_count, edges.size))), 0.0)))
        # The arrays the compiled arc-length inversion takes (C-contiguous).
        self._s_table = np.ascontiguousarray(table)
        self._speed_sq = np.ascontiguousarray(self._speed_sq)
        self._coeffs = np.ascontiguousarray(self._coeffs, dtype=float)
        self.waypoints = np.ascontiguousarray(self.waypoints, dtype=float)

    def _poly(self, seg, u, order, c=None):
        if c is None:
            c = self._coeffs[seg]                                        # (N, 4, 3)
        u = u[:, None]
        if order == 0:
            return c[:, 0] + u * (c[:, 1] + u * (c[:, 2] + u * c[:, 3]))
        if order == 1:
            return c[:, 1] + u * (2.0 * c[:, 2] + 3.0 * u * c[:, 3])
        return 2.0 * c[:, 2] + 6.0 * u * c[:, 3]

    def _speed(self, seg, u):
        return np.linalg.norm(self._poly(seg, u, 1), axis=1)

    def _arc_within(self, seg, u):
        """Arc length from the start of segment ``seg`` to parameter ``u`` (``(N,)`` each).

        The table's entry at the sub-interval holding ``u``, plus Gauss-Legendre (8 nodes)
        from that sub-interval's start to ``u``, the speed ``|p'|`` from the quartic
        ``|p'(u)|^2`` of each segment; compiled
        (:func:`~cp_ptp_planner.core.path_kernels.arc_lengths`, the function the inversion
        uses).
        """
        seg = np.ascontiguousarray(seg, dtype=np.int64)
        u = np.ascontiguousarray(u, dtype=float)
        out = np.empty(u.size)
        path_kernels.arc_lengths(seg, u, self._speed_sq, self._u_table, self._s_table,
                                 _GL_NODES, _GL_WEIGHTS, out)
        return out

    def parameter_at(self, s):
        """Segment index and segment parameter ``u`` of arc lengths ``s``.

        Lookup-table bracket, a start from the cubic Hermite interpolant of ``u(s)`` on it
        (the table's arc lengths and the slopes ``du/ds = 1 / |p'|`` at its ends: one
        Newton step less than a linear start), then Newton on ``S_k(u) - s`` with
        ``dS/du = |p'(u)|``, each step clipped into the bracket (bisection when it would
        leave it), until ``|S_k(u) - s| <= 1e-14`` times the path length. One compiled
        loop over the samples
        (:func:`~cp_ptp_planner.core.path_kernels.spline_parameters`).

        :param s: ``(N,)`` arc lengths, metres.
        :returns: ``(seg (N,) int, u (N,))``.
        """
        seg, u, _ = self._parameter_at(s)
        return seg, u

    def _parameter_at(self, s):
        """:meth:`parameter_at`, and the number of arc-length evaluations it took."""
        s = np.ascontiguousarray(self._clip(s))
        seg = np.empty(s.size, dtype=np.int64)
        u = np.empty(s.size)
        evaluations = path_kernels.spline_parameters(
            s, self.knots, self.segment_lengths, self._s_table, self._u_table,
            self._speed_table, self._speed_sq, _GL_NODES, _GL_WEIGHTS, self.length,
            _NEWTON_ITERATIONS, seg, u)
        return seg, u, evaluations

    def derivatives(self, s):
        """See :meth:`Path.derivatives`: ``dp/ds = p'/|p'|``, ``d2p/ds2 = p''_perp/|p'|^2``.

        Compiled (:func:`~cp_ptp_planner.core.path_kernels.spline_derivatives`); the
        points of a Bezier spline from the Bernstein basis of its control points.
        """
        seg, u = self.parameter_at(s)
        n = u.size
        p, tangent, curvature = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        bezier = self.kind == 'bezier'
        control = self.control_points if bezier else self._coeffs
        path_kernels.spline_derivatives(seg, u, self._coeffs, self.waypoints, control, bezier,
                                        p, tangent, curvature)
        return p, tangent, curvature

    def parameter_derivative(self, seg, u, order=1):
        """Return ``d^order p / du^order`` of segment ``seg`` at ``u`` (order 0..2)."""
        return self._poly(np.atleast_1d(seg), np.atleast_1d(np.asarray(u, dtype=float)),
                          order)


def _speed_squared_coefficients(c):
    """Coefficients ``e_0..e_4`` of ``|p'(u)|^2 = sum_i e_i u^i`` of cubic segments.

    :param c: ``(K, 4, 3)`` power-basis coefficients (``p' = c1 + 2 c2 u + 3 c3 u^2``).
    :returns: ``(K, 5)`` array.
    """
    b1, b2, b3 = c[:, 1], 2.0 * c[:, 2], 3.0 * c[:, 3]

    def dot(x, y):
        return np.sum(x * y, axis=1)
    return np.stack([dot(b1, b1), 2.0 * dot(b1, b2), dot(b2, b2) + 2.0 * dot(b1, b3),
                     2.0 * dot(b2, b3), dot(b3, b3)], axis=1)


def _quartic(e, x):
    """``sum_i e[:, i] x^i`` (Horner) for ``(N, 5)`` coefficients and ``(N, M)`` values."""
    y = e[:, 4, None] * x + e[:, 3, None]
    y = y * x + e[:, 2, None]
    y = y * x + e[:, 1, None]
    return y * x + e[:, 0, None]


def _row_searchsorted(table, seg, values):
    """``searchsorted(table[seg[i]], values[i], 'right') - 1`` for every ``i`` (NaN: -1).

    A binary search of each value in its own row, compiled
    (:func:`~cp_ptp_planner.core.path_kernels.row_searchsorted`: the search the arc-length
    inversion uses).
    """
    values = np.ascontiguousarray(values, dtype=float)
    out = np.empty(values.size, dtype=np.int64)
    path_kernels.row_searchsorted(np.ascontiguousarray(table, dtype=float),
                                  np.ascontiguousarray(seg, dtype=np.int64), values, out)
    return out


def _clip(x, low, high):
    """``np.clip(x, low, high)``'s values (NaN stays NaN) without its Python-level wrapper."""
    return np.minimum(np.maximum(x, low), high)


def _check_distinct(points, what):
    gaps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    bad = np.flatnonzero(gaps < COINCIDENT_TOLERANCE)
    if bad.size:
        i = int(bad[0])
        raise DegenerateGeometryError(
            f'{what}: points {i} and {i + 1} coincide at {points[i].tolist()}; '
            'remove the duplicate point')


def estimate_tangents(points):
    """Tangents from the neighbours (Catmull-Rom rule, per unit segment parameter).

    Interior points: ``m_i = (P_{i+1} - P_{i-1}) / 2``; the first and last point use the
    chord to their neighbour: ``m_0 = P_1 - P_0``, ``m_n = P_n - P_{n-1}``.

    :param points: ``(n + 1, d)`` points, ``n >= 1``.
    :returns: ``(n + 1, d)`` tangents.
    """
    points = np.asarray(points, dtype=float)
    m = np.empty_like(points)
    m[0] = points[1] - points[0]
    m[-1] = points[-1] - points[-2]
    if points.shape[0] > 2:
        m[1:-1] = 0.5 * (points[2:] - points[:-2])
    return m


def hermite_coefficients(p_start, p_target, v_start, v_target, t_e=1.0):
    """Cubic coefficients ``a0..a3`` of the lecture's piecewise interpolation.

    ``p(t) = a3 t^3 + a2 t^2 + a1 t + a0`` with ``p(0) = p_start``, ``p(t_e) = p_target``,
    ``p'(0) = v_start``, ``p'(t_e) = v_target``.

    :returns: ``(a0, a1, a2, a3)`` arrays.
    """
    p0, p1 = np.asarray(p_start, dtype=float), np.asarray(p_target, dtype=float)
    v0, v1 = np.asarray(v_start, dtype=float), np.asarray(v_target, dtype=float)
    a2 = 3.0 / t_e ** 2 * (p1 - p0) - (v1 + 2.0 * v0) / t_e
    a3 = -2.0 / t_e ** 3 * (p1 - p0) + (v1 + v0) / t_e ** 2
    return p0, v0, a2, a3


class HermiteSplinePath(_CubicSplinePath):
    """Piecewise cubic Hermite spline through ``points``.

    Segment ``k`` runs from ``P_k`` to ``P_{k+1}`` over the segment parameter ``u`` in
    ``[0, 1]`` (the lecture's ``t_e = 1``); ``tangents[k]`` is ``dp/du`` at ``P_k``.  Without
    tangents they are estimated from the neighbours (:func:`estimate_tangents`).  The
    curve passes every point and its tangent is continuous (the same ``dp/du`` on both
    sides of every point).

    :param points: ``(n + 1, 3)`` positions, ``n >= 1``, consecutive points distinct.
    :param tangents: optional ``(n + 1, 3)`` non-zero tangents.
    :raises DegenerateGeometryError: duplicate consecutive points or a zero tangent.
    """

    kind = 'hermite'

    def __init__(self, points, tangents=None):
        pts = _as_points(points, 'spline points', 2)
        _check_distinct(pts, 'spline')
        if tangents is None:
            tan = estimate_tangents(pts)
        else:
            tan = _as_points(tangents, 'spline tangents', 2)
            if tan.shape != pts.shape:
                raise InvalidInputError(f'spline: {tan.shape[0]} tangents given for '
                                        f'{pts.shape[0]} points; give one per point')
        zero = np.flatnonzero(np.linalg.norm(tan, axis=1) < COINCIDENT_TOLERANCE)
        if zero.size:
            raise DegenerateGeometryError(
                f'spline: the tangent at point {int(zero[0])} is zero, which makes a corner '
                'there; give a non-zero tangent (or split the motion into LIN segments)')
        self.waypoints = pts
        self.tangents = tan
        coeffs = [np.stack(hermite_coefficients(pts[k], pts[k + 1], tan[k], tan[k + 1]))
                  for k in range(pts.shape[0] - 1)]
        self._coeffs = np.stack(coeffs)
        self._setup_arc_length()
        self._check_regular()

    def _check_regular(self):
        u = np.linspace(0.0, 1.0, 65)
        for k in range(self._coeffs.shape[0]):
            speed = self._speed(np.full(u.size, k), u)
            if np.min(speed) < 1e-9 * max(self.segment_lengths[k], 1e-12):
                raise DegenerateGeometryError(
                    f'spline: segment {k} (points {k} to {k + 1}) has a cusp (its velocity '
                    'vanishes); change the tangents or the points')


def bezier_control_points(points, tau=1.0):
    """Control points of a tangent-continuous chain of cubic Bezier segments.

    The lecture's rule differs between x and y; this one does not (doc/errata.md,
    "Supporting points of Bezier splines").

    The rule (one for every coordinate): the tangent at each point is
    ``d_i = (P_{i+1} - P_{i-1}) / 2`` (the mean of the chords to both neighbours), the
    first and last point use the chord to their only neighbour (``d_0 = P_1 - P_0``,
    ``d_n = P_n - P_{n-1}``), and segment ``k`` gets the supporting points::

        P1 = P_k     + tau / 3 * d_k
        P2 = P_{k+1} - tau / 3 * d_{k+1}

    so that the segment leaves ``P_k`` with derivative ``tau * d_k`` and the next one
    leaves ``P_{k+1}`` with the derivative the previous one arrived with: tangent
    continuous at every junction.  ``tau`` scales the tangent length (``tau = 1`` is the
    Catmull-Rom spline; larger values round the corners wider).

    :param points: ``(n + 1, 3)`` positions.
    :param tau: tangent scale, ``> 0``.
    :returns: ``(n, 4, 3)`` control points per segment.
    """
    pts = np.asarray(points, dtype=float)
    d = estimate_tangents(pts)
    p1 = pts[:-1] + tau / 3.0 * d[:-1]
    p2 = pts[1:] - tau / 3.0 * d[1:]
    return np.stack([pts[:-1], p1, p2, pts[1:]], axis=1)


class BezierSplinePath(_CubicSplinePath):
    """Chain of cubic Bezier segments through ``points`` (see :func:`bezier_control_points`).

    Positions are evaluated with the Bernstein basis (:func:`bezier_point`); derivatives
    use the equivalent power-basis coefficients.

    :param points: ``(n + 1, 3)`` positions, ``n >= 1``, consecutive points distinct.
    :param tau: tangent scale, finite and ``> 0``.
    :raises DegenerateGeometryError: duplicate consecutive points or a cusp.
    """

    kind = 'bezier'

    def __init__(self, points, tau=1.0):
        pts = _as_points(points, 'spline points', 2)
        _check_distinct(pts, 'spline')
        if not np.isfinite(tau) or tau <= 0.0:
            raise InvalidInputError(f'spline tau must be a finite number > 0, got {tau}')
        self.waypoints = pts
        self.tau = float(tau)
        self.control_points = np.ascontiguousarray(bezier_control_points(pts, tau))
        b = self.control_points
        # Power basis of P0 (1-u)^3 + 3 P1 (1-u)^2 u + 3 P2 (1-u) u^2 + P3 u^3.
        c0 = b[:, 0]
        c1 = 3.0 * (b[:, 1] - b[:, 0])
        c2 = 3.0 * (b[:, 0] - 2.0 * b[:, 1] + b[:, 2])
        c3 = b[:, 3] - b[:, 0] + 3.0 * (b[:, 1] - b[:, 2])
        self._coeffs = np.stack([c0, c1, c2, c3], axis=1)
        self._setup_arc_length()
        HermiteSplinePath._check_regular(self)
