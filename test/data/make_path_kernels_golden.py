"""Write ``path_kernels_golden.npz``: joint trajectories of the code before the kernels.

Run from the repository root with the code whose outputs are the reference (it was run on
the numpy implementation that the compiled kernels of ``core/path_kernels.py`` replaced):
``python test/data/make_path_kernels_golden.py``. ``test/test_core_path_kernels.py``
compares the current code's trajectories with these.

Stored per case (the four motions of ``bench/cartesian.py`` at 250 Hz: time-scaled to 2 s
with moderate limits, and too fast for the joints with ``retiming='limits'`` and
``'optimal'``): the duration, the sample count, the minimum singular value, the
slow-down factor, and every fifth sample's positions, velocities and accelerations; and
every branch of ``AnalyticIK.solve`` on 200 random UR5 poses.
"""

import pathlib
import sys

import numpy as np
import pinocchio as pin

if __name__ == '__main__':      # run as a script from a source checkout
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))

from cp_ptp_planner.core.cartesian import (CartesianLimits, plan_circ,  # noqa: E402
                                           plan_lin, plan_spline)
from cp_ptp_planner.core.joint_path import to_joint_trajectory  # noqa: E402
from cp_ptp_planner.core.kinematics import RobotModel  # noqa: E402

EVERY = 5
# The settings and motions of bench/cartesian.py (copied: the tests import this file).
RATE = 250.0
DURATION = 2.0
MODERATE = CartesianLimits(0.5, 2.0, 1.0, 4.0)
FAST = CartesianLimits(2.0, 20.0, 6.0, 60.0)


def _moved(pose, dp, rotvec=(0.0, 0.0, 0.0)):
    return pin.SE3(pin.exp3(np.array(rotvec, dtype=float)) @ pose.rotation,
                   pose.translation + np.array(dp, dtype=float))


def motions(robot, limits):
    """Plan the four motions of ``bench/cartesian.py`` from the home pose."""
    start = robot.fk(robot.home)
    goal = _moved(start, (-0.15, 0.25, -0.1), (0.3, 0.2, 0.1))
    via = start.translation + np.array([-0.02, 0.15, 0.05])
    points = [start, _moved(start, (0.05, 0.1, 0.05), (0.2, 0.0, 0.0)),
              _moved(start, (-0.05, 0.2, 0.0), (0.2, 0.2, 0.0)),
              _moved(start, (-0.1, 0.1, -0.1))]
    return {
        'LIN': plan_lin(start, goal, limits),
        'CIRC': plan_circ(start, via, goal, limits),
        'spline-hermite': plan_spline(points, limits, kind='hermite'),
        'spline-bezier': plan_spline(points, limits, kind='bezier', tau=1.2),
    }


def cases(robot):
    """``{name: trajectory}`` of every case, with the current code."""
    out = {}
    for kind, ct in motions(robot, MODERATE).items():
        scaled = ct.time_scaled(DURATION / ct.duration)
        out[f'moderate-{kind}'] = to_joint_trajectory(scaled, robot, robot.home, RATE)
    for kind, ct in motions(robot, FAST).items():
        for mode in ('limits', 'optimal'):
            out[f'{mode}-{kind}'] = to_joint_trajectory(ct, robot, robot.home, RATE,
                                                        retiming=mode)
    return out


def poses(robot, n=200, seed=7):
    """Random reachable UR5 poses: ``(Q, P, R)``."""
    rng = np.random.default_rng(seed)
    Q = rng.uniform(robot.lower, robot.upper, (n, 6))
    P, R = robot.fk_batch(Q)
    return Q, P, R


def main():
    """Write the golden file next to this script."""
    robot = RobotModel.load('ur5')
    data = {}
    for name, jt in cases(robot).items():
        data[f'{name}/scalars'] = np.array([jt.duration, jt.times.size,
                                            jt.min_singular_value, jt.slowdown_factor])
        data[f'{name}/positions'] = jt.positions[::EVERY]
        data[f'{name}/velocities'] = jt.velocities[::EVERY]
        data[f'{name}/accelerations'] = jt.accelerations[::EVERY]
    _, P, R = poses(robot)
    data['solve/P'] = P
    data['solve/R'] = R
    data['solve/branches'] = robot.analytic_ik.solve(P, R, 0.3)
    Qb, alt = robot.analytic_ik.solve_branch(P, R, 5, 0.3)
    data['solve_branch5/Q'] = Qb
    data['solve_branch5/alt'] = alt
    np.savez_compressed(pathlib.Path(__file__).with_name('path_kernels_golden.npz'), **data)


if __name__ == '__main__':
    main()
