"""PlannerSettings: defaults, validation with reasons, flat (ROS-name) round trips."""

import dataclasses
import itertools
import math
import pathlib
import re

from hypothesis import given, settings as hsettings, strategies as st
import numpy as np
import pytest

from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.settings import (
    CartesianSettings, LIVE_PARAMETERS, PARAMETERS, PlannerSettings, PtpSettings, SPECS)

DESIGN_PARAMETERS = [
    'robot', 'urdf_path', 'base_frame', 'tip_frame', 'joint_names', 'home_position',
    'sampling_rate', 'ptp.profile', 'ptp.sync', 'ptp.velocity_scaling',
    'ptp.acceleration_scaling', 'joint_limits.max_acceleration', 'cartesian.max_velocity',
    'cartesian.max_acceleration', 'cartesian.max_angular_velocity',
    'cartesian.max_angular_acceleration', 'cartesian.profile', 'cartesian.orientation',
    'spline.kind', 'spline.tau', 'on_new_request']
# Beyond DESIGN.md's list: ik.*, initial_state, replace_margin, cartesian.retiming.


def test_every_design_parameter_exists_once_with_documented_default():
    names = [spec.name for spec in PARAMETERS]
    assert len(names) == len(set(names))
    for name in DESIGN_PARAMETERS:
        assert name in SPECS, name
    assert any(n.startswith('ik.') for n in names)
    flat = PlannerSettings().to_flat()
    assert set(flat) == set(names)
    assert flat['robot'] == 'ur5'
    assert flat['sampling_rate'] == 250
    assert flat['on_new_request'] == 'queue'
    assert flat['cartesian.orientation'] == 'slerp'
    for name in ('urdf_path', 'base_frame', 'tip_frame'):
        assert flat[name] == ''
    for name in ('joint_names', 'home_position', 'joint_limits.max_acceleration'):
        assert flat[name] == ()


def test_live_parameters_are_exactly_the_safe_ones():
    for name in ('robot', 'urdf_path', 'base_frame', 'tip_frame', 'joint_names',
                 'sampling_rate'):
        assert name not in LIVE_PARAMETERS
    for name in ('ptp.velocity_scaling', 'ptp.acceleration_scaling', 'ptp.profile',
                 'ptp.sync', 'cartesian.max_velocity', 'cartesian.profile',
                 'cartesian.orientation', 'spline.kind', 'spline.tau', 'on_new_request'):
        assert name in LIVE_PARAMETERS


def test_sampling_rate_allows_500_hz():
    s = PlannerSettings(sampling_rate=500)
    assert s.sampling_period == pytest.approx(0.002)


@pytest.mark.parametrize('name, value, words', [
    ('ptp.velocity_scaling', 0.0, r'ptp\.velocity_scaling = 0 is out of range.*\(0, 1\]'),
    ('ptp.acceleration_scaling', 1.5, r'ptp\.acceleration_scaling = 1\.5 .*\(0, 1\]'),
    ('ptp.velocity_scaling', -0.1, r'out of range'),
    ('ptp.profile', 'cubic', r"ptp\.profile = 'cubic' is not allowed.*'trapezoid', 'sine'"),
    ('ptp.sync', 'Sync', r"'async', 'sync', 'full'"),
    ('cartesian.orientation', 'quat', r"'slerp', 'euler'"),
    ('spline.kind', 'bspline', r"'hermite', 'bezier'"),
    ('on_new_request', 'drop', r"'queue', 'replace', 'reject'"),
    ('sampling_rate', 0, r'sampling_rate = 0 is out of range.*\[1, 1000\] Hz'),
    ('sampling_rate', 2.5, r'must be an integer'),
    ('cartesian.max_velocity', 0.0, r'cartesian\.max_velocity.*\(0, 10\] m/s'),
    ('cartesian.max_angular_acceleration', math.inf, r'must be finite'),
    ('spline.tau', math.nan, r'spline\.tau = nan must be finite'),
    ('ik.max_iterations', 0, r'ik\.max_iterations'),
    ('joint_limits.max_acceleration', [1.0, 0.0], r'max_acceleration\[1\] = 0 is out of range'),
    ('joint_limits.max_acceleration', ['a'], r'list of numbers'),
    ('joint_limits.max_jerk', [5.0, -1.0], r'max_jerk\[1\] = -1 is out of range'),
    ('cartesian.max_jerk', 0.0, r'cartesian\.max_jerk = 0 is out of range.*m/s\^3'),
    ('cartesian.max_angular_jerk', math.nan, r'cartesian\.max_angular_jerk = nan'),
    ('cartesian.profile', 'snap', r"'trapezoid', 'sine', 'jerk'"),
    ('joint_names', ['a', 'b', 'a'], r'names a more than once'),
    ('joint_names', 'abc', r'list of strings'),
    ('robot', 3, r'must be a string'),
    ('ptp.velocity_scaling', 'fast', r'must be a number'),
    ('ptp.velocity_scaling', True, r'must be a number'),
])
def test_bad_values_are_refused_with_the_reason(name, value, words):
    with pytest.raises(InvalidInputError, match=words):
        PlannerSettings().with_changes({name: value})


def test_group_dataclasses_validate_on_their_own():
    with pytest.raises(InvalidInputError, match='ptp.sync'):
        PtpSettings(sync='none')
    with pytest.raises(InvalidInputError, match='cartesian.max_acceleration'):
        CartesianSettings(max_acceleration=-1.0)
    assert PtpSettings(velocity_scaling=1).velocity_scaling == 1.0
    assert isinstance(PtpSettings(velocity_scaling=1).velocity_scaling, float)


def test_unknown_name_is_refused_with_the_known_ones():
    with pytest.raises(InvalidInputError, match=r"unknown parameter 'ptp\.speed'.*ptp\.sync"):
        PlannerSettings.from_flat({'ptp.speed': 1.0})


def test_from_flat_and_to_flat_round_trip():
    values = {'robot': 'panda', 'ptp.sync': 'full', 'ptp.velocity_scaling': 0.5,
              'cartesian.orientation': 'euler', 'spline.kind': 'bezier', 'spline.tau': 1.3,
              'home_position': [0.0, 0.1, 0.2], 'joint_limits.max_acceleration': [1, 2, 3],
              'ik.max_restarts': 3, 'on_new_request': 'replace', 'sampling_rate': 500}
    s = PlannerSettings.from_flat(values)
    assert s.ptp.sync == 'full' and s.ptp.velocity_scaling == 0.5
    assert s.spline == s.spline.__class__(kind='bezier', tau=1.3)
    assert s.joint_max_acceleration == (1.0, 2.0, 3.0)
    flat = s.to_flat()
    for name, value in values.items():
        expected = tuple(float(v) for v in value) if isinstance(value, list) else value
        assert flat[name] == expected, name
    assert PlannerSettings.from_flat(flat) == s
    # None means "not given": the default stays.
    assert PlannerSettings.from_flat({'ptp.sync': None}).ptp.sync == 'sync'


def test_jerk_parameters():
    s = PlannerSettings()
    assert s.joint_max_jerk == () and s.to_flat()['joint_limits.max_jerk'] == ()
    assert (s.cartesian.max_jerk, s.cartesian.max_angular_jerk) == (10.0, 20.0)
    assert 'jerk' in SPECS['ptp.profile'].choices and 'ptp.profile' in LIVE_PARAMETERS
    assert 'cartesian.max_jerk' in LIVE_PARAMETERS
    assert 'joint_limits.max_jerk' not in LIVE_PARAMETERS
    t = s.with_changes({'ptp.profile': 'jerk', 'cartesian.profile': 'jerk',
                        'joint_limits.max_jerk': [10, 20, 30], 'cartesian.max_jerk': 4})
    assert t.ptp.profile == 'jerk' and t.cartesian.profile == 'jerk'
    assert t.joint_max_jerk == (10.0, 20.0, 30.0) and t.cartesian.max_jerk == 4.0
    assert PlannerSettings.from_flat(t.to_flat()) == t
    with pytest.raises(InvalidInputError, match='max_jerk has 2 values but joint_names'):
        PlannerSettings(joint_names=('a', 'b', 'c'), joint_max_jerk=(1.0, 2.0))
    with pytest.raises(InvalidInputError, match='max_jerk has 4 values but the robot has 3'):
        PlannerSettings(joint_max_jerk=(1.0,) * 4).check_against_model(NAMES, LOWER, UPPER)


def test_with_changes_returns_a_new_object_and_keeps_the_old():
    s = PlannerSettings()
    t = s.with_changes({'ptp.velocity_scaling': 0.25})
    assert s.ptp.velocity_scaling == 1.0 and t.ptp.velocity_scaling == 0.25
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.robot = 'panda'


def test_per_joint_lengths_must_match_joint_names():
    with pytest.raises(InvalidInputError, match='home_position has 2 values but joint_names '
                                                'names 3 joints'):
        PlannerSettings(joint_names=('a', 'b', 'c'), home_position=(0.0, 0.0))


def test_robot_or_urdf_required():
    with pytest.raises(InvalidInputError, match='robot .* or urdf_path'):
        PlannerSettings(robot='')
    assert PlannerSettings(robot='', urdf_path='/tmp/x.urdf').urdf_path == '/tmp/x.urdf'


NAMES = ('j1', 'j2', 'j3')
LOWER = np.array([-1.0, -2.0, -3.0])
UPPER = np.array([1.0, 2.0, 3.0])


def test_check_against_model_accepts_good_values():
    s = PlannerSettings(home_position=(0.5, -2.0, 3.0), joint_max_acceleration=(1, 1, 1))
    s.check_against_model(NAMES, LOWER, UPPER)
    s = PlannerSettings(joint_names=('j3', 'j1', 'j2'), home_position=(2.5, 0.0, 0.0))
    s.check_against_model(NAMES, LOWER, UPPER)


@pytest.mark.parametrize('kwargs, words', [
    ({'home_position': (0.0, 0.0)}, r'home_position has 2 values but the robot has 3'),
    ({'joint_max_acceleration': (1.0,) * 4}, r'max_acceleration has 4 values'),
    ({'home_position': (0.0, 2.5, 0.0)},
     r'home_position\[1\] = 2\.5 rad for joint j2 is outside its limits \[-2, 2\]'),
    # joint_names reorders: home_position[0] belongs to j2 here.
    ({'joint_names': ('j2', 'j1', 'j3'), 'home_position': (0.0, 1.5, 0.0)},
     r'home_position\[1\] = 1\.5 rad for joint j1'),
    ({'joint_names': ('j1', 'j2', 'jx')}, r'unknown jx; missing j3'),
    ({'joint_names': ('j1', 'j2')}, r'missing j3'),
])
def test_check_against_model_refuses(kwargs, words):
    with pytest.raises(InvalidInputError, match=words):
        PlannerSettings(**kwargs).check_against_model(NAMES, LOWER, UPPER)


@hsettings(max_examples=60, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True, width=64))
def test_scaling_accepted_exactly_in_the_half_open_unit_interval(x):
    ok = math.isfinite(x) and 0.0 < x <= 1.0
    try:
        s = PlannerSettings().with_changes({'ptp.acceleration_scaling': x})
    except InvalidInputError as err:
        assert not ok
        assert 'ptp.acceleration_scaling' in str(err)
    else:
        assert ok and s.ptp.acceleration_scaling == x


@pytest.mark.parametrize('spec', PARAMETERS, ids=lambda s: s.name)
def test_every_default_passes_its_own_check(spec):
    assert spec.check(spec.default) == spec.default
    assert spec.description and spec.allowed()


def _readme_parameter_rows():
    """``{name: live}`` from the trajectory_server parameter tables of the docs.

    The README's table, and tables with the same header on the reference pages in
    ``doc/`` (a feature's page documents its own parameters).
    """
    root = pathlib.Path(__file__).resolve().parents[1]
    header = '| parameter | type | default | live |'
    rows = {}
    for page in [root / 'README.md'] + sorted((root / 'doc').glob('*.md')):
        text = page.read_text()
        start = text.find(header)
        while start >= 0:
            lines = text[start:].splitlines()[2:]
            for line in itertools.takewhile(lambda ln: ln.startswith('|'), lines):
                cells = [c.strip() for c in line.strip('|').split('|')]
                for name in re.findall(r'`([^`]+)`', cells[0]):
                    assert name not in rows, f'{name} is documented twice ({page.name})'
                    rows[name] = cells[3] == 'yes'
            start = text.find(header, start + 1)
    return rows


def test_readme_parameter_table_lists_every_parameter_with_its_live_flag():
    rows = _readme_parameter_rows()
    assert set(rows) == set(SPECS), (set(SPECS) - set(rows), set(rows) - set(SPECS))
    for name, live in rows.items():
        assert live == SPECS[name].live, name
