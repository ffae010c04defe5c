"""Inverse kinematics benchmark: core.kinematics against Robotics Toolbox's ``ik_LM``.

For each robot (default ``ur5`` and ``panda``): seeded random configurations inside the
joint limits, their tip poses by forward kinematics, then IK of every pose from the home
configuration with both solvers, alternating pose by pose so both see the same machine
load. Both load the same URDF (Robotics Toolbox from a copy without meshes, which it would
otherwise try to resolve through ament_index) and solve for the same tip frame in the same
base frame. Every answer is checked the same way, with Pinocchio's forward kinematics:
inside the joint limits and within 1e-6 m and 1e-6 rad of the target ("verified").

A second table solves each pose from a seed near its solution (every joint off by up to
0.01 rad), the situation of IK along a Cartesian path.

On arms of the UR shape ``ours`` is the closed-form solver (``core.ik.AnalyticIK``), on
seven-joint arms of the Panda's shape the closed form with the last joint held at the
seed's angle (``core.ik.SphericalShoulderIK``), both the default of ``RobotModel.ik``; the
rows ``ours numeric`` time the numeric solver on the same poses
(``IKOptions(analytic=False)``), the only one for the other arms.

Usage: ``python bench/ik.py [--quick] [--poses N] [--robots ur5,panda] [--seed S]
[--repeat R] [--steps]``. Each pose is solved R times (default 3) by each solver and the
fastest time is kept, which filters out time lost to other processes on a shared machine.
Exit status 1 when our verified success rate is below 99.5 % on any robot.

``--steps`` prints, instead, where a warm closed-form solve's time goes: each step of
``RobotModel.ik`` run on its own (the seed's type check, the pose's matrix, the compiled
closed-form kernel with the input checks and the nearest branch, the answer's array,
Pinocchio's FK and the errors of the verification, the result), the whole solve and
``ik_LM``'s whole warm solve, in microseconds (each pose's fastest of R, then the mean
over the poses).
"""

import argparse
import os
import sys
import tempfile
from time import perf_counter, perf_counter_ns, thread_time
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core.kinematics import IKOptions, RobotModel

TOLERANCE = 1e-6  # m and rad, for the verified success of both solvers
REQUIRED_SUCCESS = 0.995


def _urdf_without_meshes(path, directory):
    tree = ET.parse(path)
    for link in tree.getroot().iter('link'):
        for tag in ('visual', 'collision'):
            for element in link.findall(tag):
                link.remove(element)
    out = os.path.join(directory, os.path.basename(path))
    tree.write(out)
    return out


def _rtb_chain(model, directory):
    """Robotics Toolbox ETS from the model's base frame to its tip frame, or None."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            import roboticstoolbox as rtb
            from roboticstoolbox.models.URDF.URDFRobot import URDF_file
    except ImportError as exc:
        print(f'roboticstoolbox-python not installed ({exc}); peer skipped '
              '(pip install -r requirements-bench.txt)')
        return None
    elinks, name, _ = URDF_file(_urdf_without_meshes(model.urdf_path, directory))
    robot = rtb.Robot(elinks, name=name)
    ets = robot.ets(start=model.base_frame, end=model.tip_frame)
    if ets.n != model.n_joints:
        raise RuntimeError(f'Robotics Toolbox chain of {model.name} has {ets.n} joints, '
                           f'ours {model.n_joints}')
    # Same kinematics: compare forward kinematics at the home configuration.
    diff = np.abs(ets.fkine(model.home).A - model.fk(model.home).homogeneous).max()
    if diff > 1e-9:
        raise RuntimeError(f'Robotics Toolbox FK of {model.name} differs by {diff:.3g}')
    return ets


def _verified(model, q, target):
    if q is None or not np.all(np.isfinite(q)) or not model.within_limits(q):
        return False
    pose = model.fk(q)
    dp = np.linalg.norm(pose.translation - target.translation)
    dr = np.linalg.norm(pin.log3(target.rotation.T @ pose.rotation))
    return bool(dp <= TOLERANCE and dr <= TOLERANCE)


class _Stats:
    def __init__(self):
        self.times, self.cpu, self.success, self.verified, self.iterations = [], [], [], [], []

    def add(self, seconds, cpu_seconds, success, verified, iterations):
        self.times.append(seconds)
        self.cpu.append(cpu_seconds)
        self.success.append(bool(success))
        self.verified.append(bool(verified))
        self.iterations.append(iterations)

    def row(self, robot, solver, reference=None):
        t = np.array(self.times) * 1e3
        c = np.array(self.cpu) * 1e3
        if reference is None:
            ratio = cpu_ratio = ''
        else:
            ratio = f'{np.mean(self.times) / np.mean(reference.times):.2f}'
            cpu_ratio = f'{np.mean(self.cpu) / np.mean(reference.cpu):.2f}'
        return (f'{robot:6s} {solver:26s} {len(t):5d} {100 * np.mean(self.success):8.2f} '
                f'{100 * np.mean(self.verified):9.2f} {np.mean(t):8.3f} '
                f'{np.percentile(t, 99):7.3f} {np.mean(c):8.3f} {np.mean(self.iterations):6.1f} '
                f'{ratio:>6s} {cpu_ratio:>6s}')


HEADER = (f'{"robot":6s} {"solver":26s} {"poses":>5s} {"success%":>8s} {"verified%":>9s} '
          f'{"mean ms":>8s} {"p99 ms":>7s} {"cpu ms":>8s} {"iters":>6s} {"ratio":>6s} '
          f'{"cpu r.":>6s}')


def _timed(solve, repeat):
    """Run ``solve()`` ``repeat`` times; return (first result, min wall s, min CPU s)."""
    result, wall, cpu = None, float('inf'), float('inf')
    for _ in range(repeat):
        c0, t0 = thread_time(), perf_counter()
        out = solve()
        t1, c1 = perf_counter(), thread_time()
        result = out if result is None else result
        wall, cpu = min(wall, t1 - t0), min(cpu, c1 - c0)
    return result, wall, cpu


def run(robot_name, poses, seed, directory, repeat=1):
    """Benchmark one robot; return (rows, our verified success rates cold and warm)."""
    model = RobotModel.load(robot_name)
    ets = _rtb_chain(model, directory)
    rng = np.random.default_rng(seed)
    Q = model.lower + rng.random((poses, model.n_joints)) * (model.upper - model.lower)
    targets = [model.fk(q) for q in Q]
    # rtb's tol bounds E = 0.5 e^T e; 1e-13 makes |e| <= 4.5e-7, inside TOLERANCE.
    rtb_tol = 1e-13
    cold = {'ours': _Stats(), 'numeric': _Stats(), 'rtb': _Stats()}
    warm = {'ours': _Stats(), 'numeric': _Stats(), 'rtb': _Stats()}
    closed_form = (model.analytic_ik is not None
                   or model.spherical_shoulder_ik is not None)
    numeric = IKOptions(analytic=False)
    for q_true, target in zip(Q, targets):
        for stats, seed_q in ((cold, model.home),
                              (warm, np.clip(q_true + rng.uniform(-0.01, 0.01, model.n_joints),
                                             model.lower, model.upper))):
            res, wall, cpu = _timed(lambda: model.ik(target, seed_q), repeat)
            stats['ours'].add(wall, cpu, res.success, _verified(model, res.q, target),
                              res.iterations)
            if closed_form:
                res, wall, cpu = _timed(lambda: model.ik(target, seed_q, numeric), repeat)
                stats['numeric'].add(wall, cpu, res.success,
                                     _verified(model, res.q, target), res.iterations)
            if ets is not None:
                T = target.homogeneous
                sol, wall, cpu = _timed(lambda: ets.ik_LM(T, q0=seed_q, tol=rtb_tol), repeat)
                stats['rtb'].add(wall, cpu, sol.success,
                                 sol.success and _verified(model, np.asarray(sol.q), target),
                                 sol.iterations)
    rows = []
    for label, stats in (('from home', cold), ('warm start', warm)):
        ref = stats['rtb'] if ets is not None else None
        rows.append(stats['ours'].row(
            robot_name, f'ours{" closed" if closed_form else ""}, {label}', ref))
        if closed_form:
            rows.append(stats['numeric'].row(robot_name, f'ours numeric, {label}', ref))
        if ets is not None:
            rows.append(stats['rtb'].row(robot_name, f'rtb ik_LM, {label}'))
    return rows, float(np.mean(cold['ours'].verified)), float(np.mean(warm['ours'].verified))


def _fastest_ns(call, repeat):
    best = None
    for _ in range(repeat):
        t0 = perf_counter_ns()
        call()
        dt = perf_counter_ns() - t0
        best = dt if best is None or dt < best else best
    return best


def step_times(robot_name, poses, seed, directory, repeat):
    """Rows of the warm solve's steps (microseconds) for one robot."""
    from cp_ptp_planner.core import ik as ik_module
    from cp_ptp_planner.core import ik_kernels
    model = RobotModel.load(robot_name)
    ets = _rtb_chain(model, directory)
    rng = np.random.default_rng(seed)
    Q = model.lower + rng.random((poses, model.n_joints)) * (model.upper - model.lower)
    numeric = model._numeric_ik
    lower, upper = model.lower, model.upper
    if model.analytic_ik is not None:
        geometry = model.analytic_ik._one.geometry

        def nearest(H, seed_q):
            out = np.empty(6)
            found = ik_kernels.ur_nearest(H, seed_q, lower, upper, geometry, out)
            return out if found == ik_kernels.FOUND else None
    elif model.spherical_shoulder_ik is not None:
        shoulder = model.spherical_shoulder_ik

        def nearest(H, seed_q):
            out = np.empty(8)
            found = ik_kernels.panda_nearest(H, seed_q, lower, upper, shoulder.geometry,
                                             seed_q[6], shoulder.Q7_STEP, shoulder.Q7_TRIES,
                                             0, 1, out)
            return out[:7] if found == 0 else None
    else:
        return [f'{robot_name}: no closed form, no steps to show']
    names = ('seed check (ik._seed_array)', 'pose matrix (ik._pose_matrix)',
             'closed form kernel (checks, nearest branch)', 'answer array (np.empty)',
             'verification: Pinocchio FK', 'verification: errors (ik._tip_errors, all)',
             'result (IKResult._fast)', 'whole RobotModel.ik', 'rtb ik_LM, whole')
    times = {name: [] for name in names}
    for q_true in Q:
        target = model.fk(q_true)
        seed_q = np.clip(q_true + rng.uniform(-0.01, 0.01, model.n_joints), model.lower,
                         model.upper)
        H = ik_module._pose_matrix(target)
        q = nearest(H, seed_q)
        if q is None:
            continue                      # the held last joint has no branch: not timed
        calls = (lambda: ik_module._seed_array(model, seed_q),
                 lambda: ik_module._pose_matrix(target),
                 lambda: nearest(H, seed_q),
                 lambda: np.empty(model.n_joints),
                 lambda: pin.forwardKinematics(numeric.model, numeric.data, q),
                 lambda: ik_module._tip_errors(model, q, H),
                 lambda: ik_module.IKResult._fast(True, q, 0, 0.0, 'converged', 0.0,
                                                  0.0, 0, 'analytic'),
                 lambda: model.ik(target, seed_q),
                 (lambda: ets.ik_LM(target.homogeneous, q0=seed_q, tol=1e-13))
                 if ets is not None else None)
        for name, call in zip(names, calls):
            if call is not None:
                times[name].append(_fastest_ns(call, repeat))
    rows_out = []
    for name in names:
        if times[name]:
            rows_out.append(f'{robot_name:6s} {name:45s} {np.mean(times[name]) / 1e3:8.2f}')
    return rows_out


def main(argv=None):
    """Run the benchmark and print the table; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='100 poses instead of 1000')
    parser.add_argument('--poses', type=int, default=None, help='poses per robot')
    parser.add_argument('--robots', default='ur5,panda', help='comma-separated names')
    parser.add_argument('--seed', type=int, default=2024, help='seed of the random poses')
    parser.add_argument('--repeat', type=int, default=3,
                        help='solve each pose this many times, keep the fastest (filters '
                             'out time lost to other processes); success from the first')
    parser.add_argument('--steps', action='store_true',
                        help='time the steps of a warm closed-form solve instead')
    args = parser.parse_args(argv)
    poses = args.poses or (100 if args.quick else 1000)
    status = 0
    print('load average (1, 5, 15 min) at the start: '
          + ', '.join(f'{x:.2f}' for x in os.getloadavg()))
    if args.steps:
        print(f'Steps of a warm closed-form solve (seed within 0.01 rad), {poses} poses, '
              f'us per call (each pose the fastest of {max(5, args.repeat)}, then the '
              'mean); the steps run on their own, so their sum is not the whole')
        with tempfile.TemporaryDirectory() as directory:
            for name in [n.strip() for n in args.robots.split(',') if n.strip()]:
                for row in step_times(name, poses, args.seed, directory, max(5, args.repeat)):
                    print(row, flush=True)
        return 0
    print(f'IK of {poses} seeded random reachable poses per robot; verified = inside the '
          f'limits and within {TOLERANCE:g} m / {TOLERANCE:g} rad; mean/p99 ms = wall '
          f'clock per solve (fastest of {max(1, args.repeat)}), cpu ms = CPU time of the '
          'solving thread; ratio / cpu r. = ours / rtb')
    print(HEADER)
    with tempfile.TemporaryDirectory() as directory:
        for name in [n.strip() for n in args.robots.split(',') if n.strip()]:
            rows, cold_rate, warm_rate = run(name, poses, args.seed, directory,
                                             max(1, args.repeat))
            for row in rows:
                print(row, flush=True)
            if cold_rate < REQUIRED_SUCCESS or warm_rate < REQUIRED_SUCCESS:
                print(f'{name}: verified success {100 * cold_rate:.2f} % from home, '
                      f'{100 * warm_rate:.2f} % warm, below {100 * REQUIRED_SUCCESS:.1f} %')
                status = 1
    return status


if __name__ == '__main__':
    sys.exit(main())
