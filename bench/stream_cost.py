"""CPU the streaming process spends per setpoint, with subscribers, without the server.

Usage: ``python bench/stream_cost.py [--seconds S] [--rate HZ] [--readers N]
[--priority P] [--runs R]``.

This process starts the streaming process (``ros/stream_process.py``, as the server does:
a shared-memory ring, the ``joint_trajectory`` publisher at ``SCHED_FIFO`` ``--priority``)
and ``--readers`` subscriber processes (``--reader`` mode of this script: a raw
subscription each, reliable, depth 1000, that only counts), and writes a 6-joint setpoint
into the ring for every grid point, 20 ms ahead of its deadline, from a thread of its own
(as the server's producer does). Over ``S - 1`` seconds of streaming it reads the CPU time
(``/proc/<pid>/task/<tid>/schedstat``, ns) of the process's loop thread and of all its
threads (the loop plus the middleware's), divided by the setpoints published, and the
process's own trace (``CP_PTP_STREAM_TRACE``) gives the time from the start of each
publishing to the return of ``publish()`` (p50, p90, p99). Each run prints one line with
the load average (1 minute) at its start.

The package is imported from the checkout the script is in (for the streaming process
too: ``PYTHONPATH``), so two versions compare by running it alternately from each
checkout, with the same interpreter::

    .venv/bin/python /path/to/a/bench/stream_cost.py --runs 3
    .venv/bin/python /path/to/b/bench/stream_cost.py --runs 3

The figures are meaningful only against each other on the same machine state.
"""

import argparse
import glob
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAMES = ['shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
         'wrist_2_joint', 'wrist_3_joint']
#: How far ahead of its deadline the producer writes a slot (the server's default horizon).
HORIZON = 0.02


def reader(name, topic, seconds):
    """Count the messages of ``topic`` for ``seconds`` (a raw subscription)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from trajectory_msgs.msg import JointTrajectory
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())    # the end: count, then exit
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name)
    count = [0]

    def received(data):
        count[0] += 1
    node.create_subscription(JointTrajectory, topic, received, 1000, raw=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    end = time.monotonic() + seconds
    while time.monotonic() < end and not stop.is_set():
        executor.spin_once(timeout_sec=0.1)
    print(f'{name}: {count[0]} received', flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown()


def cpu_ns(pid):
    """``(loop thread, every thread)`` CPU time (ns) of process ``pid``."""
    loop = total = 0
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            with open(f'/proc/{pid}/task/{tid}/schedstat') as f:
                ns = int(f.read().split()[0])
        except OSError:
            continue    # a thread that ended
        total += ns
        if int(tid) == pid:
            loop = ns
    return loop, total


def percentiles_us(trace_rows):
    """``(p50, p90, p99)`` in us of end minus begin of a streaming process trace."""
    durations = (trace_rows[:, 2] - trace_rows[:, 1]) * 1e-3
    return tuple(float(np.percentile(durations, p)) for p in (50, 90, 99))


def run(seconds, rate, readers, priority):
    """Stream ``seconds`` at ``rate`` to ``readers`` subscribers; returns the figures."""
    from cp_ptp_planner.ros.setpoint_stream import SetpointGrid
    from cp_ptp_planner.ros.stream_process import StreamProcess, TRACE_ENV
    topic = f'/stream_cost_{os.getpid()}/joint_trajectory'
    period = 1_000_000_000 // rate
    grid = SetpointGrid(time.time_ns() // period * period, period)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        os.environ[TRACE_ENV] = os.path.join(tmp, 'trace')
        subscribers = [subprocess.Popen([sys.executable, __file__, '--reader', f'reader{i}',
                                         topic, str(seconds + 30)])
                       for i in range(readers)]
        process = None
        try:
            process = StreamProcess(grid, NAMES, topic, 1000, f'stream_cost_{os.getpid()}',
                                    priority=priority).start()
            if not process.wait_matched(readers, 30.0, settle=1.0):
                raise RuntimeError(f'the publisher matched {process.get_subscription_count()} '
                                   f'of {readers} readers in 30 s')
            first = grid.next_index(time.time_ns()) + int(0.03 * rate)
            last = first + int(seconds * rate)
            producer = threading.Thread(target=_produce, args=(process, grid, first, last))
            process.wake()
            producer.start()
            time.sleep(max(0.0, (grid.stamp_ns(first) - time.time_ns()) * 1e-9) + 0.2)
            published0, cpu0 = process.ring.published_count, cpu_ns(process.pid)
            time.sleep(seconds - 1.0)
            published1, cpu1 = process.ring.published_count, cpu_ns(process.pid)
            producer.join()
            process.sleep()
            process.wait_handled(last - 1, 5.0)
            missed = process.ring.missed_count
        finally:
            if process is not None:
                process.stop()
            for subscriber in subscribers:
                subscriber.terminate()
            for subscriber in subscribers:
                subscriber.wait()
        rows = np.concatenate([np.load(f) for f in glob.glob(os.path.join(tmp, '*.npy'))])
    count = published1 - published0
    return {'load': load, 'published': count, 'missed': missed,
            'loop_us': (cpu1[0] - cpu0[0]) / count * 1e-3,
            'process_us': (cpu1[1] - cpu0[1]) / count * 1e-3,
            'publish_us': percentiles_us(rows)}


def _produce(process, grid, first, last):
    n = len(NAMES)
    ahead = int(round(HORIZON / grid.period))
    phases = np.arange(n, dtype=float)
    k = first
    while k < last:
        now = grid.next_index(time.time_ns())
        while k < min(last, now + ahead):
            t = k * grid.period
            q = np.sin(t + phases)
            process.ring.write(k, q, np.cos(t + phases), -q, 1)
            k += 1
        time.sleep(0.002)


def main():
    """Run the measurement (or, with ``--reader``, be one of its subscribers)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=8.0,
                        help='streaming time per run (s; the CPU is counted over S - 1 s)')
    parser.add_argument('--rate', type=int, default=1000)
    parser.add_argument('--readers', type=int, default=2)
    parser.add_argument('--priority', type=int, default=50,
                        help='SCHED_FIFO priority of the streaming process (0: normal)')
    parser.add_argument('--runs', type=int, default=1)
    parser.add_argument('--reader', nargs=3, metavar=('NAME', 'TOPIC', 'SECONDS'),
                        help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.reader:
        reader(args.reader[0], args.reader[1], float(args.reader[2]))
        return 0
    # The package of this checkout, here and in the processes started (the streaming one).
    sys.path.insert(0, ROOT)
    os.environ['PYTHONPATH'] = os.pathsep.join(
        [ROOT] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p])
    if args.seconds < 2.0:
        parser.error(f'--seconds {args.seconds:g}: give 2 or more (the CPU is counted over '
                     'S - 1 s, from 0.2 s after the first setpoint)')
    for _ in range(args.runs):
        r = run(args.seconds, args.rate, args.readers, args.priority)
        p50, p90, p99 = r['publish_us']
        print(f'load {r["load"]:.2f}  {args.rate} Hz, {args.readers} readers: '
              f'{r["published"]} published, {r["missed"]} missed; CPU per setpoint: loop '
              f'thread {r["loop_us"]:.1f} us, process {r["process_us"]:.1f} us; publish() '
              f'p50 {p50:.1f} p90 {p90:.1f} p99 {p99:.1f} us', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
