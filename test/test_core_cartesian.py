"""Cartesian motion along paths: profiles, orientation synchronisation, re-timing."""

from hypothesis import given, settings
import hypothesis.strategies as st
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner.core.cartesian import (CartesianLimits, plan_circ, plan_lin, plan_spline,
                                           rotation_vector)
from cp_ptp_planner.core.errors import DegenerateGeometryError, InvalidInputError
from cp_ptp_planner.core.profiles import make_profile

LIMITS = CartesianLimits(0.5, 2.0, 1.0, 4.0)
TOL = 1e-9


def _pose(rpy, xyz):
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz, dtype=float))


A = _pose((0.1, 0.2, 0.3), (0.4, 0.1, 0.3))
B = _pose((0.5, -0.2, 1.3), (0.2, 0.4, 0.5))


def _angle(R1, R2):
    return float(np.linalg.norm(rotation_vector(R1.T @ R2)))


def test_limits_validated():
    with pytest.raises(InvalidInputError, match='max_angular_velocity'):
        CartesianLimits(0.5, 1.0, 0.0, 1.0)
    with pytest.raises(InvalidInputError, match='max_velocity'):
        CartesianLimits(float('nan'), 1.0, 1.0, 1.0)
    with pytest.raises(InvalidInputError, match='max_acceleration'):
        CartesianLimits(1.0, 'fast', 1.0, 1.0)
    with pytest.raises(Exception):
        LIMITS.max_velocity = 3.0   # frozen


def test_lin_geometry_orientation_and_duration():
    ct = plan_lin(A, B, LIMITS)
    assert ct.kind == 'lin' and ct.circle_center is None
    np.testing.assert_allclose(ct.waypoints, [A.translation, B.translation])
    length = np.linalg.norm(B.translation - A.translation)
    angle = _angle(A.rotation, B.rotation)
    t_ep = make_profile('trapezoid', length, 0.5, 2.0).duration
    t_ew = make_profile('trapezoid', angle, 1.0, 4.0).duration
    # Trapezoid formula: t_e = s_e / v + v / a when the cruise velocity is reached.
    assert t_ep == pytest.approx(length / 0.5 + 0.5 / 2.0)
    assert ct.duration == pytest.approx(max(t_ep, t_ew), abs=1e-12)
    t = np.linspace(0.0, ct.duration, 501)
    P, R, v, w, a, alpha = ct.sample_state(t)
    u = (B.translation - A.translation) / length
    off_line = (P - A.translation) - np.outer((P - A.translation) @ u, u)
    assert np.abs(off_line).max() < 1e-12
    np.testing.assert_allclose(P[0], A.translation, atol=1e-15)
    np.testing.assert_allclose(P[-1], B.translation, atol=1e-12)
    np.testing.assert_allclose(R[-1], B.rotation, atol=1e-12)
    # slerp: a rotation about one fixed axis by a monotone angle.
    axis = rotation_vector(A.rotation.T @ B.rotation) / angle
    phis = []
    for Ri in R[1:]:
        rv = rotation_vector(A.rotation.T @ Ri)
        phi = np.linalg.norm(rv)
        np.testing.assert_allclose(rv, phi * axis, atol=1e-12)
        phis.append(phi)
    assert np.all(np.diff(phis) >= -1e-12)
    # Both finish together and stay within every limit.
    assert np.linalg.norm(v, axis=1).max() <= 0.5 * (1 + TOL)
    assert np.linalg.norm(a, axis=1).max() <= 2.0 * (1 + TOL)
    assert np.linalg.norm(w, axis=1).max() <= 1.0 * (1 + TOL)
    assert np.linalg.norm(alpha, axis=1).max() <= 4.0 * (1 + TOL)
    assert np.abs(v[-1]).max() == 0.0 and np.abs(w[-1]).max() == 0.0


def test_rotation_dominated_lin_stretches_translation():
    goal = pin.SE3(pin.exp3(np.array([0.0, 0.0, 3.0])) @ A.rotation,
                   A.translation + [0.01, 0.0, 0.0])
    ct = plan_lin(A, goal, LIMITS, profile='sine')
    t_ew = make_profile('sine', 3.0, 1.0, 4.0).duration
    assert ct.duration == pytest.approx(t_ew, rel=1e-12)
    assert ct.translation_profile.duration == pytest.approx(t_ew, rel=1e-12)
    assert ct.translation_profile.peak_velocity < 0.5


def test_pure_rotation_and_zero_motion():
    spin = pin.SE3(pin.exp3(np.array([0.0, 1.0, 0.0])) @ A.rotation, A.translation)
    ct = plan_lin(A, spin, LIMITS)
    assert ct.path.length == 0.0
    assert ct.duration == pytest.approx(make_profile('trapezoid', 1.0, 1.0, 4.0).duration)
    P, R = ct.sample_arrays(np.linspace(0.0, ct.duration, 50))
    np.testing.assert_allclose(P, np.tile(A.translation, (50, 1)), atol=0.0)
    assert _angle(R[-1], spin.rotation) < 1e-12
    still = plan_lin(A, A, LIMITS)
    assert still.duration == 0.0
    pose = still.sample(0.0)
    assert pose.isApprox(A, 1e-15)
    assert plan_lin(A, A, LIMITS, orientation='euler').duration == 0.0


def test_euler_mode_is_the_slides_method():
    # 90 degrees about an oblique axis: the Euler-angle "distance" is not the angle.
    R1 = pin.exp3(np.pi / 2 * np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0))
    goal = pin.SE3(R1, np.zeros(3))
    start = pin.SE3.Identity()
    slerp = plan_lin(start, goal, LIMITS)
    euler = plan_lin(start, goal, LIMITS, orientation='euler')
    rpy1 = pin.rpy.matrixToRpy(R1)
    assert slerp.rotation_distance == pytest.approx(np.pi / 2, abs=1e-12)
    assert euler.rotation_distance == pytest.approx(np.linalg.norm(rpy1), abs=1e-12)
    assert abs(euler.rotation_distance - np.pi / 2) > 0.1
    t = np.linspace(0.0, euler.duration, 101)
    _, Re, _, we, _, _ = euler.sample_state(t)
    _, Rs = slerp.sample_arrays(np.linspace(0.0, slerp.duration, 101))
    # Euler mode: rpy linear in the profile; it does not keep one rotation axis.
    phi = euler.rotation_profile.sample(t)[0] / euler.rotation_distance
    for f, Ri in zip(phi, Re):
        np.testing.assert_allclose(pin.rpy.matrixToRpy(Ri), f * rpy1, atol=1e-9)
    axes = [rotation_vector(Ri) for Ri in Re[10:-10]]
    axes = np.array([x / np.linalg.norm(x) for x in axes])
    assert np.abs(axes - axes[0]).max() > 1e-2
    slerp_axes = np.array([rotation_vector(Ri) / np.linalg.norm(rotation_vector(Ri))
                           for Ri in Rs[1:]])
    assert np.abs(slerp_axes - slerp_axes[0]).max() < 1e-12
    assert np.all(np.isfinite(we))


@pytest.mark.parametrize('plan', [
    lambda: plan_lin(A, B, LIMITS, profile='sine'),
    lambda: plan_lin(A, B, LIMITS, profile='sine', orientation='euler'),
    lambda: plan_circ(A, [0.5, 0.5, 0.4], B, LIMITS, profile='sine'),
    lambda: plan_spline([A, _pose((0, 0, 0.5), (0.5, 0.3, 0.3)), B], LIMITS, 'bezier',
                        tau=1.3, profile='sine'),
])
def test_derivatives_match_finite_differences(plan):
    ct = plan()
    t = np.linspace(0.0, ct.duration, 4001)
    dt = t[1] - t[0]
    P, R, v, w, a, alpha = ct.sample_state(t)
    np.testing.assert_allclose(np.gradient(P, dt, axis=0)[2:-2], v[2:-2], atol=1e-4)
    w_fd = np.array([rotation_vector(R[i + 1] @ R[i - 1].T) / (2 * dt)
                     for i in range(1, t.size - 1)])
    err_w = np.abs(w_fd - w[1:-1]).max(axis=1)
    err_a = np.abs(np.gradient(v, dt, axis=0) - a)[2:-2].max(axis=1)
    err_alpha = np.abs(np.gradient(w, dt, axis=0) - alpha)[2:-2].max(axis=1)
    if ct.kind.startswith('spline'):
        # The accelerations jump at the points (curvature of a C1 spline), not the rates.
        near = np.zeros(t.size, dtype=bool)
        for tk in _knot_times(ct):
            near |= np.abs(t - tk) < 3 * dt
        err_a = err_a[~near[2:-2]]
        err_alpha = err_alpha[~near[2:-2]]
    assert err_w.max() < 1e-4
    assert err_a.max() < 1e-2
    assert err_alpha.max() < 1e-2


def _knot_times(ct):
    t = np.linspace(0.0, ct.duration, 20001)
    s = ct.path_parameter(t)[0]
    return np.interp(ct.path.knots, s, t)


def test_circ_passes_via_and_stays_on_circle():
    via = np.array([0.5, 0.5, 0.4])
    ct = plan_circ(A, via, B, LIMITS)
    assert ct.kind == 'circ'
    np.testing.assert_allclose(ct.circle_center, ct.path.center)
    np.testing.assert_allclose(ct.waypoints[1], via)
    assert ct.duration == pytest.approx(
        max(make_profile('trapezoid', ct.path.length, 0.5, 2.0).duration,
            make_profile('trapezoid', _angle(A.rotation, B.rotation), 1.0, 4.0).duration))
    t = np.linspace(0.0, ct.duration, 2001)
    P, R = ct.sample_arrays(t)
    np.testing.assert_allclose(np.linalg.norm(P - ct.circle_center, axis=1), ct.path.radius,
                               rtol=1e-12)
    assert np.min(np.linalg.norm(P - via, axis=1)) < 1e-3
    t_via = np.interp(ct.path.radius * ct.path.via_angle, ct.path_parameter(t)[0], t)
    assert np.linalg.norm(ct.sample_arrays(t_via)[0][0] - via) < 1e-9
    np.testing.assert_allclose(P[-1], B.translation, atol=1e-12)
    assert _angle(R[-1], B.rotation) < 1e-12
    with pytest.raises(DegenerateGeometryError, match='collinear'):
        plan_circ(A, 0.5 * (A.translation + B.translation), B, LIMITS)
    # The via orientation is ignored: an SE3 via works like its position.
    same = plan_circ(A, pin.SE3(np.eye(3), via), B, LIMITS)
    assert same.duration == ct.duration


def test_spline_passes_every_pose_within_limits():
    poses = [A, _pose((0.0, 0.0, 0.5), (0.5, 0.3, 0.3)), _pose((0.3, 0.1, 0.9),
                                                               (0.4, 0.5, 0.4)), B]
    for kind in ('hermite', 'bezier'):
        ct = plan_spline(poses, LIMITS, kind=kind, tau=1.2)
        assert ct.kind == 'spline-' + kind
        tk = _knot_times(ct)
        P, R = ct.sample_arrays(tk)
        for i, pose in enumerate(poses):
            assert np.linalg.norm(P[i] - pose.translation) < 1e-6
            assert _angle(R[i], pose.rotation) < 1e-6
        t = np.linspace(0.0, ct.duration, 2001)
        _, _, v, w, _, alpha = ct.sample_state(t)
        assert np.linalg.norm(v, axis=1).max() <= 0.5 * (1 + TOL)
        assert np.linalg.norm(w, axis=1).max() <= 1.0 * (1 + TOL)
        assert np.linalg.norm(alpha, axis=1).max() <= 4.0 * (1 + TOL)
        assert ct.duration == pytest.approx(make_profile(
            'trapezoid', ct.path.length, ct.path_velocity_limit,
            ct.path_acceleration_limit).duration)


def test_spline_orientation_continuous_and_slerp_when_coaxial():
    poses = [A, _pose((0.0, 0.0, 0.5), (0.5, 0.3, 0.3)), _pose((0.3, 0.1, 0.9),
                                                               (0.4, 0.5, 0.4)), B]
    ct = plan_spline(poses, LIMITS, kind='bezier')
    for tk in _knot_times(ct)[1:-1]:
        _, _, v, w, _, _ = ct.sample_state(np.array([tk - 1e-7, tk + 1e-7]))
        assert np.linalg.norm(w[1] - w[0]) < 1e-5 * max(1.0, np.linalg.norm(w[0]))
        assert np.linalg.norm(w[0]) > 1e-3      # turning through the point, not stopping
    # Keys turning about one axis at a constant rate per metre: exactly the slerp.
    axis = np.array([0.0, 0.0, 1.0])
    keys = [pin.SE3(pin.exp3(0.2 * i * axis), np.array([0.1 * i, 0.0, 0.0]))
            for i in range(4)]
    line = plan_spline(keys, LIMITS)
    t = np.linspace(0.0, line.duration, 77)
    s = line.path_parameter(t)[0]
    _, R = line.sample_arrays(t)
    for Ri, si in zip(R, s):
        assert _angle(Ri, pin.exp3(2.0 * si * axis)) < 1e-12


def test_spline_rejects_duplicates_and_bad_kind():
    with pytest.raises(DegenerateGeometryError, match='coincide'):
        plan_spline([A, A, B], LIMITS)
    with pytest.raises(InvalidInputError, match='spline kind'):
        plan_spline([A, B], LIMITS, kind='nurbs')
    with pytest.raises(InvalidInputError, match='at least 2 poses'):
        plan_spline([A], LIMITS)


def test_time_scaled_and_retimed():
    ct = plan_lin(A, B, LIMITS, profile='sine')
    slow = ct.time_scaled(2.0)
    assert slow.duration == pytest.approx(2.0 * ct.duration)
    t = np.linspace(0.0, ct.duration, 301)
    P, R, v, w, a, alpha = ct.sample_state(t)
    P2, R2, v2, w2, a2, alpha2 = slow.sample_state(2.0 * t)
    np.testing.assert_allclose(P2, P, atol=1e-12)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(v2, v / 2, atol=1e-12)
    np.testing.assert_allclose(a2, a / 4, atol=1e-12)
    np.testing.assert_allclose(alpha2, alpha / 4, atol=1e-12)
    re = ct.retimed(0.5, 0.25)
    assert re.duration > ct.duration
    _, _, v3, w3, a3, _ = re.sample_state(np.linspace(0.0, re.duration, 1001))
    assert np.linalg.norm(v3, axis=1).max() <= 0.25 * (1 + TOL)
    assert np.linalg.norm(a3, axis=1).max() <= 0.5 * (1 + TOL)
    assert np.linalg.norm(w3, axis=1).max() <= 0.5 * (1 + TOL)
    with pytest.raises(InvalidInputError):
        ct.time_scaled(0.0)


@settings(max_examples=60, deadline=None)
@given(st.floats(1.0, 8.0), st.sampled_from(['trapezoid', 'sine']))
def test_time_scaled_copy_is_at_rest_at_its_end(factor, profile):
    # duration * factor / factor may round below the profile's own end: the last sample
    # (t = duration, as the joint path samples it) must still be the goal at rest.
    for ct in (plan_lin(A, B, LIMITS, profile=profile),
               plan_lin(A, B, LIMITS, profile=profile).retimed(0.7, 0.3)):
        slow = ct.time_scaled(factor)
        P, R, v, w, a, alpha = slow.sample_state(np.array([slow.duration, 2 * slow.duration]))
        for x in (v, w, a, alpha):
            assert np.all(x == 0.0)
        np.testing.assert_allclose(P[0], B.translation, atol=1e-12)
        np.testing.assert_allclose(R[0], B.rotation, atol=1e-12)
        # Just before the end it still moves (decelerating).
        a_before = slow.sample_state(np.array([slow.duration * (1.0 - 1e-9)]))[4]
        assert np.linalg.norm(a_before) > 0.0


def test_bad_inputs():
    with pytest.raises(InvalidInputError, match='pinocchio.SE3'):
        plan_lin(np.eye(4), B, LIMITS)
    bad = pin.SE3(np.diag([1.0, 1.0, 2.0]), np.zeros(3))
    with pytest.raises(InvalidInputError, match='orthonormal'):
        plan_lin(A, bad, LIMITS)
    with pytest.raises(InvalidInputError, match='NaN'):
        plan_lin(A, pin.SE3(np.eye(3), np.array([np.nan, 0.0, 0.0])), LIMITS)
    with pytest.raises(InvalidInputError, match='profile'):
        plan_lin(A, B, LIMITS, profile='cubic')
    with pytest.raises(InvalidInputError, match='orientation'):
        plan_lin(A, B, LIMITS, orientation='quat')
    with pytest.raises(InvalidInputError, match='CartesianLimits'):
        plan_lin(A, B, (1, 1, 1, 1))


def test_sample_types():
    ct = plan_lin(A, B, LIMITS)
    one = ct.sample(0.3)
    many = ct.sample(np.array([0.0, 0.3]))
    assert isinstance(one, pin.SE3) and len(many) == 2
    assert many[1].isApprox(one, 1e-15)
    # Clamped outside [0, duration].
    assert ct.sample(-1.0).isApprox(A, 1e-12) and ct.sample(99.0).isApprox(B, 1e-12)


_xyz = st.tuples(*[st.floats(-1.0, 1.0)] * 3)
_rpy = st.tuples(*[st.floats(-3.0, 3.0)] * 3)


@settings(max_examples=25, deadline=None)
@given(_xyz, _rpy, _xyz, _rpy, st.sampled_from(['trapezoid', 'sine']),
       st.sampled_from(['slerp', 'euler']))
def test_lin_property_endpoints_and_limits(p0, r0, p1, r1, profile, orientation):
    start, goal = _pose(r0, p0), _pose(r1, p1)
    ct = plan_lin(start, goal, LIMITS, profile=profile, orientation=orientation)
    P, R, v, w, a, alpha = ct.sample_state(np.linspace(0.0, ct.duration, 201))
    np.testing.assert_allclose(P[0], start.translation, atol=1e-12)
    np.testing.assert_allclose(P[-1], goal.translation, atol=1e-12)
    assert _angle(R[0], start.rotation) < 1e-9 and _angle(R[-1], goal.rotation) < 1e-9
    assert np.linalg.norm(v, axis=1).max() <= 0.5 * (1 + TOL)
    assert np.linalg.norm(a, axis=1).max() <= 2.0 * (1 + TOL)
    if orientation == 'slerp':
        assert np.linalg.norm(w, axis=1).max() <= 1.0 * (1 + TOL)
    s = ct.path_parameter(np.linspace(0.0, ct.duration, 201))[0]
    assert np.all(np.diff(s) >= -1e-15)


JERK_LIMITS = CartesianLimits(0.5, 2.0, 1.0, 4.0, max_jerk=10.0, max_angular_jerk=30.0)


def _linear_jerk(ct, t):
    """Norm of the TCP linear jerk by central differences of the sampled acceleration."""
    h = 1e-6
    a_p = ct.sample_state(t + h)[4]
    a_m = ct.sample_state(t - h)[4]
    return np.linalg.norm(a_p - a_m, axis=1) / (2 * h)


def test_lin_with_the_jerk_profile():
    ct = plan_lin(A, B, JERK_LIMITS, profile='jerk')
    length = np.linalg.norm(B.translation - A.translation)
    angle = _angle(A.rotation, B.rotation)
    t_ep = make_profile('jerk', length, 0.5, 2.0, max_jerk=10.0).duration
    t_ew = make_profile('jerk', angle, 1.0, 4.0, max_jerk=30.0).duration
    assert ct.duration == pytest.approx(max(t_ep, t_ew), abs=1e-12)
    assert ct.translation_profile.kind == 'jerk' and ct.rotation_profile.kind == 'jerk'
    assert ct.translation_profile.max_jerk == 10.0
    assert ct.rotation_profile.max_jerk == 30.0
    t = np.linspace(0.0, ct.duration, 2001)
    P, R, v, w, a, alpha = ct.sample_state(t)
    np.testing.assert_allclose(P[-1], B.translation, atol=1e-12)
    assert _angle(R[-1], B.rotation) < 1e-12
    assert np.linalg.norm(v, axis=1).max() <= 0.5 * (1 + TOL)
    assert np.linalg.norm(a, axis=1).max() <= 2.0 * (1 + TOL)
    assert np.linalg.norm(w, axis=1).max() <= 1.0 * (1 + TOL)
    assert np.linalg.norm(alpha, axis=1).max() <= 4.0 * (1 + TOL)
    # The acceleration starts and ends at 0 and changes no faster than the jerk limit.
    assert np.abs(a[[0, -1]]).max() == 0.0 and np.abs(alpha[[0, -1]]).max() == 0.0
    inner = t[1:-1]
    assert _linear_jerk(ct, inner).max() <= 10.0 * (1 + 1e-4)
    # The translation's own jerk reaches its limit (it is the longer of the two here,
    # or stretched: either way its ramps run at the full jerk).
    assert ct.translation_profile.peak_jerk == 10.0


def test_jerk_profile_needs_the_jerk_limits_and_they_scale():
    with pytest.raises(InvalidInputError, match="profile 'jerk' needs jerk limits"):
        plan_lin(A, B, LIMITS, profile='jerk')
    with pytest.raises(InvalidInputError, match='max_jerk'):
        CartesianLimits(0.5, 2.0, 1.0, 4.0, max_jerk=-1.0)
    assert LIMITS.max_jerk is None and LIMITS.scaled(0.5, 0.5).max_jerk is None
    s = JERK_LIMITS.scaled(0.5, 0.25)
    # A uniform slow-down by k: v / k, a / k^2, j / k^3 (here k = 2).
    assert (s.max_jerk, s.max_angular_jerk) == pytest.approx((10.0 / 8, 30.0 / 8))
    re = plan_lin(A, B, JERK_LIMITS, profile='jerk').retimed(0.5, 0.25)
    assert re.translation_profile.max_jerk == pytest.approx(10.0 / 8)


def test_circ_and_spline_with_the_jerk_profile():
    via = np.array([0.35, 0.3, 0.35])
    ct = plan_circ(A, via, B, JERK_LIMITS, profile='jerk')
    t = np.linspace(0.0, ct.duration, 1001)
    s, sd, sdd = ct.path_parameter(t)
    assert s[-1] == pytest.approx(ct.path.length, abs=1e-12)
    assert np.abs(sd).max() <= 0.5 * (1 + TOL) and np.abs(sdd).max() <= 2.0 * (1 + TOL)
    assert sdd[0] == 0.0 and sdd[-1] == 0.0
    poses = [A, _pose((0.0, 0.0, 0.5), (0.5, 0.3, 0.3)), B]
    sp = plan_spline(poses, JERK_LIMITS, profile='jerk')
    assert sp.translation_profile.kind == 'jerk'
    assert sp.translation_profile.max_jerk <= 10.0
    _, _, v, w, _, alpha = sp.sample_state(np.linspace(0.0, sp.duration, 1001))
    assert np.linalg.norm(v, axis=1).max() <= 0.5 * (1 + TOL)
    assert np.linalg.norm(w, axis=1).max() <= 1.0 * (1 + TOL)
    assert np.linalg.norm(alpha, axis=1).max() <= 4.0 * (1 + TOL)


# --------------------------------------------------------------------------- short ramps

TAU = 0.004


@pytest.mark.parametrize('profile', ['trapezoid', 'sine'])
def test_tiny_translation_of_a_rotation_ramps_for_min_ramp_time(profile):
    # 3 rad of rotation lead; 1e-5 m of translation is stretched to their duration: its
    # ramps last tau with the lower acceleration k v / tau, not 2 m/s^2 for microseconds.
    goal = pin.SE3(pin.exp3(np.array([0.0, 0.0, 3.0])) @ A.rotation,
                   A.translation + [1e-5, 0.0, 0.0])
    lecture = plan_lin(A, goal, LIMITS, profile=profile)
    assert lecture.translation_profile.accel_time < 1e-4
    ct = plan_lin(A, goal, LIMITS, profile=profile, min_ramp_time=TAU)
    tp = ct.translation_profile
    assert ct.duration == lecture.duration
    assert (tp.accel_time, tp.decel_time) == pytest.approx((TAU, TAU), rel=1e-9)
    k = 2.0 if profile == 'sine' else 1.0
    v = 1e-5 / (ct.duration - TAU)
    assert tp.peak_acceleration == pytest.approx(k * v / TAU, rel=1e-9)
    # The rotation (the leading profile) is time-optimal and unchanged.
    assert ct.rotation_profile.accel_time == lecture.rotation_profile.accel_time
    # Re-planned copies keep the minimum ramp.
    for copy in (ct.time_scaled(1.5), ct.retimed(0.5, 0.5)):
        assert copy.min_ramp_time == TAU
        assert copy.translation_profile.accel_time >= TAU * (1 - 1e-9)


@pytest.mark.parametrize('orientation', ['slerp', 'euler'])
def test_rotation_below_the_tolerance_is_not_planned(orientation):
    # 5e-7 rad of rotation (a quaternion typed to 7 digits) on a 0.3 m line.
    goal = pin.SE3(pin.exp3(np.array([5e-7, 0.0, 0.0])) @ A.rotation,
                   A.translation + [0.3, 0.0, 0.0])
    planned = plan_lin(A, goal, LIMITS, orientation=orientation)
    # (euler: the norm of the roll-pitch-yaw differences, near the angle here)
    assert planned.rotation_distance == pytest.approx(5e-7, rel=0.1)
    ct = plan_lin(A, goal, LIMITS, orientation=orientation, rotation_tolerance=1e-6)
    assert ct.rotation_distance == 0.0 and ct.rotation_profile.peak_velocity == 0.0
    t = np.linspace(0.0, ct.duration, 101)
    _, R, _, w, _, alpha = ct.sample_state(t)
    assert not np.any(w) and not np.any(alpha)
    np.testing.assert_allclose(R, np.broadcast_to(A.rotation, R.shape), atol=1e-15)
    # A CIRC likewise.
    circ = plan_circ(A, A.translation + [0.1, 0.1, 0.0], goal, LIMITS,
                     orientation=orientation, rotation_tolerance=1e-6)
    assert circ.rotation_distance == 0.0


def test_translation_below_the_tolerance_is_not_planned():
    # A pure rotation whose goal position is 5e-7 m off: a rotation about a fixed point.
    goal = pin.SE3(pin.exp3(np.array([0.0, 1.0, 0.0])) @ A.rotation,
                   A.translation + [5e-7, 0.0, 0.0])
    assert plan_lin(A, goal, LIMITS).path.length == pytest.approx(5e-7)
    ct = plan_lin(A, goal, LIMITS, translation_tolerance=1e-6)
    assert ct.path.length == 0.0
    P = ct.sample_arrays(np.linspace(0.0, ct.duration, 50))[0]
    np.testing.assert_array_equal(P, np.tile(A.translation, (50, 1)))
    assert ct.duration == pytest.approx(make_profile('trapezoid', 1.0, 1.0, 4.0).duration)


@pytest.mark.parametrize('kwargs, match', [
    ({'rotation_tolerance': -1.0}, 'rotation_tolerance is -1.0'),
    ({'translation_tolerance': float('nan')}, 'translation_tolerance is nan'),
    ({'min_ramp_time': -0.1}, 'min_ramp_time is -0.1')])
def test_bad_ramp_and_tolerance_options(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        plan_lin(A, B, LIMITS, **kwargs)


def test_spline_rotation_rates_per_metre_match_central_differences():
    # w_s = R Jr(r) r' / L and dw_s/ds = R (dJr[r'] r' + Jr r'') / L^2 on each segment,
    # against central differences of R and of w_s in sigma (away from the ends).
    keys = [A, _pose((0, 0, 0.5), (0.5, 0.3, 0.3)), _pose((0.4, -0.3, 0.9), (0.3, 0.5, 0.2)),
            B]
    ct = plan_spline(keys, LIMITS, 'hermite')
    lengths = np.diff(ct.path.knots)
    h = 1e-6
    for k in range(lengths.size):
        sigma = np.linspace(0.01, 0.99, 41)
        seg = np.full(sigma.size, k)
        R, w_s, dw_s = ct._rotation_state(seg, sigma)
        R_hi, w_hi, _ = ct._rotation_state(seg, sigma + h)
        R_lo, w_lo, _ = ct._rotation_state(seg, sigma - h)
        w_fd = np.array([rotation_vector(R_hi[i] @ R_lo[i].T) for i in range(sigma.size)])
        np.testing.assert_allclose(w_fd / (2 * h * lengths[k]), w_s, atol=1e-7)
        np.testing.assert_allclose((w_hi - w_lo) / (2 * h * lengths[k]), dw_s, atol=1e-5)
        assert np.abs(dw_s).max() > 1e-2     # a non-trivial case


def test_batched_exp3_and_right_jacobian_match_pinocchio():
    from cp_ptp_planner.core.cartesian import _exp3_batch, _right_jacobian_batch
    rng = np.random.default_rng(7)
    r = np.vstack([rng.normal(size=(40, 3)) * 1.5, rng.normal(size=(5, 3)) * 1e-8,
                   np.zeros((1, 3))])
    R = _exp3_batch(r)
    Jr = _right_jacobian_batch(r)
    for k in range(r.shape[0]):
        np.testing.assert_allclose(R[k], pin.exp3(r[k]), atol=1e-14)
        # Pinocchio's Jexp3 is the right Jacobian: exp(r + dr) ~ exp(r) exp(Jr dr).
        np.testing.assert_allclose(Jr[k], pin.Jexp3(r[k]), atol=1e-12)
