"""The ``decoupler`` node: (q_d, K_d) per joint -> motor setpoints (rclpy wiring).

Subscribes ``joint_setpoint`` (JointState: position q_d, optional velocity),
``stiffness_setpoint`` (Float64MultiArray, NaN = keep), and polls
``joint_states`` (and ``motor_states`` until it starts); publishes
``motor_setpoint`` (JointState: theta_d, theta_dot_d and the feed-forward
torque as effort) and ``decoupler/status``. The runtime stiffness knob is the
``<joint>.stiffness`` parameter; a ``stiffness_setpoint`` message sets those
parameters, so both paths are validated alike. Behaviour: vsa_arm_control.decoupler.

It updates on a timer at ``update_rate``, and at once when a good
joint_setpoint arrives (``update_on_setpoint``, at most once per period), so a
setpoint reaches the motors without waiting for the timer. Before it has
both states it publishes nothing; it starts by holding what it measures.
"""

import math
import time

from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .decoupler import CONFIG_SCHEMA, STATUS_FIELDS, Decoupler, DecouplerConfig
from .equilibrium import stiffness_rejection
from .model import MODEL_SCHEMA, ArmParams, arm_params_from
from .parameters import Param, Schema
from .ros_common import PolledInputs, clock_ns, float_array, latest_value_qos, named_values, \
    on_demand_publisher, read_joint_state, spin_nodes, stamp_parts
from .ros_parameters import declare_schema, watch_parameters
from .wire import JointStateEncoder

THROTTLE_S = 1.0
MAX_SETPOINT_VELOCITY = 20.0   # rad/s, physical range of joint_setpoint velocity


def node_schema(joints, stiffness_check=None):
    """The decoupler's parameters for these joint names (``<joint>.stiffness`` each)."""
    k_lo, k_hi = ArmParams().stiffness_min, ArmParams().stiffness_max
    own = [Param('joints', list(joints), 'joint names, shoulder first', read_only=True,
                 length=2),
           *(Param(f'{j}.stiffness', 5.0, f'{j} stiffness setpoint K_d (the eq. 12 range)', 'N m/rad', low=k_lo, high=k_hi) for j in joints),
           Param('update_rate', 500.0, 'update rate', 'Hz', low=1.0, high=5000.0,
                 read_only=True),
           Param('update_on_setpoint', True, 'also update as soon as a joint_setpoint arrives '
                 '(lower latency)', read_only=True)]
    checks = [stiffness_check] if stiffness_check else []
    return Schema(own, checks) + CONFIG_SCHEMA + MODEL_SCHEMA.prefixed('model.')


class DecouplerNode(PolledInputs, Node):
    """Joint position + stiffness setpoints in, four motor setpoints out."""

    def __init__(self, node_name='decoupler', *, context=None, **kwargs):
        super().__init__(node_name, context=context, **kwargs)
        self.joints = list(self.declare_parameter('joints', ['shoulder', 'elbow']).value)
        self.undeclare_parameter('joints')
        self.schema = node_schema(self.joints, self._stiffness_problems)
        self.core = None
        values = declare_schema(self, self.schema)
        self.motors = [f'{j}_{m}' for j in self.joints for m in ('m1', 'm2')]
        self.core = Decoupler(arm_params_from(values, 'model.'), self._config(values))
        self.core.stiffness_requested = [values[f'{j}.stiffness'] for j in self.joints]
        watch_parameters(self, self.schema, self._apply)
        self.period = 1.0 / values['update_rate']
        self.update_on_setpoint = values['update_on_setpoint']
        self.q, self.dq, self.theta = None, None, None
        self._last_update = None         # time.monotonic() of the last update
        self._last_setpoint_update = None

        self.create_subscription(JointState, 'joint_setpoint', self._on_joint_setpoint, 10,
                                 raw=True)
        self.create_subscription(Float64MultiArray, 'stiffness_setpoint',
                                 self._on_stiffness_setpoint, 10)
        # Latest-value inputs, polled by the update (ros_common.PolledInputs).
        self._joint_states_sub = self.create_polled_subscription(
            JointState, 'joint_states', self._on_joint_states, latest_value_qos(), raw=True)
        self._motor_states_sub = self.create_polled_subscription(
            JointState, 'motor_states', self._on_motor_states, latest_value_qos(), raw=True)
        self.motor_pub = self.create_publisher(JointState, 'motor_setpoint', 10)
        self._motor_setpoint = JointStateEncoder(self.motors)
        self.status_pub, self._status_listeners = on_demand_publisher(
            self, Float64MultiArray, 'decoupler/status')
        self.timer = self.create_timer(self.period, self._update)

    # --- parameters ---------------------------------------------------------

    @staticmethod
    def _config(values):
        return DecouplerConfig.from_values({p.name: values[p.name] for p in CONFIG_SCHEMA})

    def _stiffness_problems(self, values):
        """K_d outside the model's range, or (policy reject) infeasible under the load."""
        if self.core is None:
            return []
        reject = values['stiffness_policy'] == 'reject' and self.core.started
        problems = []
        for j, joint in enumerate(self.joints):
            interval = self.core.present_interval(j) if reject else None
            reason = stiffness_rejection(self.core.params, values[f'{joint}.stiffness'],
                                         interval)
            if reason:
                problems.append(f'{joint}.stiffness: {reason}')
        return problems

    def _apply(self, values, changed):
        self.core.configure(self._config(values), self._now())
        if any(n.endswith('.stiffness') for n in changed):
            self.core.set_stiffness(self._now(), [values[f'{j}.stiffness'] for j in self.joints])

    # --- inputs -------------------------------------------------------------

    def _now(self):
        return clock_ns(self.get_clock()) * 1e-9

    def _warn(self, text):
        self.get_logger().warning(text, throttle_duration_sec=THROTTLE_S)

    def _on_joint_setpoint(self, raw):
        try:
            msg = read_joint_state(raw)
            positions = named_values(msg.name, msg.position, self.joints,
                                     'joint_setpoint.position')
            velocities = named_values(msg.name, msg.velocity, self.joints,
                                      'joint_setpoint.velocity') if msg.velocity else {}
            if not positions:
                raise ValueError('no joint names')
            fast = [j for j, v in velocities.items() if abs(v) > MAX_SETPOINT_VELOCITY]
            if fast:
                raise ValueError(f'joint_setpoint.velocity: |v| > {MAX_SETPOINT_VELOCITY} '
                                 f'rad/s for {fast}')
            reason = self.core.setpoint_rejection(positions, self.joints)
            if reason:
                raise ValueError(reason)
        except ValueError as err:
            self._warn(f'joint_setpoint rejected: {err}; keeping the last good setpoint')
            return
        if not self.core.started:
            self._warn('joint_setpoint before the first joint_states/motor_states: ignored')
            return
        velocity = [velocities.get(j, 0.0) for j in self.joints] if velocities else None
        self.core.set_joint_setpoint(self._now(), [positions.get(j) for j in self.joints],
                                     velocity)
        now = time.monotonic()
        if self.update_on_setpoint and (self._last_setpoint_update is None or
                                        now - self._last_setpoint_update >= self.period):
            self._last_setpoint_update = now
            self._update()
            self.timer.reset()          # next tick one full period from now

    def _on_stiffness_setpoint(self, msg):
        data = list(msg.data)
        if len(data) != len(self.joints):
            self._warn(f'stiffness_setpoint rejected: {len(data)} values, expected '
                       f'{len(self.joints)} ({self.joints} order; NaN = keep)')
            return
        updates = [Parameter(f'{j}.stiffness', Parameter.Type.DOUBLE, float(k))
                   for j, k in zip(self.joints, data) if not math.isnan(k)]
        result = self.set_parameters_atomically(updates) if updates else None
        if result is not None and not result.successful:
            self._warn(f'stiffness_setpoint rejected: {result.reason}')

    def _on_joint_states(self, raw):
        try:
            msg = read_joint_state(raw)
            q = named_values(msg.name, msg.position, msg.name, 'joint_states.position')
            dq = named_values(msg.name, msg.velocity, msg.name, 'joint_states.velocity')
            self.q, self.dq = [q[j] for j in self.joints], [dq[j] for j in self.joints]
        except (ValueError, KeyError) as err:
            self._warn(f'joint_states rejected: {err}')

    def _on_motor_states(self, raw):
        try:
            msg = read_joint_state(raw)
            theta = named_values(msg.name, msg.position, msg.name, 'motor_states.position')
            self.theta = [theta[m] for m in self.motors]
        except (ValueError, KeyError) as err:
            self._warn(f'motor_states rejected: {err}')

    # --- the work -----------------------------------------------------------

    def _update(self):
        self.take_polled(self._joint_states_sub)
        if not self.core.started:
            self.take_polled(self._motor_states_sub)
            if self.q is None or self.theta is None:
                return          # nothing to hold yet: publish nothing rather than a guess
            self.core.start(self._now(), self.q, self.theta)
            self.destroy_subscription(self._motor_states_sub)   # needed no more
            self.get_logger().info(f'holding measured q = {[round(v, 4) for v in self.q]} rad')
        t = self._now()
        targets, status, timed_out = self.core.update(t, self.q, self.dq)
        if timed_out:
            self._warn('no joint_setpoint within setpoint_timeout: holding position')
        while self.core.problems:
            self._warn(self.core.problems.pop(0)[1])
        for joint, st in zip(self.joints, status):
            if st.flags & 1:
                self._warn(f'{joint}: stiffness {st.stiffness_requested:.3g} N m/rad not '
                           f'feasible under the present load (feasible [{st.stiffness_min:.3g}'
                           f', {st.stiffness_max:.3g}]); raised to {st.stiffness_aimed:.3g}')
        self.motor_pub.publish(self._motor_setpoint.encode(
            *stamp_parts(clock_ns(self.get_clock())), targets.theta, targets.theta_rate,
            targets.effort))
        self._last_update = time.monotonic()
        if self._status_listeners.count:
            self.status_pub.publish(status_message(self.joints, status))


def status_message(joints, status) -> Float64MultiArray:
    """decoupler/status: STATUS_FIELDS per joint, layout labels say so."""
    rows = [float(v) for st in status for v in st[:len(STATUS_FIELDS)]]
    msg = float_array(rows)
    n = len(STATUS_FIELDS)
    msg.layout.dim = [
        MultiArrayDimension(label='joints:' + ','.join(joints), size=len(joints),
                            stride=len(rows)),
        MultiArrayDimension(label=','.join(STATUS_FIELDS), size=n, stride=n)]
    return msg


def main(args=None):
    spin_nodes([DecouplerNode], args)


if __name__ == '__main__':
    main()
