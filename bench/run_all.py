"""Run every benchmark in ``bench/`` in turn and print their tables.

Usage: ``python bench/run_all.py [--quick]`` (``make bench`` runs the full set). Each
benchmark measures its peer in the same run; absolute times are noisy on a 2-core machine,
the ratios are what to read.
"""

import argparse
import os
import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent
ORDER = ('ik.py', 'ptp.py', 'cartesian.py', 'lin_planning.py', 'collision.py', 'override.py',
         'stream.py')


def main(argv=None):
    """Run the benchmarks; return the number of benchmarks that failed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer samples per benchmark')
    args = parser.parse_args(argv)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    failed = []
    for name in ORDER:
        script = HERE / name
        if not script.exists():
            print(f'== {name}: not present, skipped')
            continue
        print(f'== {name}', flush=True)
        cmd = [sys.executable, str(script)] + (['--quick'] if args.quick else [])
        if subprocess.run(cmd, env=env).returncode != 0:
            failed.append(name)
    if failed:
        print('failed: ' + ', '.join(failed))
    return len(failed)


if __name__ == '__main__':
    sys.exit(main())
