"""Declare a node's parameters from its Schema and validate every set against it (rclpy glue).

    values = declare_schema(node, SCHEMA)              # raises ValueError on a bad file
    watch_parameters(node, SCHEMA, apply)              # apply(values, changed) after a good set

A set (``ros2 param set``, SetParameters, a params file at start) is judged as
a whole: the node's current values with the changes applied go through
``Schema.validate``; any reason refuses the set and nothing changes. Ranges
are also in the descriptors, so rclpy itself refuses an out-of-range value
first (with its own wording) and ``ros2 param describe`` shows them.
"""

from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, \
    ParameterType, SetParametersResult

ROS_TYPES = {
    'double': ParameterType.PARAMETER_DOUBLE,
    'integer': ParameterType.PARAMETER_INTEGER,
    'bool': ParameterType.PARAMETER_BOOL,
    'string': ParameterType.PARAMETER_STRING,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'string_array': ParameterType.PARAMETER_STRING_ARRAY,
}


def descriptor_of(param) -> ParameterDescriptor:
    """The ParameterDescriptor of a schema Param (type, range, read-only, unit in the text)."""
    text = param.description + (f' [{param.unit}]' if param.unit else '')
    d = ParameterDescriptor(description=text, read_only=param.read_only,
                            type=ROS_TYPES[param.type])
    constraints = []
    if param.choices:
        constraints.append('one of: ' + ', '.join(param.choices))
    if param.length is not None:
        constraints.append(f'{param.length} elements')
    bounded = param.low is not None and param.high is not None and not param.low_open
    if param.type == 'double' and bounded:
        d.floating_point_range = [FloatingPointRange(from_value=float(param.low),
                                                     to_value=float(param.high))]
    elif param.type == 'integer' and bounded:
        d.integer_range = [IntegerRange(from_value=int(param.low), to_value=int(param.high),
                                        step=1)]
    elif param.range_text() and not param.choices:
        constraints.append(param.range_text())
    d.additional_constraints = '; '.join(constraints)
    return d


def declare_schema(node, schema) -> dict:
    """Declare every parameter of ``schema`` on ``node``; return {name: value}.

    Values come from the params file / overrides where given. Raises
    ValueError naming every problem, so a node never starts misconfigured.
    """
    values = {}
    for p in schema:
        try:
            values[p.name] = node.declare_parameter(p.name, p.default, descriptor_of(p)).value
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise ValueError(f'{node.get_name()}: invalid parameter {p.name}: {exc}') from None
        if p.type == 'double_array' or p.type == 'string_array':
            values[p.name] = list(values[p.name])
    problems = schema.validate(values)
    if problems:
        raise ValueError(f'{node.get_name()}: invalid parameters: ' + '; '.join(problems))
    return values


def current_values(node, schema) -> dict:
    values = {}
    for p in schema:
        value = node.get_parameter(p.name).value
        values[p.name] = list(value) if isinstance(value, (list, tuple)) or \
            hasattr(value, 'tolist') else value
    return values


def watch_parameters(node, schema, apply):
    """Validate sets of this schema's parameters as a whole; call ``apply`` after a good one.

    ``apply(values, changed)`` gets the full new {name: value} and the set of
    names that changed. Parameters outside the schema (e.g. use_sim_time) are
    left to rclpy.
    """
    def changes_of(parameters):
        return {p.name: (list(p.value) if isinstance(p.value, (list, tuple)) or
                         hasattr(p.value, 'tolist') else p.value)
                for p in parameters if p.name in schema}

    def on_set(parameters):
        changes = changes_of(parameters)
        if not changes:
            return SetParametersResult(successful=True)
        candidate = {**current_values(node, schema), **changes}
        problems = schema.validate(candidate)
        if problems:
            return SetParametersResult(successful=False,
                                       reason='rejected, nothing changed: ' + '; '.join(problems))
        return SetParametersResult(successful=True)

    def post_set(parameters):
        changes = changes_of(parameters)
        if changes:
            apply({**current_values(node, schema), **changes}, set(changes))

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)


class PidParameters:
    """A Pid's gains as parameters ``prefix + field`` on a node (control_toolbox's PidROS).

    Declares GAINS_SCHEMA under the prefix, gives the Pid the declared gains,
    and swaps them bumplessly after every good set (a bad one is refused
    with its reasons, the gains stay).
    """

    def __init__(self, node, pid, prefix='gains.'):
        from .parameters import strip_prefix
        from .pid import GAINS_SCHEMA, Gains

        self.pid = pid
        self.prefix = prefix
        self.schema = GAINS_SCHEMA.prefixed(prefix)

        def gains_of(values):
            return Gains(**strip_prefix(values, prefix))
        pid.set_gains(gains_of(declare_schema(node, self.schema)))
        watch_parameters(node, self.schema, lambda values, _changed:
                         pid.set_gains(gains_of(values)))
