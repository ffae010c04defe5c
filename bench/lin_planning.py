"""Planning time of the LIN of ``bench/stream.py``, in-process, as the server plans it.

Usage: ``python bench/lin_planning.py [--quick] [--rates 250 1000] [--repeats N]
[--profile K] [--batch]`` (``--quick``: 15 repeats).

The server's planning of a ``~/lin`` request at rest, without ROS: a UR5 ``Planner`` with
the default parameters at the sampling rate and its self-collision scene
(``prepare_collisions``), ``Planner.plan_lin`` from the arm's home to 0.1 m along y and
back (the requests of ``bench/stream.py``), the advance run's ``running_tail`` of the
request, the ``Motion`` and ``MotionExecutor.submit`` (the executor's re-check of the
motion). Printed per rate: the median and smallest wall time of each step and the thread's
CPU time of all of them, over ``2 * repeats`` plans. With ``--profile K``: the ``K`` most
expensive functions of a cProfile run (cumulative time) instead. With ``--batch``: the
producer's batch instead (``MotionExecutor.tick_run``): the planned LIN's trajectory sampled
at 20 times 1 ms apart in its middle, one ``sample(t)`` per time (the stream's tick) against
one ``sample_each`` of the 20 (the batch), best of ``repeats`` rounds, and whether the two
give the same bits.

For an A/B against other code, run this file with ``PYTHONPATH=<other checkout>`` (the
package is imported from there when it is importable) and the code measured in the same
conditions, alternating, and state the load average (``uptime``).
"""

import argparse
import cProfile
import os
import pathlib
import pstats
import sys
import time

import numpy as np

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
try:
    import cp_ptp_planner  # noqa: F401
except ImportError:     # pragma: no cover - run from a source checkout without install
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import pinocchio as pin  # noqa: E402

from cp_ptp_planner.core import advance  # noqa: E402
from cp_ptp_planner.core.blending import SequenceItem  # noqa: E402
from cp_ptp_planner.core.executor import Motion, MotionExecutor  # noqa: E402
from cp_ptp_planner.core.planner import load_robot, Planner  # noqa: E402
from cp_ptp_planner.core.settings import PlannerSettings  # noqa: E402

STEPS = ('plan_lin', 'running_tail', 'motion', 'submit')


class Request:
    """The server's steps for one LIN request at rest at one sampling rate."""

    def __init__(self, rate):
        settings = PlannerSettings().with_changes({'robot': 'ur5', 'sampling_rate': rate})
        self.robot = load_robot(settings)
        self.planner = Planner(self.robot, settings)
        if not self.planner.prepare_collisions():
            print(f'note: {self.planner.collision_note}')
        self.home = np.asarray(self.robot.home, dtype=float)
        self.tcp = self.robot.fk(self.home)
        self.shifted = pin.SE3(self.tcp.rotation,
                               self.tcp.translation + np.array([0.0, 0.1, 0.0]))
        plan, _ = self.once(self.home, self.shifted)
        self.plan = plan
        self.away = np.asarray(plan.positions[-1], dtype=float)
        self.samples = int(plan.times.size)

    def once(self, q0, goal):
        """Plan, continue, wrap and submit one LIN; return the plan and the step times (s)."""
        robot = self.robot
        t0 = time.perf_counter()
        plan = self.planner.plan_lin(q0, goal)
        t1 = time.perf_counter()
        advance.running_tail(self.planner, [SequenceItem('lin', goal)], plan, q0,
                             request_id='1')
        t2 = time.perf_counter()
        motion = Motion.from_plan(plan, '1', 'lin', {**plan.info, 'request_stamp': ''})
        executor = MotionExecutor(q0.copy(), robot.max_velocity, robot.max_acceleration,
                                  lower=robot.lower, upper=robot.upper,
                                  joint_names=list(robot.joint_names),
                                  max_jerk=robot.max_jerk)
        t3 = time.perf_counter()
        executor.submit(motion, 0.0)
        t4 = time.perf_counter()
        return plan, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)

    def pair(self):
        """There and back; returns ``[(steps, cpu), (steps, cpu)]``."""
        out = []
        for q0, goal in ((self.home, self.shifted), (self.away, self.tcp)):
            cpu = time.thread_time()
            steps = self.once(q0, goal)[1]
            out.append((steps, time.thread_time() - cpu))
        return out


def batch_times(trajectory, rounds, count=20, spacing=1e-3, number=200):
    """Time ``count`` one-time samples against one ``sample_each`` of the same times.

    :param trajectory: the joint trajectory (``sample`` and ``sample_each``).
    :param rounds: rounds of ``number`` calls each; the best round counts.
    :returns: ``(seconds for the count samples, seconds for the sample_each, bit-equal)``.
    """
    times = [0.4 * trajectory.duration + j * spacing for j in range(count)]
    sample, each = trajectory.sample, trajectory.sample_each
    clock = time.perf_counter
    best_one = best_each = float('inf')
    for _ in range(rounds):
        t0 = clock()
        for _ in range(number):
            for t in times:
                sample(t)
        t1 = clock()
        for _ in range(number):
            each(times)
        t2 = clock()
        best_one, best_each = min(best_one, t1 - t0), min(best_each, t2 - t1)
    block = each(times)
    same = all(np.asarray(a).tobytes() == b.tobytes()
               for j, t in enumerate(times) for a, b in zip(sample(t), block[:, j]))
    return best_one / number, best_each / number, same


def print_batch(rates, rounds):
    """Print one row per rate: 20 one-time samples against one ``sample_each``."""
    print('| rate | trajectory | 20 x sample us | sample_each(20) us | ratio | bit-equal |')
    print('|---|---|---|---|---|---|')
    ok = True
    for rate in rates:
        trajectory = Request(rate).plan.trajectory
        one, each, same = batch_times(trajectory, rounds)
        ok &= same
        print(f'| {rate:g} Hz | {type(trajectory).__name__} | {one * 1e6:.1f} | '
              f'{each * 1e6:.1f} | {one / each:.1f}x | {"yes" if same else "NO"} |')
    return ok


def main(argv=None):
    """Run the benchmark; print one block per rate."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rates', type=float, nargs='+', default=[250.0])
    parser.add_argument('--repeats', type=int, default=60, help='pairs of LINs per rate')
    parser.add_argument('--quick', action='store_true', help='15 repeats')
    parser.add_argument('--profile', type=int, default=0,
                        help='print the K most expensive functions instead')
    parser.add_argument('--batch', action='store_true',
                        help='20 one-time samples of the LIN against one sample_each instead')
    args = parser.parse_args(argv)
    if args.quick:
        args.repeats = 15
    print(f'package {pathlib.Path(sys.modules["cp_ptp_planner"].__file__).parent}; load '
          f'average {os.getloadavg()[0]:.2f}')
    if args.batch:
        ok = print_batch(args.rates, args.repeats)
        print(f'\nload average {os.getloadavg()[0]:.2f}')
        return 0 if ok else 1
    for rate in args.rates:
        request = Request(rate)
        print(f'\n{rate:g} Hz: {request.samples} samples, {2 * args.repeats} LINs')
        if args.profile:
            profile = cProfile.Profile()
            profile.enable()
            for _ in range(args.repeats):
                request.pair()
            profile.disable()
            pstats.Stats(profile).sort_stats('cumulative').print_stats(args.profile)
            continue
        rows = [r for _ in range(args.repeats) for r in request.pair()]
        wall = np.array([r[0] for r in rows]) * 1e3
        cpu = np.array([r[1] for r in rows]) * 1e3
        for name, column in zip(STEPS + ('total',), list(wall.T) + [wall.sum(axis=1)]):
            print(f'  {name:13s} median {np.median(column):7.3f} ms  min {column.min():7.3f} ms')
        print(f'  {"cpu (thread)":13s} median {np.median(cpu):7.3f} ms  min {cpu.min():7.3f} ms')
    print(f'\nload average {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
