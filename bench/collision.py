"""Cost of the collision check: per configuration and per plan, as a share of planning time.

Usage: ``python bench/collision.py [--quick] [--repeats N]``.

For the UR5 and the Panda, with the robot alone (self-collision pairs of its SRDF) and with
10 obstacles (boxes, spheres and cylinders around the path, none on it):

1. Per check: one configuration through the broad phase and the exact test
   (``CollisionScene.in_collision``), and one exact smallest distance
   (``CollisionScene.distance``), on 200 configurations near home; microseconds each.
2. Per plan: a 2 s LIN at 250 Hz (0.4375 m at 0.25 m/s and 1 m/s^2) and a full-speed PTP,
   planned by ``Planner`` with ``collision.enabled`` false and true, back to back in each
   repeat (the best of the repeats is kept). Printed: the configurations checked (samples
   plus the extra ones between them for ``collision.max_step`` 5 mm), the time the check
   took inside the plan, and the planning time without and with it. The goal is at most
   25 % more planning time for the LIN.

Absolute times are noisy on a shared machine; the ratios ``with / without`` come from the
same repeat and are what to read.
"""

import argparse
import os
import pathlib
import sys
import time

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from cp_ptp_planner.core.collision import Obstacle  # noqa: E402
from cp_ptp_planner.core.kinematics import RobotModel  # noqa: E402
from cp_ptp_planner.core.planner import Planner  # noqa: E402
from cp_ptp_planner.core.settings import PlannerSettings  # noqa: E402

LIN_LENGTH = 0.4375     # m: 2.0 s at 0.25 m/s and 1 m/s^2 (trapezoid)
DIRECTIONS = {'ur5': (0.0, -1.0, 0.0), 'panda': (0.0, -0.8, -0.6)}


def lin_goal(robot):
    """Goal of the 2 s LIN from the home pose."""
    start = robot.fk(robot.home)
    d = np.array(DIRECTIONS[robot.name], dtype=float)
    return pin.SE3(start.rotation, start.translation + LIN_LENGTH * d / np.linalg.norm(d))


def ptp_goal(robot):
    """Goal of the full-speed PTP: every joint 0.8 rad from home (inside the limits)."""
    return np.clip(robot.home + 0.8 * np.sign(np.arange(robot.n_joints) % 2 - 0.5),
                   robot.lower, robot.upper)


def obstacles_near(plan, count=10, seed=0):
    """``count`` obstacles 12-30 cm beside the TCP path, none touching the plan."""
    rng = np.random.default_rng(seed)
    out = []
    shapes = ('box', 'sphere', 'cylinder')
    for i in range(count):
        p = plan.tcp_positions[rng.integers(len(plan.tcp_positions))]
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        shape = shapes[i % 3]
        size = {'box': (0.06, 0.06, 0.06), 'sphere': (0.03,), 'cylinder': (0.03, 0.08)}[shape]
        centre = p + direction * rng.uniform(0.12, 0.3)
        out.append(Obstacle(f'o{i}', shape, size, pin.SE3(pin.exp3(rng.normal(size=3)),
                                                          centre)))
    return out


def free_obstacles(planner, plan, count=10):
    """Obstacles beside the TCP path that leave the plan free (tries a few seeds)."""
    for seed in range(500):
        candidates = obstacles_near(plan, count, seed)
        planner.set_obstacles(candidates)
        if all(not planner.collisions(q) for q in plan.positions):
            planner.set_obstacles([])
            return candidates
    raise RuntimeError('no free set of obstacles found')


def per_check(robot, obstacles, n=200):
    """Microseconds per in_collision and per distance on n configurations near home."""
    scene = robot.collision_scene(obstacles, 0.01)
    rng = np.random.default_rng(1)
    Q = np.clip(robot.home + rng.normal(scale=0.3, size=(n, robot.n_joints)),
                robot.lower, robot.upper)
    t = time.perf_counter()
    for q in Q:
        scene.in_collision(q)
    t_check = (time.perf_counter() - t) / n
    t = time.perf_counter()
    for q in Q:
        scene.distance(q)
    t_distance = (time.perf_counter() - t) / n
    return t_check * 1e6, t_distance * 1e6


def per_plan(planner, plan_fn, repeats):
    """Best planning times (s) without and with the check, checks, check time (s)."""
    best_off = best_on = best_check = np.inf
    checks = 0
    for _ in range(repeats):
        planner.settings = planner.settings.with_changes({'collision.enabled': False})
        t = time.perf_counter()
        plan_fn()
        best_off = min(best_off, time.perf_counter() - t)
        planner.settings = planner.settings.with_changes({'collision.enabled': True})
        t = time.perf_counter()
        plan = plan_fn()
        best_on = min(best_on, time.perf_counter() - t)
        best_check = min(best_check, plan.info['collision_time'])
        checks = plan.info['collision_checks']
    return best_off, best_on, checks, best_check


def main(argv=None):
    """Print the table; return 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer repeats')
    parser.add_argument('--repeats', type=int, default=None)
    args = parser.parse_args(argv)
    repeats = args.repeats or (2 if args.quick else 7)
    print(f'collision check cost, best of {repeats}; load average '
          f'{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')
    head = (f'{"robot":6} {"scene":10} {"motion":5} {"check us":>9} {"dist us":>8} '
            f'{"configs":>8} {"check ms":>9} {"plan ms off":>12} {"plan ms on":>11} '
            f'{"on/off":>7} {"check/off":>9}')
    print(head)
    print('-' * len(head))
    for name in ('ur5', 'panda'):
        robot = RobotModel.load(name)
        planner = Planner(robot, PlannerSettings(robot=name))
        planner.prepare_collisions()
        lin = lin_goal(robot)
        motions = (('lin', lambda: planner.plan_lin(robot.home, lin)),
                   ('ptp', lambda: planner.plan_ptp_joints(robot.home, [ptp_goal(robot)])))
        for scene_name in ('self only', '10 objects'):
            for motion, fn in motions:
                planner.set_obstacles([])
                obstacles = [] if scene_name == 'self only' else free_obstacles(planner, fn())
                planner.set_obstacles(obstacles)
                us_check, us_distance = per_check(robot, obstacles)
                off, on, checks, check = per_plan(planner, fn, repeats)
                print(f'{name:6} {scene_name:10} {motion:5} {us_check:9.1f} '
                      f'{us_distance:8.1f} {checks:8d} {check * 1e3:9.2f} {off * 1e3:12.2f} '
                      f'{on * 1e3:11.2f} {on / off:7.3f} {check / off:9.3f}')
    print('check us: one configuration (broad phase + exact); dist us: one exact smallest '
          'distance; configs: configurations checked per plan (samples + extra for 5 mm); '
          'check/off: the check time inside the plan over the planning time without it')
    return 0


if __name__ == '__main__':
    sys.exit(main())
