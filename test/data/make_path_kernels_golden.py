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

import importlib
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'bench'))

from cp_ptp_planner.core.joint_path import to_joint_trajectory  # noqa: E402
from cp_ptp_planner.core.kinematics import RobotModel  # noqa: E402

bench = importlib.import_module('cartesian')     # bench/cartesian.py: the motions
EVERY = 5


def cases(robot):
    """``{name: trajectory}`` of every case, with the current code."""
    out = {}
    for kind, ct in bench.motions(robot, bench.MODERATE).items():
        scaled = ct.time_scaled(bench.DURATION / ct.duration)
        out[f'moderate-{kind}'] = to_joint_trajectory(scaled, robot, robot.home, bench.RATE)
    for kind, ct in bench.motions(robot, bench.FAST).items():
        for mode in ('limits', 'optimal'):
            out[f'{mode}-{kind}'] = to_joint_trajectory(ct, robot, robot.home, bench.RATE,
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
