"""Pins the parameter schema (vsa_arm_control.parameters) and its rclpy glue.

Pure: each Param refuses wrong types, non-finite numbers, out-of-range values
(open and closed bounds), unknown choices and wrong array lengths with a
reason naming the parameter; cross-field checks run on the whole set;
prefixing keeps the checks working. Over rclpy: declare_schema refuses a bad
start value, a bad set through the SetParameters service is refused with
every reason and changes nothing, a good one reaches ``apply``.
"""

import math

from rclpy.node import Node
from rclpy.parameter import Parameter
import pytest

from vsa_arm_control.parameters import Param, Schema
from vsa_arm_control.ros_parameters import declare_schema, watch_parameters

GAIN = Param('gain', 1.0, 'a gain', 'N m/rad', low=0.0, high=10.0)
RATE = Param('rate', 500.0, 'a rate', 'Hz', low=0.0, low_open=True, read_only=True)
MODE = Param('mode', 'a', 'a mode', choices=('a', 'b'))
COUNT = Param('count', 1, 'a count', low=1, high=5)
LIMITS = Param('limits', [-1.0, 1.0], 'two limits', 'rad', length=2)
ON = Param('on', True, 'a switch')


def ordered(values):
    return [] if values['limits'][0] < values['limits'][1] else \
        [f'limits: need min < max, got {values["limits"]}']


SCHEMA = Schema([GAIN, RATE, MODE, COUNT, LIMITS, ON], [ordered])


@pytest.mark.parametrize('param,value,needle', [
    (GAIN, 11.0, 'gain: 11 N m/rad outside [0, 10]'),
    (GAIN, -0.1, 'outside'),
    (GAIN, math.nan, 'gain: must be finite'),
    (GAIN, 1, 'must be a floating-point number'),
    (GAIN, True, 'must be a floating-point number'),
    (RATE, 0.0, 'rate: 0 Hz outside > 0'),
    (MODE, 'c', 'mode: must be one of a, b'),
    (COUNT, 6, 'count: 6 outside [1, 5]'),
    (COUNT, 2.0, 'must be an integer'),
    (LIMITS, [1.0], 'limits: must have 2 elements'),
    (LIMITS, [1.0, math.inf], 'limits[1]: must be finite'),
    (ON, 1, 'on: must be true or false'),
])
def test_a_bad_value_is_refused_naming_the_parameter(param, value, needle):
    assert needle in param.problem(value)


def test_good_values_pass_and_cross_checks_see_the_whole_set():
    assert SCHEMA.validate(SCHEMA.defaults()) == []
    assert GAIN.problem(10.0) is None and RATE.problem(1e-9) is None
    bad = {**SCHEMA.defaults(), 'limits': [1.0, -1.0]}
    assert SCHEMA.validate(bad) == ['limits: need min < max, got [1.0, -1.0]']


def test_prefixed_schema_renames_and_keeps_checks():
    pre = SCHEMA.prefixed('pid.')
    assert 'pid.gain' in pre and 'gain' not in pre
    values = {f'pid.{k}': v for k, v in SCHEMA.defaults().items()}
    assert pre.validate(values) == []
    values['pid.limits'] = [2.0, 0.0]
    assert pre.validate(values) == ['limits: need min < max, got [2.0, 0.0]']


def test_defaults_are_checked_and_names_unique():
    with pytest.raises(ValueError, match='schema default'):
        Param('x', 2.0, 'x', low=0.0, high=1.0)
    with pytest.raises(ValueError, match='declared twice'):
        Schema([GAIN, GAIN])


def test_table_lists_every_parameter_with_unit_and_range():
    table = SCHEMA.table()
    assert '| `gain` | double | `1` | [0, 10] | N m/rad | a gain |' in table
    assert '(read-only)' in table and '`[-1, 1]`' in table
    assert len(table.splitlines()) == 2 + len(list(SCHEMA))


class Configured(Node):
    def __init__(self, *, context, **kwargs):
        super().__init__('configured', context=context, **kwargs)
        self.values = declare_schema(self, SCHEMA)
        self.applied = []
        watch_parameters(self, SCHEMA, lambda v, changed: self.applied.append((v, changed)))


def test_declared_node_refuses_a_bad_set_as_a_whole(ros):
    node = ros.add(Configured)
    assert node.values == SCHEMA.defaults()
    results = ros.set_parameters(node.get_fully_qualified_name(), {'gain': 20.0})
    assert not results[0].successful and 'gain' in results[0].reason \
        and 'range' in results[0].reason          # rclpy's own range check, from the descriptor
    assert node.get_parameter('gain').value == 1.0
    results = ros.set_parameters(node.get_fully_qualified_name(), {'limits': [2.0, 1.0]})
    assert not results[0].successful and 'need min < max' in results[0].reason
    assert list(node.get_parameter('limits').value) == [-1.0, 1.0]
    assert node.applied == []
    results = ros.set_parameters(node.get_fully_qualified_name(), {'gain': 2.5})
    assert results[0].successful
    values, changed = node.applied[-1]
    assert values['gain'] == 2.5 and changed == {'gain'}


def test_read_only_parameter_cannot_be_set(ros):
    node = ros.add(Configured)
    results = ros.set_parameters(node.get_fully_qualified_name(), {'rate': 100.0})
    assert not results[0].successful
    assert node.get_parameter('rate').value == 500.0


def test_a_bad_start_value_stops_the_node(ros):
    with pytest.raises(ValueError, match='invalid parameter gain.*range'):
        ros.add(Configured, parameter_overrides=[Parameter('gain', value=50.0)])


def test_the_parameter_docs_are_generated_from_the_schemas():
    """docs/parameters.md is what tools/param_docs.py writes from the node schemas."""
    import subprocess
    import sys
    from pathlib import Path
    tool = Path(__file__).resolve().parents[1] / 'tools' / 'param_docs.py'
    result = subprocess.run([sys.executable, str(tool), '--check'], capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stderr
