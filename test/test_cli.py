"""``cp-ptp-plan``: CSV round trips against the core planners, reports, error paths."""

import subprocess
import sys

import matplotlib.image
import numpy as np
import pytest

from cp_ptp_planner import cli
from cp_ptp_planner.core.kinematics import RobotModel
from cp_ptp_planner.core.ptp import plan_ptp

GOAL = [0.6, -1.2, 1.3, -1.9, -1.3, 0.4]


@pytest.fixture(scope='module')
def ur5():
    return RobotModel.load('ur5')


def _run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _values(xs):
    return [str(x) for x in xs]


@pytest.mark.parametrize('profile,sync', [('sine', 'full'), ('trapezoid', 'async')])
def test_ptp_csv_round_trip_matches_plan_ptp(tmp_path, capsys, ur5, profile, sync):
    csv_path = tmp_path / 'ptp.csv'
    code, out, err = _run(capsys, 'ptp', '--goal', *GOAL, '--profile', profile, '--sync',
                          sync, '--rate', 100, '--csv', csv_path)
    assert code == 0, err
    names, times, q, qd, qdd = cli.read_csv(csv_path)
    with open(csv_path, encoding='utf-8') as f:
        header = f.readline().strip().split(',')
    assert header[0] == 'time'
    assert header[1:7] == [f'{j}_pos' for j in ur5.joint_names]
    assert header[7:13] == [f'{j}_vel' for j in ur5.joint_names]
    assert header[13:19] == [f'{j}_acc' for j in ur5.joint_names]
    assert names == list(ur5.joint_names)
    traj = plan_ptp(ur5.home, GOAL, ur5.max_velocity, ur5.max_acceleration,
                    profile=profile, sync=sync)
    assert times[0] == 0.0 and times[-1] == pytest.approx(traj.duration, abs=1e-12)
    assert np.max(np.diff(times)) <= 0.01 + 1e-12
    assert len(times) == int(np.ceil(traj.duration * 100 - 1e-7)) + 1
    eq, eqd, eqdd = traj.sample(times)
    np.testing.assert_allclose(q, eq, atol=1e-12)
    np.testing.assert_allclose(qd, eqd, atol=1e-12)
    np.testing.assert_allclose(qdd, eqdd, atol=1e-12)
    np.testing.assert_allclose(q[0], ur5.home, atol=1e-12)   # start defaults to home
    np.testing.assert_allclose(q[-1], GOAL, atol=1e-12)
    assert f'duration {traj.duration:.4f} s' in out
    peak = np.max(np.max(np.abs(qd), axis=0) / ur5.max_velocity)
    assert f'peak velocity {100 * peak:.1f} % of the limit' in out


def test_jerk_profile_from_the_command_line(tmp_path, capsys, ur5):
    code, out, err = _run(capsys, 'ptp', '--goal', *GOAL, '--profile', 'jerk', '--rate', 100,
                          '--csv', tmp_path / 'j.csv')
    assert code == 0, err
    _, times, q, qd, qdd = cli.read_csv(tmp_path / 'j.csv')
    traj = plan_ptp(ur5.home, GOAL, ur5.max_velocity, ur5.max_acceleration, profile='jerk',
                    sync='sync', max_jerk=ur5.max_jerk)
    assert times[-1] == pytest.approx(traj.duration, abs=1e-12)
    np.testing.assert_allclose(qdd, traj.sample(times)[2], atol=1e-12)
    assert 'PTP (jerk, sync)' in out
    code, out, err = _run(capsys, 'lin', '--goal', 0.40, 0.25, 0.35, *DOWN, '--profile',
                          'jerk', '--max-jerk', 2.0, '--csv', tmp_path / 'l.csv')
    assert code == 0, err
    assert 'LIN (jerk, slerp)' in out
    code, out, err = _run(capsys, 'lin', '--goal', 0.40, 0.25, 0.35, *DOWN, '--profile',
                          'jerk', '--max-jerk', 0)
    assert code == 2 and '--max-jerk must be a positive number' in err


def test_ptp_start_scaling_and_plot(tmp_path, capsys, ur5):
    start = ur5.home + 0.1
    png = tmp_path / 'ptp.png'
    code, out, err = _run(capsys, 'ptp', '--goal', *GOAL, '--start', *start,
                          '--velocity-scaling', 0.3, '--acceleration-scaling', 0.5,
                          '--csv', tmp_path / 'p.csv', '--plot', png)
    assert code == 0, err
    _, times, q, qd, qdd = cli.read_csv(tmp_path / 'p.csv')
    np.testing.assert_allclose(q[0], start, atol=1e-12)
    assert np.all(np.abs(qd) <= 0.3 * ur5.max_velocity * (1 + 1e-9))
    assert np.all(np.abs(qdd) <= 0.5 * ur5.max_acceleration * (1 + 1e-9))
    assert matplotlib.image.imread(png).shape[1] >= 1000
    assert f'plot: {png}' in out


def test_fk_prints_the_home_pose(capsys, ur5):
    code, out, _ = _run(capsys, 'fk')
    assert code == 0
    line = [s for s in out.splitlines() if s.startswith('pose:')][0]
    values = np.array([float(x) for x in line.split()[1:8]])
    pose = cli.pose_from_values(values, 'pose')
    expected = ur5.fk(ur5.home)
    np.testing.assert_allclose(pose.translation, expected.translation, atol=1e-6)
    np.testing.assert_allclose(pose.rotation, expected.rotation, atol=1e-5)


@pytest.mark.parametrize('argv,message', [
    (['ptp', '--goal', '1', '2'], '--goal needs 6 joint values for ur5 (shoulder_pan_joint'),
    (['ptp', '--goal', *_values(GOAL), '--start', '0', 'x', '0', '0', '0', '0'],
     "--start: 'x' is not a number"),
    (['ptp', '--goal', *_values(GOAL), '--velocity-scaling', '1.5'],
     '--velocity-scaling must be in (0, 1], got 1.5'),
    (['ptp', '--goal', *_values(GOAL), '--duration', '0.01'],
     '--duration 0.01 s is too short: within the joint limits (velocity scaling 1, '
     'acceleration scaling 1) this motion takes at least 0.'),
    (['ptp', '--goal', '9', '-1.2', '1.3', '-1.9', '-1.3', '0.4'], 'shoulder_pan_joint'),
    (['ptp', '--robot', 'nosuchbot', '--goal', '0'], "unknown robot 'nosuchbot'"),
    (['lin', '--goal', '0.4', '0.1', '0.4', '0', '0', '0', '2'],
     'has norm 2; give a unit quaternion'),
    (['spline', '--points', '0.4', '0.1', '0.4', '0', '0', '0', '1', '0.3'],
     '--points needs 7 numbers per pose (x y z qx qy qz qw), got 8 numbers'),
    (['spline', '--points-file', '/nonexistent/points.txt'],
     '--points-file: cannot read /nonexistent/points.txt'),
    (['ptp', '--goal', *_values(GOAL), '--rate', '0'], '--rate must be between 1 and 1000 Hz'),
    (['ptp', '--goal', *_values(GOAL), '--start', '0', '-1.57', '1.57', '-1.57', '-1.57',
      '7'], 'wrist_3_joint at 7 rad, outside its limits'),
    (['circ', '--via', '0.45', '0.10915', '0.431859', '--goal', '0.4', '0.10915', '0.431859',
      '-0.7071068', '0.7071068', '0', '0'], 'collinear'),
])
def test_bad_values_exit_2_with_a_message(capsys, argv, message):
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert err.startswith('cp-ptp-plan: error: ')
    assert message in err
    assert out == ''


@pytest.mark.parametrize('argv,message', [
    (['ptp'], 'the following arguments are required: --goal'),
    (['ptp', '--goal', '0', '--sync', 'sometimes'], "invalid choice: 'sometimes'"),
    (['circ', '--goal', '0', '0', '0', '0', '0', '0', '1'],
     'the following arguments are required: --via'),
    (['teleport'], "invalid choice: 'teleport'"),
    ([], 'required: COMMAND'),
])
def test_argparse_errors_exit_2(capsys, argv, message):
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert 'usage: cp-ptp-plan' in err and message in err


def test_package_main_runs_the_cli():
    proc = subprocess.run([sys.executable, '-m', 'cp_ptp_planner', 'fk', '--robot', 'panda'],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith('panda: joints panda_joint1 ')


def test_console_entry_exits_2_as_a_process():
    proc = subprocess.run([sys.executable, '-m', 'cp_ptp_planner.cli', 'ptp', '--goal', '1'],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert 'cp-ptp-plan: error: --goal needs 6 joint values' in proc.stderr


def test_points_file_format(tmp_path):
    path = tmp_path / 'points.txt'
    path.write_text('# x y z qx qy qz qw\n0.4 0.1 0.4 0 0 0 1\n\n0.3,0.2,0.4, 0,0,0.7071068,'
                    '0.7071068  # comment\n', encoding='utf-8')
    poses = cli.read_points_file(path)
    assert len(poses) == 2
    np.testing.assert_allclose(poses[1].translation, [0.3, 0.2, 0.4])
    np.testing.assert_allclose(poses[1].rotation[:2, :2], [[0, -1], [1, 0]], atol=1e-6)
    path.write_text('0.4 0.1 0.4 0 0 1\n', encoding='utf-8')
    with pytest.raises(cli.CliError, match='line 1 needs 7 numbers'):
        cli.read_points_file(path)


DOWN = ['-0.7071068', '0.7071068', '0', '0']   # tool0 orientation of the UR5 at home


def _tcp(ur5, q):
    return ur5.fk_batch(q)[0]


def test_lin_csv_follows_the_line_and_ends_at_the_goal(tmp_path, capsys, ur5):
    start = ur5.fk(ur5.home).translation
    goal = np.array([0.40, 0.25, 0.35])
    code, out, err = _run(capsys, 'lin', '--goal', *goal, *DOWN, '--csv', tmp_path / 'l.csv')
    assert code == 0, err
    _, times, q, qd, qdd = cli.read_csv(tmp_path / 'l.csv')
    np.testing.assert_allclose(q[0], ur5.home, atol=1e-9)
    P = _tcp(ur5, q)
    u = (goal - start) / np.linalg.norm(goal - start)
    off_line = np.linalg.norm(np.cross(P - start, u), axis=1)
    assert np.max(off_line) < 1e-4
    np.testing.assert_allclose(P[-1], goal, atol=1e-5)
    assert np.all(np.diff((P - start) @ u) >= -1e-7)   # monotonic along the line
    assert 'LIN (trapezoid, slerp) on ur5' in out
    assert 'slow-down factor 1.000 (the Cartesian limits alone set the timing)' in out
    assert np.all(np.abs(qd) <= ur5.max_velocity * (1 + 1e-6))


def test_fast_lin_is_slowed_down_and_reported(tmp_path, capsys, ur5):
    code, out, err = _run(capsys, 'lin', '--goal', 0.3869, 0.25, 0.35, 0, 1, 0, 0,
                          '--max-velocity', 2, '--max-acceleration', 20,
                          '--max-angular-velocity', 10, '--max-angular-acceleration', 100,
                          '--csv', tmp_path / 'f.csv')
    assert code == 0, err
    line = [s for s in out.splitlines() if 'slow-down factor' in s][0]
    factor = float(line.split('slow-down factor')[1].split()[0])
    assert factor > 1.5 and '(slowed to respect the joint limits)' in line
    _, times, q, qd, qdd = cli.read_csv(tmp_path / 'f.csv')
    assert np.all(np.abs(qd) <= ur5.max_velocity * (1 + 1e-6))
    assert np.all(np.abs(qdd) <= ur5.max_acceleration * (1 + 1e-6))
    # Slowed, the limits are reached: without the slow-down they would be exceeded.
    assert np.max(np.abs(qdd) / ur5.max_acceleration) > 0.9


def test_circ_csv_stays_on_the_circle(tmp_path, capsys, ur5):
    start = ur5.fk(ur5.home).translation
    via, goal = np.array([0.42, 0.2, 0.45]), np.array([0.34, 0.12, 0.42])
    code, out, err = _run(capsys, 'circ', '--via', *via, '--goal', *goal, *DOWN,
                          '--csv', tmp_path / 'c.csv')
    assert code == 0, err
    _, _, q, _, _ = cli.read_csv(tmp_path / 'c.csv')
    P = _tcp(ur5, q)
    # Circumcentre of start, via, goal, computed independently of the planner.
    a, b = via - start, goal - start
    n = np.cross(a, b)
    center = start + (np.dot(a, a) * np.cross(b, n) + np.dot(b, b) * np.cross(n, a)) / (
        2 * np.dot(n, n))
    radius = np.linalg.norm(start - center)
    assert np.max(np.abs(np.linalg.norm(P - center, axis=1) - radius)) < 1e-4
    assert np.max(np.abs((P - center) @ (n / np.linalg.norm(n)))) < 1e-4
    assert np.min(np.linalg.norm(P - via, axis=1)) < 2e-3   # passes the via point
    np.testing.assert_allclose(P[-1], goal, atol=1e-5)


def test_spline_from_points_file_passes_every_point(tmp_path, capsys, ur5):
    points = np.array([[0.42, 0.2, 0.40], [0.36, 0.10, 0.38], [0.32, 0.22, 0.44]])
    path = tmp_path / 'pts.txt'
    path.write_text(''.join(' '.join(str(x) for x in p) + ' ' + ' '.join(DOWN) + '\n'
                            for p in points), encoding='utf-8')
    png = tmp_path / 'spline.png'
    code, out, err = _run(capsys, 'spline', '--points-file', path, '--kind', 'bezier',
                          '--tau', 1.3, '--rate', 200, '--csv', tmp_path / 's.csv',
                          '--plot', png)
    assert code == 0, err
    assert 'bezier spline (tau 1.3, trapezoid) on ur5' in out
    _, times, q, _, _ = cli.read_csv(tmp_path / 's.csv')
    assert np.max(np.diff(times)) <= 1 / 200 + 1e-12
    P = _tcp(ur5, q)
    for p in points:
        assert np.min(np.linalg.norm(P - p, axis=1)) < 2e-3
    np.testing.assert_allclose(P[-1], points[-1], atol=1e-5)
    assert matplotlib.image.imread(png).shape[1] >= 1000


def _peaks(out):
    """Per-joint ``|vel| max`` and ``|acc| max`` columns and the two peak percentages."""
    rows = [line.split() for line in out.splitlines() if line.strip().endswith(
        tuple('0123456789')) and line.split()[0].endswith('_joint')]
    vel = np.array([float(r[3]) for r in rows])
    acc = np.array([float(r[6]) for r in rows])
    line = [s for s in out.splitlines() if 'peak velocity' in s][0]
    percent = [float(w) for w in line.replace('%', ' ').split() if w[0].isdigit()]
    return vel, acc, percent


def test_lin_with_the_home_orientation_typed_to_7_digits_reports_the_exact_peaks(
        tmp_path, capsys, ur5):
    # The README's LIN: the home orientation typed to 7 digits is 4e-8 rad off the exact
    # one, below the IK tolerance; it must not add a rotation whose microsecond ramps put
    # 2 rad/s^2 into the first setpoint (wrist_1 was reported at 76 % instead of 46 %).
    home = cli.pose_values(ur5.fk(ur5.home))[3:]
    reports = {}
    for name, quat in (('typed', DOWN), ('exact', [repr(float(x)) for x in home])):
        code, out, err = _run(capsys, 'lin', '--goal', 0.45, 0.2, 0.3, *quat,
                              '--csv', tmp_path / f'{name}.csv')
        assert code == 0, err
        reports[name] = _peaks(out) + (cli.read_csv(tmp_path / f'{name}.csv'),)
    (v1, a1, p1, csv1), (v2, a2, p2, csv2) = reports['typed'], reports['exact']
    assert len(a1) == 6
    np.testing.assert_allclose(v1, v2, atol=1e-3)
    np.testing.assert_allclose(a1, a2, atol=1e-3)
    assert p1 == pytest.approx(p2, abs=0.1) and p1[1] < 50.0   # percent, 1 decimal
    np.testing.assert_allclose(np.max(np.abs(csv1[4]), axis=0),
                               np.max(np.abs(csv2[4]), axis=0), atol=1e-3)
