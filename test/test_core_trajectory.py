"""Knot trajectories: the quintic Hermite interpolation of positions, velocities, accelerations."""

from hypothesis import given, settings as hsettings, strategies as st
import numpy as np
import pytest

from cp_ptp_planner.core.trajectory import (quintic_coefficients, QuinticJointTrajectory,
                                            sample_quintic, SampledJointTrajectory)


def _polynomial(coefficients, t):
    """A quintic polynomial per joint and its first two derivatives at ``t``."""
    q = sum(c * t[:, None] ** i for i, c in enumerate(coefficients))
    qd = sum(i * c * t[:, None] ** (i - 1) for i, c in enumerate(coefficients) if i >= 1)
    qdd = sum(i * (i - 1) * c * t[:, None] ** (i - 2)
              for i, c in enumerate(coefficients) if i >= 2)
    return q, qd, qdd


@hsettings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31), knots=st.integers(2, 8), joints=st.integers(1, 7))
def test_a_quintic_polynomial_is_reproduced_exactly_between_its_knots(seed, knots, joints):
    """Six conditions per interval fix a quintic: any quintic is its own interpolant."""
    rng = np.random.default_rng(seed)
    coefficients = rng.normal(size=(6, joints))
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.5, knots - 1))])
    trajectory = QuinticJointTrajectory(times, *_polynomial(coefficients, times))
    t = np.sort(rng.uniform(0.0, times[-1], 40))
    for got, want in zip(trajectory.sample(t), _polynomial(coefficients, t)):
        np.testing.assert_allclose(got, want, atol=1e-9 * (1 + np.abs(want).max()))


@hsettings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31))
def test_knots_are_met_and_the_derivatives_are_those_of_the_positions(seed):
    rng = np.random.default_rng(seed)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.002, 0.01, 5))])
    q, qd, qdd = (rng.normal(size=(6, 3)) * s for s in (1.0, 10.0, 100.0))
    trajectory = QuinticJointTrajectory(times, q, qd, qdd)
    # At the knots: the knots' own values (from either side: continuous).
    for got, want in zip(trajectory.sample(times), (q, qd, qdd)):
        np.testing.assert_allclose(got, want, atol=1e-9 * np.abs(want).max())
    # Between: velocity and acceleration are the derivatives of the position (central
    # differences away from the knots, where the polynomial does not change).
    h = 1e-6
    t = times[:-1] + np.diff(times) * rng.uniform(0.2, 0.8, times.size - 1)
    p_plus, v_plus, _ = trajectory.sample(t + h)
    p_minus, v_minus, _ = trajectory.sample(t - h)
    _, v, a = trajectory.sample(t)
    np.testing.assert_allclose((p_plus - p_minus) / (2 * h), v, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose((v_plus - v_minus) / (2 * h), a, rtol=1e-5, atol=1e-2)


def test_one_time_and_an_array_give_the_same_setpoint_and_times_are_clamped():
    rng = np.random.default_rng(3)
    times = np.array([0.0, 0.004, 0.008, 0.0105])
    w, phase = rng.uniform(1.0, 5.0, 6), rng.uniform(0.0, 6.0, 6)
    angle = times[:, None] * w + phase
    trajectory = QuinticJointTrajectory(times, np.sin(angle), w * np.cos(angle),
                                        -w * w * np.sin(angle))
    for t in (0.0, 0.001, 0.004, 0.0061, 0.0105, -1.0, 2.0):
        one = trajectory.sample(t)
        row = trajectory.sample(np.array([t]))
        for a, b in zip(one, row):
            assert a.shape == (6,)
            np.testing.assert_allclose(a, b[0], rtol=0, atol=1e-12 * (1 + np.abs(b).max()))
    for a, b in zip(trajectory.sample(-1.0), trajectory.sample(0.0)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(trajectory.sample(2.0), trajectory.sample(0.0105)):
        np.testing.assert_array_equal(a, b)


def test_the_coefficients_are_the_quintic_hermite_basis():
    """One interval of length 2 from (q, qd, qdd) = (1, 2, 3) to (4, 5, 6), one joint."""
    c = quintic_coefficients(np.array([0.0, 2.0]), np.array([[1.0], [4.0]]),
                             np.array([[2.0], [5.0]]), np.array([[3.0], [6.0]]))[0, :, 0]
    d, v0, v1, a0, a1 = 3.0, 4.0, 10.0, 12.0, 24.0      # v = h qd, a = h^2 qdd
    np.testing.assert_allclose(c, [1.0, v0, a0 / 2,
                                   10 * d - 6 * v0 - 4 * v1 - (3 * a0 - a1) / 2,
                                   -15 * d + 8 * v0 + 7 * v1 + (3 * a0 - 2 * a1) / 2,
                                   6 * d - 3 * (v0 + v1) + (a1 - a0) / 2])
    # u = 1 gives the end knot.
    assert sum(c) == pytest.approx(4.0)
    q, qd, qdd = sample_quintic(np.array([0.0, 2.0]), c[None, :, None], 2.0)
    assert (q[0], qd[0], qdd[0]) == pytest.approx((4.0, 5.0, 6.0))


def test_a_single_knot_is_a_standstill():
    trajectory = QuinticJointTrajectory(np.zeros(1), np.ones((1, 2)), np.zeros((1, 2)),
                                        np.zeros((1, 2)))
    assert trajectory.duration == 0.0
    q, qd, qdd = trajectory.sample(np.array([0.0, 0.5]))
    np.testing.assert_array_equal(q, np.ones((2, 2)))
    assert not qd.any() and not qdd.any()
    assert trajectory.sample(0.3)[0].tolist() == [1.0, 1.0]


def test_the_end_is_the_last_knot_exactly():
    """A motion rests where it ends: the last knot, not a sum of rounded coefficients."""
    rng = np.random.default_rng(5)
    times = np.array([0.0, 0.004, 0.008, 0.0105])
    trajectory = QuinticJointTrajectory(times, rng.normal(size=(4, 6)),
                                        rng.normal(size=(4, 6)), rng.normal(size=(4, 6)))
    for got in (trajectory.sample(0.0105), trajectory.sample(7.0),
                [a[-1] for a in trajectory.sample(np.array([0.001, 0.0105]))]):
        for a, knot in zip(got, (trajectory.positions, trajectory.velocities,
                                 trajectory.accelerations)):
            np.testing.assert_array_equal(a, knot[-1])


@hsettings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31))
def test_the_cubic_knot_trajectory_gives_one_setpoint_as_it_gives_an_array(seed):
    """The scalar path of ``SampledJointTrajectory.sample`` (the tick) is the same formula."""
    rng = np.random.default_rng(seed)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.001, 0.01, 30))])
    trajectory = SampledJointTrajectory(times, *(rng.normal(size=(31, 6)) for _ in range(3)))
    for t in np.concatenate([rng.uniform(-0.05, times[-1] + 0.05, 40), times]):
        for a, b in zip(trajectory.sample(float(t)), trajectory.sample(np.array([t]))):
            assert a.shape == (6,)
            np.testing.assert_allclose(a, b[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(trajectory.sample(float(times[-1]))[0],
                                  trajectory.positions[-1])


@hsettings(max_examples=200, deadline=None)
@given(data=st.data(), quintic=st.booleans(), knots=st.integers(1, 8),
       joints=st.integers(1, 7), start=st.sampled_from([0.0, 0.37]))
def test_sample_each_is_the_one_time_sample_at_each_time_bit_for_bit(data, quintic, knots,
                                                                     joints, start):
    """The producer's batch (``sample_each``) and the stream's tick (``sample(t)``) agree.

    Random knots (one knot: a standstill), times before the start, after the end, on the
    knots and between them, in any order; the table may start at another time than 0.
    """
    seed = data.draw(st.integers(0, 2**31), label='seed')
    rng = np.random.default_rng(seed)
    times = start + np.concatenate([[0.0], np.cumsum(rng.uniform(0.001, 0.3, knots - 1))])
    kind = QuinticJointTrajectory if quintic else SampledJointTrajectory
    trajectory = kind(times, *(rng.normal(size=(knots, joints)) * s for s in (1.0, 5.0, 50.0)))
    duration = trajectory.duration
    on_knots = (times - times[0]).tolist()
    at = data.draw(st.lists(st.one_of(st.floats(-0.5, duration + 0.5),
                                      st.sampled_from(on_knots + [duration, -0.0])),
                            min_size=1, max_size=12), label='times')
    block = trajectory.sample_each(at)
    assert block.shape == (3, len(at), joints)
    for j, t in enumerate(at):
        for a, b in zip(trajectory.sample(float(t)), block[:, j]):
            np.testing.assert_array_equal(a, b)
            assert np.asarray(a).tobytes() == b.tobytes()      # -0.0 included
    # The array sample is the same kernel: the same rows.
    for a, b in zip(trajectory.sample(np.array(at)), block):
        np.testing.assert_array_equal(a, b)


def test_sample_each_keeps_each_class_s_end():
    """Quintic: the last knot exactly at and after the end; cubic: the last polynomial's end.

    The cubic Hermite basis is exactly (0, 0, 1, 0) at the end of its interval, so the
    position is the knot's; its velocity is ``(qd h) / h``, as it always was.
    """
    rng = np.random.default_rng(8)
    times = np.array([0.0, 0.004, 0.008, 0.0105])
    arrays = [rng.normal(size=(4, 6)) for _ in range(3)]
    quintic = QuinticJointTrajectory(times, *arrays)
    for row in np.moveaxis(quintic.sample_each([0.0105, 3.0]), 1, 0):
        for a, knot in zip(row, arrays):
            np.testing.assert_array_equal(a, knot[-1])
    cubic = SampledJointTrajectory(times, *arrays)
    h = times[-1] - times[-2]
    q, qd, qdd = cubic.sample_each([0.0105, 3.0])
    np.testing.assert_array_equal(q, arrays[0][[-1, -1]])
    np.testing.assert_array_equal(qd, (arrays[1][[-1, -1]] * h) / h)
    a0, a1 = arrays[2][-2], arrays[2][-1]
    np.testing.assert_array_equal(qdd, [a0 + (a1 - a0) * 1.0] * 2)


def test_sample_quintic_refuses_a_table_it_cannot_read():
    c = np.zeros((1, 6, 2))
    with pytest.raises(ValueError, match='N >= 2 knot times'):
        sample_quintic(np.zeros(1), c[:0], 0.0)
    with pytest.raises(ValueError, match='coefficients'):
        sample_quintic(np.array([0.0, 1.0, 2.0]), c, 0.5)
