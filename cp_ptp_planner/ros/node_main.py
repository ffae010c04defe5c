"""Running nodes: the ``main()`` of the package's nodes, and spinning in a thread.

rclpy (Jazzy) ``Executor.shutdown()`` does not wait for the callbacks still running (its
wait is skipped once it has set ``_is_shutdown``) and destroys its guard condition under
them; they then fail with "cannot use Destroyable", printed at exit as "The following
exception was never retrieved". :func:`settle_executor` ends an executor in the right
order; :class:`SpinThread` and :func:`run_node` use it.
"""

import os
import threading
import time

import rclpy
from rclpy.executors import ExternalShutdownException, ShutdownException, SingleThreadedExecutor

from cp_ptp_planner.core.errors import PlanningError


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
    :returns: 0 after a clean shutdown (a Ctrl-C while the node starts included), 1 when
        the node could not start.
    """
    rclpy.init(args=args)
    node = executor = None
    try:
        node = node_class()
        executor = executor_factory() if executor_factory else None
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
        rclpy.try_shutdown()
    return 0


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


def events_executor(context=None):
    """Make a single-threaded executor with little Python work per callback.

    rclpy's C++ ``EventsExecutor`` (``rclpy.experimental``) where this rclpy has it: per
    message or timer tick it costs a fraction of the Python ``SingleThreadedExecutor``'s
    wait-set rebuild, which in the trajectory server is time the setpoint stream would wait
    for the GIL. Set ``CP_PTP_PYTHON_EXECUTOR=1`` to get the Python one.

    :param context: the rclpy context (``None``: the default one).
    :returns: the executor.
    """
    if not os.environ.get('CP_PTP_PYTHON_EXECUTOR'):
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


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


class SpinThread:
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
        self._context = context
        self._on_error = on_error
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self):
        """Start spinning; returns ``self``."""
        self._thread.start()
        return self

    def _run(self):
        while self._context.ok() and not self._stopping.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except (ShutdownException, ExternalShutdownException, KeyboardInterrupt):
                return
            except Exception:  # noqa: B902  handed on, or re-raised unless stopping
                if self._stopping.is_set() or not self._context.ok():
                    return
                if self._on_error is None:
                    raise
                self._on_error()

    def is_alive(self):
        """Tell whether the thread still spins."""
        return self._thread.is_alive()

    def stop(self, timeout=5.0):
        """End the spin loop, join the thread, then :func:`settle_executor`."""
        self._stopping.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout)
        settle_executor(self.executor, timeout)
