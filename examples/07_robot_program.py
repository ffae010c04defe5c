"""A robot program as a plain Python script: PTP, LIN, CIRC and a stop, with checks.

No launch file: ``running_nodes`` starts arm_sim and trajectory_server as processes and
stops them at the end; ``MotionClient`` sends one request per line and waits for its
statuses. Run it with ``python examples/07_robot_program.py``.
"""

import os
import time

import numpy as np
import pinocchio as pin

from cp_ptp_planner.client import MotionClient, MotionRejected, MotionStopped
from cp_ptp_planner.testing import running_nodes

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')   # DDS on loopback

with running_nodes(robot='ur5', parameters={'sampling_rate': 250}), MotionClient() as robot:
    robot.home().wait(timeout=30)

    # PTP in joint space: every joint arrives together (sync mode, the default).
    q_goal = [0.5, -1.2, 1.2, -1.57, -1.57, 0.0]
    result = robot.ptp(q_goal).wait(timeout=30)
    robot.wait_at(q_goal)
    print(f'PTP: {result.duration:.3f} s, peak joint velocity '
          f'{float(result.values["peak_velocity_fraction"]):.0%} of the limit')

    # LIN: 10 cm along y, the orientation kept.
    start = robot.tcp_pose()
    goal = pin.SE3(start.rotation, start.translation + [0.0, 0.1, 0.0])
    robot.wait_at(robot.lin(goal).wait(timeout=30).position)
    assert np.linalg.norm(robot.tcp_pose().translation - goal.translation) < 1e-5

    # CIRC: a half circle through a via point, back to the start.
    via, end = goal.translation + [0.05, -0.05, 0.0], start
    result = robot.circ(via, end).wait(timeout=30)
    robot.wait_at(result.position)        # the arm follows its last setpoint
    assert np.linalg.norm(robot.tcp_pose().translation - end.translation) < 1e-5

    # A slow LIN, stopped a third of the way: it brakes on its line and says where.
    robot.set_parameters({'cartesian.max_velocity': 0.05})
    far = pin.SE3(end.rotation, end.translation + [0.0, 0.0, 0.15])
    motion = robot.lin(far)               # about 3.5 s
    motion.accepted(timeout=30)
    time.sleep(1.0)
    print(robot.stop())
    try:
        motion.wait(timeout=30)
        raise AssertionError('the LIN finished: the stop came too late')
    except MotionStopped as stop:
        assert float(stop.values['progress']) < 1.0
        print(f'stopped at {float(stop.values["progress"]):.0%} of the LIN: {stop}')

    # A goal out of reach is refused before anything moves, with the reason.
    try:
        robot.lin(pin.SE3(start.rotation, np.array([3.0, 0.0, 0.3]))).wait(timeout=30)
        raise AssertionError('a goal 3 m away was accepted')
    except MotionRejected as why:
        print(f'refused: {why}')
