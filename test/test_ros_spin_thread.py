"""node_main: SpinThread, settle_executor, ThreadTimer, SubscriptionPoller and -Dispatcher."""

import os
import threading
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from ros_helpers import RacedContext
from std_msgs.msg import Int32

from cp_ptp_planner.ros.node_main import (handed_out_callbacks, next_deadline,
                                          shutdown_context, SpinThread,
                                          SubscriptionDispatcher, SubscriptionPoller,
                                          ThreadTimer)

RCLError = _rclpy.RCLError

pytestmark = [pytest.mark.ros]


@pytest.fixture
def context():
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']),
               signal_handler_options=SignalHandlerOptions.NO)
    yield ctx
    ctx.try_shutdown()


def _spin(context, node, callback, executor_class):
    """Spin ``node`` with a 10 ms timer calling ``callback``; return (executor, SpinThread)."""
    node.create_timer(0.01, callback)
    executor = executor_class(context=context)
    executor.add_node(node)
    return executor, SpinThread(executor, context, name='probe').start()


@pytest.mark.parametrize('executor_class', [MultiThreadedExecutor, SingleThreadedExecutor])
def test_stop_lets_a_running_callback_finish_before_the_shutdown(context, executor_class):
    # rclpy's own shutdown() returns at once and destroys its guard condition under a
    # running callback; stop() must return only after the callback has finished, and
    # the callback must not fail on the destroyed guard.
    node = Node('spin_thread_probe', context=context, start_parameter_services=False)
    inside, finished = threading.Event(), threading.Event()

    def slow():
        if inside.is_set():
            return
        inside.set()  # the callback is now running on the executor
        threading.Event().wait(0.5)
        finished.set()

    executor, spinner = _spin(context, node, slow, executor_class)
    try:
        assert inside.wait(10.0)
        spinner.stop(timeout=5.0)
        assert finished.is_set()
        assert not spinner.is_alive()
        # Every handler the executor handed out ended without an error.
        errors = [task.exception() for task in handed_out_callbacks(executor)
                  if task.done() and task.exception() is not None]
        assert not errors, errors
    finally:
        spinner.stop(timeout=5.0)
        node.destroy_node()


def test_a_running_callback_of_a_multithreaded_executor_is_seen(context):
    # The one private rclpy attribute the package reads: if rclpy renames it, this fails.
    node = Node('handed_out_probe', context=context, start_parameter_services=False)
    inside, release = threading.Event(), threading.Event()

    def blocking():
        if not inside.is_set():
            inside.set()
            release.wait(10.0)

    executor, spinner = _spin(context, node, blocking, MultiThreadedExecutor)
    try:
        assert inside.wait(10.0)
        # The executor files the future just after handing the callback to its pool.
        deadline = time.monotonic() + 5.0
        while not any(not f.done() for f in handed_out_callbacks(executor)) and \
                time.monotonic() < deadline:
            time.sleep(0.001)
        assert any(not f.done() for f in handed_out_callbacks(executor))
        release.set()
    finally:
        release.set()
        spinner.stop(timeout=5.0)
        node.destroy_node()
    assert all(f.done() for f in handed_out_callbacks(executor))


def _run_script(source):
    """Run a node script in a Python process of its own; its ``CompletedProcess``."""
    import subprocess
    import sys
    return subprocess.run([sys.executable, '-c', source], capture_output=True, text=True,
                          timeout=60, env=dict(os.environ))


_STARTING = '''
import rclpy
from rclpy.node import Node
from cp_ptp_planner.ros.node_main import run_node

class Starting(Node):
    def __init__(self):
        super().__init__('starting')
        rclpy.shutdown()    # what rclpy's SIGINT handler does on a Ctrl-C right now
        self.create_timer(0.1, lambda: None)

raise SystemExit(run_node(Starting, 'starting', args=[]))
'''


def test_a_ctrl_c_while_a_node_starts_exits_cleanly():
    # A Ctrl-C between a node's first log line and the end of its constructor shuts the
    # context down under it (its next rclpy call raises): status 0, no traceback.
    done = _run_script(_STARTING)
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'Traceback' not in done.stderr, done.stderr


_INTERRUPTED_LATE = '''
import rclpy
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from cp_ptp_planner.ros.node_main import run_node

class Interrupted(Node):
    def __init__(self):
        super().__init__('interrupted')
        rclpy.shutdown()    # rclpy's SIGINT handler
        real_ok = rclpy.ok

        def ok(**kwargs):   # ... and Python's KeyboardInterrupt, landing in the handling
            rclpy.ok = real_ok
            raise KeyboardInterrupt
        rclpy.ok = ok
        self.create_timer(0.1, lambda: None)    # fails: the context is down

raise SystemExit(run_node(Interrupted, 'interrupted', args=[],
                          executor_factory=lambda: MultiThreadedExecutor(num_threads=2)))
'''


def test_a_ctrl_c_that_lands_while_its_shutdown_is_handled_exits_cleanly():
    # The KeyboardInterrupt of a Ctrl-C arrives after rclpy's handler shut the context
    # down, while run_node handles the error that caused (seen in a CI run, then while the
    # executor was made after the node's ready line): status 0, no traceback.
    done = _run_script(_INTERRUPTED_LATE)
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'Traceback' not in done.stderr, done.stderr


_FROZEN = '''
import gc
import rclpy
from rclpy.node import Node
from cp_ptp_planner.ros.node_main import run_node

class Reporting(Node):
    def __init__(self):
        super().__init__('reporting')
        self.kept = [[i] for i in range(20000)]     # start-up state, as long-lived as the node
        self.create_timer(0.05, self.report)

    def report(self):
        kept = {id(x) for x in self.kept}
        walked = sum(id(x) in kept for x in gc.get_objects())
        print('frozen', gc.get_freeze_count(), 'walked', len(gc.get_objects()), walked,
              flush=True)
        rclpy.shutdown()

raise SystemExit(run_node(Reporting, 'reporting', args=[]))
'''


def test_run_node_leaves_what_start_up_made_out_of_later_garbage_collections():
    # A full collection walks every tracked object with the GIL held (85-97 ms for the
    # server's start-up heap): once the node is constructed, its start-up objects are
    # frozen, so the collections while it runs walk none of them.
    done = _run_script(_FROZEN)
    assert done.returncode == 0, done.stdout + done.stderr
    line = next(line for line in done.stdout.splitlines() if line.startswith('frozen'))
    _, frozen, _, walked, walked_kept = line.split()
    assert int(frozen) > 20000, line
    assert int(walked_kept) == 0, line       # none of the node's own start-up objects
    assert int(walked) < int(frozen) // 10, line


def test_shutdown_context_takes_a_shutdown_by_the_signal_thread_as_done(context):
    # rclpy's signal thread shuts the context down between try_shutdown's check and its
    # call (RacedContext makes that interleaving certain): plain try_shutdown raises,
    # shutdown_context leaves the context down without an error.
    other = Context()
    rclpy.init(args=[], context=other, domain_id=int(os.environ['ROS_DOMAIN_ID']),
               signal_handler_options=SignalHandlerOptions.NO)
    with pytest.raises(RCLError, match='rcl_shutdown already called'):
        rclpy.try_shutdown(context=RacedContext(other))
    assert not other.ok()
    shutdown_context(RacedContext(context))
    assert not context.ok()
    shutdown_context(context)       # already down: nothing to do


def test_shutdown_context_raises_a_failure_that_leaves_the_context_running(context):
    class Failing:
        def ok(self):
            return context.ok()

        def try_shutdown(self):
            raise RCLError('failed to shutdown: something else went wrong')

    with pytest.raises(RCLError, match='something else'):
        shutdown_context(Failing())
    assert context.ok()


# ----------------------------------------------------------------------------- ThreadTimer

def test_next_deadline_stays_on_the_grid_and_skips_missed_ticks():
    # on time, just late, a whole period late, many periods late
    assert next_deadline(1000, 1000, 100) == 1100
    assert next_deadline(1000, 1001, 100) == 1100
    assert next_deadline(1000, 1099, 100) == 1100
    assert next_deadline(1000, 1100, 100) == 1200
    assert next_deadline(1000, 1350, 100) == 1400
    for now in range(1000, 2000, 7):
        due = next_deadline(1000, now, 30)
        assert now < due <= now + 30 and (due - 1000) % 30 == 0


def _wait_for(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.005)
    return predicate()


def test_thread_timer_ticks_holds_the_lock_cancels_resets_and_ends(context):
    calls, lock = [], threading.Lock()

    def tick():
        assert lock.locked()    # called with the lock held
        calls.append(time.monotonic_ns())

    timer = ThreadTimer(0.002, tick, context, lock=lock, name='probe_timer')
    try:
        assert timer.timer_period_ns == 2_000_000
        assert _wait_for(lambda: len(calls) >= 5)
        # no call runs while someone else holds the lock
        with lock:
            held = len(calls)
            threading.Event().wait(0.05)
            assert len(calls) == held
        assert _wait_for(lambda: len(calls) > held)
        # the callback attribute is read at every tick (the arm_sim tests swap it)
        swapped = []
        timer.callback = lambda: swapped.append(1)
        assert _wait_for(lambda: len(swapped) >= 3)
        timer.callback = tick
        timer.cancel()
        assert timer.is_canceled()
        threading.Event().wait(0.02)    # a call under way when cancelled may finish
        stopped = len(calls)
        threading.Event().wait(0.05)
        assert len(calls) == stopped
        timer.reset()
        assert not timer.is_canceled()
        assert _wait_for(lambda: len(calls) >= stopped + 3)
        # a long period after a reset: the next call a period from now, so none soon
        timer.timer_period_ns = 3600 * 1_000_000_000
        timer.reset()
        threading.Event().wait(0.02)
        paused = len(calls)
        threading.Event().wait(0.05)
        assert len(calls) == paused
    finally:
        timer.destroy()
    assert not timer.is_alive()


def test_thread_timer_logs_a_failing_callback_and_goes_on(context):
    logged, calls = [], []

    class _Logger:
        def error(self, message, **kwargs):
            logged.append(message)

    def failing():
        calls.append(1)
        raise RuntimeError('broken tick')

    timer = ThreadTimer(0.002, failing, context, logger=_Logger())
    try:
        assert _wait_for(lambda: len(calls) >= 3)
        assert timer.is_alive()
        assert logged and 'timer callback failed' in logged[0] and 'broken tick' in logged[0]
    finally:
        timer.destroy()
    assert not timer.is_alive()


def test_thread_timer_ends_when_the_context_shuts_down(context):
    calls = []
    timer = ThreadTimer(0.002, lambda: calls.append(1), context)
    assert _wait_for(lambda: len(calls) >= 2)
    context.try_shutdown()
    assert _wait_for(lambda: not timer.is_alive())
    timer.destroy()


def test_thread_timer_refuses_a_period_that_is_not_positive(context):
    for period in (0.0, -1.0, float('nan')):
        with pytest.raises(ValueError, match='period must be > 0'):
            ThreadTimer(period, lambda: None, context)


def test_subscription_poller_takes_the_queue_in_batches_or_each_message(context):
    # No executor spins the node: messages wait in the subscription's queue. Polling takes
    # all that are queued, in order, at each wake-up; "immediate" wakes for each message;
    # a raising on_ready is handed to on_error and the polling goes on; stop() ends it.
    node = Node('poller_probe', context=context, start_parameter_services=False)
    pub = node.create_publisher(Int32, 'poller_topic', 50)
    sub = node.create_subscription(Int32, 'poller_topic', lambda msg: None, 50)
    batches, errors, lock = [], [], threading.Lock()
    mode = {'immediate': False, 'raise': False}

    def on_ready():
        taken = poller.take_all()
        with lock:
            if taken:
                batches.append([m.data for m in taken])
        if mode['raise']:
            mode['raise'] = False
            raise RuntimeError('on_ready exploded')

    poller = SubscriptionPoller(sub, context, on_ready, 2.0,
                                immediate=lambda: mode['immediate'],
                                on_error=lambda: errors.append(True))

    def received():
        with lock:
            return [v for batch in batches for v in batch]
    try:
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        # Not started yet: ten messages wait in the queue, the first take gets them all.
        for i in range(10):
            pub.publish(Int32(data=i))
        time.sleep(1.0)     # (delivered to the queue; reliable, depth 50: none is lost)
        poller.start()
        assert _wait_until(lambda: len(received()) == 10)
        assert batches[0] == list(range(10))
        mode['raise'] = True
        mode['immediate'] = True
        assert _wait_until(lambda: errors)
        assert poller.is_alive()
        # Five messages 0.3 s apart, well inside the 2 s period: taken one by one as they
        # arrive (polling would have taken them in one or two batches).
        before = len(batches)
        for i in range(10, 15):
            pub.publish(Int32(data=i))
            time.sleep(0.3)
        assert _wait_until(lambda: len(received()) == 15)
        assert received() == list(range(15))
        assert len(batches) - before >= 3, batches
    finally:
        poller.stop(timeout=5.0)
        assert not poller.is_alive()
        node.destroy_node()


def test_subscription_poller_refuses_a_period_that_is_not_positive(context):
    node = Node('poller_probe_2', context=context, start_parameter_services=False)
    sub = node.create_subscription(Int32, 'poller_topic', lambda msg: None, 10)
    with pytest.raises(ValueError, match='period must be > 0 s'):
        SubscriptionPoller(sub, context, lambda: None, 0.0)
    node.destroy_node()


def test_subscription_dispatcher_runs_each_message_in_its_thread_one_at_a_time(context):
    # No executor spins the node: the dispatcher's thread takes every message of both
    # subscriptions (queued before it started, and arriving later), in order per topic,
    # and calls its callback itself, with the lock held, never two at once; a raising
    # callback goes to on_error and the others still run; stop() ends the thread.
    node = Node('dispatcher_probe', context=context, start_parameter_services=False)
    pubs = [node.create_publisher(Int32, f'dispatch_{name}', 50) for name in 'ab']
    subs = [node.create_subscription(Int32, f'dispatch_{name}', lambda msg: None, 50)
            for name in 'ab']
    lock = threading.Lock()
    seen, errors, threads, inside = {'a': [], 'b': []}, [], set(), []

    def callback(name):
        def take(msg):
            assert not lock.acquire(blocking=False)    # held by the dispatcher
            inside.append(1)
            threads.add(threading.current_thread().name)
            seen[name].append(msg.data)
            if len(inside) > 1:
                errors.append('two callbacks at once')
            time.sleep(0.002)
            inside.pop()
            if msg.data == 3:
                raise RuntimeError('callback exploded')
        return take

    dispatcher = SubscriptionDispatcher(
        [(subs[0], callback('a')), (subs[1], callback('b'))], context, lock=lock,
        name='dispatch_probe', on_error=lambda: errors.append('raised'))
    try:
        assert _wait_until(lambda: all(p.get_subscription_count() for p in pubs))
        for i in range(5):
            pubs[0].publish(Int32(data=i))
        time.sleep(1.0)     # queued (reliable, depth 50) before the thread starts
        assert seen == {'a': [], 'b': []}
        dispatcher.start()
        assert not dispatcher.realtime and dispatcher.realtime_error is None  # priority 0
        for i in range(5, 10):
            pubs[0].publish(Int32(data=i))
            pubs[1].publish(Int32(data=100 + i))
        assert _wait_until(lambda: len(seen['a']) == 10 and len(seen['b']) == 5)
        assert seen['a'] == list(range(10))
        assert seen['b'] == [100 + i for i in range(5, 10)]
        assert errors == ['raised']     # message 3 raised; everything after it still ran
        assert threads == {'dispatch_probe'}
        assert dispatcher.dispatched == 15 and dispatcher.is_alive()
    finally:
        dispatcher.stop(timeout=5.0)
        assert not dispatcher.is_alive()
        node.destroy_node()


def test_subscription_dispatcher_refuses_a_bad_timeout_or_no_subscription(context):
    node = Node('dispatcher_probe_2', context=context, start_parameter_services=False)
    sub = node.create_subscription(Int32, 'dispatch_c', lambda msg: None, 10)
    with pytest.raises(ValueError, match='timeout must be > 0 s'):
        SubscriptionDispatcher([(sub, print)], context, timeout=0.0)
    with pytest.raises(ValueError, match='no subscription'):
        SubscriptionDispatcher([], context)
    node.destroy_node()


def _wait_until(predicate, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return bool(predicate())


def test_a_repeated_error_is_logged_and_formatted_once_an_interval(monkeypatch):
    # An exception raised at every call: the first is logged with its traceback, the rest
    # within the interval are neither logged nor formatted; another key is its own.
    from cp_ptp_planner.ros import node_main
    now, formatted, logged = [100.0], [], []
    monkeypatch.setattr(node_main.time, 'monotonic', lambda: now[0])
    real_format = node_main.traceback.format_exc
    monkeypatch.setattr(node_main.traceback, 'format_exc',
                        lambda: formatted.append(1) or real_format())

    class _Logger:
        def error(self, message, **kwargs):
            logged.append(message)
    log = node_main.RaisedLog(_Logger(), interval=1.0)

    def fail(key, at):
        now[0] = at
        try:
            raise RuntimeError(f'broken {key}')
        except RuntimeError:
            return log.error(key, f'{key} failed:\n')
    assert [fail('a', t) for t in (100.0, 100.2, 100.9)] == [True, False, False]
    assert fail('b', 100.9)
    assert fail('a', 101.0)         # one interval after the first line
    assert len(formatted) == len(logged) == 3
    assert logged[0].startswith('a failed:\n') and 'RuntimeError: broken a' in logged[0]
    assert 'RuntimeError: broken b' in logged[1]


def test_a_raising_status_job_calls_on_error_inside_except_and_the_queue_goes_on():
    # The caller formats (and throttles) the traceback: on_error sees the exception as
    # the current one, and the jobs after it still run in order.
    import sys
    from cp_ptp_planner.ros.status_report import StatusQueue
    seen, done = [], threading.Event()
    status = StatusQueue(on_error=lambda: seen.append(sys.exc_info()[1]))

    def broken():
        raise RuntimeError('publish failed')
    ran = []
    status.put(broken)
    status.put(lambda: ran.append(1))
    status.put(done.set)
    assert done.wait(10.0)
    status.stop()
    assert [str(e) for e in seen] == ['publish failed'] and ran == [1]
