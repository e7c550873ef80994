"""``vsa_arm``: the user command line for the vsa_arm suite (no ``ros2`` needed).

    vsa_arm setpoint shoulder=0.5 elbow=0.2     # q_d [rad] on joint_setpoint
    vsa_arm stiffness shoulder=6.0              # decoupler shoulder.stiffness [N m/rad]
    vsa_arm status --watch                      # q, K per joint
    vsa_arm echo joint_states --once            # like ros2 topic echo
    vsa_arm pub external_torque std_msgs/msg/Float64MultiArray '{data: [0.5, 0.0]}'
    vsa_arm param get|set|list decoupler ...    # like ros2 param
    vsa_arm topics / vsa_arm nodes              # like ros2 topic list -t / ros2 node list

For pip installs, which have no ``ros2`` CLI; on a ROS machine ``ros2`` works too.
Relative topic and node names resolve in ``--namespace`` (default /vsa_arm).

Network: ROS_DOMAIN_ID is honoured as by any ROS node. Discovery is
localhost-only like the rest of the suite: if neither ROS_AUTOMATIC_DISCOVERY_RANGE
nor the legacy ROS_LOCALHOST_ONLY is set, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
is set before rclpy starts (export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET to reach
a suite on another machine).

One-shot publishes (``setpoint``, ``pub``) are delivered without sleeping: a
RELIABLE, VOLATILE publisher (compatible with the suite's default-QoS
subscribers) waits until a subscriber is matched, publishes exactly once, then
blocks in ``wait_for_all_acked()`` until every matched subscriber's DDS reader
has acknowledged the sample. Only then does the process exit, so the message
is neither lost with the exiting participant nor duplicated. The publisher
keeps depth 1: Fast DDS piggybacks a HEARTBEAT on the data when the writer
history is full, so the reader acknowledges at once (with depth 10 the ack
waited for the periodic heartbeat, ~3 s). If the subscriber had not yet
discovered us when the data arrived, it is resent when it does (reliability).
A best-effort subscriber (the loop's own inputs: motor_setpoint, motor_states,
motor_command, joint_states into the decoupler) acknowledges nothing and drops
data from a writer it has not discovered yet: with one, ``pub`` and
``setpoint`` wait BEST_EFFORT_SETTLE after matching before they publish, and
``pub`` says that those subscribers cannot confirm delivery.

Exit codes: 0 ok; 1 refused by a node, not found or timed out; 2 usage error;
130 Ctrl-C during a one-shot command (``echo`` and ``status --watch`` are
stopped with Ctrl-C and exit 0).
"""

import argparse
import array
import importlib
import itertools
import math
import os
import sys
import time

import yaml

TIMEOUT = 5.0            # s, default wait for discovery, services, acknowledgements
POLL = 0.05              # s, longest single spin_once; bounds the Ctrl-C latency
GRAPH_QUIET = 0.5        # s, graph unchanged this long -> listing considered complete
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'   # rmw's node name before discovery info arrives
BEST_EFFORT_SETTLE = 0.5  # s, after matching, for best-effort readers to discover us

try:  # what ros2 topic echo/pub use; not on PyPI, so usually absent in a pip install
    from rosidl_runtime_py import message_to_yaml, set_message_fields
except ImportError:  # the small equivalents below
    message_to_yaml = set_message_fields = None


class CliError(Exception):
    """A failure reported as ``vsa_arm <command>: error: ...`` with an exit code."""

    def __init__(self, message, code=1):
        super().__init__(message)
        self.code = code


class UsageError(CliError):
    def __init__(self, message):
        super().__init__(message, code=2)


# --- ROS session ---------------------------------------------------------------

def default_discovery_range():
    """Localhost-only discovery unless the user chose otherwise (call before rclpy init)."""
    if 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in os.environ \
            and 'ROS_LOCALHOST_ONLY' not in os.environ:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


class Session:
    """A private rclpy context with one hidden node, spun in bounded steps."""

    _ids = itertools.count()

    def __init__(self, namespace):
        import rclpy
        from rclpy.node import Node
        from .ros_common import make_executor

        self._rclpy = rclpy
        self.namespace = namespace
        self.context = rclpy.context.Context()
        try:
            rclpy.init(args=[], context=self.context)  # domain id from ROS_DOMAIN_ID
        except Exception as e:  # noqa: BLE001 - e.g. a bad ROS_DOMAIN_ID: RCLError
            raise CliError(f'cannot start ROS: {e}') from None
        self.node = self.executor = None
        try:
            # '_' prefix: hidden from `vsa_arm nodes` and `ros2 node list`.
            self.node = Node(f'_vsa_arm_cli_{os.getpid()}_{next(self._ids)}',
                             namespace=namespace, context=self.context,
                             enable_rosout=False, start_parameter_services=False)
            # The single-threaded executor re-collects entities on every spin, and
            # the commands create subscriptions and clients while spinning.
            self.executor = make_executor(self.context, 'single')
            self.executor.add_node(self.node)
        except BaseException:
            self.close()
            raise

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        if self.executor is not None:
            self.executor.shutdown()
        if self.node is not None:
            self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)

    def spin_until(self, predicate, timeout):
        """Spin until ``predicate()`` is truthy (its value) or ``timeout`` s pass (None).

        ``timeout=None`` waits forever.
        """
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            left = POLL if end is None else end - time.monotonic()
            if left <= 0:
                return None
            self.executor.spin_once(timeout_sec=min(POLL, left))

    def spin_for(self, seconds):
        self.spin_until(lambda: False, seconds)

    def node_names(self):
        return sorted(n for n in self.node.get_fully_qualified_node_names()
                      if n != self.node.get_fully_qualified_name())

    def not_running_hint(self):
        domain = os.environ.get('ROS_DOMAIN_ID', '0')
        scope = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'default')
        seen = ', '.join(self.node_names()) or 'none'
        return (f'is the suite running (vsa_arm_launch)? ROS_DOMAIN_ID={domain}, '
                f'discovery range {scope}; nodes seen: {seen}')


# --- names and types ------------------------------------------------------------

def resolve_topic(name, namespace):
    """Fully qualified topic name; relative names go into ``namespace``."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name
    try:
        full = expand_topic_name(name, 'vsa_arm_cli', namespace)
        validate_full_topic_name(full)
    except (InvalidTopicNameException, ValueError) as e:
        raise UsageError(f'invalid topic name {name!r}: {e}') from None
    return full


def resolve_node(name, namespace):
    """Fully qualified node name; relative names go into ``namespace``."""
    from rclpy.exceptions import InvalidNamespaceException, InvalidNodeNameException
    from rclpy.validate_namespace import validate_namespace
    from rclpy.validate_node_name import validate_node_name
    full = name if name.startswith('/') else f'{namespace.rstrip("/")}/{name}'
    ns, _, base = full.rpartition('/')
    try:
        validate_namespace(ns or '/')
        validate_node_name(base)
    except (InvalidNamespaceException, InvalidNodeNameException) as e:
        raise UsageError(f'invalid node name {name!r}: {e}') from None
    return full


def message_class(type_name, error=UsageError):
    """The Python class of ``pkg/msg/Name`` (or ``pkg/Name``)."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        parts = [parts[0], parts[2]]
    if len(parts) != 2 or not all(parts):
        raise error(f'invalid message type {type_name!r}; expected package/msg/Name, '
                    'e.g. sensor_msgs/msg/JointState')
    try:
        cls = getattr(importlib.import_module(parts[0] + '.msg'), parts[1])
    except (ImportError, AttributeError):
        raise error(f'message type {type_name!r} is not installed') from None
    if not hasattr(cls, 'get_fields_and_field_types'):
        raise error(f'{type_name!r} is not a message type')
    return cls


def parse_assignments(items, unit):
    """``['shoulder=0.5', ...]`` -> {'shoulder': 0.5}; finite floats, no repeats."""
    values = {}
    for item in items:
        name, sep, text = item.partition('=')
        name = name.strip()
        if not sep or not name:
            raise UsageError(f'expected JOINT=VALUE, got {item!r}')
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f'{name}: {text!r} is not a number [{unit}]') from None
        if not math.isfinite(value):
            raise UsageError(f'{name}: value must be finite, got {text!r}')
        if name in values:
            raise UsageError(f'{name} given twice')
        values[name] = value
    return values


# --- messages <-> YAML (equivalents of rosidl_runtime_py, used when it is absent) --

def _plain(value, truncate):
    """A message field as plain Python, the way rosidl_runtime_py converts it."""
    if hasattr(value, 'get_fields_and_field_types'):
        return {name: _plain(getattr(value, name), truncate)
                for name in value.get_fields_and_field_types()}
    if isinstance(value, bytes):
        cut = truncate is not None and len(value) > truncate
        text = ''.join(chr(c) for c in (value[:truncate] if cut else value))
        return text + '...' if cut else text
    if isinstance(value, str):
        if truncate is not None and len(value) > truncate:
            return value[:truncate] + '...'
        return value
    if hasattr(value, 'dtype') and not hasattr(value, '__len__'):  # numpy scalar
        return value.item()
    if isinstance(value, (bool, int, float)):
        return value
    if isinstance(value, (list, tuple, array.array)) or hasattr(value, 'tolist'):
        items = list(value)
        cut = truncate is not None and len(items) > truncate
        items = [_plain(v, truncate) for v in (items[:truncate] if cut else items)]
        return items + ['...'] if cut else items
    return value


def _message_to_yaml(msg, truncate_length=None):
    return yaml.safe_dump(_plain(msg, truncate_length), allow_unicode=True,
                          width=sys.maxsize, default_flow_style=False, sort_keys=False)


def _element_class(field_type):
    """Message class of a sequence/array-of-messages field type string, else None."""
    inner = field_type
    if inner.startswith('sequence<'):
        inner = inner[len('sequence<'):-1].split(',')[0]
    inner = inner.split('[')[0]
    if '/' not in inner:
        return None
    return message_class(inner, error=CliError)


def _set_message_fields(msg, values):
    """Fill ``msg`` from a dict, recursively (rosidl_runtime_py.set_message_fields)."""
    if not isinstance(values, dict):
        raise TypeError(f'{type(msg).__name__} needs a mapping of its fields, got {values!r}')
    fields = msg.get_fields_and_field_types()
    for name, value in values.items():
        if name not in fields:
            raise AttributeError(f'{type(msg).__name__} has no field {name!r}; '
                                 f'fields: {", ".join(fields)}')
        current = getattr(msg, name)
        element = _element_class(fields[name])
        if hasattr(current, 'get_fields_and_field_types'):
            new = type(current)()
            _set_message_fields(new, value)
        elif element is not None:
            if not isinstance(value, list):
                raise TypeError(f'{name}: expected a list, got {value!r}')
            new = []
            for item in value:
                sub = element()
                _set_message_fields(sub, item)
                new.append(sub)
        elif isinstance(current, array.array):
            new = array.array(current.typecode, value)
        elif hasattr(current, 'dtype'):  # numpy array (fixed-size array fields)
            import numpy
            new = numpy.array(value, dtype=current.dtype)
        elif type(value) is type(current):
            new = value
        else:
            new = type(current)(value)
        setattr(msg, name, new)


def to_yaml(msg, truncate_length=None):
    """A message as ``ros2 topic echo`` prints it (without the ``---``)."""
    if message_to_yaml is not None:
        return message_to_yaml(msg, truncate_length=truncate_length)
    return _message_to_yaml(msg, truncate_length)


def fill_message(msg, values):
    """Set ``msg`` fields from a dict, like ``ros2 topic pub``; UsageError if they don't fit."""
    try:
        if set_message_fields is not None:
            set_message_fields(msg, values)
        else:
            _set_message_fields(msg, values)
    except (AttributeError, TypeError, ValueError, AssertionError, OverflowError) as e:
        raise UsageError(f'values do not fit {type(msg).__name__}: {e}') from None
    return msg


# --- graph, publishing, parameters ------------------------------------------------

def wait_for_topic_type(s, topic, timeout):
    """The topic's message class, once the topic is in the graph."""
    def lookup():
        return dict(s.node.get_topic_names_and_types()).get(topic)
    quiet = 2.0 if timeout is None else min(2.0, timeout)  # discovery often takes ~1-3 s
    types = s.spin_until(lookup, quiet)
    if not types:
        print(f'waiting for topic {topic} to appear (Ctrl-C to stop)...',
              file=sys.stderr, flush=True)
        types = s.spin_until(lookup, None if timeout is None else max(timeout - quiet, 0.0))
    if not types:
        raise CliError(f'topic {topic} not found within {timeout} s; {s.not_running_hint()}')
    if len(types) > 1:
        raise CliError(f'topic {topic} has several types ({", ".join(types)}); pass --type')
    return message_class(types[0], error=CliError)


def matched_publisher(s, topic, msg_class, subscribers, timeout):
    """A RELIABLE depth-1 publisher (see the module docstring), once matched."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    pub = s.node.create_publisher(msg_class, topic, qos)
    if not s.spin_until(lambda: pub.get_subscription_count() >= subscribers, timeout):
        raise CliError(f'no subscriber on {topic} within {timeout} s; {s.not_running_hint()}')
    return pub


def publish_acked(s, pub, msg, timeout):
    """Publish once; return (subscribers that acknowledged it, best-effort subscribers).

    Best-effort subscribers acknowledge nothing and drop data from a writer they
    have not discovered yet: with any, wait BEST_EFFORT_SETTLE before publishing.
    """
    from rclpy.duration import Duration
    from rclpy.qos import ReliabilityPolicy
    best_effort = sum(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                      for i in s.node.get_subscriptions_info_by_topic(pub.topic_name))
    if best_effort:
        s.spin_for(BEST_EFFORT_SETTLE)
    pub.publish(msg)
    end = time.monotonic() + timeout
    while not pub.wait_for_all_acked(Duration(seconds=POLL)):  # short steps: Ctrl-C works
        if time.monotonic() >= end:
            raise CliError(f'message on {pub.topic_name} was not acknowledged by its '
                           f'subscribers within {timeout} s')
    return pub.get_subscription_count() - best_effort, best_effort


def subscriber_nodes(s, topic, timeout):
    """Fully qualified names of the nodes subscribed to ``topic`` (waits for their names)."""
    def known():
        infos = s.node.get_subscriptions_info_by_topic(topic)
        if any(i.node_name == UNKNOWN_NODE for i in infos):
            return None  # endpoint discovered, node name not yet
        return [f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos] or None
    return s.spin_until(known, timeout) or []


def call_service(s, srv_type, name, request, timeout, node_fqn):
    """Call a service once it is available; CliError naming the node on timeout."""
    client = s.node.create_client(srv_type, name)
    try:
        if not s.spin_until(client.service_is_ready, timeout):
            raise CliError(f'node {node_fqn} not reachable: service {name} not available '
                           f'within {timeout} s; {s.not_running_hint()}')
        future = client.call_async(request)
        if not s.spin_until(future.done, timeout):
            raise CliError(f'{name}: no response within {timeout} s')
        return future.result()
    finally:
        s.node.destroy_client(client)


def get_parameters(s, node_fqn, names, timeout):
    """[rcl_interfaces/ParameterValue] for ``names`` (type NOT_SET if undeclared)."""
    from rcl_interfaces.msg import ParameterValue
    from rcl_interfaces.srv import GetParameters
    request = GetParameters.Request(names=list(names))
    values = call_service(s, GetParameters, f'{node_fqn}/get_parameters', request,
                          timeout, node_fqn).values
    if len(values) != len(names):  # rclpy answers [] if any name is undeclared
        return [ParameterValue() for _ in names]
    return values


def set_parameters(s, node_fqn, values, timeout):
    """SetParameters, like ``ros2 param set``; values are {name: ParameterValue}.

    Prints one line per parameter; returns True if all were accepted.
    """
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters
    request = SetParameters.Request(
        parameters=[Parameter(name=n, value=v) for n, v in values.items()])
    results = call_service(s, SetParameters, f'{node_fqn}/set_parameters', request,
                           timeout, node_fqn).results
    ok = True
    prefix = len(values) > 1
    for name, result in zip(values, results):
        text = 'Set parameter successful' if result.successful else 'Set parameter failed'
        if result.reason:
            text += ': ' + result.reason
        if prefix:
            text = f'{name}: {text}'
        print(text, file=sys.stdout if result.successful else sys.stderr, flush=True)
        ok = ok and result.successful
    return ok


def decoupler_joints(s, timeout):
    """The decoupler's read-only ``joints`` parameter, or None if it has none."""
    from rcl_interfaces.msg import ParameterType
    value = get_parameters(s, resolve_node('decoupler', s.namespace), ['joints'], timeout)[0]
    if value.type == ParameterType.PARAMETER_STRING_ARRAY:
        return list(value.string_array_value)
    return None


def check_joints(names, joints):
    unknown = [n for n in names if n not in joints]
    if unknown:
        raise CliError(f'unknown joint(s) {", ".join(unknown)}; the decoupler has joints '
                       f'{", ".join(joints)}')


def flow_yaml(value):
    """A value as one line of YAML: 5.0, true, [shoulder, elbow], ''."""
    return yaml.safe_dump([value], default_flow_style=True, width=sys.maxsize).strip()[1:-1]


def settle_graph(s, snapshot, timeout):
    """Spin until another node is seen and ``snapshot()`` stays unchanged for GRAPH_QUIET s.

    The graph has no "discovery complete" marker; this adapts to how fast it fills.
    """
    end = time.monotonic() + timeout
    last, since = None, time.monotonic()
    while time.monotonic() < end:
        now = snapshot()
        if now != last:
            last, since = now, time.monotonic()
        elif s.node_names() and time.monotonic() - since >= GRAPH_QUIET:
            break
        s.executor.spin_once(timeout_sec=POLL)
    return snapshot()


# --- subcommands ----------------------------------------------------------------

def cmd_echo(args):
    """Print messages of a topic like ``ros2 topic echo``."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    topic = resolve_topic(args.topic, args.namespace)
    type_name = args.type or args.message_type
    msg_class = message_class(type_name) if type_name else None
    count = 1 if args.once else args.count
    truncate = None if args.full_length else args.truncate_length
    field = [f for f in (args.field or '').split('.') if f]
    received = []

    def on_message(msg):
        if count is not None and len(received) >= count:
            return
        received.append(msg)
        for name in field:
            msg = getattr(msg, name)
        if hasattr(msg, 'get_fields_and_field_types'):
            text = to_yaml(msg, truncate)
        else:
            text = yaml.safe_dump(_plain(msg, truncate), allow_unicode=True,
                                  width=sys.maxsize, default_flow_style=False)
        print(text, end='---\n', flush=True)

    try:
        with Session(args.namespace) as s:
            start = time.monotonic()
            if msg_class is None:
                msg_class = wait_for_topic_type(s, topic, args.timeout)
            if field:
                probe = msg_class()
                for name in field:
                    if not hasattr(probe, 'get_fields_and_field_types') or \
                            name not in probe.get_fields_and_field_types():
                        raise UsageError(f'invalid --field {args.field!r} '
                                         f'for {msg_class.__name__}')
                    probe = getattr(probe, name)
            # ros2 topic echo's choice: sensor-data QoS (best effort, matches every
            # publisher), upgraded to what all current publishers offer.
            qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)
            infos = s.node.get_publishers_info_by_topic(topic)
            if infos and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                             for i in infos):
                qos.reliability = ReliabilityPolicy.RELIABLE
            if infos and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                             for i in infos):
                qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
            s.node.create_subscription(msg_class, topic, on_message, qos)
            left = None if args.timeout is None else \
                max(args.timeout - (time.monotonic() - start), 0.0)
            s.spin_until(lambda: count is not None and len(received) >= count, left)
    except KeyboardInterrupt:
        return 0
    if count is not None and len(received) < count:
        raise CliError(f'{len(received)} of {count} message(s) on {topic} '
                       f'within {args.timeout} s')
    return 0


def cmd_pub(args):
    """Publish one message, like ``ros2 topic pub --once``."""
    topic = resolve_topic(args.topic, args.namespace)
    msg_class = message_class(args.type)
    try:
        values = yaml.safe_load(args.values) if args.values else {}
    except yaml.YAMLError as e:
        raise UsageError(f'VALUES is not valid YAML: {e}') from None
    msg = fill_message(msg_class(), values if values is not None else {})
    with Session(args.namespace) as s:
        pub = matched_publisher(s, topic, msg_class, args.wait_subscribers, args.timeout)
        acked, best_effort = publish_acked(s, pub, msg, args.timeout)
    note = f'; {best_effort} best-effort subscriber(s) cannot confirm delivery' \
        if best_effort else ''
    print(f'published 1 message on {topic} (acknowledged by {acked} subscriber(s){note})')
    return 0


def cmd_setpoint(args):
    """Send one joint position setpoint q_d [rad] to the decoupler."""
    from sensor_msgs.msg import JointState
    values = parse_assignments(args.joints, 'rad')
    if not values:
        raise UsageError('give at least one JOINT=RAD, e.g. shoulder=0.5')
    msg = JointState(name=list(values), position=list(values.values()))
    with Session(args.namespace) as s:
        topic = resolve_topic('joint_setpoint', args.namespace)
        pub = matched_publisher(s, topic, JointState, 1, args.timeout)
        # Check the names against the decoupler's joints when it is a subscriber
        # (it would reject unknown names, but only in its own log).
        if resolve_node('decoupler', args.namespace) in subscriber_nodes(s, topic, args.timeout):
            joints = decoupler_joints(s, args.timeout)
            if joints is not None:
                check_joints(values, joints)
        publish_acked(s, pub, msg, args.timeout)
    print('joint setpoint sent: ' + ', '.join(f'{n}={v:g} rad' for n, v in values.items()))
    return 0


def cmd_stiffness(args):
    """Set ``<joint>.stiffness`` [N m/rad] on the decoupler (SetParameters)."""
    from rcl_interfaces.msg import ParameterType, ParameterValue
    values = parse_assignments(args.joints, 'N m/rad')
    if not values:
        raise UsageError('give at least one JOINT=N_M_PER_RAD, e.g. shoulder=6.0')
    with Session(args.namespace) as s:
        node = resolve_node('decoupler', args.namespace)
        joints = decoupler_joints(s, args.timeout)
        if joints is not None:
            check_joints(values, joints)
        params = {f'{j}.stiffness': ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                   double_value=k)
                  for j, k in values.items()}
        return 0 if set_parameters(s, node, params, args.timeout) else 1


PARAMETER_LABELS = {  # what ros2 param get prints, by ParameterType
    1: 'Boolean value is:', 2: 'Integer value is:', 3: 'Double value is:',
    4: 'String value is:', 5: 'Byte values are:', 6: 'Boolean values are:',
    7: 'Integer values are:', 8: 'Double values are:', 9: 'String values are:',
}


def cmd_param_get(args):
    """Print one parameter of a node, like ``ros2 param get``."""
    from rclpy.parameter import parameter_value_to_python
    node = resolve_node(args.node, args.namespace)
    with Session(args.namespace) as s:
        value = get_parameters(s, node, [args.name], args.timeout)[0]
    if value.type not in PARAMETER_LABELS:
        print(f'Parameter not set: {node} has no parameter {args.name!r}', file=sys.stderr)
        return 1
    python = parameter_value_to_python(value)
    if args.hide_type:
        print(flow_yaml(python))
    else:
        print(PARAMETER_LABELS[value.type], python)
    return 0


def cmd_param_set(args):
    """Set one parameter of a node, like ``ros2 param set`` (VALUE parsed as YAML)."""
    from rclpy.parameter import get_parameter_value
    node = resolve_node(args.node, args.namespace)
    value = get_parameter_value(args.value)
    with Session(args.namespace) as s:
        ok = set_parameters(s, node, {args.name: value}, args.timeout)
    if not ok and value.type == 2:  # an int where a double is declared is refused
        print(f'(hint: {args.value!r} is an integer; write {args.value}.0 for a '
              'floating-point parameter)', file=sys.stderr)
    return 0 if ok else 1


def cmd_param_list(args):
    """List the parameters of a node, like ``ros2 param list``."""
    from rcl_interfaces.srv import ListParameters
    from rclpy.parameter import parameter_value_to_python
    node = resolve_node(args.node, args.namespace)
    with Session(args.namespace) as s:
        result = call_service(s, ListParameters, f'{node}/list_parameters',
                              ListParameters.Request(), args.timeout, node).result
        names = sorted(result.names)
        values = get_parameters(s, node, names, args.timeout) if args.values else []
    for i, name in enumerate(names):
        if args.values:
            print(f'  {name}: {flow_yaml(parameter_value_to_python(values[i]))}')
        else:
            print(f'  {name}')
    return 0


def _status_report(s, latest, stale_after):
    """Lines for ``status`` from the latest messages, and what is missing."""
    now = time.monotonic()
    lines, missing = [], []
    for name in ('joint_states', 'joint_stiffness'):
        topic = resolve_topic(name, s.namespace)
        if name not in latest:
            why = 'no message yet' if s.node.count_publishers(topic) else 'no publisher'
            missing.append(f'{topic}: {why}')
        elif stale_after and now - latest[name][0] > stale_after:
            missing.append(f'{topic}: stale, last message {now - latest[name][0]:.1f} s ago')
    states = latest.get('joint_states', (0, None))[1]
    stiffness = list(latest['joint_stiffness'][1].data) if 'joint_stiffness' in latest else []
    names = list(states.name) if states else []
    if not names and stiffness:
        names = [f'joint[{i}]' for i in range(len(stiffness))]

    def col(values, i, fmt):
        return format(values[i], fmt) if i < len(values) else '-'
    if names:
        lines.append(f'{"joint":<10} {"q [rad]":>9} {"q [deg]":>8} {"dq [rad/s]":>10} '
                     f'{"tau_E [N m]":>11} {"K [N m/rad]":>11}')
    for i, name in enumerate(names):
        q = list(states.position) if states else []
        lines.append(
            f'{name:<10} {col(q, i, "+9.4f")} '
            f'{col([math.degrees(v) for v in q], i, "+8.2f")} '
            f'{col(list(states.velocity) if states else [], i, "+10.4f")} '
            f'{col(list(states.effort) if states else [], i, "+11.4f")} '
            f'{col(stiffness, i, "11.3f")}')
    if 'decoupler/status' in latest:
        status = latest['decoupler/status'][1]
        labels = ', '.join(d.label for d in status.layout.dim if d.label)
        lines.append(f'decoupler/status: {flow_yaml(list(status.data))}'
                     + (f'  (dims: {labels})' if labels else ''))
    return lines, missing


def cmd_status(args):
    """One line per joint: q, dq, tau_E (joint_states), K (joint_stiffness)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    streams = {'joint_states': JointState, 'joint_stiffness': Float64MultiArray,
               'decoupler/status': Float64MultiArray}
    try:
        with Session(args.namespace) as s:
            latest = {}
            qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
            for name, msg_class in streams.items():
                s.node.create_subscription(
                    msg_class, resolve_topic(name, args.namespace),
                    lambda m, n=name: latest.__setitem__(n, (time.monotonic(), m)), qos)

            def complete():
                status = resolve_topic('decoupler/status', args.namespace)
                wanted = ['joint_states', 'joint_stiffness']
                if s.node.count_publishers(status):
                    wanted.append('decoupler/status')
                return all(n in latest for n in wanted)
            s.spin_until(complete, args.timeout)
            while True:
                lines, missing = _status_report(s, latest, args.watch and 3 * args.period)
                if args.watch and sys.stdout.isatty():
                    print('\x1b[H\x1b[2J', end='')
                print('\n'.join(lines + [f'missing: {m}' for m in missing]), flush=True)
                if missing and not args.watch:
                    print(s.not_running_hint(), file=sys.stderr)
                    return 1
                if not args.watch:
                    return 0
                s.spin_for(args.period)
                if not sys.stdout.isatty():
                    print('---')
    except KeyboardInterrupt:
        return 0 if args.watch else 130


def cmd_topics(args):
    """List topics with their types, like ``ros2 topic list -t``."""
    with Session(args.namespace) as s:
        _, topics = settle_graph(s, lambda: (s.node_names(), sorted(
            (n, tuple(t)) for n, t in s.node.get_topic_names_and_types())), args.timeout)
        others = s.node_names()
    if not others:
        print(f'no node found within {args.timeout} s (ROS_DOMAIN_ID='
              f'{os.environ.get("ROS_DOMAIN_ID", "0")})', file=sys.stderr)
        return 1
    for name, types in topics:
        print(f'{name} [{", ".join(types)}]')
    return 0


def cmd_nodes(args):
    """List nodes, like ``ros2 node list`` (hidden '_' nodes with --all)."""
    with Session(args.namespace) as s:
        names = settle_graph(s, s.node_names, args.timeout)
    shown = [n for n in names if args.all or not n.rpartition('/')[2].startswith('_')]
    for name in shown:
        print(name)
    if not names:
        print(f'no node found within {args.timeout} s (ROS_DOMAIN_ID='
              f'{os.environ.get("ROS_DOMAIN_ID", "0")})', file=sys.stderr)
        return 1
    return 0


# --- argument parsing -------------------------------------------------------------

def _count(text):
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError('must be >= 0')
    return value


def _seconds(text):
    value = float(text)
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError('must be a positive number of seconds')
    return value


def build_parser():
    parser = argparse.ArgumentParser(
        prog='vsa_arm', formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Command the vsa_arm suite and look at it, without the ros2 CLI.',
        epilog='examples:\n'
               '  vsa_arm setpoint shoulder=0.5 elbow=0.2\n'
               '  vsa_arm stiffness shoulder=6.0\n'
               '  vsa_arm status --watch\n'
               '  vsa_arm echo joint_states --once\n'
               '  vsa_arm pub external_torque std_msgs/msg/Float64MultiArray '
               "'{data: [0.5, 0.0]}'\n"
               '  vsa_arm param set decoupler gravity_compensation false\n\n'
               'ROS_DOMAIN_ID is honoured; discovery is localhost-only unless\n'
               'ROS_AUTOMATIC_DISCOVERY_RANGE is set. Exit codes: 0 ok, 1 refused/timeout,\n'
               '2 usage, 130 interrupted.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')

    def command(name, func, help, examples, parent=sub, timeout=TIMEOUT):
        p = parent.add_parser(name, help=help, description=help,
                              formatter_class=argparse.RawDescriptionHelpFormatter,
                              epilog='examples:\n' + '\n'.join('  ' + e for e in examples))
        p.set_defaults(func=func, parser=p)
        p.add_argument('-n', '--namespace', default='/vsa_arm',
                       help='namespace of relative topic and node names (default: %(default)s)')
        p.add_argument('-t', '--timeout', type=_seconds, default=timeout,
                       help='seconds to wait for discovery, services and acknowledgements'
                            + (f' (default: {timeout})' if timeout else
                               '; and for the messages (default: wait until Ctrl-C)'))
        return p

    p = command('echo', cmd_echo, 'print messages of a topic like ros2 topic echo',
                ['vsa_arm echo joint_states --once',
                 'vsa_arm echo joint_stiffness --count 5',
                 'vsa_arm echo /vsa_arm/joint_states --field position',
                 'vsa_arm echo motor_command --type sensor_msgs/msg/JointState'],
                timeout=None)
    p.add_argument('topic', help='topic name, relative to the namespace or absolute')
    p.add_argument('message_type', nargs='?', help='message type (same as --type)')
    p.add_argument('--type', help='message type, e.g. sensor_msgs/msg/JointState '
                                  '(default: discovered from the graph)')
    p.add_argument('--once', action='store_true', help='print one message and exit')
    p.add_argument('--count', type=_count, metavar='N', help='print N messages and exit')
    p.add_argument('--field', help="print only this field, e.g. 'position' or 'header.stamp'")
    p.add_argument('--truncate-length', '-l', type=_count, default=128, metavar='N',
                   help='truncate arrays and strings to this length (default: %(default)s)')
    p.add_argument('--full-length', '-f', action='store_true', help='never truncate')

    p = command('pub', cmd_pub, 'publish one message, like ros2 topic pub --once',
                ["vsa_arm pub external_torque std_msgs/msg/Float64MultiArray "
                 "'{data: [0.5, 0.0]}'",
                 "vsa_arm pub joint_setpoint sensor_msgs/msg/JointState "
                 "'{name: [shoulder], position: [0.3]}'"])
    p.add_argument('topic', help='topic name, relative to the namespace or absolute')
    p.add_argument('type', help='message type, e.g. std_msgs/msg/Float64MultiArray')
    p.add_argument('values', nargs='?', default='{}',
                   help="message fields as YAML (default: '{}')")
    p.add_argument('--wait-subscribers', type=_count, default=1, metavar='N',
                   help='wait for N matched subscribers before publishing (default: 1)')

    p = command('setpoint', cmd_setpoint,
                'send a joint position setpoint q_d [rad] on joint_setpoint',
                ['vsa_arm setpoint shoulder=0.5 elbow=0.2', 'vsa_arm setpoint elbow=-0.3'])
    p.add_argument('joints', nargs='*', metavar='JOINT=RAD')

    p = command('stiffness', cmd_stiffness,
                'set the joint stiffness K_d [N m/rad] (decoupler <joint>.stiffness)',
                ['vsa_arm stiffness shoulder=6.0', 'vsa_arm stiffness shoulder=6.0 elbow=4.0'])
    p.add_argument('joints', nargs='*', metavar='JOINT=N_M_PER_RAD')

    param = sub.add_parser('param', help='get, set or list node parameters like ros2 param',
                           description='get, set or list node parameters like ros2 param')
    param.set_defaults(parser=param)
    psub = param.add_subparsers(dest='param_command', metavar='ACTION')
    p = command('get', cmd_param_get, 'print a parameter',
                ['vsa_arm param get decoupler shoulder.stiffness',
                 'vsa_arm param get shoulder_m1_pid gains.p --hide-type'], psub)
    p.add_argument('node', help="node name, relative (e.g. 'decoupler') or absolute")
    p.add_argument('name', help='parameter name')
    p.add_argument('--hide-type', action='store_true', help='print only the value')
    p = command('set', cmd_param_set, 'set a parameter (VALUE is YAML: 1.0, true, [1, 2])',
                ['vsa_arm param set decoupler shoulder.stiffness 6.0',
                 'vsa_arm param set decoupler gravity_compensation false'], psub)
    p.add_argument('node', help="node name, relative (e.g. 'decoupler') or absolute")
    p.add_argument('name', help='parameter name')
    p.add_argument('value', help='new value, parsed as YAML like ros2 param set')
    p = command('list', cmd_param_list, 'list the parameters of a node',
                ['vsa_arm param list decoupler', 'vsa_arm param list joint_sim --values'], psub)
    p.add_argument('node', help="node name, relative (e.g. 'decoupler') or absolute")
    p.add_argument('--values', action='store_true', help='also print the values')

    p = command('status', cmd_status, 'one line per joint: q, dq, tau_E and K',
                ['vsa_arm status', 'vsa_arm status --watch --period 0.2'])
    p.add_argument('--watch', action='store_true', help='refresh until Ctrl-C')
    p.add_argument('--period', type=_seconds, default=0.5,
                   help='refresh period with --watch [s] (default: %(default)s)')

    command('topics', cmd_topics, 'list topics with their types', ['vsa_arm topics'])
    p = command('nodes', cmd_nodes, 'list nodes', ['vsa_arm nodes'])
    p.add_argument('-a', '--all', action='store_true', help="also hidden nodes ('_' names)")
    return parser


def main(argv=None):
    """Entry point of the ``vsa_arm`` console script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help (0) or a usage error (2)
        return e.code if isinstance(e.code, int) else 2
    if not hasattr(args, 'func'):
        getattr(args, 'parser', parser).print_help(sys.stderr)
        return 2
    default_discovery_range()
    try:
        return args.func(args)
    except CliError as e:
        if e.code == 2:
            args.parser.print_usage(sys.stderr)
        print(f'{args.parser.prog}: error: {e}', file=sys.stderr)
        return e.code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `vsa_arm echo joint_states | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == '__main__':
    sys.exit(main())
