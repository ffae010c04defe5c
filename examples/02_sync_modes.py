"""Multi-axis PTP: the three kinds of synchronisation.

- async: every axis on its own fastest profile; the motion lasts as long as the slowest.
- sync: the slowest axis sets the end time, the others are stretched to end with it.
- full: all axes share t_a, t_v and t_e, so the motion is a straight line in joint space.
  The shared times are the shortest that keep every axis within its own limits.

Run: python examples/02_sync_modes.py [--out DIR]   (writes sync_modes.png to DIR)
"""

import argparse
import pathlib

import matplotlib.pyplot as plt
import numpy as np

from cp_ptp_planner.core.ptp import plan_ptp

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument('--out', default='out/examples', help='directory for the plot')
out = pathlib.Path(parser.parse_args().out)
out.mkdir(parents=True, exist_ok=True)

start = np.zeros(3)
goal = np.array([0.5, 4.0, -2.0])               # rad
max_velocity = np.array([1.0, 1.0, 2.0])        # rad/s, one limit per axis
max_acceleration = np.array([0.1, 1.0, 2.0])    # rad/s^2

fig, axes = plt.subplots(1, 3, sharey=True, figsize=(10, 3))
for ax, sync in zip(axes, ('async', 'sync', 'full')):
    traj = plan_ptp(start, goal, max_velocity, max_acceleration, profile='trapezoid',
                    sync=sync)
    # phase_times: one row per axis, columns t_a, t_v, t_e.
    print(f'{sync:5s}: duration {traj.duration:.3f} s, phase times per axis:')
    for i, (t_a, t_v, t_e) in enumerate(traj.phase_times):
        print(f'         axis {i}: t_a {t_a:.3f}  t_v {t_v:.3f}  t_e {t_e:.3f}')
    t = np.linspace(0.0, traj.duration, 300)
    q, qd, qdd = traj.sample(t)                  # (N, 3) each
    # Every axis stays within its own limits, whatever the mode.
    assert np.all(np.abs(qd) <= max_velocity * (1 + 1e-9))
    assert np.all(np.abs(qdd) <= max_acceleration * (1 + 1e-9))
    ax.plot(t, qd)
    ax.set_title(sync)
    ax.set_xlabel('t [s]')
axes[0].set_ylabel('joint velocity [rad/s]')
fig.savefig(out / 'sync_modes.png', dpi=80)
print(f'wrote {out / "sync_modes.png"}')
