#!/usr/bin/env python3
"""Node processes for benchmarks/study.py (layout, transport and message-count study).

    study_proc.py specs NAME[,NAME...] [--ros-args ...]
        suite nodes by NodeSpec name (launch.suite()), plus ``pid4``: a
        prototype of the four PIDs as one node publishing one motor_command
        with four entries (measurement only, not a product node).
    study_proc.py mirror NAME[,NAME...] --rate HZ
        the bare rclpy mirror of the loop, the yardstick: the same topics,
        QoS, message sizes, rates and fan-out as the suite, trivial callbacks
        (every subscription dispatched by the executor, raw bytes):
          mirror_sim          timer at HZ: motor_states + joint_states; takes motor_command
          mirror_pid:MOTOR    on each motor_states: one motor_command; takes motor_setpoint
          mirror_decoupler    timer at 500 Hz: motor_setpoint; takes joint_states

Every mode spins through vsa_arm_control.ros_common.spin_nodes, as the
console scripts do.
"""

import sys

from rclpy.node import Node
from sensor_msgs.msg import JointState

from vsa_arm_control.config import NAMESPACE, find_params_file
from vsa_arm_bringup.suite import suite
from vsa_arm_control.model import JOINTS, MOTORS
from vsa_arm_control.pid import Gains, Pid, gains_with
from vsa_arm_control.ros_common import PolledInputs, clock_ns, latest_value_qos, \
    read_joint_state, spin_nodes, stamp_parts
from vsa_arm_control.wire import JointStateEncoder


class Pid4Node(PolledInputs, Node):
    """Prototype: the four motor PIDs in one node, one motor_command (4 entries) per
    motor state. Same inputs, QoS, trigger and gains as motor_pid; no watchdog."""

    def __init__(self, node_name='motor_pid4', *, context=None, **kwargs):
        super().__init__(node_name, context=context, **kwargs)
        import yaml
        with open(find_params_file()) as f:
            doc = yaml.safe_load(f)
        self.pids = [Pid(gains_with(Gains(), doc[f'{NAMESPACE}/{m}_pid']['ros__parameters']
                                    ['gains'])) for m in MOTORS]
        self.setpoint = None
        self.last_ns = None
        self.pub = self.create_publisher(JointState, 'motor_command', 10)
        self.out = JointStateEncoder(MOTORS, fields=('effort',))
        self.sp_sub = self.create_polled_subscription(
            JointState, 'motor_setpoint', self._on_setpoint, latest_value_qos(), raw=True)
        self.create_subscription(JointState, 'motor_states', self._on_state,
                                 latest_value_qos(), raw=True)

    def _on_setpoint(self, raw):
        msg = read_joint_state(raw)
        self.setpoint = (msg.position, msg.velocity or (0.0,) * 4)

    def _on_state(self, raw):
        self.take_polled(self.sp_sub)
        msg = read_joint_state(raw)
        stamp = msg.stamp_ns
        if self.setpoint is None:
            torques = (0.0,) * 4
        else:
            dt = 1e-3 if self.last_ns is None else (stamp - self.last_ns) * 1e-9
            pos, vel = self.setpoint
            torques = tuple(
                p.update(pos[i], msg.position[i], dt, vel[i], msg.velocity[i])
                for i, p in enumerate(self.pids))
            self.last_ns = stamp
        self.pub.publish(self.out.encode(*stamp_parts(stamp), torques))


class MirrorSim(Node):
    def __init__(self, rate, context):
        super().__init__('mirror_sim', namespace=NAMESPACE, context=context)
        self.ms = self.create_publisher(JointState, 'motor_states', 10)
        self.js = self.create_publisher(JointState, 'joint_states', 10)
        self.ms_enc = JointStateEncoder(MOTORS)
        self.js_enc = JointStateEncoder(JOINTS)
        self.create_subscription(JointState, 'motor_command', lambda raw: None,
                                 latest_value_qos(10), raw=True)
        self.create_timer(1.0 / rate, self._step)

    def _step(self):
        sec, nsec = stamp_parts(clock_ns(self.get_clock()))
        self.js.publish(self.js_enc.encode(sec, nsec, (0.1, 0.2), (0.0, 0.0), (0.0, 0.0)))
        self.ms.publish(self.ms_enc.encode(sec, nsec, (0.1,) * 4, (0.0,) * 4, (0.0,) * 4))


class MirrorPid(Node):
    def __init__(self, motor, context):
        super().__init__(f'mirror_{motor}_pid', namespace=NAMESPACE, context=context)
        self.pub = self.create_publisher(JointState, 'motor_command', 10)
        self.cmd = JointStateEncoder([motor], fields=('effort',)).encode(0, 0, (0.0,))
        self.create_subscription(JointState, 'motor_setpoint', lambda raw: None,
                                 latest_value_qos(), raw=True)
        self.create_subscription(JointState, 'motor_states',
                                 lambda raw: self.pub.publish(self.cmd),
                                 latest_value_qos(), raw=True)


class MirrorDecoupler(Node):
    def __init__(self, context, rate=500.0):
        super().__init__('mirror_decoupler', namespace=NAMESPACE, context=context)
        self.pub = self.create_publisher(JointState, 'motor_setpoint', 10)
        self.enc = JointStateEncoder(MOTORS)
        self.create_subscription(JointState, 'joint_states', lambda raw: None,
                                 latest_value_qos(), raw=True)
        self.create_timer(1.0 / rate, lambda: self.pub.publish(
            self.enc.encode(0, 0, (0.1,) * 4, (0.0,) * 4, (0.0,) * 4)))


def main(argv):
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    argv = argv[:len(argv) - len(ros_args)]
    mode, names = argv[0], argv[1].split(',')
    factories = []
    if mode == 'specs':
        specs = {s.name: s for s in suite()}
        for name in names:
            if name == 'pid4':
                factories.append(lambda context: Pid4Node(context=context, namespace=NAMESPACE))
            else:
                spec = specs[name]
                factories.append(lambda context, s=spec: s.create(context, NAMESPACE))
    elif mode == 'mirror':
        rate = float(argv[argv.index('--rate') + 1])
        for name in names:
            if name == 'mirror_sim':
                factories.append(lambda context: MirrorSim(rate, context))
            elif name == 'mirror_decoupler':
                factories.append(lambda context: MirrorDecoupler(context))
            elif name.startswith('mirror_pid:'):
                motor = name.split(':', 1)[1]
                factories.append(lambda context, m=motor: MirrorPid(m, context))
            else:
                raise SystemExit(f'unknown mirror node {name!r}')
    else:
        raise SystemExit(f'unknown mode {mode!r}')
    spin_nodes(factories, args=ros_args or None)


if __name__ == '__main__':
    main(sys.argv[1:])
