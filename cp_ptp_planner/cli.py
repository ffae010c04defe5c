r"""``cp-ptp-plan``: plan one motion offline (no ROS graph), print a report, write CSV/PNG.

Examples (UR5, starting from its home configuration)::

    cp-ptp-plan fk                                     # the TCP pose at home
    cp-ptp-plan ptp --goal 0.5 -1.2 1.4 -1.8 -1.57 0.3 --profile sine --sync full
    cp-ptp-plan lin --goal 0.3 0.2 0.4 0 1 0 0 --csv lin.csv --plot lin.png
    cp-ptp-plan circ --via 0.4 0.1 0.5 --goal 0.3 0.25 0.4 0 1 0 0
    cp-ptp-plan spline --kind bezier --tau 1.3 \
        --points 0.4 0.1 0.5 0 1 0 0  0.3 0.2 0.45 0 1 0 0

Joint values are radians (metres for prismatic joints), in the order of the robot's
planned joints (``cp-ptp-plan fk`` lists them). Poses are ``x y z qx qy qz qw``: the
position of the tip frame in the base frame in metres and its orientation as a unit
quaternion (ROS order, ``w`` last). A spline starts at the start pose (the TCP at
``--start``) and passes through every pose given with ``--points`` (7 numbers per pose,
or one pose per line in ``--points-file``).

The CSV file holds the sampled joint trajectory, one row per sample at ``--rate``, with
the header ``time,<joint>_pos...,<joint>_vel...,<joint>_acc...`` (s, rad, rad/s,
rad/s^2). Bad arguments and infeasible motions exit with status 2 and a message.
"""

import argparse
import csv
from dataclasses import dataclass
import math
import sys

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core.errors import PlanningError
from cp_ptp_planner.core.settings import SPECS

PROG = 'cp-ptp-plan'


class CliError(Exception):
    """A bad argument found after parsing (wrong count, not a unit quaternion, ...)."""


@dataclass
class PlannedMotion:
    """One planned motion with what the report and the plot need.

    :param kind: description, e.g. ``'PTP (sine, full)'``.
    :param joint: the joint trajectory (``duration`` + ``sample``, or sampled arrays).
    :param start: ``(n,)`` start configuration.
    :param cartesian: the Cartesian plan of a CP motion, ``None`` for PTP.
    :param points: ``(k, 3)`` programmed TCP points (start, via, goal, spline points).
    :param center: ``(3,)`` circle centre of a CIRC.
    :param slowdown: slow-down factor of a CP motion (1: not slowed), ``None`` for PTP.
    :param deviation: largest TCP deviation from the Cartesian path, m (CP only).
    """

    kind: str
    joint: object
    start: np.ndarray
    cartesian: object = None
    points: np.ndarray = None
    center: np.ndarray = None
    slowdown: float = None
    deviation: float = None


def _floats(text_values, what):
    values = []
    for text in text_values:
        try:
            value = float(text)
        except ValueError:
            raise CliError(f'{what}: {text!r} is not a number') from None
        if not math.isfinite(value):
            raise CliError(f'{what}: {text!r} is not a finite number')
        values.append(value)
    return np.array(values)


def joint_vector(values, robot, what):
    """Check a list of joint values against the robot's joints.

    :param values: sequence of numbers (rad or m).
    :param robot: the :class:`~cp_ptp_planner.core.kinematics.RobotModel`.
    :param what: option name for the message, e.g. ``'--goal'``.
    :returns: ``(n,)`` array.
    :raises CliError: wrong count.
    """
    q = np.asarray(values, dtype=float)
    n = len(robot.joint_names)
    if q.shape != (n,):
        raise CliError(
            f'{what} needs {n} joint values for {robot.name} '
            f'({" ".join(robot.joint_names)}), got {q.size}')
    return q


def pose_from_values(values, what):
    """Build a pose from ``x y z qx qy qz qw``.

    The quaternion must have unit norm to within 1e-3 (values typed with 4 decimals are
    fine); it is then normalised.

    :param values: 7 numbers.
    :param what: option name for the message.
    :returns: ``pinocchio.SE3``.
    :raises CliError: wrong count, zero or clearly unnormalised quaternion.
    """
    v = np.asarray(values, dtype=float)
    if v.shape != (7,):
        raise CliError(f'{what} needs 7 numbers: x y z qx qy qz qw (m, unit quaternion), '
                       f'got {v.size}')
    quat = v[3:]
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > 1e-3:
        raise CliError(
            f'{what}: the quaternion ({" ".join(f"{x:g}" for x in quat)}) has norm '
            f'{norm:.6g}; give a unit quaternion qx qy qz qw (norm 1), e.g. 0 0 0 1')
    rotation = pin.Quaternion(quat / norm).matrix()
    return pin.SE3(rotation, v[:3].copy())


def pose_values(pose):
    """Turn a pose into ``x y z qx qy qz qw``.

    :param pose: ``pinocchio.SE3``.
    :returns: ``(7,)`` array.
    """
    quat = pin.Quaternion(pose.rotation).coeffs()
    if quat[3] < 0.0:
        quat = -quat
    return np.concatenate([pose.translation, quat])


def poses_from_values(values, what):
    """Split a flat list of numbers into poses of 7 numbers each.

    :param values: ``7 k`` numbers.
    :param what: option name for the message.
    :returns: list of ``pinocchio.SE3``.
    :raises CliError: the count is not a positive multiple of 7.
    """
    v = np.asarray(values, dtype=float)
    if v.size == 0 or v.size % 7:
        raise CliError(f'{what} needs 7 numbers per pose (x y z qx qy qz qw), got {v.size} '
                       f'numbers ({v.size // 7} pose(s) and {v.size % 7} left over)')
    return [pose_from_values(v[i:i + 7], f'{what} pose {i // 7 + 1}')
            for i in range(0, v.size, 7)]


def read_points_file(path):
    """Read spline poses, one ``x y z qx qy qz qw`` per line (spaces or commas).

    Empty lines and lines starting with ``#`` are skipped.

    :param path: text file.
    :returns: list of ``pinocchio.SE3``.
    :raises CliError: unreadable file or a malformed line (with its number).
    """
    try:
        with open(path, encoding='utf-8') as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise CliError(f'--points-file: cannot read {path}: {e.strerror}') from None
    poses = []
    for number, line in enumerate(lines, start=1):
        text = line.split('#', 1)[0].replace(',', ' ').split()
        if not text:
            continue
        values = _floats(text, f'--points-file {path} line {number}')
        poses.append(pose_from_values(values, f'--points-file {path} line {number}'))
    if not poses:
        raise CliError(f'--points-file {path} contains no pose')
    return poses


def sampled_joint_arrays(trajectory, rate):
    """Sample a joint trajectory at ``rate``; arrays are used as they are.

    :param trajectory: ``duration`` + ``sample(t)``, or ``times``/``positions``/... arrays.
    :param rate: Hz.
    :returns: ``(times, q, qd, qdd)``.
    """
    from cp_ptp_planner.plotting import joint_samples
    js = joint_samples(trajectory, rate)
    return js.times, js.positions, js.velocities, js.accelerations


def write_csv(path, joint_names, times, q, qd, qdd):
    """Write the sampled joint trajectory as CSV.

    Header: ``time,<joint>_pos...,<joint>_vel...,<joint>_acc...``.

    :param path: output file.
    :param joint_names: column name stems.
    :param times: ``(N,)`` s.
    :param q: ``(N, n)`` rad.
    :param qd: ``(N, n)`` rad/s.
    :param qdd: ``(N, n)`` rad/s^2.
    """
    header = (['time'] + [f'{j}_pos' for j in joint_names] + [f'{j}_vel' for j in joint_names]
              + [f'{j}_acc' for j in joint_names])
    with open(path, 'w', newline='', encoding='utf-8') as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for row in np.column_stack([times, q, qd, qdd]):
            writer.writerow([repr(float(x)) for x in row])


def read_csv(path):
    """Read a CSV written by :func:`write_csv`.

    :param path: the file.
    :returns: ``(joint_names, times, q, qd, qdd)``.
    """
    with open(path, newline='', encoding='utf-8') as f:
        rows = list(csv.reader(f))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    n = (len(header) - 1) // 3
    names = [h[:-len('_pos')] for h in header[1:1 + n]]
    return names, data[:, 0], data[:, 1:1 + n], data[:, 1 + n:1 + 2 * n], data[:, 1 + 2 * n:]


# ----------------------------------------------------------------------------- parser


def _add_common(p):
    p.add_argument('--robot', default='ur5',
                   help='example-robot-data robot name (ur5, panda, ...); default ur5')
    p.add_argument('--start', nargs='+', metavar='Q',
                   help='start configuration, one value per joint (rad); default: home')
    p.add_argument('--rate', type=float, default=float(SPECS['sampling_rate'].default),
                   help='sampling rate of the CSV and of the CP re-timing, Hz '
                        f'(default {SPECS["sampling_rate"].default})')
    p.add_argument('--csv', metavar='FILE', help='write the sampled joint trajectory')
    p.add_argument('--plot', metavar='FILE.png', help='write a PNG of the motion')


def _add_cartesian(p):
    for name, unit in (('max_velocity', 'm/s'), ('max_acceleration', 'm/s^2'),
                       ('max_angular_velocity', 'rad/s'),
                       ('max_angular_acceleration', 'rad/s^2')):
        default = SPECS[f'cartesian.{name}'].default
        p.add_argument('--' + name.replace('_', '-'), type=float, default=default,
                       help=f'TCP limit, {unit} (default {default:g})')
    p.add_argument('--profile', choices=SPECS['cartesian.profile'].choices,
                   default=SPECS['cartesian.profile'].default,
                   help='profile of the path parameter (default %(default)s)')


def _add_orientation(p):
    p.add_argument('--orientation', choices=SPECS['cartesian.orientation'].choices,
                   default=SPECS['cartesian.orientation'].default,
                   help='orientation interpolation: slerp (about one axis) or euler (the '
                        "lecture's linear roll-pitch-yaw); default %(default)s")


def build_parser():
    """Build the argument parser of ``cp-ptp-plan``.

    :returns: an ``argparse.ArgumentParser``.
    """
    parser = argparse.ArgumentParser(
        prog=PROG, description='Plan a PTP or CP motion offline: report, CSV, plot.',
        epilog='Poses are x y z qx qy qz qw (m, unit quaternion, tip frame in the base '
               'frame). Exit status 2 on bad arguments or an infeasible motion.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)

    p = sub.add_parser('ptp', help='joint-space PTP motion to a joint goal')
    p.add_argument('--goal', nargs='+', metavar='Q', required=True,
                   help='goal configuration, one value per joint (rad)')
    p.add_argument('--profile', choices=SPECS['ptp.profile'].choices,
                   default=SPECS['ptp.profile'].default,
                   help='velocity profile (default %(default)s)')
    p.add_argument('--sync', choices=SPECS['ptp.sync'].choices,
                   default=SPECS['ptp.sync'].default,
                   help='axis synchronisation (default %(default)s)')
    p.add_argument('--velocity-scaling', type=float, default=1.0,
                   help='fraction of the joint velocity limits, (0, 1] (default 1)')
    p.add_argument('--acceleration-scaling', type=float, default=1.0,
                   help='fraction of the joint acceleration limits, (0, 1] (default 1)')
    p.add_argument('--duration', type=float,
                   help='requested duration, s (stretched; rejected if too short)')
    _add_common(p)

    p = sub.add_parser('lin', help='Cartesian straight line to a pose')
    p.add_argument('--goal', nargs=7, metavar=('X', 'Y', 'Z', 'QX', 'QY', 'QZ', 'QW'),
                   required=True, help='goal pose')
    _add_cartesian(p)
    _add_orientation(p)
    _add_common(p)

    p = sub.add_parser('circ', help='Cartesian circular arc through a via point to a pose')
    p.add_argument('--via', nargs=3, metavar=('X', 'Y', 'Z'), required=True,
                   help='intermediate point on the arc (position only), m')
    p.add_argument('--goal', nargs=7, metavar=('X', 'Y', 'Z', 'QX', 'QY', 'QZ', 'QW'),
                   required=True, help='goal pose')
    _add_cartesian(p)
    _add_orientation(p)
    _add_common(p)

    p = sub.add_parser('spline', help='Cartesian spline from the start pose through poses')
    group = p.add_mutually_exclusive_group(required=True)
    group.add_argument('--points', nargs='+', metavar='V',
                       help='poses after the start pose, 7 numbers each: '
                            'x y z qx qy qz qw [x y z qx qy qz qw ...]')
    group.add_argument('--points-file', metavar='FILE',
                       help='poses after the start pose, one "x y z qx qy qz qw" per line')
    p.add_argument('--kind', choices=SPECS['spline.kind'].choices,
                   default=SPECS['spline.kind'].default,
                   help='spline type (default %(default)s)')
    p.add_argument('--tau', type=float, default=SPECS['spline.tau'].default,
                   help='tangent length factor of the supporting points (default 1)')
    _add_cartesian(p)
    _add_common(p)

    p = sub.add_parser('fk', help='print the joint names and the TCP pose of a configuration')
    p.add_argument('--robot', default='ur5', help='robot name (default ur5)')
    p.add_argument('--q', nargs='+', metavar='Q',
                   help='configuration, one value per joint (rad); default: home')
    return parser


# ----------------------------------------------------------------------------- planning


def _cartesian_limits(args):
    from cp_ptp_planner.core.cartesian import CartesianLimits
    return CartesianLimits(args.max_velocity, args.max_acceleration,
                           args.max_angular_velocity, args.max_angular_acceleration)


def _check_rate(rate):
    if not (math.isfinite(rate) and rate > 0.0):
        raise CliError(f'--rate must be a positive number of Hz, got {rate:g}')


def plan_from_args(args, robot):
    """Plan the motion that ``args`` describe.

    :param args: parsed arguments (``ptp``, ``lin``, ``circ`` or ``spline``).
    :param robot: the robot model.
    :returns: a :class:`PlannedMotion`.
    :raises CliError: malformed values.
    :raises PlanningError: the planner refused the motion.
    """
    _check_rate(args.rate)
    start = (robot.home.copy() if args.start is None
             else joint_vector(_floats(args.start, '--start'), robot, '--start'))
    robot.check_limits(start)
    if args.command == 'ptp':
        from cp_ptp_planner.core.ptp import plan_ptp
        goal = joint_vector(_floats(args.goal, '--goal'), robot, '--goal')
        for name, value in (('--velocity-scaling', args.velocity_scaling),
                            ('--acceleration-scaling', args.acceleration_scaling)):
            if not (0.0 < value <= 1.0):
                raise CliError(f'{name} must be in (0, 1], got {value:g}')
        kwargs = {}
        if args.duration is not None:
            kwargs['duration'] = args.duration
        traj = plan_ptp(start, goal, robot.max_velocity, robot.max_acceleration,
                        profile=args.profile, sync=args.sync,
                        velocity_scaling=args.velocity_scaling,
                        acceleration_scaling=args.acceleration_scaling,
                        lower=robot.lower, upper=robot.upper,
                        joint_names=list(robot.joint_names), **kwargs)
        return PlannedMotion(f'PTP ({args.profile}, {args.sync})', traj, start)
    from cp_ptp_planner.core.cartesian import plan_circ, plan_lin, plan_spline
    limits = _cartesian_limits(args)
    start_pose = robot.fk(start)
    if args.command == 'lin':
        goal = pose_from_values(_floats(args.goal, '--goal'), '--goal')
        ct = plan_lin(start_pose, goal, limits, profile=args.profile,
                      orientation=args.orientation)
        kind = f'LIN ({args.profile})'
    elif args.command == 'circ':
        via = _floats(args.via, '--via')
        goal = pose_from_values(_floats(args.goal, '--goal'), '--goal')
        ct = plan_circ(start_pose, via, goal, limits, profile=args.profile,
                       orientation=args.orientation)
        kind = f'CIRC ({args.profile})'
    else:
        if args.points_file is not None:
            poses = read_points_file(args.points_file)
        else:
            poses = poses_from_values(_floats(args.points, '--points'), '--points')
        if not (math.isfinite(args.tau) and args.tau > 0.0):
            raise CliError(f'--tau must be a positive number, got {args.tau:g}')
        if np.linalg.norm(poses[0].translation - start_pose.translation) > 1e-6:
            poses = [start_pose] + poses
        ct = plan_spline(poses, limits, kind=args.kind, tau=args.tau, profile=args.profile)
        kind = f'{args.kind} spline (tau {args.tau:g}, {args.profile})'
    points = np.asarray(ct.waypoints, dtype=float)
    center = ct.circle_center
    from cp_ptp_planner.core.joint_path import to_joint_trajectory
    jt = to_joint_trajectory(ct, robot, start, args.rate)
    deviation = getattr(jt, 'max_path_deviation', None)
    return PlannedMotion(kind, jt, start, ct, points, center,
                         float(getattr(jt, 'slowdown_factor', 1.0)),
                         None if deviation is None else float(deviation))


def report_lines(plan, robot, times, q, qd, qdd):
    """Lines of the printed report: duration, per-joint peaks against limits, slow-down.

    :param plan: a :class:`PlannedMotion`.
    :param robot: the robot model.
    :param times: ``(N,)`` sample times.
    :param q: ``(N, n)``.
    :param qd: ``(N, n)``.
    :param qdd: ``(N, n)``.
    :returns: list of strings.
    """
    vel = np.max(np.abs(qd), axis=0) if len(times) else np.zeros(len(robot.joint_names))
    acc = np.max(np.abs(qdd), axis=0) if len(times) else np.zeros(len(robot.joint_names))
    rate = 1.0 / float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    lines = [f'{plan.kind} on {robot.name}: duration {times[-1]:.4f} s, '
             f'{len(times)} samples at {rate:.0f} Hz']
    width = max(len(j) for j in robot.joint_names)
    lines.append(f'  {"joint":<{width}}  {"start":>8}  {"end":>8}  '
                 f'{"peak vel":>9} {"limit":>6} {"%":>5}  {"peak acc":>9} {"limit":>6} {"%":>5}')
    for i, name in enumerate(robot.joint_names):
        lines.append(
            f'  {name:<{width}}  {q[0, i]:8.4f}  {q[-1, i]:8.4f}  '
            f'{vel[i]:9.4f} {robot.max_velocity[i]:6.2f} '
            f'{100.0 * vel[i] / robot.max_velocity[i]:5.1f}  '
            f'{acc[i]:9.4f} {robot.max_acceleration[i]:6.2f} '
            f'{100.0 * acc[i] / robot.max_acceleration[i]:5.1f}')
    vf = vel / robot.max_velocity
    af = acc / robot.max_acceleration
    lines.append(f'  peak velocity {100.0 * vf.max():.1f} % of the limit '
                 f'({robot.joint_names[int(vf.argmax())]}), peak acceleration '
                 f'{100.0 * af.max():.1f} % ({robot.joint_names[int(af.argmax())]}) '
                 '[units: rad, rad/s, rad/s^2]')
    if plan.slowdown is not None:
        text = f'  slow-down factor {plan.slowdown:.3f}'
        text += (' (slowed to respect the joint limits)' if plan.slowdown > 1.0 + 1e-9
                 else ' (the Cartesian limits alone set the timing)')
        if plan.deviation is not None:
            text += f'; max TCP path deviation {1000.0 * plan.deviation:.3f} mm'
        lines.append(text)
    return lines


def _plot(plan, robot, path):
    from cp_ptp_planner.plotting import plot_joint_trajectory, TcpPath
    positions = sampled_joint_arrays(plan.joint, 100.0)[1]
    tcp, _ = robot.fk_batch(positions)
    points = plan.points if plan.points is not None else tcp[[0, -1]]
    return plot_joint_trajectory(
        plan.joint, path, joint_names=robot.joint_names,
        max_velocity=robot.max_velocity, max_acceleration=robot.max_acceleration,
        tcp=TcpPath(plan.kind, tcp, points, plan.center),
        title=f'{plan.kind} on {robot.name}')


def _run(args, out):
    from cp_ptp_planner.core.kinematics import RobotModel
    robot = RobotModel.load(args.robot)
    if args.command == 'fk':
        q = (robot.home.copy() if args.q is None
             else joint_vector(_floats(args.q, '--q'), robot, '--q'))
        pose = robot.fk(q)
        print(f'{robot.name}: joints {" ".join(robot.joint_names)}', file=out)
        print(f'q:    {" ".join(f"{x:.6g}" for x in q)}', file=out)
        print(f'pose: {" ".join(f"{x:.6f}" for x in pose_values(pose))}  '
              f'(x y z qx qy qz qw of {robot.tip_frame} in {robot.base_frame})', file=out)
        return 0
    plan = plan_from_args(args, robot)
    times, q, qd, qdd = sampled_joint_arrays(plan.joint, args.rate)
    for line in report_lines(plan, robot, times, q, qd, qdd):
        print(line, file=out)
    if args.csv:
        write_csv(args.csv, robot.joint_names, times, q, qd, qdd)
        print(f'CSV: {args.csv} ({len(times)} rows)', file=out)
    if args.plot:
        print(f'plot: {_plot(plan, robot, args.plot)}', file=out)
    return 0


def main(argv=None):
    """Run ``cp-ptp-plan``.

    :param argv: arguments without the program name; default ``sys.argv[1:]``.
    :returns: exit status: 0 on success, 2 on bad arguments or an infeasible motion.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse has printed usage and the error
        return int(e.code) if isinstance(e.code, int) else 2
    try:
        return _run(args, sys.stdout)
    except (CliError, PlanningError) as e:
        print(f'{PROG}: error: {e}', file=sys.stderr)
        return 2
    except OSError as e:
        print(f'{PROG}: error: {e}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
