"""Planner settings: every parameter of the trajectory server, validated without ROS.

The ROS layer (:mod:`cp_ptp_planner.ros.parameters`) declares one ROS parameter per entry of
:data:`PARAMETERS` and builds a :class:`PlannerSettings` from their values, so the checks
below are the ones a ``ros2 param set`` goes through, and they are testable without rclpy.

Names are the ROS parameter names (``ptp.velocity_scaling``, ``cartesian.max_velocity``,
...). An empty string or an empty list means "from the robot model" (``base_frame``,
``tip_frame``, ``joint_names``, ``home_position``, ``joint_limits.max_acceleration``,
``joint_limits.max_jerk``).

The simulated arm's parameters are a second table, :data:`ARM_SIM_PARAMETERS`, with
:class:`ArmSimSettings`. Both tables generate ``doc/parameters.md``
(:func:`parameters_markdown`; regenerate it with
``python -m cp_ptp_planner.core.settings > doc/parameters.md``).

Types: an integer given for a double parameter is taken as that double (``1`` is
``1.0``), and a whole-number double given for an integer parameter is taken as that
integer (``250.0`` is ``250``); ``250.5`` for an integer is refused. Everything else must
have the declared type.

Units are SI: m, rad, s, Hz.
"""

from dataclasses import dataclass, field, fields, replace
import math

import numpy as np

from cp_ptp_planner.core.cartesian import ORIENTATION_MODES, SPLINE_KINDS
from cp_ptp_planner.core.collision import DEFAULT_MAX_STEP
from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.joint_path import RETIMING_MODES
from cp_ptp_planner.core.kinematics import IKOptions

PTP_PROFILES = ('trapezoid', 'sine', 'jerk')
PTP_SYNC_MODES = ('async', 'sync', 'full')
CARTESIAN_PROFILES = ('trapezoid', 'sine', 'jerk')
ON_NEW_REQUEST_MODES = ('queue', 'replace', 'reject')
INITIAL_STATE_MODES = ('wait', 'home')

#: The parameter types of the tables (the ROS parameter types of the same names).
VALUE_TYPES = ('bool', 'string', 'integer', 'double', 'string_array', 'double_array')

#: ``ik.*`` defaults are those of the kinematics module.
_IK = IKOptions()


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: its name, type, default, allowed values and whether it changes live.

    :param name: the ROS parameter name (dotted).
    :param value_type: one of :data:`VALUE_TYPES`.
    :param default: the default value (``()`` for arrays that default to the model).
    :param description: one line for ``ros2 param describe``.
    :param live: ``True`` when it may change while the node runs (``ros2 param set``);
        ``False`` for structural parameters (read-only after start).
    :param choices: the allowed strings, for string parameters with a fixed set.
    :param minimum: smallest allowed value (numbers), inclusive unless ``open_minimum``.
    :param maximum: largest allowed value (numbers), inclusive.
    :param open_minimum: the minimum itself is not allowed (``(0, 1]``).
    :param unit: SI unit, for the documentation.
    """

    name: str
    value_type: str
    default: object
    description: str
    live: bool
    choices: tuple = ()
    minimum: float = None
    maximum: float = None
    open_minimum: bool = False
    unit: str = ''

    def allowed(self):
        """Describe the allowed values in words, e.g. ``'(0, 1]'`` or ``"'queue', 'reject'"``.

        :returns: a short string.
        """
        if self.choices:
            return ', '.join(repr(c) for c in self.choices)
        if self.value_type == 'bool':
            return 'true, false'
        if self.minimum is None and self.maximum is None:
            return 'any'
        low = '(' if self.open_minimum else '['
        high = '' if self.maximum is None else _number(self.maximum)
        text = (f'{low}{_number(self.minimum)}, {high}]' if high
                else f'{low}{_number(self.minimum)}, inf)')
        return text + (f' {self.unit}' if self.unit else '')

    def check(self, value):
        """Validate one value of this parameter.

        :param value: the value (string, number, or sequence for arrays).
        :returns: the value normalised (float, int, str or tuple).
        :raises InvalidInputError: with the parameter name, the value and what is allowed.
        """
        if self.value_type == 'string':
            if not isinstance(value, str):
                raise InvalidInputError(
                    f'parameter {self.name} must be a string, got {value!r}')
            if self.choices and value not in self.choices:
                raise InvalidInputError(
                    f'parameter {self.name} = {value!r} is not allowed; use one of '
                    f'{self.allowed()}')
            return value
        if self.value_type == 'bool':
            if not isinstance(value, (bool, np.bool_)):
                raise InvalidInputError(
                    f'parameter {self.name} must be true or false, got {value!r}')
            return bool(value)
        if self.value_type in ('integer', 'double'):
            if isinstance(value, (bool, np.bool_)) or not isinstance(
                    value, (int, float, np.number)):
                raise InvalidInputError(
                    f'parameter {self.name} must be a number, got {value!r}')
            if self.value_type == 'integer':
                if not math.isfinite(value) or float(value) != int(value):
                    raise InvalidInputError(
                        f'parameter {self.name} must be an integer (a whole number'
                        + (f', in {self.unit}' if self.unit else '') + f'), got {value!r}')
                value = int(value)
            else:
                value = float(value)
            self._check_range(value, self.name)
            return value
        if self.value_type == 'string_array':
            if isinstance(value, str) or not all(isinstance(v, str) for v in value):
                raise InvalidInputError(
                    f'parameter {self.name} must be a list of strings, got {value!r}')
            names = tuple(value)
            duplicates = sorted({n for n in names if names.count(n) > 1})
            if duplicates:
                raise InvalidInputError(
                    f'parameter {self.name} names {", ".join(duplicates)} more than once')
            if any(not n for n in names):
                raise InvalidInputError(f'parameter {self.name} contains an empty name')
            return names
        if self.value_type == 'double_array':
            try:
                values = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                raise InvalidInputError(
                    f'parameter {self.name} must be a list of numbers, got {value!r}') from None
            for i, v in enumerate(values):
                self._check_range(v, f'{self.name}[{i}]')
            return values
        raise InvalidInputError(f'parameter {self.name} has unknown type {self.value_type}')

    def _check_range(self, value, label):
        if not math.isfinite(value):
            raise InvalidInputError(f'parameter {label} = {value} must be finite')
        too_low = self.minimum is not None and (
            value <= self.minimum if self.open_minimum else value < self.minimum)
        too_high = self.maximum is not None and value > self.maximum
        if too_low or too_high:
            raise InvalidInputError(
                f'parameter {label} = {_number(value)} is out of range; allowed: '
                f'{self.allowed()}')


def _number(value):
    """Write a bound or a value: an integer in full (1000000), a double as ``:g`` (0.02)."""
    return str(value) if isinstance(value, int) else f'{value:g}'


def _spec(*args, **kwargs):
    return ParameterSpec(*args, **kwargs)


#: The robot, the same for both nodes.
_ROBOT = _spec('robot', 'string', 'ur5',
               'example-robot-data robot name (ur5, ur3, ur10, panda, xarm7, z1); ignored '
               'when urdf_path is set', live=False)
_URDF_PATH = _spec('urdf_path', 'string', '',
                   'URDF file to load instead of robot; empty: use robot', live=False)

#: Every parameter of the trajectory server, in declaration order (doc/parameters.md is
#: generated from it).
PARAMETERS = (
    _ROBOT,
    _URDF_PATH,
    _spec('base_frame', 'string', '',
          'frame of every pose (header.frame_id must be empty or this); empty: the model root',
          live=False),
    _spec('tip_frame', 'string', '',
          'TCP frame planned for; empty: the model default tool frame', live=False),
    _spec('joint_names', 'string_array', (),
          'planned joints (the others are locked); empty: every joint from base to tip. '
          'home_position, joint_limits.max_acceleration and joint_limits.max_jerk follow '
          'this order', live=False),
    _spec('home_position', 'double_array', (),
          'joint positions of go_home, one per planned joint; empty: the model home',
          live=True, unit='rad'),
    _spec('sampling_rate', 'integer', 250,
          'setpoint rate of joint_trajectory and sample rate of planned_trajectory',
          live=False, minimum=1, maximum=1000, unit='Hz'),
    _spec('stream_process', 'bool', True,
          'publish joint_trajectory from a streaming process of its own, fed through shared '
          'memory (false: from a thread of the server; the server also falls back to it, '
          'with a WARN, when the process cannot start)', live=False),
    _spec('stream_horizon', 'double', 0.02,
          'streaming process: how far ahead of its deadline a setpoint is produced; stop, '
          'hold, replace and speed_override reach the stream this long plus up to a period '
          'after they are handled',
          live=False, minimum=0.0, maximum=0.1, open_minimum=True, unit='s'),
    _spec('stream_priority', 'integer', 50,
          'SCHED_FIFO priority of the setpoint stream (the streaming process and the '
          "thread that produces its setpoints), as ros2_control's controller_manager asks "
          "for; the streaming process's DDS threads that take its publisher's lock run one "
          'below it; 0: normal scheduling. Without the '
          'right (CAP_SYS_NICE or an rtprio limit, ulimit -r) the stream runs at normal '
          'priority and one WARN says so',
          live=False, minimum=0, maximum=99),
    _spec('stream_cpu_latency', 'integer', -1,
          'PM QoS CPU latency request held while the setpoint stream moves (written to '
          '/dev/cpu_dma_latency, as cyclictest does): idle CPUs stay out of idle states '
          'slower to wake than this; 0: they poll and never halt. A trade-off to measure '
          "(bench/stream.py --cpu-latency): on the benchmarks' virtual machine 0 lowered the "
          "stream's p99 at 1 kHz but brought more 5-10 ms stalls (doc/benchmarks.md). "
          'Costs power while motions run (idle CPUs spin; on a virtual machine the host '
          'runs them); released while nothing moves. Needs write access to the device '
          '(root, or a udev rule for the group); refused, the stream runs without and one '
          'WARN says so. -1 (the default): no request',
          live=False, minimum=-1, maximum=1_000_000, unit='us'),
    _spec('request_priority', 'integer', 0,
          'SCHED_FIFO priority of the thread that plans the request topics (~/ptp, '
          "~/ptp_pose, ~/lin, ~/circ, ~/spline, ~/lin_path), so the machine's other work "
          "does not stretch a request's planning; 0 (the default): normal scheduling, since a "
          'planning burst at a real-time priority holds a core off every other process '
          "(other nodes' DDS threads included). Capped at "
          'stream_priority - 1 (the stream always preempts it; normal scheduling when '
          'stream_priority is 0). Without the right it plans at normal priority and one WARN '
          'says so',
          live=False, minimum=0, maximum=98),
    _spec('ptp.profile', 'string', 'trapezoid',
          'PTP velocity profile: trapezoid, sine (sine-squared acceleration) or jerk '
          '(jerk-limited double-S under joint_limits.max_jerk)', live=True,
          choices=PTP_PROFILES),
    _spec('ptp.sync', 'string', 'sync',
          'PTP axis synchronisation: async (each axis its fastest), sync (same end time), '
          'full (same phase times)', live=True, choices=PTP_SYNC_MODES),
    _spec('ptp.velocity_scaling', 'double', 1.0,
          'fraction of each joint velocity limit used by PTP', live=True,
          minimum=0.0, maximum=1.0, open_minimum=True),
    _spec('ptp.acceleration_scaling', 'double', 1.0,
          'fraction of each joint acceleration limit used by PTP', live=True,
          minimum=0.0, maximum=1.0, open_minimum=True),
    _spec('joint_limits.max_acceleration', 'double_array', (),
          'acceleration limit per planned joint (URDF has none); empty: from config/robots.yaml',
          live=False, minimum=0.0, open_minimum=True, unit='rad/s^2'),
    _spec('joint_limits.max_jerk', 'double_array', (),
          'jerk limit per planned joint, used by ptp.profile jerk (URDF has none); empty: '
          'from config/robots.yaml', live=False, minimum=0.0, open_minimum=True,
          unit='rad/s^3'),
    _spec('cartesian.max_velocity', 'double', 0.25,
          'TCP path speed limit of LIN, CIRC and splines', live=True,
          minimum=0.0, maximum=10.0, open_minimum=True, unit='m/s'),
    _spec('cartesian.max_acceleration', 'double', 1.0,
          'TCP path acceleration limit', live=True,
          minimum=0.0, maximum=100.0, open_minimum=True, unit='m/s^2'),
    _spec('cartesian.max_angular_velocity', 'double', 1.0,
          'TCP rotation speed limit', live=True,
          minimum=0.0, maximum=20.0, open_minimum=True, unit='rad/s'),
    _spec('cartesian.max_angular_acceleration', 'double', 2.0,
          'TCP rotation acceleration limit', live=True,
          minimum=0.0, maximum=200.0, open_minimum=True, unit='rad/s^2'),
    _spec('cartesian.max_jerk', 'double', 10.0,
          'TCP path jerk limit (cartesian.profile jerk)', live=True,
          minimum=0.0, maximum=10000.0, open_minimum=True, unit='m/s^3'),
    _spec('cartesian.max_angular_jerk', 'double', 20.0,
          'TCP rotation jerk limit (cartesian.profile jerk)', live=True,
          minimum=0.0, maximum=20000.0, open_minimum=True, unit='rad/s^3'),
    _spec('cartesian.profile', 'string', 'trapezoid',
          'profile of the path parameter of CP motions: trapezoid, sine or jerk '
          '(double-S under cartesian.max_jerk and cartesian.max_angular_jerk)', live=True,
          choices=CARTESIAN_PROFILES),
    _spec('cartesian.orientation', 'string', 'slerp',
          'orientation interpolation: slerp (rotation about one axis, default) or euler '
          "(the lecture's linear Euler angles)", live=True, choices=ORIENTATION_MODES),
    _spec('cartesian.retiming', 'string', 'limits',
          'how a CP motion too fast for the joints is slowed: limits (re-plan the path '
          'profile with lower cartesian limits, shape kept), uniform (stretch time) or '
          'optimal (time-optimal progress under joint and cartesian limits, shape not kept)',
          live=True, choices=RETIMING_MODES),
    _spec('blend_radius', 'double', 0.0,
          'fly-by radius around each junction of consecutive motions (a sequence, a '
          'multi-point ptp, lin_path); reduced to half of each adjacent path, 0: exact stop',
          live=True, minimum=0.0, maximum=1.0, unit='m'),
    _spec('spline.kind', 'string', 'hermite',
          'spline of ~/spline: cubic hermite or chained cubic bezier', live=True,
          choices=SPLINE_KINDS),
    _spec('spline.tau', 'double', 1.0,
          'tangent length factor of the spline supporting points', live=True,
          minimum=0.0, maximum=5.0, open_minimum=True),
    _spec('ik.max_iterations', 'integer', _IK.max_iterations,
          'IK iterations per attempt (from the seed, then per restart)', live=True,
          minimum=1, maximum=10000),
    _spec('ik.tolerance', 'double', _IK.tolerance,
          'IK stops iterating when the norm of the SE3 log error is below this', live=True,
          minimum=0.0, maximum=1e-2, open_minimum=True),
    _spec('ik.damping', 'double', _IK.damping,
          'constant part of the least-squares damping: lambda = damping + error_damping '
          '* |e|^2', live=True, minimum=0.0, maximum=1.0),
    _spec('ik.error_damping', 'double', _IK.error_damping,
          'error-dependent part of the least-squares damping (cautious far from the '
          'target, plain Newton near it)', live=True, minimum=0.0, maximum=10.0),
    _spec('ik.stall_iterations', 'integer', _IK.stall_iterations,
          'an IK attempt restarts after this many iterations that each reduce the squared '
          'error by less than half', live=True, minimum=1, maximum=1000),
    _spec('ik.solutions', 'integer', 4,
          'when the attempt from the current configuration fails, collect this many IK '
          'solutions and take the nearest (ptp_pose and CP starts); 1 = first found',
          live=True, minimum=1, maximum=100),
    _spec('ik.max_restarts', 'integer', _IK.max_restarts,
          'random restarts when an IK attempt stalls (ptp_pose and CP goals)', live=True,
          minimum=0, maximum=1000),
    _spec('ik.position_tolerance', 'double', _IK.position_tolerance,
          'IK success: TCP position within this', live=True,
          minimum=0.0, maximum=1e-2, open_minimum=True, unit='m'),
    _spec('ik.orientation_tolerance', 'double', _IK.orientation_tolerance,
          'IK success: TCP orientation within this angle', live=True,
          minimum=0.0, maximum=1e-2, open_minimum=True, unit='rad'),
    _spec('ik.max_step', 'double', _IK.max_step,
          'largest norm of the joint step of one IK iteration', live=True,
          minimum=0.0, maximum=10.0, open_minimum=True, unit='rad'),
    _spec('collision.enabled', 'bool', True,
          'check every plan for self-collisions and obstacles before it is accepted',
          live=True),
    _spec('collision.padding', 'double', 0.01,
          'obstacles are grown by this on every side before checking (the links are not)',
          live=True, minimum=0.0, maximum=1.0, unit='m'),
    _spec('collision.max_step', 'double', DEFAULT_MAX_STEP,
          'largest motion of any robot point between two checked configurations (extra '
          'checks between the samples when they are farther apart)', live=True,
          minimum=0.0, maximum=1.0, open_minimum=True, unit='m'),
    _spec('collision.objects_file', 'string', '',
          'YAML file of obstacles loaded at start (box, sphere, cylinder in the base frame); '
          'empty: none', live=False),
    _spec('on_new_request', 'string', 'queue',
          'request while moving: queue (after the planned ones), replace (controlled stop, '
          'then the new motion) or reject', live=True, choices=ON_NEW_REQUEST_MODES),
    _spec('initial_state', 'string', 'wait',
          'before the first joint_states: wait (reject requests) or home (plan from '
          'home_position)', live=False, choices=INITIAL_STATE_MODES),
    _spec('replace_margin', 'double', 0.1,
          'replace: time between the request and the start of the stop ramp (grows when '
          'planning takes longer)', live=True, minimum=0.0, maximum=5.0, open_minimum=True,
          unit='s'),
)

SPECS = {spec.name: spec for spec in PARAMETERS}
LIVE_PARAMETERS = tuple(spec.name for spec in PARAMETERS if spec.live)


def _check_fields(obj, prefix):
    for f in fields(obj):
        spec = SPECS[prefix + f.name]
        object.__setattr__(obj, f.name, spec.check(getattr(obj, f.name)))


@dataclass(frozen=True)
class PtpSettings:
    """PTP settings (``ptp.*``)."""

    profile: str = SPECS['ptp.profile'].default
    sync: str = SPECS['ptp.sync'].default
    velocity_scaling: float = SPECS['ptp.velocity_scaling'].default
    acceleration_scaling: float = SPECS['ptp.acceleration_scaling'].default

    def __post_init__(self):
        _check_fields(self, 'ptp.')


@dataclass(frozen=True)
class CartesianSettings:
    """CP settings (``cartesian.*``): TCP limits, profile, orientation and re-timing mode."""

    max_velocity: float = SPECS['cartesian.max_velocity'].default
    max_acceleration: float = SPECS['cartesian.max_acceleration'].default
    max_angular_velocity: float = SPECS['cartesian.max_angular_velocity'].default
    max_angular_acceleration: float = SPECS['cartesian.max_angular_acceleration'].default
    max_jerk: float = SPECS['cartesian.max_jerk'].default
    max_angular_jerk: float = SPECS['cartesian.max_angular_jerk'].default
    profile: str = SPECS['cartesian.profile'].default
    orientation: str = SPECS['cartesian.orientation'].default
    retiming: str = SPECS['cartesian.retiming'].default

    def __post_init__(self):
        _check_fields(self, 'cartesian.')


@dataclass(frozen=True)
class SplineSettings:
    """Spline settings (``spline.*``)."""

    kind: str = SPECS['spline.kind'].default
    tau: float = SPECS['spline.tau'].default

    def __post_init__(self):
        _check_fields(self, 'spline.')


@dataclass(frozen=True)
class IkSettings:
    """Inverse kinematics settings (``ik.*``), the fields of ``kinematics.IKOptions``."""

    max_iterations: int = SPECS['ik.max_iterations'].default
    tolerance: float = SPECS['ik.tolerance'].default
    damping: float = SPECS['ik.damping'].default
    max_restarts: int = SPECS['ik.max_restarts'].default
    position_tolerance: float = SPECS['ik.position_tolerance'].default
    orientation_tolerance: float = SPECS['ik.orientation_tolerance'].default
    max_step: float = SPECS['ik.max_step'].default
    error_damping: float = SPECS['ik.error_damping'].default
    stall_iterations: int = SPECS['ik.stall_iterations'].default
    solutions: int = SPECS['ik.solutions'].default

    def __post_init__(self):
        _check_fields(self, 'ik.')


@dataclass(frozen=True)
class CollisionSettings:
    """Collision checking settings (``collision.*``)."""

    enabled: bool = SPECS['collision.enabled'].default
    padding: float = SPECS['collision.padding'].default
    max_step: float = SPECS['collision.max_step'].default
    objects_file: str = SPECS['collision.objects_file'].default

    def __post_init__(self):
        _check_fields(self, 'collision.')


_GROUPS = {'ptp': PtpSettings, 'cartesian': CartesianSettings, 'spline': SplineSettings,
           'ik': IkSettings, 'collision': CollisionSettings}
_TOP = {'robot', 'urdf_path', 'base_frame', 'tip_frame', 'joint_names', 'home_position',
        'sampling_rate', 'stream_process', 'stream_horizon', 'stream_priority',
        'stream_cpu_latency', 'request_priority', 'on_new_request', 'initial_state',
        'replace_margin', 'blend_radius'}
_RENAMED = {'joint_limits.max_acceleration': 'joint_max_acceleration',
            'joint_limits.max_jerk': 'joint_max_jerk'}


def checked_values(specs, values):
    """Validate parameter values by name against a table.

    :param specs: ``{name: ParameterSpec}``.
    :param values: mapping of parameter name to value; ``None`` values are skipped.
    :returns: ``{name: normalised value}``.
    :raises InvalidInputError: on an unknown name or an invalid value.
    """
    out = {}
    for name, value in values.items():
        if value is None:
            continue
        if name not in specs:
            raise InvalidInputError(
                f'unknown parameter {name!r}; known: {", ".join(sorted(specs))}')
        out[name] = specs[name].check(value)
    return out


class _FlatSettings:
    """``from_flat`` for settings classes with a ``with_changes``."""

    @classmethod
    def from_flat(cls, values):
        """Build settings from ROS parameter names, e.g. ``{'ptp.sync': 'full'}``.

        Missing names keep their defaults; ``None`` counts as missing.

        :param values: mapping of parameter name to value.
        :returns: a new settings object.
        :raises InvalidInputError: on an unknown name or an invalid value.
        """
        return cls().with_changes(values)


@dataclass(frozen=True)
class PlannerSettings(_FlatSettings):
    """Every parameter of the trajectory server, validated on construction.

    Build one from ROS-style flat names with :meth:`from_flat`, change some with
    :meth:`with_changes` (the live ``ros2 param set`` path), get them back with
    :meth:`to_flat`. Checks that need the robot (lengths per joint, home inside the limits)
    are in :meth:`check_against_model`.

    :raises InvalidInputError: naming the parameter, the value and the allowed range/values.
    """

    robot: str = SPECS['robot'].default
    urdf_path: str = SPECS['urdf_path'].default
    base_frame: str = SPECS['base_frame'].default
    tip_frame: str = SPECS['tip_frame'].default
    joint_names: tuple = ()
    home_position: tuple = ()
    sampling_rate: int = SPECS['sampling_rate'].default
    stream_process: bool = SPECS['stream_process'].default
    stream_horizon: float = SPECS['stream_horizon'].default
    stream_priority: int = SPECS['stream_priority'].default
    stream_cpu_latency: int = SPECS['stream_cpu_latency'].default
    request_priority: int = SPECS['request_priority'].default
    ptp: PtpSettings = field(default_factory=PtpSettings)
    joint_max_acceleration: tuple = ()
    joint_max_jerk: tuple = ()
    cartesian: CartesianSettings = field(default_factory=CartesianSettings)
    spline: SplineSettings = field(default_factory=SplineSettings)
    ik: IkSettings = field(default_factory=IkSettings)
    collision: CollisionSettings = field(default_factory=CollisionSettings)
    on_new_request: str = SPECS['on_new_request'].default
    initial_state: str = SPECS['initial_state'].default
    replace_margin: float = SPECS['replace_margin'].default
    blend_radius: float = SPECS['blend_radius'].default

    def __post_init__(self):
        for name in _TOP:
            object.__setattr__(self, name, SPECS[name].check(getattr(self, name)))
        for name, attr in _RENAMED.items():
            object.__setattr__(self, attr, SPECS[name].check(getattr(self, attr)))
        for group, cls in _GROUPS.items():
            if not isinstance(getattr(self, group), cls):
                raise InvalidInputError(f'{group} must be a {cls.__name__}')
        if not self.robot and not self.urdf_path:
            raise InvalidInputError('set parameter robot (e.g. ur5) or urdf_path')
        if self.joint_names:
            for name, values in (('home_position', self.home_position),
                                 ('joint_limits.max_acceleration',
                                  self.joint_max_acceleration),
                                 ('joint_limits.max_jerk', self.joint_max_jerk)):
                if values and len(values) != len(self.joint_names):
                    raise InvalidInputError(
                        f'parameter {name} has {len(values)} values but joint_names names '
                        f'{len(self.joint_names)} joints; give one value per joint')

    @property
    def request_scheduling_priority(self):
        """SCHED_FIFO priority of the request thread: ``request_priority`` below the stream's.

        ``min(request_priority, stream_priority - 1)``, 0 (normal scheduling) when either is
        0: planning never preempts the setpoint stream.
        """
        if not self.stream_priority:
            return 0
        return max(0, min(self.request_priority, self.stream_priority - 1))

    @property
    def sampling_period(self):
        """Seconds between two setpoints, ``1 / sampling_rate``."""
        return 1.0 / self.sampling_rate

    def with_changes(self, values):
        """Return a copy with some parameters changed (ROS names), validated.

        :param values: mapping of parameter name to new value.
        :returns: a new :class:`PlannerSettings`.
        :raises InvalidInputError: on an unknown name or an invalid value.
        """
        top = {}
        groups = {}
        for name, value in checked_values(SPECS, values).items():
            if name in _RENAMED:
                top[_RENAMED[name]] = value
            elif '.' in name:
                group, key = name.split('.', 1)
                groups.setdefault(group, {})[key] = value
            else:
                top[name] = value
        for group, changes in groups.items():
            top[group] = replace(getattr(self, group), **changes)
        return replace(self, **top)

    def to_flat(self):
        """Return every parameter by its ROS name.

        :returns: dict of name to value (tuples for arrays).
        """
        out = {}
        for spec in PARAMETERS:
            if spec.name in _RENAMED:
                out[spec.name] = getattr(self, _RENAMED[spec.name])
            elif '.' in spec.name:
                group, key = spec.name.split('.', 1)
                out[spec.name] = getattr(getattr(self, group), key)
            else:
                out[spec.name] = getattr(self, spec.name)
        return out

    def check_against_model(self, joint_names, lower, upper):
        """Check the per-joint parameters against the robot's planned joints.

        :param joint_names: the robot's planned joint names.
        :param lower: lower position limits, rad.
        :param upper: upper position limits, rad.
        :raises InvalidInputError: wrong length, unknown joint name, home outside the limits.
        """
        n = len(joint_names)
        if self.joint_names:
            unknown = [j for j in self.joint_names if j not in joint_names]
            missing = [j for j in joint_names if j not in self.joint_names]
            if unknown or missing:
                raise InvalidInputError(
                    'parameter joint_names must name every planned joint once: '
                    + (f'unknown {", ".join(unknown)}; ' if unknown else '')
                    + (f'missing {", ".join(missing)}; ' if missing else '')
                    + f'the model has {", ".join(joint_names)}')
        for name, values in (('home_position', self.home_position),
                             ('joint_limits.max_acceleration', self.joint_max_acceleration),
                             ('joint_limits.max_jerk', self.joint_max_jerk)):
            if values and len(values) != n:
                raise InvalidInputError(
                    f'parameter {name} has {len(values)} values but the robot has {n} planned '
                    f'joints ({", ".join(joint_names)})')
        if self.home_position:
            home = np.asarray(self.home_position)
            order = list(self.joint_names) if self.joint_names else list(joint_names)
            for i, name in enumerate(order):
                k = list(joint_names).index(name)
                if not lower[k] <= home[i] <= upper[k]:
                    raise InvalidInputError(
                        f'parameter home_position[{i}] = {home[i]:g} rad for joint {name} is '
                        f'outside its limits [{lower[k]:g}, {upper[k]:g}] rad')


# ----------------------------------------------------------------------------- arm_sim

#: Every parameter of the simulated arm ``arm_sim``, in declaration order.
ARM_SIM_PARAMETERS = (
    _ROBOT,
    _URDF_PATH,
    _spec('joint_names', 'string_array', (),
          'joints of the arm, in the order of joint_states; empty: the planned joints of '
          'the model', live=False),
    _spec('initial_positions', 'double_array', (),
          'start position, in the order of joint_names; empty: the robot home', live=False,
          unit='rad'),
    _spec('publish_rate', 'integer', 250,
          'rate of joint_states', live=False, minimum=1, maximum=10000, unit='Hz'),
    _spec('tracking_time_constant', 'double', 0.0,
          'first-order lag of the arm behind its command; 0 = ideal tracking', live=True,
          minimum=0.0, maximum=10.0, unit='s'),
    _spec('velocity_tolerance', 'double', 0.02,
          'relative slack of the velocity guard on setpoint steps (0.02 = 2 %)', live=True,
          minimum=0.0, maximum=1.0),
    _spec('check_collisions', 'bool', True,
          'fault when a commanded configuration collides (the robot with itself or with '
          'the collision objects)', live=False),
)

ARM_SIM_SPECS = {spec.name: spec for spec in ARM_SIM_PARAMETERS}


@dataclass(frozen=True)
class ArmSimSettings(_FlatSettings):
    """Every parameter of ``arm_sim``, validated on construction.

    The same flat API as :class:`PlannerSettings`: ``from_flat``, :meth:`with_changes`,
    :meth:`to_flat`.

    :raises InvalidInputError: naming the parameter, the value and what is allowed.
    """

    robot: str = ARM_SIM_SPECS['robot'].default
    urdf_path: str = ARM_SIM_SPECS['urdf_path'].default
    joint_names: tuple = ()
    initial_positions: tuple = ()
    publish_rate: int = ARM_SIM_SPECS['publish_rate'].default
    tracking_time_constant: float = ARM_SIM_SPECS['tracking_time_constant'].default
    velocity_tolerance: float = ARM_SIM_SPECS['velocity_tolerance'].default
    check_collisions: bool = ARM_SIM_SPECS['check_collisions'].default

    def __post_init__(self):
        for spec in ARM_SIM_PARAMETERS:
            object.__setattr__(self, spec.name, spec.check(getattr(self, spec.name)))
        if not self.robot and not self.urdf_path:
            raise InvalidInputError('set parameter robot (e.g. ur5) or urdf_path')

    def with_changes(self, values):
        """Return a copy with some parameters changed, validated.

        :param values: mapping of parameter name to new value.
        :returns: a new :class:`ArmSimSettings`.
        :raises InvalidInputError: on an unknown name or an invalid value.
        """
        return replace(self, **checked_values(ARM_SIM_SPECS, values))

    def to_flat(self):
        """Return every parameter by its name.

        :returns: dict of name to value (tuples for arrays).
        """
        return {spec.name: getattr(self, spec.name) for spec in ARM_SIM_PARAMETERS}


# ----------------------------------------------------------------------------- docs

#: The nodes and their tables, in the order of ``doc/parameters.md``.
NODE_PARAMETERS = (('trajectory_server', PARAMETERS), ('arm_sim', ARM_SIM_PARAMETERS))

_DOC_HEADER = '''\
# Parameters

<!-- Generated from cp_ptp_planner/core/settings.py; do not edit. Regenerate with
     .venv/bin/python -m cp_ptp_planner.core.settings > doc/parameters.md -->

Every parameter is declared once, from the tables in `cp_ptp_planner/core/settings.py`,
with its description and range (`ros2 param describe` shows them). *Live* parameters
change while the node runs (`ros2 param set`); a bad value is refused with the reason and
nothing changes. The others are read-only after start: set them with `-p name:=value` or
`--params-file`. A bad start value ends the node with one FATAL line naming the parameter
and what is allowed, and exit status 1.

Types: an integer given for a double parameter is taken as that double (`-p
cartesian.max_velocity:=1` is 1.0), and a whole-number double given for an integer
parameter is taken as that integer (`-p sampling_rate:=500.0` is 500); `500.5` for an
integer parameter is refused. A list parameter that is empty (the default) means "from
the robot model". `config/ur5.yaml` and `config/panda.yaml` list every parameter of both
nodes (the model-derived lists and the IK tuning commented out, with their values).
'''


def _doc_value(spec):
    if spec.value_type == 'bool':
        return 'true' if spec.default else 'false'
    if spec.value_type.endswith('_array'):
        return '`[]`' if not spec.default else f'`{list(spec.default)}`'
    if spec.value_type == 'string':
        return f"`'{spec.default}'`"
    return f'`{spec.default!r}`'


def parameters_markdown():
    """Render both parameter tables as the Markdown page ``doc/parameters.md``.

    :returns: the page's text.
    """
    out = [_DOC_HEADER]
    for node, table in NODE_PARAMETERS:
        out.append(f'\n## {node}\n\n'
                   '| parameter | type | default | unit | live | allowed | meaning |\n'
                   '|---|---|---|---|---|---|---|\n')
        for spec in table:
            allowed = spec.allowed()
            if spec.unit and allowed.endswith(' ' + spec.unit):
                allowed = allowed[:-len(spec.unit) - 1]
            allowed = '' if allowed == 'any' else allowed.replace("'", '`')
            if spec.value_type == 'double_array' and allowed:
                allowed = 'each ' + allowed
            out.append(f'| `{spec.name}` | {spec.value_type.replace("_", " ")} | '
                       f'{_doc_value(spec)} | {spec.unit} | {"yes" if spec.live else "no"} | '
                       f'{allowed} | {spec.description.replace("|", "/")} |\n')
    return ''.join(out)


if __name__ == '__main__':
    print(parameters_markdown(), end='')
