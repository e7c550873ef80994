"""ros_common.PolledInputs and latest_value_qos, on both executors.

Pins: the executor never runs a polled subscription's callback; take_polled
runs it once per waiting message, oldest first, and returns how many (0 when
nothing waits); the subscription stays on the node (the graph sees it, and
destroy_subscription / destroy_node remove it); ordinary subscriptions of the
same node are still dispatched; a latest_value_qos subscriber matches both a
reliable and a best-effort publisher; depth 1 keeps only the newest sample; a
poll takes at most the history's depth, even when more arrive meanwhile.
"""

import contextlib

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
import pytest

from vsa_arm_control.ros_common import PolledInputs, float_array, latest_value_qos
from vsa_arm_bringup.testing import RosHarness

EXECUTORS = ['events', 'single']


class Reader(PolledInputs, Node):
    """One polled and one ordinary subscription, recording what their callbacks get."""

    def __init__(self, context=None, depth=10):
        super().__init__('reader', namespace='/polled', context=context)
        self.polled_data = []
        self.pushed_data = []
        self.polled = self.create_polled_subscription(
            Float64MultiArray, 'polled', lambda m: self.polled_data.append(list(m.data)),
            latest_value_qos(depth))
        self.pushed = self.create_subscription(
            Float64MultiArray, 'pushed', lambda m: self.pushed_data.append(list(m.data)), 10)


def publish_and_wait_for_delivery(ros, probe, pub, values, echo):
    """Publish each value; wait until the probe's own subscription has them all
    (the same writer has then delivered to the reader too)."""
    before = len(echo)
    for v in values:
        pub.publish(float_array([v]))
    assert ros.spin_until(lambda: len(echo) >= before + len(values))


@pytest.fixture(params=EXECUTORS)
def rig(request):
    with RosHarness(executor_kind=request.param) as ros:
        reader = ros.add(Reader)
        probe = ros.probe(namespace='/polled')
        pub = probe.publisher('polled', Float64MultiArray)
        echo = probe.listen('polled', Float64MultiArray)
        ros.wait_for_subscribers(pub, count=2)
        yield ros, reader, probe, pub, echo


def test_the_executor_never_runs_a_polled_callback_take_polled_does(rig):
    ros, reader, probe, pub, echo = rig
    assert reader.take_polled(reader.polled) == 0
    publish_and_wait_for_delivery(ros, probe, pub, [1.0, 2.0, 3.0], echo)
    ros.spin_for(0.2)
    assert reader.polled_data == []
    assert reader.take_polled(reader.polled) == 3
    assert reader.polled_data == [[1.0], [2.0], [3.0]]
    assert reader.take_polled(reader.polled) == 0


def test_ordinary_subscriptions_of_the_node_are_still_dispatched(rig):
    ros, reader, probe, _pub, _echo = rig
    pushed = probe.publisher('pushed', Float64MultiArray)
    ros.wait_for_subscribers(pushed)
    pushed.publish(float_array([7.0]))
    assert ros.spin_until(lambda: reader.pushed_data == [[7.0]])
    assert reader.polled not in list(reader.subscriptions)
    assert reader.pushed in list(reader.subscriptions)


def test_the_polled_subscription_is_on_the_node_and_destroy_subscription_removes_it(rig):
    ros, reader, probe, pub, _echo = rig
    topics = probe.get_subscriber_names_and_types_by_node('reader', '/polled')
    assert ('/polled/polled', ['std_msgs/msg/Float64MultiArray']) in topics
    assert list(reader.polled_subscriptions) == [reader.polled]
    assert reader.destroy_subscription(reader.polled)
    assert list(reader.polled_subscriptions) == []
    assert ros.spin_until(lambda: pub.get_subscription_count() == 1)   # the probe's only


def test_destroy_node_destroys_the_polled_subscription(rig):
    ros, reader, _probe, pub, _echo = rig
    ros.executor.remove_node(reader)
    ros.nodes.remove(reader)
    reader.destroy_node()
    assert ros.spin_until(lambda: pub.get_subscription_count() == 1)   # the probe's only


@pytest.mark.parametrize('reliability', [ReliabilityPolicy.RELIABLE,
                                         ReliabilityPolicy.BEST_EFFORT])
def test_latest_value_qos_matches_reliable_and_best_effort_publishers(reliability):
    with RosHarness() as ros:
        reader = ros.add(Reader)
        probe = ros.probe(namespace='/polled')
        pub = probe.create_publisher(Float64MultiArray, 'polled',
                                     QoSProfile(depth=10, reliability=reliability))
        ros.wait_for_subscribers(pub)
        pub.publish(float_array([5.0]))
        assert ros.spin_until(lambda: reader.take_polled(reader.polled)) == 1
        assert reader.polled_data == [[5.0]]


@contextlib.contextmanager
def depth_one_rig():
    """(ros, reader with a depth-1 polled input, probe, its publisher, its echo), matched."""
    with RosHarness() as ros:
        reader = ros.add(Reader, depth=1)
        probe = ros.probe(namespace='/polled')
        pub = probe.publisher('polled', Float64MultiArray)
        echo = probe.listen('polled', Float64MultiArray)
        ros.wait_for_subscribers(pub, count=2)
        yield ros, reader, probe, pub, echo


def test_depth_one_keeps_only_the_newest_sample():
    with depth_one_rig() as (ros, reader, probe, pub, echo):
        publish_and_wait_for_delivery(ros, probe, pub, [1.0, 2.0, 3.0], echo)
        assert reader.take_polled(reader.polled) == 1
        assert reader.polled_data == [[3.0]]


def test_a_poll_takes_at_most_the_depth_even_when_more_arrive_meanwhile():
    """A depth-1 input costs one take per poll: a sample that arrives while its
    callback runs waits for the next poll (an unbounded loop would take it too)."""
    with depth_one_rig() as (ros, reader, probe, pub, echo):
        publish_and_wait_for_delivery(ros, probe, pub, [1.0], echo)
        arrived = []

        def on_sample(msg):        # each sample taken brings the next one in (three at most)
            reader.polled_data.append(list(msg.data))
            if len(arrived) < 3:
                publish_and_wait_for_delivery(ros, probe, pub, [msg.data[0] + 1.0], echo)
                arrived.append(msg.data[0] + 1.0)
        reader.polled.callback = on_sample
        assert reader.take_polled(reader.polled) == 1
        assert reader.polled_data == [[1.0]] and arrived == [2.0]
        assert reader.take_polled(reader.polled) == 1
        assert reader.polled_data == [[1.0], [2.0]]
