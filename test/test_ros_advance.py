"""Advance run through the real topics: queued LINs and PTPs blended into the running motion."""

from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Path
import numpy as np
import pinocchio as pin
import pytest
from rig import check_stream, process_rig, values_of, wait_for
from ros_helpers import stamp_ns

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]

RADIUS = 0.04


@pytest.fixture(scope='module')
def rig():
    with process_rig({'blend_radius': RADIUS}) as rig:
        yield rig


def _vector(text):
    return np.array([float(x) for x in text.strip('[]').split(',')])


def _stream(rig):
    msgs = rig.setpoints.messages
    q = np.array([m.points[0].positions for m in msgs])
    qd = np.array([m.points[0].velocities for m in msgs])
    return q, qd


def _qd_continuous(rig):
    """No velocity step beyond what the acceleration limit allows between two stamps."""
    q, qd = _stream(rig)
    dt = np.diff([stamp_ns(m) for m in rig.setpoints.messages]) * 1e-9
    step = np.abs(np.diff(qd, axis=0))
    assert np.all(step <= 1.01 * rig.robot.max_acceleration * dt[:, None] + 1e-9)


def _check_flown_by(rig, rids, q_goal, corners, near=0.005):
    """Each request but the last ended blended into the next, flying by its corner.

    The stream is continuous and within the limits, the arm without a fault, no stop and
    no drop; the TCP passes within the sphere of each corner but not through it (not
    nearer than ``near``, m).
    """
    for k in range(len(rids) - 1):
        fin = rig.wait_event(rids[k], 'finished')
        assert fin['blended'] == 'True' and float(fin['blend_radius_end']) == RADIUS
        assert fin['blended_into'] == rids[k + 1]
    assert not rig.events(None, 'stopped') and not rig.events(None, 'dropped')
    check_stream(rig, q_goal)
    _qd_continuous(rig)
    assert not rig.arm_faults(), rig.arm_faults()
    q, qd = _stream(rig)
    assert np.linalg.norm(qd[1:-1], axis=1).min() > 1e-6
    tcp = rig.robot.fk_batch(q)[0]
    for corner in corners:
        d = np.linalg.norm(tcp - corner, axis=1)
        assert near < d.min() <= RADIUS + 1e-6


def test_three_queued_lins_are_blended_into_one_continuous_motion(rig):
    # A slow first LIN (12 s): the queued requests arrive while it is early. They are
    # planned at the default speed, so their blends (which re-plan the last second of the
    # first LIN and all of the new one) are quick to plan.
    rig.clean(blend_radius=RADIUS, cartesian__max_velocity=0.02)
    start = rig.tcp(rig.q())
    offsets = [[0.0, -0.25, 0.0], [0.0, -0.25, -0.12], [0.0, -0.1, -0.12]]
    goals = [pin.SE3(start.rotation, start.translation + o) for o in offsets]
    statuses = [rig.lin(goals[0])]
    assert all(r.successful for r in rig.set_params(cartesian__max_velocity=0.25))
    statuses += [rig.lin(g) for g in goals[1:]]
    values = [values_of(s) for s in statuses]
    assert all(s.level == DiagnosticStatus.OK for s in statuses), \
        [s.message for s in statuses]
    rids = [v['request_id'] for v in values]
    assert values[0]['on_new_request'] == 'start'
    assert float(values[0]['blend_radius_start']) == 0.0
    for k in (1, 2):
        v = values[k]
        assert v['on_new_request'] == 'blend', statuses[k].message
        assert v['blended_from'] == rids[k - 1]
        assert float(v['blend_radius_start']) == RADIUS
        assert float(v['blend_radius_end']) == 0.0
        assert f'blended into request {rids[k - 1]}' in statuses[k].message
        assert f'blend radius {RADIUS:.4g} m at its start' in statuses[k].message
    last = rig.wait_event(rids[2], 'finished', timeout=60.0)
    q_goal = _vector(last['position'])
    rig.wait_at(q_goal)
    assert rig.tcp(q_goal).isApprox(goals[2], 1e-5)
    _check_flown_by(rig, rids, q_goal, [g.translation for g in goals[:2]])


def test_a_request_after_the_sphere_is_entered_is_not_blended(rig):
    # Slow: once inside the sphere the first LIN runs for another 2.4 s at least, so the
    # second request is certain to arrive while it runs, and too late.
    rig.clean(blend_radius=RADIUS, cartesian__max_velocity=0.015)
    start = rig.tcp(rig.q())
    g1 = pin.SE3(start.rotation, start.translation + [0.0, -0.1, 0.0])
    g2 = pin.SE3(start.rotation, start.translation + [0.0, -0.1, -0.1])
    first = values_of(rig.lin(g1))
    # Wait (on joint_states) until the TCP is inside the first LIN's sphere.
    assert wait_for(lambda: np.linalg.norm(rig.tcp(rig.q()).translation - g1.translation)
                    < 0.9 * RADIUS, 60.0)
    status = rig.lin(g2)
    v = values_of(status)
    assert status.level == DiagnosticStatus.OK, status.message
    assert v['on_new_request'] == 'queue', status.message
    assert 'not blended: request arrived' in v['not_blended'] and 's too late' in \
        v['not_blended'], v['not_blended']
    assert 'not blended: request arrived' in status.message
    late = float(v['not_blended'].split('arrived ')[1].split(' s')[0])
    assert late > 0.0
    # The first LIN stops exactly at its goal; then the second one runs.
    fin = rig.wait_event(first['request_id'], 'finished', timeout=60.0)
    assert 'blended' not in fin
    q1 = _vector(fin['position'])
    assert rig.tcp(q1).isApprox(g1, 1e-5)
    end = rig.wait_event(v['request_id'], 'finished', timeout=60.0)
    q2 = _vector(end['position'])
    rig.wait_at(q2)
    check_stream(rig, q2)
    _qd_continuous(rig)
    # An exact stop: the stream passes through the corner (to within one period of the
    # braking end), at rest there.
    q, qd = _stream(rig)
    d = np.linalg.norm(rig.robot.fk_batch(q)[0] - g1.translation, axis=1)
    k = int(np.argmin(d))
    assert d[k] <= 1e-5 and np.max(np.abs(qd[k])) <= 1e-2
    assert not rig.arm_faults(), rig.arm_faults()


PTP_STEP = np.array([0.4, 0.3, -0.3, 0.2, 0.1, 0.2])


def _check_blended_pair(rig, statuses, corner, more=(), radii=None, near=0.005):
    """Request 2 blended into request 1 at ``corner``; both done; the stream continuous.

    ``more``: corners of request 2 itself (flown by too); ``radii``: the ``blend_radii``
    of request 2's accepted status (the junction into it first).
    """
    values = [values_of(s) for s in statuses]
    assert all(s.level == DiagnosticStatus.OK for s in statuses), \
        [s.message for s in statuses]
    rids = [v['request_id'] for v in values]
    v = values[1]
    assert v['on_new_request'] == 'blend', statuses[1].message
    assert v['blended_from'] == rids[0]
    assert float(v['blend_radius_start']) == RADIUS
    assert float(v['blend_radius_end']) == 0.0
    assert f'blend radius {RADIUS:.4g} m at its start' in statuses[1].message
    if radii is not None:
        assert v['blend_radii'] == radii, statuses[1].message
        assert f'blend radii [{radii}] m' in statuses[1].message
    last = rig.wait_event(rids[1], 'finished', timeout=60.0)
    q_goal = _vector(last['position'])
    rig.wait_at(q_goal)
    _check_flown_by(rig, rids, q_goal, [corner, *more], near)
    return q_goal


def test_a_ptp_queued_behind_a_lin_is_blended(rig):
    # A slow first LIN (10 s); the PTP is planned at the default speeds.
    rig.clean(blend_radius=RADIUS, cartesian__max_velocity=0.01)
    start = rig.tcp(rig.q())
    g1 = pin.SE3(start.rotation, start.translation + [0.1, 0.0, 0.0])
    statuses = [rig.lin(g1)]
    assert all(r.successful for r in rig.set_params(cartesian__max_velocity=0.25))
    q_ptp = rig.robot.home + PTP_STEP
    statuses.append(rig.ptp(q_ptp))
    q_goal = _check_blended_pair(rig, statuses, g1.translation)
    np.testing.assert_allclose(q_goal, q_ptp, atol=1e-9)


def test_a_lin_queued_behind_a_ptp_is_blended(rig):
    # A slow first PTP (about 9 s at 1.5 % of the joint speeds); the LIN at full speed.
    rig.clean(blend_radius=RADIUS)
    assert all(r.successful for r in rig.set_params(ptp__velocity_scaling=0.015))
    q_ptp = rig.robot.home + PTP_STEP
    statuses = [rig.ptp(q_ptp)]
    assert all(r.successful for r in rig.set_params(ptp__velocity_scaling=1.0))
    corner = rig.tcp(q_ptp)
    g2 = pin.SE3(corner.rotation, corner.translation + [0.0, 0.0, -0.12])
    statuses.append(rig.lin(g2))
    q_goal = _check_blended_pair(rig, statuses, corner.translation)
    assert rig.tcp(q_goal).isApprox(g2, 1e-5)


def test_a_queued_request_the_advance_run_does_not_take_says_why(rig):
    # A spline queued behind a running LIN with blend_radius > 0: not blended, and the
    # accepted status says so; the LIN stops exactly at its goal, then the spline runs.
    rig.clean(blend_radius=RADIUS, cartesian__max_velocity=0.02)
    start = rig.tcp(rig.q())
    g1 = pin.SE3(start.rotation, start.translation + [0.0, -0.1, 0.0])
    first = values_of(rig.lin(g1))
    assert all(r.successful for r in rig.set_params(cartesian__max_velocity=0.25))
    poses = [pin.SE3(start.rotation, g1.translation + o)
             for o in ([0.0, -0.03, -0.02], [0.0, -0.06, -0.05])]
    status = rig.spline(poses)
    v = values_of(status)
    assert status.level == DiagnosticStatus.OK, status.message
    assert v['on_new_request'] == 'queue', status.message
    assert v['not_blended'].startswith('not blended: a spline from /trajectory_server/spline '
                                       'starts after an exact stop'), v['not_blended']
    assert float(v['blend_radius_start']) == 0.0
    fin = rig.wait_event(first['request_id'], 'finished', timeout=60.0)
    assert 'blended' not in fin
    end = rig.wait_event(v['request_id'], 'finished', timeout=60.0)
    q2 = _vector(end['position'])
    rig.wait_at(q2)
    check_stream(rig, q2)
    assert not rig.arm_faults(), rig.arm_faults()


def _lin_path(rig, poses):
    return rig.send(Path, 'lin_path', Path(poses=[rig.pose_msg(p) for p in poses]))


def test_a_lin_path_queued_behind_a_lin_is_blended_at_every_corner(rig):
    # A slow first LIN (25 s: room for the planning of the three LINs under load, with a
    # lead from the blends of the tests before); the LIN path (three corners) at the
    # default speed blends into it at its goal and keeps its own blended corners.
    rig.clean(blend_radius=RADIUS, cartesian__max_velocity=0.006)
    start = rig.tcp(rig.q())
    g1 = pin.SE3(start.rotation, start.translation + [0.0, -0.15, 0.0])
    statuses = [rig.lin(g1)]
    assert all(r.successful for r in rig.set_params(cartesian__max_velocity=0.25))
    poses = [pin.SE3(start.rotation, g1.translation + o)
             for o in ([0.0, 0.0, -0.1], [0.0, 0.1, -0.1], [0.1, 0.1, -0.1])]
    statuses.append(_lin_path(rig, poses))
    q_goal = _check_blended_pair(rig, statuses, g1.translation,
                                 [p.translation for p in poses[:2]],
                                 radii=f'{RADIUS:.4g}, {RADIUS:.4g}, {RADIUS:.4g}')
    assert values_of(statuses[1])['motion_type'] == 'lin_path'
    assert rig.tcp(q_goal).isApprox(poses[-1], 1e-5)


def test_a_lin_queued_behind_a_running_lin_path_is_blended_at_its_last_goal(rig):
    # A slow LIN path (two LINs, about 13 s); the LIN queued behind it blends at the
    # path's last goal (the path's own corner stays blended too).
    rig.clean(blend_radius=RADIUS, cartesian__max_velocity=0.015)
    start = rig.tcp(rig.q())
    poses = [pin.SE3(start.rotation, start.translation + o)
             for o in ([0.0, -0.1, 0.0], [0.0, -0.1, -0.1])]
    statuses = [_lin_path(rig, poses)]
    assert values_of(statuses[0])['blend_radii'] == f'{RADIUS:.4g}'
    assert all(r.successful for r in rig.set_params(cartesian__max_velocity=0.25))
    g3 = pin.SE3(start.rotation, poses[-1].translation + [0.0, 0.1, 0.0])
    statuses.append(rig.lin(g3))
    q_goal = _check_blended_pair(rig, statuses, poses[-1].translation,
                                 [poses[0].translation])
    assert rig.tcp(q_goal).isApprox(g3, 1e-5)


def test_a_multi_point_ptp_queued_behind_a_ptp_is_blended(rig):
    # A slow first PTP (about 13 s); two PTP points queued at full speed, blended at the
    # first PTP's goal and at their own middle point (PTP-PTP: the transitions pass
    # within the spheres, in joint space).
    # With ptp.profile sine (the first PTP's, an exact stop) the blended one says that it
    # is timed time-optimally instead.
    rig.clean(blend_radius=RADIUS)
    assert all(r.successful for r in rig.set_params(ptp__velocity_scaling=0.01,
                                                    ptp__profile='sine'))
    try:
        q1 = rig.robot.home + PTP_STEP
        statuses = [rig.ptp(q1)]
        assert values_of(statuses[0])['profile'] == 'sine'
        assert 'blend_timing' not in values_of(statuses[0])
        assert all(r.successful for r in rig.set_params(ptp__velocity_scaling=1.0))
        q2 = q1 + np.array([-0.3, 0.2, 0.2, -0.1, 0.3, 0.0])
        q3 = q2 + np.array([-0.2, -0.3, 0.1, 0.2, -0.1, 0.3])
        statuses.append(rig.ptp(q2, q3))
        v = values_of(statuses[1])
        assert 'not with ptp.profile sine' in v.get('blend_timing', ''), statuses[1].message
        assert 'not with ptp.profile sine' in statuses[1].message
        q_goal = _check_blended_pair(rig, statuses, rig.tcp(q1).translation,
                                     [rig.tcp(q2).translation],
                                     radii=f'{RADIUS:.4g}, {RADIUS:.4g}', near=0.0)
        np.testing.assert_allclose(q_goal, q3, atol=1e-9)
    finally:
        rig.set_params(ptp__velocity_scaling=1.0, ptp__profile='trapezoid')
