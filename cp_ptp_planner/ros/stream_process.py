"""The streaming process: publishes ``joint_trajectory`` setpoints that the server produced.

The trajectory server plans, runs the motion executor and produces every setpoint a short
horizon (``stream_horizon``) ahead of its deadline into a
:class:`~cp_ptp_planner.ros.setpoint_ring.SetpointRing` in shared memory (an anonymous
``memfd``, gone with the last process that maps it). This process owns its own rclpy
context, one node (``<server>_setpoints``) and the ``joint_trajectory`` publisher (the
topic name comes resolved from the server, so its remaps and namespace apply; the domain
comes from the environment). It sleeps to the absolute deadline of each grid point with a
1 ns timer slack and, where allowed, SCHED_FIFO at ``stream_priority`` (the middleware
threads that take its publisher's lock one below: :func:`writer_lock_threads`), and
publishes the slot of that grid point with its grid stamp: no planning, and no GIL shared
with the server. With ``stream_cpu_latency`` it holds a PM QoS CPU latency request while
it steps its grid (:class:`~cp_ptp_planner.ros.setpoint_stream.CpuLatencyRequest`). While
nothing moves it blocks on a pipe and costs nothing; it dies with the server
(``PR_SET_PDEATHSIG``, and the pipe's end of file).

:class:`StreamProcess` is the server's handle; :func:`main` is the process
(``python -m cp_ptp_planner.ros.stream_process``).
"""

import ctypes
import gc
import json
import mmap
import os
import select
import signal
import struct
import subprocess
import sys
import time

import numpy as np

from cp_ptp_planner.ros.setpoint_ring import ring_bytes, SetpointRing, SlotConsumer
from cp_ptp_planner.ros.setpoint_stream import (
    _prepare_thread, cpu_latency_device, cpu_latency_refusal, CpuLatencyRequest,
    NO_CPU_LATENCY, realtime_refusal, set_realtime, SetpointGrid, STREAM_PRIORITY)

#: ``prctl`` option: signal to this process when its parent dies.
_PR_SET_PDEATHSIG = 1
#: How long an idle streaming process blocks before it checks that the server lives (s).
IDLE_CHECK = 0.5
#: How long (s) a request arriving at rest keeps the process on its grid (:meth:`warm`).
WARM_TIME = 0.5
#: The streaming process polls its publisher's matched count this often while stepping (s).
MATCH_POLL = 0.005
#: ... and collects the young generations of Python's garbage this often (s).
COLLECT_PERIOD = 0.5
#: ... and looks for middleware threads not yet at their priority this often (s), and when
#: its matched count changed (:class:`WriterLockPriority`).
THREAD_POLL = 1.0
#: Environment variable: path prefix of a :class:`PublishTrace` (diagnosis; unset: none).
TRACE_ENV = 'CP_PTP_STREAM_TRACE'
#: Setpoints a trace holds (200 s at 1 kHz).
TRACE_ROWS = 200_000


class StreamProcessError(RuntimeError):
    """The streaming process could not start (the server falls back to its thread)."""


class StreamProcess:
    """Start and feed the streaming process (the server's side).

    :param grid: the server's :class:`~cp_ptp_planner.ros.setpoint_stream.SetpointGrid`.
    :param joint_names: joint names of the setpoints.
    :param topic: the fully resolved ``joint_trajectory`` topic.
    :param depth: the publisher's queue depth (reliable, volatile).
    :param node_name: the process's node name.
    :param namespace: its namespace.
    :param slots: slots of the ring (more than the horizon in periods).
    :param ready_timeout: how long (s) :meth:`start` waits for the publisher.
    :param priority: SCHED_FIFO priority of the process (``stream_priority``; 0: normal
        scheduling).
    :param cpu_latency: the CPU latency request (microseconds) the process holds while it
        steps its grid (``stream_cpu_latency``, once the server found it may be made;
        :data:`~cp_ptp_planner.ros.setpoint_stream.NO_CPU_LATENCY`: none).
    """

    def __init__(self, grid, joint_names, topic, depth, node_name, namespace='/',
                 slots=4096, ready_timeout=20.0, priority=STREAM_PRIORITY,
                 cpu_latency=NO_CPU_LATENCY):
        self.grid = grid
        self._config = {'joint_names': list(joint_names), 'topic': topic, 'depth': int(depth),
                        'node_name': node_name, 'namespace': namespace or '/',
                        't0_ns': grid.t0_ns, 'period_ns': grid.period_ns,
                        'slots': int(slots), 'parent': os.getpid(),
                        'priority': int(priority), 'cpu_latency': int(cpu_latency),
                        'cpu_latency_device': cpu_latency_device()}
        self._ready_timeout = ready_timeout
        self.ring = None
        self.process = None
        self._memfd = self._map = self._wake_fd = None

    def start(self):
        """Start the process and wait for its publisher; returns ``self``.

        :raises StreamProcessError: it exited or did not get ready in time (why, in words).
        """
        n, slots = len(self._config['joint_names']), self._config['slots']
        size = ring_bytes(n, slots)
        read_fd = None
        try:
            self._memfd = os.memfd_create('cp_ptp_planner_setpoints', 0)
            os.ftruncate(self._memfd, size)
            self._map = mmap.mmap(self._memfd, size)
            self.ring = SetpointRing(self._map, n, slots, init=True)
            read_fd, self._wake_fd = os.pipe()
            os.set_blocking(self._wake_fd, False)
            config = dict(self._config, ring_fd=self._memfd, wake_fd=read_fd)
            self.process = subprocess.Popen(
                [sys.executable, '-m', 'cp_ptp_planner.ros.stream_process', json.dumps(config)],
                pass_fds=(self._memfd, read_fd), stdin=subprocess.DEVNULL, env=os.environ)
        except OSError as err:
            self.stop()
            raise StreamProcessError(f'cannot start the streaming process: {err}') from err
        finally:
            if read_fd is not None:
                os.close(read_fd)
        deadline = time.monotonic() + self._ready_timeout
        while not self.ring.ready:
            code = self.process.poll()
            if code is not None:
                self.stop()
                raise StreamProcessError(
                    f'the streaming process exited with status {code} before its publisher '
                    'was up (its error is in the output above)')
            if time.monotonic() > deadline:
                self.stop()
                raise StreamProcessError(
                    f'the streaming process was not up after {self._ready_timeout:g} s')
            time.sleep(0.01)
        return self

    @property
    def scheduling(self):
        """What the process got, in words: ``'SCHED_FIFO 50'`` or ``'normal scheduling'``."""
        value = self.ring.scheduling if self.ring is not None else 0
        return f'SCHED_FIFO {value}' if value > 0 else 'normal scheduling'

    def scheduling_refusal(self):
        """Return the line to log when the priority asked for was refused, else ``None``."""
        value = self.ring.scheduling if self.ring is not None else 0
        if value >= 0:
            return None
        return realtime_refusal(self._config['priority'],
                                OSError(-value, os.strerror(-value)))

    @property
    def pid(self):
        """Process id of the streaming process, or ``None``."""
        return self.process.pid if self.process is not None else None

    def is_alive(self):
        """Tell whether the process runs."""
        return self.process is not None and self.process.poll() is None

    def wake(self):
        """Tell the process that setpoints are coming (it may be blocked on the pipe)."""
        self.ring.awake = True
        self._poke()

    def warm(self, seconds):
        """Keep the process on its grid for ``seconds`` although nothing is produced yet.

        Called when a request arrives at rest: the process, blocked on its pipe, is woken
        while the request is planned, so it is stepping its grid when the motion's first
        setpoint (a few periods after the hand-over) is due, not still being scheduled.
        """
        self.ring.warm_until_ns = time.time_ns() + int(seconds * 1e9)
        self._poke()

    def _poke(self):
        if self._wake_fd is None:
            return      # stopped: the pipe is closed
        try:
            os.write(self._wake_fd, b'w')
        except OSError:
            pass    # a byte is pending already (BlockingIOError), or the process is gone

    def sleep(self):
        """Tell the process that nothing more is produced (after the last slot)."""
        self.ring.awake = False

    def get_subscription_count(self):
        """Subscriptions the process's ``joint_trajectory`` publisher is matched with."""
        return self.ring.matched if self.ring is not None else 0

    def wait_matched(self, count, timeout, settle=0.0):
        """Wait until the process's publisher is matched with ``count`` subscriptions.

        The server's graph sees a new subscriber of ``joint_trajectory`` before or after
        this process does (two DDS participants), and the subscriber's side matches the
        publisher later again: a motion waits until the publisher matched ``count`` and that
        number has not changed for ``settle`` seconds, so that its first setpoints are not
        lost to a subscriber still being matched. ``True`` when matched and settled.
        """
        deadline = time.monotonic() + timeout
        while True:
            ring = self.ring
            if ring.warm_until_ns < time.time_ns() + 100_000_000:
                self.warm(WARM_TIME)    # stepping, the process polls its matched count
            if ring.matched >= count:
                settled_ns = ring.matched_since_ns + int(settle * 1e9)
                if time.monotonic_ns() >= settled_ns:
                    return True
            if time.monotonic() > deadline or not self.is_alive():
                return False
            time.sleep(0.005)

    def wait_handled(self, k, timeout):
        """Wait until the process handled grid point ``k`` (published or missed it).

        Only produced grid points are waited for. Returns ``True`` when it did.
        """
        deadline = time.monotonic() + timeout
        while True:
            produced, handled = self.ring.produced, self.ring.handled
            if produced is None or (handled is not None and handled >= min(k, produced)):
                return True
            if time.monotonic() > deadline or not self.is_alive():
                return False
            time.sleep(self.grid.period)

    def stop(self, timeout=5.0):
        """End the process: it publishes what is produced, sees the pipe close and exits."""
        if self.ring is not None:
            self.ring.awake = False
        if self._wake_fd is not None:
            os.close(self._wake_fd)
            self._wake_fd = None
        if self.process is not None:
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout)
        if self._memfd is not None:
            os.close(self._memfd)
            self._memfd = None


def writer_lock_threads(pid='self'):
    """``(thread id, name)`` of the middleware threads that take the publisher's own lock.

    Fast DDS (``rmw_fastrtps_cpp``) serialises a ``publish()`` with the writer's mutex, and
    so do its event thread (``dds.ev.<n>``: heartbeats, the suppression of NACKs after each
    sample, once per reader) and its shared-memory receive threads (``dds.shm.<port>``: the
    readers' ACKNACKs), which run at normal scheduling. On a loaded machine such a thread,
    preempted while it holds the mutex, kept the SCHED_FIFO loop waiting in ``publish()``
    for milliseconds (a priority inversion; ``perf`` traces at 1 kHz: 0.3-6 ms, a few times
    a second). The streaming process runs these threads at SCHED_FIFO one below its loop.
    The UDP receive threads (discovery), the shared-memory watchdog and any other thread
    stay at normal scheduling. Matched by name: a middleware whose threads are named
    otherwise gets nothing changed. Each call lists the threads and reads every name again,
    so a thread that named itself since the last call is found; :class:`WriterLockPriority`
    calls it again and again to set the threads the middleware starts later.

    :param pid: the process (``'self'``: this one).
    """
    out = []
    for tid in os.listdir(f'/proc/{pid}/task'):
        name = _thread_name(pid, tid)
        if name is not None and _takes_writer_lock(name):
            out.append((int(tid), name))
    return out


def _thread_name(pid, tid):
    """Return the ``comm`` of thread ``tid`` of process ``pid``; ``None`` when it is gone."""
    try:
        with open(f'/proc/{pid}/task/{tid}/comm') as f:
            return f.read().strip()
    except OSError:
        return None


def _takes_writer_lock(name):
    """Tell whether a thread of this name takes the publisher's lock (writer_lock_threads)."""
    return name.startswith('dds.ev.') or (name.startswith('dds.shm.')
                                          and name != 'dds.shm.wdog')


class WriterLockPriority:
    """Keep every thread of :func:`writer_lock_threads` at SCHED_FIFO ``priority``.

    The middleware may start such threads after the publisher is up (Fast DDS runs a
    shared-memory receive thread per port it listens on; the version of the Jazzy wheels
    opens them with the participant, even for readers that join later, but another
    version or transport setup may open more), and a thread left at normal scheduling
    brings the priority inversion back. :meth:`refresh` runs :func:`writer_lock_threads`
    again (the process's threads and their names) and sets those lock takers it has not
    set yet. A new thread names itself right after it starts, so it may still carry the
    process's name at one refresh: it is found at a later one. A thread whose priority
    was refused is not asked again (the process's limits that refused it stay the same);
    the ids of threads that ended are forgotten, since the kernel may give one to a new
    thread. The streaming process calls it at start and from :class:`Housekeeping`, off
    the publishing deadline.

    :param priority: the SCHED_FIFO priority (the streaming loop's, minus one).
    :param pid: the process (``'self'``: this one).
    :param set_priority: ``set_priority(priority, tid)``: ``None`` when granted, else the
        ``OSError`` (default :func:`~cp_ptp_planner.ros.setpoint_stream.set_realtime`).
    """

    def __init__(self, priority, pid='self', set_priority=set_realtime):
        self.priority = int(priority)
        self._pid = pid
        self._set_priority = set_priority
        #: ``{thread id: name}`` of the lock takers set to :attr:`priority`.
        self.threads = {}
        #: ``{thread id: OSError}`` of the lock takers whose priority was refused.
        self.refused = {}

    def refresh(self):
        """Set the lock takers found that were neither set nor refused; return how many."""
        try:
            found = dict(writer_lock_threads(self._pid))
        except OSError:
            return 0        # the process is gone
        for known in (self.threads, self.refused):
            for tid in set(known).difference(found):    # ended: its id may come again
                del known[tid]
        count = 0
        for tid, name in found.items():
            if tid in self.threads or tid in self.refused:
                continue
            error = self._set_priority(self.priority, tid)
            if error is None:
                self.threads[tid] = name
                count += 1
            else:
                self.refused[tid] = error
        return count


def _die_with_parent(parent):
    """SIGKILL when the server dies; ``False`` when it is gone already."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    return os.getppid() == parent


def _idle_wait(fd, parent):
    """Block on the wake pipe; ``False`` when the server is gone (end of file, new parent)."""
    readable, _, _ = select.select([fd], [], [], IDLE_CHECK)
    if readable and not os.read(fd, 4096):
        return False
    return os.getppid() == parent


def main(argv=None):
    """Run the streaming process (configuration as JSON in the first argument)."""
    argv = sys.argv if argv is None else argv
    config = json.loads(argv[1])
    parent = config['parent']
    if not _die_with_parent(parent):
        return 1
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # the server ends it (Ctrl-C goes there)

    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from trajectory_msgs.msg import JointTrajectory

    names = config['joint_names']
    size = ring_bytes(len(names), config['slots'])
    ring = SetpointRing(mmap.mmap(config['ring_fd'], size), len(names), config['slots'])
    grid = SetpointGrid(config['t0_ns'], config['period_ns'])
    priority = config.get('priority', STREAM_PRIORITY)
    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(config['node_name'], namespace=config['namespace'],
                             context=context, start_parameter_services=False,
                             enable_rosout=False, use_global_arguments=False)
    # Never spun: the matched count is polled (refresh_matched), so no executor thread
    # takes the GIL from the loop.
    publisher = node.create_publisher(JointTrajectory, config['topic'], config['depth'])

    def refresh_matched():
        ring.matched = count = publisher.get_subscription_count()
        return count

    trace = PublishTrace.from_environment()
    publish, out = setpoint_publisher(publisher, names, grid, trace, node.get_logger().warning)
    refresh_matched()
    refused = _prepare_thread(priority)
    lock_takers = None
    if refused is None and priority > 1:
        # Below the loop, above everything at normal scheduling: see writer_lock_threads.
        lock_takers = WriterLockPriority(priority - 1)
        lock_takers.refresh()
    ring.scheduling = -(refused.errno or 1) if refused is not None else priority
    latency = CpuLatencyRequest(config.get('cpu_latency', NO_CPU_LATENCY),
                                config.get('cpu_latency_device') or None)
    housekeeping = Housekeeping(grid.period, refresh_matched,
                                refresh_threads=lock_takers.refresh if lock_takers else None)

    def hold_latency():
        # The server found the request may be made; refused now (the device's rights
        # changed since), it is said once and not tried again.
        first = latency.error is None
        error = latency.hold()
        if error is not None and first:
            node.get_logger().warning(cpu_latency_refusal(latency.microseconds, error,
                                                          latency.path))

    def idle_wait():
        latency.release()
        housekeeping.idle()
        return _idle_wait(config['wake_fd'], parent)

    consumer = SlotConsumer(ring, grid, publish, idle_wait=idle_wait,
                            after_step=housekeeping.step, out=out,
                            on_wake=trace.wake if trace is not None else None,
                            on_active=hold_latency if latency.wanted else None)
    housekeeping.start()
    ring.ready = True
    try:
        consumer.run(stopping=lambda: os.getppid() != parent)
    finally:
        latency.release()
        if trace is not None:
            trace.save()
        gc.enable()
        context.try_shutdown()
        node.destroy_node()
    return 0


def setpoint_publisher(publisher, joint_names, grid, trace=None, warn=print, serialize=None):
    """Return ``(publish, out)`` for the :class:`SlotConsumer` of the streaming process.

    The setpoints go out as CDR bytes written in place (:class:`SetpointCdrWriter`): the
    consumer reads each slot into ``out`` (the writer's arrays inside the bytes) and
    ``publish(k, q, qd, qdd)`` writes the stamp of grid point ``k`` and hands the bytes to
    ``publisher.publish``, so rclpy neither converts a message to C nor serializes it at
    each setpoint. When the writer refuses this middleware's layout, ``warn`` gets one
    line and ``publish`` refills one ``JointTrajectory`` instead (``out`` ``None``). The
    subscribers get the same messages either way.

    :param publisher: the ``joint_trajectory`` publisher.
    :param joint_names: the joints of the setpoints.
    :param grid: the :class:`~cp_ptp_planner.ros.setpoint_stream.SetpointGrid` of the stamps.
    :param trace: a :class:`PublishTrace` or ``None``.
    :param warn: ``warn(line)``.
    :param serialize: the serializer whose bytes the writer must reproduce (``None``:
        ``rclpy.serialization.serialize_message``, what the publisher's middleware makes).
    """
    try:
        writer = SetpointCdrWriter(joint_names, serialize=serialize)
    except ValueError as err:
        warn(f'{err}: the setpoints are published as messages (slower: each one is converted '
             'and serialized at its deadline)')
        writer = None
    if writer is not None:
        data = writer.data

        def publish(k, q, qd, qdd):
            # q, qd, qdd are the rows of out = writer.values: the slot is in the bytes
            t_in = time.time_ns()
            ns = grid.stamp_ns(k)
            publisher.publish(data(ns))
            if trace is not None:
                trace.record(ns, t_in, time.time_ns())
        return publish, writer.values

    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory(joint_names=list(joint_names), points=[JointTrajectoryPoint()])
    point, stamp = msg.points[0], msg.header.stamp

    def publish_message(k, q, qd, qdd):
        t_in = time.time_ns()
        point.positions, point.velocities, point.accelerations = (
            q.tolist(), qd.tolist(), qdd.tolist())
        ns = grid.stamp_ns(k)
        stamp.sec, stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        publisher.publish(msg)
        if trace is not None:
            trace.record(ns, t_in, time.time_ns())
    return publish_message, None


class PublishTrace:
    """Diagnosis: when the streaming process published each setpoint (``bench/stream.py``).

    Set :data:`TRACE_ENV` to a path prefix and the process records, per published setpoint,
    its grid stamp, the time its publishing began (after the wake-up and the slot read), the
    time ``publish()`` returned, the time the step that published it woke up and the stamp
    of the grid point that step slept to (node clock, ns; :meth:`wake`, from
    :class:`~cp_ptp_planner.ros.setpoint_ring.SlotConsumer`), into rows allocated at start
    (nothing is allocated per setpoint; recording stops when they are full), and writes
    them to ``<prefix>_<pid>.npy`` (an ``(N, 5)`` int64 array) when it ends. It separates
    the process's own timing from the delivery to a subscriber, and tells a grid point
    slept through (the step that published the next one slept to it and woke too late)
    from one whose slot was not written when a step read it (a step that published nothing).

    :param path: the file to write.
    :param rows: how many setpoints it can hold.
    """

    def __init__(self, path, rows=TRACE_ROWS):
        self.path = path
        self.rows = np.zeros((int(rows), 5), dtype=np.int64)
        self.count = 0
        self._woke_ns = self._slept_to_ns = 0

    @classmethod
    def from_environment(cls):
        """Make a trace when :data:`TRACE_ENV` is set; ``None`` otherwise."""
        prefix = os.environ.get(TRACE_ENV)
        return cls(f'{prefix}_{os.getpid()}.npy') if prefix else None

    def wake(self, slept_to_ns, woke_ns):
        """Note a step's wake-up: the stamp it slept to and when it woke, ns."""
        self._slept_to_ns, self._woke_ns = slept_to_ns, woke_ns

    def record(self, stamp_ns, begin_ns, end_ns):
        """One published setpoint (of the step :meth:`wake` told of last)."""
        if self.count < len(self.rows):
            row = self.rows[self.count]
            row[0], row[1], row[2] = stamp_ns, begin_ns, end_ns
            row[3], row[4] = self._woke_ns, self._slept_to_ns
            self.count += 1

    def save(self):
        """Write the rows recorded."""
        np.save(self.path, self.rows[:self.count])


class Housekeeping:
    """What the streaming process does besides publishing, in the slack after a setpoint.

    Python's cyclic garbage collector runs when allocations pass a threshold, in whatever
    code allocates: a full collection in the loop delays a setpoint by milliseconds. Here
    it is off while the loop runs (:meth:`start`: the objects of the start-up frozen, out
    of every later collection); the young generations are collected every
    :data:`COLLECT_PERIOD` right after a setpoint went out, everything while idle. The
    publisher's matched count is polled every :data:`MATCH_POLL` (the server reads it
    from the ring before a motion starts; a warm process polls it while a request is
    planned), and at every idle wake-up. The middleware threads that take the publisher's
    lock are looked up again and those not set yet are set to their priority
    (``refresh_threads``, a :meth:`WriterLockPriority.refresh`) when the matched count
    changed (a reader came or went), every :data:`THREAD_POLL` (between two collections)
    and at every idle wake-up: a thread that started since, or was not named yet at the
    last look, is set then. A step that collects leaves it to the next one.

    :param period: the sampling period, s.
    :param refresh_matched: ``refresh_matched()``: write the matched count into the ring
        and return it.
    :param collect: ``collect(generation)`` (default :func:`gc.collect`).
    :param refresh_threads: ``refresh_threads()``, or ``None`` (no priorities to keep).
    """

    def __init__(self, period, refresh_matched, collect=gc.collect, refresh_threads=None):
        self._refresh = refresh_matched
        self._collect = collect
        self._threads = refresh_threads
        self._poll_every = max(1, int(round(MATCH_POLL / period)))
        self._collect_every = max(1, int(round(COLLECT_PERIOD / period)))
        self._threads_every = max(2, int(round(THREAD_POLL / period)))
        self._steps = 0
        self._matched = None
        self._threads_due = False

    def start(self):
        """Collect once, freeze what start-up made and switch the automatic collector off."""
        self._collect(2)
        gc.freeze()
        gc.disable()

    def step(self, k):
        """After grid point ``k`` was handled."""
        self._steps += 1
        if self._steps % self._poll_every == 0:
            matched = self._refresh()
            if matched != self._matched:
                self._threads_due = True
            self._matched = matched
        if (self._steps + self._collect_every // 2) % self._threads_every == 0:
            self._threads_due = True
        if self._steps % self._collect_every == 0:
            self._collect(1)
        elif self._threads_due and self._threads is not None:
            self._threads_due = False
            self._threads()

    def idle(self):
        """Before the process blocks on its pipe."""
        self._matched = self._refresh()
        if self._threads is not None:
            self._threads_due = False
            self._threads()
        self._collect(2)


class SetpointCdrWriter:
    """Write one-point setpoints straight into the CDR bytes of a ``JointTrajectory``.

    A setpoint stream's messages differ only in their stamp and their three arrays: the
    one-point message for these joints (as
    :func:`~cp_ptp_planner.ros.conversions.setpoint_to_msg` builds it: ``time_from_start``
    zero, no efforts) is serialized once, and per setpoint the stamp and the arrays are
    written into those bytes in place, so that no message is built, converted to C and
    serialized at each setpoint (``Publisher.publish`` takes the bytes as they are).

    The layout follows from the CDR rules (little endian, each primitive aligned to its
    size counted from the end of the 4-byte encapsulation header) and must account for
    every byte of the serialized template. The alignment padding, and the few bytes the
    serializer leaves after the last field, are no part of any value (the serializer leaves
    whatever was in its buffer there, so two serializations of one message may differ in
    them): here they are zero. At construction a setpoint written in place must
    deserialize to its message and equal ``serialize_message`` of it in every byte but
    the padding, else :class:`ValueError` says why and the caller builds messages instead.

    :attr:`values` is the writable ``(3, n)`` view of the positions, velocities and
    accelerations inside the bytes; :attr:`padding` marks the padding bytes.

    :param joint_names: the joint names, in the order of the arrays.
    :param frame_id: the header's frame.
    :param serialize: ``serialize(message) -> bytes``, the serialization to reproduce and
        check against (``None``: ``rclpy.serialization.serialize_message``, that of the
        middleware in use).
    :raises ValueError: the serialization is not laid out as this writer expects (another
        encoding, or a middleware that pads otherwise); the reason in words.
    """

    def __init__(self, joint_names, frame_id='', serialize=None):
        from rclpy.serialization import deserialize_message
        from trajectory_msgs.msg import JointTrajectory
        if serialize is None:
            from rclpy.serialization import serialize_message as serialize
        serialize_message = serialize
        self.joint_names = list(joint_names)
        n = len(self.joint_names)
        if n == 0:
            raise ValueError('a setpoint without joints has no arrays to write')
        self._buffer = bytearray(serialize_message(self._message(0, np.zeros((3, n)), frame_id)))
        if self._buffer[:2] != b'\x00\x01':
            raise ValueError('the serialized message is not little-endian CDR (encapsulation '
                             f'{bytes(self._buffer[:2]).hex()}, expected 0001)')
        size = len(self._buffer)
        padding = np.zeros(size, dtype=bool)

        def align(p, to):
            q = p + -(p - 4) % to
            padding[p:q] = True
            return q
        p = align(16 + len(frame_id.encode()) + 1, 4)   # stamp, frame length, bytes, NUL
        p += 4                                          # the joint count
        for name in self.joint_names:
            p = align(p, 4) + 4 + len(name.encode()) + 1
        p = align(p, 4) + 8                             # the point count, the positions'
        rows = []
        for row in range(3):                            # positions, velocities, accelerations
            if row:
                p += 4                                  # the array's count
            p = align(p, 8)
            rows.append(p)
            p += 8 * n
        p += 4 + 8                                      # the effort count (0), time_from_start
        if not 0 <= size - p < 8:
            raise ValueError(f'the serialized setpoint has {size} bytes; its CDR layout '
                             f'accounts for {p}')
        padding[p:] = True                              # what the serializer leaves after
        # The rows one stride apart (the count and 4 bytes of padding between them).
        if rows[1] - rows[0] != rows[2] - rows[1]:
            raise ValueError('the arrays of the serialized setpoint are not evenly spaced')
        self.values = np.ndarray((3, n), '<f8', self._buffer, rows[0], (rows[1] - rows[0], 8))
        self.padding = padding
        self._buffer[:] = np.where(padding, 0, np.frombuffer(self._buffer, np.uint8)).tobytes()
        self._stamp = struct.Struct('<iI')
        check = np.arange(3 * n, dtype=float).reshape(3, n) * 0.25 - 1.5
        ns = 1_234_567_890_123_456_789
        msg = self._message(ns, check, frame_id)
        got = self.write(ns, check[0], check[1], check[2])
        self.values[:] = 0.0
        self._stamp.pack_into(self._buffer, 4, 0, 0)
        read = deserialize_message(got, JointTrajectory)
        point = read.points[0] if len(read.points) == 1 else None
        if (read.header != msg.header or list(read.joint_names) != self.joint_names
                or point is None or point != msg.points[0]):
            raise ValueError('a setpoint written in place does not read back as its message '
                             '(the serialized layout is not the one expected)')
        expected = np.frombuffer(serialize_message(msg), np.uint8)
        differ = np.flatnonzero((np.frombuffer(got, np.uint8) != expected) & ~padding) \
            if len(expected) == size else [min(size, len(expected))]
        if len(differ):
            raise ValueError(
                f'the serialized setpoint is not laid out as expected ({len(expected)} bytes, '
                f'{size} written, the first difference at byte {differ[0]})')

    def _message(self, stamp_ns, values, frame_id):
        from builtin_interfaces.msg import Duration, Time
        from std_msgs.msg import Header
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        point = JointTrajectoryPoint(positions=values[0].tolist(), velocities=values[1].tolist(),
                                     accelerations=values[2].tolist(), time_from_start=Duration())
        return JointTrajectory(header=Header(stamp=Time(sec=sec, nanosec=nanosec),
                                             frame_id=frame_id),
                               joint_names=self.joint_names, points=[point])

    def data(self, stamp_ns):
        """Return the message's bytes with :attr:`values` as they are and this stamp.

        :param stamp_ns: ``header.stamp`` in ns (as ``SetpointGrid.stamp_ns`` gives it).
        """
        self._stamp.pack_into(self._buffer, 4, *divmod(stamp_ns, 1_000_000_000))
        return bytes(self._buffer)

    def write(self, stamp_ns, q, qd, qdd):
        """Return the bytes of the setpoint ``q``, ``qd``, ``qdd`` stamped ``stamp_ns``.

        The bytes of ``serialize_message(setpoint_to_msg(...))`` of that setpoint, but for
        the padding (zero here).
        """
        values = self.values
        values[0], values[1], values[2] = q, qd, qdd
        return self.data(stamp_ns)


if __name__ == '__main__':
    sys.exit(main())
