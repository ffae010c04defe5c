"""ROS parameters: declared once with descriptors, overrides, params files, live changes."""

import os
import pathlib
import re

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from ros_helpers import RosHarness, to_parameters
from test_core_settings import flatten_yaml
import yaml

from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.settings import (
    ARM_SIM_PARAMETERS, ArmSimSettings, PARAMETERS, PlannerSettings)
from cp_ptp_planner.ros.parameters import (
    declare_arm_sim_parameters, declare_parameters, LiveParameters)

CONFIG = pathlib.Path(__file__).resolve().parents[1] / 'config'
pytestmark = [pytest.mark.ros, pytest.mark.timeout(60)]


@pytest.fixture
def context():
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']),
               signal_handler_options=SignalHandlerOptions.NO)
    nodes = []

    def make(params=None, cli_args=None, name='trajectory_server'):
        node = Node(name, context=ctx, parameter_overrides=to_parameters(params),
                    cli_args=cli_args, use_global_arguments=False,
                    start_parameter_services=False)
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()
    ctx.try_shutdown()


def test_every_parameter_declared_with_its_descriptor(context):
    node = context()
    config = declare_parameters(node)
    assert config == PlannerSettings()
    for spec in PARAMETERS:
        assert node.has_parameter(spec.name), spec.name
        d = node.describe_parameter(spec.name)
        assert d.description == spec.description + (f' [{spec.unit}]' if spec.unit else '')
        assert d.read_only == (not spec.live), spec.name
        assert spec.allowed() in d.additional_constraints
    structural = ('robot', 'urdf_path', 'base_frame', 'tip_frame', 'joint_names',
                  'sampling_rate')
    assert all(node.describe_parameter(n).read_only for n in structural)
    r = node.describe_parameter('ptp.velocity_scaling').floating_point_range[0]
    assert (r.from_value, r.to_value) == (0.0, 1.0)
    r = node.describe_parameter('sampling_rate').integer_range[0]
    assert (r.from_value, r.to_value) == (1, 1000)
    assert node.get_parameter('sampling_rate').value == 250
    assert node.get_parameter('robot').value == 'ur5'
    # List parameters that default to the model are typed but unset.
    assert node.describe_parameter('home_position').type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert node.get_parameter_or('home_position').type_ == Parameter.Type.NOT_SET


def test_overrides_are_used_and_integers_count_as_doubles(context):
    node = context({'robot': 'panda', 'cartesian.max_velocity': 1, 'ptp.sync': 'full',
                    'home_position': [0, 0, 0, -1, 0, 1, 0], 'sampling_rate': 500})
    config = declare_parameters(node)
    assert config.robot == 'panda'
    assert config.cartesian.max_velocity == 1.0
    assert node.get_parameter('cartesian.max_velocity').type_ == Parameter.Type.DOUBLE
    assert config.home_position == (0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0)
    assert config.ptp.sync == 'full' and config.sampling_rate == 500


@pytest.mark.parametrize('params, words', [
    ({'ptp.velocity_scaling': 0.0}, r'ptp\.velocity_scaling = 0 is out of range'),
    ({'ptp.profile': 'linear'}, r"'trapezoid', 'sine'"),
    ({'joint_limits.max_acceleration': [1.0, -2.0]}, r'max_acceleration\[1\]'),
])
def test_invalid_start_values_stop_the_declaration_with_the_reason(context, params, words):
    with pytest.raises(InvalidInputError, match=words):
        declare_parameters(context(params))


def test_jerk_parameters_declared_and_live(context):
    node = context()
    live = LiveParameters(node, declare_parameters(node))
    d = node.describe_parameter('joint_limits.max_jerk')
    assert d.read_only and d.type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert node.get_parameter_or('joint_limits.max_jerk').type_ == Parameter.Type.NOT_SET
    result = node.set_parameters_atomically([
        Parameter('ptp.profile', value='jerk'), Parameter('cartesian.profile', value='jerk'),
        Parameter('cartesian.max_jerk', value=3.0),
        Parameter('cartesian.max_angular_jerk', value=6.0)])
    assert result.successful, result.reason
    s = live.settings
    assert (s.ptp.profile, s.cartesian.profile) == ('jerk', 'jerk')
    assert (s.cartesian.max_jerk, s.cartesian.max_angular_jerk) == (3.0, 6.0)
    bad = node.set_parameters([Parameter('cartesian.max_jerk', value=-1.0)])[0]
    assert not bad.successful and 'cartesian.max_jerk' in bad.reason
    assert live.settings.cartesian.max_jerk == 3.0
    ro = node.set_parameters([Parameter('joint_limits.max_jerk', value=[1.0] * 6)])[0]
    assert not ro.successful and 'read-only' in ro.reason


def test_out_of_range_start_value_is_refused_with_the_allowed_range(context):
    with pytest.raises(InvalidInputError,
                       match=r'sampling_rate = 5000 is out of range; allowed: \[1, 1000\] Hz'):
        declare_parameters(context({'sampling_rate': 5000}))


@pytest.mark.parametrize('cli, words', [
    (['sampling_rate:=250.5'], r'sampling_rate must be an integer \(a whole number, in Hz\), '
                               r'got 250\.5'),
    (['sampling_rate:=fast'], r"sampling_rate must be a number, got 'fast'"),
    (['ptp.velocity_scaling:=slow'], r"ptp\.velocity_scaling must be a number, got 'slow'"),
    (['robot:=5'], r'robot must be a string, got 5'),
    (['joint_names:=[1, 2]'], r'joint_names must be a list of strings'),
    (['home_position:=[a, b]'], r'home_position must be a list of numbers'),
])
def test_start_value_of_the_wrong_type_is_refused_with_the_reason(context, cli, words):
    # Through the command line, as a user types it (rclpy would raise its own
    # InvalidParameterTypeException with a traceback).
    args = ['--ros-args'] + [a for c in cli for a in ('-p', c)]
    with pytest.raises(InvalidInputError, match=words):
        declare_parameters(context(cli_args=args))


def test_whole_number_double_is_taken_for_an_integer_at_start_and_live(context):
    node = context(cli_args=['--ros-args', '-p', 'sampling_rate:=500.0',
                             '-p', 'ik.max_iterations:=30.0', '-p', 'spline.tau:=2'])
    config = declare_parameters(node)
    assert config.sampling_rate == 500 and isinstance(config.sampling_rate, int)
    assert node.get_parameter('sampling_rate').type_ == Parameter.Type.INTEGER
    assert config.ik.max_iterations == 30 and config.spline.tau == 2.0
    assert node.get_parameter('spline.tau').type_ == Parameter.Type.DOUBLE
    live = LiveParameters(node, config)
    assert node.set_parameters([Parameter('ik.max_iterations', value=12.0)])[0].successful
    assert live.settings.ik.max_iterations == 12
    assert node.get_parameter('ik.max_iterations').type_ == Parameter.Type.INTEGER
    refused = node.set_parameters([Parameter('ik.max_iterations', value=12.5)])[0]
    assert not refused.successful and live.settings.ik.max_iterations == 12


def test_start_values_do_not_leave_probe_parameters_behind(context):
    node = context({'ptp.sync': 'full'})
    declare_parameters(node)
    names = set(node.list_parameters([], 0).names)
    # rclpy's own two, and ours: nothing else (no probe left declared).
    assert names - {spec.name for spec in PARAMETERS} == {
        'use_sim_time', 'start_type_description_service'}
    for spec in PARAMETERS:
        assert node.describe_parameter(spec.name).dynamic_typing is False, spec.name


def test_arm_sim_table_declared_with_descriptors(context):
    node = context({'publish_rate': 100.0, 'tracking_time_constant': 1}, name='arm_sim')
    config = declare_arm_sim_parameters(node)
    assert config == ArmSimSettings(publish_rate=100, tracking_time_constant=1.0)
    for spec in ARM_SIM_PARAMETERS:
        d = node.describe_parameter(spec.name)
        assert d.description == spec.description + (f' [{spec.unit}]' if spec.unit else '')
        assert d.read_only == (not spec.live), spec.name
    assert node.get_parameter('publish_rate').type_ == Parameter.Type.INTEGER
    assert node.get_parameter('check_collisions').value is True
    r = node.describe_parameter('tracking_time_constant').floating_point_range[0]
    assert (r.from_value, r.to_value) == (0.0, 10.0)
    with pytest.raises(InvalidInputError, match=r'publish_rate = 0 is out of range'):
        declare_arm_sim_parameters(context({'publish_rate': 0}, name='arm_sim'))
    with pytest.raises(InvalidInputError, match=r'check_collisions must be true or false'):
        declare_arm_sim_parameters(context({'check_collisions': 'yes'}, name='arm_sim'))


def test_live_changes_validated_and_applied(context):
    node = context()
    changes = []
    live = LiveParameters(node, declare_parameters(node),
                          on_change=lambda s, names: changes.append((s, names)))
    result = node.set_parameters([Parameter('ptp.velocity_scaling', value=0.5)])[0]
    assert result.successful
    assert live.settings.ptp.velocity_scaling == 0.5
    assert changes[-1][1] == ['ptp.velocity_scaling']
    assert changes[-1][0].ptp.velocity_scaling == 0.5
    # An integer is taken as the double.
    assert node.set_parameters([Parameter('ptp.velocity_scaling', value=1)])[0].successful
    assert live.settings.ptp.velocity_scaling == 1.0
    # Several at once, atomically.
    result = node.set_parameters_atomically([
        Parameter('cartesian.orientation', value='euler'), Parameter('spline.kind',
                                                                     value='bezier'),
        Parameter('on_new_request', value='replace')])
    assert result.successful
    s = live.settings
    assert (s.cartesian.orientation, s.spline.kind, s.on_new_request) == (
        'euler', 'bezier', 'replace')


@pytest.mark.parametrize('name, value, words', [
    ('ptp.velocity_scaling', 0.0, r'ptp\.velocity_scaling = 0 is out of range; allowed: \(0, '),
    ('ptp.sync', 'fastest', r"ptp\.sync = 'fastest' is not allowed; use one of 'async'"),
    ('spline.tau', -1.0, r'spline\.tau'),
    ('on_new_request', 'ignore', r"'queue', 'replace', 'reject'"),
    ('cartesian.max_velocity', 'fast', r'Wrong parameter type'),
    ('robot', 'panda', r'read-only'),
    ('sampling_rate', 500, r'read-only'),
])
def test_bad_live_changes_refused_with_a_reason_and_nothing_changes(context, name, value,
                                                                    words):
    node = context()
    live = LiveParameters(node, declare_parameters(node))
    before = live.settings
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert re.search(words, result.reason), result.reason
    assert live.settings is before
    assert node.get_parameter(name).value == before.to_flat()[name]


def test_atomic_change_with_one_bad_value_changes_nothing(context):
    node = context()
    live = LiveParameters(node, declare_parameters(node))
    result = node.set_parameters_atomically([
        Parameter('ptp.velocity_scaling', value=0.3), Parameter('ptp.sync', value='x')])
    assert not result.successful and 'ptp.sync' in result.reason
    assert live.settings.ptp.velocity_scaling == 1.0
    assert node.get_parameter('ptp.velocity_scaling').value == 1.0


def test_validate_hook_refuses_with_its_reason(context):
    node = context()

    def validate(s):
        if s.home_position and abs(s.home_position[0]) > 1.0:
            raise InvalidInputError('home_position[0] is outside its limits [-1, 1] rad')

    live = LiveParameters(node, declare_parameters(node), validate=validate)
    bad = node.set_parameters([Parameter('home_position', value=[2.0, 0.0])])[0]
    assert not bad.successful and 'outside its limits' in bad.reason
    good = node.set_parameters([Parameter('home_position', value=[0.5, 0.0])])[0]
    assert good.successful and live.settings.home_position == (0.5, 0.0)


def _yaml_names(path):
    data = yaml.safe_load(path.read_text())
    return dict(flatten_yaml(data['trajectory_server']['ros__parameters'])), data


@pytest.mark.parametrize('robot', ['ur5', 'panda'])
def test_params_file_mirrors_every_parameter_and_loads(context, robot):
    path = CONFIG / f'{robot}.yaml'
    values, data = _yaml_names(path)
    text = path.read_text()
    for spec in PARAMETERS:
        # Every parameter is either set in the file or shown commented out (model default).
        assert spec.name in values or re.search(
            r'#\s*' + re.escape(spec.name) + ':', text), spec.name
    assert set(values) <= {spec.name for spec in PARAMETERS}
    assert 'arm_sim' in data and 'publish_rate' in data['arm_sim']['ros__parameters']
    node = context(cli_args=['--ros-args', '--params-file', str(path)])
    config = declare_parameters(node)
    assert config.robot == robot
    flat = config.to_flat()
    for name, value in values.items():
        assert flat[name] == value, name
    # arm_sim reads the same file (its own block).
    arm = declare_arm_sim_parameters(
        context(cli_args=['--ros-args', '--params-file', str(path)], name='arm_sim'))
    assert arm.robot == robot and arm.to_flat() == {
        **ArmSimSettings(robot=robot).to_flat(),
        **data['arm_sim']['ros__parameters']} == ArmSimSettings(robot=robot).to_flat()


@pytest.mark.timeout(60)
def test_set_parameters_service_like_ros2_param_set():
    with RosHarness() as ros:
        node = ros.add_node(Node('trajectory_server', context=ros.context,
                                 use_global_arguments=False))
        live = LiveParameters(node, declare_parameters(node))
        request = SetParameters.Request(parameters=[
            ParameterMsg(name='ptp.acceleration_scaling', value=ParameterValue(
                type=ParameterType.PARAMETER_INTEGER, integer_value=1)),
            ParameterMsg(name='ptp.velocity_scaling', value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=0.2))])
        response = ros.call_service(None, SetParameters, '/trajectory_server/set_parameters',
                                    request)
        assert [r.successful for r in response.results] == [True, True]
        assert live.settings.ptp.velocity_scaling == 0.2
        assert live.settings.ptp.acceleration_scaling == 1.0
        request = SetParameters.Request(parameters=[ParameterMsg(
            name='ptp.profile', value=ParameterValue(
                type=ParameterType.PARAMETER_STRING, string_value='cubic'))])
        response = ros.call_service(None, SetParameters, '/trajectory_server/set_parameters',
                                    request)
        assert not response.results[0].successful
        assert "'trapezoid', 'sine'" in response.results[0].reason
        assert live.settings.ptp.profile == 'trapezoid'
