"""One float time (a stream's tick) of a chained or blended trajectory equals the array path."""

from hypothesis import given, strategies as st
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner.core.blending import BlendedTrajectory, SequenceItem
from cp_ptp_planner.core.kinematics import RobotModel
from cp_ptp_planner.core.planner import Planner
from cp_ptp_planner.core.ptp import plan_ptp
from cp_ptp_planner.core.sequence import ChainedTrajectory
from cp_ptp_planner.core.trajectory import SampledJointTrajectory


def _equal(one, array_row):
    for x, y in zip(one, array_row, strict=True):
        assert isinstance(x, np.ndarray) and x.shape == y.shape
        np.testing.assert_array_equal(x, y)


def _boundary_times(offsets, duration):
    t = [-1.0, -0.0, 0.0, duration, duration + 1e-9, duration + 2.0]
    for b in offsets:
        t += [b, np.nextafter(b, -np.inf), np.nextafter(b, np.inf)]
    return t


@given(st.lists(st.tuples(st.floats(-1.0, 1.0), st.floats(0.5, 3.0)), min_size=1,
                max_size=4), st.lists(st.floats(0.0, 1.0), max_size=5))
def test_a_chained_trajectory_samples_one_time_as_an_array_does(moves, fractions):
    # PTP parts (their own float path) and sampled parts (Hermite between samples).
    q = np.zeros(3)
    parts = []
    for i, (dq, vmax) in enumerate(moves):
        goal = q + np.array([dq, -0.5 * dq, 0.25])
        if i % 2:
            parts.append(plan_ptp(q, goal, vmax, 2.0, profile='trapezoid'))
        else:
            ptp = plan_ptp(q, goal, vmax, 2.0, profile='trapezoid', sync='sync')
            times = np.linspace(0.0, ptp.duration, 17)
            parts.append(SampledJointTrajectory(times, *ptp.sample(times)))
        q = goal
    chained = ChainedTrajectory(parts)
    times = _boundary_times(chained.offsets, chained.duration)
    times += [f * chained.duration for f in fractions]
    rows = chained.sample(np.array(times))
    for j, t in enumerate(times):
        one = chained.sample(float(t))
        # The part the array path takes, asked for the float (its own one-time path,
        # which may differ from its array path in the last bits).
        i = int(np.searchsorted(chained.offsets, np.clip(t, 0.0, chained.duration),
                                side='right')) - 1
        i = min(max(i, 0), len(parts) - 1)
        local = min(max(t, 0.0), chained.duration) - chained.offsets[i]
        _equal(one, parts[i].sample(float(local)))
        for x, y in zip(one, rows):
            np.testing.assert_allclose(x, y[j], rtol=0, atol=1e-12)
        # The part's own answer, not a copy of shared state.
        one[0][:] = np.nan
        assert np.all(np.isfinite(chained.sample(float(t))[0]))


@pytest.fixture(scope='module')
def blended():
    robot = RobotModel.load('ur5')
    planner = Planner(robot)
    q0 = np.asarray(robot.home, dtype=float)
    tcp = robot.fk(q0)

    def at(dx, dy):
        return pin.SE3(tcp.rotation, tcp.translation + np.array([dx, dy, 0.0]))
    plan = planner.plan_sequence(q0, [SequenceItem('lin', at(0.1, 0.0), 0.03),
                                      SequenceItem('lin', at(0.1, 0.1))])
    parts = [p for p in plan.trajectory.parts if isinstance(p, BlendedTrajectory)]
    assert parts, 'the sequence was expected to be blended'
    return parts[0]


def test_a_blended_trajectory_returns_its_checked_samples_at_their_times(blended):
    times = blended.times
    picks = np.r_[times[:3], times[len(times) // 2], times[-3:], blended.duration,
                  blended.duration + 1.0, -1.0, times[5] + 1e-10]
    rows = blended.sample(picks)
    for j, t in enumerate(picks):
        one = blended.sample(float(t))
        _equal(one, tuple(a[j] for a in rows))
        one[1][:] = np.nan      # a copy: the stored samples stay
    assert np.all(np.isfinite(blended.velocities))
    # At and after the end: at rest.
    for t in (blended.duration, blended.duration + 1.0):
        _, qd, qdd = blended.sample(t)
        assert not qd.any() and not qdd.any()


def test_a_blended_trajectory_between_its_samples_still_solves_the_path(blended):
    t = 0.5 * (blended.times[10] + blended.times[11])
    one = blended.sample(t)
    rows = blended.sample(np.array([t]))
    for x, y in zip(one, rows):
        np.testing.assert_allclose(x, y[0], rtol=0, atol=1e-12)
    # Not a stored sample: between its neighbours' positions.
    assert not np.array_equal(one[0], blended.positions[10])
    assert not np.array_equal(one[0], blended.positions[11])
