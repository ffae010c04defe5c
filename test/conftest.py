"""Test harness: DDS on loopback and ROS domains of our own, set before any rclpy context."""

import os

from hypothesis import settings
import pytest

# Must happen at import time, before any test module creates an rclpy Context.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
if 'CP_PTP_TEST_DOMAIN_ID' in os.environ:
    os.environ['ROS_DOMAIN_ID'] = os.environ['CP_PTP_TEST_DOMAIN_ID']
else:
    # Domain ids 1..101 are valid on Linux with default ports; spread runs by pid.
    os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100)
_BASE_DOMAIN = int(os.environ['ROS_DOMAIN_ID'])
os.environ.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
os.environ.setdefault('MPLBACKEND', 'Agg')

# Hypothesis: `make test` (and CI) draws the same examples every run ('ci', derandomized),
# so a red run is reproducible and a fresh clone does not fail on a new draw; `make
# explore` draws fresh random examples ('explore') to look for new cases. The fuzz suites
# pass derandomize=False: fresh draws cover more defect kinds per run than a fixed one.
settings.register_profile('ci', derandomize=True)
settings.register_profile('explore', derandomize=False)
settings.load_profile(os.environ.get('CP_PTP_HYPOTHESIS_PROFILE', 'ci'))

_module_domains = {}


@pytest.fixture(scope='module', autouse=True)
def ros_domain_per_module(request):
    """Give each test module a ROS domain of its own (within 1..101).

    A node or process that an earlier module left behind, or that is still shutting down,
    must not publish ``joint_states`` into the next module's graph.
    """
    name = request.module.__name__
    if name not in _module_domains:
        _module_domains[name] = 1 + (_BASE_DOMAIN - 1 + len(_module_domains)) % 101
    previous = os.environ['ROS_DOMAIN_ID']
    os.environ['ROS_DOMAIN_ID'] = str(_module_domains[name])
    yield
    os.environ['ROS_DOMAIN_ID'] = previous
