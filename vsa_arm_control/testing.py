"""Helpers for tests that spin vsa_arm nodes in-process (reusable by users).

    from vsa_arm_control.testing import RosHarness, SuiteHarness

    with RosHarness() as ros:                   # single nodes
        node = ros.add(DecouplerNode, namespace='/vsa_arm')
        probe = ros.probe()
        ...
        assert ros.spin_until(lambda: probe.latest('motor_setpoint'), timeout=5.0)

    with SuiteHarness() as arm:                 # the whole simulated arm
        arm.send_setpoint(shoulder=0.5)
        assert arm.wait_until_at({'shoulder': 0.5}, tol=0.01)

Each harness owns a private rclpy Context on its own ROS domain (localhost
discovery), spins with bounded ``spin_once`` calls and tears down in the order
executor.shutdown(), destroy nodes, try_shutdown.
"""

from collections import deque
from dataclasses import replace
import itertools
import os
import time

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .config import NAMESPACE, find_params_file
from .launch import suite
from .ros_common import make_executor

# Domains 1..200 on Linux (FastDDS ports stay below 65535 up to ~232).
_DOMAIN_SPAN = 200
_domains = itertools.count()


def unique_domain_id() -> int:
    """A domain id unlikely to be shared with another test or test run."""
    base = int(os.environ.get('VSA_ARM_TEST_DOMAIN_BASE', os.getpid()))
    return 1 + (base + next(_domains)) % _DOMAIN_SPAN


def isolate_environment(domain_id=None) -> int:
    """Localhost-only discovery and a unique ROS_DOMAIN_ID in os.environ."""
    domain_id = unique_domain_id() if domain_id is None else domain_id
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return domain_id


class Probe(Node):
    """A test node that subscribes to topics, keeps messages, publishes, sets params."""

    def __init__(self, namespace='/vsa_arm', context=None, name='probe'):
        super().__init__(name, namespace=namespace, context=context)
        self.messages = {}
        self._pubs = {}

    def listen(self, topic, msg_type, depth=100, keep=None):
        """Record messages on ``topic`` (relative to the namespace).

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

    def publisher(self, topic, msg_type):
        if topic not in self._pubs:
            self._pubs[topic] = self.create_publisher(msg_type, topic, 10)
        return self._pubs[topic]


class RosHarness:
    """Private context + executor + cleanup for in-process node tests."""

    def __init__(self, domain_id=None, executor_kind=None, args=None):
        self.domain_id = unique_domain_id() if domain_id is None else domain_id
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        self.context = rclpy.context.Context()
        # args: e.g. ['--ros-args', '--params-file', path] applies to every node here.
        rclpy.init(args=args, context=self.context, domain_id=self.domain_id)
        self.executor = make_executor(self.context, executor_kind)
        self.nodes = []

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

    def probe(self, namespace='/vsa_arm', name='probe'):
        return self.add(Probe, namespace=namespace, name=name)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(end - time.monotonic(), 0.0)))

    def spin_until(self, predicate, timeout=10.0):
        """Spin until ``predicate()`` is truthy; returns its value or None on timeout."""
        end = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() >= end:
                return None
            self.executor.spin_once(timeout_sec=0.01)

    def wait_for_subscribers(self, publisher, count=1, timeout=10.0):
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

    def wait_for_publishers(self, node, topic, count=1, timeout=10.0):
        ok = self.spin_until(lambda: node.count_publishers(topic) >= count, timeout)
        if not ok:
            raise TimeoutError(f'{topic}: no publisher after {timeout} s')

    def set_parameters(self, node_fqn, values: dict, timeout=10.0):
        """Set parameters through the SetParameters service, like ``ros2 param set``.

        Returns the list of rcl_interfaces/SetParametersResult, one per value.
        """
        client = self._client(SetParameters, f'{node_fqn}/set_parameters', timeout)
        request = SetParameters.Request()
        request.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self._call(client, request, timeout).results

    def get_parameters(self, node_fqn, names, timeout=10.0):
        client = self._client(GetParameters, f'{node_fqn}/get_parameters', timeout)
        request = GetParameters.Request()
        request.names = list(names)
        values = self._call(client, request, timeout).values
        return {n: Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                for n, v in zip(names, values)}

    def _client(self, srv_type, name, timeout):
        if not hasattr(self, '_client_node'):
            self._client_node = self.add(Node, node_name='param_client')
            self._clients = {}
        if name not in self._clients:
            self._clients[name] = self._client_node.create_client(srv_type, name)
        client = self._clients[name]
        if not self.spin_until(client.service_is_ready, timeout):
            raise TimeoutError(f'service {name} not available after {timeout} s')
        return client

    def _call(self, client, request, timeout):
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout):
            raise TimeoutError(f'{client.srv_name}: no response after {timeout} s')
        return future.result()

    def close(self):
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        self.nodes = []
        rclpy.try_shutdown(context=self.context)


class SuiteHarness(RosHarness):
    """The whole simulated suite in this process, and a probe to drive and watch it.

        with SuiteHarness() as arm:
            arm.set_stiffness(shoulder=6.0)
            arm.send_setpoint(shoulder=0.5, elbow=0.2)
            assert arm.wait_until_at({'shoulder': 0.5, 'elbow': 0.2}, tol=0.01)

    overrides: {node name: {parameter: value}}, e.g. {'joint_sim': {'step_rate': 500.0}}.
    """

    def __init__(self, params_file=None, overrides=None, namespace=NAMESPACE, **kwargs):
        path = params_file or find_params_file()
        super().__init__(args=['--ros-args', '--params-file', str(path)], **kwargs)
        self.namespace = namespace
        overrides = overrides or {}
        self.suite_nodes = {}
        for spec in suite():
            spec = replace(spec, parameters={**spec.parameters, **overrides.get(spec.name, {})})
            self.suite_nodes[spec.name] = self.add(
                lambda context, s=spec: s.create(context, namespace))
        self.watch = self.probe(namespace, name='suite_probe')
        self.joint_states = self.watch.listen('joint_states', JointState, keep=2000)
        self.joint_stiffness = self.watch.listen('joint_stiffness', Float64MultiArray, keep=2000)
        self.status = self.watch.listen('decoupler/status', Float64MultiArray, keep=100)
        self._setpoint_pub = self.watch.publisher('joint_setpoint', JointState)
        self.decoupler = f'{namespace.rstrip("/")}/decoupler'

    def send_setpoint(self, **positions):
        """Publish q_d [rad] by joint name on joint_setpoint (after discovery)."""
        self.wait_for_subscribers(self._setpoint_pub)
        msg = JointState(name=list(positions), position=[float(v) for v in positions.values()])
        self._setpoint_pub.publish(msg)

    def set_stiffness(self, **stiffness):
        """Set <joint>.stiffness [N m/rad] on the decoupler; returns SetParametersResults."""
        return self.set_parameters(self.decoupler,
                                   {f'{j}.stiffness': float(k) for j, k in stiffness.items()})

    def positions(self):
        """Latest measured q by joint name, or None."""
        msg = self.joint_states[-1] if self.joint_states else None
        return dict(zip(msg.name, msg.position)) if msg else None

    def stiffness(self):
        """Latest actual K per joint, joints order, or None."""
        return list(self.joint_stiffness[-1].data) if self.joint_stiffness else None

    def wait_until_at(self, positions, tol=0.01, stiffness=None, k_rtol=0.02,
                      hold=0.5, timeout=20.0):
        """Spin until q is within tol of positions (and K within k_rtol) for hold s."""
        since = [None]

        def there():
            q = self.positions()
            if q is None:
                return False
            ok = all(abs(q[j] - v) <= tol for j, v in positions.items())
            if ok and stiffness is not None:
                k = self.stiffness()
                ok = k is not None and all(abs(a - b) <= k_rtol * b for a, b in zip(k, stiffness))
            now = time.monotonic()
            if not ok:
                since[0] = None
                return False
            since[0] = since[0] or now
            return now - since[0] >= hold
        return bool(self.spin_until(there, timeout))
