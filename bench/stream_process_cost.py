"""CPU that the streaming process spends per setpoint of a 1 kHz stream, and at rest.

Usage: ``python bench/stream_process_cost.py [--seconds S] [--rate HZ] [--priority P]
[--source DIR] [--repeats R]``.

Starts the streaming process (:class:`~cp_ptp_planner.ros.stream_process.StreamProcess`,
its child ``python -m cp_ptp_planner.ros.stream_process`` from ``--source``, default this
checkout: point it at an unpacked other version, ``git archive <commit> | tar -x -C DIR``,
to compare two versions on the same machine state; the ring's layout must be the same)
with one reader, a plain rclpy subscription in a process of its own. This process
produces the setpoints into the ring as the server's producer thread does (4 grid points
at a time, 20 periods ahead of their deadline, a smooth 6-joint motion), and reads each
thread's CPU time of the streaming process from ``/proc/<pid>/task/<tid>/schedstat``
over ``--seconds`` at rest (blocked on its pipe, its idle wake-ups) and as long streaming.
The table gives the CPU per published setpoint of the loop thread (the busiest) and of the
whole process, the setpoints published and missed, and the share of a core at rest. To
compare two versions, run this script for each in turn, several times, and give the load
average it prints. DDS on loopback, the ROS domain of the environment (``ROS_DOMAIN_ID``).
"""

import argparse
import os
import pathlib
import subprocess
import sys
import time

from arm_sim_cost import cpu_over   # the per-thread CPU of a process, from /proc
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: Grid points produced at a time, and how far ahead of their deadline (periods).
BATCH, AHEAD = 4, 20

_READER = '''
import sys, rclpy
from rclpy.executors import ExternalShutdownException
from trajectory_msgs.msg import JointTrajectory
rclpy.init()
node = rclpy.create_node('stream_process_cost_reader')
node.create_subscription(JointTrajectory, sys.argv[1], lambda msg: None, 1000)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
'''


def run(args, topic):
    """One measurement: rest, then streaming; returns a dict of the figures."""
    from cp_ptp_planner.ros.setpoint_stream import SetpointGrid
    from cp_ptp_planner.ros.stream_process import StreamProcess

    names = [f'joint_{i}' for i in range(6)]
    period_ns = int(round(1e9 / args.rate))
    grid = SetpointGrid(time.time_ns() // period_ns * period_ns, period_ns)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    reader = subprocess.Popen([sys.executable, '-c', _READER, topic], env=env,
                              stdin=subprocess.DEVNULL)
    saved = dict(os.environ)
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONPATH=str(args.source))
    try:
        process = StreamProcess(grid, names, topic, 1000, 'stream_process_cost',
                                priority=args.priority).start()
    finally:
        os.environ.clear()
        os.environ.update(saved)
    try:
        if not process.wait_matched(1, 60.0, settle=0.5):
            raise RuntimeError('the reader did not match the streaming process in 60 s')
        time.sleep(2.0)
        rest = cpu_over(process.pid, args.seconds, time.sleep)
        ring = process.ring
        published, missed = ring.published_count, ring.missed_count
        zeros = np.zeros(6)

        def stream():
            k = grid.next_index(time.time_ns() + AHEAD * period_ns)
            end = k + int(args.seconds * args.rate)
            process.wake()
            while k < end:
                for _ in range(BATCH):
                    t = grid.time(k)
                    ring.write(k, np.sin(t + np.arange(6)), np.cos(t + np.arange(6)),
                               zeros, 1)
                    k += 1
                delay = (grid.stamp_ns(k - AHEAD) - time.time_ns()) * 1e-9
                if delay > 0.0:
                    time.sleep(delay)
            process.wait_handled(end - 1, 10.0)
            process.sleep()
        moving = cpu_over(process.pid, args.seconds, lambda _: stream())
        published = ring.published_count - published
        missed = ring.missed_count - missed
        if not process.is_alive():
            raise RuntimeError('the streaming process ended during the run')
        scheduling = process.scheduling
    finally:
        process.stop()
        reader.terminate()
        reader.wait(10.0)
    return {'published': published, 'missed': missed, 'scheduling': scheduling,
            'loop_us': moving[0][1] / max(published, 1) / 1e3,
            'process_us': sum(ns for _, ns in moving) / max(published, 1) / 1e3,
            'rest_share': sum(ns for _, ns in rest) / (args.seconds * 1e9)}


def main():
    """Measure and print one row per repeat."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--priority', type=int, default=50)
    parser.add_argument('--source', type=pathlib.Path, default=ROOT)
    parser.add_argument('--repeats', type=int, default=1)
    args = parser.parse_args()
    args.source = args.source.resolve()
    print(f'streaming process from {args.source}, {args.rate:g} Hz, one reader, '
          f'{args.seconds:g} s at rest then streaming')
    print('| load (1 min) | scheduling | published | missed | loop thread per setpoint [us] '
          '| process per setpoint [us] | process at rest [% core] |')
    print('|---|---|---|---|---|---|---|')
    for repeat in range(args.repeats):
        load = os.getloadavg()[0]
        r = run(args, f'/stream_process_cost_{os.getpid()}_{repeat}/joint_trajectory')
        print(f'| {load:.2f} | {r["scheduling"]} | {r["published"]} | {r["missed"]} | '
              f'{r["loop_us"]:.1f} | {r["process_us"]:.1f} | {100 * r["rest_share"]:.2f} |',
              flush=True)


if __name__ == '__main__':
    main()
