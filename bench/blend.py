"""Fly-by blending: cycle time and corner behaviour of two programs at several radii.

Run: ``.venv/bin/python bench/blend.py [--robot ur5|panda]``. Prints two tables:

1. a palletising-like program (four stations round a 0.3 m x 0.2 m rectangle: PTP above
   each station, LIN down 0.1 m, LIN up; eight LINs with PTPs between) and a weld seam
   (LIN, CIRC, LIN) at radii 0, 0.01, 0.03 and 0.1 m: cycle time (and its ratio to the
   exact-stop run, radius 0, of the same run), peak joint velocity and acceleration as
   fractions of the limits, the lowest TCP speed through each blended corner (the smallest
   and the largest of them; the TCP stops at the other junctions), the largest distance by
   which the TCP misses a corner point, how many junctions were blended (the palletising
   program's four bottom points reverse the direction: exact stops) and the planning time;
2. the cases that made MoveIt's Pilz sequence planner fail, each with its result.

Planning times depend on the machine and its load; the other columns do not.
"""

import argparse
import time

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core.errors import PlanningError
from cp_ptp_planner.core.planner import load_robot, Planner, SequenceItem
from cp_ptp_planner.core.settings import PlannerSettings

RADII = (0.0, 0.01, 0.03, 0.1)
UR5_START = np.array([0.0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0])


def start_of(robot):
    return UR5_START.copy() if robot.n_joints == 6 else np.array(robot.home, dtype=float)


def palletising(planner, q0):
    p0 = planner.tcp_pose(q0)
    R = p0.rotation
    above = p0.translation + [-0.15, -0.1, 0.05]
    items = []
    for dx, dy in ((0.0, 0.0), (0.3, 0.0), (0.3, 0.2), (0.0, 0.2)):
        top = pin.SE3(R, above + [dx, dy, 0.0])
        bottom = pin.SE3(R, above + [dx, dy, -0.1])
        items += [SequenceItem('ptp_pose', top), SequenceItem('lin', bottom),
                  SequenceItem('lin', top)]
    return items


def weld_seam(planner, q0):
    p0 = planner.tcp_pose(q0)
    R = p0.rotation
    a = p0.translation + [0.08, 0.0, 0.0]
    b = a + [0.06, 0.06, 0.0]
    via = a + [0.06 * np.sin(np.pi / 4), 0.06 * (1 - np.cos(np.pi / 4)), 0.0] + [0.01, 0, 0]
    return [SequenceItem('lin', pin.SE3(R, a)), SequenceItem('circ', (via, pin.SE3(R, b))),
            SequenceItem('lin', pin.SE3(R, b + [0.0, 0.1, 0.0]))]


def corner_figures(plan):
    """Lowest TCP speed in each transition and how far it passes from the corner."""
    P = plan.tcp_positions
    speed = np.linalg.norm(np.diff(P, axis=0), axis=1) / np.diff(plan.times)
    lows, misses, blended = [], [], 0
    for b in plan.info['blends']:
        if b['radius'] <= 0.0:
            continue
        blended += 1
        t0, t1 = b['window']
        inside = (plan.times[:-1] >= t0) & (plan.times[:-1] <= t1)
        lows.append(float(speed[inside].min()))
        d = np.linalg.norm(P[:-1][inside] - np.array(b['center']), axis=1)
        misses.append(float(d.min()))
    return lows, misses, blended


def program_table(planner, q0):
    rows = []
    for name, build in (('palletising', palletising), ('weld seam', weld_seam)):
        items = build(planner, q0)
        reference = None
        for r in RADII:
            planner.settings = planner.settings.with_changes({'blend_radius': r})
            started = time.perf_counter()
            plan = planner.plan_sequence(q0, items)
            elapsed = time.perf_counter() - started
            reference = plan.duration if reference is None else reference
            lows, misses, blended = corner_figures(plan)
            rows.append((name, r, plan.duration, plan.duration / reference,
                         plan.peak_velocity_fraction, plan.peak_acceleration_fraction,
                         min(lows) if lows else 0.0, max(lows) if lows else 0.0,
                         max(misses) if misses else 0.0, blended, len(plan.info['blends']),
                         elapsed))
    print('| program | radius m | cycle s | vs stop | peak v/limit | peak a/limit | '
          'blended corner speed min..max m/s | max corner miss mm | blended | planning s |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    for (name, r, dur, ratio, pv, pa, lo, hi, miss, blended, total, elapsed) in rows:
        corners = f'{lo:.3f}..{hi:.3f} | {miss * 1000:.1f}' if blended else '- | -'
        print(f'| {name} | {r:g} | {dur:.3f} | {ratio:.3f} | {pv:.3f} | {pa:.3f} | '
              f'{corners} | {blended}/{total} | {elapsed:.2f} |')


def pilz_cases(planner, robot, q0):
    p0 = planner.tcp_pose(q0)
    R = p0.rotation
    slow = {'cartesian.max_velocity': 0.025, 'cartesian.max_acceleration': 0.1,
            'ptp.velocity_scaling': 0.1, 'ptp.acceleration_scaling': 0.1}
    base = np.array([0.4, -0.25, 0.35]) if robot.n_joints == 6 else \
        np.array([0.45, -0.25, 0.4])
    cases = []
    for r in (0.02, 0.045, 0.07):
        items = [SequenceItem('ptp_pose', pin.SE3(R, base), 0.0),
                 SequenceItem('lin', pin.SE3(R, base + [0.0, 0.5, 0.0]), r),
                 SequenceItem('lin', pin.SE3(R, base + [0.0, 0.0, 0.1]))]
        cases.append((f'hairpin LIN-LIN at 0.1 speed, r={r:g}', slow, items))
    corners = [[0.2, 0.0, 0.0], [0.2, 0.2, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.0]]
    cases.append(('PTP goals 0.2 m apart, r=0.099', {},
                  [SequenceItem('ptp_pose', pin.SE3(R, p0.translation + c), 0.099)
                   for c in corners]))
    turn = pin.utils.rpyToMatrix(0.0, 0.0, 1.5)
    cases.append(('1.5 rad turn inside a 5 cm sphere', {},
                  [SequenceItem('lin', pin.SE3(R, p0.translation + [0.1, 0.0, 0.0]), 0.05),
                   SequenceItem('lin', pin.SE3(R @ turn, p0.translation + [0.1, 0.1, 0.0]))]))
    print('| case | result | radii used m | cycle s (stop s) | peak v/limit | peak a/limit '
          '| times strictly increasing |')
    print('|---|---|---|---|---|---|---|')
    default = planner.settings
    for name, flat, items in cases:
        planner.settings = default.with_changes(flat)
        try:
            plan = planner.plan_sequence(q0, items)
        except PlanningError as err:
            print(f'| {name} | refused: {err} | | | | | |')
            continue
        reasons = '; '.join(b['reason'] for b in plan.info['blends'] if b['reason'])
        result = 'blended' if any(b['radius'] > 0 for b in plan.info['blends']) else 'stopped'
        if reasons:
            result += f' ({reasons})'
        increasing = bool(np.all(np.diff(plan.times) > 0.0))
        print(f'| {name} | {result} | {plan.info["blend_radii"]} | {plan.duration:.3f} '
              f'({plan.info["exact_stop_duration"]:.3f}) | {plan.peak_velocity_fraction:.3f} | '
              f'{plan.peak_acceleration_fraction:.3f} | {increasing} |')
    planner.settings = default


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--robot', default='ur5')
    args = parser.parse_args()
    settings = PlannerSettings.from_flat({'robot': args.robot})
    robot = load_robot(settings)
    planner = Planner(robot, settings)
    q0 = start_of(robot)
    print(f'robot {args.robot}, cartesian limits 0.25 m/s, 1 m/s^2; joint limits of the model')
    print()
    program_table(planner, q0)
    print()
    pilz_cases(planner, robot, q0)


if __name__ == '__main__':
    main()
