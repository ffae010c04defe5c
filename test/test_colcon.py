"""colcon build of this package into a temporary workspace: install layout and ament_index.

The build uses colcon from PyPI (``colcon-common-extensions`` in requirements-test.txt) and
the Python running the tests; nothing is written to the source tree but the usual egg-info.
"""

import os
import pathlib
import signal
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = 'cp_ptp_planner'
PYTHON_DIR = f'python{sys.version_info.major}.{sys.version_info.minor}'
pytestmark = [pytest.mark.timeout(300)]


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    """Build the package with colcon; return its install prefix (isolated layout)."""
    colcon = pathlib.Path(sys.executable).parent / 'colcon'
    assert colcon.exists(), ('colcon not found next to the test Python; `make venv` installs '
                             'colcon-common-extensions from requirements-test.txt')
    ws = tmp_path_factory.mktemp('colcon_ws')
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PATH=f'{colcon.parent}{os.pathsep}{os.environ.get("PATH", "")}')
    proc = subprocess.run(
        [str(colcon), '--log-base', str(ws / 'log'), 'build', '--paths', str(ROOT),
         '--build-base', str(ws / 'build'), '--install-base', str(ws / 'install'),
         '--event-handlers', 'console_direct-'],
        cwd=ws, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f'Finished <<< {PACKAGE}' in proc.stdout, proc.stdout
    return ws / 'install' / PACKAGE


def test_install_layout(install):
    lib = install / 'lib' / PACKAGE
    for executable in ('trajectory_server', 'arm_sim', 'cp-ptp-plan', 'cp-ptp-demo'):
        assert os.access(lib / executable, os.X_OK), executable
    share = install / 'share' / PACKAGE
    assert (share / 'package.xml').is_file()
    assert {p.name for p in (share / 'config').glob('*.yaml')} == {
        p.name for p in (ROOT / 'config').glob('*.yaml')}
    # The ament index marker that `ros2 run` and ament_index_python look for.
    assert (install / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / PACKAGE).is_file()
    site = install / 'lib' / PYTHON_DIR / 'site-packages' / PACKAGE
    assert (site / 'core' / 'kinematics.py').is_file()
    assert not (site.parent / 'test').exists()


def _start(install, ament_prefix):
    """Start arm_sim from the install space; return (exit status, output)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=str(install / 'lib' / PYTHON_DIR / 'site-packages'))
    env.pop('AMENT_PREFIX_PATH', None)
    if ament_prefix:
        env['AMENT_PREFIX_PATH'] = str(install)
    proc = subprocess.Popen(
        [str(install / 'lib' / PACKAGE / 'arm_sim'), '--ros-args', '-r',
         '__ns:=/colcon_probe'], cwd=install, env=env,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if 'joint_states at' in line:
                proc.send_signal(signal.SIGINT)   # started: Ctrl-C ends it with status 0
                break
        rest, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, ''.join(lines) + rest


def test_a_node_from_the_install_space_finds_its_config_through_ament_index(install):
    code, out = _start(install, ament_prefix=True)
    assert 'ur5 with 6 joints, joint_states at 250 Hz' in out, out
    assert code == 0, out
    # The same without the ament index: the install space has no other way to find
    # config/robots.yaml, so the first start really went through ament_index.
    code, out = _start(install, ament_prefix=False)
    assert code == 1 and 'robots.yaml not found' in out, out
    assert str(install / 'lib' / PYTHON_DIR / 'site-packages') in out, out
