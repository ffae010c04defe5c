"""pep257 docstring conventions with ament_pep257's ignore list."""

import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
IGNORE = 'D100,D101,D102,D103,D104,D105,D106,D107,D203,D212,D404'


@pytest.mark.timeout(300)
def test_pep257():
    targets = [str(ROOT / p) for p in ('cp_ptp_planner', 'test', 'bench', 'examples')
               if (ROOT / p).exists()]
    proc = subprocess.run([sys.executable, '-m', 'pydocstyle', '--convention=pep257',
                           '--add-ignore=' + IGNORE, *targets],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, 'pep257 found problems:\n' + proc.stdout + proc.stderr
