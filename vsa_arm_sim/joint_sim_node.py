"""joint_sim: the simulated 2-DOF arm as a ROS 2 node (thin wrapper on vsa_arm_sim.sim_core).

Parameters: vsa_arm_sim.sim_core.JOINT_SIM_SCHEMA (ranges and units there) and
the read-only ``model.*``. Inputs are validated by the core; a refused input
or a malformed message (every subscription is raw, so it is decoded here)
gets a throttled warning naming the topic and the field, and the last good
input stays in force.

Subscribes (relative to the namespace, /vsa_arm in the suite):
  motor_command   sensor_msgs/JointState, name ⊆ motors, effort = tau_M [N m],
                  |tau_M| <= max_motor_effort, stamp = one of the last motor_states
                  this node published (command authority, vsa_arm_control.authority:
                  others are refused and counted per motor in
                  ``core.authority.refused``); commands merge by name. A motor
                  whose last command answers a state older than
                  ``motor_command_timeout`` [s of simulated time] gets zero torque
                  (sim_core: staleness counted in states, so a machine-wide stall
                  ages nothing). Free-running, the commands are polled (taken at
                  each step, best effort); lockstep, reliable, each one on arrival.
  external_torque std_msgs/Float64MultiArray, disturbance torque per joint
                  [N m], |tau| <= max_external_torque; in force until the next.
  payload         std_msgs/Float64MultiArray, [mass at the upper-arm tip (the
                  elbow), mass at the forearm tip] [kg], 0 <= m <= max_payload;
                  adds inertia and gravity from the next step on (the impact
                  experiment's released weight).
Publishes, once per simulation step:
  joint_states    JointState shoulder, elbow: q [rad], q' [rad/s], effort = tau_E [N m]
  motor_states    JointState shoulder_m1..elbow_m2: theta [rad], theta' [rad/s],
                  effort = applied tau_M after saturation [N m]
  joint_stiffness, spring_tension, contact_force (only while contact.enabled;
                  F_y the largest at the step's RK4 sub-step ends),
  joint_sim/status: Float64MultiArray, only while subscribed; status fields
                  STATUS_FIELDS: the payload [kg], the end-stop torques [N m],
                  1.0 while the plant is stopped by a fault
  /clock          rosgraph_msgs/Clock, simulated time (with publish_clock, while subscribed)
  /diagnostics    diagnostic_msgs/DiagnosticArray (vsa_arm_control.diagnostics):
                  step rate against step_rate, late and missed steps, the age of
                  each motor's command, the fault, the real-time factor
Service: ~/reset (std_srvs/Trigger): the initial.* state, no payload, no
  external torque, no commands; clears a fault. The only way out of a fault.

A graph check (vsa_arm_control.graph_watch) warns about any other writer of
joint_states or motor_states, and about more writers of motor_command than
motors. Refusals are counted per topic in ``rejections``.

A fault (a non-finite or absurd state, sim_core.FAULT_LIMITS) stops the plant:
it publishes the last good state with zero velocities, logs the reason
(error, throttled) and keeps it in ``JointSimNode.fault`` for diagnostics.

Modes: free-running (default), a wall timer at ``step_rate`` [Hz] advances
1/step_rate s per tick, stamps are the node clock (simulated time with
publish_clock). Lockstep: one step per full set of motor commands answering
the newest state, stamped with the simulated time; while stalled for
``lockstep_republish_period`` the state is republished with its unchanged
stamp (a consumer that integrates per message should skip a repeated stamp).
joint_sim is the clock: its own timers run on the wall clock, whatever
use_sim_time says.
"""

import math
import time

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from vsa_arm_control.diagnostics import steady_clock
from vsa_arm_control.graph_watch import WriterWatch
from vsa_arm_control.inputs import Bound, Rejections, checked_joint_state
from vsa_arm_control.ros_common import PolledInputs, clock_ns, declare_model_parameters, \
    float_array, latest_value_qos, on_demand_publisher, read_joint_state, \
    spin_nodes, stamp_parts
from vsa_arm_control.ros_parameters import declare_schema, watch_parameters
from vsa_arm_control.wire import JointStateEncoder, encode_time
from .plant import JOINTS, MOTORS
from .sim_core import SimCore, sim_schema
from .sim_diagnostics import SimHealth

THROTTLE_S = 2.0
LOCKSTEP_IDLE_CHECK_S = 0.02    # s (wall): lockstep, no step this long: judge command ages
# motor_command: names, lengths and finite values here; the range (max_motor_effort) in the core
COMMAND_FIELDS = {'effort': Bound(-math.inf, math.inf, 'N m', 'max_motor_effort')}
_MOTOR_SET = frozenset(MOTORS)
STATUS_FIELDS = ('payload_upper_arm_tip', 'payload_forearm_tip', 'stop_torque_shoulder',
                 'stop_torque_elbow', 'fault')
# the layout label of each diagnostic_values entry
DIAGNOSTIC_LABELS = ('joints', 'motors', 'xy', ','.join(STATUS_FIELDS))


def motor_efforts(msg) -> dict:
    """{motor: tau_M [N m]} of a motor_command (JointStateData): names a subset of the
    motors, finite efforts (their range is the core's); ValueError otherwise."""
    names, efforts = msg.name, msg.effort
    if len(names) == 1 and len(efforts) == 1 and names[0] in _MOTOR_SET \
            and math.isfinite(efforts[0]):
        return {names[0]: efforts[0]}          # one motor, as each motor_pid sends
    return checked_joint_state('motor_command', msg, MOTORS, COMMAND_FIELDS, ('effort',),
                               subset=True)['effort']


def diagnostic_values(core) -> tuple:
    """The data of joint_stiffness, spring_tension, contact_force (None without the
    contact) and joint_sim/status for ``core``'s present state."""
    out = core.outputs()
    plant = core.sim.plant
    return (out.stiffness, out.tension,
            core.contact_force(out) if plant.contact.enabled else None,
            plant.payload + out.stop_torque + (1.0 if core.fault else 0.0,))


def read_floats(raw: bytes):
    """The data of a serialized Float64MultiArray; ValueError when malformed."""
    try:
        return list(deserialize_message(raw, Float64MultiArray).data)
    except Exception as exc:  # noqa: BLE001 - rclpy raises RMWError (a RuntimeError)
        raise ValueError(f'malformed message ({len(raw)} bytes): {exc}') from None


class JointSimNode(PolledInputs, Node):
    """The simulated arm: motor torques in, joint and motor states out."""

    def __init__(self, node_name='joint_sim', *, context=None, **kwargs):
        super().__init__(node_name, context=context, **kwargs)
        self.params = declare_model_parameters(self)
        schema = sim_schema(self.params)
        values = declare_schema(self, schema)
        self.core = SimCore(self.params, values, jit=None if values['use_numba'] else False)
        self.lockstep, self.publish_clock = values['lockstep'], values['publish_clock']
        # stamps: the simulated time, or the node clock (free-running without /clock)
        self._node_clock = None if self.lockstep or self.publish_clock else self.get_clock()
        self._republish_period = values['lockstep_republish_period']
        self._last_step_wall = time.monotonic()
        self.rejections = Rejections(THROTTLE_S)   # refused inputs per topic
        watch_parameters(self, schema, self._configure)
        # The two states go out as bytes (vsa_arm_control.wire), every input comes in raw.
        self.pub_joints = self.create_publisher(JointState, 'joint_states', 10)
        self.pub_motors = self.create_publisher(JointState, 'motor_states', 10)
        self._joint_states_out = JointStateEncoder(JOINTS)
        self._motor_states_out = JointStateEncoder(MOTORS)
        # Diagnostics: published on every step while subscribed, skipped otherwise.
        self.pub_stiffness = on_demand_publisher(self, Float64MultiArray, 'joint_stiffness')
        self.pub_tension = on_demand_publisher(self, Float64MultiArray, 'spring_tension')
        self.pub_contact = on_demand_publisher(self, Float64MultiArray, 'contact_force')
        self.pub_status = on_demand_publisher(self, Float64MultiArray, 'joint_sim/status')
        # /clock as bytes, and only while someone takes it (no suite node does in lockstep).
        self.pub_clock = on_demand_publisher(self, Clock, '/clock') if self.publish_clock \
            else None
        if self.lockstep:    # a full set of commands triggers the step: none may be lost
            self.create_subscription(JointState, 'motor_command', self._on_command, 10, raw=True)
            self._command_sub = None
        else:                # the timer's step takes what has arrived (4 motors)
            self._command_sub = self.create_polled_subscription(
                JointState, 'motor_command', self._on_command, latest_value_qos(10), raw=True)
        for topic, setter in (('external_torque', self.core.set_external_torque),
                              ('payload', self.core.set_payload)):
            self.create_subscription(Float64MultiArray, topic,
                                     lambda raw, t=topic, s=setter: self._on_array(t, s, raw),
                                     10, raw=True)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.writers = WriterWatch(self, {'motor_command': None, 'joint_states': 'own',
                                          'motor_states': 'own'})
        wall = steady_clock()          # the clock source runs on wall time
        if self.lockstep:
            self._last_republish = 0.0
            self.create_timer(min(self._republish_period, LOCKSTEP_IDLE_CHECK_S), self._on_idle,
                              clock=wall)
        else:
            self.create_timer(1.0 / self.core.step_rate, self._on_timer, clock=wall)
        self.health = SimHealth(self, self.core, self.lockstep, values['motor_command_timeout'])
        self._publish()
        self.get_logger().info(
            f'joint_sim: {self.core.step_rate:g} Hz, {values["substeps"]} RK4 sub-steps, '
            f'{"lockstep" if self.lockstep else "free-running"}'
            f'{", publishing /clock" if self.publish_clock else ""}')

    @property
    def fault(self) -> str:
        """Why the plant is stopped ('' while it runs); for /diagnostics."""
        return self.core.fault

    def _warn(self, topic, text):
        # Throttled per topic: rclpy's own throttle is per call site, so one bad
        # topic would hide another's warnings.
        if self.rejections.refuse(topic, text, time.monotonic()):
            self.get_logger().warning(f'{topic} rejected: {text}')

    # --- inputs --------------------------------------------------------------

    def _configure(self, values, changed):
        self.core.configure(values, changed)
        self.health.configure(values)

    def _on_command(self, raw: bytes):
        try:
            msg = read_joint_state(raw)
            efforts = motor_efforts(msg)
            index = self.core.command(efforts, msg.stamp_ns)
        except ValueError as err:
            self._warn('motor_command', err)
            return
        self.health.commanded(efforts, index)
        if self.lockstep and self.core.ready:
            self._step()

    def _on_array(self, topic, setter, raw: bytes):
        try:
            setter(read_floats(raw))
        except ValueError as err:
            self._warn(topic, err)

    # --- stepping ------------------------------------------------------------

    def _on_timer(self):
        # An overloaded EventsExecutor delivers the missed ticks of a late timer
        # back to back (cf. rclcpp#2771). Stepping on each would advance the plant
        # several periods with no controller callback in between, i.e. a
        # multi-step loop delay, which destabilises the closed loop. Skip ticks
        # closer than half a period to the last step: when the machine cannot
        # keep up, simulated time runs slower than wall time instead.
        now = time.monotonic()
        if now - self._last_step_wall < 0.5 / self.core.step_rate:
            return
        self._step(now)

    def _on_idle(self):
        now = time.monotonic()
        if now - self._last_step_wall >= LOCKSTEP_IDLE_CHECK_S:
            self.health.waiting()                 # names a PID that stopped answering
        if now - max(self._last_step_wall, self._last_republish) >= self._republish_period:
            self._last_republish = now
            self._publish()

    def _step(self, now=None):
        """One step; ``now``: time.monotonic() of the tick, if read already."""
        if self._command_sub is not None:
            self.take_polled(self._command_sub)
        if not self.core.step() and self.core.fault:
            self.get_logger().error(self.core.fault, throttle_duration_sec=THROTTLE_S)
        self._last_step_wall = now = time.monotonic() if now is None else now
        self._publish()
        self.health.stepped(now)

    def _publish(self):
        core = self.core
        x = core.state
        stamp = core.time_ns if self._node_clock is None else clock_ns(self._node_clock)
        core.published(stamp)
        sec, nanosec = stamp_parts(stamp)
        if self.pub_clock is not None and self.pub_clock[1].count:
            self.pub_clock[0].publish(encode_time(sec, nanosec))
        self.pub_joints.publish(
            self._joint_states_out.encode(sec, nanosec, x[0:2], x[2:4], core.joint_torque()))
        self.pub_motors.publish(
            self._motor_states_out.encode(sec, nanosec, x[4:8], x[8:12], core.applied))
        # The loop needs only the two states above; each diagnostic output costs the
        # plant's outputs, a message build and serialisation: only while listened to.
        outputs = (self.pub_stiffness, self.pub_tension, self.pub_contact, self.pub_status)
        if outputs[0][1].count or outputs[1][1].count or outputs[2][1].count \
                or outputs[3][1].count:
            for (pub, listeners), values, label in zip(outputs, diagnostic_values(core),
                                                       DIAGNOSTIC_LABELS):
                if values is not None and listeners.count:
                    pub.publish(float_array(values, label))

    def _on_reset(self, request, response):
        if self._command_sub is not None:
            self.take_polled(self._command_sub)   # commands from before the reset: dropped
        self.core.reset()
        self._publish()
        x = self.core.state
        response.success = True
        response.message = (f'reset to q = {[round(v, 6) for v in x[0:2]]} rad, '
                            f'theta = {[round(v, 6) for v in x[4:8]]} rad')
        return response


def main(args=None):
    spin_nodes([JointSimNode], args)


if __name__ == '__main__':
    main()
