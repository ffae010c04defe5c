"""arm_sim's checks of a step's queued setpoints together, and its self-collision certificate.

A publication step takes every queued setpoint (4 at a 1 kHz stream) and checks the run of
them at once (``ArmSim._accept_setpoints``, one compiled kernel), with a distance
certificate kept from step to step standing in for most collision checks. These tests hold
that to the one-by-one path (``ArmSim._take_trajectory``, which the batch leaves every
flagged setpoint to) and to ``CollisionScene.in_collision`` at every configuration.
"""

import itertools
import math

from diagnostic_msgs.msg import DiagnosticStatus
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from ros_helpers import assert_same_joint_states, BytesRecorder, RosHarness, SteppedClock
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cp_ptp_planner.core.collision import CERTIFICATE_RESERVE
from cp_ptp_planner.ros import conversions
from cp_ptp_planner.ros.arm_sim import _NO_CERTIFICATE, ArmSim, setpoint_checks

pytestmark = pytest.mark.ros

_COUNTER = itertools.count()
T0 = 1_798_000_000.0


@pytest.fixture(scope='module')
def ros():
    with RosHarness() as harness:
        yield harness


class _Statuses:
    """Stands in for ``~/status``: keeps ``(level, message)`` of what the node reports."""

    def __init__(self):
        self.sent = []

    def publish(self, msg):
        self.sent.append((msg.level, msg.message))


def _arm(ros, robot, check_collisions=True):
    node = ros.make_node(ArmSim, 'arm_sim', {'robot': robot,
                                             'check_collisions': check_collisions},
                         namespace=f'/arm_batch_{next(_COUNTER)}')
    node.timer.cancel()
    node.status_pub = _Statuses()
    return node


def _reset(node, q=None):
    """Home (or ``q``), no fault, no previous setpoint, no certificate."""
    with node.state_lock:
        node.fault = None
        node.ignored_messages = 0
        node._trajectory = node._last_setpoint = node._command_velocity = None
        node._command = np.asarray(node.robot.home if q is None else q, dtype=float).copy()
        node.position = node._command.copy()
        node._certificate, node._certified, node._plain_checks = None, 0, 0
        node.status_pub.sent.clear()


def _setpoint(names, q, stamp, qd=None):
    msg = JointTrajectory(joint_names=list(names))
    if stamp is not None:
        msg.header.stamp = conversions.seconds_to_time(stamp)
    msg.points.append(JointTrajectoryPoint(positions=[float(v) for v in q],
                                           velocities=[] if qd is None else
                                           [float(v) for v in qd]))
    return serialize_message(msg)


def _state(node):
    last = node._last_setpoint
    return (node.fault, node.ignored_messages, list(node.status_pub.sent),
            node._command.tobytes(),
            None if node._command_velocity is None else node._command_velocity.tobytes(),
            None if last is None else (last[0].tobytes(), last[1]))


@pytest.fixture(scope='module')
def ur5_pair(ros):
    return _arm(ros, 'ur5'), _arm(ros, 'ur5')


# kinds of setpoints in a drawn sequence: what each does to the previous accepted one
_KINDS = ['ok', 'ok', 'ok', 'ok', 'velocity', 'zero stamp', 'old stamp', 'upper', 'lower',
          'fast', 'fast velocity', 'nan', 'nan velocity', 'other order', 'fold']


@settings(max_examples=60, deadline=None)
@given(kinds=st.lists(st.sampled_from(_KINDS), min_size=1, max_size=12),
       cut=st.integers(1, 12), seed=st.integers(0, 2**31 - 1))
def test_a_step_s_batch_gives_what_one_message_at_a_time_gives(ur5_pair, kinds, cut, seed):
    # The same messages to two arms: one takes them as a publication step does (the runs
    # of setpoints checked together), the other one by one (today's path for each). Same
    # fault (which setpoint, the message), the same statuses and ignored count, the same
    # command, velocity and last setpoint to the bit; the messages after a fault ignored.
    batch, single = ur5_pair
    rng = np.random.default_rng(seed)
    names = batch.joint_names
    home = np.asarray(batch.robot.home)
    limit = batch.max_velocity
    q, t = home.copy(), T0
    messages = []
    for kind in kinds:
        t += 1e-3
        step = rng.uniform(-0.5, 0.5, 6) * limit * 1e-3       # half the velocity limit
        q = q + step
        stamp, qd, sent = t, None, q.copy()
        if kind == 'velocity':
            qd = rng.uniform(-0.9, 0.9, 6) * limit
        elif kind == 'zero stamp':
            stamp = 0.0
        elif kind == 'old stamp':
            stamp = t - 0.5
        elif kind == 'upper':
            sent[2] = batch.upper[2] + 1e-6
        elif kind == 'lower':
            sent[0] = batch.lower[0] - 1e-3
        elif kind == 'fast':
            sent[1] += 3.0 * limit[1] * 1e-3
        elif kind == 'fast velocity':
            qd = np.zeros(6)
            qd[4] = -1.5 * limit[4]
        elif kind == 'nan':
            sent[3] = math.nan
        elif kind == 'nan velocity':
            qd = np.zeros(6)
            qd[5] = math.inf
        elif kind == 'fold':
            sent[2] = math.pi - 0.05          # the forearm in the upper arm
        if kind == 'other order':
            messages.append(_setpoint(names[::-1], sent[::-1], stamp))
        else:
            messages.append(_setpoint(names, sent, stamp, qd))
    received = [T0 + 1e-3 * (k + 1) + 2e-4 for k in range(len(messages))]
    for node in (batch, single):
        _reset(node)
    with batch.state_lock:
        # one step takes the first `cut`, the next step the rest
        batch._take_messages(list(zip(messages[:cut], received[:cut])))
        if messages[cut:]:
            batch._take_messages(list(zip(messages[cut:], received[cut:])))
    with single.state_lock:
        for data, r in zip(messages, received):
            single._take_trajectory(data, r)
    assert _state(batch) == _state(single), kinds


def test_the_kernel_s_guards_one_at_a_time(ur5_pair):
    # Each guard of setpoint_checks on its own, against hand-computed verdicts: the step
    # uses the stamp difference only when the stamps increase (else the period), the
    # first setpoint's step is against the reference.
    node = ur5_pair[0]
    lower, upper = node._lower_limit, node._upper_limit
    limit = node._velocity_limits()
    period = 1.0 / node.publish_rate
    home = np.asarray(node.robot.home, dtype=float)

    def run(qs, stamps, qds=None, previous=home, previous_stamp=T0):
        qs = np.ascontiguousarray(qs, dtype=float)
        given = np.array([qd is not None for qd in qds]) if qds is not None else \
            np.zeros(len(qs), dtype=bool)
        qd_rows = qs if qds is None else np.array(
            [q if qd is None else qd for q, qd in zip(qs, qds)], dtype=float)
        return setpoint_checks(qs, qd_rows, given, np.asarray(stamps, dtype=float),
                               np.asarray(previous, dtype=float), previous_stamp, period,
                               lower, upper, limit, *_NO_CERTIFICATE)

    v = limit[0]
    a = home + np.array([0.9 * v * 1e-3, 0, 0, 0, 0, 0])
    b = a + np.array([0.9 * v * 1e-3, 0, 0, 0, 0, 0])
    assert run([a, b], [T0 + 1e-3, T0 + 2e-3]) == (2, 0)
    # b 1.1 limits after a over 1 ms: flagged at 1
    c = a + np.array([1.1 * v * 1e-3, 0, 0, 0, 0, 0])
    assert run([a, c], [T0 + 1e-3, T0 + 2e-3]) == (1, 0)
    # the same step over 2 ms passes; over a non-increasing stamp it must fit a period
    assert run([a, c], [T0 + 1e-3, T0 + 3e-3]) == (2, 0)
    assert run([a, c], [T0 + 1e-3, T0 + 1e-3]) == (2, 0)      # 1.1 v ms < v * 4 ms
    far = a + np.array([1.1 * v * period, 0, 0, 0, 0, 0])
    assert run([a, far], [T0 + 1e-3, T0 + 0.5e-3]) == (1, 0)
    # the first against the reference (and its stamp)
    assert run([c], [T0 + 1e-3], previous=a, previous_stamp=T0) == (0, 0)
    assert run([c], [T0 + 1e-3], previous=a, previous_stamp=math.inf) == (1, 0)
    # limits (with their tolerance), NaN, given velocities
    over = a.copy()
    over[2] = node.upper[2] + 2e-9
    at = a.copy()
    at[2] = node.upper[2]
    far_stamps = [T0 + 10.0, T0 + 20.0]
    assert run([at, over], far_stamps, previous=at) == (1, 0)
    under = at.copy()
    under[5] = node.lower[5] - 2e-9
    assert run([at, under], far_stamps, previous=at) == (1, 0)
    nan = at.copy()
    nan[3] = math.nan
    assert run([at, nan], far_stamps, previous=at) == (1, 0)
    fast = np.zeros(6)
    fast[1] = limit[1] * 1.0001
    slow = np.zeros(6)
    slow[1] = limit[1] * 0.9999
    assert run([at, at], far_stamps, [slow, fast], previous=at) == (1, 0)
    assert run([at, at], far_stamps, [None, np.full(6, math.nan)], previous=at) == (1, 0)
    assert run([at, at], far_stamps, [slow, None], previous=at) == (2, 0)


# ------------------------------------------------------------------ the certificate


@pytest.fixture(scope='module', params=['ur5', 'panda'])
def arm(request, ros):
    return _arm(ros, request.param)


def _walk(node, rng, steps, into):
    """A straight joint-space walk from a free start, ``steps`` long.

    To a goal in self-collision when ``into`` (drawn until one is: a random configuration
    of the UR5 is in collision about one time in six, of the Panda one in 26), else to a
    random goal.
    """
    scene = node._collision_scene
    lower, upper = node.lower, node.upper
    while True:
        start = rng.uniform(lower, upper)
        if not scene.in_collision(start):
            break
    for _ in range(5000):
        goal = rng.uniform(lower, upper)
        if not into or scene.in_collision(goal):
            break
    else:
        raise AssertionError('no configuration in self-collision found in 5000 draws')
    u = np.linspace(0.0, 1.0, steps)[:, None]
    return start, start + (goal - start) * u


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), steps=st.integers(20, 3000),
       chunk=st.integers(1, 8), into=st.booleans())
def test_the_certificate_never_passes_a_configuration_in_collision(arm, seed, steps, chunk,
                                                                   into):
    # Walks of setpoints (slow enough for the velocity guard: stamps 1 s apart), into
    # self-collision or to a random goal, taken `chunk` a step: the batch accepts exactly
    # the setpoints before the first one in_collision finds in contact.
    rng = np.random.default_rng(seed)
    start, walk = _walk(arm, rng, steps, into)
    scene = arm._collision_scene
    expected = next((k for k, q in enumerate(walk) if scene.in_collision(q)), steps)
    assert expected < steps or not into
    _reset(arm, start)
    accepted = 0
    with arm.state_lock:
        for k in range(0, steps, chunk):
            rows = walk[k:k + chunk]
            setpoints = [(T0 + k + i + 1.0, q, None) for i, q in enumerate(rows)]
            got = arm._accept_setpoints(setpoints, [0.0] * len(rows))
            accepted += got
            if got < len(rows):
                break
    assert accepted == expected, (accepted, expected)
    if accepted:
        np.testing.assert_array_equal(arm._command, walk[accepted - 1])


def test_the_certificate_covers_only_what_the_lever_bound_proves(arm):
    # Around free configurations, points at random distances in random directions: every
    # one the certificate covers is free of contact with a distance left (what the bound
    # promises: the pair distances shrank by at most the lever bound); and the bound is
    # not vacuous (it covers small moves, not large ones).
    scene = arm._collision_scene
    rng = np.random.default_rng(7)
    covered_any = refused_any = 0
    n = len(arm.joint_names)
    for _ in range(40):
        q_ref = rng.uniform(arm.lower, arm.upper)
        certificate = scene.certificate(q_ref)
        if certificate is None:
            assert scene.distance(q_ref, 'self') <= CERTIFICATE_RESERVE + 1e-9
            continue
        q_cert, margins, levers = certificate
        np.testing.assert_array_equal(q_cert, q_ref)
        # (coal's GJK starts from its last guess: distances agree to about 1e-6 m, far
        # inside the reserve)
        np.testing.assert_allclose(margins, scene.pair_distances(q_ref) - CERTIFICATE_RESERVE,
                                   rtol=0.0, atol=1e-5)
        for scale in (1e-3, 1e-2, 0.05, 0.2, 1.0):
            qs = q_ref + rng.normal(size=(8, n)) * scale
            zero = np.zeros(n)
            for q in qs:
                passed, covered = setpoint_checks(
                    q[None, :].copy(), q[None, :].copy(), np.zeros(1, dtype=bool),
                    np.array([1.0]), zero, 0.0, 1.0, np.full(n, -np.inf), np.full(n, np.inf),
                    np.full(n, np.inf), levers, q_cert, margins)
                assert passed == 1
                bound = levers @ np.abs(q - q_ref)
                assert covered == int(np.all(bound < margins))
                if covered:
                    covered_any += 1
                    assert not scene.in_collision(q)
                    assert np.all(scene.pair_distances(q) > margins + CERTIFICATE_RESERVE
                                  - bound - 1e-5)
                else:
                    refused_any += 1
    assert covered_any > 20 and refused_any > 20, (covered_any, refused_any)


def test_a_1khz_motion_needs_few_distance_computations(ros):
    # A smooth 1 kHz motion far from contact, 4 setpoints a step: one certificate covers
    # hundreds of setpoints; no plain collision check is needed.
    node = _arm(ros, 'ur5')
    _reset(node)
    scene = node._collision_scene
    counts = {'distances': 0, 'collisions': 0}
    distances, collisions = scene.pair_distances, scene.in_collision

    def counted_distances(q):
        counts['distances'] += 1
        return distances(q)

    def counted_collisions(q):
        counts['collisions'] += 1
        return collisions(q)
    scene.pair_distances, scene.in_collision = counted_distances, counted_collisions
    home = np.asarray(node.robot.home)
    t = np.arange(1, 2001) * 1e-3
    walk = home + 0.2 * np.sin(2 * np.pi * 0.25 * t)[:, None] * np.ones(6)
    with node.state_lock:
        for k in range(0, 2000, 4):
            setpoints = [(T0 + t[i], walk[i], None) for i in range(k, k + 4)]
            assert node._accept_setpoints(setpoints, [0.0] * 4) == 4
    assert node.fault is None
    assert counts['collisions'] == 0 and 1 <= counts['distances'] <= 40, counts
    np.testing.assert_array_equal(node._command, walk[-1])


def test_a_setpoint_in_self_collision_faults_with_today_s_message(ros):
    # Through the step's path: the setpoints before the folded one accepted, the fault
    # names the pair (as the one-by-one check does), the ones after it ignored.
    node = _arm(ros, 'ur5')
    _reset(node)
    names, home = node.joint_names, np.asarray(node.robot.home)
    folded = home.copy()
    folded[2] = math.pi - 0.05
    assert node._collision_scene.in_collision(folded)
    ok = home.copy()
    ok[0] += 1e-3
    messages = [(_setpoint(names, ok, T0 + 0.001), T0), (_setpoint(names, folded, T0 + 10.0),
                                                         T0),
                (_setpoint(names, ok, T0 + 10.001), T0)]
    with node.state_lock:
        node._take_messages(messages)
    pair = node._collision_scene.collisions(folded)[0]
    assert node.fault == f"setpoint: links '{pair[0]}' and '{pair[1]}' would collide " \
        '(self-collision)'
    assert node.ignored_messages == 1
    np.testing.assert_array_equal(node._last_setpoint[0], ok)
    levels = [level for level, _ in node.status_pub.sent]
    assert levels == [DiagnosticStatus.ERROR]


# ------------------------------------------------------------------ joint_states bytes


@pytest.mark.parametrize('robot', ['ur5', 'panda'])
def test_joint_states_written_into_bytes_equal_the_filled_message(ros, robot, monkeypatch):
    # The moving step writes the stamp, positions and velocities into the serialized
    # template; the same steps with the template switched off fill and publish the
    # message. Every message the same, field for field and bit for bit (NaN-free random
    # values, negative zero, a lag, given velocities, rest).
    node = _arm(ros, robot, check_collisions=False)
    assert node._state_bytes is not None
    n = len(node.joint_names)
    home = np.asarray(node.robot.home, dtype=float)
    t0 = 1_798_000_000 * 10**9 + 987_654_321
    template = node._state_bytes

    def run(state_bytes):
        clock, recorder = SteppedClock(t0), BytesRecorder()
        rng = np.random.default_rng(3)
        with node.state_lock:
            monkeypatch.setattr(node, 'get_clock', lambda: clock)
            monkeypatch.setattr(node, 'joint_state_pub', recorder)
            node._state_bytes = state_bytes
            _reset(node)
            node._t_state, node._at_rest = None, None
            node.velocity = np.zeros(n)
            node.tracking_time_constant = 0.0
            for k in range(60):
                clock.nanoseconds = t0 + k * 4_000_000 + (k * 7919 % 300_000)
                if k < 20 or 40 <= k < 50:
                    q = node._command + rng.uniform(-1e-3, 1e-3, n)
                    if k == 5:
                        q[0] = -0.0
                    node._command = np.clip(q, node.lower, node.upper)
                    node._command_velocity = rng.normal(size=n) if k % 3 == 0 else None
                if k == 30:
                    node.tracking_time_constant = 0.02
                    node._command = home + 0.01
                node._publication_step()
        node._state_bytes = template
        return recorder.sent

    fast, full = run(template), run(None)
    assert len(fast) == len(full) == 60
    assert_same_joint_states(fast, full)
    assert len({bytes(a) for a in fast}) == 60      # every step its own stamp
