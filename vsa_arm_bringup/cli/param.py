"""get, set or list node parameters like ros2 param"""

import sys
from types import SimpleNamespace

from rcl_interfaces.msg import ParameterType
from rclpy.parameter import get_parameter_value, parameter_value_to_python

from ..messages import flow_yaml
from .base import client, node_name

LABELS = {  # what ros2 param get prints, by ParameterType
    ParameterType.PARAMETER_BOOL: 'Boolean value is:',
    ParameterType.PARAMETER_INTEGER: 'Integer value is:',
    ParameterType.PARAMETER_DOUBLE: 'Double value is:',
    ParameterType.PARAMETER_STRING: 'String value is:',
    ParameterType.PARAMETER_BYTE_ARRAY: 'Byte values are:',
    ParameterType.PARAMETER_BOOL_ARRAY: 'Boolean values are:',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'Integer values are:',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'Double values are:',
    ParameterType.PARAMETER_STRING_ARRAY: 'String values are:',
}
NODE_HELP = "node name, relative (e.g. 'decoupler') or absolute"


def print_results(names, results):
    """One line per SetParametersResult like ros2 param set; True if all succeeded."""
    ok = True
    for name, result in zip(names, results):
        text = 'Set parameter successful' if result.successful else 'Set parameter failed'
        if result.reason:
            text += ': ' + result.reason
        if len(names) > 1:
            text = f'{name}: {text}'
        print(text, file=sys.stdout if result.successful else sys.stderr, flush=True)
        ok = ok and result.successful
    return ok


def add_get_arguments(p):
    p.add_argument('node', help=NODE_HELP)
    p.add_argument('name', help='parameter name')
    p.add_argument('--hide-type', action='store_true', help='print only the value')


def get(args):
    """Print one parameter of a node, like ``ros2 param get``."""
    node = node_name(args.node, args.namespace)
    with client(args) as arm:
        value = arm.get_parameter_values(node, [args.name])[0]
    if value.type not in LABELS:
        print(f'Parameter not set: {node} has no parameter {args.name!r}', file=sys.stderr)
        return 1
    python = parameter_value_to_python(value)
    print(flow_yaml(python) if args.hide_type else f'{LABELS[value.type]} {python}')
    return 0


def add_set_arguments(p):
    p.add_argument('node', help=NODE_HELP)
    p.add_argument('name', help='parameter name')
    p.add_argument('value', help='new value, parsed as YAML like ros2 param set')


def set_(args):
    """Set one parameter of a node, like ``ros2 param set`` (VALUE parsed as YAML)."""
    node = node_name(args.node, args.namespace)
    value = get_parameter_value(args.value)
    with client(args) as arm:
        ok = print_results([args.name], arm.set_parameters(node, {args.name: value}))
    if not ok and value.type == ParameterType.PARAMETER_INTEGER:
        print(f'(hint: {args.value!r} is an integer; write {args.value}.0 for a '
              'floating-point parameter)', file=sys.stderr)
    return 0 if ok else 1


def add_list_arguments(p):
    p.add_argument('node', help=NODE_HELP)
    p.add_argument('--values', action='store_true', help='also print the values')


def list_(args):
    """List the parameters of a node, like ``ros2 param list``."""
    node = node_name(args.node, args.namespace)
    with client(args) as arm:
        names = arm.list_parameters(node)
        values = arm.get_parameters(node, names) if args.values else {}
    for name in names:
        print(f'  {name}: {flow_yaml(values[name])}' if args.values else f'  {name}')
    return 0


ACTIONS = [
    SimpleNamespace(name='get', help='print a parameter', main=get,
                    add_arguments=add_get_arguments,
                    examples=['vsa_arm param get decoupler shoulder.stiffness',
                              'vsa_arm param get shoulder_m1_pid gains.p --hide-type']),
    SimpleNamespace(name='set', help='set a parameter (VALUE is YAML: 1.0, true, [1, 2])',
                    main=set_, add_arguments=add_set_arguments,
                    examples=['vsa_arm param set decoupler shoulder.stiffness 6.0',
                              'vsa_arm param set decoupler gravity_compensation false']),
    SimpleNamespace(name='list', help='list the parameters of a node', main=list_,
                    add_arguments=add_list_arguments,
                    examples=['vsa_arm param list decoupler',
                              'vsa_arm param list joint_sim --values']),
]
