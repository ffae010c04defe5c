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
import math
import sys

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core.errors import InfeasibleTimingError, PlanningError
from cp_ptp_planner.core.settings import SPECS

PROG = 'cp-ptp-plan'


class CliError(Exception):
    """A bad argument found after parsing (wrong count, not a unit quaternion, ...)."""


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
    p.add_argument('--rate', type=int, default=SPECS['sampling_rate'].default,
                   help='sampling rate of the CSV and of the checks, Hz, 1..1000 '
                        f'(default {SPECS["sampling_rate"].default})')
    p.add_argument('--csv', metavar='FILE', help='write the sampled joint trajectory')
    p.add_argument('--plot', metavar='FILE.png', help='write a PNG of the motion')


def _add_cartesian(p):
    for name, unit in (('max_velocity', 'm/s'), ('max_acceleration', 'm/s^2'),
                       ('max_angular_velocity', 'rad/s'),
                       ('max_angular_acceleration', 'rad/s^2'), ('max_jerk', 'm/s^3'),
                       ('max_angular_jerk', 'rad/s^3')):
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


def _check_options(args):
    """Range checks worded with the option names (the settings repeat them)."""
    if not 1 <= args.rate <= 1000:
        raise CliError(f'--rate must be between 1 and 1000 Hz, got {args.rate}')
    for option in ('velocity_scaling', 'acceleration_scaling'):
        value = getattr(args, option, 1.0)
        if not (0.0 < value <= 1.0):
            raise CliError(f'--{option.replace("_", "-")} must be in (0, 1], got {value:g}')
    for option in ('max_velocity', 'max_acceleration', 'max_angular_velocity',
                   'max_angular_acceleration', 'max_jerk', 'max_angular_jerk', 'tau'):
        value = getattr(args, option, 1.0)
        if not (math.isfinite(value) and value > 0.0):
            raise CliError(f'--{option.replace("_", "-")} must be a positive number, '
                           f'got {value:g}')


def settings_from_args(args):
    """Planner settings (the trajectory server's parameters) for the parsed arguments.

    :param args: parsed arguments.
    :returns: a :class:`~cp_ptp_planner.core.settings.PlannerSettings`.
    :raises InvalidInputError: a value the settings refuse.
    """
    from cp_ptp_planner.core.settings import PlannerSettings
    values = {'robot': args.robot, 'sampling_rate': args.rate}
    if args.command == 'ptp':
        values.update({'ptp.profile': args.profile, 'ptp.sync': args.sync,
                       'ptp.velocity_scaling': args.velocity_scaling,
                       'ptp.acceleration_scaling': args.acceleration_scaling})
    else:
        values.update({f'cartesian.{name}': getattr(args, name) for name in (
            'max_velocity', 'max_acceleration', 'max_angular_velocity',
            'max_angular_acceleration', 'max_jerk', 'max_angular_jerk', 'profile')})
        if args.command in ('lin', 'circ'):
            values['cartesian.orientation'] = args.orientation
        if args.command == 'spline':
            values.update({'spline.kind': args.kind, 'spline.tau': args.tau})
    return PlannerSettings.from_flat(values)


def describe(args):
    """Short description of the requested motion, e.g. ``'PTP (sine, full)'``.

    :param args: parsed arguments.
    :returns: a string.
    """
    if args.command == 'ptp':
        return f'PTP ({args.profile}, {args.sync})'
    if args.command == 'spline':
        return f'{args.kind} spline (tau {args.tau:g}, {args.profile})'
    return f'{args.command.upper()} ({args.profile}, {args.orientation})'


def plan_from_args(args, planner):
    """Plan the motion that ``args`` describe with the planning facade.

    :param args: parsed arguments (``ptp``, ``lin``, ``circ`` or ``spline``).
    :param planner: a :class:`~cp_ptp_planner.core.planner.Planner`.
    :returns: a checked :class:`~cp_ptp_planner.core.planner.Plan`.
    :raises CliError: malformed values.
    :raises PlanningError: the planner refused the motion.
    """
    robot = planner.robot
    start = (planner.home() if args.start is None
             else joint_vector(_floats(args.start, '--start'), robot, '--start'))
    if args.command == 'ptp':
        goal = joint_vector(_floats(args.goal, '--goal'), robot, '--goal')
        times = None
        if args.duration is not None:
            if not (math.isfinite(args.duration) and args.duration > 0.0):
                raise CliError(f'--duration must be a positive number of seconds, got '
                               f'{args.duration:g}')
            times = [args.duration]
        try:
            return planner.plan_ptp_joints(start, goal[None, :], times=times)
        except InfeasibleTimingError as e:
            if args.duration is None or e.minimum_duration is None:
                raise
            raise CliError(
                f'--duration {args.duration:g} s is too short: within the joint limits '
                f'(velocity scaling {args.velocity_scaling:g}, acceleration scaling '
                f'{args.acceleration_scaling:g}) this motion takes at least '
                f'{e.minimum_duration:.6g} s; ask for --duration {e.minimum_duration:.6g} '
                'or more, or leave it out for the fastest motion') from None
    if args.command == 'lin':
        goal = pose_from_values(_floats(args.goal, '--goal'), '--goal')
        return planner.plan_lin(start, goal)
    if args.command == 'circ':
        via = _floats(args.via, '--via')
        goal = pose_from_values(_floats(args.goal, '--goal'), '--goal')
        return planner.plan_circ(start, via, goal)
    if args.points_file is not None:
        poses = read_points_file(args.points_file)
    else:
        poses = poses_from_values(_floats(args.points, '--points'), '--points')
    return planner.plan_spline(start, poses)


def report_lines(plan, robot, title):
    """Lines of the printed report: duration, per-joint peaks against limits, slow-down.

    :param plan: a checked :class:`~cp_ptp_planner.core.planner.Plan`.
    :param robot: the robot model.
    :param title: description of the motion (see :func:`describe`).
    :returns: list of strings.
    """
    times, q, qd, qdd = plan.times, plan.positions, plan.velocities, plan.accelerations
    vel = np.max(np.abs(qd), axis=0)
    acc = np.max(np.abs(qdd), axis=0)
    rate = 1.0 / float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    lines = [f'{title} on {robot.name}: duration {plan.duration:.4f} s, '
             f'{len(times)} samples at {rate:.0f} Hz']
    width = max(len(j) for j in robot.joint_names)
    lines.append(f'  {"joint":<{width}}  {"start":>8}  {"end":>8}  {"|vel| max":>9} '
                 f'{"limit":>6} {"%":>5}  {"|acc| max":>9} {"limit":>6} {"%":>5}')
    lines.append(f'  {"":<{width}}  {"rad":>8}  {"rad":>8}  {"rad/s":>9} {"rad/s":>6} '
                 f'{"":>5}  {"rad/s^2":>9} {"rad/s^2":>6}')
    for i, name in enumerate(robot.joint_names):
        lines.append(
            f'  {name:<{width}}  {q[0, i]:8.4f}  {q[-1, i]:8.4f}  '
            f'{vel[i]:9.4f} {robot.max_velocity[i]:6.2f} '
            f'{100.0 * vel[i] / robot.max_velocity[i]:5.1f}  '
            f'{acc[i]:9.4f} {robot.max_acceleration[i]:6.2f} '
            f'{100.0 * acc[i] / robot.max_acceleration[i]:5.1f}')
    vf = vel / robot.max_velocity
    af = acc / robot.max_acceleration
    lines.append(f'  peak velocity {100.0 * plan.peak_velocity_fraction:.1f} % of the limit '
                 f'({robot.joint_names[int(vf.argmax())]}), peak acceleration '
                 f'{100.0 * plan.peak_acceleration_fraction:.1f} % '
                 f'({robot.joint_names[int(af.argmax())]})')
    if plan.kind in ('lin', 'circ', 'spline'):
        slowdown = plan.slowdown_factor
        text = f'  slow-down factor {slowdown:.3f}'
        text += (' (slowed to respect the joint limits)' if slowdown > 1.0 + 1e-9
                 else ' (the Cartesian limits alone set the timing)')
        deviation = plan.info.get('max_path_deviation')
        if deviation is not None:
            text += f'; max TCP path deviation {1000.0 * deviation:.3g} mm'
        lines.append(text)
    return lines


def _plot(plan, robot, path, title):
    from cp_ptp_planner.plotting import plot_joint_trajectory, TcpPath
    return plot_joint_trajectory(
        plan, path, joint_names=robot.joint_names,
        max_velocity=robot.max_velocity, max_acceleration=robot.max_acceleration,
        tcp=TcpPath(title, plan.tcp_positions, plan.waypoints, plan.circle_center),
        title=f'{title} on {robot.name}')


def _run(args, out):
    from cp_ptp_planner.core.kinematics import RobotModel
    if args.command == 'fk':
        robot = RobotModel.load(args.robot)
        q = (robot.home.copy() if args.q is None
             else joint_vector(_floats(args.q, '--q'), robot, '--q'))
        robot.check_limits(q)
        pose = robot.fk(q)
        print(f'{robot.name}: joints {" ".join(robot.joint_names)}', file=out)
        print(f'q:    {" ".join(f"{x:.6g}" for x in q)}', file=out)
        print(f'pose: {" ".join(f"{x:.6f}" for x in pose_values(pose))}  '
              f'(x y z qx qy qz qw of {robot.tip_frame} in {robot.base_frame})', file=out)
        return 0
    from cp_ptp_planner.core.planner import load_robot, Planner
    _check_options(args)
    settings = settings_from_args(args)
    robot = load_robot(settings)
    plan = plan_from_args(args, Planner(robot, settings))
    title = describe(args)
    for line in report_lines(plan, robot, title):
        print(line, file=out)
    if args.csv:
        write_csv(args.csv, robot.joint_names, plan.times, plan.positions, plan.velocities,
                  plan.accelerations)
        print(f'CSV: {args.csv} ({len(plan.times)} rows)', file=out)
    if args.plot:
        print(f'plot: {_plot(plan, robot, args.plot, title)}', file=out)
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
