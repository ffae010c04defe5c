"""Bad input against the running nodes in-process (doc/guarantees.md).

Hostile messages from :mod:`strategies` (NaN/Inf anywhere, zero or unnormalised
quaternions, unknown/duplicated/missing joint names, length mismatches, empty lists,
out-of-limit or unreachable targets, collinear CIRC points, duplicate spline points, wrong
frames, absurd ``time_from_start``, huge messages) go to every request topic and service of
``trajectory_server`` while valid motions keep the queue busy. Most are handed to the
node's callbacks directly (the message object its subscriber or service would deliver, so
thousands of examples stay cheap); bursts go through the real topics and services. After
each batch: the node spins, exactly one status answered each request and every rejection
says why (naming the field, joint or point), every queued valid motion finished at its
goal, the stream carried no NaN and no out-of-limit setpoint, and arm_sim never faulted.

CI runs :data:`CI_EXAMPLES` examples; ``make fuzz`` (``CP_PTP_FUZZ_EXAMPLES=10000``,
``-m slow``) runs the large version, which prints its figures.
"""

from collections import Counter
import os
import time

from geometry_msgs.msg import PoseArray, PoseStamped
from hypothesis import given, HealthCheck, settings
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
import numpy as np
import pinocchio as pin
import pytest
from rig import rss_kib, stream_violations
from sensor_msgs.msg import JointState
from strategies import (
    draw_examples, hostile_cases, hostile_circ, hostile_get_plan, hostile_pose_request,
    hostile_ptp, hostile_spline, make_rig, MARKER, NS, reason_problems, skip_unless_selected)
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cp_ptp_planner.ros import conversions

pytestmark = [pytest.mark.ros]

#: Examples of the CI fuzz run (not marked slow, part of ``make test``).
CI_EXAMPLES = 1500
#: Examples of the ``make fuzz`` run.
FUZZ_EXAMPLES = int(os.environ.get('CP_PTP_FUZZ_EXAMPLES', '3000'))
#: Keep a valid motion queued; check every this many examples.
KEEPER_EVERY = 25

TOPIC_TYPES = {'ptp': JointTrajectory, 'ptp_pose': PoseStamped, 'lin': PoseStamped,
               'circ': PoseArray, 'spline': Path, 'joint_states': JointState}


@pytest.fixture(scope='module')
def rig():
    with make_rig() as r:
        yield r


@pytest.fixture
def fresh(rig):
    rig.reset()
    rig.setpoints.clear()
    rig.arm_status.clear()
    return rig


class Fuzzer:
    """Fires cases at the node, keeps a valid motion queued, counts everything."""

    def __init__(self, rig):
        self.rig = rig
        self.cursor = len(rig.status)
        self.tried = Counter()
        self.rejected = Counter()
        self.ignored = Counter()
        self.skipped = 0
        self.keeper = []            # (request id, goal)
        self.keeper_rejected = []   # status texts of valid requests that were refused
        self.targets = [rig.robot.home + np.array([0.6, -0.3, 0.4, -0.5, 0.5, 0.7]),
                        rig.robot.home.copy()]
        self.examples = 0
        self.start_rss = rss_kib()

    def next_request_status(self, timeout=30.0):
        """The next accepted/rejected status after the cursor (advances it)."""
        deadline = time.monotonic() + timeout
        while True:
            msgs = self.rig.status.messages
            for i in range(self.cursor, len(msgs)):
                v = conversions.status_values(msgs[i])
                if v.get('event') in ('accepted', 'rejected'):
                    self.cursor = i + 1
                    return v, msgs[i].message
            self.cursor = max(self.cursor, len(msgs))
            if time.monotonic() > deadline:
                return None, None
            time.sleep(0.001)

    def keep_busy(self):
        """Queue a valid PTP through the real topic when nothing is queued."""
        ex = self.rig.executor
        if ex.queue_length > 0:
            return
        goal = self.targets[len(self.keeper) % 2]
        ctx = self.rig.context()
        from strategies import _ptp_message
        self.rig.pub(JointTrajectory, 'ptp').publish(_ptp_message(ctx, [goal]))
        v, text = self.next_request_status()
        assert v is not None, 'no status for a valid request'
        if v['event'] != 'accepted':
            # a valid request refused: reported with the figures, then the test fails
            self.keeper_rejected.append(text)
            return
        self.keeper.append((v['request_id'], goal))

    def run(self, case):
        """Deliver one case and check its answer."""
        rig = self.rig
        self.examples += 1
        if self.examples % KEEPER_EVERY == 1:
            self.keep_busy()
        ctx = rig.context()
        built = case.build(ctx)
        if built is None:
            self.skipped += 1
            return
        msg, keywords = built
        label = f'{case.kind}/{case.defect}'
        self.tried[label] += 1
        if case.expect == 'ignored':
            rig.deliver(case.kind, msg)
            js = rig.joint_state
            assert np.all(np.isfinite(js)) and not np.any(js == MARKER), (label, js)
            self.ignored[label] += 1
            return
        response = rig.deliver(case.kind, msg)
        v, text = self.next_request_status()
        assert v is not None, f'{label}: no status answered the request {msg}'
        assert v['event'] == 'rejected', f'{label}: not rejected: {text} for {msg}'
        problems = reason_problems(text, v.get('reason', ''), keywords)
        assert not problems, (label, problems, text)
        if response is not None:
            assert len(response.plan.poses) == 0, f'{label}: a plan for a rejected request'
            assert response.plan.header.frame_id == rig.server.base_frame
        self.rejected[label] += 1
        assert rig.alive(), 'the executor thread stopped'

    def finish(self):
        """Aggregated invariants after the batch: ``(figures, problems)``."""
        rig = self.rig
        problems = []
        if not rig.alive():
            problems.append('the executor thread stopped')
        for rid, _ in self.keeper:
            if not rig.wait_for(lambda rid=rid: rig.events(rid, 'finished'), 60.0):
                problems.append(f'valid request {rid} never finished')
        time.sleep(0.3)
        # exactly one status per request: nothing after the last one we consumed
        v, text = self.next_request_status(timeout=0.0)
        if v is not None:
            problems.append(f'an extra accepted/rejected status: {text}')
        lost = [rid for rid, _ in self.keeper
                if rig.events(rid, 'dropped') or rig.events(rid, 'stopped')]
        if lost:
            problems.append(f'queued valid motions lost: {lost}')
        if not rig.wait_idle(60.0):
            problems.append('the server never became idle')
        if self.keeper:
            goal = self.keeper[-1][1]
            if not rig.ros.wait_for(lambda: np.max(np.abs(rig.q() - goal)) <= 1e-6, 10.0):
                problems.append(f'the arm is not at the last goal: {rig.q()} vs {goal}')
        violations = stream_violations(rig.setpoints.messages, rig.robot, rig.names)
        problems += violations
        faults = rig.arm_faults()
        problems += [f'arm_sim fault: {f}' for f in faults]
        problems += [f'valid request refused: {t}' for t in self.keeper_rejected[:5]]
        rig.check_alone()
        figures = {'inputs tried': sum(self.tried.values()),
                   'rejected with a checked reason': sum(self.rejected.values()),
                   'ignored (joint_states)': sum(self.ignored.values()),
                   'skipped (drew a valid name)': self.skipped,
                   'valid motions queued meanwhile': len(self.keeper),
                   'valid motions refused': len(self.keeper_rejected),
                   'setpoints checked': len(rig.setpoints),
                   'crashes': 0 if rig.alive() else 1,
                   'limit violations in the stream': len(violations),
                   'arm_sim faults': len(faults),
                   'test process RSS growth (MiB, incl. recorders)':
                       round((rss_kib() - self.start_rss) / 1024.0, 1),
                   'defect kinds': len(self.tried)}
        return figures, problems


def fuzz(rig, examples, capsys=None, title='fuzz'):
    fuzzer = Fuzzer(rig)
    started = time.monotonic()

    @settings(max_examples=examples, deadline=None, database=None, derandomize=False,
              suppress_health_check=list(HealthCheck))
    @given(hostile_cases())
    def one(case):
        fuzzer.run(case)

    one()
    figures, problems = fuzzer.finish()
    figures['seconds'] = round(time.monotonic() - started, 1)
    if capsys is not None:
        with capsys.disabled():
            print(f'\n{title}: ' + ', '.join(f'{k}: {v}' for k, v in figures.items()))
            for label, count in sorted(fuzzer.tried.items()):
                print(f'  {label:40s} {count:6d}')
    assert not problems, problems
    assert figures['inputs tried'] >= 0.8 * examples, figures
    # every defect family came up
    families = {label.split('/')[0] for label in fuzzer.tried}
    assert families >= {'ptp', 'ptp_pose', 'lin', 'circ', 'spline', 'plan_lin', 'move_lin',
                        'move_ptp_pose', 'joint_states'}, families
    return figures, fuzzer


@pytest.mark.timeout(240)
def test_hostile_inputs_ci(fresh, capsys):
    figures, _ = fuzz(fresh, CI_EXAMPLES, capsys, 'fuzz (CI)')
    assert figures['rejected with a checked reason'] + figures['ignored (joint_states)'] \
        == figures['inputs tried']


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_hostile_inputs_full(request, fresh, capsys):
    skip_unless_selected(request)
    figures, _ = fuzz(fresh, FUZZ_EXAMPLES, capsys, f'fuzz ({FUZZ_EXAMPLES} examples)')
    assert figures['rejected with a checked reason'] + figures['ignored (joint_states)'] \
        == figures['inputs tried']


# ----------------------------------------------------------------------------- real topics

@pytest.mark.timeout(240)
@pytest.mark.parametrize('kind, strategy', [
    ('ptp', hostile_ptp()), ('ptp_pose', hostile_pose_request('ptp_pose')),
    ('lin', hostile_pose_request('lin')), ('circ', hostile_circ()),
    ('spline', hostile_spline())])
def test_bursts_through_real_topics_are_each_answered(fresh, kind, strategy):
    """Bursts of 10 (the subscription depth) per topic while a motion runs."""
    rig = fresh
    goal = rig.robot.home + np.array([0.8, -0.4, 0.5, 0.6, -0.6, 0.9])
    first = rig.ptp(goal)
    assert first['event'] == 'accepted'
    cases = draw_examples(strategy, 30)
    pub = rig.pub(TOPIC_TYPES[kind], kind)
    answered = 0
    for start in range(0, len(cases), 10):
        count = len(rig.status)
        ctx = rig.context()
        expected = []
        for case in cases[start:start + 10]:
            built = case.build(ctx)
            if built is None:
                continue
            msg, keywords = built
            expected.append((case, keywords))
            pub.publish(msg)
        got = rig.ros.wait_for(lambda: len(rig.requests(count)) >= len(expected), 60.0)
        assert got, (len(rig.requests(count)), len(expected))
        time.sleep(0.2)
        answers = rig.requests(count)
        assert len(answers) == len(expected), [a.message for a in answers]
        for (case, keywords), v in zip(expected, answers):
            event, text = v['event'], v.message
            assert event == 'rejected', (case.defect, text)
            assert not reason_problems(text, v['reason'], keywords), (case.defect, text)
        answered += len(answers)
    assert answered >= 20
    rig.wait_event(first['request_id'], 'finished', 60.0)
    assert rig.ros.wait_for(lambda: np.max(np.abs(rig.q() - goal)) <= 1e-6, 10.0)
    assert not stream_violations(rig.setpoints.messages, rig.robot, rig.names)
    assert not rig.arm_faults()


@pytest.mark.timeout(60)
def test_a_burst_beyond_the_queue_depth_is_answered_completely(fresh):
    rig = fresh
    pub = rig.pub(PoseStamped, 'ptp_pose')
    count = len(rig.status)
    for i in range(50):
        msg = PoseStamped()
        msg.header.frame_id = f'burst_frame_{i}'
        msg.pose.orientation.w = 1.0
        pub.publish(msg)
    rig.ros.wait_for(lambda: len(rig.requests(count)) >= 50, 15.0)
    time.sleep(0.5)
    answers = rig.requests(count)
    assert len(answers) == 50, f'{len(answers)} of 50 requests answered'
    assert all(f"'burst_frame_{i}'" in a.message for i, a in enumerate(answers))


@pytest.mark.timeout(240)
def test_service_bursts_through_real_services(fresh):
    """Hostile GetPlan requests fired concurrently; stop/hold bursts during a motion."""
    rig = fresh
    cases = []
    for kind in ('plan_lin', 'move_lin', 'move_ptp_pose'):
        cases += [(kind, c) for c in draw_examples(hostile_get_plan(kind), 8)]
    ctx = rig.context()
    clients = {}
    futures = []
    count = len(rig.status)
    for kind, case in cases:
        built = case.build(ctx)
        if built is None:
            continue
        req, keywords = built
        if kind not in clients:
            clients[kind] = rig.ros.probe.create_client(GetPlan, f'{NS}/{kind}')
            assert clients[kind].wait_for_service(timeout_sec=10.0)
        futures.append((case, keywords, clients[kind].call_async(req)))
    assert rig.ros.wait_for(lambda: all(f.done() for _, _, f in futures), 120.0)
    for case, keywords, f in futures:
        assert len(f.result().plan.poses) == 0, case
    time.sleep(0.2)
    answers = rig.requests(count)
    assert len(answers) == len(futures), [a.message for a in answers]
    assert all(a['event'] == 'rejected' for a in answers), [a.message for a in answers]
    # calls of one callback group run one at a time, in order of arrival: match by text
    for v in answers:
        assert not reason_problems(v.message, v['reason'], []), v.message
    for case, keywords, f in futures:
        assert any(not reason_problems(v.message, v['reason'], keywords) for v in answers), \
            (case.defect, keywords)

    # stop / hold / resume bursts while moving: every call answers, the stream stays sane
    goal = rig.robot.home + np.array([1.2, -0.6, 0.8, 0.9, -0.9, 1.5])
    rig.ptp(goal)
    rng = np.random.default_rng(7)
    results = []
    for _ in range(30):
        choice = rng.integers(3)
        if choice == 0:
            results.append(rig.hold(True))
        elif choice == 1:
            results.append(rig.hold(False))
        else:
            rig.hold(False)
            results.append(rig.stop())
            rig.ptp(goal if rng.random() < 0.5 else rig.robot.home)
        time.sleep(rng.uniform(0.0, 0.05))
    assert all(r.success and r.message for r in results)
    rig.hold(False)
    rig.stop()
    assert rig.wait_idle()
    assert not stream_violations(rig.setpoints.messages, rig.robot, rig.names)
    assert not rig.arm_faults()
    assert rig.alive()


# ----------------------------------------------------------------------------- absurd sizes

def _reject_directly(rig, kind, msg):
    """Deliver a message; the single rejected status that answers it."""
    count = len(rig.status)
    rig.deliver(kind, msg)
    found = rig.ros.wait_for(lambda: rig.requests(count), 10.0)
    assert found and len(found) == 1
    return found[0]['event'], found[0], found[0].message


@pytest.mark.timeout(60)
def test_thousands_of_points_are_rejected_quickly_and_named(fresh):
    rig = fresh
    names = list(rig.names)
    msg = JointTrajectory(joint_names=names)
    q = rig.robot.home
    for k in range(20000):
        msg.points.append(JointTrajectoryPoint(positions=list(q + 0.001 * (k % 7))))
    msg.points[-1].positions[3] = rig.robot.upper[3] + 0.5
    event, v, text = _reject_directly(rig, 'ptp', msg)
    assert event == 'rejected'
    assert not reason_problems(text, v['reason'], [('point 19999',), (names[3],)])
    assert rig.executor.is_idle


@pytest.mark.timeout(60)
def test_absurd_time_from_start_is_rejected_with_a_reason(fresh):
    rig = fresh
    target = rig.robot.home + 0.3
    msg = JointTrajectory(joint_names=list(rig.names), points=[JointTrajectoryPoint(
        positions=list(target), time_from_start=conversions.seconds_to_duration(1e9))])
    event, v, text = _reject_directly(rig, 'ptp', msg)
    assert event == 'rejected'
    assert not reason_problems(text, v['reason'], [('time_from_start', 'duration', 'long')])


@pytest.mark.timeout(60)
def test_absurdly_far_lin_goal_is_rejected_with_a_reason(fresh):
    rig = fresh
    start = rig.robot.fk(rig.robot.home)
    goal = pin.SE3(start.rotation, start.translation + np.array([1e8, 0.0, 0.0]))
    msg = PoseStamped(pose=conversions.se3_to_pose(goal))
    event, v, text = _reject_directly(rig, 'lin', msg)
    assert event == 'rejected'
    assert not reason_problems(text, v['reason'], [('reach',)])


@pytest.mark.timeout(60)
def test_nan_in_ignored_velocity_fields_never_reaches_the_stream(fresh):
    """``~/ptp`` reads positions only: NaN velocities must not leak into the setpoints."""
    rig = fresh
    goal = rig.robot.home + np.array([0.2, -0.1, 0.1, 0.2, -0.2, 0.3])
    msg = JointTrajectory(joint_names=list(rig.names), points=[JointTrajectoryPoint(
        positions=list(goal), velocities=[float('nan')] * 6,
        accelerations=[float('inf')] * 6)])
    v = rig.send(JointTrajectory, 'ptp', msg)
    assert v['event'] in ('accepted', 'rejected')
    if v['event'] == 'accepted':
        rig.wait_event(v['request_id'], 'finished')
        assert rig.ros.wait_for(lambda: np.max(np.abs(rig.q() - goal)) <= 1e-6, 10.0)
    else:
        assert not reason_problems(v.message, v['reason'],
                                   [('velocit', 'acceleration')])
    assert not stream_violations(rig.setpoints.messages, rig.robot, rig.names)
    assert len(rig.setpoints) > 0 or v['event'] == 'rejected'
