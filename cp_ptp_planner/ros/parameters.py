"""ROS parameters of the trajectory server: declared once, validated live.

Every parameter of :data:`cp_ptp_planner.core.settings.PARAMETERS` is declared with a
``ParameterDescriptor`` (description, allowed values, range, ``read_only`` for the
structural ones). :func:`declare_parameters` returns the validated
:class:`~cp_ptp_planner.core.settings.PlannerSettings` (the node's ``Config``);
:class:`LiveParameters` refuses bad live changes with a reason and keeps the current
settings up to date.

Two conveniences a ROS user expects: an integer given for a double parameter
(``ros2 param set ... ptp.velocity_scaling 1`` or ``-p cartesian.max_velocity:=1``) is
taken as that double; list parameters left empty mean "from the robot model" (they are
declared typed but unset, so ``ros2 param get`` prints "not set").
"""

import threading

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.settings import PARAMETERS, PlannerSettings, SPECS

#: The node's configuration type: the validated, frozen planner settings.
Config = PlannerSettings

_TYPES = {
    'string': Parameter.Type.STRING,
    'bool': Parameter.Type.BOOL,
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


def _coerce(parameter):
    """Turn an integer (array) given for a double (array) parameter into the double one."""
    spec = SPECS.get(parameter.name)
    if spec is None:
        return parameter
    if spec.value_type == 'double' and parameter.type_ == Parameter.Type.INTEGER:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    if spec.value_type == 'double_array' and parameter.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(parameter.name, Parameter.Type.DOUBLE_ARRAY,
                         [float(v) for v in parameter.value])
    return parameter


def _value(parameter):
    """Plain Python value of a parameter (``None`` when not set, lists for arrays)."""
    if parameter.type_ == Parameter.Type.NOT_SET:
        return None
    value = parameter.value
    if parameter.type_ in (Parameter.Type.DOUBLE_ARRAY, Parameter.Type.STRING_ARRAY,
                           Parameter.Type.INTEGER_ARRAY):
        return list(value)
    return value


def declare_parameters(node):
    """Declare every trajectory server parameter on ``node`` and validate the values.

    Overrides (``-p``, ``--params-file``, ``parameter_overrides``) are taken into account.

    :param node: an ``rclpy.node.Node``.
    :returns: the validated :data:`Config`.
    :raises InvalidInputError: when a start value is invalid (names the parameter and what
        is allowed).
    """
    overrides = getattr(node, '_parameter_overrides', None)
    if isinstance(overrides, dict):
        for name, parameter in list(overrides.items()):
            overrides[name] = _coerce(parameter)
    values = {}
    for spec in PARAMETERS:
        default = spec.default
        if spec.value_type.endswith('_array') and not default:
            default = _TYPES[spec.value_type]
        parameter = node.declare_parameter(spec.name, default, descriptor_for(spec))
        values[spec.name] = _value(parameter)
    return PlannerSettings.from_flat(values)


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
    """

    def __init__(self, node, settings, validate=None, on_change=None):
        self._node = node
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
        return [_coerce(p) for p in parameters]

    def check(self, parameters):
        """Validate a list of changed parameters against the current settings.

        :param parameters: ``rclpy.parameter.Parameter`` list.
        :returns: ``(new_settings, None)`` or ``(None, reason)``.
        """
        changes = {}
        for parameter in parameters:
            spec = SPECS.get(parameter.name)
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
        names = [p.name for p in parameters if p.name in SPECS]
        self._node.get_logger().info(
            'parameters changed: ' + ', '.join(
                f'{p.name}={_value(p)!r}' for p in parameters if p.name in SPECS))
        if self._on_change is not None:
            self._on_change(new, names)
