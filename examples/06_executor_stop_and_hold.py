"""The motion executor: a queue of motions, a setpoint per clock tick, stop and hold.

The ROS node only feeds the executor clock ticks; which setpoint belongs to time t is
decided here. A stop or a hold brakes along the planned path (it only slows the motion's
own clock down), within the acceleration limits; resume continues to the original goal.

Run: python examples/06_executor_stop_and_hold.py
"""

import numpy as np

from cp_ptp_planner.core.executor import Motion, MotionExecutor
from cp_ptp_planner.core.ptp import plan_ptp

v_max = np.array([1.0, 1.0])          # rad/s
a_max = np.array([2.0, 2.0])          # rad/s^2
rate = 250.0                          # ticks per second
executor = MotionExecutor(np.zeros(2), v_max, a_max)


def run(t0, t1):
    """Tick from t0 to t1; return the setpoints and print the events."""
    setpoints = []
    for t in np.arange(t0, t1, 1.0 / rate):
        sp = executor.tick(t)
        if sp.active:
            setpoints.append(sp)
        for event in executor.pop_events():
            print(f'  t = {event.time:6.3f} s: {event.kind} {event.request_id}')
    return setpoints


# Two motions queued at t = 0: the second starts where the first ends.
first = plan_ptp([0.0, 0.0], [1.0, 0.5], v_max, a_max, sync='full')
executor.submit(Motion(first, request_id='first'), 0.0)
second = plan_ptp(executor.planned_end(), [0.0, 1.0], v_max, a_max, sync='full')
executor.submit(Motion(second, request_id='second'), 0.0)
print(f'queued: {first.duration:.3f} s + {second.duration:.3f} s')
run(0.0, first.duration + second.duration + 0.1)

# Hold in the middle of a motion, wait, resume: the goal is still reached.
goal = np.array([1.5, -0.5])
motion = plan_ptp(executor.planned_end(), goal, v_max, a_max, sync='full')
executor.submit(Motion(motion, request_id='held one'), 10.0)
run(10.0, 10.5)
executor.hold(10.5)
held = run(10.5, 12.0)
print(f'held at {np.round(held[-1].q, 4)}, velocity {np.abs(held[-1].qd).max():.1e}')
executor.resume(12.0)
end = run(12.0, 16.0)
print(f'after resume: at {np.round(end[-1].q, 6)} (goal {goal})')

# Stop: brake to standstill and drop the queue.
motion = plan_ptp(executor.planned_end(), [0.0, 0.0], v_max, a_max, sync='full')
executor.submit(Motion(motion, request_id='stopped one'), 20.0)
before = run(20.0, 20.6)
executor.stop(20.6)
braking = run(20.6, 22.0)
accelerations = np.array([sp.qdd for sp in braking])
print(f'stopped at {np.round(braking[-1].q, 4)}; braking used at most '
      f'{np.max(np.abs(accelerations) / a_max) * 100:.1f} % of the acceleration limit')
# The stop stayed on the motion's straight joint-space line from its start to its goal.
start = before[0].q
direction = (np.zeros(2) - start) / np.linalg.norm(start)
offsets = [abs(direction[0] * (sp.q - start)[1] - direction[1] * (sp.q - start)[0])
           for sp in braking]
print(f'largest distance from the planned line while braking: {max(offsets):.1e} rad')
