"""Blending through the real topics: ~/lin_path and a multi-point ~/ptp with blend_radius."""

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
import numpy as np
import pinocchio as pin
import pytest
from rig import check_stream, process_rig, values_of

from cp_ptp_planner.ros import conversions

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]


@pytest.fixture(scope='module')
def rig():
    with process_rig({'blend_radius': 0.03}) as rig:
        yield rig


@pytest.fixture
def clean(rig):
    return rig.clean(blend_radius=0.03)


def _no_fault(rig):
    assert not rig.arm_faults(), rig.arm_faults()


def test_lin_path_blends_the_corners_with_a_continuous_stream(clean):
    rig = clean
    start = rig.tcp(rig.q())
    path = Path()
    corners = [[0.12, 0.0, 0.0], [0.12, 0.12, 0.0], [0.0, 0.12, 0.0]]
    for c in corners:
        pose = pin.SE3(start.rotation, start.translation + c)
        path.poses.append(PoseStamped(pose=conversions.se3_to_pose(pose)))
    result = rig.send(Path, 'lin_path', path)
    v = values_of(result)
    assert result.level == DiagnosticStatus.OK, result.message
    assert v['event'] == 'accepted' and v['motion_type'] == 'lin_path'
    assert v['blend_radii'] == '0.03, 0.03'
    assert 'blend radii [0.03, 0.03] m' in result.message
    finished = rig.wait_event(v['request_id'], 'finished')
    q_goal = np.array([float(x) for x in finished['position'].strip('[]').split(',')])
    rig.wait_at(q_goal)
    goal = pin.SE3(start.rotation, start.translation + corners[-1])
    assert rig.tcp(q_goal).isApprox(goal, 1e-5)
    check_stream(rig, q_goal)
    _no_fault(rig)
    # Fly-by: the TCP never reaches the two corners, it passes within the 3 cm spheres.
    q = np.array([m.points[0].positions for m in rig.setpoints.messages])
    tcp = rig.robot.fk_batch(q)[0]
    for c in corners[:2]:
        d = np.linalg.norm(tcp - (start.translation + c), axis=1)
        assert 0.005 < d.min() <= 0.03 + 1e-6


def test_multi_point_ptp_is_blended_and_a_timed_point_stops(clean):
    rig = clean
    q0 = rig.q()
    pts = [q0 + [0.3, -0.2, 0.2, 0.0, 0.1, 0.0], q0 + [0.5, 0.0, -0.1, 0.2, 0.0, 0.3],
           q0 + [0.2, 0.1, 0.0, 0.0, 0.0, 0.0]]
    result = rig.ptp(*pts)
    v = values_of(result)
    assert result.level == DiagnosticStatus.OK, result.message
    assert v['motion_type'] == 'ptp'
    radii = [float(r) for r in v['blend_radii'].split(',')]
    assert len(radii) == 2 and all(0.0 < r <= 0.03 for r in radii), v
    rig.wait_event(v['request_id'], 'finished')
    rig.wait_at(pts[-1])
    check_stream(rig, pts[-1])
    _no_fault(rig)
    # The stream does not stop at the intermediate points.
    qd = np.array([m.points[0].velocities for m in rig.setpoints.messages])
    assert np.linalg.norm(qd[1:-1], axis=1).min() > 1e-6
    # With a time_from_start the points are exact stops, and the status says so.
    rig.setpoints.clear()
    result = rig.ptp(q0 + [0.1, 0.0, 0.0, 0.0, 0.0, 0.0], q0, times=[2.0, 4.0])
    v = values_of(result)
    assert 'exact stops' in v['blend_reasons'] and 'exact stops' in result.message
    rig.wait_event(v['request_id'], 'finished')
    rig.wait_at(q0)
    check_stream(rig, q0)
    _no_fault(rig)
