"""PlannerSettings: defaults, validation with reasons, flat (ROS-name) round trips."""

import dataclasses
import itertools
import math
import pathlib
import re

from hypothesis import given, settings as hsettings, strategies as st
import numpy as np
import pytest
import yaml

from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.settings import (
    ARM_SIM_PARAMETERS, ArmSimSettings, CartesianSettings, LIVE_PARAMETERS, NODE_PARAMETERS,
    PARAMETERS, parameters_markdown, PlannerSettings, PtpSettings, SPECS)

DESIGN_PARAMETERS = [
    'robot', 'urdf_path', 'base_frame', 'tip_frame', 'joint_names', 'home_position',
    'sampling_rate', 'ptp.profile', 'ptp.sync', 'ptp.velocity_scaling',
    'ptp.acceleration_scaling', 'joint_limits.max_acceleration', 'cartesian.max_velocity',
    'cartesian.max_acceleration', 'cartesian.max_angular_velocity',
    'cartesian.max_angular_acceleration', 'cartesian.profile', 'cartesian.orientation',
    'spline.kind', 'spline.tau', 'on_new_request']
# The server-specific ones: ik.*, initial_state, replace_margin, cartesian.retiming.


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


@pytest.mark.parametrize('stream, request_, expected', [
    (50, 10, 10),       # below the stream
    (50, 49, 49),
    (50, 50, 49),       # never at the stream's priority: capped one below it
    (20, 98, 19),
    (1, 10, 0),         # nothing below the stream's lowest real-time priority
    (0, 10, 0),         # the stream at normal scheduling: the requests too
    (50, 0, 0),         # asked for normal scheduling
])
def test_request_priority_stays_below_the_stream(stream, request_, expected):
    s = PlannerSettings(stream_priority=stream, request_priority=request_)
    assert s.request_scheduling_priority == expected
    assert PlannerSettings().request_priority == 0      # normal scheduling by default


def test_request_priority_range_is_refused_with_the_reason():
    for value in (-1, 99):
        with pytest.raises(InvalidInputError, match='request_priority'):
            PlannerSettings().with_changes({'request_priority': value})
    assert 'request_priority' not in LIVE_PARAMETERS


def test_the_cpu_latency_request_is_off_by_default_and_its_range_refused_in_full_numbers():
    assert PlannerSettings().stream_cpu_latency == -1         # opt-in: no request
    for value in (-1, 0, 1_000_000):
        assert PlannerSettings().with_changes(
            {'stream_cpu_latency': value}).stream_cpu_latency == value
    for value in (-2, 1_000_001):
        with pytest.raises(InvalidInputError) as err:
            PlannerSettings().with_changes({'stream_cpu_latency': value})
        assert str(err.value) == (f'parameter stream_cpu_latency = {value} is out of range; '
                                  'allowed: [-1, 1000000] us')
    assert 'stream_cpu_latency' not in LIVE_PARAMETERS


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


ROOT = pathlib.Path(__file__).resolve().parents[1]
REGENERATE = '.venv/bin/python -m cp_ptp_planner.core.settings > doc/parameters.md'


def test_parameters_page_is_generated_from_the_tables():
    page = ROOT / 'doc' / 'parameters.md'
    assert page.read_text() == parameters_markdown(), (
        f'doc/parameters.md is stale; regenerate it with: {REGENERATE}')


def _table_rows(text, heading):
    """``{name: cells}`` of the parameter table under ``## heading`` of a Markdown page."""
    lines = text[text.index(f'## {heading}\n'):].splitlines()[4:]
    rows = {}
    for line in itertools.takewhile(lambda ln: ln.startswith('|'), lines):
        cells = [c.strip() for c in line.strip('|').split('|')]
        rows[cells[0].strip('`')] = cells
    return rows


@pytest.mark.parametrize('node, table', NODE_PARAMETERS, ids=[n for n, _ in NODE_PARAMETERS])
def test_parameters_page_lists_every_parameter_with_type_default_and_live_flag(node, table):
    rows = _table_rows(parameters_markdown(), node)
    assert list(rows) == [spec.name for spec in table]
    for spec in table:
        cells = rows[spec.name]
        assert cells[1] == spec.value_type.replace('_', ' ')
        assert cells[3] == spec.unit and cells[4] == ('yes' if spec.live else 'no')
        if spec.value_type in ('integer', 'double'):
            assert cells[2] == f'`{spec.default!r}`'
    # Against hand-written expectations (a mistyped renderer fails these).
    server = _table_rows(parameters_markdown(), 'trajectory_server')
    assert server['sampling_rate'][1:6] == ['integer', '`250`', 'Hz', 'no', '[1, 1000]']
    assert server['ptp.velocity_scaling'][5] == '(0, 1]'
    assert server['ptp.sync'][5] == '`async`, `sync`, `full`'
    assert server['joint_limits.max_acceleration'][5] == 'each (0, inf)'
    arm = _table_rows(parameters_markdown(), 'arm_sim')
    assert arm['check_collisions'][1:6] == ['bool', 'true', '', 'no', 'true, false']
    assert arm['publish_rate'][1:6] == ['integer', '`250`', 'Hz', 'no', '[1, 10000]']


def test_arm_sim_settings_validate_and_round_trip():
    s = ArmSimSettings.from_flat({'publish_rate': 100.0, 'tracking_time_constant': 1})
    assert s.publish_rate == 100 and isinstance(s.publish_rate, int)
    assert s.tracking_time_constant == 1.0 and s.check_collisions is True
    assert ArmSimSettings.from_flat(s.to_flat()) == s
    assert set(s.to_flat()) == {spec.name for spec in ARM_SIM_PARAMETERS}
    for values, words in (({'publish_rate': 0}, r'publish_rate = 0 is out of range'),
                          ({'publish_rate': 99.5}, r'publish_rate must be an integer'),
                          ({'tracking_time_constant': -1.0}, r'out of range; allowed: \[0, 10\]'),
                          ({'check_collisions': 1}, r'check_collisions must be true or false'),
                          ({'robot': '', 'urdf_path': ''}, r'set parameter robot'),
                          ({'sampling_rate': 250}, r"unknown parameter 'sampling_rate'")):
        with pytest.raises(InvalidInputError, match=words):
            ArmSimSettings.from_flat(values)


def flatten_yaml(d, prefix=''):
    """Yield ``(dotted name, value)`` of a nested ``ros__parameters`` mapping."""
    for key, value in d.items():
        if isinstance(value, dict):
            yield from flatten_yaml(value, prefix + key + '.')
        else:
            yield prefix + key, value


_YAML_TYPES = {'bool': bool, 'string': str, 'integer': int, 'double': float,
               'string_array': list, 'double_array': list}


#: The parameter files (robots.yaml holds robot limits, not node parameters).
# ROS parameter files (robots.yaml holds limits, *_obstacles.yaml obstacle scenes).
PARAMETER_FILES = sorted(p for p in (ROOT / 'config').glob('*.yaml')
                         if 'ros__parameters' in p.read_text())


def test_there_are_parameter_files_for_ur5_and_panda():
    assert [p.name for p in PARAMETER_FILES] == ['panda.yaml', 'ur5.yaml']


@pytest.mark.parametrize('path', PARAMETER_FILES, ids=lambda p: p.name)
def test_config_files_mirror_the_tables(path):
    data = yaml.safe_load(path.read_text())
    text = path.read_text()
    assert set(data) == {node for node, _ in NODE_PARAMETERS}
    for node, table in NODE_PARAMETERS:
        values = dict(flatten_yaml(data[node]['ros__parameters']))
        block = text[text.index(f'\n{node}:'):]
        specs = {spec.name: spec for spec in table}
        assert set(values) <= set(specs), set(values) - set(specs)
        for spec in table:
            if spec.name not in values:
                # Not set: shown commented out (the model-derived lists, the IK tuning).
                assert re.search(r'#\s*' + re.escape(spec.name) + ':', block), spec.name
                continue
            value = values[spec.name]
            # The file's YAML type is the parameter's type (a double needs its decimal
            # point: ROS reads 1 as an integer).
            assert type(value) is _YAML_TYPES[spec.value_type], (node, spec.name, value)
            assert spec.check(value) == (tuple(value) if isinstance(value, list) else value)
            expected = path.stem if spec.name == 'robot' else spec.default
            assert value == expected, (node, spec.name, value, expected)
