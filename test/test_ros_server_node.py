"""trajectory_server tests that need the node object: a broken planner, a raising callback,
the thread that plans the request topics.

Both nodes run in this process (:func:`rig.inprocess_rig`) so that a test can monkeypatch
the server; everything else is tested with the nodes in their own processes
(``test_ros_server.py``).
"""

import os
import threading

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.srv import GetPlan
import numpy as np
import pinocchio as pin
import pytest
from rig import check_stream, inprocess_rig, NS, values_of

from cp_ptp_planner.ros.setpoint_stream import set_realtime

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]


@pytest.fixture(scope='module')
def rig():
    # request_priority 10: the request thread's real-time path (normal scheduling is the
    # default, tested with every other rig).
    with inprocess_rig({'ptp.velocity_scaling': 0.5, 'ptp.acceleration_scaling': 0.5,
                        'request_priority': 10}) as rig:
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


def _fifo_allowed(priority):
    """Tell whether this process may give a thread SCHED_FIFO ``priority`` (a throwaway one)."""
    out = []
    thread = threading.Thread(target=lambda: out.append(
        set_realtime(priority, threading.get_native_id()) is None))
    thread.start()
    thread.join()
    return out[0]


def test_topic_requests_are_planned_by_the_request_thread_one_at_a_time_with_services(
        clean, monkeypatch):
    # A ~/lin is taken and planned by the server's request thread (no executor round
    # trip), at request_priority where the process may; a ~/move_lin called while it plans
    # (the executor's thread) begins planning only after the topic request's planning ended.
    rig = clean
    server = rig.server
    q0 = rig.q()
    tcp = rig.tcp(q0)
    first = pin.SE3(tcp.rotation, tcp.translation + np.array([0.0, 0.05, 0.0]))
    original = server.planner.plan_lin
    calls, planning, release = [], threading.Event(), threading.Event()

    def recording(q, goal, **kwargs):
        calls.append(('begin', threading.current_thread().name, os.sched_getscheduler(0),
                      os.sched_getparam(0).sched_priority))
        if len(calls) == 1:
            planning.set()
            assert release.wait(20.0)
        try:
            return original(q, goal, **kwargs)
        finally:
            calls.append(('end', threading.current_thread().name))
    monkeypatch.setattr(server.planner, 'plan_lin', recording)
    rig.pub(PoseStamped, 'lin').publish(rig.pose_msg(first))
    assert planning.wait(20.0)
    answer = []
    caller = threading.Thread(target=lambda: answer.append(rig.call(
        GetPlan, 'move_lin', GetPlan.Request(goal=rig.pose_msg(tcp)))))
    caller.start()
    try:
        # The service is dispatched by the executor meanwhile, and waits for the lock.
        assert not rig.wait_for(lambda: len(calls) > 1, 1.0), calls
    finally:
        release.set()
        caller.join(40.0)
    assert answer and len(answer[0].plan.poses) > 0
    requests = f'{server.get_name()}_requests'
    assert [c[:2] for c in calls] == [('begin', requests), ('end', requests),
                                      ('begin', calls[2][1]), ('end', calls[2][1])]
    assert calls[2][1] != requests
    priority = server.settings.request_scheduling_priority
    assert priority == 10
    if _fifo_allowed(priority):
        assert calls[0][2:] == (os.SCHED_FIFO, priority)
    else:
        assert calls[0][2] == os.SCHED_OTHER
    assert calls[2][2] == os.SCHED_OTHER        # the executor's threads are not raised
    monkeypatch.undo()
    assert rig.wait_idle()
    rig.wait_at(q0)


def test_the_queued_joint_states_are_taken_at_the_hand_over_and_a_resync_plans_again(
        clean, monkeypatch):
    # A LIN from rest plans from the executor's rest position and takes the queued
    # joint_states once, at the hand-over. When they show the arm moved elsewhere (still
    # there for longer than the settle time, beyond the resync tolerance), the executor
    # restarts from them and the request is planned again from there.
    rig = clean
    server = rig.server
    q0 = rig.q()
    moved = q0.copy()
    moved[5] += 0.004                       # > RESYNC_TOLERANCE, a small step for arm_sim
    takes, plans = [], []
    take = server._take_joint_states
    request_thread = f'{server.get_name()}_requests'

    def recording_take():
        take()
        if threading.current_thread().name != request_thread:
            return                          # the poller's takes
        takes.append(len(plans))
        if len(plans) == 1:                 # as if the arm had been still at `moved`
            now = server._now()
            server._joint_state = moved.copy()
            server._joint_state_time = now
            server._joint_state_moved_time = now - 1.0
            server._last_setpoint_time = min(server._last_setpoint_time, now - 1.0)
    plan_lin = server.planner.plan_lin

    def recording_plan(q, goal, *args, **kwargs):
        plans.append(np.array(q, dtype=float))
        return plan_lin(q, goal, *args, **kwargs)
    monkeypatch.setattr(server, '_take_joint_states', recording_take)
    monkeypatch.setattr(server.planner, 'plan_lin', recording_plan)
    start = rig.tcp(q0)
    result = rig.lin(pin.SE3(start.rotation, start.translation + [0.0, 0.03, 0.0]))
    assert result.level == DiagnosticStatus.OK, result.message
    monkeypatch.undo()
    assert takes == [1, 2]                  # none before the first plan, one per hand-over
    assert len(plans) == 2
    np.testing.assert_array_equal(plans[0], q0)
    np.testing.assert_allclose(plans[1], moved, atol=1e-12)
    rid = values_of(result)['request_id']
    started = rig.wait_event(rid, 'started')
    assert started is not None
    rig.wait_event(rid, 'finished')
    # Streamed from there: the first setpoints are near `moved`, not near q0 (0.004 rad).
    first = np.array(rig.setpoints.messages[0].points[0].positions)
    assert np.max(np.abs(first - moved)) < 1e-3, first - moved
