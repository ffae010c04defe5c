"""Start the package's nodes as processes, the way a user runs them, for scripts and tests.

:func:`running_nodes` starts ``arm_sim`` and ``trajectory_server`` (the installed
executables) with the given parameters, waits until the server is ready for requests, and
stops both when the ``with`` block ends::

    from cp_ptp_planner.client import MotionClient
    from cp_ptp_planner.testing import running_nodes

    with running_nodes(robot='ur5', parameters={'sampling_rate': 500}) as graph:
        with MotionClient() as robot:
            robot.home().wait()

The nodes inherit the caller's environment, so they join the caller's ``ROS_DOMAIN_ID``;
DDS always stays on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` is forced). A
node that dies or never gets ready raises :class:`NodeFailed` with the node's own output.
On exit each node gets SIGINT (a clean rclpy shutdown), then SIGKILL after ``stop_timeout``.
On Linux the nodes are also killed if the calling process dies, so a crashed test leaves no
node publishing into the next test's graph.
"""

import contextlib
import ctypes
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

import yaml

#: Lines of a node's output kept for error messages.
_KEEP_LINES = 2000
#: ``prctl`` option: signal to the child when its parent dies.
_PR_SET_PDEATHSIG = 1


class NodeFailed(RuntimeError):
    """A node process exited or did not get ready; the message holds its output."""


def executable(name):
    """Command line that runs one of the package's executables.

    The console script installed beside the running Python (a venv's ``bin/``), else one on
    ``PATH``, else ``python -m`` of the node's module.

    :param name: ``'trajectory_server'`` or ``'arm_sim'``.
    :returns: a list for :class:`subprocess.Popen`.
    """
    beside = os.path.join(os.path.dirname(sys.executable), name)
    if os.access(beside, os.X_OK):
        return [beside]
    found = shutil.which(name)
    if found:
        return [found]
    return [sys.executable, '-m', f'cp_ptp_planner.ros.{name}']


def _parameter_value(value):
    """Plain YAML-friendly value (numpy arrays and scalars to lists and numbers)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, tuple):
        return [_parameter_value(v) for v in value]
    return value


def write_parameters_file(directory, parameters, name):
    """Write ``parameters`` as a ROS 2 parameters file that applies to any node.

    :param directory: where to write it.
    :param parameters: ``{name: value}``; dotted names (``ptp.profile``) are kept as they are.
    :param name: file name stem.
    :returns: the path.
    """
    path = os.path.join(directory, f'{name}.yaml')
    values = {key: _parameter_value(value) for key, value in parameters.items()}
    with open(path, 'w', encoding='utf-8') as stream:
        yaml.safe_dump({'/**': {'ros__parameters': values}}, stream)
    return path


def _die_with_parent():
    """``preexec_fn``: the child gets SIGKILL when the process that started it dies."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


class NodeProcess:
    """One node running as a process, with its output collected line by line.

    :param name: a label for messages (``'trajectory_server'``).
    :param command: the command line.
    :param env: the environment.
    """

    def __init__(self, name, command, env):
        self.name = name
        self.command = list(command)
        self._lines = []
        self._changed = threading.Condition()
        self.process = subprocess.Popen(
            self.command, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1,
            preexec_fn=_die_with_parent if sys.platform.startswith('linux') else None)
        self._reader = threading.Thread(target=self._read, name=f'{name}-output', daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.process.stdout:
            with self._changed:
                self._lines.append(line.rstrip('\n'))
                del self._lines[:-_KEEP_LINES]
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    @property
    def output(self):
        """Everything the node printed so far (its log lines), as one string."""
        with self._changed:
            return '\n'.join(self._lines)

    @property
    def returncode(self):
        """The exit status, or ``None`` while it runs."""
        return self.process.poll()

    def wait_for_line(self, *needles, timeout):
        """Wait until a line of the output contains every one of ``needles``.

        :returns: the line.
        :raises NodeFailed: the node exited first, or ``timeout`` seconds passed.
        """
        deadline = time.monotonic() + timeout
        seen = 0
        with self._changed:
            while True:
                for line in self._lines[seen:]:
                    if all(n in line for n in needles):
                        return line
                seen = len(self._lines)
                if self.process.poll() is not None and not self._reader.is_alive():
                    raise NodeFailed(self._failure(f'exited with status {self.process.poll()}'
                                                   ' before it was ready'))
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise NodeFailed(self._failure(
                        f'was not ready after {timeout:g} s (waited for a line with '
                        f'{" and ".join(repr(n) for n in needles)})'))
                self._changed.wait(min(remaining, 0.1))

    def _failure(self, what):
        return (f'{self.name} {what}.\ncommand: {" ".join(self.command)}\n'
                f'--- its output ---\n{self.output}\n--- end of output ---')

    def check_alive(self):
        """Raise :class:`NodeFailed` (with the output) if the process has exited."""
        if self.process.poll() is not None:
            self._reader.join(timeout=1.0)
            raise NodeFailed(self._failure(f'exited with status {self.process.poll()}'))

    def stop(self, timeout=10.0):
        """SIGINT, then SIGKILL after ``timeout`` seconds; returns the exit status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=timeout)
        self._reader.join(timeout=2.0)
        return self.process.returncode


class NodeGraph:
    """The running nodes of :func:`running_nodes`.

    :ivar server: the ``trajectory_server`` :class:`NodeProcess`, or ``None``.
    :ivar arm: the ``arm_sim`` :class:`NodeProcess`, or ``None``.
    :ivar namespace: the nodes' namespace (``''``: the root).
    :ivar parameters: the server's parameters as given.
    :ivar arm_parameters: ``arm_sim``'s parameters as given (``robot`` included).
    """

    def __init__(self, server, arm, namespace, parameters, arm_parameters):
        self.server = server
        self.arm = arm
        self.namespace = namespace
        self.parameters = parameters
        self.arm_parameters = arm_parameters

    @property
    def processes(self):
        """The running :class:`NodeProcess` objects."""
        return [p for p in (self.arm, self.server) if p is not None]

    def check_alive(self):
        """Raise :class:`NodeFailed` if a node has exited."""
        for process in self.processes:
            process.check_alive()

    def output(self):
        """Both nodes' output, labelled, as one string (for failure messages)."""
        return '\n'.join(f'--- {p.name} ---\n{p.output}' for p in self.processes)

    def stop(self, timeout=10.0):
        """Stop every node (SIGINT, then SIGKILL); returns ``{name: exit status}``."""
        return {p.name: p.stop(timeout) for p in self.processes}


@contextlib.contextmanager
def running_nodes(robot='ur5', parameters=None, *, arm=True, arm_parameters=None,
                  namespace='', ready_timeout=60.0, stop_timeout=10.0, ros_args=(),
                  server=True):
    """Run ``arm_sim`` and ``trajectory_server`` as processes for the ``with`` block.

    :param robot: example-robot-data name for both nodes (parameter ``robot``).
    :param parameters: the server's further parameters, ``{name: value}``.
    :param arm: start ``arm_sim`` too (``False``: the server alone, which then waits for
        ``joint_states`` unless ``initial_state`` is ``'home'``).
    :param arm_parameters: ``arm_sim``'s further parameters.
    :param namespace: namespace of both nodes (``''``: the root namespace).
    :param ready_timeout: seconds for the nodes to get ready.
    :param stop_timeout: seconds between SIGINT and SIGKILL at the end.
    :param ros_args: further ``--ros-args`` arguments for both nodes (e.g. remaps).
    :param server: start ``trajectory_server`` (``False``: ``arm_sim`` alone).
    :returns: a context manager giving a :class:`NodeGraph`.
    :raises NodeFailed: a node exited or did not get ready (its output is in the message).
    """
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    server_params = {'robot': robot, **(parameters or {})}
    arm_params = {'robot': robot, **(arm_parameters or {})}
    started = []
    with tempfile.TemporaryDirectory(prefix='cp_ptp_nodes_') as directory:
        def start(name, params):
            command = executable(name) + ['--ros-args', '--params-file',
                                          write_parameters_file(directory, params, name)]
            if namespace:
                command += ['-r', f'__ns:=/{namespace.lstrip("/")}']
            command += list(ros_args)
            process = NodeProcess(name, command, env)
            started.append(process)
            return process

        try:
            server_process = start('trajectory_server', server_params) if server else None
            arm_process = start('arm_sim', arm_params) if arm else None
            graph = NodeGraph(server_process, arm_process, namespace, server_params,
                              arm_params)
            if arm_process is not None:
                arm_process.wait_for_line('joint_states at', timeout=ready_timeout)
            if server_process is not None:
                line = server_process.wait_for_line('ready:', timeout=ready_timeout)
                if arm_process is not None and 'waiting for joint_states' in line:
                    server_process.wait_for_line('ready for requests', timeout=ready_timeout)
            yield graph
        finally:
            for process in reversed(started):
                process.stop(stop_timeout)
