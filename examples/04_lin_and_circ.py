"""Cartesian motion: a straight line (LIN) and an arc (CIRC), then into joint space.

plan_lin / plan_circ time the TCP along its path under Cartesian limits (speed and
acceleration of the TCP, and of its rotation). to_joint_trajectory() solves the IK at
every sample, computes exact joint velocities and accelerations from the Jacobian and
checks every joint limit; a motion too fast for a joint is slowed down, not rejected.

Run: python examples/04_lin_and_circ.py
"""

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core.cartesian import CartesianLimits, plan_circ, plan_lin
from cp_ptp_planner.core.joint_path import to_joint_trajectory
from cp_ptp_planner.core.kinematics import RobotModel

robot = RobotModel.load('ur5')
start = robot.fk(robot.home)
goal = pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.5])) @ start.rotation,
               start.translation + [-0.1, 0.2, -0.1])
limits = CartesianLimits(max_velocity=0.25, max_acceleration=1.0,            # m/s, m/s^2
                         max_angular_velocity=0.5, max_angular_acceleration=2.0)

lin = plan_lin(start, goal, limits)
P, R = lin.sample_arrays(np.linspace(0.0, lin.duration, 50))
# Every sample lies on the segment from start to goal.
d = goal.translation - start.translation
off_line = np.linalg.norm(np.cross(P - start.translation, d), axis=1) / np.linalg.norm(d)
print(f'LIN: {lin.duration:.3f} s, largest distance from the line {off_line.max():.1e} m')

# An arc through a via point (position only) to the goal.
circ = plan_circ(start, start.translation + [-0.05, 0.1, 0.05], goal, limits)
print(f'CIRC: {circ.duration:.3f} s, radius {circ.path.radius:.4f} m, '
      f'centre {np.round(circ.circle_center, 4)}')

# Into joint space at 250 Hz, from the home configuration.
jt = to_joint_trajectory(lin, robot, robot.home, rate=250.0)
print(f'LIN in joint space: {jt.positions.shape[0]} samples, slow-down '
      f'{jt.slowdown_factor:.3f}, TCP path deviation {jt.max_path_deviation:.1e} m')

# Far too fast for the joints: slowed down until every joint limit holds.
fast = plan_lin(start, goal, CartesianLimits(2.0, 20.0, 6.0, 60.0))
jt = to_joint_trajectory(fast, robot, robot.home, 250.0)
peak = np.max(np.abs(jt.accelerations) / robot.max_acceleration)
print(f'fast LIN: planned {fast.duration:.3f} s, executable {jt.duration:.3f} s '
      f'(slowed {jt.slowdown_factor:.2f}x); peak joint acceleration {100 * peak:.1f} % '
      'of its limit')

# retiming='optimal' finds the time-optimal progress along the same path.
best = to_joint_trajectory(fast, robot, robot.home, 250.0, retiming='optimal')
print(f'fast LIN, optimal re-timing: {best.duration:.3f} s')
