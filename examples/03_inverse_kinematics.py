"""Robot model, forward and inverse kinematics on a UR5 from example-robot-data.

RobotModel.load() reads the URDF, the acceleration limits and the home pose; fk() gives
the tip frame in the base frame as a pinocchio.SE3. ik() is a damped least-squares
(CLIK) solver that respects the joint limits: it never raises for an unreachable pose,
it returns success=False with a reason instead.

Run: python examples/03_inverse_kinematics.py
"""

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core.kinematics import IKOptions, RobotModel

robot = RobotModel.load('ur5')
print(f'{robot.n_joints} joints: {", ".join(robot.joint_names)}')
print(f'velocity limits {np.round(robot.max_velocity, 2)} rad/s, '
      f'acceleration limits {np.round(robot.max_acceleration, 2)} rad/s^2')

home = robot.fk(robot.home)
print(f'TCP at home: position {np.round(home.translation, 4)} m')

# A pose 10 cm lower, turned 30 degrees about the tool's z axis.
target = home * pin.SE3(pin.exp3(np.array([0.0, 0.0, np.radians(30.0)])),
                        np.array([0.0, 0.0, 0.0]))
target.translation = home.translation + [0.0, 0.0, -0.1]

result = robot.ik(target, robot.home)          # seeded from home: the nearby solution
print(f'IK from home: success {result.success} in {result.iterations} iterations, '
      f'residual {result.residual:.1e}')
error = pin.log6(robot.fk(result.q).actInv(target)).vector
print(f'round trip: position error {np.linalg.norm(error[:3]):.1e} m, '
      f'orientation error {np.linalg.norm(error[3:]):.1e} rad')

# Several branches (elbow up / down, wrist flips): the one nearest the seed wins.
many = robot.ik(target, robot.home, IKOptions(solutions=4))
print(f'nearest of several solutions: {np.round(many.q, 3)}')

# Out of reach: no exception, a reason.
far = pin.SE3(home.rotation, np.array([2.0, 0.0, 0.5]))
miss = robot.ik(far, robot.home)
print(f'2 m away: success {miss.success}: {miss.reason}')

# The Jacobian and the manipulability (0 at a singularity).
print(f'manipulability at home {robot.manipulability(robot.home):.4f}')
