"""In-process rclpy test fixtures: one fresh Context, an executor thread, helpers.

Usage in a test module (``test/`` is on ``sys.path`` under pytest)::

    import pytest
    from ros_helpers import RosHarness

    @pytest.fixture
    def ros():
        with RosHarness() as harness:
            yield harness

    @pytest.mark.timeout(60)
    def test_something(ros):
        sim = ros.make_node(ArmSim, 'arm_sim', {'publish_rate': 100.0})
        states = ros.record(JointState, 'joint_states')
        assert states.wait_for_count(3, timeout=10.0)
        response = ros.call_service(None, Trigger, '/arm_sim/reset', Trigger.Request())

Every node is created in the harness's own ``rclpy.Context`` (initialised with the
``ROS_DOMAIN_ID`` that ``conftest.py`` picked) and added to one ``MultiThreadedExecutor``
that spins in a background thread. Leaving the ``with`` block (or calling
:meth:`RosHarness.close`) stops the executor, destroys every node and shuts the context
down, so the next test starts from nothing.

Node classes passed to :meth:`RosHarness.make_node` must accept the keyword arguments
``node_name``, ``context`` and ``parameter_overrides`` (and forward the rest to
``rclpy.node.Node``), e.g. ``def __init__(self, *, node_name='arm_sim', **kwargs)``.
"""

import os
import threading
import time

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from cp_ptp_planner.ros.node_main import SpinThread


def stamp_ns(msg):
    """``header.stamp`` of a message in integer nanoseconds."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def wait_for(predicate, timeout, interval=0.01):
    """Poll ``predicate()`` until it returns a truthy value or ``timeout`` seconds pass.

    :param predicate: callable without arguments.
    :param timeout: seconds.
    :param interval: seconds between polls.
    :returns: the last value of ``predicate()`` (truthy on success, falsy on timeout).
    """
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() >= deadline:
            return value
        time.sleep(interval)


def to_parameters(params):
    """Turn a ``{name: value}`` dict into ``rclpy.parameter.Parameter`` overrides.

    numpy arrays and numpy scalars become plain Python lists and numbers (float arrays
    become ``DOUBLE_ARRAY``, so write ``1.0`` not ``1`` for a double parameter).

    :param params: mapping of parameter names to values, or ``None``.
    :returns: list of ``Parameter``.
    """
    overrides = []
    for name, value in (params or {}).items():
        if isinstance(value, np.ndarray):
            value = value.tolist()
        elif isinstance(value, np.generic):
            value = value.item()
        elif isinstance(value, tuple):
            value = list(value)
        overrides.append(Parameter(name, value=value))
    return overrides


class Recorder:
    """Collects every message of one topic (with its monotonic receive time) in a list."""

    def __init__(self, node, msg_type, topic, qos):
        self._lock = threading.Lock()
        self._messages = []
        self._times = []
        self.topic = topic
        self.subscription = node.create_subscription(msg_type, topic, self._callback, qos)

    def _callback(self, msg):
        now = time.monotonic()
        with self._lock:
            self._messages.append(msg)
            self._times.append(now)

    @property
    def messages(self):
        """A copy of the messages received so far, oldest first."""
        with self._lock:
            return list(self._messages)

    @property
    def receive_times(self):
        """``time.monotonic()`` at each message's arrival, as an ``(N,)`` array."""
        with self._lock:
            return np.array(self._times)

    @property
    def last(self):
        """The newest message, or ``None``."""
        with self._lock:
            return self._messages[-1] if self._messages else None

    def __len__(self):
        with self._lock:
            return len(self._messages)

    def clear(self):
        """Forget everything received so far."""
        with self._lock:
            self._messages.clear()
            self._times.clear()

    def wait_for_stamp(self, stamp, timeout):
        """Wait until the newest message carries ``header.stamp`` ``stamp`` ns (or later).

        A subscriber in a loaded process can lag well behind its publisher; this waits for
        it to catch up with a message the publisher is known to have sent.
        """
        def caught_up():
            last = self.last
            return last is not None and stamp_ns(last) >= stamp
        return wait_for(caught_up, timeout)

    def wait_for_count(self, count, timeout):
        """Wait until at least ``count`` messages arrived.

        :returns: ``True`` on success, ``False`` on timeout.
        """
        return bool(wait_for(lambda: len(self) >= count, timeout))

    def wait_for_message(self, predicate, timeout):
        """Wait for a message (old or new) for which ``predicate(msg)`` is true.

        :returns: the first such message, or ``None`` on timeout.
        """
        def find():
            for msg in self.messages:
                if predicate(msg):
                    return msg
            return None
        return wait_for(find, timeout)


class RacedContext:
    """A context that rclpy's signal thread shuts down inside ``try_shutdown``.

    Once ``rclpy.init()`` has installed rclpy's signal handlers in a process, a SIGINT or
    SIGTERM shuts every context of the process down from rclpy's own thread; when that
    happens between ``try_shutdown``'s check (``ok()``) and its call, the call raises
    ``RCLError: rcl_shutdown already called``. This wrapper makes that interleaving happen
    every time: its ``try_shutdown`` shuts the wrapped context's handle down (the signal
    thread) and then calls the handle's shutdown again (``try_shutdown``'s own call).

    :param context: an initialised ``rclpy.context.Context``.
    """

    def __init__(self, context):
        self.context = context

    def ok(self):
        """Whether the wrapped context still runs."""
        return self.context.ok()

    def try_shutdown(self):
        """Check, lose the race to the signal thread, call: raises ``RCLError``."""
        assert self.context.ok()
        self.context.handle.shutdown()      # rclpy's signal thread
        self.context.handle.shutdown()      # try_shutdown's call after its check


class RosHarness:
    """A fresh rclpy Context with a background executor and test helpers.

    :param domain_id: ROS domain; default ``int(os.environ['ROS_DOMAIN_ID'])``.
    :param num_threads: executor threads (callbacks of different nodes run in parallel).
    """

    def __init__(self, domain_id=None, num_threads=4):
        if domain_id is None:
            domain_id = int(os.environ['ROS_DOMAIN_ID'])
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.executor = MultiThreadedExecutor(num_threads=num_threads, context=self.context)
        self.nodes = []
        self._probe = None
        self._clients = {}
        self._thread = SpinThread(self.executor, self.context, name='ros-harness').start()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    @property
    def probe(self):
        """A plain node owned by the harness, for test-side publishers and clients."""
        if self._probe is None:
            self._probe = self.add_node(Node(
                'test_probe', context=self.context, use_global_arguments=False,
                start_parameter_services=False))
        return self._probe

    def add_node(self, node):
        """Spin an existing node (created with ``context=harness.context``).

        :returns: the node.
        """
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def make_node(self, cls, name, params=None, **kwargs):
        """Create a node of class ``cls`` in this context and spin it.

        :param cls: a ``Node`` subclass accepting ``node_name``, ``context`` and
            ``parameter_overrides`` keywords.
        :param name: node name.
        :param params: ``{parameter: value}`` given as ``parameter_overrides``.
        :param kwargs: further keyword arguments for ``cls`` (e.g. ``namespace``).
        :returns: the node.
        """
        kwargs.setdefault('use_global_arguments', False)
        node = cls(node_name=name, context=self.context,
                   parameter_overrides=to_parameters(params), **kwargs)
        return self.add_node(node)

    def destroy_node(self, node):
        """Stop spinning ``node`` and destroy it."""
        if node in self.nodes:
            self.nodes.remove(node)
            self.executor.remove_node(node)
        node.destroy_node()
        if node is self._probe:
            self._probe = None
            self._clients.clear()

    def publisher(self, msg_type, topic, qos=10):
        """Create a publisher on the probe node.

        :returns: the publisher.
        """
        return self.probe.create_publisher(msg_type, topic, qos)

    def record(self, msg_type, topic, qos=1000, node=None):
        """Start recording ``topic``.

        :param qos: depth or ``QoSProfile`` (use transient local for latched topics).
        :param node: node that owns the subscription (default: the probe node).
        :returns: a :class:`Recorder`.
        """
        if isinstance(qos, int):
            qos = QoSProfile(depth=qos)
        return Recorder(node or self.probe, msg_type, topic, qos)

    def wait_for(self, predicate, timeout, interval=0.01):
        """Poll ``predicate()``; see :func:`wait_for`."""
        return wait_for(predicate, timeout, interval)

    def wait_for_subscribers(self, publisher, count=1, timeout=10.0):
        """Wait until ``publisher`` has at least ``count`` matched subscriptions.

        :returns: ``True`` on success.
        """
        return bool(wait_for(lambda: publisher.get_subscription_count() >= count, timeout))

    def call_service(self, node, srv_type, name, request, timeout=10.0):
        """Call a service and wait for the response.

        :param node: node that owns the client (``None``: the probe node).
        :param srv_type: service type, e.g. ``std_srvs.srv.Trigger``.
        :param name: fully resolved service name, e.g. ``'/arm_sim/reset'``.
        :param request: the request message.
        :param timeout: seconds for the service to appear and for the response.
        :returns: the response.
        :raises TimeoutError: when the service is not there or does not answer.
        """
        node = node or self.probe
        key = (id(node), srv_type, name)
        client = self._clients.get(key)
        if client is None:
            client = node.create_client(srv_type, name)
            self._clients[key] = client
        start = time.monotonic()
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f'service {name} did not appear within {timeout} s')
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        remaining = max(timeout - (time.monotonic() - start), 0.1)
        if not done.wait(remaining):
            client.remove_pending_request(future)
            raise TimeoutError(f'service {name} did not answer within {timeout} s')
        return future.result()

    def close(self):
        """Stop the executor, destroy every node and shut the context down."""
        # Ends the spin loop, lets running callbacks finish, then shuts the executor down
        # (see cp_ptp_planner.ros.node_main).
        self._thread.stop(timeout=5.0)
        for node in list(self.nodes):
            try:
                self.executor.remove_node(node)
            except Exception:  # noqa: B902  already removed or executor gone
                pass
            node.destroy_node()
        self.nodes.clear()
        self._clients.clear()
        self._probe = None
        self.context.try_shutdown()


class BytesRecorder:
    """Stands in for a publisher: keeps the CDR bytes of what it gets."""

    def __init__(self):
        self.sent = []

    def publish(self, msg):
        self.sent.append(msg if isinstance(msg, bytes) else serialize_message(msg))


class SteppedClock:
    """A node clock whose ``handle.get_now().nanoseconds`` is set by the test."""

    def __init__(self, ns):
        self.nanoseconds = ns
        self.handle = self

    def get_now(self):
        return self


def assert_same_joint_states(fast, full):
    """Assert two lists of serialized ``JointState`` are the same messages, step by step.

    Field for field, every float bit for bit, and of the same length (CDR's alignment
    padding is no part of a message: the middleware leaves it as it finds the buffer).
    """
    for k, (a, b) in enumerate(zip(fast, full)):
        ma, mb = deserialize_message(a, JointState), deserialize_message(b, JointState)
        assert ma == mb, (k, ma, mb)
        for field in ('position', 'velocity', 'effort'):
            assert np.asarray(getattr(ma, field)).tobytes() == \
                np.asarray(getattr(mb, field)).tobytes(), (k, field)
        assert len(a) == len(b), k
