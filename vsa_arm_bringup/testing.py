"""Helpers for tests that spin vsa_arm nodes in-process (reusable by users).

    from vsa_arm_bringup.testing import RosHarness, SuiteHarness

    with RosHarness() as ros:                   # single nodes
        node = ros.add(DecouplerNode, namespace='/vsa_arm')
        probe = ros.probe()
        ...
        assert ros.spin_until(lambda: probe.latest('motor_setpoint'), timeout=5.0)

    with SuiteHarness() as arm:                 # the whole simulated arm
        arm.send_setpoint(shoulder=0.5)
        assert arm.wait_until_at({'shoulder': 0.5}, tol=0.01)

Each harness owns a private rclpy Context on a ROS domain it reserves for its
lifetime (``reserved_domain``: no other test run on this machine gets it) with
localhost discovery, spins with bounded ``spin_once`` calls and tears down in
the order executor.shutdown(), destroy nodes, try_shutdown. Importing this
module changes nothing (no environment variable, no socket).
"""

from collections import deque
import contextlib
from dataclasses import replace
import itertools
import os

from domain_coordinator import domain_id as coordinated_domain_id
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from vsa_arm_control.config import NAMESPACE, find_params_file
from vsa_arm_control.ros_common import make_executor

from .client import ArmClient
from .environment import DISCOVERY_RANGE, DOMAIN_ID, default_discovery_range
from .ros_client import spin_until
from .suite import lockstep as lockstep_specs, suite

DOMAIN_IDS = 100          # domain_coordinator hands out 1..100
WAIT = 10.0               # s, default bound of a harness wait
_next_domain = itertools.count(os.getpid())   # where this process starts to look
_process_domains = contextlib.ExitStack()     # isolate_environment()'s, held until exit


def _round_robin():
    """Domain ids 1..DOMAIN_IDS in turn: successive harnesses of one run get fresh ids."""
    return 1 + next(_next_domain) % DOMAIN_IDS


@contextlib.contextmanager
def reserved_domain():
    """Context manager: a ROS_DOMAIN_ID no other process on this machine holds.

    ament's domain_coordinator: holding the id is holding a bound local TCP
    port derived from it; the next free id is taken. Released on exit. (An
    exception of the body is not passed into domain_coordinator's generator,
    which would take an OSError for a busy port and try the next id.)
    """
    reservation = coordinated_domain_id(_round_robin)
    domain_id = reservation.__enter__()
    try:
        yield domain_id
    finally:
        reservation.__exit__(None, None, None)


def isolate_environment(domain_id=None) -> int:
    """For scripts: reserve a domain until the process exits, export it as
    ROS_DOMAIN_ID with localhost-only discovery (the suite's: environment.
    default_discovery_range); returns the id."""
    if domain_id is None:
        domain_id = _process_domains.enter_context(reserved_domain())
    os.environ[DOMAIN_ID] = str(domain_id)
    os.environ[DISCOVERY_RANGE] = 'LOCALHOST'
    default_discovery_range()
    return domain_id


class Probe(Node):
    """A test node that subscribes to topics, keeps messages, publishes."""

    def __init__(self, namespace=NAMESPACE, context=None, name='probe'):
        super().__init__(name, namespace=namespace, context=context)
        self.messages = {}
        self._pubs = {}

    def listen(self, topic, msg_type, depth=100, keep=None):
        """Record messages on ``topic`` (relative to the namespace), reliable.

        keep=None keeps all; keep=N only the newest N (for 1 kHz topics).
        """
        self.messages.setdefault(topic, [] if keep is None else deque(maxlen=keep))
        self.create_subscription(msg_type, topic,
                                 lambda m, t=topic: self.messages[t].append(m),
                                 QoSProfile(depth=depth))
        return self.messages[topic]

    def latest(self, topic):
        msgs = self.messages.get(topic) or []
        return msgs[-1] if msgs else None

    def statuses(self, name):
        """The DiagnosticStatus entries named ``name`` (a node's fully qualified name)
        received so far on /diagnostics (``listen('/diagnostics', DiagnosticArray)``)."""
        return [s for a in self.messages.get('/diagnostics', []) for s in a.status
                if s.name == name]

    def publisher(self, topic, msg_type):
        if topic not in self._pubs:
            self._pubs[topic] = self.create_publisher(msg_type, topic, 10)
        return self._pubs[topic]


class RosHarness:
    """Private context + executor + cleanup for in-process node tests.

    domain_id: None reserves a fresh one for the harness' lifetime.
    args: e.g. ['--ros-args', '--params-file', path] applies to every node here.
    """

    def __init__(self, domain_id=None, executor_kind=None, args=None):
        self._domain = contextlib.ExitStack()
        self.domain_id = domain_id
        if domain_id is None:
            self.domain_id = self._domain.enter_context(reserved_domain())
        default_discovery_range()
        self.context = rclpy.context.Context()
        try:
            rclpy.init(args=args, context=self.context, domain_id=self.domain_id)
        except BaseException:
            self._domain.close()
            raise
        self.executor = make_executor(self.context, executor_kind)
        self.nodes = []
        self._client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def add(self, factory, **kwargs):
        """Create a node with this harness' context and spin it."""
        node = factory(context=self.context, **kwargs)
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def probe(self, namespace=NAMESPACE, name='probe'):
        return self.add(Probe, namespace=namespace, name=name)

    @property
    def client(self):
        """An ArmClient on this harness' executor (a node 'param_client', made on first use)."""
        if self._client is None:
            self._client = ArmClient(self.add(Node, node_name='param_client'), self.executor,
                                     timeout=WAIT)
        return self._client

    def spin_for(self, seconds):
        self.spin_until(lambda: False, seconds)

    def spin_until(self, predicate, timeout=WAIT):
        """Spin until ``predicate()`` is truthy; returns its value or None on timeout."""
        return spin_until(self.executor, predicate, timeout, step=0.01)

    def wait_for_subscribers(self, publisher, count=1, timeout=WAIT):
        """Discovery takes 35 ms to 3 s here: wait for matching, never sleep.

        Matching has two sides: the writer's (``count`` subscriptions) and each
        reader's. A best-effort reader drops samples from a writer it has not
        matched yet, and nothing resends them, so the in-process readers on the
        topic (polled ones included) must report a publisher too.
        """
        topic = publisher.topic_name

        def matched():
            return publisher.get_subscription_count() >= count and \
                all(r.get_publisher_count() >= 1 for r in self._readers(topic))
        if not self.spin_until(matched, timeout):
            raise TimeoutError(f'{topic}: not matched with {count} subscriber(s) '
                               f'after {timeout} s')

    def _readers(self, topic):
        for node in self.nodes:
            subscriptions = [*node.subscriptions, *getattr(node, 'polled_subscriptions', ())]
            yield from (s for s in subscriptions if s.topic_name == topic)

    def wait_for_publishers(self, node, topic, count=1, timeout=WAIT):
        ok = self.spin_until(lambda: node.count_publishers(topic) >= count, timeout)
        if not ok:
            raise TimeoutError(f'{topic}: no publisher after {timeout} s')

    def set_parameters(self, node_fqn, values: dict, timeout=WAIT):
        """Set parameters through the SetParameters service, like ``ros2 param set``.

        Returns the list of rcl_interfaces/SetParametersResult, one per value.
        """
        return self.client.set_parameters(node_fqn, values, timeout)

    def get_parameters(self, node_fqn, names, timeout=WAIT):
        """{name: value} through the GetParameters service (None if undeclared)."""
        return self.client.get_parameters(node_fqn, names, timeout)

    def close(self):
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        self.nodes = []
        rclpy.try_shutdown(context=self.context)
        self._domain.close()


class SuiteHarness(RosHarness):
    """The whole simulated suite in this process, driven and watched by an ArmClient.

        with SuiteHarness() as arm:
            arm.set_stiffness(shoulder=6.0)
            arm.send_setpoint(shoulder=0.5, elbow=0.2)
            assert arm.wait_until_at({'shoulder': 0.5, 'elbow': 0.2}, tol=0.01)

    overrides: {node name: {parameter: value}}, e.g. {'joint_sim': {'substeps': 4}}.
    lockstep: the suite on the simulator's clock (vsa_arm_bringup.suite.lockstep):
    deterministic and as fast as the machine allows, for tests where real
    time is not the point. Its waits stay in wall time; judge durations by
    the joint_states stamps (simulated time), e.g. ``sim_time()``.
    ``joint_states``, ``joint_stiffness`` and ``status`` (decoupler/status)
    record the newest 2000 / 2000 / 100 messages.
    """

    def __init__(self, params_file=None, overrides=None, namespace=NAMESPACE, lockstep=False,
                 **kwargs):
        path = params_file or find_params_file()
        super().__init__(args=['--ros-args', '--params-file', str(path)], **kwargs)
        self.namespace = namespace
        self.lockstep = lockstep
        overrides = overrides or {}
        self.suite_nodes = {}
        for spec in (lockstep_specs(suite()) if lockstep else suite()):
            spec = replace(spec, parameters={**spec.parameters, **overrides.get(spec.name, {})})
            self.suite_nodes[spec.name] = self.add(
                lambda context, s=spec: s.create(context, namespace))
        self.watch = self.probe(namespace, name='suite_probe')
        self._client = ArmClient(self.watch, self.executor, namespace=namespace, timeout=WAIT)
        self.joint_states = self.client.stream('joint_states', JointState, keep=2000)
        self.joint_stiffness = self.client.stream('joint_stiffness', Float64MultiArray, keep=2000)
        self.status = self.client.stream('decoupler/status', Float64MultiArray, keep=100)
        self.decoupler = self.client.resolve_node('decoupler')

    def send_setpoint(self, **positions):
        """Publish q_d [rad] by joint name on joint_setpoint, acknowledged by the decoupler."""
        self.client.send_setpoint(positions)

    def set_stiffness(self, **stiffness):
        """Set <joint>.stiffness [N m/rad] on the decoupler; returns SetParametersResults."""
        return self.client.set_stiffness(stiffness)

    def positions(self):
        """Latest measured q by joint name, or None."""
        return self.client.positions()

    def sim_time(self):
        """Stamp [s] of the newest joint_states (simulated time in lockstep), or None."""
        msg = self.client.joint_state()
        return None if msg is None else msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    def stiffness(self):
        """Latest actual K per joint, joints order, or None."""
        k = self.client.stiffness()
        return list(k.values()) if k else None

    def wait_until_at(self, positions, tol=0.01, stiffness=None, k_rtol=0.02,
                      hold=0.5, timeout=20.0):
        """Spin until q is within tol of positions (and K within k_rtol) for hold s."""
        return self.client.wait_until_at(positions, tol, stiffness, k_rtol, hold, timeout)
