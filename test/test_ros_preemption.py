"""Preemption, stop and hold under random timing, against the running nodes.

- ``on_new_request`` ``queue`` / ``replace`` / ``reject`` with the second request at a
  random moment of the first: queue runs both to their goals, replace goes through a
  controlled stop within the limits and then reaches the new goal, reject leaves the first
  motion untouched and says why.
- ``~/stop`` at a random moment of every motion type: standstill within the acceleration
  limits, a CP motion stays on its path (deviation under :data:`PATH_DEVIATION` m) while
  stopping.
- ``~/hold`` then resume at random moments: the motion reaches its original goal on its
  original path.
"""

import time

from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pinocchio as pin
import pytest
from rig import process_rig, stream_violations, wait_quiet
from ros_helpers import stamp_ns

pytestmark = [pytest.mark.ros]

#: Largest TCP distance from the planned CP path while stopping or holding, m.
PATH_DEVIATION = 1e-5
#: Largest joint distance from the planned joint path (PTP), rad.
JOINT_PATH_DEVIATION = 1e-6
MOTIONS = ('ptp', 'ptp_pose', 'home', 'lin', 'circ', 'spline')
EXAMPLES = 6


@pytest.fixture(scope='module')
def rig():
    with process_rig() as r:
        yield r


def go_home(rig):
    """Idle, not held, queue mode, at home, quiet; recorders cleared."""
    rig.reset()
    home = rig.robot.home
    if np.max(np.abs(rig.q() - home)) > 1e-9:
        v = rig.ptp(home)
        assert v['event'] == 'accepted', v
        assert rig.wait_event(v['request_id'], 'finished') is not None
        assert rig.wait_for(lambda: np.max(np.abs(rig.q() - home)) <= 1e-9, 10.0), (
            f'not at home 10 s after request {v["request_id"]} finished: q - home '
            f'{rig.q() - home}, joint_states {rig.states.count} (last stamped '
            f'{(time.time_ns() - stamp_ns(rig.states.last)) * 1e-9:.3f} s ago); statuses: '
            + '; '.join(m.message for m in rig.status.messages[-8:])
            + f'; arm_sim faults: {rig.arm_faults()}')
    assert wait_quiet(rig)
    rig.setpoints.clear()
    rig.arm_status.clear()


class Request:
    """A valid request of one motion type from home, with the geometry to check it."""

    def __init__(self, rig, kind, scale=1.0):
        self.rig, self.kind = rig, kind
        robot = rig.robot
        q0 = robot.home
        start = robot.fk(q0)
        p0, rot = start.translation, start.rotation
        self.start_q = q0
        self.line = self.circle = self.poses = None
        s = scale
        if kind == 'ptp':
            self.goal_q = q0 + s * np.array([1.0, -0.5, 0.6, 0.8, -0.7, 1.2])
        elif kind == 'home':
            self.goal_q = q0
        elif kind == 'ptp_pose':
            self.pose = pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.4 * s])) @ rot,
                                p0 + s * np.array([0.1, -0.1, 0.05]))
        elif kind == 'lin':
            self.pose = pin.SE3(rot, p0 + s * np.array([0.12, 0.1, 0.08]))
            self.line = (p0, self.pose.translation)
        elif kind == 'circ':
            self.via = p0 + s * np.array([0.06, 0.06, 0.0])
            self.pose = pin.SE3(rot, p0 + s * np.array([0.12, 0.0, 0.0]))
            self.circle = (p0, self.via, self.pose.translation)
        else:
            self.poses = [pin.SE3(rot, p0 + s * np.array(d)) for d in
                          ([0.05, 0.04, 0.0], [0.1, 0.0, 0.04], [0.13, 0.06, 0.06])]
        self.plan = self._plan()
        self.goal = self.plan.goal

    def _plan(self):
        planner = self.rig.planner
        q0 = self.start_q
        if self.kind in ('ptp', 'home'):
            return planner.plan_ptp_joints(q0, self.goal_q[None, :])
        if self.kind == 'ptp_pose':
            return planner.plan_ptp_pose(q0, self.pose)
        if self.kind == 'lin':
            return planner.plan_lin(q0, self.pose)
        if self.kind == 'circ':
            return planner.plan_circ(q0, self.via, self.pose)
        return planner.plan_spline(q0, self.poses)

    @property
    def cartesian(self):
        return self.kind in ('lin', 'circ', 'spline')

    def send(self):
        rig = self.rig
        if self.kind in ('ptp', 'home'):
            return rig.ptp(self.goal_q)
        if self.kind in ('ptp_pose', 'lin'):
            return rig.pose_goal(self.kind, self.pose)
        if self.kind == 'circ':
            return rig.circ(self.via, self.pose)
        return rig.spline(self.poses)

    def dense(self, count=20000):
        t = np.linspace(0.0, self.plan.duration, count)
        q = np.asarray(self.plan.sample(t)[0], dtype=float).reshape(count, -1)
        return q, self.rig.robot.fk_batch(q)[0]

    def tcp_deviation(self, q):
        """Largest distance of the TCP at ``q`` (N, n) from the planned Cartesian path."""
        P = self.rig.robot.fk_batch(q)[0]
        if self.line is not None:
            a, b = self.line
            d = b - a
            u = np.clip((P - a) @ d / (d @ d), 0.0, 1.0)
            return float(np.max(np.linalg.norm(P - (a + u[:, None] * d), axis=1)))
        if self.circle is not None:
            p0, ph, p1 = self.circle
            a, b = ph - p0, p1 - p0
            n = np.cross(a, b)
            c = p0 + (a @ a * np.cross(b, n) + b @ b * np.cross(n, a)) / (2 * n @ n)
            radius = np.linalg.norm(p0 - c)
            n = n / np.linalg.norm(n)
            rel = P - c
            h = rel @ n
            inplane = np.linalg.norm(rel - h[:, None] * n, axis=1)
            return float(np.max(np.hypot(inplane - radius, h)))
        _, ref = self.dense()
        return _polyline_distance(P, ref)

    def joint_deviation(self, q):
        ref, _ = self.dense()
        return _polyline_distance(q, ref)


def _polyline_distance(points, ref):
    """Largest distance of ``points`` from the polyline through ``ref`` rows."""
    a, b = ref[:-1], ref[1:]
    d = b - a
    dd = np.maximum(np.einsum('ij,ij->i', d, d), 1e-300)
    worst = 0.0
    for p in points:
        u = np.clip(np.einsum('ij,ij->i', p - a, d) / dd, 0.0, 1.0)
        worst = max(worst, float(np.min(np.linalg.norm(a + u[:, None] * d - p, axis=1))))
    return worst


def stream_arrays(rig):
    msgs = rig.setpoints.messages
    q = np.array([m.points[0].positions for m in msgs])
    qd = np.array([m.points[0].velocities for m in msgs])
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs],
                      dtype=np.int64) * 1e-9
    return q, qd, stamps


def dynamics_problems(rig):
    """Stream checks plus the accelerations implied by consecutive velocities."""
    problems = stream_violations(rig.setpoints.messages, rig.robot, rig.names)
    q, qd, t = stream_arrays(rig)
    if len(t) > 1:
        implied = np.abs(np.diff(qd, axis=0)) / np.diff(t)[:, None]
        bad = np.argwhere(implied > rig.robot.max_acceleration * 1.02)
        if bad.size:
            problems.append(f'implied acceleration {implied[tuple(bad[0])]:.4g} at setpoint '
                            f'{bad[0].tolist()}')
    return problems


def after_status(rig, rid, event, timeout=30.0):
    v = rig.wait_event(rid, event, timeout)
    assert v is not None, (rid, event, [m.message for m in rig.status.messages[-10:]])
    return v


# ----------------------------------------------------------------------------- stop

@pytest.mark.timeout(300)
def test_stop_at_random_moments_of_every_motion_type(rig, capsys):
    deviations = {}

    @settings(max_examples=2 * EXAMPLES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(kind=st.sampled_from([m for m in MOTIONS if m != 'home']),
           fraction=st.floats(0.05, 0.9))
    def one(kind, fraction):
        go_home(rig)
        req = Request(rig, kind)
        v = req.send()
        assert v['event'] == 'accepted', v
        rid = v['request_id']
        after_status(rig, rid, 'started')
        time.sleep(fraction * req.plan.duration)
        res = rig.stop()
        assert res.success and res.message
        assert rig.wait_idle(30.0)
        end = rig.wait_for(lambda: rig.events(rid, 'stopped') or
                           rig.events(rid, 'finished'), 10.0)
        assert end, rig.events(rid)
        assert wait_quiet(rig)
        assert not dynamics_problems(rig)
        q, qd, _ = stream_arrays(rig)
        assert np.max(np.abs(qd[-1])) == 0.0           # standstill
        # The arm stands where the stream ended (its joint_states may reach this loaded
        # process late: CI once read one 11 mrad short).
        assert rig.wait_for(lambda: np.max(np.abs(rig.q() - q[-1])) <= 1e-9, 10.0), \
            (rig.q(), q[-1])
        if req.cartesian:
            dev = req.tcp_deviation(q)
            deviations.setdefault(kind, []).append(dev)
            assert dev < PATH_DEVIATION, (kind, fraction, dev)
        else:
            dev = req.joint_deviation(q)
            assert dev < JOINT_PATH_DEVIATION, (kind, fraction, dev)
        if rig.events(rid, 'stopped'):
            stopped = rig.events(rid, 'stopped')[0]
            assert 0.0 <= float(stopped['progress']) <= 1.0
        assert not rig.arm_faults()

    one()
    assert deviations, 'no CP motion was stopped'
    with capsys.disabled():
        print('\nstop: largest TCP deviation from the path while stopping, m: '
              + ', '.join(f'{k} {max(v):.2e} ({len(v)} stops)'
                          for k, v in sorted(deviations.items())))


# ----------------------------------------------------------------------------- hold

@pytest.mark.timeout(300)
def test_hold_and_resume_reach_the_original_goal_on_the_original_path(rig):
    @settings(max_examples=EXAMPLES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(kind=st.sampled_from([m for m in MOTIONS if m != 'home']),
           fraction=st.floats(0.05, 0.9), wait=st.floats(0.0, 0.3),
           holds=st.integers(1, 2))
    def one(kind, fraction, wait, holds):
        go_home(rig)
        req = Request(rig, kind)
        v = req.send()
        assert v['event'] == 'accepted', v
        rid = v['request_id']
        after_status(rig, rid, 'started')
        for _ in range(holds):
            time.sleep(fraction * req.plan.duration / holds)
            assert rig.hold(True).success
            time.sleep(wait)
            assert rig.hold(False).success
        after_status(rig, rid, 'finished', 60.0)
        assert not rig.events(rid, 'stopped')
        assert rig.wait_for(lambda: np.max(np.abs(rig.q() - req.goal)) <= 1e-6, 10.0), \
            (rig.q(), req.goal)
        assert wait_quiet(rig)
        assert not dynamics_problems(rig)
        q, _, _ = stream_arrays(rig)
        assert np.max(np.abs(q[-1] - req.goal)) <= 1e-6
        if req.cartesian:
            assert req.tcp_deviation(q) < PATH_DEVIATION
        else:
            assert req.joint_deviation(q) < JOINT_PATH_DEVIATION
        assert not rig.arm_faults()

    one()


# ----------------------------------------------------------------------------- modes

@pytest.mark.timeout(300)
def test_queue_replace_reject_under_random_request_timing(rig):
    seen = set()

    @settings(max_examples=3 * EXAMPLES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(mode=st.sampled_from(['queue', 'replace', 'reject']),
           first=st.sampled_from(['ptp', 'lin', 'circ']),
           fraction=st.floats(0.0, 1.2))
    def one(mode, first, fraction):
        go_home(rig)
        rig.set_mode(mode)
        a = Request(rig, first)
        va = a.send()
        assert va['event'] == 'accepted', va
        ra = va['request_id']
        after_status(rig, ra, 'started')
        time.sleep(fraction * a.plan.duration)
        busy = not rig.is_idle()
        b_goal = rig.robot.home + np.array([-0.4, 0.3, -0.3, 0.4, 0.5, -0.6])
        vb = rig.ptp(b_goal)
        rb = vb['request_id']
        moving_when_answered = vb.get('on_new_request') in ('queue', 'replace')
        if mode == 'reject' and vb['event'] == 'rejected':
            seen.add('reject')
            assert 'busy' in vb['reason'] and ra in vb['reason'], vb
            after_status(rig, ra, 'finished', 60.0)
            assert rig.wait_for(lambda: np.max(np.abs(rig.q() - a.goal)) <= 1e-6, 10.0)
        else:
            assert vb['event'] == 'accepted', (mode, vb)
            after_status(rig, rb, 'finished', 60.0)
            assert rig.wait_for(lambda: np.max(np.abs(rig.q() - b_goal)) <= 1e-6, 10.0)
            if mode == 'queue' or not moving_when_answered:
                after_status(rig, ra, 'finished', 5.0)
                assert not rig.events(ra, 'stopped')
            if mode == 'replace' and moving_when_answered:
                seen.add('replace')
                stopped = rig.events(ra, 'stopped') or rig.events(ra, 'finished')
                assert stopped, rig.events(ra)
                if rig.events(ra, 'stopped'):
                    text = [m.message for m in rig.status.messages
                            if f'request {ra} ' in m.message and 'stopped' in m.message]
                    assert any(f'replaced by request {rb}' in t for t in text), text
                # a controlled stop: velocity comes down to rest between the two motions
                q, qd, _ = stream_arrays(rig)
                speed = np.max(np.abs(qd) / rig.robot.max_velocity, axis=1)
                assert np.min(speed[1:-1]) <= 0.02, np.min(speed)
            if mode == 'queue' and busy:
                seen.add('queue')
        assert wait_quiet(rig)
        assert not dynamics_problems(rig)
        assert not rig.arm_faults()

    one()
    rig.set_mode('queue')
    assert seen, 'no request arrived while the first motion was running'


# ----------------------------------------------------------------------------- timing

@pytest.mark.timeout(180)
def test_request_right_after_finished_starts_from_the_goal(rig):
    """A script sends the next motion as soon as the last one finished.

    joint_states lag the final setpoint by a few ms: the next motion must still start at
    the goal (a resync to a stale joint_states would make the arm jump back).
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory
    go_home(rig)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
    plans = rig.record(JointTrajectory, '/trajectory_server/planned_trajectory',
                       qos=latched)
    # The topic is latched: the plan of an earlier test arrives first (at once or a little
    # later under load); let it in before counting, so it is never taken for a new plan.
    plans.wait_for_count(1, 2.0)
    home = rig.robot.home
    goals = [home + np.array([1.0, -0.5, 0.6, 0.8, -0.7, 1.2]), home]
    previous = rig.q()
    gaps = []
    for i in range(16):
        count = len(plans)
        v = rig.ptp(goals[i % 2])
        assert v['event'] == 'accepted', v
        assert plans.wait_for_count(count + 1, 10.0)
        msg = plans.messages[-1]
        assert np.allclose(msg.points[-1].positions, goals[i % 2], rtol=0, atol=1e-9)
        start = np.array(msg.points[0].positions)
        gaps.append(float(np.max(np.abs(start - previous))))
        after_status(rig, v['request_id'], 'finished', 30.0)
        previous = goals[i % 2]
    assert max(gaps) <= 1e-9, gaps
    assert not rig.arm_faults()
