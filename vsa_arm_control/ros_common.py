"""rclpy glue shared by the vsa_arm nodes: executor, main(), parameters, messages.

Only conversion and wiring lives here; the physics and control are in the pure
modules (model, decoupler, pid, vsa_arm_sim.plant).
"""

import contextlib
import gc
import math
import os
import signal

import rclpy
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .model import MODEL_SCHEMA, ArmParams, arm_params_from
from .ros_parameters import declare_schema
from .wire import JointStateData, UnsupportedEncapsulation, decode_joint_state

EXECUTOR_ENV = 'VSA_ARM_EXECUTOR'
TEARDOWN_BOUND_S = 10       # a process's ROS teardown longer than this is ended (SIGALRM)

# --- executors and main() ----------------------------------------------------


def make_executor(context=None, kind=None):
    """The executor the suite runs on.

    EventsExecutor by default (much cheaper per callback than the
    SingleThreadedExecutor on this rclpy); ``VSA_ARM_EXECUTOR=single`` or a
    missing rclpy.experimental falls back. Never the MultiThreadedExecutor
    (rclpy#1452: it collapses to ~15 Hz with a timer plus a subscription).
    """
    kind = kind or os.environ.get(EXECUTOR_ENV, 'events')
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor(context=context)
        except ImportError:
            pass
    elif kind != 'single':
        raise ValueError(f'{EXECUTOR_ENV} must be "events" or "single", got {kind!r}')
    return SingleThreadedExecutor(context=context)


def freeze_startup_heap():
    """Collect once, then move every object the process holds into the garbage
    collector's permanent generation (gc.freeze): the modules, nodes and compiled
    kernels built at start are never walked again. Otherwise each full collection
    walks all of them with the GIL held, stalling every thread of the process (a
    bus cycle, a 500 Hz loop) for tens of ms, for far longer on a busy host."""
    gc.collect()
    gc.freeze()


def spin_nodes(node_factories, args=None, executor_kind=None):
    """Init rclpy, create the nodes, spin until SIGINT/SIGTERM, always shut down.

    Each factory is called as ``factory(context=...)`` (a Node subclass works).
    The signal handlers only raise a flag that the spin loop checks between
    callbacks, so no callback is cut short by a shut-down context. Once the nodes
    are built, what the process holds is frozen out of the cyclic garbage
    collector (``freeze_startup_heap``).

    On the way out each node that holds something outside ROS lets go of it
    first (``release_hardware``: the hardware bridge quick-stops its drives), then
    ROS is torn down under ``bounded_teardown``: a teardown that hangs in rcl
    or Fast DDS ends, and the drives were stopped before it started.
    """
    stop = []

    def request_stop(signum, _frame):
        stop.append(signum)
        if len(stop) > 1:   # a second signal: something blocks, stop now
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    context = rclpy.get_default_context()

    def on_shutdown():
        stop.append('context shut down')
    # The loop checks this flag, not context.ok() (a lock and a call per event,
    # thousands of events a second). The context keeps a weak reference.
    context.on_shutdown(on_shutdown)
    nodes = []
    executor = None
    try:
        nodes = [factory(context=context) for factory in node_factories]
        executor = make_executor(context, executor_kind)
        for node in nodes:
            executor.add_node(node)
        freeze_startup_heap()
        # A bounded spin_once loop, not executor.spin(): this rclpy's
        # EventsExecutor.spin() runs no callbacks in a console-script process and
        # ignores signals, while spin_once() runs at full rate.
        while not stop:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        with bounded_teardown():
            signal.signal(signal.SIGINT, signal.SIG_IGN)   # a quick stop is not cut short
            release_hardware(nodes)
            signal.signal(signal.SIGINT, request_stop)
            if executor is not None:
                executor.shutdown()
            for node in nodes:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
            # The nodes go while the interpreter still runs: frozen, they would outlive
            # the extension modules (nanobind then reports ruckig's objects leaked).
            nodes.clear()
            executor = node = None
            gc.unfreeze()
            gc.collect()


def release_hardware(nodes):
    """Call ``release_hardware()`` on each node that has one, before any ROS teardown: a node
    that holds hardware (the hardware bridge: drives quick-stopped, bus closed) lets go
    of it in Python, under the bus's own timeouts, before rcl's teardown can hang. Each
    one runs even if an earlier one raised (logged)."""
    for node in nodes:
        release = getattr(node, 'release_hardware', None)
        if release is None:
            continue
        try:
            release()
        except Exception as exc:  # noqa: BLE001 - the others must still let go
            node.get_logger().error(f'release_hardware failed: {exc!r}')


@contextlib.contextmanager
def bounded_teardown(interrupt=False):
    """A block of ROS teardown that cannot leave a hung process behind.

    rcl and Fast DDS tear down in native code, where no Python signal handler
    runs, and Fast DDS 2.14 can deadlock there (destroy_node spinning in
    DomainParticipant::set_listener while its discovery thread waits for a
    lock). Inside the block a SIGTERM (a launcher's second step, or its death)
    ends the process at once, and so does a SIGINT with ``interrupt`` (a
    launcher: Ctrl-C again); a block still running after TEARDOWN_BOUND_S [s]
    ends it by SIGALRM. The handlers before it are back after it; an alarm set
    before it is cancelled.
    """
    ended_by_kernel = (signal.SIGTERM, signal.SIGALRM) + ((signal.SIGINT,) if interrupt else ())
    before = {signum: signal.signal(signum, signal.SIG_DFL) for signum in ended_by_kernel}
    signal.alarm(TEARDOWN_BOUND_S)
    try:
        yield
    finally:
        signal.alarm(0)
        for signum, handler in before.items():
            if handler is not None:        # None: not set from Python, nothing to restore
                signal.signal(signum, handler)


# --- parameters --------------------------------------------------------------

def descriptor(description, *, read_only=False, low=None, high=None, additional=None):
    """ParameterDescriptor with an optional floating-point range."""
    d = ParameterDescriptor(description=description, read_only=read_only)
    if additional:
        d.additional_constraints = additional
    if low is not None and high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high))]
    return d


def declare_model_parameters(node, prefix='model.') -> ArmParams:
    """Declare the arm model as read-only ``model.*`` parameters; return it validated."""
    return arm_params_from(declare_schema(node, MODEL_SCHEMA.prefixed(prefix)), prefix)


def on_own_parameters(node, owns, validate, apply):
    """Wire the on-set/post-set pair for the parameters ``owns(name)`` accepts.

    ``validate(changes) -> reason or None`` judges only our own parameters,
    given {name: value} of what is being set; ``apply(changes)`` runs after
    a successful set.
    """
    def on_set(parameters):
        result = SetParametersResult(successful=True)
        changes = {p.name: p.value for p in parameters if owns(p.name)}
        if changes:
            reason = validate(changes)
            if reason:
                result.successful = False
                result.reason = reason
        return result

    def post_set(parameters):
        changes = {p.name: p.value for p in parameters if owns(p.name)}
        if changes:
            apply(changes)

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)


# --- subscriptions -------------------------------------------------------------

def latest_value_qos(depth=1) -> QoSProfile:
    """QoS of the loop's own high-rate inputs (states, setpoints, commands): best
    effort, keep last ``depth``.

    A best-effort reader matches reliable and best-effort writers alike, so every
    publisher stays RELIABLE (default-QoS subscribers, tests and ``ros2 topic
    echo`` match it). A reliable reader would answer each sample with an
    ACKNACK: Fast DDS piggybacks a HEARTBEAT on every sample once the writer's
    history is full, which it always is at steady state. That is a second
    message per sample and reader, to protect a sample that is stale before a
    resend could arrive (figures: docs/benchmarks.md).
    """
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT)


class PolledInputs:
    """Node mixin (``class MyNode(PolledInputs, Node)``): subscriptions whose
    callback the node runs itself when it needs the input, not the executor
    on each message.

    For latest-value inputs that a timer or another callback consumes: the
    executor's dispatch of a message costs far more than the callback's work
    (rclpy's EventsExecutor looks up eight attributes, takes, calls; the
    thread wakes for it), while ``take_polled`` takes what is waiting at the
    moment of use, cheaply when nothing is. The subscription stays on the
    node (the graph and ``destroy_node`` see it); only ``Node.subscriptions``,
    which every rclpy executor reads, leaves it out.
    """

    def __init__(self, *args, **kwargs):
        self._polled = set()
        self._polled_depth = {}      # subscription -> its keep-last depth (None: keep all)
        super().__init__(*args, **kwargs)

    @property
    def subscriptions(self):
        return (s for s in super().subscriptions if s not in self._polled)

    @property
    def polled_subscriptions(self):
        return iter(tuple(self._polled))

    def create_polled_subscription(self, msg_type, topic, callback, qos, *, raw=False):
        """A subscription whose ``callback(msg)`` runs only in ``take_polled``.

        Create it in the constructor or in a callback of this node (the spin
        thread): the executor reads ``subscriptions`` on its next wake-up, by
        which time the new subscription is marked polled.
        """
        subscription = self.create_subscription(msg_type, topic, callback, qos, raw=raw)
        self._polled.add(subscription)
        qos = subscription.qos_profile
        self._polled_depth[subscription] = \
            qos.depth if qos.history == HistoryPolicy.KEEP_LAST and qos.depth > 0 else None
        return subscription

    def destroy_subscription(self, subscription):
        destroyed = super().destroy_subscription(subscription)
        self._polled.discard(subscription)
        self._polled_depth.pop(subscription, None)
        return destroyed

    def take_polled(self, subscription) -> int:
        """Run the callback on each message waiting, oldest first; return how many.

        A keep-last history of depth N holds at most N: after N the take
        stops without asking again (a depth-1 input costs one take, not a
        second one that finds nothing). An exception in the callback
        propagates to the caller (the work that wanted the input), as it
        would from the executor.
        """
        handle = subscription.handle
        most = self._polled_depth.get(subscription)
        count = 0
        while count != most:
            with handle:
                taken = handle.take_message(subscription.msg_type, subscription.raw)
            if taken is None:
                return count
            subscription.callback(taken[0])
            count += 1
        return count


# --- publishers ----------------------------------------------------------------

class Listeners:
    """How many subscriptions a publisher has, kept up to date by its matched event.

    For outputs published only while someone listens (diagnostics at the loop
    rate): reading ``count`` is free, get_subscription_count() is a call into rcl.
    """

    def __init__(self):
        self.count = 0

    def __call__(self, info):
        self.count = info.current_count


def on_demand_publisher(node, msg_type, topic, qos=10):
    """(publisher, Listeners) for a topic worth publishing only while subscribed."""
    listeners = Listeners()
    publisher = node.create_publisher(msg_type, topic, qos,
                                      event_callbacks=PublisherEventCallbacks(matched=listeners))
    return publisher, listeners


# --- messages ----------------------------------------------------------------

def joint_state(names, position=(), velocity=(), effort=(), stamp=None) -> JointState:
    """A JointState with plain float lists."""
    msg = JointState()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


def read_joint_state(raw: bytes) -> JointStateData:
    """The content of a JointState taken with ``raw=True`` (see vsa_arm_control.wire).

    Plain CDR is read by wire.decode_joint_state; any other encapsulation goes
    through rclpy. Raises ValueError for a malformed message.
    """
    try:
        return decode_joint_state(raw)
    except UnsupportedEncapsulation:
        try:
            msg = deserialize_message(raw, JointState)
        except Exception as exc:  # noqa: BLE001 - rclpy raises RMWError (a RuntimeError)
            raise ValueError(f'malformed message ({len(raw)} bytes): {exc}') from None
        return JointStateData(msg.header.stamp.sec, msg.header.stamp.nanosec,
                              msg.header.frame_id, tuple(msg.name), tuple(msg.position),
                              tuple(msg.velocity), tuple(msg.effort))


def read_float_array(raw: bytes):
    """The data of a serialized std_msgs/Float64MultiArray; ValueError when malformed."""
    try:
        return list(deserialize_message(raw, Float64MultiArray).data)
    except Exception as exc:  # noqa: BLE001 - rclpy raises RMWError (a RuntimeError)
        raise ValueError(f'malformed message ({len(raw)} bytes): {exc}') from None


def clock_ns(clock) -> int:
    """``clock.now().nanoseconds`` (ROS or sim time) without building an rclpy
    Time (a few times cheaper, and it is read in every loop callback)."""
    return clock.handle.get_now().nanoseconds


def stamp_parts(total_ns: int):
    """(sec, nanosec) of a time in integer nanoseconds (builtin_interfaces/Time)."""
    return divmod(int(total_ns), 1_000_000_000)


def float_array(values, label='') -> Float64MultiArray:
    """A 1-D Float64MultiArray; ``label`` names the dimension (e.g. 'joints')."""
    msg = Float64MultiArray()
    msg.data = [float(v) for v in values]
    if label:
        msg.layout.dim = [MultiArrayDimension(label=label, size=len(msg.data),
                                              stride=len(msg.data))]
    return msg


def named_values(names, values, known, field='position'):
    """Map a JointState field to {name: value} for names in ``known``.

    Raises ValueError naming the problem: length mismatch, unknown or repeated
    names, non-finite values.
    """
    names = list(names)
    values = list(values)
    if len(values) != len(names):
        raise ValueError(f'{field}: {len(values)} values for {len(names)} names')
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f'unknown names {unknown}; expected a subset of {list(known)}')
    if len(set(names)) != len(names):
        raise ValueError(f'repeated names in {names}')
    bad = [n for n, v in zip(names, values) if not math.isfinite(v)]
    if bad:
        raise ValueError(f'{field}: non-finite value for {bad}')
    return dict(zip(names, values))
