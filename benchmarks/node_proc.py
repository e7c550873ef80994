#!/usr/bin/env python3
"""Node processes for the benchmarks: suite nodes, the bare-rclpy mirror, relays.

(The suite's own processes are what the launcher runs:
vsa_arm_bringup.suite.group_command.)

    node_proc.py mirror NAME[,NAME...] --rate HZ [--lockstep]
        the yardstick: bare rclpy nodes with the suite's topics, QoS, message
        sizes, rates and fan-out, and trivial callbacks (each subscription
        dispatched by the executor, bytes in and out):
          sim        timer at HZ: joint_states + motor_states; takes motor_command.
                     --lockstep: no timer; steps (and publishes /clock with the
                     states) once all four motors answered the newest state
          pid:MOTOR  on each motor_states: one motor_command with its stamp;
                     takes motor_setpoint
          decoupler  timer at HZ: motor_setpoint; takes joint_states
                     (--lockstep: on each joint_states)
    node_proc.py joint_sim --timing FILE [--ros-args ...]   # + time spent stepping
    node_proc.py relay IN OUT SUB_DEPTH PUB_DEPTH [raw] [best_effort] [--ros-args ...]
    node_proc.py chain N     # N bare relays in one process: chain/in -> ... -> chain/out
    node_proc.py bare        # one bare node publishing bench/bare at 100 Hz (start-up)
    node_proc.py timed DIR group|MODE ARGS...   # callbacks timed (callback_timing.py)
        group ARGS: a suite process (python -m vsa_arm_bringup.node_group ARGS);
        MODE ARGS: one of the modes above

Every mode spins through vsa_arm_control.ros_common.spin_nodes (the executor
of VSA_ARM_EXECUTOR, the bounded spin_once loop, SIGINT/SIGTERM handling), so
a node here runs exactly as in the launched suite.
"""

import json
import sys
import time

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty

from vsa_arm_control.config import NAMESPACE
from vsa_arm_control.model import JOINTS, MOTORS
from vsa_arm_control.ros_common import clock_ns, latest_value_qos, read_joint_state, \
    spin_nodes, stamp_parts
from vsa_arm_control.wire import JointStateEncoder
from vsa_arm_bringup.environment import default_discovery_range
from vsa_arm_bringup.suite import suite


class Relay(Node):
    """Bare rclpy relay: JointState in, the same message out (raw: the same bytes)."""

    def __init__(self, topic_in, topic_out, sub_depth, pub_depth, *, context=None,
                 name='relay', raw=False, best_effort=False):
        super().__init__(name, namespace=NAMESPACE, context=context)
        self.pub = self.create_publisher(JointState, topic_out, QoSProfile(depth=pub_depth))
        sub_qos = latest_value_qos(sub_depth) if best_effort else QoSProfile(depth=sub_depth)
        self.create_subscription(JointState, topic_in, self.pub.publish, sub_qos, raw=raw)


class MirrorSim(Node):
    """The plant's messages: two states per step (and /clock in lockstep)."""

    def __init__(self, rate, lockstep_mode, context):
        super().__init__('mirror_sim', namespace=NAMESPACE, context=context)
        self.period_ns = round(1e9 / rate)
        self.lockstep = lockstep_mode
        self.steps = 0
        self.answered = set()
        self.ms = self.create_publisher(JointState, 'motor_states', 10)
        self.js = self.create_publisher(JointState, 'joint_states', 10)
        self.clock = self.create_publisher(Clock, '/clock', 10) if lockstep_mode else None
        self.ms_enc, self.js_enc = JointStateEncoder(MOTORS), JointStateEncoder(JOINTS)
        if lockstep_mode:
            self.create_subscription(JointState, 'motor_command', self._on_command, 10, raw=True)
            self.create_timer(0.2, self._publish)         # the republish of a stalled step
        else:
            self.create_subscription(JointState, 'motor_command', lambda raw: None,
                                     latest_value_qos(10), raw=True)
            self.create_timer(1.0 / rate, self._publish)

    def _stamp_ns(self):
        return (self.steps + 1) * self.period_ns if self.lockstep else clock_ns(self.get_clock())

    def _on_command(self, raw):
        msg = read_joint_state(raw)
        if msg.stamp_ns == self._stamp_ns():
            self.answered.update(msg.name)
            if len(self.answered) == len(MOTORS):
                self.answered.clear()
                self.steps += 1
                self._publish()

    def _publish(self):
        sec, nsec = stamp_parts(self._stamp_ns())
        if self.clock is not None:
            from builtin_interfaces.msg import Time
            self.clock.publish(Clock(clock=Time(sec=sec, nanosec=nsec)))
        self.js.publish(self.js_enc.encode(sec, nsec, (0.1, 0.2), (0.0, 0.0), (0.0, 0.0)))
        self.ms.publish(self.ms_enc.encode(sec, nsec, (0.1,) * 4, (0.0,) * 4, (0.0,) * 4))


class MirrorPid(Node):
    """A PID's messages: one motor_command per motor state, with its stamp."""

    def __init__(self, motor, context):
        super().__init__(f'mirror_{motor}_pid', namespace=NAMESPACE, context=context)
        self.pub = self.create_publisher(JointState, 'motor_command', 10)
        self.enc = JointStateEncoder([motor], fields=('effort',))
        self.create_subscription(JointState, 'motor_setpoint', lambda raw: None,
                                 latest_value_qos(), raw=True)
        self.create_subscription(JointState, 'motor_states', self._on_state,
                                 latest_value_qos(), raw=True)

    def _on_state(self, raw):
        stamp = read_joint_state(raw).stamp_ns
        self.pub.publish(self.enc.encode(*stamp_parts(stamp), (0.0,)))


class MirrorDecoupler(Node):
    """The decoupler's messages: one motor_setpoint per update."""

    def __init__(self, rate, lockstep_mode, context):
        super().__init__('mirror_decoupler', namespace=NAMESPACE, context=context)
        self.pub = self.create_publisher(JointState, 'motor_setpoint', 10)
        self.enc = JointStateEncoder(MOTORS)
        on_state = self._publish if lockstep_mode else (lambda raw: None)
        self.create_subscription(JointState, 'joint_states', on_state,
                                 10 if lockstep_mode else latest_value_qos(), raw=True)
        if not lockstep_mode:
            self.create_timer(1.0 / rate, self._publish)

    def _publish(self, _raw=None):
        self.pub.publish(self.enc.encode(0, 0, (0.1,) * 4, (0.0,) * 4, (0.0,) * 4))


class Bare(Node):
    """A bare node that says it is up: bench/bare at 100 Hz (the start-up yardstick)."""

    def __init__(self, context):
        super().__init__('bare', namespace=NAMESPACE, context=context)
        pub = self.create_publisher(Empty, 'bench/bare', 10)
        self.create_timer(0.01, lambda: pub.publish(Empty()))


def mirror_factories(names, rate, lockstep_mode):
    factories = []
    for name in names:
        if name == 'sim':
            factories.append(lambda context: MirrorSim(rate, lockstep_mode, context))
        elif name == 'decoupler':
            factories.append(lambda context: MirrorDecoupler(rate, lockstep_mode, context))
        elif name.startswith('pid:'):
            factories.append(lambda context, m=name[4:]: MirrorPid(m, context))
        else:
            raise SystemExit(f'unknown mirror node {name!r}')
    return factories


def timed_sim(timing):
    """joint_sim with its RK4 step and its whole step callback timed into ``timing``."""
    spec = next(s for s in suite() if s.name == 'joint_sim')

    def make(context):
        node = spec.create(context, NAMESPACE)
        sim_step, node_step = node.core.sim.step, node._step
        clock = time.perf_counter

        def step(u):
            t0 = clock()
            x = sim_step(u)
            timing['step_s'] += clock() - t0
            timing['steps'] += 1
            return x

        def callback(now=None):
            t0 = clock()
            node_step(now)
            timing['callback_s'] += clock() - t0
        node.core.sim.step, node._step = step, callback
        timing['jit'] = bool(getattr(node.core.sim._step, 'jit', False))
        timing['start_wall'] = time.monotonic()
        return node
    return make


def timed(argv):
    """``timed DIR group|MODE ...``: run it with every callback timed (callback_timing)."""
    import callback_timing
    from vsa_arm_bringup import node_group
    timer = callback_timing.install(argv[0])
    original = spin_nodes

    def timed_spin(factories, args=None, executor_kind=None):
        return original([lambda context, f=f: timer.instrument(f(context=context))
                         for f in factories], args=args, executor_kind=executor_kind)
    node_group.spin_nodes = timed_spin
    if argv[1] == 'group':
        return node_group.main(argv[2:])
    globals()['spin_nodes'] = timed_spin
    return main(argv[1:])


def main(argv):
    default_discovery_range()       # the suite's own processes do the same (node_group)
    if argv and argv[0] == 'timed':
        return timed(argv[1:])
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    argv = argv[:len(argv) - len(ros_args)]
    mode, rest = argv[0], argv[1:]
    timing = None
    lockstep_mode = '--lockstep' in rest
    if mode == 'mirror':
        rate = float(rest[rest.index('--rate') + 1])
        factories = mirror_factories(rest[0].split(','), rate, lockstep_mode)
    elif mode == 'joint_sim':
        timing = {'path': rest[rest.index('--timing') + 1], 'step_s': 0.0, 'callback_s': 0.0,
                  'steps': 0}
        factories = [timed_sim(timing)]
    elif mode == 'relay':
        topic_in, topic_out, sub_depth, pub_depth = rest[0], rest[1], int(rest[2]), int(rest[3])
        raw, best_effort = 'raw' in rest[4:], 'best_effort' in rest[4:]
        factories = [lambda context: Relay(topic_in, topic_out, sub_depth, pub_depth,
                                           context=context, name='relay_raw' if raw else 'relay',
                                           raw=raw, best_effort=best_effort)]
    elif mode == 'chain':
        n = int(rest[0])
        topics = ['chain/in'] + [f'chain/hop{i}' for i in range(1, n)] + ['chain/out']
        factories = [lambda context, i=i: Relay(topics[i], topics[i + 1], 10, 10,
                                                context=context, name=f'relay{i}')
                     for i in range(n)]
    elif mode == 'bare':
        factories = [Bare]
    else:
        raise SystemExit(f'unknown mode {mode!r}')
    spin_nodes(factories, args=ros_args or None)
    if timing is not None:
        timing['wall_s'] = time.monotonic() - timing.pop('start_wall')
        with open(timing.pop('path'), 'w') as f:
            json.dump(timing, f)


if __name__ == '__main__':
    main(sys.argv[1:])
