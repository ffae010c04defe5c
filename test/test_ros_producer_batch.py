"""The server's producer batch leaves the ring and the bookkeeping as grid point after point.

``TrajectoryServer._produce_run`` (a wake-up's grid points at once) against
``TrajectoryServer._produce`` (one by one), on stand-ins for the node's state: the same
executor, ring slots, verdict collection, missed counts, marks and refusals.
"""

from types import SimpleNamespace

from hypothesis import given, settings, strategies as st
import numpy as np

from cp_ptp_planner.core.executor import Motion, MotionExecutor
from cp_ptp_planner.core.ptp import plan_ptp
from cp_ptp_planner.ros.setpoint_ring import MISSED, ring_bytes, SetpointRing
from cp_ptp_planner.ros.setpoint_stream import MissedPeriods, SetpointGrid
from cp_ptp_planner.ros.trajectory_server import TrajectoryServer

PERIOD_NS = 1_000_000
SLOTS = 24


class Logger:
    def __init__(self):
        self.errors = []

    def error(self, text, throttle_duration_sec=None):
        self.errors.append(text)


class Producer:
    """The state ``_produce`` and ``_produce_run`` use, with the server's own methods."""

    _produce = TrajectoryServer._produce
    _produce_run = TrajectoryServer._produce_run
    _setpoint_to_publish = TrajectoryServer._setpoint_to_publish
    _collect_missed = TrajectoryServer._collect_missed
    _request_code = TrajectoryServer._request_code
    _refuse = TrajectoryServer._refuse
    _sleep_stream = TrajectoryServer._sleep_stream

    def __init__(self, ex, check_velocity):
        n = ex.n_joints
        self._executor = ex
        self.stream_process = SimpleNamespace(
            ring=SetpointRing(bytearray(ring_bytes(n, SLOTS)), n, SLOTS, init=True))
        self.grid = SetpointGrid(0, PERIOD_NS)
        self.robot = SimpleNamespace(lower=np.full(n, -4.0), upper=np.full(n, 4.0),
                                     max_velocity=check_velocity)
        self._pending = None
        self._missed = MissedPeriods()
        self._last_k = self._last_published_k = self._collected_k = None
        self._last_tick_t = 0.0
        self._last_setpoint_time = -1.0
        self.last_setpoint_stamp_ns = None
        self.published_setpoints = 0
        self._request_codes, self._request_ids = {}, {}
        self._next_code = 0
        self._stream_on = False
        self._why, self._tail = {}, None
        self.logger = Logger()

    def get_logger(self):
        return self.logger

    def _now(self):
        return 0.0

    def marks(self):
        ring = self.stream_process.ring
        return (self._last_k, self._last_published_k, self._collected_k, self._last_tick_t,
                self.last_setpoint_stamp_ns, self.published_setpoints,
                self._missed.snapshot(), self._executor._time, ring.produced,
                ring.ints.tobytes(), ring.values.tobytes(), self.logger.errors)


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(0.2, 1.5), min_size=3, max_size=3), st.booleans(), st.floats(0.3, 1.2),
       st.sampled_from([2, 3, 4]), st.lists(st.integers(0, 3), min_size=1, max_size=8))
def test_a_batch_of_grid_points_writes_the_slots_and_counts_of_one_by_one(
        goal, back, check, batch, stalls):
    # ``check``: the publish guard's velocity limit, a fraction of the executor's (some
    # setpoints refused); ``stalls``: the process's handled mark and a missed verdict now
    # and then, the same for both.
    vmax, amax = np.array([1.0, 1.5, 2.0]), np.array([3.0, 4.0, 5.0])
    start = np.zeros(3)
    plan = plan_ptp(start, np.array(goal) * (-1.0 if back else 1.0), vmax, amax, sync='sync')
    ex = MotionExecutor(start, vmax, amax)
    ex.submit(Motion(plan, '1', 'ptp'), 0.0)
    both = [Producer(ex.snapshot(), vmax * check), Producer(ex.snapshot(), vmax * check)]
    batched, single = both
    end = int(plan.duration / (PERIOD_NS * 1e-9)) + 3 * batch
    taken, k, wake = 0, 0, 0
    while k <= end:
        last = k + batch - 1
        events = [[], []]
        j = k
        while j <= last:         # StreamThread.step(k, last) with _stream_step's choice
            if j < last and batched._produce_run(j, last):
                taken += 1
                j = last + 1
            else:
                events[0] += batched._produce(j)[2]
                j += 1
        for j in range(k, last + 1):
            events[1] += single._produce(j)[2]
        assert [(e.kind, e.request_id, e.time) for e in events[0]] == \
            [(e.kind, e.request_id, e.time) for e in events[1]]
        assert batched.marks() == single.marks()
        stall = stalls[wake % len(stalls)]
        if stall:
            handled = last - stall
            for p in both:
                ring = p.stream_process.ring
                if stall == 2 and ring.verdict(handled) is not None:
                    ring.mark(handled, MISSED)
                ring.set_handled(handled)
        k, wake = last + 1, wake + 1
    assert taken > 0, 'the motion was never produced as a batch'
    if check < 1.0 and np.any(np.abs(plan.sample(plan.duration / 2)[1]) > vmax * check):
        assert single.logger.errors, 'setpoints were expected to be refused'
