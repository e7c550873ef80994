"""estimator: joint stiffness, spring torque and external torque from measurements (rclpy wiring).

Behaviour: vsa_arm_control.estimator. Topics (relative to the namespace):
  sub  joint_states     sensor_msgs/JointState  q [rad], q' [rad/s], effort = tau_E [N m]
  sub  motor_states     sensor_msgs/JointState  theta [rad]
  sub  spring_tension   std_msgs/Float64MultiArray  F per spring, motors order [N]
  pub  estimated/stiffness        Float64MultiArray  K [N m/rad]: from the tensions (shoulder,
                                  elbow), then from the motor angles (eq. 12; shoulder, elbow)
  pub  estimated/spring_torque    Float64MultiArray  tau_E from the tensions, per joint [N m]
  pub  estimated/external_torque  Float64MultiArray  momentum observer, per joint [N m]
All inputs are polled and taken at ``update_rate``; the observer's time is the
joint_states stamp. With ``time_source: joint_states`` (a lockstep run) it updates
instead on each joint_states a period newer than the last update
(vsa_arm_control.plant_clock), taking the other inputs then: no timer and no /clock, so
it is deterministic and, idle, costs the lockstep loop nothing. It works only while one
of its outputs has a subscriber (checked every DEMAND_CHECK_S on the steady clock):
idle, it holds no input subscription and no update timer, so the plant does not even
publish spring_tension for it; its observer restarts when it wakes. Layout labels name
the output entries. Inputs are judged against estimator.INPUT_RANGES; a refused message
is counted in ``rejections`` with a throttled warning naming the topic and field, and
the last good value stays.
Health on /diagnostics (vsa_arm_control.diagnostics), once a second: idle or active,
the update rate while active (an idle spell is neither late nor missed cycles), each
input's age (no timeout: an estimate is only as fresh as its inputs, and the loop does
not depend on it).
"""

import array
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .estimator import ESTIMATOR_SCHEMA, INPUT_RANGES, Estimator
from .diagnostics import NodeHealth, steady_clock
from .graph_watch import WriterWatch
from .health import Input, LoopHealth
from .inputs import Rejections, checked_array, checked_in_order
from .model import JOINTS, MOTORS, arm_params_from
from .plant_clock import UPDATE, PlantClock
from .ros_common import PolledInputs, float_array, latest_value_qos, on_demand_publisher, \
    read_float_array, read_joint_state, spin_nodes
from .ros_parameters import declare_schema, watch_parameters

THROTTLE_S = 2.0
DEMAND_CHECK_S = 0.5
OUTPUTS = ('estimated/stiffness', 'estimated/spring_torque', 'estimated/external_torque')
INPUTS = ('joint_states', 'motor_states', 'spring_tension')
IDLE = 'idle: no subscriber to estimated/*'


class EstimatorNode(PolledInputs, Node):
    """Measured states in, estimates out."""

    def __init__(self, node_name='estimator', *, context=None, **kwargs):
        super().__init__(node_name, context=context, **kwargs)
        values = declare_schema(self, ESTIMATOR_SCHEMA)
        self.core = Estimator(arm_params_from(values, 'model.'),
                              values['external_torque.source'], values['external_torque.gain'])
        watch_parameters(self, ESTIMATOR_SCHEMA, self._apply)
        self.rejections = Rejections(THROTTLE_S)
        self.latest = None                     # the last Estimates
        self._sample = None                    # newest joint sample: (stamp [s], q, dq, tau_E)
        self._period = 1.0 / values['update_rate']
        self.on_stamps = values['time_source'] == 'joint_states'
        self._plant_clock = None               # on the plant's time, while active
        self.active = False
        self._inputs, self._timer = [], None   # only while the outputs are wanted
        self.outputs = {topic: on_demand_publisher(self, Float64MultiArray, topic)
                        for topic in OUTPUTS}
        # One message per output, its layout fixed: each update only sets the data.
        self._messages = {topic: estimate_message([(0.0,) * len(JOINTS)] * len(labels), labels)
                          for topic, labels in LABELS.items()}
        self.writers = WriterWatch(self, {'joint_states': None, 'motor_states': None})
        self.create_timer(DEMAND_CHECK_S, self._on_demand, clock=steady_clock())
        self._stamp_s = 0.0                    # the newest joint_states stamp [s]
        self.health = NodeHealth(
            self, LoopHealth(values['update_rate'], [Input(topic) for topic in INPUTS]),
            extra=lambda _new_window: [('active', 'true' if self.active else 'false')],
            clock=(lambda: self._stamp_s) if self.on_stamps else None)
        self.health.core.pause(IDLE)

    def _on_demand(self):
        wanted = any(listeners.count for _, listeners in self.outputs.values())
        if wanted and not self.active:
            self._wake()
        elif not wanted and self.active:
            for subscription in self._inputs:
                self.destroy_subscription(subscription)
            if self._timer is not None:
                self.destroy_timer(self._timer)
            self._inputs, self._timer, self._sample = [], None, None
            self.active, self._plant_clock = False, None
            self.health.core.pause(IDLE)
            self.core.observer.reset()
            self.core.tensions = self.core.motor_angles = None

    def _wake(self):
        qos = latest_value_qos()
        self._inputs = [self.create_polled_subscription(JointState, 'motor_states',
                                                        self._on_motor_states, qos, raw=True),
                        self.create_polled_subscription(Float64MultiArray, 'spring_tension',
                                                        self._on_tensions, qos, raw=True)]
        if self.on_stamps:     # every joint_states on arrival; an update when one is due
            self._plant_clock = PlantClock(self._period)
            self._joint_states = self.create_subscription(
                JointState, 'joint_states', self._on_joint_states_stamped, 10, raw=True)
            self._inputs.append(self._joint_states)
        else:
            self._inputs.append(self.create_polled_subscription(
                JointState, 'joint_states', self._on_joint_states, qos, raw=True))
            self._timer = self.create_timer(self._period, self._update)
        self.active = True

    def _on_joint_states_stamped(self, raw):
        stamp_ns = self._on_joint_states(raw)
        if stamp_ns is not None and self._plant_clock.tick(stamp_ns) == UPDATE:
            self._update()

    def _apply(self, values, changed):
        if changed & {'external_torque.source', 'external_torque.gain'}:
            self.core.configure(values['external_torque.source'], values['external_torque.gain'])

    def _refuse(self, topic, reason):
        if self.rejections.refuse(topic, reason, time.monotonic()):
            self.get_logger().warning(f'{topic} rejected: {reason}; keeping the last good one')

    def _on_joint_states(self, raw):
        """Take a joint_states sample; its stamp [ns], or None when it is refused."""
        try:
            msg = read_joint_state(raw)
            got = checked_in_order('joint_states', msg, JOINTS, INPUT_RANGES['joint_states'],
                                   ('position', 'velocity'))
        except ValueError as err:
            self._refuse('joint_states', err)
            return None
        stamp_ns = msg.stamp_ns
        self._sample = (stamp_ns * 1e-9, got['position'], got['velocity'], got['effort'])
        self._stamp_s = self._sample[0]
        self.health.received('joint_states')
        return stamp_ns

    def _on_motor_states(self, raw):
        try:
            got = checked_in_order('motor_states', read_joint_state(raw), MOTORS,
                                   INPUT_RANGES['motor_states'])
        except ValueError as err:
            self._refuse('motor_states', err)
            return
        self.core.motor_angles = got['position']
        self.health.received('motor_states')

    def _on_tensions(self, raw):
        try:
            self.core.tensions = checked_array('spring_tension', read_float_array(raw), MOTORS,
                                               INPUT_RANGES['spring_tension']['data'])
        except ValueError as err:
            self._refuse('spring_tension', err)
            return
        self.health.received('spring_tension')

    def _update(self):
        self.health.cycle()
        for subscription in self._inputs:
            if subscription in self._polled:
                self.take_polled(subscription)
        if self._sample is None:
            return
        estimates = self.core.update(*self._sample)
        if estimates is None:
            return
        self.latest = estimates
        for topic, rows in ((OUTPUTS[0], (estimates.stiffness_tensions,
                                          estimates.stiffness_motor_angles)),
                            (OUTPUTS[1], (estimates.spring_torque,)),
                            (OUTPUTS[2], (estimates.external_torque,))):
            publisher, listeners = self.outputs[topic]
            if listeners.count and None not in rows:
                msg = self._messages[topic]
                msg.data = array.array('d', [v for row in rows for v in row])
                publisher.publish(msg)


LABELS = {OUTPUTS[0]: ('tensions', 'motor_angles'), OUTPUTS[1]: ('tensions',),
          OUTPUTS[2]: ('momentum_observer',)}


def estimate_message(rows, labels) -> Float64MultiArray:
    """Rows of per-joint values, labelled 'source:<labels>' and 'joints:<JOINTS>'."""
    data = [float(v) for row in rows for v in row]
    msg = float_array(data)
    msg.layout.dim = [
        MultiArrayDimension(label='source:' + ','.join(labels), size=len(rows),
                            stride=len(data)),
        MultiArrayDimension(label='joints:' + ','.join(JOINTS), size=len(JOINTS),
                            stride=len(JOINTS))]
    return msg


def main(args=None):
    spin_nodes([EstimatorNode], args)


if __name__ == '__main__':
    main()
