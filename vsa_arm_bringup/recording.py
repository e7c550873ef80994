"""Record the suite's topics into a rosbag2 directory, with the ``rosbags`` library.

rosbag2 (``ros2 bag record``) is not on PyPI; rosbags writes the same
format: a directory with ``metadata.yaml`` and one MCAP file (the Jazzy
default storage; ``storage='sqlite3'`` writes a .db3), readable by ``ros2
bag info/play``, Foxglove and rosbags itself.

* ``BagWriter``: the bag. ``write(topic, type, stamp_ns, cdr_bytes)`` only
  queues; one writer thread does the writing, so a signal handler that
  raises in the main thread (Ctrl-C, SIGTERM in the launcher and the CLI)
  can never interrupt a half-written record. ``close()`` drains the queue
  and writes the index and metadata.yaml: every message written before it
  is in the bag.
* ``BagRecorder``: subscribes (raw, no deserialization) to the topics of the
  ROS graph on a node the caller spins, and writes each message with the
  node clock's receive time (simulated time on a node with use_sim_time), as
  rosbag2 does. ``topics=None`` records every topic the graph shows,
  rediscovered every ``discover_period`` s; ``exclude`` leaves some out.
  A topic is recorded from when this node has discovered its publisher: DDS
  discovers each pair of processes on its own, in up to a few seconds (Fast
  DDS announces a participant every 3 s), so one process's topics can start
  seconds after another's. ``on_subscribed(topics, seconds)`` hears of each
  batch of new subscriptions and how long after the start they came, so a
  caller can say so (rosbag2 logs each subscription for the same reason).
  ``close()`` takes every message waiting in the subscriptions, without
  spinning, before it closes the bag. ``lost`` counts per topic what DDS
  reports lost to its subscription (reliable, but a writer resends only what
  its history still holds, 10 samples in the suite: 20 ms at 500 Hz, less
  than a loaded machine can hold up the recorder); ``summary()`` says so.
* ``float_array_cdr``: a std_msgs/Float64MultiArray serialized without
  rclpy, for recordings of headless runs.

QoS: a topic is subscribed reliable (keep last ``depth``) when every
publisher offers reliable, else best effort, like ``ros2 bag record``.
"""

import fnmatch
import queue
import struct
import threading
import time

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
DEPTH = 1000                 # samples a recording subscription buffers
DISCOVER_PERIOD = 0.5        # s between looks for new topics
# Left out by default: 1 kHz diagnostics that are only published while subscribed
# (each costs its node a message per cycle): the PIDs' terms, joint_sim's status.
DEFAULT_EXCLUDE = ('*/pid_state', '*/joint_sim/status')
# The suite's inputs (relative to its namespace), subscribed from the start: their
# publishers may live a moment only (a vsa_arm command), shorter than a discovery look.
SUITE_INPUTS = {'joint_setpoint': 'sensor_msgs/msg/JointState',
                'stiffness_setpoint': 'std_msgs/msg/Float64MultiArray',
                'external_torque': 'std_msgs/msg/Float64MultiArray',
                'payload': 'std_msgs/msg/Float64MultiArray'}


def suite_inputs(namespace) -> dict:
    """{full topic: type} of SUITE_INPUTS in ``namespace`` (resolved as a node would)."""
    from .names import resolve_topic
    return {resolve_topic(topic, namespace): msgtype for topic, msgtype in SUITE_INPUTS.items()}


_STOP = object()


def typestore():
    """The rosbags type store of ROS 2 Jazzy (message definitions for the bag)."""
    return get_typestore(Stores.ROS2_JAZZY)


class BagWriter:
    """A rosbag2 directory being written by a background thread (see the module doc)."""

    def __init__(self, path, storage='mcap', types=None):
        self.path = path
        self.types = types or typestore()
        # Created here (a bag that exists already is refused at once), opened, written
        # and closed in the writer thread (sqlite3 objects belong to one thread).
        self._writer = Writer(path, version=Writer.VERSION_LATEST,
                              storage_plugin=STORAGES[storage])
        self._connections = {}
        self._queue = queue.SimpleQueue()
        self.skipped = {}                    # topic -> why it is not in the bag
        self.error = None
        self.counts = {}                     # topic -> messages written
        self.closed = False
        opened = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(opened,), name='bag-writer',
                                        daemon=True)
        self._thread.start()
        opened.wait()
        if self.error is not None:
            self._thread.join()
            raise self.error

    def write(self, topic, msgtype, stamp_ns, data):
        """Queue one serialized (CDR) message of type ``msgtype`` ('pkg/msg/Name')."""
        self._queue.put((topic, msgtype, int(stamp_ns), bytes(data)))

    def _connection(self, topic, msgtype):
        key = (topic, msgtype)
        conn = self._connections.get(key, False)
        if conn is False:
            conn = None
            if msgtype in self.types.fielddefs:
                conn = self._writer.add_connection(topic, msgtype, typestore=self.types)
            else:
                self.skipped[topic] = f'type {msgtype} has no definition in the type store'
            self._connections[key] = conn
        return conn

    def _run(self, opened):
        try:
            self._writer.open()
        except Exception as e:  # noqa: BLE001 - raised by the constructor
            self.error = e
            opened.set()
            return
        opened.set()
        while True:
            item = self._queue.get()
            if item is _STOP:
                try:
                    self._writer.close()
                except Exception as e:  # noqa: BLE001 - raised by close()
                    self.error = self.error or e
                return
            topic, msgtype, stamp, data = item
            try:
                conn = self._connection(topic, msgtype)
                if conn is not None:
                    self._writer.write(conn, stamp, data)
                    self.counts[topic] = self.counts.get(topic, 0) + 1
            except Exception as e:  # noqa: BLE001 - keep the thread; close() reports it
                self.error = self.error or e

    def close(self):
        """Write what is queued, then the index and metadata.yaml (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self._queue.put(_STOP)
        self._thread.join()
        if self.error is not None:
            raise RuntimeError(f'{self.path}: a message could not be written: {self.error}')

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class BagRecorder:
    """Record topics seen from ``node`` into a BagWriter (or only hand them to
    ``on_message(topic, raw, stamp_ns)``: ``path=None``).

    topics: full names, or None for every topic in the graph (minus
    ``exclude`` fnmatch patterns). The caller spins the node; ``close()``
    takes what is waiting in the subscriptions, then closes the bag.
    on_subscribed(topics, seconds): called from ``discover`` with the topics
    it has just subscribed to and the time since the recorder started [s].
    inputs: {full topic: type} subscribed at once, before any publisher is seen
    (reliable, as the suite's clients publish), so a publisher that lives a moment
    (a CLI command) is recorded too; a recorded topic among them only. Once
    publishers show, such a subscription takes their QoS as any other does (best
    effort unless all of them are reliable).
    """

    def __init__(self, node, path=None, topics=None, exclude=DEFAULT_EXCLUDE, storage='mcap',
                 depth=DEPTH, on_message=None, discover_period=DISCOVER_PERIOD,
                 on_subscribed=None, inputs=None):
        self.node = node
        self.writer = BagWriter(path, storage) if path is not None else None
        self.wanted = None if topics is None else set(topics)
        self.exclude = tuple(exclude)
        self.depth = depth
        self.on_message = on_message
        self.on_subscribed = on_subscribed
        self.started = time.monotonic()
        self.subscriptions = {}              # topic -> (subscription, type name)
        self.lost = {}                       # topic -> messages DDS reported lost
        ready = [topic for topic, msgtype in (inputs or {}).items()
                 if self._recorded(topic) and self._subscribe(topic, msgtype)]
        self._unmatched = set(ready)         # subscribed before any publisher was seen
        if ready and on_subscribed is not None:
            on_subscribed(ready, 0.0)
        self.discover()
        self._timer = node.create_timer(discover_period, self.discover) \
            if discover_period else None

    def _recorded(self, topic):
        if self.wanted is not None:
            return topic in self.wanted
        return not any(fnmatch.fnmatch(topic, p) for p in self.exclude)

    def discover(self):
        """Subscribe to the recorded topics that have appeared since the last look."""
        from .ros_client import matching_qos
        new = []
        for topic in list(self._unmatched):  # publishers seen: take their QoS, as below
            infos = self.node.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            self._unmatched.discard(topic)
            want = matching_qos(infos, self.depth)
            sub, msgtype = self.subscriptions[topic]
            if sub.qos_profile.reliability != want.reliability:   # e.g. best-effort ones
                self.node.destroy_subscription(sub)
                self._subscribe(topic, msgtype, want)
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subscriptions or not self._recorded(topic) or len(types) != 1:
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            if infos and self._subscribe(topic, types[0], matching_qos(infos, self.depth)):
                new.append(topic)
        if new and self.on_subscribed is not None:
            self.on_subscribed(new, time.monotonic() - self.started)

    def _subscribe(self, topic, msgtype, qos=None):
        """Record ``topic`` of ``msgtype`` from now on (``qos`` None: reliable, volatile);
        False for a type unknown here."""
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.qos import QoSProfile
        from vsa_arm_control.ros_common import clock_ns

        from .messages import message_class
        try:
            cls = message_class(msgtype)
        except ValueError:
            return False
        clock = self.node.get_clock()

        def callback(raw):
            stamp = clock_ns(clock)
            if self.writer is not None:
                self.writer.write(topic, msgtype, stamp, raw)
            if self.on_message is not None:
                self.on_message(topic, raw, stamp)

        def lost(info):
            self.lost[topic] = info.total_count
        sub = self.node.create_subscription(
            cls, topic, callback, qos or QoSProfile(depth=self.depth), raw=True,
            event_callbacks=SubscriptionEventCallbacks(message_lost=lost))
        self.subscriptions[topic] = (sub, msgtype)
        return True

    def take_waiting(self):
        """Record what waits in the subscriptions now, without the executor (a spin
        runs one subscription's event, a backlog of a dozen 500 Hz topics is hundreds
        of them); at most ``depth`` per subscription, so what keeps arriving cannot
        hold it up. Returns how many it took."""
        taken = 0
        for sub, _ in self.subscriptions.values():
            for _ in range(self.depth):
                with sub.handle:
                    message = sub.handle.take_message(sub.msg_type, sub.raw)
                if message is None:
                    break
                sub.callback(message[0])
                taken += 1
        return taken

    def summary(self, nodes=()):
        """'DIR: N messages on M topics' of the bag, naming those of ``nodes`` (full
        node names) that this node does not see: a process it has not discovered
        has none of its topics in the bag."""
        counts = self.writer.counts
        text = f'{self.writer.path}: {sum(counts.values())} messages on {len(counts)} topics'
        seen = {f'{ns.rstrip("/")}/{name}'
                for name, ns in self.node.get_node_names_and_namespaces()}
        missing = [n for n in nodes if n not in seen]
        if missing:
            text += f'; not discovered, so not recorded: {", ".join(missing)}'
        if self.lost:
            text += '; lost by DDS: ' + ', '.join(f'{t} {n}' for t, n in sorted(self.lost.items()))
        return text

    def close(self):
        """Stop recording: record what has arrived (``take_waiting``), destroy the
        subscriptions, close the bag."""
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None
        self.take_waiting()
        for sub, _ in self.subscriptions.values():
            self.node.destroy_subscription(sub)
        self.subscriptions = {}
        if self.writer is not None:
            self.writer.close()


# --- CDR of std_msgs/Float64MultiArray without rclpy -------------------------------

def float_array_cdr(values, dims=()):
    """Serialized std_msgs/Float64MultiArray (plain CDR, little endian).

    dims: (label, size, stride) per MultiArrayDimension; data_offset 0.
    """
    out = bytearray(b'\x00\x01\x00\x00')
    off = 0                                   # alignment counts after the header

    def put(fmt, align, *args):
        nonlocal off
        pad = -off % align
        out.extend(b'\x00' * pad)
        packed = struct.pack('<' + fmt, *args)
        out.extend(packed)
        off += pad + len(packed)

    put('I', 4, len(dims))
    for label, size, stride in dims:
        raw = label.encode('utf-8') + b'\x00'
        put('I', 4, len(raw))
        put(f'{len(raw)}s', 1, raw)
        put('II', 4, int(size), int(stride))
    put('I', 4, 0)                            # data_offset
    values = [float(v) for v in values]
    put('I', 4, len(values))
    if values:
        put(f'{len(values)}d', 8, *values)
    return bytes(out)
