"""trajectory_server start-up: other robots, no joint_states yet, bad parameters."""

import importlib
import os
import pathlib
import shlex
import signal
import struct
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pinocchio as pin
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rig import check_stream, inprocess_rig, LATCHED, process_rig, values_of
from ros_helpers import RosHarness, stamp_ns
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
import yaml

from cp_ptp_planner.ros import conversions
from cp_ptp_planner.ros.setpoint_stream import CPU_LATENCY_DEVICE_ENV
from cp_ptp_planner.ros.stream_process import writer_lock_threads
from cp_ptp_planner.ros.trajectory_server import START_ATTEMPTS, TrajectoryServer
from cp_ptp_planner.testing import running_nodes

pytestmark = [pytest.mark.ros]


@pytest.mark.timeout(90)
def test_panda_starts_and_moves():
    with process_rig(robot='panda') as rig:
        assert len(rig.names) == 7 and rig.robot.tip_frame == 'panda_hand_tcp'
        q0 = rig.q()
        goal = q0 + [0.2, -0.1, 0.0, 0.1, 0.0, 0.1, 0.2]
        result = rig.ptp(goal)
        assert result.level == DiagnosticStatus.OK, result.message
        rig.wait_event(values_of(result)['request_id'], 'finished')
        rig.wait_at(goal)


@pytest.mark.timeout(60)
@pytest.mark.parametrize('rate', [500, 1000])
def test_500_and_1000_hz_streams_are_on_their_grid(rate):
    with process_rig({'sampling_rate': rate}) as rig:
        assert rig.param('sampling_rate') == rate and rig.period_ns == 10**9 // rate
        goal = rig.q() + [0.2, 0.0, -0.2, 0.0, 0.0, 0.3]
        result = rig.ptp(goal)
        rig.wait_event(values_of(result)['request_id'], 'finished')
        rig.wait_at(goal)
        # check_stream: every step between stamps is a whole number of periods.
        skipped = check_stream(rig, goal)
        periods = float(values_of(result)['duration']) * rate
        # The motion starts between two grid points, so it spans floor(periods) or
        # floor(periods) + 1 of them; every one of them is either published or counted.
        assert len(rig.setpoints.messages) + skipped >= np.floor(periods)


@pytest.mark.timeout(60)
def test_requests_before_joint_states_are_rejected_then_home_mode():
    with process_rig(arm=False) as rig:
        result = rig.ptp(rig.robot.home)
        assert result.level == DiagnosticStatus.ERROR
        assert 'no joint_states received yet' in result.message
        response = rig.call(Trigger, 'go_home', Trigger.Request())
        assert not response.success and 'joint_states' in response.message
    with process_rig({'initial_state': 'home'}, arm=False) as rig:
        goal = rig.robot.home + 0.1
        result = rig.ptp(goal)
        assert result.level == DiagnosticStatus.OK, result.message
        rig.wait_event(values_of(result)['request_id'], 'finished')
        last = rig.setpoints.wait_for_message(
            lambda m: np.allclose(m.points[0].positions, goal, rtol=0, atol=1e-12), 10.0)
        assert last is not None and not any(last.points[0].velocities)


@pytest.mark.timeout(60)
def test_invalid_start_parameters_stop_the_node_with_the_reason():
    with RosHarness() as ros:
        with pytest.raises(Exception, match=r'ptp\.velocity_scaling = 0 is out of range'):
            ros.make_node(TrajectoryServer, 'trajectory_server',
                          {'ptp.velocity_scaling': 0.0})
        with pytest.raises(Exception, match='unknown robot'):
            ros.make_node(TrajectoryServer, 'trajectory_server', {'robot': 'r2d2'})


@pytest.mark.timeout(120)
@pytest.mark.parametrize('module, params, reason', [
    ('trajectory_server', ['robot:=r2d2'], "unknown robot 'r2d2'"),
    ('trajectory_server', ['ptp.velocity_scaling:=0.0'],
     'ptp.velocity_scaling = 0 is out of range; allowed: (0, 1]'),
    ('arm_sim', ['robot:=r2d2'], "unknown robot 'r2d2'"),
    # Wrong types: a fraction for an integer, a word for a number.
    ('trajectory_server', ['sampling_rate:=250.5'],
     'parameter sampling_rate must be an integer (a whole number, in Hz), got 250.5'),
    ('trajectory_server', ['ptp.velocity_scaling:=fast'],
     "parameter ptp.velocity_scaling must be a number, got 'fast'"),
    ('arm_sim', ['publish_rate:=fast'], "parameter publish_rate must be a number, got 'fast'"),
    ('arm_sim', ['check_collisions:=maybe'],
     "parameter check_collisions must be true or false, got 'maybe'"),
])
def test_the_executables_refuse_bad_start_parameters_in_one_line(module, params, reason):
    args = [a for p in params for a in ('-p', p)]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run([sys.executable, '-m', f'cp_ptp_planner.ros.{module}',
                           '--ros-args', *args], env=env, capture_output=True, text=True,
                          timeout=100)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    assert '[FATAL]' in out and f'[{module}]: cannot start: ' in out and reason in out, out
    assert 'Traceback' not in out, out
    fatal = [line for line in out.splitlines() if '[FATAL]' in line]
    assert len(fatal) == 1, out


@pytest.mark.timeout(120)
def test_the_server_takes_a_whole_number_double_for_its_integer_sampling_rate():
    # A new user's first try: `-p sampling_rate:=500.0` is 500 Hz (a fraction is refused,
    # above). The node reports it in its ready line; Ctrl-C then ends it with status 0.
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'cp_ptp_planner.ros.trajectory_server', '--ros-args',
         '-r', '__ns:=/whole_number_probe', '-p', 'sampling_rate:=500.0'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if 'ready:' in line or '[FATAL]' in line:
                break
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    out = ''.join(lines) + rest
    assert 'ready:' in out and ', 500 Hz,' in out, out
    assert proc.returncode == 0, out
    # Nor does its streaming process abort on the way out. (A Ctrl-C that lands while the
    # node is still starting may leave rclpy's own "Exception ignored in __del__" lines of
    # half-made rclpy objects; the status is 0 all the same.)
    assert 'terminate called' not in out, out


@pytest.mark.timeout(60)
def test_idle_start_follows_joint_states_when_the_arm_was_moved():
    with process_rig(arm=False) as rig:
        planned = rig.record(JointTrajectory, '/trajectory_server/planned_trajectory',
                             qos=LATCHED)
        states = rig.node.create_publisher(JointState, 'joint_states', 10)
        q_state = {'q': rig.robot.home + 0.05, 'creep': 0.0}

        def publish():
            # 'creep' > 0: each message moves on by that much (an arm still converging).
            q_state['q'] = q_state['q'] + q_state['creep']
            states.publish(conversions.positions_to_joint_state(
                rig.names, rig.node.get_clock().now(), q_state['q']))
        timer = rig.node.create_timer(0.01, publish)
        rig.graph.server.wait_for_line('first joint_states received', timeout=10.0)

        def start_of_motion_to(goal):
            planned.clear()
            result = rig.ptp(goal)
            rig.wait_event(values_of(result)['request_id'], 'finished')
            msg = planned.wait_for_message(
                lambda m: np.allclose(m.points[-1].positions, goal, rtol=0, atol=1e-12), 10.0)
            return np.array(msg.points[0].positions)

        q1 = q_state['q']
        goal = q1 + 0.1
        np.testing.assert_allclose(start_of_motion_to(goal), q1, atol=1e-12)
        # Right after a motion, joint_states away from the last setpoint are taken as lag:
        # the next motion starts at the last setpoint (no jump in the stream).
        q_state['q'] = goal + 0.002
        assert rig.wait_for(lambda: rig.states.last is not None
                            and np.allclose(rig.q(), goal + 0.002), 10.0)
        np.testing.assert_allclose(start_of_motion_to(q1), goal, atol=1e-12)
        # Moved by hand (2 mrad) and settled: the next motion starts where the arm is.
        q_state['q'] = q1 + 0.002
        rig.wait_for(lambda: False, 0.7)
        np.testing.assert_allclose(start_of_motion_to(goal), q1 + 0.002, atol=1e-12)
        # Within 1e-3 rad of the last setpoint: planned from the last setpoint.
        q_state['q'] = goal + 0.0005
        rig.wait_for(lambda: False, 0.7)
        np.testing.assert_allclose(start_of_motion_to(q1), goal, atol=1e-12)
        # 2 mrad away but still moving (1e-5 rad per message, longer than the settle time):
        # a lagging arm, not a moved one, so the motion starts at the last setpoint.
        q_state['q'], q_state['creep'] = q1 + 0.002, 1e-5
        rig.wait_for(lambda: False, 0.7)
        np.testing.assert_allclose(start_of_motion_to(goal), q1, atol=1e-12)
        rig.node.destroy_timer(timer)


@pytest.mark.timeout(120)
def test_lagging_arm_reaches_the_goals_of_back_to_back_requests():
    # A time constant of 1 s: the arm still lags by more than 1e-3 rad about 5 s after a
    # ends, time enough for a loaded test process to send b.
    with process_rig(arm_params={'tracking_time_constant': 1.0}) as rig:
        home = rig.robot.home
        a, b = home + [0.3, 0.0, 0.0, 0.0, 0.0, 0.0], home + [0.0, 0.2, 0.0, 0.0, 0.0, 0.0]
        planned = rig.record(JointTrajectory, '/trajectory_server/planned_trajectory',
                             qos=LATCHED)
        ra = values_of(rig.ptp(a))['request_id']
        rig.wait_event(ra, 'finished')
        # Sent while the arm still lags behind a: planned from the last setpoint (a itself),
        # not from the lagging joint_states.
        assert np.max(np.abs(rig.q() - a)) > 1e-3
        rb = values_of(rig.ptp(b))['request_id']
        msg = planned.wait_for_message(
            lambda m: np.allclose(m.points[-1].positions, b, rtol=0, atol=1e-12), 10.0)
        np.testing.assert_allclose(msg.points[0].positions, a, atol=1e-12)
        rig.wait_event(rb, 'finished')
        rig.wait_at(b, timeout=60.0, tol=1e-6)
        assert all(m.level == DiagnosticStatus.OK for m in rig.status.messages)


# ------------------------------------------------- README and doc/ros_interface.md commands

ROOT = pathlib.Path(__file__).resolve().parents[1]
COMMAND_PREFIXES = ('ros2 topic pub', 'ros2 service call', 'ros2 param set')


def _commands(path):
    """Every ``ros2`` request line of a Markdown page, in order."""
    lines = [line.strip() for line in path.read_text().splitlines()]
    return [line for line in lines if line.startswith(COMMAND_PREFIXES)]


def _readme_commands():
    """The README's tour, then every line of doc/ros_interface.md (server, then arm_sim)."""
    return _commands(ROOT / 'README.md') + _commands(ROOT / 'doc' / 'ros_interface.md')


def _interface(name):
    package, kind, cls = name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), cls)


def _fill(msg, values):
    """Set message fields from YAML values the way ``ros2 topic pub`` does."""
    for name, value in (values or {}).items():
        if name not in msg.get_fields_and_field_types():
            raise AttributeError(f'{type(msg).__name__} has no field {name!r}')
        field_type = msg.get_fields_and_field_types()[name]
        if isinstance(value, dict):
            _fill(getattr(msg, name), value)
        elif isinstance(value, list) and field_type.startswith('sequence<') and '/' in field_type:
            cls = _interface(field_type[len('sequence<'):-1].replace('/', '/msg/'))
            setattr(msg, name, [_fill(cls(), v) for v in value])
        elif isinstance(value, list) and 'double' in field_type:
            setattr(msg, name, [float(v) for v in value])
        elif field_type == 'double' and isinstance(value, int):
            setattr(msg, name, float(value))
        else:
            setattr(msg, name, value)
    return msg


def _parameter_value(text):
    value = yaml.safe_load(text)
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(value))


@pytest.mark.timeout(120)
def test_readme_commands_work_in_order():
    assert len(_commands(ROOT / 'README.md')) == 4   # and `ros2 topic echo`: five lines
    commands = _readme_commands()
    assert len(commands) >= 20
    with process_rig() as rig:
        seen = set()
        for line in commands:
            refused = 'refused' in line
            args = shlex.split(line, comments=True)
            count = len(rig.status.messages)
            if args[1] == 'topic':
                topic, type_name, text = args[4], args[5], args[6]
                msg = _fill(_interface(type_name)(), yaml.safe_load(text))
                pub = rig.node.create_publisher(type(msg), topic, 10)
                assert rig.wait_for(lambda: pub.get_subscription_count() > 0, 10.0), topic
                pub.publish(msg)
                seen.add(topic.rsplit('/', 1)[-1])
                if topic == '/joint_trajectory':
                    # Straight to the arm (not a server request): it gets there.
                    rig.wait_at(np.array(msg.points[-1].positions), timeout=30.0)
                    continue
            elif args[1] == 'service':
                name, type_name = args[3], args[4]
                cls = _interface(type_name)
                request = _fill(cls.Request(), yaml.safe_load(args[5]) if len(args) > 5
                                else None)
                response = rig.call(cls, name, request, timeout=30.0)
                if hasattr(response, 'success'):
                    assert response.success, (line, response.message)
                else:
                    assert len(response.plan.poses) > 2, line
                seen.add(name.rsplit('/', 1)[-1])
            else:
                node, name, value = args[3], args[4], args[5]
                request = SetParameters.Request(parameters=[
                    ParameterMsg(name=name, value=_parameter_value(value))])
                result = rig.call(SetParameters, f'{node}/set_parameters',
                                  request).results[0]
                assert result.successful != refused, (line, result.reason)
                if refused:
                    assert line.split('refused: ')[1].strip('"') == result.reason
                continue
            if args[1] == 'service' and args[3].rsplit('/', 1)[-1] in ('plan_lin', 'hold',
                                                                       'stop', 'reset'):
                continue   # nothing is executed
            # Motion requests: accepted, then finished at the goal before the next line.
            accepted = rig.wait_for(lambda: next(
                (m for m in rig.status.messages[count:]
                 if values_of(m).get('event') in ('accepted', 'rejected')), None), 30.0)
            assert accepted is not None, line
            assert values_of(accepted)['event'] == 'accepted', (line, accepted.message)
            rig.wait_event(values_of(accepted)['request_id'], 'finished', timeout=30.0)
        assert {'ptp', 'ptp_pose', 'lin', 'circ', 'spline', 'go_home', 'plan_lin',
                'move_lin', 'move_ptp_pose', 'hold', 'stop', 'joint_trajectory',
                'reset'} <= seen


def _process_state(pid):
    """``State`` letter of a process from /proc, or ``None`` when it is gone."""
    try:
        with open(f'/proc/{pid}/status', encoding='ascii') as stream:
            fields = dict(line.split(':\t', 1) for line in stream if ':\t' in line)
    except FileNotFoundError:
        return None
    return fields['State'].strip()[0], int(fields['PPid'])


def _thread_scheduling(pid):
    """``{thread name: (policy, priority)}`` of a process's threads (the last one per name)."""
    out = {}
    for tid in os.listdir(f'/proc/{pid}/task'):
        with open(f'/proc/{pid}/task/{tid}/comm', encoding='ascii') as stream:
            name = stream.read().strip()
        out.setdefault(name, set()).add((os.sched_getscheduler(int(tid)),
                                         os.sched_getparam(int(tid)).sched_priority))
    return out


def _may_use_fifo():
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


@pytest.mark.timeout(90)
@pytest.mark.parametrize('priority', [0, 40])
def test_the_streaming_process_runs_at_stream_priority_and_says_so(priority):
    if priority and not _may_use_fifo():
        pytest.skip('this machine refuses SCHED_FIFO to the tests (no CAP_SYS_NICE)')
    with running_nodes(arm=False, parameters={'stream_priority': priority,
                                              'sampling_rate': 500}) as graph:
        line = graph.server.wait_for_line('ready:', timeout=60)
        pid = int(line.split('streaming process ', 1)[1].split()[0])
        threads = _thread_scheduling(pid)
        if priority:
            assert f'streaming process {pid} (SCHED_FIFO {priority})' in line, line
            assert f'its producer thread (SCHED_FIFO {priority})' in line, line
            # The loop at the priority; the DDS threads that take the publisher's lock (the
            # event thread, the shared-memory receive threads) one below it, the other DDS
            # threads at normal scheduling.
            assert (os.sched_getscheduler(pid), os.sched_getparam(pid).sched_priority) == \
                (os.SCHED_FIFO, priority)
            lock_takers = {name for _, name in writer_lock_threads(pid)}
            assert any(name.startswith('dds.ev.') for name in lock_takers), threads
            assert any(name.startswith('dds.shm.') for name in lock_takers), threads
            for name in lock_takers:
                assert set(threads[name]) == {(os.SCHED_FIFO, priority - 1)}, threads
            others = {v for name, values in threads.items()
                      if name.startswith('dds.') and name not in lock_takers for v in values}
            assert others == {(os.SCHED_OTHER, 0)}, threads
        else:
            assert f'streaming process {pid} (normal scheduling)' in line, line
            assert 'its producer thread (normal scheduling)' in line, line
            assert all(v[0] == os.SCHED_OTHER for values in threads.values()
                       for v in values), threads
        assert 'SCHED_FIFO refused' not in graph.server.output


def _open_on(pid, path):
    """How many file descriptors of process ``pid`` are open on ``path``."""
    count = 0
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            count += os.readlink(f'/proc/{pid}/fd/{fd}') == path
        except OSError:
            pass        # closed meanwhile
    return count


@pytest.mark.timeout(120)
@pytest.mark.parametrize('stream_process', [True, False])
def test_the_cpu_latency_request_is_held_only_while_the_stream_moves(
        tmp_path, monkeypatch, stream_process):
    # A regular file stands in for /dev/cpu_dma_latency: who holds it open, and what was
    # written, are what the kernel would act on.
    device = tmp_path / 'cpu_dma_latency'
    device.write_bytes(b'')
    path = str(device)
    monkeypatch.setenv(CPU_LATENCY_DEVICE_ENV, path)
    with process_rig({'stream_cpu_latency': 0, 'sampling_rate': 500,
                      'stream_process': stream_process}) as rig:
        line = rig.graph.server.wait_for_line('ready:', timeout=60)
        assert ', CPU latency request 0 us while streaming' in line, line
        if stream_process:
            holder = int(line.split('streaming process ', 1)[1].split()[0])
        else:
            assert 'streaming from a thread' in line, line
            holder = rig.graph.server.process.pid
        assert _open_on(holder, path) == 0          # nothing moves: no request
        goal = rig.q() + [0.3, 0.0, -0.2, 0.0, 0.0, 0.3]
        result = rig.ptp(goal, times=[2.0])
        rid = values_of(result)['request_id']
        rig.wait_event(rid, 'started')
        assert rig.wait_for(lambda: _open_on(holder, path) == 1, 5.0)
        assert device.read_bytes() == struct.pack('=i', 0)
        if stream_process:                          # the streaming process's, not the server's
            assert _open_on(rig.graph.server.process.pid, path) == 0
        rig.wait_event(rid, 'finished')
        # Idle again (after the last setpoint and the warm time): released.
        assert rig.wait_for(lambda: _open_on(holder, path) == 0, 5.0)
        rig.wait_at(goal)
        assert 'stream_cpu_latency' not in rig.graph.server.output    # no WARN


@pytest.mark.timeout(120)
@pytest.mark.parametrize('stream_process', [True, False])
def test_a_refused_cpu_latency_request_is_one_warn_with_what_would_work(
        tmp_path, monkeypatch, stream_process):
    missing = str(tmp_path / 'no' / 'cpu_dma_latency')
    monkeypatch.setenv(CPU_LATENCY_DEVICE_ENV, missing)
    with process_rig({'stream_cpu_latency': 20, 'stream_process': stream_process}) as rig:
        line = rig.graph.server.wait_for_line('ready:', timeout=60)
        assert 'CPU latency request' not in line, line
        goal = rig.q() + [0.1, 0.0, 0.0, 0.0, 0.0, 0.1]
        result = rig.ptp(goal)
        rig.wait_event(values_of(result)['request_id'], 'finished')
        rig.wait_at(goal)       # the stream runs without the request
        warns = [text for text in rig.graph.server.output.splitlines()
                 if 'stream_cpu_latency' in text]
    assert len(warns) == 1, warns
    assert (f'stream_cpu_latency 20: cannot open {missing} (No such file or directory); '
            'the stream runs without a CPU latency request') in warns[0]
    assert 'set stream_cpu_latency -1 to skip the attempt' in warns[0]
    assert '[WARN]' in warns[0]


# A server whose SCHED_FIFO requests are refused (os.sched_setscheduler replaced: a machine
# without CAP_SYS_NICE), in a Python process of its own: what it logs is that process's
# stderr, whatever rclpy's logging in the test process went through before.
_REFUSED_SERVER = '''
import json
import os
import sys

import rclpy
from rclpy.parameter import Parameter

from cp_ptp_planner.ros.trajectory_server import TrajectoryServer

refused = json.loads(sys.argv[1])       # the priorities refused; null: every one
params = json.loads(sys.argv[2])
asked, real = [], os.sched_setscheduler


def refusing(tid, policy, param):
    asked.append(param.sched_priority)
    if refused is None or param.sched_priority in refused:
        raise PermissionError(1, 'Operation not permitted')
    return real(tid, policy, param)


os.sched_setscheduler = refusing
rclpy.init(args=[])
server = TrajectoryServer(node_name='trajectory_server', use_global_arguments=False,
                          parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
result = {'realtime': server._stream.realtime, 'scheduling': server._stream_scheduling(),
          'asked': asked}
server.destroy_node()
rclpy.shutdown()
print(json.dumps(result), flush=True)
'''


def _refused_server(refused, params):
    """Start and stop a server in its own process with ``refused`` priorities refused.

    :returns: ``(result, stderr)``: the server's stream flags and the priorities asked
        for (``realtime``, ``scheduling``, ``asked``), and what it logged.
    """
    import json
    env = dict(os.environ, RCUTILS_LOGGING_BUFFERED_STREAM='0')
    done = subprocess.run([sys.executable, '-c', _REFUSED_SERVER, json.dumps(refused),
                           json.dumps(params)], capture_output=True, text=True, timeout=90,
                          env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


@pytest.mark.timeout(120)
def test_a_refused_stream_priority_is_one_warn_with_what_would_work():
    # A machine without CAP_SYS_NICE: every SCHED_FIFO request of the process fails.
    result, err = _refused_server(None, {'stream_process': False, 'stream_priority': 45,
                                         'request_priority': 10})
    assert not result['realtime']
    # Wording the scheduling (the ready line's text) logs nothing more.
    assert result['scheduling'] == 'normal scheduling'
    warns = [line for line in err.splitlines() if 'SCHED_FIFO refused' in line]
    assert len(warns) == 1, err
    assert 'stream_priority 45: SCHED_FIFO refused (Operation not permitted)' in warns[0]
    assert 'ulimit -r' in warns[0] and 'set stream_priority 0' in warns[0]
    assert 'streaming from a thread (normal scheduling)' in err, err
    # The request thread was refused for the same cause: said in the same line.
    assert 'requests are planned at normal priority too (request_priority 10)' in warns[0]
    assert 'requests planned at normal scheduling' in err, err


@pytest.mark.timeout(120)
def test_a_refused_request_priority_alone_is_one_warn():
    # The stream's SCHED_FIFO granted (or refused by the machine itself), the request
    # thread's refused: one WARN that names request_priority, capped below the stream's.
    result, err = _refused_server([29], {'stream_process': False, 'stream_priority': 30,
                                         'request_priority': 40})
    asked = result['asked']
    assert 29 in asked and 40 not in asked      # capped below the stream's priority
    warns = [line for line in err.splitlines() if 'SCHED_FIFO refused' in line]
    assert len(warns) == 1, err
    if result['realtime']:
        assert 'request_priority 29: SCHED_FIFO refused (Operation not permitted)' in warns[0]
        assert 'ulimit -r' in warns[0] and 'set request_priority 0' in warns[0]
    else:
        assert 'requests are planned at normal priority too (request_priority 29)' in warns[0]
    assert 'requests planned at normal scheduling' in err, err


@pytest.mark.timeout(90)
def test_the_streaming_process_dies_with_the_server():
    with running_nodes(arm=False) as graph:
        line = graph.server.wait_for_line('ready:', timeout=60)
        assert 'streaming process ' in line, line
        pid = int(line.split('streaming process ', 1)[1].split()[0])
        server = graph.server.process
        assert _process_state(pid) is not None and _process_state(pid)[1] == server.pid
        server.send_signal(signal.SIGKILL)
        server.wait(timeout=30)
        gone = False
        for _ in range(300):
            state = _process_state(pid)
            gone = state is None or state[0] in 'ZX'   # a zombie has ended already
            if gone:
                break
            time.sleep(0.1)
        assert gone, f'the streaming process {pid} outlived the server: {state}'


@pytest.mark.timeout(60)
def test_stream_process_false_streams_from_a_thread():
    with process_rig({'stream_process': False, 'sampling_rate': 500}) as rig:
        line = rig.graph.server.wait_for_line('ready:', timeout=10)
        assert 'streaming from a thread' in line, line
        goal = rig.q() + [0.1, 0.0, -0.1, 0.0, 0.0, 0.1]
        result = rig.ptp(goal)
        rig.wait_event(values_of(result)['request_id'], 'finished')
        rig.wait_at(goal)
        check_stream(rig, goal)


@pytest.mark.timeout(90)
@pytest.mark.parametrize('stream_process', [True, False])
def test_a_motion_sent_right_after_start_up_loses_no_setpoint(stream_process):
    # The recorder subscribes while the nodes start; the PTP goes out as soon as the
    # server's request topic is matched. Every grid point from the start stamp to the end
    # stamp reaches the recorder or is counted in missed_periods: none is lost to a
    # publisher that had not matched the recorder yet.
    with process_rig({'sampling_rate': 1000, 'stream_process': stream_process}) as rig:
        _, first, finished, stamps = _small_ptp(rig)
        assert stamps[0] >= first and np.all((stamps - first) % rig.period_ns == 0)
        # The goal comes with the first grid point at or after the end (later if late).
        assert stamps[-1] >= _stamp_ns(finished['stamp'])
        grid_points = (stamps[-1] - first) // rig.period_ns + 1
        assert len(stamps) + int(finished['missed_periods']) == grid_points, (
            f'{grid_points} grid points, {len(stamps)} setpoints received, '
            f'{finished["missed_periods"]} counted missed; first received '
            f'{(stamps[0] - first) // rig.period_ns} periods after the start')


def _stamp_ns(text):
    """Nanoseconds of a status ``stamp`` value."""
    sec, nanosec = conversions.stamp_from_text(text)
    return sec * 1_000_000_000 + nanosec


def _small_ptp(rig):
    """Move the arm by a small PTP and check its stream (``check_stream``).

    :returns: ``(start configuration, start stamp ns, values of the finished event,
        stamps of the setpoints received, ns)``.
    """
    q0 = rig.q()
    goal = q0 + [0.1, 0.0, -0.1, 0.0, 0.0, 0.1]
    result = rig.ptp(goal)
    assert result.level == DiagnosticStatus.OK, result.message
    rid = values_of(result)['request_id']
    started = _stamp_ns(rig.wait_event(rid, 'started')['stamp'])
    finished = rig.wait_event(rid, 'finished')
    rig.wait_at(goal)
    check_stream(rig, goal)
    return q0, started, finished, np.array([stamp_ns(m) for m in rig.setpoints.messages],
                                           dtype=np.int64)


@pytest.mark.timeout(120)
def test_a_subscriber_that_can_never_match_is_named_once_and_not_waited_for():
    # A transient_local subscription never matches the volatile setpoint publisher: the
    # server names it once and does not make every motion wait for it (formerly each one
    # waited the whole match timeout and then logged that the process matched 1 of 2).
    with process_rig({'sampling_rate': 250}) as rig:
        rig.node.create_subscription(JointTrajectory, 'joint_trajectory', lambda m: None,
                                     LATCHED)
        q0 = rig.q()
        goals = [q0 + [0.05, 0.0, -0.05, 0.0, 0.0, 0.05], q0]
        for i in range(8):
            result = rig.ptp(goals[i % 2])
            rig.wait_event(values_of(result)['request_id'], 'finished')
            if 'ask for transient_local' in rig.graph.server.output:
                break
        else:
            pytest.fail('the server never named the transient_local subscription:\n'
                        + rig.graph.server.output)
        for i in range(3):
            result = rig.ptp(goals[(i + 1) % 2])
            rig.wait_event(values_of(result)['request_id'], 'finished')
        rig.wait_at(goals[1])
        output = rig.graph.server.output
        named = [line for line in output.splitlines() if 'ask for transient_local' in line]
        assert len(named) == 1 and 'motion_client' in named[0], output
        assert 'subscriptions of' not in output, output


@pytest.mark.timeout(90)
def test_a_stop_while_the_producer_lags_never_hands_it_a_later_state():
    # Streaming process, its producer (the server's stream thread) stalled for a while: the
    # stop acts one horizon ahead of the node clock, beyond what the producer produced. The
    # grid points before it are produced first (by the stop), so every setpoint written
    # while moving is the state of its own grid point (formerly the stalled producer got
    # the state at the stop's time for each of them: the stream skipped to it).
    with inprocess_rig({'stream_process': True, 'sampling_rate': 250,
                        'ptp.velocity_scaling': 0.1}) as rig:
        server = rig.server
        assert server.stream_process is not None
        produced = []
        produce = server._produce

        def recording(k):
            out = produce(k)
            produced.append((k, out[0]))
            return out
        server._produce = recording
        goal = rig.q() + [0.8, 0.0, -0.8, 0.0, 0.0, 0.8]
        result = rig.ptp(goal)
        rid = values_of(result)['request_id']
        rig.wait_event(rid, 'started')
        rig.wait_for(lambda: np.max(np.abs(rig.q() - goal)) < 0.75, 10.0)
        gate = threading.Event()
        step = server._stream._step

        def stalled(k, last):
            gate.wait(10.0)
            return step(k, last)
        server._stream._step = stalled
        time.sleep(0.2)                     # the producer falls behind the node clock
        assert rig.stop().success
        gate.set()
        rig.wait_event(rid, 'stopped')
        first = next(i for i, (_, k_out) in enumerate(produced) if k_out is not None)
        moving = [(k, k_out) for k, k_out in produced[first + 1:] if k_out is not None]
        assert moving and all(k == k_out for k, k_out in moving), \
            [(k, k_out) for k, k_out in moving if k != k_out]
        rig.wait_for(lambda: server.is_idle, 10.0)


def _sleep_until_node_ns(server, ns):
    while server.get_clock().now().nanoseconds < ns:
        time.sleep(0.0002)


@pytest.mark.timeout(90)
@pytest.mark.parametrize('preempted', ['before_the_attempt', 'before_the_write',
                                       'after_the_write'])
def test_a_start_from_rest_preempted_before_its_first_slot_starts_later(preempted):
    # Streaming process, a PTP from rest: the server thread is held up within the first
    # attempt, after the start was chosen. Before the attempt's produce, or before the first
    # slot's write, until the streaming process passed that slot: the attempt is undone and
    # the motion starts later. After the write, to within the process's read: the process
    # publishes the slot and the start stands. Either way the first setpoint received is
    # the motion's first (the start pose at the started stamp) and no grid point is lost.
    with inprocess_rig({'stream_process': True, 'sampling_rate': 250}) as rig:
        server = rig.server
        assert server.stream_process is not None
        period_ns = server.period_ns
        grid = server.grid
        attempts, stood = [], []
        first_slot_in_time = server._first_slot_in_time
        produce = server._produce

        def attempt(ex, snapshot, t_start):
            attempts.append(grid.index_of(t_start))
            if preempted == 'before_the_attempt' and len(attempts) == 1:
                _sleep_until_node_ns(server, grid.stamp_ns(attempts[0]) + period_ns // 2)
            stood.append(first_slot_in_time(ex, snapshot, t_start))
            return stood[-1]

        def held_up(k):
            late = len(attempts) == 1 and k == attempts[0]
            if late and preempted == 'before_the_write':
                ring = server.stream_process.ring
                while ring.handled is None or ring.handled < k:
                    time.sleep(0.0002)      # until the process passed the slot
            out = produce(k)
            if late and preempted == 'after_the_write':
                _sleep_until_node_ns(server, grid.read_from_ns(k) + period_ns // 8)
            return out
        server._first_slot_in_time = attempt
        server._produce = held_up
        rig.setpoints.clear()
        q0, started, finished, stamps = _small_ptp(rig)
        # More attempts fail when a submit outlasts the lead (a loaded machine); after
        # START_ATTEMPTS the motion starts one horizon ahead.
        assert all(b > a for a, b in zip(attempts, attempts[1:]))
        assert stood[:-1] == [False] * (len(stood) - 1) and len(stood) <= START_ATTEMPTS
        if stood[-1]:
            assert started == grid.stamp_ns(attempts[-1])
        else:
            assert len(stood) == START_ATTEMPTS and started > grid.stamp_ns(attempts[-1])
        if preempted != 'after_the_write':
            assert not stood[0]
        assert stamps[0] == started, (stamps[0] - started) / period_ns
        np.testing.assert_allclose(rig.setpoints.messages[0].points[0].positions, q0,
                                   atol=1e-12)
        grid_points = (stamps[-1] - started) // period_ns + 1
        assert len(stamps) + int(finished['missed_periods']) == grid_points
        rig.wait_for(lambda: server.is_idle, 10.0)


@pytest.mark.timeout(90)
def test_after_a_hand_over_at_rest_the_request_thread_waits_for_the_first_setpoint():
    # The advance run's tail and the plan's topics come after the streaming process handled
    # the motion's first grid point, not in the milliseconds before it publishes it.
    with inprocess_rig({'stream_process': True, 'sampling_rate': 250}) as rig:
        server = rig.server
        ring = server.stream_process.ring
        # A start 15 ms ahead (within the 20 ms horizon), so that what follows the hand-over
        # would come well before the first setpoint.
        server._start_lead_ns = 15_000_000
        seen = []
        for name in ('_running_tail', '_publish_plan'):
            real = getattr(server, name)

            def recording(*args, real=real, name=name, **kwargs):
                seen.append((name, ring.handled))
                return real(*args, **kwargs)
            setattr(server, name, recording)
        rig.setpoints.clear()
        _, started, _, stamps = _small_ptp(rig)
        k0 = server.grid.index_of(server.grid.seconds(started))
        assert stamps[0] == started
        assert [name for name, _ in seen] == ['_running_tail', '_publish_plan']
        assert all(handled is not None and handled >= k0 for _, handled in seen), (seen, k0)
        rig.wait_for(lambda: server.is_idle, 10.0)


@pytest.mark.timeout(90)
def test_a_lin_at_1_khz_streams_interpolated_setpoints_on_its_line():
    """IK at 250 Hz, quintic between: every setpoint on the wire within 1e-6 m of the line."""
    with process_rig({'sampling_rate': 1000}) as rig:
        q0 = rig.q()
        start = rig.tcp(q0)
        goal = pin.SE3(start.rotation, start.translation + [0.05, 0.1, -0.05])
        rig.setpoints.clear()
        result = rig.lin(goal)
        values = values_of(result)
        assert result.level == DiagnosticStatus.OK, result.message
        assert float(values['ik_rate']) == 250.0
        end = rig.wait_event(values['request_id'], 'finished')
        q_goal = np.array([float(x) for x in end['position'].strip('[]').split(',')])
        rig.wait_at(q_goal)
        assert rig.tcp(q_goal).isApprox(goal, 1e-6)
        check_stream(rig, q_goal)
        q = np.array([m.points[0].positions for m in rig.setpoints.messages])
        P, R = rig.robot.fk_batch(q)
        a, b = start.translation, goal.translation
        u = np.clip((P - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        assert np.linalg.norm(P - (a + u[:, None] * (b - a)), axis=1).max() <= 1e-6
        assert max(np.linalg.norm(pin.log3(start.rotation.T @ r)) for r in R) <= 1e-6
        assert np.linalg.norm(P[-1] - b) <= 1e-6
