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
    (['ptp', '--goal', *_values(GOAL), '--duration', '0.01'], 'at least'),
    (['ptp', '--goal', '9', '-1.2', '1.3', '-1.9', '-1.3', '0.4'], 'shoulder_pan_joint'),
    (['ptp', '--robot', 'nosuchbot', '--goal', '0'], "unknown robot 'nosuchbot'"),
    (['lin', '--goal', '0.4', '0.1', '0.4', '0', '0', '0', '2'],
     'has norm 2; give a unit quaternion'),
    (['spline', '--points', '0.4', '0.1', '0.4', '0', '0', '0', '1', '0.3'],
     '--points needs 7 numbers per pose (x y z qx qy qz qw), got 8 numbers'),
    (['spline', '--points-file', '/nonexistent/points.txt'],
     '--points-file: cannot read /nonexistent/points.txt'),
    (['ptp', '--goal', *_values(GOAL), '--rate', '0'], '--rate must be a positive number'),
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
