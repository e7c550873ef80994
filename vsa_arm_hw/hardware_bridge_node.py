"""hardware_bridge: the rig's four CiA 402 drives as the suite's plant (ROS 2 lifecycle node).

A thin shell on vsa_arm_hw.bridge_bus.BridgeBus / bridge_core.BridgeCore (docs/hardware.md):
  configure   connect, NMT reset, checks, PDO mapping over SDO, zeroing, limits and
              comm-loss reaction written to the drives, NMT start, SYNC at ``rate``
  activate    enable every drive, actual position copied to the target (no jump)
  deactivate  quick stop;  cleanup / shutdown / SIGTERM: quick stop, disconnect
  ~/halt      (std_srvs/Trigger) quick stop, latched;  ~/recover: fault reset, then enable
Topics (relative to the namespace), as joint_sim publishes them, from what the rig measures,
once per SYNC cycle while active (not while inactive: the PIDs would integrate against drives
that do not act, and the decoupler would start from a pose the arm leaves on activation):
  motor_states, joint_states (JointState, as CDR bytes), joint_stiffness, spring_tension
  (Float64MultiArray, while subscribed), /diagnostics (1 Hz and on events).
In: motor_setpoint (command_mode position) or motor_command (effort), taken by the cycle
thread at each cycle (polled, best effort). A refused command (malformed, non-finite, out of
range, in effort mode one answering none of the bridge's recent states: bridge_core) is counted
in ``rejections`` with a throttled warning naming the topic and field; a graph check
(vsa_arm_control.graph_watch) warns about any other writer of joint_states or motor_states and
about an unexpected writer of the command topic.
"""

import os
import queue
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from vsa_arm_control.graph_watch import WriterWatch
from vsa_arm_control.inputs import Rejections
from vsa_arm_control.model import JOINTS, MOTORS
from vsa_arm_control.ros_common import PolledInputs, float_array, latest_value_qos, \
    named_values, on_demand_publisher, read_joint_state, spin_nodes, stamp_parts
from vsa_arm_control.ros_parameters import declare_schema, watch_parameters
from vsa_arm_control.wire import JointStateEncoder
from .bridge_bus import BridgeBus
from .diagnostics import entries
from .params import BRIDGE_SCHEMA, bridge_config

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class HardwareBridgeNode(PolledInputs, LifecycleNode):
    """The drives on the CAN bus in, the suite's plant topics out."""

    def __init__(self, node_name='hardware_bridge', *, context=None, **kwargs):
        super().__init__(node_name, context=context, **kwargs)
        self.values = declare_schema(self, BRIDGE_SCHEMA)
        self.config = bridge_config(self.values)
        watch_parameters(self, BRIDGE_SCHEMA, self._on_parameters)
        self.bus = None
        self._active = False
        self.pub_motors = self.create_publisher(JointState, 'motor_states', 10)
        self.pub_joints = self.create_publisher(JointState, 'joint_states', 10)
        self.pub_stiffness = on_demand_publisher(self, Float64MultiArray, 'joint_stiffness')
        self.pub_tension = on_demand_publisher(self, Float64MultiArray, 'spring_tension')
        self._motors_out, self._joints_out = JointStateEncoder(MOTORS), JointStateEncoder(JOINTS)
        position = self.config.command_mode == 'position'
        self._field = 'position' if position else 'effort'
        self._command_topic = 'motor_setpoint' if position else 'motor_command'
        self._command_sub = self.create_polled_subscription(
            JointState, self._command_topic, self._on_command,
            latest_value_qos(1 if position else 10), raw=True)
        self.rejections = Rejections(2.0)
        self.writers = WriterWatch(self, {self._command_topic: None, 'joint_states': 'own',
                                          'motor_states': 'own'})
        self.create_service(Trigger, '~/halt', self._on_halt)
        self.create_service(Trigger, '~/recover', self._on_recover)
        self.reports = BridgeReports(self)
        self._autostart = self.create_timer(0.01, self._on_autostart)

    # --- lifecycle ----------------------------------------------------------------

    def on_configure(self, state):
        self.bus = BridgeBus(self.config, self._publish, self.reports.on_event,
                             self._take_commands)
        try:
            self.bus.connect()
            self.bus.configure(self.values['boot_timeout'])
        except Exception as exc:  # noqa: BLE001 - ConfigureError, CAN/OS errors: report any
            self.get_logger().error(f'configure failed: {exc}')
            self.release_hardware()
            return FAILURE
        self.get_logger().info(f'configured: drives {list(self.config.node_ids)}, '
                               f'{self.config.command_mode} mode, SYNC at {self.config.rate:g} Hz')
        return SUCCESS

    def on_activate(self, state):
        reason = self.bus.enable(self.values['enable_timeout'])
        if reason:
            self.get_logger().error(f'activate refused: {reason}')
            return FAILURE
        self._active = True
        self.get_logger().info('active: drives enabled, holding until commands arrive')
        return SUCCESS

    def on_deactivate(self, state):
        self._active = False
        halted = self.bus.disable()
        self.get_logger().info('deactivated: quick stop' + ('' if halted else ' (not confirmed)'))
        return SUCCESS

    def on_cleanup(self, state):
        self.release_hardware()
        return SUCCESS

    on_shutdown = on_error = on_cleanup

    def release_hardware(self):
        """Quick-stop the drives and close the bus (idempotent). spin_nodes calls it
        before any ROS teardown (ros_common.release_hardware), so no hang there keeps the
        drives running."""
        self._active = False
        if self.bus is not None:
            halted = self.bus.shutdown()
            self.get_logger().info('drives quick-stopped, bus closed' if halted else
                                   'bus closed; quick stop NOT confirmed by every drive')
            self.bus = None

    def destroy_node(self):
        self.release_hardware()     # idempotent: spin_nodes released it already
        self.reports.stop()
        return super().destroy_node()

    def _on_autostart(self):
        self._autostart.cancel()
        wanted = self.values['autostart']
        if wanted != 'none' and self.trigger_configure() == SUCCESS and wanted == 'activate':
            self.trigger_activate()

    # --- services, parameters ---------------------------------------------------------

    def _on_halt(self, request, response):
        response.success = self.bus is not None and self.bus.halt('halt requested (~/halt)')
        response.message = 'drives quick-stopped' if response.success else \
            ('not configured' if self.bus is None else 'quick stop not confirmed by every drive')
        return response

    def _on_recover(self, request, response):
        reason = 'not configured' if self.bus is None else \
            self.bus.recover(self.values['enable_timeout'] + 1.0)
        response.success = reason is None
        response.message = reason or ('recovered: drives enabled' if self.bus.core.enabled
                                      else 'recovered: drives halted (inactive)')
        return response

    def _on_parameters(self, values, changed):
        self.values = values
        self.config = bridge_config(values)
        if self.bus is not None:
            with self.bus.lock:      # the runtime ones: timeouts, watchdog, velocity filter
                self.bus.core.config = self.config
                for i, rate in enumerate(self.bus.core._rates):
                    rate.tau = self.config.velocity_filter_tau if i < 4 else \
                        self.config.joint_velocity_filter_tau

    # --- data ---------------------------------------------------------------------------

    def _take_commands(self):
        self.take_polled(self._command_sub)

    def _on_command(self, raw):
        topic = self._command_topic
        try:
            msg = read_joint_state(raw)
            values = named_values(msg.name, getattr(msg, self._field), MOTORS,
                                  f'{topic}.{self._field}')
        except ValueError as exc:
            reason = f'{topic} rejected: {exc}'
        else:
            with self.bus.lock:
                if self._field == 'position':
                    reason = self.bus.core.set_setpoint(time.monotonic(), values)
                else:
                    reason = self.bus.core.set_effort(time.monotonic(), values, msg.stamp_ns)
        if reason and self.rejections.refuse(topic, reason, time.monotonic()):
            self.get_logger().warning(reason)

    def _publish(self, m):
        if not self._active:
            return
        sec, nanosec = stamp_parts(m.stamp_ns)
        self.pub_motors.publish(self._motors_out.encode(sec, nanosec, m.theta, m.theta_dot,
                                                        m.torque))
        self.pub_joints.publish(self._joints_out.encode(sec, nanosec, m.q, m.q_dot, m.tau_e))
        for (pub, listeners), values, label in ((self.pub_stiffness, m.stiffness, 'joints'),
                                                (self.pub_tension, m.tension, 'motors')):
            if listeners.count:
                pub.publish(float_array(values, label))


class BridgeReports:
    """The bridge's bus events in the log and its status on /diagnostics (1 Hz, and at
    once on a warning or an error). Events come from the bus threads and are logged on
    a thread of their own: an rclpy log call is slow (it looks up its caller's
    source) and the bus threads have a 2 ms cycle to keep."""

    def __init__(self, node):
        self.node = node
        self.publisher = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        node.create_timer(1.0, lambda: self.publish(new_window=True))
        self._last = 0.0
        self._events = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._log_events, daemon=True,
                                        name='bridge_events')
        self._thread.start()

    def on_event(self, level, text):
        """From the bus threads: queued."""
        self._events.put((level, text))

    def stop(self):
        self._events.put(None)
        self._thread.join(1.0)

    def _log_events(self):
        logger = self.node.get_logger()
        while (event := self._events.get()) is not None:
            level, text = event
            if level == 'error':       # one call site per severity (rclpy requires it)
                logger.error(text)
            elif level == 'warn':
                logger.warning(text)
            else:
                logger.info(text)
            if level != 'info' and time.monotonic() - self._last > 0.1:
                self.publish()

    def publish(self, new_window=False):
        """One report now; the periodic one (``new_window``) also starts the window over
        which the next judges the rate and the late cycles (CycleStats.new_window)."""
        self._last = time.monotonic()
        node, bus = self.node, self.node.bus
        if bus is None:
            rows = [(node.get_fully_qualified_name(), 1, 'not configured', {})]
        else:
            with bus.lock:
                rows = entries(bus.core, bus.stats, time.monotonic(),
                               node.get_fully_qualified_name())
                if new_window:
                    bus.stats.new_window()
        self.publisher.publish(diagnostic_array(rows, node.get_clock().now().to_msg()))


def diagnostic_array(rows, stamp) -> DiagnosticArray:
    """diagnostics.entries rows as a DiagnosticArray; each status also names this
    process (``pid``, as every node's report: the launcher tells a restarted bridge's
    reports from its predecessor's)."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    pid = KeyValue(key='pid', value=str(os.getpid()))
    msg.status = [DiagnosticStatus(level=bytes([level]), name=name, message=text,
                                   values=[*(KeyValue(key=k, value=v)
                                             for k, v in values.items()), pid])
                  for name, level, text, values in rows]
    return msg


def main(args=None):
    spin_nodes([HardwareBridgeNode], args)


if __name__ == '__main__':
    main()
