"""The core is a library: no core module may import rclpy or any *_msgs package."""

import pathlib
import subprocess
import sys

CORE = pathlib.Path(__file__).resolve().parents[1] / 'cp_ptp_planner' / 'core'

BLOCKER = r'''
import importlib, importlib.abc, pkgutil, sys

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        root = name.split('.')[0]
        if root in ('rclpy', 'rosidl_runtime_py') or root.endswith('_msgs') \
                or root.endswith('_srvs') or root == 'builtin_interfaces':
            raise ImportError('core must not import ' + name)
        return None

sys.meta_path.insert(0, Block())
import cp_ptp_planner.core as core
names = [m.name for m in pkgutil.iter_modules(core.__path__)]
for n in names:
    importlib.import_module('cp_ptp_planner.core.' + n)
print(len(names))
'''


def test_every_core_module_imports_without_ros():
    proc = subprocess.run([sys.executable, '-c', BLOCKER], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    count = int(proc.stdout.strip())
    expected = len([p for p in CORE.glob('*.py') if p.name != '__init__.py'])
    assert count == expected and count >= 1


def test_blocker_really_blocks():
    code = BLOCKER.replace('import cp_ptp_planner.core as core', 'import rclpy')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert proc.returncode != 0 and 'core must not import rclpy' in proc.stderr


def test_the_core_package_exports_its_public_api():
    import cp_ptp_planner.core as core
    from cp_ptp_planner.core.planner import Planner
    from cp_ptp_planner.core.ptp import plan_ptp
    assert core.Planner is Planner and core.plan_ptp is plan_ptp
    for name in core.__all__:
        assert getattr(core, name) is not None, name
    assert {'plan_ptp', 'RobotModel', 'Planner', 'make_profile', 'plan_lin',
            'MotionExecutor', 'PlanningError'} <= set(core.__all__)
