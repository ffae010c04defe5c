"""examples/: every script runs headless, stays short, and prints what its comments say."""

import os
import pathlib
import re
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / 'examples'
SCRIPTS = sorted(EXAMPLES.glob('*.py'))

#: Per script: lines its output must contain (the facts its comments promise).
EXPECTED = {
    '01_profiles.py': [r'trapezoid: t_a = 2\.000 s, t_v = 5\.000 s, t_e = 7\.000 s',
                       r'sine     : t_a = 4\.000 s, t_v = 5\.000 s, t_e = 9\.000 s',
                       r'short move: peak velocity 1\.000'],
    '02_sync_modes.py': [r'async: duration 5\.000 s', r'full : duration 5\.250 s',
                         r'axis 0: t_a 1\.250  t_v 4\.000  t_e 5\.250'],
    '03_inverse_kinematics.py': [r'IK from home: success True',
                                 r'position error \d\.\de-1[0-9] m',
                                 r'2 m away: success False: pose out of reach'],
    '04_lin_and_circ.py': [r'largest distance from the line \d\.\de-1\d m',
                           r'slow-down 1\.000',
                           r'\(slowed \d\.\d\dx\); peak joint acceleration (9\d|100)\.\d %'],
    '05_splines.py': [r'hermite        : length 0\.4346 m, passes the points within 0\.0e\+00',
                      r'bezier tau 1   : length 0\.4346 m'],
    '06_executor_stop_and_hold.py': [r'finished second', r'resumed held one',
                                     r'after resume: at \[ 1\.5 -0\.5\]',
                                     r'stopped stopped one',
                                     r'while braking: \d\.\de-1\d rad'],
    # The ROS one: starts both nodes as processes and drives them with MotionClient.
    '07_robot_program.py': [r'PTP: 0\.\d+ s, peak joint velocity \d+% of the limit',
                            r'stopping request \d+ along its path',
                            r'stopped at \d+% of the LIN',
                            r'refused: lin: .* beyond the reach of the arm'],
}
#: Scripts that use ROS (rclpy's own imports raise DeprecationWarnings under -W error).
ROS_SCRIPTS = {'07_robot_program.py'}


def test_there_are_five_to_seven_examples_and_each_is_checked():
    assert 5 <= len(SCRIPTS) <= 7
    assert {p.name for p in SCRIPTS} == set(EXPECTED)


@pytest.mark.timeout(240)
@pytest.mark.parametrize('script', SCRIPTS, ids=lambda p: p.name)
def test_example_runs_and_prints_its_results(script, tmp_path):
    source = script.read_text()
    assert len(source.splitlines()) <= 100
    doc = source.split('"""')[1]
    assert len(doc.strip().splitlines()) >= 3, 'explain the example in a few lines'
    assert 'rclpy' not in source and '_msgs' not in source   # the Python API only
    env = dict(os.environ, MPLBACKEND='Agg', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    warnings = [] if script.name in ROS_SCRIPTS else ['-W', 'error::DeprecationWarning']
    proc = subprocess.run([sys.executable, *warnings, str(script), '--out', str(tmp_path)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=200)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for pattern in EXPECTED[script.name]:
        assert re.search(pattern, proc.stdout), (pattern, proc.stdout)
    for name in re.findall(r'writes (\w+\.png)', doc):
        assert (tmp_path / name).stat().st_size > 1000, name
