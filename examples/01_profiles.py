"""The two 1-D velocity profiles: trapezoid and sine-squared.

A profile moves a path parameter s from 0 to a distance with zero velocity at both ends,
in three phases: accelerate until t_a, cruise until t_v, decelerate until t_e. The
trapezoid accelerates with a constant a_max (a jump in acceleration at each phase
change); the sine-squared profile ramps its acceleration up and down smoothly
(a = a_max sin^2(pi t / t_a)), which costs time: its ramps are twice as long.

Run: python examples/01_profiles.py [--out DIR]   (writes profiles.png to DIR)
"""

import argparse
import pathlib

import matplotlib.pyplot as plt
import numpy as np

from cp_ptp_planner.core.profiles import make_profile

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument('--out', default='out/examples', help='directory for the plot')
out = pathlib.Path(parser.parse_args().out)
out.mkdir(parents=True, exist_ok=True)

# 10 units at most 2 units/s and 1 unit/s^2: long enough to reach the cruise velocity.
for kind in ('trapezoid', 'sine'):
    p = make_profile(kind, 10.0, 2.0, 1.0)
    print(f'{kind:9s}: t_a = {p.accel_time:.3f} s, t_v = {p.decel_start:.3f} s, '
          f't_e = {p.duration:.3f} s, peak velocity {p.peak_velocity:.3f}')

# Too short to reach v_max: the cruise phase vanishes (a triangle, or a pure sine bump).
short = make_profile('trapezoid', 1.0, 2.0, 1.0)
print(f'short move: peak velocity {short.peak_velocity:.3f} = sqrt(a s) = {np.sqrt(1.0):.3f}')

# Stretched to a given duration (how synchronous PTP slows the other axes): the ramps
# keep their acceleration, only the cruise velocity drops.
slow = make_profile('sine', 10.0, 2.0, 1.0, duration=12.0)
print(f'stretched to {slow.duration:.1f} s: cruise velocity {slow.peak_velocity:.4f}')

# sample() is vectorised: one call for the whole time grid.
fig, axes = plt.subplots(3, 1, sharex=True, figsize=(6, 6))
for kind in ('trapezoid', 'sine'):
    p = make_profile(kind, 10.0, 2.0, 1.0)
    t = np.linspace(0.0, p.duration, 500)
    for ax, values, label in zip(axes, p.sample(t), ('s', 'v', 'a')):
        ax.plot(t, values, label=kind)
        ax.set_ylabel(label)
axes[0].legend()
axes[-1].set_xlabel('t [s]')
fig.savefig(out / 'profiles.png', dpi=80)
print(f'wrote {out / "profiles.png"}')
