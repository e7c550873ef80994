"""Replay a scenario Run through the node suite, driven by an ArmClient.

Each run starts the whole suite (decoupler, four motor_pid, joint_sim, the
config file's parameters) in this process on one executor, fresh, so every
run starts from the hanging arm as the headless runner does. The suite runs
in lockstep as ``vsa_arm_launch --lockstep`` does (suite.lockstep): joint_sim
steps once per full set of motor commands and publishes /clock; the decoupler
and the PIDs take their time from the state stamps. The suite then runs as
fast as the machine lets it, deterministically, and its time does not
stretch under load.

The driver works in simulated time read from the joint_states stamps: it
sends the start setpoint (acknowledged), then each command once that time
has come: setpoints on joint_setpoint, stiffness on stiffness_setpoint,
payload and external_torque on their topics, the floor contact as joint_sim
parameters. A command lands a step or two after its time (it travels
through DDS while the plant goes on); that is the difference between the two
runners, see docs/experiments.md for the tolerance.

Domain: a fresh one reserved through ament's domain_coordinator when it is
installed, else ROS_DOMAIN_ID (``domain_id`` overrides both); the launcher's
claim on (domain, namespace) is taken so a running vsa_arm_launch is never
disturbed.
"""

import contextlib
from dataclasses import replace
import time

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from vsa_arm_control.config import NAMESPACE, find_params_file
from vsa_arm_control.decoupler import STATUS_FIELDS
from vsa_arm_control.model import JOINTS
from vsa_arm_control.ros_common import float_array, joint_state, make_executor, \
    read_joint_state

from ..client import ArmClient, ArmError
from ..environment import default_discovery_range, domain_id as environment_domain
from ..recording import BagRecorder
from ..suite import suite
from .definition import Trace

READY_TIMEOUT = 60.0     # s (wall) for the suite to come up, or of simulated time stalled
LOG_LEVEL = 'error'      # the nodes' log level: their warnings (a K_d raised) are expected
TRACE_TOPICS = ('joint_states', 'joint_stiffness', 'spring_tension', 'contact_force',
                'decoupler/status')
_Q, _K = STATUS_FIELDS.index('q_command'), STATUS_FIELDS.index('stiffness_effective')


@contextlib.contextmanager
def scenario_domain(domain_id=None):
    """A domain id for an in-process suite: given, reserved, or the environment's."""
    if domain_id is not None:
        yield int(domain_id)
        return
    try:
        from ..testing import reserved_domain
    except ImportError:            # domain_coordinator not installed
        yield int(environment_domain())
        return
    with reserved_domain() as reserved:
        yield reserved


def suite_overrides(run):
    """{node: {parameter: value}} for ``run``: lockstep (suite.lockstep's parameters: the
    plant steps once per full set of commands, the controllers take their time from the
    state stamps), simulated time, its settings."""
    out = {s.name: dict(s.lockstep) for s in suite()}
    out['decoupler'].update(run.decoupler)
    out['decoupler'].update({f'{j}.stiffness': float(k) for j, k in zip(JOINTS, run.stiffness)})
    out['joint_sim']['substeps'] = int(run.substeps)
    return out


class TraceCollector:
    """Rows of a Trace from the raw messages of TRACE_TOPICS, one per plant step.

    joint_sim publishes joint_states first, then its other outputs of the same
    step: those (and the newest decoupler/status) fill the row of the newest
    joint_states. A republished unchanged state (lockstep stall) is skipped.
    """

    def __init__(self, namespace):
        ns = namespace.rstrip('/')
        self.names = {f'{ns}/{t}': t for t in TRACE_TOPICS}
        self.rows = []
        self.now = None                       # s, simulated time of the newest state
        self.status = (0.0, 0.0, 0.0, 0.0)    # q_ref (2), stiffness_used (2)
        self.seen = set()
        self._last_stamp = None

    def on_message(self, topic, raw, _stamp):
        name = self.names.get(topic)
        if name is None:
            return
        self.seen.add(name)
        if name == 'joint_states':
            msg = read_joint_state(raw)
            if msg.stamp_ns == self._last_stamp:
                return
            self._last_stamp = msg.stamp_ns
            self.now = msg.stamp_ns * 1e-9
            self.rows.append([self.now, *msg.position, *msg.velocity, *self.status,
                              *(self.rows[-1][9:16] if self.rows else [0.0] * 7)])
            return
        data = list(deserialize_message(raw, Float64MultiArray).data)
        if name == 'decoupler/status':
            n = len(STATUS_FIELDS)
            self.status = (data[_Q], data[n + _Q], data[_K], data[n + _K])
            if self.rows:
                self.rows[-1][5:9] = self.status
        elif self.rows:
            row = self.rows[-1]
            if name == 'joint_stiffness':
                row[9:11] = data[:2]
            elif name == 'spring_tension':
                row[11:15] = data[:4]
            elif name == 'contact_force':
                row[15] = data[1]

    def trace(self, t_zero, duration):
        rows = [[r[0] - t_zero, *r[1:]] for r in self.rows
                if -1e-6 <= r[0] - t_zero <= duration + 1e-6]
        return Trace.from_rows(rows, 'ros')


class LocalSuite:
    """The suite's nodes, an ArmClient's node and a recorder on one executor here."""

    def __init__(self, run, domain_id, namespace=NAMESPACE, params_file=None, record=None,
                 log_level=LOG_LEVEL):
        default_discovery_range()
        self.namespace = namespace
        self.context = rclpy.context.Context()
        path = str(params_file or find_params_file())
        rclpy.init(args=['--ros-args', '--params-file', path, '--log-level', log_level],
                   context=self.context,
                   domain_id=domain_id)
        self.executor = make_executor(self.context)
        self.nodes = []
        try:
            overrides = suite_overrides(run)
            for spec in suite():
                spec = replace(spec, parameters={**spec.parameters, **overrides[spec.name]})
                self._add(spec.create(self.context, namespace))
            self.driver = self._add(Node('_vsa_arm_scenario', namespace=namespace,
                                         context=self.context,
                                         parameter_overrides=[Parameter('use_sim_time',
                                                                        value=True)]))
            self.client = ArmClient(self.driver, self.executor, namespace=namespace)
            self.collector = TraceCollector(namespace)
            topics = None if record else [self.client.resolve(t) for t in TRACE_TOPICS]
            self.recorder = BagRecorder(self.driver, record, topics=topics,
                                        on_message=self.collector.on_message)
        except BaseException:
            self.close()
            raise

    def _add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, predicate, timeout, what):
        """Spin until predicate(); ArmError naming ``what`` after ``timeout`` s (wall)
        without simulated time moving."""
        last, moved = self.collector.now, time.monotonic()
        while not predicate():
            self.executor.spin_once(timeout_sec=0.01)
            if self.collector.now != last:
                last, moved = self.collector.now, time.monotonic()
            elif time.monotonic() - moved > timeout:
                raise ArmError(f'{what}: no progress within {timeout} s (simulated time '
                               f'{last}); {self.client.hint()}')

    def close(self):
        recorder = getattr(self, 'recorder', None)
        try:
            if recorder is not None:
                recorder.close()
        finally:
            self.executor.shutdown()
            for node in self.nodes:
                node.destroy_node()
            rclpy.try_shutdown(context=self.context)


def _array(values):
    return float_array(values)


def run_ros(run, progress=None, record=None, domain_id=None, namespace=NAMESPACE,
            params_file=None, timeout=READY_TIMEOUT) -> Trace:
    """Replay ``run`` through a fresh in-process suite; ``progress(seconds)`` is called
    as simulated time goes by, ``record`` is a rosbag2 directory for every topic;
    ``timeout`` [s, wall] bounds the start-up and any stall of simulated time."""
    with scenario_domain(domain_id) as domain:
        suite_here = LocalSuite(run, domain, namespace, params_file, record)
        try:
            return _drive(suite_here, run, progress, timeout)
        finally:
            suite_here.close()


def _drive(s, run, progress, timeout):
    c, client = s.collector, s.client
    decoupler = client.resolve_node('decoupler')
    s.spin_until(lambda: c.now is not None and {'joint_states', 'decoupler/status'} <= c.seen
                 and decoupler in client.node_names(), timeout, 'suite start')
    publishers = {}

    def publish(topic, msg):
        if topic not in publishers:
            publishers[topic] = client.publisher(topic, type(msg))
        publishers[topic].publish(msg)

    t_zero = c.now + run.settle
    reported = [c.now]

    def at(t):
        def due():
            if progress is not None and c.now - reported[0] >= 0.05:
                progress(c.now - reported[0])
                reported[0] = c.now
            return c.now >= t - 0.5e-3
        return due
    client.send_setpoint(dict(zip(JOINTS, run.start)))
    for command in run.timeline():
        s.spin_until(at(t_zero + command.t), timeout, f'{run.label}: t = {command.t:g} s')
        if command.contact is not None:
            k = command.contact
            values = {'contact.enabled': bool(k.enabled), 'contact.height': float(k.height),
                      'contact.stiffness': float(k.stiffness),
                      'contact.damping': float(k.damping)}
            results = client.set_parameters('joint_sim', values)
            refused = [r.reason for r in results if not r.successful]
            if refused:
                raise ArmError(f'joint_sim refused the contact: {"; ".join(refused)}')
        if command.stiffness is not None:
            publish('stiffness_setpoint', _array(command.stiffness))
        if command.setpoint is not None:
            publish('joint_setpoint', joint_state(JOINTS, command.setpoint,
                                                  command.velocity or ()))
        if command.payload is not None:
            publish('payload', _array(command.payload))
        if command.external_torque is not None:
            publish('external_torque', _array(command.external_torque))
    end = t_zero + run.duration
    s.spin_until(at(end + 2e-3), timeout, f'{run.label}: end')
    if progress is not None:
        progress(max(c.now - reported[0], 0.0))
    return c.trace(t_zero, run.duration)
