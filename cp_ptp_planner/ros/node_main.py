"""Running nodes: the ``main()`` of the package's nodes, and spinning in a thread.

rclpy (Jazzy) ``Executor.shutdown()`` does not wait for the callbacks still running (its
wait is skipped once it has set ``_is_shutdown``) and destroys its guard condition under
them; they then fail with "cannot use Destroyable", printed at exit as "The following
exception was never retrieved". :func:`settle_executor` ends an executor in the right
order; :class:`SpinThread` and :func:`run_node` use it.
"""

import contextlib
import gc
import threading
import time
import traceback

import rclpy
from rclpy.executors import ExternalShutdownException, ShutdownException
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from cp_ptp_planner.core.errors import PlanningError
from cp_ptp_planner.ros.setpoint_stream import set_realtime, sleep_until


def run_node(node_class, name, args=None, executor_factory=None):
    """Spin one ``node_class()`` until Ctrl-C, SIGTERM or shutdown; return the exit status.

    A node that cannot start (an unknown robot, a parameter out of range: a
    :class:`~cp_ptp_planner.core.errors.PlanningError`) is reported in one FATAL log line
    with the reason and gives status 1, without a traceback.

    :param node_class: a ``rclpy.node.Node`` subclass constructible without arguments.
    :param name: the node's default name (the logger of the FATAL line).
    :param args: command-line arguments for ``rclpy.init`` (``None``: ``sys.argv``).
    :param executor_factory: makes the executor to spin with, after ``rclpy.init``
        (``None``: rclpy's default executor).
    Once the node is constructed, what start-up made is left out of later garbage
    collections (:func:`freeze_start_up_heap`).

    :returns: 0 after a clean shutdown (a Ctrl-C while the node starts included), 1 when
        the node could not start.
    """
    try:
        return _run_node(node_class, name, args, executor_factory)
    except KeyboardInterrupt:
        # rclpy's handler shuts the context down as the Ctrl-C arrives; Python raises the
        # KeyboardInterrupt a moment later, wherever the main thread then is: also while
        # it handles the failure that shutdown caused, or while it cleans up. A clean
        # exit all the same.
        shutdown_context()
        return 0


def _run_node(node_class, name, args, executor_factory):
    rclpy.init(args=args)
    node = executor = None
    try:
        # The executor first: a node logs that it is ready at the end of its constructor,
        # and a Ctrl-C right after that line then reaches a spinning executor.
        executor = executor_factory() if executor_factory else None
        node = node_class()
        freeze_start_up_heap()
        rclpy.spin(node, executor=executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except PlanningError as err:
        if node is not None:
            raise
        rclpy.logging.get_logger(name).fatal(f'cannot start: {err}')
        return 1
    except Exception:
        if rclpy.ok():
            raise
        # Ctrl-C (or SIGTERM) while the node was still starting: rclpy's signal handler
        # shut the context down under the constructor, whose next rclpy call failed. A
        # clean exit, as after a Ctrl-C while spinning.
    finally:
        if executor is not None:
            settle_executor(executor)
        if node is not None:
            node.destroy_node()
        shutdown_context()
    return 0


def freeze_start_up_heap():
    """Leave the objects made so far out of every later garbage collection (``gc.freeze``).

    A full collection of Python's cyclic garbage collector walks every tracked object with
    the GIL held, and a node's start-up leaves well over 100,000 of them (rclpy, the
    message types, numpy, numba, pinocchio, the robot and its planner): a full collection
    took 85-97 ms in ``trajectory_server`` on the 2-core machine, a few times a minute
    while it streamed. No thread of the process runs meanwhile: the server's producer
    thread then fills no slot of the setpoint ring, and once its horizon (20 ms) is used
    up the streaming process has nothing to publish (a run of missing setpoints; one gap
    of 226 ms was seen at 500 Hz). What start-up made lives as long as the node, so it is
    moved to the collector's permanent generation once the node is constructed (the move
    itself costs nothing); later collections walk only what was made since (a full one
    on the frozen start-up heap: a few microseconds). Start-up's own garbage, if any, is
    kept (a collection first would stall the node right after its ready line).
    """
    gc.freeze()


def shutdown_context(context=None):
    """``rclpy.try_shutdown`` of ``context``, also when a signal shuts it down meanwhile.

    Once ``rclpy.init()`` has installed rclpy's signal handlers in a process (the default
    context's), a SIGINT or SIGTERM makes rclpy shut down *every* context of that process
    (contexts initialised without signal handlers included) from a thread of its own. A
    Ctrl-C at the end of a program raises ``KeyboardInterrupt``, whose clean-up shuts the
    context down while that thread does the same: between ``try_shutdown``'s check and its
    call the thread can come first, and the call then raises ``RCLError: rcl_shutdown
    already called``. The context is shut down all the same, which is what was asked: that
    error is swallowed; any other (or one that leaves the context running) is raised.

    :param context: an initialised ``rclpy.context.Context``; ``None``: the default one.
    :raises RCLError: the shutdown failed and the context is still running.
    """
    try:
        rclpy.try_shutdown(context=context)
    except _rclpy.RCLError:
        if rclpy.ok(context=context):
            raise


def handed_out_callbacks(executor):
    """Return the futures of the callbacks ``executor`` handed to its worker threads.

    The one place that reads a private rclpy attribute: a ``MultiThreadedExecutor`` keeps
    the futures of the callbacks it runs in its thread pool in ``_futures``, and rclpy
    (Jazzy) has no public way to ask whether any of them still runs; ``shutdown()`` does not
    wait for them. A ``SingleThreadedExecutor`` runs its callbacks in the spinning thread,
    so once that has stopped there is nothing to wait for (an empty list).
    ``test_ros_spin_thread.py`` checks that a running callback is seen here.

    :param executor: an rclpy executor.
    :returns: a list of futures (``done()`` tells whether the callback has returned).
    """
    return list(getattr(executor, '_futures', ()))


def settle_executor(executor, timeout=5.0):
    """Let the callbacks ``executor`` handed out finish, then shut it down.

    Call it once nothing spins the executor any more, before destroying its nodes.

    :param executor: an rclpy executor.
    :param timeout: seconds to wait for the running callbacks, then for the shutdown.
    """
    pending = handed_out_callbacks(executor)
    deadline = time.monotonic() + timeout
    while any(not f.done() for f in pending) and time.monotonic() < deadline:
        time.sleep(0.01)
    executor.shutdown(timeout_sec=timeout)


class RaisedLog:
    """ERROR lines for an exception that may repeat at every call: one per key and interval.

    The traceback is formatted only for a line that is logged. A callback that raises at
    each of its calls (a ``joint_states`` take at every message) would otherwise pay for
    ``traceback.format_exc`` every time, only for rclpy's ``throttle_duration_sec`` to drop
    the line, and in Python 3.11 that formatting parses the failing line with ``ast`` (the
    ``^^^`` markers), which is not safe while another thread parses too ("SystemError: AST
    constructor recursion depth mismatch", seen in a test run).

    :param logger: an rclpy logger.
    :param interval: s, the shortest time between two lines of one key.
    """

    def __init__(self, logger, interval=1.0):
        self._logger = logger
        self._interval = float(interval)
        self._last = {}

    def error(self, key, text):
        """Log ``text`` and the current exception's traceback, unless ``key`` was logged lately.

        Call it inside ``except``.

        :returns: ``True`` when the line was logged.
        """
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self._interval:
            return False
        self._last[key] = now
        self._logger.error(text + traceback.format_exc())
        return True


class _GuardedLoop:
    """A daemon thread repeating :meth:`_step` until ``stop`` or the context's shutdown.

    An exception escaping a step ends the thread (:meth:`is_alive` tells), or, with
    ``on_error``, is handed to it (called inside ``except``) and the loop goes on. While
    stopping or after the context has shut down it ends the thread quietly (entities may be
    destroyed under a step then), as does rclpy's shutdown exception.
    """

    def __init__(self, context, name, on_error):
        self._context = context
        self._on_error = on_error
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self):
        """Start the thread; returns ``self``."""
        self._thread.start()
        return self

    def _step(self):
        raise NotImplementedError

    def _run(self):
        while self._context.ok() and not self._stopping.is_set():
            try:
                self._step()
            except (ShutdownException, ExternalShutdownException, KeyboardInterrupt):
                return
            except Exception:  # noqa: B902  handed on, or re-raised unless stopping
                if self._stopping.is_set() or not self._context.ok():
                    return
                if self._on_error is None:
                    raise
                self._on_error()

    def is_alive(self):
        """Tell whether the thread still runs."""
        return self._thread.is_alive()

    def _join(self, timeout):
        self._stopping.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout)

    def _stop_guarded(self, timeout):
        """Stop a loop that waits on ``self._guard``: wake the wait, join, destroy the guard."""
        self._stopping.set()
        try:
            self._guard.trigger()
        except Exception:  # noqa: B902  the context is gone: nothing waits on it
            pass
        self._join(timeout)
        try:
            self._guard.destroy()
        except Exception:  # noqa: B902  destroyed with its context already
            pass


class SpinThread(_GuardedLoop):
    """Spin an executor in a daemon thread until :meth:`stop`.

    An exception escaping a callback ends the thread (:meth:`is_alive` tells), or, with
    ``on_error``, is handed to it (called inside ``except``) and spinning goes on. While
    stopping or after the context has shut down, entities may be destroyed under the
    executor: the thread then ends quietly.

    :param executor: the executor (its nodes added).
    :param context: the rclpy context it runs in.
    :param name: the thread's name.
    :param on_error: ``None``, or a callable without arguments for a callback that raised.
    """

    def __init__(self, executor, context, name='spin', on_error=None):
        self.executor = executor
        super().__init__(context, name, on_error)

    def _step(self):
        self.executor.spin_once(timeout_sec=0.1)

    def stop(self, timeout=5.0):
        """End the spin loop, join the thread, then :func:`settle_executor`."""
        self._join(timeout)
        settle_executor(self.executor, timeout)


def next_deadline(due, now, period):
    """Return the first time of the grid ``due + k * period`` (``k >= 1``) after ``now``.

    Ticks slept through are skipped, not made up in a burst; the grid does not shift.

    :param due: the deadline just reached, ns (``due <= now``).
    :param now: the time now, ns.
    :param period: ns, > 0.
    :returns: ns, in ``(now, now + period]``.
    """
    return due + period * ((now - due) // period + 1)


class ThreadTimer:
    """A periodic callback on its own thread, sleeping to absolute deadlines.

    rclpy's Python executor wakes, rebuilds its wait set and dispatches for every timer
    tick: at 250 Hz that is most of an idle node's CPU time. This thread sleeps on
    ``time.monotonic`` (with the setpoint stream's deadline loop,
    :func:`~cp_ptp_planner.ros.setpoint_stream.sleep_until`; a :meth:`reset`,
    :meth:`cancel` or :meth:`destroy` cuts the sleep short) to the next multiple of the
    period after its start (a late tick
    does not shift the later ones; ticks slept through are skipped, like an rclpy timer's)
    and calls ``callback()`` with ``lock`` held, so the node's other callbacks, which take
    the same lock, never run halfway through a tick.

    The attributes and methods the package uses of an rclpy ``Timer`` are the same here:
    ``callback``, ``timer_period_ns``, :meth:`reset`, :meth:`cancel`, :meth:`is_canceled`.

    An exception from ``callback`` after the context has shut down ends the thread
    quietly; before, it is logged (ERROR, with the traceback, at most once a second) and
    the ticks go on. The context is asked at most every :attr:`MAX_SLEEP_NS` (and after
    each exception), so the thread ends within that of the context's shutdown.

    :param period: seconds, > 0.
    :param callback: called without arguments every period.
    :param context: the rclpy context of the node (its ``ok()`` ends the thread).
    :param lock: held during each call (``None``: none).
    :param logger: an rclpy logger for the errors of ``callback``.
    :param name: the thread's name.
    """

    #: Longest single sleep, ns: how soon :meth:`destroy` (or a reset to a shorter period)
    #: is seen while the next deadline is far.
    MAX_SLEEP_NS = 50_000_000

    def __init__(self, period, callback, context, lock=None, logger=None, name='timer'):
        if not period > 0.0:
            raise ValueError(f'ThreadTimer: the period must be > 0 s, got {period!r}')
        self.callback = callback
        self.timer_period_ns = max(int(round(period * 1e9)), 1)
        self._context = context
        self._lock = lock
        self._logger = logger
        self._raised = None if logger is None else RaisedLog(logger)
        self._state = threading.Lock()     # guards the four fields below
        self._reset_at = None               # monotonic ns of the last reset() not yet seen
        self._canceled = False
        self._stopped = False
        self._changed = False               # a reset / cancel / destroy the loop has not seen
        self._resumed = threading.Event()   # set by reset() and destroy(): a cancel's end
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def reset(self):
        """Restart the period from now (and un-cancel): the next call one period from now."""
        with self._state:
            self._reset_at = time.monotonic_ns()
            self._canceled = False
            self._changed = True
            self._resumed.set()

    def cancel(self):
        """Stop calling ``callback`` until :meth:`reset`."""
        with self._state:
            self._canceled = True
            self._changed = True
            self._resumed.clear()

    def is_canceled(self):
        """Tell whether the timer is canceled."""
        return self._canceled

    def destroy(self, timeout=5.0):
        """End the thread and join it (a call in progress finishes first)."""
        with self._state:
            self._stopped = True
            self._changed = True
            self._resumed.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout)

    def is_alive(self):
        """Tell whether the thread still runs."""
        return self._thread.is_alive()

    def _run(self):
        # The stream's deadline loop (setpoint_stream.sleep_until): plain sleeps (cheaper
        # per wake-up than a condition variable with a timeout), at most MAX_SLEEP at a
        # time, cut short by a reset(), cancel() or destroy(); a reset() counts from the
        # moment it was called. The state lock is taken only after such a change (a flag
        # read under the GIL), and the context asked at most every MAX_SLEEP: a bare
        # 250 Hz timer used about a fifth less CPU so (doc/planning_speed.md#idle-cpu).
        clock = time.monotonic_ns
        due = clock() + self.timer_period_ns
        checked = due - self.MAX_SLEEP_NS       # monotonic ns of the last context check
        canceled = False
        changed_once = True

        def changed():
            return self._changed
        while True:
            if self._changed or changed_once:
                changed_once = False
                with self._state:
                    if self._stopped:
                        return
                    self._changed = False
                    if self._reset_at is not None:
                        due, self._reset_at = self._reset_at + self.timer_period_ns, None
                    canceled = self._canceled
            if canceled:
                self._resumed.wait()
                changed_once = True
                continue
            if not sleep_until(due, clock, interrupted=changed,
                               max_sleep_ns=self.MAX_SLEEP_NS):
                continue
            now = clock()
            due = next_deadline(due, now, self.timer_period_ns)
            if now - checked >= self.MAX_SLEEP_NS:
                if not self._context.ok():
                    return
                checked = now
            if not self._call():
                return

    def _call(self):
        """Run the callback once; ``False`` when the thread must end."""
        try:
            if self._lock is None:
                self.callback()
            else:
                with self._lock:
                    self.callback()
        except Exception:  # noqa: B902  logged; the node keeps running
            if not self._context.ok() or self._stopped:
                return False
            if self._raised is not None:
                self._raised.error('callback', 'timer callback failed:\n')
        return True


class SubscriptionPoller(_GuardedLoop):
    """Wake a thread to take the messages of a subscription that no executor spins.

    An executor wakes the interpreter for every message: for ``joint_states`` at 250 Hz
    that is most of an idle node's CPU time, though the node needs them only now and then.
    Here the subscription's node is in no executor; the messages wait in its queue (its
    QoS depth) until :meth:`take_all` takes them, and a thread calls ``on_ready()`` (which
    is expected to call :meth:`take_all`):

    - every ``period`` seconds, while ``immediate()`` is false;
    - as soon as a message is there (an rclpy wait set on the subscription, at most
      ``period`` at a time), while ``immediate()`` is true: one wake-up per message, as
      with an executor, for whoever needs each message without delay.

    ``immediate`` is asked once per wake-up, so a change is seen within ``period``.
    :meth:`take_all` may also be called from other threads (e.g. right before the newest
    message is needed); the caller serialises the calls if the order matters to it.

    An exception from ``on_ready`` after the context has shut down or while stopping ends
    the thread quietly; before, it is handed to ``on_error`` (called inside ``except``) and
    the polling goes on, or, without ``on_error``, ends the thread.

    :param subscription: an ``rclpy`` subscription whose node no executor spins.
    :param context: the rclpy context of the node (its ``ok()`` ends the thread).
    :param on_ready: called without arguments at each wake-up.
    :param period: seconds between wake-ups (and the longest wait for a message), > 0.
    :param immediate: ``None`` (never), or a callable without arguments.
    :param name: the thread's name.
    :param on_error: ``None``, or a callable without arguments for an ``on_ready`` that raised.
    """

    def __init__(self, subscription, context, on_ready, period, immediate=None,
                 name='poll', on_error=None):
        if not period > 0.0:
            raise ValueError(f'SubscriptionPoller: the period must be > 0 s, got {period!r}')
        self.subscription = subscription
        self.period = float(period)
        self._on_ready = on_ready
        self._immediate = immediate
        # Wakes the wait set on stop(); the wait set is made once and refilled per wait.
        self._guard = GuardCondition(None, None, context=context)
        self._wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, context.handle)
        super().__init__(context, name, on_error)

    def take_all(self):
        """Take every message queued now, oldest first, without waiting.

        :returns: a list of messages (empty when none is queued).
        """
        sub = self.subscription
        out = []
        with sub.handle:
            take = sub.handle.take_message
            while True:
                taken = take(sub.msg_type, sub.raw)
                if taken is None:
                    return out
                out.append(taken[0])

    def _wait_for_message(self):
        wait_set = self._wait_set
        with self.subscription.handle, self._guard.handle:
            wait_set.clear_entities()
            wait_set.add_subscription(self.subscription.handle)
            wait_set.add_guard_condition(self._guard.handle)
            wait_set.wait(int(self.period * 1e9))

    def _step(self):
        if self._immediate is not None and self._immediate():
            self._wait_for_message()
        else:
            self._stopping.wait(self.period)     # cut short by stop()
        if not self._stopping.is_set():
            self._on_ready()

    def stop(self, timeout=5.0):
        """End the thread and join it (an ``on_ready`` in progress finishes first)."""
        self._stop_guarded(timeout)


class SubscriptionDispatcher(_GuardedLoop):
    """Run the callbacks of subscriptions that no executor spins, in a thread of their own.

    rclpy's ``MultiThreadedExecutor`` hands each message through its wait set, a task and
    its thread pool: 2-4 ms from the middleware to the callback on a loaded 2-core machine,
    for a request whose whole budget is 15 ms. Here one thread waits on an rclpy wait set
    of the subscriptions (and a guard condition for :meth:`stop`) and, at each wake-up,
    takes their queued messages one at a time, round robin over the subscriptions in the
    order given, and calls each message's callback itself with ``lock`` held: the
    callbacks run one after the other, never two at once, in the order of arrival per
    subscription.

    The subscriptions must belong to a node that no executor spins (an executor would take
    their messages too). An exception from a callback after the context has shut down or
    while stopping ends the thread quietly; before, it is handed to ``on_error`` (called
    inside ``except``) and the dispatching goes on, or, without ``on_error``, ends the
    thread.

    :param entries: ``(subscription, callback)`` pairs; ``callback(msg)``.
    :param context: the rclpy context of their node (its ``ok()`` ends the thread).
    :param lock: held during each callback (``None``: none).
    :param name: the thread's name.
    :param on_error: ``None``, or a callable without arguments for a callback that raised.
    :param timeout: longest single wait (s), > 0: how soon the context's shutdown is seen.
    :param priority: SCHED_FIFO priority the thread asks for before it dispatches
        anything (0: normal scheduling); :attr:`realtime` and :attr:`realtime_error` tell
        the outcome once :meth:`start` has returned.
    """

    def __init__(self, entries, context, lock=None, name='dispatch', on_error=None,
                 timeout=0.1, priority=0):
        if not timeout > 0.0:
            raise ValueError(f'SubscriptionDispatcher: the timeout must be > 0 s, got '
                             f'{timeout!r}')
        self._entries = [(sub, callback) for sub, callback in entries]
        if not self._entries:
            raise ValueError('SubscriptionDispatcher: no subscription to dispatch')
        self._lock = lock
        self._timeout_ns = int(timeout * 1e9)
        self._guard = GuardCondition(None, None, context=context)
        self._wait_set = _rclpy.WaitSet(len(self._entries), 1, 0, 0, 0, 0, context.handle)
        self.dispatched = 0     #: messages handed to their callbacks so far
        #: The SCHED_FIFO priority asked for (0: none).
        self.priority = int(priority)
        #: ``True`` once the thread runs at the SCHED_FIFO priority asked for.
        self.realtime = False
        #: The ``OSError`` when that priority was refused, else ``None``.
        self.realtime_error = None
        self._prepared = threading.Event()
        super().__init__(context, name, on_error)

    def start(self):
        """Start the thread, wait until it has its scheduling; returns ``self``."""
        super().start()
        self._prepared.wait(5.0)
        return self

    def _run(self):
        self.realtime_error = set_realtime(self.priority, threading.get_native_id())
        self.realtime = bool(self.priority) and self.realtime_error is None
        self._prepared.set()
        super()._run()

    def _take(self, sub):
        with sub.handle:
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
        return None if taken is None else taken[0]

    def _step(self):
        wait_set = self._wait_set
        with contextlib.ExitStack() as handles:
            for sub, _ in self._entries:
                handles.enter_context(sub.handle)
            handles.enter_context(self._guard.handle)
            wait_set.clear_entities()
            for sub, _ in self._entries:
                wait_set.add_subscription(sub.handle)
            wait_set.add_guard_condition(self._guard.handle)
            wait_set.wait(self._timeout_ns)
        # Round robin until every queue is empty (a message that arrives meanwhile is
        # taken too), one callback at a time.
        while not self._stopping.is_set():
            taken_any = False
            for sub, callback in self._entries:
                msg = self._take(sub)
                if msg is None:
                    continue
                taken_any = True
                self.dispatched += 1
                if self._lock is None:
                    callback(msg)
                else:
                    with self._lock:
                        callback(msg)
            if not taken_any:
                return

    def stop(self, timeout=5.0):
        """End the thread and join it (a callback in progress finishes first)."""
        self._stop_guarded(timeout)
