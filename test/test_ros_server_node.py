"""trajectory_server tests that need the node object: a broken planner, a raising callback.

Both nodes run in this process (:func:`rig.inprocess_rig`) so that a test can monkeypatch
the server; everything else is tested with the nodes in their own processes
(``test_ros_server.py``).
"""

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.srv import GetPlan
import pytest
from rig import check_stream, inprocess_rig, NS, values_of

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]


@pytest.fixture(scope='module')
def rig():
    with inprocess_rig({'ptp.velocity_scaling': 0.5, 'ptp.acceleration_scaling': 0.5}) as rig:
        yield rig


@pytest.fixture
def clean(rig):
    """Start each test at rest, not held, with fresh recorders."""
    return rig.clean(home=False)


def test_an_internal_error_is_reported_and_the_node_keeps_running(clean, monkeypatch):
    rig = clean
    q0 = rig.q()

    def broken(*args, **kwargs):
        raise RuntimeError('planner exploded')
    monkeypatch.setattr(rig.server.planner, 'plan_ptp_joints', broken)
    result = rig.ptp(q0 + 0.1)
    assert result.level == DiagnosticStatus.ERROR
    assert 'internal error (RuntimeError: planner exploded)' in result.message
    monkeypatch.setattr(rig.server.planner, 'plan_lin', broken)
    response = rig.call(GetPlan, 'move_lin', GetPlan.Request(goal=rig.pose_msg(rig.tcp(q0))))
    assert len(response.plan.poses) == 0
    assert 'planner exploded' in rig.wait_event(None, 'rejected').message
    monkeypatch.undo()
    result = rig.ptp(q0 + 0.1)
    assert result.level == DiagnosticStatus.OK, result.message
    rig.wait_event(values_of(result)['request_id'], 'finished')
    rig.wait_at(q0 + 0.1)


def test_a_raising_joint_states_callback_does_not_stop_the_stream(clean, monkeypatch):
    rig = clean
    q0 = rig.q()

    class Broken:
        def fk(self, q):
            raise RuntimeError('fk exploded')
    # ~/tcp_pose runs the FK only with a subscriber: record it, then break the FK.
    rig.record(PoseStamped, f'{NS}/tcp_pose')
    assert rig.wait_for(lambda: rig.server.tcp_pose_pub.get_subscription_count() > 0, 10.0)
    monkeypatch.setattr(rig.server, '_fk_robot', Broken())
    result = rig.ptp(q0 + 0.1)
    assert result.level == DiagnosticStatus.OK, result.message
    rig.wait_event(values_of(result)['request_id'], 'finished')
    rig.wait_at(q0 + 0.1)
    check_stream(rig, q0 + 0.1)
    assert rig.server._stream_thread.is_alive()
