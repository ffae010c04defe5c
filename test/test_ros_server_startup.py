"""trajectory_server start-up: other robots, no joint_states yet, bad parameters."""

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pytest
from ros_helpers import RosHarness
from std_srvs.srv import Trigger
from test_ros_server_helpers import Rig, values_of

from cp_ptp_planner.ros.trajectory_server import TrajectoryServer

pytestmark = [pytest.mark.ros]


@pytest.mark.timeout(90)
def test_panda_starts_and_moves():
    with RosHarness() as ros:
        rig = Rig(ros, robot='panda')
        assert len(rig.names) == 7 and rig.robot.tip_frame == 'panda_hand_tcp'
        q0 = rig.q()
        goal = q0 + [0.2, -0.1, 0.0, 0.1, 0.0, 0.1, 0.2]
        result = rig.ptp(goal)
        assert result.level == DiagnosticStatus.OK, result.message
        rig.wait_event('finished', values_of(result)['request_id'])
        rig.wait_at(goal)


@pytest.mark.timeout(60)
def test_requests_before_joint_states_are_rejected_then_home_mode():
    with RosHarness() as ros:
        rig = Rig(ros, arm=False)
        result = rig.ptp(rig.robot.home)
        assert result.level == DiagnosticStatus.ERROR
        assert 'no joint_states received yet' in result.message
        response = rig.call(Trigger, 'go_home', Trigger.Request())
        assert not response.success and 'joint_states' in response.message
    with RosHarness() as ros:
        rig = Rig(ros, {'initial_state': 'home'}, arm=False)
        goal = rig.robot.home + 0.1
        result = rig.ptp(goal)
        assert result.level == DiagnosticStatus.OK, result.message
        rig.wait_event('finished', values_of(result)['request_id'])
        last = rig.setpoints.wait_for_message(
            lambda m: np.allclose(m.points[0].positions, goal, rtol=0, atol=1e-12), 10.0)
        assert last is not None and not any(last.points[0].velocities)


@pytest.mark.timeout(60)
def test_invalid_start_parameters_stop_the_node_with_the_reason():
    with RosHarness() as ros:
        with pytest.raises(Exception, match=r'ptp\.velocity_scaling = 0 is out of range'):
            ros.make_node(TrajectoryServer, 'trajectory_server',
                          {'ptp.velocity_scaling': 0.0})
        with pytest.raises(Exception, match='unknown robot'):
            ros.make_node(TrajectoryServer, 'trajectory_server', {'robot': 'r2d2'})
