"""flake8 with ament's settings, as ROS packages run it."""

import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.timeout(300)
def test_flake8():
    targets = [str(ROOT / p) for p in ('cp_ptp_planner', 'test', 'bench', 'examples',
                                       'setup.py')
               if (ROOT / p).exists()]
    proc = subprocess.run([sys.executable, '-m', 'flake8', '--config', str(ROOT / 'setup.cfg'),
                           *targets], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, 'flake8 found problems:\n' + proc.stdout + proc.stderr
