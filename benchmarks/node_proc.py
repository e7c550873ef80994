#!/usr/bin/env python3
"""Run benchmark nodes in one process with the suite's own spin loop.

    node_proc.py suite   [--ros-args ...]          # the whole suite (launch.suite())
    node_proc.py pid MOTOR [--ros-args ...]         # one motor_pid
    node_proc.py decoupler [--ros-args ...]
    node_proc.py joint_sim --timing FILE [--ros-args ...]   # + time spent stepping
    node_proc.py relay IN OUT SUB_DEPTH PUB_DEPTH [raw] [best_effort] [--ros-args ...]
                                                    # bare rclpy relay
    node_proc.py chain N     # N relays in one process: chain/in -> chain/hop1 ... -> chain/out

Every mode spins through vsa_arm_control.ros_common.spin_nodes (the executor
of VSA_ARM_EXECUTOR, the bounded spin_once loop, SIGINT/SIGTERM handling), so
a node here runs exactly as its console script would. The relay is the
baseline of the latency benchmarks: a minimal Node that republishes each
JointState it receives, nothing else; with ``raw`` it takes and republishes
the serialized bytes (no message objects: the floor of rclpy itself); with
``best_effort`` it subscribes as the suite's loop inputs do
(ros_common.latest_value_qos).
"""

import json
import sys
import time

from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from vsa_arm_control.config import NAMESPACE
from vsa_arm_bringup.suite import NodeSpec, suite
from vsa_arm_control.ros_common import latest_value_qos, spin_nodes


class Relay(Node):
    """Bare rclpy relay: JointState in, the same message out (raw: the same bytes)."""

    def __init__(self, topic_in, topic_out, sub_depth, pub_depth, *, context=None,
                 name='relay', raw=False, best_effort=False):
        super().__init__(name, namespace=NAMESPACE, context=context)
        self.pub = self.create_publisher(JointState, topic_out, QoSProfile(depth=pub_depth))
        sub_qos = latest_value_qos(sub_depth) if best_effort else QoSProfile(depth=sub_depth)
        self.create_subscription(JointState, topic_in, self.pub.publish, sub_qos, raw=raw)


def spec_factory(spec):
    return lambda context: spec.create(context, NAMESPACE)


def main(argv):
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    argv = argv[:len(argv) - len(ros_args)]
    mode, rest = argv[0], argv[1:]
    timing = None
    if mode == 'suite':
        factories = [spec_factory(s) for s in suite()]
    elif mode == 'pid':
        factories = [spec_factory(NodeSpec(f'{rest[0]}_pid', 'vsa_arm_control.motor_pid_node',
                                           'MotorPidNode', {'motor': rest[0]}))]
    elif mode == 'decoupler':
        factories = [spec_factory(NodeSpec('decoupler', 'vsa_arm_control.decoupler_node',
                                           'DecouplerNode'))]
    elif mode == 'joint_sim':
        timing = {'path': rest[rest.index('--timing') + 1], 'step_s': 0.0, 'callback_s': 0.0,
                  'steps': 0}
        spec = NodeSpec('joint_sim', 'vsa_arm_sim.joint_sim_node', 'JointSimNode')

        def make_sim(context):
            node = spec.create(context, NAMESPACE)
            sim_step, node_step = node.core.sim.step, node._step
            clock = time.perf_counter

            def timed_step(u):
                t0 = clock()
                x = sim_step(u)
                timing['step_s'] += clock() - t0
                timing['steps'] += 1
                return x

            def timed_callback():
                t0 = clock()
                node_step()
                timing['callback_s'] += clock() - t0
            node.core.sim.step = timed_step
            node._step = timed_callback
            timing['jit'] = bool(getattr(node.core.sim._step, 'jit', False))
            timing['start_wall'] = time.monotonic()
            return node
        factories = [make_sim]
    elif mode == 'relay':
        topic_in, topic_out, sub_depth, pub_depth = rest[0], rest[1], int(rest[2]), int(rest[3])
        flags = rest[4:]
        raw, best_effort = 'raw' in flags, 'best_effort' in flags
        factories = [lambda context: Relay(topic_in, topic_out, sub_depth, pub_depth,
                                           context=context, name='relay_raw' if raw else 'relay',
                                           raw=raw, best_effort=best_effort)]
    elif mode == 'chain':
        n = int(rest[0])
        topics = ['chain/in'] + [f'chain/hop{i}' for i in range(1, n)] + ['chain/out']
        factories = [lambda context, i=i: Relay(topics[i], topics[i + 1], 10, 10,
                                                context=context, name=f'relay{i}')
                     for i in range(n)]
    else:
        raise SystemExit(f'unknown mode {mode!r}')
    spin_nodes(factories, args=ros_args or None)
    if timing is not None:
        timing['wall_s'] = time.monotonic() - timing.pop('start_wall')
        with open(timing.pop('path'), 'w') as f:
            json.dump(timing, f)


if __name__ == '__main__':
    main(sys.argv[1:])
