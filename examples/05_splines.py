"""Splines through points: cubic Hermite and chained cubic Bezier.

Both pass through every given point with a continuous tangent. The Hermite spline takes
its tangents from the neighbouring points (Catmull-Rom); the Bezier chain builds two
control points per segment from the same tangents scaled by tau: tau = 1 is the same
curve as the Hermite spline, a larger tau swings wider through the corners.

Run: python examples/05_splines.py [--out DIR]   (writes splines.png to DIR)
"""

import argparse
import pathlib

import matplotlib.pyplot as plt
import numpy as np

from cp_ptp_planner.core.paths import BezierSplinePath, HermiteSplinePath

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument('--out', default='out/examples', help='directory for the plot')
out = pathlib.Path(parser.parse_args().out)
out.mkdir(parents=True, exist_ok=True)

# A zigzag in the x-y plane (m).
points = np.array([[0.0, 0.0, 0.0], [0.1, 0.1, 0.0], [0.2, 0.0, 0.0], [0.3, 0.1, 0.0]])
paths = {
    'hermite': HermiteSplinePath(points),
    'bezier tau 1': BezierSplinePath(points, tau=1.0),
    'bezier tau 1.3': BezierSplinePath(points, tau=1.3),
}

fig, ax = plt.subplots(figsize=(6, 3))
for name, path in paths.items():
    # Paths are parametrised by arc length s in metres (vectorised).
    xyz = path.positions(np.linspace(0.0, path.length, 300))
    # The curve passes through every point: at the arc lengths path.knots.
    gap = np.abs(path.positions(path.knots) - points).max()
    print(f'{name:15s}: length {path.length:.4f} m, passes the points within {gap:.1e} m')
    ax.plot(xyz[:, 0], xyz[:, 1], label=name)
ax.plot(points[:, 0], points[:, 1], 'ko')
ax.set_aspect('equal')
ax.legend(fontsize=8)
fig.savefig(out / 'splines.png', dpi=80)
print(f'wrote {out / "splines.png"}')
