"""The bad-input matrix (docs/faults.md): every input topic and parameter of every node.

Input matrix, in-process: one SuiteHarness (decoupler, four motor_pid,
estimator, joint_sim) holding the arm at a pose; the cases are generated
from INPUTS (topic, names, fields, which node reads which field) x KINDS
(NaN, +inf, -inf, above and below the range per field; wrong length, empty,
unknown names, duplicate names, malformed bytes, another message type's
bytes per topic). Each bad message is published again and again until every
node that reads it has refused it (latest-value readers may take a newer good
message first); each case asserts that every reader refused it with a reason
naming the topic's field (the throttled warning logs that reason), that no
node raised (an exception in a callback ends the spin and fails the test),
and that the arm stayed within 0.01 rad of its pose. Plus: motor_command
unstamped or with an invented stamp (command authority), joint_states whose
stamp goes back (the decoupler), a writer of another type and a second writer
on each loop topic (the graph checks name them; one node name seen twice, as
after a process restart, is explained), motor_states before the
decoupler starts. At the end: no collision was detected, and /rosout carries a
warning naming each refused topic.

Parameter matrix: every parameter of every node (the schemas: decoupler,
motor_pid, estimator, joint_sim, with the read-only model) x {NaN, +inf,
-inf, out of range, wrong type, wrong length, not a choice, read-only}
through the standard SetParameters service: each refused with a reason that
names it; every value unchanged afterwards.

The bridge's inputs: test_faults_bridge.py; signals: test_faults_processes.py;
a second suite: test_launch.py. docs/faults.md states the case counts (checked
here) and the input-range table (tools/range_docs.py --check).
"""

from dataclasses import dataclass
import math
from pathlib import Path
import subprocess
import sys

import pytest
from rcl_interfaces.msg import Log
from rclpy.qos import QoSDurabilityPolicy, QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from vsa_arm_control.decoupler_node import DecouplerNode, node_schema
from vsa_arm_control.estimator import ESTIMATOR_SCHEMA
from vsa_arm_control.model import JOINTS, MODEL_SCHEMA, MOTORS, ArmParams
from vsa_arm_control.motor_pid_node import SCHEMA as PID_SCHEMA
from vsa_arm_control.pid import GAINS_SCHEMA
from vsa_arm_control.ros_common import float_array, joint_state
from vsa_arm_bringup.testing import RosHarness, SuiteHarness
from vsa_arm_sim.sim_core import sim_schema

POSE = {'shoulder': 0.5, 'elbow': 0.2}
STIFFNESS = (6.0, 4.0)
POSE_TOL = 0.01                                  # rad, the target: held across every case
MALFORMED = b'\x00\x03\x00\x00' + b'\xff' * 40   # an encapsulation no one knows
CASE_TIMEOUT = 10.0
PIDS = tuple(f'{m}_pid' for m in MOTORS)
ALL_FIELDS = ('position', 'velocity', 'effort')


@dataclass(frozen=True)
class Input:
    """An input topic, its entries, and what each reader judges."""

    topic: str
    names: tuple = ()              # JointState entry names; () for a Float64MultiArray
    length: int = 0                # Float64MultiArray: the number of values
    fields: tuple = ('data',)      # the numeric fields
    readers: tuple = ()            # ((node name, fields it judges), ...)

    @property
    def is_array(self):
        return not self.names


INPUTS = (
    Input('joint_setpoint', JOINTS, fields=('position', 'velocity'),
          readers=(('decoupler', ('position', 'velocity')),)),
    Input('joint_states', JOINTS, fields=ALL_FIELDS,
          readers=(('decoupler', ALL_FIELDS), ('estimator', ALL_FIELDS))),
    Input('motor_setpoint', MOTORS, fields=ALL_FIELDS,
          readers=tuple((p, ALL_FIELDS) for p in PIDS)),
    Input('motor_states', MOTORS, fields=ALL_FIELDS,
          readers=tuple((p, ALL_FIELDS) for p in PIDS) + (('estimator', ('position',)),)),
    Input('motor_command', MOTORS, fields=('effort',), readers=(('joint_sim', ('effort',)),)),
    Input('stiffness_setpoint', length=2, readers=(('decoupler', ('data',)),)),
    Input('external_torque', length=2, readers=(('joint_sim', ('data',)),)),
    Input('payload', length=2, readers=(('joint_sim', ('data',)),)),
    Input('spring_tension', length=4, readers=(('estimator', ('data',)),)),
)

# kind -> the value every entry of the field gets
NUMERIC_KINDS = {'nan': math.nan, '+inf': math.inf, '-inf': -math.inf, 'above range': 1e9,
                 'below range': -1e9}
STRUCTURAL_KINDS = ('wrong length', 'empty', 'unknown names', 'duplicate names',
                    'malformed bytes', 'wrong type')
NOT_REFUSED = {('stiffness_setpoint', 'data', 'nan')}     # NaN = keep that joint's K


@dataclass(frozen=True)
class Case:
    topic: str
    kind: str
    field: str = None              # the field made bad (numeric kinds)
    value: float = None

    @property
    def id(self):
        return f'{self.topic}-{self.field}-{self.kind}' if self.field else \
            f'{self.topic}-{self.kind}'


def input_cases():
    for spec in INPUTS:
        for field in spec.fields:
            for kind, value in NUMERIC_KINDS.items():
                yield Case(spec.topic, kind, field, value)
        if spec.topic == 'joint_setpoint':
            yield Case(spec.topic, 'beyond the joint limit', 'position', 2.5)
        for kind in STRUCTURAL_KINDS:
            if spec.is_array and kind in ('unknown names', 'duplicate names'):
                continue                      # a Float64MultiArray has no names
            yield Case(spec.topic, kind)


CASES = list(input_cases())
SPECS = {s.topic: s for s in INPUTS}


def good_values(spec):
    """Plausible values of each field (a bad message differs from this in its defect)."""
    if spec.topic == 'joint_setpoint':
        return {'position': [POSE[j] for j in JOINTS], 'velocity': [0.0, 0.0]}
    if spec.topic == 'joint_states':
        return {'position': [POSE[j] for j in JOINTS], 'velocity': [0.0, 0.0],
                'effort': [0.5, 0.1]}
    if spec.topic == 'motor_command':
        return {'effort': [0.0] * 4}
    return {'position': [0.8] * 4, 'velocity': [0.0] * 4, 'effort': [0.5] * 4}


def bad_message(case):
    """The message (or bytes) of a case."""
    spec = SPECS[case.topic]
    if case.kind == 'malformed bytes':
        return MALFORMED
    if case.kind == 'wrong type':            # another type's serialization on this topic
        other = joint_state(['shoulder'], [0.1]) if spec.is_array else float_array([1.0, 2.0])
        return serialize_message(other)
    if spec.is_array:
        data = {'wrong length': [1.0] * (spec.length - 1), 'empty': []}.get(
            case.kind, [case.value] * spec.length)
        return float_array(data)
    values = good_values(spec)
    names = list(spec.names)
    if case.field is not None:
        values[case.field] = [case.value] * len(names)
    elif case.kind == 'wrong length':
        first = spec.fields[0]
        values[first] = values[first][:-1]
    elif case.kind == 'empty':
        return JointState()
    elif case.kind == 'unknown names':
        names = [f'wrist_{i}' for i in range(len(names))]
    elif case.kind == 'duplicate names':
        names = [names[0]] * len(names)
    fields = [f for f in ALL_FIELDS if f in values]
    return joint_state(names, *(values.get(f, ()) for f in ALL_FIELDS[:3])) if fields else \
        joint_state(names)


def expected(case):
    """{node: token its refusal reason must contain} for a case ({} if none refuses)."""
    spec = SPECS[case.topic]
    if (case.topic, case.field, case.kind) in NOT_REFUSED:
        return {}
    out = {}
    for node, fields in spec.readers:
        if case.field is not None:
            if case.field in fields:
                out[node] = f'{case.topic}.{case.field}'
        elif case.kind in ('malformed bytes', 'wrong type'):
            out[node] = f'{case.topic}.data' if spec.is_array and case.kind == 'wrong type' \
                else ('malformed' if case.kind == 'malformed bytes' else 'JointState:')
        elif case.kind == 'wrong length':
            out[node] = f'{case.topic}.{spec.fields[0]}'
        else:
            out[node] = f'{case.topic}.data' if spec.is_array else f'{case.topic}.name'
    return out


# --- the running suite ---------------------------------------------------------------

class Bench:
    """The suite at POSE, a probe with a publisher per input topic, and the bookkeeping."""

    def __init__(self, arm):
        self.arm = arm
        self.probe = arm.probe(name='fault_probe')
        self.nodes = arm.suite_nodes
        # the estimator works only while its outputs are listened to
        self.probe.listen('estimated/external_torque', Float64MultiArray, keep=1)
        qos = QoSProfile(depth=1000, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        self.logs = []
        self.probe.create_subscription(Log, '/rosout', self.logs.append, qos)
        self.pubs = {}
        for spec in INPUTS:
            kind = Float64MultiArray if spec.is_array else JointState
            self.pubs[spec.topic] = self.probe.publisher(spec.topic, kind)
        for pub in self.pubs.values():
            arm.wait_for_subscribers(pub)
        assert all(r.successful for r in arm.set_stiffness(shoulder=STIFFNESS[0],
                                                           elbow=STIFFNESS[1]))
        arm.send_setpoint(**POSE)
        assert arm.wait_until_at(POSE, tol=0.005, stiffness=STIFFNESS, timeout=40.0), \
            arm.positions()
        assert arm.spin_until(lambda: self.nodes['estimator'].active, 10.0)
        self.worst = 0.0                      # largest |q - POSE| seen during the cases

    def deviation(self):
        """|q - POSE| [rad] of the simulated arm itself (joint_states carry our fakes too)."""
        q = dict(zip(JOINTS, self.nodes['joint_sim'].core.state[0:2]))
        d = max(abs(q[j] - POSE[j]) for j in JOINTS)
        self.worst = max(self.worst, d)
        return d

    def counts(self, nodes):
        return {n: self.nodes[n].rejections.counts.get(self._topic, 0) for n in nodes}

    def inject(self, topic, message, wanted, timeout=CASE_TIMEOUT):
        """Publish ``message`` on ``topic`` until every node in ``wanted`` ({node: token})
        refused it with the token in its reason; returns {node: reason}."""
        self._topic = topic
        before = self.counts(wanted)
        pub = self.pubs[topic]
        reasons = {}

        def done():
            self.deviation()
            pub.publish(message)
            for node, token in wanted.items():
                r = self.nodes[node].rejections
                if r.counts.get(topic, 0) > before[node] and token in r.last.get(topic, ''):
                    reasons[node] = r.last[topic]
            return len(reasons) == len(wanted)
        ok = self.arm.spin_until(done, timeout)
        assert ok, {n: self.nodes[n].rejections.last.get(topic) for n in wanted}
        self.arm.spin_for(0.03)               # let the leftovers of this case arrive
        return reasons


@pytest.fixture(scope='module')
def bench():
    with SuiteHarness() as arm:
        yield Bench(arm)


@pytest.mark.parametrize('case', CASES, ids=[c.id for c in CASES])
def test_bad_input_is_refused_naming_the_field_and_the_pose_holds(bench, case):
    wanted = expected(case)
    message = bad_message(case)
    if not wanted:                      # accepted without effect (NaN = keep)
        bench.pubs[case.topic].publish(message)
        bench.arm.spin_for(0.2)
    else:
        reasons = bench.inject(case.topic, message, wanted)
        assert set(reasons) == set(wanted)
    assert bench.deviation() <= POSE_TOL
    assert bench.arm.get_parameters('/vsa_arm/decoupler',
                                    ['shoulder.stiffness', 'elbow.stiffness']) \
        == {'shoulder.stiffness': STIFFNESS[0], 'elbow.stiffness': STIFFNESS[1]}


@pytest.mark.parametrize('stamp', ['unstamped', 'invented'])
def test_a_motor_command_not_answering_the_plant_is_refused_per_motor(bench, stamp):
    sim = bench.nodes['joint_sim']
    before = dict(sim.core.authority.refused)
    latest = bench.arm.joint_states[-1].header.stamp     # (ours, if stamped, are 0)
    stamped = None if stamp == 'unstamped' else latest.__class__(sec=latest.sec + 3600)
    message = joint_state(['elbow_m1'], effort=[3.0], stamp=stamped)
    bench.inject('motor_command', message, {'joint_sim': 'answers none'})
    assert sim.core.authority.refused['elbow_m1'] > before['elbow_m1']
    assert 'elbow_m1' in sim.rejections.last['motor_command']
    assert bench.deviation() <= POSE_TOL


def test_joint_states_going_back_are_refused_by_the_decoupler(bench):
    old = joint_state(JOINTS, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    old.header.stamp.sec = 1                   # long before the plant's stamps
    bench.inject('joint_states', old, {'decoupler': 'stamp goes back'})
    assert bench.deviation() <= POSE_TOL


@pytest.mark.parametrize('topic, reader', [('joint_states', 'decoupler'),
                                           ('motor_states', 'shoulder_m1_pid'),
                                           ('motor_setpoint', 'elbow_m2_pid'),
                                           ('motor_command', 'joint_sim')])
def test_writers_of_another_type_are_named_by_the_graph_check(bench, topic, reader):
    # another participant: DDS refuses a second type for a topic within one
    with RosHarness(domain_id=bench.arm.domain_id) as other:
        other.probe(name='type_probe').create_publisher(String, topic, 10)
        watch = bench.nodes[reader].writers

        def named():      # while discovery is under way the graph may say _NODE_NAME_UNKNOWN_
            problem = watch.check().get(topic) or ''
            return 'another type' in problem and '/vsa_arm/type_probe' in problem
        assert bench.arm.spin_until(named, 10.0), watch.problems
        assert bench.deviation() <= POSE_TOL


def test_second_writers_of_the_loop_topics_are_named(bench):
    """The probe writes every loop topic: the plant names the other writer of its own
    states, the readers count the writers."""
    problems = {}
    for reader, topic in (('joint_sim', 'joint_states'), ('joint_sim', 'motor_states'),
                          ('decoupler', 'joint_states'), ('decoupler', 'motor_setpoint'),
                          ('shoulder_m2_pid', 'motor_setpoint'), ('estimator', 'motor_states')):
        problem = bench.nodes[reader].writers.check().get(topic) or ''
        problems[reader, topic] = problem
        assert '/vsa_arm/fault_probe' in problem, (reader, topic, problem)
    assert 'besides this node' in problems['joint_sim', 'joint_states']
    assert '2 writers, expected at most 1' in problems['decoupler', 'joint_states']


def test_after_the_matrix_no_collision_and_every_topic_was_warned_about(bench):
    assert not bench.nodes['decoupler'].core.collision.collided
    assert bench.worst <= POSE_TOL
    print(f'\nlargest pose deviation over the input cases: {bench.worst:.2e} rad')
    for spec in INPUTS:
        for node, _ in spec.readers:
            name = f'vsa_arm.{node}'
            assert bench.arm.spin_until(lambda: any(
                m.name == name and spec.topic in m.msg and 'rejected' in m.msg
                for m in bench.logs), 5.0), (node, spec.topic)


@pytest.mark.parametrize('kind', ['nan', 'above range', 'wrong length', 'unknown names',
                                  'malformed bytes'])
def test_motor_states_before_the_decoupler_starts_are_refused(kind):
    case = Case('motor_states', kind, 'position' if kind in NUMERIC_KINDS else None,
                NUMERIC_KINDS.get(kind))
    with RosHarness() as ros:
        node = ros.add(DecouplerNode, namespace='/vsa_arm')
        probe = ros.probe()
        pub = probe.publisher('motor_states', JointState)
        ros.wait_for_subscribers(pub)
        message = bad_message(case)
        token = {'nan': 'motor_states.position', 'above range': 'motor_states.position',
                 'wrong length': 'motor_states.position', 'unknown names': 'motor_states.name',
                 'malformed bytes': 'malformed'}[kind]

        def refused():
            pub.publish(message)
            return token in node.rejections.last.get('motor_states', '')
        assert ros.spin_until(refused, CASE_TIMEOUT)
        assert not node.core.started


# --- parameters ---------------------------------------------------------------------

def _schemas():
    model = MODEL_SCHEMA.prefixed('model.')
    pid = PID_SCHEMA + GAINS_SCHEMA.prefixed('gains.')
    yield 'decoupler', node_schema(JOINTS)
    for name in PIDS:
        yield name, pid
    yield 'estimator', ESTIMATOR_SCHEMA
    yield 'joint_sim', sim_schema(ArmParams()) + model


def bad_values(param):
    """[(kind, value)] a set of ``param`` must refuse."""
    if param.read_only:
        return [('read-only', param.default)]
    kind = param.type
    if kind == 'double':
        out = [('nan', math.nan), ('+inf', math.inf), ('-inf', -math.inf),
               ('wrong type', 'text')]
        if param.high is not None:
            out.append(('above range', param.high * 2.0 + 1.0))
        if param.low is not None:
            out.append(('below range', param.low - abs(param.low) - 1.0))
        return out
    if kind == 'integer':
        out = [('wrong type', 1.5)]
        if param.high is not None:
            out.append(('above range', int(param.high) + 1))
        if param.low is not None:
            out.append(('below range', int(param.low) - 1))
        return out
    if kind == 'bool':
        return [('wrong type', 'yes')]
    if kind == 'string':
        return [('wrong type', 1.0)] + ([('not a choice', 'no_such_choice')]
                                        if param.choices else [])
    if kind == 'string_array':
        return [('wrong type', [1.0, 2.0])]
    n = param.length or max(len(param.default), 1)
    out = [('nan', [math.nan] * n), ('+inf', [math.inf] * n), ('wrong type', ['a'] * n)]
    if param.length is not None:
        out.append(('wrong length', [float(param.default[0])] * (param.length + 1)))
    if param.high is not None:
        out.append(('above range', [param.high * 2.0 + 1.0] * n))
    return out


PARAMETER_CASES = [(node, p.name, kind, value) for node, schema in _schemas()
                   for p in schema for kind, value in bad_values(p)]


def test_every_bad_parameter_is_refused_naming_it_and_nothing_changes(bench):
    by_node = {}
    for node, name, kind, value in PARAMETER_CASES:
        by_node.setdefault(node, []).append((name, kind, value))
    client = bench.arm.client
    for node, cases in by_node.items():
        names = sorted({name for name, _, _ in cases})
        before = client.get_parameters(node, names)
        for name, kind, value in cases:        # one SetParameters call per value
            result = client.set_parameters(node, {name: value})[0]
            assert not result.successful, (node, name, kind, value)
            if kind == 'wrong type':     # rclpy's own check, before the node's: names the type
                assert result.reason.startswith('Wrong parameter type, expected'), \
                    (node, name, result.reason)
                continue
            assert name in result.reason or name.split('.')[-1] in result.reason, \
                (node, name, kind, result.reason)
        after = client.get_parameters(node, names)
        assert _same(after, before), node
    assert bench.deviation() <= POSE_TOL
    print(f'\n{len(PARAMETER_CASES)} parameter cases on {len(by_node)} nodes')


def _same(a, b):
    def norm(v):
        return [norm(x) for x in v] if isinstance(v, (list, tuple)) else (
            'nan' if isinstance(v, float) and math.isnan(v) else v)
    return {k: norm(v) for k, v in a.items()} == {k: norm(v) for k, v in b.items()}


# --- the docs -------------------------------------------------------------------------

DOC = Path(__file__).resolve().parents[1] / 'docs' / 'faults.md'


def test_the_docs_state_this_matrix_and_the_current_ranges():
    """docs/faults.md gives this module's case counts; its range table is what
    tools/range_docs.py writes from the nodes' INPUT_RANGES."""
    text = DOC.read_text(encoding='utf-8')
    assert f'{len(CASES)} bad-input cases' in text
    assert f'{len(PARAMETER_CASES)} bad-parameter cases' in text
    tool = DOC.parents[1] / 'tools' / 'range_docs.py'
    result = subprocess.run([sys.executable, str(tool), '--check'], capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stderr


def test_a_node_name_seen_twice_among_the_writers_is_explained():
    from vsa_arm_control.authority import writer_problem
    kind = 'sensor_msgs/msg/JointState'
    twice = writer_problem('joint_states', [('/vsa_arm/joint_sim', kind)] * 2)
    assert '2 writers, expected at most 1' in twice
    assert "a restarted process's old endpoints" in twice
    two = writer_problem('joint_states', [('/vsa_arm/joint_sim', kind), ('/x/sim', kind)])
    assert '2 writers' in two and 'restarted' not in two
    assert writer_problem('joint_states', [('/vsa_arm/joint_sim', kind)]) is None
