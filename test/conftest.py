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
HYPOTHESIS_PROFILE = os.environ.get('CP_PTP_HYPOTHESIS_PROFILE', 'ci')
settings.load_profile(HYPOTHESIS_PROFILE)


def fix_local_constants():
    """Make Hypothesis's draws a function of the test alone: no constants from our modules.

    Besides its random choices, Hypothesis draws (with a small probability per draw) literal
    numbers and strings it finds in the source of the *local* modules loaded so far: every
    module in ``sys.modules`` outside site-packages and the standard library, test files
    excluded, so here every ``cp_ptp_planner`` module imported and any ``bench/`` script.
    That pool grows with what was imported before a draw (which test modules were
    collected, what earlier tests imported lazily), and any edited literal in the package
    changes it: a derandomized test then draws other examples alone than in ``make test``
    (importing ``bench/cartesian.py`` at collection once turned the blend tests' random
    chains into a failing draw). Hypothesis has no setting for it; its private
    ``_get_local_constants`` is the one hook, replaced here by a fixed empty pool (its
    built-in constants such as 0, -1, 1e-308 or NaN stay). ``test_harness.py`` checks that
    the draws stay the same when a module full of constants is imported.

    :returns: ``True`` when the hook was replaced.
    :raises RuntimeError: this Hypothesis has no such hook (the check above would fail;
        look for how the new version collects local constants).
    """
    from hypothesis.internal.conjecture import providers
    if not callable(getattr(providers, '_get_local_constants', None)) or not hasattr(
            providers, 'Constants'):
        raise RuntimeError(
            'this Hypothesis version has no hypothesis.internal.conjecture.providers.'
            '_get_local_constants: test/conftest.py cannot keep the derandomized draws '
            'independent of the imported modules; adapt fix_local_constants()')
    empty = providers.Constants()
    providers._get_local_constants = lambda: empty
    providers.CONSTANTS_CACHE.cache.clear()
    return True


if HYPOTHESIS_PROFILE == 'ci':
    fix_local_constants()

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
