"""Geometry of the CP paths: line, circle, Hermite and Bezier splines, arc length."""

from hypothesis import given, settings
import hypothesis.strategies as st
import numpy as np
import pytest

from cp_ptp_planner.core.errors import DegenerateGeometryError, InvalidInputError
from cp_ptp_planner.core.paths import (bernstein, bezier_control_points, bezier_point,
                                       BezierSplinePath, CirclePath, estimate_tangents,
                                       hermite_coefficients, HermiteSplinePath, LinePath)

SLIDE_POINTS = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [4.0, 4.0, 0.0]])


def _fd_check(path, n=401):
    """Finite-difference check of dp/ds and d2p/ds2; returns the largest errors."""
    s = np.linspace(0.0, path.length, n)[1:-1]
    h = 1e-5 * max(path.length, 1e-3)
    p, d1, d2 = path.derivatives(s)
    pp = path.positions(s + h)
    pm = path.positions(s - h)
    e1 = np.abs((pp - pm) / (2 * h) - d1).max()
    e2 = np.abs((pp - 2 * p + pm) / h ** 2 - d2).max()
    return e1, e2


def _polyline_length(path, n=200001):
    return float(np.linalg.norm(np.diff(path.positions(np.linspace(0, path.length, n)),
                                        axis=0), axis=1).sum())


def test_line_exact():
    line = LinePath([0.1, 0.2, 0.3], [0.4, -0.2, 0.3])
    assert line.length == pytest.approx(0.5, abs=1e-15)
    p, d1, d2 = line.derivatives(np.array([0.0, 0.25, 0.5, 0.7]))
    np.testing.assert_allclose(p[1], [0.25, 0.0, 0.3], atol=1e-15)
    np.testing.assert_allclose(p[3], [0.4, -0.2, 0.3], atol=1e-15)   # clamped
    np.testing.assert_allclose(d1, np.tile([0.6, -0.8, 0.0], (4, 1)), atol=1e-15)
    assert np.all(d2 == 0.0)


def test_zero_length_line():
    line = LinePath([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert line.length == 0.0
    np.testing.assert_array_equal(line.positions(0.0), [1.0, 2.0, 3.0])


def test_circle_centre_radius_angle_and_via():
    circle = CirclePath([1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [-1.0, 0.0, 0.5])
    np.testing.assert_allclose(circle.center, [0.0, 0.0, 0.5], atol=1e-15)
    assert circle.radius == pytest.approx(1.0, abs=1e-15)
    assert circle.angle == pytest.approx(np.pi, abs=1e-14)
    assert circle.length == pytest.approx(np.pi, abs=1e-14)
    np.testing.assert_allclose(circle.positions(circle.radius * circle.via_angle),
                               [0.0, 1.0, 0.5], atol=1e-14)


def test_circle_above_180_degrees():
    # Via at -y: the arc from +x through -y to +y covers 270 degrees.
    circle = CirclePath([1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0])
    assert np.degrees(circle.angle) == pytest.approx(270.0, abs=1e-12)
    s = np.linspace(0.0, circle.length, 1001)
    p = circle.positions(s)
    np.testing.assert_allclose(np.linalg.norm(p - circle.center, axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(p[-1], [0.0, 1.0, 0.0], atol=1e-14)
    assert np.min(np.linalg.norm(p - [0.0, -1.0, 0.0], axis=1)) < 2e-3
    # It goes the long way: through (-1, 0) as well.
    assert np.min(np.linalg.norm(p - [-1.0, 0.0, 0.0], axis=1)) < 2e-3


def test_circle_general_3d_on_circle_plane_and_derivatives():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b, c = rng.normal(size=(3, 3))
        circle = CirclePath(a, b, c)
        s = np.linspace(0.0, circle.length, 301)
        p = circle.positions(s)
        np.testing.assert_allclose(np.linalg.norm(p - circle.center, axis=1), circle.radius,
                                   rtol=1e-12)
        np.testing.assert_allclose((p - circle.center) @ circle.normal, 0.0, atol=1e-12)
        for q in (a, b, c):   # the centre is equidistant from the three points
            assert np.linalg.norm(q - circle.center) == pytest.approx(circle.radius,
                                                                      rel=1e-12)
        np.testing.assert_allclose(p[0], a, atol=1e-12)
        np.testing.assert_allclose(p[-1], c, atol=1e-12)
        np.testing.assert_allclose(circle.positions(circle.radius * circle.via_angle), b,
                                   atol=1e-12)
        assert 0.0 < circle.via_angle < circle.angle < 2 * np.pi
        e1, e2 = _fd_check(circle)
        assert e1 < 1e-6 and e2 < 1e-3 * max(1.0, 1.0 / circle.radius)


@pytest.mark.parametrize('points, words', [
    (([0, 0, 0], [1, 1, 1], [2, 2, 2]), 'collinear'),
    (([0, 0, 0], [1, 0, 0], [-3, 0, 0]), 'collinear'),
    (([0, 0, 0], [0, 0, 0], [1, 1, 0]), 'coincide'),
    (([0, 0, 0], [1, 1, 0], [1, 1, 0]), 'coincide'),
    (([0, 0, 0], [1, 1, 0], [0, 0, 0]), 'coincide'),
])
def test_circle_degenerate_raises(points, words):
    with pytest.raises(DegenerateGeometryError, match=words):
        CirclePath(*points)


def test_circle_rejects_nan():
    with pytest.raises(InvalidInputError, match='NaN'):
        CirclePath([0, 0, 0], [np.nan, 1, 0], [1, 0, 0])


def test_slide_worked_example_piecewise_cubic():
    v = np.array([1.0, 0.0, 0.0])
    expected = [  # (a3, a2, a1, a0) of p1, p2, p3 from the slide
        ([0, -4], [0, 6], [1, 0], [0, 0]),
        ([0, 2], [0, -3], [1, 0], [1, 2]),
        ([-2, -6], [3, 9], [1, 0], [2, 1]),
    ]
    for k, (a3, a2, a1, a0) in enumerate(expected):
        c0, c1, c2, c3 = hermite_coefficients(SLIDE_POINTS[k], SLIDE_POINTS[k + 1], v, v, 1.0)
        for got, want in ((c3, a3), (c2, a2), (c1, a1), (c0, a0)):
            np.testing.assert_allclose(got[:2], want, atol=1e-15)
    spline = HermiteSplinePath(SLIDE_POINTS, np.tile(v, (4, 1)))
    np.testing.assert_allclose(spline.positions(spline.knots), SLIDE_POINTS, atol=1e-9)
    # p1(0.5) = (0.5, -4/8 + 6/4) = (0.5, 1.0)
    seg, u = spline.parameter_at(np.array([spline.knots[0]]))
    assert seg[0] == 0 and u[0] == 0.0
    np.testing.assert_allclose(spline.parameter_derivative(0, 0.5, 0)[0], [0.5, 1.0, 0.0])
    np.testing.assert_allclose(spline.parameter_derivative(2, 1.0, 1)[0], v, atol=1e-14)


def test_hermite_time_scaled_coefficients():
    c0, c1, c2, c3 = hermite_coefficients([0.0], [1.0], [0.0], [0.0], 2.0)
    t = 2.0
    assert c0 + c1 * t + c2 * t ** 2 + c3 * t ** 3 == pytest.approx(1.0)
    assert c1 + 2 * c2 * t + 3 * c3 * t ** 2 == pytest.approx(0.0, abs=1e-15)


def test_estimated_tangents_from_neighbours():
    m = estimate_tangents(SLIDE_POINTS)
    np.testing.assert_allclose(m[0], [1, 2, 0])
    np.testing.assert_allclose(m[1], [1, 0.5, 0])
    np.testing.assert_allclose(m[2], [1.5, 1, 0])
    np.testing.assert_allclose(m[3], [2, 3, 0])


def _tangent_jumps(spline):
    """Unit tangent and dp/du just left and right of every interior point."""
    jumps = []
    for k in range(1, spline.waypoints.shape[0] - 1):
        left = spline.parameter_derivative(k - 1, 1.0, 1)[0]
        right = spline.parameter_derivative(k, 0.0, 1)[0]
        _, tl, _ = spline.derivatives(np.array([spline.knots[k] - 1e-9]))
        _, tr, _ = spline.derivatives(np.array([spline.knots[k] + 1e-9]))
        jumps.append((np.abs(left - right).max(), np.abs(tl - tr).max()))
    return np.array(jumps)


def test_hermite_passes_points_with_continuous_tangents():
    spline = HermiteSplinePath(SLIDE_POINTS)
    np.testing.assert_allclose(spline.positions(spline.knots), SLIDE_POINTS, atol=1e-9)
    jumps = _tangent_jumps(spline)
    assert jumps[:, 0].max() < 1e-12 and jumps[:, 1].max() < 1e-6
    e1, e2 = _fd_check(spline)
    assert e1 < 1e-6 and e2 < 1e-3


def test_spline_degenerate_inputs():
    with pytest.raises(DegenerateGeometryError, match='points 1 and 2 coincide'):
        HermiteSplinePath([[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 1, 0]])
    with pytest.raises(DegenerateGeometryError, match='coincide'):
        BezierSplinePath([[0, 0, 0], [0, 0, 0]])
    with pytest.raises(DegenerateGeometryError, match='tangent at point 1 is zero'):
        HermiteSplinePath(SLIDE_POINTS, [[1, 0, 0], [0, 0, 0], [1, 0, 0], [1, 0, 0]])
    with pytest.raises(InvalidInputError, match='3 tangents given for 4 points'):
        HermiteSplinePath(SLIDE_POINTS, [[1, 0, 0]] * 3)
    with pytest.raises(InvalidInputError, match='at least 2 points'):
        HermiteSplinePath([[0, 0, 0]])
    with pytest.raises(InvalidInputError, match='tau'):
        BezierSplinePath(SLIDE_POINTS, tau=0.0)
    # Back and forth: P0 = P2 makes the tangent at P1 zero (a cusp).
    with pytest.raises(DegenerateGeometryError, match='zero'):
        HermiteSplinePath([[0, 0, 0], [1, 0, 0], [0, 0, 0]])


def _slide_basis(i, t):
    """The slide's basis: ``C(3, i) t (1 - t)^(3 - i)`` (wrong: ``t`` for ``t^i``)."""
    return [1, 3, 3, 1][i] * t * (1 - t) ** (3 - i)


def _slide_bezier(p, t):
    """The slide's curve: the factor 3 of the P2 term is missing."""
    return p[0] * (1 - t) ** 3 + 3 * p[1] * (1 - t) ** 2 * t + p[2] * (1 - t) * t ** 2 \
        + p[3] * t ** 3


def _partition_error(basis):
    t = np.linspace(0.0, 1.0, 101)
    return np.abs(sum(basis(i, t) for i in range(4)) - 1.0).max()


def _linear_precision_error(curve):
    """A cubic Bezier with control points 0, 1/3, 2/3, 1 is x(t) = t."""
    t = np.linspace(0.0, 1.0, 101)
    return np.abs(curve(np.array([0.0, 1 / 3, 2 / 3, 1.0]), t) - t).max()


def test_bernstein_sums_to_one():
    assert _partition_error(lambda i, t: bernstein(i, 3, t)) < 1e-15
    # The same check fails on the slide's basis:
    assert _partition_error(_slide_basis) > 0.5
    assert bernstein(2, 3, 0.5) == pytest.approx(3 / 8)
    assert bernstein(0, 3, 0.0) == 1.0 and bernstein(3, 3, 1.0) == 1.0


def test_bezier_formula():
    ours = (lambda p, t: bezier_point(p[:, None], t)[:, 0])
    assert _linear_precision_error(ours) < 1e-15
    # The same check fails on the slide's curve:
    assert _linear_precision_error(_slide_bezier) > 0.1


@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 1.0), st.integers(1, 6))
def test_bernstein_partition_of_unity_property(t, n):
    total = sum(bernstein(i, n, t) for i in range(n + 1))
    assert total == pytest.approx(1.0, abs=1e-12)
    assert all(bernstein(i, n, t) >= 0.0 for i in range(n + 1))
    assert bernstein(1, n, t) == pytest.approx(bernstein(n - 1, n, 1.0 - t), abs=1e-15)


@pytest.mark.parametrize('tau', [1.0, 1.3, 0.5])
def test_bezier_chain_rule(tau):
    spline = BezierSplinePath(SLIDE_POINTS, tau=tau)
    ctrl = spline.control_points
    np.testing.assert_allclose(spline.positions(spline.knots), SLIDE_POINTS, atol=1e-9)
    # First and last segment use the chord to their neighbour, scaled by tau.
    np.testing.assert_allclose(3 * (ctrl[0, 1] - ctrl[0, 0]),
                               tau * (SLIDE_POINTS[1] - SLIDE_POINTS[0]), atol=1e-14)
    np.testing.assert_allclose(3 * (ctrl[-1, 3] - ctrl[-1, 2]),
                               tau * (SLIDE_POINTS[3] - SLIDE_POINTS[2]), atol=1e-14)
    # Interior: both sides share tau * (P_{k+1} - P_{k-1}) / 2, the same rule in x and y.
    for k in (1, 2):
        d = tau * 0.5 * (SLIDE_POINTS[k + 1] - SLIDE_POINTS[k - 1])
        np.testing.assert_allclose(3 * (ctrl[k - 1, 3] - ctrl[k - 1, 2]), d, atol=1e-14)
        np.testing.assert_allclose(3 * (ctrl[k, 1] - ctrl[k, 0]), d, atol=1e-14)
    jumps = _tangent_jumps(spline)
    assert jumps[:, 0].max() < 1e-12 and jumps[:, 1].max() < 1e-6


def test_bezier_tau_one_equals_catmull_rom_hermite():
    bez = BezierSplinePath(SLIDE_POINTS, tau=1.0)
    her = HermiteSplinePath(SLIDE_POINTS)
    s = np.linspace(0.0, her.length, 101)
    assert bez.length == pytest.approx(her.length, rel=1e-12)
    np.testing.assert_allclose(bez.positions(s), her.positions(s), atol=1e-9)
    # A larger tau gives a different (wider) curve through the same points.
    wide = BezierSplinePath(SLIDE_POINTS, tau=1.3)
    assert wide.length > bez.length


def test_slide_supporting_points_are_not_tangent_continuous():
    """The slide's P1/P2 rule breaks tangent continuity; ours does not."""
    p = SLIDE_POINTS[:, :2]
    tau = 1.0

    def slide_segment(k):
        prev = p[k - 1] if k > 0 else p[k]
        nxt = p[k + 2] if k + 2 < len(p) else p[k + 1]
        p0, p3 = p[k], p[k + 1]
        p1 = np.array([p0[0] + tau * (p0[0] - prev[0]), p0[1] + tau * (p3[1] - p0[1])])
        p2 = np.array([p3[0] + tau * (p3[0] - nxt[0]), p3[1] + tau * (p0[1] - p3[1])])
        return p0, p1, p2, p3

    def direction_jump(segments):
        out = []
        for a, b in zip(segments[:-1], segments[1:]):
            t_in = (a[3] - a[2]) / np.linalg.norm(a[3] - a[2])
            t_out = (b[1] - b[0]) / np.linalg.norm(b[1] - b[0])
            out.append(np.linalg.norm(t_in - t_out))
        return max(out)

    ours = bezier_control_points(SLIDE_POINTS, tau)[:, :, :2]
    assert direction_jump(list(ours)) < 1e-12
    assert direction_jump([slide_segment(k) for k in range(3)]) > 0.1


@pytest.mark.parametrize('make', [lambda: HermiteSplinePath(SLIDE_POINTS),
                                  lambda: BezierSplinePath(SLIDE_POINTS, tau=1.3)])
def test_arc_length_accuracy(make):
    spline = make()
    # Quadrature against a dense polyline (its error is ~L h^2 kappa / 24 < 1e-9 here).
    assert spline.length == pytest.approx(_polyline_length(spline), rel=1e-9)
    # Inversion: s -> u -> s round trip, and unit speed along s.
    s = np.linspace(0.0, spline.length, 2001)
    seg, u = spline.parameter_at(s)
    back = spline.knots[seg] + spline._arc_within(seg, u)
    assert np.abs(back - s).max() < 1e-10
    p, d1, _ = spline.derivatives(s)
    np.testing.assert_allclose(np.linalg.norm(d1, axis=1), 1.0, atol=1e-12)
    chords = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert np.abs(chords - s[1]).max() < 1e-4 * s[1]
    e1, e2 = _fd_check(spline)
    assert e1 < 1e-6 and e2 < 1e-3


def test_straight_hermite_has_exact_length():
    pts = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.3, 0.0, 0.0]])
    spline = HermiteSplinePath(pts, [[0.1, 0, 0], [0.15, 0, 0], [0.2, 0, 0]])
    assert spline.length == pytest.approx(0.3, abs=1e-14)
    np.testing.assert_allclose(spline.positions(np.array([0.05, 0.2])),
                               [[0.05, 0, 0], [0.2, 0, 0]], atol=1e-12)


_coord = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(_coord, _coord, _coord), min_size=2, max_size=6),
       st.sampled_from(['hermite', 'bezier']), st.floats(0.5, 2.0))
def test_spline_property_passes_points_continuously(points, kind, tau):
    pts = np.array(points)
    if np.min(np.linalg.norm(np.diff(pts, axis=0), axis=1)) < 1e-2:
        return
    try:
        spline = (HermiteSplinePath(pts) if kind == 'hermite'
                  else BezierSplinePath(pts, tau=tau))
    except DegenerateGeometryError as err:     # back-and-forth points: a cusp
        assert 'zero' in str(err) or 'cusp' in str(err)
        return
    # Exactly, not to a tolerance: a CP motion through these points ends at its goal.
    np.testing.assert_array_equal(spline.positions(spline.knots), pts)
    np.testing.assert_array_equal(spline.positions(0.0), pts[0])
    np.testing.assert_array_equal(spline.positions(spline.length), pts[-1])
    if pts.shape[0] > 2:
        assert _tangent_jumps(spline)[:, 0].max() < 1e-9
    assert spline.length >= np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() - 1e-9


@pytest.mark.parametrize('make', [lambda: HermiteSplinePath(SLIDE_POINTS),
                                  lambda: BezierSplinePath(SLIDE_POINTS, tau=1.3)])
def test_arc_within_matches_the_speed_integrated_from_the_derivative_vectors(make):
    spline = make()
    # The inversion's speed comes from the quartic |p'(u)|^2; integrate |p'(u)| of the
    # derivative vectors instead (dense trapezoid rule) and compare at many parameters.
    k_count = spline.segment_lengths.size
    u = np.linspace(0.0, 1.0, 40001)
    for k in range(k_count):
        speed = np.linalg.norm(spline.parameter_derivative(np.full(u.size, k), u), axis=1)
        dense = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))])
        pick = np.append(np.arange(0, u.size - 1, 997), u.size - 1)
        ours = spline._arc_within(np.full(pick.size, k), u[pick])
        np.testing.assert_allclose(ours, dense[pick], atol=1e-9 * spline.length)
        assert ours[-1] == pytest.approx(spline.segment_lengths[k], rel=1e-13)


def test_end_positions_are_the_path_ends_and_shared():
    spline = HermiteSplinePath(SLIDE_POINTS)
    start, end = spline.end_positions()
    np.testing.assert_allclose(start, SLIDE_POINTS[0], atol=1e-15)
    np.testing.assert_allclose(end, spline.positions(spline.length), atol=0.0)
    assert spline.end_positions()[0] is start
    with pytest.raises(ValueError):
        start[0] = 1.0


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 6), st.integers(2, 70), st.integers(0, 2 ** 32 - 1))
def test_row_searchsorted_is_numpys_searchsorted_row_by_row(rows, width, seed):
    from cp_ptp_planner.core.paths import _row_searchsorted
    rng = np.random.default_rng(seed)
    table = np.cumsum(rng.uniform(0.0, 1.0, (rows, width)), axis=1)
    table[:, 0] = 0.0
    seg = rng.integers(0, rows, 300)
    values = rng.uniform(-0.5, table[seg, -1] + 0.5)
    # Exactly on entries too (searchsorted 'right': the entry itself).
    values[:50] = table[seg[:50], rng.integers(0, width, 50)]
    expected = [np.searchsorted(table[k], v, side='right') - 1 for k, v in zip(seg, values)]
    np.testing.assert_array_equal(_row_searchsorted(table, seg, values), expected)


@pytest.mark.parametrize('rows', [1, 3, 16, 17, 40])
def test_row_searchsorted_agrees_with_numpy(rows):
    # The compiled binary search of each value in its own row must be numpy's
    # searchsorted of that row, for few and many rows (NaN: -1).
    from cp_ptp_planner.core import paths
    rng = np.random.default_rng(rows)
    table = np.cumsum(rng.uniform(0.0, 1.0, (rows, 65)), axis=1)
    table[:, 0] = 0.0
    seg = rng.integers(0, rows, 500)
    values = rng.uniform(-0.5, table[seg, -1] + 0.5)
    values[:60] = table[seg[:60], rng.integers(0, 65, 60)]
    values[60] = np.nan
    expected = [np.searchsorted(table[k], v, side='right') - 1 for k, v in zip(seg, values)]
    expected[60] = -1
    np.testing.assert_array_equal(paths._row_searchsorted(table, seg, values), expected)


@pytest.mark.parametrize('bench', [False, True])
@pytest.mark.parametrize('kind', [HermiteSplinePath, BezierSplinePath])
def test_parameter_at_meets_its_tolerance_in_few_newton_steps(kind, bench):
    # The cubic Hermite start of the arc-length inversion: the round trip meets the
    # 1e-14 L tolerance; on the spline of bench/cartesian.py after one Newton step (two
    # arc-length evaluations, where a linear start needs three), on the more curved
    # slide example after two.
    points = np.array([[0.0, 0.0, 0.0], [0.05, 0.1, 0.05], [-0.05, 0.2, 0.0],
                       [-0.1, 0.1, -0.1]]) if bench else SLIDE_POINTS
    spline = kind(points)
    s = np.linspace(0.0, spline.length, 3001)
    seg, u, evaluations = spline._parameter_at(s)
    assert evaluations == (2 if bench else 3)
    np.testing.assert_array_equal(spline.parameter_at(s)[1], u)
    back = spline.knots[seg] + spline._arc_within(seg, u)
    assert np.abs(back - s).max() <= 1e-14 * spline.length
