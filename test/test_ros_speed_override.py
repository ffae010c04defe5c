"""``~/speed_override`` through the real topic, with trajectory_server and arm_sim running.

During a LIN and a PTP the override goes to 0.5, then 0, then 1: every setpoint stays within
the limits and on the planned path, the arm stands still at 0 and finishes at its goal, and
arm_sim never faults.
"""

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pinocchio as pin
import pytest
from rig import check_stream, inprocess_rig, values_of
from ros_helpers import stamp_ns
from std_msgs.msg import Float64

from cp_ptp_planner.ros import conversions

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]


@pytest.fixture(scope='module')
def rig():
    # In this process: the tests read the server's planned end and last setpoint stamp.
    with inprocess_rig({'ptp.velocity_scaling': 0.05, 'ptp.acceleration_scaling': 0.5,
                        'ptp.sync': 'full', 'cartesian.max_velocity': 0.02}) as rig:
        yield rig


@pytest.fixture
def clean(rig):
    """At rest, not held, override 1, fresh recorders."""
    rig.hold(False)
    rig.stop()
    _override(rig, 1.0)
    return rig.clean(home=False)


def _override(rig, value):
    """Publish ``value`` on ``~/speed_override`` and return the status that answers it."""
    count = len(rig.status.messages)
    rig.pub(Float64, 'speed_override').publish(Float64(data=value))

    def answer():
        for msg in rig.status.messages[count:]:
            if values_of(msg)['event'] in ('speed_override', 'speed_override_refused'):
                return msg
        return None
    msg = rig.ros.wait_for(answer, 20.0)
    assert msg is not None, [m.message for m in rig.status.messages]
    return msg


def _stamp_ns(text):
    """A ``stamp`` status value (exact ``<sec>.<9-digit ns>``) in integer nanoseconds.

    Exact, because the first setpoint of the ramp to 1 carries the very stamp of the
    override's status: six decimals put it before that stamp in one run of about three.
    """
    sec, nanosec = conversions.stamp_from_text(text)
    return sec * 1_000_000_000 + nanosec


def _rest(rig):
    """Where the server's next motion starts (the arm's recorded state may lag)."""
    with rig.server.lock:
        return np.array(rig.server.motion_executor.planned_end())


def _stream(rig, origin):
    """Setpoint stamps (s after ``origin``), positions and velocities."""
    msgs = rig.setpoints.messages
    t = (np.array([stamp_ns(m) for m in msgs], dtype=np.int64) - origin) * 1e-9
    q = np.array([m.points[0].positions for m in msgs])
    qd = np.array([m.points[0].velocities for m in msgs])
    return t, q, qd


def _progress_beyond(rig, coordinate, fraction, timeout=30.0):
    """Wait until the newest setpoint is ``fraction`` of the way along the motion."""
    def beyond():
        last = rig.setpoints.last
        return last is not None and coordinate(np.array(last.points[0].positions)) > fraction
    assert rig.ros.wait_for(beyond, timeout), 'the motion did not get that far'


def _standing_still(rig):
    """Wait for the setpoint at rest that ends a ramp to 0; check nothing follows it."""
    def at_rest():
        last = rig.setpoints.last
        return (last is not None and stamp_ns(last) == rig.server.last_setpoint_stamp_ns
                and not np.any(last.points[0].velocities)
                and not np.any(last.points[0].accelerations))
    assert rig.ros.wait_for(at_rest, 20.0), 'no standstill after the override 0'
    stamp = rig.server.last_setpoint_stamp_ns
    q_still = np.array(rig.setpoints.last.points[0].positions)
    rig.wait_at(q_still, tol=1e-12)
    rig.ros.wait_for(lambda: False, 0.3)
    assert rig.server.last_setpoint_stamp_ns == stamp, 'setpoints while at override 0'
    return q_still


def _run_with_overrides(rig, rid, coordinate, goal):
    """Override 0.5 at 5 %, 0 at 25 %, then 1.

    :returns: ``(origin, stamps, q_still)``: the stamp (ns) where the ramp to 0.5 begins,
        the stamps of the three ramps in seconds after it, and where the arm stood still.
    """
    rig.wait_event(rid, 'started')
    stamps = {}
    _progress_beyond(rig, coordinate, 0.05)
    status = _override(rig, 0.5)
    assert status.level == DiagnosticStatus.OK and values_of(status)['speed_override'] == '0.5'
    assert f'request {rid} ramps to it' in status.message
    stamps[0.5] = _stamp_ns(values_of(status)['stamp'])
    _progress_beyond(rig, coordinate, 0.25)
    stamps[0.0] = _stamp_ns(values_of(_override(rig, 0.0))['stamp'])
    q_still = _standing_still(rig)
    assert not rig.events(rid, 'finished'), 'the motion finished before the override 0'
    assert 0.25 < coordinate(q_still) < 0.8
    assert not rig.server.is_idle
    stamps[1.0] = _stamp_ns(values_of(_override(rig, 1.0))['stamp'])
    finished = rig.wait_event(rid, 'finished', timeout=60.0)
    assert values_of(finished)['speed_override'] == '1'
    rig.wait_at(goal)
    check_stream(rig, goal)     # limits, no jump, grid stamps, the exact goal at rest
    assert rig.arm.fault is None
    origin = stamps[0.5]
    return origin, {k: (v - origin) * 1e-9 for k, v in stamps.items()}, q_still


def _speed_ratios(t, s, cruise, window):
    """Speed along the path / ``cruise`` between setpoints with stamps ``t`` in ``window``.

    Finite differences of the path coordinate ``s`` between consecutive setpoints (a
    late stream callback skips periods: the difference then spans several).
    """
    speed = np.diff(s) / np.diff(t)
    inside = (t[:-1] >= window[0]) & (t[1:] <= window[1])
    return speed[inside] / cruise


def test_override_during_a_lin_keeps_the_tcp_on_the_line(clean):
    rig = clean
    q0 = _rest(rig)
    start = rig.tcp(q0)
    target = pin.SE3(start.rotation, start.translation + [0.0, 0.08, -0.04])
    accepted = rig.lin(target)
    v = values_of(accepted)
    assert accepted.level == DiagnosticStatus.OK and float(v['slowdown_factor']) == 1.0
    rid = v['request_id']
    d = target.translation - start.translation

    def coordinate(q):
        return float((rig.tcp(q).translation - start.translation) @ d / (d @ d))

    with rig.server.lock:
        q_goal = rig.server.motion_executor.planned_end()
    origin, stamps, _ = _run_with_overrides(rig, rid, coordinate, q_goal)
    assert rig.tcp(rig.q()).isApprox(target, 1e-6)
    t, q, _ = _stream(rig, origin)
    p = rig.robot.fk_batch(q)[0]
    rel = p - start.translation
    u = rel @ d / (d @ d)
    assert np.max(np.linalg.norm(rel - np.outer(u, d), axis=1)) < 1e-6
    assert np.all(np.diff(u) >= -1e-9) and u[-1] == pytest.approx(1.0, abs=1e-9)
    # The setpoints stand still at 0 and move at half / full planned speed otherwise.
    s = u * np.linalg.norm(d)
    half = _speed_ratios(t, s, 0.02, (stamps[0.5] + 0.2, stamps[0.0]))
    full = _speed_ratios(t, s, 0.02, (stamps[1.0] + 0.1, t[-1] - 0.2))
    assert half.size > 50 and full.size > 20
    np.testing.assert_allclose(half, 0.5, rtol=1e-4)
    np.testing.assert_allclose(full, 1.0, rtol=1e-4)
    assert not np.any((t > stamps[0.0] + 0.5) & (t < stamps[1.0]))


def test_override_during_a_ptp_stays_on_the_joint_line(clean):
    rig = clean
    q0 = _rest(rig)
    goal = q0 + np.array([0.6, -0.3, 0.3, 0.0, 0.2, 0.0])
    accepted = rig.ptp(goal)
    rid = values_of(accepted)['request_id']
    d = goal - q0

    def coordinate(q):
        return float((q - q0) @ d / (d @ d))

    origin, stamps, _ = _run_with_overrides(rig, rid, coordinate, goal)
    t, q, qd = _stream(rig, origin)
    u = (q - q0) @ d / (d @ d)
    # Fully synchronised PTP: the straight line in joint space, at any override.
    assert np.max(np.abs(q - q0 - np.outer(u, d))) < 1e-9
    assert np.all(np.diff(u) >= -1e-12)
    # The published velocity is the warped one: along the line, at the override's share
    # of the planned cruise velocity (0.05 of the velocity limit on the leading joint).
    vmax = 0.05 * rig.robot.max_velocity
    cruise = np.min(vmax[d != 0] / np.abs(d[d != 0])) * np.linalg.norm(d)
    s = u * np.linalg.norm(d)
    half = _speed_ratios(t, s, cruise, (stamps[0.5] + 0.2, stamps[0.0]))
    full = _speed_ratios(t, s, cruise, (stamps[1.0] + 0.1, t[-1] - 0.2))
    assert half.size > 50 and full.size > 20
    np.testing.assert_allclose(half, 0.5, rtol=1e-6)
    np.testing.assert_allclose(full, 1.0, rtol=1e-6)
    at_half = (t > stamps[0.5] + 0.2) & (t < stamps[0.0])
    np.testing.assert_allclose(qd[at_half], np.tile(0.5 * cruise * d / np.linalg.norm(d),
                                                    (at_half.sum(), 1)), rtol=1e-6, atol=1e-9)
    assert all('speed_override' in values_of(m) for m in rig.status.messages)


def test_a_bad_override_is_refused_with_a_warn_and_the_override_kept(clean):
    rig = clean
    assert values_of(_override(rig, 0.4))['speed_override'] == '0.4'
    for value, shown in ((float('nan'), 'nan'), (1.5, '1.5'), (-0.2, '-0.2'),
                         (float('inf'), 'inf')):
        status = _override(rig, value)
        v = values_of(status)
        assert status.level == DiagnosticStatus.WARN and v['event'] == 'speed_override_refused'
        assert f'speed override {shown} is outside [0, 1]' in status.message
        assert 'the override stays at 0.4' in status.message and v['speed_override'] == '0.4'
    assert rig.server.motion_executor.override == 0.4
    # The override holds for the next motion: it starts at 0.4 of the planned speed.
    q0 = _rest(rig)
    goal = q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.05])
    rid = values_of(rig.ptp(goal))['request_id']
    started = rig.wait_event(rid, 'started')
    assert values_of(started)['speed_override'] == '0.4'
    rig.wait_event(rid, 'finished', timeout=60.0)
    check_stream(rig, goal)
    _, _, qd = _stream(rig, 0)
    assert np.max(np.abs(qd[:, 5])) == pytest.approx(0.4 * 0.05 * rig.robot.max_velocity[5],
                                                     rel=1e-9)


def test_override_during_a_jerk_ptp_keeps_the_jerk_limit(clean):
    # With ptp.profile jerk the ramps are S-curves: the published acceleration is
    # continuous, its finite differences between setpoints within joint_limits.max_jerk.
    rig = clean
    assert rig.set_params(ptp__profile='jerk')[0].successful
    try:
        q0 = _rest(rig)
        goal = q0 + np.array([0.6, -0.3, 0.3, 0.0, 0.2, 0.0])
        accepted = rig.ptp(goal)
        assert values_of(accepted)['profile'] == 'jerk'
        rid = values_of(accepted)['request_id']
        d = goal - q0

        def coordinate(q):
            return float((q - q0) @ d / (d @ d))

        origin, _, _ = _run_with_overrides(rig, rid, coordinate, goal)
    finally:
        assert rig.set_params(ptp__profile='trapezoid')[0].successful
    t, q, _ = _stream(rig, origin)
    qdd = np.array([m.points[0].accelerations for m in rig.setpoints.messages])
    jerk = np.diff(qdd, axis=0) / np.diff(t)[:, None]
    bad = np.flatnonzero(np.any(np.abs(jerk) > rig.robot.max_jerk * (1 + 1e-6), axis=1))
    assert bad.size == 0, (bad, t[bad], np.diff(t)[bad], qdd[bad], qdd[bad + 1], len(t))
    u = (q - q0) @ d / (d @ d)
    assert np.max(np.abs(q - q0 - np.outer(u, d))) < 1e-9
    assert np.all(np.diff(u) >= -1e-12)
