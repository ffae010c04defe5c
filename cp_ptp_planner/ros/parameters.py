"""ROS parameters of both nodes: declared once from the tables, validated live.

Every parameter of :data:`cp_ptp_planner.core.settings.PARAMETERS` (``trajectory_server``)
and :data:`~cp_ptp_planner.core.settings.ARM_SIM_PARAMETERS` (``arm_sim``) is declared
with a ``ParameterDescriptor`` (description, allowed values, range, ``read_only`` for the
structural ones). :func:`declare_parameters` returns the validated
:class:`~cp_ptp_planner.core.settings.PlannerSettings` (the node's ``Config``),
:func:`declare_arm_sim_parameters` the
:class:`~cp_ptp_planner.core.settings.ArmSimSettings`; :class:`LiveParameters` refuses
bad live changes with a reason and keeps the current settings up to date.

Start values (``-p``, ``--params-file``, ``parameter_overrides``) go through the same
checks as live changes, so a wrong type, a value out of range or an unknown choice raises
:class:`~cp_ptp_planner.core.errors.InvalidInputError` naming the parameter (the nodes
turn it into one FATAL line). Conveniences a ROS user expects: an integer given for a
double parameter (``-p cartesian.max_velocity:=1``) is taken as that double, a
whole-number double for an integer parameter (``-p sampling_rate:=500.0``) as that
integer; list parameters left empty mean "from the robot model" (they are declared typed
but unset, so ``ros2 param get`` prints "not set").
"""

import math
import threading

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.settings import (
    ARM_SIM_PARAMETERS, ArmSimSettings, PARAMETERS, PlannerSettings, SPECS)

#: The node's configuration type: the validated, frozen planner settings.
Config = PlannerSettings

_TYPES = {
    'bool': Parameter.Type.BOOL,
    'string': Parameter.Type.STRING,
    'integer': Parameter.Type.INTEGER,
    'double': Parameter.Type.DOUBLE,
    'string_array': Parameter.Type.STRING_ARRAY,
    'double_array': Parameter.Type.DOUBLE_ARRAY,
}


def descriptor_for(spec):
    """Build the ``ParameterDescriptor`` of one parameter.

    :param spec: a :class:`~cp_ptp_planner.core.settings.ParameterSpec`.
    :returns: the descriptor (description, constraints, range, read_only).
    """
    unit = f' [{spec.unit}]' if spec.unit else ''
    descriptor = ParameterDescriptor(
        name=spec.name,
        type=_TYPES[spec.value_type].value,
        description=spec.description + unit,
        additional_constraints=('allowed: ' + spec.allowed()
                                + ('' if spec.live else '; set at start only')),
        read_only=not spec.live)
    if spec.value_type == 'double' and spec.minimum is not None:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=float(spec.minimum),
            to_value=float(spec.maximum if spec.maximum is not None else 1e300),
            step=0.0)]
    elif spec.value_type == 'integer' and spec.minimum is not None:
        descriptor.integer_range = [IntegerRange(
            from_value=int(spec.minimum),
            to_value=int(spec.maximum if spec.maximum is not None else 2**62), step=1)]
    return descriptor


def coerce_value(spec, value):
    """Convert a value of a neighbouring type to the parameter's own type.

    An integer for a double becomes that double, a whole-number double for an integer
    that integer, integers in a double list doubles; anything else is returned as is (and
    refused by ``spec.check`` when it is of the wrong type).

    :param spec: the parameter's :class:`~cp_ptp_planner.core.settings.ParameterSpec`.
    :param value: a plain Python value (``None`` when not set).
    :returns: the value, converted where that is exact.
    """
    if value is None or isinstance(value, bool):
        return value
    if spec.value_type == 'double' and isinstance(value, int):
        return float(value)
    if (spec.value_type == 'integer' and isinstance(value, float) and math.isfinite(value)
            and value == int(value)):
        return int(value)
    if spec.value_type == 'double_array' and isinstance(value, (list, tuple)) and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    return value


def _coerce(parameter, specs):
    """:func:`coerce_value` for an ``rclpy.parameter.Parameter`` (the live path)."""
    spec = specs.get(parameter.name)
    if spec is None or parameter.type_ == Parameter.Type.NOT_SET:
        return parameter
    original = _value(parameter)
    value = coerce_value(spec, original)
    if value is original:
        return parameter
    return Parameter(parameter.name, _TYPES[spec.value_type], value)


def _value(parameter):
    """Plain Python value of a parameter (``None`` when not set, lists for arrays)."""
    if parameter.type_ == Parameter.Type.NOT_SET:
        return None
    value = parameter.value
    if parameter.type_ in (Parameter.Type.DOUBLE_ARRAY, Parameter.Type.STRING_ARRAY,
                           Parameter.Type.INTEGER_ARRAY, Parameter.Type.BOOL_ARRAY,
                           Parameter.Type.BYTE_ARRAY):
        return list(value)
    return value


def start_value(node, name):
    """Return the value given for parameter ``name`` at start (``None``: none given).

    rclpy has no public getter for the start values (``-p``, ``--params-file``,
    ``parameter_overrides``), and declaring a typed parameter with an override of another
    type raises ``InvalidParameterTypeException`` before any callback could convert or
    explain it. A parameter declared with ``dynamic_typing`` takes its override whatever
    its type, through the public API: this declares ``name`` that way, reads the value and
    undeclares it again, so that it can be declared typed with the checked value.

    :param node: an ``rclpy.node.Node`` on which ``name`` is not declared yet.
    :param name: the parameter name.
    :returns: the override as a plain value (lists for arrays), or ``None``.
    """
    probe = node.declare_parameter(name, None, ParameterDescriptor(dynamic_typing=True))
    value = _value(probe)
    node.undeclare_parameter(name)
    return value


def declare_table(node, specs):
    """Declare every parameter of a table on ``node``, with start values checked.

    :param node: an ``rclpy.node.Node``.
    :param specs: a table of :class:`~cp_ptp_planner.core.settings.ParameterSpec`.
    :returns: ``{name: value}`` (``None`` for an unset list parameter).
    :raises InvalidInputError: a start value of the wrong type or out of range, naming
        the parameter and what is allowed.
    """
    values = {}
    for spec in specs:
        given = coerce_value(spec, start_value(node, spec.name))
        if given is not None and spec.value_type.endswith('_array') and len(given) == 0:
            given = None          # an empty list: the model default, as if not given
        value = spec.default if given is None else spec.check(given)
        if spec.value_type.endswith('_array'):
            value = list(value) if len(value) else _TYPES[spec.value_type]
        parameter = node.declare_parameter(spec.name, value, descriptor_for(spec),
                                           ignore_override=True)
        values[spec.name] = _value(parameter)
    return values


def declare_parameters(node):
    """Declare every trajectory server parameter on ``node`` and validate the values.

    :param node: an ``rclpy.node.Node``.
    :returns: the validated :data:`Config`.
    :raises InvalidInputError: when a start value is invalid (names the parameter and what
        is allowed).
    """
    return PlannerSettings.from_flat(declare_table(node, PARAMETERS))


def declare_arm_sim_parameters(node):
    """Declare every ``arm_sim`` parameter on ``node`` and validate the values.

    :param node: an ``rclpy.node.Node``.
    :returns: the validated :class:`~cp_ptp_planner.core.settings.ArmSimSettings`.
    :raises InvalidInputError: when a start value is invalid.
    """
    return ArmSimSettings.from_flat(declare_table(node, ARM_SIM_PARAMETERS))


class LiveParameters:
    """Validate live parameter changes and keep the current settings.

    Registers a pre-set callback (integer to double), an on-set callback (refuses with the
    reason from :meth:`PlannerSettings.with_changes` or ``validate``) and a post-set
    callback (stores the new settings and calls ``on_change``).

    :param node: the node whose parameters were declared by :func:`declare_parameters`.
    :param settings: the settings returned by :func:`declare_parameters`.
    :param validate: optional ``validate(new_settings)`` raising ``InvalidInputError`` for
        checks that need more than the settings (e.g. home inside the robot's limits).
    :param on_change: optional ``on_change(new_settings, changed_names)`` after a change.
    :param specs: ``{name: ParameterSpec}`` of the node's table (default: the trajectory
        server's; ``ARM_SIM_SPECS`` for ``arm_sim``).
    """

    def __init__(self, node, settings, validate=None, on_change=None, specs=None):
        self._node = node
        self._specs = SPECS if specs is None else specs
        self._lock = threading.Lock()
        self._settings = settings
        self._pending = None
        self._validate = validate
        self._on_change = on_change
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    @property
    def settings(self):
        """The current :data:`Config` (a frozen object: safe to keep a reference)."""
        with self._lock:
            return self._settings

    def _pre_set(self, parameters):
        return [_coerce(p, self._specs) for p in parameters]

    def check(self, parameters):
        """Validate a list of changed parameters against the current settings.

        :param parameters: ``rclpy.parameter.Parameter`` list.
        :returns: ``(new_settings, None)`` or ``(None, reason)``.
        """
        changes = {}
        for parameter in parameters:
            spec = self._specs.get(parameter.name)
            if spec is None:
                continue
            if not spec.live:
                return None, (f'parameter {parameter.name} is set at start only '
                              f'(restart the node with -p {parameter.name}:=...)')
            value = _value(parameter)
            if value is None:
                if spec.value_type.endswith('_array'):
                    value = []
                else:
                    return None, f'parameter {parameter.name} cannot be unset'
            changes[parameter.name] = value
        try:
            new = self.settings.with_changes(changes)
            if self._validate is not None:
                self._validate(new)
        except InvalidInputError as err:
            return None, str(err)
        return new, None

    def _on_set(self, parameters):
        new, reason = self.check(parameters)
        if new is None:
            self._node.get_logger().warning(f'refused parameter change: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        with self._lock:
            self._pending = new
        return SetParametersResult(successful=True)

    def _post_set(self, parameters):
        with self._lock:
            new = self._pending
            self._pending = None
            if new is None:
                return
            self._settings = new
        names = [p.name for p in parameters if p.name in self._specs]
        self._node.get_logger().info(
            'parameters changed: ' + ', '.join(
                f'{p.name}={_value(p)!r}' for p in parameters if p.name in self._specs))
        if self._on_change is not None:
            self._on_change(new, names)
