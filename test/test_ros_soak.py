"""Long run: random valid motions back to back through ROS.

Every motion type (PTP through points, PTP to a pose, home, LIN, CIRC, spline) with random
targets, checked feasible first with a separate :class:`Planner` from the planned end (the
server plans from the same configuration, so it must accept them). The next request is
published while the current motion runs (one queued ahead), so the motions run back to
back. Checked: arm_sim never faults, every goal is reached within 1e-6 rad (the setpoint
at rest between two motions, and the arm at the end), the stream never leaves the limits,
and memory growth of the server is bounded (its RSS from ``/proc/<pid>/status``). The
request->accepted and planning times of the first and last quartile are printed with the
figures, never asserted (wall-clock time on a shared machine).

A slow-down over a long run comes from state that grows with the number of requests: the
server's per-request bookkeeping is checked directly instead, with the server in this
process (:func:`retained_state`): after a second round of requests (queued, stopped,
dropped, replaced) it keeps no more than after the first.

CI runs :data:`CI_MOTIONS`; ``make soak`` (``CP_PTP_SOAK_MOTIONS=500``, ``-m slow``, ``-s``)
the long version, which prints its figures.
"""

import collections
import os
import time

from geometry_msgs.msg import PoseArray, PoseStamped
from nav_msgs.msg import Path
import numpy as np
import pinocchio as pin
import pytest
from rig import inprocess_rig, LATCHED, NS, process_rig, StreamChecker, wait_still
from strategies import skip_unless_selected
from trajectory_msgs.msg import JointTrajectory

from cp_ptp_planner.core.errors import PlanningError
from cp_ptp_planner.core.planner import load_robot, Planner
from cp_ptp_planner.ros import conversions

pytestmark = [pytest.mark.ros]

CI_MOTIONS = 24
SOAK_MOTIONS = int(os.environ.get('CP_PTP_SOAK_MOTIONS', '100'))
KINDS = ('ptp', 'ptp_pose', 'home', 'lin', 'circ', 'spline')


class Soak:
    """Draws feasible random motions and runs them back to back through the topics."""

    def __init__(self, rig, seed, checker=None):
        self.rig = rig
        self.checker = checker
        self.rng = np.random.default_rng(seed)
        settings = rig.settings
        self.planner = Planner(load_robot(settings), settings)
        self.robot = self.planner.robot
        self.infeasible_draws = 0
        self.rejected_valid = []    # feasible requests the server refused (a bug)
        self.sent = []          # (request id, kind, goal, latency)

    def _offset(self, low, high):
        d = self.rng.normal(size=3)
        return d / np.linalg.norm(d) * self.rng.uniform(low, high)

    def draw(self, q0):
        """A feasible random request from ``q0``: ``(kind, message, topic, type, plan)``."""
        robot = self.robot
        home = robot.home
        for _ in range(200):
            kind = KINDS[self.rng.integers(len(KINDS))]
            start = robot.fk(q0)
            rot = start.rotation
            try:
                if kind == 'ptp':
                    count = int(self.rng.integers(1, 3))
                    pts = np.clip(home + self.rng.uniform(-0.9, 0.9, (count, 6)),
                                  robot.lower + 0.01, robot.upper - 0.01)
                    plan = self.planner.plan_ptp_joints(q0, pts)
                    msg = JointTrajectory(joint_names=list(robot.joint_names))
                    msg.points = [_point(p) for p in pts]
                    topic, mtype = 'ptp', JointTrajectory
                elif kind == 'home':
                    plan = self.planner.plan_ptp_joints(q0, home[None, :])
                    msg = JointTrajectory(joint_names=list(robot.joint_names),
                                          points=[_point(home)])
                    topic, mtype = 'ptp', JointTrajectory
                elif kind == 'ptp_pose':
                    qt = np.clip(home + self.rng.uniform(-0.6, 0.6, 6), robot.lower,
                                 robot.upper)
                    pose = robot.fk(qt)
                    plan = self.planner.plan_ptp_pose(q0, pose)
                    msg = PoseStamped(pose=conversions.se3_to_pose(pose))
                    topic, mtype = 'ptp_pose', PoseStamped
                elif kind == 'lin':
                    turn = pin.exp3(self.rng.uniform(-0.3, 0.3, 3))
                    pose = pin.SE3(turn @ rot, start.translation + self._offset(0.03, 0.15))
                    plan = self.planner.plan_lin(q0, pose)
                    msg = PoseStamped(pose=conversions.se3_to_pose(pose))
                    topic, mtype = 'lin', PoseStamped
                elif kind == 'circ':
                    via = start.translation + self._offset(0.03, 0.1)
                    pose = pin.SE3(rot, start.translation + self._offset(0.05, 0.15))
                    plan = self.planner.plan_circ(q0, via, pose)
                    msg = PoseArray(poses=[conversions.se3_to_pose(pin.SE3(rot, via)),
                                           conversions.se3_to_pose(pose)])
                    topic, mtype = 'circ', PoseArray
                else:
                    poses, p = [], start.translation
                    for _ in range(int(self.rng.integers(2, 4))):
                        p = p + self._offset(0.03, 0.08)
                        poses.append(pin.SE3(rot, p))
                    plan = self.planner.plan_spline(q0, poses)
                    msg = Path(poses=[PoseStamped(pose=conversions.se3_to_pose(x))
                                      for x in poses])
                    topic, mtype = 'spline', Path
            except PlanningError:
                self.infeasible_draws += 1
                continue
            if plan.duration < 0.05:
                continue
            return kind, msg, topic, mtype, plan
        raise AssertionError('no feasible random motion in 200 draws')

    def run(self, motions):
        """Send ``motions`` requests in bursts of 1-3 queued back to back, then idle."""
        rig = self.rig
        q_next = rig.fresh_q()
        # The whole trajectory of each accepted request: where the server planned it from.
        planned = rig.record(JointTrajectory, f'{NS}/planned_trajectory', qos=LATCHED)
        planned.wait_for_count(1, 2.0)   # an earlier plan (latched) may come in first
        rss = []
        burst = 0
        for i in range(motions):
            kind, msg, topic, mtype, plan = self.draw(q_next)
            # one queued ahead: send when the queue is empty (the current motion runs)
            assert rig.wait_for(lambda: rig.open_requests() <= 1, 120.0, interval=0.005)
            plans = len(planned)
            t0 = time.monotonic()
            v = rig.send(mtype, topic, msg)
            latency = time.monotonic() - t0
            if v['event'] != 'accepted':
                # counted and reported with the figures, then the test fails
                self.rejected_valid.append(f"{kind}: {v.get('reason')}")
                assert rig.wait_idle(60.0)
                q_next = rig.fresh_q()
                burst = 0
                continue
            # Planned from exactly where this test expected (the previous goal) to the goal.
            assert planned.wait_for_count(plans + 1, 10.0), (i, kind, v)
            points = planned.last.points
            assert np.max(np.abs(np.array(points[0].positions) - q_next)) <= 1e-9, (i, kind, v)
            assert np.max(np.abs(np.array(points[-1].positions) - plan.goal)) <= 1e-9, \
                (i, kind, v)
            if burst == 0:
                burst = int(self.rng.integers(1, 4))
            burst -= 1
            last = burst == 0 or i == motions - 1
            self.sent.append((v['request_id'], kind, plan.goal, latency,
                              float(v.get('planning_time', 'nan')), last))
            q_next = plan.goal
            if last:
                rig.wait_event(v['request_id'], 'finished', 120.0)
                assert rig.wait_idle(60.0)
                if self.checker is not None:
                    # The burst's end at rest must be checked before the next burst.
                    assert self.checker.wait_caught_up(), 'the checker lags'

            if i == motions // 10:
                rss.append(rig.server_rss_kib())
            assert rig.alive()
            assert not rig.arm_faults(), rig.arm_faults()
        for rid, *_ in self.sent:
            rig.wait_event(rid, 'finished', 120.0)
        rss.append(rig.server_rss_kib())
        return rss


def _per_kind_normalised(kinds, values):
    """Each value divided by the median of its motion type (types plan at other speeds)."""
    values = np.asarray(values, dtype=float)
    out = np.empty_like(values)
    for kind in set(kinds):
        mask = np.array([k == kind for k in kinds])
        out[mask] = values[mask] / np.nanmedian(values[mask])
    return out


def _point(q):
    from trajectory_msgs.msg import JointTrajectoryPoint
    return JointTrajectoryPoint(positions=[float(v) for v in q])


def soak(rig, motions, seed, capsys=None, title='soak'):
    checker = StreamChecker(rig)
    assert rig.wait_for(lambda: checker.subscription.get_publisher_count() >= 1, 10.0)
    run = Soak(rig, seed, checker)
    rss_start = rig.server_rss_kib()
    started = time.monotonic()
    rss = run.run(motions)
    assert rig.wait_idle(60.0)
    elapsed = time.monotonic() - started
    goals = [(g, last) for _, _, g, _, _, last in run.sent]
    # the final setpoint (at rest on the last goal) may still be on its way
    rig.wait_for(lambda: checker.rest and
                 np.max(np.abs(checker.rest[-1][0] - goals[-1][0])) <= 1e-6, 10.0)
    # every goal, in order. Nothing queued behind it: a setpoint at rest exactly on it
    # (1e-6 rad). The next motion following at once: that motion was planned from exactly
    # this goal (checked at acceptance, 1e-9 rad), this one 'finished' (not stopped), and
    # the stream is continuous (the next motion starts between two ticks, so no setpoint
    # sits exactly on the goal there).
    k = 0
    errors = []
    for index, (goal, last) in enumerate(goals):
        if not last:
            continue
        while k < len(checker.rest) and not (
                np.max(np.abs(checker.rest[k][0] - goal)) <= 1e-6 and checker.rest[k][1] == 0):
            k += 1
        if k == len(checker.rest):
            errors.append(f'goal {index} not reached at rest within 1e-6 rad')
            break
        k += 1
    exact = sum(1 for _, last in goals if last)
    at_goal = rig.wait_for(lambda: np.max(np.abs(rig.q() - goals[-1][0])) <= 1e-6, 10.0)
    faults = rig.arm_faults()
    dropped = [rid for rid, *_ in run.sent if rig.events(rid, 'dropped') or
               rig.events(rid, 'stopped')]
    kinds_of = [x[1] for x in run.sent]
    latency = _per_kind_normalised(kinds_of, [x[3] for x in run.sent])
    planning = _per_kind_normalised(kinds_of, [x[4] for x in run.sent])
    quarter = max(len(latency) // 4, 1)
    ratio = float(np.median(latency[-quarter:]) / np.median(latency[:quarter]))
    planning_ratio = float(np.nanmedian(planning[-quarter:])
                           / np.nanmedian(planning[:quarter]))
    raw = np.array([x[3] for x in run.sent])
    growth_mib = (rss[-1] - rss[0]) / 1024.0
    kinds = {}
    for _, kind, *_ in run.sent:
        kinds[kind] = kinds.get(kind, 0) + 1
    missed = sum(int(s.get('missed_periods', 0)) for s in rig.events(event='finished'))
    figures = {
        'motions': len(run.sent),
        'feasible requests rejected': len(run.rejected_valid), 'by type': kinds, 'seed': seed,
        'seconds': round(elapsed, 1), 'setpoints checked': checker.count,
        'limit violations': len(checker.problems), 'arm_sim faults': len(faults),
        'goals reached (finished)': len(goals),
        'of them at rest within 1e-6 rad': exact,
        'infeasible random draws skipped': run.infeasible_draws,
        'RSS start MiB': round(rss_start / 1024.0, 1),
        'RSS growth after warm-up MiB': round(growth_mib, 1),
        'request->accepted median ms (first, last quartile)': (
            round(1e3 * float(np.median(raw[:quarter])), 1),
            round(1e3 * float(np.median(raw[-quarter:])), 1)),
        'stream periods missed (late timer)': missed,
        'latency ratio': round(ratio, 2), 'planning time ratio': round(planning_ratio, 2)}
    if capsys is not None:
        with capsys.disabled():
            print(f'\n{title}: ' + ', '.join(f'{k}: {v}' for k, v in figures.items()))
            for reason in run.rejected_valid[:5]:
                print(f'  rejected although feasible: {reason}')
    assert not run.rejected_valid, run.rejected_valid[:5]
    assert not errors, errors
    assert at_goal, (rig.q(), goals[-1][0])
    assert not checker.problems, checker.problems
    assert not faults, faults
    assert not dropped, dropped
    rig.check_alone()
    # memory: bounded, far below what keeping every setpoint would take
    assert growth_mib < 20.0 + 0.2 * len(run.sent), figures
    return figures


@pytest.fixture
def rig():
    # Per test: the nodes are gone before the test with the server in this process, which
    # shares their ROS domain.
    with process_rig(record_stream=False) as r:
        yield r


@pytest.mark.timeout(300)
def test_soak_ci(rig, capsys):
    figures = soak(rig, CI_MOTIONS, seed=20261212, capsys=capsys, title='soak (CI)')
    assert figures['motions'] == CI_MOTIONS
    assert len(figures['by type']) >= 4


@pytest.mark.slow
@pytest.mark.timeout(7200)
def test_soak_long(request, rig, capsys):
    skip_unless_selected(request)
    figures = soak(rig, SOAK_MOTIONS, seed=int(os.environ.get('CP_PTP_SOAK_SEED', '7')),
                   capsys=capsys, title=f'soak ({SOAK_MOTIONS} motions)')
    assert figures['motions'] == SOAK_MOTIONS
    assert len(figures['by type']) == len(KINDS)


#: Motions of the random part of each round of :func:`test_the_server_keeps_nothing_per_request`.
ROUND_MOTIONS = 8


def retained_state(server):
    """Sizes of the containers the server, its executor and its missed-period count hold.

    Keyed ``'<owner>.<attribute>'``: every dict, list, set or deque among their attributes
    (the per-request bookkeeping among them: the request codes of the ring and their ids,
    the reasons of stops, the missed periods per request, the executor's queue, events and
    caches). Nothing public says what the server retains, so this reads the attributes; it
    waits for the statuses queued so far (a request is forgotten when its end is reported)
    and reads under the server's lock.
    """
    assert server._status_queue.flush(10.0)
    sized = (dict, list, set, collections.deque)
    with server._lock:
        owners = {'server': server, 'executor': server.motion_executor,
                  'missed': server._missed}
        return {f'{owner}.{name}': len(value) for owner, obj in owners.items()
                for name, value in vars(obj).items() if isinstance(value, sized)}


SLOW = 4.0   # s: arrival time of the motions _stop_and_replace interrupts


def _stop_and_replace(rig):
    """A motion stopped with one queued behind it (dropped), then one replaced by another.

    :returns: how many requests were sent (4).
    """
    robot = rig.robot
    q0 = rig.fresh_q()

    def away(offset):
        return np.clip(q0 + offset, robot.lower + 0.01, robot.upper - 0.01)
    far = np.array([1.2, -0.8, 1.0, 0.9, -1.1, 1.3])
    # The stopped and the replaced motion arrive in 4 s (stretched, with a cruise): a stop
    # in the last braking phase of a PTP would finish at its goal, so the stop or the
    # replacing request must land well before that whatever the machine's latency.
    first = rig.ptp(away(far), times=[SLOW])['request_id']
    queued = rig.ptp(away(-far))['request_id']
    rig.wait_event(first, 'started')
    assert rig.stop().success
    assert 'by ~/stop' in rig.wait_event(first, 'stopped', 60.0).message
    rig.wait_event(queued, 'dropped', 60.0)
    assert rig.wait_idle(60.0)
    wait_still(rig)
    rig.set_mode('replace')
    try:
        q0 = rig.fresh_q()
        replaced = rig.ptp(away(-far), times=[SLOW])['request_id']
        rig.wait_event(replaced, 'started')
        replacing = rig.ptp(away(0.5 * far))
        assert replacing['event'] == 'accepted', replacing
        assert f'replaced by request {replacing["request_id"]}' in \
            rig.wait_event(replaced, 'stopped', 60.0).message
        rig.wait_event(replacing['request_id'], 'finished', 60.0)
    finally:
        rig.set_mode('queue')
    assert rig.wait_idle(60.0)
    wait_still(rig)
    return 4


@pytest.mark.timeout(600)
def test_the_server_keeps_nothing_per_request():
    # The streaming process on (the request codes of its ring are per request). Two rounds
    # of the same mix: random motions queued back to back, a stop with a queued request
    # dropped, a replacement. Whatever grows with the requests keeps growing in the second
    # round; the per-request bookkeeping must be empty at rest.
    per_request = ('server._request_codes', 'server._request_ids', 'server._why',
                   'missed._per_request', 'executor._queue', 'executor._events')
    with inprocess_rig({'stream_process': True}, record_stream=True) as rig:
        soak = Soak(rig, seed=20261224)
        sizes = []
        for _ in range(2):
            before = len(soak.sent)
            soak.run(ROUND_MOTIONS)
            assert rig.wait_idle(60.0)
            wait_still(rig)
            assert len(soak.sent) - before >= ROUND_MOTIONS // 2, soak.rejected_valid
            requests = len(soak.sent) - before + _stop_and_replace(rig)
            sizes.append(retained_state(rig.server))
            rig.setpoints.clear()   # the test's own recorder is no part of the server
        assert not soak.rejected_valid, soak.rejected_valid
        assert not rig.arm_faults(), rig.arm_faults()
    first, second = sizes
    assert set(per_request) <= set(second), sorted(second)
    kept = {name: (first[name], second[name]) for name in per_request}
    assert all(pair == (0, 0) for pair in kept.values()), kept
    # Anything else holding one entry per request (or more) would have grown by about as
    # many as the round sent.
    grown = {name: (first.get(name, 0), size) for name, size in second.items()
             if size >= first.get(name, 0) + requests // 2}
    assert not grown, (grown, requests)
