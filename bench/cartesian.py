"""Cartesian planning against Robotics Toolbox and TOPP-RA on a UR5, in one run.

Usage: ``python bench/cartesian.py [--quick] [--repeats N]``.

1. Planning time. LIN, CIRC and both splines from the UR5 home pose, each a 2 s motion
   sampled at 250 Hz with IK at every sample. Ours: ``plan_*`` + ``to_joint_trajectory``
   (warm-started IK, exact joint rates, limit checks and verification). Robotics Toolbox
   (``roboticstoolbox-python``, the same UR5 URDF): ``rtb.ctraj`` for the LIN poses
   (it has no circle or spline interpolation, so for those it gets our sampled poses,
   not timed) and ``ik_LM`` at every sample (``tol=1e-14``), warm-started from the
   previous solution; RTB computes no joint velocities, accelerations or limit checks.
   Both are timed back to back per repeat; the best of the repeats is kept. Printed: the
   time ratio ours / RTB, and the largest FK deviation of each result from its poses.
   Ours solves the UR5 in closed form (``core.ik.AnalyticIK``, all samples at once);
   the ``numeric`` column times the sample-by-sample Newton tracking
   (``IKOptions(analytic=False)``) that other arms use.
2. Re-timing. LIN, CIRC and both splines planned with Cartesian limits too fast for the
   joints (``cart s``: their Cartesian duration): ours slows them down with each
   ``retiming`` mode (``uniform``, ``limits`` (the default), ``optimal``); TOPP-RA
   (``toppra``, 1001 grid points) re-times the same joint path (a cubic spline through
   our samples) time-optimally under the same joint velocity and acceleration limits.
   Printed: durations in seconds and the ratios ours / TOPP-RA (>= 1: TOPP-RA is the
   time-optimal reference; ``optimal`` follows a slightly different geometric path, so
   TOPP-RA is run on that one too), and the planning times.
"""

import argparse
import os
import pathlib
import re
import sys
import tempfile
import time
import warnings

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from cp_ptp_planner.core.cartesian import (CartesianLimits, plan_circ, plan_lin,  # noqa: E402
                                           plan_spline)
from cp_ptp_planner.core.joint_path import to_joint_trajectory  # noqa: E402
from cp_ptp_planner.core.kinematics import IKOptions, RobotModel  # noqa: E402

RATE = 250.0
DURATION = 2.0
MODERATE = CartesianLimits(0.5, 2.0, 1.0, 4.0)
FAST = CartesianLimits(2.0, 20.0, 6.0, 60.0)
# ik_LM stops when 0.5 e^T e < tol: 1e-14 is an error norm of ~1.4e-7 (its default 1e-6
# leaves ~1e-3 m); ours converges to 1e-10 m / rad.
RTB_TOL = 1e-14
NUMERIC = IKOptions(analytic=False)


def _moved(pose, dp, rotvec=(0.0, 0.0, 0.0)):
    return pin.SE3(pin.exp3(np.array(rotvec, dtype=float)) @ pose.rotation,
                   pose.translation + np.array(dp, dtype=float))


def motions(robot, limits):
    """Plan the four benchmark motions from the home pose (Cartesian trajectories)."""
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


def rtb_robot(robot):
    """Load the same URDF in Robotics Toolbox (mesh package:// paths made absolute)."""
    import roboticstoolbox as rtb
    text = pathlib.Path(robot.urdf_path).read_text()
    root = pathlib.Path(robot.urdf_path).parents[3]
    text = re.sub(r'package://[^/]+/', str(root) + '/', text)
    path = pathlib.Path(tempfile.mkdtemp()) / pathlib.Path(robot.urdf_path).name
    path.write_text(text)
    return rtb.Robot.URDF(str(path))


def rtb_plan(rtb_model, robot, kind, ct, n):
    """RTB: poses (ctraj for LIN, else ours, untimed), then ik_LM per sample."""
    import roboticstoolbox as rtb
    from spatialmath import SE3
    if kind == 'LIN':
        t0 = time.perf_counter()
        T0 = SE3.Rt(ct.start_pose.rotation, ct.start_pose.translation, check=False)
        T1 = SE3.Rt(ct.goal_pose.rotation, ct.goal_pose.translation, check=False)
        poses = [T.A for T in rtb.ctraj(T0, T1, n)]
    else:
        P, R = ct.sample_arrays(np.linspace(0.0, ct.duration, n))
        poses = []
        for p, r in zip(P, R):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = r, p
            poses.append(T)
        t0 = time.perf_counter()
    q = robot.home.copy()
    Q = np.empty((n, robot.n_joints))
    failures = 0
    for k, T in enumerate(poses):
        sol = rtb_model.ik_LM(T, q0=q, end=robot.tip_frame, tol=RTB_TOL)
        if sol.success:
            q = sol.q
        else:
            failures += 1
        Q[k] = q
    elapsed = time.perf_counter() - t0
    Pq, _ = robot.fk_batch(Q)
    deviation = float(np.linalg.norm(Pq - np.array([T[:3, 3] for T in poses]), axis=1).max())
    return elapsed, deviation, failures


def ours_plan(robot, kind, ct_builder, ik_options=None):
    """Ours: plan + IK at every sample + checks; returns (seconds, result)."""
    t0 = time.perf_counter()
    ct = ct_builder()
    jt = to_joint_trajectory(ct, robot, robot.home, RATE, ik_options=ik_options)
    return time.perf_counter() - t0, jt


def planning_table(robot, rtb_model, repeats):
    """Section 1: planning time ours vs RTB."""
    base = motions(robot, MODERATE)
    rows = []
    for kind, ct0 in base.items():
        factor = DURATION / ct0.duration

        def build(ct0=ct0, factor=factor):
            return ct0.time_scaled(factor)
        n = int(round(DURATION * RATE)) + 1
        best_ours = best_rtb = best_num = np.inf
        for _ in range(repeats):
            t_ours, jt = ours_plan(robot, kind, build)
            t_rtb, dev_rtb, fail = rtb_plan(rtb_model, robot, kind, build(), n)
            t_num, _ = ours_plan(robot, kind, build, NUMERIC)
            best_ours, best_rtb = min(best_ours, t_ours), min(best_rtb, t_rtb)
            best_num = min(best_num, t_num)
        rows.append((kind, jt.times.size, jt.duration, jt.slowdown_factor, best_ours,
                     best_rtb, best_ours / best_rtb, jt.max_path_deviation, dev_rtb, fail,
                     best_num))
    print(f'Planning time, UR5, {DURATION:g} s motions at {RATE:g} Hz, IK at every sample '
          f'(best of {repeats}); ours = closed-form IK (the default), numeric = '
          'IKOptions(analytic=False)')
    print(f'{"motion":<16}{"samples":>8}{"slowdown":>9}{"ours ms":>9}{"RTB ms":>9}'
          f'{"ratio":>7}{"numeric ms":>11}{"n/RTB":>7}{"ours dev m":>12}{"RTB dev m":>11}'
          f'{"RTB fails":>10}')
    for kind, n, _, slow, t_o, t_r, ratio, dev_o, dev_r, fail, t_n in rows:
        print(f'{kind:<16}{n:>8}{slow:>9.3f}{1e3 * t_o:>9.1f}{1e3 * t_r:>9.1f}{ratio:>7.2f}'
              f'{1e3 * t_n:>11.1f}{t_n / t_r:>7.2f}{dev_o:>12.1e}{dev_r:>11.1e}{fail:>10}')
    return rows


def toppra_duration(jt, v_max, a_max):
    """Time-optimal duration of the joint path of ``jt`` under the joint limits."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint
    ta.setup_logging('WARNING')
    lam = jt.times / jt.duration
    path = ta.SplineInterpolator(lam, jt.positions)
    vlim = np.column_stack([-v_max, v_max])
    alim = np.column_stack([-a_max, a_max])
    instance = algo.TOPPRA([constraint.JointVelocityConstraint(vlim),
                            constraint.JointAccelerationConstraint(alim)], path,
                           gridpoints=np.linspace(0.0, 1.0, 1001),
                           parametrizer='ParametrizeConstAccel')
    traj = instance.compute_trajectory(0.0, 0.0)
    if traj is None:
        raise RuntimeError('TOPP-RA found no parametrisation')
    return float(traj.duration)


def retiming_table(robot, repeats):
    """Section 2: our re-timed durations vs TOPP-RA on the same joint paths."""
    fast = motions(robot, FAST)
    rows = []
    for kind in ('LIN', 'CIRC', 'spline-hermite', 'spline-bezier'):
        ct = fast[kind]
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            jt = to_joint_trajectory(ct, robot, robot.home, RATE)
            best = min(best, time.perf_counter() - t0)
        uniform = to_joint_trajectory(ct, robot, robot.home, RATE, retiming='uniform')
        best_opt = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            opt = to_joint_trajectory(ct, robot, robot.home, RATE, retiming='optimal')
            best_opt = min(best_opt, time.perf_counter() - t0)
        t0 = time.perf_counter()
        d_topp = toppra_duration(jt, robot.max_velocity, robot.max_acceleration)
        t_topp = time.perf_counter() - t0
        d_topp_opt = toppra_duration(opt, robot.max_velocity, robot.max_acceleration)
        rows.append((kind, ct.duration, uniform.duration, jt.duration, d_topp, opt.duration,
                     d_topp_opt, best, best_opt, t_topp))
    print()
    print('Re-timing to the joint limits, UR5 (velocity 3.15-3.2 rad/s, acceleration '
          '5 rad/s^2); TOPP-RA on the same joint path')
    print(f'{"motion":<15}{"cart s":>7}{"uniform":>8}{"limits":>8}{"/TOPP":>7}'
          f'{"optimal":>8}{"/TOPP":>7}{"limits ms":>10}{"optimal ms":>11}{"TOPP ms":>8}')
    for kind, d_c, d_u, d_l, d_t, d_o, d_to, t_l, t_o, t_t in rows:
        print(f'{kind:<15}{d_c:>7.3f}{d_u:>8.3f}{d_l:>8.3f}{d_l / d_t:>7.3f}{d_o:>8.3f}'
              f'{d_o / d_to:>7.3f}{1e3 * t_l:>10.1f}{1e3 * t_o:>11.1f}{1e3 * t_t:>8.1f}')
    return rows


def main(argv=None):
    """Run both sections and print their tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='one repeat per case')
    parser.add_argument('--repeats', type=int, default=5)
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else max(1, args.repeats)
    warnings.filterwarnings('ignore')
    print('load average (1, 5, 15 min) at the start: '
          + ', '.join(f'{x:.2f}' for x in os.getloadavg()))
    robot = RobotModel.load('ur5')
    rtb_model = rtb_robot(robot)
    planning_table(robot, rtb_model, repeats)
    retiming_table(robot, repeats)
    return 0


if __name__ == '__main__':
    sys.exit(main())
