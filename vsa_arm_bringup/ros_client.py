"""RosClient: what ``ros2 topic/param/service`` do, as blocking calls on one node.

The generic half of vsa_arm_bringup.client.ArmClient (which adds the arm):
graph, state streams, one-shot publishing, echo, services and parameters,
every wait bounded and spun in ``spin_once`` steps (never ``spin()``).

Delivery of a one-shot message (``publish``) without sleeping: a RELIABLE,
VOLATILE publisher waits until a subscriber is matched, publishes once, then
until every matched reliable reader has acknowledged the sample, so it is
neither lost with an exiting process nor duplicated. Depth 1: Fast DDS
piggybacks a HEARTBEAT on the data when the writer's history is full, so the
reader acknowledges at once (with depth 10 the ack waits for the periodic
heartbeat, ~3 s). Best-effort readers acknowledge nothing and drop data from
a writer they have not discovered yet: with one on the topic, the client
waits BEST_EFFORT_SETTLE after matching before it publishes.

Failures (not found, not reachable, not acknowledged) raise ArmError, whose
message says what was missing and what was seen.
"""

from collections import deque
import itertools
import os
import time

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from std_srvs.srv import Trigger

from vsa_arm_control.config import NAMESPACE
from vsa_arm_control.ros_common import latest_value_qos, make_executor

from .environment import default_discovery_range, describe
from .graph import UNKNOWN_NODE, GraphSettle, graph_state, other_node_names
from .messages import message_class
from .names import resolve_node, resolve_topic

TIMEOUT = 5.0             # s, default bound of every wait
POLL = 0.05               # s, longest single spin_once; bounds the Ctrl-C latency
ACK_STEP = 0.01           # s, one wait for acknowledgements between spins
BEST_EFFORT_SETTLE = 0.5  # s, after matching, for best-effort readers to discover us
STREAM_DEPTH = 10         # samples a state subscription holds between takes


def matching_qos(infos, depth=10) -> QoSProfile:
    """ros2 topic echo's choice: sensor-data QoS (matches every publisher), upgraded to
    what all the publishers ``infos`` (get_publishers_info_by_topic) offer."""
    qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.VOLATILE)
    if infos and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos):
        qos.reliability = ReliabilityPolicy.RELIABLE
    if infos and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                     for i in infos):
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


class ArmError(Exception):
    """Not found, not reachable, not acknowledged or refused; the message says why."""


def spin_until(executor, predicate, timeout, step=POLL, on_spin=None):
    """Spin until ``predicate()`` is truthy (returns it) or ``timeout`` s pass (None).

    ``timeout`` may be math.inf. ``on_spin()`` runs after each spin_once.
    """
    end = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        left = end - time.monotonic()
        if left <= 0:
            return None
        executor.spin_once(timeout_sec=min(step, left))
        if on_spin is not None:
            on_spin()


class _Stream:
    """The newest messages of one subscription, and when the newest came."""

    def __init__(self, keep):
        self.messages = deque(maxlen=keep)
        self.received = None
        self.subscription = None
        self.polled = False

    def append(self, msg):
        self.messages.append(msg)
        self.received = time.monotonic()


class RosClient:
    """Blocking ROS calls on one node; names resolve in ``namespace``.

    node/executor: build on this node, spun by this executor (given a node
    but no executor, the client makes one). Without a node: a private
    context on ``domain_id`` (default ROS_DOMAIN_ID) and a hidden node
    ``name``. A node with ros_common.PolledInputs gets polled state streams
    (taken when read, no executor work per message). ``on_spin()`` runs after
    each spin step of every wait (the launcher checks its processes there).
    """

    _ids = itertools.count()

    def __init__(self, node=None, executor=None, *, namespace=NAMESPACE, timeout=TIMEOUT,
                 domain_id=None, name='_vsa_arm_client', on_spin=None):
        self.namespace = namespace
        self.timeout = timeout
        self.on_spin = on_spin
        self.started = time.monotonic()     # discovery starts with the context
        self.context = None
        self._owns_node = node is None
        self._owns_executor = executor is None
        self._streams = {}
        self._publishers = {}
        self._clients = {}
        if node is None:
            self.context = rclpy.context.Context()
            try:
                default_discovery_range()
                rclpy.init(args=[], context=self.context, domain_id=domain_id)
                # '_' prefix: hidden from `vsa_arm nodes` and `ros2 node list`.
                node = Node(f'{name}_{os.getpid()}_{next(self._ids)}', namespace=namespace,
                            context=self.context, enable_rosout=False,
                            start_parameter_services=False)
            except Exception as e:  # noqa: BLE001 - e.g. a bad ROS_DOMAIN_ID: RCLError
                rclpy.try_shutdown(context=self.context)
                raise ArmError(f'cannot start ROS: {e}') from None
        self.node = node
        if executor is None:
            # The single-threaded executor re-collects entities on every spin,
            # and the calls create subscriptions and clients while spinning.
            executor = make_executor(node.context, 'single')
            executor.add_node(node)
        self.executor = executor

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Shut down what this client made (its own node and context, if any)."""
        if self._owns_executor:
            self.executor.shutdown()
        if self._owns_node:
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)

    # --- spinning and names ----------------------------------------------------

    def _t(self, timeout):
        return self.timeout if timeout is None else timeout

    def spin_until(self, predicate, timeout=None):
        """Spin until ``predicate()`` is truthy (its value) or ``timeout`` s pass (None)."""
        return spin_until(self.executor, predicate, self._t(timeout), on_spin=self.on_spin)

    def spin_for(self, seconds):
        self.spin_until(lambda: False, seconds)

    def resolve(self, name):
        """Fully qualified topic or service name (relative ones in the namespace)."""
        return resolve_topic(name, self.namespace)

    def resolve_node(self, name):
        return resolve_node(name, self.namespace)

    def node_names(self):
        """Fully qualified names of the other nodes seen now (hidden ones too)."""
        return other_node_names(self.node)

    def hint(self):
        """Where we looked and what we saw, for messages about something missing."""
        seen = ', '.join(self.node_names()) or 'none'
        return f'is the suite running (vsa_arm_launch)? {describe()}; nodes seen: {seen}'

    # --- graph -------------------------------------------------------------------

    def wait_for_stable_graph(self, timeout=None, need_nodes=True):
        """Spin until the graph has settled (see graph.py); returns (GraphState, settled).

        need_nodes: an empty graph never counts as settled.
        """
        settle = GraphSettle(self.started)
        seen = []

        def settled():
            state = graph_state(self.node)
            seen[:] = [state]
            return settle.update(time.monotonic(), state.key(),
                                 state.consistent and (bool(state.nodes) or not need_nodes))
        done = self.spin_until(settled, timeout)
        return seen[0], bool(done)

    def topic_type(self, topic, timeout=None):
        """The message class of ``topic`` once it is in the graph, or None."""
        full = self.resolve(topic)
        types = self.spin_until(lambda: dict(self.node.get_topic_names_and_types()).get(full),
                                timeout)
        if not types:
            return None
        if len(types) > 1:
            raise ArmError(f'topic {full} has several types ({", ".join(types)}); pass the type')
        try:
            return message_class(types[0])
        except ValueError as e:
            raise ArmError(str(e)) from None

    def subscriber_nodes(self, topic, timeout=None):
        """Fully qualified names of the nodes subscribed to ``topic`` (waits for their names)."""
        full = self.resolve(topic)

        def known():
            infos = self.node.get_subscriptions_info_by_topic(full)
            if any(i.node_name == UNKNOWN_NODE for i in infos):
                return None  # endpoint discovered, node name not yet
            return [f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos] or None
        return self.spin_until(known, timeout) or []

    # --- state streams ------------------------------------------------------------

    def stream(self, topic, msg_type, keep=1):
        """The newest ``keep`` messages on ``topic``, a deque this client keeps filling
        (subscribed best effort on first use: a state stream, not a command)."""
        full = self.resolve(topic)
        stream = self._streams.get(full)
        if stream is None:
            stream = self._streams[full] = _Stream(keep)
            create = getattr(self.node, 'create_polled_subscription', None)
            stream.polled = create is not None
            stream.subscription = (create or self.node.create_subscription)(
                msg_type, full, stream.append, latest_value_qos(STREAM_DEPTH))
        elif keep > stream.messages.maxlen:
            stream.messages = deque(stream.messages, maxlen=keep)
        return stream.messages

    def latest(self, topic, msg_type):
        """The newest message on ``topic`` (subscribing on first use), or None."""
        messages = self.stream(topic, msg_type)
        stream = self._streams[self.resolve(topic)]
        if stream.polled:
            self.node.take_polled(stream.subscription)
        return messages[-1] if messages else None

    def age(self, topic):
        """Seconds since the newest message on a stream arrived, None before the first."""
        stream = self._streams.get(self.resolve(topic))
        if stream is None or stream.received is None:
            return None
        return time.monotonic() - stream.received

    def publisher(self, topic, msg_type, subscribers=1, timeout=None):
        """The client's RELIABLE, VOLATILE, depth-1 publisher on ``topic``, once matched
        with ``subscribers`` subscriptions (ArmError otherwise)."""
        full = self.resolve(topic)
        pub = self._publishers.get((full, msg_type))
        if pub is None:
            qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
            pub = self._publishers[full, msg_type] = self.node.create_publisher(
                msg_type, full, qos)
        timeout = self._t(timeout)
        if not self.spin_until(lambda: pub.get_subscription_count() >= subscribers, timeout):
            raise ArmError(f'no subscriber on {full} within {timeout} s; {self.hint()}')
        return pub

    def publish(self, topic, msg, subscribers=1, timeout=None):
        """Publish ``msg`` once (see the module docstring); returns (subscribers that
        acknowledged it, best-effort subscribers, which cannot)."""
        return self._publish_acked(self.publisher(topic, type(msg), subscribers, timeout),
                                   msg, timeout)

    def _publish_acked(self, pub, msg, timeout):
        best_effort = sum(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                          for i in self.node.get_subscriptions_info_by_topic(pub.topic_name))
        if best_effort:
            self.spin_for(BEST_EFFORT_SETTLE)
        pub.publish(msg)
        timeout = self._t(timeout)
        end = time.monotonic() + timeout
        while not pub.wait_for_all_acked(Duration(seconds=ACK_STEP)):
            if time.monotonic() >= end:
                raise ArmError(f'message on {pub.topic_name} was not acknowledged by its '
                               f'subscribers within {timeout} s')
            self.executor.spin_once(timeout_sec=0.0)
            if self.on_spin is not None:
                self.on_spin()
        return pub.get_subscription_count() - best_effort, best_effort

    def echo(self, topic, count=1, msg_type=None, timeout=None, callback=None):
        """Receive ``count`` messages on ``topic`` (None: until ``timeout``, which may be
        math.inf), calling ``callback(msg)`` on each; returns them.

        The type comes from the graph unless given. QoS as ros2 topic echo picks
        it: best effort, reliable / transient local when every publisher is.
        """
        full = self.resolve(topic)
        timeout = self._t(timeout)
        end = time.monotonic() + timeout
        if msg_type is None:
            msg_type = self.topic_type(full, timeout)
            if msg_type is None:
                raise ArmError(f'topic {full} not found within {timeout} s; {self.hint()}')
        received = []

        def on_message(msg):
            if count is None or len(received) < count:
                received.append(msg)
                if callback is not None:
                    callback(msg)
        subscription = self.node.create_subscription(msg_type, full, on_message,
                                                     self.echo_qos(full))
        try:
            self.spin_until(lambda: count is not None and len(received) >= count,
                            max(end - time.monotonic(), 0.0))
        finally:
            self.node.destroy_subscription(subscription)
        return received

    def echo_qos(self, topic):
        """ros2 topic echo's choice for ``topic`` (matching_qos of its publishers)."""
        return matching_qos(self.node.get_publishers_info_by_topic(topic))

    # --- services and parameters ----------------------------------------------------------

    def call(self, srv_type, service, request, timeout=None, node=None):
        """Call ``service`` once it is available; ArmError (naming ``node``) otherwise."""
        name = self.resolve(service)
        timeout = self._t(timeout)
        client = self._clients.get((srv_type, name))
        if client is None:
            client = self._clients[srv_type, name] = self.node.create_client(srv_type, name)
        if not self.spin_until(client.service_is_ready, timeout):
            who = f'node {node} not reachable: ' if node else ''
            raise ArmError(f'{who}service {name} not available within {timeout} s; '
                           f'{self.hint()}')
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout):
            raise ArmError(f'{name}: no response within {timeout} s')
        return future.result()

    def call_trigger(self, service, timeout=None):
        """Call a std_srvs/Trigger service (e.g. 'joint_sim/reset'); (success, message)."""
        response = self.call(Trigger, service, Trigger.Request(), timeout)
        return response.success, response.message

    def _parameter_service(self, node, srv_type, suffix, request, timeout):
        node = self.resolve_node(node)
        return self.call(srv_type, f'{node}/{suffix}', request, timeout, node=node)

    def get_parameter_values(self, node, names, timeout=None):
        """[rcl_interfaces/ParameterValue] of ``names`` on ``node`` (type NOT_SET if undeclared)."""
        names = list(names)
        values = self._parameter_service(node, GetParameters, 'get_parameters',
                                         GetParameters.Request(names=names), timeout).values
        if len(values) != len(names):  # rclpy answers [] if any name is undeclared
            return [ParameterValue() for _ in names]
        return list(values)

    def get_parameters(self, node, names, timeout=None):
        """{name: Python value} of ``names`` on ``node`` (None if undeclared)."""
        names = list(names)
        values = self.get_parameter_values(node, names, timeout)
        return {n: parameter_value_to_python(v) for n, v in zip(names, values)}

    def set_parameters(self, node, values, timeout=None):
        """Set {name: Python value or ParameterValue} on ``node``, like ``ros2 param set``;
        returns one SetParametersResult per value."""
        request = SetParameters.Request(parameters=[
            ParameterMsg(name=n, value=v if isinstance(v, ParameterValue)
                         else Parameter(n, value=v).get_parameter_value())
            for n, v in values.items()])
        return list(self._parameter_service(node, SetParameters, 'set_parameters', request,
                                            timeout).results)

    def list_parameters(self, node, timeout=None):
        """Sorted names of the parameters of ``node``."""
        result = self._parameter_service(node, ListParameters, 'list_parameters',
                                         ListParameters.Request(), timeout).result
        return sorted(result.names)
