"""Setpoint stream: period jitter, missed periods and request latency of trajectory_server.

Usage: ``python bench/stream.py [--quick] [--rates 250 500 1000] [--motions N]
[--repeats R] [--stream-priority P] [--cpu-latency US] [--save DIR]``.

Per sampling rate, ``trajectory_server`` and ``arm_sim`` run as two separate processes
(``.venv/bin/trajectory_server``, ``.venv/bin/arm_sim``; DDS on loopback, a ROS domain and
namespace of this run). This process sends ``N`` PTP requests (``~/ptp``, between home and
a configuration 0.5 rad away on every joint) and ``N`` LIN requests (``~/lin``, 0.1 m back
and forth from the home TCP), one after the other, and records the ``joint_trajectory``
stream with its receive times (the middleware's ``received_timestamp`` of each message,
taken by DDS on arrival, so this process's own executor delays do not count; raw
subscription, the stamp is read from the CDR bytes):

- jitter: ``|period - 1 / rate|`` of consecutive received setpoints of one motion
  (p50, p99, max), in ms;
- missed: grid periods with no setpoint (gaps in the setpoint stamps, which the server puts
  on a ``1 / rate`` grid), against the number of periods of the motions;
- latency: request published -> first setpoint received (median, max), in ms; it includes
  planning (IK at every sample for LIN);
- busy: a long PTP streams while a LIN is requested (queued behind it, so planned while the
  PTP's setpoints go out; 0.1 m from where the PTP ends): the PTP's jitter and missed
  periods while the server plans, with both readers and with the recorder the only one;
- idle CPU: CPU time of each node's process (the server with its streaming process) over
  the same 10 s while nothing moves and ``arm_sim`` publishes ``joint_states`` at 250 Hz, as
  a share of one core.

Each rate runs ``--repeats`` times (default 3), the server and every peer and floor row in
each repeat; the table shows the quietest repeat, since timings taken on a loaded machine
hide the stream's own behaviour: the one with the smallest share of the CPU time the
hypervisor stole from this virtual machine while it ran (``steal`` in ``/proc/stat``: time
no process here could run), the lower load average (``os.getloadavg``, 1 minute, taken
when it started) between equal shares. Its label gives both. The load average alone does
not show the steal: one evening's repeats at load 0.35-0.80 had 3-13 % steal and the C
floor loop missed up to 30 of 779 periods at 250 Hz; the repeat at load 0.31 of another
had 14 % steal and the worst rows of its rate. Each repeat's header line gives its share
too.

Peer, in the same run: a bare rclpy timer in its own process publishing a one-point
6-joint ``JointTrajectory`` at the same rate (``--baseline`` mode of this script): the
jitter that rclpy and DDS alone give on this machine; once at normal scheduling and once
with the scheduling the server's streaming process runs with (``SCHED_FIFO`` at
``--stream-priority`` for its spinning thread, as the streaming process's loop, and one
below for the DDS threads that take the publisher's lock), so that
the server rows compare with a peer given the same priority. These two have one reader
(the recorder); the server's stream always has two (``arm_sim`` and the recorder), so a
third peer row runs the SCHED_FIFO timer with an ``arm_sim`` process subscribed as well
(it follows the peer's setpoints, the robot's home configuration): the floor of a stream
with two readers. For the like-for-like comparison with the one-reader peers, the server
runs a second time per repeat with the recorder as the stream's only reader: ``arm_sim``
runs and publishes ``joint_states`` at 250 Hz as before, but its ``joint_trajectory`` is
remapped to a topic nobody publishes, so the arm stays at home and the server, idle, starts
each motion from ``joint_states`` (it resyncs once they have been still for
``RESYNC_SETTLE_TIME`` after its last setpoint; the benchmark waits for that). Each of
those motions goes from home to the same target (PTP 0.5 rad away, LIN 0.1 m), must end
``finished`` and must begin with a setpoint at the arm's state (1e-6 rad), else it counts as
a request that did not finish. Rows "server PTP / LIN, recorder the only reader", with their
own publish() and delivery rows. The server rows name the
scheduling their streaming process had (read from ``/proc`` while it ran). And the
machine's floor, no ROS at all: a Python loop sleeping to each grid time, and (when a C
compiler is found) ``bench/wakeup_floor.c``, the same loop in C with ``clock_nanosleep``
at ``SCHED_FIFO`` priority; their jitter is that of consecutive wake-ups, their missed
periods the grid times slept through.

The server's own part: the streaming process records when it published each setpoint
(``CP_PTP_STREAM_TRACE``, see ``PublishTrace`` in ``ros/stream_process.py``); the row
"streaming process, publish()" is the jitter of those times (consecutive grid points
only: a gap between motions is no period) and the grid points it did not publish inside
the motions (from each one's ``started`` to its ``finished`` status stamp; a motion sent
when the one before ended starts a few grid points later, which is no missed period).
Against the rows above it tells the stream's timing from the delivery's (the DDS
transport and the receiving process, at normal priority, on the same loaded cores). The
row "delivery to the recorder" is that delivery itself: per setpoint, the recorder's DDS
receive time minus the return of its ``publish()`` (matched by stamp; its columns are
those of the jitter), and the published setpoints the recorder never got.

``--save DIR`` keeps, per server run, the streaming process's trace, the recorder's
setpoints (monotonic and DDS receive times, stamps), the motions' windows and their
node-clock spans in ``DIR/<rate>hz_<repeat>_<readers>.npz``, to take single long periods
apart afterwards (wake-up, ``publish()`` or delivery: ``bench/stream_periods.py``). Under
the table, the grid points the streaming process skipped inside motions in each rate's
quietest repeat, per cause (a late wake-up, a step that ended late, a slot not written
when read; ``stream_periods.skip_counts``). Each
repeat's header line says how long its parts took and the share of CPU time stolen in
each (``/proc/stat`` counts it in 10 ms ticks: one tick is 0.1 % of a 5 s part on two
CPUs).

``--cpu-latency US`` runs the server with ``stream_cpu_latency`` US (a PM QoS CPU latency
request its streaming process holds while it moves) and holds the same request itself
while the peers and floors run, so every row of a repeat sees idle CPUs kept out of the
same idle states; without it (-1, the default) nothing is requested. It needs write access
to ``/dev/cpu_dma_latency``: refused, the run ends before it starts, with the reason.

Timings are noisy on a shared 2-core machine; read the server rows against the peer and
floor rows of the same rate.
"""

import argparse
import os
import pathlib
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
import numpy as np
import pinocchio as pin
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from stream_periods import skip_counts, trace_steps  # bench/, this script's folder
from trajectory_msgs.msg import JointTrajectory

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# Read by rclpy.init() in this process and inherited by the nodes' processes.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))   # not the tests' 1..100

from cp_ptp_planner.core.kinematics import RobotModel  # noqa: E402
from cp_ptp_planner.ros import conversions  # noqa: E402
from cp_ptp_planner.ros.setpoint_stream import (  # noqa: E402
    cpu_latency_refusal, CpuLatencyRequest, NO_CPU_LATENCY)
from cp_ptp_planner.ros.trajectory_server import RESYNC_SETTLE_TIME  # noqa: E402

BIN = pathlib.Path(sys.executable).parent
ROBOT = 'ur5'
#: Seconds over which the idle CPU of each node is measured (both at once).
IDLE_SECONDS = 10.0
#: Where ``arm_sim``'s ``joint_trajectory`` goes in the one-reader rows (nobody publishes).
UNUSED_TOPIC = 'joint_trajectory_not_followed'


def _executable(name):
    path = BIN / name
    if path.exists():
        return [str(path)]
    return [sys.executable, '-m', f'cp_ptp_planner.ros.{name}']


def _stop_process(proc, timeout=15.0):
    """End a process this script started: SIGINT, then SIGKILL after ``timeout``."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class Probe(Node):
    """Records the setpoint stream and the server's status; publishes requests.

    The setpoints are taken by a thread of their own from a node no executor spins (an
    rclpy wait set on the one raw subscription, every queued message taken at each
    wake-up): an executor's wake-up per setpoint would load the two cores with the
    recorder's own Python work, which delays every other process's DDS threads, and the
    stream it measures. What counts is the middleware's receive time either way.
    """

    def __init__(self, ns, context):
        super().__init__('stream_bench', context=context, use_global_arguments=False,
                         start_parameter_services=False)
        self.lock = threading.Lock()
        self.setpoints = []     # (receive monotonic s, DDS receive time s, stamp ns)
        self.messages = {}      # stamp ns -> the serialized setpoint (read after the run)
        self.status = []        # (receive monotonic s, DiagnosticStatus)
        self._sp_node = Node('stream_bench_setpoints', context=context,
                             use_global_arguments=False, start_parameter_services=False,
                             enable_rosout=False)
        self._sp_sub = self._sp_node.create_subscription(
            JointTrajectory, f'{ns}/joint_trajectory', lambda *_: None, 1000, raw=True)
        self._context = context
        self._stop = threading.Event()
        self._guard = GuardCondition(None, None, context=context)
        self._recorder = threading.Thread(target=self._record, name='recorder', daemon=True)
        self._recorder.start()
        self.create_subscription(DiagnosticStatus, f'{ns}/trajectory_server/status',
                                 self._on_status, 100)
        self.ptp_pub = self.create_publisher(JointTrajectory, f'{ns}/trajectory_server/ptp',
                                             10)
        self.lin_pub = self.create_publisher(PoseStamped, f'{ns}/trajectory_server/lin', 10)

    def _record(self):
        sub, guard = self._sp_sub, self._guard
        wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, self._context.handle)
        while not self._stop.is_set() and self._context.ok():
            with sub.handle, guard.handle:
                wait_set.clear_entities()
                wait_set.add_subscription(sub.handle)
                wait_set.add_guard_condition(guard.handle)
                wait_set.wait(100_000_000)
                while True:
                    taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is None:
                        break
                    self._on_sp(*taken)

    def destroy_node(self):
        """Stop the recorder thread, then destroy both nodes."""
        self._stop.set()
        self._guard.trigger()
        self._recorder.join(timeout=5.0)
        self._guard.destroy()
        self._sp_node.destroy_node()
        return super().destroy_node()

    def _on_sp(self, raw, info):
        now = time.monotonic()
        # CDR: 4 bytes of encapsulation header, then header.stamp (int32 sec, uint32 nanosec).
        sec, nanosec = struct.unpack_from('<iI' if raw[1] == 1 else '>iI', raw, 4)
        stamp = sec * 1_000_000_000 + nanosec
        with self.lock:
            self.setpoints.append((now, info['received_timestamp'] * 1e-9, stamp))
            self.messages[stamp] = raw

    def _on_status(self, msg):
        with self.lock:
            self.status.append((time.monotonic(), msg))

    def statuses_since(self, t):
        with self.lock:
            return [m for (tr, m) in self.status if tr >= t]

    def setpoints_between(self, t0, t1):
        with self.lock:
            return [(tr, dds, st) for (tr, dds, st) in self.setpoints if t0 <= tr <= t1]


def _wait(predicate, timeout, interval=0.01):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    return None


def _request(probe, kind, target, names, timeout=60.0):
    """Publish one request; wait for its end. Returns ``(t_request, t_end, status)``."""
    t_req = time.monotonic()
    if kind == 'ptp':
        msg = conversions.trajectory_to_msg(names, [0.0], [target])
        probe.ptp_pub.publish(msg)
    else:
        probe.lin_pub.publish(PoseStamped(pose=conversions.se3_to_pose(target)))

    def outcome():
        for m in probe.statuses_since(t_req):
            values = conversions.status_values(m)
            event = values.get('event')
            if event == 'rejected':
                return m
            if event in ('finished', 'stopped'):
                return m
        return None
    status = _wait(outcome, timeout)
    return t_req, time.monotonic(), status


def _ends(probe, t, count):
    """Return the first ``count`` finished / stopped / rejected statuses since ``t`` (or None)."""
    ends = [m for m in probe.statuses_since(t) if conversions.status_values(m).get('event')
            in ('finished', 'rejected', 'stopped')]
    return ends[:count] if len(ends) >= count else None


def _motion_stats(probe, t_req, t_end, rate):
    sps = probe.setpoints_between(t_req, t_end + 0.5)
    if len(sps) < 2:
        return None
    recv = np.array([s[1] for s in sps])
    stamps = np.array([s[2] for s in sps], dtype=np.int64)
    period = 1.0 / rate
    jitter = np.abs(np.diff(recv) - period)
    steps = np.round(np.diff(stamps) * 1e-9 / period).astype(int)
    missed = int(np.sum(np.maximum(steps - 1, 0)))
    return {'jitter': jitter, 'missed': missed, 'periods': int(np.sum(steps)),
            'latency': sps[0][0] - t_req}


def _wakeup_stats(wake_s, rate):
    """Stats of wake-up times on a ``1 / rate`` grid (the floor rows)."""
    period = 1.0 / rate
    gaps = np.diff(np.asarray(wake_s, dtype=float))
    steps = np.maximum(np.round(gaps / period).astype(int), 1)
    return {'jitter': np.abs(gaps - period), 'missed': int(np.sum(steps - 1)),
            'periods': int(np.sum(steps)), 'latency': float('nan')}


def run_python_floor(rate, seconds):
    """Wake-ups of a plain Python loop sleeping to each grid time (no ROS)."""
    period_ns = int(round(1e9 / rate))
    base = time.monotonic_ns()
    k, wake = 0, []
    for _ in range(int(seconds * rate)):
        k += 1
        remaining = base + k * period_ns - time.monotonic_ns()
        while remaining > 0:
            time.sleep(remaining * 1e-9)
            remaining = base + k * period_ns - time.monotonic_ns()
        now = time.monotonic_ns()
        wake.append(now * 1e-9)
        k = max(k, (now - base) // period_ns)   # slept through grid times: missed
    return _wakeup_stats(wake, rate)


def run_c_floor(rate, seconds):
    """Wake-ups of ``bench/wakeup_floor.c`` (SCHED_FIFO if allowed); ``None`` without cc."""
    cc = shutil.which('cc') or shutil.which('gcc')
    if cc is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        exe = os.path.join(tmp, 'wakeup_floor')
        subprocess.run([cc, '-O2', '-o', exe, str(ROOT / 'bench' / 'wakeup_floor.c')],
                       check=True)
        out = subprocess.run([exe, str(rate), str(seconds), 'fifo'], check=True,
                             capture_output=True, text=True)
    return _wakeup_stats([int(line) * 1e-9 for line in out.stdout.split()], rate)


def _scheduling(pid):
    """Say a process's scheduling in words: ``'SCHED_FIFO 50'`` or ``'normal'``."""
    try:
        policy = os.sched_getscheduler(pid)
        priority = os.sched_getparam(pid).sched_priority
    except OSError:
        return 'unknown'
    return f'SCHED_FIFO {priority}' if policy == os.SCHED_FIFO else 'normal'


def _priority_words(priority):
    """Say a ``--stream-priority`` in words: ``'SCHED_FIFO 50'`` or ``'normal'``."""
    return f'SCHED_FIFO {priority}' if priority else 'normal'


def _stream_scheduling(server_pid):
    """Say the scheduling of the server's streaming process (its child) in words."""
    children = _children(server_pid)
    return _scheduling(children[0]) if children else 'no streaming process'


def _load_trace(path):
    """Load the rows of a streaming process's trace, or ``None``.

    Per published setpoint: stamp, begin and end of its ``publish()``, its step's wake-up
    and the stamp that step slept to (ns; ``PublishTrace``).
    """
    try:
        return np.load(path)
    except OSError:
        return None


def _motion_spans(statuses, period_ns):
    """Return the node-clock spans of the streamed motions, ns: ``(M, 2)`` ``(first, last)``.

    From the server's status messages: a request's ``started`` stamp to its ``finished``
    or ``stopped`` stamp, which is the motion's end time itself, between two grid points;
    the setpoint at rest there is the next grid point, so a span reaches to just under a
    period after it. Spans that meet (a queued motion starts where its predecessor ended)
    are merged, since the stream goes on through the hand-over.
    """
    started, spans = {}, []
    for msg in statuses:
        values = conversions.status_values(msg)
        event, rid, stamp = values.get('event'), values.get('request_id'), values.get('stamp')
        if stamp is None or rid is None:
            continue
        sec, nanosec = conversions.stamp_from_text(stamp)
        ns = sec * 1_000_000_000 + nanosec
        if event == 'started':
            started[rid] = ns
        elif event in ('finished', 'stopped') and rid in started:
            spans.append((started.pop(rid), ns + period_ns - 1))
    merged = []
    for first, last in sorted(spans):
        if merged and first <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], last)
        else:
            merged.append([first, last])
    return np.array(merged, dtype=np.int64).reshape(-1, 2)


def _trace_stats(rows, rate, spans):
    """Publish-time stats of a streaming process's trace (``None`` if it wrote none).

    ``spans``: the motions (:func:`_motion_spans`); only the grid points inside them count.
    """
    if rows is None or len(rows) < 2:
        return None
    period_ns = int(round(1e9 / rate))
    steps, inside = trace_steps(rows, period_ns, spans)
    consecutive = steps == 1
    jitter = np.abs(np.diff(rows[:, 2])[consecutive] - period_ns) * 1e-9
    return {'jitter': jitter, 'missed': int(np.sum(steps[inside] - 1)),
            'periods': int(np.sum(steps[inside])), 'latency': float('nan'),
            'causes': skip_counts(rows, period_ns, steps, inside)}


def _delivery_stats(rows, setpoints):
    """Delivery of the traced setpoints to the recorder (``None`` without a trace).

    Per setpoint published (a trace row), the recorder's DDS receive time minus the return
    of ``publish()``, both on the system clock, matched by stamp; in the row's "jitter"
    columns. Its "missed / periods" are the published setpoints the recorder did not get,
    of those published while it recorded.

    :param rows: the trace rows (stamp, begin, end of ``publish()``, ...; ns).
    :param setpoints: the recorder's ``(monotonic s, DDS receive s, stamp ns)`` tuples.
    """
    if rows is None or len(rows) == 0 or not setpoints:
        return None
    received = {stamp: dds for _, dds, stamp in setpoints}
    first, last = min(received), max(received)
    inside = rows[(rows[:, 0] >= first) & (rows[:, 0] <= last)]
    delays = [received[int(stamp)] - end * 1e-9 for stamp, end in inside[:, [0, 2]]
              if int(stamp) in received]
    return {'jitter': np.asarray(delays), 'missed': int(len(inside) - len(delays)),
            'periods': int(len(inside)), 'latency': float('nan')}


#: How far from home (rad, any joint) the first setpoint received for a motion from home
#: may be in the one-reader rows: up to 4 skipped periods at 250 Hz take the PTP (5 rad/s^2)
#: 0.5 * 5 * 0.016^2 = 6.4e-4 rad from home and the LIN less; one skipped period, 4e-5 rad.
START_TOLERANCE = 1e-3


def _first_setpoint(probe, t_req, t_end, names):
    """Positions (in ``names`` order) of the first setpoint received for a motion, or ``None``."""
    sps = probe.setpoints_between(t_req, t_end + 0.5)
    if not sps:
        return None
    with probe.lock:
        raw = probe.messages[sps[0][2]]
    msg = deserialize_message(raw, JointTrajectory)
    by_name = dict(zip(msg.joint_names, msg.points[0].positions))
    return np.array([by_name[name] for name in names])


def run_server(rate, motions, ns, priority=None, readers=2, save=None,
               cpu_latency=NO_CPU_LATENCY):
    """Start both nodes at ``rate``; run the PTP and LIN requests; return their stats.

    ``readers``: 2, ``arm_sim`` follows the stream and the recorder reads it too (every
    motion starts where the last one ended: PTP home and away in turn, LIN there and
    back, then the busy rows and the idle CPU); 1, the recorder is the stream's only
    reader: ``arm_sim`` runs and publishes ``joint_states`` as before but its
    ``joint_trajectory`` is remapped to a topic nobody publishes, so it stays at home and
    the server resyncs to it while idle. Each motion then waits for that resync
    (``RESYNC_SETTLE_TIME`` after the last one ended) and goes from home to the same
    target; its first setpoint received must be the arm's state (or, when the first
    period was skipped, a setpoint within ``START_TOLERANCE`` of it), else it counts as
    not finished. Then the busy rows, each from home after a resync; no idle CPU.

    ``save``: a path prefix; the trace, the recorder's setpoints and the motions' windows
    go to ``<save>.npz`` (for a look at single periods after the run). ``cpu_latency``: the
    server's ``stream_cpu_latency`` (``NO_CPU_LATENCY``: its default, none).
    """
    robot = RobotModel.load(ROBOT)
    names = list(robot.joint_names)
    home = np.asarray(robot.home, dtype=float)
    away = home + 0.5
    tcp = robot.fk(home)
    shifted = pin.SE3(tcp.rotation, tcp.translation + np.array([0.0, 0.1, 0.0]))
    env = dict(os.environ)
    trace_dir = tempfile.TemporaryDirectory()
    env['CP_PTP_STREAM_TRACE'] = os.path.join(trace_dir.name, 'trace')
    ros_ns = ['--ros-args', '-r', f'__ns:={ns}']
    # One reader: arm_sim's intake on a topic of its own (it publishes joint_states still).
    unsubscribed = [] if readers == 2 else ['-r', f'joint_trajectory:={UNUSED_TOPIC}']
    arm = subprocess.Popen(_executable('arm_sim') + ros_ns + unsubscribed
                           + ['-p', f'robot:={ROBOT}'],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    server = subprocess.Popen(
        _executable('trajectory_server') + ros_ns + [
            '-p', f'robot:={ROBOT}', '-p', f'sampling_rate:={rate}']
        + ([] if priority is None else ['-p', f'stream_priority:={priority}'])
        + ([] if cpu_latency < 0 else ['-p', f'stream_cpu_latency:={cpu_latency}']),
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    context = Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    probe = Probe(ns, context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    results = {'ptp': [], 'lin': [], 'busy': [], 'idle_cpu': None}
    rejected = []
    windows = []    # (kind code, t_request, t_end) of each motion measured
    try:
        if not _wait(lambda: probe.ptp_pub.get_subscription_count() > 0
                     and probe.lin_pub.get_subscription_count() > 0, 60.0):
            raise RuntimeError('trajectory_server did not come up within 60 s')
        # The server waits for the first joint_states: retry the first request until taken.
        for _ in range(40):
            t_req, t_end, status = _request(probe, 'ptp', home, names)
            if status is not None and conversions.status_values(status).get('event') != \
                    'rejected':
                break
            time.sleep(0.5)
        results['scheduling'] = _stream_scheduling(server.pid)   # up before the first motion
        if readers == 2:
            plan = [('ptp', away), ('ptp', home)] * ((motions + 1) // 2)
            plan = plan[:motions] + [('ptp', home)] * (motions % 2)
            plan += [('lin', shifted), ('lin', tcp)] * ((motions + 1) // 2)
        else:
            plan = [('ptp', away)] * motions + [('lin', shifted)] * motions
        for kind, target in plan:
            if readers == 1:
                # The server starts from joint_states (home) once they have been still for
                # RESYNC_SETTLE_TIME after its last setpoint (polled every 40 ms).
                time.sleep(RESYNC_SETTLE_TIME + 0.15)
            t_req, t_end, status = _request(probe, kind, target, names)
            values = conversions.status_values(status) if status is not None else {}
            if values.get('event') != 'finished':
                rejected.append((kind, status.message if status is not None else 'timeout'))
                continue
            if readers == 1:
                # The motion's first setpoint is the arm's state; when its period came too
                # late it is skipped (not sent late) and the first one received is a few
                # periods into the motion: within START_TOLERANCE of home, where a motion
                # from the last target (no resync) starts 0.5 rad or 0.1 m away.
                first = _first_setpoint(probe, t_req, t_end, names)
                if first is None or np.max(np.abs(first - home)) > START_TOLERANCE:
                    rejected.append((kind, 'did not start from the arm at home: first '
                                     f'setpoint {first} (no resync to joint_states?)'))
                    continue
            stats = _motion_stats(probe, t_req, t_end, rate)
            if stats is not None:
                results[kind].append(stats)
                windows.append((0 if kind == 'ptp' else 1, t_req, t_end))
            time.sleep(0.2)
        far = home + np.array([1.0, -0.5, 0.5, 0.8, 0.6, 1.0])
        far_tcp = robot.fk(far)
        # A 0.1 m LIN from where the PTP ends (a queued request plans from there).
        beyond = pin.SE3(far_tcp.rotation, far_tcp.translation + np.array([0.0, 0.0, 0.1]))
        for _ in range(motions):
            if readers == 1:
                time.sleep(RESYNC_SETTLE_TIME + 0.15)    # from home again (resync)
            # A 0.9 s PTP on the UR5; 0.3 s into it a LIN request, planned while the PTP streams.
            t_req = time.monotonic()
            probe.ptp_pub.publish(conversions.trajectory_to_msg(names, [0.0], [far]))
            time.sleep(0.3)
            probe.lin_pub.publish(PoseStamped(pose=conversions.se3_to_pose(beyond)))
            ends = _wait(lambda: _ends(probe, t_req, 2), 60.0)
            if not ends or any(conversions.status_values(m).get('event') != 'finished'
                               for m in ends):
                rejected.append(('busy', 'the PTP or the LIN queued behind it did not finish'))
                continue
            # The PTP's own stream: from the request to its finished status.
            t_ptp_end = next(t for t, m in probe.status if m is ends[0])
            stats = _motion_stats(probe, t_req, t_ptp_end - 0.5, rate)
            if stats is not None:
                stats['latency'] = float('nan')
                results['busy'].append(stats)
                windows.append((2, t_req, t_ptp_end - 0.5))
            if readers == 2:
                _request(probe, 'ptp', home, names)
            time.sleep(0.2)
        if readers == 2:
            time.sleep(1.0)
            # Both over the same 10 s (the goal's measure).
            server_share, arm_share = _cpu_shares([server.pid, arm.pid], IDLE_SECONDS)
            results['idle_cpu'] = {'trajectory_server': server_share, 'arm_sim': arm_share}
    finally:
        executor.shutdown(timeout_sec=2.0)
        spinner.join(timeout=5.0)
        probe.destroy_node()
        context.try_shutdown()
        _stop_process(server)
        _stop_process(arm)
        traces = [os.path.join(trace_dir.name, f) for f in os.listdir(trace_dir.name)]
        rows = _load_trace(traces[0]) if traces else None
        with probe.lock:
            spans = _motion_spans([m for _, m in probe.status], int(round(1e9 / rate)))
        results['trace'] = _trace_stats(rows, rate, spans)
        with probe.lock:
            setpoints = list(probe.setpoints)
        results['delivery'] = _delivery_stats(rows, setpoints)
        if save is not None:
            np.savez(save, trace=rows if rows is not None else np.zeros((0, 3), np.int64),
                     setpoints=np.array(setpoints, dtype=float).reshape(-1, 3),
                     stamps=np.array([s[2] for s in setpoints], dtype=np.int64),
                     windows=np.array(windows, dtype=float).reshape(-1, 3), motions=spans,
                     rate=rate)
        trace_dir.cleanup()
    return results, rejected


def _skip_words(readers, counts):
    """One line's part: the streaming process's skipped grid points of a run, by cause."""
    if counts is None:
        return f'{readers}: no wake-up times in the trace'
    return (f'{readers} {sum(counts.values())} ({counts["late wake-up"]} slept through after '
            f'a late wake-up, {counts["late step"]} after a step that ended late, '
            f'{counts["not written"]} not written when read)')


def _children(pid):
    """Process ids of the running children of ``pid`` (the streaming process)."""
    out = []
    for task in os.listdir(f'/proc/{pid}/task'):
        with open(f'/proc/{pid}/task/{task}/children') as f:
            out += [int(child) for child in f.read().split()]
    return out


def _cpu_seconds(pid):
    """User + system CPU time of a process and its children so far, s (``/proc``)."""
    total = 0
    for one in [pid] + _children(pid):
        with open(f'/proc/{one}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        total += int(fields[11]) + int(fields[12])
    return total / os.sysconf('SC_CLK_TCK')


def _cpu_jiffies():
    """Return ``(steal, total)``: the machine's CPU time so far in clock ticks (``/proc/stat``).

    ``steal`` is the time the hypervisor ran something else while this virtual machine had
    work (0 on bare metal or where the kernel does not count it).
    """
    with open('/proc/stat') as f:
        fields = [int(v) for v in f.readline().split()[1:]]
    # user nice system idle iowait irq softirq steal guest guest_nice: the guest times are
    # already in user and nice.
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


#: How long :func:`host_steal_under_load` keeps every CPU busy (s).
HOST_PROBE_SECONDS = 4.0  # /proc/stat ticks are 10 ms: one is 0.125 % of 4 s on 2 CPUs
#: Stolen share under load up to which the host counts as quiet. A rule of thumb from this
#: machine's runs: repeats with under 1 % stolen had the C floor loop's p99 at 0.06-0.14 ms
#: at 250 Hz, repeats with 3-40 % stolen 0.2-4.7 ms.
QUIET_STEAL = 0.005


def host_steal_under_load(seconds=HOST_PROBE_SECONDS):
    """Return the share of CPU time the hypervisor steals while every CPU here is busy.

    An idle virtual machine has nothing to be stolen from, so the share at rest says
    nothing about the host: here one busy-looping process per CPU runs for ``seconds``
    and the share is taken over them (``/proc/stat``). A benchmark taken while it is well
    above :data:`QUIET_STEAL` shows the host's other guests more than the stream.
    """
    spin = ('import sys, time\nend = time.monotonic() + float(sys.argv[1])\n'
            'while time.monotonic() < end:\n    pass\n')
    start = _cpu_jiffies()
    spinners = [subprocess.Popen([sys.executable, '-c', spin, str(seconds)])
                for _ in range(os.cpu_count() or 1)]
    for spinner in spinners:
        spinner.wait()
    return _steal_between(start, _cpu_jiffies())


def _steal_between(start, end):
    """Share of the CPU time stolen by the hypervisor between two :func:`_cpu_jiffies`."""
    return (end[0] - start[0]) / max(end[1] - start[1], 1)


def _cpu_shares(pids, seconds):
    """Shares of one core the processes (each with its children) used over the next ``seconds``.

    :returns: a list, in the order of ``pids``.
    """
    start, t0 = [_cpu_seconds(pid) for pid in pids], time.monotonic()
    time.sleep(seconds)
    elapsed = time.monotonic() - t0
    return [(_cpu_seconds(pid) - s) / elapsed for pid, s in zip(pids, start)]


def run_baseline(rate, seconds, ns, priority=0, arm_sim=False):
    """Receive a bare rclpy timer stream (another process) at ``rate`` for ``seconds``.

    ``priority``: the publisher's SCHED_FIFO priority (0: normal scheduling). ``arm_sim``:
    an ``arm_sim`` process in ``ns`` is the stream's second reader, as it is of the
    server's stream (the publisher sends the robot's joint names and home configuration,
    which ``arm_sim`` follows), and the publisher starts 1 s after both readers are matched.
    """
    env = dict(os.environ)
    arm = None
    if arm_sim:
        arm = subprocess.Popen(
            _executable('arm_sim') + ['--ros-args', '-r', f'__ns:={ns}', '-p',
                                      f'robot:={ROBOT}'],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    pub = subprocess.Popen([sys.executable, __file__, '--baseline', str(rate), str(seconds),
                            ns, str(priority), 'arm_sim' if arm_sim else 'alone'], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    context = Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    probe = Probe(ns, context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        first = _wait(lambda: probe.setpoints_between(0.0, 1e18), 60.0)
        if not first:
            raise RuntimeError('the baseline publisher did not come up within 60 s')
        t0 = time.monotonic()
        pub.wait(timeout=seconds + 60.0)
        stats = _motion_stats(probe, t0, time.monotonic(), rate)
        if stats is not None:
            stats['latency'] = float('nan')
    finally:
        executor.shutdown(timeout_sec=2.0)
        spinner.join(timeout=5.0)
        probe.destroy_node()
        context.try_shutdown()
        _stop_process(pub)
        if arm is not None:
            _stop_process(arm)
    return stats


#: How long the peer waits after its readers are matched before its timer starts (s).
BASELINE_SETTLE = 1.0


def baseline_publisher(rate, seconds, ns, priority=0, arm_sim=False):
    """Publish one-point setpoints on a stamp grid from a bare rclpy timer (the peer).

    With ``priority``, scheduled like the server's streaming process: the spinning thread
    at SCHED_FIFO ``priority`` (set after ``rclpy.init``), the DDS threads that take the
    publisher's lock (``writer_lock_threads``) at ``priority - 1``, the other DDS threads
    at normal scheduling, as the streaming process's. With ``arm_sim``, the setpoints are the
    robot's home configuration with its joint names (``arm_sim`` follows them). The timer
    starts :data:`BASELINE_SETTLE` after the readers (the recorder, and ``arm_sim``) are
    matched.
    """
    from cp_ptp_planner.ros.setpoint_stream import _prepare_thread, set_realtime
    from cp_ptp_planner.ros.stream_process import writer_lock_threads
    rclpy.init(args=[])
    refused = _prepare_thread(priority)
    node = Node('stream_baseline')
    pub = node.create_publisher(JointTrajectory, f'{ns}/joint_trajectory', 50)
    if refused is None and priority > 1:
        # As the streaming process: the threads that take the publisher's lock below it.
        for tid, _ in writer_lock_threads():
            set_realtime(priority - 1, tid)
    if arm_sim:
        robot = RobotModel.load(ROBOT)
        names, q = list(robot.joint_names), np.asarray(robot.home, dtype=float)
    else:
        names, q = [f'j{i}' for i in range(6)], np.zeros(6)
    period_ns = int(round(1e9 / rate))
    # Wait for the subscribers and let the discovery settle, then start the timer and
    # publish for `seconds`: like the server's stream, whose readers have long been matched
    # when its motions start (before, the timer ticked while arm_sim was still being
    # matched, and what the recorder got meanwhile counted).
    readers = 2 if arm_sim else 1
    deadline = time.monotonic() + 30.0
    while pub.get_subscription_count() < readers and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    settled = time.monotonic() + BASELINE_SETTLE
    while time.monotonic() < settled:
        rclpy.spin_once(node, timeout_sec=0.05)
    t0 = node.get_clock().now().nanoseconds

    def tick():
        now = node.get_clock().now().nanoseconds
        k = (now - t0) // period_ns
        pub.publish(conversions.setpoint_to_msg(
            names, conversions.seconds_to_time((t0 + k * period_ns) * 1e-9), q, q, q))
    node.create_timer(1.0 / rate, tick)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()


def _row(label, stats_list):
    if not stats_list:
        return f'| {label} | - | - | - | - | - |'
    jitter = np.concatenate([s['jitter'] for s in stats_list]) * 1e3
    missed = sum(s['missed'] for s in stats_list)
    periods = sum(s['periods'] for s in stats_list)
    latency = np.array([s['latency'] for s in stats_list]) * 1e3
    lat = '-' if np.all(np.isnan(latency)) else \
        f'{np.median(latency):.1f} / {np.max(latency):.1f}'
    return (f'| {label} | {np.percentile(jitter, 50):.3f} | {np.percentile(jitter, 99):.3f} '
            f'| {np.max(jitter):.2f} | {missed} / {periods} | {lat} |')


def main(argv=None):
    """Run the benchmark and print the table; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='2 motions per type and rate')
    parser.add_argument('--rates', type=int, nargs='+', default=[250, 500, 1000])
    parser.add_argument('--motions', type=int, default=4, help='requests per motion type')
    parser.add_argument('--repeats', type=int, default=3,
                        help='runs per rate; the table shows the quietest one (least CPU time '
                        'stolen by the hypervisor)')
    parser.add_argument('--stream-priority', type=int, default=50,
                        help="the server's stream_priority (0: normal scheduling), also the "
                        'SCHED_FIFO priority of the second peer row')
    parser.add_argument('--cpu-latency', type=int, default=NO_CPU_LATENCY, metavar='US',
                        help="the server's stream_cpu_latency (a PM QoS CPU latency request, "
                        'us, held while it streams), also held by this script while the '
                        'peers and floors run; -1 (default): none')
    parser.add_argument('--save', metavar='DIR',
                        help="keep each server run's publish() trace, the recorder's "
                        'setpoints and the motion windows in DIR/<rate>hz_<repeat>_<readers>'
                        '.npz (diagnosis of single periods)')
    parser.add_argument('--check-host', action='store_true',
                        help='only measure the share of CPU time the hypervisor steals while '
                        f'every CPU is busy ({HOST_PROBE_SECONDS:g} s), and exit: 1 when it '
                        f'is over {100 * QUIET_STEAL:g} % (not quiet)')
    parser.add_argument('--baseline', nargs=5,
                        metavar=('RATE', 'SECONDS', 'NS', 'PRIORITY', 'READERS'),
                        help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.baseline:
        baseline_publisher(float(args.baseline[0]), float(args.baseline[1]), args.baseline[2],
                           int(args.baseline[3]), args.baseline[4] == 'arm_sim')
        return 0
    stolen = host_steal_under_load()
    host = (f'{100 * stolen:.1f} % of the CPU time stolen by the hypervisor while every CPU '
            f'was busy for {HOST_PROBE_SECONDS:g} s ('
            + ('quiet' if stolen <= QUIET_STEAL else
               f'not quiet: over {100 * QUIET_STEAL:g} %, the rows will show the '
               "host's other guests") + ')')
    if args.check_host:
        print(host)
        return 0 if stolen <= QUIET_STEAL else 1
    latency = CpuLatencyRequest(args.cpu_latency)
    if latency.probe() is not None:
        print(cpu_latency_refusal(args.cpu_latency, latency.error, latency.path))
        return 1
    motions = 2 if args.quick else args.motions
    print(f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, {ROBOT}, {motions} PTP + '
          f'{motions} LIN requests per rate; jitter = |period - 1/rate| of received '
          f'setpoints; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; '
          + host + ('' if not latency.wanted else
                    f'; a CPU latency request of {args.cpu_latency} us held by the server '
                    'while it streams and by this script while the peers and floors run'),
          flush=True)
    lines = ['| rate (load, stolen) | stream | jitter p50 [ms] | p99 [ms] | max [ms] '
             '| missed / periods | request -> first setpoint, median / max [ms] |',
             '|---|---|---|---|---|---|---|']
    idle, skips = [], []
    status = 0
    for rate in args.rates:
        runs = []
        for repeat in range(args.repeats):
            load = os.getloadavg()[0]
            ns = f'/stream_bench_{os.getpid()}_{rate}_{repeat}'
            save = None
            if args.save:
                os.makedirs(args.save, exist_ok=True)
                save = os.path.join(args.save, f'{rate}hz_{repeat + 1}_')
            took = [(time.monotonic(), _cpu_jiffies())]
            results, rejected = run_server(rate, motions, ns, args.stream_priority,
                                           save=save and save + '2readers',
                                           cpu_latency=args.cpu_latency)
            took.append((time.monotonic(), _cpu_jiffies()))
            # Like for like with the one-reader peers: the recorder the stream's only reader.
            alone, rejected_alone = run_server(rate, motions, ns + '_alone',
                                               args.stream_priority, readers=1,
                                               save=save and save + '1reader',
                                               cpu_latency=args.cpu_latency)
            took.append((time.monotonic(), _cpu_jiffies()))
            for kind, message in rejected + [(f'{kind} (one reader)', message)
                                             for kind, message in rejected_alone]:
                print(f'  {rate} Hz: a {kind} request did not finish: {message}', flush=True)
                status = 1
            seconds = 3.0 if args.quick else 6.0
            latency.hold()      # the peers and floors with the server's request (if any)
            baseline = run_baseline(rate, seconds, ns + '_baseline')
            baseline_rt = run_baseline(rate, seconds, ns + '_baseline_rt',
                                       args.stream_priority) if args.stream_priority else None
            # The server's stream has two readers (arm_sim and the recorder): the same peer
            # with arm_sim subscribed is the floor of that.
            baseline_arm = run_baseline(rate, seconds, ns + '_baseline_arm',
                                        args.stream_priority, arm_sim=True)
            took.append((time.monotonic(), _cpu_jiffies()))
            python_floor = run_python_floor(rate, seconds)
            c_floor = run_c_floor(rate, seconds)
            latency.release()
            took.append((time.monotonic(), _cpu_jiffies()))
            steal = _steal_between(took[0][1], took[-1][1])
            label = f'{rate} Hz ({load:.2f}, {100 * steal:.1f} %)'
            sched = f' [{results.get("scheduling", "unknown")}]'
            alone_sched = f' [{alone.get("scheduling", "unknown")}]'
            rows = ((f'{label} | server PTP{sched}', results['ptp']),
                    (f'{label} | server LIN{sched}', results['lin']),
                    (f'{label} | server PTP while a LIN is planned{sched}', results['busy']),
                    (f'{label} | streaming process, publish(), all motions{sched}',
                     [results['trace']] if results.get('trace') else []),
                    (f'{label} | delivery to the recorder (DDS receive - publish() return; '
                     'missed: lost / published), all motions',
                     [results['delivery']] if results.get('delivery') else []),
                    (f'{label} | server PTP, recorder the only reader{alone_sched}',
                     alone['ptp']),
                    (f'{label} | server LIN, recorder the only reader{alone_sched}',
                     alone['lin']),
                    (f'{label} | server PTP while a LIN is planned, recorder the only '
                     f'reader{alone_sched}', alone['busy']),
                    (f'{label} | streaming process, publish(), recorder the only reader'
                     f'{alone_sched}', [alone['trace']] if alone.get('trace') else []),
                    (f'{label} | delivery to the recorder, the only reader',
                     [alone['delivery']] if alone.get('delivery') else []),
                    (f'{label} | rclpy timer (peer) [normal]', [baseline] if baseline else []),
                    (f'{label} | rclpy timer (peer) [SCHED_FIFO {args.stream_priority}]',
                     [baseline_rt] if baseline_rt else None),
                    (f'{label} | rclpy timer (peer) + arm_sim as 2nd reader '
                     f'[{_priority_words(args.stream_priority)}]',
                     [baseline_arm] if baseline_arm else []),
                    (f'{label} | Python sleep loop, no ROS (floor)', [python_floor]),
                    (f'{label} | C clock_nanosleep SCHED_FIFO, no ROS (floor)',
                     [c_floor] if c_floor else []))
            rows = [_row(name, stats) for name, stats in rows if stats is not None]
            # each part's time and share of stolen CPU time: a burst of steal in one part
            # (the server's, a peer's) shows here, not in the repeat's share
            seconds_taken = ', '.join(
                f'{what} {b[0] - a[0]:.0f} s ({100 * _steal_between(a[1], b[1]):.1f} %)'
                for what, a, b in zip(('server', 'server with one reader', 'peers',
                                       'floors'), took, took[1:]))
            print(f'{rate} Hz, repeat {repeat + 1}/{args.repeats} ({seconds_taken}; '
                  f'{100 * steal:.1f} % of the CPU time stolen by the '
                  'hypervisor):\n'
                  + '\n'.join(rows),
                  flush=True)
            causes = [(readers, run['trace'].get('causes')) for readers, run in
                      (('two readers', results), ('the recorder alone', alone))
                      if run.get('trace')]
            runs.append((load, rows, results['idle_cpu'], steal, causes))
        load, rows, cpu, steal, causes = min(runs, key=lambda run: (run[3], run[0]))
        lines += rows
        idle.append(f'{rate} Hz ({load:.2f}, {100 * steal:.1f} % stolen): trajectory_server '
                    f'{100 * cpu["trajectory_server"]:.1f} %, arm_sim '
                    f'{100 * cpu["arm_sim"]:.1f} % of a core')
        skips.append(f'{rate} Hz ({load:.2f}, {100 * steal:.1f} % stolen): ' + '; '.join(
            _skip_words(readers, counts) for readers, counts in causes))
    print()
    print('\n'.join(lines))
    print('\nidle CPU, nothing moving, joint_states at 250 Hz (quietest repeat):')
    print('\n'.join(idle))
    print('\ngrid points the streaming process skipped inside motions, by cause (quietest '
          'repeat; bench/stream_periods.py):')
    print('\n'.join(skips))
    print(f'load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs')
    return status


if __name__ == '__main__':
    sys.exit(main())
