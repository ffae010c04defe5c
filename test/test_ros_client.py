"""MotionClient and running_nodes: scripts drive the nodes as processes, as users do."""

import os
import time

import numpy as np
import pinocchio as pin
import pytest
import rclpy
from rclpy.context import Context
from rclpy.signals import SignalHandlerOptions
from ros_helpers import RacedContext

from cp_ptp_planner.client import MotionClient, MotionRejected, ParameterRefused
from cp_ptp_planner.ros import conversions
from cp_ptp_planner.testing import NodeFailed, running_nodes

pytestmark = [pytest.mark.ros]


def test_close_takes_a_shutdown_by_rclpys_signal_thread_as_done():
    # In a script that called rclpy.init() too, a Ctrl-C makes rclpy's signal thread shut
    # the client's own context down, maybe inside close()'s try_shutdown (RacedContext
    # makes that certain): close() ends without an error, the context down.
    context = Context()
    rclpy.init(args=[], context=context, domain_id=int(os.environ['ROS_DOMAIN_ID']),
               signal_handler_options=SignalHandlerOptions.NO)
    client = MotionClient.__new__(MotionClient)     # close() alone: no server needed
    client.context = RacedContext(context)
    client.close()
    assert not context.ok()


@pytest.mark.timeout(120)
def test_two_clients_on_one_server_each_get_their_own_statuses():
    with running_nodes(parameters={'cartesian.max_velocity': 0.5}):
        with MotionClient(node_name='client_a', keep_statuses=4) as a, \
                MotionClient(node_name='client_b') as b:
            start = a.tcp_pose()
            goals = [pin.SE3(start.rotation, start.translation + d)
                     for d in ([0.0, 0.05, 0.0], [0.0, 0.05, 0.05], [0.0, 0.0, 0.05], [0, 0, 0])]
            # Interleaved, without waiting: the server queues all four.
            handles = [(a if k % 2 == 0 else b).lin(g) for k, g in enumerate(goals)]
            results = [h.wait(timeout=60) for h in handles]
            ids = [int(r.request_id) for r in results]
            assert len(set(ids)) == 4 and all(r.status == 'finished' for r in results)
            # One client's requests keep their order (one publisher, reliable); between two
            # clients the server takes them as they arrive, which DDS does not order.
            assert ids[0] < ids[2] and ids[1] < ids[3], f'request ids {ids}'
            for handle, result in zip(handles, results):
                assert result.values['request_stamp'] == handle.request_stamp
                assert all(v['request_stamp'] == handle.request_stamp
                           for _, v, _ in handle.events)
                assert [e for e, _, _ in handle.events] == ['accepted', 'started', 'finished']
            # The stamps are unique across both clients.
            assert len({h.request_stamp for h in handles}) == 4
            # Bounded memory: the newest statuses only, ended requests forgotten by the
            # client (their handles keep their statuses, above). The last finished status
            # (of b's request) may reach a after b: wait for all 12.
            deadline = time.monotonic() + 30.0
            while a.status_count < 12 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert a.status_count >= 12 and len(a.statuses) == 4
            assert a.statuses_since(a.status_count - 2) == a.statuses[-2:]
            assert a.statuses_since(0) == a.statuses
            assert not a._by_stamp and not a._by_id and not b._by_stamp and not b._by_id
            # The arm ends at the goal of the request the server took last.
            last = max(range(4), key=lambda k: ids[k])
            try:
                a.wait_at(results[last].position)
            except TimeoutError as err:
                pytest.fail(f'{err}; request ids {ids}, statuses of a: {a.statuses}')
            assert np.linalg.norm(a.tcp_pose().translation - goals[last].translation) < 1e-6


@pytest.mark.timeout(120)
def test_rejections_timeouts_and_refused_parameters_say_why():
    with running_nodes():
        with MotionClient() as robot:
            start = robot.tcp_pose()
            with pytest.raises(MotionRejected, match='beyond the reach') as rejected:
                robot.lin(pin.SE3(start.rotation, np.array([3.0, 0.0, 0.3]))).wait()
            assert rejected.value.request_id and rejected.value.values['event'] == 'rejected'
            # The same request through the accepted() wait.
            with pytest.raises(MotionRejected, match='collinear'):
                p = start.translation
                robot.circ(p + [0.05, 0, 0], pin.SE3(start.rotation, p + [0.1, 0, 0])).accepted()
            with pytest.raises(ParameterRefused, match=r'ptp\.velocity_scaling.*\(0, 1\]'):
                robot.set_parameters({'ptp.velocity_scaling': 0})
            robot.set_parameters({'ptp.velocity_scaling': 1})      # an int for a double
            assert robot.get_parameters(['ptp.velocity_scaling']) == {
                'ptp.velocity_scaling': 1.0}
            q = robot.joint_positions() + 0.05
            motion = robot.ptp(q)
            with pytest.raises(TimeoutError, match='finished/stopped status'):
                motion.wait(timeout=0.0)
            assert motion.wait(timeout=30).status == 'finished'
    with pytest.raises(TimeoutError, match='trajectory_server'):
        MotionClient(timeout=0.5)


@pytest.mark.timeout(60)
def test_running_nodes_raises_with_the_output_of_a_node_that_cannot_start():
    with pytest.raises(NodeFailed) as failed:
        with running_nodes(parameters={'ptp.velocity_scaling': 0.0}):
            pass
    text = str(failed.value)
    assert 'trajectory_server exited with status 1' in text
    assert 'ptp.velocity_scaling = 0 is out of range' in text


def test_request_stamps_round_trip_exactly():
    from builtin_interfaces.msg import Time
    for sec, nanosec in ((0, 0), (1797593860, 290171545), (5, 7)):
        text = conversions.stamp_text(Time(sec=sec, nanosec=nanosec))
        assert conversions.stamp_from_text(text) == (sec, nanosec)
    assert conversions.stamp_text(Time(sec=5, nanosec=7)) == '5.000000007'
    # The statuses' ``stamp`` (node clock in ns) in the same exact form.
    from cp_ptp_planner.ros.status_report import stamp_text_ns
    assert stamp_text_ns(1797593860_290171545) == '1797593860.290171545'
    assert stamp_text_ns(2_000_000_000) == '2.000000000'
    with pytest.raises(Exception, match='9-digit'):
        conversions.stamp_from_text('5.7')
    values = [0.1, -1.2345678901234567, 3.0]
    text = conversions.exact_vector_text(values)
    assert [float(v) for v in text.strip('[]').split(',')] == values
