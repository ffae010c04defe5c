"""Speed override: ramp durations, peak accelerations and the cost of a change.

Usage: ``python bench/override.py [--quick] [--repeats N]``.

A UR5 (default settings: its velocity limits, ``joint_limits.max_acceleration`` 5 rad/s^2)
runs a LIN of 0.3 m (``cartesian.max_velocity`` 0.25 m/s) and a fully synchronised PTP of
2.5 rad on the leading joint (``ptp.velocity_scaling`` 0.5, so it cruises halfway), each
planned by :class:`~cp_ptp_planner.core.planner.Planner`. Halfway through each motion (in
its own time) the executor gets one change; a change from 0 starts from a standstill
reached by an override 0 given halfway. The table shows per change:

- ramp: seconds until the rate ``r`` reaches the new override;
- path: share of the motion's path (its own time) covered during the ramp;
- peak a: largest ``|qdd| / max_acceleration`` over the joints at 1 kHz ticks during the
  ramp (the ramp aims at 0.98 of the limit on the tightest joint);
- cost: median time of the ``set_override`` call itself (the ramp is computed there, under
  the node's lock), and its ratio to ``hold`` from the same state, the peer in the same run
  (a hold computes the same kind of ramp, to 0).

Times are noisy on a shared machine: read the ratio column.
"""

import argparse
import os
import pathlib
import sys
import time

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from cp_ptp_planner.core.executor import Motion, MotionExecutor  # noqa: E402
from cp_ptp_planner.core.planner import load_robot, Planner  # noqa: E402
from cp_ptp_planner.core.settings import PlannerSettings  # noqa: E402

#: (from, to) override changes, applied halfway through the motion.
CHANGES = ((1.0, 0.5), (0.5, 0.0), (0.0, 1.0), (1.0, 0.1), (0.3, 1.0))
TICK = 1e-3


def motions():
    """Plan the UR5 LIN and PTP of the table with the default settings."""
    settings = PlannerSettings().with_changes({'ptp.sync': 'full',
                                               'ptp.velocity_scaling': 0.5})
    robot = load_robot(settings)
    planner = Planner(robot, settings)
    start = robot.fk(robot.home)
    goal = pin.SE3(start.rotation, start.translation + np.array([0.0, 0.3, 0.0]))
    lin = planner.plan_lin(robot.home, goal)
    offset = np.array([2.5, 1.2, -1.2, 1.0, 0.8, 2.5])
    ptp = planner.plan_ptp_joints(robot.home, (robot.home + offset)[None, :])
    return robot, {'lin 0.3 m': lin, 'ptp 2.5 rad': ptp}


def executor_at(robot, plan, t_mid, before):
    """Return a fresh executor playing ``plan`` at override ``before``, at ``t_mid``."""
    ex = MotionExecutor(robot.home, robot.max_velocity, robot.max_acceleration,
                        lower=robot.lower, upper=robot.upper)
    ex.submit(Motion(plan.trajectory, 'm'), 0.0)
    if before != 1.0:
        ex.set_override(before, 0.0)
    ex.tick(t_mid)
    return ex


def median_call(make, call, repeats):
    """Median seconds of ``call(ex, t)`` on fresh executors from ``make()``."""
    times = []
    for _ in range(repeats):
        ex, t = make()
        start = time.perf_counter()
        call(ex, t)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def executor_before(robot, plan, before):
    """Return an executor halfway through ``plan`` at override ``before``, and the time."""
    if before == 0.0:
        # At 0 from the start the motion never starts: let it run halfway, then brake.
        ex = executor_at(robot, plan, 0.5 * plan.duration, 1.0)
        ex.set_override(0.0, 0.5 * plan.duration)
        t_mid = 0.5 * plan.duration + 2.0
        ex.tick(t_mid)
        return ex, t_mid
    t_mid = 0.5 * plan.duration / before
    return executor_at(robot, plan, t_mid, before), t_mid


def ramp_figures(robot, plan, before, after):
    """Ramp seconds, path share and peak acceleration share of one change at mid-motion."""
    ex, t_mid = executor_before(robot, plan, before)
    tau0 = ex._play.state(t_mid)[0]   # noqa: SLF001  benchmark introspection only
    ex.set_override(after, t_mid)
    play = ex._play                   # noqa: SLF001
    length = play.warp.length if play is not None and play.mode == 'warp' else 0.0
    tau1 = float(play.warp.tau[-1]) if length > 0.0 else tau0
    ts = t_mid + np.arange(int(np.ceil(length / TICK)) + 1) * TICK
    qdd = np.array([ex.tick(t).qdd for t in ts])
    peak = float(np.max(np.abs(qdd) / robot.max_acceleration)) if len(qdd) else 0.0
    return length, (tau1 - tau0) / plan.duration, peak


def main(argv=None):
    """Print the table; return 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer repeats')
    parser.add_argument('--repeats', type=int, default=None, help='calls timed per row')
    args = parser.parse_args(argv)
    repeats = args.repeats or (5 if args.quick else 25)
    robot, plans = motions()
    print(f'UR5, changes halfway through the motion; costs: median of {repeats} calls')
    header = (f'{"motion":<12} {"change":<10} {"ramp s":>8} {"path %":>7} {"peak a":>7} '
              f'{"cost ms":>8} {"hold ms":>8} {"ratio":>6}')
    print(header)
    print('-' * len(header))
    for name, plan in plans.items():
        for before, after in CHANGES:
            length, share, peak = ramp_figures(robot, plan, before, after)

            def make(plan=plan, before=before):
                return executor_before(robot, plan, before)
            # Standing still at 0, a hold has no ramp to compute: no peer.
            peer = None if before == 0.0 else median_call(make, lambda ex, t: ex.hold(t),
                                                          repeats)
            cost = median_call(make, lambda ex, t, v=after: ex.set_override(v, t), repeats)
            hold = f'{peer * 1e3:8.2f}' if peer is not None else f'{"-":>8}'
            ratio = f'{cost / peer:6.2f}' if peer is not None else f'{"-":>6}'
            print(f'{name:<12} {f"{before:g} -> {after:g}":<10} {length:8.3f} '
                  f'{100 * share:7.1f} {peak:7.3f} {cost * 1e3:8.2f} {hold} {ratio}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
