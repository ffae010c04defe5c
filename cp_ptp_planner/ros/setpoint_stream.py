"""The setpoint stream's clock: a fixed grid of setpoint times and a thread that keeps it.

No rclpy here: the trajectory server hands :class:`StreamThread` a ``step(k, last)``
callable (which ticks the motion executor at grid time ``k``, or at ``k`` to ``last`` at
once, and publishes the setpoints) and wakes it when a motion is submitted.

- :class:`SetpointGrid`: setpoint times ``t0 + k * period`` of the node clock. Consecutive
  stamps are exactly one period apart, whatever the thread's wake-up jitter.
- :class:`MissedPeriods`: grid points a moving stream skipped (a late wake-up), per request.
- :class:`StreamThread`: a plain thread that sleeps to the absolute deadline of each grid
  point and calls ``step(k, last)``. A wake-up later than 3/4 of a period goes on with the
  grid point that is due (the ones in between are missed, never published late); while
  nothing moves it waits on an event and costs nothing. It asks for a 1 ns timer slack
  (the kernel's default of 50 us is a twentieth of a 1 kHz period) and, where the process
  may, a real-time scheduling priority, like ros2_control's control loop.
- :class:`CpuLatencyRequest`: a PM QoS CPU latency request (``/dev/cpu_dma_latency``) the
  stream holds while it moves (``stream_cpu_latency``), so idle CPUs do not halt and wake
  its loop late.
"""

import ctypes
import errno
import math
import os
import struct
import threading
import time

#: ``prctl`` option: timer slack of the calling thread, in ns.
_PR_SET_TIMERSLACK = 29
#: Real-time priority of the stream thread (SCHED_FIFO) where the process may set it.
STREAM_PRIORITY = 50
#: A wake-up later than this fraction of a period goes on with the grid point then due.
LATE_FRACTION = 0.75
#: Streaming process: a motion from rest starts at the first grid point at least this long
#: (s) after the node clock: the time the hand-over has to write its first slot before the
#: streaming process's wake-up for it (see :func:`start_lead_ns`, :func:`read_after`).
START_MARGIN = 0.00175
#: The kernel's PM QoS CPU latency device (a request lives while the file is open).
CPU_LATENCY_DEVICE = '/dev/cpu_dma_latency'
#: Environment variable: another path for :data:`CPU_LATENCY_DEVICE` (tests; unset: it).
CPU_LATENCY_DEVICE_ENV = 'CP_PTP_CPU_LATENCY_DEVICE'
#: ``stream_cpu_latency`` value for "no request".
NO_CPU_LATENCY = -1
#: Streaming process: the producer thread steps the grid points of about this long (s)
#: per wake-up (see :func:`producer_batch`).
PRODUCER_BATCH_SPAN = 0.004


class SetpointGrid:
    """Setpoint times on the grid ``t0 + k * period`` of the node clock.

    Executor time (seconds) is counted from ``t0``: grid point ``k`` is at ``k * period``.

    :param t0_ns: the grid's anchor on the node clock, ns.
    :param period_ns: the sampling period, ns.
    """

    def __init__(self, t0_ns, period_ns):
        self.t0_ns = int(t0_ns)
        self.period_ns = int(period_ns)
        self.period = self.period_ns * 1e-9

    def time(self, k):
        """Return the executor time of grid point ``k``, in seconds."""
        return k * self.period

    def stamp_ns(self, k):
        """Node-clock time (ns) of grid point ``k``: the setpoint's ``header.stamp``."""
        return self.t0_ns + int(k) * self.period_ns

    def seconds(self, now_ns):
        """Executor time (s) of a node-clock time in ns."""
        return (now_ns - self.t0_ns) * 1e-9

    def index_after(self, t):
        """Return the first grid point at or after executor time ``t``."""
        return int(math.ceil(t / self.period - 1e-9))

    def index_of(self, t):
        """Return the grid point nearest executor time ``t`` (``t`` on the grid)."""
        return int(round(t / self.period))

    def next_index(self, now_ns):
        """Return the first grid point at or after the node-clock time ``now_ns``."""
        return -((self.t0_ns - now_ns) // self.period_ns)

    def read_from_ns(self, k):
        """Return the earliest node-clock time (ns) a consumer on this grid reads slot ``k``.

        A wake-up for ``k - 1`` up to 3/4 period late handles the grid point then due,
        ``k``, from a quarter period before its deadline on (:meth:`due_index`); a slot
        complete before this time is seen by the consumer.
        """
        return self.stamp_ns(k) - int((1.0 - LATE_FRACTION) * self.period_ns)

    def due_index(self, now_ns):
        """Return the grid point whose wake-up is due at ``now_ns`` (up to 3/4 period late)."""
        return int((now_ns - self.t0_ns + (1.0 - LATE_FRACTION) * self.period_ns)
                   // self.period_ns)


class MissedPeriods:
    """Counts the grid points a moving stream skipped, in total and per request."""

    def __init__(self):
        self.total = 0
        self._streak = None
        self._per_request = {}

    def expect(self, k):
        """Expect the next setpoint at grid point ``k`` (a start, a resume)."""
        self._streak = int(k) - 1

    def pause(self):
        """Nothing is published for a while (at rest): gaps do not count."""
        self._streak = None

    def published(self, k, request_id):
        """Record the setpoint of grid point ``k``; returns the periods skipped before it."""
        skipped = 0
        if self._streak is not None and k > self._streak + 1:
            skipped = int(k - self._streak - 1)
            self.total += skipped
            self._per_request[request_id] = self._per_request.get(request_id, 0) + skipped
        self._streak = int(k)
        return skipped

    def add(self, request_id, count):
        """Count ``count`` periods missed downstream (by the streaming process)."""
        self.total += int(count)
        self._per_request[request_id] = self._per_request.get(request_id, 0) + int(count)

    def pop(self, request_id):
        """Return the periods request ``request_id`` missed (forgotten afterwards)."""
        return self._per_request.pop(request_id, 0)

    def snapshot(self):
        """Return the counts and the streak, for :meth:`restore` (an attempt undone)."""
        return self.total, self._streak, dict(self._per_request)

    def restore(self, snapshot):
        """Return to the state of a :meth:`snapshot`."""
        self.total, self._streak, per_request = snapshot
        self._per_request = dict(per_request)


def sleep_until(deadline_ns, clock_ns=time.time_ns, sleep=time.sleep, interrupted=None,
                max_sleep_ns=None):
    """Sleep to an absolute deadline of ``clock_ns``: the one deadline loop of the package.

    The stream thread, the streaming process's loop and ``node_main.ThreadTimer`` sleep
    with it. A sleep that ends early (a signal, a coarse timer) sleeps again for what is
    left, so the caller wakes at the deadline or after it, never before; how late is the
    caller's to handle (the grid point due, a tick skipped).

    :param deadline_ns: the deadline, ns of ``clock_ns``.
    :param clock_ns: the clock, ns.
    :param sleep: ``sleep(seconds)``.
    :param interrupted: ``None``, or a callable checked before each sleep: ``True`` ends
        the wait early.
    :param max_sleep_ns: the longest single sleep (how soon ``interrupted`` is seen),
        ``None``: as long as the deadline is away.
    :returns: ``True`` at the deadline, ``False`` when interrupted.
    """
    while True:
        if interrupted is not None and interrupted():
            return False
        remaining = deadline_ns - clock_ns()
        if remaining <= 0:
            return True
        if max_sleep_ns is not None and remaining > max_sleep_ns:
            remaining = max_sleep_ns
        sleep(remaining * 1e-9)


def start_lead_ns(lead_ns, margin=START_MARGIN):
    """How far ahead of the node clock (ns) a motion from rest starts (streaming process).

    The producer runs ``lead_ns`` (the horizon) ahead of the node clock; a motion handed over
    at rest need not wait for it: it starts at the first grid time ``margin`` seconds or more
    after the node clock, never later than the horizon, while the producer fills the slots
    behind it. The margin covers the hand-over after the start is chosen (the executor's
    submit, the motion's first slot written into the ring) up to the streaming process's
    wake-up at that grid time's deadline. The server checks after the write that the process
    reads the slot only after it was complete (:func:`read_after`: its wake-up for the
    grid point before is done and the deadline is ahead, or no wake-up can read the slot
    yet) and otherwise asks the process for its verdict and, when the slot was not
    published, starts the motion later (``TrajectoryServer._submit``), so a short lead
    costs a retry on a loaded machine, never a lost setpoint.

    Before, the lead ended at the slot's earliest read (a quarter period before the
    deadline, :meth:`SetpointGrid.read_from_ns`): a quarter period longer, 1 ms at 250 Hz.

    :param lead_ns: the horizon, ns (whole periods).
    :param margin: the least time (s) between the choice of the start and its deadline.
    :returns: ``min(lead_ns, margin)``, ns.
    """
    return min(int(lead_ns), int(round(margin * 1e9)))


def read_after(grid, k, handled, now_ns):
    """Tell whether the streaming process reads slot ``k`` only after ``now_ns``.

    A slot complete at ``now_ns`` (node clock, read after the write) is then seen by the
    process. Either no wake-up can read it yet (``now_ns`` before
    :meth:`SetpointGrid.read_from_ns`: a wake-up for ``k - 1`` late by 3/4 period reads it a
    quarter period before its deadline), or the process has handled ``k - 1`` already
    (``handled``, read before ``now_ns``) and the deadline of ``k`` is ahead: its next read
    is its wake-up for ``k``, which sleeps to that deadline (a process stepping its grid,
    as it is while a request is handed over: ``StreamProcess.warm``).

    :param grid: the :class:`SetpointGrid`.
    :param k: the grid point.
    :param handled: the newest grid point the process handled (``SetpointRing.handled``,
        read before ``now_ns``), or ``None``.
    :param now_ns: node-clock time, ns.
    """
    if now_ns < grid.read_from_ns(k):
        return True
    return handled is not None and handled == k - 1 and now_ns < grid.stamp_ns(k)


def producer_timing(lead_ns, period_ns):
    """When the producer thread steps a grid point: ``(ahead_ns, catch_up_ns)``.

    The producer sleeps until the node clock plus ``ahead_ns`` reaches a grid point, then
    steps it (:class:`StreamThread`'s ``clock_ns`` and ``catch_up_ns``). It runs one horizon
    (``lead_ns``, whole periods) ahead of the streaming process, which sleeps to the grid
    points themselves, but half a period later in its period: woken at the same instants,
    the two threads, both at real-time priority, would take both cores of a small machine
    at every grid time and the subscribers' receive threads would wait for one of them
    (measured at 1 kHz on two cores: the median delivery of a setpoint 0.10-0.13 ms, with
    the offset 0.03-0.04 ms). So ``ahead_ns`` is the horizon less half a period, and a grid point
    is still written at least 1.5 periods before its deadline. With a horizon of one period
    there is no room for the offset: ``ahead_ns`` is the horizon.

    ``catch_up_ns``: after a late wake-up the producer skips the grid points due within one
    period of the node clock (what :meth:`TrajectoryServer._produce_before` leaves it) and
    steps the others late, one after the other; 0 (no catching up) when the horizon is a
    single period.

    :param lead_ns: the horizon, ns (whole periods; 0 without a streaming process).
    :param period_ns: the sampling period, ns.
    """
    lead_ns, period_ns = int(lead_ns), int(period_ns)
    ahead_ns = lead_ns - period_ns // 2 if lead_ns >= 2 * period_ns else lead_ns
    return ahead_ns, max(ahead_ns - period_ns, 0)


def producer_batch(lead_ns, period_ns, span=PRODUCER_BATCH_SPAN):
    """How many grid points the producer thread steps per wake-up.

    Every wake-up of a thread costs more than the step itself: after sleeping, its code and
    data are out of the caches (measured in the server at 1 kHz on a 2-core machine: about
    0.2 ms of CPU for the first grid point of a wake-up, 0.03-0.06 ms for each one right
    after it), and it takes a core from the subscribers' receive threads each time. So the
    producer wakes once per ``span`` of grid points and steps them one after the other; it
    sleeps until the last of them is one horizon (less half a period) ahead, so the first
    one is written ``batch - 1`` periods later than with one grid point per wake-up, still
    well before its deadline: at most a quarter of the horizon is given up. What a command
    changes is unaffected: stop, hold, override and replace act from the first grid point
    not produced yet and produce the ones before it first (``_produce_before``).

    :param lead_ns: the horizon, ns (whole periods).
    :param period_ns: the sampling period, ns.
    :param span: s, the time the grid points of one wake-up span.
    :returns: ``max(1, min(span // period, horizon periods // 4))``: 4 at 1 kHz with the
        default 20 ms horizon, 2 at 500 Hz, 1 at 250 Hz.
    """
    by_span = int(round(span * 1e9)) // int(period_ns)
    return max(1, min(by_span, int(lead_ns) // int(period_ns) // 4))


def _reason(error):
    """Return the words of an ``OSError`` (its ``strerror``), or the text of anything else."""
    return error.strerror if isinstance(error, OSError) and error.strerror else str(error)


def realtime_refusal(priority, error):
    """One line for a person at a terminal: SCHED_FIFO ``priority`` was refused with ``error``.

    :param priority: the priority asked for (``stream_priority``).
    :param error: the ``OSError`` (or its text).
    """
    reason = _reason(error)
    return (f'stream_priority {priority}: SCHED_FIFO refused ({reason}); the setpoint stream '
            "runs at normal priority and its timing follows the machine's load. Grant the "
            f'right (CAP_SYS_NICE, or an rtprio limit of at least {priority}: ulimit -r, '
            '/etc/security/limits.conf) or set stream_priority 0 to skip the attempt')


def request_priority_refusal(priority, error):
    """One line for a person at a terminal: the request thread's SCHED_FIFO was refused.

    :param priority: the priority asked for (``request_priority``, below the stream's).
    :param error: the ``OSError`` (or its text).
    """
    reason = _reason(error)
    return (f'request_priority {priority}: SCHED_FIFO refused ({reason}); requests are '
            "planned at normal priority and their latency follows the machine's load. Grant "
            f'the right (CAP_SYS_NICE, or an rtprio limit of at least {priority}: ulimit -r) '
            'or set request_priority 0 to skip the attempt')


def cpu_latency_device():
    """Return the PM QoS device path: :data:`CPU_LATENCY_DEVICE_ENV`, else the kernel's."""
    return os.environ.get(CPU_LATENCY_DEVICE_ENV) or CPU_LATENCY_DEVICE


def cpu_latency_refusal(microseconds, error, path=CPU_LATENCY_DEVICE):
    """One line for a person at a terminal: the CPU latency request was refused.

    :param microseconds: the value asked for (``stream_cpu_latency``).
    :param error: the ``OSError`` (or its text).
    :param path: the device that was opened.
    """
    reason = _reason(error)
    return (f'stream_cpu_latency {microseconds}: cannot open {path} ({reason}); the stream '
            'runs without a CPU latency request, so idle CPUs may sleep deeply during '
            'motions and wake its loop late (on a virtual machine by a millisecond or more). '
            f'Give the server write access to {path} (run it as root, or a udev rule such '
            'as KERNEL=="cpu_dma_latency", GROUP="realtime", MODE="0660" for its group) '
            f'or set stream_cpu_latency {NO_CPU_LATENCY} to skip the attempt')


class CpuLatencyRequest:
    """A PM QoS CPU latency request, held while the setpoint stream moves.

    The kernel keeps idle CPUs out of idle states whose wake-up takes longer than the
    smallest latency requested through ``/dev/cpu_dma_latency`` by a process that holds the
    file open (a 32-bit number of microseconds written to it); 0 keeps them polling. A
    CPU in a deep idle state, or a virtual CPU the hypervisor descheduled when it halted,
    wakes a timer late: on the virtual machine of the benchmarks by 0.75-4.6 ms, the late
    wake-ups behind most skipped grid points at 1 kHz. The request is what ``cyclictest``
    holds while it measures. It costs power (and, on a virtual machine, the host's CPU
    time), so the stream holds it only while it moves: :meth:`hold` when it starts stepping,
    :meth:`release` when it idles.

    :param microseconds: the latency to request; :data:`NO_CPU_LATENCY`: none (every
        method does nothing).
    :param path: the device (default :func:`cpu_latency_device`).
    """

    def __init__(self, microseconds, path=None):
        self.microseconds = int(microseconds)
        self.path = cpu_latency_device() if path is None else path
        self._fd = None
        #: The ``OSError`` of the last refusal (:meth:`probe` or :meth:`hold`), else ``None``.
        self.error = None

    @property
    def wanted(self):
        """Tell whether a request is asked for at all."""
        return self.microseconds >= 0

    @property
    def granted(self):
        """Tell whether a request is asked for and was not refused (:meth:`probe`)."""
        return self.wanted and self.error is None

    @property
    def held(self):
        """Tell whether the request is in force (the device is open)."""
        return self._fd is not None

    def probe(self):
        """Open the device and close it again: ``None`` when that may be done, else the error.

        Opening adds a request of the default value (no constraint) until the file is
        closed, so a probe changes nothing. A refusal is kept in :attr:`error`, and
        :meth:`hold` then does not try again (the process's rights stay the same).
        """
        if not self.wanted:
            return None
        try:
            os.close(os.open(self.path, os.O_WRONLY))
        except OSError as err:
            self.error = err
        return self.error

    def hold(self):
        """Put the request in force (idempotent); ``None`` when it is, else the error."""
        if not self.wanted or self._fd is not None:
            return None
        if self.error is not None:
            return self.error
        try:
            fd = os.open(self.path, os.O_WRONLY)
        except OSError as err:
            self.error = err
            return err
        try:
            if os.write(fd, struct.pack('=i', self.microseconds)) != 4:
                raise OSError(errno.EIO, 'the device took less than the 4 bytes written')
        except OSError as err:
            os.close(fd)
            self.error = err
            return err
        self._fd = fd
        return None

    def release(self):
        """End the request (idempotent): the device is closed, then :attr:`held` is false."""
        if self._fd is not None:
            try:
                os.close(self._fd)
            finally:
                self._fd = None


def set_realtime(priority, thread_id=0):
    """Ask for ``SCHED_FIFO`` at ``priority`` for one thread (0: the calling one).

    :returns: ``None`` when granted (or ``priority`` is 0: nothing asked), else the
        ``OSError`` of the refusal.
    """
    if not priority:
        return None
    if not hasattr(os, 'sched_setscheduler'):
        return OSError(0, 'this platform has no sched_setscheduler')
    try:
        os.sched_setscheduler(thread_id, os.SCHED_FIFO, os.sched_param(int(priority)))
    except OSError as err:
        return err
    return None


def _prepare_thread(priority):
    """Timer slack of 1 ns and (if allowed) SCHED_FIFO ``priority`` for the calling thread.

    :returns: ``None`` when the priority was granted or none asked (0), else the
        ``OSError`` of the refusal.
    """
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    return set_realtime(priority, threading.get_native_id())


class StreamThread:
    """Call ``step(k, last)`` at the deadline of each grid point while the stream is awake.

    ``step`` runs in this thread and puts the stream to sleep itself (:meth:`sleep`, under
    the caller's lock) when nothing moves any more. :meth:`wake` (under the same lock)
    starts it again at the next grid point.

    ``last`` is the last grid point of the wake-up (``k`` itself without a ``batch``).
    ``step`` may step several grid points at once, from ``k`` up to ``last``, and returns
    the newest one it stepped: ``k`` when it handled ``k`` alone (``None``, a step written
    for one grid point that returns nothing, counts as ``k``). The thread goes on with the
    grid point after it (a value outside ``k`` to ``last`` is clamped into it).

    :param grid: the :class:`SetpointGrid`.
    :param step: ``step(k, last)``: tick and publish grid point ``k`` (and, if it can, the
        ones after it up to ``last``); returns the newest grid point stepped.
    :param clock_ns: the node clock, ns (default: the system clock, as rclpy's ROS time).
    :param name: the thread's name.
    :param on_error: called (inside ``except``) when ``step`` raised; the stream goes on
        with the next grid point.
    :param priority: SCHED_FIFO priority to ask for (0: none; ``stream_priority``).
    :param catch_up_ns: 0: a wake-up later than 3/4 period goes on with the grid point due;
        otherwise grid points are stepped late, one after the other, and only those more
        than this late are skipped (a producer ahead of a streaming process).
    :param batch: grid points per wake-up (a producer with ``catch_up_ns``: see
        :func:`producer_batch`): the thread sleeps until the last of them is due and steps
        them, until ``step`` puts the stream to sleep.
    :param cpu_latency: ``None``, or a :class:`CpuLatencyRequest` held from the first grid
        point of each wake-up until the stream sleeps again (the thread that publishes
        itself; a streaming process holds its own).
    :raises ValueError: ``batch`` below 1, or above 1 without a ``catch_up_ns`` longer than
        ``batch - 1`` periods (a thread that publishes itself steps each grid point at its
        own deadline).
    """

    def __init__(self, grid, step, clock_ns=time.time_ns, name='setpoint-stream',
                 on_error=None, priority=STREAM_PRIORITY, catch_up_ns=0, batch=1,
                 cpu_latency=None):
        self.grid = grid
        self._cpu_latency = cpu_latency
        self._catch_up_ns = int(catch_up_ns)
        self._batch = int(batch)
        if self._batch < 1 or (self._batch > 1 and (self._batch - 1) * grid.period_ns
                               >= self._catch_up_ns):
            raise ValueError(
                f'batch {batch}: must be 1, or more with a catch_up_ns above batch - 1 '
                f'periods ({(self._batch - 1) * grid.period_ns} ns; got catch_up_ns '
                f'{catch_up_ns}), so the first grid point of a wake-up is never skipped')
        self._step = step
        self._clock_ns = clock_ns
        self._on_error = on_error
        self._priority = priority
        self._awake = threading.Event()
        self._stopping = threading.Event()
        self._last_k = None
        #: ``True`` once the thread runs with the real-time priority asked for.
        self.realtime = False
        #: The ``OSError`` when the priority was refused, else ``None``.
        self.realtime_error = None
        self._started = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self):
        """Start the thread (asleep until :meth:`wake`); returns ``self``."""
        self._thread.start()
        self._started.wait(5.0)
        return self

    @property
    def last_index(self):
        """The newest grid point stepped, or ``None``."""
        return self._last_k

    def wake(self):
        """Run from the next grid point on (call with the server's lock held)."""
        self._awake.set()

    def sleep(self):
        """Stop after the current step (call with the server's lock held, from ``step``)."""
        self._awake.clear()

    def is_alive(self):
        """Tell whether the thread runs."""
        return self._thread.is_alive()

    def stop(self, timeout=5.0):
        """End the thread and join it."""
        self._stopping.set()
        self._awake.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self):
        self.realtime_error = _prepare_thread(self._priority)
        self.realtime = bool(self._priority) and self.realtime_error is None
        self._started.set()
        try:
            self._loop()
        finally:
            if self._cpu_latency is not None:
                self._cpu_latency.release()

    def _loop(self):
        grid = self.grid
        latency = self._cpu_latency
        running = False
        while not self._stopping.is_set():
            if not self._awake.is_set():
                running = False
                if latency is not None:
                    latency.release()
                self._awake.wait(0.5)
                continue
            if running:
                k = self._last_k + 1
            else:
                # A producer ahead of a streaming process starts with the first grid point
                # not yet too late: the motion's first setpoint if it was submitted for it.
                k = grid.next_index(self._clock_ns() - self._catch_up_ns)
                if self._last_k is not None:
                    k = max(k, self._last_k + 1)
                running = True
                if latency is not None:
                    latency.hold()
            last = k + self._batch - 1
            if not sleep_until(grid.stamp_ns(last), self._clock_ns,
                               interrupted=self._stopping.is_set) or self._stopping.is_set():
                return
            if self._catch_up_ns:
                # Later than the catch-up: go on with the first grid point not yet too late.
                k = max(k, grid.next_index(self._clock_ns() - self._catch_up_ns))
                last = max(last, k)
            else:
                # Late by more than 3/4 period: go on with the grid point due now.
                k = last = max(k, grid.due_index(self._clock_ns()))
            j = k
            while j <= last:
                if j > k and (not self._awake.is_set() or self._stopping.is_set()):
                    break       # the step put the stream to sleep: nothing moves
                self._last_k = j
                try:
                    stepped = self._step(j, last)
                    if stepped is not None:
                        j = min(max(stepped, j), last)
                        self._last_k = j
                except Exception:  # noqa: B902  the stream must survive; reported by on_error
                    if self._on_error is None:
                        raise
                    self._on_error()
                j += 1
