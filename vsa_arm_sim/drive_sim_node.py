"""drive_sim: four simulated CiA 402 drives on a CAN bus, moving the simulated arm (ROS node).

A thin shell on vsa_arm_sim.drive_sim.DriveSimulator (the drives run in its
bus threads, not in the executor). The bridge talks to them over the bus
(``bus.*``: udp_multicast between processes by default); ROS only sees the
simulated truth, for tests and plots:

  ~/joint_states   sensor_msgs/JointState  q [rad], q' [rad/s], tau_E [N m] of the plant
  ~/motor_states   sensor_msgs/JointState  theta [rad], theta' [rad/s], applied tau_M [N m]
  /diagnostics     drive states, faults injected, frames refused

Faults are parameters (``ros2 param set /vsa_arm/drive_sim fault.bus_silence true``):
fault.bus_silence, fault.drive_fault (+ fault.drive_fault_code), fault.open_winding.
"""

import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState

from vsa_arm_control.model import JOINTS, MOTORS
from vsa_arm_control.ros_common import clock_ns, spin_nodes, stamp_parts
from vsa_arm_control.ros_parameters import declare_schema, watch_parameters
from vsa_arm_control.wire import JointStateEncoder
from vsa_arm_hw.bus import open_bus
from .drive_sim import DriveSimulator
from .drive_sim_params import DRIVE_SIM_SCHEMA, FAULT_PARAMETERS, drive_sim_config


class DriveSimNode(Node):
    """The simulated drives on the bus; the plant's truth on ROS."""

    def __init__(self, node_name='drive_sim', *, context=None, **kwargs):
        super().__init__(node_name, context=context, **kwargs)
        values = declare_schema(self, DRIVE_SIM_SCHEMA)
        config = drive_sim_config(values)
        bus = open_bus(values['bus.interface'], values['bus.channel'], values['bus.bitrate'],
                       values['bus.port'])
        self.sim = DriveSimulator(config, bus)
        self._fault_armed = True
        self.pub_joints = self.create_publisher(JointState, '~/joint_states', 10)
        self.pub_motors = self.create_publisher(JointState, '~/motor_states', 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._joints_out = JointStateEncoder(JOINTS)
        self._motors_out = JointStateEncoder(MOTORS)
        watch_parameters(self, DRIVE_SIM_SCHEMA, self._apply)
        self.sim.start()
        self._apply(values, set(FAULT_PARAMETERS))
        self.create_timer(1.0 / values['truth_rate'], self._publish_truth)
        self.create_timer(1.0, self._publish_diagnostics)
        ids = [w.node_id for w in config.wiring]
        self.get_logger().info(f'drive_sim: drives {ids} on {values["bus.interface"]} '
                               f'{values["bus.channel"]}, plant step {config.control_period} s')

    def _apply(self, values, changed):
        if 'fault.bus_silence' in changed:
            self.sim.set_bus_silence(values['fault.bus_silence'])
            if values['fault.bus_silence']:
                self.get_logger().warning('fault injected: bus silence')
        if 'fault.drive_fault' in changed:
            motor = values['fault.drive_fault']
            if motor:
                self.sim.inject_fault(MOTORS.index(motor), values['fault.drive_fault_code'])
                self.get_logger().warning(f'fault injected: {motor} drive fault '
                                          f'{values["fault.drive_fault_code"]:#06x}')
        if 'fault.open_winding' in changed:
            opened = set(values['fault.open_winding']) - {''}
            for i, m in enumerate(MOTORS):
                self.sim.set_open_winding(i, m in opened)
            if opened:
                self.get_logger().warning(f'fault injected: open winding {sorted(opened)}')

    def _publish_truth(self):
        _t, x, out, _states = self.sim.snapshot()
        sec, nanosec = stamp_parts(clock_ns(self.get_clock()))
        self.pub_joints.publish(self._joints_out.encode(sec, nanosec, x[0:2], x[2:4],
                                                        out.joint_torque))
        torques = [d.model.torque for d in self.sim.drives]
        self.pub_motors.publish(self._motors_out.encode(sec, nanosec, x[4:8], x[8:12], torques))

    def _publish_diagnostics(self):
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        _t, _x, _out, states = self.sim.snapshot()
        for motor, drive, state in zip(MOTORS, self.sim.drives, states):
            status = DiagnosticStatus(name=f'{self.get_name()}: {motor} drive',
                                      hardware_id=f'node {drive.node_id}')
            status.level = DiagnosticStatus.ERROR if drive.model.error_code else \
                DiagnosticStatus.OK
            status.message = state.value
            status.values = [KeyValue(key='error_code', value=f'{drive.model.error_code:#06x}'),
                             KeyValue(key='refused_inputs',
                                      value=str(len(drive.rejected + drive.model.rejected)))]
            msg.status.append(status)
        self.pub_diag.publish(msg)

    def destroy_node(self):
        self.sim.stop()
        return super().destroy_node()


def main(args=None):
    spin_nodes([DriveSimNode], args if args is not None else sys.argv)


if __name__ == '__main__':
    main()
