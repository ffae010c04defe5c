"""CPU that an ``arm_sim`` process spends per setpoint of a 1 kHz stream, per thread.

Usage: ``python bench/arm_sim_cost.py [--seconds S] [--rate HZ] [--robot NAME]
[--source DIR] [--repeats R]``.

Runs ``arm_sim`` as a process of its own (``python -m cp_ptp_planner.ros.arm_sim`` from
``--source``, default this checkout: point it at an unpacked other version, e.g.
``git archive <commit> | tar -x -C DIR``, to compare two versions on the same machine
state), publishes one-point ``joint_trajectory`` setpoints at ``--rate`` from this process
(a smooth motion about the robot's home, 0.2 rad at 0.25 Hz on every joint, stamped on the
rate's grid, the way the server's stream sends them) and reads each thread's CPU time from
``/proc/<pid>/task/<tid>/schedstat`` before and after ``--seconds`` of it, and over as
long at rest before. The busiest thread during the motion is the publication step's
(it takes the queued setpoints, checks them and publishes ``joint_states`` at 250 Hz);
the table gives its CPU per step and per setpoint, and the whole process's, at rest and
moving (at rest the busiest thread may be another: the step then costs a few us). To
compare two versions, run this script for each in turn, several times, and give the load
average it prints.
DDS on loopback, the ROS domain of the environment (``ROS_DOMAIN_ID``), a namespace of
this run.
"""

import argparse
import math
import os
import pathlib
import subprocess
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: ``arm_sim``'s default ``publish_rate``, Hz (a step every 4 ms).
STEP_RATE = 250.0


def thread_name(pid, tid):
    """Return a thread's kernel name (``comm``: DDS names its threads, Python's are ``python``)."""
    try:
        return pathlib.Path(f'/proc/{pid}/task/{tid}/comm').read_text().strip()
    except OSError:
        return '?'


def thread_times(pid):
    """CPU time of each thread of ``pid`` so far, ``{tid: ns}`` (schedstat's run time)."""
    out = {}
    for task in pathlib.Path(f'/proc/{pid}/task').iterdir():
        try:
            out[int(task.name)] = int((task / 'schedstat').read_text().split()[0])
        except (OSError, ValueError, IndexError):
            continue
    return out


def cpu_over(pid, seconds, action):
    """Run ``action(seconds)``; per-thread CPU ns it took in ``pid``, busiest first."""
    before = thread_times(pid)
    action(seconds)
    after = thread_times(pid)
    used = {tid: ns - before.get(tid, 0) for tid, ns in after.items()}
    return sorted(used.items(), key=lambda item: -item[1])


def run(args, namespace):
    """One measurement: rest, then motion; returns a dict of the figures."""
    import rclpy
    from rclpy.context import Context
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from cp_ptp_planner.core.kinematics import RobotModel

    robot = RobotModel.load(args.robot)
    names, home = list(robot.joint_names), np.asarray(robot.home, dtype=float)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=str(args.source))
    arm = subprocess.Popen(
        [sys.executable, '-m', 'cp_ptp_planner.ros.arm_sim', '--ros-args', '-r',
         f'__ns:={namespace}', '-p', f'robot:={args.robot}', '--log-level', 'warn'],
        cwd=str(args.source), env=env)
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('arm_sim_cost', context=context)
    try:
        pub = node.create_publisher(JointTrajectory, f'{namespace}/joint_trajectory', 1000)
        deadline = time.monotonic() + 60.0
        while pub.get_subscription_count() < 1:
            if time.monotonic() > deadline or arm.poll() is not None:
                raise RuntimeError('arm_sim did not subscribe to joint_trajectory in 60 s')
            time.sleep(0.05)
        time.sleep(2.0)             # imports, first steps
        period = 1.0 / args.rate
        sent = [0]

        def move(seconds):
            msg = JointTrajectory(joint_names=names)
            point = JointTrajectoryPoint()
            msg.points.append(point)
            start = time.monotonic()
            t_wall = math.floor(time.time() / period + 1.0) * period
            k = 0
            while True:
                k += 1
                t = k * period
                if t > seconds:
                    break
                delay = start + t - time.monotonic()
                if delay > 0.0:
                    time.sleep(delay)
                stamp = t_wall + t
                msg.header.stamp.sec = int(stamp)
                msg.header.stamp.nanosec = int(round((stamp - int(stamp)) * 1e9)) % 10**9
                point.positions = (home + 0.2 * math.sin(2.0 * math.pi * 0.25 * t)).tolist()
                pub.publish(msg)
                sent[0] += 1

        rest = cpu_over(arm.pid, args.seconds, time.sleep)
        moving = cpu_over(arm.pid, args.seconds, move)
        names = {tid: thread_name(arm.pid, tid) for tid, _ in rest[:3] + moving[:3]}
        if arm.poll() is not None:
            raise RuntimeError(f'arm_sim exited with {arm.returncode} during the run')
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        arm.terminate()
        try:
            arm.wait(10.0)
        except subprocess.TimeoutExpired:
            arm.kill()
            arm.wait()
    steps = args.seconds * STEP_RATE
    step_ns = moving[0][1]
    return {'load': os.getloadavg()[0], 'sent': sent[0],
            'step_us': step_ns / steps / 1e3, 'setpoint_us': step_ns / sent[0] / 1e3,
            'rest_step_us': rest[0][1] / steps / 1e3,
            'process_share': sum(ns for _, ns in moving) / (args.seconds * 1e9),
            'rest_share': sum(ns for _, ns in rest) / (args.seconds * 1e9),
            'thread_share': step_ns / (args.seconds * 1e9),
            'top': '; '.join(
                f'{label} ' + ', '.join(f'{names[tid]}:{tid} {ns / steps / 1e3:.0f}'
                                        for tid, ns in threads[:3])
                for label, threads in (('moving', moving), ('rest', rest)))}


def main():
    """Measure and print one row per repeat."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--robot', default='ur5')
    parser.add_argument('--source', type=pathlib.Path, default=ROOT)
    parser.add_argument('--repeats', type=int, default=1)
    args = parser.parse_args()
    args.source = args.source.resolve()
    print(f'arm_sim from {args.source}, {args.robot}, {args.rate:g} Hz setpoints, '
          f'{args.seconds:g} s at rest then moving')
    print('| load (1 min) | setpoints | step thread per step, moving [us] | per setpoint '
          '[us] | its share of a core | process moving / at rest [% core] | busiest thread '
          'at rest, per step [us] | busiest threads, us a step |')
    print('|---|---|---|---|---|---|---|---|')
    for repeat in range(args.repeats):
        load = os.getloadavg()[0]
        r = run(args, f'/arm_sim_cost_{os.getpid()}_{repeat}')
        print(f'| {load:.2f} | {r["sent"]} | {r["step_us"]:.0f} | {r["setpoint_us"]:.0f} | '
              f'{100 * r["thread_share"]:.1f} % | {100 * r["process_share"]:.1f} / '
              f'{100 * r["rest_share"]:.1f} | {r["rest_step_us"]:.0f} | {r["top"]} |', flush=True)


if __name__ == '__main__':
    main()
